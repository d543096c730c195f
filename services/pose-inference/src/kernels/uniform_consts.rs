//! Rewrite pass: a binary op's constant operand whose values are all equal becomes a
//! one-element constant, so tract runs it as a by-scalar op.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::konst::Const;

/// A constant whose values are all equal, feeding only binary ops that it does not widen,
/// becomes a one-element constant of the same rank.
pub(super) fn scalarise_uniform_consts(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in 0..model.nodes().len() {
        let node = model.node(id);
        let Some(konst) = node.op_as::<Const>() else {
            continue;
        };
        let t = konst.val();
        if t.len() < 2 || t.datum_type() != f32::datum_type() || !t.is_plain() {
            continue;
        }
        let values = t.try_as_plain_ram()?.as_slice::<f32>()?;
        if values.iter().any(|v| v.to_bits() != values[0].to_bits()) {
            continue;
        }
        let outlet = OutletId::new(id, 0);
        let succs = model.outlet_successors(outlet);
        let all_narrow = !succs.is_empty()
            && !model.outputs.contains(&outlet)
            && succs.iter().all(|inlet| {
                let user = model.node(inlet.node);
                if user.op_as::<TypedBinOp>().is_none() || user.inputs.len() != 2 {
                    return false;
                }
                let other = user.inputs[1 - inlet.slot];
                if other == outlet {
                    return false;
                }
                match model.outlet_fact(other) {
                    Ok(f) => f.shape == user.outputs[0].fact.shape,
                    Err(_) => false,
                }
            });
        if !all_narrow {
            continue;
        }
        let shape: TVec<usize> = t.shape().iter().map(|_| 1).collect();
        let scalar = Arc::new(tensor0(values[0]).into_shape(&shape)?);
        let fact = TypedFact::try_from(&scalar)?;
        let node = model.node_mut(id);
        node.op = Box::new(Const::new(scalar)?);
        node.outputs[0].fact = fact;
        n += 1;
    }
    Ok(n)
}
