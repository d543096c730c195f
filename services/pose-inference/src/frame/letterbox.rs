//! The MoveNet letterbox (the region resized into the 192x192 input, centred on black) and its
//! inverse, so keypoints map back to frame pixels.

use image::RgbImage;

use super::{INPUT_BYTES, INPUT_SIDE, Roi};

/// Where a region sits in MoveNet's 192x192 input (the README's letterbox).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// The region of the frame that was letterboxed.
    pub roi: Roi,
    /// s = min(192 / W, 192 / H).
    pub scale: f64,
    pub resized_w: u32,
    pub resized_h: u32,
    pub pad_x: u32,
    pub pad_y: u32,
}

impl Letterbox {
    pub fn new(roi: Roi) -> Letterbox {
        let side = INPUT_SIDE as f64;
        let (w, h) = (f64::from(roi.width.max(1)), f64::from(roi.height.max(1)));
        let scale = (side / w).min(side / h);
        // Python's round() (ties to even), as the reference inputs were made.
        let rw = ((w * scale).round_ties_even() as u32).clamp(1, INPUT_SIDE as u32);
        let rh = ((h * scale).round_ties_even() as u32).clamp(1, INPUT_SIDE as u32);
        Letterbox {
            roi,
            scale,
            resized_w: rw,
            resized_h: rh,
            pad_x: (INPUT_SIDE as u32 - rw) / 2,
            pad_y: (INPUT_SIDE as u32 - rh) / 2,
        }
    }

    /// MoveNet's normalised (x, y) -> frame pixels.
    pub fn to_frame(&self, x_norm: f32, y_norm: f32) -> (f32, f32) {
        let side = INPUT_SIDE as f64;
        let x =
            f64::from(self.roi.x) + (f64::from(x_norm) * side - f64::from(self.pad_x)) / self.scale;
        let y =
            f64::from(self.roi.y) + (f64::from(y_norm) * side - f64::from(self.pad_y)) / self.scale;
        (x as f32, y as f32)
    }

    /// Frame pixels -> MoveNet's normalised (x, y) (the inverse of [`Letterbox::to_frame`]).
    pub fn to_input(&self, x_px: f32, y_px: f32) -> (f32, f32) {
        let side = INPUT_SIDE as f64;
        let x =
            ((f64::from(x_px) - f64::from(self.roi.x)) * self.scale + f64::from(self.pad_x)) / side;
        let y =
            ((f64::from(y_px) - f64::from(self.roi.y)) * self.scale + f64::from(self.pad_y)) / side;
        (x as f32, y as f32)
    }

    /// Resizes `crop` (the region's pixels) with an antialiased bilinear (triangle) filter, as
    /// PIL's BILINEAR does, and pastes it centred on black into `out` (192x192 RGB).
    pub fn apply(&self, crop: &RgbImage, out: &mut [u8; INPUT_BYTES]) {
        out.fill(0);
        let (w, h) = crop.dimensions();
        let (rw, rh) = (self.resized_w, self.resized_h);
        let start = (self.pad_y as usize * INPUT_SIDE + self.pad_x as usize) * 3;
        let dst = &mut out[start..];
        let row_stride = INPUT_SIDE * 3;
        if (w, h) == (rw, rh) {
            for (r, line) in crop.as_raw().chunks_exact(w as usize * 3).enumerate() {
                dst[r * row_stride..][..line.len()].copy_from_slice(line);
            }
            return;
        }
        RESAMPLE.with_borrow_mut(|tmp| {
            resize_triangle(
                crop.as_raw(),
                w as usize,
                h as usize,
                rw as usize,
                rh as usize,
                dst,
                row_stride,
                tmp,
            )
        });
    }
}

thread_local! {
    /// The vertically resampled rows (f32), reused from frame to frame.
    static RESAMPLE: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The taps of one output pixel along one axis: `first` input index and normalised weights.
struct Taps {
    first: usize,
    weights: Vec<f32>,
}

/// `image::imageops::resize` with `FilterType::Triangle` along one axis, `n_in -> n_out`: the
/// same positions, support, weights and normalisation, in the same f32 arithmetic.
fn triangle_taps(n_in: usize, n_out: usize) -> Vec<Taps> {
    let ratio = n_in as f32 / n_out as f32;
    let sratio = if ratio < 1.0 { 1.0 } else { ratio };
    let support = sratio; // the triangle's support is 1
    (0..n_out)
        .map(|o| {
            let centre = (o as f32 + 0.5) * ratio;
            let left = ((centre - support).floor() as i64).clamp(0, n_in as i64 - 1) as usize;
            let right =
                ((centre + support).ceil() as i64).clamp(left as i64 + 1, n_in as i64) as usize;
            let centre = centre - 0.5;
            let mut weights: Vec<f32> = (left..right)
                .map(|i| {
                    let x = ((i as f32 - centre) / sratio).abs();
                    if x < 1.0 { 1.0 - x } else { 0.0 }
                })
                .collect();
            let sum: f32 = weights.iter().fold(0.0, |a, w| a + w);
            for w in &mut weights {
                *w /= sum;
            }
            Taps {
                first: left,
                weights,
            }
        })
        .collect()
}

/// RGB8 `w x h` -> `rw x rh` into `dst` (rows `row_stride` bytes apart): vertical pass to f32,
/// then horizontal pass, rounded and clamped to u8. Byte for byte what `image`'s triangle
/// resize gives (`tests/transforms.rs` checks it), at a fraction of its time: each pass is a
/// straight loop over contiguous rows instead of `get_pixel` calls on four channels.
#[allow(clippy::too_many_arguments)]
fn resize_triangle(
    src: &[u8],
    w: usize,
    h: usize,
    rw: usize,
    rh: usize,
    dst: &mut [u8],
    row_stride: usize,
    tmp: &mut Vec<f32>,
) {
    let rows = triangle_taps(h, rh);
    let cols = triangle_taps(w, rw);
    let line = w * 3;
    tmp.clear();
    tmp.resize(line * rh, 0.0);
    for (taps, acc) in rows.iter().zip(tmp.chunks_exact_mut(line)) {
        for (k, &wt) in taps.weights.iter().enumerate() {
            let row = &src[(taps.first + k) * line..][..line];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += f32::from(v) * wt;
            }
        }
    }
    for (y, acc) in tmp.chunks_exact(line).enumerate() {
        let out = &mut dst[y * row_stride..][..rw * 3];
        for (taps, px) in cols.iter().zip(out.chunks_exact_mut(3)) {
            let mut t = [0f32; 3];
            for (k, &wt) in taps.weights.iter().enumerate() {
                let p = &acc[(taps.first + k) * 3..][..3];
                for c in 0..3 {
                    t[c] += p[c] * wt;
                }
            }
            for c in 0..3 {
                px[c] = t[c].clamp(0.0, 255.0).round() as u8;
            }
        }
    }
}
