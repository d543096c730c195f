//! Replay of PNG/JPEG files as camera frames at a set frame rate.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context as _;
use image::RgbImage;
use refsense_msgs::{PixelFormat, monotonic_ns};

use crate::Poll;
use crate::camera::{FrameSink, FrameSource, RawFrame};

/// The image files named by `paths`: files as given, directories' `*.png`/`*.jpg`/`*.jpeg`
/// sorted by name.
pub fn collect_images(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("{}: cannot list", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                    })
                })
                .collect();
            found.sort();
            files.extend(found);
        } else if p.is_file() {
            files.push(p.clone());
        } else {
            anyhow::bail!("{}: no such image file or directory", p.display());
        }
    }
    anyhow::ensure!(!files.is_empty(), "no PNG/JPEG images in {paths:?}");
    Ok(files)
}

/// Decodes an image as RGB8 and scales it down (keeping the aspect ratio) to fit the camera
/// frame (640x480), with an even width so it also packs as YUYV.
pub fn load_frame_image(path: &Path) -> anyhow::Result<RgbImage> {
    let img = image::ImageReader::open(path)
        .with_context(|| format!("{}: cannot open", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read", path.display()))?
        .decode()
        .with_context(|| format!("{}: not a readable PNG/JPEG image", path.display()))?
        .to_rgb8();
    Ok(crate::camera_formats::fit_to_frame(img))
}

#[derive(Debug)]
pub struct ImageSource {
    files: Vec<PathBuf>,
    period_ns: u64,
    looping: bool,
    index: usize,
    next_due_ns: Option<u64>,
    stream_id: u32,
    skipped: u64,
}

impl ImageSource {
    pub fn new(files: Vec<PathBuf>, fps: f64, looping: bool) -> anyhow::Result<ImageSource> {
        anyhow::ensure!(fps > 0.0 && fps.is_finite(), "--fps must be > 0, got {fps}");
        anyhow::ensure!(!files.is_empty(), "no images to replay");
        Ok(ImageSource {
            files,
            period_ns: (1e9 / fps) as u64,
            looping,
            index: 0,
            next_due_ns: None,
            stream_id: 1,
            skipped: 0,
        })
    }
}

impl FrameSource for ImageSource {
    fn next(&mut self, sink: &mut FrameSink<'_>) -> anyhow::Result<Poll> {
        if self.index == self.files.len() {
            if !self.looping {
                return Ok(Poll::End);
            }
            self.index = 0;
            self.stream_id = self.stream_id.wrapping_add(1);
        }
        let now = monotonic_ns();
        let due = *self.next_due_ns.get_or_insert(now);
        if now < due {
            return Ok(Poll::Wait(Duration::from_nanos(due - now)));
        }
        // Late by more than a frame (a slow decode): do not burst to catch up.
        self.next_due_ns = Some(due.max(now.saturating_sub(self.period_ns)) + self.period_ns);
        let file = &self.files[self.index];
        self.index += 1;
        let img = match load_frame_image(file) {
            Ok(img) => img,
            Err(e) => {
                // One bad file must not stop the replay: skip it (the stream breaks there).
                tracing::warn!(error = %format!("{e:#}"), "image skipped");
                self.skipped += 1;
                self.stream_id = self.stream_id.wrapping_add(1);
                return Ok(Poll::Retry);
            }
        };
        sink(&RawFrame {
            width: img.width(),
            height: img.height(),
            format: PixelFormat::Rgb24,
            stride: img.width() as usize * 3,
            data: img.as_raw(),
            capture_ns: monotonic_ns(),
            stream_id: self.stream_id,
        })?;
        Ok(Poll::Delivered)
    }

    fn recovered_errors(&self) -> u64 {
        self.skipped
    }
}
