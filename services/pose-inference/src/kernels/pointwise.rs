//! 1x1 convolution in 16-bit integers: `y[o][p] = b[o] + sum_k w[o][k] x[k][p]`, with the
//! residual add and the ReLU6 clamp that follow it in the same pass; the input as CHW planes or
//! channels last, the output as CHW planes or channels last.
//!
//! Why integers: a CPU without FMA (the NAO's Atom) needs a copy, a multiply and an add per 4
//! f32 multiply-adds, so tract's matrix kernels (and an SSE f32 kernel of refsense's, measured
//! in `docs/nao.md`) sit at about one instruction per multiply-add. SSE2's `pmaddwd` does 8
//! 16-bit multiply-adds into 4 32-bit sums in one instruction.
//!
//! The numbers:
//! - weights: per output channel, scaled to integers of at most that channel's level
//!   (<= 32767);
//! - activations: per call, the input tensor's largest magnitude `m` becomes `x_levels` (the
//!   layer's level, <= 32767), so one step is `m / x_levels`; rounded to nearest, ties to even;
//! - the levels are chosen when the op is built so that no 32-bit sum can overflow, whatever
//!   the input: `x_levels * sum_k |w_int[o][k]| <= i32::MAX` for every output channel, and
//!   `x_levels` and the weights' levels are balanced (`x_levels ~ sqrt(i32::MAX / max_o
//!   spread[o])`, `spread[o] = sum_k |w[o][k]| / max_k |w[o][k]|`), about 11-13 bits each on
//!   MoveNet;
//! - the output is `sum * (x step * w step[o]) + bias[o] (+ residual)`, clamped, in f32.
//!
//! A non-finite input makes the whole output NaN (as a NaN would spread through tract's f32
//! sums); an all-zero input gives the bias.
//!
//! Layout: the input's channels are taken in pairs and interleaved per pixel (`[pair][pixel]
//! [2]`, the pixels padded to whole blocks of 8, an odd last channel paired with zeros), so one
//! `pmaddwd` of a pixel vector and a broadcast weight pair adds two channels' products for 4
//! pixels. A block keeps 4 output channels x 8 pixels of 32-bit sums in registers over the
//! whole sum. The SSE2 forms (x86-64, where SSE2 is baseline) and the portable forms compute
//! the same integers and the same f32 operations in the same order, so they give the same bits
//! (tests check it).

use std::cell::RefCell;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

/// Output channels per block: one SSE vector of weight pairs.
const OC: usize = 4;
/// Pixels per block: two SSE vectors of 4 pixels' pairs.
const PX: usize = 8;
/// The largest integer either operand takes: symmetric, so `-32768` never occurs and
/// `pmaddwd`'s pair sum stays inside `i32`.
const LEVELS: i32 = i16::MAX as i32;

/// A 1x1 conv with its weights, bias, residual add and clamp, as a tract op: input 0 is
/// `[in_channels, h, w]` (or with a leading 1), input 1 (when `residual`) a tensor of the
/// output's shape added after the bias; or, if `input_channels_last`, input 0 is `[h, w,
/// in_channels]` (or with a leading 1). The output is `[out_channels, h, w]`, with a leading 1
/// if `batch_axis`, or `[1, h, w, out_channels]` if `channels_last` (MoveNet's heads).
#[derive(Debug, Clone, PartialEq)]
pub struct Pointwise {
    pub in_channels: usize,
    pub out_channels: usize,
    /// `[block of OC output channels][channel pair][OC]`: the pair's two weights as one
    /// `i32` (the even channel's in the low 16 bits), the last block and pair zero-padded.
    packed: Vec<i32>,
    /// The f32 value of one weight step, per output channel (zero-padded to whole blocks).
    w_step: Vec<f32>,
    /// `out_channels` values, zero-padded to whole blocks.
    bias: Vec<f32>,
    /// The integer the input's largest magnitude becomes.
    pub x_levels: i32,
    pub residual: bool,
    /// `max(lo)` then `min(hi)`, after the residual.
    pub clamp: Option<(f32, f32)>,
    /// The input is `[h, w, in_channels]` (MoveNet's first block).
    pub input_channels_last: bool,
    /// The output has a leading axis of 1.
    pub batch_axis: bool,
    /// The output is `[1, h, w, out_channels]`.
    pub channels_last: bool,
}

impl Eq for Pointwise {}

/// The largest `sum_k |w[k]| * x_levels` may be: every partial sum of a block stays inside i32.
const SUM_LIMIT: i64 = i32::MAX as i64;

/// One output channel's weights as integers of at most `levels`, and the f32 value of a step.
fn quantise_row(row: &[f32], levels: i32) -> (Vec<i32>, f32) {
    let m = row.iter().fold(0.0f32, |m, w| m.max(w.abs()));
    if m == 0.0 {
        return (vec![0; row.len()], 0.0);
    }
    let step = m / levels as f32;
    let q = row
        .iter()
        .map(|&w| ((w / step).round_ties_even() as i32).clamp(-levels, levels))
        .collect();
    (q, step)
}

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
        ensure!(
            weights.iter().chain(bias).all(|v| v.is_finite()),
            "a 1x1 conv with non-finite weights or bias"
        );
        // sum_k |w| / max_k |w| per output channel: the sum's growth over one weight's
        let spread = |row: &[f32]| {
            let m = row.iter().fold(0.0f32, |m, w| m.max(w.abs()));
            if m == 0.0 {
                0.0
            } else {
                row.iter().map(|w| f64::from(w.abs() / m)).sum::<f64>()
            }
        };
        let spreads: Vec<f64> = weights.chunks_exact(k).map(spread).collect();
        let worst = spreads.iter().copied().fold(1.0f64, f64::max);
        let x_levels = ((SUM_LIMIT as f64 / worst).sqrt() as i32).clamp(1, LEVELS);
        let (pairs, blocks) = (k.div_ceil(2), o.div_ceil(OC));
        let mut packed = vec![0i32; blocks * pairs * OC];
        let mut w_step = vec![0.0f32; blocks * OC];
        for (oc, row) in weights.chunks_exact(k).enumerate() {
            // the most levels whose rounded integers keep the sum in range: |round(v)| <=
            // |v| + 1/2, so the rounded sum is at most levels x spread + k/2
            let budget = SUM_LIMIT as f64 / f64::from(x_levels) - 0.5 * k as f64;
            let levels = ((budget / spreads[oc].max(1.0)) as i32).clamp(1, LEVELS);
            let (q, step) = quantise_row(row, levels);
            let sum: i64 = q.iter().map(|&v| i64::from(v.abs())).sum();
            ensure!(
                sum * i64::from(x_levels) <= SUM_LIMIT,
                "a 1x1 conv of {k} channels whose sums do not fit 32 bits"
            );
            w_step[oc] = step;
            for (pair, two) in q.chunks(2).enumerate() {
                let lo = two[0] as i16 as u16 as u32;
                let hi = two.get(1).map_or(0, |&v| v as i16 as u16 as u32);
                packed[(oc / OC * pairs + pair) * OC + oc % OC] = (lo | hi << 16) as i32;
            }
        }
        let mut padded_bias = bias.to_vec();
        padded_bias.resize(blocks * OC, 0.0);
        Ok(Pointwise {
            in_channels,
            out_channels,
            packed,
            w_step,
            bias: padded_bias,
            x_levels,
            residual,
            clamp,
            input_channels_last: false,
            batch_axis: false,
            channels_last: false,
        })
    }

    /// The same op with its input `[h, w, in_channels]` (`input_channels_last`), its output
    /// `[1, out_channels, h, w]` (`batch_axis`) or `[1, h, w, out_channels]` (`channels_last`,
    /// which implies the leading 1).
    pub fn with_layout(
        mut self,
        input_channels_last: bool,
        batch_axis: bool,
        channels_last: bool,
    ) -> Pointwise {
        self.input_channels_last = input_channels_last;
        self.batch_axis = batch_axis || channels_last;
        self.channels_last = channels_last;
        self
    }

    /// `x` `[k][pixels]`, `residual` `[o][pixels]` when the op has one, `y` `[o][pixels]`.
    pub fn run(&self, x: &[f32], residual: Option<&[f32]>, y: &mut [f32]) -> TractResult<()> {
        let (k, o) = (self.in_channels, self.out_channels);
        ensure!(
            x.len().is_multiple_of(k) && !x.is_empty(),
            "input of {} values for {k} channels",
            x.len()
        );
        let pixels = x.len() / k;
        ensure!(y.len() == o * pixels, "output of {} values", y.len());
        ensure!(
            residual.is_some() == self.residual && residual.is_none_or(|r| r.len() == y.len()),
            "residual input"
        );
        let Some(m) = max_magnitude(x) else {
            y.fill(f32::NAN);
            return Ok(());
        };
        // an all-zero input: every sum is 0 (any step would do)
        let (x_step, inv) = if m == 0.0 {
            (0.0, 0.0)
        } else {
            (m / self.x_levels as f32, self.x_levels as f32 / m)
        };
        SCRATCH.with_borrow_mut(|scratch| {
            let levels = self.x_levels as f32;
            let xi = Interleaved::fill(
                scratch,
                x,
                [k, pixels],
                inv,
                levels,
                self.input_channels_last,
            );
            let pairs = k.div_ceil(2);
            let out = Out {
                o,
                pixels,
                residual,
                clamp: self.clamp,
                channels_last: self.channels_last,
            };
            for block in 0..o.div_ceil(OC) {
                let w = &self.packed[block * pairs * OC..(block + 1) * pairs * OC];
                let scale: [f32; OC] =
                    std::array::from_fn(|j| x_step * self.w_step[block * OC + j]);
                let b = &self.bias[block * OC..(block + 1) * OC];
                for p in (0..pixels).step_by(PX) {
                    let sums = block_sums(&xi, w, p);
                    out.store(block, &scale, b, p, &sums, y);
                }
            }
        });
        Ok(())
    }

    /// The output's shape for an input of `shape`; an error for an input it does not take.
    pub(super) fn output_shape(&self, shape: &[usize]) -> TractResult<TVec<usize>> {
        let (k, o) = (self.in_channels, self.out_channels);
        let (h, w) = match (self.input_channels_last, shape) {
            (false, [c, h, w] | [1, c, h, w]) | (true, [h, w, c] | [1, h, w, c]) if *c == k => {
                (*h, *w)
            }
            _ => bail!("RefsensePointwise {k} -> {o}: input {shape:?}"),
        };
        Ok(match (self.batch_axis, self.channels_last) {
            (_, true) => tvec!(1, h, w, o),
            (true, false) => tvec!(1, o, h, w),
            (false, false) => tvec!(o, h, w),
        })
    }
}

thread_local! {
    /// The interleaved integer input of the last call, reused (MoveNet's largest is 1.8 MB).
    static SCRATCH: RefCell<Vec<Pair16>> = const { RefCell::new(Vec::new()) };
}

/// 4 pixels' two channels, `[pixel][2]`: one SSE vector, aligned for the aligned loads.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(16))]
struct Pair16([i16; 8]);

/// The input as integers, `[pair][pixel (padded to whole blocks)][2]`.
struct Interleaved<'a> {
    data: &'a [Pair16],
    /// `Pair16`s per channel pair: the padded pixels / 4.
    stride: usize,
}

impl<'a> Interleaved<'a> {
    /// `x` as `[k][pixels]`, or `[pixels][k]` if `channels_last` (a pixel's two channels of
    /// a pair are neighbours then, so each pair is one 32-bit value to put in its row).
    fn fill(
        scratch: &'a mut Vec<Pair16>,
        x: &[f32],
        [k, pixels]: [usize; 2],
        inv: f32,
        levels: f32,
        channels_last: bool,
    ) -> Interleaved<'a> {
        let stride = pixels.div_ceil(PX) * PX / 4;
        let pairs = k.div_ceil(2);
        scratch.clear();
        scratch.resize(pairs * stride, Pair16::default());
        if channels_last {
            for (p, values) in x.chunks_exact(k).enumerate() {
                #[cfg(target_arch = "x86_64")]
                let done = sse::pixel_pairs(values, inv, levels, scratch, p, stride);
                #[cfg(not(target_arch = "x86_64"))]
                let done = 0;
                pixel_pairs_lanes(values, done, inv, levels, scratch, p, stride);
            }
        } else {
            for pair in 0..pairs {
                let even = &x[2 * pair * pixels..][..pixels];
                let odd = (2 * pair + 1 < k).then(|| &x[(2 * pair + 1) * pixels..][..pixels]);
                let dst = &mut scratch[pair * stride..(pair + 1) * stride];
                interleave(even, odd, inv, levels, dst);
            }
        }
        Interleaved {
            data: scratch,
            stride,
        }
    }
}

/// One pixel's channels (`values`, `[k]`) from pair `from` on, into their rows of the
/// interleaved input at pixel `p`, one value at a time.
fn pixel_pairs_lanes(
    values: &[f32],
    from: usize,
    inv: f32,
    levels: f32,
    scratch: &mut [Pair16],
    p: usize,
    stride: usize,
) {
    for (pair, two) in values.chunks(2).enumerate().skip(from) {
        let lanes = &mut scratch[pair * stride + p / 4].0[2 * (p % 4)..][..2];
        lanes[0] = to_level(two[0], inv, levels);
        lanes[1] = two.get(1).map_or(0, |&v| to_level(v, inv, levels));
    }
}

/// The integer an input value becomes: scaled, clamped to `levels`, rounded to nearest
/// (ties to even, as SSE's conversion does).
#[inline]
fn to_level(v: f32, inv: f32, levels: f32) -> i16 {
    (v * inv).clamp(-levels, levels).round_ties_even() as i16
}

/// Two channels' planes into `[pixel][2]` integers; pixels past the planes stay 0.
fn interleave(even: &[f32], odd: Option<&[f32]>, inv: f32, levels: f32, dst: &mut [Pair16]) {
    #[cfg(target_arch = "x86_64")]
    let done = sse::interleave_blocks(even, odd, inv, levels, dst);
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    interleave_lanes(even, odd, inv, levels, dst, done..even.len());
}

/// [`interleave`] one pixel at a time, for `pixels`.
fn interleave_lanes(
    even: &[f32],
    odd: Option<&[f32]>,
    inv: f32,
    levels: f32,
    dst: &mut [Pair16],
    pixels: std::ops::Range<usize>,
) {
    for p in pixels {
        let lanes = &mut dst[p / 4].0[2 * (p % 4)..][..2];
        lanes[0] = to_level(even[p], inv, levels);
        lanes[1] = odd.map_or(0, |o| to_level(o[p], inv, levels));
    }
}

/// The largest `|x|`, or `None` if any value is not finite.
fn max_magnitude(x: &[f32]) -> Option<f32> {
    #[cfg(target_arch = "x86_64")]
    {
        sse::max_magnitude(x)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        max_magnitude_lanes(x)
    }
}

/// [`max_magnitude`] one value at a time.
fn max_magnitude_lanes(x: &[f32]) -> Option<f32> {
    let mut m = 0.0f32;
    for v in x {
        if !v.is_finite() {
            return None;
        }
        m = m.max(v.abs());
    }
    Some(m)
}

/// Where a block's sums go.
struct Out<'a> {
    o: usize,
    pixels: usize,
    residual: Option<&'a [f32]>,
    clamp: Option<(f32, f32)>,
    /// `[pixel][o]` instead of `[o][pixel]`.
    channels_last: bool,
}

impl Out<'_> {
    /// Writes the block's output channels for the pixels from `p` (up to 8, fewer at the end):
    /// sum x step + bias (+ residual), clamped.
    #[inline]
    fn store(
        &self,
        block: usize,
        scale: &[f32; OC],
        bias: &[f32],
        p: usize,
        sums: &[[i32; PX]; OC],
        y: &mut [f32],
    ) {
        #[cfg(target_arch = "x86_64")]
        if p + PX <= self.pixels && (block + 1) * OC <= self.o && !self.channels_last {
            return sse::store(self, scale, bias, block * OC, p, sums, y);
        }
        self.store_lanes(block, scale, bias, p, sums, y);
    }

    /// [`Out::store`] one value at a time.
    fn store_lanes(
        &self,
        block: usize,
        scale: &[f32; OC],
        bias: &[f32],
        p: usize,
        sums: &[[i32; PX]; OC],
        y: &mut [f32],
    ) {
        let n = PX.min(self.pixels - p);
        for (j, row) in sums.iter().enumerate() {
            let oc = block * OC + j;
            if oc >= self.o {
                break;
            }
            for (i, &s) in row.iter().take(n).enumerate() {
                let at = if self.channels_last {
                    (p + i) * self.o + oc
                } else {
                    oc * self.pixels + p + i
                };
                let mut r = s as f32 * scale[j] + bias[j];
                if let Some(res) = self.residual {
                    r += res[at];
                }
                if let Some((lo, hi)) = self.clamp {
                    r = r.max(lo).min(hi);
                }
                y[at] = r;
            }
        }
    }
}

/// The sums of one block of 4 output channels x 8 pixels from `p` (a multiple of 8).
#[inline]
fn block_sums(x: &Interleaved, w: &[i32], p: usize) -> [[i32; PX]; OC] {
    #[cfg(target_arch = "x86_64")]
    {
        sse::block_sums(x, w, p)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        block_sums_lanes(x, w, p)
    }
}

/// The definition (and the form of every target but x86-64): per channel pair, every output
/// channel's sum gains both products (what `pmaddwd` adds), in pair order.
#[cfg(any(test, not(target_arch = "x86_64")))]
fn block_sums_lanes(x: &Interleaved, w: &[i32], p: usize) -> [[i32; PX]; OC] {
    let mut acc = [[0i32; PX]; OC];
    for (pair, wp) in w.chunks_exact(OC).enumerate() {
        let row = &x.data[pair * x.stride + p / 4..][..PX / 4];
        for (sums, &two) in acc.iter_mut().zip(wp) {
            let (w0, w1) = (i32::from(two as i16), i32::from((two >> 16) as i16));
            for (i, s) in sums.iter_mut().enumerate() {
                let lanes = &row[i / 4].0[2 * (i % 4)..][..2];
                *s = s.wrapping_add(w0 * i32::from(lanes[0]) + w1 * i32::from(lanes[1]));
            }
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
mod sse {
    use core::arch::x86_64::*;

    use super::{Interleaved, OC, Out, PX, Pair16};

    /// [`super::block_sums_lanes`] with the 8 sums in registers: `pmaddwd` gives each pair's
    /// two products summed, as the lane form adds them.
    pub(super) fn block_sums(x: &Interleaved, w: &[i32], p: usize) -> [[i32; PX]; OC] {
        let pairs = w.len() / OC;
        assert!(pairs > 0 && (pairs - 1) * x.stride + p / 4 + PX / 4 <= x.data.len());
        // SAFETY: SSE2 is baseline on x86-64; every load is inside `w` and `x.data` (checked
        // above: the last pair's two vectors from `p` end inside the data), and `Pair16` is
        // 16-byte aligned, as the aligned loads need.
        unsafe {
            let mut acc = [[_mm_setzero_si128(); 2]; OC];
            // one pair's weights and 8 pixels, then the next pair's (the pointers step past
            // the data after the last pair, never read there)
            let (mut wp, mut row) = (w.as_ptr(), x.data.as_ptr().add(p / 4));
            for _ in 0..pairs {
                let w4 = _mm_loadu_si128(wp.cast());
                let (x0, x1) = (
                    _mm_load_si128(row.cast()),
                    _mm_load_si128(row.add(1).cast()),
                );
                let splat = [
                    _mm_shuffle_epi32::<0x00>(w4),
                    _mm_shuffle_epi32::<0x55>(w4),
                    _mm_shuffle_epi32::<0xAA>(w4),
                    _mm_shuffle_epi32::<0xFF>(w4),
                ];
                for (acc, wj) in acc.iter_mut().zip(splat) {
                    acc[0] = _mm_add_epi32(acc[0], _mm_madd_epi16(wj, x0));
                    acc[1] = _mm_add_epi32(acc[1], _mm_madd_epi16(wj, x1));
                }
                wp = wp.wrapping_add(OC);
                row = row.wrapping_add(x.stride);
            }
            let mut out = [[0i32; PX]; OC];
            for (o, a) in out.iter_mut().zip(acc) {
                _mm_storeu_si128(o.as_mut_ptr().cast(), a[0]);
                _mm_storeu_si128(o.as_mut_ptr().add(4).cast(), a[1]);
            }
            out
        }
    }

    /// [`super::interleave_lanes`] 8 pixels at a time; returns the pixels done (the rest is
    /// the lane form's). Clamped, then converted with the default rounding (to nearest, ties
    /// to even): the lane form's [`super::to_level`].
    pub(super) fn interleave_blocks(
        even: &[f32],
        odd: Option<&[f32]>,
        inv: f32,
        levels: f32,
        dst: &mut [Pair16],
    ) -> usize {
        let n = even.len() / PX * PX;
        assert!(odd.is_none_or(|o| o.len() == even.len()) && dst.len() * 4 >= n);
        // SAFETY: SSE2 is baseline on x86-64; the loads read `even`/`odd` below `n`, the
        // stores write `dst` below `n / 4` (checked above), aligned as `Pair16` is.
        unsafe {
            let (vinv, hi) = (_mm_set1_ps(inv), _mm_set1_ps(levels));
            let lo = _mm_set1_ps(-levels);
            let level = |p: *const f32| {
                let v = _mm_mul_ps(_mm_loadu_ps(p), vinv);
                _mm_cvtps_epi32(_mm_min_ps(_mm_max_ps(v, lo), hi))
            };
            let out = dst.as_mut_ptr().cast::<__m128i>();
            for p in (0..n).step_by(PX) {
                let e =
                    _mm_packs_epi32(level(even.as_ptr().add(p)), level(even.as_ptr().add(p + 4)));
                let o = match odd {
                    Some(odd) => {
                        _mm_packs_epi32(level(odd.as_ptr().add(p)), level(odd.as_ptr().add(p + 4)))
                    }
                    None => _mm_setzero_si128(),
                };
                _mm_store_si128(out.add(p / 4), _mm_unpacklo_epi16(e, o));
                _mm_store_si128(out.add(p / 4 + 1), _mm_unpackhi_epi16(e, o));
            }
        }
        n
    }

    /// [`super::pixel_pairs_lanes`] 4 pairs (8 channels) at a time; returns the pairs done.
    pub(super) fn pixel_pairs(
        values: &[f32],
        inv: f32,
        levels: f32,
        scratch: &mut [Pair16],
        p: usize,
        stride: usize,
    ) -> usize {
        let blocks = values.len() / 8;
        assert!(blocks == 0 || (4 * blocks - 1) * stride + p / 4 < scratch.len());
        // SAFETY: SSE2 is baseline on x86-64; the loads read `values` below `8 * blocks`, the
        // stores write pair rows below `4 * blocks` at pixel `p` (checked above), as `i32`
        // without alignment.
        unsafe {
            let (vinv, hi, lo) = (_mm_set1_ps(inv), _mm_set1_ps(levels), _mm_set1_ps(-levels));
            let level = |at: *const f32| {
                let v = _mm_mul_ps(_mm_loadu_ps(at), vinv);
                _mm_cvtps_epi32(_mm_min_ps(_mm_max_ps(v, lo), hi))
            };
            let base = scratch.as_mut_ptr();
            for b in 0..blocks {
                let at = values.as_ptr().add(8 * b);
                // 4 pairs, each one i32 (the even channel in the low half)
                let four = _mm_packs_epi32(level(at), level(at.add(4)));
                let lanes = [
                    _mm_cvtsi128_si32(four),
                    _mm_cvtsi128_si32(_mm_shuffle_epi32::<0x55>(four)),
                    _mm_cvtsi128_si32(_mm_shuffle_epi32::<0xAA>(four)),
                    _mm_cvtsi128_si32(_mm_shuffle_epi32::<0xFF>(four)),
                ];
                for (j, v) in lanes.into_iter().enumerate() {
                    let row = base.add((4 * b + j) * stride + p / 4);
                    let dst = (*row).0.as_mut_ptr().add(2 * (p % 4)).cast::<i32>();
                    dst.write_unaligned(v);
                }
            }
        }
        4 * blocks
    }

    /// [`super::Out::store_lanes`] for 4 whole channels x 8 pixels, 4 values at a time: the
    /// same conversion, multiply, adds and clamp.
    pub(super) fn store(
        out: &Out,
        scale: &[f32; OC],
        bias: &[f32],
        first: usize,
        p: usize,
        sums: &[[i32; PX]; OC],
        y: &mut [f32],
    ) {
        assert!(first + OC <= out.o && p + PX <= out.pixels && y.len() == out.o * out.pixels);
        assert!(bias.len() >= OC && out.residual.is_none_or(|r| r.len() == y.len()));
        // SAFETY: SSE2 is baseline on x86-64; the stores (and residual loads) are at
        // `(first + j) * pixels + p + 8` at most, inside `y` (checked above).
        unsafe {
            for (j, row) in sums.iter().enumerate() {
                let at = (first + j) * out.pixels + p;
                let (s, b) = (_mm_set1_ps(scale[j]), _mm_set1_ps(bias[j]));
                for half in 0..2 {
                    let i = at + 4 * half;
                    let v = _mm_loadu_si128(row.as_ptr().add(4 * half).cast());
                    let mut r = _mm_add_ps(_mm_mul_ps(_mm_cvtepi32_ps(v), s), b);
                    if let Some(res) = out.residual {
                        r = _mm_add_ps(r, _mm_loadu_ps(res.as_ptr().add(i)));
                    }
                    if let Some((lo, hi)) = out.clamp {
                        r = _mm_min_ps(_mm_max_ps(r, _mm_set1_ps(lo)), _mm_set1_ps(hi));
                    }
                    _mm_storeu_ps(y.as_mut_ptr().add(i), r);
                }
            }
        }
    }

    /// [`super::max_magnitude_lanes`] 4 values at a time: `x * 0` is 0 for every finite value
    /// and NaN otherwise, so its sum says whether all were finite.
    pub(super) fn max_magnitude(x: &[f32]) -> Option<f32> {
        let n = x.len() / 4 * 4;
        // SAFETY: SSE2 is baseline on x86-64; the loads read `x` below `n`.
        let (m, finite) = unsafe {
            let abs = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
            let (mut m, mut z) = (_mm_setzero_ps(), _mm_setzero_ps());
            for p in (0..n).step_by(4) {
                let v = _mm_loadu_ps(x.as_ptr().add(p));
                m = _mm_max_ps(m, _mm_and_ps(v, abs));
                z = _mm_add_ps(z, _mm_mul_ps(v, _mm_setzero_ps()));
            }
            let mut lanes = [0.0f32; 4];
            _mm_storeu_ps(lanes.as_mut_ptr(), m);
            let mut zs = [0.0f32; 4];
            _mm_storeu_ps(zs.as_mut_ptr(), z);
            (
                lanes.iter().fold(0.0f32, |a, &b| a.max(b)),
                zs.iter().all(|z| *z == 0.0),
            )
        };
        let rest = super::max_magnitude_lanes(&x[n..])?;
        finite.then_some(m.max(rest))
    }
}

impl Op for Pointwise {
    fn name(&self) -> StaticName {
        "RefsensePointwise".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "{} -> {} channels{}{}, int16 (input to {} levels), residual {}, clamp {:?}",
            self.in_channels,
            self.out_channels,
            if self.input_channels_last {
                " (input channels last)"
            } else {
                ""
            },
            if self.channels_last {
                " (output channels last)"
            } else {
                ""
            },
            self.x_levels,
            self.residual,
            self.clamp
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

    /// The conv as written, in f64, before the clamp.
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

    /// The most the integer form may differ from the exact sum at output channel `oc`: half
    /// a step of every weight times the largest input, plus half an input step times every
    /// weight (and f32 rounding of the result).
    fn bound(op: &Pointwise, k: usize, w: &[f32], x: &[f32], oc: usize, want: f64) -> f64 {
        let m = x.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
        let x_step = m / f64::from(op.x_levels);
        let w_sum: f64 = w[oc * k..(oc + 1) * k]
            .iter()
            .map(|v| f64::from(v.abs()))
            .sum();
        let w_step = f64::from(op.w_step[oc]);
        0.5 * (k as f64 * w_step * m + w_sum * x_step) * 1.01 + 1e-6 * (1.0 + want.abs())
    }

    #[test]
    fn is_the_sum_as_written_within_the_rounding_of_its_integers() {
        for (k, o, n) in [
            (1, 1, 1),
            (3, 5, 7),
            (16, 96, 64),
            (24, 144, 19),
            (96, 24, 8),
            (7, 9, 33),
            (960, 8, 36),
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
                        let tol = bound(&op, k, &w, &x, i / n, want);
                        let want =
                            clamp.map_or(want, |(lo, hi)| want.max(lo.into()).min(hi.into()));
                        assert!(
                            (f64::from(got) - want).abs() <= tol,
                            "k {k} o {o} n {n} residual {residual} clamp {clamp:?} at {i}: \
                             {got} vs {want} (tolerance {tol:.2e})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn no_sum_overflows_even_at_the_largest_inputs_of_the_worst_signs() {
        // every weight of one sign at full scale and every input at the largest magnitude
        // with the weights' signs: the sum is the largest the levels allow
        for k in [1, 2, 17, 960, 4000] {
            let w: Vec<f32> = (0..k)
                .map(|i| if i % 3 == 0 { -1.5 } else { 1.5 })
                .collect();
            let x: Vec<f32> = w.iter().map(|v| v.signum() * 3.0).collect();
            let op = Pointwise::new(k, 1, &w, &[0.0], false, None).unwrap();
            let mut y = [0.0f32];
            op.run(&x, None, &mut y).unwrap();
            let want = 4.5 * k as f64;
            let tol = bound(&op, k, &w, &x, 0, want);
            assert!(
                (f64::from(y[0]) - want).abs() <= tol,
                "k {k}: {} vs {want}",
                y[0]
            );
            let q = op.packed.iter().map(|&two| {
                i64::from((two as i16).unsigned_abs())
                    + i64::from(((two >> 16) as i16).unsigned_abs())
            });
            assert!(
                q.sum::<i64>() * i64::from(op.x_levels) <= SUM_LIMIT,
                "k {k}"
            );
        }
    }

    #[test]
    fn a_non_finite_input_gives_nan_and_zeros_give_the_bias() {
        let op = Pointwise::new(2, 2, &[1.0, 2.0, 3.0, 4.0], &[0.5, -0.5], false, None).unwrap();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for at in [0, 5, 9] {
                let mut x = vec![1.0f32; 20];
                x[at] = bad;
                let mut y = vec![0.0f32; 20];
                op.run(&x, None, &mut y).unwrap();
                assert!(y.iter().all(|v| v.is_nan()), "{bad} at {at}: {y:?}");
            }
        }
        let mut y = vec![9.0f32; 20];
        op.run(&[0.0; 20], None, &mut y).unwrap();
        assert_eq!(&y[..10], &[0.5; 10]);
        assert_eq!(&y[10..], &[-0.5; 10]);
    }

    #[test]
    fn the_sse_forms_are_the_lane_forms_bit_for_bit() {
        for (k, n) in [(1, 8), (5, 8), (32, 24), (144, 40), (7, 13), (19, 9)] {
            let (x, w) = (values(k * n, 0.5), values(OC * k, 1.5));
            let op = Pointwise::new(k, OC, &w, &[0.0; OC], false, None).unwrap();
            let m = max_magnitude(&x).unwrap();
            assert_eq!(Some(m), max_magnitude_lanes(&x));
            let (inv, levels) = (op.x_levels as f32 / m, op.x_levels as f32);
            let mut fast = Vec::new();
            let xi = Interleaved::fill(&mut fast, &x, [k, n], inv, levels, false);
            let mut slow = vec![Pair16::default(); xi.data.len()];
            for pair in 0..k.div_ceil(2) {
                let even = &x[2 * pair * n..][..n];
                let odd = (2 * pair + 1 < k).then(|| &x[(2 * pair + 1) * n..][..n]);
                let dst = &mut slow[pair * xi.stride..(pair + 1) * xi.stride];
                interleave_lanes(even, odd, inv, levels, dst, 0..n);
            }
            let same = xi.data.iter().zip(&slow).all(|(a, b)| a.0 == b.0);
            assert!(same, "k {k} n {n}: interleaved integers differ");
            // the same input read as [pixel][k]: its transpose, interleaved the same way
            let hwc: Vec<f32> = (0..n * k).map(|i| x[(i % k) * n + i / k]).collect();
            let mut last = Vec::new();
            let xl = Interleaved::fill(&mut last, &hwc, [k, n], inv, levels, true);
            let mut lanes = vec![Pair16::default(); xl.data.len()];
            for (p, values) in hwc.chunks_exact(k).enumerate() {
                pixel_pairs_lanes(values, 0, inv, levels, &mut lanes, p, xl.stride);
            }
            assert!(
                xl.data.iter().zip(&lanes).all(|(a, b)| a.0 == b.0),
                "k {k} n {n}"
            );
            assert!(
                xl.data.iter().zip(&slow).all(|(a, b)| a.0 == b.0),
                "k {k} n {n}"
            );
            for p in (0..n).step_by(PX) {
                assert_eq!(
                    block_sums(&xi, &op.packed, p),
                    block_sums_lanes(&xi, &op.packed, p),
                    "k {k} n {n} p {p}"
                );
            }
        }
    }

    #[test]
    fn shapes_it_does_not_compute_are_refused() {
        assert!(Pointwise::new(0, 4, &[], &[0.0; 4], false, None).is_err());
        assert!(Pointwise::new(2, 2, &[0.0; 3], &[0.0; 2], false, None).is_err());
        assert!(Pointwise::new(1, 1, &[f32::NAN], &[0.0], false, None).is_err());
        let op = Pointwise::new(2, 3, &[0.0; 6], &[0.0; 3], false, None).unwrap();
        assert!(op.output_shape(&[3, 4, 4]).is_err());
        // the output's axes are the op's (the einsum's), whatever the input's batch axis
        assert_eq!(&*op.output_shape(&[1, 2, 4, 5]).unwrap(), &[3, 4, 5]);
        let batch = op.clone().with_layout(false, true, false);
        assert_eq!(&*batch.output_shape(&[2, 4, 5]).unwrap(), &[1, 3, 4, 5]);
        let last = op.clone().with_layout(true, false, true);
        assert_eq!(&*last.output_shape(&[1, 4, 5, 2]).unwrap(), &[1, 4, 5, 3]);
        assert!(last.output_shape(&[1, 2, 4, 5]).is_err());
        let mut y = vec![0.0; 5];
        assert!(op.run(&[0.0; 4], None, &mut y).is_err());
    }
}
