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

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context as _, bail, ensure};
use tract_onnx::pb;
use tract_onnx::prelude::Framework as _;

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

/// ONNX `TensorProto` data types used here.
const FLOAT: i32 = 1;
const INT64: i32 = 7;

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
    /// `Relu(x) + (Exp(Clip(x, max = 0)) - 1)`, fused by [`fuse_elu`].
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
    /// 1-D convolution, no padding, stride and dilation 1; `w` and `b` from [`pack_conv`].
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

fn dims_of(t: &pb::TensorProto) -> anyhow::Result<Vec<usize>> {
    t.dims
        .iter()
        .map(|&d| usize::try_from(d).context("a negative dimension"))
        .collect()
}

fn load_const(t: &pb::TensorProto) -> anyhow::Result<Const> {
    let dims = dims_of(t)?;
    let n: usize = dims.iter().product();
    match t.data_type {
        FLOAT => {
            let data: Vec<f32> = if !t.raw_data.is_empty() {
                t.raw_data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect()
            } else {
                t.float_data.clone()
            };
            ensure!(data.len() == n, "{n} floats expected, {} found", data.len());
            Ok(Const::Floats { dims, data })
        }
        INT64 => {
            let data: Vec<i64> = if !t.raw_data.is_empty() {
                t.raw_data
                    .chunks_exact(8)
                    .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")))
                    .collect()
            } else {
                t.int64_data.clone()
            };
            ensure!(data.len() == n, "{n} int64 expected, {} found", data.len());
            Ok(Const::Ints(data))
        }
        other => bail!("data type {other} (only float and int64 are used)"),
    }
}

fn attr<'a>(node: &'a pb::NodeProto, name: &str) -> Option<&'a pb::AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

fn ints_attr(node: &pb::NodeProto, name: &str) -> Option<Vec<i64>> {
    attr(node, name).map(|a| a.ints.clone())
}

/// Builds the steps of a graph: values by name, shapes followed through every op.
struct Builder {
    consts: HashMap<String, Const>,
    values: HashMap<String, Value>,
    buf_lens: Vec<usize>,
    steps: Vec<Step>,
}

impl Builder {
    fn new_value(&mut self, dims: Vec<usize>) -> Value {
        let len = dims.iter().product();
        self.buf_lens.push(len);
        Value {
            buf: self.buf_lens.len() - 1,
            dims,
        }
    }

    fn value(&self, name: &str) -> anyhow::Result<Value> {
        self.values
            .get(name)
            .cloned()
            .with_context(|| format!("input `{name}` is not a computed value"))
    }

    fn ints(&self, name: &str) -> anyhow::Result<Vec<i64>> {
        match self.consts.get(name) {
            Some(Const::Ints(v)) => Ok(v.clone()),
            _ => bail!("`{name}` is not an int64 constant"),
        }
    }

    fn floats(&self, name: &str) -> anyhow::Result<(&[usize], &[f32])> {
        match self.consts.get(name) {
            Some(Const::Floats { dims, data }) => Ok((dims, data)),
            _ => bail!("`{name}` is not a float constant"),
        }
    }

    fn scalar(&self, name: &str) -> Option<f32> {
        match self.consts.get(name) {
            Some(Const::Floats { data, .. }) if data.len() == 1 => Some(data[0]),
            _ => None,
        }
    }

    fn unary(&mut self, src: &Value, op: Unary) -> Value {
        let out = self.new_value(src.dims.clone());
        self.steps.push(Step::Unary {
            src: src.buf,
            dst: out.buf,
            op,
        });
        out
    }

    /// One ONNX node; `Ok(None)` for a node that makes a constant.
    fn node(&mut self, n: &pb::NodeProto) -> anyhow::Result<Option<Value>> {
        let out = match n.op_type.as_str() {
            "Constant" => {
                let t = attr(n, "value")
                    .and_then(|a| a.t.as_ref())
                    .context("a Constant without a tensor `value`")?;
                self.consts.insert(n.output[0].clone(), load_const(t)?);
                return Ok(None);
            }
            "Unsqueeze" => self.unsqueeze(n)?,
            "Slice" => self.slice(n)?,
            "MaxPool" => self.max_pool(n)?,
            "Conv" => self.conv(n)?,
            op @ ("Relu" | "Exp" | "Sigmoid" | "Tanh") => {
                let x = self.value(input(n, 0))?;
                let op = match op {
                    "Relu" => Unary::Relu,
                    "Exp" => Unary::Exp,
                    "Sigmoid" => Unary::Sigmoid,
                    _ => Unary::Tanh,
                };
                self.unary(&x, op)
            }
            "Clip" => self.clip(n)?,
            op @ ("Add" | "Sub") => self.add_sub(n, op)?,
            "ReduceMax" => self.reduce_max(n)?,
            "Gemm" => self.gemm(n)?,
            other => bail!("op {other} is not one this runner knows"),
        };
        Ok(Some(out))
    }

    /// `Unsqueeze`: the same data in another shape.
    fn unsqueeze(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        let axes = match ints_attr(n, "axes") {
            Some(a) if !a.is_empty() => a,
            _ => self.ints(input(n, 1))?,
        };
        let mut full: Vec<usize> = std::iter::once(0).chain(x.dims.clone()).collect();
        let mut axes: Vec<usize> = axes
            .iter()
            .map(|&a| {
                let rank = (full.len() + axes.len()) as i64;
                usize::try_from(if a < 0 { a + rank } else { a }).context("an axis out of range")
            })
            .collect::<anyhow::Result<_>>()?;
        axes.sort_unstable();
        for a in axes {
            ensure!(a >= 1 && a <= full.len(), "unsqueezes the batch axis");
            full.insert(a, 1);
        }
        // Same data, another shape.
        Ok(Value {
            buf: x.buf,
            dims: full[1..].to_vec(),
        })
    }

    /// `Slice` of the last axis, step 1.
    fn slice(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        let starts = self.ints(input(n, 1))?;
        let ends = self.ints(input(n, 2))?;
        let axes = if input(n, 3).is_empty() {
            vec![x.dims.len() as i64]
        } else {
            self.ints(input(n, 3))?
        };
        let steps = if input(n, 4).is_empty() {
            vec![1]
        } else {
            self.ints(input(n, 4))?
        };
        ensure!(
            starts.len() == 1 && ends.len() == 1 && axes.len() == 1 && steps == [1],
            "only a slice of one axis with step 1"
        );
        let rank = x.dims.len() as i64 + 1;
        let axis = if axes[0] < 0 { axes[0] + rank } else { axes[0] };
        ensure!(
            axis == rank - 1,
            "only a slice of the last axis (got axis {axis})"
        );
        let len_in = *x.dims.last().context("a slice of a scalar")? as i64;
        let clamp = |v: i64| (if v < 0 { v + len_in } else { v }).clamp(0, len_in) as usize;
        let (start, end) = (clamp(starts[0]), clamp(ends[0]));
        ensure!(end > start, "an empty slice");
        let mut dims = x.dims.clone();
        *dims.last_mut().expect("rank >= 1") = end - start;
        let out = self.new_value(dims);
        self.steps.push(Step::SliceLast {
            src: x.buf,
            dst: out.buf,
            outer: x.len() / len_in as usize,
            len_in: len_in as usize,
            start,
            len_out: end - start,
        });
        Ok(out)
    }
    /// An unpadded 1-D `MaxPool` over `[C, L]`.
    fn max_pool(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        ensure!(x.dims.len() == 2, "a 1-D MaxPool over [N, C, L]");
        let kernel = ints_attr(n, "kernel_shape").unwrap_or_default();
        let strides = ints_attr(n, "strides").unwrap_or_else(|| kernel.clone());
        let pads = ints_attr(n, "pads").unwrap_or_else(|| vec![0, 0]);
        let dil = ints_attr(n, "dilations").unwrap_or_else(|| vec![1]);
        let ceil = attr(n, "ceil_mode").map_or(0, |a| a.i);
        ensure!(
            kernel.len() == 1
                && strides.len() == 1
                && pads.iter().all(|&p| p == 0)
                && dil == [1]
                && ceil == 0,
            "only an unpadded, undilated 1-D MaxPool"
        );
        let (k, s) = (kernel[0] as usize, strides[0] as usize);
        let (c, l) = (x.dims[0], x.dims[1]);
        ensure!(k >= 1 && s >= 1 && l >= k, "kernel {k} over length {l}");
        let len_out = (l - k) / s + 1;
        let out = self.new_value(vec![c, len_out]);
        self.steps.push(Step::MaxPool {
            src: x.buf,
            dst: out.buf,
            channels: c,
            len_in: l,
            kernel: k,
            stride: s,
            len_out,
        });
        Ok(out)
    }
    /// A 1-D `Conv` (group 1, stride 1, no padding) over `[C, L]`, weights packed for the conv kernel.
    fn conv(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        ensure!(x.dims.len() == 2, "a 1-D Conv over [N, C, L]");
        let (wd, w) = self.floats(input(n, 1))?;
        let (wd, w) = (wd.to_vec(), w.to_vec());
        ensure!(wd.len() == 3, "a weight [Cout, Cin, K]");
        let (cout, cin, k) = (wd[0], wd[1], wd[2]);
        let b = if input(n, 2).is_empty() {
            vec![0.0; cout]
        } else {
            self.floats(input(n, 2))?.1.to_vec()
        };
        ensure!(b.len() == cout, "a bias of {cout}");
        let group = attr(n, "group").map_or(1, |a| a.i);
        let ok1 = |name: &str| ints_attr(n, name).is_none_or(|v| v.iter().all(|&x| x == 1));
        let pads = ints_attr(n, "pads").unwrap_or_default();
        ensure!(
            group == 1 && ok1("strides") && ok1("dilations") && pads.iter().all(|&p| p == 0),
            "only group 1, stride 1, dilation 1, no padding"
        );
        ensure!(
            x.dims[0] == cin,
            "{cin} input channels expected, {} given",
            x.dims[0]
        );
        let len_in = x.dims[1];
        ensure!(len_in >= k, "kernel {k} over length {len_in}");
        let out = self.new_value(vec![cout, len_in - k + 1]);
        let (w, b) = pack_conv(&w, &b, cout, cin, k);
        self.steps.push(Step::Conv {
            src: x.buf,
            dst: out.buf,
            cin,
            len_in,
            cout,
            k,
            w,
            b,
        });
        Ok(out)
    }

    /// `Clip` with constant bounds.
    fn clip(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        let bound = |i: usize, default: f32| -> anyhow::Result<f32> {
            let name = input(n, i);
            if name.is_empty() {
                Ok(default)
            } else {
                self.scalar(name)
                    .with_context(|| format!("Clip bound `{name}` is not a scalar"))
            }
        };
        let (lo, hi) = (bound(1, f32::NEG_INFINITY)?, bound(2, f32::INFINITY)?);
        Ok(self.unary(&x, Unary::Clip(lo, hi)))
    }

    /// `Add` / `Sub`: with a scalar constant as an elementwise step, else of two same-shape values.
    fn add_sub(&mut self, n: &pb::NodeProto, op: &str) -> anyhow::Result<Value> {
        let (a, b) = (input(n, 0), input(n, 1));
        Ok(match (self.scalar(a), self.scalar(b)) {
            (None, Some(c)) => {
                let x = self.value(a)?;
                self.unary(&x, Unary::AddScalar(if op == "Add" { c } else { -c }))
            }
            (Some(c), None) => {
                let x = self.value(b)?;
                let u = if op == "Add" {
                    Unary::AddScalar(c)
                } else {
                    Unary::ScalarMinus(c)
                };
                self.unary(&x, u)
            }
            _ => {
                let (a, b) = (self.value(a)?, self.value(b)?);
                ensure!(a.dims == b.dims, "shapes {:?} and {:?}", a.dims, b.dims);
                let out = self.new_value(a.dims.clone());
                let (a, b, dst) = (a.buf, b.buf, out.buf);
                self.steps.push(if op == "Add" {
                    Step::Add { a, b, dst }
                } else {
                    Step::Sub { a, b, dst }
                });
                out
            }
        })
    }

    /// `ReduceMax` over the last axis without keepdims.
    fn reduce_max(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        let axes = ints_attr(n, "axes").unwrap_or_default();
        let keep = attr(n, "keepdims").map_or(1, |a| a.i);
        ensure!(
            x.dims.len() == 2 && axes == [2] && keep == 0,
            "only a max over the last axis of [N, C, L] without keepdims"
        );
        let out = self.new_value(vec![x.dims[0]]);
        self.steps.push(Step::ReduceMaxLast {
            src: x.buf,
            dst: out.buf,
            channels: x.dims[0],
            len: x.dims[1],
        });
        Ok(out)
    }

    /// `Gemm` of a vector with a constant weight, stored `[out][in]` with alpha and beta applied.
    fn gemm(&mut self, n: &pb::NodeProto) -> anyhow::Result<Value> {
        let x = self.value(input(n, 0))?;
        ensure!(x.dims.len() == 1, "a Gemm over [N, K]");
        let f = |name: &str| attr(n, name).map(|a| (a.f, a.i));
        let alpha = f("alpha").map_or(1.0, |v| v.0);
        let beta = f("beta").map_or(1.0, |v| v.0);
        let trans_a = f("transA").map_or(0, |v| v.1);
        let trans_b = f("transB").map_or(0, |v| v.1);
        ensure!(trans_a == 0, "transA");
        let (wd, w) = self.floats(input(n, 1))?;
        ensure!(wd.len() == 2, "a 2-D weight");
        let inputs = x.dims[0];
        // Stored as [out][in] for the dot products.
        let (outputs, w): (usize, Vec<f32>) = if trans_b == 1 {
            ensure!(wd[1] == inputs, "weight {wd:?} for {inputs} inputs");
            (wd[0], w.iter().map(|v| v * alpha).collect())
        } else {
            ensure!(wd[0] == inputs, "weight {wd:?} for {inputs} inputs");
            let (k, o) = (wd[0], wd[1]);
            (
                o,
                (0..o * k).map(|i| w[(i % k) * o + i / k] * alpha).collect(),
            )
        };
        let b = if input(n, 2).is_empty() {
            vec![0.0; outputs]
        } else {
            let (bd, b) = self.floats(input(n, 2))?;
            ensure!(
                b.len() == outputs || b.len() == 1,
                "a bias {bd:?} for {outputs} outputs"
            );
            (0..outputs).map(|o| beta * b[o % b.len()]).collect()
        };
        let out = self.new_value(vec![outputs]);
        self.steps.push(Step::Dense {
            src: x.buf,
            dst: out.buf,
            inputs,
            outputs,
            w,
            b,
        });
        Ok(out)
    }
}

/// Node `n`'s input `i`, "" when it has none (an optional input left out).
fn input(n: &pb::NodeProto, i: usize) -> &str {
    n.input.get(i).map(String::as_str).unwrap_or("")
}

impl DirectModel {
    /// Reads `path` (an ONNX whistle model: input `[N, input_len]`, output `[N, 1]`) and
    /// builds its steps; an error names the node it cannot run.
    pub fn load(path: &Path, input_len: usize) -> anyhow::Result<DirectModel> {
        let proto = tract_onnx::onnx()
            .proto_model_for_path(path)
            .with_context(|| format!("{}: reading the ONNX graph", path.display()))?;
        let graph = proto.graph.as_ref().context("no graph")?;
        ensure!(
            graph.input.len() == 1 || !graph.initializer.is_empty(),
            "no input"
        );
        let mut b = Builder {
            consts: HashMap::new(),
            values: HashMap::new(),
            buf_lens: Vec::new(),
            steps: Vec::new(),
        };
        for t in &graph.initializer {
            let c = load_const(t).with_context(|| format!("initializer `{}`", t.name))?;
            b.consts.insert(t.name.clone(), c);
        }
        let input_name = graph
            .input
            .iter()
            .map(|i| i.name.as_str())
            .find(|n| !b.consts.contains_key(*n))
            .context("no graph input")?
            .to_string();
        let input = b.new_value(vec![input_len]);
        b.values.insert(input_name, input.clone());
        for n in &graph.node {
            let out = b
                .node(n)
                .with_context(|| format!("node `{}` ({})", n.name, n.op_type))?;
            if let Some(v) = out {
                b.values.insert(n.output[0].clone(), v);
            }
        }
        let output_name = &graph.output.first().context("no graph output")?.name;
        let output = b.value(output_name)?;
        ensure!(
            output.len() == 1,
            "output {:?}, expected one value per frame",
            output.dims
        );
        let steps = drop_dead(fuse_elu(b.steps), output.buf);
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
            bufs: b.buf_lens.iter().map(|&n| vec![V::default(); n]).collect(),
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

/// Replaces every `Relu(x) + (Exp(Clip(x, max = 0)) - 1)` (either order of the sum) by one
/// `Elu` step on `x`: one pass instead of five, and `exp` only where it matters. The steps
/// that made the parts stay until [`drop_dead`].
fn fuse_elu(mut steps: Vec<Step>) -> Vec<Step> {
    let unary_of = |steps: &[Step], buf: usize| {
        steps.iter().find_map(|s| match *s {
            Step::Unary { src, dst, op } if dst == buf => Some((src, op)),
            _ => None,
        })
    };
    for i in 0..steps.len() {
        let Step::Add { a, b, dst } = steps[i] else {
            continue;
        };
        let elu_input = |relu: usize, minus_one: usize| {
            let (x, Unary::Relu) = unary_of(&steps, relu)? else {
                return None;
            };
            let (e, Unary::AddScalar(c)) = unary_of(&steps, minus_one)? else {
                return None;
            };
            let (clipped, Unary::Exp) = unary_of(&steps, e)? else {
                return None;
            };
            let (x2, Unary::Clip(lo, hi)) = unary_of(&steps, clipped)? else {
                return None;
            };
            (c == -1.0 && x2 == x && lo == f32::NEG_INFINITY && hi == 0.0).then_some(x)
        };
        if let Some(x) = elu_input(a, b).or_else(|| elu_input(b, a)) {
            steps[i] = Step::Unary {
                src: x,
                dst,
                op: Unary::Elu,
            };
        }
    }
    steps
}

/// Keeps only the steps the output depends on.
fn drop_dead(steps: Vec<Step>, output: usize) -> Vec<Step> {
    let mut live = std::collections::HashSet::from([output]);
    let mut keep = vec![false; steps.len()];
    for (i, s) in steps.iter().enumerate().rev() {
        if live.contains(&s.dst()) {
            keep[i] = true;
            live.extend(s.sources().into_iter().flatten());
        }
    }
    steps
        .into_iter()
        .zip(keep)
        .filter_map(|(s, k)| k.then_some(s))
        .collect()
}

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

fn run_step(step: &Step, bufs: &mut [Vec<V>]) {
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

fn unary(op: Unary, x: &[V], y: &mut [V]) {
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
fn unary_lanes(op: Unary, x: &[V], y: &mut [V]) {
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
const CO_BLOCK: usize = 8;

/// A conv's weights as [`conv1d`] reads them: blocks of [`CO_BLOCK`] output channels (the
/// last one padded with zeros), inside a block `[ci][j][c]`, each weight broadcast to all lanes
/// so that a multiply takes it straight from memory; the bias padded the same way.
fn pack_conv(w: &[f32], b: &[f32], cout: usize, cin: usize, k: usize) -> (Vec<V>, Vec<f32>) {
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
fn conv1d(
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
struct ConvBlock<'a> {
    /// `[cin][len_in]`.
    x: &'a [V],
    cin: usize,
    len_in: usize,
    /// `[ci][j][c]`, `cin * k * CO_BLOCK`.
    w: &'a [V],
    bias: &'a [f32; CO_BLOCK],
    k: usize,
}

impl ConvBlock<'_> {
    /// Portable form (what LLVM vectorises for NEON on arm64); the x86-64 kernel is checked
    /// bit for bit against it.
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    fn run(&self, y: &mut [V]) {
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
pub fn exp(x: f32) -> f32 {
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

#[cfg(test)]
mod tests {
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
