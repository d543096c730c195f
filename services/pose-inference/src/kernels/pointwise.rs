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
//! Or the input comes as those integers already ([`Pairs`]), written by the op before it
//! ([`super::pairs_pass`]: a clamped depthwise conv, or the first conv's patches), with the
//! step they were scaled by in their trailer.
//!
//! Layout: the input's channels are taken in pairs and interleaved per pixel (`[pair][pixel]
//! [2]`, the pixels padded to whole blocks of 12, an odd last channel paired with zeros, and
//! the pairs to an even number), so one `pmaddwd` of a pixel vector and a broadcast weight pair
//! adds two channels' products for 4 pixels. A block keeps 4 output channels x 12 pixels of 32-bit sums in registers over the
//! whole sum. The SSE2 forms (x86-64, where SSE2 is baseline) and the portable forms compute
//! the same integers and the same f32 operations in the same order, so they give the same bits
//! (tests check it).

use std::cell::RefCell;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

/// Output channels per block: one SSE vector of weight pairs.
const OC: usize = 4;
/// Pixels per block: three SSE vectors of 4 pixels' pairs (every MoveNet plane, 6x6 to 96x96,
/// is a whole number of blocks).
const PX: usize = 12;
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
    /// `[block of OC output channels][channel pair]`, the pairs rounded up to an even number
    /// ([`pair_rows`]), the last block and the padding pairs zero.
    packed: Vec<Quad>,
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
    /// The input comes as integers already ([`Pairs`], written by the op before: a clamped
    /// depthwise conv, or the first conv's patches), with the step they were scaled by.
    pub pairs_input: Option<PairsInput>,
}

impl Eq for Pointwise {}

/// What a 1x1 conv whose input is [`Pairs`] must know of it.
#[derive(Debug, Clone, PartialEq)]
pub struct PairsInput {
    /// The shape of the f32 input the pairs stand for (`[k, h, w]` or `[1, k, h, w]`; `[h,
    /// w, k]` or `[1, h, w, k]` for an op whose input is channels last).
    pub shape: TVec<usize>,
}

/// The layout of a 1x1 conv's input as integers, for an op that writes them directly (a
/// clamped depthwise conv: [`super::depthwise::Depthwise3x3::writing_pairs`]; the first
/// conv's patches: [`super::im2col::Im2col3x3::writing_pairs`]), so the conv skips finding
/// the input's largest magnitude and converting it: `rows` channel pairs of `padded` pixels,
/// each pixel's pair one `i32` (the even channel in the low 16 bits, the odd one in the
/// high), the pixels past the plane and the padding rows zero; then the [`Pairs::trailer`].
/// Values are in `[-x_levels, x_levels]` of the conv that reads them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pairs {
    pub rows: usize,
    pub padded: usize,
}

impl Pairs {
    pub fn new(channels: usize, pixels: usize) -> Pairs {
        Pairs {
            rows: pair_rows(channels),
            padded: pixels.div_ceil(PX) * PX,
        }
    }

    /// `i32`s in the tensor, the trailer included.
    pub fn ints(&self) -> usize {
        self.rows * self.padded + 4
    }

    /// The 4 `i32`s after the rows: `seen`, whose sign bit is set if any input value was NaN
    /// (the conv's output is then NaN, as from an f32 input); the bits of `step`, the f32 value
    /// of one integer (what the conv scales its sums by); two zeros.
    pub fn trailer(seen: i32, step: f32) -> [i32; 4] {
        [seen, step.to_bits() as i32, 0, 0]
    }

    /// The tensor's alignment in bytes: the sum loop's aligned loads.
    pub const ALIGN: usize = 16;
}

/// One channel pair's weights for a block's output channels: per channel, the pair's two
/// weights as one `i32` (the even channel's in the low 16 bits); aligned, as SSE's memory
/// operands need.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C, align(16))]
struct Quad([i32; OC]);

/// The channel pairs of `k` input channels, rounded up to an even number: the SSE loop takes
/// two pairs per step (the padding pair's weights and inputs are zero).
fn pair_rows(k: usize) -> usize {
    k.div_ceil(2).next_multiple_of(2)
}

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
        let (rows, blocks) = (pair_rows(k), o.div_ceil(OC));
        let mut packed = vec![Quad::default(); blocks * rows];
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
                packed[oc / OC * rows + pair].0[oc % OC] = (lo | hi << 16) as i32;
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
            pairs_input: None,
        })
    }

    /// The same op taking its input as [`Pairs`] that stand for an f32 input of `shape`.
    pub fn reading_pairs(mut self, shape: &[usize]) -> TractResult<Pointwise> {
        self.output_shape(shape)?;
        self.pairs_input = Some(PairsInput {
            shape: shape.into(),
        });
        Ok(self)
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
        self.run_in(x, residual, y, true)
    }

    /// [`Pointwise::run`] with the sums and stores one value at a time (the definition the
    /// SSE forms must equal bit for bit).
    #[cfg(test)]
    fn run_lanes(&self, x: &[f32], residual: Option<&[f32]>, y: &mut [f32]) -> TractResult<()> {
        self.run_in(x, residual, y, false)
    }

    fn run_in(
        &self,
        x: &[f32],
        residual: Option<&[f32]>,
        y: &mut [f32],
        vectors: bool,
    ) -> TractResult<()> {
        let k = self.in_channels;
        ensure!(
            x.len().is_multiple_of(k) && !x.is_empty(),
            "input of {} values for {k} channels",
            x.len()
        );
        let pixels = x.len() / k;
        self.check_output(pixels, residual, y)?;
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
            let xi = Interleaved::fill(scratch, x, [k, pixels], inv, self.input_channels_last);
            self.blocks(&xi, x_step, residual, y, vectors);
        });
        Ok(())
    }

    /// [`Pointwise::run`] of an input given as [`Pairs`] (`pairs_input`), `pixels` of them.
    pub fn run_pairs(
        &self,
        pairs: &[i32],
        pixels: usize,
        residual: Option<&[f32]>,
        y: &mut [f32],
    ) -> TractResult<()> {
        ensure!(
            self.pairs_input.is_some(),
            "a 1x1 conv of f32 input given integer pairs"
        );
        let layout = Pairs::new(self.in_channels, pixels);
        ensure!(
            pairs.len() == layout.ints(),
            "integer pairs of {} values for {} channels x {pixels} pixels, want {}",
            pairs.len(),
            self.in_channels,
            layout.ints()
        );
        ensure!(
            pairs.as_ptr().cast::<Pair16>().is_aligned(),
            "integer pairs not {}-byte aligned",
            Pairs::ALIGN
        );
        self.check_output(pixels, residual, y)?;
        let (data, trailer) = pairs.split_at(pairs.len() - 4);
        if trailer[0] < 0 {
            y.fill(f32::NAN);
            return Ok(());
        }
        let step = f32::from_bits(trailer[1] as u32);
        ensure!(
            step.is_finite() && step >= 0.0,
            "integer pairs with a step of {step}"
        );
        // SAFETY: `data` is aligned for `Pair16` (checked above) and holds a whole number of
        // them (`rows * padded`, `padded` a multiple of 12); `Pair16` is 8 `i16`s, as
        // plain as the 4 `i32`s it is read from.
        let data =
            unsafe { std::slice::from_raw_parts(data.as_ptr().cast::<Pair16>(), data.len() / 4) };
        let xi = Interleaved {
            data,
            stride: layout.padded / 4,
        };
        self.blocks(&xi, step, residual, y, true);
        Ok(())
    }

    /// Whether `y` (and `residual`, which the op must have if and only if it has one) hold
    /// the output of `pixels` pixels.
    fn check_output(&self, pixels: usize, residual: Option<&[f32]>, y: &[f32]) -> TractResult<()> {
        ensure!(
            y.len() == self.out_channels * pixels,
            "output of {} values",
            y.len()
        );
        ensure!(
            residual.is_some() == self.residual && residual.is_none_or(|r| r.len() == y.len()),
            "residual input"
        );
        Ok(())
    }

    /// The sums of every block, scaled by `x_step`, written out.
    fn blocks(
        &self,
        xi: &Interleaved,
        x_step: f32,
        residual: Option<&[f32]>,
        y: &mut [f32],
        vectors: bool,
    ) {
        let o = self.out_channels;
        let pixels = y.len() / o;
        let rows = pair_rows(self.in_channels);
        let out = Out {
            o,
            pixels,
            residual,
            clamp: self.clamp,
            channels_last: self.channels_last,
            vectors,
        };
        for block in 0..o.div_ceil(OC) {
            let w = &self.packed[block * rows..(block + 1) * rows];
            let ch = Channels {
                block,
                scale: std::array::from_fn(|j| Splat([x_step * self.w_step[block * OC + j]; 4])),
                bias: std::array::from_fn(|j| Splat([self.bias[block * OC + j]; 4])),
            };
            for p in (0..pixels).step_by(PX) {
                out.block(xi, w, &ch, p, y);
            }
        }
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
        channels_last: bool,
    ) -> Interleaved<'a> {
        let stride = pixels.div_ceil(PX) * PX / 4;
        scratch.clear();
        scratch.resize(pair_rows(k) * stride, Pair16::default());
        if channels_last {
            for (p, values) in x.chunks_exact(k).enumerate() {
                #[cfg(target_arch = "x86_64")]
                let done = sse::pixel_pairs(values, inv, scratch, p, stride);
                #[cfg(not(target_arch = "x86_64"))]
                let done = 0;
                pixel_pairs_lanes(values, done, inv, scratch, p, stride);
            }
        } else {
            for pair in 0..k.div_ceil(2) {
                let even = &x[2 * pair * pixels..][..pixels];
                let odd = (2 * pair + 1 < k).then(|| &x[(2 * pair + 1) * pixels..][..pixels]);
                let dst = &mut scratch[pair * stride..(pair + 1) * stride];
                interleave(even, odd, inv, dst);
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
    scratch: &mut [Pair16],
    p: usize,
    stride: usize,
) {
    for (pair, two) in values.chunks(2).enumerate().skip(from) {
        let lanes = &mut scratch[pair * stride + p / 4].0[2 * (p % 4)..][..2];
        lanes[0] = to_level(two[0], inv);
        lanes[1] = two.get(1).map_or(0, |&v| to_level(v, inv));
    }
}

/// The integer an input value becomes: scaled, rounded to nearest (ties to even, as SSE's
/// conversion does). No clamp is needed: `|v| <= m` (the input's largest magnitude) and `inv =
/// x_levels / m` rounded, so `|v * inv| <= x_levels (1 + 2^-24)^2 < x_levels + 1/2`, which
/// rounds to at most `x_levels`.
#[inline]
fn to_level(v: f32, inv: f32) -> i16 {
    (v * inv).round_ties_even() as i16
}

/// Two channels' planes into `[pixel][2]` integers; pixels past the planes stay 0.
fn interleave(even: &[f32], odd: Option<&[f32]>, inv: f32, dst: &mut [Pair16]) {
    #[cfg(target_arch = "x86_64")]
    let done = sse::interleave_blocks(even, odd, inv, dst);
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    interleave_lanes(even, odd, inv, dst, done..even.len());
}

/// [`interleave`] one pixel at a time, for `pixels`.
fn interleave_lanes(
    even: &[f32],
    odd: Option<&[f32]>,
    inv: f32,
    dst: &mut [Pair16],
    pixels: std::ops::Range<usize>,
) {
    for p in pixels {
        let lanes = &mut dst[p / 4].0[2 * (p % 4)..][..2];
        lanes[0] = to_level(even[p], inv);
        lanes[1] = odd.map_or(0, |o| to_level(o[p], inv));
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
    /// The SSE forms where they apply (x86-64); else (tests) the lane forms throughout.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    vectors: bool,
}

/// A block's output channels: `OC` from `block * OC` on, each one's step and bias.
struct Channels {
    block: usize,
    /// `x step * w step[o]`: what one unit of a sum is worth.
    scale: [Splat; OC],
    bias: [Splat; OC],
}

/// One value in the 4 lanes of an SSE vector, aligned: the store loads it with one `movaps`.
/// (As one `f32` each, the compiler broadcast the 8 again at every block, `movss` and
/// `shufps`: the sum loop leaves no register to keep them in.)
#[derive(Debug, Clone, Copy)]
#[repr(C, align(16))]
struct Splat([f32; 4]);

impl Out<'_> {
    /// Computes and writes the block's output channels for the pixels from `p` (up to 12, fewer
    /// at the end): sum x step + bias (+ residual), clamped.
    #[inline]
    fn block(&self, x: &Interleaved, w: &[Quad], ch: &Channels, p: usize, y: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if self.vectors && p + PX <= self.pixels && (ch.block + 1) * OC <= self.o {
            return sse::store(self, ch, p, sse::block_vectors(x, w, p), y);
        }
        #[cfg(test)]
        if !self.vectors {
            return self.store_lanes(ch, p, &block_sums_lanes(x, w, p), y);
        }
        self.edge_block(x, w, ch, p, y);
    }

    /// A block at the end of the pixels or of the output channels (every block off x86-64):
    /// the sums, then the lane form's writing. Out of line on x86-64, where it is rare
    /// (MoveNet: the last block of the 17- and 1-channel heads): inlined into the pixel loop,
    /// its per-value addresses became 36 running offsets of that loop, spilled to the stack
    /// and added to at every block (~40 instructions a block on the NAO's profile).
    #[cfg_attr(target_arch = "x86_64", cold, inline(never))]
    fn edge_block(&self, x: &Interleaved, w: &[Quad], ch: &Channels, p: usize, y: &mut [f32]) {
        self.store_lanes(ch, p, &block_sums(x, w, p), y);
    }

    /// [`Out::block`]'s writing, one value at a time.
    fn store_lanes(&self, ch: &Channels, p: usize, sums: &[[i32; PX]; OC], y: &mut [f32]) {
        let n = PX.min(self.pixels - p);
        for (j, row) in sums.iter().enumerate() {
            let oc = ch.block * OC + j;
            if oc >= self.o {
                break;
            }
            for (i, &s) in row.iter().take(n).enumerate() {
                let at = if self.channels_last {
                    (p + i) * self.o + oc
                } else {
                    oc * self.pixels + p + i
                };
                let mut r = s as f32 * ch.scale[j].0[0] + ch.bias[j].0[0];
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

/// The sums of one block of 4 output channels x 12 pixels from `p` (a multiple of 12).
#[inline]
fn block_sums(x: &Interleaved, w: &[Quad], p: usize) -> [[i32; PX]; OC] {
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
fn block_sums_lanes(x: &Interleaved, w: &[Quad], p: usize) -> [[i32; PX]; OC] {
    let mut acc = [[0i32; PX]; OC];
    for (pair, wp) in w.iter().enumerate() {
        let row = &x.data[pair * x.stride + p / 4..][..PX / 4];
        for (sums, &two) in acc.iter_mut().zip(&wp.0) {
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

    use super::{Channels, Interleaved, OC, Out, PX, Pair16, Quad};

    /// A block's sums in registers: `[output channel][4 pixels]`.
    pub(super) type Vectors = [[__m128i; PX / 4]; OC];

    /// One channel pair's products added to the 12 sums (`a{oc}{vector}`): for each output
    /// channel and pixel vector, the channel's weight pair broadcast from the block's weights
    /// at byte offset `$w` (`pshufd`: it is the copy `pmaddwd`'s destructive form needs),
    /// multiplied with the pixel vector where it is in memory (aligned; the pair's row at
    /// `{xp} $row`, `$row` a multiple of the stride), added: 3 instructions per 8
    /// multiply-adds and no loads of their own (loading the 3 vectors into registers first
    /// cost one instruction more a pair, counted).
    macro_rules! pair_step {
        ($w:literal, $row:literal) => {
            concat!(
                pair_step!(@oc $w, $row, "0x00", a00, a01, a02),
                pair_step!(@oc $w, $row, "0x55", a10, a11, a12),
                pair_step!(@oc $w, $row, "0xAA", a20, a21, a22),
                pair_step!(@oc $w, $row, "0xFF", a30, a31, a32),
            )
        };
        (@oc $w:literal, $row:literal, $lane:literal, $s0:ident, $s1:ident, $s2:ident) => {
            concat!(
                pair_step!(@one $w, $row, $lane, "0", $s0),
                pair_step!(@one $w, $row, $lane, "16", $s1),
                pair_step!(@one $w, $row, $lane, "32", $s2),
            )
        };
        (@one $w:literal, $row:literal, $lane:literal, $x:literal, $sum:ident) => {
            concat!(
                "pshufd {t}, xmmword ptr [{wp} + ", $w, "], ", $lane, "\n",
                "pmaddwd {t}, xmmword ptr [{xp}", $row, " + ", $x, "]\n",
                "paddd {", stringify!($sum), "}, {t}\n",
            )
        };
    }

    /// The first channel pair's products as the 12 sums themselves: each output channel's
    /// weight pair broadcast into its sum, times the pixel vector (2 instructions a product,
    /// and no zeroing: 24 fewer than [`pair_step!`] from zeroed sums, once a block).
    macro_rules! first_pair {
        () => {
            concat!(
                first_pair!(@oc "0x00", a00, a01, a02),
                first_pair!(@oc "0x55", a10, a11, a12),
                first_pair!(@oc "0xAA", a20, a21, a22),
                first_pair!(@oc "0xFF", a30, a31, a32),
            )
        };
        (@oc $lane:literal, $s0:ident, $s1:ident, $s2:ident) => {
            concat!(
                first_pair!(@one $lane, "0", $s0),
                first_pair!(@one $lane, "16", $s1),
                first_pair!(@one $lane, "32", $s2),
            )
        };
        (@one $lane:literal, $x:literal, $sum:ident) => {
            concat!(
                "pshufd {", stringify!($sum), "}, xmmword ptr [{wp}], ", $lane, "\n",
                "pmaddwd {", stringify!($sum), "}, xmmword ptr [{xp} + ", $x, "]\n",
            )
        };
    }

    /// [`super::block_sums_lanes`] with the 12 sums in registers, written out (compilers keep the broadcast weights in registers and then copy them, or
    /// spill sums: 0.58 instructions per multiply-add against this loop's 0.39, counted).
    /// `pmaddwd` adds each pair's two products, as the lane form does, in the same order. The
    /// first step, of two pairs, starts the sums from the first pair's products
    /// ([`first_pair!`]); then one more step of two pairs if the rest is not a multiple of 4,
    /// and steps of four pairs, their rows at `{xp}`, `+ {s}`, `+ 2 {s}`, `+ {s3}`: one
    /// pointer step and one loop count per four pairs (the loop's own instructions, 2.5 a pair
    /// with two pairs a step and a pointer step each, are 1 a pair).
    #[inline(always)]
    pub(super) fn block_vectors(x: &Interleaved, w: &[Quad], p: usize) -> Vectors {
        let pairs = w.len();
        assert!(pairs > 0 && pairs.is_multiple_of(2));
        assert!((pairs - 1) * x.stride + p / 4 + PX / 4 <= x.data.len());
        // SAFETY: SSE2 is baseline on x86-64. The loop reads `pairs` rows of 3 vectors from
        // pixel `p` (inside `x.data`, checked above) and `pairs` weight quads (`w`); both are
        // 16-byte aligned (`Pair16`, `Quad`), as `pmaddwd`'s and `pshufd`'s memory operands
        // need.
        // It writes only its register operands and the flags.
        unsafe {
            type V = __m128i;
            let (a00, a01, a02, a10, a11, a12): (V, V, V, V, V, V);
            let (a20, a21, a22, a30, a31, a32): (V, V, V, V, V, V);
            let rest = pairs - 2;
            core::arch::asm!(
                first_pair!(),
                pair_step!("16", " + {s}"),
                "lea {xp}, [{xp} + {s} * 2]",
                "add {wp}, 32",
                "test {two}, {two}",
                "jz 4f",
                pair_step!("0", ""),
                pair_step!("16", " + {s}"),
                "lea {xp}, [{xp} + {s} * 2]",
                "add {wp}, 32",
                "4:",
                "test {four}, {four}",
                "jz 3f",
                "2:",
                pair_step!("0", ""),
                pair_step!("16", " + {s}"),
                pair_step!("32", " + {s} * 2"),
                pair_step!("48", " + {s3}"),
                "lea {xp}, [{xp} + {s} * 4]",
                "add {wp}, 64",
                "dec {four}",
                "jnz 2b",
                "3:",
                a00 = out(xmm_reg) a00, a01 = out(xmm_reg) a01, a02 = out(xmm_reg) a02,
                a10 = out(xmm_reg) a10, a11 = out(xmm_reg) a11, a12 = out(xmm_reg) a12,
                a20 = out(xmm_reg) a20, a21 = out(xmm_reg) a21, a22 = out(xmm_reg) a22,
                a30 = out(xmm_reg) a30, a31 = out(xmm_reg) a31, a32 = out(xmm_reg) a32,
                t = out(xmm_reg) _,
                xp = inout(reg) x.data.as_ptr().add(p / 4) => _,
                wp = inout(reg) w.as_ptr() => _,
                two = in(reg) rest / 2 % 2,
                four = inout(reg) rest / 4 => _,
                s = in(reg) x.stride * size_of::<Pair16>(),
                s3 = in(reg) 3 * x.stride * size_of::<Pair16>(),
                options(nostack, readonly),
            );
            [
                [a00, a01, a02],
                [a10, a11, a12],
                [a20, a21, a22],
                [a30, a31, a32],
            ]
        }
    }

    /// [`block_vectors`] as integers.
    pub(super) fn block_sums(x: &Interleaved, w: &[Quad], p: usize) -> [[i32; PX]; OC] {
        let mut out = [[0i32; PX]; OC];
        for (o, vectors) in out.iter_mut().zip(block_vectors(x, w, p)) {
            for (four, v) in o.chunks_exact_mut(4).zip(vectors) {
                // SAFETY: SSE2 is baseline on x86-64; the store writes the 4 values of `four`.
                unsafe { _mm_storeu_si128(four.as_mut_ptr().cast(), v) };
            }
        }
        out
    }

    /// [`super::interleave_lanes`] 8 pixels at a time; returns the pixels done (the rest is
    /// the lane form's). Converted with the default rounding (to nearest, ties to even): the
    /// lane form's [`super::to_level`].
    pub(super) fn interleave_blocks(
        even: &[f32],
        odd: Option<&[f32]>,
        inv: f32,
        dst: &mut [Pair16],
    ) -> usize {
        let n = even.len() / 8 * 8;
        assert!(odd.is_none_or(|o| o.len() == even.len()) && dst.len() * 4 >= n);
        // SAFETY: SSE2 is baseline on x86-64; the loads read `even`/`odd` below `n`, the
        // stores write `dst` below `n / 4` (checked above), aligned as `Pair16` is.
        unsafe {
            let vinv = _mm_set1_ps(inv);
            let level = |p: *const f32| _mm_cvtps_epi32(_mm_mul_ps(_mm_loadu_ps(p), vinv));
            let out = dst.as_mut_ptr().cast::<__m128i>();
            for p in (0..n).step_by(8) {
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
            let vinv = _mm_set1_ps(inv);
            let level = |at: *const f32| _mm_cvtps_epi32(_mm_mul_ps(_mm_loadu_ps(at), vinv));
            // pixel p's pair in row 0, then a row (`stride` vectors) further per pair: one
            // pointer stepped along, not a multiply per store
            let mut dst = scratch.as_mut_ptr().add(p / 4).cast::<i32>().add(p % 4);
            let row = stride * (size_of::<Pair16>() / size_of::<i32>());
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
                for v in lanes {
                    dst.write_unaligned(v);
                    dst = dst.wrapping_add(row);
                }
            }
        }
        4 * blocks
    }

    /// [`super::Out::store_lanes`] for a whole block (4 output channels x 12 pixels), 4 values
    /// at a time: the same conversion, multiply, adds and clamp. Channels last, each pixel's 4
    /// channels are transposed into one vector after the bias, so the residual (of the output's
    /// layout) and the store take 4 neighbours.
    #[inline(always)]
    pub(super) fn store(out: &Out, ch: &Channels, p: usize, sums: Vectors, y: &mut [f32]) {
        let first = ch.block * OC;
        assert!(first + OC <= out.o && p + PX <= out.pixels && y.len() == out.o * out.pixels);
        assert!(out.residual.is_none_or(|r| r.len() == y.len()));
        // SAFETY: SSE2 is baseline on x86-64. Every store (and residual load) takes 4 values
        // from `at`, which is at most `(first + 3) * pixels + p + 8` (planes) or `(p + 11) * o
        // + first` (channels last), so it ends inside `y` (checked above). The aligned loads
        // read the 4 lanes of a `Splat` (16-byte aligned by its type).
        unsafe {
            let clamp = out.clamp.map(|(lo, hi)| (_mm_set1_ps(lo), _mm_set1_ps(hi)));
            let mut finish = |mut r: __m128, at: usize| {
                if let Some(res) = out.residual {
                    r = _mm_add_ps(r, _mm_loadu_ps(res.as_ptr().add(at)));
                }
                if let Some((lo, hi)) = clamp {
                    r = _mm_min_ps(_mm_max_ps(r, lo), hi);
                }
                _mm_storeu_ps(y.as_mut_ptr().add(at), r);
            };
            let scaled: [[__m128; PX / 4]; OC] = core::array::from_fn(|j| {
                let (s, b) = (
                    _mm_load_ps(ch.scale[j].0.as_ptr()),
                    _mm_load_ps(ch.bias[j].0.as_ptr()),
                );
                sums[j].map(|v| _mm_add_ps(_mm_mul_ps(_mm_cvtepi32_ps(v), s), b))
            });
            if out.channels_last {
                // pixel after pixel, `o` values apart
                let mut at = p * out.o + first;
                for q in 0..PX / 4 {
                    let [r0, r1, r2, r3] = scaled.map(|vectors| vectors[q]);
                    let (t0, t1) = (_mm_unpacklo_ps(r0, r1), _mm_unpacklo_ps(r2, r3));
                    let (t2, t3) = (_mm_unpackhi_ps(r0, r1), _mm_unpackhi_ps(r2, r3));
                    let pixels = [
                        _mm_movelh_ps(t0, t1),
                        _mm_movehl_ps(t1, t0),
                        _mm_movelh_ps(t2, t3),
                        _mm_movehl_ps(t3, t2),
                    ];
                    for r in pixels {
                        finish(r, at);
                        at += out.o;
                    }
                }
            } else {
                // channel after channel, a plane apart
                let mut at = first * out.pixels + p;
                for vectors in &scaled {
                    for (q, &r) in vectors.iter().enumerate() {
                        finish(r, at + 4 * q);
                    }
                    at += out.pixels;
                }
            }
        }
    }

    /// [`super::max_magnitude_lanes`] 8 values at a time in two sets of vectors: the largest
    /// `|x|`, and whether any value was NaN (`cmpunordps` leaves all ones, itself a NaN, in
    /// its lane, so the flag sticks). An infinity is the largest magnitude, so it is found at
    /// the end. 4 instructions per 4 values and the loop's 3 per 8 (the NAO's profile: 9 per 4
    /// before).
    pub(super) fn max_magnitude(x: &[f32]) -> Option<f32> {
        let n = x.len() / 8 * 8;
        // SAFETY: SSE2 is baseline on x86-64; the loads read `x` below `n`.
        let (m, nan) = unsafe {
            let abs = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
            let [mut m0, mut m1, mut nan0, mut nan1] = [_mm_setzero_ps(); 4];
            for p in (0..n).step_by(8) {
                let v0 = _mm_loadu_ps(x.as_ptr().add(p));
                let v1 = _mm_loadu_ps(x.as_ptr().add(p + 4));
                nan0 = _mm_cmpunord_ps(nan0, v0);
                nan1 = _mm_cmpunord_ps(nan1, v1);
                m0 = _mm_max_ps(m0, _mm_and_ps(v0, abs));
                m1 = _mm_max_ps(m1, _mm_and_ps(v1, abs));
            }
            let mut lanes = [0.0f32; 4];
            _mm_storeu_ps(lanes.as_mut_ptr(), _mm_max_ps(m0, m1));
            (
                lanes.iter().fold(0.0f32, |a, &b| a.max(b)),
                _mm_movemask_ps(_mm_or_ps(nan0, nan1)) != 0,
            )
        };
        if nan || !m.is_finite() {
            return None;
        }
        let rest = super::max_magnitude_lanes(&x[n..])?;
        Some(m.max(rest))
    }
}

impl Op for Pointwise {
    fn name(&self) -> StaticName {
        "RefsensePointwise".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![
            format!(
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
            ),
            match &self.pairs_input {
                Some(p) => format!("input as integer pairs standing for {:?}", p.shape),
                None => "input f32, scaled by its largest magnitude".into(),
            },
        ])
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
        let shape = self.output_shape(self.input_shape(x.shape()))?;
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
        let mut out = y.try_as_plain_ram_mut()?;
        let out = out.as_slice_mut::<f32>()?;
        let x = x.try_as_plain_ram()?;
        if self.pairs_input.is_some() {
            let pixels = out.len() / self.out_channels;
            self.run_pairs(x.as_slice::<i32>()?, pixels, residual, out)?
        } else {
            self.run(x.as_slice::<f32>()?, residual, out)?
        }
        Ok(tvec!(y.into_tvalue()))
    }
}

impl Pointwise {
    /// The shape of the f32 input an input of `shape` stands for: itself, or for
    /// [`Pairs`], the shape they were built for.
    fn input_shape<'s>(&'s self, shape: &'s [usize]) -> &'s [usize] {
        self.pairs_input.as_ref().map_or(shape, |p| &p.shape)
    }

    /// The datum type and shape input 0 must have.
    fn input_fact_ok(&self, fact: &TypedFact) -> TractResult<()> {
        let Some(p) = &self.pairs_input else {
            ensure!(
                fact.datum_type == f32::datum_type(),
                "RefsensePointwise takes f32 input, got {fact:?}"
            );
            return Ok(());
        };
        let out = self.output_shape(&p.shape)?;
        let pixels = out.iter().product::<usize>() / self.out_channels;
        let want = Pairs::new(self.in_channels, pixels).ints();
        ensure!(
            fact.datum_type == i32::datum_type() && fact.shape.as_concrete() == Some(&[want]),
            "RefsensePointwise takes {want} integer pairs (i32), got {fact:?}"
        );
        Ok(())
    }
}

impl TypedOp for Pointwise {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(
            inputs.len() == 1 + usize::from(self.residual)
                && inputs[1..]
                    .iter()
                    .all(|f| f.datum_type == f32::datum_type()),
            "RefsensePointwise takes an f32 residual, got {inputs:?}"
        );
        self.input_fact_ok(inputs[0])?;
        let shape = inputs[0]
            .shape
            .as_concrete()
            .context("RefsensePointwise needs a concrete input shape")?;
        Ok(tvec!(f32::fact(
            self.output_shape(self.input_shape(shape))?
        )))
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
            let q = op.packed.iter().flat_map(|quad| quad.0).map(|two| {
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
    fn the_largest_input_becomes_its_level_without_a_clamp() {
        // the bound `to_level` relies on: the largest magnitude m, scaled by levels / m
        // rounded, rounds to levels exactly (never levels + 1), over magnitudes from tiny to
        // huge and every level up to 32767
        let mut m = 1e-30f32;
        while m < 1e30 {
            for levels in [1, 2, 255, 4095, 9000, 23170, 32767] {
                let inv = levels as f32 / m;
                let (up, down) = (to_level(m, inv), to_level(-m, inv));
                assert_eq!(
                    (up, down),
                    (levels as i16, -levels as i16),
                    "m {m} levels {levels}"
                );
                // values just below m stay within the level too
                let below = f32::from_bits(m.to_bits() - 1);
                assert!(
                    to_level(below, inv) <= levels as i16,
                    "m {m} levels {levels}"
                );
            }
            m *= 1.37;
        }
    }

    #[test]
    fn a_non_finite_input_gives_nan_and_zeros_give_the_bias() {
        let op = Pointwise::new(2, 2, &[1.0, 2.0, 3.0, 4.0], &[0.5, -0.5], false, None).unwrap();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            // the largest magnitude finds it wherever it is: either vector set, any lane, the
            // tail; a NaN is remembered past the values after it
            for at in 0..21 {
                let mut x: Vec<f32> = (0..21).map(|i| i as f32 - 10.0).collect();
                x[at] = bad;
                assert_eq!(max_magnitude(&x), None, "{bad} at {at}");
                assert_eq!(max_magnitude_lanes(&x), None, "{bad} at {at}");
            }
            for at in [0, 5, 9, 17] {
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
            let inv = op.x_levels as f32 / m;
            let mut fast = Vec::new();
            let xi = Interleaved::fill(&mut fast, &x, [k, n], inv, false);
            let mut slow = vec![Pair16::default(); xi.data.len()];
            for pair in 0..k.div_ceil(2) {
                let even = &x[2 * pair * n..][..n];
                let odd = (2 * pair + 1 < k).then(|| &x[(2 * pair + 1) * n..][..n]);
                let dst = &mut slow[pair * xi.stride..(pair + 1) * xi.stride];
                interleave_lanes(even, odd, inv, dst, 0..n);
            }
            let same = xi.data.iter().zip(&slow).all(|(a, b)| a.0 == b.0);
            assert!(same, "k {k} n {n}: interleaved integers differ");
            // the same input read as [pixel][k]: its transpose, interleaved the same way
            let hwc: Vec<f32> = (0..n * k).map(|i| x[(i % k) * n + i / k]).collect();
            let mut last = Vec::new();
            let xl = Interleaved::fill(&mut last, &hwc, [k, n], inv, true);
            let mut lanes = vec![Pair16::default(); xl.data.len()];
            for (p, values) in hwc.chunks_exact(k).enumerate() {
                pixel_pairs_lanes(values, 0, inv, &mut lanes, p, xl.stride);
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
    fn the_sse_block_and_store_are_the_lane_forms_bit_for_bit() {
        // whole and partial blocks of channels and pixels; planes and channels-last output;
        // with and without the residual and the clamp
        for (k, o, n) in [
            (24, 8, 36),
            (96, 34, 48),
            (17, 17, 29),
            (32, 4, 12),
            (3, 1, 5),
        ] {
            let (x, w) = (values(k * n, 0.25), values(o * k, 2.5));
            let (b, r) = (values(o, 4.0), values(o * n, 7.0));
            for (residual, clamp, last) in [
                (false, None, false),
                (true, Some((0.0, 6.0)), false),
                (false, None, true),
                (true, Some((-0.5, 0.5)), true),
            ] {
                let op = Pointwise::new(k, o, &w, &b, residual, clamp)
                    .unwrap()
                    .with_layout(false, false, last);
                let res = residual.then_some(&r[..]);
                let (mut fast, mut slow) = (vec![0.0f32; o * n], vec![1.0f32; o * n]);
                op.run(&x, res, &mut fast).unwrap();
                op.run_lanes(&x, res, &mut slow).unwrap();
                let same = fast
                    .iter()
                    .zip(&slow)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "k {k} o {o} n {n} residual {residual} last {last}");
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
