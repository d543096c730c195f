//! Questions the rewrite passes ask of the graph: a node's constant input, its f32 shapes, its
//! single consumer, a 3x3 conv's facts.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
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

/// What both 3x3 conv passes read from a decluttered f32 `Conv`: dilation 1, equal strides of 1
/// or 2, batch 1, a constant kernel and bias.
pub(super) struct Conv3x3<'m> {
    pub conv: &'m Conv,
    pub in_shape: &'m [usize],
    pub out_shape: &'m [usize],
    pub input_hw: [usize; 2],
    pub output_hw: [usize; 2],
    pub stride: usize,
    pub pad_before: [usize; 2],
    /// 4-D f32, in `conv.kernel_fmt`
    kernel: Arc<Tensor>,
    /// One value per output channel (a single bias value broadcast).
    pub bias: Vec<f32>,
}

pub(super) fn conv3x3<'m>(model: &'m TypedModel, node: &'m TypedNode) -> Option<Conv3x3<'m>> {
    let conv = node.op_as::<Conv>()?;
    let spec = &conv.pool_spec;
    let (c, o) = (spec.input_channels, spec.output_channels);
    let strides = spec.strides();
    if conv.q_params.is_some()
        || *spec.kernel_shape != [3, 3]
        || spec.dilations().iter().any(|&d| d != 1)
        || strides.len() != 2
        || strides[0] != strides[1]
        || !(1..=2).contains(&strides[0])
        || node.inputs.len() != 3
        || conv.group == 0
    {
        return None;
    }
    let (in_shape, out_shape) = f32_shapes(model, node)?;
    let in_ds = spec.data_format.shape(in_shape.to_vec()).ok()?;
    let out_ds = spec.data_format.shape(out_shape.to_vec()).ok()?;
    if in_ds.n().is_some_and(|&n| n != 1) {
        return None;
    }
    let pair = |v: &[usize]| (v.len() == 2).then(|| [v[0], v[1]]);
    let (input_hw, output_hw) = (pair(in_ds.hw_dims())?, pair(out_ds.hw_dims())?);
    let padding = spec.computed_padding(&input_hw);
    let (kernel, bias) = (
        const_of(model, node.inputs[1])?,
        const_of(model, node.inputs[2])?,
    );
    if kernel.datum_type() != f32::datum_type()
        || kernel.len() != 9 * o * (c / conv.group)
        || kernel.rank() != 4
    {
        return None;
    }
    let bias = bias.cast_to::<f32>().ok()?;
    let bias = bias.try_as_plain_ram().ok()?.as_slice::<f32>().ok()?;
    let bias = match bias.len() {
        1 => vec![bias[0]; o],
        n if n == o => bias.to_vec(),
        _ => return None,
    };
    Some(Conv3x3 {
        conv,
        in_shape,
        out_shape,
        input_hw,
        output_hw,
        stride: strides[0],
        pad_before: [padding[0].pad_before, padding[1].pad_before],
        kernel,
        bias,
    })
}

impl Conv3x3<'_> {
    /// `n` weights, the `i`-th the kernel's at `at(i) = [output channel, input channel of its
    /// group, ky, kx]`, whatever the kernel's format.
    pub fn weights(&self, n: usize, at: impl Fn(usize) -> [usize; 4]) -> Option<Vec<f32>> {
        let k = self.kernel.to_plain_array_view::<f32>().ok()?;
        let k = k.into_dimensionality::<tract_ndarray::Ix4>().ok()?;
        let weights = (0..n).map(|i| {
            let [oc, ch, ky, kx] = at(i);
            match self.conv.kernel_fmt {
                KernelFormat::OIHW => k[[oc, ch, ky, kx]],
                KernelFormat::HWIO => k[[ky, kx, ch, oc]],
                KernelFormat::OHWI => k[[oc, ky, kx, ch]],
            }
        });
        Some(weights.collect())
    }
}
