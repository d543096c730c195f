//! The gesture MLP (`models/gesture/gesture-mlp.onnx`), run with tract, and its decision rule.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use refsense_msgs::Gesture;
use tract_onnx::prelude::*;

use crate::features::N_FEATURES;
use crate::onnx::{Plan, load_fixed};

pub const CONTRACT: &str = "input `features` float32 [1, 20] and output `probabilities` float32 \
                            [1, 4] (ready, kick_in_left, kick_in_right, none)";

/// The model's class order (index -> gesture).
pub const CLASSES: [Gesture; 4] = [
    Gesture::Ready,
    Gesture::KickInLeft,
    Gesture::KickInRight,
    Gesture::None,
];
/// `ready` iff its probability reaches this (chosen on validation for precision >= 0.99).
pub const READY_THRESHOLD: f32 = 0.95;

/// Class probabilities in the model's order ([`CLASSES`]).
pub type Probabilities = [f32; 4];

pub struct GestureMlp {
    path: PathBuf,
    plan: Plan,
}

impl core::fmt::Debug for GestureMlp {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("GestureMlp")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl GestureMlp {
    pub fn load(path: impl AsRef<Path>) -> anyhow::Result<GestureMlp> {
        let path = path.as_ref().to_path_buf();
        let plan = load_fixed(
            &path,
            (f32::datum_type(), &[1, N_FEATURES]),
            (f32::datum_type(), &[1, 4]),
            CONTRACT,
        )?;
        Ok(GestureMlp { path, plan })
    }

    pub fn probabilities(&self, features: &[f32; N_FEATURES]) -> anyhow::Result<Probabilities> {
        let x = Tensor::from_shape(&[1, N_FEATURES], features)?;
        let out = self
            .plan
            .run(tvec!(x.into_tvalue()))
            .with_context(|| format!("{}: inference failed", self.path.display()))?;
        let view = out[0].to_plain_array_view::<f32>()?;
        let v: Vec<f32> = view.iter().copied().collect();
        if v.len() != 4 {
            bail!(
                "{}: returned {} values, expected 4",
                self.path.display(),
                v.len()
            );
        }
        Ok([v[0], v[1], v[2], v[3]])
    }
}

/// The per-frame decision: `ready` iff `p_ready >= 0.95` and the skeleton has the evidence
/// for it (see `Features::ready_evidence`), else the most probable of the other three.
/// Returns the class and its probability.
pub fn decide(p: &Probabilities, ready_evidence: bool) -> (Gesture, f32) {
    if ready_evidence && p[0] >= READY_THRESHOLD {
        return (Gesture::Ready, p[0]);
    }
    let mut best = 1;
    for i in 2..4 {
        if p[i] > p[best] {
            best = i;
        }
    }
    (CLASSES[best], p[best])
}

/// Model-order probabilities -> [`Gesture`] code order (none, ready, kick_in_left, kick_in_right),
/// the order of `KeypointSet::probabilities`.
pub fn in_code_order(p: &Probabilities) -> [f32; 4] {
    let mut out = [0.0; 4];
    for (i, g) in CLASSES.iter().enumerate() {
        out[*g as usize] = p[i];
    }
    out
}
