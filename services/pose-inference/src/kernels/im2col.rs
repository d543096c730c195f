//! A 3x3 conv's input as the 1x1 conv [`super::pointwise::Pointwise`] takes it: per output
//! pixel, the 3x3 patch of the input that its taps read, `[ky][kx][channel]`, zeros where a tap
//! falls in the padding; channels last. With the conv's weights in the same order, a 3x3 conv
//! of `c` channels (group 1) is this op and then a 1x1 conv of `9 c` channels: MoveNet's first
//! conv (3 -> 32 channels, stride 2) runs in the 1x1 conv's 16-bit integers that way.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

use super::depthwise::Geometry;

/// The patches of a channels-last (`[h, w, c]` or `[1, h, w, c]`) input; the output is `[1,
/// oh, ow, 9 c]`. `geometry.layout` is `Hwc`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Im2col3x3 {
    pub geometry: Geometry,
}

impl Im2col3x3 {
    pub fn new(geometry: Geometry) -> TractResult<Im2col3x3> {
        geometry.check()?;
        Ok(Im2col3x3 { geometry })
    }

    pub(super) fn output_shape(&self, shape: &[usize]) -> TractResult<TVec<usize>> {
        let g = &self.geometry;
        let ([h, w], [oh, ow], c) = (g.input_hw, g.output_hw, g.channels);
        match shape {
            [1, hh, ww, cc] | [hh, ww, cc] if [*hh, *ww, *cc] == [h, w, c] => {
                Ok(tvec!(1, oh, ow, 9 * c))
            }
            _ => bail!("RefsenseIm2col3x3 of {h}x{w}x{c}: input {shape:?}"),
        }
    }

    /// `x` `[h][w][c]`, `y` `[oh][ow][9][c]`.
    pub fn run(&self, x: &[f32], y: &mut [f32]) -> TractResult<()> {
        let g = &self.geometry;
        let ([h, w], [oh, ow], c) = (g.input_hw, g.output_hw, g.channels);
        ensure!(x.len() == h * w * c && y.len() == oh * ow * 9 * c);
        // an image's 3 channels (or 1) as a constant: each tap's copy is then a few moves
        // instead of a libc call (~20 instructions a tap on the NAO)
        match c {
            3 => self.patches::<3>(x, y),
            1 => self.patches::<1>(x, y),
            _ => self.patches::<0>(x, y),
        }
        Ok(())
    }

    /// [`Im2col3x3::run`] with `C` channels (0: the geometry's).
    #[inline(always)]
    fn patches<const C: usize>(&self, x: &[f32], y: &mut [f32]) {
        let g = &self.geometry;
        let (w, ow) = (g.input_hw[1], g.output_hw[1]);
        let c = if C == 0 { g.channels } else { C };
        for (p, patch) in y.chunks_exact_mut(9 * c).enumerate() {
            for (t, dst) in patch.chunks_exact_mut(c).enumerate() {
                match g.tap([p / ow, p % ow], t) {
                    Some([r, col]) => dst.copy_from_slice(&x[(r * w + col) * c..][..c]),
                    None => dst.fill(0.0),
                }
            }
        }
    }
}

impl Op for Im2col3x3 {
    fn name(&self) -> StaticName {
        "RefsenseIm2col3x3".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("{:?}", self.geometry)])
    }

    op_as_typed_op!();
}

impl EvalOp for Im2col3x3 {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        super::eval_f32(
            inputs,
            |shape| self.output_shape(shape),
            |x, _, y| self.run(x, y),
        )
    }
}

impl TypedOp for Im2col3x3 {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        super::f32_output_fact(inputs, "RefsenseIm2col3x3", |shape| {
            self.output_shape(shape)
        })
    }

    as_op!();
}

#[cfg(test)]
mod tests {
    use super::super::depthwise::Layout;
    use super::*;

    #[test]
    fn each_patch_holds_its_taps_and_zeros_in_the_padding() {
        // 3 x 4 input of 2 channels, value = 100 r + 10 col + channel; stride 2, padding 1
        let (h, w, c) = (3, 4, 2);
        let x: Vec<f32> = (0..h * w * c)
            .map(|i| (100 * (i / (w * c)) + 10 * (i / c % w) + i % c) as f32)
            .collect();
        let op = Im2col3x3::new(Geometry {
            layout: Layout::Hwc,
            channels: c,
            input_hw: [h, w],
            output_hw: [2, 2],
            stride: 2,
            pad_before: [1, 1],
        })
        .unwrap();
        assert_eq!(&*op.output_shape(&[1, 3, 4, 2]).unwrap(), &[1, 2, 2, 18]);
        assert!(op.output_shape(&[1, 4, 3, 2]).is_err());
        let mut y = vec![f32::NAN; 2 * 2 * 18];
        op.run(&x, &mut y).unwrap();
        // output (1, 1): taps at rows 1..=3 and columns 1..=3; row 3 is padding
        let patch = &y[3 * 18..];
        let want = [
            110., 111., 120., 121., 130., 131., 210., 211., 220., 221., 230., 231., 0., 0., 0., 0.,
            0., 0.,
        ];
        assert_eq!(patch, want);
        // output (0, 0): row -1 and column -1 are padding
        let first = &y[..18];
        assert_eq!(&first[..8], &[0.0; 8]);
        assert_eq!(&first[8..12], &[0., 1., 10., 11.]);
        assert_eq!(&first[14..], &[100., 101., 110., 111.]);
    }
}
