//! Rewrite pass, on the optimised plan: an f32 `Add`, `Sub` or `Mul` that tract left on its
//! generic binary path (a plain `TypedBinOp`: no by-scalar or same-shape form applied) becomes
//! [`Broadcast`].

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::math::{Add, Mul, Sub};

use super::broadcast::{Arith, Broadcast};

pub(super) fn replace_broadcasts(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(bin) = node.op_as::<TypedBinOp>() else {
            continue;
        };
        let op = if bin.0.is::<Add>() {
            Arith::Add
        } else if bin.0.is::<Sub>() {
            Arith::Sub
        } else if bin.0.is::<Mul>() {
            Arith::Mul
        } else {
            continue;
        };
        if node.inputs.len() != 2 || node.outputs[0].fact.datum_type != f32::datum_type() {
            continue;
        }
        let facts = [
            model.outlet_fact(node.inputs[0])?,
            model.outlet_fact(node.inputs[1])?,
        ];
        if facts.iter().any(|f| f.datum_type != f32::datum_type()) {
            continue;
        }
        let (Some(a), Some(b)) = (facts[0].shape.as_concrete(), facts[1].shape.as_concrete())
        else {
            continue;
        };
        let Ok(op) = Broadcast::new(op, a, b) else {
            continue;
        };
        if node.outputs[0].fact.shape.as_concrete() != Some(&op.output_shape()[..]) {
            continue;
        }
        let inputs = node.inputs.clone();
        let patch = TypedModelPatch::replace_single_op(model, node, &inputs, op)?;
        patch.apply(model)?;
        n += 1;
    }
    Ok(n)
}
