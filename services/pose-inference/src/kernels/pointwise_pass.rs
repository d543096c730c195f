//! Rewrite pass, on the decluttered model: every 1x1 conv (tract's `EinSum IHW,OI->OHW` with
//! constant weights; also with a batch axis of 1 on the input or the output, with the output
//! channels last, `IHW,OI->NHWO`, as MoveNet's FPN and heads have it, or the input's,
//! `NHWI,OI->OHW`, as its first block has it), with the bias add, residual add and ReLU6 clamp
//! that follow it, becomes one [`Pointwise`]. Done before tract's optimisation, which would turn
//! the conv into a packing pass and a matrix product.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::binary::{BinMiniOp, TypedBinOp};
use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_core::ops::math::{Add, Max, Min};

use super::graph::{const_of, scalar_const};
use super::pointwise::Pointwise;

/// The node consuming `outlet`, and the input slot it reads it at, if it is the only one and
/// `outlet` is not a model output.
pub(super) fn sole_consumer(model: &TypedModel, outlet: OutletId) -> Option<(&TypedNode, usize)> {
    let succs = model.outlet_successors(outlet);
    if succs.len() != 1 || model.outputs.contains(&outlet) {
        return None;
    }
    Some((model.node(succs[0].node), succs[0].slot))
}

pub(super) fn bin_op<T: BinMiniOp>(node: &TypedNode) -> Option<&TypedNode> {
    let op = node.op_as::<TypedBinOp>()?;
    (op.0.is::<T>() && op.1.is_none() && node.inputs.len() == 2).then_some(node)
}

/// What follows one conv: the bias, the residual input, the clamp, and the node whose output
/// the fused op replaces.
pub(super) struct Tail {
    pub bias: Vec<f32>,
    pub residual: Option<OutletId>,
    pub clamp: Option<(f32, f32)>,
    pub last: usize,
}

/// Whether a constant of `shape` added to an output of `out_shape` is one value per output
/// channel (at axis `channel_axis`): every other axis 1, aligned from the right.
fn per_channel(shape: &[usize], out_shape: &[usize], channel_axis: usize) -> bool {
    let pad = out_shape.len().checked_sub(shape.len());
    pad.is_some_and(|pad| {
        (0..out_shape.len()).all(|a| {
            let d = if a < pad { 1 } else { shape[a - pad] };
            d == 1 || (a == channel_axis && d == out_shape[a])
        })
    })
}

/// The bias add that must follow the conv at `conv` (one value per output channel, at axis
/// `channel_axis` of its output), then optionally a residual add and a `max` then `min` by
/// constants.
pub(super) fn tail(
    model: &TypedModel,
    conv: usize,
    o: usize,
    out_shape: &[usize],
    channel_axis: usize,
) -> Option<Tail> {
    let (add, slot) = sole_consumer(model, OutletId::new(conv, 0))?;
    let add = bin_op::<Add>(add)?;
    let bias = const_of(model, add.inputs[1 - slot])?;
    if !per_channel(bias.shape(), out_shape, channel_axis) {
        return None;
    }
    let bias = bias
        .try_as_plain_ram()
        .ok()?
        .as_slice::<f32>()
        .ok()?
        .to_vec();
    if bias.len() != o || add.outputs[0].fact.shape.as_concrete()? != out_shape {
        return None;
    }
    let mut t = Tail {
        bias,
        residual: None,
        clamp: None,
        last: add.id,
    };
    if let Some((next, slot)) = sole_consumer(model, OutletId::new(t.last, 0))
        && let Some(next) = bin_op::<Add>(next)
    {
        let other = next.inputs[1 - slot];
        let same_shape = model.outlet_fact(other).ok()?.shape.as_concrete() == Some(out_shape)
            && next.outputs[0].fact.shape.as_concrete() == Some(out_shape);
        if const_of(model, other).is_none() && same_shape {
            t.residual = Some(other);
            t.last = next.id;
        }
    }
    if let Some((clamp, last)) = clamp_after(model, t.last) {
        t.clamp = Some(clamp);
        t.last = last;
    }
    Some(t)
}

/// The binary op `T` by a constant that alone reads node `id`'s output, as its first operand:
/// the constant and the node.
pub(super) fn by_const_after<T: BinMiniOp>(model: &TypedModel, id: usize) -> Option<(f32, usize)> {
    let (node, 0) = sole_consumer(model, OutletId::new(id, 0))? else {
        return None;
    };
    let node = bin_op::<T>(node)?;
    Some((scalar_const(model, node.inputs[1])?, node.id))
}

/// The `max` then `min` by constants that follow node `id`'s output, if they do (alone): the
/// bounds and the `min` node; a `max` alone (a ReLU) is a clamp to `[lo, +inf]`.
pub(super) fn clamp_after(model: &TypedModel, id: usize) -> Option<((f32, f32), usize)> {
    let (lo, max) = by_const_after::<Max>(model, id)?;
    Some(match by_const_after::<Min>(model, max) {
        Some((hi, min)) => ((lo, hi), min),
        None => ((lo, f32::INFINITY), max),
    })
}

/// A decluttered 1x1 conv: tract's f32 `EinSum` of an input with constant `[o, k]` weights (or
/// `[k]` for one output channel), in one of the layouts [`Pointwise`] computes.
pub(super) struct OneByOne {
    pub input_channels_last: bool,
    /// The output has a batch axis.
    pub batch_axis: bool,
    /// The output's channels are last.
    pub channels_last: bool,
    pub x_shape: Vec<usize>,
    pub out_shape: Vec<usize>,
    pub o: usize,
    pub k: usize,
    /// `[o][k]`
    pub weights: Vec<f32>,
}

impl OneByOne {
    /// The output's channel axis.
    pub fn channel_axis(&self) -> usize {
        if self.channels_last {
            self.out_shape.len() - 1
        } else {
            self.out_shape.len().saturating_sub(3)
        }
    }
}

pub(super) fn one_by_one(model: &TypedModel, node: &TypedNode) -> Option<OneByOne> {
    let einsum = node.op_as::<EinSum>()?;
    if einsum.q_params.is_some()
        || einsum.operating_dt != f32::datum_type()
        || node.inputs.len() != 2
    {
        return None;
    }
    let axes = einsum.axes.to_string();
    let (input, rest) = axes.split_once(',')?;
    let (weight_axes, output) = rest.split_once("->")?;
    let w = const_of(model, node.inputs[1])?;
    let (o, k, output) = match (weight_axes, w.shape()) {
        ("OI", &[o, k]) => (o, k, output),
        // one output channel: tract drops O from the weights and gives the output's unit
        // channel axis a new name (MoveNet's centre head: `IHW,I->NHWa`)
        ("I", &[k])
            if output.len() == 4 && output.starts_with("NHW") && !"NHWI".contains(&output[3..]) =>
        {
            (1, k, "NHWO")
        }
        _ => return None,
    };
    let input_channels_last = match input {
        "IHW" | "NIHW" => false,
        "HWI" | "NHWI" => true,
        _ => return None,
    };
    let (batch_axis, channels_last) = match output {
        "OHW" => (false, false),
        "NOHW" => (true, false),
        "NHWO" => (true, true),
        _ => return None,
    };
    let x = model.outlet_fact(node.inputs[0]).ok()?;
    if x.datum_type != f32::datum_type() || w.datum_type() != f32::datum_type() {
        return None;
    }
    Some(OneByOne {
        input_channels_last,
        batch_axis,
        channels_last,
        x_shape: x.shape.as_concrete()?.to_vec(),
        out_shape: node.outputs[0].fact.shape.as_concrete()?.to_vec(),
        o,
        k,
        weights: w.try_as_plain_ram().ok()?.as_slice::<f32>().ok()?.to_vec(),
    })
}

pub(super) fn replace_pointwise(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(c) = one_by_one(model, node) else {
            continue;
        };
        let Some(t) = tail(model, id, c.o, &c.out_shape, c.channel_axis()) else {
            continue;
        };
        let op = Pointwise::new(c.k, c.o, &c.weights, &t.bias, t.residual.is_some(), t.clamp)?
            .with_layout(c.input_channels_last, c.batch_axis, c.channels_last);
        // the einsum's own shapes, as the op computes them from the input's
        if op.output_shape(&c.x_shape).ok().as_deref() != Some(&c.out_shape[..]) {
            continue;
        }
        let name = node.name.clone();
        let mut patch = TypedModelPatch::default();
        let mut taps = vec![patch.tap_model(model, node.inputs[0])?];
        if let Some(r) = t.residual {
            taps.push(patch.tap_model(model, r)?);
        }
        let out = patch.wire_node(&name, op, &taps)?;
        patch.shunt_outside(model, OutletId::new(t.last, 0), out[0])?;
        patch.apply(model)?;
        n += 1;
    }
    Ok(n)
}
