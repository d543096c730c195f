//! Camera capture: V4L2 devices (the NAO's cameras, feature `v4l2`) and replay of image files.
//! A source hands its frame bytes to a sink, which converts them straight into the loaned
//! shared-memory `CameraFrame` (no intermediate frame copy). The camera loop runs in its own
//! thread with its own iceoryx2 node, so one capture process serves audio and camera.

use refsense_msgs::{CameraFrame, FRAME_MAX_BYTES, Header, PixelFormat, Stage, monotonic_ns};
use refsense_transport::Transport;

pub use crate::Poll;

pub use crate::camera_images::ImageSource;
#[cfg(feature = "v4l2")]
pub use crate::camera_v4l2::{V4l2Config, V4l2Source};

/// Frame bytes as a source has them.
#[derive(Debug, Clone, Copy)]
pub struct RawFrame<'a> {
    pub width: u32,
    pub height: u32,
    /// `Rgb24` (decoded images) or `Yuyv` (cameras).
    pub format: PixelFormat,
    /// Bytes per row of `data`.
    pub stride: usize,
    pub data: &'a [u8],
    /// CLOCK_MONOTONIC capture time.
    pub capture_ns: u64,
    /// Changes when the stream restarts (device re-opened, replay looped).
    pub stream_id: u32,
}

/// Sink a source hands its frame to.
pub type FrameSink<'s> = dyn FnMut(&RawFrame<'_>) -> anyhow::Result<()> + 's;

pub trait FrameSource {
    fn next(&mut self, sink: &mut FrameSink<'_>) -> anyhow::Result<Poll>;
    /// Errors the source recovered from (device re-opens, unreadable images skipped).
    fn recovered_errors(&self) -> u64 {
        0
    }
}

/// Pixel format of the published frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormat {
    /// YUV 4:2:2 (Y0 U Y1 V), as the NAO camera delivers (2 bytes a pixel).
    Yuyv,
    /// Packed RGB24.
    Rgb,
}

impl OutputFormat {
    pub fn pixel_format(self) -> PixelFormat {
        match self {
            OutputFormat::Yuyv => PixelFormat::Yuyv,
            OutputFormat::Rgb => PixelFormat::Rgb24,
        }
    }
}

/// The frames' colour convention lives with their format in `refsense-msgs`.
pub use refsense_msgs::{rgb_to_yuv, yuv_to_rgb};

fn output_geometry(raw: &RawFrame<'_>, format: OutputFormat) -> (u32, usize) {
    let out_fmt = format.pixel_format();
    let width = if out_fmt == PixelFormat::Yuyv {
        raw.width & !1
    } else {
        raw.width
    };
    (width, width as usize * out_fmt.bytes_per_pixel())
}

/// Checks that `raw` is consistent and fits a `CameraFrame` as `format`.
pub fn check_frame(raw: &RawFrame<'_>, format: OutputFormat) -> anyhow::Result<()> {
    let (width, out_stride) = output_geometry(raw, format);
    let h = raw.height as usize;
    let in_row = raw.width as usize * raw.format.bytes_per_pixel();
    anyhow::ensure!(
        width > 0 && h > 0 && out_stride * h <= FRAME_MAX_BYTES,
        "frame {}x{} does not fit a CameraFrame ({FRAME_MAX_BYTES} bytes)",
        raw.width,
        raw.height
    );
    anyhow::ensure!(
        raw.stride >= in_row && raw.data.len() >= raw.stride * (h - 1) + in_row,
        "frame {}x{}: {} bytes with stride {} is too short",
        raw.width,
        raw.height,
        raw.data.len(),
        raw.stride
    );
    Ok(())
}

/// Writes `raw` (checked with [`check_frame`]) into a (stale) shared-memory frame as `format`,
/// converting in place and setting every header field. YUYV output needs an even width (an
/// odd last column is dropped).
pub fn write_frame(raw: &RawFrame<'_>, format: OutputFormat, out: &mut CameraFrame) {
    debug_assert!(check_frame(raw, format).is_ok());
    let out_fmt = format.pixel_format();
    let (width, out_stride) = output_geometry(raw, format);
    let (w, h) = (width as usize, raw.height as usize);
    let in_bpp = raw.format.bytes_per_pixel();
    out.width = width;
    out.height = raw.height;
    out.format = out_fmt as u32;
    out.stride = out_stride as u32;
    out.bytes_used = (out_stride * h) as u32;
    out._reserved = 0;
    for r in 0..h {
        let src = &raw.data[r * raw.stride..r * raw.stride + w * in_bpp];
        let dst = &mut out.data[r * out_stride..(r + 1) * out_stride];
        match (raw.format, out_fmt) {
            (PixelFormat::Rgb24, PixelFormat::Rgb24) | (PixelFormat::Yuyv, PixelFormat::Yuyv) => {
                dst.copy_from_slice(src)
            }
            (PixelFormat::Rgb24, PixelFormat::Yuyv) => {
                for (px, d) in src.chunks_exact(6).zip(dst.chunks_exact_mut(4)) {
                    let a = rgb_to_yuv(px[0], px[1], px[2]);
                    let b = rgb_to_yuv(px[3], px[4], px[5]);
                    let avg = |p: u8, q: u8| (u16::from(p) + u16::from(q)).div_ceil(2) as u8;
                    d.copy_from_slice(&[a[0], avg(a[1], b[1]), b[0], avg(a[2], b[2])]);
                }
            }
            (PixelFormat::Yuyv, PixelFormat::Rgb24) => {
                for (s, d) in src.chunks_exact(4).zip(dst.chunks_exact_mut(6)) {
                    d[..3].copy_from_slice(&yuv_to_rgb(s[0], s[1], s[3]));
                    d[3..].copy_from_slice(&yuv_to_rgb(s[2], s[1], s[3]));
                }
            }
        }
    }
}

/// The camera loop: frames from `source` -> `refsense/camera/frame` until the source ends,
/// or SIGTERM/SIGINT (seen by the audio loop too: the shutdown request is per process). Runs on
/// its own thread with its own node.
pub fn run_camera(
    open: impl FnOnce() -> anyhow::Result<Box<dyn FrameSource>>,
    format: OutputFormat,
) -> anyhow::Result<()> {
    let mut source = open()?;
    let transport = Transport::new("capture-camera")?;
    let mut publisher = transport.publisher::<CameraFrame>()?;
    tracing::info!(?format, "publishing camera frames");
    loop {
        if refsense_transport::shutdown_requested() {
            break;
        }
        let mut sink = |raw: &RawFrame<'_>| -> anyhow::Result<()> {
            let received_ns = monotonic_ns();
            check_frame(raw, format)?;
            publisher.publish(
                Header::captured(raw.capture_ns, raw.stream_id),
                Stage::CameraCapture,
                received_ns,
                |frame| write_frame(raw, format, frame),
            )?;
            Ok(())
        };
        match source.next(&mut sink)? {
            Poll::Delivered | Poll::Retry => {}
            Poll::Wait(d) => {
                if transport.sleep(d).is_break() {
                    break;
                }
            }
            Poll::End => {
                tracing::info!(frames = publisher.published(), "end of camera input");
                break;
            }
        }
    }
    tracing::info!(
        frames = publisher.published(),
        recovered_errors = source.recovered_errors(),
        "camera capture stopped"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Box<CameraFrame> {
        // SAFETY: CameraFrame is plain old data; all-zero is a valid value.
        Box::new(unsafe { core::mem::zeroed() })
    }

    #[test]
    fn rgb_to_yuyv_and_back_in_place() {
        // Constant colour per pixel pair: YUYV's shared chroma loses nothing beyond rounding.
        let (w, h) = (8u32, 3u32);
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let p = i / 2;
                [(p * 30 % 256) as u8, (255 - p * 20) as u8, (p * 7) as u8]
            })
            .collect();
        let raw = RawFrame {
            width: w,
            height: h,
            format: PixelFormat::Rgb24,
            stride: w as usize * 3,
            data: &rgb,
            capture_ns: 1,
            stream_id: 1,
        };
        let mut yuyv = frame();
        check_frame(&raw, OutputFormat::Yuyv).unwrap();
        write_frame(&raw, OutputFormat::Yuyv, &mut yuyv);
        assert_eq!(
            (yuyv.width, yuyv.height, yuyv.stride, yuyv.bytes_used),
            (8, 3, 16, 48)
        );
        assert_eq!(yuyv.format, PixelFormat::Yuyv as u32);
        let back_raw = RawFrame {
            format: PixelFormat::Yuyv,
            stride: 16,
            data: yuyv.pixels(),
            ..raw
        };
        let mut back = frame();
        write_frame(&back_raw, OutputFormat::Rgb, &mut back);
        assert_eq!(back.bytes_used, 72);
        let worst = back
            .pixels()
            .iter()
            .zip(&rgb)
            .map(|(a, b)| (i16::from(*a) - i16::from(*b)).abs())
            .max()
            .unwrap();
        assert!(worst <= 2, "{worst}");
    }

    #[test]
    fn frames_that_do_not_fit_are_refused() {
        let data = vec![0u8; 641 * 481 * 3];
        let raw = RawFrame {
            width: 641,
            height: 481,
            format: PixelFormat::Rgb24,
            stride: 641 * 3,
            data: &data,
            capture_ns: 0,
            stream_id: 0,
        };
        assert!(check_frame(&raw, OutputFormat::Rgb).is_err());
        let short = RawFrame {
            width: 4,
            height: 4,
            data: &data[..20],
            stride: 12,
            ..raw
        };
        assert!(check_frame(&short, OutputFormat::Yuyv).is_err());
    }

    #[test]
    fn image_replay_paces_skips_bad_files_and_ends() {
        let dir = std::env::temp_dir().join(format!("refsense-camera-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("a.png");
        image::RgbImage::from_pixel(700, 300, image::Rgb([1, 2, 3]))
            .save(&good)
            .unwrap();
        let bad = dir.join("b.png");
        std::fs::write(&bad, b"not a png").unwrap();
        let files = crate::camera_images::collect_images(std::slice::from_ref(&dir)).unwrap();
        assert_eq!(files, vec![good.clone(), bad.clone()]);
        let mut src = ImageSource::new(files, 1000.0, false).unwrap();
        let mut sizes = Vec::new();
        let mut results = Vec::new();
        for _ in 0..20 {
            let r = src
                .next(&mut |raw| {
                    sizes.push((raw.width, raw.height));
                    Ok(())
                })
                .unwrap();
            results.push(r);
            match r {
                Poll::End => break,
                Poll::Wait(d) => std::thread::sleep(d),
                _ => {}
            }
        }
        // 700x300 scaled to fit 640x480 with an even width.
        assert_eq!(sizes, vec![(640, 274)]);
        assert_eq!(src.recovered_errors(), 1);
        assert_eq!(results.last(), Some(&Poll::End));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
