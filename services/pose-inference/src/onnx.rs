//! Loading a fixed-shape ONNX model (checked at load by `refsense_onnx`) and optimising it with
//! refsense's kernels.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context as _;
use refsense_onnx::{Dim, Io};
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
    let (input_shape, output_shape) = (fixed(input.1), fixed(output.1));
    let typed = refsense_onnx::load_checked(
        path,
        Io::new(input.0, &input_shape),
        Io::new(output.0, &output_shape),
        contract,
    )?;
    let (optimized, replaced) =
        kernels::optimize(typed, kernels).with_context(|| format!("{name}: optimising"))?;
    let plan = optimized
        .into_runnable()
        .with_context(|| format!("{name}: optimising"))?;
    Ok((plan, replaced))
}

fn fixed(shape: &[usize]) -> Vec<Dim> {
    shape.iter().map(|&n| Dim::Fixed(n)).collect()
}
