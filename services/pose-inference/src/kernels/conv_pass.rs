//! Rewrite pass, on the decluttered model: every f32 3x3 conv of group 1 over a channels-last
//! input (batch 1, dilation 1, equal strides of 1 or 2; MoveNet's first conv), with the clamp
//! that follows it, becomes [`Im2col3x3`] and a channels-last [`Pointwise`] of `9 c` input
//! channels: the conv in the 1x1 conv's 16-bit integers. Done with the 1x1 convs, before
//! tract's optimisation turns the conv into its own im2col and matrix product.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::nn::DataFormat;

use super::depthwise::{Geometry, Layout};
use super::graph::{const_of, f32_shapes};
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
    let conv = node.op_as::<Conv>()?;
    let spec = &conv.pool_spec;
    let (c, o) = (spec.input_channels, spec.output_channels);
    let strides = spec.strides();
    if conv.q_params.is_some()
        || conv.group != 1
        || !matches!(spec.data_format, DataFormat::NHWC | DataFormat::HWC)
        || *spec.kernel_shape != [3, 3]
        || spec.dilations().iter().any(|&d| d != 1)
        || strides.len() != 2
        || strides[0] != strides[1]
        || node.inputs.len() != 3
    {
        return None;
    }
    let (in_shape, out_shape) = f32_shapes(model, node)?;
    let (in_ds, out_ds) = (
        spec.data_format.shape(in_shape.to_vec()).ok()?,
        spec.data_format.shape(out_shape.to_vec()).ok()?,
    );
    if in_ds.n().is_some_and(|&n| n != 1) || *in_ds.c() != c || *out_ds.c() != o {
        return None;
    }
    let hw = |d: &[usize]| (d.len() == 2).then(|| [d[0], d[1]]);
    let (input_hw, output_hw) = (hw(in_ds.hw_dims())?, hw(out_ds.hw_dims())?);
    let padding = spec.computed_padding(&input_hw);
    let geometry = Geometry {
        layout: Layout::Hwc,
        channels: c,
        input_hw,
        output_hw,
        stride: strides[0],
        pad_before: [padding[0].pad_before, padding[1].pad_before],
    };
    geometry.check().ok()?;
    let (kernel, bias) = (
        const_of(model, node.inputs[1])?,
        const_of(model, node.inputs[2])?,
    );
    if kernel.datum_type() != f32::datum_type() || kernel.len() != 9 * c * o {
        return None;
    }
    let k = kernel.to_plain_array_view::<f32>().ok()?;
    let k = k.into_dimensionality::<tract_ndarray::Ix4>().ok()?;
    let weights = (0..o * 9 * c)
        .map(|i| (i / (9 * c), i % (9 * c) / c, i % c))
        .map(|(oc, tap, ch)| {
            let (ky, kx) = (tap / 3, tap % 3);
            match conv.kernel_fmt {
                KernelFormat::OIHW => k[[oc, ch, ky, kx]],
                KernelFormat::HWIO => k[[ky, kx, ch, oc]],
                KernelFormat::OHWI => k[[oc, ky, kx, ch]],
            }
        })
        .collect();
    let bias = bias.cast_to::<f32>().ok()?;
    let bias = bias.try_as_plain_ram().ok()?.as_slice::<f32>().ok()?;
    let bias = match bias.len() {
        1 => vec![bias[0]; o],
        n if n == o => bias.to_vec(),
        _ => return None,
    };
    Some(Taken {
        geometry,
        weights,
        bias,
        in_shape: in_shape.to_vec(),
        out_shape: out_shape.to_vec(),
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
