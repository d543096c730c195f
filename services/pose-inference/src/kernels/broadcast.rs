//! An f32 add, subtract or multiply whose operands broadcast against each other, left by
//! tract's optimiser on its generic path (ndarray's broadcasting iterator, ~18 instructions a
//! value on the NAO: MoveNet's keypoint grid, `[48, 48, 1] - [1, 1, 17]` twice, 1.4 M a
//! frame). Here the last axis is one loop (an operand of 1 there is held in a register), the
//! other axes only move the two operands' offsets. The same f32 operation on the same values:
//! bit for bit tract's answer.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

/// The operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Arith {
    Add,
    Sub,
    Mul,
}

impl Arith {
    #[cfg(test)]
    fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Arith::Add => a + b,
            Arith::Sub => a - b,
            Arith::Mul => a * b,
        }
    }
}

/// `a op b` for inputs of shapes `a` and `b`, of one rank, each axis equal in both or 1 in one.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Broadcast {
    pub op: Arith,
    pub a: TVec<usize>,
    pub b: TVec<usize>,
}

impl Broadcast {
    pub fn new(op: Arith, a: &[usize], b: &[usize]) -> TractResult<Broadcast> {
        ensure!(
            a.len() == b.len()
                && !a.is_empty()
                && a.iter().zip(b).all(|(&m, &n)| m == n || m == 1 || n == 1),
            "operands of shapes {a:?} and {b:?} do not broadcast"
        );
        Ok(Broadcast {
            op,
            a: a.into(),
            b: b.into(),
        })
    }

    pub fn output_shape(&self) -> TVec<usize> {
        // an axis of 1 takes the other's length, 0 included
        self.a
            .iter()
            .zip(&self.b)
            .map(|(&m, &n)| if m == 1 { n } else { m })
            .collect()
    }

    /// `y` of [`Broadcast::output_shape`].
    pub fn run(&self, a: &[f32], b: &[f32], y: &mut [f32]) -> TractResult<()> {
        let out = self.output_shape();
        let count = |s: &[usize]| s.iter().product::<usize>();
        ensure!(
            a.len() == count(&self.a) && b.len() == count(&self.b) && y.len() == count(&out),
            "{self:?}: operands of {} and {} values, output of {}",
            a.len(),
            b.len(),
            y.len()
        );
        if y.is_empty() {
            return Ok(());
        }
        // the operation chosen once, outside the loops
        match self.op {
            Arith::Add => self.rows(a, b, y, &out, |a, b| a + b),
            Arith::Sub => self.rows(a, b, y, &out, |a, b| a - b),
            Arith::Mul => self.rows(a, b, y, &out, |a, b| a * b),
        }
        Ok(())
    }

    /// [`Broadcast::run`] of `f`, one output row (the last axis) at a time: each operand's
    /// row a slice of exactly that length, or one value held (the loops vectorise).
    #[inline(always)]
    fn rows(
        &self,
        a: &[f32],
        b: &[f32],
        y: &mut [f32],
        out: &[usize],
        f: impl Fn(f32, f32) -> f32,
    ) {
        let (sa, sb) = (strides(&self.a, out), strides(&self.b, out));
        let r = out.len();
        let n = out[r - 1];
        // the outer axes as an odometer, the offsets moved with it
        let mut index = vec![0usize; r - 1];
        let (mut at_a, mut at_b) = (0usize, 0usize);
        for row in y.chunks_exact_mut(n) {
            match (sa[r - 1], sb[r - 1]) {
                (0, 0) => row.fill(f(a[at_a], b[at_b])),
                (0, _) => {
                    let x = a[at_a];
                    for (v, &w) in row.iter_mut().zip(&b[at_b..][..n]) {
                        *v = f(x, w);
                    }
                }
                (_, 0) => {
                    let w = b[at_b];
                    for (v, &x) in row.iter_mut().zip(&a[at_a..][..n]) {
                        *v = f(x, w);
                    }
                }
                _ => {
                    for ((v, &x), &w) in row.iter_mut().zip(&a[at_a..][..n]).zip(&b[at_b..][..n]) {
                        *v = f(x, w);
                    }
                }
            }
            for ax in (0..r - 1).rev() {
                index[ax] += 1;
                at_a += sa[ax];
                at_b += sb[ax];
                if index[ax] < out[ax] {
                    break;
                }
                at_a -= sa[ax] * out[ax];
                at_b -= sb[ax] * out[ax];
                index[ax] = 0;
            }
        }
    }
}

/// An operand's element strides along the output's axes: 0 where it is broadcast.
fn strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let mut strides = vec![0; shape.len()];
    let mut step = 1;
    for ax in (0..shape.len()).rev() {
        strides[ax] = if shape[ax] == 1 && out[ax] != 1 {
            0
        } else {
            step
        };
        step *= shape[ax];
    }
    strides
}

impl Op for Broadcast {
    fn name(&self) -> StaticName {
        "RefsenseBroadcast".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "{:?} of {:?} and {:?}",
            self.op, self.a, self.b
        )])
    }

    op_as_typed_op!();
}

impl EvalOp for Broadcast {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let (a, b) = args_2!(inputs);
        ensure!(
            a.shape() == &*self.a && b.shape() == &*self.b,
            "{self:?}: inputs {:?} and {:?}",
            a.shape(),
            b.shape()
        );
        // SAFETY: `run` writes every element before anything reads the tensor.
        let mut y = unsafe { Tensor::uninitialized::<f32>(&self.output_shape())? };
        {
            let mut ram = y.try_as_plain_ram_mut()?;
            self.run(
                a.try_as_plain_ram()?.as_slice::<f32>()?,
                b.try_as_plain_ram()?.as_slice::<f32>()?,
                ram.as_slice_mut::<f32>()?,
            )?;
        }
        Ok(tvec!(y.into_tvalue()))
    }
}

impl TypedOp for Broadcast {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        ensure!(
            inputs.len() == 2
                && inputs.iter().all(|f| f.datum_type == f32::datum_type())
                && inputs[0].shape.as_concrete() == Some(&self.a[..])
                && inputs[1].shape.as_concrete() == Some(&self.b[..]),
            "RefsenseBroadcast {self:?} takes f32 inputs of those shapes, got {inputs:?}"
        );
        Ok(tvec!(f32::fact(self.output_shape())))
    }

    as_op!();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every output from its own index, as the definition says.
    fn naive(op: Arith, sa: &[usize], a: &[f32], sb: &[usize], b: &[f32]) -> Vec<f32> {
        let out: Vec<usize> = sa
            .iter()
            .zip(sb)
            .map(|(&m, &n)| if m == 1 { n } else { m })
            .collect();
        let flat = |shape: &[usize], index: &[usize]| {
            shape
                .iter()
                .zip(index)
                .fold(0, |at, (&n, &i)| at * n + if n == 1 { 0 } else { i })
        };
        let total: usize = out.iter().product();
        (0..total)
            .map(|mut k| {
                let mut index = vec![0; out.len()];
                for ax in (0..out.len()).rev() {
                    index[ax] = k % out[ax];
                    k /= out[ax];
                }
                op.apply(a[flat(sa, &index)], b[flat(sb, &index)])
            })
            .collect()
    }

    #[test]
    fn broadcast_ops_follow_the_definition_bit_for_bit() {
        let shapes: &[(&[usize], &[usize])] = &[
            (&[48, 48, 1], &[1, 1, 17]),
            (&[1, 17], &[1, 1]),
            (&[3, 1, 5], &[3, 4, 1]),
            (&[1, 4, 1, 2], &[2, 1, 3, 1]),
            (&[6], &[1]),
            (&[1], &[6]),
            (&[2, 3], &[2, 3]),
            (&[1, 1], &[1, 1]),
            (&[2, 0, 3], &[2, 1, 3]),
        ];
        for &(sa, sb) in shapes {
            for op in [Arith::Add, Arith::Sub, Arith::Mul] {
                let values = |n: usize, seed: f32| -> Vec<f32> {
                    (0..n)
                        .map(|i| ((i as f32 + seed) * 0.77).sin() * 3.0)
                        .collect()
                };
                let a = values(sa.iter().product(), 0.3);
                let b = values(sb.iter().product(), 5.1);
                let bc = Broadcast::new(op, sa, sb).unwrap();
                let mut y = vec![f32::NAN; bc.output_shape().iter().product()];
                bc.run(&a, &b, &mut y).unwrap();
                let want = naive(op, sa, &a, sb, &b);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&y), bits(&want), "{op:?} {sa:?} {sb:?}");
            }
        }
        assert!(Broadcast::new(Arith::Add, &[2, 3], &[3, 3]).is_err());
        assert!(Broadcast::new(Arith::Add, &[2, 3], &[3]).is_err());
        let bc = Broadcast::new(Arith::Add, &[2, 1], &[1, 3]).unwrap();
        assert!(bc.run(&[1.0; 2], &[1.0; 2], &mut [0.0; 6]).is_err());
    }
}
