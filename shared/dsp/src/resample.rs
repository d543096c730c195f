//! Streaming fixed-ratio resampling (rubato's FFT resampler) that accepts input in any chunk
//! sizes and gives the same output however the input was split, with the resampler's delay
//! removed so output sample times line up with input sample times.

use rubato::{FftFixedIn, Resampler as _};

use crate::DspError;

/// Input frames rubato processes per call.
const CHUNK: usize = 1024;

pub struct Resampler {
    inner: FftFixedIn<f32>,
    pending: Vec<Vec<f32>>,
    output: Vec<Vec<f32>>,
    /// Output samples still to drop at the start (the resampler's delay).
    skip: usize,
    from: u32,
    to: u32,
    /// Input frames consumed and output frames produced (after the delay), to know how many
    /// output samples the stream is owed at the end.
    frames_in: u64,
    frames_out: u64,
}

impl core::fmt::Debug for Resampler {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Resampler")
            .field("from", &self.from)
            .field("to", &self.to)
            .finish()
    }
}

impl Resampler {
    pub fn new(from_hz: u32, to_hz: u32, channels: usize) -> Result<Resampler, DspError> {
        let inner = FftFixedIn::<f32>::new(from_hz as usize, to_hz as usize, CHUNK, 2, channels)
            .map_err(|e| DspError::Resampler {
                from: from_hz,
                to: to_hz,
                reason: e.to_string(),
            })?;
        Ok(Resampler {
            skip: inner.output_delay(),
            output: inner.output_buffer_allocate(true),
            inner,
            pending: vec![Vec::with_capacity(2 * CHUNK); channels],
            from: from_hz,
            to: to_hz,
            frames_in: 0,
            frames_out: 0,
        })
    }

    /// Feeds planar input (all channels the same length) and calls `emit` with planar output
    /// blocks as they become ready.
    pub fn push(&mut self, input: &[&[f32]], emit: &mut dyn FnMut(&[&[f32]])) {
        for (p, x) in self.pending.iter_mut().zip(input) {
            p.extend_from_slice(x);
        }
        self.frames_in += input.first().map_or(0, |x| x.len()) as u64;
        while self.pending[0].len() >= self.inner.input_frames_next() {
            let n = self.inner.input_frames_next();
            let (_, produced) = self
                .inner
                .process_into_buffer(&self.pending, &mut self.output, None)
                .expect("pending holds enough frames and the buffers match the channels");
            for p in &mut self.pending {
                p.drain(..n);
            }
            self.emit_output(produced, None, emit);
        }
    }

    /// Flushes the tail: pads with silence so every input sample reaches the output.
    pub fn finish(&mut self, emit: &mut dyn FnMut(&[&[f32]])) {
        let owed = (self.frames_in as u128 * u128::from(self.to) / u128::from(self.from)) as u64;
        while self.frames_out < owed {
            let n = self.inner.input_frames_next();
            for p in &mut self.pending {
                p.resize(n.max(p.len()), 0.0);
            }
            let (_, produced) = self
                .inner
                .process_into_buffer(&self.pending, &mut self.output, None)
                .expect("pending was padded to the frames the resampler asks for");
            for p in &mut self.pending {
                p.drain(..n);
            }
            let limit = (owed - self.frames_out) as usize;
            self.emit_output(produced, Some(limit), emit);
        }
    }

    fn emit_output(
        &mut self,
        produced: usize,
        limit: Option<usize>,
        emit: &mut dyn FnMut(&[&[f32]]),
    ) {
        let skip = self.skip.min(produced);
        self.skip -= skip;
        let end = limit.map_or(produced, |l| produced.min(skip + l));
        if end > skip {
            let blocks: Vec<&[f32]> = self.output.iter().map(|o| &o[skip..end]).collect();
            self.frames_out += (end - skip) as u64;
            emit(&blocks);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(r: &mut Resampler, input: &[f32], split: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for chunk in input.chunks(split) {
            r.push(&[chunk], &mut |b| out.extend_from_slice(b[0]));
        }
        r.finish(&mut |b| out.extend_from_slice(b[0]));
        out
    }

    fn tone(rate: u32, freq: f32, n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (2.0 * std::f32::consts::PI * freq * i as f32 / rate as f32).sin())
            .collect()
    }

    #[test]
    fn output_does_not_depend_on_how_input_was_split() {
        let x = tone(44_100, 3000.0, 10_000);
        let a = run(&mut Resampler::new(44_100, 48_000, 1).unwrap(), &x, 441);
        let b = run(&mut Resampler::new(44_100, 48_000, 1).unwrap(), &x, 4096);
        assert_eq!(a, b);
        assert_eq!(a.len(), 10_000 * 48_000 / 44_100);
    }

    #[test]
    fn resampled_tone_keeps_its_phase_alignment() {
        let x = tone(44_100, 1000.0, 20_000);
        let y = run(&mut Resampler::new(44_100, 48_000, 1).unwrap(), &x, 1000);
        let expected = tone(48_000, 1000.0, y.len());
        // Away from the edges the delay-compensated output matches the ideal tone.
        let err = y[2000..y.len() - 2000]
            .iter()
            .zip(&expected[2000..])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 0.01, "err = {err}");
    }
}
