//! Loading an ONNX model with tract and checking its single input and output once, at load, so
//! a wrong model fails fast with an error that names the file and the expected I/O.
//!
//! Shapes mix fixed sizes and named symbolic axes (`[N, 513]`); the caller optimises the
//! returned typed model (per batch size, or with its own kernels).

use std::fmt;
use std::path::Path;

use tract_onnx::prelude::*;

/// One axis of an expected shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// A size fixed at load.
    Fixed(usize),
    /// A symbolic axis (e.g. the batch `N`); the output's axis of the same name must be the
    /// same symbol.
    Sym(&'static str),
}

/// An expected tensor: element type and shape.
#[derive(Debug, Clone, Copy)]
pub struct Io<'a> {
    pub dtype: DatumType,
    pub shape: &'a [Dim],
}

impl<'a> Io<'a> {
    pub fn new(dtype: DatumType, shape: &'a [Dim]) -> Io<'a> {
        Io { dtype, shape }
    }
}

/// `f32 [N, 513]`: the spelling used in every load error.
impl fmt::Display for Io<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} [", format!("{:?}", self.dtype).to_lowercase())?;
        for (i, d) in self.shape.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            match d {
                Dim::Fixed(n) => write!(f, "{n}")?,
                Dim::Sym(s) => f.write_str(s)?,
            }
        }
        f.write_str("]")
    }
}

/// Why a model was rejected at load. Every message starts with the file and ends with the
/// contract (what the caller expects, in words).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{path}: model file not found (expected an ONNX model with {contract})")]
    NotFound { path: String, contract: String },
    #[error("{path}: cannot load as ONNX (expected {contract})")]
    NotOnnx {
        path: String,
        contract: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("{path}: {inputs} inputs and {outputs} outputs, expected {contract}")]
    Arity {
        path: String,
        inputs: usize,
        outputs: usize,
        contract: String,
    },
    #[error("{path}: does not accept {input} ({declared}; expected {contract}): {detail}")]
    Input {
        path: String,
        input: String,
        declared: String,
        contract: String,
        detail: String,
    },
    #[error("{path}: output is {output} for input {input}, expected {contract}")]
    Output {
        path: String,
        output: String,
        input: String,
        contract: String,
    },
}

/// Loads `path`, fixes its input to `input`, and checks its output is `output` (symbolic axes
/// by name). `contract` describes the expected I/O in the errors.
pub fn load_checked(
    path: &Path,
    input: Io<'_>,
    output: Io<'_>,
    contract: &str,
) -> Result<TypedModel, LoadError> {
    let name = path.display().to_string();
    if !path.is_file() {
        return Err(LoadError::NotFound {
            path: name,
            contract: contract.into(),
        });
    }
    let model = tract_onnx::onnx()
        .model_for_path(path)
        .map_err(|e| LoadError::NotOnnx {
            path: name.clone(),
            contract: contract.into(),
            source: e.into(),
        })?;
    let (inputs, outputs) = (model.inputs.len(), model.outputs.len());
    if inputs != 1 || outputs != 1 {
        return Err(LoadError::Arity {
            path: name,
            inputs,
            outputs,
            contract: contract.into(),
        });
    }
    let fact =
        |f: TractResult<&InferenceFact>| f.map_or_else(|e| e.to_string(), |f| format!("{f:?}"));
    let declared = format!(
        "declared input {}, output {}",
        fact(model.input_fact(0)),
        fact(model.output_fact(0))
    );
    let dims = |shape: &[Dim]| -> Vec<TDim> {
        shape
            .iter()
            .map(|d| match d {
                Dim::Fixed(n) => TDim::Val(*n as i64),
                Dim::Sym(s) => TDim::Sym(model.sym(s)),
            })
            .collect()
    };
    let (want_in, want_out) = (dims(input.shape), dims(output.shape));
    let typed = model
        .with_input_fact(0, InferenceFact::dt_shape(input.dtype, want_in))
        .and_then(|m| m.into_typed())
        .map_err(|e| LoadError::Input {
            path: name.clone(),
            input: input.to_string(),
            declared,
            contract: contract.into(),
            detail: format!("{e:#}"),
        })?;
    let out = typed
        .output_fact(0)
        .cloned()
        .map_err(|e| LoadError::Output {
            path: name.clone(),
            output: e.to_string(),
            input: input.to_string(),
            contract: contract.into(),
        })?;
    let shape_ok = out.datum_type == output.dtype
        && out.rank() == want_out.len()
        && out.shape.iter().zip(&want_out).all(|(d, w)| d == w);
    if !shape_ok {
        return Err(LoadError::Output {
            path: name,
            output: format!("{out:?}"),
            input: input.to_string(),
            contract: contract.into(),
        });
    }
    Ok(typed)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONTRACT: &str = "input `x` f32 [N, 3] and output `y` f32 [N, 1]";
    const IN: Io<'static> = Io {
        dtype: DatumType::F32,
        shape: &[Dim::Sym("N"), Dim::Fixed(3)],
    };
    const OUT: Io<'static> = Io {
        dtype: DatumType::F32,
        shape: &[Dim::Sym("N"), Dim::Fixed(1)],
    };

    #[test]
    fn shapes_are_spelled_with_their_symbols() {
        assert_eq!(IN.to_string(), "f32 [N, 3]");
        let fixed = Io::new(DatumType::U8, &[Dim::Fixed(1), Dim::Fixed(192)]);
        assert_eq!(fixed.to_string(), "u8 [1, 192]");
    }

    #[test]
    fn a_missing_file_names_the_file_and_the_contract() {
        let e = load_checked(Path::new("/nonexistent/m.onnx"), IN, OUT, CONTRACT)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "/nonexistent/m.onnx: model file not found (expected an ONNX model with {CONTRACT})"
            )
        );
    }

    #[test]
    fn a_file_that_is_not_onnx_names_the_file_and_keeps_the_cause() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.onnx");
        std::fs::write(&junk, b"not a protobuf at all").unwrap();
        let e = load_checked(&junk, IN, OUT, CONTRACT).unwrap_err();
        assert!(matches!(e, LoadError::NotOnnx { .. }), "{e}");
        assert!(
            e.to_string().contains("junk.onnx: cannot load as ONNX"),
            "{e}"
        );
        assert!(std::error::Error::source(&e).is_some());
    }
}
