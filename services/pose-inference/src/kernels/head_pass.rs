//! Rewrite pass, on the decluttered model: a `GatherNd` that reads cells of a head, a 3x3
//! depthwise conv (stride 1, CHW) and then 1x1 convs (tract's `EinSum`s, each with its bias
//! add and an optional ReLU or clamp, the last one's output `[1, h, w, o]`), nothing else
//! reading the chain, becomes one [`GatheredHead`] over the head's input and the `GatherNd`'s
//! indices. MoveNet's regression and offset heads. Done first, while the chain is still
//! tract's ops.

use std::collections::HashMap;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::array::GatherNd;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::cnn::Conv;
use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_core::ops::math::{Max, Min};

use super::depthwise_pass::DepthwiseConv;
use super::graph::{const_of, f32_shapes};
use super::head::{Dense, GatheredHead};
use super::pointwise_pass::{bin_op, by_const_after, one_by_one, sole_consumer, tail};

/// The most 1x1 convs a head may have.
const MAX_LAYERS: usize = 4;

pub(super) fn replace_heads(
    model: &mut TypedModel,
    convs: &HashMap<String, DepthwiseConv>,
) -> TractResult<usize> {
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some((input, op)) = head_of(model, node, convs) else {
            continue;
        };
        let name = node.name.clone();
        let mut patch = TypedModelPatch::default();
        let x = patch.tap_model(model, input)?;
        let cells = patch.tap_model(model, node.inputs[1])?;
        let y = patch.wire_node(&name, op, &[x, cells])?;
        patch.shunt_outside(model, OutletId::new(id, 0), y[0])?;
        patch.apply(model)?;
        n += 1;
    }
    Ok(n)
}

/// The head `gather` reads, if the pass takes it: the head's input and the op.
fn head_of(
    model: &TypedModel,
    gather: &TypedNode,
    convs: &HashMap<String, DepthwiseConv>,
) -> Option<(OutletId, GatheredHead)> {
    let g = gather.op_as::<GatherNd>()?;
    let cells = model.outlet_fact(*gather.inputs.get(1)?).ok()?;
    if g.batch_dims != 0 || cells.rank() != 2 || cells.shape[1] != 3.to_dim() {
        return None;
    }
    sole_consumer(model, gather.inputs[0]).filter(|(n, slot)| n.id == gather.id && *slot == 0)?;
    // from the gathered tensor back to the depthwise conv, one 1x1 conv (and its tail) a step
    let mut layers = Vec::new();
    let mut end = gather.inputs[0].node;
    let dw_node = loop {
        let conv = conv_before(model, end)?;
        let (dense, hw, channels_last) = layer(model, conv, end)?;
        // the gathered layer's output is [1, h, w, o]; the others' CHW planes
        if channels_last != layers.is_empty() {
            return None;
        }
        layers.push((dense, hw));
        let x = model.node(conv).inputs[0];
        sole_consumer(model, x).filter(|(n, slot)| n.id == conv && *slot == 0)?;
        let before = model.node(x.node);
        if before.op_is::<Conv>() {
            break before;
        }
        if layers.len() == MAX_LAYERS {
            return None;
        }
        end = x.node;
    };
    let dw = convs.get(&dw_node.name)?;
    let (in_shape, out_shape) = f32_shapes(model, dw_node)?;
    let geometry = dw.geometry(in_shape, out_shape)?;
    if layers.iter().any(|(_, h)| *h != geometry.output_hw) {
        return None;
    }
    layers.reverse();
    let layers = layers.into_iter().map(|(d, _)| d).collect();
    let op = GatheredHead::new(geometry, dw.kernel.clone(), dw.bias.clone(), layers).ok()?;
    Some((dw_node.inputs[0], op))
}

/// The 1x1 conv whose tail (bias add, then clamps) ends at node `end`.
fn conv_before(model: &TypedModel, end: usize) -> Option<usize> {
    let mut id = end;
    for _ in 0..4 {
        let node = model.node(id);
        if node.op_is::<EinSum>() {
            return Some(id);
        }
        if !node.op_is::<TypedBinOp>() || node.inputs.len() != 2 {
            return None;
        }
        // the non-constant operand (a residual add, with two, is not a head's)
        let mut wired = node
            .inputs
            .iter()
            .filter(|&&i| const_of(model, i).is_none());
        let (Some(x), None) = (wired.next(), wired.next()) else {
            return None;
        };
        id = x.node;
    }
    None
}

/// The 1x1 conv at `conv` with its tail, if that tail ends at `end`: the layer, its output's
/// plane size and whether its channels are last.
fn layer(model: &TypedModel, conv: usize, end: usize) -> Option<(Dense, [usize; 2], bool)> {
    let c = one_by_one(model, model.node(conv))?;
    if c.input_channels_last {
        return None;
    }
    let hw = match (c.channels_last, &c.out_shape[..]) {
        (true, &[1, h, w, o]) | (false, &[o, h, w] | &[1, o, h, w]) if o == c.o => [h, w],
        _ => return None,
    };
    let t = tail(model, conv, c.o, &c.out_shape, c.channel_axis())?;
    if t.residual.is_some() {
        return None;
    }
    let (clamp, last) = match t.clamp {
        Some(clamp) => (Some(clamp), t.last),
        None => match relu_after(model, t.last) {
            Some((lo, last)) => (Some((lo, f32::INFINITY)), last),
            None => (None, t.last),
        },
    };
    if last != end {
        return None;
    }
    let dense = Dense::new(c.k, c.o, c.weights, t.bias, clamp).ok()?;
    Some((dense, hw, c.channels_last))
}

/// A `max` by a constant alone after node `id` (a ReLU): its bound and node.
fn relu_after(model: &TypedModel, id: usize) -> Option<(f32, usize)> {
    let (lo, max) = by_const_after::<Max>(model, id)?;
    // a `min` after it would be a clamp, which `tail` reads
    let then_min = sole_consumer(model, OutletId::new(max, 0))
        .is_some_and(|(n, _)| bin_op::<Min>(n).is_some());
    (!then_min).then_some((lo, max))
}
