//! The runner's kernels: one function per step kind, four frames in the lanes of every vector;
//! SSE forms on x86-64 equal to the per-lane forms (the arm64 path) bit for bit.

use super::{LANES, Step, Unary, V};

/// The source buffer (read) and the destination buffer (written) of one step.
fn pair(bufs: &mut [Vec<V>], src: usize, dst: usize) -> (&[V], &mut [V]) {
    assert_ne!(src, dst, "a step writes a buffer of its own");
    if src < dst {
        let (a, b) = bufs.split_at_mut(dst);
        (&a[src], &mut b[0])
    } else {
        let (a, b) = bufs.split_at_mut(src);
        (&b[0], &mut a[dst])
    }
}

pub(super) fn run_step(step: &Step, bufs: &mut [Vec<V>]) {
    match *step {
        Step::SliceLast {
            src,
            dst,
            outer,
            len_in,
            start,
            len_out,
        } => {
            let (x, y) = pair(bufs, src, dst);
            for o in 0..outer {
                y[o * len_out..(o + 1) * len_out]
                    .copy_from_slice(&x[o * len_in + start..o * len_in + start + len_out]);
            }
        }
        Step::MaxPool {
            src,
            dst,
            channels,
            len_in,
            kernel,
            stride,
            len_out,
        } => {
            let (x, y) = pair(bufs, src, dst);
            for c in 0..channels {
                for t in 0..len_out {
                    let window = &x[c * len_in + t * stride..c * len_in + t * stride + kernel];
                    let mut m = window[0];
                    for v in &window[1..] {
                        for l in 0..LANES {
                            m[l] = m[l].max(v[l]);
                        }
                    }
                    y[c * len_out + t] = m;
                }
            }
        }
        Step::Conv {
            src,
            dst,
            cin,
            len_in,
            cout,
            k,
            ref w,
            ref b,
        } => {
            let (x, y) = pair(bufs, src, dst);
            conv1d(x, cin, len_in, w, b, cout, k, y);
        }
        Step::Unary { src, dst, op } => {
            let (x, y) = pair(bufs, src, dst);
            unary(op, x, y);
        }
        Step::Add { a, b, dst } => binary(bufs, a, b, dst, add),
        Step::Sub { a, b, dst } => binary(bufs, a, b, dst, sub),
        Step::ReduceMaxLast {
            src,
            dst,
            channels,
            len,
        } => {
            let (x, y) = pair(bufs, src, dst);
            for c in 0..channels {
                let mut m = x[c * len];
                for v in &x[c * len + 1..(c + 1) * len] {
                    for l in 0..LANES {
                        m[l] = m[l].max(v[l]);
                    }
                }
                y[c] = m;
            }
        }
        Step::Dense {
            src,
            dst,
            inputs,
            outputs,
            ref w,
            ref b,
        } => {
            let (x, y) = pair(bufs, src, dst);
            for o in 0..outputs {
                let mut acc = V::splat(b[o]);
                for (i, xv) in x[..inputs].iter().enumerate() {
                    let wv = w[o * inputs + i];
                    for l in 0..LANES {
                        acc[l] += wv * xv[l];
                    }
                }
                y[o] = acc;
            }
        }
    }
}

fn binary(bufs: &mut [Vec<V>], a: usize, b: usize, dst: usize, f: impl Fn(V, V) -> V) {
    let mut out = std::mem::take(&mut bufs[dst]);
    for ((o, p), q) in out.iter_mut().zip(&bufs[a]).zip(&bufs[b]) {
        *o = f(*p, *q);
    }
    bufs[dst] = out;
}

/// `p + q`, lane by lane (SSE on x86-64).
#[inline(always)]
fn add(p: V, q: V) -> V {
    #[cfg(target_arch = "x86_64")]
    return sse::add(p, q);
    #[cfg(not(target_arch = "x86_64"))]
    return V(core::array::from_fn(|l| p[l] + q[l]));
}

/// `p - q`, lane by lane (SSE on x86-64).
#[inline(always)]
fn sub(p: V, q: V) -> V {
    #[cfg(target_arch = "x86_64")]
    return sse::sub(p, q);
    #[cfg(not(target_arch = "x86_64"))]
    return V(core::array::from_fn(|l| p[l] - q[l]));
}

/// The elementwise steps in SSE (baseline on x86-64): the same operations in the same order as
/// their per-lane forms in [`unary`], so the results are bit for bit the same (a test sweeps
/// them), in a fraction of the instructions: the compiler left those per-lane loops, with
/// `f32::max`'s NaN rule and `clamp`'s checks, at ~59 instructions for one vector ELU.
#[cfg(target_arch = "x86_64")]
mod sse {
    use super::V;
    use core::arch::x86_64::{
        __m128, _mm_add_epi32, _mm_add_ps, _mm_castps_si128, _mm_castsi128_ps, _mm_load_ps,
        _mm_max_ps, _mm_min_ps, _mm_mul_ps, _mm_set1_epi32, _mm_set1_ps, _mm_setzero_ps,
        _mm_slli_epi32, _mm_store_ps, _mm_sub_epi32, _mm_sub_ps,
    };

    #[inline(always)]
    fn ld(v: &V) -> __m128 {
        // SAFETY: V is 16-byte aligned and holds 4 floats: one aligned __m128.
        unsafe { _mm_load_ps(v.0.as_ptr()) }
    }

    #[inline(always)]
    fn st(x: __m128) -> V {
        let mut v = V::default();
        // SAFETY: as in `ld`.
        unsafe { _mm_store_ps(v.0.as_mut_ptr(), x) };
        v
    }

    #[inline(always)]
    pub fn add(a: V, b: V) -> V {
        // SAFETY: SSE register arithmetic, baseline on every x86-64 CPU.
        st(unsafe { _mm_add_ps(ld(&a), ld(&b)) })
    }

    #[inline(always)]
    pub fn sub(a: V, b: V) -> V {
        // SAFETY: SSE register arithmetic, baseline on every x86-64 CPU.
        st(unsafe { _mm_sub_ps(ld(&a), ld(&b)) })
    }

    /// [`super::exp`], four lanes at once. `clamp` keeps NaN: `minps`/`maxps` return their
    /// second operand when one is NaN, so x goes second.
    #[inline(always)]
    fn exp(x: __m128) -> __m128 {
        use super::exp_consts::*;
        // SAFETY: SSE and SSE2 register arithmetic, baseline on every x86-64 CPU.
        unsafe {
            let x = _mm_min_ps(_mm_set1_ps(HI), _mm_max_ps(_mm_set1_ps(LO), x));
            let t = _mm_add_ps(_mm_mul_ps(x, _mm_set1_ps(LOG2E)), _mm_set1_ps(ROUND));
            let n = _mm_sub_ps(t, _mm_set1_ps(ROUND));
            let r = _mm_sub_ps(
                _mm_sub_ps(x, _mm_mul_ps(n, _mm_set1_ps(LN2_HI))),
                _mm_mul_ps(n, _mm_set1_ps(LN2_LO)),
            );
            let mut p = _mm_set1_ps(P[0]);
            for c in &P[1..] {
                p = _mm_add_ps(_mm_mul_ps(p, r), _mm_set1_ps(*c));
            }
            let er = _mm_add_ps(
                _mm_add_ps(_mm_mul_ps(_mm_mul_ps(p, r), r), r),
                _mm_set1_ps(1.0),
            );
            let bits = _mm_sub_epi32(_mm_castps_si128(t), _mm_set1_epi32(ROUND_BITS as i32));
            let scale = _mm_slli_epi32::<23>(_mm_add_epi32(bits, _mm_set1_epi32(127)));
            _mm_mul_ps(er, _mm_castsi128_ps(scale))
        }
    }

    pub fn relu(x: &[V], y: &mut [V]) {
        for (o, i) in y.iter_mut().zip(x) {
            // SAFETY: SSE register arithmetic, baseline on every x86-64 CPU.
            *o = st(unsafe { _mm_max_ps(ld(i), _mm_setzero_ps()) });
        }
    }

    pub fn exp_all(x: &[V], y: &mut [V]) {
        for (o, i) in y.iter_mut().zip(x) {
            *o = st(exp(ld(i)));
        }
    }

    /// `max(v, 0) + (exp(min(v, 0)) - 1)`; `f32::max`/`min` against 0 give 0 for NaN, as
    /// `maxps`/`minps` with 0 second do.
    pub fn elu(x: &[V], y: &mut [V]) {
        for (o, i) in y.iter_mut().zip(x) {
            // SAFETY: SSE register arithmetic, baseline on every x86-64 CPU.
            *o = st(unsafe {
                let (v, zero) = (ld(i), _mm_setzero_ps());
                let e = _mm_sub_ps(exp(_mm_min_ps(v, zero)), _mm_set1_ps(1.0));
                _mm_add_ps(_mm_max_ps(v, zero), e)
            });
        }
    }
}

pub(super) fn unary(op: Unary, x: &[V], y: &mut [V]) {
    match op {
        #[cfg(target_arch = "x86_64")]
        Unary::Relu => sse::relu(x, y),
        #[cfg(target_arch = "x86_64")]
        Unary::Exp => sse::exp_all(x, y),
        #[cfg(target_arch = "x86_64")]
        Unary::Elu => sse::elu(x, y),
        _ => unary_lanes(op, x, y),
    }
}

/// The elementwise steps lane by lane: the definition (and the arm64 path) that the SSE forms
/// equal bit for bit.
pub(super) fn unary_lanes(op: Unary, x: &[V], y: &mut [V]) {
    macro_rules! each {
        (|$v:ident| $e:expr) => {
            for (o, i) in y.iter_mut().zip(x) {
                for l in 0..LANES {
                    let $v = i[l];
                    o[l] = $e;
                }
            }
        };
    }
    match op {
        Unary::Relu => each!(|v| v.max(0.0)),
        Unary::Exp => each!(|v| exp(v)),
        Unary::Sigmoid => each!(|v| 1.0 / (1.0 + exp(-v))),
        Unary::Tanh => each!(|v| v.tanh()),
        Unary::Clip(lo, hi) => each!(|v| v.max(lo).min(hi)),
        Unary::AddScalar(c) => each!(|v| v + c),
        Unary::ScalarMinus(c) => each!(|v| c - v),
        // Branch-free, as the ONNX graph spells it (`relu(x) + exp(min(x, 0)) - 1`), so the
        // lanes stay in one vector. Equal to the branching definition: `exp(0)` is exactly 1,
        // so a positive lane adds exactly 0.
        Unary::Elu => each!(|v| v.max(0.0) + (exp(v.min(0.0)) - 1.0)),
    }
}

/// Output channels kept in registers at once by [`conv1d`] (8 accumulators of 4 lanes: half of
/// SSE's 16 registers).
pub(super) const CO_BLOCK: usize = 8;

/// A conv's weights as [`conv1d`] reads them: blocks of [`CO_BLOCK`] output channels (the
/// last one padded with zeros), inside a block `[ci][j][c]`, each weight broadcast to all lanes
/// so that a multiply takes it straight from memory; the bias padded the same way.
pub(super) fn pack_conv(
    w: &[f32],
    b: &[f32],
    cout: usize,
    cin: usize,
    k: usize,
) -> (Vec<V>, Vec<f32>) {
    let blocks = cout.div_ceil(CO_BLOCK);
    let mut packed = vec![V::default(); blocks * cin * k * CO_BLOCK];
    for co in 0..cout {
        let (cb, c) = (co / CO_BLOCK, co % CO_BLOCK);
        for ci in 0..cin {
            for j in 0..k {
                packed[((cb * cin + ci) * k + j) * CO_BLOCK + c] =
                    V::splat(w[(co * cin + ci) * k + j]);
            }
        }
    }
    let mut bias = b.to_vec();
    bias.resize(blocks * CO_BLOCK, 0.0);
    (packed, bias)
}

/// `y[co][t] = b[co] + sum_ci sum_j w[co][ci][j] * x[ci][t + j]`, every lane at once, with
/// `w` and `b` from [`pack_conv`], one block of [`CO_BLOCK`] output channels at a time.
#[allow(clippy::too_many_arguments)]
pub(super) fn conv1d(
    x: &[V],
    cin: usize,
    len_in: usize,
    w: &[V],
    b: &[f32],
    cout: usize,
    k: usize,
    y: &mut [V],
) {
    let len_out = len_in - k + 1;
    assert!(k >= 1 && x.len() >= cin * len_in && y.len() >= cout * len_out);
    for cb in 0..cout.div_ceil(CO_BLOCK) {
        let wb = &w[cb * cin * k * CO_BLOCK..(cb + 1) * cin * k * CO_BLOCK];
        let bias: &[f32; CO_BLOCK] = b[cb * CO_BLOCK..(cb + 1) * CO_BLOCK]
            .try_into()
            .expect("CO_BLOCK biases");
        let channels = CO_BLOCK.min(cout - cb * CO_BLOCK);
        let yb = &mut y[cb * CO_BLOCK * len_out..(cb * CO_BLOCK + channels) * len_out];
        let block = ConvBlock {
            x: &x[..cin * len_in],
            cin,
            len_in,
            w: wb,
            bias,
            k,
        };
        #[cfg(target_arch = "x86_64")]
        block.run_sse(yb);
        #[cfg(not(target_arch = "x86_64"))]
        block.run(yb);
    }
}

/// One block of [`CO_BLOCK`] output channels of a conv: for each output position the block's
/// accumulators stay in registers over the whole `ci`, `j` sum, each input value is loaded
/// once and each multiply-add is a vector multiply (weight from memory) and an add.
pub(super) struct ConvBlock<'a> {
    /// `[cin][len_in]`.
    pub(super) x: &'a [V],
    pub(super) cin: usize,
    pub(super) len_in: usize,
    /// `[ci][j][c]`, `cin * k * CO_BLOCK`.
    pub(super) w: &'a [V],
    pub(super) bias: &'a [f32; CO_BLOCK],
    pub(super) k: usize,
}

impl ConvBlock<'_> {
    /// Portable form (what LLVM vectorises for NEON on arm64); the x86-64 kernel is checked
    /// bit for bit against it.
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    pub(super) fn run(&self, y: &mut [V]) {
        let (k, len_in) = (self.k, self.len_in);
        let len_out = len_in - k + 1;
        let channels = y.len() / len_out;
        for t in 0..len_out {
            let mut acc: [V; CO_BLOCK] = core::array::from_fn(|c| V::splat(self.bias[c]));
            for ci in 0..self.cin {
                let xs = &self.x[ci * len_in + t..ci * len_in + t + k];
                let wc = &self.w[ci * k * CO_BLOCK..(ci + 1) * k * CO_BLOCK];
                for (v, wj) in xs.iter().zip(wc.chunks_exact(CO_BLOCK)) {
                    let wj: &[V; CO_BLOCK] = wj.try_into().expect("CO_BLOCK weights");
                    for c in 0..CO_BLOCK {
                        for l in 0..LANES {
                            acc[c][l] += wj[c][l] * v[l];
                        }
                    }
                }
            }
            for (c, a) in acc.iter().enumerate().take(channels) {
                y[c * len_out + t] = *a;
            }
        }
    }

    /// The same sums in the same order with SSE intrinsics (SSE2 is part of x86-64, so every
    /// x86-64 CPU, the NAO's Atom included, runs it). Written out because the compiler's
    /// vectorisation of [`Self::run`] is fragile: it spent ~150 k instructions per 4-channel
    /// frame on index arithmetic and bounds checks, and small changes to it spilled the
    /// accumulators. Here the inner loop is a load per input value and a load-multiply-add per
    /// weight, nothing else.
    #[cfg(target_arch = "x86_64")]
    fn run_sse(&self, y: &mut [V]) {
        use core::arch::x86_64::{_mm_add_ps, _mm_load_ps, _mm_mul_ps, _mm_set1_ps, _mm_store_ps};
        let (k, len_in, cin) = (self.k, self.len_in, self.cin);
        let len_out = len_in - k + 1;
        let channels = y.len() / len_out;
        // What the pointer walks below rely on.
        assert!(k >= 1 && len_out >= 1 && (1..=CO_BLOCK).contains(&channels));
        assert!(self.x.len() == cin * len_in && self.w.len() == cin * k * CO_BLOCK);
        assert!(y.len() == channels * len_out);
        let x = self.x.as_ptr().cast::<f32>();
        let w = self.w.as_ptr().cast::<f32>();
        for t in 0..len_out {
            // SAFETY: SSE2 is baseline on x86-64. V is 16-byte aligned and LANES = 4 floats, so
            // every `V` is one aligned __m128. Reads: x[ci * len_in + t + j] for ci < cin,
            // j < k, and t + j <= len_out - 1 + k - 1 = len_in - 1, inside x (asserted
            // length cin * len_in); w[(ci * k + j) * CO_BLOCK + c] < cin * k * CO_BLOCK = w's
            // asserted length. Writes: y[c * len_out + t] for c < channels, inside y.
            unsafe {
                let mut acc: [_; CO_BLOCK] = core::array::from_fn(|c| _mm_set1_ps(self.bias[c]));
                let mut wp = w;
                for ci in 0..cin {
                    let xp = x.add((ci * len_in + t) * LANES);
                    for j in 0..k {
                        let v = _mm_load_ps(xp.add(j * LANES));
                        for (c, a) in acc.iter_mut().enumerate() {
                            *a = _mm_add_ps(*a, _mm_mul_ps(_mm_load_ps(wp.add(c * LANES)), v));
                        }
                        wp = wp.add(CO_BLOCK * LANES);
                    }
                }
                let yp = y.as_mut_ptr().cast::<f32>();
                for (c, a) in acc.iter().enumerate().take(channels) {
                    _mm_store_ps(yp.add((c * len_out + t) * LANES), *a);
                }
            }
        }
    }
}

/// The constants of [`exp`] (and of its SSE form).
mod exp_consts {
    pub const LO: f32 = -87.0;
    pub const HI: f32 = 88.0;
    pub const LOG2E: f32 = std::f32::consts::LOG2_E;
    pub const LN2_HI: f32 = 0.693_359_4;
    pub const LN2_LO: f32 = -2.121_944_4e-4;
    /// Adding and subtracting 1.5 * 2^23 rounds to the nearest integer (round-to-even).
    pub const ROUND: f32 = 12_582_912.0;
    /// The bits of ROUND: `bits(t) - ROUND_BITS` is `n` as an integer.
    pub const ROUND_BITS: u32 = 0x4B40_0000;
    /// `e^r ~ 1 + r + r^2 p(r)`, p by Horner from the highest power.
    pub const P: [f32; 6] = [
        1.987_569_1e-4,
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ];
}

/// `e^x` in single precision without a branch or a libm call, so loops over it vectorise
/// (Cephes' `expf`: `x = n ln 2 + r`, a degree-6 polynomial for `e^r`, `2^n` built in the
/// exponent bits). Relative error below 2e-7 over [-87, 88]; below -87 it returns ~1e-38
/// (the true value underflows), above 88 a large finite value; NaN stays NaN.
#[inline(always)]
pub(super) fn exp(x: f32) -> f32 {
    use exp_consts::*;
    let x = x.clamp(LO, HI);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = ((((P[0] * r + P[1]) * r + P[2]) * r + P[3]) * r + P[4]) * r + P[5];
    let er = p * r * r + r + 1.0;
    // 2^n from n's integer bits (|n| <= 127), in integer lanes: no float-to-int conversion.
    let scale = f32::from_bits(t.to_bits().wrapping_sub(ROUND_BITS).wrapping_add(127) << 23);
    er * scale
}
