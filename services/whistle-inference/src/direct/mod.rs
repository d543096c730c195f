//! The whistle CKCNN without tract: a small interpreter of the exported model's ONNX graph,
//! for the CPUs that matter (the NAO's SSE-only Atom, the HSL's arm64 boards).
//!
//! tract runs the model as a general graph: on the SSE path its plan costs ~2.4 M instructions
//! per frame for ~0.17 M multiply-adds. This module takes the same ONNX file and runs its few
//! op kinds (`Slice`, `Unsqueeze`, `MaxPool`, `Conv` 1-D, `Relu`, `Clip`, `Exp`, `Add`, `Sub`,
//! `ReduceMax`, `Gemm`, `Sigmoid`, `Tanh`, `Constant`) with the batch as the SIMD lanes: four
//! frames (the four microphones of one STFT frame) go through every op together as `[f32; 4]`
//! values, so each multiply-add of one frame is one 4-wide vector operation, whatever the
//! layer's length, with no packing and no dispatch per op. The convolution keeps blocks of
//! outputs in registers; `exp` is a branch-free polynomial that the compiler vectorises.
//!
//! The graph is interpreted as it is in the file (values, shapes and order), not matched
//! against an expected model, so every CKCNN variant exported by `models/whistle/export.py`
//! runs; anything else (another op, a padded or strided conv, a slice over the batch) is
//! refused at load with the node named, and [`crate::model::WhistleModel`] keeps tract.
//! `WhistleModel` also runs both on a fixed set of frames at load and uses this one only when
//! they agree to 1e-5.

use std::path::Path;

use anyhow::Context as _;
use tract_onnx::prelude::Framework as _;

mod build;
mod kernels;

use kernels::run_step;

/// Frames per vector: the batch dimension is the SIMD lane.
pub const LANES: usize = 4;
/// One value of every frame in the batch. 16-byte aligned: SSE takes an aligned vector
/// straight from memory as a multiply's operand (an unaligned one needs a load first).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(16))]
struct V([f32; LANES]);

impl V {
    const fn splat(v: f32) -> V {
        V([v; LANES])
    }
}

impl core::ops::Deref for V {
    type Target = [f32; LANES];
    fn deref(&self) -> &[f32; LANES] {
        &self.0
    }
}

impl core::ops::DerefMut for V {
    fn deref_mut(&mut self) -> &mut [f32; LANES] {
        &mut self.0
    }
}

/// A value of the graph: its buffer and its shape without the batch axis.
#[derive(Debug, Clone)]
struct Value {
    buf: usize,
    dims: Vec<usize>,
}

impl Value {
    fn len(&self) -> usize {
        self.dims.iter().product()
    }
}

/// A constant of the graph (initializer or `Constant` node).
#[derive(Debug, Clone)]
enum Const {
    Floats { dims: Vec<usize>, data: Vec<f32> },
    Ints(Vec<i64>),
}

#[derive(Debug, Clone, Copy)]
enum Unary {
    Relu,
    Exp,
    Sigmoid,
    Tanh,
    /// Clip to [min, max].
    Clip(f32, f32),
    /// `x + c` (Add or Sub with a scalar constant).
    AddScalar(f32),
    /// `c - x`.
    ScalarMinus(f32),
    /// `x` for `x > 0`, else `e^x - 1`: what the exporter writes as
    /// `Relu(x) + (Exp(Clip(x, max = 0)) - 1)`, fused by `build::fuse_elu`.
    Elu,
}

#[derive(Debug)]
enum Step {
    /// `dst[c][t - start]` for `t` in `start..end` of `src`'s last axis.
    SliceLast {
        src: usize,
        dst: usize,
        outer: usize,
        len_in: usize,
        start: usize,
        len_out: usize,
    },
    MaxPool {
        src: usize,
        dst: usize,
        channels: usize,
        len_in: usize,
        kernel: usize,
        stride: usize,
        len_out: usize,
    },
    /// 1-D convolution, no padding, stride and dilation 1; `w` and `b` from [`kernels::pack_conv`].
    Conv {
        src: usize,
        dst: usize,
        cin: usize,
        len_in: usize,
        cout: usize,
        k: usize,
        w: Vec<V>,
        b: Vec<f32>,
    },
    Unary {
        src: usize,
        dst: usize,
        op: Unary,
    },
    Add {
        a: usize,
        b: usize,
        dst: usize,
    },
    Sub {
        a: usize,
        b: usize,
        dst: usize,
    },
    /// Max over the last axis: `[C, L] -> [C]`.
    ReduceMaxLast {
        src: usize,
        dst: usize,
        channels: usize,
        len: usize,
    },
    /// `dst[o] = b[o] + sum_i w[o][i] * src[i]`.
    Dense {
        src: usize,
        dst: usize,
        inputs: usize,
        outputs: usize,
        w: Vec<f32>,
        b: Vec<f32>,
    },
}

/// A loaded graph, ready to run four frames at a time.
#[derive(Debug)]
pub struct DirectModel {
    macs_per_frame: usize,
    steps: Vec<Step>,
    bufs: Vec<Vec<V>>,
    input_buf: usize,
    input_len: usize,
    output_buf: usize,
}

impl DirectModel {
    /// Reads `path` (an ONNX whistle model: input `[N, input_len]`, output `[N, 1]`) and
    /// builds its steps; an error names the node it cannot run.
    pub fn load(path: &Path, input_len: usize) -> anyhow::Result<DirectModel> {
        let proto = tract_onnx::onnx()
            .proto_model_for_path(path)
            .with_context(|| format!("{}: reading the ONNX graph", path.display()))?;
        let graph = proto.graph.as_ref().context("no graph")?;
        let build::Graph {
            buf_lens,
            steps,
            input,
            output,
        } = build::Graph::read(graph, input_len)?;
        let macs_per_frame = steps
            .iter()
            .map(|s| match *s {
                Step::Conv {
                    cin,
                    len_in,
                    cout,
                    k,
                    ..
                } => cin * cout * k * (len_in - k + 1),
                Step::Dense {
                    inputs, outputs, ..
                } => inputs * outputs,
                _ => 0,
            })
            .sum();
        Ok(DirectModel {
            macs_per_frame,
            steps,
            bufs: buf_lens.iter().map(|&n| vec![V::default(); n]).collect(),
            input_buf: input.buf,
            input_len,
            output_buf: output.buf,
        })
    }

    /// The probability of every frame, `LANES` frames per pass.
    pub fn infer<F: AsRef<[f32]>>(&mut self, frames: &[F], out: &mut Vec<f32>) {
        out.clear();
        for group in frames.chunks(LANES) {
            let input = &mut self.bufs[self.input_buf];
            for (t, v) in input.iter_mut().enumerate() {
                for (lane, f) in v.iter_mut().enumerate() {
                    *f = group.get(lane).map_or(0.0, |frame| frame.as_ref()[t]);
                }
            }
            for i in 0..self.steps.len() {
                run_step(&self.steps[i], &mut self.bufs);
            }
            let y = self.bufs[self.output_buf][0];
            out.extend_from_slice(&y[..group.len()]);
        }
    }

    pub fn input_len(&self) -> usize {
        self.input_len
    }

    /// Multiply-adds of one frame (convs and dense layers).
    pub fn macs_per_frame(&self) -> usize {
        self.macs_per_frame
    }
}

impl Step {
    fn dst(&self) -> usize {
        match *self {
            Step::SliceLast { dst, .. }
            | Step::MaxPool { dst, .. }
            | Step::Conv { dst, .. }
            | Step::Unary { dst, .. }
            | Step::Add { dst, .. }
            | Step::Sub { dst, .. }
            | Step::ReduceMaxLast { dst, .. }
            | Step::Dense { dst, .. } => dst,
        }
    }

    fn sources(&self) -> [Option<usize>; 2] {
        match *self {
            Step::SliceLast { src, .. }
            | Step::MaxPool { src, .. }
            | Step::Conv { src, .. }
            | Step::Unary { src, .. }
            | Step::ReduceMaxLast { src, .. }
            | Step::Dense { src, .. } => [Some(src), None],
            Step::Add { a, b, .. } | Step::Sub { a, b, .. } => [Some(a), Some(b)],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::kernels::*;
    use super::*;

    #[test]
    fn exp_is_within_2e_7_relative_over_its_range() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 88.0 {
            let want = f64::from(x).exp();
            let got = f64::from(exp(x));
            worst = worst.max(((got - want) / want).abs());
            x += 0.0137;
        }
        assert!(worst < 2e-7, "worst relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(-200.0) < 1e-37 && exp(-200.0) >= 0.0);
        assert!(exp(f32::NAN).is_nan());
    }

    #[test]
    fn elementwise_steps_equal_their_per_lane_definitions_bit_for_bit() {
        // A sweep over the whole float line that matters (past exp's clamps both ways), the
        // special values, and random values.
        let mut vals: Vec<f32> = (-2_000..=2_000).map(|i| i as f32 * 0.05).collect();
        vals.extend([
            0.0, -0.0, 1e-30, -1e-30, 87.0, -87.0, 88.5, -88.5, 1e30, -1e30,
        ]);
        vals.extend([
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::MIN_POSITIVE,
        ]);
        let mut rng = refsense_dsp::synth::Rng::new(9);
        vals.extend((0..4_000).map(|_| (rng.uniform() - 0.5) * 40.0));
        while !vals.len().is_multiple_of(LANES) {
            vals.push(0.5);
        }
        let x: Vec<V> = vals
            .chunks_exact(LANES)
            .map(|c| V(c.try_into().unwrap()))
            .collect();
        let same = |a: &[V], b: &[V]| {
            a.iter()
                .flat_map(|v| v.0)
                .map(f32::to_bits)
                .eq(b.iter().flat_map(|v| v.0).map(f32::to_bits))
        };
        for op in [Unary::Relu, Unary::Exp, Unary::Elu] {
            let (mut fast, mut slow) = (vec![V::default(); x.len()], vec![V::default(); x.len()]);
            unary(op, &x, &mut fast);
            unary_lanes(op, &x, &mut slow);
            assert!(same(&fast, &slow), "{op:?}");
        }
        let y: Vec<V> = x.iter().rev().copied().collect();
        let mut bufs = vec![x.clone(), y.clone(), vec![V::default(); x.len()]];
        for (step, f) in [
            (
                Step::Add { a: 0, b: 1, dst: 2 },
                (|p, q| p + q) as fn(f32, f32) -> f32,
            ),
            (Step::Sub { a: 0, b: 1, dst: 2 }, |p, q| p - q),
        ] {
            run_step(&step, &mut bufs);
            let want: Vec<V> = x
                .iter()
                .zip(&y)
                .map(|(p, q)| V(core::array::from_fn(|l| f(p[l], q[l]))))
                .collect();
            assert!(same(&bufs[2], &want));
        }
    }

    #[test]
    fn packed_conv_is_the_plain_sum_bit_for_bit_over_many_shapes() {
        // The model's convs (1 -> 16 x 15 over 96, 16 -> 16 x 15 over 41, x 7 over 13, 1x1s)
        // and partial channel blocks, short and long rows.
        let shapes = [
            (1, 16, 15, 96),
            (16, 16, 15, 41),
            (16, 16, 7, 13),
            (16, 16, 1, 82),
            (1, 16, 1, 96),
            (3, 2, 5, 23),
            (3, 8, 5, 23),
            (3, 11, 5, 23),
            (5, 17, 3, 3),
            (2, 1, 1, 1),
        ];
        let mut rng = refsense_dsp::synth::Rng::new(5);
        for (cin, cout, k, len_in) in shapes {
            check_conv(&mut rng, cin, cout, k, len_in);
        }
    }

    /// The kernel against the plain sum in the same order (bias, then ci, then j), which
    /// float arithmetic makes bit for bit the same; on x86-64 also the portable form.
    fn check_conv(
        rng: &mut refsense_dsp::synth::Rng,
        cin: usize,
        cout: usize,
        k: usize,
        len_in: usize,
    ) {
        let mut r = || rng.uniform() * 2.0 - 1.0;
        let x: Vec<V> = (0..cin * len_in)
            .map(|_| V(core::array::from_fn(|_| r() * 3.0)))
            .collect();
        let w: Vec<f32> = (0..cout * cin * k).map(|_| r()).collect();
        let b: Vec<f32> = (0..cout).map(|_| r()).collect();
        let len_out = len_in - k + 1;
        let mut y = vec![V::default(); cout * len_out];
        let (wp, bp) = pack_conv(&w, &b, cout, cin, k);
        conv1d(&x, cin, len_in, &wp, &bp, cout, k, &mut y);
        for co in 0..cout {
            for t in 0..len_out {
                for l in 0..LANES {
                    let mut want = b[co];
                    for ci in 0..cin {
                        for j in 0..k {
                            want += w[(co * cin + ci) * k + j] * x[ci * len_in + t + j][l];
                        }
                    }
                    let got = y[co * len_out + t][l];
                    assert_eq!(
                        got.to_bits(),
                        want.to_bits(),
                        "{cin}->{cout} x{k} over {len_in}: {co} {t} {l}"
                    );
                }
            }
        }
        // The portable form gives the same, block by block.
        for cb in 0..cout.div_ceil(CO_BLOCK) {
            let channels = CO_BLOCK.min(cout - cb * CO_BLOCK);
            let block = ConvBlock {
                x: &x,
                cin,
                len_in,
                w: &wp[cb * cin * k * CO_BLOCK..(cb + 1) * cin * k * CO_BLOCK],
                bias: bp[cb * CO_BLOCK..(cb + 1) * CO_BLOCK].try_into().unwrap(),
                k,
            };
            let mut yb = vec![V::default(); channels * len_out];
            block.run(&mut yb);
            assert_eq!(
                yb,
                y[cb * CO_BLOCK * len_out..(cb * CO_BLOCK + channels) * len_out]
            );
        }
    }
}
