//! Rewrite pass: the FPN's 2x bilinear `Resize` becomes [`Bilinear2x`].

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::nn::{CoordTransformer, Interpolator, Resize};

use super::graph::f32_shapes;
use super::resize::Bilinear2x;

pub(super) fn replace_resizes(model: &mut TypedModel) -> TractResult<usize> {
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(resize) = node.op_as::<Resize>() else {
            continue;
        };
        if resize.interpolator != Interpolator::Linear
            || resize.coord_transformer != CoordTransformer::HalfPixel
        {
            continue;
        }
        let Some((i, o)) = f32_shapes(model, node) else {
            continue;
        };
        let r = i.len();
        let doubled = r >= 2
            && o.len() == r
            && i[..r - 2] == o[..r - 2]
            && o[r - 2] == 2 * i[r - 2]
            && o[r - 1] == 2 * i[r - 1];
        if !doubled {
            continue;
        }
        let patch = TypedModelPatch::replace_single_op(model, node, &node.inputs[..1], Bilinear2x)?;
        patch.apply(model)?;
        n += 1;
    }
    Ok(n)
}
