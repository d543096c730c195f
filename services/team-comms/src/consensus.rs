//! Whistle consensus: N distinct active robots within a time window, optionally weighted by
//! confidence and the fraction of microphone channels that voted. Times are local
//! CLOCK_MONOTONIC, teammates' already mapped through the common clock.

use refsense_spl::field::Sighting;

use crate::config::{WhistleConfig, WhistleMode};
use crate::time::ms;

/// Detections older than this are forgotten.
const KEEP_NS: u64 = 10_000 * crate::time::NS_PER_MS;
/// Whistle detections kept at once.
const MAX_DETECTIONS: usize = 256;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhistleDetection {
    pub player: u8,
    pub time_ns: u64,
    pub confidence: f32,
    pub channels_voted: u8,
    pub channels_used: u8,
    /// Where the robot stood and which field bearing it heard the whistle from (with the
    /// bearing's confidence), when it knew.
    pub sighting: Option<Sighting>,
}

impl WhistleDetection {
    /// confidence x fraction of healthy channels that voted (a robot with one working
    /// microphone that heard it counts less than one whose four microphones all did).
    pub fn weight(&self) -> f32 {
        let fraction = if self.channels_used == 0 {
            1.0
        } else {
            f32::from(self.channels_voted) / f32::from(self.channels_used)
        };
        self.confidence.clamp(0.0, 1.0) * fraction.clamp(0.0, 1.0)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Earliest detection of the agreeing cluster.
    pub time_ns: u64,
    /// Bit (player - 1) per supporting robot.
    pub supporters: u32,
    pub weight: f32,
    /// 1 - prod(1 - confidence): the chance that at least one supporter is right.
    pub confidence: f32,
    /// The supporters' sightings (per player - 1), for the test that their bearings cross on
    /// our field.
    pub sightings: [Option<Sighting>; 20],
}

impl Agreement {
    pub fn sightings(&self) -> Vec<Sighting> {
        self.sightings.iter().flatten().copied().collect()
    }
}

#[derive(Debug, Clone)]
pub struct WhistleConsensus {
    config: WhistleConfig,
    detections: Vec<WhistleDetection>,
    /// Detections of whistles found not to be ours: (player, time, sighting). Repeat copies
    /// of their announcements, still on the air, must not bring them back; a *new* whistle the
    /// same robot hears right after (ours, starting while the next field's still sounds: the
    /// detector splits the two) must still count. Their sightings still say where that
    /// whistle was when other robots agree on it next ([`WhistleConsensus::rejected_sightings`]).
    rejected: Vec<(u8, u64, Option<Sighting>)>,
}

/// Rejected detections remembered at once (a few whistles per 10 s memory at most).
const MAX_REJECTED: usize = 64;
/// Announcements of one whistle carry its start, so its repeats map to the same local time
/// within the clock estimate's jitter; a second whistle one robot hears starts at least 12
/// frames (128 ms) after the first (`whistle_inference::split`).
const SAME_WHISTLE_NS: u64 = 60 * crate::time::NS_PER_MS;

impl WhistleConsensus {
    pub fn new(config: WhistleConfig) -> Self {
        WhistleConsensus {
            config,
            detections: Vec::new(),
            rejected: Vec::new(),
        }
    }

    /// Adds a detection (a repeated announcement of the same whistle replaces the earlier).
    pub fn add(&mut self, d: WhistleDetection) {
        let window = ms(self.config.window_ms);
        if self.is_rejected(d.player, d.time_ns) {
            return;
        }
        if let Some(old) = self
            .detections
            .iter_mut()
            .find(|o| o.player == d.player && o.time_ns.abs_diff(d.time_ns) <= window)
        {
            *old = d;
        } else {
            // Bounded whatever teammates send: a few robots hear a handful of whistles within
            // the 10 s memory; past the cap the earliest detection goes.
            if self.detections.len() >= MAX_DETECTIONS
                && let Some(i) =
                    (0..self.detections.len()).min_by_key(|&i| self.detections[i].time_ns)
            {
                self.detections.swap_remove(i);
            }
            self.detections.push(d);
        }
    }

    /// The detections held (own and teammates').
    pub fn detections(&self) -> &[WhistleDetection] {
        &self.detections
    }

    /// Whether a detection of `player` at `t_ns` belongs to a whistle found not to be ours.
    pub fn is_rejected(&self, player: u8, t_ns: u64) -> bool {
        self.rejected
            .iter()
            .any(|&(p, t, _)| p == player && t.abs_diff(t_ns) <= SAME_WHISTLE_NS)
    }

    /// The sightings of rejected detections within the window of `t_ns`, of players not in
    /// `except` (bit = player - 1), each player's newest: an agreement of other robots on the
    /// same whistle is judged with them too, so a whistle found off our field is not given a
    /// fresh chance with every new pair of robots that heard it.
    pub fn rejected_sightings(&self, t_ns: u64, except: u32) -> Vec<(u8, Sighting)> {
        let window = ms(self.config.window_ms);
        let mut out: Vec<(u8, u64, Sighting)> = Vec::new();
        for &(p, t, s) in &self.rejected {
            let Some(s) = s else { continue };
            if except & bit(p) != 0 || t.abs_diff(t_ns) > window {
                continue;
            }
            match out.iter_mut().find(|o| o.0 == p) {
                Some(o) if o.1 < t => *o = (p, t, s),
                Some(_) => {}
                None => out.push((p, t, s)),
            }
        }
        out.into_iter().map(|(p, _, s)| (p, s)).collect()
    }

    pub fn forget_before(&mut self, t_ns: u64) {
        self.detections.retain(|d| d.time_ns >= t_ns);
    }

    pub fn clear(&mut self) {
        self.detections.clear();
        self.rejected.clear();
    }

    /// Forgets the detections of an agreement's supporters within its window (a whistle that
    /// turned out not to be ours).
    pub fn forget_agreement(&mut self, a: &Agreement) {
        let window = ms(self.config.window_ms);
        let rejected = &mut self.rejected;
        self.detections.retain(|d| {
            let gone = a.supporters & bit(d.player) != 0
                && d.time_ns >= a.time_ns
                && d.time_ns <= a.time_ns + window;
            if gone {
                if rejected.len() >= MAX_REJECTED {
                    rejected.remove(0);
                }
                rejected.push((d.player, d.time_ns, d.sighting));
            }
            !gone
        });
    }

    /// Drops detections older than the memory horizon.
    pub fn expire(&mut self, now_ns: u64) {
        self.detections
            .retain(|d| d.time_ns + KEEP_NS >= now_ns || d.time_ns > now_ns);
        self.rejected.retain(|r| r.1 + KEEP_NS >= now_ns);
    }

    /// Distinct robots needed with `active` robots on the field.
    pub fn required_robots(&self, active: u32) -> u32 {
        u32::from(self.config.min_robots).min(active).max(1)
    }

    fn required_weight(&self, active: u32) -> f32 {
        // With fewer robots than the policy wants, each remaining robot must be surer.
        self.config
            .min_weight
            .min(0.9 * self.required_robots(active) as f32)
    }

    /// The first cluster (in time) that satisfies the policy, among detections of `active`
    /// players (bit = player - 1) no earlier than `since_ns`.
    pub fn agreement(&self, active_mask: u32, since_ns: u64) -> Option<Agreement> {
        let active = active_mask.count_ones();
        let mut ds: Vec<&WhistleDetection> = self
            .detections
            .iter()
            .filter(|d| d.time_ns >= since_ns && active_mask & bit(d.player) != 0)
            .collect();
        ds.sort_by_key(|d| d.time_ns);
        let window = ms(self.config.window_ms);
        for (i, first) in ds.iter().enumerate() {
            // Best detection per robot within the window starting at `first`.
            let mut best: [Option<&WhistleDetection>; 20] = [None; 20];
            for d in ds[i..]
                .iter()
                .take_while(|d| d.time_ns <= first.time_ns + window)
            {
                let slot = &mut best[usize::from(d.player - 1)];
                if slot.is_none_or(|b| b.weight() < d.weight()) {
                    *slot = Some(d);
                }
            }
            let members: Vec<&WhistleDetection> = best.iter().flatten().copied().collect();
            let count = members.len() as u32;
            let weight: f32 = members.iter().map(|d| d.weight()).sum();
            let ok = count >= self.required_robots(active)
                && match self.config.mode {
                    WhistleMode::Count => true,
                    WhistleMode::Weighted => weight >= self.required_weight(active),
                };
            if ok {
                return Some(Agreement {
                    time_ns: first.time_ns,
                    supporters: members.iter().fold(0, |m, d| m | bit(d.player)),
                    weight,
                    confidence: 1.0
                        - members
                            .iter()
                            .map(|d| 1.0 - d.confidence.clamp(0.0, 1.0))
                            .product::<f32>(),
                    sightings: best.map(|d| d.and_then(|d| d.sighting)),
                });
            }
        }
        None
    }

    /// Robots (mask) whose detections lie within the window around `t_ns`.
    pub fn support_near(&self, t_ns: u64, active_mask: u32) -> (u32, f32) {
        let window = ms(self.config.window_ms);
        let mut best = [0f32; 20];
        let mut mask = 0;
        for d in &self.detections {
            if d.time_ns.abs_diff(t_ns) <= window && active_mask & bit(d.player) != 0 {
                mask |= bit(d.player);
                let w = &mut best[usize::from(d.player - 1)];
                *w = w.max(d.weight());
            }
        }
        (mask, best.iter().sum())
    }

    /// Whether support from the robots in `mask` (summed `weight`) satisfies the policy with
    /// `extra` robots to spare.
    pub fn satisfied(&self, mask: u32, weight: f32, active_mask: u32, extra: u32) -> bool {
        let active = active_mask.count_ones();
        mask.count_ones() >= (self.required_robots(active) + extra).min(active)
            && (self.config.mode == WhistleMode::Count || weight >= self.required_weight(active))
    }
}

/// Bit of player `p` (1..=20) in a supporters/active mask.
pub fn bit(p: u8) -> u32 {
    if (1..=20).contains(&p) {
        1 << (p - 1)
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::NS_PER_MS;

    fn det(player: u8, t_ms: u64, confidence: f32, voted: u8, used: u8) -> WhistleDetection {
        WhistleDetection {
            player,
            time_ns: 1_000_000 * NS_PER_MS + t_ms * NS_PER_MS,
            confidence,
            channels_voted: voted,
            channels_used: used,
            sighting: None,
        }
    }

    const ALL5: u32 = 0b11111;

    #[test]
    fn one_robot_alone_does_not_make_a_whistle() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.99, 4, 4));
        assert_eq!(c.agreement(ALL5, 0), None);
    }

    #[test]
    fn two_robots_within_one_second_make_a_whistle() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.9, 4, 4));
        c.add(det(1, 800, 0.8, 4, 4));
        let a = c.agreement(ALL5, 0).unwrap();
        assert_eq!(a.supporters, 0b101);
        assert_eq!(a.time_ns, 1_000_000 * NS_PER_MS);
        assert!((a.confidence - 0.98).abs() < 1e-4);
    }

    #[test]
    fn a_rejected_whistle_stays_rejected_but_the_next_one_from_the_same_robots_counts() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.9, 4, 4));
        c.add(det(1, 10, 0.9, 4, 4));
        let a = c.agreement(ALL5, 0).unwrap();
        c.forget_agreement(&a);
        assert_eq!(c.agreement(ALL5, 0), None);
        // Repeat copies of the same announcements (the same start, a few ms of clock jitter)
        // do not bring it back...
        c.add(det(3, 4, 0.9, 4, 4));
        c.add(det(1, 6, 0.9, 4, 4));
        assert_eq!(c.agreement(ALL5, 0), None);
        assert!(c.is_rejected(3, 1_000_000 * NS_PER_MS + 30 * NS_PER_MS));
        // ... but a second whistle the same robots hear 300 ms later (ours, split from the
        // next field's that was still sounding) is a new detection and agrees.
        assert!(!c.is_rejected(3, 1_000_000 * NS_PER_MS + 300 * NS_PER_MS));
        c.add(det(3, 300, 0.9, 4, 4));
        c.add(det(1, 310, 0.9, 4, 4));
        let b = c.agreement(ALL5, 0).expect("the second whistle counts");
        assert_eq!(b.supporters, 0b101);
        assert_eq!(b.time_ns, 1_000_000 * NS_PER_MS + 300 * NS_PER_MS);
    }

    #[test]
    fn rejected_sightings_still_say_where_the_whistle_was_for_the_next_agreement() {
        let seen = |player: u8, t_ms: u64, bearing: f32| WhistleDetection {
            sighting: Some(Sighting {
                x_m: 0.0,
                y_m: f32::from(player),
                bearing_rad: bearing,
                distance_m: None,
                direction_confidence: 0.3,
                rivals: [None; 2],
            }),
            ..det(player, t_ms, 0.9, 4, 4)
        };
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(seen(1, 0, 0.1));
        c.add(seen(2, 20, 0.2));
        c.add(det(4, 30, 0.9, 4, 4));
        let a = c.agreement(0b11, 0).unwrap();
        assert_eq!(a.supporters, 0b11);
        c.forget_agreement(&a);
        let t = 1_000_000 * NS_PER_MS + 200 * NS_PER_MS;
        // Players 1 and 2's sightings, for an agreement of others within the window...
        let mut got: Vec<(u8, f32)> = c
            .rejected_sightings(t, 0b1100)
            .iter()
            .map(|(p, s)| (*p, s.bearing_rad))
            .collect();
        got.sort_by_key(|g| g.0);
        assert_eq!(got, [(1, 0.1), (2, 0.2)]);
        // ... not those of the agreement's own supporters (their newer detection is another
        // whistle), nor outside the window, nor of detections without a sighting.
        assert_eq!(c.rejected_sightings(t, 0b0011).len(), 0);
        assert_eq!(c.rejected_sightings(t + 2_000 * NS_PER_MS, 0).len(), 0);
        assert!(c.rejected_sightings(t, 0b0010).iter().all(|(p, _)| *p == 1));
    }

    #[test]
    fn two_robots_further_apart_than_the_window_do_not_agree() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.9, 4, 4));
        c.add(det(1, 1_200, 0.9, 4, 4));
        assert_eq!(c.agreement(ALL5, 0), None);
    }

    #[test]
    fn penalised_robots_do_not_vote_and_the_quorum_shrinks_with_the_team() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.9, 4, 4));
        c.add(det(1, 100, 0.9, 4, 4));
        // Player 1 penalised: only player 3's vote counts, and 2 robots are still required.
        assert_eq!(c.agreement(0b11100, 0), None);
        // Only player 3 is left on the field: its own detection suffices.
        assert!(c.agreement(0b00100, 0).is_some());
    }

    #[test]
    fn repeated_announcements_of_one_robot_count_once() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.9, 4, 4));
        c.add(det(3, 5, 0.9, 4, 4));
        assert_eq!(c.agreement(ALL5, 0), None);
    }

    #[test]
    fn a_flood_of_distinct_detections_keeps_at_most_the_cap_and_the_latest() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        for i in 0..10_000u64 {
            c.add(det(2, i * 2_000, 0.9, 4, 4));
        }
        assert_eq!(c.detections.len(), MAX_DETECTIONS);
        let oldest_kept = 1_000_000 * NS_PER_MS + (10_000 - 256) * 2_000 * NS_PER_MS;
        assert!(c.detections.iter().all(|d| d.time_ns >= oldest_kept));
    }

    #[test]
    fn weighted_vote_discounts_unsure_robots_with_few_voting_channels() {
        let config = WhistleConfig {
            mode: WhistleMode::Weighted,
            min_weight: 1.2,
            ..WhistleConfig::default()
        };
        let mut c = WhistleConsensus::new(config);
        c.add(det(1, 0, 0.9, 1, 4)); // 0.225
        c.add(det(2, 100, 0.6, 2, 4)); // 0.3
        assert_eq!(c.agreement(ALL5, 0), None);
        c.add(det(4, 200, 0.95, 4, 4)); // 0.95 -> 1.475
        let a = c.agreement(ALL5, 0).unwrap();
        assert_eq!(a.supporters, 0b1011);
    }

    #[test]
    fn detections_before_the_state_began_are_ignored() {
        let mut c = WhistleConsensus::new(WhistleConfig::default());
        c.add(det(3, 0, 0.9, 4, 4));
        c.add(det(1, 100, 0.9, 4, 4));
        assert_eq!(
            c.agreement(ALL5, 1_000_000 * NS_PER_MS + 50 * NS_PER_MS),
            None
        );
    }
}
