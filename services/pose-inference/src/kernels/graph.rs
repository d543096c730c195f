//! Questions the rewrite passes ask of the graph: a node's constant input, its f32 shapes, its
//! single consumer.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::konst::Const;

pub(super) fn const_of(model: &TypedModel, outlet: OutletId) -> Option<Arc<Tensor>> {
    model
        .node(outlet.node)
        .op_as::<Const>()
        .map(|k| k.val().clone())
}

/// The concrete shapes of `node`'s first input and first output, if that input is f32.
pub(super) fn f32_shapes<'m>(
    model: &'m TypedModel,
    node: &'m TypedNode,
) -> Option<(&'m [usize], &'m [usize])> {
    let input = model.outlet_fact(*node.inputs.first()?).ok()?;
    if input.datum_type != f32::datum_type() {
        return None;
    }
    Some((
        input.shape.as_concrete()?,
        node.outputs[0].fact.shape.as_concrete()?,
    ))
}

/// The single-element f32 constant at `outlet`, if it is one.
pub(super) fn scalar_const(model: &TypedModel, outlet: OutletId) -> Option<f32> {
    let t = const_of(model, outlet)?;
    if t.len() != 1 || t.datum_type() != f32::datum_type() {
        return None;
    }
    t.try_as_plain_ram()
        .ok()?
        .as_slice::<f32>()
        .ok()
        .map(|v| v[0])
}

/// The only consumer of `outlet`, reading it as its first input, if `outlet` is not a model
/// output.
pub(super) fn only_consumer(model: &TypedModel, outlet: OutletId) -> Option<&TypedNode> {
    let succs = model.outlet_successors(outlet);
    if succs.len() != 1 || succs[0].slot != 0 || model.outputs.contains(&outlet) {
        return None;
    }
    Some(model.node(succs[0].node))
}
