//! WAV reading with errors that name the file and the problem. Streams in chunks, so long
//! recordings need no more memory than one chunk.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

/// Sample formats the project accepts (the same set the capture devices deliver).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Int16,
    Int24,
    Int32,
    Float32,
}

impl Format {
    /// Bytes of one sample stored without padding.
    fn width(self) -> usize {
        match self {
            Format::Int16 => 2,
            Format::Int24 => 3,
            Format::Int32 | Format::Float32 => 4,
        }
    }

    /// What an integer sample is divided by to land in [-1, 1] (1 for float samples).
    fn full_scale(self) -> f32 {
        match self {
            Format::Int16 => 32_768.0,
            Format::Int24 => 8_388_608.0,
            Format::Int32 => 2_147_483_648.0,
            Format::Float32 => 1.0,
        }
    }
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
    reader: Reader,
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
        let frames_total = u64::from(reader.duration());
        // hound has parsed and checked the header and stands at the first sample. Samples whose
        // container is exactly their width (every file the robots and the tools write) are read
        // in blocks from there; hound's per-sample decoder costs ~70 instructions a sample
        // (150 k per 4-channel whistle frame, more than the STFT). Any other layout stays
        // with hound.
        let packed =
            block_align(&path).is_some_and(|b| usize::from(b / spec.channels) == format.width());
        let reader = if packed {
            Reader::Packed {
                data: reader.into_inner(),
                bytes: Vec::new(),
            }
        } else {
            Reader::Hound(reader)
        };
        Ok(WavStream {
            frames_total,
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
    /// Whether the samples are read in blocks (their container is exactly their width) or
    /// through hound's per-sample decoder.
    pub fn block_read(&self) -> bool {
        matches!(self.reader, Reader::Packed { .. })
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
        let result = match &mut self.reader {
            Reader::Packed { data, bytes } => {
                read_packed(data, bytes, self.format, wanted, &mut got, out)
            }
            Reader::Hound(reader) => {
                let (r, ch, scale) = (reader, self.channels, self.format.full_scale());
                match self.format {
                    Format::Float32 => fill(r, ch, wanted, &mut got, out, |s: f32| s),
                    _ => fill(r, ch, wanted, &mut got, out, |s: i32| s as f32 / scale),
                }
                .map_err(|e| e.to_string())
            }
        };
        let frames = got / self.channels;
        self.frames_read += frames as u64;
        match result {
            Ok(()) if got == wanted => Ok(frames),
            Ok(()) => Err(self.truncated("data ends early".into())),
            Err(e) => Err(self.truncated(e)),
        }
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

/// Where the samples come from: the file itself in blocks (`Packed`), or hound's decoder.
enum Reader {
    Packed {
        data: BufReader<File>,
        /// The block being decoded, kept between calls.
        bytes: Vec<u8>,
    },
    Hound(hound::WavReader<BufReader<File>>),
}

/// The block align (bytes per frame) of the `fmt ` chunk hound used: the chunks walked as
/// hound walks them (unpadded lengths, the last `fmt ` before `data`); `None` when they cannot
/// be walked (hound then reads the file as it has).
fn block_align(path: &Path) -> Option<u16> {
    let mut f = BufReader::new(File::open(path).ok()?);
    let mut head = [0u8; 12];
    f.read_exact(&mut head).ok()?;
    if &head[..4] != b"RIFF" || &head[8..] != b"WAVE" {
        return None;
    }
    let mut align = None;
    loop {
        let mut chunk = [0u8; 8];
        f.read_exact(&mut chunk).ok()?;
        let mut len = u64::from(u32::from_le_bytes(chunk[4..].try_into().ok()?));
        match &chunk[..4] {
            b"data" => return align,
            b"fmt " if len >= 14 => {
                let mut fmt = [0u8; 14];
                f.read_exact(&mut fmt).ok()?;
                align = Some(u16::from_le_bytes([fmt[12], fmt[13]]));
                len -= 14;
            }
            _ => {}
        }
        std::io::copy(&mut (&mut f).take(len), &mut std::io::sink()).ok()?;
    }
}

/// Reads `wanted` interleaved samples of a packed layout into the planar `out`; `got` counts
/// the samples decoded (a short file leaves it below `wanted`).
fn read_packed(
    data: &mut BufReader<File>,
    bytes: &mut Vec<u8>,
    format: Format,
    wanted: usize,
    got: &mut usize,
    out: &mut [Vec<f32>],
) -> Result<(), String> {
    let width = format.width();
    bytes.clear();
    let filled = data
        .take((wanted * width) as u64)
        .read_to_end(bytes)
        .map_err(|e| e.to_string())?;
    let samples = filled / width;
    let channels = out.len();
    for c in out.iter_mut() {
        c.reserve(samples / channels + 1);
    }
    let scale = format.full_scale();
    let decode = |b: &[u8]| -> f32 {
        match format {
            Format::Int16 => f32::from(i16::from_le_bytes([b[0], b[1]])) / scale,
            Format::Int24 => (i32::from_le_bytes([0, b[0], b[1], b[2]]) >> 8) as f32 / scale,
            Format::Int32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32 / scale,
            Format::Float32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        }
    };
    // Frame by frame; a frame cut short by the end of the file keeps its first channels.
    for frame in bytes[..samples * width].chunks(width * channels) {
        for (c, b) in out.iter_mut().zip(frame.chunks_exact(width)) {
            c.push(decode(b));
        }
    }
    *got = samples;
    Ok(())
}

fn fill<S: hound::Sample>(
    reader: &mut hound::WavReader<BufReader<File>>,
    channels: usize,
    wanted: usize,
    got: &mut usize,
    out: &mut [Vec<f32>],
    convert: impl Fn(S) -> f32,
) -> Result<(), hound::Error> {
    for s in reader.samples::<S>().take(wanted) {
        out[*got % channels].push(convert(s?));
        *got += 1;
    }
    Ok(())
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

    /// Every sample as hound decodes it, interleaved, scaled as `read_chunk` scales.
    fn hound_samples(p: &Path) -> Vec<f32> {
        let mut r = hound::WavReader::open(p).unwrap();
        let spec = r.spec();
        match spec.sample_format {
            hound::SampleFormat::Float => r.samples::<f32>().map(Result::unwrap).collect(),
            hound::SampleFormat::Int => {
                let scale = f64::from(1u32 << (spec.bits_per_sample - 1)) as f32;
                r.samples::<i32>()
                    .map(|s| s.unwrap() as f32 / scale)
                    .collect()
            }
        }
    }

    fn interleaved(p: &Path, chunk: usize) -> Vec<f32> {
        let mut stream = WavStream::open(p).unwrap();
        let mut buf = vec![Vec::new(); stream.channels()];
        let mut all = Vec::new();
        while stream.read_chunk(chunk, &mut buf).unwrap() > 0 {
            for i in 0..buf[0].len() {
                all.extend(buf.iter().map(|c| c[i]));
            }
        }
        all
    }

    #[test]
    fn block_reading_gives_exactly_hounds_samples_whatever_the_layout() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = crate::synth::Rng::new(11);
        let formats = [
            (16, 2, hound::SampleFormat::Int),
            (24, 3, hound::SampleFormat::Int),
            (32, 4, hound::SampleFormat::Int),
            (32, 4, hound::SampleFormat::Float),
            // 24-bit samples in 4-byte containers: not packed, read by hound.
            (24, 4, hound::SampleFormat::Int),
        ];
        for (bits, bytes, fmt) in formats {
            for channels in [1u16, 3, 4, 8] {
                let p = dir
                    .path()
                    .join(format!("{bits}-{bytes}-{fmt:?}-{channels}.wav"));
                let spec_ex = hound::WavSpecEx {
                    spec: spec(channels, 48_000, bits, fmt),
                    bytes_per_sample: bytes,
                };
                let mut w = hound::WavWriter::new_with_spec_ex(
                    std::io::BufWriter::new(File::create(&p).unwrap()),
                    spec_ex,
                )
                .unwrap();
                let full = 1i64 << (bits - 1);
                for i in 0..channels as usize * 1_003 {
                    // The extremes first, then random values over the whole range.
                    let u = match i {
                        0 => -1.0,
                        1 => 1.0,
                        _ => f64::from(rng.uniform()) * 2.0 - 1.0,
                    };
                    match fmt {
                        hound::SampleFormat::Float => w.write_sample(u as f32).unwrap(),
                        hound::SampleFormat::Int => {
                            let v = ((u * full as f64) as i64).clamp(-full, full - 1);
                            w.write_sample(v as i32).unwrap()
                        }
                    }
                }
                w.finalize().unwrap();
                assert_eq!(
                    WavStream::open(&p).unwrap().block_read(),
                    bits == bytes * 8,
                    "{p:?}"
                );
                let want = hound_samples(&p);
                assert_eq!(want.len(), channels as usize * 1_003);
                for chunk in [1, 7, 1_003, 65_536] {
                    let got = interleaved(&p, chunk);
                    assert!(
                        got.iter()
                            .zip(&want)
                            .all(|(a, b)| a.to_bits() == b.to_bits())
                            && got.len() == want.len(),
                        "{bits}-bit in {bytes} bytes, {fmt:?}, {channels} channels, chunks of {chunk}"
                    );
                }
            }
        }
    }

    #[test]
    fn chunks_before_the_samples_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain.wav");
        let x: Vec<f32> = (0..500).map(|i| (i as f32 * 0.01).sin() * 0.5).collect();
        write_i16(&plain, 48_000, &[x.clone(), x]).unwrap();
        let bytes = std::fs::read(&plain).unwrap();
        // hound writes RIFF, fmt, then data: put a LIST chunk between.
        let data_at = bytes.windows(4).position(|w| w == b"data").unwrap();
        let mut with_list = bytes[..data_at].to_vec();
        with_list.extend_from_slice(b"LIST");
        with_list.extend_from_slice(&6u32.to_le_bytes());
        with_list.extend_from_slice(b"INFOxy");
        with_list.extend_from_slice(&bytes[data_at..]);
        let riff = (with_list.len() - 8) as u32;
        with_list[4..8].copy_from_slice(&riff.to_le_bytes());
        let listed = dir.path().join("listed.wav");
        std::fs::write(&listed, &with_list).unwrap();
        assert_eq!(interleaved(&listed, 100), interleaved(&plain, 100));
        assert_eq!(interleaved(&listed, 100), hound_samples(&listed));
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
