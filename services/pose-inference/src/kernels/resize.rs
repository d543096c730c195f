//! 2x bilinear upsampling of the last two axes, ONNX `Resize` with `mode=linear`,
//! `coordinate_transformation_mode=half_pixel`, scales 2 (MoveNet's FPN).
//!
//! With half-pixel centres every output sample sits a quarter of an input pixel from its two
//! nearest inputs, so the weights are fixed at 0.25 / 0.75 and the edge samples clamp to the
//! border: out[2j] = 0.25 in[j-1] + 0.75 in[j], out[2j+1] = 0.75 in[j] + 0.25 in[j+1]. The 2-D
//! weights are the product of the 1-D ones, so the rows are blended first, then the columns.

use std::cell::RefCell;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

/// `[..., H, W] -> [..., 2H, 2W]`, f32, the leading axes taken as independent planes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Bilinear2x;

thread_local! {
    static ROW: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Upsamples `planes` planes of `h` x `w` from `x` into `y` (`planes` x `2h` x `2w`).
pub fn bilinear2x(x: &[f32], planes: usize, h: usize, w: usize, y: &mut [f32]) {
    ROW.with_borrow_mut(|row| {
        row.resize(w, 0.0);
        for p in 0..planes {
            let src = &x[p * h * w..][..h * w];
            let dst = &mut y[p * 4 * h * w..][..4 * h * w];
            for i in 0..h {
                let above = &src[i.saturating_sub(1) * w..][..w];
                let here = &src[i * w..][..w];
                let below = &src[(i + 1).min(h - 1) * w..][..w];
                for (n, near) in [above, below].into_iter().enumerate() {
                    blend(row, near, here);
                    let out_row = 2 * i + n;
                    widen(row, &mut dst[out_row * 2 * w..][..2 * w]);
                }
            }
        }
    });
}

/// `row = 0.25 near + 0.75 here`
#[inline(always)]
fn blend(row: &mut [f32], near: &[f32], here: &[f32]) {
    let n = row.len();
    let (near, here) = (&near[..n], &here[..n]);
    for j in 0..n {
        row[j] = 0.25 * near[j] + 0.75 * here[j];
    }
}

/// One output row of `2 * row.len()` from a blended input row.
#[inline(always)]
fn widen(row: &[f32], out: &mut [f32]) {
    let w = row.len();
    out[0] = row[0];
    out[2 * w - 1] = row[w - 1];
    for j in 1..w {
        // out[2j - 1] and out[2j] sit between row[j - 1] and row[j]
        let (l, r) = (row[j - 1], row[j]);
        out[2 * j - 1] = 0.75 * l + 0.25 * r;
        out[2 * j] = 0.25 * l + 0.75 * r;
    }
}

impl Bilinear2x {
    fn output_shape(shape: &[usize]) -> TractResult<TVec<usize>> {
        ensure!(
            shape.len() >= 2,
            "Bilinear2x needs [.., H, W], got {shape:?}"
        );
        let mut out: TVec<usize> = shape.into();
        let r = out.len();
        out[r - 2] *= 2;
        out[r - 1] *= 2;
        Ok(out)
    }
}

impl Op for Bilinear2x {
    fn name(&self) -> StaticName {
        "RefsenseBilinear2x".into()
    }

    fn validation(&self) -> Validation {
        Validation::Rounding
    }

    op_as_typed_op!();
}

impl EvalOp for Bilinear2x {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        super::eval_f32(inputs, Self::output_shape, |x, shape, y| {
            let r = shape.len();
            let (h, w) = (shape[r - 2], shape[r - 1]);
            if h > 0 && w > 0 {
                bilinear2x(x, shape[..r - 2].iter().product(), h, w, y);
            }
            Ok(())
        })
    }
}

impl TypedOp for Bilinear2x {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        super::f32_output_fact(inputs, "RefsenseBilinear2x", Self::output_shape)
    }

    as_op!();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ONNX `Resize` linear, half_pixel, scale 2, from its definition.
    fn naive(x: &[f32], h: usize, w: usize) -> Vec<f32> {
        let coord = |o: usize, n: usize| {
            let c = ((o as f32 + 0.5) / 2.0 - 0.5).clamp(0.0, (n - 1) as f32);
            let i0 = c.floor() as usize;
            (i0, (i0 + 1).min(n - 1), c - i0 as f32)
        };
        let mut y = vec![0.0; 4 * h * w];
        for oy in 0..2 * h {
            let (y0, y1, fy) = coord(oy, h);
            for ox in 0..2 * w {
                let (x0, x1, fx) = coord(ox, w);
                let at = |r: usize, c: usize| x[r * w + c];
                let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
                let bottom = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
                y[oy * 2 * w + ox] = top * (1.0 - fy) + bottom * fy;
            }
        }
        y
    }

    #[test]
    fn matches_the_onnx_definition() {
        for (planes, h, w) in [
            (1, 1, 1),
            (2, 1, 5),
            (3, 4, 1),
            (2, 6, 6),
            (1, 7, 3),
            (4, 12, 9),
        ] {
            let x: Vec<f32> = (0..planes * h * w)
                .map(|i| (i as f32 * 0.37).sin() * 4.0)
                .collect();
            let mut y = vec![f32::NAN; planes * 4 * h * w];
            bilinear2x(&x, planes, h, w, &mut y);
            for p in 0..planes {
                let want = naive(&x[p * h * w..][..h * w], h, w);
                for (i, (g, w)) in y[p * 4 * h * w..][..want.len()]
                    .iter()
                    .zip(&want)
                    .enumerate()
                {
                    assert!(
                        (g - w).abs() < 1e-5,
                        "{planes}x{h}x{w} plane {p} [{i}]: {g} vs {w}"
                    );
                }
            }
        }
    }
}
