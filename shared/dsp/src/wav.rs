//! WAV reading with errors that name the file and the problem. Streams in chunks, so long
//! recordings need no more memory than one chunk.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// Sample formats the project accepts (the same set the capture devices deliver).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Int16,
    Int24,
    Int32,
    Float32,
}

#[derive(Debug, thiserror::Error)]
pub enum WavError {
    #[error("{path}: file not found")]
    NotFound { path: PathBuf },
    #[error("{path}: cannot read: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path}: not a WAV file ({reason})")]
    NotWav { path: PathBuf, reason: String },
    #[error(
        "{path}: unsupported sample format {found} (expected 16-, 24- or 32-bit integer PCM or \
         32-bit float)"
    )]
    Unsupported { path: PathBuf, found: String },
    #[error("{path}: {found} channels, expected 1 to 8")]
    Channels { path: PathBuf, found: u16 },
    #[error("{path}: sample rate {found} Hz, expected 16000 Hz or more")]
    SampleRate { path: PathBuf, found: u32 },
    #[error(
        "{path}: truncated or corrupt: the header promises {expected} samples per channel, \
         data ends after {read} ({reason})"
    )]
    Truncated {
        path: PathBuf,
        expected: u64,
        read: u64,
        reason: String,
    },
}

/// An open WAV file, read chunk by chunk into planar f32 in [-1, 1].
pub struct WavStream {
    path: PathBuf,
    reader: hound::WavReader<BufReader<File>>,
    format: Format,
    channels: usize,
    sample_rate_hz: u32,
    frames_total: u64,
    frames_read: u64,
}

impl core::fmt::Debug for WavStream {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("WavStream")
            .field("path", &self.path)
            .field("format", &self.format)
            .field("channels", &self.channels)
            .field("sample_rate_hz", &self.sample_rate_hz)
            .finish()
    }
}

impl WavStream {
    pub fn open(path: impl AsRef<Path>) -> Result<WavStream, WavError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => WavError::NotFound { path: path.clone() },
            _ => WavError::Io {
                path: path.clone(),
                reason: e.to_string(),
            },
        })?;
        let reader = hound::WavReader::new(BufReader::new(file)).map_err(|e| match e {
            hound::Error::IoError(io) => WavError::NotWav {
                path: path.clone(),
                reason: format!("header unreadable: {io}"),
            },
            hound::Error::Unsupported => WavError::Unsupported {
                path: path.clone(),
                found: "(an encoding hound cannot decode)".into(),
            },
            other => WavError::NotWav {
                path: path.clone(),
                reason: other.to_string(),
            },
        })?;
        let spec = reader.spec();
        let format = match (spec.sample_format, spec.bits_per_sample) {
            (hound::SampleFormat::Int, 16) => Format::Int16,
            (hound::SampleFormat::Int, 24) => Format::Int24,
            (hound::SampleFormat::Int, 32) => Format::Int32,
            (hound::SampleFormat::Float, 32) => Format::Float32,
            (kind, bits) => {
                let kind = match kind {
                    hound::SampleFormat::Int => "integer",
                    hound::SampleFormat::Float => "float",
                };
                return Err(WavError::Unsupported {
                    path,
                    found: format!("{bits}-bit {kind}"),
                });
            }
        };
        if spec.channels == 0 || spec.channels > 8 {
            return Err(WavError::Channels {
                path,
                found: spec.channels,
            });
        }
        if spec.sample_rate < 16_000 {
            return Err(WavError::SampleRate {
                path,
                found: spec.sample_rate,
            });
        }
        Ok(WavStream {
            frames_total: u64::from(reader.duration()),
            path,
            reader,
            format,
            channels: usize::from(spec.channels),
            sample_rate_hz: spec.sample_rate,
            frames_read: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn format(&self) -> Format {
        self.format
    }
    pub fn channels(&self) -> usize {
        self.channels
    }
    pub fn sample_rate_hz(&self) -> u32 {
        self.sample_rate_hz
    }
    /// Frames (samples per channel) the header announces.
    pub fn frames_total(&self) -> u64 {
        self.frames_total
    }

    /// Reads up to `max_frames` frames into `out` (one Vec per channel, cleared first).
    /// Returns the frames read; 0 at the end.
    pub fn read_chunk(
        &mut self,
        max_frames: usize,
        out: &mut [Vec<f32>],
    ) -> Result<usize, WavError> {
        for c in out.iter_mut() {
            c.clear();
        }
        let remaining = (self.frames_total - self.frames_read).min(max_frames as u64) as usize;
        let wanted = remaining * self.channels;
        let mut got = 0usize;
        let result = match self.format {
            Format::Float32 => self.fill(wanted, &mut got, out, |s: f32| s),
            Format::Int16 => self.fill(wanted, &mut got, out, |s: i32| s as f32 / 32_768.0),
            Format::Int24 => self.fill(wanted, &mut got, out, |s: i32| s as f32 / 8_388_608.0),
            Format::Int32 => self.fill(wanted, &mut got, out, |s: i32| s as f32 / 2_147_483_648.0),
        };
        let frames = got / self.channels;
        self.frames_read += frames as u64;
        match result {
            Ok(()) if got == wanted => Ok(frames),
            Ok(()) => Err(self.truncated("data ends early".into())),
            Err(e) => Err(self.truncated(e.to_string())),
        }
    }

    fn fill<S: hound::Sample>(
        &mut self,
        wanted: usize,
        got: &mut usize,
        out: &mut [Vec<f32>],
        convert: impl Fn(S) -> f32,
    ) -> Result<(), hound::Error> {
        let channels = self.channels;
        for s in self.reader.samples::<S>().take(wanted) {
            out[*got % channels].push(convert(s?));
            *got += 1;
        }
        Ok(())
    }

    fn truncated(&self, reason: String) -> WavError {
        WavError::Truncated {
            path: self.path.clone(),
            expected: self.frames_total,
            read: self.frames_read,
            reason,
        }
    }
}

/// A whole WAV file in memory, planar.
#[derive(Debug, Clone)]
pub struct Audio {
    pub sample_rate_hz: u32,
    pub format: Format,
    pub channels: Vec<Vec<f32>>,
}

impl Audio {
    pub fn frames(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    pub fn duration_s(&self) -> f64 {
        self.frames() as f64 / f64::from(self.sample_rate_hz)
    }
}

/// Reads a whole WAV file (offline tools, tests).
pub fn read(path: impl AsRef<Path>) -> Result<Audio, WavError> {
    let mut stream = WavStream::open(path)?;
    let mut channels = vec![Vec::new(); stream.channels()];
    let mut chunk = vec![Vec::new(); stream.channels()];
    while stream.read_chunk(65_536, &mut chunk)? > 0 {
        for (c, x) in channels.iter_mut().zip(&chunk) {
            c.extend_from_slice(x);
        }
    }
    Ok(Audio {
        sample_rate_hz: stream.sample_rate_hz(),
        format: stream.format(),
        channels,
    })
}

/// Writes planar f32 audio as 16-bit PCM (the demo's generated input, test fixtures).
pub fn write_i16(
    path: impl AsRef<Path>,
    sample_rate_hz: u32,
    channels: &[Vec<f32>],
) -> Result<(), WavError> {
    let path = path.as_ref();
    let io = |e: hound::Error| WavError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let spec = hound::WavSpec {
        channels: channels.len() as u16,
        sample_rate: sample_rate_hz,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).map_err(io)?;
    let frames = channels.first().map_or(0, Vec::len);
    for i in 0..frames {
        for c in channels {
            let v = (c[i].clamp(-1.0, 1.0) * 32_767.0).round() as i16;
            w.write_sample(v).map_err(io)?;
        }
    }
    w.finalize().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(channels: u16, rate: u32, bits: u16, fmt: hound::SampleFormat) -> hound::WavSpec {
        hound::WavSpec {
            channels,
            sample_rate: rate,
            bits_per_sample: bits,
            sample_format: fmt,
        }
    }

    #[test]
    fn reads_every_supported_format_to_the_same_scale() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(u16, hound::SampleFormat); 4] = [
            (16, hound::SampleFormat::Int),
            (24, hound::SampleFormat::Int),
            (32, hound::SampleFormat::Int),
            (32, hound::SampleFormat::Float),
        ];
        for (bits, fmt) in cases {
            let p = dir.path().join(format!("{bits}{fmt:?}.wav"));
            let mut w = hound::WavWriter::create(&p, spec(2, 44_100, bits, fmt)).unwrap();
            for i in 0..100 {
                let half = if i % 2 == 0 { 0.5 } else { -0.25 };
                match fmt {
                    hound::SampleFormat::Float => w.write_sample(half as f32).unwrap(),
                    hound::SampleFormat::Int => w
                        .write_sample((half * f64::from(1u32 << (bits - 1))) as i32)
                        .unwrap(),
                }
            }
            w.finalize().unwrap();
            let a = read(&p).unwrap();
            assert_eq!(a.channels.len(), 2);
            assert_eq!(a.frames(), 50);
            assert_eq!(a.channels[0][3], 0.5, "{bits} {fmt:?}");
            assert_eq!(a.channels[1][3], -0.25, "{bits} {fmt:?}");
        }
    }

    #[test]
    fn errors_name_the_file_and_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.wav");
        let e = read(&missing).unwrap_err().to_string();
        assert!(e.contains("missing.wav") && e.contains("not found"), "{e}");

        let text = dir.path().join("notes.wav");
        std::fs::write(&text, b"this is not audio at all").unwrap();
        let e = read(&text).unwrap_err().to_string();
        assert!(e.contains("notes.wav") && e.contains("not a WAV"), "{e}");

        let eight = dir.path().join("eight.wav");
        let mut w =
            hound::WavWriter::create(&eight, spec(1, 48_000, 8, hound::SampleFormat::Int)).unwrap();
        w.write_sample(3i8).unwrap();
        w.finalize().unwrap();
        let e = read(&eight).unwrap_err().to_string();
        assert!(
            e.contains("eight.wav") && e.contains("8-bit integer"),
            "{e}"
        );

        let low = dir.path().join("low.wav");
        write_i16(&low, 8_000, &[vec![0.0; 10]]).unwrap();
        let e = read(&low).unwrap_err().to_string();
        assert!(e.contains("low.wav") && e.contains("8000 Hz"), "{e}");
    }

    #[test]
    fn truncated_data_is_an_error_not_a_short_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cut.wav");
        write_i16(&p, 48_000, &[vec![0.25; 4_800]]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("cut.wav") && e.contains("truncated"), "{e}");
    }
}
