//! Helpers for refsense's kernel ops: the output fact and the `eval` of a one-input f32 op.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

/// `output_facts` of a one-input f32 kernel op whose output shape follows from its input's.
pub(super) fn f32_output_fact(
    inputs: &[&TypedFact],
    op: &str,
    output_shape: impl FnOnce(&[usize]) -> TractResult<TVec<usize>>,
) -> TractResult<TVec<TypedFact>> {
    ensure!(
        inputs.len() == 1 && inputs[0].datum_type == f32::datum_type(),
        "{op} takes one f32 input, got {inputs:?}"
    );
    let shape = inputs[0]
        .shape
        .as_concrete()
        .with_context(|| format!("{op} needs a concrete input shape"))?;
    Ok(tvec!(f32::fact(output_shape(shape)?)))
}

/// `eval` of a one-input f32 kernel op: `run(input, input shape, output)` must write every
/// element of the output, which is allocated uninitialised.
pub(super) fn eval_f32(
    inputs: TVec<TValue>,
    output_shape: impl FnOnce(&[usize]) -> TractResult<TVec<usize>>,
    run: impl FnOnce(&[f32], &[usize], &mut [f32]) -> TractResult<()>,
) -> TractResult<TVec<TValue>> {
    let input = args_1!(inputs);
    let shape = output_shape(input.shape())?;
    // SAFETY: `run` writes every element before anything reads the tensor.
    let mut output = unsafe { Tensor::uninitialized::<f32>(&shape)? };
    run(
        input.try_as_plain_ram()?.as_slice::<f32>()?,
        input.shape(),
        output.try_as_plain_ram_mut()?.as_slice_mut::<f32>()?,
    )?;
    Ok(tvec!(output.into_tvalue()))
}
