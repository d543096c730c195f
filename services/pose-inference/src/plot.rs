//! `plot`: one image through the `detect` path ([`detect_image`]: referee region, letterbox,
//! MoveNet, keypoints mapped back to frame pixels, classifier), drawn as a picture: the frame,
//! the region, the COCO-17 skeleton and the gesture with its probability.

use std::path::Path;

use anyhow::Context as _;
use image::RgbImage;
use plotters::prelude::*;
use refsense_plot::{FAMILY, draw_err, register_font};

use crate::classifier::CLASSES;
use crate::features::{SCORE_MIN, present};
use crate::frame::{FrameView, RoiProvider};
use crate::load_image;
use crate::pipeline::{Pose, PosePipeline};

/// Bones and joints the model is sure of (score >= [`SCORE_MIN`], the features' "present").
pub const SKELETON_RGB: RGBColor = RGBColor(0, 255, 255);
/// The referee region.
pub const ROI_RGB: RGBColor = RGBColor(255, 200, 0);
/// Joints below [`SCORE_MIN`]: drawn small and grey, and no bone to them.
const DIM_RGB: RGBColor = RGBColor(150, 150, 150);

/// One image through exactly the path of `pose-inference detect`.
pub fn detect_image(
    pipeline: &mut PosePipeline,
    region: &mut dyn RoiProvider,
    file: &Path,
) -> anyhow::Result<(RgbImage, Pose)> {
    let img = load_image(file)?;
    let view = FrameView::rgb(&img);
    let roi = region.roi(img.width(), img.height(), 0);
    let pose = pipeline
        .process(&view, roi)
        .with_context(|| format!("{}: pose inference", file.display()))?;
    Ok((img, pose))
}

/// Draws the region, skeleton and gesture label over a copy of `img`.
pub fn render(img: &RgbImage, pose: &Pose) -> anyhow::Result<RgbImage> {
    register_font();
    let (w, h) = img.dimensions();
    let mut out = img.clone();
    {
        let canvas = BitMapBackend::with_buffer(&mut out, (w, h)).into_drawing_area();
        // Line widths and text follow the image size (a 640x480 frame: 3 px, 20 px text).
        let unit = (w.max(h) as f64 / 640.0).max(0.6);
        let line = (3.0 * unit).round().max(1.0) as u32;
        let text_px = (20.0 * unit).round().max(11.0);
        let roi = pose.letterbox.roi;
        let (rx0, ry0) = (roi.x as i32, roi.y as i32);
        let (rx1, ry1) = (rx0 + roi.width as i32 - 1, ry0 + roi.height as i32 - 1);
        canvas
            .draw(&Rectangle::new(
                [(rx0, ry0), (rx1, ry1)],
                ROI_RGB.stroke_width(line),
            ))
            .map_err(draw_err)?;
        let kp = &pose.keypoints;
        let at = |j: usize| (kp[j][0].round() as i32, kp[j][1].round() as i32);
        for (a, b) in refsense_msgs::COCO_BONES {
            if present(kp, a) && present(kp, b) {
                canvas
                    .draw(&PathElement::new(
                        [at(a), at(b)],
                        SKELETON_RGB.stroke_width(line),
                    ))
                    .map_err(draw_err)?;
            }
        }
        let r = (2.0 * unit + f64::from(line)).round() as i32;
        for j in 0..kp.len() {
            if !kp[j].iter().all(|v| v.is_finite()) {
                continue;
            }
            if present(kp, j) {
                canvas
                    .draw(&Circle::new(at(j), r, SKELETON_RGB.filled()))
                    .map_err(draw_err)?;
                canvas
                    .draw(&Circle::new(at(j), r, BLACK.stroke_width(1)))
                    .map_err(draw_err)?;
            } else {
                canvas
                    .draw(&Circle::new(at(j), (r / 2).max(2), DIM_RGB.stroke_width(1)))
                    .map_err(draw_err)?;
            }
        }
        let c = &pose.classification;
        let big = (FAMILY, text_px).into_font();
        let small = (FAMILY, (text_px * 0.7).round()).into_font();
        let headline = format!("{} {:.2}", c.gesture.name(), c.probability);
        let joints = kp
            .iter()
            .enumerate()
            .filter(|(j, _)| present(kp, *j))
            .count();
        let parts: Vec<String> = CLASSES
            .iter()
            .zip(c.probabilities)
            .map(|(g, p)| format!("{} {p:.2}", g.name()))
            .chain([format!("{joints}/17 joints >= {SCORE_MIN}")])
            .collect();
        let size = |t: &str, f: &FontDesc<'_>| {
            canvas
                .estimate_text_size(t, &TextStyle::from(f.clone()))
                .map_err(draw_err)
        };
        let pad = (4.0 * unit).round() as i32;
        // The class probabilities, wrapped to the frame's width.
        let max_w = (w as i32 - 2 * pad).max(1) as u32;
        let mut lines: Vec<String> = Vec::new();
        for part in parts {
            match lines.last_mut() {
                Some(l) if size(&format!("{l}  {part}"), &small)?.0 <= max_w => {
                    l.push_str("  ");
                    l.push_str(&part);
                }
                _ => lines.push(part),
            }
        }
        let (hw, hh) = size(&headline, &big)?;
        let line_h = size("Ag", &small)?.1 as i32 + pad;
        let mut box_w = hw as i32;
        for l in &lines {
            box_w = box_w.max(size(l, &small)?.0 as i32);
        }
        let box_w = box_w + 2 * pad;
        let box_h = hh as i32 + 2 * pad + line_h * lines.len() as i32;
        // Above the region when there is room, else inside its top edge; kept in the frame.
        let bx = rx0.min(w as i32 - box_w).max(0);
        let by = if ry0 >= box_h {
            ry0 - box_h
        } else {
            ry0 + line as i32
        };
        canvas
            .draw(&Rectangle::new(
                [(bx, by), (bx + box_w, by + box_h)],
                BLACK.mix(0.65).filled(),
            ))
            .map_err(draw_err)?;
        canvas
            .draw(&Text::new(
                headline,
                (bx + pad, by + pad),
                big.color(&ROI_RGB),
            ))
            .map_err(draw_err)?;
        for (i, l) in lines.into_iter().enumerate() {
            canvas
                .draw(&Text::new(
                    l,
                    (bx + pad, by + 2 * pad + hh as i32 + line_h * i as i32),
                    small.clone().color(&WHITE),
                ))
                .map_err(draw_err)?;
        }
        canvas.present().map_err(draw_err)?;
    }
    Ok(out)
}

/// `pose-inference plot`: one image through the `detect` path, the picture written to `out`.
pub fn plot_file(
    pipeline: &mut PosePipeline,
    region: &mut dyn RoiProvider,
    file: &Path,
    out: &Path,
) -> anyhow::Result<Pose> {
    let (img, pose) = detect_image(pipeline, region, file)?;
    let picture = render(&img, &pose)?;
    refsense_plot::save_png(out, picture.as_raw(), picture.width(), picture.height())?;
    Ok(pose)
}
