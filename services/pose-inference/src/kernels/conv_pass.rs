//! Rewrite pass, on the decluttered model: every f32 3x3 conv of group 1 over a channels-last
//! input (batch 1, dilation 1, equal strides of 1 or 2; MoveNet's first conv), with the clamp
//! that follows it, becomes [`Im2col3x3`] and a channels-last [`Pointwise`] of `9 c` input
//! channels: the conv in the 1x1 conv's 16-bit integers. Done with the 1x1 convs, before
//! tract's optimisation turns the conv into its own im2col and matrix product.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::nn::DataFormat;

use super::depthwise::{Geometry, Layout};
use super::graph::conv3x3;
use super::im2col::Im2col3x3;
use super::pointwise::Pointwise;
use super::pointwise_pass::clamp_after;

/// A conv the pass takes.
struct Taken {
    geometry: Geometry,
    /// `[o][ky][kx][c]`
    weights: Vec<f32>,
    bias: Vec<f32>,
    in_shape: Vec<usize>,
    out_shape: Vec<usize>,
}

/// The conv at `node`, if the pass takes it.
fn conv_of(model: &TypedModel, node: &TypedNode) -> Option<Taken> {
    let cv = conv3x3(model, node)?;
    let spec = &cv.conv.pool_spec;
    let (c, o) = (spec.input_channels, spec.output_channels);
    if cv.conv.group != 1 || !matches!(spec.data_format, DataFormat::NHWC | DataFormat::HWC) {
        return None;
    }
    let (in_ds, out_ds) = (
        spec.data_format.shape(cv.in_shape.to_vec()).ok()?,
        spec.data_format.shape(cv.out_shape.to_vec()).ok()?,
    );
    if *in_ds.c() != c || *out_ds.c() != o {
        return None;
    }
    let geometry = Geometry {
        layout: Layout::Hwc,
        channels: c,
        input_hw: cv.input_hw,
        output_hw: cv.output_hw,
        stride: cv.stride,
        pad_before: cv.pad_before,
    };
    geometry.check().ok()?;
    // the i-th weight is output channel i / 9c, tap i % 9c / c, input channel i % c
    let weights = cv.weights(o * 9 * c, |i| {
        let tap = i % (9 * c) / c;
        [i / (9 * c), i % c, tap / 3, tap % 3]
    })?;
    Some(Taken {
        geometry,
        weights,
        bias: cv.bias,
        in_shape: cv.in_shape.to_vec(),
        out_shape: cv.out_shape.to_vec(),
    })
}

pub(super) fn replace_convs(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(t) = conv_of(model, node) else {
            continue;
        };
        let (c, o) = (t.geometry.channels, t.bias.len());
        let (clamp, last) = match clamp_after(model, id) {
            Some((clamp, last)) => (Some(clamp), last),
            None => (None, id),
        };
        let patches = Im2col3x3::new(t.geometry)?;
        let conv = Pointwise::new(9 * c, o, &t.weights, &t.bias, false, clamp)?
            .with_layout(true, true, true);
        // the conv's own output shape, as the two ops compute it ([1, oh, ow, o])
        let shape = patches.output_shape(&t.in_shape);
        if shape.and_then(|s| conv.output_shape(&s)).ok().as_deref() != Some(&t.out_shape[..]) {
            continue;
        }
        let name = node.name.clone();
        let mut patch = TypedModelPatch::default();
        let x = patch.tap_model(model, node.inputs[0])?;
        let p = patch.wire_node(format!("{name}.patches"), patches, &[x])?;
        let y = patch.wire_node(&name, conv, &p)?;
        patch.shunt_outside(model, OutletId::new(last, 0), y[0])?;
        patch.apply(model)?;
        n += 1;
    }
    Ok(n)
}
