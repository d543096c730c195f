//! The whistle policy: which whistles matter (SET → kick-off, PLAYING → goal, no stale or
//! consumed detections), this robot's and its teammates' detections, the field test (is it
//! our referee's whistle?) and the team's agreement. The decision it leads to is made in
//! [`crate::service`].

use refsense_msgs::{RobotPose, WhistleEvent};
use refsense_spl::field::Sighting;
use refsense_spl::field::WhistleVerdict;
use refsense_spl::{
    GamePhase, League, Relayed, RelayedSighting, State, WhistleAnnouncement, WhistleSource,
};

use crate::config::{FieldConfig, WhistleConfig};
use crate::consensus::{Agreement, WhistleConsensus, WhistleDetection};
use crate::gc::GcView;
use crate::service::Stats;
use crate::time::ms;
use crate::whistle_source::WhistleSources;

/// How long a whistle heard before this robot saw SET/PLAYING waits for that packet.
const STATE_WAIT_MS: u64 = 1_500;
/// Relayed sightings kept at once (a handful per whistle; the oldest goes first).
const MAX_RELAYED_KEPT: usize = 64;

/// What [`WhistlePolicy::agreement`] found.
#[derive(Debug, Clone, Copy)]
pub struct AgreementOutcome {
    /// The team's agreement on a whistle of our field, if there is one.
    pub agreement: Option<Agreement>,
    /// An agreement was found off our field (and forgotten) on the way.
    pub rejected: bool,
}

/// An agreement the team is unsure of ([`refsense_spl::field::TeamModel::sure_ours`]): it
/// waits for more robots' sightings of the whistle until `until_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unsure {
    pub time_ns: u64,
    pub until_ns: u64,
}

/// A teammate's sighting that another robot relayed: where `player` heard the whistle at
/// `time_ns` from. Used only to judge where a whistle was, never as `player`'s vote.
#[derive(Debug, Clone, Copy)]
struct RelayedSeen {
    player: u8,
    time_ns: u64,
    sighting: Sighting,
}

#[derive(Debug)]
pub struct WhistlePolicy {
    config: WhistleConfig,
    /// Whether a whistle in PLAYING can be a goal the GameController hides (SPL only).
    goal_whistle: bool,
    /// This robot's player number.
    me: u8,
    consensus: WhistleConsensus,
    sources: WhistleSources,
    /// Detections before this are stale (state change or rollback).
    since_ns: u64,
    /// Detections up to here belong to a whistle the team already acted on.
    consumed_ns: u64,
    relayed: Vec<RelayedSeen>,
    /// The agreement the team is waiting on, if any.
    unsure: Option<Unsure>,
}

impl WhistlePolicy {
    pub fn new(league: League, config: WhistleConfig, field: FieldConfig, me: u8) -> WhistlePolicy {
        WhistlePolicy {
            goal_whistle: crate::league::goal_whistle_matters(league),
            me,
            consensus: WhistleConsensus::new(config.clone()),
            sources: WhistleSources::new(field),
            config,
            since_ns: 0,
            consumed_ns: 0,
            relayed: Vec::new(),
            unsure: None,
        }
    }

    /// The agreement the team is unsure of and waits on (more sightings, or the end of its
    /// hold: [`WhistlePolicy::agreement`] must be asked again by then).
    pub fn unsure(&self) -> Option<Unsure> {
        self.unsure
    }

    /// Whether a detection at `time_ns` belongs to the whistle the team is unsure of: its
    /// announcement is worth a message even when enough robots have announced it already.
    pub fn unsure_of(&self, time_ns: u64) -> bool {
        self.unsure
            .is_some_and(|u| u.time_ns.abs_diff(time_ns) <= ms(self.config.window_ms))
    }

    pub fn consensus(&self) -> &WhistleConsensus {
        &self.consensus
    }

    /// A whistle matters in SET (kick-off) and, where the league hides goals, PLAYING (goal),
    /// outside penalty shoot-outs and timeouts, and only if it is newer than the state (no
    /// stale detections).
    pub fn matters(&self, gc: Option<&GcView>, time_ns: u64) -> bool {
        gc.is_some_and(|gc| {
            (gc.state == State::Set || (gc.state == State::Playing && self.goal_whistle))
                && matches!(gc.game_phase, GamePhase::Normal | GamePhase::Overtime)
                && time_ns >= self.since_ns
        })
    }

    /// Whether a whistle at `time_ns` may still turn out to matter: this robot may simply not
    /// have received the packet announcing SET or PLAYING yet (lost packets).
    pub fn may_matter(&self, gc: Option<&GcView>, time_ns: u64, now_ns: u64) -> bool {
        gc.is_some_and(|gc| {
            (matches!(gc.state, State::Standby | State::Ready | State::Set)
                || (gc.state == State::Playing && self.goal_whistle))
                && matches!(gc.game_phase, GamePhase::Normal | GamePhase::Overtime)
                && time_ns >= self.since_ns
                && now_ns < time_ns + ms(STATE_WAIT_MS)
        })
    }

    /// The GameController moved on at `changed_at_ns`: older detections are stale, and so is a
    /// whistle the team already acted on (its late copies included).
    pub fn on_state_change(&mut self, changed_at_ns: u64) {
        self.since_ns = changed_at_ns.max(self.consumed_ns);
        self.consensus.forget_before(self.since_ns);
    }

    /// A whistle override was rolled back: only whistles from now on count; `forget` also
    /// drops every detection held (the referee's whistle was not what the team heard).
    pub fn restart(&mut self, now_ns: u64, forget: bool) {
        if forget {
            self.consensus.clear();
            self.relayed.clear();
        }
        self.since_ns = now_ns;
    }

    /// This robot's whistle event: the detection to add and announce, or `None` (too weak,
    /// not a moment a whistle matters, or not from our field; counted in `stats`).
    pub fn own(
        &mut self,
        now_ns: u64,
        e: &WhistleEvent,
        gc: Option<&GcView>,
        overridden: bool,
        pose: Option<RobotPose>,
        stats: &mut Stats,
    ) -> Option<WhistleDetection> {
        // whistle-inference announces a whistle at its onset and again when it ends, with the
        // same start: the team acts on the first; the second only replaces the detection (one
        // per player within the consensus window) or meets the override it caused (policies
        // test `the_team_acts_on_whistle_onsets...`).
        if e.confidence < self.config.min_confidence
            || overridden
            || !(self.matters(gc, e.start_ns) || self.may_matter(gc, e.start_ns, now_ns))
        {
            stats.signals_ignored += 1;
            return None;
        }
        let (verdict, sighting) = self.sources.judge_own(pose, e);
        if let WhistleVerdict::NotOurs(why) = verdict {
            stats.whistles_not_ours += 1;
            tracing::info!(
                why,
                azimuth_deg = e.azimuth().map(f32::to_degrees),
                distance_m = e.distance(),
                "whistle is not from our field: not announced"
            );
            return None;
        }
        let d = WhistleDetection {
            player: self.me,
            time_ns: e.start_ns,
            confidence: e.confidence.clamp(0.0, 1.0),
            channels_voted: (e.channel_mask.count_ones() as u8).min(8),
            channels_used: e.channels_used.clamp(e.channel_mask.count_ones() as u8, 8),
            sighting,
        };
        self.consensus.add(d);
        Some(d)
    }

    /// A teammate's announced whistle, heard at local `time_ns` (not in the future: the
    /// caller checks). Returns whether it was added.
    pub fn teammate(
        &mut self,
        player: u8,
        time_ns: u64,
        w: &WhistleAnnouncement,
        stats: &mut Stats,
    ) -> bool {
        let sighting = w.source.as_ref().map(refsense_spl::WhistleSource::sighting);
        let verdict = sighting
            .as_ref()
            .map_or(WhistleVerdict::Ours, |s| self.sources.judge_teammate(s));
        if let WhistleVerdict::NotOurs(why) = verdict {
            stats.whistles_not_ours += 1;
            tracing::info!(player, why, "teammate's whistle is not from our field");
            false
        } else {
            for r in w.relayed.iter().filter(|r| r.player != self.me) {
                if self.relayed.len() >= MAX_RELAYED_KEPT {
                    self.relayed.remove(0);
                }
                self.relayed.push(RelayedSeen {
                    player: r.player,
                    time_ns,
                    sighting: r.source.sighting(),
                });
            }
            self.consensus.add(WhistleDetection {
                player,
                time_ns,
                confidence: w.confidence,
                channels_voted: w.channels_voted,
                channels_used: w.channels_used,
                sighting,
            });
            true
        }
    }

    /// The first agreement of the active robots whose bearings do not put it off our field,
    /// when a whistle matters now. An agreement that is off our field is forgotten (so a later
    /// whistle, our referee's, can still agree), and the outcome says one was. One the team is
    /// unsure of waits ([`WhistlePolicy::unsure`]) until more sightings decide it or its hold
    /// ends, when it is acted on.
    pub fn agreement(
        &mut self,
        now_ns: u64,
        gc: Option<&GcView>,
        active_mask: u32,
        stats: &mut Stats,
    ) -> AgreementOutcome {
        let mut outcome = AgreementOutcome {
            agreement: None,
            rejected: false,
        };
        let was_unsure = self.unsure.take();
        if !self.matters(gc, now_ns) {
            return outcome;
        }
        self.consensus.expire(now_ns);
        let window = ms(self.config.window_ms);
        self.relayed
            .retain(|r| r.time_ns + window >= self.since_ns && r.time_ns + 2 * window >= now_ns);
        while let Some(a) = self.consensus.agreement(active_mask, self.since_ns) {
            // The supporters' own sightings, and those relayed for active robots whose own
            // messages did not reach us (they do not vote, they only say where it was).
            let mut sightings = a.sightings();
            let mut relayed_players = 0u32;
            for r in &self.relayed {
                let b = crate::consensus::bit(r.player);
                if (a.supporters | relayed_players) & b == 0
                    && active_mask & b != 0
                    && r.time_ns.abs_diff(a.time_ns) <= window
                {
                    relayed_players |= b;
                    sightings.push(r.sighting);
                }
            }
            // Robots whose agreement on this whistle was rejected a moment ago: what they
            // heard still says where it was.
            for (p, s) in self
                .consensus
                .rejected_sightings(a.time_ns, a.supporters | relayed_players)
            {
                if active_mask & crate::consensus::bit(p) != 0 {
                    sightings.push(s);
                }
            }
            let until_ns = a.time_ns + ms(self.sources.hold_ms());
            match self.sources.call_team(&sightings, now_ns >= until_ns) {
                None => {
                    tracing::debug!(
                        supporters = a.supporters,
                        "unsure whether the whistle is ours: waiting for more sightings"
                    );
                    if was_unsure.is_none_or(|u| u.time_ns != a.time_ns) {
                        stats.whistles_held += 1;
                    }
                    self.unsure = Some(Unsure {
                        time_ns: a.time_ns,
                        until_ns,
                    });
                    break;
                }
                Some(WhistleVerdict::Ours) => {
                    outcome.agreement = Some(a);
                    break;
                }
                Some(WhistleVerdict::NotOurs(why)) => {
                    stats.whistles_not_ours += 1;
                    tracing::info!(
                        supporters = a.supporters,
                        why,
                        "the team's bearings put the whistle off our field"
                    );
                    self.consensus.forget_agreement(&a);
                    outcome.rejected = true;
                }
            }
        }
        outcome
    }

    /// The team acted on agreement `a`: its detections (and late copies within
    /// `refractory_ms`) must not act again.
    pub fn consume(&mut self, a: &Agreement, refractory_ms: u64) {
        self.consumed_ns = a.time_ns + ms(self.config.window_ms.max(refractory_ms));
    }

    pub fn gc_delay_ms(&self) -> u64 {
        self.config.gc_delay_ms
    }

    /// The first-hand sightings of teammates (not this robot's, not relayed ones) that this
    /// robot holds for a whistle at `time_ns`: what its announcement relays where the league's
    /// message size has the room.
    pub fn relayable(&self, time_ns: u64) -> Relayed {
        let window = ms(self.config.window_ms);
        let mut out = Relayed::default();
        for d in self.consensus.detections() {
            if let Some(s) = d.sighting
                && d.player != self.me
                && d.time_ns.abs_diff(time_ns) <= window
            {
                out.push(RelayedSighting {
                    player: d.player,
                    source: WhistleSource::from_sighting(&s),
                });
            }
        }
        out
    }
}
