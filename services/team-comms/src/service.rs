//! The team-comms logic as one plain struct: control packets, teammates' messages, own whistle
//! and gesture events, the robot's pose and clock ticks go in; team messages to send, status
//! packets and game-state decisions come out. No sockets, no shared memory: tests drive it
//! directly.
//!
//! [`TeamComms`] routes each input to the policy that owns it and applies what the policies
//! conclude to the one decision:
//! - [`crate::gc`]: the GameController's view, active players, status timing;
//! - [`crate::whistle`]: which whistles matter, own and teammates' detections, agreement;
//! - [`crate::gesture`]: ready (first mover, followers) and kick-in;
//! - [`crate::outbox`]: announcements, dedup, copies, budget;
//! - [`crate::decision`]: the override and what is published;
//! - [`crate::pose`]: the robot's own pose.

use refsense_msgs::{
    DecisionSource, GameStateDecision, Gesture, GestureEvent, RobotPose, WhistleEvent,
};
use refsense_spl::{
    GestureKind, KICKING_TEAM_NONE, SetPlay, State, StatusPacket, TeamMessage, parse_control,
};
use serde::Serialize;
use std::net::IpAddr;

use crate::clock::CommonClock;
use crate::config::Config;
use crate::consensus::bit;
use crate::decision::{Decider, Decision, Override, source_of};
use crate::gc::{GameController, GcChange};
use crate::gesture::{GesturePolicy, KickInSighting, our_team_kicks};
use crate::outbox::{Announcement, Outbox, TeamView};
use crate::pose::PoseTracker;
use crate::time::ms;
use crate::trust::{GcPin, GcSender, TeammateReject, Teammates};
use crate::whistle::WhistlePolicy;

/// How often `process(Tick)` is wanted at the latest when nothing is due.
const IDLE_TICK_MS: u64 = 50;

/// One input of [`TeamComms::process`].
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// A UDP datagram from the control port, and its sender.
    Control {
        bytes: &'a [u8],
        from: IpAddr,
    },
    /// A UDP datagram from the team port, and its sender.
    Team {
        bytes: &'a [u8],
        from: IpAddr,
    },
    Whistle(WhistleEvent),
    Gesture(GestureEvent),
    /// The robot's field pose from its own software (`robot/pose`).
    Pose(RobotPose),
    /// Nothing arrived; time passed.
    Tick,
}

/// What to do after one input.
#[derive(Debug, Default, Clone)]
pub struct Output {
    /// Encoded team messages to broadcast now (already counted against the budget).
    pub team_messages: Vec<Vec<u8>>,
    /// A status packet for the GameController (to the sender of the control packets).
    pub status: Option<[u8; refsense_spl::STATUS_PACKET_SIZE]>,
    /// The decision, when it changed.
    pub decision: Option<GameStateDecision>,
    /// The pinned GameController (where status packets go), once there is one.
    pub game_controller: Option<IpAddr>,
}

/// Counters for logs and tests.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Stats {
    pub control_accepted: u64,
    pub control_invalid: u64,
    pub control_other_team: u64,
    /// Valid packets for our team from a host other than the pinned GameController.
    pub control_foreign_sender: u64,
    pub team_accepted: u64,
    pub team_invalid: u64,
    pub team_other_team: u64,
    pub team_own_echo: u64,
    /// A teammate's player number from an address not bound to it.
    pub team_wrong_address: u64,
    /// A counter this player already sent (a replayed message).
    pub team_replayed: u64,
    /// A whistle or gesture time beyond the consensus window in the future.
    pub team_future: u64,
    /// A signal from a player the GameController shows penalised (or not playing).
    pub team_inactive_sender: u64,
    pub team_sent: u64,
    pub budget_refused: u64,
    pub announcements_deduplicated: u64,
    pub signals_ignored: u64,
    /// Whistles (own or a teammate's, or a team agreement) whose bearing or distance put them
    /// off our field.
    pub whistles_not_ours: u64,
    /// Team agreements on a whistle the team was unsure of, held for more sightings.
    pub whistles_held: u64,
    pub rollbacks: u64,
}

/// The service logic. See README.md for the policies.
#[derive(Debug)]
pub struct TeamComms {
    config: Config,
    clock: CommonClock,
    gc: GameController,
    gc_pin: GcPin,
    teammates: Teammates,
    whistle: WhistlePolicy,
    gesture: GesturePolicy,
    outbox: Outbox,
    decider: Decider,
    pose: PoseTracker,
    pub stats: Stats,
}

impl TeamComms {
    pub fn new(config: Config) -> TeamComms {
        TeamComms {
            clock: CommonClock::default(),
            gc: GameController::new(config.players_per_team),
            gc_pin: GcPin::new(&config.trust),
            teammates: Teammates::new(&config.trust, config.team_number),
            whistle: WhistlePolicy::new(
                config.league,
                config.whistle.clone(),
                config.field.clone(),
                config.player_number,
            ),
            gesture: GesturePolicy::new(
                config.gesture.clone(),
                config.competition,
                config.player_number,
            ),
            outbox: Outbox::new(
                config.league,
                config.budget.clone(),
                config.half_duration_s,
                config.team_number,
                config.player_number,
            ),
            decider: Decider::default(),
            pose: PoseTracker::new(&config.field),
            stats: Stats::default(),
            config,
        }
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Messages the budget still allows according to this robot (None before any packet).
    pub fn budget_left(&self) -> Option<u16> {
        self.outbox.budget().effective()
    }

    /// The latest decision (what the behaviour should act on).
    pub fn decision(&self) -> GameStateDecision {
        self.decider.current().payload(self.gc.view().as_ref())
    }

    /// The robot that walks first on a ready gesture.
    pub fn first_mover(&self) -> u8 {
        self.gesture.first_mover(self.gc.active_mask())
    }

    /// The next moment `process(Tick)` has something to do, for the loop's sleep.
    pub fn next_deadline_ns(&self, now_ns: u64) -> u64 {
        let mut next = now_ns + ms(IDLE_TICK_MS);
        for t in [
            self.outbox.next_due_ns(),
            self.gesture.next_deadline_ns(),
            self.whistle.unsure().map(|u| u.until_ns),
        ]
        .into_iter()
        .flatten()
        {
            next = next.min(t);
        }
        next.max(now_ns)
    }

    pub fn process(&mut self, now_ns: u64, input: Input<'_>) -> Output {
        match input {
            Input::Control { bytes, from } => self.on_control(now_ns, bytes, from),
            Input::Team { bytes, from } => self.on_team(now_ns, bytes, from),
            Input::Whistle(e) => self.on_own_whistle(now_ns, &e),
            Input::Gesture(e) => self.on_own_gesture(now_ns, &e),
            Input::Pose(p) => self.pose.set(now_ns, p),
            Input::Tick => {}
        }
        self.on_time(now_ns);
        let team_messages = self.flush_outbox(now_ns);
        Output {
            team_messages,
            status: self.status_due(now_ns),
            decision: self.decider.changed(self.gc.view()),
            game_controller: self.gc_pin.pinned(),
        }
    }

    // GameController -------------------------------------------------------------------------

    fn on_control(&mut self, now_ns: u64, bytes: &[u8], from: IpAddr) {
        let packet = match parse_control(bytes, self.config.league) {
            Ok(p) => p,
            Err(e) => {
                self.stats.control_invalid += 1;
                tracing::debug!(error = %e, "dropped invalid control packet");
                return;
            }
        };
        let Some(team) = packet.team(self.config.team_number).copied() else {
            self.stats.control_other_team += 1;
            return;
        };
        if self.gc_pin.admit(from, now_ns) == GcSender::Foreign {
            self.stats.control_foreign_sender += 1;
            return;
        }
        self.stats.control_accepted += 1;
        self.clock.on_control(packet.packet_number, now_ns);
        self.outbox.budget_mut().on_control(
            team.message_budget,
            packet.secs_remaining,
            packet.first_half,
        );
        let change = self.gc.accept(now_ns, &packet, self.config.team_number);
        self.apply_control(now_ns, change);
    }

    fn apply_control(&mut self, now_ns: u64, change: GcChange) {
        let gc = self.gc.view();
        if change.state_changed {
            // The GameController moved on: it is the truth from here.
            self.gesture.on_state_change();
            self.whistle.on_state_change(change.changed_at_ns);
            self.decider
                .follow(gc, now_ns, DecisionSource::GameController);
            // Teammates' whistles may have arrived before this robot saw the new state.
            self.try_whistle(now_ns);
            return;
        }
        match self.decider.overridden() {
            Some(Override::KickOffWhistle) if change.motion_in_set => {
                tracing::info!("illegal motion in set after our kick-off whistle: rolling back");
                self.roll_back(now_ns);
                self.whistle.restart(now_ns, true);
            }
            Some(Override::ReadyGesture) if change.motion_in_standby => {
                tracing::info!("illegal motion in standby after our ready gesture: rolling back");
                self.roll_back(now_ns);
                self.gesture.punished();
            }
            Some(Override::KickInGesture) if change.set_play_changed => {
                self.decider
                    .follow(gc, now_ns, DecisionSource::GameController);
            }
            Some(_) => {}
            None => {
                if change.motion_in_standby && self.gesture.first_mover_punished() {
                    // The first mover was punished: the others stay.
                    self.stats.rollbacks += 1;
                }
                let kicking_team = gc.map_or(KICKING_TEAM_NONE, |g| g.kicking_team);
                if change.set_play_changed || self.decider.current().kicking_team != kicking_team {
                    self.decider
                        .follow(gc, now_ns, DecisionSource::GameController);
                }
            }
        }
        if change.set_play_changed {
            self.gesture.on_set_play_change(now_ns);
            self.try_kick_in();
        }
    }

    fn roll_back(&mut self, now_ns: u64) {
        self.stats.rollbacks += 1;
        self.gesture.cancel_pending();
        self.decider
            .follow(self.gc.view(), now_ns, DecisionSource::RolledBack);
    }

    // Team messages in -----------------------------------------------------------------------

    fn on_team(&mut self, now_ns: u64, bytes: &[u8], from: IpAddr) {
        let message = match TeamMessage::parse(bytes) {
            Ok(m) => m,
            Err(e) => {
                self.stats.team_invalid += 1;
                tracing::debug!(error = %e, "dropped invalid team message");
                return;
            }
        };
        if message.team_number != self.config.team_number {
            self.stats.team_other_team += 1;
            return;
        }
        if message.player_number == self.config.player_number {
            self.stats.team_own_echo += 1;
            return;
        }
        let player = message.player_number;
        match self.teammates.admit(player, message.counter, from, now_ns) {
            Ok(()) => {}
            Err(TeammateReject::Address) => {
                self.stats.team_wrong_address += 1;
                return;
            }
            Err(TeammateReject::Replay) => {
                self.stats.team_replayed += 1;
                return;
            }
        }
        let whistle_ns = message.whistle.map(|w| {
            self.clock
                .decode(message.time_reference, w.offset_ms, now_ns)
        });
        let gesture_ns = message.gesture.map(|g| {
            self.clock
                .decode(message.time_reference, g.offset_ms, now_ns)
        });
        // A signal from the future is a broken or hostile sender (the consensus would keep it).
        let horizon = now_ns + ms(self.config.whistle.window_ms);
        if whistle_ns
            .into_iter()
            .chain(gesture_ns)
            .any(|t| t > horizon)
        {
            self.stats.team_future += 1;
            return;
        }
        if (message.whistle.is_some() || message.gesture.is_some())
            && self.gc.active_mask() & bit(player) == 0
        {
            self.stats.team_inactive_sender += 1;
            return;
        }
        self.stats.team_accepted += 1;
        if let (Some(w), Some(time_ns)) = (message.whistle, whistle_ns)
            && self.whistle.teammate(player, time_ns, &w, &mut self.stats)
        {
            self.try_whistle(now_ns);
        }
        if let (Some(g), Some(time_ns)) = (message.gesture, gesture_ns) {
            self.outbox.heard_gesture(g.kind, now_ns);
            match g.kind {
                GestureKind::Ready => self.on_ready(now_ns, time_ns, g.probability, bit(player)),
                GestureKind::KickInOwnTeam | GestureKind::KickInOpponent => {
                    self.gesture.push_kick_in(
                        self.gc.view().as_ref(),
                        KickInSighting {
                            time_ns,
                            our_team_kicks: g.kind == GestureKind::KickInOwnTeam,
                            probability: g.probability,
                            player,
                        },
                        &mut self.stats,
                    );
                    self.try_kick_in();
                }
            }
        }
    }

    // Whistle --------------------------------------------------------------------------------

    fn on_own_whistle(&mut self, now_ns: u64, e: &WhistleEvent) {
        let pose = self.pose.fresh(now_ns);
        let Some(d) = self.whistle.own(
            now_ns,
            e,
            self.gc.view().as_ref(),
            self.decider.is_overridden(),
            pose,
            &mut self.stats,
        ) else {
            return;
        };
        self.outbox
            .announce(now_ns, self.gc.active_mask(), Announcement::Whistle(d));
        self.try_whistle(now_ns);
    }

    /// Acts on the team's agreement on a whistle, when there is one and it is ours.
    fn try_whistle(&mut self, now_ns: u64) {
        let Some(gc) = self.gc.view() else { return };
        if self.decider.is_overridden() {
            return;
        }
        let outcome =
            self.whistle
                .agreement(now_ns, Some(&gc), self.gc.active_mask(), &mut self.stats);
        if outcome.rejected {
            self.outbox.whistle_rejected();
        }
        let Some(a) = outcome.agreement else { return };
        let (state, kind) = match gc.state {
            State::Set => (State::Playing, Override::KickOffWhistle),
            State::Playing => (State::Ready, Override::GoalWhistle),
            _ => return,
        };
        tracing::info!(
            state = state.name(),
            supporters = a.supporters,
            "team agrees on a whistle"
        );
        self.whistle
            .consume(&a, self.config.budget.whistle_refractory_ms);
        let decision = Decision {
            state,
            source: source_of(a.supporters, self.config.player_number),
            since_ns: a.time_ns,
            expected_gc_ns: a.time_ns + ms(self.whistle.gc_delay_ms()),
            confidence: a.confidence,
            set_play: SetPlay::None,
            // After a goal the team that conceded kicks off: unknown until the score shows.
            kicking_team: if state == State::Playing {
                gc.kicking_team
            } else {
                KICKING_TEAM_NONE
            },
            supporters: a.supporters,
        };
        self.decider.take_override(kind, decision);
    }

    // Gestures -------------------------------------------------------------------------------

    fn on_own_gesture(&mut self, now_ns: u64, e: &GestureEvent) {
        if e.probability < self.gesture.min_probability() {
            self.stats.signals_ignored += 1;
            return;
        }
        let me = self.config.player_number;
        let gc = self.gc.view();
        match Gesture::from_code(e.gesture) {
            Some(Gesture::Ready) => {
                if !self.gesture.ready_matters(
                    gc.as_ref(),
                    self.decider.is_overridden(),
                    e.first_frame_ns,
                ) {
                    self.stats.signals_ignored += 1;
                    return;
                }
                self.announce_gesture(now_ns, e, GestureKind::Ready);
                self.on_ready(now_ns, e.first_frame_ns, e.probability, bit(me));
            }
            Some(Gesture::KickInLeft | Gesture::KickInRight)
                if !self.config.league.hides_kicking_team() =>
            {
                // The GameController shows the kicking team at once: it is the truth.
                self.stats.signals_ignored += 1;
            }
            Some(g @ (Gesture::KickInLeft | Gesture::KickInRight)) => {
                let heading = self.pose.head_heading_rad(now_ns, self.config.heading_rad);
                let Some(our_team_kicks) = our_team_kicks(g, heading) else {
                    self.stats.signals_ignored += 1;
                    return;
                };
                self.gesture.push_kick_in(
                    gc.as_ref(),
                    KickInSighting {
                        time_ns: e.first_frame_ns,
                        our_team_kicks,
                        probability: e.probability,
                        player: me,
                    },
                    &mut self.stats,
                );
                if self.gc.state_is(State::Playing) {
                    let kind = if our_team_kicks {
                        GestureKind::KickInOwnTeam
                    } else {
                        GestureKind::KickInOpponent
                    };
                    self.announce_gesture(now_ns, e, kind);
                }
                self.try_kick_in();
            }
            _ => self.stats.signals_ignored += 1,
        }
    }

    /// Tells the active teammates about our own gesture `e`, seen as `kind`.
    fn announce_gesture(&mut self, now_ns: u64, e: &GestureEvent, kind: GestureKind) {
        let gesture = Announcement::Gesture {
            time_ns: e.first_frame_ns,
            probability: e.probability,
            kind,
        };
        self.outbox.announce(now_ns, self.gc.active_mask(), gesture);
    }

    fn on_ready(&mut self, now_ns: u64, signal_ns: u64, probability: f32, supporters: u32) {
        if let Some(d) = self.gesture.ready(
            now_ns,
            self.gc.view().as_ref(),
            self.decider.is_overridden(),
            self.gc.active_mask(),
            signal_ns,
            probability,
            supporters,
        ) {
            self.decider.take_override(Override::ReadyGesture, d);
        }
    }

    fn try_kick_in(&mut self) {
        if let Some(d) = self.gesture.kick_in_decision(
            self.gc.view().as_ref(),
            self.decider.is_overridden(),
            self.config.team_number,
        ) {
            self.decider.take_override(Override::KickInGesture, d);
        }
    }

    // Time: followers, confirmation timeouts -------------------------------------------------

    fn on_time(&mut self, now_ns: u64) {
        // An agreement the team was unsure of: its hold is over, it is decided now.
        if self.whistle.unsure().is_some_and(|u| now_ns >= u.until_ns) {
            self.try_whistle(now_ns);
        }
        if let Some(d) = self.gesture.follow_due(
            now_ns,
            self.gc.view().as_ref(),
            self.decider.is_overridden(),
        ) {
            self.decider.take_override(Override::ReadyGesture, d);
        }
        if self
            .decider
            .confirmation_overdue(now_ns, self.config.decision.confirmation_grace_ms)
        {
            tracing::warn!("the GameController never confirmed the referee signal: rolling back");
            self.roll_back(now_ns);
            self.whistle.restart(now_ns, false);
        }
    }

    // Out ------------------------------------------------------------------------------------

    fn flush_outbox(&mut self, now_ns: u64) -> Vec<Vec<u8>> {
        let gc = self.gc.view();
        let team = TeamView {
            gc: gc.as_ref(),
            active_mask: self.gc.active_mask(),
            whistle: &self.whistle,
            ready_blocked: self.gesture.ready_blocked(),
            clock: &self.clock,
        };
        let (pose, heading) = (&mut self.pose, self.config.heading_rad);
        self.outbox.flush(
            now_ns,
            &team,
            &mut || pose.fresh_or_default(now_ns, heading),
            &mut self.stats,
        )
    }

    fn status_due(&mut self, now_ns: u64) -> Option<[u8; refsense_spl::STATUS_PACKET_SIZE]> {
        if !self
            .gc
            .status_due(now_ns, self.config.network.status_rate_hz)
        {
            return None;
        }
        let p = self.pose.fresh_or_default(now_ns, self.config.heading_rad);
        let ball_seen = p.ball_age_s >= 0.0 && p.ball_age_s.is_finite();
        let packet = StatusPacket {
            player_number: self.config.player_number,
            team_number: self.config.team_number,
            fallen: p.fallen != 0,
            pose: [p.x_m * 1000.0, p.y_m * 1000.0, p.theta_rad],
            ball_age_s: if ball_seen { p.ball_age_s } else { -1.0 },
            ball_mm: if ball_seen {
                [p.ball_x_m * 1000.0, p.ball_y_m * 1000.0]
            } else {
                [0.0, 0.0]
            },
        };
        match packet.encode() {
            Ok(b) => {
                self.gc.status_sent(now_ns);
                Some(b)
            }
            Err(e) => {
                tracing::warn!(error = %e, "could not encode the status packet");
                None
            }
        }
    }
}
