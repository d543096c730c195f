//! Loading a fixed-shape ONNX model with tract, checking its I/O at load.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context as _, bail};
use tract_onnx::prelude::*;

use crate::kernels::{self, Kernels, Replaced};

/// An optimised, runnable plan for one fixed input shape.
pub type Plan = Arc<TypedRunnableModel>;

/// Loads `path`, fixes input 0 to `input` (`dtype`, `shape`), checks the output is `out_dtype`
/// with `out_shape`, and optimises it with refsense's kernels. `contract` describes the
/// expected I/O for errors.
pub fn load_fixed(
    path: &Path,
    input: (DatumType, &[usize]),
    output: (DatumType, &[usize]),
    contract: &str,
) -> anyhow::Result<Plan> {
    load_fixed_with(path, input, output, contract, Kernels::Refsense).map(|(plan, _)| plan)
}

/// [`load_fixed`] with a choice of kernels; also says which nodes got refsense's.
pub fn load_fixed_with(
    path: &Path,
    input: (DatumType, &[usize]),
    output: (DatumType, &[usize]),
    contract: &str,
    kernels: Kernels,
) -> anyhow::Result<(Plan, Replaced)> {
    let name = path.display();
    if !path.is_file() {
        bail!("{name}: model file not found (expected an ONNX model with {contract})");
    }
    let model = tract_onnx::onnx()
        .model_for_path(path)
        .with_context(|| format!("{name}: cannot load as ONNX (expected {contract})"))?;
    if model.inputs.len() != 1 || model.outputs.len() != 1 {
        bail!(
            "{name}: {} inputs and {} outputs, expected {contract}",
            model.inputs.len(),
            model.outputs.len()
        );
    }
    let declared = format!(
        "declared input {:?}, output {:?}",
        model.input_fact(0)?,
        model.output_fact(0)?
    );
    let typed = model
        .with_input_fact(0, InferenceFact::dt_shape(input.0, input.1))
        .and_then(|m| m.into_typed())
        .map_err(|e| {
            anyhow::anyhow!(
                "{name}: does not accept {:?} {:?} ({declared}; expected {contract}): {e:#}",
                input.0,
                input.1
            )
        })?;
    let out = typed.output_fact(0)?.clone();
    let shape_ok = out.datum_type == output.0
        && out.rank() == output.1.len()
        && out
            .shape
            .iter()
            .zip(output.1)
            .all(|(d, &n)| *d == TDim::Val(n as i64));
    if !shape_ok {
        bail!(
            "{name}: output is {out:?} for input {:?} {:?}, expected {contract}",
            input.0,
            input.1
        );
    }
    let (optimized, replaced) =
        kernels::optimize(typed, kernels).with_context(|| format!("{name}: optimising"))?;
    let plan = optimized
        .into_runnable()
        .with_context(|| format!("{name}: optimising"))?;
    Ok((plan, replaced))
}
