//! The whistle CKCNN, run with tract. Contract (`models/whistle/README.md`): input `spectrum`
//! f32 `[N, 513]` (N dynamic), output `probability` f32 `[N, 1]`, sigmoid applied.
//!
//! Two engines run it:
//! - [`crate::direct::DirectModel`], refsense's own runner of the graph (the channels of a frame
//!   as SIMD lanes), available when it can run the graph and agrees with tract to 1e-5 on a
//!   fixed set of frames at load;
//! - tract, one optimised plan per batch size built on first use (tract runs fixed shapes
//!   fastest).
//!
//! Which one runs is [`WhistleModel::engine`]: the direct runner wherever it is
//! the faster, as measured (`benches/inference.rs`, `scripts/nao-check.sh --cost`): on CPUs
//! without FMA (the NAO's Atom) always; with FMA tract (its AVX2/FMA kernels), the direct
//! engine loaded and checked beside it.
//! `REFSENSE_WHISTLE_ENGINE=tract|direct` forces one.
//!
//! The live path batches all channels of a frame in one call (N = channels).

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

/// Which engine runs the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engine {
    Direct,
    Tract,
}

impl Engine {
    pub fn name(self) -> &'static str {
        match self {
            Engine::Direct => "direct",
            Engine::Tract => "tract",
        }
    }
}

/// Chooses the engine: `auto` (default), `direct` (an error if it cannot run the model) or
/// `tract`.
pub const ENGINE_ENV: &str = "REFSENSE_WHISTLE_ENGINE";

/// Largest difference to tract the direct engine may show on the check frames.
pub const DIRECT_TOLERANCE: f32 = 1e-5;

/// Whether this CPU has fused multiply-add (tract's fast x86 and arm64 kernels use it; the
/// direct engine is built for the portable target and does not).
pub fn cpu_has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

pub struct WhistleModel {
    path: PathBuf,
    direct: Option<crate::direct::DirectModel>,
    /// Whether `direct` (when loaded) runs the model, or only stands by beside tract.
    direct_runs: bool,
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
            direct: None,
            direct_runs: false,
            typed,
            batch: n,
            plans: vec![None; MAX_BATCH + 1],
            input: Vec::with_capacity(MAX_BATCH * BINS),
        };
        m.plan(1)?;
        let wanted = std::env::var(ENGINE_ENV).unwrap_or_else(|_| "auto".into());
        match wanted.as_str() {
            "tract" => {}
            "auto" | "direct" => match m.checked_direct() {
                Ok(d) => {
                    // By measurement (2026-12-20, `benches/inference.rs`, one run): on an
                    // AVX2/FMA machine tract's FMA kernels beat the direct engine's SSE
                    // (shipped model, 4-channel batch: 0.067 vs 0.092 ms per frame; single
                    // frames 0.137 vs 0.343 ms), so with FMA the direct engine only stands
                    // by, checked; without FMA (the NAO) it runs everything.
                    m.direct_runs = wanted == "direct" || !cpu_has_fma();
                    m.direct = Some(d);
                }
                Err(e) if wanted == "direct" => return Err(e),
                Err(e) => tracing::warn!(
                    model = %m.path.display(),
                    error = format!("{e:#}"),
                    "running the whistle model with tract: the direct engine cannot"
                ),
            },
            other => bail!("{ENGINE_ENV}={other:?}: expected auto, direct or tract"),
        }
        Ok(m)
    }

    /// The direct engine for this model, if it runs the graph and agrees with tract on
    /// [`check_frames`].
    fn checked_direct(&mut self) -> anyhow::Result<crate::direct::DirectModel> {
        let mut d = crate::direct::DirectModel::load(&self.path, BINS)?;
        let frames = check_frames();
        let mut want = Vec::new();
        self.infer_tract(&frames, &mut want)?;
        let mut got = Vec::new();
        d.infer(&frames, &mut got);
        let worst = want
            .iter()
            .zip(&got)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        if got.len() != want.len() || got.iter().any(|v| !v.is_finite()) || worst > DIRECT_TOLERANCE
        {
            bail!(
                "{}: the direct engine differs from tract by {worst:e} (> {DIRECT_TOLERANCE:e}) on the check frames",
                self.path.display()
            );
        }
        Ok(d)
    }

    /// The engine [`WhistleModel::infer`] uses (for every batch size).
    pub fn engine(&self) -> Engine {
        if self.direct.is_some() && self.direct_runs {
            Engine::Direct
        } else {
            Engine::Tract
        }
    }

    /// Whether the direct engine is loaded (it runs the graph and agreed with tract).
    pub fn has_direct(&self) -> bool {
        self.direct.is_some()
    }

    /// [`WhistleModel::infer`] with the direct engine whatever the batch (tests, benches).
    pub fn infer_direct(
        &mut self,
        frames: &[[f32; BINS]],
        out: &mut Vec<f32>,
    ) -> anyhow::Result<()> {
        match &mut self.direct {
            Some(d) => {
                d.infer(frames, out);
                Ok(())
            }
            None => bail!("{}: no direct engine for this model", self.path.display()),
        }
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

    /// Whistle probability of every frame.
    pub fn infer(&mut self, frames: &[[f32; BINS]], out: &mut Vec<f32>) -> anyhow::Result<()> {
        match self.engine() {
            Engine::Direct => self.infer_direct(frames, out),
            Engine::Tract => self.infer_tract(frames, out),
        }
    }

    /// [`WhistleModel::infer`] with tract, in one call per up to [`MAX_BATCH`] frames.
    pub fn infer_tract(
        &mut self,
        frames: &[[f32; BINS]],
        out: &mut Vec<f32>,
    ) -> anyhow::Result<()> {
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

/// The frames both engines run at load: features in [0, 1] as `FEATURES.md` defines them
/// (silence, full scale, noise, a tone ridge over noise, a ramp).
pub fn check_frames() -> Vec<[f32; BINS]> {
    let mut rng = refsense_dsp::synth::Rng::new(0x2545_f491);
    let mut noise = move || rng.uniform();
    let mut frames = vec![[0.0; BINS], [1.0; BINS]];
    for level in [0.2f32, 0.5, 0.8] {
        frames.push(core::array::from_fn(|_| level * noise()));
    }
    for ridge in [70usize, 100, 140] {
        frames.push(core::array::from_fn(|i| {
            let d = (i as f32 - ridge as f32) / 2.0;
            (0.3 * noise() + 0.7 * (-d * d).exp()).min(1.0)
        }));
    }
    frames.push(core::array::from_fn(|i| i as f32 / (BINS - 1) as f32));
    frames
}
