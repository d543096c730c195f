//! Frame geometry and pixels: the referee region (ROI), YUYV -> RGB (BT.601), and the MoveNet
//! letterbox with its inverse, so keypoints map back to frame pixels.

use image::RgbImage;
use refsense_msgs::{CameraFrame, FRAME_MAX_BYTES, FRAME_MAX_HEIGHT, FRAME_MAX_WIDTH, PixelFormat};

/// MoveNet Lightning's square input side.
pub const INPUT_SIDE: usize = 192;
/// Bytes of one letterboxed RGB input.
pub const INPUT_BYTES: usize = INPUT_SIDE * INPUT_SIDE * 3;

/// A rectangle in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Roi {
    pub fn full(width: u32, height: u32) -> Roi {
        Roi {
            x: 0,
            y: 0,
            width,
            height,
        }
    }

    /// The source paper's fixed referee region: the centre quarter of the width, the lower half
    /// of the image (640x480 -> x 240, y 240, 160 x 240).
    pub fn paper(width: u32, height: u32) -> Roi {
        let w = (width / 4).max(1);
        Roi {
            x: (width - w.min(width)) / 2,
            y: height / 2,
            width: w.min(width),
            height: (height - height / 2).max(1),
        }
    }

    /// `X,Y,W,H` in pixels.
    pub fn parse(s: &str) -> Result<Roi, String> {
        let v: Vec<u32> = s
            .split(',')
            .map(|p| p.trim().parse::<u32>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("ROI {s:?}: expected X,Y,W,H in pixels ({e})"))?;
        match v[..] {
            [x, y, width, height] if width > 0 && height > 0 => Ok(Roi {
                x,
                y,
                width,
                height,
            }),
            _ => Err(format!(
                "ROI {s:?}: expected X,Y,W,H in pixels with W, H > 0"
            )),
        }
    }

    /// The part of this rectangle inside a `width` x `height` frame; `None` if nothing is.
    pub fn clamp(&self, width: u32, height: u32) -> Option<Roi> {
        let x1 = self.x.saturating_add(self.width).min(width);
        let y1 = self.y.saturating_add(self.height).min(height);
        (self.x < x1 && self.y < y1).then(|| Roi {
            x: self.x,
            y: self.y,
            width: x1 - self.x,
            height: y1 - self.y,
        })
    }

    pub fn as_f32(&self) -> [f32; 4] {
        [
            self.x as f32,
            self.y as f32,
            self.width as f32,
            self.height as f32,
        ]
    }
}

/// Chooses the referee region of each frame. The fixed regions are [`RegionSpec`]; a region
/// computed from the robot's pose (projecting the referee's known field position, behind the
/// touchline on the halfway line, through the camera matrix) is another implementation.
pub trait RoiProvider {
    /// The region for a `width` x `height` frame captured at `capture_ns`; must lie inside it.
    fn roi(&mut self, width: u32, height: u32, capture_ns: u64) -> Roi;
}

/// A fixed region: the whole frame, the paper's region, or a rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegionSpec {
    Full,
    Paper,
    Fixed(Roi),
}

impl core::str::FromStr for RegionSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<RegionSpec, String> {
        match s {
            "full" => Ok(RegionSpec::Full),
            "paper" => Ok(RegionSpec::Paper),
            _ => Roi::parse(s).map(RegionSpec::Fixed),
        }
    }
}

impl RoiProvider for RegionSpec {
    fn roi(&mut self, width: u32, height: u32, _capture_ns: u64) -> Roi {
        let full = Roi::full(width, height);
        match self {
            RegionSpec::Full => full,
            RegionSpec::Paper => Roi::paper(width, height),
            // A rectangle outside this frame falls back to the whole frame (logged by callers
            // that care); a partly outside one is cut to the frame.
            RegionSpec::Fixed(r) => r.clamp(width, height).unwrap_or(full),
        }
    }
}

/// Why a frame cannot be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameError {
    Format(u32),
    Geometry(String),
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Format(c) => write!(f, "unknown pixel format code {c}"),
            FrameError::Geometry(s) => write!(f, "bad frame geometry: {s}"),
        }
    }
}

impl std::error::Error for FrameError {}

/// A borrowed frame: packed RGB24 or YUYV (Y0 U Y1 V), rows `stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub stride: usize,
    pub data: &'a [u8],
}

impl<'a> FrameView<'a> {
    pub fn rgb(image: &'a RgbImage) -> FrameView<'a> {
        FrameView {
            format: PixelFormat::Rgb24,
            width: image.width(),
            height: image.height(),
            stride: image.width() as usize * 3,
            data: image.as_raw(),
        }
    }

    /// Checks a frame from shared memory (its bytes come from another process).
    pub fn from_camera(frame: &'a CameraFrame) -> Result<FrameView<'a>, FrameError> {
        let format =
            PixelFormat::from_code(frame.format).ok_or(FrameError::Format(frame.format))?;
        FrameView::new(
            format,
            frame.width,
            frame.height,
            frame.stride as usize,
            frame.pixels(),
        )
    }

    pub fn new(
        format: PixelFormat,
        width: u32,
        height: u32,
        stride: usize,
        data: &'a [u8],
    ) -> Result<FrameView<'a>, FrameError> {
        let geo = |s: String| Err(FrameError::Geometry(s));
        if width == 0 || height == 0 {
            return geo(format!("{width}x{height}"));
        }
        if format == PixelFormat::Yuyv && !width.is_multiple_of(2) {
            return geo(format!("YUYV needs an even width, got {width}"));
        }
        let row = width as usize * format.bytes_per_pixel();
        if stride < row {
            return geo(format!("stride {stride} < {row} bytes per row"));
        }
        let need = stride * (height as usize - 1) + row;
        if data.len() < need {
            return geo(format!(
                "{width}x{height} needs {need} bytes, {} given",
                data.len()
            ));
        }
        Ok(FrameView {
            format,
            width,
            height,
            stride,
            data,
        })
    }

    /// Copies (RGB) or converts (YUYV) the pixels inside `roi` into `out` (resized to the ROI).
    /// Only the region is converted. `roi` must lie inside the frame.
    pub fn crop_rgb(&self, roi: Roi, out: &mut RgbImage) {
        let roi = roi
            .clamp(self.width, self.height)
            .unwrap_or(Roi::full(self.width, self.height));
        if out.dimensions() != (roi.width, roi.height) {
            *out = RgbImage::new(roi.width, roi.height);
        }
        let w = roi.width as usize;
        let dst = out.as_mut();
        for r in 0..roi.height as usize {
            let src = &self.data[(roi.y as usize + r) * self.stride..];
            let dst_row = &mut dst[r * w * 3..(r + 1) * w * 3];
            match self.format {
                PixelFormat::Rgb24 => {
                    let x0 = roi.x as usize * 3;
                    dst_row.copy_from_slice(&src[x0..x0 + w * 3]);
                }
                PixelFormat::Yuyv => {
                    for (i, px) in dst_row.chunks_exact_mut(3).enumerate() {
                        let x = roi.x as usize + i;
                        let pair = (x & !1) * 2;
                        let rgb = yuv_to_rgb(src[x * 2], src[pair + 1], src[pair + 3]);
                        px.copy_from_slice(&rgb);
                    }
                }
            }
        }
    }
}

const _: () = assert!(FRAME_MAX_WIDTH * FRAME_MAX_HEIGHT * 3 <= FRAME_MAX_BYTES);

/// The frames' colour convention lives with their format in `refsense-msgs`.
pub use refsense_msgs::{rgb_to_yuv, yuv_to_rgb};

/// Packs an RGB image as YUYV (U, V averaged over each pixel pair). Width must be even.
pub fn rgb_to_yuyv(image: &RgbImage, out: &mut Vec<u8>) {
    out.clear();
    for px in image.as_raw().chunks_exact(6) {
        let a = rgb_to_yuv(px[0], px[1], px[2]);
        let b = rgb_to_yuv(px[3], px[4], px[5]);
        let avg = |p: u8, q: u8| ((u16::from(p) + u16::from(q)).div_ceil(2)) as u8;
        out.extend_from_slice(&[a[0], avg(a[1], b[1]), b[0], avg(a[2], b[2])]);
    }
}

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
