//! Rewrite pass, on the optimised plan after [`super::depthwise_pass`]: a clamped CHW
//! [`Depthwise3x3`] whose only consumer is a [`Pointwise`] (MobileNetV2's depthwise conv and
//! the 1x1 projection after it) writes that conv's integer input directly ([`super::pointwise::Pairs`]), scaled
//! by the clamp's upper bound. The f32 plane between them, the 1x1 conv's search for its
//! largest magnitude and its conversion of the plane into integers all go. So do the first
//! conv's f32 patches: its [`Im2col3x3`] writes the pairs itself, scaled by the input's
//! largest magnitude as the 1x1 conv would (an integer input exactly).
//!
//! The steps differ from the f32 path's: `bound / x_levels` (ReLU6: `6 / x_levels`) instead of
//! `largest / x_levels`, so an input whose largest value is under the bound is held in fewer
//! levels. `models/movenet/int8-study` measured that scaling on MoveNet's 27 real images:
//! 0.046 px mean keypoint error against tract's f32, 0.049 px with each input's own largest.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::bail;

use super::depthwise::{Depthwise3x3, Layout};
use super::im2col::Im2col3x3;
use super::pointwise::Pointwise;
use super::pointwise_pass::sole_consumer;

/// Turns the pass off: `auto` (the default) or `off`, for measuring both on one build
/// (`scripts/nao-check.sh --cost`).
pub const PAIRS_ENV: &str = "REFSENSE_PAIRS";

/// An op that can write its 1x1 conv's integers.
enum Writer<'m> {
    Depthwise(&'m Depthwise3x3),
    Patches(&'m Im2col3x3),
}

/// Returns how many depthwise convs and patches now write their 1x1 conv's integers.
pub(super) fn fuse_pairs(model: &mut TypedModel) -> TractResult<usize> {
    match std::env::var(PAIRS_ENV).as_deref().unwrap_or("auto") {
        "auto" => {}
        "off" => return Ok(0),
        other => bail!("{PAIRS_ENV}={other:?}: expected auto or off"),
    }
    let mut n = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let writer = match (node.op_as::<Depthwise3x3>(), node.op_as::<Im2col3x3>()) {
            (Some(dw), _)
                if dw.geometry.layout == Layout::Chw
                    && dw.pairs.is_none()
                    && dw
                        .clamp
                        .is_some_and(|(lo, hi)| 0.0 <= lo && lo < hi && hi.is_finite()) =>
            {
                Writer::Depthwise(dw)
            }
            (_, Some(patches)) if patches.pairs.is_none() => Writer::Patches(patches),
            _ => continue,
        };
        let Some((conv, 0)) = sole_consumer(model, OutletId::new(id, 0)) else {
            continue;
        };
        let Some(pw) = conv.op_as::<Pointwise>() else {
            continue;
        };
        // a depthwise conv's 1x1 conv reads CHW planes, the patches' one channels last
        let patches_read = matches!(writer, Writer::Patches(_));
        if pw.pairs_input.is_some() || pw.input_channels_last != patches_read {
            continue;
        }
        let writer: Box<dyn TypedOp> = match writer {
            Writer::Depthwise(dw) => Box::new(dw.clone().writing_pairs(pw.x_levels)?),
            Writer::Patches(patches) => Box::new(patches.clone().writing_pairs(pw.x_levels)?),
        };
        let shape = model.outlet_fact(OutletId::new(id, 0))?.shape.as_concrete();
        let Some(shape) = shape.map(<[usize]>::to_vec) else {
            continue;
        };
        let reader = pw.clone().reading_pairs(&shape)?;
        let (conv_id, conv_name, conv_inputs) = (conv.id, conv.name.clone(), conv.inputs.clone());
        let mut patch = TypedModelPatch::default();
        let tap = patch.tap_model(model, node.inputs[0])?;
        let pairs = patch.wire_node(&node.name, writer, &[tap])?;
        let mut inputs = vec![pairs[0]];
        for &r in &conv_inputs[1..] {
            inputs.push(patch.tap_model(model, r)?);
        }
        let out = patch.wire_node(&conv_name, reader, &inputs)?;
        patch.shunt_outside(model, OutletId::new(conv_id, 0), out[0])?;
        patch.apply(model)?;
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::super::depthwise::Geometry;
    use super::*;

    fn values(n: usize, seed: f32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed) * 0.731).sin() * 2.5)
            .collect()
    }

    /// A depthwise conv and its 1x1 projection, through the pairs and through f32: the same
    /// output within the integers' rounding (each input off by at most half a step of either
    /// path's, the weights the same), with and without a residual, channel counts odd and even.
    #[test]
    fn the_pairs_path_is_the_f32_path_within_its_steps() {
        for (c, o, [h, w], stride) in [(6, 4, [12, 12], 1), (7, 5, [6, 6], 1), (24, 8, [13, 11], 2)]
        {
            let g = Geometry {
                layout: Layout::Chw,
                channels: c,
                input_hw: [h, w],
                output_hw: [h.div_ceil(stride), w.div_ceil(stride)],
                stride,
                pad_before: [1, 1],
            };
            let pixels = g.output_hw[0] * g.output_hw[1];
            let x = values(c * h * w, 0.4);
            let dw =
                Depthwise3x3::new(g, values(9 * c, 3.0), values(c, 5.0), Some((0.0, 6.0))).unwrap();
            let mut planes = vec![0.0; c * pixels];
            dw.run(&x, &mut planes).unwrap();
            let weights = values(o * c, 9.0);
            for residual in [None, Some(values(o * pixels, 2.0))] {
                let pw = Pointwise::new(c, o, &weights, &values(o, 1.0), residual.is_some(), None)
                    .unwrap();
                let mut want = vec![0.0; o * pixels];
                pw.run(&planes, residual.as_deref(), &mut want).unwrap();
                let shape = [c, g.output_hw[0], g.output_hw[1]];
                let writer = dw.clone().writing_pairs(pw.x_levels).unwrap();
                let reader = pw.clone().reading_pairs(&shape).unwrap();
                let mut pairs = vec![0; writer.pairs.as_ref().unwrap().layout.ints() + 4];
                // aligned as the tensor is: the sum loop's loads need it
                let skip = pairs.as_ptr().align_offset(16);
                let pairs = &mut pairs[skip..][..writer.pairs.as_ref().unwrap().layout.ints()];
                writer.run_pairs(&x, pairs).unwrap();
                let mut got = vec![0.0; o * pixels];
                reader
                    .run_pairs(pairs, pixels, residual.as_deref(), &mut got)
                    .unwrap();
                let largest = planes.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                let step = (6.0 + largest) / pw.x_levels as f32;
                for oc in 0..o {
                    let row = &weights[oc * c..][..c];
                    let tol = row.iter().map(|w| w.abs()).sum::<f32>() * step + 1e-4;
                    for p in 0..pixels {
                        let (g, w) = (got[oc * pixels + p], want[oc * pixels + p]);
                        assert!(
                            (g - w).abs() <= tol,
                            "{c}->{o} {g:?}: [{oc}][{p}] {g} vs {w} ({tol})"
                        );
                    }
                }
                // a NaN input: NaN out, as from the f32 path
                let mut bad = x.clone();
                bad[c * h * w / 2] = f32::NAN;
                writer.run_pairs(&bad, pairs).unwrap();
                reader
                    .run_pairs(pairs, pixels, residual.as_deref(), &mut got)
                    .unwrap();
                assert!(
                    got.iter().all(|v| v.is_nan()),
                    "{c}->{o}: NaN in, not NaN out"
                );
            }
        }
    }

    /// A misaligned or wrongly sized pairs input, or one whose step is not a finite value of
    /// at least 0, is an error, not a wrong answer.
    #[test]
    fn pairs_of_the_wrong_layout_are_refused() {
        let pw = Pointwise::new(4, 4, &values(16, 1.0), &values(4, 2.0), false, None)
            .unwrap()
            .reading_pairs(&[4, 6, 6])
            .unwrap();
        let mut y = vec![0.0; 4 * 36];
        let pairs = vec![0; 2 * 36 + 4 + 8];
        let skip = pairs.as_ptr().align_offset(16);
        let ok = &pairs[skip..][..2 * 36 + 4];
        pw.run_pairs(ok, 36, None, &mut y).unwrap();
        let short = &pairs[skip..][..2 * 36];
        assert!(pw.run_pairs(short, 36, None, &mut y).is_err());
        for bad in [f32::INFINITY, f32::NAN, -1.0] {
            let mut trailer_bad = pairs.clone();
            trailer_bad[skip + 2 * 36 + 1] = bad.to_bits() as i32;
            let err = pw
                .run_pairs(&trailer_bad[skip..][..2 * 36 + 4], 36, None, &mut y)
                .unwrap_err();
            assert!(format!("{err}").contains("step"), "{err}");
        }
        let misaligned = &pairs[skip + 1..][..2 * 36 + 4];
        let err = pw.run_pairs(misaligned, 36, None, &mut y).unwrap_err();
        assert!(format!("{err}").contains("aligned"), "{err}");
        assert!(
            Pointwise::new(4, 4, &values(16, 1.0), &values(4, 2.0), false, None)
                .unwrap()
                .run_pairs(ok, 36, None, &mut y)
                .is_err()
        );
    }
}
