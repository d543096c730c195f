//! The gesture policy. Ready (STANDBY → READY): any one robot's sighting moves the team, the
//! first mover at once and the others after `follow_delay_ms` unless an illegal motion in
//! standby penalty shows up first; a punished false ready blocks further ones until the
//! GameController moves on. Kick-in: during a set play with a hidden kicking team, the first
//! sighting names the team.

use refsense_msgs::Gesture;
use refsense_spl::{KICKING_TEAM_NONE, SetPlay, State};

use crate::config::{Competition, GestureConfig};
use crate::decision::{Decision, source_of};
use crate::gc::GcView;
use crate::service::Stats;
use crate::time::ms;

/// Kick-in sightings kept at once (a set play sees a handful; the earliest one counts).
const MAX_KICK_IN_SIGHTINGS: usize = 64;
/// Delay between the ready gesture and the GameController's next state.
const READY_DELAY_CHAMPIONS_CUP_MS: u64 = 45_000;
const READY_DELAY_CHALLENGE_SHIELD_MS: u64 = 35_000;

#[derive(Debug, Clone, Copy)]
struct PendingReady {
    signal_ns: u64,
    follow_at_ns: u64,
    confidence: f32,
    supporters: u32,
}

#[derive(Debug, Clone, Copy)]
pub struct KickInSighting {
    pub time_ns: u64,
    pub our_team_kicks: bool,
    pub probability: f32,
    pub player: u8,
}

#[derive(Debug)]
pub struct GesturePolicy {
    config: GestureConfig,
    competition: Competition,
    me: u8,
    pending_ready: Option<PendingReady>,
    /// A false ready gesture was punished: no more until the GameController moves on.
    ready_blocked: bool,
    kick_ins: Vec<KickInSighting>,
}

impl GesturePolicy {
    pub fn new(config: GestureConfig, competition: Competition, me: u8) -> GesturePolicy {
        GesturePolicy {
            config,
            competition,
            me,
            pending_ready: None,
            ready_blocked: false,
            kick_ins: Vec::new(),
        }
    }

    pub fn min_probability(&self) -> f32 {
        self.config.min_probability
    }

    pub fn ready_blocked(&self) -> bool {
        self.ready_blocked
    }

    pub fn next_deadline_ns(&self) -> Option<u64> {
        self.pending_ready.map(|p| p.follow_at_ns)
    }

    /// The GameController moved on: it is the truth from here.
    pub fn on_state_change(&mut self) {
        self.pending_ready = None;
        self.ready_blocked = false;
        self.kick_ins.clear();
    }

    /// The team's ready override was punished (illegal motion in standby): no follower moves,
    /// no more ready until the state changes.
    pub fn punished(&mut self) {
        self.pending_ready = None;
        self.ready_blocked = true;
    }

    /// Illegal motion in standby with no override: if this robot was waiting to follow, the
    /// first mover was punished and the others stay. Returns whether that was so.
    pub fn first_mover_punished(&mut self) -> bool {
        let was_pending = self.pending_ready.take().is_some();
        if was_pending {
            self.ready_blocked = true;
        }
        was_pending
    }

    pub fn cancel_pending(&mut self) {
        self.pending_ready = None;
    }

    pub fn ready_matters(&self, gc: Option<&GcView>, overridden: bool, time_ns: u64) -> bool {
        gc.is_some_and(|gc| {
            gc.state == State::Standby
                && !overridden
                && !self.ready_blocked
                && time_ns >= gc.state_since_ns
        })
    }

    /// The robot that walks first on a ready gesture: the configured one, or the highest active
    /// player number.
    pub fn first_mover(&self, active_mask: u32) -> u8 {
        match self.config.first_mover {
            0 => 32 - active_mask.leading_zeros() as u8,
            p => p,
        }
    }

    /// A ready sighting by `supporters` (own or a teammate's): the decision when this robot
    /// moves now (it is the first mover), else it waits to follow.
    #[allow(clippy::too_many_arguments)]
    pub fn ready(
        &mut self,
        now_ns: u64,
        gc: Option<&GcView>,
        overridden: bool,
        active_mask: u32,
        signal_ns: u64,
        probability: f32,
        supporters: u32,
    ) -> Option<Decision> {
        if probability < self.config.min_probability
            || !self.ready_matters(gc, overridden, signal_ns)
        {
            return None;
        }
        if self.first_mover(active_mask) == self.me {
            return self.accept_ready(gc, signal_ns, probability, supporters);
        }
        if let Some(p) = &mut self.pending_ready {
            p.supporters |= supporters;
            p.confidence = p.confidence.max(probability);
        } else {
            self.pending_ready = Some(PendingReady {
                signal_ns,
                follow_at_ns: now_ns + ms(self.config.follow_delay_ms),
                confidence: probability,
                supporters,
            });
        }
        None
    }

    /// A follower's wait is over: the decision to walk in, if the ready still matters.
    pub fn follow_due(
        &mut self,
        now_ns: u64,
        gc: Option<&GcView>,
        overridden: bool,
    ) -> Option<Decision> {
        let p = self.pending_ready.filter(|p| now_ns >= p.follow_at_ns)?;
        if self.ready_matters(gc, overridden, p.signal_ns) {
            self.accept_ready(gc, p.signal_ns, p.confidence, p.supporters)
        } else {
            self.pending_ready = None;
            None
        }
    }

    fn accept_ready(
        &mut self,
        gc: Option<&GcView>,
        signal_ns: u64,
        confidence: f32,
        supporters: u32,
    ) -> Option<Decision> {
        let gc = gc?;
        let delay_ms = match self.competition {
            Competition::ChampionsCup => READY_DELAY_CHAMPIONS_CUP_MS,
            Competition::ChallengeShield => READY_DELAY_CHALLENGE_SHIELD_MS,
        };
        tracing::info!(supporters, "acting on the ready gesture");
        self.pending_ready = None;
        Some(Decision {
            state: State::Ready,
            source: source_of(supporters, self.me),
            since_ns: signal_ns,
            expected_gc_ns: signal_ns + ms(delay_ms),
            confidence,
            set_play: SetPlay::None,
            kicking_team: gc.kicking_team,
            supporters,
        })
    }

    /// Keeps a kick-in sighting while it can still name the kicking team: of the current set
    /// play (from `kick_in_lead_ms` before it showed) or of one still to come (which shows at
    /// the earliest right after the latest packet). At most [`MAX_KICK_IN_SIGHTINGS`] are
    /// kept, so a teammate repeating kick-in announcements through a long PLAYING cannot grow
    /// the list.
    pub fn push_kick_in(&mut self, gc: Option<&GcView>, k: KickInSighting, stats: &mut Stats) {
        let lead = ms(self.config.kick_in_lead_ms);
        let cutoff = gc.map(|gc| {
            if gc.set_play == SetPlay::None {
                gc.packet_ns
            } else {
                gc.set_play_since_ns
            }
        });
        if let Some(cutoff) = cutoff {
            self.kick_ins.retain(|k| k.time_ns + lead >= cutoff);
        }
        if self.kick_ins.len() >= MAX_KICK_IN_SIGHTINGS {
            stats.signals_ignored += 1;
            return;
        }
        self.kick_ins.push(k);
    }

    /// The set play changed: sightings from before it (minus the lead) are stale.
    pub fn on_set_play_change(&mut self, now_ns: u64) {
        let lead = ms(self.config.kick_in_lead_ms);
        self.kick_ins.retain(|k| k.time_ns + lead >= now_ns);
    }

    /// During a set play with a hidden kicking team, the decision the first kick-in sighting
    /// gives.
    pub fn kick_in_decision(
        &self,
        gc: Option<&GcView>,
        overridden: bool,
        team_number: u8,
    ) -> Option<Decision> {
        let gc = gc?;
        if gc.state != State::Playing
            || gc.set_play == SetPlay::None
            || gc.kicking_team != KICKING_TEAM_NONE
            || overridden
        {
            return None;
        }
        let lead = ms(self.config.kick_in_lead_ms);
        let k = self
            .kick_ins
            .iter()
            .filter(|k| {
                k.time_ns + lead >= gc.set_play_since_ns
                    && k.probability >= self.config.min_probability
            })
            .min_by_key(|k| k.time_ns)
            .copied()?;
        let supporters = crate::consensus::bit(k.player);
        Some(Decision {
            state: gc.state,
            source: source_of(supporters, self.me),
            since_ns: k.time_ns,
            // The GameController keeps the kicking team hidden until the set play ends.
            expected_gc_ns: 0,
            confidence: k.probability,
            set_play: gc.set_play,
            kicking_team: if k.our_team_kicks {
                team_number
            } else {
                gc.opponent
            },
            supporters,
        })
    }
}

/// Whether a kick-in gesture seen at `heading_rad` (own-team field frame, +x towards the
/// opponent goal) gives the kick to our team. The referee's arm points towards the goal of the
/// team that does NOT kick; "left" in the image is the robot's left, heading + 90 degrees.
/// `None` when the arm points along the sideline direction we cannot tell apart.
pub fn our_team_kicks(gesture: Gesture, heading_rad: f32) -> Option<bool> {
    let arm = match gesture {
        Gesture::KickInLeft => heading_rad + core::f32::consts::FRAC_PI_2,
        Gesture::KickInRight => heading_rad - core::f32::consts::FRAC_PI_2,
        _ => return None,
    };
    let towards_opponent_goal = arm.cos();
    if towards_opponent_goal.abs() < 0.3 {
        None
    } else {
        // Pointing at the opponent's goal: the opponent does not kick, we do.
        Some(towards_opponent_goal > 0.0)
    }
}
