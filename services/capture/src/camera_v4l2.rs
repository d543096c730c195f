//! V4L2 capture (mmap streaming) in a set pixel format (YUYV on the NAO; UYVY, RGB3 or MJPG on
//! other robots' cameras), size and rate; frames are decoded and fitted by
//! [`crate::camera_formats::FrameDecoder`]; re-opens the device on error.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use refsense_msgs::monotonic_ns;
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use crate::Poll;
use crate::camera::{FrameSink, FrameSource, RawFrame};
use crate::camera_formats::{DeviceFormat, FrameDecoder};

#[derive(Debug, Clone)]
pub struct V4l2Config {
    /// e.g. `/dev/video0` (NAO V6: top camera), `/dev/video1` (bottom).
    pub device: PathBuf,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    /// The pixel format asked of the device.
    pub format: DeviceFormat,
}

struct Open {
    _device: Device,
    stream: Stream<'static>,
    width: u32,
    height: u32,
    stride: usize,
}

pub struct V4l2Source {
    config: V4l2Config,
    open: Option<Open>,
    stream_id: u32,
    recovered: u64,
    backoff: Duration,
    decoder: FrameDecoder,
}

impl core::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("V4l2Source")
            .field("config", &self.config)
            .field("open", &self.open.is_some())
            .field("stream_id", &self.stream_id)
            .finish_non_exhaustive()
    }
}

fn open(config: &V4l2Config) -> anyhow::Result<Open> {
    let name = config.device.display();
    let device =
        Device::with_path(&config.device).with_context(|| format!("{name}: cannot open"))?;
    let mut fmt = device
        .format()
        .with_context(|| format!("{name}: VIDIOC_G_FMT"))?;
    fmt.width = config.width;
    fmt.height = config.height;
    let want = FourCC::new(&config.format.fourcc());
    fmt.fourcc = want;
    let fmt = device
        .set_format(&fmt)
        .with_context(|| format!("{name}: VIDIOC_S_FMT"))?;
    anyhow::ensure!(
        fmt.fourcc == want,
        "{name}: the device gives {} instead of {want} (set --camera-fourcc to what it has: \
         `v4l2-ctl --list-formats`)",
        fmt.fourcc
    );
    if let Err(e) = device.set_params(&v4l::video::capture::Parameters::with_fps(config.fps)) {
        tracing::warn!(device = %name, error = %e, "cannot set the frame rate");
    }
    let stream = Stream::with_buffers(&device, Type::VideoCapture, 4)
        .with_context(|| format!("{name}: cannot start mmap streaming"))?;
    let stride = (fmt.stride as usize).max(fmt.width as usize * 2);
    tracing::info!(device = %name, width = fmt.width, height = fmt.height, stride, "camera open");
    Ok(Open {
        _device: device,
        stream,
        width: fmt.width,
        height: fmt.height,
        stride,
    })
}

impl V4l2Source {
    /// Opens the device now, so a wrong path fails at start.
    pub fn open(config: V4l2Config) -> anyhow::Result<V4l2Source> {
        let o = open(&config)?;
        Ok(V4l2Source {
            config,
            open: Some(o),
            stream_id: 1,
            recovered: 0,
            backoff: Duration::from_millis(100),
            decoder: FrameDecoder::default(),
        })
    }
}

impl FrameSource for V4l2Source {
    fn next(&mut self, sink: &mut FrameSink<'_>) -> anyhow::Result<Poll> {
        let Some(o) = self.open.as_mut() else {
            match open(&self.config) {
                Ok(o) => {
                    self.open = Some(o);
                    self.stream_id = self.stream_id.wrapping_add(1);
                    self.backoff = Duration::from_millis(100);
                    return Ok(Poll::Retry);
                }
                Err(e) => {
                    tracing::warn!(error = %format!("{e:#}"), "camera re-open failed");
                    let wait = self.backoff;
                    self.backoff = (self.backoff * 2).min(Duration::from_secs(2));
                    return Ok(Poll::Wait(wait));
                }
            }
        };
        match o.stream.next() {
            Ok((buf, meta)) => {
                let now = monotonic_ns();
                // Drivers stamp buffers with CLOCK_MONOTONIC; use it when it is plausible.
                let ts =
                    meta.timestamp.sec as u64 * 1_000_000_000 + meta.timestamp.usec as u64 * 1000;
                let capture_ns = if ts > 0 && ts <= now && now - ts < 1_000_000_000 {
                    ts
                } else {
                    now
                };
                let used = (meta.bytesused as usize).min(buf.len());
                let frame = match self.decoder.decode(
                    self.config.format,
                    o.width,
                    o.height,
                    o.stride,
                    &buf[..used],
                ) {
                    Ok(f) => f,
                    Err(e) => {
                        // A broken frame (a torn JPEG, a short buffer) is counted and dropped.
                        self.recovered += 1;
                        tracing::debug!(error = %format!("{e:#}"), "camera frame dropped");
                        return Ok(Poll::Retry);
                    }
                };
                sink(&RawFrame {
                    width: frame.width,
                    height: frame.height,
                    format: frame.format,
                    stride: frame.stride,
                    data: frame.data,
                    capture_ns,
                    stream_id: self.stream_id,
                })?;
                Ok(Poll::Delivered)
            }
            Err(e) => {
                tracing::warn!(device = %self.config.device.display(), error = %e, "camera error; re-opening");
                self.open = None;
                self.recovered += 1;
                Ok(Poll::Wait(self.backoff))
            }
        }
    }

    fn recovered_errors(&self) -> u64 {
        self.recovered
    }
}
