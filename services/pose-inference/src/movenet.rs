//! MoveNet SinglePose Lightning v4 (`models/movenet/`), run with tract.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use tract_onnx::prelude::*;

use crate::frame::{INPUT_BYTES, INPUT_SIDE};
use crate::kernels::{Kernels, Replaced};
use crate::onnx::{Plan, load_fixed_with};

/// The expected I/O, spelled out in every load error.
pub const CONTRACT: &str = "input `input:0` int32 [1, 192, 192, 3] (RGB 0..255) and output \
                            `Identity:0` float32 [1, 1, 17, 3] ((y, x, score) per COCO-17 joint)";

/// Raw MoveNet output: `(y, x, score)` per joint, y and x normalised to the 192x192 input.
pub type RawKeypoints = [[f32; 3]; 17];

pub struct MoveNet {
    path: PathBuf,
    plan: Plan,
    input: Tensor,
    replaced: Replaced,
}

impl core::fmt::Debug for MoveNet {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MoveNet")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl MoveNet {
    /// Loads, checks and optimises the model once, with refsense's kernels.
    pub fn load(path: impl AsRef<Path>) -> anyhow::Result<MoveNet> {
        MoveNet::load_with(path, Kernels::Refsense)
    }

    /// [`MoveNet::load`] with a choice of kernels (tract's own plan for comparison).
    pub fn load_with(path: impl AsRef<Path>, kernels: Kernels) -> anyhow::Result<MoveNet> {
        let path = path.as_ref().to_path_buf();
        let (plan, replaced) = load_fixed_with(
            &path,
            (i32::datum_type(), &[1, INPUT_SIDE, INPUT_SIDE, 3]),
            (f32::datum_type(), &[1, 1, 17, 3]),
            CONTRACT,
            kernels,
        )?;
        tracing::debug!("{}: refsense kernels for {replaced}", path.display());
        let input = Tensor::zero::<i32>(&[1, INPUT_SIDE, INPUT_SIDE, 3])?;
        Ok(MoveNet {
            path,
            plan,
            input,
            replaced,
        })
    }

    /// The nodes of tract's plan that run refsense's kernels.
    pub fn replaced(&self) -> Replaced {
        self.replaced
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Keypoints of one letterboxed RGB input (192 x 192 x 3 bytes).
    pub fn infer(&mut self, rgb: &[u8; INPUT_BYTES]) -> anyhow::Result<RawKeypoints> {
        // as a plain slice: the n-dimensional view's iterator cost ~17 instructions a value
        // on the NAO (1.9 M a frame)
        let mut ram = self.input.try_as_plain_ram_mut()?;
        let dst = ram.as_slice_mut::<i32>()?;
        anyhow::ensure!(
            dst.len() == rgb.len(),
            "MoveNet input of {} values",
            dst.len()
        );
        for (d, &s) in dst.iter_mut().zip(rgb.iter()) {
            *d = i32::from(s);
        }
        let out = self
            .plan
            .run(tvec!(self.input.clone().into_tvalue()))
            .with_context(|| format!("{}: inference failed", self.path.display()))?;
        let view = out[0].to_plain_array_view::<f32>()?;
        let v = view
            .as_slice()
            .map(<[f32]>::to_vec)
            .unwrap_or_else(|| view.iter().copied().collect());
        if v.len() != 51 {
            bail!(
                "{}: returned {} values, expected 51",
                self.path.display(),
                v.len()
            );
        }
        Ok(core::array::from_fn(|k| {
            [v[3 * k], v[3 * k + 1], v[3 * k + 2]]
        }))
    }
}
