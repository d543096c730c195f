//! From an ONNX graph to the runner's steps: constants, values by name with their shapes, one
//! method per op, and the two rewrites (ELU fusion, dead-step removal).

use std::collections::HashMap;

use anyhow::{Context as _, bail, ensure};
use tract_onnx::pb;

use super::kernels::pack_conv;
use super::{Const, Step, Unary, Value};

/// ONNX `TensorProto` data types used here.
const FLOAT: i32 = 1;
const INT64: i32 = 7;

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

/// A graph turned into steps: the buffers' lengths, the steps, the input and output values.
pub(super) struct Graph {
    pub(super) buf_lens: Vec<usize>,
    pub(super) steps: Vec<Step>,
    pub(super) input: Value,
    pub(super) output: Value,
}

impl Graph {
    /// Builds the steps of `graph` (input `[N, input_len]`, one output value per frame), with
    /// the ELU fused and the steps the output does not need dropped.
    pub(super) fn read(graph: &pb::GraphProto, input_len: usize) -> anyhow::Result<Graph> {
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
        Ok(Graph {
            steps: drop_dead(fuse_elu(b.steps), output.buf),
            buf_lens: b.buf_lens,
            input,
            output,
        })
    }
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
