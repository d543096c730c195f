//! What a camera delivers, turned into what refsense publishes: YUYV or RGB24 that fits a
//! `CameraFrame` (640x480). The NAO's YUYV 640x480 passes through untouched; other robots'
//! cameras are configuration (`--camera-fourcc`, `--camera-width/height`): UYVY is reordered,
//! RGB3 passes through, MJPG (most USB cameras) is decoded, and any frame larger than 640x480
//! is scaled down to fit (the referee region and MoveNet's 192x192 input need no more).

use anyhow::Context as _;
use image::RgbImage;
use refsense_msgs::{FRAME_MAX_HEIGHT, FRAME_MAX_WIDTH, PixelFormat, yuv_to_rgb};

/// The V4L2 pixel format asked of the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceFormat {
    /// YUV 4:2:2 as Y0 U Y1 V (the NAO V6 cameras).
    Yuyv,
    /// YUV 4:2:2 as U Y0 V Y1.
    Uyvy,
    /// Packed RGB24.
    Rgb3,
    /// Motion JPEG: one JPEG per frame.
    Mjpg,
}

impl DeviceFormat {
    /// The V4L2 FourCC.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            DeviceFormat::Yuyv => *b"YUYV",
            DeviceFormat::Uyvy => *b"UYVY",
            DeviceFormat::Rgb3 => *b"RGB3",
            DeviceFormat::Mjpg => *b"MJPG",
        }
    }

    /// Bytes per pixel of an uncompressed row (0 for MJPG).
    fn bytes_per_pixel(self) -> usize {
        match self {
            DeviceFormat::Yuyv | DeviceFormat::Uyvy => 2,
            DeviceFormat::Rgb3 => 3,
            DeviceFormat::Mjpg => 0,
        }
    }
}

/// `img` scaled down (aspect kept, even width so it also packs as YUYV) to fit a
/// `CameraFrame`; unchanged when it fits.
pub fn fit_to_frame(img: RgbImage) -> RgbImage {
    let (w, h) = img.dimensions();
    let s = (FRAME_MAX_WIDTH as f64 / f64::from(w))
        .min(FRAME_MAX_HEIGHT as f64 / f64::from(h))
        .min(1.0);
    let nw = (((f64::from(w) * s) as u32) & !1).max(2);
    let nh = ((f64::from(h) * s) as u32).max(1);
    if (nw, nh) == (w, h) {
        img
    } else {
        image::imageops::resize(&img, nw, nh, image::imageops::FilterType::Triangle)
    }
}

/// A decoded frame, borrowed from the device buffer or the decoder's own.
#[derive(Debug, Clone, Copy)]
pub struct Decoded<'a> {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub stride: usize,
    pub data: &'a [u8],
}

/// Turns device buffers into publishable frames, reusing its buffers frame after frame.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    reordered: Vec<u8>,
    rgb: Option<RgbImage>,
}

impl FrameDecoder {
    /// One device buffer of `format` (`width` x `height`, `stride` bytes a row; ignored for
    /// MJPG) as a frame that fits a `CameraFrame`, or what is wrong with it.
    pub fn decode<'a>(
        &'a mut self,
        format: DeviceFormat,
        width: u32,
        height: u32,
        stride: usize,
        data: &'a [u8],
    ) -> anyhow::Result<Decoded<'a>> {
        let (w, h) = (width as usize, height as usize);
        let bpp = format.bytes_per_pixel();
        if format != DeviceFormat::Mjpg {
            anyhow::ensure!(
                w > 0 && h > 0 && stride >= w * bpp && data.len() >= stride * (h - 1) + w * bpp,
                "{:?} frame {width}x{height}: {} bytes with stride {stride} is too short",
                format,
                data.len()
            );
        }
        let fits = w <= FRAME_MAX_WIDTH && h <= FRAME_MAX_HEIGHT;
        match (format, fits) {
            (DeviceFormat::Yuyv, true) => Ok(Decoded {
                format: PixelFormat::Yuyv,
                width,
                height,
                stride,
                data,
            }),
            (DeviceFormat::Rgb3, true) => Ok(Decoded {
                format: PixelFormat::Rgb24,
                width,
                height,
                stride,
                data,
            }),
            (DeviceFormat::Uyvy, true) => {
                self.reordered.clear();
                for r in 0..h {
                    for q in data[r * stride..r * stride + w * 2].chunks_exact(4) {
                        self.reordered.extend_from_slice(&[q[1], q[0], q[3], q[2]]);
                    }
                }
                Ok(Decoded {
                    format: PixelFormat::Yuyv,
                    width: width & !1,
                    height,
                    stride: (w & !1) * 2,
                    data: &self.reordered,
                })
            }
            _ => {
                let img = match format {
                    DeviceFormat::Mjpg => {
                        image::load_from_memory_with_format(data, image::ImageFormat::Jpeg)
                            .context("MJPG frame is not a readable JPEG")?
                            .to_rgb8()
                    }
                    DeviceFormat::Rgb3 => RgbImage::from_fn(width, height, |x, y| {
                        let i = y as usize * stride + x as usize * 3;
                        image::Rgb([data[i], data[i + 1], data[i + 2]])
                    }),
                    DeviceFormat::Yuyv | DeviceFormat::Uyvy => {
                        let (yi, ui, vi) = if format == DeviceFormat::Yuyv {
                            ([0, 2], 1, 3)
                        } else {
                            ([1, 3], 0, 2)
                        };
                        RgbImage::from_fn(width & !1, height, |x, y| {
                            let q = y as usize * stride + (x as usize & !1) * 2;
                            let px = &data[q..q + 4];
                            image::Rgb(yuv_to_rgb(px[yi[x as usize & 1]], px[ui], px[vi]))
                        })
                    }
                };
                let img = self.rgb.insert(fit_to_frame(img));
                Ok(Decoded {
                    format: PixelFormat::Rgb24,
                    width: img.width(),
                    height: img.height(),
                    stride: img.width() as usize * 3,
                    data: img.as_raw(),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use refsense_msgs::rgb_to_yuv;

    fn yuyv(w: usize, h: usize, y: u8, u: u8, v: u8) -> Vec<u8> {
        [y, u, y, v].repeat(w / 2 * h)
    }

    #[test]
    fn the_naos_yuyv_passes_through_untouched() {
        let data = yuyv(640, 480, 100, 120, 140);
        let mut d = FrameDecoder::default();
        let f = d.decode(DeviceFormat::Yuyv, 640, 480, 1280, &data).unwrap();
        assert_eq!((f.format, f.width, f.height), (PixelFormat::Yuyv, 640, 480));
        assert!(std::ptr::eq(f.data, data.as_slice()));
    }

    #[test]
    fn uyvy_is_reordered_to_yuyv() {
        let data = [10u8, 20, 30, 40].repeat(2 * 2); // U Y0 V Y1, 4x2 pixels
        let mut d = FrameDecoder::default();
        let f = d.decode(DeviceFormat::Uyvy, 4, 2, 8, &data).unwrap();
        assert_eq!(f.format, PixelFormat::Yuyv);
        assert_eq!(&f.data[..4], &[20, 10, 40, 30]);
    }

    #[test]
    fn a_720p_camera_is_scaled_to_fit_and_keeps_its_colour() {
        let [y, u, v] = rgb_to_yuv(200, 40, 30);
        let data = yuyv(1280, 720, y, u, v);
        let mut d = FrameDecoder::default();
        let f = d
            .decode(DeviceFormat::Yuyv, 1280, 720, 2560, &data)
            .unwrap();
        assert_eq!(
            (f.format, f.width, f.height),
            (PixelFormat::Rgb24, 640, 360)
        );
        let px = &f.data[3 * (180 * 640 + 320)..][..3];
        for (got, want) in px.iter().zip([200u8, 40, 30]) {
            assert!(got.abs_diff(want) <= 3, "{px:?}");
        }
        let full_hd = yuyv(1920, 1080, y, u, v);
        let f = d
            .decode(DeviceFormat::Uyvy, 1920, 1080, 3840, &full_hd)
            .unwrap();
        assert!(f.width <= 640 && f.height <= 480 && f.width % 2 == 0);
        assert_eq!(f.data.len(), f.stride * f.height as usize);
    }

    #[test]
    fn mjpg_frames_are_decoded_and_a_broken_one_is_an_error() {
        let img = RgbImage::from_fn(800, 600, |x, _| image::Rgb([(x % 256) as u8, 90, 160]));
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&img)
            .unwrap();
        let mut d = FrameDecoder::default();
        let f = d.decode(DeviceFormat::Mjpg, 800, 600, 0, &jpeg).unwrap();
        assert_eq!(
            (f.format, f.width, f.height),
            (PixelFormat::Rgb24, 640, 480)
        );
        let px = &f.data[3 * (240 * 640 + 10)..][..3];
        assert!(
            px[1].abs_diff(90) <= 6 && px[2].abs_diff(160) <= 6,
            "{px:?}"
        );
        let e = d
            .decode(DeviceFormat::Mjpg, 800, 600, 0, &jpeg[..100])
            .unwrap_err();
        assert!(format!("{e:#}").contains("MJPG"), "{e:#}");
    }

    #[test]
    fn a_short_buffer_is_an_error_naming_the_format() {
        let mut d = FrameDecoder::default();
        let e = d
            .decode(DeviceFormat::Rgb3, 640, 480, 1920, &[0u8; 1000])
            .unwrap_err();
        assert!(
            e.to_string().contains("Rgb3") && e.to_string().contains("too short"),
            "{e}"
        );
    }
}
