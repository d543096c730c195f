//! A 3x3 conv's input as the 1x1 conv [`super::pointwise::Pointwise`] takes it: per output
//! pixel, the 3x3 patch of the input that its taps read, `[ky][kx][channel]`, the padding
//! value where a tap falls in the padding; channels last. With the conv's weights in the same
//! order, a 3x3 conv of `c` channels (group 1) is this op and then a 1x1 conv of `9 c`
//! channels: MoveNet's first conv (3 -> 32 channels, stride 2) runs in the 1x1 conv's 16-bit
//! integers that way.
//!
//! The input is f32, or `i32` where the pass folded the graph's cast of the image into the
//! conv; the padding value is 0, or per channel the value that an affine input scaling the
//! pass folded into the conv's weights takes to 0 (MoveNet's `x / 127.5 - 1`: 127.5). With
//! [`Im2col3x3::writing_pairs`] the patches go straight into the 1x1 conv's integer
//! [`Pairs`], scaled by their largest magnitude.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;

use super::depthwise::Geometry;
use super::pointwise::Pairs;

/// The patches of a channels-last (`[h, w, c]` or `[1, h, w, c]`) input; the output is `[1,
/// oh, ow, 9 c]` f32, or its [`Pairs`]. `geometry.layout` is `Hwc`.
#[derive(Debug, Clone, PartialEq)]
pub struct Im2col3x3 {
    pub geometry: Geometry,
    /// A tap's value in the padding, per channel.
    pub pad: Vec<f32>,
    /// The input is `i32` (f32 otherwise).
    pub integer_input: bool,
    /// The output as the integer pairs of a 1x1 conv whose input takes `x_levels`.
    pub pairs: Option<PatchPairs>,
}

impl Eq for Im2col3x3 {}

/// How an [`Im2col3x3`] writes its patches as a 1x1 conv's integer input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PatchPairs {
    pub x_levels: i32,
    pub layout: Pairs,
}

/// An input value: f32, or an integer the graph would have cast to f32.
trait Sample: Copy {
    fn value(self) -> f32;
    /// The largest magnitude in `x`: NaN if there is a NaN.
    fn largest(x: &[Self]) -> f32;
    /// `x` scaled into `levels`: `round(v * scale)`, or `v * k` for an integer input scaled
    /// exactly (`k`); every value's magnitude is at most the largest the scale was taken from.
    fn levels(x: &[Self], scale: f32, exact: Option<i32>, levels: &mut [i16]);
}

impl Sample for f32 {
    #[inline(always)]
    fn value(self) -> f32 {
        self
    }

    fn largest(x: &[f32]) -> f32 {
        x.iter().fold(0.0f32, |m, v| {
            if v.abs() > m || v.is_nan() {
                v.abs()
            } else {
                m
            }
        })
    }

    fn levels(x: &[f32], scale: f32, _: Option<i32>, levels: &mut [i16]) {
        for (d, v) in levels.iter_mut().zip(x) {
            *d = (v * scale).round_ties_even() as i16;
        }
    }
}

impl Sample for i32 {
    #[inline(always)]
    fn value(self) -> f32 {
        self as f32
    }

    fn largest(x: &[i32]) -> f32 {
        // min and max apart: loops the compiler vectorises
        let lo = x.iter().copied().fold(0, i32::min);
        let hi = x.iter().copied().fold(0, i32::max);
        (i64::from(lo).abs().max(i64::from(hi))) as f32
    }

    fn levels(x: &[i32], scale: f32, exact: Option<i32>, levels: &mut [i16]) {
        match exact {
            // |v| k <= x_levels <= i16::MAX: no overflow
            Some(k) => levels
                .iter_mut()
                .zip(x)
                .for_each(|(d, &v)| *d = (v * k) as i16),
            None => levels
                .iter_mut()
                .zip(x)
                .for_each(|(d, &v)| *d = (v as f32 * scale).round_ties_even() as i16),
        }
    }
}

impl Im2col3x3 {
    pub fn new(geometry: Geometry) -> TractResult<Im2col3x3> {
        geometry.check()?;
        Ok(Im2col3x3 {
            pad: vec![0.0; geometry.channels],
            geometry,
            integer_input: false,
            pairs: None,
        })
    }

    /// The same op taking an `i32` input (`integer_input`) with `pad` in the padding.
    pub fn with_input(mut self, integer_input: bool, pad: Vec<f32>) -> TractResult<Im2col3x3> {
        ensure!(
            pad.len() == self.geometry.channels && pad.iter().all(|v| v.is_finite()),
            "padding values {pad:?} for {} channels",
            self.geometry.channels
        );
        self.integer_input = integer_input;
        self.pad = pad;
        Ok(self)
    }

    /// The same op writing its patches as the [`Pairs`] of a 1x1 conv whose input takes
    /// `x_levels`: each value `v` becomes `round(v * x_levels / m)`, `m` the largest magnitude
    /// of the input and the padding values; for an integer input, `v * floor(x_levels / m)`
    /// (exact) when `m <= x_levels`.
    pub fn writing_pairs(mut self, x_levels: i32) -> TractResult<Im2col3x3> {
        ensure!(
            (1..=i16::MAX as i32).contains(&x_levels),
            "integer pairs of {x_levels} levels"
        );
        let [oh, ow] = self.geometry.output_hw;
        self.pairs = Some(PatchPairs {
            x_levels,
            layout: Pairs::new(9 * self.geometry.channels, oh * ow),
        });
        Ok(self)
    }

    pub(super) fn output_shape(&self, shape: &[usize]) -> TractResult<TVec<usize>> {
        let g = &self.geometry;
        let ([h, w], [oh, ow], c) = (g.input_hw, g.output_hw, g.channels);
        match shape {
            [1, hh, ww, cc] | [hh, ww, cc] if [*hh, *ww, *cc] == [h, w, c] => {
                Ok(match &self.pairs {
                    Some(p) => tvec!(p.layout.ints()),
                    None => tvec!(1, oh, ow, 9 * c),
                })
            }
            _ => bail!("RefsenseIm2col3x3 of {h}x{w}x{c}: input {shape:?}"),
        }
    }

    /// `x` `[h][w][c]`, `y` `[oh][ow][9][c]`.
    pub fn run(&self, x: &[f32], y: &mut [f32]) -> TractResult<()> {
        self.run_f32(x, y)
    }

    fn run_f32<T: Sample>(&self, x: &[T], y: &mut [f32]) -> TractResult<()> {
        let g = &self.geometry;
        let ([h, w], [oh, ow], c) = (g.input_hw, g.output_hw, g.channels);
        ensure!(x.len() == h * w * c && y.len() == oh * ow * 9 * c);
        // an image's 3 channels (or 1) as a constant: each tap's copy is then a few moves
        // instead of a libc call (~20 instructions a tap on the NAO)
        match c {
            3 => self.patches::<3, T>(x, y),
            1 => self.patches::<1, T>(x, y),
            _ => self.patches::<0, T>(x, y),
        }
        Ok(())
    }

    /// [`Im2col3x3::run`] with `C` channels (0: the geometry's).
    #[inline(always)]
    fn patches<const C: usize, T: Sample>(&self, x: &[T], y: &mut [f32]) {
        let g = &self.geometry;
        let (w, ow) = (g.input_hw[1], g.output_hw[1]);
        let c = if C == 0 { g.channels } else { C };
        let pad = &self.pad[..c];
        for (p, patch) in y.chunks_exact_mut(9 * c).enumerate() {
            for (t, dst) in patch.chunks_exact_mut(c).enumerate() {
                match g.tap([p / ow, p % ow], t) {
                    Some([r, col]) => {
                        let src = &x[(r * w + col) * c..][..c];
                        for (d, s) in dst.iter_mut().zip(src) {
                            *d = s.value();
                        }
                    }
                    None => dst.copy_from_slice(pad),
                }
            }
        }
    }

    /// The patches as [`Pairs`] (`pairs`): `y` is the layout's `ints()`.
    fn run_pairs<T: Sample>(&self, x: &[T], y: &mut [i32]) -> TractResult<()> {
        let p = self.pairs.context("RefsenseIm2col3x3 of f32 output")?;
        let g = &self.geometry;
        let ([h, w], [oh, ow], c, s) = (g.input_hw, g.output_hw, g.channels, g.stride);
        ensure!(x.len() == h * w * c && y.len() == p.layout.ints());
        let (rows, trailer) = y.split_at_mut(p.layout.ints() - 4);
        // the largest magnitude: a NaN or an infinity gives NaN outputs, as through f32
        let m = match T::largest(x) {
            m if m.is_nan() => m,
            m => self.pad.iter().fold(m, |m, v| m.max(v.abs())),
        };
        if !m.is_finite() {
            trailer.copy_from_slice(&Pairs::trailer(i32::MIN, 0.0));
            return Ok(());
        }
        let levels = p.x_levels as f32;
        let (scale, step, exact) = match m {
            0.0 => (0.0, 0.0, None),
            m if self.integer_input && m <= levels => {
                let k = (levels / m).floor();
                (k, 1.0 / k, Some(k as i32))
            }
            m => (levels / m, m / levels, None),
        };
        let level = |v: f32| (v * scale).round_ties_even() as i16;
        // the input scaled, in its padded plane: every tap is then at a fixed offset
        let [ph, pw] = g.padded();
        let [pt, pl] = g.pad_before;
        QUANTISED.with_borrow_mut(|q| {
            q.resize(ph * pw * c, 0);
            let pad: Vec<i16> = self.pad.iter().map(|&v| level(v)).collect();
            let fill =
                |px: &mut [i16]| px.chunks_exact_mut(c).for_each(|p| p.copy_from_slice(&pad));
            for (pr, row) in q.chunks_exact_mut(pw * c).enumerate() {
                let Some(r) = pr.checked_sub(pt).filter(|&r| r < h) else {
                    fill(row);
                    continue;
                };
                let (left, rest) = row.split_at_mut(pl * c);
                let (mid, right) = rest.split_at_mut(w * c);
                fill(left);
                fill(right);
                T::levels(&x[r * w * c..][..w * c], scale, exact, mid);
            }
            // patch value k = (ky, kx, channel) of output (oy, ox) at this offset from the
            // output's first tap
            let offset = |k: usize| {
                let (t, ch) = (k / c, k % c);
                ((t / 3) * pw + t % 3) * c + ch
            };
            let k = 9 * c;
            let pixels = oh * ow;
            for (pair, row) in rows.chunks_exact_mut(p.layout.padded).enumerate() {
                let (row, past) = row.split_at_mut(pixels);
                past.fill(0);
                let (even, odd) = (2 * pair, 2 * pair + 1);
                if even >= k {
                    row.fill(0);
                    continue;
                }
                let (a, b) = (offset(even), (odd < k).then(|| offset(odd)));
                // from one output pixel's patch to the next's
                let next = s * c;
                for (oy, out) in row.chunks_exact_mut(ow).enumerate() {
                    let base = oy * s * pw * c;
                    // the furthest value the row reads
                    let last = base + (ow - 1) * next + a.max(b.unwrap_or(0));
                    assert!(last < q.len());
                    let plane = q[base..].as_ptr();
                    // SAFETY: every read is of the value at `base + ox * next + a` or `+ b`,
                    // ox < ow, at most `last`, inside `q` (checked above); the pair read as
                    // one i32 is the values at `a` and `a + 1 = b`. i16 reads are aligned,
                    // the i32 one unaligned.
                    unsafe {
                        match b {
                            #[cfg(target_endian = "little")]
                            Some(b) if b == a + 1 => {
                                // the two values side by side: one read, the even one low
                                for (ox, o) in out.iter_mut().enumerate() {
                                    let at = plane.add(ox * next + a);
                                    *o = at.cast::<i32>().read_unaligned();
                                }
                            }
                            _ => {
                                for (ox, o) in out.iter_mut().enumerate() {
                                    let at = plane.add(ox * next);
                                    let lo = *at.add(a) as u16 as u32;
                                    let hi = b.map_or(0, |b| *at.add(b) as u16 as u32);
                                    *o = (lo | hi << 16) as i32;
                                }
                            }
                        }
                    }
                }
            }
        });
        trailer.copy_from_slice(&Pairs::trailer(0, step));
        Ok(())
    }
}

thread_local! {
    /// The scaled, padded input of the last call, reused.
    static QUANTISED: std::cell::RefCell<Vec<i16>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Op for Im2col3x3 {
    fn name(&self) -> StaticName {
        "RefsenseIm2col3x3".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![
            format!("{:?}", self.geometry),
            format!(
                "input {}, padding {:?}, output {}",
                if self.integer_input { "i32" } else { "f32" },
                self.pad,
                match &self.pairs {
                    Some(p) => format!("integer pairs for {} levels", p.x_levels),
                    None => "f32".into(),
                }
            ),
        ])
    }

    op_as_typed_op!();
}

impl EvalOp for Im2col3x3 {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let x = args_1!(inputs);
        let shape = self.output_shape(x.shape())?;
        let x = x.try_as_plain_ram()?;
        if let Some(p) = &self.pairs {
            // SAFETY: `run_pairs` writes every element before anything reads the tensor.
            let mut y =
                unsafe { Tensor::uninitialized_aligned::<i32>(&[p.layout.ints()], Pairs::ALIGN)? };
            {
                let mut ram = y.try_as_plain_ram_mut()?;
                let out = ram.as_slice_mut::<i32>()?;
                match self.integer_input {
                    true => self.run_pairs(x.as_slice::<i32>()?, out)?,
                    false => self.run_pairs(x.as_slice::<f32>()?, out)?,
                }
            }
            return Ok(tvec!(y.into_tvalue()));
        }
        // SAFETY: `run_f32` writes every element before anything reads the tensor.
        let mut y = unsafe { Tensor::uninitialized::<f32>(&shape)? };
        {
            let mut ram = y.try_as_plain_ram_mut()?;
            let out = ram.as_slice_mut::<f32>()?;
            match self.integer_input {
                true => self.run_f32(x.as_slice::<i32>()?, out)?,
                false => self.run_f32(x.as_slice::<f32>()?, out)?,
            }
        }
        Ok(tvec!(y.into_tvalue()))
    }
}

impl TypedOp for Im2col3x3 {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let want = if self.integer_input {
            i32::datum_type()
        } else {
            f32::datum_type()
        };
        ensure!(
            inputs.len() == 1 && inputs[0].datum_type == want,
            "RefsenseIm2col3x3 takes one {want:?} input, got {inputs:?}"
        );
        let shape = inputs[0]
            .shape
            .as_concrete()
            .context("RefsenseIm2col3x3 needs a concrete input shape")?;
        let shape = self.output_shape(shape)?;
        Ok(tvec!(match self.pairs {
            Some(_) => i32::fact(shape),
            None => f32::fact(shape),
        }))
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

    fn geometries() -> Vec<Geometry> {
        let mut all = vec![];
        for (c, [h, w]) in [(3, [12, 12]), (1, [7, 10]), (2, [5, 3]), (5, [9, 9])] {
            for stride in [1, 2] {
                for pad_before in [[0, 0], [1, 1]] {
                    let output_hw = [h, w].map(|n: usize| n.div_ceil(stride));
                    let g = Geometry {
                        layout: Layout::Hwc,
                        channels: c,
                        input_hw: [h, w],
                        output_hw,
                        stride,
                        pad_before,
                    };
                    if g.check().is_ok() {
                        all.push(g);
                    }
                }
            }
        }
        all
    }

    /// The padding takes the given value per channel, an `i32` input the same values as f32;
    /// as pairs, every patch value is the f32 patch's, scaled by the step in the trailer:
    /// rounded to within half a level from f32, exactly from integers (`v * floor(levels /
    /// m)`), the pixels past the plane and the padding rows zero.
    #[test]
    fn patch_pairs_are_the_scaled_patches() {
        let mut cases = 0;
        for g in geometries() {
            let c = g.channels;
            let [h, w] = g.input_hw;
            let pad: Vec<f32> = (0..c).map(|ch| 127.5 - 40.0 * ch as f32).collect();
            let ints: Vec<i32> = (0..h * w * c).map(|i| (i * 37 % 256) as i32).collect();
            let floats: Vec<f32> = ints.iter().map(|&v| v as f32 * 0.37 - 20.0).collect();
            for integer in [false, true] {
                let op = Im2col3x3::new(g)
                    .unwrap()
                    .with_input(integer, pad.clone())
                    .unwrap();
                let [oh, ow] = g.output_hw;
                let mut patches = vec![f32::NAN; oh * ow * 9 * c];
                if integer {
                    op.run_f32(&ints, &mut patches).unwrap();
                    let as_f32: Vec<f32> = ints.iter().map(|&v| v as f32).collect();
                    let mut want = vec![f32::NAN; patches.len()];
                    op.run(&as_f32, &mut want).unwrap();
                    assert_eq!(patches, want, "{g:?}");
                } else {
                    op.run(&floats, &mut patches).unwrap();
                }
                for (p, patch) in patches.chunks_exact(9 * c).enumerate() {
                    for t in 0..9 {
                        if g.tap([p / ow, p % ow], t).is_none() {
                            assert_eq!(&patch[t * c..][..c], &pad[..], "{g:?}");
                        }
                    }
                }
                let levels = 3000;
                let op = op.writing_pairs(levels).unwrap();
                let layout = op.pairs.unwrap().layout;
                let mut y = vec![-1; layout.ints()];
                if integer {
                    op.run_pairs(&ints, &mut y).unwrap();
                } else {
                    op.run_pairs(&floats, &mut y).unwrap();
                }
                let trailer = &y[layout.ints() - 4..];
                assert_eq!((trailer[0], trailer[2], trailer[3]), (0, 0, 0), "{g:?}");
                let step = f32::from_bits(trailer[1] as u32);
                let input: Vec<f32> = match integer {
                    true => ints.iter().map(|&v| v as f32).collect(),
                    false => floats.clone(),
                };
                let m = input.iter().chain(&pad).fold(0.0f32, |m, v| m.max(v.abs()));
                if integer {
                    let k = (levels as f32 / m).floor();
                    assert_eq!(step, 1.0 / k, "{g:?}");
                } else {
                    assert_eq!(step, m / levels as f32, "{g:?}");
                }
                let pixels = oh * ow;
                for (pair, row) in y[..layout.ints() - 4].chunks(layout.padded).enumerate() {
                    for (px, &v) in row.iter().enumerate() {
                        for (half, level) in [(0, v as i16), (1, (v >> 16) as i16)] {
                            let k = 2 * pair + half;
                            let value = match (k < 9 * c, px < pixels) {
                                (true, true) => patches[px * 9 * c + k],
                                _ => 0.0,
                            };
                            let off = (f32::from(level) * step - value).abs();
                            let tol = if integer && value.fract() == 0.0 {
                                1e-3 * step
                            } else {
                                0.5001 * step
                            };
                            assert!(off <= tol, "{g:?} {integer}: {k} at {px}: {level} {value}");
                        }
                    }
                }
                cases += 1;
            }
        }
        assert!(cases >= 24, "{cases}");
    }

    /// A NaN or an infinity in an f32 input sets the trailer's NaN flag (the 1x1 conv's
    /// output is then NaN, as through f32); padding values that are not finite are refused.
    #[test]
    fn a_non_finite_input_sets_the_pairs_flag() {
        let g = geometries()[0];
        let [h, w] = g.input_hw;
        let n = h * w * g.channels;
        let op = Im2col3x3::new(g).unwrap().writing_pairs(1000).unwrap();
        let ints = op.pairs.unwrap().layout.ints();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for at in [0, n / 2, n - 1] {
                let mut x: Vec<f32> = (0..n).map(|i| i as f32 * 0.01).collect();
                x[at] = bad;
                let mut y = vec![0; ints];
                op.run_pairs(&x, &mut y).unwrap();
                assert!(y[ints - 4] < 0, "{bad} at {at}");
            }
        }
        let refused = Im2col3x3::new(g)
            .unwrap()
            .with_input(false, vec![f32::NAN; g.channels]);
        assert!(refused.is_err());
    }
}
