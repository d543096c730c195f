//! refsense kernels in tract's optimised plan, where tract's generic ones are slow for
//! MoveNet (measured with `examples/movenet_profile.rs`):
//!
//! - every 3x3 depthwise conv, with the ReLU6 clamp that follows it fused in
//!   ([`depthwise::Depthwise3x3`]; tract runs the clamp as a separate pass over the tensor);
//! - the FPN's 2x bilinear `Resize` ([`resize::Bilinear2x`]);
//! - a binary op's constant operand whose values are all equal becomes a one-element constant,
//!   so tract runs it as a by-scalar op: MoveNet's input scaling `x * [1/127.5; 3]` went
//!   through tract's generic broadcasting path at 1 ms a frame.
//!
//! Everything else stays tract's. The replacement is a graph rewrite of the plan tract has
//! already optimised, so layouts are settled: each node is replaced only if its facts match
//! what the kernel computes, and left as it is otherwise. [`optimize`] returns what it replaced,
//! and the tests compare the whole plan against tract's own on real frames.

pub mod depthwise;
pub mod resize;

// One rewrite pass per file, the graph questions they share, and the kernel ops' helpers.
mod depthwise_pass;
mod graph;
mod op;
mod resize_pass;
mod uniform_consts;

use tract_onnx::prelude::*;

use depthwise_pass::{depthwise_convs, replace_depthwise};
use op::{eval_f32, f32_output_fact};
use resize_pass::replace_resizes;
use uniform_consts::scalarise_uniform_consts;

/// Which kernels a plan runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// tract's plan with refsense's kernels where they apply (the default).
    #[default]
    Refsense,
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
}

impl std::fmt::Display for Replaced {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} depthwise convs ({} with their clamp), {} resizes, {} uniform constants",
            self.depthwise, self.clamps, self.resizes, self.uniform_consts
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
    model.optimize()?;
    replaced.depthwise = replace_depthwise(&mut model, &convs, &mut replaced.clamps)?;
    replaced.resizes = replace_resizes(&mut model)?;
    Ok((model.into_compact()?, replaced))
}
