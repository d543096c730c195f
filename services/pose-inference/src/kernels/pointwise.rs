//! 1x1 convolution of CHW planes, f32: `y[o][p] = b[o] + sum_k w[o][k] x[k][p]`, with the
//! residual add and the ReLU6 clamp that follow it in the same pass.
//!
//! tract runs a 1x1 conv as a matrix product: a packing pass over the activations, then its
//! matmul kernels. On a CPU without FMA (the NAO's Atom) those are tract's generic kernels.
//! This kernel reads the activations where they lie (each input channel's plane is contiguous)
//! and keeps the sums of 4 output channels x 8 pixels in SSE registers over the whole `k` sum:
//! per input channel one load of the 4 weights, 4 broadcasts, 2 loads of pixels and 8 vector
//! multiplies and adds. Only [`super::Kernels::RefsenseAll`], or [`super::Kernels::Refsense`] on a
//! CPU without FMA, put it in the plan: where tract has FMA kernels they are faster.
//!
//! The SSE form and the portable form (every other target) add in the same order, so they give
//! the same bits (a test checks it).

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

/// Output channels per block: one SSE vector of weights.
const OC: usize = 4;
/// Pixels per block: two SSE vectors.
const PX: usize = 8;

/// A 1x1 conv with its weights, bias, residual add and clamp, as a tract op: input 0 is
/// `[in_channels, h, w]` (or with a leading 1), input 1 (when `residual`) a tensor of the
/// output's shape added after the bias.
#[derive(Debug, Clone, PartialEq)]
pub struct Pointwise {
    pub in_channels: usize,
    pub out_channels: usize,
    /// `[block of OC output channels][k][OC]`, the last block zero-padded.
    packed: Vec<f32>,
    /// `out_channels` values, zero-padded to whole blocks.
    bias: Vec<f32>,
    pub residual: bool,
    /// `max(lo)` then `min(hi)`, after the residual.
    pub clamp: Option<(f32, f32)>,
}

impl Eq for Pointwise {}

impl Pointwise {
    /// `weights` is `[out_channels][in_channels]`.
    pub fn new(
        in_channels: usize,
        out_channels: usize,
        weights: &[f32],
        bias: &[f32],
        residual: bool,
        clamp: Option<(f32, f32)>,
    ) -> TractResult<Pointwise> {
        let (k, o) = (in_channels, out_channels);
        ensure!(k > 0 && o > 0, "a 1x1 conv of {k} -> {o} channels");
        ensure!(
            weights.len() == o * k,
            "weights have {} values, want {o} x {k}",
            weights.len()
        );
        ensure!(bias.len() == o, "bias has {} values, want {o}", bias.len());
        let blocks = o.div_ceil(OC);
        let mut packed = vec![0.0; blocks * k * OC];
        for (oc, row) in weights.chunks_exact(k).enumerate() {
            for (kk, &w) in row.iter().enumerate() {
                packed[(oc / OC * k + kk) * OC + oc % OC] = w;
            }
        }
        let mut padded_bias = bias.to_vec();
        padded_bias.resize(blocks * OC, 0.0);
        Ok(Pointwise {
            in_channels,
            out_channels,
            packed,
            bias: padded_bias,
            residual,
            clamp,
        })
    }

    /// `x` `[k][pixels]`, `residual` `[o][pixels]` when the op has one, `y` `[o][pixels]`.
    pub fn run(&self, x: &[f32], residual: Option<&[f32]>, y: &mut [f32]) -> TractResult<()> {
        let (k, o) = (self.in_channels, self.out_channels);
        ensure!(
            x.len().is_multiple_of(k),
            "input of {} values for {k} channels",
            x.len()
        );
        let pixels = x.len() / k;
        ensure!(y.len() == o * pixels, "output of {} values", y.len());
        ensure!(
            residual.is_some() == self.residual && residual.is_none_or(|r| r.len() == y.len()),
            "residual input"
        );
        let a = Args {
            k,
            o,
            pixels,
            x,
            residual,
            clamp: self.clamp,
        };
        for block in 0..o.div_ceil(OC) {
            let w = &self.packed[block * k * OC..(block + 1) * k * OC];
            let b = &self.bias[block * OC..(block + 1) * OC];
            let mut p = 0;
            while p + PX <= pixels {
                let sums = block_sums(&a, w, p);
                a.store(block, b, p, &sums, PX, y);
                p += PX;
            }
            if p < pixels {
                let sums = tail_sums(&a, w, p);
                a.store(block, b, p, &sums, pixels - p, y);
            }
        }
        Ok(())
    }

    fn output_shape(&self, shape: &[usize]) -> TractResult<TVec<usize>> {
        let k = self.in_channels;
        match shape {
            [c, h, w] if *c == k => Ok(tvec!(self.out_channels, *h, *w)),
            [1, c, h, w] if *c == k => Ok(tvec!(1, self.out_channels, *h, *w)),
            _ => bail!(
                "RefsensePointwise {k} -> {}: input {shape:?}",
                self.out_channels
            ),
        }
    }
}

struct Args<'a> {
    k: usize,
    o: usize,
    pixels: usize,
    x: &'a [f32],
    residual: Option<&'a [f32]>,
    clamp: Option<(f32, f32)>,
}

impl Args<'_> {
    /// Writes `n` pixels from `p` of the block's output channels: sum + bias (+ residual),
    /// clamped.
    fn store(
        &self,
        block: usize,
        bias: &[f32],
        p: usize,
        sums: &[[f32; PX]; OC],
        n: usize,
        y: &mut [f32],
    ) {
        for (j, row) in sums.iter().enumerate() {
            let oc = block * OC + j;
            if oc >= self.o {
                break;
            }
            let at = oc * self.pixels + p;
            for (i, &s) in row.iter().take(n).enumerate() {
                let mut v = s + bias[j];
                if let Some(r) = self.residual {
                    v += r[at + i];
                }
                if let Some((lo, hi)) = self.clamp {
                    v = v.max(lo).min(hi);
                }
                y[at + i] = v;
            }
        }
    }
}

/// The sums of one block of 4 output channels x 8 pixels from `p`.
#[inline]
fn block_sums(a: &Args, w: &[f32], p: usize) -> [[f32; PX]; OC] {
    #[cfg(target_arch = "x86_64")]
    {
        sse::block_sums(a, w, p)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        block_sums_lanes(a, w, p, PX)
    }
}

/// The same for the last `pixels - p` (< 8) pixels, lane by lane.
fn tail_sums(a: &Args, w: &[f32], p: usize) -> [[f32; PX]; OC] {
    block_sums_lanes(a, w, p, a.pixels - p)
}

/// The definition (and the form of every target but x86-64): per input channel, every
/// output channel's sum gains `w * x`, in `k` order.
fn block_sums_lanes(a: &Args, w: &[f32], p: usize, n: usize) -> [[f32; PX]; OC] {
    let mut acc = [[0.0f32; PX]; OC];
    for kk in 0..a.k {
        let x = &a.x[kk * a.pixels + p..][..n];
        let wk = &w[kk * OC..(kk + 1) * OC];
        for (row, &wj) in acc.iter_mut().zip(wk) {
            for (s, &xi) in row.iter_mut().zip(x) {
                *s += wj * xi;
            }
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
mod sse {
    use core::arch::x86_64::*;

    use super::{Args, OC, PX};

    /// [`super::block_sums_lanes`] with the 8 sums in registers: the same multiplies and
    /// adds in the same order.
    pub(super) fn block_sums(a: &Args, w: &[f32], p: usize) -> [[f32; PX]; OC] {
        assert!(w.len() >= a.k * OC && (a.k - 1) * a.pixels + p + PX <= a.x.len());
        // SAFETY: SSE is baseline on x86-64; every load is within `w` and `a.x` (checked
        // above: the last input channel's 8 pixels from `p` end inside `x`).
        unsafe {
            let mut acc = [[_mm_setzero_ps(); 2]; OC];
            let (wp, xp) = (w.as_ptr(), a.x.as_ptr().add(p));
            for kk in 0..a.k {
                let w4 = _mm_loadu_ps(wp.add(kk * OC));
                let row = xp.add(kk * a.pixels);
                let (x0, x1) = (_mm_loadu_ps(row), _mm_loadu_ps(row.add(4)));
                let splat = [
                    _mm_shuffle_ps::<0x00>(w4, w4),
                    _mm_shuffle_ps::<0x55>(w4, w4),
                    _mm_shuffle_ps::<0xAA>(w4, w4),
                    _mm_shuffle_ps::<0xFF>(w4, w4),
                ];
                for (acc, wj) in acc.iter_mut().zip(splat) {
                    acc[0] = _mm_add_ps(acc[0], _mm_mul_ps(wj, x0));
                    acc[1] = _mm_add_ps(acc[1], _mm_mul_ps(wj, x1));
                }
            }
            let mut out = [[0.0f32; PX]; OC];
            for (o, a) in out.iter_mut().zip(acc) {
                _mm_storeu_ps(o.as_mut_ptr(), a[0]);
                _mm_storeu_ps(o.as_mut_ptr().add(4), a[1]);
            }
            out
        }
    }
}

impl Op for Pointwise {
    fn name(&self) -> StaticName {
        "RefsensePointwise".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "{} -> {} channels, residual {}, clamp {:?}",
            self.in_channels, self.out_channels, self.residual, self.clamp
        )])
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    op_as_typed_op!();
}

impl EvalOp for Pointwise {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        ensure!(
            inputs.len() == 1 + usize::from(self.residual),
            "RefsensePointwise takes {} inputs, got {}",
            1 + usize::from(self.residual),
            inputs.len()
        );
        let x = &inputs[0];
        let shape = self.output_shape(x.shape())?;
        // SAFETY: `run` writes every element before anything reads the tensor.
        let mut y = unsafe { Tensor::uninitialized::<f32>(&shape)? };
        let residual = match inputs.get(1) {
            Some(r) => {
                ensure!(
                    r.shape() == &*shape,
                    "residual {:?}, output {shape:?}",
                    r.shape()
                );
                Some(r.try_as_plain_ram()?.as_slice::<f32>()?)
            }
            None => None,
        };
        self.run(
            x.try_as_plain_ram()?.as_slice::<f32>()?,
            residual,
            y.try_as_plain_ram_mut()?.as_slice_mut::<f32>()?,
        )?;
        Ok(tvec!(y.into_tvalue()))
    }
}

impl TypedOp for Pointwise {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(
            inputs.len() == 1 + usize::from(self.residual)
                && inputs.iter().all(|f| f.datum_type == f32::datum_type()),
            "RefsensePointwise takes f32 inputs, got {inputs:?}"
        );
        let shape = inputs[0]
            .shape
            .as_concrete()
            .context("RefsensePointwise needs a concrete input shape")?;
        Ok(tvec!(f32::fact(self.output_shape(shape)?)))
    }

    as_op!();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: f32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed) * 0.613).sin() * 2.0)
            .collect()
    }

    /// The conv as written, in f64.
    fn naive(k: usize, o: usize, x: &[f32], w: &[f32], b: &[f32], r: Option<&[f32]>) -> Vec<f64> {
        let n = x.len() / k;
        let mut y = vec![0.0f64; o * n];
        for oc in 0..o {
            for p in 0..n {
                let mut s = f64::from(b[oc]);
                for kk in 0..k {
                    s += f64::from(w[oc * k + kk]) * f64::from(x[kk * n + p]);
                }
                y[oc * n + p] = s + r.map_or(0.0, |r| f64::from(r[oc * n + p]));
            }
        }
        y
    }

    #[test]
    fn equals_the_sum_as_written_over_many_shapes() {
        for (k, o, n) in [
            (1, 1, 1),
            (3, 5, 7),
            (16, 96, 64),
            (24, 144, 19),
            (96, 24, 8),
            (7, 9, 33),
        ] {
            for residual in [false, true] {
                for clamp in [None, Some((0.0, 6.0))] {
                    let (x, w, b) = (values(k * n, 1.0), values(o * k, 2.0), values(o, 3.0));
                    let r = residual.then(|| values(o * n, 4.0));
                    let op = Pointwise::new(k, o, &w, &b, residual, clamp).unwrap();
                    let mut y = vec![f32::NAN; o * n];
                    op.run(&x, r.as_deref(), &mut y).unwrap();
                    let want = naive(k, o, &x, &w, &b, r.as_deref());
                    for (i, (&got, &want)) in y.iter().zip(&want).enumerate() {
                        let want =
                            clamp.map_or(want, |(lo, hi)| want.max(lo.into()).min(hi.into()));
                        let tol = 1e-5 * (1.0 + want.abs()) * k as f64;
                        assert!(
                            (f64::from(got) - want).abs() <= tol,
                            "k {k} o {o} n {n} residual {residual} clamp {clamp:?} at {i}: {got} vs {want}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_sse_block_is_the_per_lane_sum_bit_for_bit() {
        for (k, n) in [(1, 8), (5, 8), (32, 24), (144, 40)] {
            let (x, w) = (values(k * n, 0.5), values(OC * k, 1.5));
            let a = Args {
                k,
                o: OC,
                pixels: n,
                x: &x,
                residual: None,
                clamp: None,
            };
            let op = Pointwise::new(k, OC, &w, &[0.0; OC], false, None).unwrap();
            for p in (0..=n - PX).step_by(PX) {
                assert_eq!(
                    block_sums(&a, &op.packed, p),
                    block_sums_lanes(&a, &op.packed, p, PX),
                    "k {k} n {n} p {p}"
                );
            }
        }
    }

    #[test]
    fn shapes_it_does_not_compute_are_refused() {
        assert!(Pointwise::new(0, 4, &[], &[0.0; 4], false, None).is_err());
        assert!(Pointwise::new(2, 2, &[0.0; 3], &[0.0; 2], false, None).is_err());
        let op = Pointwise::new(2, 3, &[0.0; 6], &[0.0; 3], false, None).unwrap();
        assert!(op.output_shape(&[3, 4, 4]).is_err());
        assert_eq!(&*op.output_shape(&[1, 2, 4, 5]).unwrap(), &[1, 3, 4, 5]);
        let mut y = vec![0.0; 5];
        assert!(op.run(&[0.0; 4], None, &mut y).is_err());
    }
}
