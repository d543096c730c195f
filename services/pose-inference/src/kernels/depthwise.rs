//! 3x3 depthwise convolution, f32, one pass per channel plane (CHW) or per image row (HWC), with
//! the bias and an optional clamp (ReLU6) in the same pass.
//!
//! CHW: the input is first copied into a zero-padded scratch plane, so every tap of the inner
//! loop reads a plain contiguous run and the compiler vectorises it (AVX2 here, SSE on the
//! NAO). For a stride-2 conv the padded plane is split into its four row/column-parity phases,
//! which turns the strided taps into contiguous ones too. HWC: the input is read where it is,
//! a group of channels at a time, the taps in the padding skipped at the border.

use std::cell::RefCell;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

use super::pointwise::Pairs;

/// Memory order of the data tensor (the batch axis, if any, has length 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Layout {
    /// `[C, H, W]` or `[1, C, H, W]`
    Chw,
    /// `[H, W, C]` or `[1, H, W, C]`
    Hwc,
}

/// The geometry of one depthwise conv: what tract's `DepthWiseConv` node computes, minus the
/// weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Geometry {
    pub layout: Layout,
    pub channels: usize,
    pub input_hw: [usize; 2],
    pub output_hw: [usize; 2],
    /// The same stride on both axes: 1 or 2.
    pub stride: usize,
    /// Zero padding before the first row and the first column.
    pub pad_before: [usize; 2],
}

impl Geometry {
    /// Checks what the kernel handles: stride 1 or 2 and an output whose taps stay inside
    /// the padded input on the `before` side (the `after` side is padded as far as needed).
    pub fn check(&self) -> TractResult<()> {
        ensure!(
            self.stride == 1 || self.stride == 2,
            "stride {}",
            self.stride
        );
        ensure!(self.channels > 0, "no channels");
        for a in 0..2 {
            ensure!(self.pad_before[a] <= 2, "pad_before {:?}", self.pad_before);
            ensure!(
                self.output_hw[a] > 0 && self.input_hw[a] > 0,
                "empty {self:?}"
            );
            // the last output tap must read a real row/column or the padding right after it
            let last = (self.output_hw[a] - 1) * self.stride;
            ensure!(
                last < self.input_hw[a] + self.pad_before[a],
                "output {:?} too large for {self:?}",
                self.output_hw
            );
        }
        Ok(())
    }

    /// The input row and column that tap `t` (`ky * 3 + kx`) of output `[oy, ox]` reads, or
    /// `None` where it falls in the padding.
    #[inline(always)]
    pub fn tap(&self, [oy, ox]: [usize; 2], t: usize) -> Option<[usize; 2]> {
        let ([h, w], s, [pt, pl]) = (self.input_hw, self.stride, self.pad_before);
        let r = (oy * s + t / 3).checked_sub(pt).filter(|&r| r < h)?;
        let col = (ox * s + t % 3).checked_sub(pl).filter(|&col| col < w)?;
        Some([r, col])
    }

    /// Rows / columns of the zero-padded plane the taps read.
    pub(super) fn padded(&self) -> [usize; 2] {
        core::array::from_fn(|a| {
            let needed = (self.output_hw[a] - 1) * self.stride + 3;
            needed.max(self.input_hw[a] + self.pad_before[a])
        })
    }
}

/// A depthwise 3x3 conv with its weights, bias and clamp, as a tract op with one input.
#[derive(Debug, Clone, PartialEq)]
pub struct Depthwise3x3 {
    pub geometry: Geometry,
    /// `[channel][tap]`, tap = ky * 3 + kx (CHW) or `[tap][channel]` (HWC)
    pub kernel: Vec<f32>,
    pub bias: Vec<f32>,
    /// `max(lo)` then `min(hi)` on the output, if a clamp was fused.
    pub clamp: Option<(f32, f32)>,
    /// The output as the integer pairs its 1x1 conv reads, not f32 planes.
    pub pairs: Option<PairsOut>,
}

impl Eq for Depthwise3x3 {}

/// How a [`Depthwise3x3`] writes its output as a 1x1 conv's integer input ([`Pairs`]): the
/// clamp's upper bound becomes `x_levels`, so the kernel and bias are scaled by `x_levels /
/// hi` once, here, and each output is clamped to the scaled bounds and rounded (to nearest,
/// ties to even), two channels into each pixel's `i32`.
#[derive(Debug, Clone, PartialEq)]
pub struct PairsOut {
    pub x_levels: i32,
    /// `[channel][tap]`, scaled
    kernel: Vec<f32>,
    bias: Vec<f32>,
    /// The clamp's bounds, scaled: `hi` is `x_levels`.
    lo: f32,
    hi: f32,
    /// The f32 value of one integer: the clamp's upper bound / `x_levels`.
    step: f32,
    pub layout: Pairs,
}

impl Depthwise3x3 {
    pub fn new(
        geometry: Geometry,
        kernel: Vec<f32>,
        bias: Vec<f32>,
        clamp: Option<(f32, f32)>,
    ) -> TractResult<Depthwise3x3> {
        geometry.check()?;
        let c = geometry.channels;
        ensure!(
            kernel.len() == 9 * c,
            "kernel has {} values, want {}",
            kernel.len(),
            9 * c
        );
        ensure!(bias.len() == c, "bias has {} values, want {c}", bias.len());
        Ok(Depthwise3x3 {
            geometry,
            kernel,
            bias,
            clamp,
            pairs: None,
        })
    }

    /// The same conv writing its output as the [`Pairs`] of a 1x1 conv whose input steps are
    /// `hi / x_levels` (`hi` the clamp's upper bound). Only a CHW conv with a clamp to `[lo,
    /// hi]`, `0 <= lo < hi` finite, writes pairs: its outputs are never negative and never
    /// above `hi`.
    pub fn writing_pairs(mut self, x_levels: i32) -> TractResult<Depthwise3x3> {
        let g = &self.geometry;
        let Some((lo, hi)) = self
            .clamp
            .filter(|&(lo, hi)| 0.0 <= lo && lo < hi && hi.is_finite())
        else {
            bail!(
                "integer pairs from a depthwise conv clamped to {:?}",
                self.clamp
            )
        };
        ensure!(
            g.layout == Layout::Chw && (1..=i16::MAX as i32).contains(&x_levels),
            "integer pairs of {x_levels} levels from {g:?}"
        );
        let inv = x_levels as f32 / hi;
        let [oh, ow] = g.output_hw;
        self.pairs = Some(PairsOut {
            x_levels,
            kernel: self.kernel.iter().map(|k| k * inv).collect(),
            bias: self.bias.iter().map(|b| b * inv).collect(),
            lo: lo * inv,
            hi: x_levels as f32,
            step: hi / x_levels as f32,
            layout: Pairs::new(g.channels, oh * ow),
        });
        Ok(self)
    }

    /// [`Depthwise3x3::run`] for [`Depthwise3x3::pairs`]: `y` is the [`Pairs`] layout.
    pub(super) fn run_pairs(&self, x: &[f32], y: &mut [i32]) -> TractResult<()> {
        let p = self
            .pairs
            .as_ref()
            .context("a depthwise conv of f32 output")?;
        let args = Args {
            g: &self.geometry,
            x,
            kernel: &p.kernel,
            bias: &p.bias,
            clamp: Some((p.lo, p.hi)),
        };
        let c = self.geometry.channels;
        let [h, w] = self.geometry.input_hw;
        ensure!(x.len() == c * h * w && y.len() == p.layout.ints());
        // one build, the NAO's, whatever the CPU: the pairs feed the integer 1x1 convs, which
        // only a CPU without FMA runs unless asked to (`Kernels::RefsenseAll`)
        let seen = SCRATCH.with_borrow_mut(|scratch| chw_pairs(&args, p.layout, y, scratch, true));
        let at = p.layout.ints() - 4;
        y[at..].copy_from_slice(&Pairs::trailer(seen, p.step));
        Ok(())
    }

    pub(super) fn run(&self, x: &[f32], y: &mut [f32]) -> TractResult<()> {
        let args = Args {
            g: &self.geometry,
            x,
            kernel: &self.kernel,
            bias: &self.bias,
            clamp: self.clamp,
        };
        let c = self.geometry.channels;
        let ([h, w], [oh, ow]) = (self.geometry.input_hw, self.geometry.output_hw);
        ensure!(x.len() == c * h * w && y.len() == c * oh * ow);
        let portable = portable_wanted()?;
        SCRATCH.with_borrow_mut(|scratch| dispatch(&args, y, scratch, portable));
        Ok(())
    }
}

thread_local! {
    /// Padded planes and one flat output plane, reused from call to call (MoveNet's largest
    /// padded input is ~1.2 MB).
    static SCRATCH: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

struct Args<'a> {
    g: &'a Geometry,
    x: &'a [f32],
    kernel: &'a [f32],
    bias: &'a [f32],
    clamp: Option<(f32, f32)>,
}

/// Overrides which build of the depthwise kernels runs: `auto` (the default: AVX2+FMA where the
/// CPU has them) or `portable` (the NAO's SSE build whatever the CPU: for counting its
/// instructions on another machine, `valgrind --tool=callgrind`).
pub const DEPTHWISE_ENV: &str = "REFSENSE_DEPTHWISE";

/// Whether [`DEPTHWISE_ENV`] asks for the portable build (read once; checked when the pass
/// puts the kernels in, so a bad value fails the model's load).
pub(super) fn portable_wanted() -> TractResult<bool> {
    static WANTED: std::sync::OnceLock<Result<bool, String>> = std::sync::OnceLock::new();
    let wanted =
        WANTED.get_or_init(
            || match std::env::var(DEPTHWISE_ENV).as_deref().unwrap_or("auto") {
                "auto" => Ok(false),
                "portable" => Ok(true),
                other => Err(format!(
                    "{DEPTHWISE_ENV}={other:?}: expected auto or portable"
                )),
            },
        );
    wanted.clone().map_err(|e| format_err!("{e}"))
}

/// The AVX2+FMA build of the kernels where the CPU has them (this machine), the portable one
/// otherwise (SSE on the NAO's Atom) or when [`DEPTHWISE_ENV`] asks for it.
fn dispatch(a: &Args, y: &mut [f32], scratch: &mut (Vec<f32>, Vec<f32>), portable: bool) {
    #[cfg(target_arch = "x86_64")]
    if !portable
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        // SAFETY: the CPU has AVX2 and FMA.
        return unsafe { dispatch_avx2_fma(a, y, scratch) };
    }
    let _ = portable; // (the only build elsewhere)
    run_layout::<false>(a, y, scratch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dispatch_avx2_fma(a: &Args, y: &mut [f32], scratch: &mut (Vec<f32>, Vec<f32>)) {
    run_layout::<true>(a, y, scratch)
}

#[inline(always)]
fn run_layout<const FMA: bool>(a: &Args, y: &mut [f32], scratch: &mut (Vec<f32>, Vec<f32>)) {
    match a.g.layout {
        Layout::Chw => chw::<FMA>(a, y, scratch),
        Layout::Hwc => hwc::<FMA>(a, y),
    }
}

/// `acc + k * x`, fused where the build has FMA (the two differ in the last bit only).
#[inline(always)]
fn madd<const FMA: bool>(k: f32, x: f32, acc: f32) -> f32 {
    if FMA { k.mul_add(x, acc) } else { acc + k * x }
}

fn zeroed(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    v.clear();
    v.resize(len, 0.0);
    &mut v[..]
}

/// CHW: one channel at a time into its flat output ([`ChwPlan::channel`]), then each output
/// row copied out with the clamp.
#[inline(always)]
fn chw<const FMA: bool>(a: &Args, y: &mut [f32], scratch: &mut (Vec<f32>, Vec<f32>)) {
    let plan = ChwPlan::new(a.g);
    let (phases, flat) = plan.scratch(scratch, 1, 1);
    let [oh, ow] = a.g.output_hw;
    for ch in 0..a.g.channels {
        plan.channel::<FMA>(a, ch, phases, flat);
        let out = &mut y[ch * oh * ow..][..oh * ow];
        for (oy, o) in out.chunks_exact_mut(ow).enumerate() {
            copy_clamped::<FMA>(o, &flat[oy * plan.qw..][..ow], a.clamp);
        }
    }
}

/// [`chw`] with the output as a 1x1 conv's integer [`Pairs`] (`a.clamp` the scaled bounds),
/// two channels at a time, one `i32` a pixel. The lane form (in tests; on other targets):
/// both channels' flat outputs, then each output row of both paired ([`pair_row`]). On x86-64
/// (`vectors`) for two channels of outputs at least 4 wide, both channels' taps are summed,
/// clamped and paired 4 pixels a step straight from their phase planes ([`pair_rows_sse`]): the same
/// operations in the same order, with no flat plane between. Writes the rows, not the trailer;
/// returns every integer ORed together (the trailer's NaN flag).
#[inline(always)]
fn chw_pairs(
    a: &Args,
    layout: Pairs,
    y: &mut [i32],
    scratch: &mut (Vec<f32>, Vec<f32>),
    vectors: bool,
) -> i32 {
    let plan = ChwPlan::new(a.g);
    let (phases, flats) = plan.scratch(scratch, 2, 2);
    let (even_phases, odd_phases) = phases.split_at_mut(phases.len() / 2);
    let (c, [oh, ow]) = (a.g.channels, a.g.output_hw);
    let (lo, hi) = a.clamp.expect("integer pairs come from a clamped conv");
    assert!(y.len() == layout.ints() && layout.padded >= oh * ow);
    let rows = &mut y[..layout.ints() - 4];
    let mut seen = 0i32;
    for (pair, row) in rows.chunks_exact_mut(layout.padded).enumerate() {
        let ch = 2 * pair;
        if ch >= c {
            // the padding pair
            row.fill(0);
            continue;
        }
        let (plane, past) = row.split_at_mut(oh * ow);
        past.fill(0);
        let has_odd = ch + 1 < c;
        #[cfg(target_arch = "x86_64")]
        if vectors && ow >= 4 && has_odd {
            plan.fill(a, ch, even_phases);
            plan.fill(a, ch + 1, odd_phases);
            let (even, odd) = (
                plan.taps(a, ch, even_phases),
                plan.taps(a, ch + 1, odd_phases),
            );
            seen |= pair_rows_sse(&plan, &even, &odd, lo, hi, plane);
            continue;
        }
        let (even, odd) = flats.split_at_mut(plan.n);
        plan.channel::<false>(a, ch, even_phases, even);
        let odd = if has_odd {
            plan.channel::<false>(a, ch + 1, odd_phases, odd);
            Some(&*odd)
        } else {
            None
        };
        for (oy, dst) in plane.chunks_exact_mut(ow).enumerate() {
            let at = oy * plan.qw;
            let (e, o) = (&even[at..][..ow], odd.map(|o| &o[at..][..ow]));
            seen |= pair_row(e, o, lo, hi, dst, vectors);
        }
    }
    seen
}

/// One channel's sums as [`ChwPlan::channel`] forms them: its phase planes, 9 weights and bias.
struct Taps<'a> {
    phases: &'a [f32],
    k: [f32; 9],
    b: f32,
}

/// [`Taps`]'s weights and bias each in the 4 lanes of an aligned vector (the sum loop's
/// `mulps` and `movaps` take them from memory: 18 weights do not fit in the registers).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
#[repr(C, align(16))]
struct Splats([[f32; 4]; 10]);

#[cfg(target_arch = "x86_64")]
impl Splats {
    fn of(t: &Taps) -> Splats {
        Splats(core::array::from_fn(|i| {
            [if i < 9 { t.k[i] } else { t.b }; 4]
        }))
    }
}

/// One channel's 4 sums in `$acc` from its bias: for each of the 9 taps in order, the 4
/// inputs at `[$p $tap]` (unaligned) times the tap's weight, added: `acc + k * x` as
/// [`ChwPlan::channel`] without FMA.
#[cfg(target_arch = "x86_64")]
macro_rules! channel_sums {
    ($acc:literal, $p:literal, $k:literal, [$t0:literal, $t1:literal, $t2:literal, $t3:literal,
        $t4:literal, $t5:literal, $t6:literal, $t7:literal, $t8:literal]) => {
        concat!(
            "movaps ", $acc, ", xmmword ptr [", $k, " + 144]\n",
            channel_sums!(@tap $acc, $p, $k, $t0, "0"),
            channel_sums!(@tap $acc, $p, $k, $t1, "16"),
            channel_sums!(@tap $acc, $p, $k, $t2, "32"),
            channel_sums!(@tap $acc, $p, $k, $t3, "48"),
            channel_sums!(@tap $acc, $p, $k, $t4, "64"),
            channel_sums!(@tap $acc, $p, $k, $t5, "80"),
            channel_sums!(@tap $acc, $p, $k, $t6, "96"),
            channel_sums!(@tap $acc, $p, $k, $t7, "112"),
            channel_sums!(@tap $acc, $p, $k, $t8, "128"),
        )
    };
    (@tap $acc:literal, $p:literal, $k:literal, $tap:literal, $w:literal) => {
        concat!(
            "movups {x}, xmmword ptr [", $p, $tap, "]\n",
            "mulps {x}, xmmword ptr [", $k, " + ", $w, "]\n",
            "addps ", $acc, ", {x}\n",
        )
    };
}

/// `{n}` steps of [`pair_rows_sse`] (`{n} > 0`), the taps at `$taps` from each channel's
/// pointer: both channels' sums, each clamped (`max(lo, v)`, then `min(hi, .)`, as
/// `_mm_max_ps(lo, v)` and `_mm_min_ps(hi, .)`: a NaN stays NaN), rounded (`cvtps2dq`),
/// ORed into `seen` and paired (`even | odd << 16`); then every pointer 4 values on.
#[cfg(target_arch = "x86_64")]
macro_rules! pair_steps {
    ($taps:tt) => {
        concat!(
            "2:\n",
            channel_sums!("{ae}", "{pe}", "{ke}", $taps),
            channel_sums!("{ao}", "{po}", "{ko}", $taps),
            "movaps {x}, {lo}\n",
            "maxps {x}, {ae}\n",
            "movaps {ae}, {hi}\n",
            "minps {ae}, {x}\n",
            "movaps {x}, {lo}\n",
            "maxps {x}, {ao}\n",
            "movaps {ao}, {hi}\n",
            "minps {ao}, {x}\n",
            "cvtps2dq {ae}, {ae}\n",
            "cvtps2dq {ao}, {ao}\n",
            "por {seen}, {ae}\n",
            "por {seen}, {ao}\n",
            "pslld {ao}, 16\n",
            "por {ao}, {ae}\n",
            "movdqu xmmword ptr [{dst}], {ao}\n",
            "add {pe}, 16\n",
            "add {po}, 16\n",
            "add {dst}, 16\n",
            "dec {n}\n",
            "jnz 2b\n",
        )
    };
}

/// The 4 integers of `v` ORed together (the pair writers' NaN flag).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn or_lanes(v: core::arch::x86_64::__m128i) -> i32 {
    let mut lanes = [0i32; 4];
    // SAFETY: SSE2 is baseline on x86-64; the store writes the 4 values of `lanes`.
    unsafe { core::arch::x86_64::_mm_storeu_si128(lanes.as_mut_ptr().cast(), v) };
    lanes[0] | lanes[1] | lanes[2] | lanes[3]
}

/// [`chw_pairs`]'s rows on x86-64 for two channels, outputs at least 4 wide: 4 pixels a step,
/// each channel's sum from its bias over the 9 taps in order (`acc + k * x`, as
/// [`ChwPlan::channel`] without FMA), then clamped, rounded and paired as [`pair_row_sse`]
/// does; the last step of a row on its last 4 pixels. Written out: the compiler's form kept
/// 18 tap pointers and spilled them at every row. The taps' offsets are the plan's (checked),
/// as registers and displacements for the stride.
#[cfg(target_arch = "x86_64")]
fn pair_rows_sse(
    plan: &ChwPlan,
    even: &Taps,
    odd: &Taps,
    lo: f32,
    hi: f32,
    dst: &mut [i32],
) -> i32 {
    use core::arch::x86_64::*;
    let ([oh, ow], qw, n, len) = (plan.g.output_hw, plan.qw, plan.n, plan.phase_len);
    assert!(ow >= 4 && dst.len() == oh * ow && n == (oh - 1) * qw + ow);
    for taps in [even, odd] {
        assert!(plan.offsets.iter().all(|&o| o + n <= taps.phases.len()));
    }
    let stride = plan.g.stride;
    let offsets = match stride {
        1 => core::array::from_fn(|t| (t / 3) * qw + t % 3),
        _ => [
            0,
            len,
            1,
            2 * len,
            3 * len,
            2 * len + 1,
            qw,
            len + qw,
            qw + 1,
        ],
    };
    assert!(stride <= 2 && plan.offsets == offsets, "{:?}", plan.offsets);
    let (ke, ko) = (Splats::of(even), Splats::of(odd));
    let f = size_of::<f32>();
    // SAFETY: SSE2 is baseline on x86-64. A step at flat index `i = oy qw + ox`, `ox <= ow -
    // 4`, reads each tap's 4 values at `offsets[t] + i`, below `offsets[t] + n` (`i + 4 <=
    // n`), inside the phases (checked above, and the offsets are the plan's); it writes 4
    // integers of `dst` from `oy ow + ox`, inside `dst`; the weights are `Splats`, aligned
    // as `mulps` and `movaps` need. The loops write only their register operands and flags.
    unsafe {
        let (vlo, vhi) = (_mm_set1_ps(lo), _mm_set1_ps(hi));
        let mut seen = _mm_setzero_si128();
        let mut steps = |i: usize, at: usize, count: usize| {
            let (pe, po) = (even.phases.as_ptr().add(i), odd.phases.as_ptr().add(i));
            let d = dst.as_mut_ptr().add(at);
            if stride == 1 {
                core::arch::asm!(
                    pair_steps!(["", " + 4", " + 8", " + {r1}", " + {r1} + 4", " + {r1} + 8",
                        " + {r2}", " + {r2} + 4", " + {r2} + 8"]),
                    pe = inout(reg) pe => _, po = inout(reg) po => _,
                    dst = inout(reg) d => _, n = inout(reg) count => _,
                    ke = in(reg) &ke, ko = in(reg) &ko,
                    r1 = in(reg) qw * f, r2 = in(reg) 2 * qw * f,
                    lo = in(xmm_reg) vlo, hi = in(xmm_reg) vhi, seen = inout(xmm_reg) seen,
                    ae = out(xmm_reg) _, ao = out(xmm_reg) _, x = out(xmm_reg) _,
                    options(nostack),
                );
            } else {
                core::arch::asm!(
                    pair_steps!(["", " + {l1}", " + 4", " + {l2}", " + {l3}", " + {l2} + 4",
                        " + {q}", " + {lq}", " + {q} + 4"]),
                    pe = inout(reg) pe => _, po = inout(reg) po => _,
                    dst = inout(reg) d => _, n = inout(reg) count => _,
                    ke = in(reg) &ke, ko = in(reg) &ko,
                    l1 = in(reg) len * f, l2 = in(reg) 2 * len * f, l3 = in(reg) 3 * len * f,
                    q = in(reg) qw * f, lq = in(reg) (len + qw) * f,
                    lo = in(xmm_reg) vlo, hi = in(xmm_reg) vhi, seen = inout(xmm_reg) seen,
                    ae = out(xmm_reg) _, ao = out(xmm_reg) _, x = out(xmm_reg) _,
                    options(nostack),
                );
            }
        };
        // the whole steps of a row while 4 pixels remain past them, then its last 4
        let whole = (ow - 1) / 4;
        for oy in 0..oh {
            if whole > 0 {
                steps(oy * qw, oy * ow, whole);
            }
            steps(oy * qw + ow - 4, oy * ow + ow - 4, 1);
        }
        or_lanes(seen)
    }
}

/// One output row of two channels (`odd` `None`: zeros) into `dst`, a pixel's pair an `i32`:
/// each value clamped to `[lo, hi]` as [`clamp`] does (a NaN stays NaN) and rounded to
/// nearest, ties to even, as SSE's `cvtps2dq` does (a NaN becomes `i32::MIN`); the even
/// channel's integer in the low 16 bits, the odd one's shifted in above. Returns every
/// integer ORed together: its sign bit says a NaN was seen.
#[inline(always)]
fn pair_row(
    even: &[f32],
    odd: Option<&[f32]>,
    lo: f32,
    hi: f32,
    dst: &mut [i32],
    vectors: bool,
) -> i32 {
    #[cfg(target_arch = "x86_64")]
    if vectors && dst.len() >= 4 {
        return pair_row_sse(even, odd, lo, hi, dst);
    }
    let _ = vectors;
    let level = |v: f32| {
        let x = if v < lo { lo } else { v };
        let x = if x > hi { hi } else { x };
        if x.is_nan() {
            i32::MIN
        } else {
            x.round_ties_even() as i32
        }
    };
    let mut seen = 0;
    for (i, d) in dst.iter_mut().enumerate() {
        let (e, o) = (level(even[i]), odd.map_or(0, |o| level(o[i])));
        seen |= e | o;
        *d = e | ((o as u32) << 16) as i32;
    }
    seen
}

/// [`pair_row`] 4 pixels a step for rows of at least 4, the last step on the row's last 4
/// (overlapping the one before when the width is not a multiple of 4): `maxps(lo, v)`,
/// `minps(hi, x)`, `cvtps2dq`, the odd channel's shifted by 16 and ORed in.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn pair_row_sse(even: &[f32], odd: Option<&[f32]>, lo: f32, hi: f32, dst: &mut [i32]) -> i32 {
    use core::arch::x86_64::*;
    let n = dst.len();
    assert!(n >= 4 && even.len() >= n && odd.is_none_or(|o| o.len() >= n));
    // SAFETY: SSE2 is baseline on x86-64; every load and store takes 4 values from an index
    // `<= n - 4`, inside `even`, `odd` and `dst` (checked above).
    unsafe {
        let (vlo, vhi) = (_mm_set1_ps(lo), _mm_set1_ps(hi));
        let level =
            |p: *const f32| _mm_cvtps_epi32(_mm_min_ps(vhi, _mm_max_ps(vlo, _mm_loadu_ps(p))));
        let mut seen = _mm_setzero_si128();
        let mut step = |i: usize| {
            let e = level(even.as_ptr().add(i));
            let o = odd.map_or(_mm_setzero_si128(), |o| level(o.as_ptr().add(i)));
            seen = _mm_or_si128(seen, _mm_or_si128(e, o));
            _mm_storeu_si128(
                dst.as_mut_ptr().add(i).cast(),
                _mm_or_si128(e, _mm_slli_epi32::<16>(o)),
            );
        };
        let mut i = 0;
        while i + 4 < n {
            step(i);
            i += 4;
        }
        step(n - 4);
        or_lanes(seen)
    }
}

/// The CHW kernel's plan for one geometry: the padded input plane split into its `stride x
/// stride` phases (row and column parity for stride 2), so that every tap of every output
/// reads its phase plane at one fixed offset from the output's flat index.
struct ChwPlan<'g> {
    g: &'g Geometry,
    /// Columns of a phase plane: output row `oy` is at `oy * qw` of the flat output.
    qw: usize,
    phase_len: usize,
    /// Flat outputs: the last row ends at its last valid column.
    n: usize,
    offsets: [usize; 9],
}

impl<'g> ChwPlan<'g> {
    fn new(g: &'g Geometry) -> ChwPlan<'g> {
        let s = g.stride;
        let [ph, pw] = g.padded();
        let (qh, qw) = (ph.div_ceil(s), pw.div_ceil(s));
        let phase_len = qh * qw;
        let [oh, ow] = g.output_hw;
        ChwPlan {
            g,
            qw,
            phase_len,
            n: (oh - 1) * qw + ow,
            offsets: core::array::from_fn(|tap| {
                let (ky, kx) = (tap / 3, tap % 3);
                ((ky % s) * s + kx % s) * phase_len + (ky / s) * qw + kx / s
            }),
        }
    }

    /// `sets` sets of zeroed phase planes (one a channel) and `flats` flat output planes
    /// (every element of those is written before it is read: sized, not zeroed).
    fn scratch<'s>(
        &self,
        scratch: &'s mut (Vec<f32>, Vec<f32>),
        sets: usize,
        flats: usize,
    ) -> (&'s mut [f32], &'s mut [f32]) {
        let s = self.g.stride;
        let phases = zeroed(&mut scratch.0, sets * s * s * self.phase_len);
        let len = flats * self.n;
        scratch.1.resize(scratch.1.len().max(len), 0.0);
        (phases, &mut scratch.1[..len])
    }

    /// Channel `ch`'s input into its phase planes, then its flat output (`self.n` values,
    /// unclamped): 9 multiply-adds an output from the bias, one flat loop vectorised across
    /// the plane whatever its width (6 to 96 here); the columns past the output width are
    /// computed and dropped by the caller.
    #[inline(always)]
    fn channel<const FMA: bool>(&self, a: &Args, ch: usize, phases: &mut [f32], flat: &mut [f32]) {
        self.fill(a, ch, phases);
        let Taps { phases, k, b } = self.taps(a, ch, phases);
        let n = self.n;
        let tap = |t: usize| &phases[self.offsets[t]..][..n];
        // a plain array, not `array::from_fn`: that one is left out of line here, ~100
        // instructions for each of the ~7,000 channels of a MoveNet frame
        let taps = [
            tap(0),
            tap(1),
            tap(2),
            tap(3),
            tap(4),
            tap(5),
            tap(6),
            tap(7),
            tap(8),
        ];
        let flat = &mut flat[..n];
        for i in 0..n {
            let mut acc = b;
            for t in 0..9 {
                acc = madd::<FMA>(k[t], taps[t][i], acc);
            }
            flat[i] = acc;
        }
    }

    /// Channel `ch`'s weights and bias over its phase planes.
    #[inline(always)]
    fn taps<'p>(&self, a: &Args, ch: usize, phases: &'p [f32]) -> Taps<'p> {
        Taps {
            phases,
            k: a.kernel[ch * 9..][..9].try_into().unwrap(),
            b: a.bias[ch],
        }
    }

    /// Channel `ch`'s input into its phase planes (the padding is never written, so it stays
    /// zero for the next channel).
    #[inline(always)]
    fn fill(&self, a: &Args, ch: usize, phases: &mut [f32]) {
        let g = self.g;
        let (s, qw, phase_len) = (g.stride, self.qw, self.phase_len);
        let [h, w] = g.input_hw;
        let [pt, pl] = g.pad_before;
        let src = &a.x[ch * h * w..][..h * w];
        if s == 1 {
            copy_rows(src, w, &mut phases[pt * qw + pl..], qw);
            return;
        }
        split_rows(src, w, pt, pl, phases, qw, phase_len);
    }
}

/// The rows of `src` (`w` values each) into `dst`, one every `stride` values. On x86-64, for
/// rows of at least 4, 4 values a step and the row's last 4 (overlapping the step before when
/// `w` is not a multiple of 4), all rows in one loop: a `copy_from_slice` a row cost a libc
/// call and its checks, ~60 instructions for MoveNet's rows of 6 to 96 values.
#[inline(always)]
fn copy_rows(src: &[f32], w: usize, dst: &mut [f32], stride: usize) {
    let h = src.len() / w;
    assert!(src.len() == h * w && stride >= w && (h == 0 || (h - 1) * stride + w <= dst.len()));
    #[cfg(target_arch = "x86_64")]
    if w >= 4 {
        use core::arch::x86_64::*;
        // SAFETY: SSE is baseline on x86-64; a step reads 4 values of row `r` of `src` from
        // `i <= w - 4` and writes them to `r stride + i`, inside `dst` (checked above).
        unsafe {
            let (from, to) = (src.as_ptr(), dst.as_mut_ptr());
            let copy = |r: usize, i: usize| {
                let v = _mm_loadu_ps(from.add(r * w + i));
                _mm_storeu_ps(to.add(r * stride + i), v);
            };
            for r in 0..h {
                let mut i = 0;
                while i + 4 < w {
                    copy(r, i);
                    i += 4;
                }
                copy(r, w - 4);
            }
        }
        return;
    }
    for (r, row) in src.chunks_exact(w).enumerate() {
        dst[r * stride..][..w].copy_from_slice(row);
    }
}

/// Stride 2: the rows of `src` (`w` values each, `pt` rows and `pl` columns of padding before)
/// into the padded plane's four phases, `phase_len` values each, `qw` a row: padded row `pr`,
/// column `pc` goes to phase `(pr % 2) * 2 + pc % 2`, row `pr / 2`, column `pc / 2`. So a row's
/// values at even positions `2 j` go to one phase at column `(pl / 2) + j` (phase `pl % 2` of
/// its row's pair) and those at odd positions `2 j + 1` to the other at `(pl + 1) / 2 + j`.
/// On x86-64 8 values a step (two loads, two `shufps`), the last step ending at the row's last
/// pair, and an odd row's last value alone; the bounds checked once a row.
#[inline(always)]
fn split_rows(
    src: &[f32],
    w: usize,
    pt: usize,
    pl: usize,
    phases: &mut [f32],
    qw: usize,
    phase_len: usize,
) {
    let h = src.len() / w;
    assert!(src.len() == h * w);
    let (evens, odds) = (w.div_ceil(2), w / 2);
    let (a0, b0) = (pl / 2, pl.div_ceil(2));
    assert!(a0 + evens <= qw && b0 + odds <= qw);
    for (r, row) in src.chunks_exact(w).enumerate() {
        let pr = r + pt;
        let base = (pr % 2) * 2 * phase_len + (pr / 2) * qw;
        let (first, second) = (base, base + phase_len);
        let (to_even, to_odd) = if pl.is_multiple_of(2) {
            (first + a0, second + b0)
        } else {
            (second + a0, first + b0)
        };
        assert!(to_even + evens <= phases.len() && to_odd + odds <= phases.len());
        let mut j = 0;
        #[cfg(target_arch = "x86_64")]
        {
            use core::arch::x86_64::*;
            // SAFETY: SSE is baseline on x86-64; a step at `j` reads `row` below `2 j + 8 <= 2
            // odds <= w` and writes 4 values from `to_even + j` and from `to_odd + j`, `j + 4 <=
            // odds <= evens`, inside `phases` (checked above).
            unsafe {
                let (from, to) = (row.as_ptr(), phases.as_mut_ptr());
                let step = |j: usize| {
                    let lo = _mm_loadu_ps(from.add(2 * j));
                    let hi = _mm_loadu_ps(from.add(2 * j + 4));
                    _mm_storeu_ps(to.add(to_even + j), _mm_shuffle_ps::<0b10_00_10_00>(lo, hi));
                    _mm_storeu_ps(to.add(to_odd + j), _mm_shuffle_ps::<0b11_01_11_01>(lo, hi));
                };
                while 2 * j + 8 <= w {
                    step(j);
                    j += 4;
                }
                // the last whole pairs as one more step ending at them (overlapping the one
                // before): at most the last value of an odd row is left
                if odds >= 4 && j < odds {
                    step(odds - 4);
                    j = odds;
                }
            }
        }
        for i in 2 * j..w {
            let at = if i.is_multiple_of(2) { to_even } else { to_odd };
            phases[at + i / 2] = row[i];
        }
    }
}

/// HWC: `L` channels at a time (4 on SSE, 8 with AVX2), their 9 taps' weights held in
/// registers over the whole image; per output pixel, 9 multiply-adds of `L` lanes from the
/// bias in tap order, then the clamp. The input is read where it is: along each output row,
/// the pixels whose taps are all inside the image take them unchecked from three row
/// pointers, the ones at the border skip the taps in the padding (zeros). The channels past
/// the last whole group, one at a time.
#[inline(always)]
fn hwc<const FMA: bool>(a: &Args, y: &mut [f32]) {
    if FMA {
        hwc_lanes::<FMA, 8>(a, y)
    } else {
        hwc_lanes::<FMA, 4>(a, y)
    }
}

#[inline(always)]
fn hwc_lanes<const FMA: bool, const L: usize>(a: &Args, y: &mut [f32]) {
    let g = a.g;
    let (c, s) = (g.channels, g.stride);
    let ([h, w], [oh, ow]) = (g.input_hw, g.output_hw);
    let [pt, pl] = g.pad_before;
    assert!(a.x.len() == h * w * c && y.len() == oh * ow * c);
    assert!(a.kernel.len() == 9 * c && a.bias.len() == c);
    // the input at tap t of output (oy, ox), if not in the padding
    let tap = |oy: usize, ox: usize, t: usize| g.tap([oy, ox], t).map(|[r, col]| (r * w + col) * c);
    // the outputs whose 3 taps along an axis of n inputs are all inside: o * s >= pad and
    // o * s - pad + 2 < n
    let inner = |pad: usize, n: usize, outs: usize| {
        let first = pad.div_ceil(s);
        let end = if n + pad >= 3 {
            ((n + pad - 3) / s + 1).min(outs)
        } else {
            0
        };
        first..end.max(first)
    };
    let (rows_in, cols_in) = (inner(pt, h, oh), inner(pl, w, ow));
    let groups = c / L;
    let lanes = |v: &[f32], at: usize| -> [f32; L] { v[at..at + L].try_into().unwrap() };
    for c0 in (0..groups).map(|group| group * L) {
        let k: [[f32; L]; 9] = core::array::from_fn(|t| lanes(a.kernel, t * c + c0));
        let bias = lanes(a.bias, c0);
        for oy in 0..oh {
            let row_in = rows_in.contains(&oy);
            let border = match row_in {
                true => (0..cols_in.start).chain(cols_in.end..ow),
                false => (0..ow).chain(ow..ow),
            };
            for ox in border {
                let mut acc = bias;
                for (t, kt) in k.iter().enumerate() {
                    if let Some(at) = tap(oy, ox, t) {
                        let src = lanes(a.x, at + c0);
                        for j in 0..L {
                            acc[j] = madd::<FMA>(kt[j], src[j], acc[j]);
                        }
                    }
                }
                clamp(&mut acc, a.clamp);
                y[(oy * ow + ox) * c + c0..][..L].copy_from_slice(&acc);
            }
            if !row_in || cols_in.is_empty() {
                continue;
            }
            // the interior pixels: tap (ky, kx) of the i-th one is at rows[ky] + i s c + kx c
            let first = ((oy * s - pt) * w + cols_in.start * s - pl) * c + c0;
            let last = first + ((2 * w + 2) * c) + (cols_in.len() - 1) * s * c + L;
            assert!(last <= a.x.len());
            let mut rows: [*const f32; 3] =
                core::array::from_fn(|ky| a.x[first + ky * w * c..].as_ptr());
            let at = (oy * ow + cols_in.start) * c + c0;
            assert!(at + (cols_in.len() - 1) * c + L <= y.len());
            let mut out = y[at..].as_mut_ptr();
            for _ in cols_in.clone() {
                let mut acc = bias;
                for (row, kr) in rows.iter().zip(k.chunks_exact(3)) {
                    for (kx, kt) in kr.iter().enumerate() {
                        // SAFETY: at most the last interior pixel's last tap, which ends at
                        // `last` <= x.len() (checked above)
                        let src = unsafe { row.add(kx * c).cast::<[f32; L]>().read_unaligned() };
                        for j in 0..L {
                            acc[j] = madd::<FMA>(kt[j], src[j], acc[j]);
                        }
                    }
                }
                clamp(&mut acc, a.clamp);
                // SAFETY: at most the last interior pixel's L outputs, inside `y` (above)
                unsafe { out.cast::<[f32; L]>().write_unaligned(acc) };
                // the next interior pixel's (past the last one's only when done)
                out = out.wrapping_add(c);
                rows = rows.map(|row| row.wrapping_add(s * c));
            }
        }
    }
    for ch in groups * L..c {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = a.bias[ch];
                for t in 0..9 {
                    if let Some(at) = tap(oy, ox, t) {
                        acc = madd::<FMA>(a.kernel[t * c + ch], a.x[at + ch], acc);
                    }
                }
                let o = &mut y[(oy * ow + ox) * c + ch..][..1];
                o[0] = acc;
                clamp(o, a.clamp);
            }
        }
    }
}

/// `src` into `dst`, clamped as [`clamp`] does, in one pass (a row copy, then the clamp,
/// cost a libc call and a second pass per row). The SSE build takes 4 values a step and ends
/// with the row's last 4 (overlapping the step before when the width is not a multiple of 4):
/// MoveNet's rows of 6 and 12 went one value at a time after the compiler's 8-value loop.
#[inline(always)]
fn copy_clamped<const FMA: bool>(dst: &mut [f32], src: &[f32], lo_hi: Option<(f32, f32)>) {
    #[cfg(target_arch = "x86_64")]
    if !FMA && dst.len() >= 4 {
        return copy_clamped_sse(dst, src, lo_hi);
    }
    match lo_hi {
        Some((lo, hi)) => {
            for (d, &v) in dst.iter_mut().zip(src) {
                let x = if v < lo { lo } else { v };
                *d = if x > hi { hi } else { x };
            }
        }
        None => {
            for (d, &v) in dst.iter_mut().zip(src) {
                *d = v;
            }
        }
    }
}

/// [`copy_clamped`] 4 values a step for rows of at least 4: `maxps(lo, v)` then `minps(hi,
/// x)` are [`clamp`]'s comparisons (each gives its second operand, the value, when it is NaN).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn copy_clamped_sse(dst: &mut [f32], src: &[f32], lo_hi: Option<(f32, f32)>) {
    use core::arch::x86_64::*;
    /// `f` of every 4 values of `src` into `dst`, the last 4 included.
    #[inline(always)]
    fn run(dst: &mut [f32], src: &[f32], f: impl Fn(__m128) -> __m128) {
        let n = dst.len();
        assert!(n >= 4 && src.len() >= n);
        let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
        // SAFETY: SSE is baseline on x86-64; every load and store takes 4 values from an
        // index `<= n - 4`, inside `src` and `dst` (checked above).
        unsafe {
            let mut i = 0;
            while i + 4 < n {
                _mm_storeu_ps(d.add(i), f(_mm_loadu_ps(s.add(i))));
                i += 4;
            }
            _mm_storeu_ps(d.add(n - 4), f(_mm_loadu_ps(s.add(n - 4))));
        }
    }
    match lo_hi {
        Some((lo, hi)) => {
            // SAFETY: SSE is baseline on x86-64
            let (lo, hi) = unsafe { (_mm_set1_ps(lo), _mm_set1_ps(hi)) };
            // SAFETY: as above
            run(dst, src, |v| unsafe { _mm_min_ps(hi, _mm_max_ps(lo, v)) })
        }
        None => run(dst, src, |v| v),
    }
}

/// `max(lo)` then `min(hi)`, as tract's Max+Min chain (and ONNX Clip) computes it. Written as
/// comparisons, which compile to one SSE `maxps` and `minps` per 4 values (`f32::max` adds a
/// NaN blend to each: ~2.5 instead of 0.5 instructions a value on the NAO); a NaN stays NaN.
#[inline(always)]
fn clamp(o: &mut [f32], lo_hi: Option<(f32, f32)>) {
    if let Some((lo, hi)) = lo_hi {
        for v in o.iter_mut() {
            let x = if *v < lo { lo } else { *v };
            *v = if x > hi { hi } else { x };
        }
    }
}

impl Op for Depthwise3x3 {
    fn name(&self) -> StaticName {
        "RefsenseDepthwise3x3".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![
            format!(
                "{:?} c={} {:?}->{:?} stride {} pad {:?} clamp {:?}",
                self.geometry.layout,
                self.geometry.channels,
                self.geometry.input_hw,
                self.geometry.output_hw,
                self.geometry.stride,
                self.geometry.pad_before,
                self.clamp
            ),
            match &self.pairs {
                Some(p) => format!(
                    "output as integer pairs, the clamp's top {} levels",
                    p.x_levels
                ),
                None => "output f32".into(),
            },
        ])
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    op_as_typed_op!();
}

impl EvalOp for Depthwise3x3 {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        if let Some(p) = &self.pairs {
            let x = args_1!(inputs);
            self.output_shape(x.shape())?;
            // SAFETY: `run_pairs` writes every element before anything reads the tensor.
            let mut y =
                unsafe { Tensor::uninitialized_aligned::<i32>(&[p.layout.ints()], Pairs::ALIGN)? };
            self.run_pairs(
                x.try_as_plain_ram()?.as_slice::<f32>()?,
                y.try_as_plain_ram_mut()?.as_slice_mut::<i32>()?,
            )?;
            return Ok(tvec!(y.into_tvalue()));
        }
        super::eval_f32(
            inputs,
            |shape| self.output_shape(shape),
            |x, _, y| self.run(x, y),
        )
    }
}

impl Depthwise3x3 {
    /// The output shape for an input of `shape`, which must match the geometry.
    fn output_shape(&self, shape: &[usize]) -> TractResult<TVec<usize>> {
        let g = &self.geometry;
        let (c, [h, w], [oh, ow]) = (g.channels, g.input_hw, g.output_hw);
        let (want, out): (TVec<usize>, TVec<usize>) = match g.layout {
            Layout::Chw => (tvec!(c, h, w), tvec!(c, oh, ow)),
            Layout::Hwc => (tvec!(h, w, c), tvec!(oh, ow, c)),
        };
        match shape.len() {
            3 if shape == &*want => Ok(out),
            4 if shape[0] == 1 && shape[1..] == *want => {
                Ok(std::iter::once(1).chain(out).collect())
            }
            _ => bail!("RefsenseDepthwise3x3 {g:?}: input shape {shape:?}"),
        }
    }
}

impl TypedOp for Depthwise3x3 {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let facts = super::f32_output_fact(inputs, "RefsenseDepthwise3x3", |shape| {
            self.output_shape(shape)
        })?;
        Ok(match &self.pairs {
            Some(p) => tvec!(i32::fact([p.layout.ints()])),
            None => facts,
        })
    }

    as_op!();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct 3x3 depthwise conv, zero outside the input.
    fn naive(
        g: &Geometry,
        x: &[f32],
        k_ct: &[f32],
        b: &[f32],
        clamp: Option<(f32, f32)>,
    ) -> Vec<f32> {
        let c = g.channels;
        let ([h, w], [oh, ow]) = (g.input_hw, g.output_hw);
        let at = |ch: usize, r: usize, col: usize| match g.layout {
            Layout::Chw => (ch * h + r) * w + col,
            Layout::Hwc => (r * w + col) * c + ch,
        };
        let out_at = |ch: usize, r: usize, col: usize| match g.layout {
            Layout::Chw => (ch * oh + r) * ow + col,
            Layout::Hwc => (r * ow + col) * c + ch,
        };
        let mut y = vec![0.0; c * oh * ow];
        for ch in 0..c {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = f64::from(b[ch]);
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let r = (oy * g.stride + ky) as isize - g.pad_before[0] as isize;
                            let col = (ox * g.stride + kx) as isize - g.pad_before[1] as isize;
                            if r < 0 || col < 0 || r >= h as isize || col >= w as isize {
                                continue;
                            }
                            let v = x[at(ch, r as usize, col as usize)];
                            acc += f64::from(k_ct[ch * 9 + ky * 3 + kx]) * f64::from(v);
                        }
                    }
                    let mut v = acc as f32;
                    if let Some((lo, hi)) = clamp {
                        v = v.max(lo).min(hi);
                    }
                    y[out_at(ch, oy, ox)] = v;
                }
            }
        }
        y
    }

    fn values(n: usize, seed: f32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed) * 0.731).sin() * 2.5)
            .collect()
    }

    /// Every geometry both builds (portable and, where the CPU has it, AVX2+FMA) against the
    /// direct conv: strides 1 and 2, odd and even sizes, non-square planes, 0-2 padding before,
    /// channel counts that are and are not multiples of 8, with and without the clamp.
    #[test]
    fn both_builds_match_the_direct_conv() {
        let mut cases = 0;
        for layout in [Layout::Chw, Layout::Hwc] {
            for stride in [1, 2] {
                for (h, w) in [(1, 1), (2, 3), (5, 7), (6, 6), (9, 4), (16, 11)] {
                    for pad in [[0, 0], [1, 1], [0, 1], [2, 1]] {
                        for c in [1, 3, 8, 13] {
                            // output size with pad `pad` before and enough after (SAME-like)
                            let out = |n: usize, p: usize| (n + p).div_ceil(stride);
                            let g = Geometry {
                                layout,
                                channels: c,
                                input_hw: [h, w],
                                output_hw: [out(h, pad[0]), out(w, pad[1])],
                                stride,
                                pad_before: pad,
                            };
                            if g.check().is_err() {
                                continue;
                            }
                            let x = values(c * h * w, 0.3);
                            let k_ct = values(9 * c, 7.0);
                            let b = values(c, 11.0);
                            for clamp in [None, Some((0.0, 1.5))] {
                                let want = naive(&g, &x, &k_ct, &b, clamp);
                                let kernel = match layout {
                                    Layout::Chw => k_ct.clone(),
                                    Layout::Hwc => {
                                        (0..9 * c).map(|i| k_ct[(i % c) * 9 + i / c]).collect()
                                    }
                                };
                                let args = Args {
                                    g: &g,
                                    x: &x,
                                    kernel: &kernel,
                                    bias: &b,
                                    clamp,
                                };
                                let mut scratch = (vec![7.0; 3], vec![-1.0; 5]);
                                let mut got = vec![f32::NAN; want.len()];
                                run_layout::<false>(&args, &mut got, &mut scratch);
                                assert_close(&got, &want, &format!("portable {g:?} {clamp:?}"));
                                #[cfg(target_arch = "x86_64")]
                                if std::arch::is_x86_feature_detected!("avx2")
                                    && std::arch::is_x86_feature_detected!("fma")
                                {
                                    got.fill(f32::NAN);
                                    // SAFETY: checked just above
                                    unsafe { dispatch_avx2_fma(&args, &mut got, &mut scratch) };
                                    assert_close(&got, &want, &format!("avx2 {g:?} {clamp:?}"));
                                }
                                cases += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(cases > 300, "{cases} cases");
    }

    /// The integer pairs of every CHW geometry as above (channel counts odd and even, widths
    /// under 4 and not multiples of 4): the SSE rows are the lane form's bit for bit, and each
    /// integer is the direct conv's value scaled, clamped and rounded, within one level (the
    /// kernel is scaled before the sums, so their rounding differs).
    #[test]
    fn integer_pairs_are_the_scaled_clamped_conv() {
        let mut cases = 0;
        for stride in [1, 2] {
            for (h, w) in [(1, 1), (2, 3), (5, 7), (6, 6), (9, 4), (16, 11), (3, 16)] {
                for pad in [[0, 0], [1, 1], [2, 1]] {
                    for c in [1, 2, 3, 5, 8] {
                        let out = |n: usize, p: usize| (n + p).div_ceil(stride);
                        let g = Geometry {
                            layout: Layout::Chw,
                            channels: c,
                            input_hw: [h, w],
                            output_hw: [out(h, pad[0]), out(w, pad[1])],
                            stride,
                            pad_before: pad,
                        };
                        if g.check().is_err() {
                            continue;
                        }
                        let (x, k, b) =
                            (values(c * h * w, 0.3), values(9 * c, 7.0), values(c, 11.0));
                        let (lo, hi, levels) = (0.25, 1.5, 4000);
                        let want = naive(&g, &x, &k, &b, Some((lo, hi)));
                        let dw = Depthwise3x3::new(g, k, b, Some((lo, hi)))
                            .unwrap()
                            .writing_pairs(levels)
                            .unwrap();
                        let p = dw.pairs.as_ref().unwrap();
                        let args = Args {
                            g: &g,
                            x: &x,
                            kernel: &p.kernel,
                            bias: &p.bias,
                            clamp: Some((p.lo, p.hi)),
                        };
                        let mut scratch = (vec![7.0; 3], vec![-1.0; 5]);
                        let mut lanes = vec![-1; p.layout.ints()];
                        let seen = chw_pairs(&args, p.layout, &mut lanes, &mut scratch, false);
                        let mut sse = vec![-1; p.layout.ints()];
                        let sse_seen = chw_pairs(&args, p.layout, &mut sse, &mut scratch, true);
                        assert_eq!((sse, sse_seen), (lanes.clone(), seen), "{g:?}");
                        assert!(seen >= 0, "{g:?}: the NaN flag {seen:#x}");
                        let [oh, ow] = g.output_hw;
                        let pixels = oh * ow;
                        for (pair, row) in lanes.chunks(p.layout.padded).enumerate() {
                            if pair == p.layout.rows {
                                // the trailer: not the rows' writer's
                                assert_eq!(row, [-1; 4], "{g:?}");
                                continue;
                            }
                            for (px, &v) in row.iter().enumerate() {
                                for (half, level) in [(0, v as i16), (1, (v >> 16) as i16)] {
                                    let ch = 2 * pair + half;
                                    let scaled = match (ch < c, px < pixels) {
                                        (true, true) => want[ch * pixels + px] * levels as f32 / hi,
                                        _ => 0.0,
                                    };
                                    assert!(
                                        (f32::from(level) - scaled).abs() <= 1.0,
                                        "{g:?}: channel {ch} pixel {px}: {level} vs {scaled}"
                                    );
                                }
                            }
                        }
                        cases += 1;
                    }
                }
            }
        }
        assert!(cases > 150, "{cases} cases");
    }

    /// A NaN anywhere in the input sets the flag's sign bit; infinities are clamped.
    #[test]
    fn a_nan_input_sets_the_pairs_flag() {
        let g = Geometry {
            layout: Layout::Chw,
            channels: 3,
            input_hw: [6, 6],
            output_hw: [6, 6],
            stride: 1,
            pad_before: [1, 1],
        };
        let dw = Depthwise3x3::new(g, values(27, 1.0), values(3, 2.0), Some((0.0, 6.0)))
            .unwrap()
            .writing_pairs(1000)
            .unwrap();
        let len = dw.pairs.as_ref().unwrap().layout.ints();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for at in [0, 17, 35, 36, 107] {
                let mut x = values(108, 0.5);
                x[at] = bad;
                let mut y = vec![0; len];
                dw.run_pairs(&x, &mut y).unwrap();
                let flagged = y[len - 4] < 0;
                assert_eq!(flagged, bad.is_nan(), "{bad} at {at}");
                // the step the 1x1 conv scales by: the clamp's bound over the levels
                assert_eq!(y[len - 3..], [(6.0f32 / 1000.0).to_bits() as i32, 0, 0]);
            }
        }
    }

    fn assert_close(got: &[f32], want: &[f32], what: &str) {
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-5 * (1.0 + w.abs()),
                "{what}: [{i}] {g} vs {w}"
            );
        }
    }

    #[test]
    fn geometry_outside_the_kernel_is_refused() {
        let g = Geometry {
            layout: Layout::Chw,
            channels: 4,
            input_hw: [8, 8],
            output_hw: [8, 8],
            stride: 3,
            pad_before: [1, 1],
        };
        assert!(g.check().is_err());
        let g = Geometry {
            stride: 1,
            output_hw: [12, 8],
            ..g
        };
        assert!(g.check().is_err());
        let g = Geometry {
            output_hw: [8, 8],
            ..g
        };
        assert!(g.check().is_ok());
        assert!(Depthwise3x3::new(g, vec![0.0; 35], vec![0.0; 4], None).is_err());
        assert!(Depthwise3x3::new(g, vec![0.0; 36], vec![0.0; 3], None).is_err());
    }
}
