//! The temporal rule: a gesture counts only after the same class in `min_frames` consecutive
//! frames (the paper: 4). `none` never confirms. A gap longer than `max_gap_ns` between two
//! frames (lost frames, a stalled camera) or a new stream starts the count afresh.

use refsense_msgs::{Gesture, GestureEvent};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TemporalConfig {
    pub min_frames: u32,
    pub max_gap_ns: u64,
}

impl Default for TemporalConfig {
    fn default() -> TemporalConfig {
        TemporalConfig {
            min_frames: 4,
            // About 6 frame periods at 30 fps; at the NAO's ~5 processed frames/s still
            // consecutive.
            max_gap_ns: 400_000_000,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Run {
    gesture: Gesture,
    first_ns: u64,
    last_ns: u64,
    frames: u32,
    prob_sum: f64,
    emitted: bool,
}

/// What one frame did to the rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuleOutput {
    /// The confirmed gesture at this frame (`None` while no class has held long enough).
    pub gesture: Gesture,
    /// Mean per-frame probability of the current run.
    pub run_probability: f32,
    /// Frames in the current run.
    pub run_frames: u32,
    /// Set on the one frame at which a run first reaches `min_frames`.
    pub event: Option<GestureEvent>,
}

#[derive(Debug, Clone)]
pub struct TemporalFilter {
    config: TemporalConfig,
    run: Option<Run>,
}

impl TemporalFilter {
    pub fn new(config: TemporalConfig) -> TemporalFilter {
        TemporalFilter {
            config: TemporalConfig {
                min_frames: config.min_frames.max(1),
                ..config
            },
            run: None,
        }
    }

    pub fn config(&self) -> TemporalConfig {
        self.config
    }

    /// Forgets the current run (new stream, unreadable frame).
    pub fn reset(&mut self) {
        self.run = None;
    }

    /// Feeds one frame's single-frame answer, with the frame's capture time.
    pub fn push(&mut self, gesture: Gesture, probability: f32, frame_ns: u64) -> RuleOutput {
        let continues = matches!(&self.run, Some(r) if r.gesture == gesture
            && frame_ns >= r.last_ns
            && frame_ns - r.last_ns <= self.config.max_gap_ns);
        let run = match (&mut self.run, continues) {
            (Some(r), true) => {
                r.frames += 1;
                r.last_ns = frame_ns;
                r.prob_sum += f64::from(probability);
                r
            }
            (slot, _) => slot.insert(Run {
                gesture,
                first_ns: frame_ns,
                last_ns: frame_ns,
                frames: 1,
                prob_sum: f64::from(probability),
                emitted: false,
            }),
        };
        let mean = (run.prob_sum / f64::from(run.frames)) as f32;
        let confirmed = run.gesture != Gesture::None && run.frames >= self.config.min_frames;
        let event = (confirmed && !run.emitted).then(|| {
            run.emitted = true;
            GestureEvent {
                first_frame_ns: run.first_ns,
                last_frame_ns: run.last_ns,
                frames: run.frames,
                probability: mean,
                gesture: run.gesture as u8,
                _reserved: [0; 7],
            }
        });
        RuleOutput {
            gesture: if confirmed {
                run.gesture
            } else {
                Gesture::None
            },
            run_probability: mean,
            run_frames: run.frames,
            event,
        }
    }
}
