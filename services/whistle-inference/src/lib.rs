//! Whistle inference: feature frames -> CKCNN probability per channel (tract) -> channel fusion
//! -> debounce -> `WhistleEvent`. The live service (`main.rs`), `detect` and `eval` all run the
//! same [`Detector`]; offline input goes through the same `refsense_dsp::FeatureStream` as the
//! live `audio-feature` service.

pub mod detector;
pub mod direct;
pub mod direction;
pub mod eval;
pub mod hall;
pub mod manifest;
pub mod model;
pub mod offline;
pub mod plot;
pub mod split;

use std::path::{Path, PathBuf};

pub use detector::{Config, Debouncer, Events, FrameRef, Fused, Health};
pub use direction::{Direction, DirectionAccumulator, DirectionConfig, MicArray};
pub use model::WhistleModel;
use refsense_msgs::WhistleEvent;
pub use split::{Resplitter, SplitConfig};

/// The shipped model in this source tree (tests, benchmarks, examples; the binary looks it up
/// at run time: [`model_path`]).
pub const DEFAULT_MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/whistle/whistle-ckcnn-tiny.onnx"
);
/// The previously shipped `small` model (kept for comparison: benchmarks, tests).
pub const PREVIOUS_MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/whistle/whistle-ckcnn-small.onnx"
);
/// The paper-reference model (benchmarks, eval comparisons).
pub const REFERENCE_MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/whistle/whistle-ckcnn-reference.onnx"
);
/// Models directory (manifest, labels, reference vectors).
pub const MODELS_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/whistle");

/// Decision settings for a model: defaults, overridden by the model's MANIFEST.toml entry.
/// Returns the config and a description of where threshold/debounce came from.
pub fn config_for(model: &Path) -> anyhow::Result<(Config, String)> {
    let mut cfg = Config::default();
    let Some(path) = manifest::Manifest::beside(model) else {
        return Ok((
            cfg,
            "built-in defaults (no MANIFEST.toml beside the model)".into(),
        ));
    };
    let m = manifest::Manifest::read(&path)?;
    let Some((name, e)) = m.entry_for(model) else {
        return Ok((
            cfg,
            format!(
                "built-in defaults ({} has no entry for the model)",
                path.display()
            ),
        ));
    };
    if let Some(t) = e.threshold {
        cfg.threshold = t;
    }
    if let Some(k) = e.debounce_frames {
        cfg.debounce_frames = k;
    }
    Ok((cfg, format!("{} [models.{name}]", path.display())))
}

/// Result of one frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameOutput {
    pub fused: Fused,
    /// The whole whistle the frame closed and the onset of the one it confirmed.
    pub events: Events,
}

/// Model + fusion + debounce.
#[derive(Debug)]
pub struct Detector {
    pub model: WhistleModel,
    pub config: Config,
    pub direction_config: DirectionConfig,
    pub split_config: SplitConfig,
    debouncer: Debouncer,
    direction: DirectionAccumulator,
    /// The open whistle's direction once its first frames are in.
    first: Option<Direction>,
    splitter: Resplitter,
    probs: Vec<f32>,
}

impl Detector {
    pub fn new(model: WhistleModel, config: Config) -> Detector {
        Detector {
            debouncer: Debouncer::new(&config),
            model,
            config,
            direction_config: DirectionConfig::default(),
            split_config: SplitConfig::default(),
            direction: DirectionAccumulator::new(),
            first: None,
            splitter: Resplitter::new(),
            probs: Vec::with_capacity(detector::MAX_CHANNELS),
        }
    }

    /// Loads `model` with its manifest settings.
    pub fn load(model: impl AsRef<Path>) -> anyhow::Result<Detector> {
        let (config, _) = config_for(model.as_ref())?;
        Ok(Detector::new(WhistleModel::load(model)?, config))
    }

    /// Runs the model on every channel of the frame (one batched call), fuses and debounces;
    /// the events carry the direction and distance of the frames that make them up.
    pub fn process(&mut self, frame: &FrameRef) -> anyhow::Result<FrameOutput> {
        let n = frame.channels();
        self.model.infer(&frame.features[..n], &mut self.probs)?;
        let fused = detector::fuse(&self.config, frame, &self.probs);
        let mut events = self.debouncer.step(&fused);
        if let Some(e) = events.closed.as_mut() {
            self.locate(e);
        }
        if self.debouncer.took_frame() {
            if self.debouncer.event_frames() == 1 {
                self.direction.reset();
                self.splitter.reset();
                self.first = None;
            }
            self.direction.add(
                &self.direction_config,
                frame.band,
                fused.used_mask,
                fused.peak_bin,
            );
            if events.closed.is_none() && self.debouncer.is_active() {
                self.second_whistle(frame, &fused, &mut events);
            }
        }
        if let Some(e) = events.onset.as_mut() {
            self.locate(e);
        }
        Ok(FrameOutput { fused, events })
    }

    /// Watches the open whistle for a second one that starts while it sounds
    /// ([`split`]): when one does, the open whistle ends there (`events.closed`) and the
    /// second is announced (`events.onset`) with its own direction.
    fn second_whistle(&mut self, frame: &FrameRef, fused: &Fused, events: &mut Events) {
        let dcfg = &self.direction_config;
        if self.first.is_none() && self.direction.frames() >= dcfg.max_frames {
            self.first = self.direction.estimate(dcfg);
        }
        let outcome = self.splitter.frame(
            &self.split_config,
            dcfg,
            self.first.as_ref(),
            fused.start_ns,
            frame.band,
            fused.used_mask,
            fused.peak_bin,
        );
        match outcome {
            split::Outcome::Nothing => {}
            split::Outcome::Started => self.debouncer.probe_begin(fused),
            split::Outcome::Dropped => self.debouncer.probe_drop(),
            split::Outcome::Split { .. } => {
                if let Some((mut ended, onset)) = self.debouncer.split() {
                    self.locate(&mut ended);
                    std::mem::swap(&mut self.direction, self.splitter.candidate_direction_mut());
                    self.first = self.direction.estimate(&self.direction_config);
                    events.closed = Some(ended);
                    events.onset = Some(onset);
                }
            }
        }
    }

    /// Writes the direction and distance of the frames accumulated so far into `e`.
    fn locate(&self, e: &mut WhistleEvent) {
        if let Some(d) = self.direction.estimate(&self.direction_config) {
            e.azimuth_rad = d.azimuth_rad;
            e.direction_confidence = d.confidence;
            e.coherence = d.coherence;
            e.level_db = d.level_db;
            e.distance_m = d.distance_m;
            e.set_rivals(d.rivals.iter().flatten().map(|&(az, v)| {
                (
                    az,
                    if d.coherence > 0.0 {
                        v / d.coherence
                    } else {
                        0.0
                    },
                )
            }));
        }
    }

    /// Per-channel probabilities of the last frame.
    pub fn channel_probabilities(&self) -> &[f32] {
        &self.probs
    }

    /// Closes an open event at the end of the input.
    pub fn finish(&mut self) -> Option<WhistleEvent> {
        let mut e = self.debouncer.finish()?;
        self.locate(&mut e);
        Some(e)
    }

    /// Forgets debounce state (next file / stream).
    pub fn reset(&mut self) {
        self.debouncer.reset();
        self.direction.reset();
        self.splitter.reset();
        self.first = None;
    }
}

/// The shipped model inside a models directory (`DEFAULT_MODEL` is its place in this source
/// tree, for the tests and benchmarks).
pub const DEFAULT_MODEL_NAME: &str = "whistle/whistle-ckcnn-tiny.onnx";

/// `--model`, else the shipped model found at run time (`refsense_models::find`:
/// `$REFSENSE_MODELS`, `./models`, or beside the executable's install or target directory), so
/// the binary carries no path of the checkout that built it.
pub fn model_path(arg: Option<PathBuf>) -> anyhow::Result<PathBuf> {
    match arg {
        Some(p) => Ok(p),
        None => Ok(refsense_models::find(DEFAULT_MODEL_NAME)?),
    }
}
