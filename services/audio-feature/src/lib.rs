//! Audio chunks -> spectra. A plain struct, so replay tests need no shared memory: the service
//! loop feeds it chunks and publishes what it emits.

use refsense_dsp::{FeatureFrame, FeatureStream, MODEL_SAMPLE_RATE_HZ};
use refsense_msgs::AudioChunk;

/// Identifies one continuous input stream; when it changes the STFT starts afresh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct StreamKey {
    stream_id: u32,
    sample_rate_hz: u32,
    channels: u16,
}

#[derive(Debug)]
pub struct AudioFeature {
    hop: usize,
    stream: Option<(StreamKey, FeatureStream)>,
    /// Input frames expected next in the current stream (a gap restarts it).
    next_frame: u64,
    /// Capture time of the current stream's first input frame.
    base_ns: u64,
    pub restarts: u64,
    pub rejected_chunks: u64,
}

impl AudioFeature {
    pub fn new(hop: usize) -> anyhow::Result<AudioFeature> {
        // Validate the hop once, at start, with the real constructor.
        FeatureStream::new(MODEL_SAMPLE_RATE_HZ, 1, hop)?;
        Ok(AudioFeature {
            hop,
            stream: None,
            next_frame: 0,
            base_ns: 0,
            restarts: 0,
            rejected_chunks: 0,
        })
    }

    /// Feeds one chunk (with its header's stream id and capture time); calls `emit` with every
    /// completed frame and the CLOCK_MONOTONIC time of its first sample.
    pub fn process(
        &mut self,
        stream_id: u32,
        capture_ns: u64,
        chunk: &AudioChunk,
        emit: &mut dyn FnMut(&FeatureFrame, u64),
    ) {
        let key = StreamKey {
            stream_id,
            sample_rate_hz: chunk.sample_rate_hz,
            channels: chunk.channels,
        };
        let continuous = matches!(&self.stream, Some((k, _)) if *k == key)
            && chunk.first_frame == self.next_frame;
        if !continuous {
            match FeatureStream::new(chunk.sample_rate_hz, usize::from(chunk.channels), self.hop) {
                Ok(s) => {
                    if self.stream.is_some() {
                        self.restarts += 1;
                        tracing::info!(stream_id, "input stream changed; STFT restarted");
                    }
                    self.stream = Some((key, s));
                    self.base_ns = capture_ns;
                }
                Err(e) => {
                    self.rejected_chunks += 1;
                    tracing::warn!(error = %e, "audio chunk rejected");
                    self.stream = None;
                    return;
                }
            }
        }
        self.next_frame = chunk.first_frame + u64::from(chunk.frames);
        let (_, stream) = self.stream.as_mut().expect("set above");
        let channels: Vec<&[f32]> = (0..usize::from(chunk.channels))
            .map(|c| chunk.channel(c))
            .collect();
        let (base_ns, hop, rate) = (
            self.base_ns,
            self.hop as u64,
            u64::from(chunk.sample_rate_hz),
        );
        stream.push(&channels, &mut |frame| {
            // Frame k starts at model-rate sample k*hop = input frame k*hop*rate/48000 of the
            // stream, whose first frame was captured at `base_ns`.
            let input_frame = frame.index * hop * rate / u64::from(MODEL_SAMPLE_RATE_HZ);
            let start_ns = base_ns + input_frame * 1_000_000_000 / rate;
            emit(frame, start_ns);
        });
    }
}
