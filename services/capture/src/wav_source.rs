//! WAV replay at real-time pace or as fast as possible, keeping all channels.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use refsense_dsp::wav::{Format, WavStream};
use refsense_msgs::{AUDIO_MAX_FRAMES, SampleFormat, monotonic_ns};

use crate::{AudioSource, Block, BlockSink, Pace, Poll};

#[derive(Debug)]
pub struct WavSource {
    path: PathBuf,
    stream: WavStream,
    pace: Pace,
    looping: bool,
    frames_per_block: usize,
    start_ns: u64,
    first_frame: u64,
    stream_id: u32,
    buf: Vec<Vec<f32>>,
}

impl WavSource {
    pub fn open(
        path: PathBuf,
        pace: Pace,
        looping: bool,
        frames_per_block: usize,
    ) -> anyhow::Result<WavSource> {
        let stream = WavStream::open(&path)?;
        let channels = stream.channels();
        Ok(WavSource {
            path,
            stream,
            pace,
            looping,
            frames_per_block: frames_per_block.clamp(1, AUDIO_MAX_FRAMES),
            start_ns: monotonic_ns(),
            first_frame: 0,
            stream_id: 1,
            buf: vec![Vec::new(); channels],
        })
    }

    pub fn sample_rate_hz(&self) -> u32 {
        self.stream.sample_rate_hz()
    }

    pub fn channels(&self) -> usize {
        self.stream.channels()
    }

    fn frame_time_ns(&self, frame: u64) -> u64 {
        self.start_ns + frame * 1_000_000_000 / u64::from(self.stream.sample_rate_hz())
    }
}

impl AudioSource for WavSource {
    fn next(&mut self, sink: &mut BlockSink<'_>) -> anyhow::Result<Poll> {
        let n = self
            .stream
            .read_chunk(self.frames_per_block, &mut self.buf)?;
        if n == 0 {
            if !self.looping {
                return Ok(Poll::End);
            }
            // Same file again as a new stream, continuing the clock without a jump (the end
            // time is taken at the old stream's rate: the file may have been replaced).
            let end_ns = self.frame_time_ns(self.first_frame);
            self.stream = WavStream::open(&self.path)
                .with_context(|| format!("re-opening {} to loop", self.path.display()))?;
            // The file may have been replaced by one with another channel count: one buffer
            // per channel of the new stream (reading into the old count panicked).
            self.buf = vec![Vec::new(); self.stream.channels()];
            self.start_ns = end_ns;
            self.first_frame = 0;
            self.stream_id += 1;
            return Ok(Poll::Retry);
        }
        let capture_ns = self.frame_time_ns(self.first_frame);
        if self.pace == Pace::Realtime {
            // A microphone hands over a block once its last sample exists.
            let due = self.frame_time_ns(self.first_frame + n as u64);
            let now = monotonic_ns();
            if due > now {
                std::thread::sleep(Duration::from_nanos(due - now));
            }
        }
        let block = Block {
            sample_rate_hz: self.stream.sample_rate_hz(),
            format: match self.stream.format() {
                Format::Int16 => SampleFormat::S16,
                Format::Int24 => SampleFormat::S24,
                Format::Int32 => SampleFormat::S32,
                Format::Float32 => SampleFormat::F32,
            },
            first_frame: self.first_frame,
            capture_ns,
            stream_id: self.stream_id,
            channels: self.buf.clone(),
        };
        self.first_frame += n as u64;
        sink(&block)?;
        Ok(Poll::Delivered)
    }
}
