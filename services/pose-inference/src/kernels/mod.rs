//! refsense kernels in tract's optimised plan, where tract's generic ones are slow for
//! MoveNet (measured with `examples/movenet_profile.rs`):
//!
//! - every 3x3 depthwise conv, with the ReLU6 clamp that follows it fused in
//!   ([`depthwise::Depthwise3x3`]; tract runs the clamp as a separate pass over the tensor);
//! - the FPN's 2x bilinear `Resize` ([`resize::Bilinear2x`]);
//! - on a CPU without FMA (the NAO), every 1x1 conv over CHW planes with the bias, residual
//!   add and clamp that follow it, in 16-bit integers ([`pointwise::Pointwise`]: SSE2's
//!   `pmaddwd` does 8 multiply-adds an instruction; tract's generic f32 matrix kernels there
//!   need about one instruction per multiply-add). Reduced precision: keypoints move by
//!   hundredths of a pixel except at near-ties of two heatmap cells (`tests/kernels.rs`);
//!   `REFSENSE_POINTWISE=tract` keeps tract's f32 kernels;
//! - on a CPU without FMA, the first conv (3x3 over the image, group 1) too: as its input's
//!   3x3 patches ([`im2col::Im2col3x3`]) and a 1x1 conv of 27 channels in those integers,
//!   with the image's cast and scaling (`x * 0.00784302 - 1`) folded into its weights;
//! - a head read only at a few cells (MoveNet's regression and offset heads: a 3x3
//!   depthwise conv and two 1x1 convs over 48x48 cells, read by a `GatherNd` at 1 and 17)
//!   is computed at those cells only ([`head::GatheredHead`]);
//! - a clamped depthwise conv whose only consumer is one of those 1x1 convs writes that conv's
//!   16-bit input itself ([`pointwise::Pairs`]), scaled by the clamp's bound: no f32 plane,
//!   no search for its largest value, no conversion pass between them; so do the first
//!   conv's patches, from the image's integers;
//! - an f32 add, subtract or multiply of operands that broadcast against each other, which
//!   tract leaves on its generic path ([`broadcast::Broadcast`]: MoveNet's keypoint grid);
//! - a binary op's constant operand whose values are all equal becomes a one-element constant,
//!   so tract runs it as a by-scalar op: MoveNet's input scaling `x * [1/127.5; 3]` went
//!   through tract's generic broadcasting path at 1 ms a frame.
//!
//! Everything else stays tract's. The depthwise and resize replacements rewrite the plan tract
//! has already optimised, so layouts are settled; the 1x1 convs are replaced in the decluttered
//! model, before tract turns them into matrix products. Each node is replaced only if its facts
//! match what the kernel computes, and left as it is otherwise. [`optimize`] returns what it replaced,
//! and the tests compare the whole plan against tract's own on real frames.

pub mod broadcast;
pub mod depthwise;
pub mod head;
pub mod im2col;
pub mod pointwise;
pub mod resize;

// One rewrite pass per file, the graph questions they share, and the kernel ops' helpers.
mod broadcast_pass;
mod conv_pass;
mod depthwise_pass;
mod graph;
mod head_pass;
mod op;
mod pairs_pass;
mod pointwise_pass;
mod resize_pass;
mod uniform_consts;

use tract_onnx::prelude::*;

use broadcast_pass::replace_broadcasts;
use conv_pass::replace_convs;
use depthwise_pass::{depthwise_convs, replace_depthwise};
use head_pass::replace_heads;
use op::{eval_f32, f32_output_fact};
pub use pairs_pass::PAIRS_ENV;
use pairs_pass::fuse_pairs;
use pointwise_pass::replace_pointwise;
use resize_pass::replace_resizes;
use uniform_consts::scalarise_uniform_consts;

/// Which kernels a plan runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// tract's plan with refsense's kernels where they apply and pay: the 1x1 convs only on
    /// a CPU without FMA (the default).
    #[default]
    Refsense,
    /// Every refsense kernel, whatever the CPU (for tests and for measuring the NAO's path on
    /// another machine).
    RefsenseAll,
    /// tract's optimised plan as it is (for comparison).
    Tract,
}

/// What [`optimize`] replaced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Replaced {
    pub uniform_consts: usize,
    pub depthwise: usize,
    /// clamps fused into a depthwise conv
    pub clamps: usize,
    pub resizes: usize,
    /// 1x1 convs (with their bias, residual add and clamp)
    pub pointwise: usize,
    /// 3x3 convs of group 1 (with their clamp), as patches and a 1x1 conv
    pub convs: usize,
    /// of those, convs whose input's affine scaling (and cast from `i32`) went into them
    pub scaled_inputs: usize,
    /// heads computed only at the cells a `GatherNd` reads
    pub heads: usize,
    /// depthwise convs and patches writing their 1x1 conv's integer input
    pub pairs: usize,
    /// f32 binary ops of operands that broadcast, off tract's generic path
    pub broadcasts: usize,
}

impl std::fmt::Display for Replaced {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} depthwise convs ({} with their clamp), {} 1x1 convs, {} 3x3 convs as patches \
             ({} with their input's scaling), {} resizes, {} uniform constants, {} heads at \
             their gathered cells, {} depthwise convs and patches writing their 1x1 conv's \
             integers, {} broadcast binary ops",
            self.depthwise,
            self.clamps,
            self.pointwise,
            self.convs,
            self.scaled_inputs,
            self.resizes,
            self.uniform_consts,
            self.heads,
            self.pairs,
            self.broadcasts
        )
    }
}

/// Declutters and optimises `model` as `into_optimized` does, then (for [`Kernels::Refsense`])
/// puts refsense kernels in.
pub fn optimize(mut model: TypedModel, kernels: Kernels) -> TractResult<(TypedModel, Replaced)> {
    let mut replaced = Replaced::default();
    if kernels == Kernels::Tract {
        return Ok((model.into_optimized()?, replaced));
    }
    model.declutter()?;
    replaced.uniform_consts = scalarise_uniform_consts(&mut model)?;
    if replaced.uniform_consts > 0 {
        model.declutter()?;
    }
    let convs = depthwise_convs(&model)?;
    replaced.heads = replace_heads(&mut model, &convs)?;
    if pointwise_wanted(kernels)? {
        (replaced.convs, replaced.scaled_inputs) = replace_convs(&mut model)?;
        replaced.pointwise = replace_pointwise(&mut model)?;
    }
    model.optimize()?;
    replaced.depthwise = replace_depthwise(&mut model, &convs, &mut replaced.clamps)?;
    replaced.pairs = fuse_pairs(&mut model)?;
    replaced.resizes = replace_resizes(&mut model)?;
    replaced.broadcasts = replace_broadcasts(&mut model)?;
    Ok((model.into_compact()?, replaced))
}

/// Overrides where the 1x1 convs run: `auto` (the default: refsense's without FMA, tract's
/// with it, or refsense's with [`Kernels::RefsenseAll`]), `refsense` or `tract`. For measuring
/// both on one build (`scripts/nao-check.sh --cost`).
pub const POINTWISE_ENV: &str = "REFSENSE_POINTWISE";

fn pointwise_wanted(kernels: Kernels) -> TractResult<bool> {
    let wanted = std::env::var(POINTWISE_ENV).unwrap_or_else(|_| "auto".into());
    Ok(match wanted.as_str() {
        "auto" => kernels == Kernels::RefsenseAll || !has_fma(),
        "refsense" => true,
        "tract" => false,
        other => tract_onnx::tract_core::internal::bail!(
            "{POINTWISE_ENV}={other:?}: expected auto, refsense or tract"
        ),
    })
}

/// Whether tract's matrix kernels have FMA here (x86-64 with FMA, and arm64's NEON).
fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        true
    }
}
