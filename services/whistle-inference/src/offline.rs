//! `detect`: WAV files through the live feature code (`FeatureStream` fed by `WavStream`
//! chunks, as `audio-feature extract` does) and the live [`Detector`].

use std::path::Path;

use anyhow::Context as _;
use refsense_dsp::{DEFAULT_HOP, FeatureStream, MODEL_SAMPLE_RATE_HZ, wav::WavStream};
use serde::Serialize;

use crate::{Detector, FrameRef};

#[derive(Debug, Clone, Serialize)]
pub struct Event {
    pub start_s: f64,
    pub end_s: f64,
    pub confidence: f32,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_frequency_hz: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channel_mask: Option<u8>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channels_used: Option<u8>,
    /// Direction in the head frame, degrees counter-clockwise from straight ahead (absent
    /// without three healthy microphones).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub azimuth_deg: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub direction_confidence: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coherence: Option<f32>,
    /// The whistle's peak-bin level, dB re a full-scale sine (with a direction only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level_db: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f32>,
    /// The next best directions (side lobes), strongest first: [azimuth deg, response as a
    /// fraction of the best direction's].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rivals: Vec<[f32; 2]>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FileReport {
    pub file: String,
    pub whistle: bool,
    pub max_probability: f32,
    pub events: Vec<Event>,
    /// Per frame: the fused decision (eval only; not printed).
    #[serde(skip)]
    pub frame_positive: Vec<bool>,
    #[serde(skip)]
    pub frames: u64,
}

pub fn to_event(e: &refsense_msgs::WhistleEvent, verbose: bool) -> Event {
    Event {
        start_s: e.start_ns as f64 / 1e9,
        end_s: e.end_ns as f64 / 1e9,
        confidence: e.confidence,
        peak_frequency_hz: verbose.then_some(e.peak_frequency_hz),
        channel_mask: verbose.then_some(e.channel_mask),
        channels_used: verbose.then_some(e.channels_used),
        azimuth_deg: e.azimuth().map(f32::to_degrees),
        direction_confidence: e.azimuth().map(|_| e.direction_confidence),
        coherence: e.azimuth().map(|_| e.coherence),
        level_db: e.azimuth().map(|_| e.level_db),
        distance_m: e.distance(),
        rivals: e.rivals().map(|(az, v)| [az.to_degrees(), v]).collect(),
    }
}

/// Runs one WAV file. Errors name the file. `verbose` adds peak frequency and channels to the
/// events.
pub fn detect_file(det: &mut Detector, file: &Path, verbose: bool) -> anyhow::Result<FileReport> {
    detect_file_observed(det, file, verbose, &mut |_, _, _| {})
}

/// [`detect_file`], also handing every frame to `observe` with the detector's step and the
/// per-channel probabilities (`plot` draws them).
pub fn detect_file_observed(
    det: &mut Detector,
    file: &Path,
    verbose: bool,
    observe: &mut dyn FnMut(&refsense_dsp::FeatureFrame, &crate::FrameOutput, &[f32]),
) -> anyhow::Result<FileReport> {
    det.reset();
    let mut wav = WavStream::open(file)?;
    let mut stream = FeatureStream::new(wav.sample_rate_hz(), wav.channels(), DEFAULT_HOP)
        .with_context(|| format!("{}", file.display()))?;
    det.model.warm_up(wav.channels())?;
    let mut report = FileReport {
        file: file.display().to_string(),
        whistle: false,
        max_probability: 0.0,
        events: Vec::new(),
        frame_positive: Vec::new(),
        frames: 0,
    };
    let mut failure: Option<anyhow::Error> = None;
    let hop_ns = DEFAULT_HOP as u64 * 1_000_000_000;
    let mut on_frame = |f: &refsense_dsp::FeatureFrame| {
        if failure.is_some() {
            return;
        }
        let level: Vec<f32> = f.stats.iter().map(|s| s.level_dbfs).collect();
        let clip: Vec<f32> = f.stats.iter().map(|s| s.clip_fraction).collect();
        let frame = FrameRef {
            start_ns: f.index * hop_ns / u64::from(MODEL_SAMPLE_RATE_HZ),
            features: &f.features,
            level_dbfs: &level,
            clip_fraction: &clip,
            band: &f.band,
        };
        match det.process(&frame) {
            Ok(step) => {
                observe(f, &step, det.channel_probabilities());
                report.frames += 1;
                report.max_probability = report.max_probability.max(step.fused.probability);
                report.frame_positive.push(step.fused.positive);
                if let Some(e) = step.events.closed {
                    report.events.push(to_event(&e, verbose));
                }
            }
            Err(e) => failure = Some(e),
        }
    };
    let mut chunk = vec![Vec::new(); wav.channels()];
    while wav.read_chunk(1024, &mut chunk)? > 0 {
        let refs: Vec<&[f32]> = chunk.iter().map(Vec::as_slice).collect();
        stream.push(&refs, &mut on_frame);
    }
    stream.finish(&mut on_frame);
    if let Some(e) = failure {
        return Err(e.context(file.display().to_string()));
    }
    if let Some(e) = det.finish() {
        report.events.push(to_event(&e, verbose));
    }
    report.whistle = !report.events.is_empty();
    Ok(report)
}
