//! Rewrite pass, on the decluttered model: every f32 3x3 conv of group 1 over a channels-last
//! input (batch 1, dilation 1, equal strides of 1 or 2; MoveNet's first conv), with the clamp
//! that follows it, becomes [`Im2col3x3`] and a channels-last [`Pointwise`] of `9 c` input
//! channels: the conv in the 1x1 conv's 16-bit integers. Done with the 1x1 convs, before
//! tract's optimisation turns the conv into its own im2col and matrix product.
//!
//! The input's affine scaling before the conv (a chain of by-scalar `Mul`, `Add`, `Sub` and
//! `Div`) and a `Cast` of an `i32` image to f32 before that go into the conv too: the weights take the scale, the bias the offset, and the patches take
//! the input as it was, with the value the scaling maps to 0 in the padding. MoveNet's input
//! (`x * 0.00784302 - 1` of an `i32` image) then goes into the conv's integers unconverted.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::cast::Cast;
use tract_onnx::tract_core::ops::math::{Add, Div, Mul, Sub};
use tract_onnx::tract_core::ops::nn::DataFormat;

use super::depthwise::{Geometry, Layout};
use super::graph::{conv3x3, scalar_const};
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

/// What a conv's input was before an affine scaling `a x + b` and a cast of an `i32` tensor.
struct Scaled {
    source: OutletId,
    integer: bool,
    a: f32,
    b: f32,
}

/// The scaling and cast before `input` (a conv's), walked back from it: `None` when there are
/// none, or when the scaling is not one to fold (its scale 0, or either part not finite). The
/// ops walked past stay in the graph for any other reader (MoveNet has none, so they go).
fn scaled_input(model: &TypedModel, input: OutletId) -> Option<Scaled> {
    let (mut at, mut a, mut b) = (input, 1.0f32, 0.0f32);
    // `input = a t + b`, `t` the output of the node at `at`
    loop {
        let node = model.node(at.node);
        if let Some(cast) = node.op_as::<Cast>() {
            let prev = node.inputs[0];
            let from = model.outlet_fact(prev).map(|f| f.datum_type);
            if cast.to == f32::datum_type() && from.ok() == Some(i32::datum_type()) {
                return Some(Scaled {
                    source: prev,
                    integer: true,
                    a,
                    b,
                });
            }
            break;
        }
        let Some(bin) = node.op_as::<TypedBinOp>() else {
            break;
        };
        if node.inputs.len() != 2 {
            break;
        }
        let (k, slot) = match (
            scalar_const(model, node.inputs[0]),
            scalar_const(model, node.inputs[1]),
        ) {
            (None, Some(k)) => (k, 0),
            (Some(k), None) => (k, 1),
            _ => break,
        };
        let prev = node.inputs[slot];
        let f32_in = model
            .outlet_fact(prev)
            .is_ok_and(|f| f.datum_type == f32::datum_type());
        if !f32_in || !k.is_finite() {
            break;
        }
        // t = op(d, k) (or op(k, d)) for the node's data input d
        let op = &bin.0;
        let (na, nb) = if op.is::<Mul>() {
            (a * k, b)
        } else if op.is::<Add>() {
            (a, a * k + b)
        } else if op.is::<Sub>() && slot == 0 {
            (a, b - a * k)
        } else if op.is::<Sub>() {
            (-a, a * k + b)
        } else if op.is::<Div>() && slot == 0 && k != 0.0 {
            (a / k, b)
        } else {
            break;
        };
        // once not foldable, no later step makes it so
        if na == 0.0 || !na.is_finite() || !nb.is_finite() {
            return None;
        }
        (at, a, b) = (prev, na, nb);
    }
    (at != input).then_some(Scaled {
        source: at,
        integer: false,
        a,
        b,
    })
}

/// Returns the convs replaced, and how many of them took their input's scaling.
pub(super) fn replace_convs(model: &mut TypedModel) -> TractResult<(usize, usize)> {
    let (mut n, mut scalings) = (0, 0);
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(mut t) = conv_of(model, node) else {
            continue;
        };
        let (c, o) = (t.geometry.channels, t.bias.len());
        let (clamp, last) = match clamp_after(model, id) {
            Some((clamp, last)) => (Some(clamp), last),
            None => (None, id),
        };
        // the scaling's source must be an input the patches take (a by-scalar op of a higher
        // rank adds axes)
        let takes = |s: &Scaled| {
            model
                .outlet_fact(s.source)
                .ok()
                .and_then(|f| f.shape.as_concrete())
                .is_some_and(|shape| {
                    Im2col3x3::new(t.geometry)
                        .and_then(|p| p.output_shape(shape))
                        .is_ok()
                })
        };
        let scaled = scaled_input(model, node.inputs[0]).filter(takes);
        let folds = scaled.is_some();
        let (source, integer, a, b) = scaled.map_or((node.inputs[0], false, 1.0, 0.0), |s| {
            (s.source, s.integer, s.a, s.b)
        });
        // conv(a x + b) with 0 in the padding = conv'(x) with -b / a in the padding:
        // weights a w, bias + b sum(w)
        for (oc, row) in t.weights.chunks_exact_mut(9 * c).enumerate() {
            t.bias[oc] += b * row.iter().sum::<f32>();
            row.iter_mut().for_each(|w| *w *= a);
        }
        let patches = Im2col3x3::new(t.geometry)?.with_input(integer, vec![0.0 - b / a; c])?;
        let conv = Pointwise::new(9 * c, o, &t.weights, &t.bias, false, clamp)?
            .with_layout(true, true, true);
        // the conv's own output shape, as the two ops compute it ([1, oh, ow, o])
        let shape = patches.output_shape(&t.in_shape);
        if shape.and_then(|s| conv.output_shape(&s)).ok().as_deref() != Some(&t.out_shape[..]) {
            continue;
        }
        let name = node.name.clone();
        let mut patch = TypedModelPatch::default();
        let x = patch.tap_model(model, source)?;
        let p = patch.wire_node(format!("{name}.patches"), patches, &[x])?;
        let y = patch.wire_node(&name, conv, &p)?;
        patch.shunt_outside(model, OutletId::new(last, 0), y[0])?;
        patch.apply(model)?;
        n += 1;
        scalings += usize::from(folds);
    }
    Ok((n, scalings))
}
