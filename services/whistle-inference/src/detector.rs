//! Channel health, channel fusion and debounce: the decision logic shared by the live service,
//! `detect` and `eval`. Pure code (no model, no transport), so it is unit-tested directly.
//!
//! # Rules
//! Per frame and channel:
//! * **dead**: `level_dbfs` below -120 dBFS or not finite (digital zero, unplugged mic);
//! * **silent**: `level_dbfs` below `min_level_dbfs` (default -75 dBFS), or more than
//!   `max_level_drop_db` (default 40 dB) below the loudest channel of the frame (a mic that
//!   only hears its own electrical noise): its per-frame-normalised features are noise;
//! * **clipped**: `clip_fraction` above `max_clip_fraction` (default 1 % of the window's
//!   samples at full scale). Clipped channels are excluded only while at least one unclipped
//!   healthy channel exists: a whistle loud enough to clip every mic must still count;
//! * **invalid**: non-finite features or probability.
//!
//! Fusion over the remaining (healthy) channels: a channel *votes* when its probability is
//! `>= threshold`; the fused frame is positive when at least `ceil(min_vote_fraction * used)`
//! channels vote (default 0.5: half of the healthy mics, so 1 of 1, 1 of 2, 2 of 3, 2 of 4). A
//! frame with no healthy channel is negative. The fused probability is the mean over the
//! healthy channels (reported as `max_probability` offline).
//!
//! Debounce: an event starts at the first of `debounce_frames` (K, from MANIFEST.toml)
//! consecutive positive fused frames — exactly the rule the model's metrics assume — and not
//! before `refractory_s` after the previous event's end. It stays open through up to
//! `hangover_frames` negative frames (a trill dip must not split one whistle into two) and
//! closes at the next negative frame after that, or when it has lasted `max_event_s` (bounds
//! the latency of the event). It is emitted when it closes: `start` = start of its first
//! frame, `end` = end (start + window) of its last positive frame, `confidence` = mean over its
//! positive frames of the mean probability of the channels that voted, `channel_mask` = the
//! channels that voted in at least half of its positive frames (all that ever voted if none
//! did), `channels_used` = the most healthy channels in any of its frames, `peak_frequency_hz`
//! = median over its positive frames of the strongest 1-10 kHz bin of the voting channels.
//! A start time that goes backwards (stream restart) closes an open event and starts afresh.

use refsense_dsp::{BINS, BandBins, MODEL_SAMPLE_RATE_HZ, WINDOW};
use refsense_msgs::WhistleEvent;

/// Channels a frame can carry.
pub const MAX_CHANNELS: usize = 8;
/// Hz per STFT bin.
pub const BIN_HZ: f32 = MODEL_SAMPLE_RATE_HZ as f32 / WINDOW as f32;
/// Duration of one STFT window.
pub const WINDOW_NS: u64 = WINDOW as u64 * 1_000_000_000 / MODEL_SAMPLE_RATE_HZ as u64;
const DEAD_DBFS: f32 = -120.0;
const PEAK_LO_BIN: usize = (1_000.0 / BIN_HZ) as usize;
const PEAK_HI_BIN: usize = (10_000.0 / BIN_HZ) as usize;

#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub threshold: f32,
    pub debounce_frames: u32,
    pub hangover_frames: u32,
    pub refractory_s: f64,
    pub max_event_s: f64,
    pub min_level_dbfs: f32,
    pub max_level_drop_db: f32,
    pub max_clip_fraction: f32,
    pub min_vote_fraction: f32,
}

impl Default for Config {
    fn default() -> Config {
        Config {
            threshold: 0.5,
            debounce_frames: 3,
            hangover_frames: 2,
            refractory_s: 0.5,
            max_event_s: 2.0,
            min_level_dbfs: -75.0,
            max_level_drop_db: 40.0,
            max_clip_fraction: 0.01,
            min_vote_fraction: 0.5,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    Ok,
    Dead,
    Silent,
    Clipped,
    Invalid,
}

/// One STFT frame of every channel, borrowed from a `Spectrum` or a `FeatureFrame`.
#[derive(Debug, Clone, Copy)]
pub struct FrameRef<'a> {
    /// Time of the frame's first sample (CLOCK_MONOTONIC live, from the file start offline).
    pub start_ns: u64,
    pub features: &'a [[f32; BINS]],
    pub level_dbfs: &'a [f32],
    pub clip_fraction: &'a [f32],
    /// Per channel: the complex direction band (empty where the source has no phases).
    pub band: &'a [BandBins],
}

impl<'a> FrameRef<'a> {
    pub fn from_spectrum(s: &'a refsense_msgs::Spectrum) -> FrameRef<'a> {
        let n = usize::from(s.channels).min(MAX_CHANNELS);
        FrameRef {
            start_ns: s.start_ns,
            features: &s.features[..n],
            level_dbfs: &s.level_dbfs[..n],
            clip_fraction: &s.clip_fraction[..n],
            band: &s.band[..n],
        }
    }

    pub fn channels(&self) -> usize {
        self.features
            .len()
            .min(self.level_dbfs.len())
            .min(self.clip_fraction.len())
            .min(MAX_CHANNELS)
    }
}

/// Health of every channel of a frame, given the model's probabilities.
pub fn channel_health(cfg: &Config, frame: &FrameRef, probs: &[f32]) -> Vec<Health> {
    let n = frame.channels().min(probs.len());
    let loudest = frame.level_dbfs[..n]
        .iter()
        .copied()
        .filter(|l| l.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    let mut health: Vec<Health> = (0..n)
        .map(|c| {
            let level = frame.level_dbfs[c];
            if !probs[c].is_finite() || frame.features[c].iter().any(|v| !v.is_finite()) {
                Health::Invalid
            } else if !level.is_finite() || level < DEAD_DBFS {
                Health::Dead
            } else if level < cfg.min_level_dbfs || level < loudest - cfg.max_level_drop_db {
                Health::Silent
            } else if frame.clip_fraction[c] > cfg.max_clip_fraction {
                Health::Clipped
            } else {
                Health::Ok
            }
        })
        .collect();
    if !health.contains(&Health::Ok) {
        // Every live channel clipped: a very loud whistle; use them rather than go deaf.
        for h in &mut health {
            if *h == Health::Clipped {
                *h = Health::Ok;
            }
        }
    }
    health
}

/// The fused decision of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    pub start_ns: u64,
    /// Mean probability of the healthy channels (0 when none is healthy).
    pub probability: f32,
    /// Mean probability of the voting channels (0 when none voted).
    pub vote_probability: f32,
    pub positive: bool,
    pub used_mask: u8,
    pub vote_mask: u8,
    /// Strongest 1-10 kHz bin of the voting channels.
    pub peak_bin: Option<u16>,
}

pub fn fuse(cfg: &Config, frame: &FrameRef, probs: &[f32]) -> Fused {
    let health = channel_health(cfg, frame, probs);
    let (mut used_mask, mut vote_mask) = (0u8, 0u8);
    let (mut sum, mut vote_sum, mut used, mut votes) = (0.0f32, 0.0f32, 0u32, 0u32);
    for (c, h) in health.iter().enumerate() {
        if *h != Health::Ok {
            continue;
        }
        used += 1;
        used_mask |= 1 << c;
        sum += probs[c];
        if probs[c] >= cfg.threshold {
            votes += 1;
            vote_mask |= 1 << c;
            vote_sum += probs[c];
        }
    }
    let needed = ((cfg.min_vote_fraction * used as f32).ceil() as u32).max(1);
    let positive = used > 0 && votes >= needed;
    let peak_bin = (vote_mask != 0).then(|| {
        let mut best = (PEAK_LO_BIN, f32::NEG_INFINITY);
        for c in (0..health.len()).filter(|c| vote_mask & (1 << c) != 0) {
            for (b, &v) in frame.features[c]
                .iter()
                .enumerate()
                .take(PEAK_HI_BIN + 1)
                .skip(PEAK_LO_BIN)
            {
                if v > best.1 {
                    best = (b, v);
                }
            }
        }
        best.0 as u16
    });
    Fused {
        start_ns: frame.start_ns,
        probability: if used > 0 { sum / used as f32 } else { 0.0 },
        vote_probability: if votes > 0 {
            vote_sum / votes as f32
        } else {
            0.0
        },
        positive,
        used_mask,
        vote_mask,
        peak_bin,
    }
}

#[derive(Debug, Clone, Default)]
struct Accumulator {
    start_ns: u64,
    last_positive_ns: u64,
    frames: u32,
    confidence_sum: f64,
    votes: [u32; MAX_CHANNELS],
    used_max: u8,
    peaks: Vec<u16>,
}

impl Accumulator {
    fn begin(&mut self, start_ns: u64) {
        self.start_ns = start_ns;
        self.last_positive_ns = start_ns;
        self.frames = 0;
        self.confidence_sum = 0.0;
        self.votes = [0; MAX_CHANNELS];
        self.used_max = 0;
        self.peaks.clear();
    }

    fn add(&mut self, f: &Fused) {
        self.frames += 1;
        self.last_positive_ns = f.start_ns;
        self.confidence_sum += f64::from(f.vote_probability);
        for (c, v) in self.votes.iter_mut().enumerate() {
            *v += u32::from(f.vote_mask >> c & 1);
        }
        self.used_max = self.used_max.max(f.used_mask.count_ones() as u8);
        if let Some(b) = f.peak_bin {
            self.peaks.push(b);
        }
    }

    fn event(&mut self, end_ns: u64) -> WhistleEvent {
        let frames = self.frames.max(1);
        let mut mask = 0u8;
        for (c, &v) in self.votes.iter().enumerate() {
            if 2 * v >= frames && v > 0 {
                mask |= 1 << c;
            }
        }
        if mask == 0 {
            for (c, &v) in self.votes.iter().enumerate() {
                if v > 0 {
                    mask |= 1 << c;
                }
            }
        }
        self.peaks.sort_unstable();
        let peak = self
            .peaks
            .get(self.peaks.len() / 2)
            .map_or(0.0, |&b| f32::from(b) * BIN_HZ);
        WhistleEvent {
            start_ns: self.start_ns,
            end_ns,
            confidence: (self.confidence_sum / f64::from(frames)) as f32,
            channel_mask: mask,
            channels_used: self.used_max,
            kind: WhistleEvent::WHOLE,
            _reserved: 0,
            peak_frequency_hz: peak,
            ..WhistleEvent::default()
        }
    }
}

/// Minimum duration, hangover, maximum duration and refractory time over fused frames.
#[derive(Debug, Clone)]
pub struct Debouncer {
    debounce_frames: u32,
    hangover_frames: u32,
    refractory_ns: u64,
    max_event_ns: u64,
    run: u32,
    active: bool,
    gap: u32,
    acc: Accumulator,
    refractory_until: u64,
    last_start: Option<u64>,
    /// The last step added its frame to the whistle being accumulated.
    took: bool,
    /// A possible second whistle inside the open one ([`Debouncer::probe_begin`]).
    probe: Option<Accumulator>,
}

/// What one frame gives: the whole whistle it closed and the onset announcement of the whistle
/// it confirmed (both only when the frame restarted the stream with a debounce of one frame).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Events {
    pub closed: Option<WhistleEvent>,
    pub onset: Option<WhistleEvent>,
}

impl Debouncer {
    pub fn new(cfg: &Config) -> Debouncer {
        Debouncer {
            debounce_frames: cfg.debounce_frames.max(1),
            hangover_frames: cfg.hangover_frames,
            refractory_ns: (cfg.refractory_s.max(0.0) * 1e9) as u64,
            max_event_ns: (cfg.max_event_s.max(0.0) * 1e9) as u64,
            run: 0,
            active: false,
            gap: 0,
            acc: Accumulator::default(),
            refractory_until: 0,
            last_start: None,
            took: false,
            probe: None,
        }
    }

    /// Whether the last [`Debouncer::step`] counted its frame into the whistle it is building
    /// (a starting run or an open event); [`Debouncer::event_frames`] is then 1 for its first.
    pub fn took_frame(&self) -> bool {
        self.took
    }

    /// Positive frames counted into the whistle being built.
    pub fn event_frames(&self) -> u32 {
        self.acc.frames
    }

    /// Forgets all state (a new file or stream).
    pub fn reset(&mut self) {
        self.probe = None;
        self.run = 0;
        self.active = false;
        self.gap = 0;
        self.refractory_until = 0;
        self.last_start = None;
    }

    pub fn is_active(&self) -> bool {
        self.active
    }

    /// From this frame (the one just taken into the open whistle) on, also gathers a possible
    /// second whistle that [`Debouncer::split`] can make the open one.
    pub fn probe_begin(&mut self, f: &Fused) {
        if self.active && self.took {
            let mut a = Accumulator::default();
            a.begin(f.start_ns);
            a.add(f);
            self.probe = Some(a);
        }
    }

    /// The possible second whistle was not one.
    pub fn probe_drop(&mut self) {
        self.probe = None;
    }

    /// Ends the open whistle where the probe began and makes the probe the open whistle:
    /// returns the ended whistle and the new one's onset announcement.
    pub fn split(&mut self) -> Option<(WhistleEvent, WhistleEvent)> {
        if !self.active {
            self.probe = None;
            return None;
        }
        let probe = self.probe.take()?;
        let ended = self.acc.event(probe.start_ns);
        self.acc = probe;
        self.gap = 0;
        let onset = WhistleEvent {
            kind: WhistleEvent::ONSET,
            ..self.acc.event(self.acc.last_positive_ns + WINDOW_NS)
        };
        Some((ended, onset))
    }

    fn close(&mut self, end_ns: u64) -> WhistleEvent {
        self.probe = None;
        self.active = false;
        self.run = 0;
        self.gap = 0;
        self.refractory_until = end_ns.saturating_add(self.refractory_ns);
        self.acc.event(end_ns)
    }

    /// Feeds one fused frame; returns the whole whistle it closes and the onset announcement of
    /// the whistle it confirms (the debounce met), if any.
    pub fn step(&mut self, f: &Fused) -> Events {
        self.took = false;
        let mut restarted = None;
        if self.last_start.is_some_and(|last| f.start_ns <= last) {
            restarted = self.finish();
            self.reset();
        }
        self.last_start = Some(f.start_ns);
        let closed = |e: Option<WhistleEvent>| Events {
            closed: e,
            onset: None,
        };
        if !self.active {
            let mut onset = None;
            if f.positive && f.start_ns >= self.refractory_until {
                if self.run == 0 {
                    self.acc.begin(f.start_ns);
                }
                self.run += 1;
                self.acc.add(f);
                self.took = true;
                if self.run >= self.debounce_frames {
                    self.active = true;
                    self.gap = 0;
                    onset = Some(WhistleEvent {
                        kind: WhistleEvent::ONSET,
                        ..self.acc.event(f.start_ns + WINDOW_NS)
                    });
                }
            } else {
                self.run = 0;
            }
            return Events {
                closed: restarted,
                onset,
            };
        }
        if f.positive {
            self.gap = 0;
            self.acc.add(f);
            if let Some(p) = self.probe.as_mut() {
                p.add(f);
            }
            self.took = true;
        } else {
            self.gap += 1;
            if self.gap > self.hangover_frames {
                let end = self.acc.last_positive_ns + WINDOW_NS;
                return closed(restarted.or(Some(self.close(end))));
            }
        }
        let end = f.start_ns + WINDOW_NS;
        if end.saturating_sub(self.acc.start_ns) >= self.max_event_ns {
            let end = self.acc.last_positive_ns + WINDOW_NS;
            return closed(restarted.or(Some(self.close(end))));
        }
        closed(restarted)
    }

    /// Closes an open event at the end of the input.
    pub fn finish(&mut self) -> Option<WhistleEvent> {
        self.active.then(|| {
            let end = self.acc.last_positive_ns + WINDOW_NS;
            self.close(end)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOP_NS: u64 = 512 * 1_000_000_000 / 48_000;

    struct Scene {
        features: Vec<[f32; BINS]>,
        level: Vec<f32>,
        clip: Vec<f32>,
    }

    impl Scene {
        fn new(n: usize) -> Scene {
            let mut f = [0.2f32; BINS];
            f[67] = 1.0; // 3.14 kHz
            Scene {
                features: vec![f; n],
                level: vec![-30.0; n],
                clip: vec![0.0; n],
            }
        }
        fn frame(&self, k: u64) -> FrameRef<'_> {
            FrameRef {
                start_ns: 1_000_000_000 + k * HOP_NS,
                features: &self.features,
                level_dbfs: &self.level,
                clip_fraction: &self.clip,
                band: &[],
            }
        }
    }

    fn run(cfg: &Config, scene: &Scene, probs: &[Vec<f32>]) -> Vec<WhistleEvent> {
        let mut d = Debouncer::new(cfg);
        let mut out = Vec::new();
        for (k, p) in probs.iter().enumerate() {
            let f = fuse(cfg, &scene.frame(k as u64), p);
            out.extend(d.step(&f).closed);
        }
        out.extend(d.finish());
        out
    }

    #[test]
    fn dead_silent_and_clipped_channels_are_excluded() {
        let cfg = Config::default();
        let mut s = Scene::new(4);
        s.level[1] = f32::NEG_INFINITY;
        s.level[2] = -90.0;
        s.clip[3] = 0.2;
        let h = channel_health(&cfg, &s.frame(0), &[0.1, 0.9, 0.9, 0.9]);
        assert_eq!(
            h,
            [Health::Ok, Health::Dead, Health::Silent, Health::Clipped]
        );
        // The three broken channels "say" whistle; the healthy one does not: no whistle.
        let f = fuse(&cfg, &s.frame(0), &[0.1, 0.9, 0.9, 0.9]);
        assert!(!f.positive);
        assert_eq!(f.used_mask, 0b0001);
        assert!((f.probability - 0.1).abs() < 1e-6);
    }

    #[test]
    fn relative_level_drop_marks_a_channel_silent() {
        let cfg = Config::default();
        let mut s = Scene::new(2);
        s.level[1] = -72.0 + 0.0;
        s.level[0] = -20.0;
        let h = channel_health(&cfg, &s.frame(0), &[0.9, 0.9]);
        assert_eq!(h, [Health::Ok, Health::Silent]);
    }

    #[test]
    fn all_clipped_still_counts() {
        let cfg = Config::default();
        let mut s = Scene::new(2);
        s.clip = vec![0.3, 0.3];
        let f = fuse(&cfg, &s.frame(0), &[0.9, 0.9]);
        assert!(f.positive);
        assert_eq!(f.used_mask, 0b11);
    }

    #[test]
    fn vote_needs_half_of_the_healthy_channels() {
        let cfg = Config::default();
        let s = Scene::new(4);
        assert!(!fuse(&cfg, &s.frame(0), &[0.9, 0.1, 0.1, 0.1]).positive);
        let f = fuse(&cfg, &s.frame(0), &[0.9, 0.8, 0.1, 0.1]);
        assert!(f.positive);
        assert_eq!(f.vote_mask, 0b0011);
        assert!((f.vote_probability - 0.85).abs() < 1e-6);
        assert_eq!(f.peak_bin, Some(67));
        let none = Scene {
            level: vec![f32::NEG_INFINITY; 4],
            ..Scene::new(4)
        };
        assert!(!fuse(&cfg, &none.frame(0), &[0.9; 4]).positive);
    }

    #[test]
    fn debounce_min_duration_hangover_refractory() {
        let cfg = Config::default();
        let s = Scene::new(1);
        let p = |v: &[u8]| -> Vec<Vec<f32>> {
            v.iter()
                .map(|&b| vec![if b == 1 { 0.9 } else { 0.1 }])
                .collect()
        };
        // Two positive frames: below K = 3, nothing.
        assert!(run(&cfg, &s, &p(&[0, 1, 1, 0, 0, 0, 0])).is_empty());
        // Five positives with a 1-frame dip (hangover 2): one event spanning both parts.
        let ev = run(&cfg, &s, &p(&[0, 1, 1, 1, 0, 1, 1, 0, 0, 0, 0]));
        assert_eq!(ev.len(), 1);
        assert_eq!(ev[0].start_ns, 1_000_000_000 + HOP_NS);
        assert_eq!(ev[0].end_ns, 1_000_000_000 + 6 * HOP_NS + WINDOW_NS);
        assert_eq!(ev[0].channel_mask, 1);
        assert_eq!(ev[0].channels_used, 1);
        assert!((ev[0].confidence - 0.9).abs() < 1e-6);
        assert!((ev[0].peak_frequency_hz - 67.0 * BIN_HZ).abs() < 1e-3);
        // A second burst 10 frames (0.1 s) later falls into the refractory time...
        let mut v = vec![0, 1, 1, 1, 0, 0, 0];
        v.extend([0; 7]);
        v.extend([1, 1, 1, 1, 0, 0, 0]);
        assert_eq!(run(&cfg, &s, &p(&v)).len(), 1);
        // ... one 0.6 s later does not.
        let mut v = vec![0, 1, 1, 1, 0, 0, 0];
        v.extend([0; 60]);
        v.extend([1, 1, 1, 1, 0, 0, 0]);
        assert_eq!(run(&cfg, &s, &p(&v)).len(), 2);
    }

    #[test]
    fn every_whistle_is_announced_once_at_its_onset_before_it_ends() {
        let cfg = Config::default();
        let s = Scene::new(1);
        // Two whistles (8 and 5 frames, the second one after the refractory time) and a
        // two-frame blip that never meets the debounce.
        let mut v = vec![0u8, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0];
        v.extend([0; 60]);
        v.extend([1, 1, 0, 0, 0]);
        v.extend([0; 60]);
        v.extend([1, 1, 1, 1, 1, 0, 0, 0]);
        let mut d = Debouncer::new(&cfg);
        let mut out = Vec::new();
        for (k, &b) in v.iter().enumerate() {
            let f = fuse(&cfg, &s.frame(k as u64), &[if b == 1 { 0.9 } else { 0.1 }]);
            let events = d.step(&f);
            out.extend(events.closed.map(|e| (k, e)));
            out.extend(events.onset.map(|e| (k, e)));
        }
        let kinds: Vec<_> = out.iter().map(|(_, e)| e.is_onset()).collect();
        assert_eq!(kinds, [true, false, true, false], "{out:?}");
        for pair in out.chunks(2) {
            let ((k_on, on), (k_whole, whole)) = (pair[0], pair[1]);
            assert_eq!(on.start_ns, whole.start_ns);
            // Announced on the K-th positive frame, ending with that frame's window.
            assert_eq!(on.end_ns, on.start_ns + 2 * HOP_NS + WINDOW_NS);
            assert!(k_on < k_whole && on.end_ns < whole.end_ns);
            assert_eq!(
                (on.kind, whole.kind),
                (WhistleEvent::ONSET, WhistleEvent::WHOLE)
            );
            assert!((on.confidence - 0.9).abs() < 1e-6 && on.channel_mask == 1);
        }
    }

    #[test]
    fn a_split_ends_the_open_whistle_where_the_second_began_and_opens_the_second() {
        let cfg = Config::default();
        let s = Scene::new(1);
        let mut d = Debouncer::new(&cfg);
        let mut out = Vec::new();
        for k in 0..40u64 {
            let p = if k < 30 { 0.9 } else { 0.1 };
            let f = fuse(&cfg, &s.frame(k), &[p]);
            let mut events = d.step(&f);
            if k == 12 {
                d.probe_begin(&f);
            }
            if k == 20 {
                let (ended, onset) = d.split().expect("an open whistle with a probe splits");
                assert!(events.closed.is_none() && events.onset.is_none());
                events = Events {
                    closed: Some(ended),
                    onset: Some(onset),
                };
            }
            out.extend(events.closed.map(|e| (k, e)));
            out.extend(events.onset.map(|e| (k, e)));
        }
        let kinds: Vec<_> = out.iter().map(|(k, e)| (*k, e.kind)).collect();
        assert_eq!(
            kinds,
            [
                (2, WhistleEvent::ONSET),
                (20, WhistleEvent::WHOLE),
                (20, WhistleEvent::ONSET),
                (32, WhistleEvent::WHOLE)
            ],
            "{out:?}"
        );
        let (first, onset, second) = (out[1].1, out[2].1, out[3].1);
        let at = |k: u64| s.frame(k).start_ns;
        assert_eq!((first.start_ns, first.end_ns), (at(0), at(12)));
        assert_eq!(onset.start_ns, at(12));
        assert_eq!(onset.end_ns, at(20) + WINDOW_NS);
        assert_eq!(second.start_ns, at(12));
        assert_eq!(second.end_ns, at(29) + WINDOW_NS);
        // No probe, or no open whistle: nothing to split.
        assert!(d.split().is_none());
        d.probe_begin(&fuse(&cfg, &s.frame(41), &[0.1]));
        assert!(d.split().is_none());
    }

    #[test]
    fn long_whistles_are_cut_at_max_duration_and_open_events_close_at_the_end() {
        let cfg = Config::default();
        let s = Scene::new(1);
        let probs = vec![vec![0.9f32]; 300]; // 3.2 s
        let ev = run(&cfg, &s, &probs);
        assert_eq!(ev.len(), 2, "{ev:?}");
        assert!(ev[0].end_ns - ev[0].start_ns <= 2_000_000_000 + WINDOW_NS);
    }

    #[test]
    fn time_going_backwards_restarts() {
        let cfg = Config::default();
        let s = Scene::new(1);
        let mut d = Debouncer::new(&cfg);
        for k in 0..5 {
            assert!(d.step(&fuse(&cfg, &s.frame(k), &[0.9])).closed.is_none());
        }
        assert!(d.step(&fuse(&cfg, &s.frame(0), &[0.1])).closed.is_some());
        assert!(!d.is_active());
    }
}
