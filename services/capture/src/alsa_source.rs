//! ALSA capture (NAO V6: 4 microphones, 48 kHz or 44.1 kHz, S16 or float), re-opening the
//! device after errors so a microphone that disappears and comes back resumes by itself.

use std::time::Duration;

use alsa::pcm::{Access, Format, HwParams, PCM};
use alsa::{Direction, ValueOr};
use refsense_msgs::{AUDIO_MAX_FRAMES, SampleFormat, monotonic_ns};

use crate::{AudioSource, Block, BlockSink, Poll};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlsaFormat {
    S16,
    F32,
}

#[derive(Debug, Clone)]
pub struct AlsaConfig {
    pub device: String,
    pub channels: u32,
    pub sample_rate_hz: u32,
    pub format: AlsaFormat,
    pub period_frames: usize,
}

struct Open {
    pcm: PCM,
    rate: u32,
}

pub struct AlsaSource {
    config: AlsaConfig,
    open: Option<Open>,
    stream_id: u32,
    first_frame: u64,
    recovered: u64,
    backoff: Duration,
    interleaved_i16: Vec<i16>,
    interleaved_f32: Vec<f32>,
}

impl core::fmt::Debug for AlsaSource {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("AlsaSource")
            .field("config", &self.config)
            .field("open", &self.open.is_some())
            .finish()
    }
}

impl AlsaSource {
    /// Opens the device once so a wrong name or unsupported setting fails at start, clearly.
    pub fn open(config: AlsaConfig) -> anyhow::Result<AlsaSource> {
        let mut s = AlsaSource {
            open: None,
            stream_id: 0,
            first_frame: 0,
            recovered: 0,
            backoff: Duration::from_millis(50),
            interleaved_i16: Vec::new(),
            interleaved_f32: Vec::new(),
            config: config.clone(),
        };
        s.reopen()?;
        Ok(s)
    }

    fn reopen(&mut self) -> anyhow::Result<()> {
        let c = &self.config;
        let ctx =
            |what: &str, e: alsa::Error| anyhow::anyhow!("ALSA device {:?}: {what}: {e}", c.device);
        let pcm = PCM::new(&c.device, Direction::Capture, false).map_err(|e| ctx("open", e))?;
        let rate = {
            let hw = HwParams::any(&pcm).map_err(|e| ctx("hw params", e))?;
            hw.set_channels(c.channels)
                .map_err(|e| ctx(&format!("{} channels", c.channels), e))?;
            hw.set_rate(c.sample_rate_hz, ValueOr::Nearest)
                .map_err(|e| ctx(&format!("rate {} Hz", c.sample_rate_hz), e))?;
            let format = match c.format {
                AlsaFormat::S16 => Format::s16(),
                AlsaFormat::F32 => Format::float(),
            };
            hw.set_format(format).map_err(|e| ctx("sample format", e))?;
            hw.set_access(Access::RWInterleaved)
                .map_err(|e| ctx("interleaved access", e))?;
            hw.set_period_size_near(c.period_frames as alsa::pcm::Frames, ValueOr::Nearest)
                .map_err(|e| ctx("period size", e))?;
            hw.set_periods_near(4, ValueOr::Nearest)
                .map_err(|e| ctx("periods", e))?;
            pcm.hw_params(&hw).map_err(|e| ctx("apply hw params", e))?;
            pcm.hw_params_current()
                .and_then(|h| h.get_rate())
                .map_err(|e| ctx("read back rate", e))?
        };
        pcm.start().map_err(|e| ctx("start", e))?;
        self.open = Some(Open { pcm, rate });
        self.stream_id += 1;
        self.first_frame = 0;
        self.backoff = Duration::from_millis(50);
        tracing::info!(device = %c.device, rate, channels = c.channels, "ALSA capture started");
        Ok(())
    }
}

impl AudioSource for AlsaSource {
    fn next(&mut self, sink: &mut BlockSink<'_>) -> anyhow::Result<Poll> {
        let Some(open) = self.open.as_ref() else {
            std::thread::sleep(self.backoff);
            self.backoff = (self.backoff * 2).min(Duration::from_secs(2));
            if let Err(e) = self.reopen() {
                tracing::warn!(error = %e, "microphone still unavailable");
            }
            return Ok(Poll::Retry);
        };
        let channels = self.config.channels as usize;
        let frames = self.config.period_frames.min(AUDIO_MAX_FRAMES);
        let read = match self.config.format {
            AlsaFormat::S16 => {
                self.interleaved_i16.resize(frames * channels, 0);
                open.pcm
                    .io_i16()
                    .and_then(|io| io.readi(&mut self.interleaved_i16))
            }
            AlsaFormat::F32 => {
                self.interleaved_f32.resize(frames * channels, 0.0);
                open.pcm
                    .io_f32()
                    .and_then(|io| io.readi(&mut self.interleaved_f32))
            }
        };
        let now = monotonic_ns();
        let n = match read {
            Ok(n) => n,
            Err(e) => {
                self.recovered += 1;
                // Overrun (EPIPE) or suspend: try ALSA's recovery, else re-open from scratch.
                if open.pcm.try_recover(e, true).is_err() {
                    tracing::warn!(error = %e, "ALSA read failed; re-opening the device");
                    self.open = None;
                } else {
                    tracing::warn!(error = %e, "ALSA overrun recovered");
                    // Samples were lost: a new stream, so consumers do not splice across a gap.
                    self.stream_id += 1;
                    self.first_frame = 0;
                }
                return Ok(Poll::Retry);
            }
        };
        // The last frame just arrived; the first was captured n frames earlier (plus the
        // driver's queue, which `delay` reports).
        let queued = open.pcm.delay().unwrap_or(0).max(0) as u64;
        let rate = u64::from(open.rate);
        let capture_ns = now.saturating_sub((n as u64 + queued) * 1_000_000_000 / rate);
        let mut planar = vec![Vec::with_capacity(n); channels];
        match self.config.format {
            AlsaFormat::S16 => {
                for (i, s) in self.interleaved_i16[..n * channels].iter().enumerate() {
                    planar[i % channels].push(f32::from(*s) / 32_768.0);
                }
            }
            AlsaFormat::F32 => {
                for (i, s) in self.interleaved_f32[..n * channels].iter().enumerate() {
                    planar[i % channels].push(*s);
                }
            }
        }
        let block = Block {
            sample_rate_hz: open.rate,
            format: match self.config.format {
                AlsaFormat::S16 => SampleFormat::S16,
                AlsaFormat::F32 => SampleFormat::F32,
            },
            first_frame: self.first_frame,
            capture_ns,
            stream_id: self.stream_id,
            channels: planar,
        };
        self.first_frame += n as u64;
        sink(&block)?;
        Ok(Poll::Delivered)
    }

    fn recovered_errors(&self) -> u64 {
        self.recovered
    }
}
