//! Rewrite pass: every 3x3 depthwise conv of the optimised plan becomes
//! [`Depthwise3x3`], with the ReLU6 clamp that follows it fused in.

use std::collections::HashMap;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::binary::{OptBinChain, TypedBinOp};
use tract_onnx::tract_core::ops::math::{Max, Min};

use super::depthwise::{Depthwise3x3, Geometry, Layout, portable_wanted};
use super::graph::{const_of, conv3x3, f32_shapes, only_consumer, scalar_const};

/// What the decluttered model says of one depthwise conv: the optimised plan keeps the node's
/// name but not these facts in a form we can read.
#[derive(Debug, Clone)]
pub(super) struct DepthwiseConv {
    channels: usize,
    input_hw: [usize; 2],
    output_hw: [usize; 2],
    stride: usize,
    pad_before: [usize; 2],
    /// `[channel][tap]`
    pub kernel: Vec<f32>,
    pub bias: Vec<f32>,
}

impl DepthwiseConv {
    /// The conv's geometry over data of these shapes, if they say its layout.
    pub fn geometry(&self, input: &[usize], output: &[usize]) -> Option<Geometry> {
        layout_of(input, output, None, self).map(|layout| dw_geometry(self, layout))
    }
}

/// Every f32 3x3 depthwise conv (dilation 1, equal strides of 1 or 2) by node name.
pub(super) fn depthwise_convs(model: &TypedModel) -> TractResult<HashMap<String, DepthwiseConv>> {
    let mut out = HashMap::new();
    for node in model.nodes() {
        let Some(cv) = conv3x3(model, node) else {
            continue;
        };
        let c = cv.conv.pool_spec.input_channels;
        if cv.conv.group != c || cv.conv.pool_spec.output_channels != c {
            continue;
        }
        let Some(kernel) = cv.weights(9 * c, |i| [i / 9, 0, i % 9 / 3, i % 3]) else {
            continue;
        };
        let dw = DepthwiseConv {
            channels: c,
            input_hw: cv.input_hw,
            output_hw: cv.output_hw,
            stride: cv.stride,
            pad_before: cv.pad_before,
            kernel,
            bias: cv.bias,
        };
        if dw_geometry(&dw, Layout::Chw).check().is_ok() {
            out.insert(node.name.clone(), dw);
        }
    }
    Ok(out)
}

fn dw_geometry(dw: &DepthwiseConv, layout: Layout) -> Geometry {
    Geometry {
        layout,
        channels: dw.channels,
        input_hw: dw.input_hw,
        output_hw: dw.output_hw,
        stride: dw.stride,
        pad_before: dw.pad_before,
    }
}

/// Which layouts a data tensor of `shape` holding `c` x `hw` may have: `[chw, hwc]`.
fn layouts_of(shape: &[usize], c: usize, [h, w]: [usize; 2]) -> [bool; 2] {
    let s = match shape {
        [1, rest @ ..] if rest.len() == 3 => rest,
        s if s.len() == 3 => s,
        _ => return [false; 2],
    };
    [s == [c, h, w], s == [h, w, c]]
}

/// The layout of tract's depthwise node: from its data shapes, or where they cannot tell (C, H
/// and W all equal) from the kernel tract prepared: `[C, 1, 9]` for CHW, `[1, 9, C]` for HWC.
fn layout_of(
    input: &[usize],
    output: &[usize],
    kernel: Option<&[usize]>,
    dw: &DepthwiseConv,
) -> Option<Layout> {
    let i = layouts_of(input, dw.channels, dw.input_hw);
    let o = layouts_of(output, dw.channels, dw.output_hw);
    let fits = [i[0] && o[0], i[1] && o[1]];
    let by_kernel = kernel.and_then(|k| match (k.first(), k.last()) {
        _ if dw.channels == 9 => None,
        (Some(&c), Some(9)) if c == dw.channels => Some(Layout::Chw),
        (_, Some(&c)) if c == dw.channels => Some(Layout::Hwc),
        _ => None,
    });
    match fits {
        [true, false] => Some(Layout::Chw),
        [false, true] => Some(Layout::Hwc),
        [true, true] => by_kernel,
        _ => None,
    }
}

/// A clamp `min(max(x, lo), hi)` consuming `outlet`: `(lo, hi, the node whose output is the
/// clamped value)`. tract runs it as one `OptBinChain` on large tensors, as a `Max` node and a
/// `Min` node on small ones.
fn clamp_after(model: &TypedModel, outlet: OutletId) -> Option<(f32, f32, usize)> {
    let node = only_consumer(model, outlet)?;
    if let Some(chain) = node.op_as::<OptBinChain>() {
        let max_min = chain.steps.len() == 2
            && chain.steps[0].binop.is::<Max>()
            && chain.steps[1].binop.is::<Min>()
            && node.inputs.len() == 3;
        if !max_min {
            return None;
        }
        let lo = scalar_const(model, node.inputs[1])?;
        let hi = scalar_const(model, node.inputs[2])?;
        return Some((lo, hi, node.id));
    }
    let is = |n: &TypedNode, max: bool| {
        n.op_as::<TypedBinOp>().is_some_and(|op| {
            if max {
                op.0.is::<Max>()
            } else {
                op.0.is::<Min>()
            }
        }) && n.inputs.len() == 2
    };
    if !is(node, true) {
        return None;
    }
    let lo = scalar_const(model, node.inputs[1])?;
    let min_node = only_consumer(model, OutletId::new(node.id, 0)).filter(|n| is(n, false))?;
    let hi = scalar_const(model, min_node.inputs[1])?;
    Some((lo, hi, min_node.id))
}

pub(super) fn replace_depthwise(
    model: &mut TypedModel,
    convs: &HashMap<String, DepthwiseConv>,
    clamps: &mut usize,
) -> TractResult<usize> {
    // a bad REFSENSE_DEPTHWISE is an error when the model loads, not at its first frame
    portable_wanted()?;
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        if node.op().name() != "DepthWiseConv" || node.inputs.is_empty() {
            continue;
        }
        let Some(dw) = convs.get(&node.name) else {
            continue;
        };
        let Some((in_shape, out_shape)) = f32_shapes(model, node) else {
            continue;
        };
        let kernel_shape = node
            .inputs
            .get(1)
            .and_then(|&k| const_of(model, k))
            .map(|k| k.shape().to_vec());
        let Some(layout) = layout_of(in_shape, out_shape, kernel_shape.as_deref(), dw) else {
            continue;
        };
        let kernel = match layout {
            Layout::Chw => dw.kernel.clone(),
            // [tap][channel]
            Layout::Hwc => (0..9 * dw.channels)
                .map(|i| dw.kernel[(i % dw.channels) * 9 + i / dw.channels])
                .collect(),
        };
        // the clamp that follows, if it is this conv's only consumer
        let clamp = clamp_after(model, OutletId::new(id, 0));
        let op = Depthwise3x3::new(
            dw_geometry(dw, layout),
            kernel,
            dw.bias.clone(),
            clamp.map(|(lo, hi, _)| (lo, hi)),
        )?;
        let replaced = clamp.map_or(id, |c| c.2);
        let mut patch = TypedModelPatch::default();
        let tap = patch.tap_model(model, node.inputs[0])?;
        let out = patch.wire_node(&node.name, op, &[tap])?;
        patch.shunt_outside(model, OutletId::new(replaced, 0), out[0])?;
        patch.apply(model)?;
        n += 1;
        *clamps += usize::from(clamp.is_some());
    }
    Ok(n)
}
