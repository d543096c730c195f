//! Capture sources. Audio: ALSA devices (the NAO's microphones) and WAV replay; each yields
//! planar f32 blocks with the CLOCK_MONOTONIC time of their first sample, which the service
//! loop in `main.rs` writes in place into shared memory. Camera ([`camera`]): image replay and
//! V4L2 (feature `v4l2`), run by [`camera::run_camera`] on its own thread with its own node.

pub mod alsa_source;
pub mod camera;
pub mod camera_formats;
pub mod camera_images;
#[cfg(feature = "v4l2")]
pub mod camera_v4l2;
pub mod wav_source;

use refsense_msgs::{AUDIO_MAX_CHANNELS, AUDIO_MAX_FRAMES, AudioChunk, SampleFormat};

/// One block of captured audio.
#[derive(Debug, Clone)]
pub struct Block {
    pub sample_rate_hz: u32,
    pub format: SampleFormat,
    /// Per-channel index of the first frame since the stream (re)started.
    pub first_frame: u64,
    /// CLOCK_MONOTONIC time of the first frame.
    pub capture_ns: u64,
    /// Changes when the stream restarts (device re-opened, file looped).
    pub stream_id: u32,
    pub channels: Vec<Vec<f32>>,
}

impl Block {
    pub fn frames(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    /// Writes this block into a (stale) shared-memory chunk, setting every field.
    pub fn write_into(&self, chunk: &mut AudioChunk) {
        let frames = self.frames().min(AUDIO_MAX_FRAMES);
        let channels = self.channels.len().min(AUDIO_MAX_CHANNELS);
        chunk.sample_rate_hz = self.sample_rate_hz;
        chunk.channels = channels as u16;
        chunk.source_format = self.format as u16;
        chunk.frames = frames as u32;
        chunk._reserved = 0;
        chunk.first_frame = self.first_frame;
        for (c, x) in self.channels.iter().take(channels).enumerate() {
            chunk.channel_mut(c).copy_from_slice(&x[..frames]);
        }
    }
}

/// What a source did when asked for its next block or frame: audio and camera sources have
/// one shape (`next(sink) -> Poll`, `recovered_errors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poll {
    /// A block or frame went to the sink.
    Delivered,
    /// The next one is due in this long (replay pacing).
    Wait(std::time::Duration),
    /// Nothing now (device recovering, a file looped, a broken frame dropped); ask again.
    Retry,
    /// The input ended (end of file or last image, without looping).
    End,
}

/// Sink an audio source hands its block to.
pub type BlockSink<'s> = dyn FnMut(&Block) -> anyhow::Result<()> + 's;

/// A source of audio blocks. Blocks hold at most [`AUDIO_MAX_FRAMES`] frames.
pub trait AudioSource {
    fn next(&mut self, sink: &mut BlockSink<'_>) -> anyhow::Result<Poll>;
    /// Errors the source recovered from (overruns, device re-opens).
    fn recovered_errors(&self) -> u64 {
        0
    }
}

/// How fast replay runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    /// As the microphone would deliver it.
    Realtime,
    /// As fast as consumers take it (blocks are still never dropped by the source).
    Fast,
}
