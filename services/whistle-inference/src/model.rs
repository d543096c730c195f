//! The whistle CKCNN, run with tract. Contract (`models/whistle/README.md`): input `spectrum`
//! f32 `[N, 513]` (N dynamic), output `probability` f32 `[N, 1]`, sigmoid applied.
//!
//! One optimised plan per batch size is built on first use (tract runs fixed shapes fastest):
//! the live path batches all channels of a frame in one call (N = channels).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context as _, bail};
use refsense_dsp::BINS;
use refsense_onnx::{Dim, Io};
use tract_onnx::prelude::*;

/// Largest batch a plan is cached for (the spectrum's channel limit); larger batches are split.
pub const MAX_BATCH: usize = 8;

/// The expected I/O, spelled out in every load error.
pub const CONTRACT: &str =
    "input `spectrum` f32 [N, 513] (N dynamic) and output `probability` f32 [N, 1]";

pub struct WhistleModel {
    path: PathBuf,
    /// Typed model with the symbolic batch axis `N`.
    typed: TypedModel,
    batch: Symbol,
    plans: Vec<Option<Arc<TypedRunnableModel>>>,
    input: Vec<f32>,
}

impl core::fmt::Debug for WhistleModel {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("WhistleModel")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl WhistleModel {
    /// Loads and checks the model; builds the batch-1 plan right away, so a model that loads
    /// but cannot run fails here and not on the first whistle.
    pub fn load(path: impl AsRef<Path>) -> anyhow::Result<WhistleModel> {
        let path = path.as_ref().to_path_buf();
        let typed = refsense_onnx::load_checked(
            &path,
            Io::new(f32::datum_type(), &[Dim::Sym("N"), Dim::Fixed(BINS)]),
            Io::new(f32::datum_type(), &[Dim::Sym("N"), Dim::Fixed(1)]),
            CONTRACT,
        )?;
        let n = typed.sym("N");
        let mut m = WhistleModel {
            path,
            typed,
            batch: n,
            plans: vec![None; MAX_BATCH + 1],
            input: Vec::with_capacity(MAX_BATCH * BINS),
        };
        m.plan(1)?;
        Ok(m)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn plan(&mut self, batch: usize) -> anyhow::Result<Arc<TypedRunnableModel>> {
        if let Some(p) = &self.plans[batch] {
            return Ok(p.clone());
        }
        let subs = HashMap::from([(self.batch.clone(), TDim::Val(batch as i64))]);
        let plan = self
            .typed
            .set_symbols(&subs)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .with_context(|| format!("{}: optimising for batch {batch}", self.path.display()))?;
        self.plans[batch] = Some(plan.clone());
        Ok(plan)
    }

    /// Prepares the plan for a batch size ahead of time (e.g. the stream's channel count).
    pub fn warm_up(&mut self, batch: usize) -> anyhow::Result<()> {
        self.plan(batch.clamp(1, MAX_BATCH)).map(drop)
    }

    /// Whistle probability of every frame, in one call per up to [`MAX_BATCH`] frames.
    pub fn infer(&mut self, frames: &[[f32; BINS]], out: &mut Vec<f32>) -> anyhow::Result<()> {
        out.clear();
        for chunk in frames.chunks(MAX_BATCH) {
            let plan = self.plan(chunk.len())?;
            self.input.clear();
            for f in chunk {
                self.input.extend_from_slice(f);
            }
            let x = Tensor::from_shape(&[chunk.len(), BINS], &self.input)?;
            let y = plan.run(tvec!(x.into_tvalue()))?;
            let view = y[0].to_plain_array_view::<f32>()?;
            if view.len() != chunk.len() {
                bail!(
                    "{}: returned {} values for {} frames",
                    self.path.display(),
                    view.len(),
                    chunk.len()
                );
            }
            out.extend(view.iter().copied());
        }
        Ok(())
    }

    /// Probability of one frame (batch 1).
    pub fn infer_one(&mut self, frame: &[f32; BINS]) -> anyhow::Result<f32> {
        let mut out = Vec::with_capacity(1);
        self.infer(std::slice::from_ref(frame), &mut out)?;
        Ok(out[0])
    }
}
