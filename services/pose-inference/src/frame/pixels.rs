//! A borrowed camera frame (RGB24 or YUYV) checked for its geometry, its region cropped to RGB
//! (YUYV -> RGB by BT.601), and the reverse packing for tests and replay.

use image::RgbImage;
use refsense_msgs::{CameraFrame, FRAME_MAX_BYTES, FRAME_MAX_HEIGHT, FRAME_MAX_WIDTH, PixelFormat};

use super::Roi;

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
