//! Two whistles heard as one: a whistle that starts while another is still sounding.
//!
//! In a hall full of fields the next field's referee often blows first, and ours starts while
//! that whistle still sounds. The debounce sees one long run of positive frames: one event,
//! whose direction (taken from its first frames, [`DirectionConfig::max_frames`]) is the other
//! field's, so the field test throws our referee's whistle away with it.
//!
//! [`Resplitter`] watches the open whistle's level at its peak bins. A frame at least
//! [`SplitConfig::onset_jump_db`] above the mean of the [`SplitConfig::history_frames`] before
//! it may be a new whistle's onset: from there a second direction is gathered over the same
//! number of frames as the first. The whistle is split in two at that frame when those frames
//! stayed [`SplitConfig::sustain_db`] above the level before the onset (their median) *and* their
//! direction is more than [`SplitConfig::min_turn_deg`] from the first one (another source, not
//! the same referee blowing harder). Otherwise the candidate is dropped and the whistle stays
//! one event. Only after the first direction is complete, so every event keeps its own.

use std::collections::VecDeque;

use refsense_dsp::BandBins;

use crate::direction::{Direction, DirectionAccumulator, DirectionConfig, angle_diff, frame_power};

#[derive(Debug, Clone, PartialEq)]
pub struct SplitConfig {
    /// Off: every run of positive frames stays one whistle.
    pub enabled: bool,
    /// How much louder than the frames before it a frame must be to start a candidate, dB.
    pub onset_jump_db: f32,
    /// How many frames before a candidate its jump is measured against.
    pub history_frames: usize,
    /// How much louder than before the onset the candidate's frames must stay (their median), dB.
    pub sustain_db: f32,
    /// How far the candidate's direction must be from the first whistle's, degrees.
    pub min_turn_deg: f32,
}

impl Default for SplitConfig {
    /// Chosen on the simulated hall's fit half (`models/whistle/hall/README.md`): of 6 / 3,
    /// 4 / 2 and 3 / 1.5 dB (jump / sustain) and 25 or 45 deg, 4 / 2 dB and 25 deg kept the
    /// most own whistles for the team.
    fn default() -> SplitConfig {
        SplitConfig {
            enabled: true,
            onset_jump_db: 4.0,
            history_frames: 4,
            sustain_db: 2.0,
            min_turn_deg: 25.0,
        }
    }
}

/// What one frame did to a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Nothing,
    /// A candidate onset starts at this frame.
    Started,
    /// The candidate was not a second whistle.
    Dropped,
    /// The candidate is a second whistle that began at `start_ns`: its direction is in
    /// [`Resplitter::candidate_direction_mut`].
    Split {
        start_ns: u64,
    },
}

#[derive(Debug, Clone)]
struct Candidate {
    start_ns: u64,
    /// Mean frame power before the onset.
    before: f32,
}

/// See the module docs. One per detector; [`Resplitter::reset`] at every new whistle.
#[derive(Debug, Clone)]
pub struct Resplitter {
    history: VecDeque<f32>,
    candidate: Option<Candidate>,
    /// The candidate's frame powers.
    powers: Vec<f32>,
    direction: DirectionAccumulator,
}

impl Default for Resplitter {
    fn default() -> Self {
        Self::new()
    }
}

impl Resplitter {
    pub fn new() -> Resplitter {
        Resplitter {
            history: VecDeque::with_capacity(16),
            candidate: None,
            powers: Vec::with_capacity(64),
            direction: DirectionAccumulator::new(),
        }
    }

    /// A new whistle begins.
    pub fn reset(&mut self) {
        self.history.clear();
        self.candidate = None;
        self.direction.reset();
    }

    /// The direction gathered since the candidate's onset (after [`Outcome::Split`]: the
    /// second whistle's; swap it with the detector's own).
    pub fn candidate_direction_mut(&mut self) -> &mut DirectionAccumulator {
        &mut self.direction
    }

    /// One positive frame of the open whistle. `first`: the whistle's first direction, once
    /// complete (before that, frames only fill the level history).
    #[allow(clippy::too_many_arguments)]
    pub fn frame(
        &mut self,
        cfg: &SplitConfig,
        dcfg: &DirectionConfig,
        first: Option<&Direction>,
        start_ns: u64,
        band: &[BandBins],
        used_mask: u8,
        peak_bin: Option<u16>,
    ) -> Outcome {
        let Some(power) = frame_power(dcfg, band, used_mask, peak_bin) else {
            return Outcome::Nothing;
        };
        let outcome = match (&mut self.candidate, first) {
            (Some(c), _) => {
                self.direction.add(dcfg, band, used_mask, peak_bin);
                self.powers.push(power);
                let frames = self.powers.len() as u32;
                if self.direction.frames() < dcfg.max_frames && frames < 4 * dcfg.max_frames {
                    return Outcome::Nothing;
                }
                // Most of its frames, not a burst at its start, must be louder.
                self.powers.sort_by(f32::total_cmp);
                let median = self.powers[self.powers.len() / 2];
                let louder = median >= c.before * db(cfg.sustain_db);
                let turned = first
                    .zip(self.direction.estimate(dcfg))
                    .is_some_and(|(a, b)| {
                        angle_diff(a.azimuth_rad, b.azimuth_rad).abs()
                            > cfg.min_turn_deg.to_radians()
                    });
                let start_ns = c.start_ns;
                self.candidate = None;
                // Either way the level from here on is measured against the new frames.
                self.history.clear();
                if louder && turned {
                    return Outcome::Split { start_ns };
                }
                return Outcome::Dropped;
            }
            (None, Some(_)) if cfg.enabled && self.history.len() >= cfg.history_frames => {
                let before = mean(&self.history);
                if power < before * db(cfg.onset_jump_db) {
                    Outcome::Nothing
                } else {
                    self.candidate = Some(Candidate { start_ns, before });
                    self.powers.clear();
                    self.powers.push(power);
                    self.direction.reset();
                    self.direction.add(dcfg, band, used_mask, peak_bin);
                    Outcome::Started
                }
            }
            _ => Outcome::Nothing,
        };
        if self.candidate.is_none() {
            self.history.push_back(power);
            while self.history.len() > cfg.history_frames.max(1) {
                self.history.pop_front();
            }
        }
        outcome
    }
}

fn db(x: f32) -> f32 {
    10f32.powf(x / 10.0)
}

fn mean(v: &VecDeque<f32>) -> f32 {
    v.iter().sum::<f32>() / v.len().max(1) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detector::BIN_HZ;
    use crate::direction::{MicArray, SPEED_OF_SOUND};
    use refsense_dsp::{BAND_BINS, BAND_LO_BIN};

    const HOP_NS: u64 = 10_666_667;

    /// A whistle at band bin `bin` (and its neighbours) from azimuth `az` with amplitude `amp`,
    /// added to `band`.
    fn add_source(band: &mut [BandBins], mics: &MicArray, az: f32, amp: f32, bin: usize) {
        let el = 0.3f32;
        let u = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        for (p, ch) in mics.positions.iter().zip(band.iter_mut()) {
            for (b, x) in ch.iter_mut().enumerate().take(bin + 2).skip(bin - 1) {
                let f = (BAND_LO_BIN + b) as f32 * BIN_HZ;
                let t = -(p[0] * u[0] + p[1] * u[1] + p[2] * u[2]) / SPEED_OF_SOUND;
                let phase = -2.0 * core::f32::consts::PI * f * t;
                let a = if b == bin { amp } else { 0.7 * amp };
                x[0] += a * phase.cos();
                x[1] += a * phase.sin();
            }
        }
    }

    /// Runs `frames` frames through a resplitter as the detector does (the first direction
    /// after `max_frames`); returns each frame's outcome and the direction found at a split.
    fn run(
        cfg: &SplitConfig,
        frames: usize,
        source: impl Fn(usize, &mut [BandBins]) -> usize,
    ) -> (Vec<Outcome>, Option<Direction>) {
        let dcfg = DirectionConfig::default();
        let mut first_acc = DirectionAccumulator::new();
        let mut first = None;
        let mut r = Resplitter::new();
        let mut out = Vec::new();
        let mut second = None;
        for k in 0..frames {
            let mut band = vec![[[0.0f32; 2]; BAND_BINS]; 4];
            let peak = (BAND_LO_BIN + source(k, &mut band)) as u16;
            first_acc.add(&dcfg, &band, 0b1111, Some(peak));
            if first.is_none() && first_acc.frames() >= dcfg.max_frames {
                first = first_acc.estimate(&dcfg);
            }
            let o = r.frame(
                cfg,
                &dcfg,
                first.as_ref(),
                k as u64 * HOP_NS,
                &band,
                0b1111,
                Some(peak),
            );
            if matches!(o, Outcome::Split { .. }) {
                second = r.candidate_direction_mut().estimate(&dcfg);
            }
            out.push(o);
        }
        (out, second)
    }

    fn deg(d: f32) -> f32 {
        d.to_radians()
    }

    /// Ours from 60 deg throughout; a whistle 3x louder from -100 deg in frames `during`
    /// (the frame's peak bin is the louder whistle's).
    fn ours_and_theirs(during: std::ops::Range<usize>) -> impl Fn(usize, &mut [BandBins]) -> usize {
        let mics = MicArray::nao();
        move |k, band| {
            add_source(band, &mics, deg(60.0), 1.0, 10);
            if during.contains(&k) {
                add_source(band, &mics, deg(-100.0), 3.0, 30);
                30
            } else {
                10
            }
        }
    }

    #[test]
    fn a_louder_whistle_from_elsewhere_starting_during_ours_splits_it() {
        let (out, second) = run(&SplitConfig::default(), 40, ours_and_theirs(20..40));
        assert_eq!(out[20], Outcome::Started, "{out:?}");
        let splits: Vec<_> = out
            .iter()
            .enumerate()
            .filter(|(_, o)| matches!(o, Outcome::Split { .. }))
            .collect();
        assert_eq!(splits.len(), 1, "{out:?}");
        assert_eq!(
            *splits[0].1,
            Outcome::Split {
                start_ns: 20 * HOP_NS
            }
        );
        let az = second
            .expect("the second whistle has a direction")
            .azimuth_rad;
        assert!(
            angle_diff(az, deg(-100.0)).abs() < deg(6.0),
            "{}",
            az.to_degrees()
        );
    }

    #[test]
    fn the_same_referee_blowing_harder_stays_one_whistle() {
        let mics = MicArray::nao();
        let (out, _) = run(&SplitConfig::default(), 60, |k, band| {
            let amp = if k >= 20 { 4.0 } else { 1.0 };
            add_source(band, &mics, deg(60.0), amp, 10);
            10
        });
        assert_eq!(out[20], Outcome::Started, "{out:?}");
        assert!(out.contains(&Outcome::Dropped), "{out:?}");
        assert!(
            !out.iter().any(|o| matches!(o, Outcome::Split { .. })),
            "{out:?}"
        );
    }

    #[test]
    fn a_short_burst_from_elsewhere_is_not_a_second_whistle() {
        // Two loud frames from elsewhere, then ours alone again: most of the candidate's
        // frames (their median) are not louder than ours before it.
        let (out, _) = run(&SplitConfig::default(), 50, ours_and_theirs(20..22));
        assert_eq!(out[20], Outcome::Started, "{out:?}");
        assert!(
            !out.iter().any(|o| matches!(o, Outcome::Split { .. })),
            "{out:?}"
        );
    }

    #[test]
    fn nothing_splits_before_the_first_direction_is_complete_or_when_off() {
        // The louder whistle starts at frame 5, before the first 8 frames are in: the level
        // history has moved on by then, so it is one whistle (its direction is the first's).
        let (out, _) = run(&SplitConfig::default(), 40, ours_and_theirs(5..40));
        assert!(out.iter().all(|o| *o == Outcome::Nothing), "{out:?}");
        let off = SplitConfig {
            enabled: false,
            ..SplitConfig::default()
        };
        let (out, _) = run(&off, 40, ours_and_theirs(20..40));
        assert!(out.iter().all(|o| *o == Outcome::Nothing), "{out:?}");
    }
}
