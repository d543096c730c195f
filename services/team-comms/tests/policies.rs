//! Policy tests: whole teams of [`TeamComms`] in one process, wired by a simulated network
//! and driven by a simulated GameController. No sockets, no shared memory, no wall clock.

use refsense_msgs::{
    DecisionSource, GameState, GameStateDecision, Gesture, GestureEvent, RobotPose, WhistleEvent,
};
use refsense_spl::League;
use refsense_spl::{
    ControlPacket, GestureAnnouncement, GestureKind, Penalty, SetPlay, State, StatusPacket,
    TeamMessage, TimeReference,
};
use std::net::{IpAddr, Ipv4Addr};
use team_comms::config::TeammateRule;
use team_comms::config::{Competition, WhistleMode};
use team_comms::{Config, Input, Output, TeamComms};

/// A policy test that holds in every league: `fn name(league) { ... }` runs once per profile,
/// as `name::spl_2025` and `name::hsl_2026`.
macro_rules! in_both_leagues {
    (fn $name:ident($league:ident) $body:block) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;

            fn run($league: League) $body

            #[test]
            fn spl_2025() {
                run(League::Spl2025)
            }

            #[test]
            fn hsl_2026() {
                run(League::Hsl2026)
            }
        }
    };
}

/// The built-in config of `league` (its defaults laid over the SPL's).
fn config(league: League) -> Config {
    Config::from_toml_with("", Some(league)).expect("the league's defaults")
}

use refsense_msgs::NS_PER_MS;
const S: u64 = 1_000 * NS_PER_MS;
const TEAM: u8 = 24;
const OPPONENT: u8 = 5;
/// The simulated GameController's host; robot `p` sends from `10.0.<team>.<p>` (the SPL
/// convention, which the simulated robots check).
const GC: IpAddr = IpAddr::V4(Ipv4Addr::new(10, 0, 0, 1));

fn robot_ip(player: u8) -> IpAddr {
    IpAddr::V4(Ipv4Addr::new(10, 0, TEAM, player))
}

struct Sim {
    league: League,
    now: u64,
    robots: Vec<TeamComms>,
    gc: ControlPacket,
    next_gc_ns: u64,
    /// (sender player, bytes) of every team message sent.
    sent: Vec<(u8, Vec<u8>)>,
    status: Vec<(u8, u64)>,
    decisions: Vec<Vec<(u64, GameStateDecision)>>,
    /// Deterministic loss on every delivery (control and team), per mille.
    loss_per_mille: u64,
    rng: u64,
}

impl Sim {
    fn new(players: u8, tweak: impl Fn(&mut Config)) -> Sim {
        Sim::new_in(League::Spl2025, players, tweak)
    }

    fn new_in(league: League, players: u8, tweak: impl Fn(&mut Config)) -> Sim {
        let robots = (1..=players)
            .map(|p| {
                let mut c = Config {
                    team_number: TEAM,
                    player_number: p,
                    players_per_team: players,
                    ..config(league)
                };
                c.trust.teammates = TeammateRule::Convention;
                tweak(&mut c);
                TeamComms::new(c)
            })
            .collect();
        let mut gc = ControlPacket::new_game_in(league, TEAM, OPPONENT, players);
        gc.kicking_team = TEAM;
        Sim {
            league,
            now: 1_000 * S,
            robots,
            gc,
            next_gc_ns: 1_000 * S,
            sent: Vec::new(),
            status: Vec::new(),
            decisions: vec![Vec::new(); usize::from(players)],
            loss_per_mille: 0,
            rng: 0x1234_5678,
        }
    }

    fn lost(&mut self) -> bool {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        self.rng % 1000 < self.loss_per_mille
    }

    fn handle(&mut self, i: usize, out: Output) {
        let player = i as u8 + 1;
        if let Some(d) = out.decision {
            self.decisions[i].push((self.now, d));
        }
        if out.status.is_some() {
            self.status.push((player, self.now));
        }
        for bytes in out.team_messages {
            assert!(bytes.len() <= self.league.team_message_max_bytes());
            self.sent.push((player, bytes.clone()));
            self.gc.teams[0].message_budget = self.gc.teams[0].message_budget.saturating_sub(1);
            for j in 0..self.robots.len() {
                if j != i && !self.lost() {
                    let out = self.robots[j].process(
                        self.now + NS_PER_MS,
                        Input::Team {
                            bytes: &bytes,
                            from: robot_ip(player),
                        },
                    );
                    self.handle(j, out);
                }
            }
        }
    }

    fn send_gc(&mut self) {
        let bytes = self.gc.encode().expect("the league's values");
        for i in 0..self.robots.len() {
            if !self.lost() {
                let out = self.robots[i].process(
                    self.now,
                    Input::Control {
                        bytes: &bytes,
                        from: GC,
                    },
                );
                self.handle(i, out);
            }
        }
        self.gc.packet_number = self.gc.packet_number.wrapping_add(1);
    }

    /// Advances time in 10 ms steps, with a GameController packet every 500 ms.
    fn run_for(&mut self, duration_ns: u64) {
        let end = self.now + duration_ns;
        while self.now < end {
            if self.now >= self.next_gc_ns {
                self.send_gc();
                self.next_gc_ns += 500 * NS_PER_MS;
            }
            for i in 0..self.robots.len() {
                let out = self.robots[i].process(self.now, Input::Tick);
                self.handle(i, out);
            }
            self.now += 10 * NS_PER_MS;
        }
    }

    fn set_state(&mut self, state: State) {
        self.gc.state = state;
        self.run_for(600 * NS_PER_MS);
    }

    fn whistle(&mut self, player: u8, confidence: f32) {
        let e = WhistleEvent {
            start_ns: self.now - 200 * NS_PER_MS,
            end_ns: self.now,
            confidence,
            channel_mask: 0b1111,
            channels_used: 4,
            ..WhistleEvent::default()
        };
        let i = usize::from(player - 1);
        let out = self.robots[i].process(self.now, Input::Whistle(e));
        self.handle(i, out);
    }

    /// What whistle-inference publishes for one whistle that began `ago_ns` before now:
    /// `kind` ONSET (announced a few frames in) or WHOLE (when it ended).
    fn whistle_part(&mut self, player: u8, start_ns: u64, kind: u8) {
        let e = WhistleEvent {
            start_ns,
            end_ns: self.now,
            confidence: 0.9,
            channel_mask: 0b1111,
            channels_used: 4,
            kind,
            ..WhistleEvent::default()
        };
        let i = usize::from(player - 1);
        let out = self.robots[i].process(self.now, Input::Whistle(e));
        self.handle(i, out);
    }

    /// A whistle heard from `azimuth_deg` (head frame) at an estimated `distance_m`.
    fn whistle_from(&mut self, player: u8, azimuth_deg: f32, distance_m: f32) {
        self.whistle_heard(player, azimuth_deg, distance_m, 0.8);
    }

    /// A whistle that began 200 ms ago, heard from `azimuth_deg` (head frame) with the
    /// direction finder's confidence, at an estimated `distance_m` (0: none).
    fn directed_whistle(
        &self,
        azimuth_deg: f32,
        distance_m: f32,
        direction_confidence: f32,
    ) -> WhistleEvent {
        WhistleEvent {
            start_ns: self.now - 200 * NS_PER_MS,
            end_ns: self.now,
            confidence: 0.9,
            channel_mask: 0b1111,
            channels_used: 4,
            azimuth_rad: azimuth_deg.to_radians(),
            direction_confidence,
            distance_m,
            ..WhistleEvent::default()
        }
    }

    /// Robot `player`'s whistle-inference publishes `e`.
    fn hear(&mut self, player: u8, e: WhistleEvent) {
        let i = usize::from(player - 1);
        let out = self.robots[i].process(self.now, Input::Whistle(e));
        self.handle(i, out);
    }

    /// [`Sim::whistle_from`] with the direction finder's confidence.
    fn whistle_heard(
        &mut self,
        player: u8,
        azimuth_deg: f32,
        distance_m: f32,
        direction_confidence: f32,
    ) {
        let e = self.directed_whistle(azimuth_deg, distance_m, direction_confidence);
        self.hear(player, e);
    }

    /// An unsure whistle (direction confidence 0.2, no distance) heard best from
    /// `azimuth_deg`, with the direction finder's next-best directions `rivals_deg`.
    fn whistle_with_rivals(&mut self, player: u8, azimuth_deg: f32, rivals_deg: &[f32]) {
        let mut e = self.directed_whistle(azimuth_deg, 0.0, 0.2);
        e.set_rivals(rivals_deg.iter().map(|r| (r.to_radians(), 0.8)));
        self.hear(player, e);
    }

    /// The robot's localisation publishes its field pose.
    fn pose(&mut self, player: u8, x_m: f32, y_m: f32, theta_deg: f32) {
        let p = RobotPose {
            x_m,
            y_m,
            theta_rad: theta_deg.to_radians(),
            confidence: 0.9,
            ball_age_s: -1.0,
            ..RobotPose::default()
        };
        let i = usize::from(player - 1);
        let out = self.robots[i].process(self.now, Input::Pose(p));
        self.handle(i, out);
    }

    fn gesture(&mut self, player: u8, gesture: Gesture, probability: f32) {
        let e = GestureEvent {
            first_frame_ns: self.now - 300 * NS_PER_MS,
            last_frame_ns: self.now,
            frames: 4,
            probability,
            gesture: gesture as u8,
            _reserved: [0; 7],
        };
        let i = usize::from(player - 1);
        let out = self.robots[i].process(self.now, Input::Gesture(e));
        self.handle(i, out);
    }

    fn state_of(&self, player: u8) -> GameState {
        GameState::from_code(self.robots[usize::from(player - 1)].decision().state).unwrap()
    }

    fn decision_of(&self, player: u8) -> GameStateDecision {
        self.robots[usize::from(player - 1)].decision()
    }

    fn all_in(&self, state: GameState) -> bool {
        (1..=self.robots.len() as u8).all(|p| self.state_of(p) == state)
    }

    fn penalise(&mut self, player: u8, penalty: Penalty) {
        self.gc.teams[0].players[usize::from(player - 1)].penalty = penalty;
    }
}

fn source(d: &GameStateDecision) -> DecisionSource {
    DecisionSource::from_code(d.source).unwrap()
}

in_both_leagues! {
    fn two_robots_hearing_the_kick_off_whistle_move_the_whole_team_to_playing(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        assert!(sim.all_in(GameState::Set));
        let t_whistle = sim.now - 200 * NS_PER_MS;
        sim.whistle(2, 0.9);
        sim.run_for(100 * NS_PER_MS);
        assert!(sim.all_in(GameState::Set), "one robot is not enough");
        sim.whistle(4, 0.8);
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
        let d = sim.decision_of(1);
        assert_eq!(source(&d), DecisionSource::Teammates);
        assert_eq!(source(&sim.decision_of(2)), DecisionSource::OwnSignal);
        assert_eq!(d.gc_state, GameState::Set as u8);
        assert_eq!(d.supporters_mask, 0b01010);
        assert_eq!(d.since_ns, t_whistle);
        let hidden_ns = league.kick_off_hidden_ms() * NS_PER_MS;
        assert_eq!(d.expected_gc_confirmation_ns, t_whistle + hidden_ns);
        // Dedup: two announcements (plus their repeat copies) are enough; nobody else spoke.
        let speakers: std::collections::BTreeSet<u8> = sim.sent.iter().map(|(p, _)| *p).collect();
        assert_eq!(speakers, [2, 4].into());
        let copies = usize::from(config(league).budget.copies);
        assert_eq!(sim.sent.len(), 2 * copies);
        // The GameController confirms (SPL 15 s, HSL 10 s later): the decision now comes from it.
        sim.run_for(hidden_ns);
        sim.set_state(State::Playing);
        assert!(sim.all_in(GameState::Playing));
        assert_eq!(source(&sim.decision_of(1)), DecisionSource::GameController);
    }
}

in_both_leagues! {
    fn the_team_acts_on_whistle_onsets_and_the_whole_whistle_events_change_nothing(league) {
        // The referee blows for 0.8 s; two robots announce the onset 40 ms in, and (`wholes`) the
        // whole whistle when it ends.
        let run = |wholes: bool| {
            let mut sim = Sim::new_in(league, 5, |_| {});
            sim.set_state(State::Set);
            let start = sim.now;
            sim.run_for(40 * NS_PER_MS);
            sim.whistle_part(2, start, WhistleEvent::ONSET);
            sim.whistle_part(4, start + NS_PER_MS, WhistleEvent::ONSET);
            sim.run_for(100 * NS_PER_MS);
            assert!(
                sim.all_in(GameState::Playing),
                "the team moves while the whistle is still going"
            );
            assert_eq!(
                sim.decision_of(1).since_ns,
                start,
                "the decision dates from the whistle's start"
            );
            sim.run_for(660 * NS_PER_MS);
            if wholes {
                sim.whistle_part(2, start, WhistleEvent::WHOLE);
                sim.whistle_part(4, start + NS_PER_MS, WhistleEvent::WHOLE);
            }
            sim.run_for(3 * S);
            // Not a second (goal) whistle in PLAYING.
            assert!(sim.all_in(GameState::Playing));
            sim.sent.len()
        };
        assert_eq!(
            run(true),
            run(false),
            "the whole whistles are not announced to the team again"
        );
        // A whole event without an onset before it (the onset lost) still counts.
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        let start = sim.now;
        sim.run_for(500 * NS_PER_MS);
        sim.whistle_part(1, start, WhistleEvent::WHOLE);
        sim.whistle_part(3, start, WhistleEvent::WHOLE);
        sim.run_for(100 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
    }
}

in_both_leagues! {
    fn a_single_robots_false_whistle_does_not_move_the_team(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        sim.whistle(3, 0.99);
        sim.run_for(3 * S);
        assert!(sim.all_in(GameState::Set));
        // A second robot far outside the 1 s window does not pair with it either.
        sim.whistle(1, 0.99);
        sim.run_for(S);
        assert!(sim.all_in(GameState::Set));
    }
}

in_both_leagues! {
    fn weighted_whistle_vote_needs_enough_confidence_and_channels(league) {
        let mut sim = Sim::new_in(league, 5, |c| {
            c.whistle.mode = WhistleMode::Weighted;
            c.whistle.min_weight = 1.5;
        });
        sim.set_state(State::Set);
        sim.whistle(1, 0.7);
        sim.whistle(2, 0.7);
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Set), "1.4 < 1.5");
        sim.whistle(3, 0.9);
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
    }
}

in_both_leagues! {
    fn whistles_are_ignored_outside_set_and_playing(league) {
        for state in State::all_in(league).filter(|s| !matches!(s, State::Set | State::Playing)) {
            let mut sim = Sim::new_in(league, 3, |_| {});
            sim.set_state(state);
            sim.whistle(1, 0.9);
            sim.whistle(2, 0.9);
            sim.run_for(500 * NS_PER_MS);
            assert_eq!(sim.state_of(3) as u8, state.code(), "{state:?}");
            assert!(sim.sent.is_empty(), "nothing worth announcing in {state:?}");
        }
    }
}

in_both_leagues! {
    fn a_motion_in_set_penalty_rolls_back_a_whistle_triggered_playing(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        sim.whistle(1, 0.9);
        sim.whistle(2, 0.9);
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
        sim.penalise(3, Penalty::IllegalMotionInSet);
        sim.run_for(S);
        assert!(sim.all_in(GameState::Set));
        assert_eq!(source(&sim.decision_of(1)), DecisionSource::RolledBack);
        // The real whistle comes later and still counts.
        sim.run_for(2 * S);
        sim.whistle(4, 0.9);
        sim.whistle(5, 0.9);
        sim.run_for(300 * NS_PER_MS);
        assert_eq!(sim.state_of(1), GameState::Playing);
    }
}

in_both_leagues! {
    fn an_unconfirmed_whistle_is_withdrawn_after_the_gamecontroller_delay(league) {
        let mut sim = Sim::new_in(league, 3, |_| {});
        sim.set_state(State::Set);
        sim.whistle(1, 0.9);
        sim.whistle(2, 0.9);
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
        let hidden_ns = league.kick_off_hidden_ms() * NS_PER_MS;
        sim.run_for(hidden_ns - S);
        assert!(sim.all_in(GameState::Playing));
        sim.run_for(7 * S); // the delay + 5 s grace passed, GameController still says SET
        assert!(sim.all_in(GameState::Set));
        assert_eq!(source(&sim.decision_of(3)), DecisionSource::RolledBack);
    }
}

#[test]
fn the_goal_whistle_in_playing_means_ready_with_the_kick_off_team_unknown() {
    let mut sim = Sim::new(5, |_| {});
    sim.set_state(State::Playing);
    let t = sim.now - 200 * NS_PER_MS;
    sim.whistle(5, 0.9);
    sim.whistle(4, 0.9);
    sim.run_for(300 * NS_PER_MS);
    assert!(sim.all_in(GameState::Ready));
    let d = sim.decision_of(1);
    assert_eq!(d.kicking_team, 255);
    assert_eq!(d.expected_gc_confirmation_ns, t + 15 * S);
    // A whistle from a penalty shoot-out does not count.
    let mut sim = Sim::new(5, |_| {});
    sim.gc.game_phase = refsense_spl::GamePhase::PenaltyShootout;
    sim.set_state(State::Playing);
    sim.whistle(5, 0.9);
    sim.whistle(4, 0.9);
    sim.run_for(300 * NS_PER_MS);
    assert!(sim.all_in(GameState::Playing));
}

#[test]
fn the_ready_gesture_moves_the_first_mover_at_once_and_the_others_after_the_follow_delay() {
    let mut sim = Sim::new(5, |_| {});
    sim.set_state(State::Standby);
    let t = sim.now - 300 * NS_PER_MS;
    sim.gesture(2, Gesture::Ready, 0.9);
    sim.run_for(200 * NS_PER_MS);
    // Player 5 (highest active) is the sacrificial first mover.
    assert_eq!(sim.robots[0].first_mover(), 5);
    assert_eq!(sim.state_of(5), GameState::Ready);
    assert_eq!(sim.state_of(2), GameState::Standby);
    assert_eq!(sim.state_of(1), GameState::Standby);
    sim.run_for(3 * S);
    assert!(sim.all_in(GameState::Ready));
    let d = sim.decision_of(1);
    assert_eq!(d.since_ns, t);
    assert_eq!(d.expected_gc_confirmation_ns, t + 45 * S);
    assert_eq!(d.gc_state, GameState::Standby as u8);
    // One robot announced, once plus two repeat copies.
    assert_eq!(sim.sent.len(), 3);
    // Champions Cup: the GameController goes STANDBY -> SET directly 45 s later.
    sim.run_for(42 * S);
    sim.set_state(State::Set);
    assert!(sim.all_in(GameState::Set));
    assert_eq!(source(&sim.decision_of(3)), DecisionSource::GameController);
}

#[test]
fn challenge_shield_expects_ready_35_s_after_the_gesture() {
    let mut sim = Sim::new(5, |c| c.competition = Competition::ChallengeShield);
    sim.set_state(State::Standby);
    let t = sim.now - 300 * NS_PER_MS;
    sim.gesture(1, Gesture::Ready, 0.9);
    sim.run_for(4 * S);
    assert!(sim.all_in(GameState::Ready));
    assert_eq!(sim.decision_of(4).expected_gc_confirmation_ns, t + 35 * S);
}

#[test]
fn a_motion_in_standby_penalty_stops_the_followers_and_rolls_back_the_first_mover() {
    let mut sim = Sim::new(5, |_| {});
    sim.set_state(State::Standby);
    sim.gesture(3, Gesture::Ready, 0.9);
    sim.run_for(500 * NS_PER_MS);
    assert_eq!(sim.state_of(5), GameState::Ready);
    // The referee saw no gesture: every robot of the team is penalised.
    for p in 1..=5 {
        sim.penalise(p, Penalty::IllegalMotionInStandby);
    }
    sim.run_for(5 * S);
    assert!(sim.all_in(GameState::Standby));
    assert_eq!(source(&sim.decision_of(5)), DecisionSource::RolledBack);
    // And the false signal is not believed again in this STANDBY.
    for p in 1..=5 {
        sim.penalise(p, Penalty::None);
    }
    sim.run_for(S);
    sim.gesture(3, Gesture::Ready, 0.9);
    sim.run_for(4 * S);
    assert!(sim.all_in(GameState::Standby));
}

#[test]
fn gestures_are_ignored_outside_standby() {
    let mut sim = Sim::new(3, |_| {});
    sim.set_state(State::Set);
    sim.gesture(1, Gesture::Ready, 0.99);
    sim.run_for(4 * S);
    assert!(sim.all_in(GameState::Set));
    assert!(sim.sent.is_empty());
}

#[test]
fn a_kick_in_gesture_reveals_the_hidden_kicking_team() {
    // Robot facing +y (left sideline at its back... looking at the referee on the +y side):
    // "left" in its image points to -x, our own goal: we do NOT kick -> the opponent kicks.
    let mut sim = Sim::new(3, |c| c.heading_rad = core::f32::consts::FRAC_PI_2);
    sim.set_state(State::Playing);
    sim.gc.set_play = SetPlay::KickIn;
    sim.gc.kicking_team = 255;
    sim.run_for(600 * NS_PER_MS);
    sim.gesture(2, Gesture::KickInLeft, 0.9);
    sim.run_for(300 * NS_PER_MS);
    for p in 1..=3 {
        let d = sim.decision_of(p);
        assert_eq!(d.kicking_team, OPPONENT, "player {p}");
        assert_eq!(d.set_play, SetPlay::KickIn.code());
        assert_eq!(d.state, GameState::Playing as u8);
    }
    // The set play ends: back to what the GameController says.
    sim.gc.set_play = SetPlay::None;
    sim.run_for(600 * NS_PER_MS);
    assert_eq!(sim.decision_of(1).kicking_team, 255);
    assert_eq!(
        team_comms::our_team_kicks(Gesture::KickInRight, core::f32::consts::FRAC_PI_2),
        Some(true)
    );
    assert_eq!(team_comms::our_team_kicks(Gesture::KickInRight, 0.0), None);
}

in_both_leagues! {
    fn the_budget_floor_is_never_crossed_and_no_message_exceeds_the_size_limit(league) {
        let mut sim = Sim::new_in(league, 5, |c| c.budget.whistle_refractory_ms = 0);
        // 28 messages above the league's floor (SPL 12, HSL 120).
        let floor = config(league).budget.floor;
        sim.gc.teams[0].message_budget = floor + 28;
        sim.gc.secs_remaining = 0;
        sim.gc.first_half = false;
        sim.set_state(State::Set);
        // Dozens of whistle bursts; the state is rolled back each time by a motion-in-set penalty.
        for round in 0..30u8 {
            sim.whistle(1 + round % 5, 0.9);
            sim.whistle(1 + (round + 1) % 5, 0.9);
            sim.run_for(400 * NS_PER_MS);
            let p = 1 + round % 5;
            sim.penalise(p, Penalty::IllegalMotionInSet);
            sim.run_for(600 * NS_PER_MS);
            sim.penalise(p, Penalty::None);
            sim.run_for(600 * NS_PER_MS);
        }
        // Each robot counts only its own messages since the last packet, so together they may
        // pass the floor by what they send within one packet interval: the floor is kept for
        // that, and is never used up.
        assert!((20..=28 + 5).contains(&sim.sent.len()), "sent {}", sim.sent.len());
        assert!(sim.gc.teams[0].message_budget >= floor - 5);
        for (_, bytes) in &sim.sent {
            assert!(bytes.len() <= league.team_message_max_bytes());
            TeamMessage::parse(bytes).unwrap();
        }
    }
}

in_both_leagues! {
    fn status_packets_go_out_at_one_per_second_and_are_valid(league) {
        let mut sim = Sim::new_in(league, 2, |_| {});
        sim.run_for(10 * S);
        let of_1 = sim.status.iter().filter(|(p, _)| *p == 1).count();
        assert!((10..=11).contains(&of_1), "{of_1}");
        let mut sim = Sim::new_in(league, 1, |c| c.network.status_rate_hz = 2.0);
        sim.run_for(10 * S);
        let times: Vec<u64> = sim.status.iter().map(|(_, t)| *t).collect();
        assert!(
            times.windows(2).all(|w| w[1] - w[0] >= 500 * NS_PER_MS),
            "never > 2/s"
        );
        let mut r = TeamComms::new(Config {
            player_number: 3,
            ..config(league)
        });
        let out = r.process(
            0,
            Input::Control {
                bytes: &ControlPacket::new_game_in(league, 24, 5, 7).encode().unwrap(),
                from: GC,
            },
        );
        let s = StatusPacket::parse(&out.status.unwrap()).unwrap();
        assert_eq!((s.player_number, s.team_number, s.fallen), (3, 24, false));
    }
}

in_both_leagues! {
    fn other_teams_packets_and_own_echoes_are_dropped_and_counted(league) {
        let mut r = TeamComms::new(config(league));
        let out = r.process(
            0,
            Input::Control {
                bytes: &ControlPacket::new_game_in(league, 3, 4, 5).encode().unwrap(),
                from: GC,
            },
        );
        assert!(out.decision.is_none());
        assert_eq!(r.stats.control_other_team, 1);
        r.process(
            1,
            Input::Control {
                bytes: b"garbage",
                from: GC,
            },
        );
        assert_eq!(r.stats.control_invalid, 1);
        let mut m = TeamMessage::largest();
        m.team_number = 24;
        m.player_number = 1;
        r.process(
            2,
            Input::Team {
                bytes: &m.encode().unwrap(),
                from: robot_ip(2),
            },
        );
        assert_eq!(r.stats.team_own_echo, 1);
        m.team_number = 7;
        r.process(
            3,
            Input::Team {
                bytes: &m.encode().unwrap(),
                from: robot_ip(2),
            },
        );
        assert_eq!(r.stats.team_other_team, 1);
    }
}

in_both_leagues! {
    fn the_team_agrees_despite_thirty_percent_loss(league) {
        for seed in 1..=20u64 {
            let mut sim = Sim::new_in(league, 5, |_| {});
            sim.rng = seed * 7919;
            sim.loss_per_mille = 300;
            sim.gc.state = State::Ready;
            sim.run_for(2 * S);
            sim.set_state(State::Set);
            sim.whistle(1, 0.9);
            sim.whistle(3, 0.9);
            sim.whistle(4, 0.9);
            sim.run_for(S);
            let playing = (1..=5)
                .filter(|&p| sim.state_of(p) == GameState::Playing)
                .count();
            if playing < 4 {
                for r in &sim.robots {
                    eprintln!("{:?} {:?}", r.decision(), r.stats);
                }
                for (p, b) in &sim.sent {
                    eprintln!("sent by {p}: {:?}", TeamMessage::parse(b));
                }
            }
            assert!(playing >= 4, "seed {seed}: only {playing} of 5");
        }
    }
}

in_both_leagues! {
    fn same_inputs_give_the_same_decisions(league) {
        let run = || {
            let mut sim = Sim::new_in(league, 5, |_| {});
            sim.loss_per_mille = 300;
            sim.set_state(State::Set);
            sim.whistle(1, 0.9);
            sim.whistle(2, 0.9);
            sim.run_for(S);
            (sim.decisions.clone(), sim.sent.clone())
        };
        assert_eq!(run(), run());
    }
}

in_both_leagues! {
    fn a_quick_confirmation_does_not_turn_the_kick_off_whistle_into_a_goal_whistle(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        sim.whistle(1, 0.9);
        sim.whistle(2, 0.9);
        sim.run_for(50 * NS_PER_MS);
        // The GameController confirms before the repeat copies are out.
        sim.gc.state = State::Playing;
        sim.send_gc();
        sim.run_for(2 * S);
        assert!(sim.all_in(GameState::Playing));
        assert_eq!(source(&sim.decision_of(3)), DecisionSource::GameController);
    }
}

in_both_leagues! {
    fn a_whistle_from_the_next_field_is_neither_announced_nor_counted(league) {
        let mut sim = Sim::new_in(league, 3, |_| {});
        sim.set_state(State::Set);
        // Robots 1 and 2 near our left side line, facing the opponent goal; the next field is to
        // their left (+y). Both hear a whistle from the left, estimated 8 m away: beyond our side
        // line (at most ~2 m along that bearing).
        sim.pose(1, -1.0, 2.0, 0.0);
        sim.pose(2, 2.0, 2.5, 0.0);
        let sent_before = sim.sent.len();
        sim.whistle_from(1, 95.0, 8.0);
        sim.whistle_from(2, 85.0, 8.0);
        sim.run_for(500 * NS_PER_MS);
        assert!(
            sim.all_in(GameState::Set),
            "another field's whistle moved the team"
        );
        assert_eq!(sim.sent.len(), sent_before, "nothing announced");
        for p in [1u8, 2] {
            assert_eq!(sim.robots[usize::from(p - 1)].stats.whistles_not_ours, 1);
        }
        // Our referee, 1.5 m away on the same bearing: the team moves.
        sim.run_for(600 * NS_PER_MS);
        sim.whistle_from(1, 95.0, 1.5);
        sim.whistle_from(2, 85.0, 1.2);
        sim.run_for(500 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
    }
}

in_both_leagues! {
    fn bearings_that_cross_off_the_field_cancel_the_agreement(league) {
        // Two bare bearings (no distances) leave 0.7 % of the posterior on our field for this
        // whistle, below `field.team_min_ours` 2 % (the model without waiting, `no_wait_model`).
        let mut sim = Sim::new_in(league, 3, no_wait_model);
        sim.set_state(State::Set);
        // Both robots mid-field; the whistle is at (0, 9): two fields over to the left. Without a
        // distance estimate each bearing alone stays on our field; their crossing does not.
        sim.pose(1, -2.0, 0.0, 0.0);
        sim.pose(2, 2.0, 0.0, 0.0);
        let toward = |x: f32, y: f32| (9.0f32 - y).atan2(0.0 - x).to_degrees();
        sim.whistle_from(1, toward(-2.0, 0.0), 0.0);
        sim.whistle_from(2, toward(2.0, 0.0), 0.0);
        sim.run_for(500 * NS_PER_MS);
        assert!(
            sim.all_in(GameState::Set),
            "crossing off the field moved the team"
        );
        // Every robot sees the crossing (the third one from the two announcements alone).
        for r in &sim.robots {
            assert_eq!(r.stats.whistles_not_ours, 1, "{:?}", r.stats);
        }
        // The same robots hearing a referee at (1, 3.2) on our side line 1.5 s later: it crosses on
        // our carpet. Neither the rejected whistle's repeat copies nor its announcement refractory
        // hold it back.
        sim.run_for(1500 * NS_PER_MS);
        let toward = |x: f32, y: f32| (3.2f32 - y).atan2(1.0 - x).to_degrees();
        sim.whistle_from(1, toward(-2.0, 0.0), 0.0);
        sim.whistle_from(2, toward(2.0, 0.0), 0.0);
        sim.run_for(500 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
    }
}

/// Three robots whose direction finder is unsure (0.2, below a lone robot's floor of 0.5):
/// alone, each keeps the whistle (its distance fits our field). Together their bearings and
/// distances meet on the next field at (11.9, 1): the team stays in SET, whichever two of
/// them agree first (no two stand in line with the whistle). `gap_ms` later the same robots
/// hear our referee at (2, -3): ours, the team plays.
fn unsure_robots_reject_the_next_field_then_hear_ours(league: League, gap_ms: u64) {
    let mut sim = Sim::new_in(league, 3, |_| {});
    sim.set_state(State::Set);
    let robots = [(1, -2.0, -2.5), (2, 3.0, -1.0), (3, 0.0, 3.0)];
    for (p, x, y) in robots {
        sim.pose(p, x, y, 0.0);
    }
    let hear = |sim: &mut Sim, (tx, ty): (f32, f32)| {
        for (p, x, y) in robots {
            let azimuth = (ty - y).atan2(tx - x).to_degrees();
            sim.whistle_heard(p, azimuth, (tx - x).hypot(ty - y), 0.2);
        }
    };
    hear(&mut sim, (11.9, 1.0));
    sim.run_for(gap_ms * NS_PER_MS);
    assert!(
        sim.all_in(GameState::Set),
        "the next field's whistle moved the team"
    );
    for r in &sim.robots {
        assert_eq!(r.stats.whistles_not_ours, 1, "{:?}", r.stats);
    }
    hear(&mut sim, (2.0, -3.0));
    sim.run_for(500 * NS_PER_MS);
    assert!(sim.all_in(GameState::Playing), "our whistle was lost");
}

in_both_leagues! {
    fn unsure_bearings_still_place_the_whistle_for_the_team(league) {
        unsure_robots_reject_the_next_field_then_hear_ours(league, 2_000);
    }
}

in_both_leagues! {
    fn our_whistle_split_off_after_the_next_fields_counts_within_the_same_second(league) {
        // Ours 300 ms after the next field's, while it still sounds (whistle-inference splits
        // the two): within the consensus window of the rejected agreement. Before the
        // rejection memory was per detection, its robots stayed shut out for the whole window
        // and the team missed our kick-off.
        unsure_robots_reject_the_next_field_then_hear_ours(league, 300);
    }
}

in_both_leagues! {
    fn a_rejected_whistle_gets_no_fresh_chance_from_the_next_pair_of_robots(league) {
        // Robots 1 and 2 place the next field's whistle at (11.9, 1) and their agreement is
        // rejected. Robots 3 and 4 hear it 100 ms later with bare bearings along y = 1: alone
        // those leave 7.5 % of the posterior on our field (ours at `no_wait_model`'s 2 %), with
        // 1 and 2's sightings 0.01 %. The team stays in SET.
        let mut sim = Sim::new_in(league, 4, no_wait_model);
        sim.set_state(State::Set);
        let target = (11.9f32, 1.0f32);
        let robots = [(1, -2.0, -2.5), (2, 3.0, -1.0), (3, -4.0, 1.0), (4, -1.0, 0.8)];
        for (p, x, y) in robots {
            sim.pose(p, x, y, 0.0);
        }
        for (k, (p, x, y)) in robots.into_iter().enumerate() {
            if k == 2 {
                sim.run_for(100 * NS_PER_MS);
            }
            let azimuth = (target.1 - y).atan2(target.0 - x).to_degrees();
            let distance = if k < 2 { (target.0 - x).hypot(target.1 - y) } else { 0.0 };
            sim.whistle_heard(p, azimuth, distance, 0.2);
        }
        sim.run_for(500 * NS_PER_MS);
        assert!(sim.all_in(GameState::Set), "the next pair moved the team");
    }
}

/// Robot 1 hears the next field's whistle at (11.9, 1) from the right direction; robot 2 hears
/// its reflection best (from (-4, 0), behind it on our carpet) and the whistle itself as its
/// first rival direction. Whether the team plays, with `min_ours` 0.02 and these chances of the
/// rivals (the posterior leaves 1.2 % on our carpet with [0.2, 0.1], 3.8 % without rivals).
fn a_reflected_next_field_whistle_moves_the_team(league: League, rival_right: [f32; 2]) -> bool {
    let mut sim = Sim::new_in(league, 2, |c| {
        no_wait_model(c);
        c.field.team_rival_right = rival_right;
    });
    sim.set_state(State::Set);
    let (next, echo) = ((11.9f32, 1.0f32), (-4.0f32, 0.0f32));
    let robots = [(1, 3.0, -1.0), (2, 0.0, 1.0)];
    for (p, x, y) in robots {
        sim.pose(p, x, y, 0.0);
    }
    let toward = |(x, y): (f32, f32), (tx, ty): (f32, f32)| (ty - y).atan2(tx - x).to_degrees();
    for (p, x, y) in robots {
        if p == 1 {
            sim.whistle_with_rivals(p, toward((x, y), next), &[]);
        } else {
            sim.whistle_with_rivals(p, toward((x, y), echo), &[toward((x, y), next)]);
        }
    }
    sim.run_for(500 * NS_PER_MS);
    assert!(
        sim.all_in(GameState::Set) || sim.all_in(GameState::Playing),
        "the team split"
    );
    // The rivals went over the wire: robot 2 announced its rival, robot 1 none.
    for (p, b) in &sim.sent {
        let m = TeamMessage::parse(b).unwrap();
        if let Some(w) = m.whistle {
            let src = w.source.expect("a sighting");
            assert_eq!(
                src.rivals_mrad[0] == refsense_spl::NO_RIVAL,
                *p == 1,
                "{m:?}"
            );
        }
    }
    assert!(
        sim.sent.iter().any(|(p, _)| *p != 1),
        "nobody else announced"
    );
    sim.all_in(GameState::Playing)
}

in_both_leagues! {
    fn the_rival_directions_teammates_send_carry_a_reflected_whistle_off_our_field(league) {
        assert!(
            !a_reflected_next_field_whistle_moves_the_team(league, [0.2, 0.1]),
            "the next field's whistle moved the team"
        );
        // Without the rivals' chances the reflection wins: the team would play.
        assert!(a_reflected_next_field_whistle_moves_the_team(league, [0.0, 0.0]));
    }
}

in_both_leagues! {
    fn without_a_pose_only_an_implausible_distance_rejects_and_status_reports_the_pose(league) {
        let mut sim = Sim::new_in(league, 2, |_| {});
        sim.set_state(State::Set);
        sim.whistle_from(1, 90.0, 40.0);
        sim.whistle_from(2, 90.0, 40.0);
        sim.run_for(500 * NS_PER_MS);
        assert!(sim.all_in(GameState::Set));
        sim.run_for(600 * NS_PER_MS);
        sim.whistle_from(1, 90.0, 8.0);
        sim.whistle_from(2, 90.0, 8.0);
        sim.run_for(500 * NS_PER_MS);
        assert!(
            sim.all_in(GameState::Playing),
            "8 m is within our field's reach"
        );
        // The status packet carries the published pose.
        let mut r = TeamComms::new(config(league));
        let _ = r.process(
            0,
            Input::Pose(RobotPose {
                x_m: 1.25,
                y_m: -2.0,
                theta_rad: 0.5,
                confidence: 0.9,
                fallen: 1,
                ball_age_s: -1.0,
                ..RobotPose::default()
            }),
        );
        let out = r.process(
            NS_PER_MS,
            Input::Control {
                bytes: &ControlPacket::new_game_in(league, 24, 5, 7).encode().unwrap(),
                from: GC,
            },
        );
        let s = StatusPacket::parse(&out.status.unwrap()).unwrap();
        assert_eq!(s.pose, [1250.0, -2000.0, 0.5]);
        assert!(s.fallen);
        assert_eq!(s.ball_age_s, -1.0);
    }
}

// Trust: only our GameController and our teammates (their SPL addresses) move the team.

impl Sim {
    /// Delivers `bytes` on the team port from `from` to every robot.
    fn team_from(&mut self, from: IpAddr, bytes: &[u8]) {
        for i in 0..self.robots.len() {
            let out = self.robots[i].process(self.now, Input::Team { bytes, from });
            self.handle(i, out);
        }
    }

    /// Delivers a control packet from `from` to every robot.
    fn control_from(&mut self, from: IpAddr, packet: &ControlPacket) {
        let bytes = packet.encode().expect("the league's values");
        for i in 0..self.robots.len() {
            let out = self.robots[i].process(
                self.now,
                Input::Control {
                    bytes: &bytes,
                    from,
                },
            );
            self.handle(i, out);
        }
    }

    fn stats_sum(&self, f: impl Fn(&team_comms::Stats) -> u64) -> u64 {
        self.robots.iter().map(|r| f(&r.stats)).sum()
    }
}

/// A ready announcement by `player` sent now (offset 0 from its send time).
fn ready_message(player: u8, counter: u16) -> Vec<u8> {
    TeamMessage {
        player_number: player,
        team_number: TEAM,
        counter,
        time_reference: TimeReference::SendTime,
        whistle: None,
        gesture: Some(GestureAnnouncement {
            offset_ms: 0,
            probability: 0.95,
            kind: GestureKind::Ready,
        }),
        status: None,
    }
    .encode()
    .unwrap()
}

fn whistle_message(player: u8, counter: u16, offset_ms: i32) -> Vec<u8> {
    refsense_tests::team::whistle_message(TEAM, player, counter, offset_ms, 0.95)
        .encode()
        .unwrap()
}

in_both_leagues! {
    fn a_spoofed_game_controller_on_another_host_changes_nothing(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        let before: Vec<_> = (1..=5).map(|p| sim.decision_of(p)).collect();
        let mut fake = sim.gc;
        fake.state = State::Finished;
        fake.teams[0].message_budget = 0;
        for player in &mut fake.teams[0].players {
            player.penalty = Penalty::PlayerPushing;
        }
        for _ in 0..10 {
            sim.control_from(IpAddr::V4(Ipv4Addr::new(10, 0, 0, 66)), &fake);
            sim.run_for(100 * NS_PER_MS);
        }
        let after: Vec<_> = (1..=5).map(|p| sim.decision_of(p)).collect();
        assert_eq!(before, after, "the spoofed packets moved a robot");
        assert_eq!(sim.stats_sum(|s| s.control_foreign_sender), 50);
        // Nobody was penalised by it: a whistle of two robots still moves the team, and the
        // budget is the real GameController's.
        assert!(sim.robots.iter().all(|r| r.budget_left() > Some(0)));
        sim.whistle(2, 0.9);
        sim.whistle(4, 0.9);
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
    }
}

in_both_leagues! {
    fn a_restarted_game_controller_on_a_new_host_is_followed_after_its_silence(league) {
        let mut sim = Sim::new_in(league, 3, |_| {});
        sim.set_state(State::Ready);
        let new_host = IpAddr::V4(Ipv4Addr::new(10, 0, 0, 2));
        let mut packet = sim.gc;
        packet.state = State::Set;
        // While the pinned one still speaks, the new host is refused...
        sim.control_from(new_host, &packet);
        assert!(sim.all_in(GameState::Ready));
        // ...after 5 s of its silence the new host is the GameController.
        sim.now += 5_100 * NS_PER_MS;
        sim.control_from(new_host, &packet);
        assert!(sim.all_in(GameState::Set));
    }
}

#[test]
fn a_teammate_number_from_a_foreign_address_moves_nobody() {
    let mut sim = Sim::new(5, |_| {});
    sim.set_state(State::Standby);
    for c in 0..20 {
        // Player 5 (the first mover) and player 2, sent from a laptop on the network.
        sim.team_from(
            IpAddr::V4(Ipv4Addr::new(10, 0, TEAM, 99)),
            &ready_message(5, c),
        );
        sim.team_from(IpAddr::V4(Ipv4Addr::new(10, 0, 0, 5)), &ready_message(2, c));
    }
    sim.run_for(4 * S);
    assert!(
        sim.all_in(GameState::Standby),
        "a fake address moved a robot"
    );
    // Players 5 and 2 take their own number for an echo; the other four robots drop each.
    assert_eq!(sim.stats_sum(|s| s.team_wrong_address), 4 * 40);
    // The real player 2, from its own address, does.
    sim.team_from(robot_ip(2), &ready_message(2, 1));
    sim.run_for(100 * NS_PER_MS);
    assert_eq!(sim.state_of(5), GameState::Ready);
}

in_both_leagues! {
    fn a_replayed_message_is_dropped(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        let m = whistle_message(3, 7, 0);
        sim.team_from(robot_ip(3), &m);
        sim.team_from(robot_ip(3), &m);
        sim.team_from(robot_ip(3), &m);
        sim.run_for(300 * NS_PER_MS);
        // Player 3 itself drops its own echo; the other four each drop two replays.
        assert_eq!(sim.stats_sum(|s| s.team_replayed), 8);
        assert!(
            sim.all_in(GameState::Set),
            "one robot's whistle, replayed, is still one"
        );
    }
}

in_both_leagues! {
    fn signals_of_a_penalised_player_count_for_nothing(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.penalise(3, Penalty::PlayerPushing);
        sim.penalise(4, Penalty::PlayerPushing);
        sim.set_state(State::Set);
        for (p, c) in [(3, 1), (4, 1), (3, 2), (4, 2)] {
            sim.team_from(robot_ip(p), &whistle_message(p, c, -100));
        }
        sim.run_for(300 * NS_PER_MS);
        assert!(
            sim.all_in(GameState::Set),
            "penalised robots moved the team"
        );
        assert!(sim.stats_sum(|s| s.team_inactive_sender) >= 12);
    }
}

in_both_leagues! {
    fn a_message_from_the_future_is_dropped(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        for (p, c) in [(2, 1), (3, 1)] {
            sim.team_from(robot_ip(p), &whistle_message(p, c, 60_000));
        }
        sim.run_for(300 * NS_PER_MS);
        assert!(sim.all_in(GameState::Set));
        assert_eq!(sim.stats_sum(|s| s.team_future), 8);
    }
}

in_both_leagues! {
    fn a_flood_of_fake_teammates_leaves_the_budget_and_our_announcements_intact(league) {
        let mut sim = Sim::new_in(league, 5, |_| {});
        sim.set_state(State::Set);
        let budget_before = sim.robots[0].budget_left();
        // Thousands of valid-looking messages: from foreign addresses, and from the teammates'
        // own addresses but replayed.
        let replay = whistle_message(2, 1, -20_000);
        for c in 0..2_000u16 {
            sim.team_from(
                IpAddr::V4(Ipv4Addr::new(10, 0, TEAM, 200)),
                &whistle_message(3, c, 0),
            );
            sim.team_from(robot_ip(2), &replay);
        }
        assert_eq!(
            sim.robots[0].budget_left(),
            budget_before,
            "the flood spent our budget"
        );
        let sent_before = sim.sent.len();
        sim.whistle(1, 0.9);
        sim.whistle(4, 0.9);
        sim.run_for(400 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
        assert!(
            sim.sent[sent_before..].iter().any(|(p, _)| *p == 1),
            "player 1's announcement was refused"
        );
    }
}

// HSL 2026: what the league changes (team-comms `league.rs`).

#[test]
fn hsl_a_whistle_in_playing_is_not_a_goal_the_team_acts_on() {
    // The HSL GameController sends a goal at once; a whistle in PLAYING is as often a stoppage.
    let mut sim = Sim::new_in(League::Hsl2026, 5, |_| {});
    sim.set_state(State::Playing);
    sim.whistle(5, 0.9);
    sim.whistle(4, 0.9);
    sim.run_for(2 * S);
    assert!(sim.all_in(GameState::Playing));
    assert!(sim.sent.is_empty(), "nothing worth announcing");
    assert_eq!(sim.stats_sum(|s| s.signals_ignored), 2);
}

#[test]
fn hsl_has_no_ready_gesture_and_a_kick_in_gesture_never_overrules_the_shown_kicking_team() {
    let mut sim = Sim::new_in(League::Hsl2026, 3, |c| {
        c.heading_rad = core::f32::consts::FRAC_PI_2
    });
    // INITIAL -> READY directly: the GameController sends READY at once.
    sim.set_state(State::Initial);
    sim.gesture(1, Gesture::Ready, 0.99);
    sim.run_for(4 * S);
    assert!(sim.all_in(GameState::Initial));
    // A throw-in for the opponent, shown at once and with play stopped.
    sim.set_state(State::Playing);
    sim.gc.set_play = SetPlay::ThrowIn;
    sim.gc.kicking_team = OPPONENT;
    sim.gc.variant = refsense_spl::Variant::Hsl2026 {
        division: refsense_spl::Division::Small,
        stopped: true,
    };
    sim.run_for(600 * NS_PER_MS);
    // "Right" at heading +90 degrees means our team kicks (see the SPL kick-in test).
    sim.gesture(2, Gesture::KickInRight, 0.95);
    sim.run_for(600 * NS_PER_MS);
    for p in 1..=3 {
        let d = sim.decision_of(p);
        assert_eq!(d.kicking_team, OPPONENT, "player {p}");
        assert_eq!(d.set_play, SetPlay::ThrowIn.code());
        assert_eq!(d.stopped, 1, "play is stopped");
        assert_eq!(source(&d), DecisionSource::GameController);
    }
    assert!(sim.sent.is_empty(), "no gesture announced");
    assert_eq!(sim.stats_sum(|s| s.signals_ignored), 2);
    // Play resumes: the decision says so.
    sim.gc.variant = refsense_spl::Variant::Hsl2026 {
        division: refsense_spl::Division::Small,
        stopped: false,
    };
    sim.run_for(600 * NS_PER_MS);
    assert_eq!(sim.decision_of(1).stopped, 0);
}

#[test]
fn each_profile_refuses_the_other_leagues_control_packets() {
    for (mine, other) in [
        (League::Spl2025, League::Hsl2026),
        (League::Hsl2026, League::Spl2025),
    ] {
        let mut r = TeamComms::new(config(mine));
        let out = r.process(
            0,
            Input::Control {
                bytes: &ControlPacket::new_game_in(other, 24, 5, 7)
                    .encode()
                    .unwrap(),
                from: GC,
            },
        );
        assert!(out.decision.is_none() && out.status.is_none(), "{mine}");
        assert_eq!(r.stats.control_invalid, 1, "{mine}");
        assert_eq!(r.budget_left(), None, "{mine}");
        let out = r.process(
            NS_PER_MS,
            Input::Control {
                bytes: &ControlPacket::new_game_in(mine, 24, 5, 7).encode().unwrap(),
                from: GC,
            },
        );
        assert!(out.decision.is_some(), "{mine}");
        assert_eq!(r.budget_left(), Some(mine.message_budget()), "{mine}");
    }
}

in_both_leagues! {
    fn announcements_relay_the_teammates_bearings_only_where_the_message_has_the_room(league) {
        let mut sim = Sim::new_in(league, 3, |_| {});
        sim.set_state(State::Set);
        sim.pose(1, -2.0, 0.0, 0.0);
        sim.pose(2, 2.0, 0.0, 0.0);
        // Our referee at (1, 3.2) on the side line.
        let toward = |x: f32, y: f32| (3.2f32 - y).atan2(1.0 - x).to_degrees();
        sim.whistle_from(1, toward(-2.0, 0.0), 0.0);
        sim.whistle_from(2, toward(2.0, 0.0), 0.0);
        sim.run_for(500 * NS_PER_MS);
        assert!(sim.all_in(GameState::Playing));
        let relayed: Vec<(u8, Vec<u8>)> = sim
            .sent
            .iter()
            .filter_map(|(p, b)| {
                let m = TeamMessage::parse(b).unwrap();
                let w = m.whistle?;
                (!w.relayed.is_empty())
                    .then(|| (*p, w.relayed.iter().map(|r| r.player).collect()))
            })
            .collect();
        match league {
            League::Spl2025 => {
                assert!(relayed.is_empty(), "SPL messages have no room: {relayed:?}");
                assert!(sim.sent.iter().all(|(_, b)| b.len() <= 44));
            }
            League::Hsl2026 => {
                // The repeat copies carry the other robot's bearing (never the sender's own).
                assert!(relayed.contains(&(1, vec![2])), "{relayed:?}");
                assert!(relayed.contains(&(2, vec![1])), "{relayed:?}");
            }
        }
    }
}

#[test]
fn hsl_a_relayed_bearing_puts_a_next_field_whistle_off_our_field_for_a_robot_that_lost_its_message()
{
    use refsense_spl::field::Sighting;
    use refsense_spl::{RelayedSighting, WhistleSource};
    // Robot 3 hears the whistle without a direction and gets robot 2's announcement, but lost
    // robot 1's. The whistle is at (0, 9), two fields over: robot 2's bearing alone stays on
    // our field; with robot 1's bearing, relayed by robot 2, the two cross off it.
    let sighting_from = |x: f32, y: f32| Sighting {
        x_m: x,
        y_m: y,
        bearing_rad: (9.0f32 - y).atan2(0.0 - x),
        distance_m: None,
        direction_confidence: 0.8,
        rivals: [None; 2],
    };
    let run = |relay: bool| {
        let c = Config {
            player_number: 3,
            players_per_team: 3,
            ..config(League::Hsl2026)
        };
        let mut r = TeamComms::new(c);
        let mut gc = ControlPacket::new_game_in(League::Hsl2026, TEAM, OPPONENT, 3);
        gc.state = State::Set;
        let bytes = gc.encode().unwrap();
        let mut now = 1_000 * S;
        r.process(
            now,
            Input::Control {
                bytes: &bytes,
                from: GC,
            },
        );
        // Whistles from before SET showed are stale: this one comes a second later.
        now += S;
        r.process(
            now,
            Input::Whistle(WhistleEvent {
                start_ns: now - 200 * NS_PER_MS,
                end_ns: now,
                confidence: 0.9,
                channel_mask: 0b1111,
                channels_used: 4,
                ..WhistleEvent::default()
            }),
        );
        let mut m = refsense_tests::team::whistle_message(TEAM, 2, 1, -200, 0.9);
        let w = m.whistle.as_mut().unwrap();
        w.source = Some(WhistleSource::from_sighting(&sighting_from(2.0, 0.0)));
        if relay {
            w.relayed.push(RelayedSighting {
                player: 1,
                source: WhistleSource::from_sighting(&sighting_from(-2.0, 0.0)),
            });
        }
        r.process(
            now + NS_PER_MS,
            Input::Team {
                bytes: &m.encode().unwrap(),
                from: robot_ip(2),
            },
        );
        for t in 0..50 {
            r.process(now + 2 * NS_PER_MS + t * 10 * NS_PER_MS, Input::Tick);
        }
        (
            GameState::from_code(r.decision().state).unwrap(),
            r.stats.whistles_not_ours,
        )
    };
    assert_eq!(
        run(false),
        (GameState::Playing, 0),
        "one bearing alone is ours"
    );
    assert_eq!(
        run(true),
        (GameState::Set, 1),
        "the relayed bearing rejects it"
    );
}

/// The team model of 2026-12-24 (early) that some tests' numbers were measured with: ours from
/// 2 % on our carpet, at once (no waiting), bearings as good far as near.
fn no_wait_model(c: &mut Config) {
    c.field.team_min_ours = 0.02;
    c.field.team_sure_ours = 0.02;
    c.field.team_hold_ms = 0;
    c.field.team_bearing_range_m = f32::INFINITY;
}

/// The team model the hold tests pin (the mechanism, not the tuned defaults): unsure between
/// 2 % and 50 % on our carpet, 500 ms hold.
fn hold_model(c: &mut Config) {
    c.field.team_min_ours = 0.02;
    c.field.team_sure_ours = 0.5;
    c.field.team_hold_ms = 500;
    c.field.team_bearing_range_m = f32::INFINITY;
    c.field.team_rival_right = [0.2, 0.1];
}

/// Robots 1, 2 and 4 stand near the line y = 1 toward the next field's whistle at (11.9, 1) and
/// hear it from the right direction, unsure (confidence 0.2, no distance): their bearings
/// barely cross, and the posterior leaves between 2 % and 50 % on our carpet. Robot 3 (when
/// the team has four) hears it 100 ms later from `late`; its sighting puts the whistle off our
/// field (`late_rejects`) or leaves the team unsure. Returns the team's state 450 ms and 700 ms
/// after the whistle began, and the players that announced a whistle.
fn unsure_robots_then_a_later_look(
    league: League,
    players: u8,
    late: (f32, f32),
    late_rejects: bool,
) -> (GameState, GameState, std::collections::BTreeSet<u8>) {
    let mut sim = Sim::new_in(league, players, hold_model);
    sim.set_state(State::Set);
    let target = (11.9f32, 1.0f32);
    let robots = [
        (1u8, -4.0f32, 1.0f32),
        (2, -1.0, 0.8),
        (4, -2.5, 1.3),
        (3, late.0, late.1),
    ];
    let first = if players >= 4 { 3 } else { 2 };
    // The premise, with the same model: unsure with the first sightings; with 3's not ours,
    // or still unsure.
    let mut c = config(league);
    hold_model(&mut c);
    let sources = team_comms::whistle_source::WhistleSources::new(c.field);
    let gate = sources.gate();
    let (min, sure) = (
        f64::from(gate.team.min_ours),
        f64::from(gate.team.sure_ours),
    );
    let sightings: Vec<_> = robots
        .iter()
        .map(|&(_, x, y)| {
            let b = (target.1 - y).atan2(target.0 - x);
            gate.sighting((x, y, 0.0), Some(b), [], 0.2, None).unwrap()
        })
        .collect();
    let unsure = gate.ours_probability(&sightings[..first]).unwrap();
    let all = gate.ours_probability(&sightings).unwrap();
    assert!((min..sure).contains(&unsure), "first sightings: {unsure}");
    assert_eq!(all < min, late_rejects, "with robot 3's: {all}");
    assert!(all < sure, "with robot 3's: {all}");

    for &(p, x, y) in robots.iter().filter(|r| r.0 <= players) {
        sim.pose(p, x, y, 0.0);
    }
    // `whistle_heard` reports a whistle that began 200 ms ago.
    for &(p, x, y) in &robots[..first] {
        sim.whistle_heard(p, (target.1 - y).atan2(target.0 - x).to_degrees(), 0.0, 0.2);
    }
    sim.run_for(100 * NS_PER_MS);
    if players >= 4 {
        let (_, x, y) = robots[3];
        sim.whistle_heard(3, (target.1 - y).atan2(target.0 - x).to_degrees(), 0.0, 0.2);
    }
    sim.run_for(150 * NS_PER_MS);
    let during = sim.state_of(1);
    sim.run_for(250 * NS_PER_MS);
    let senders = sim
        .sent
        .iter()
        .filter(|(_, b)| TeamMessage::parse(b).unwrap().whistle.is_some())
        .map(|(p, _)| *p)
        .collect();
    // Robot 1 held the agreement once (however many looks it took).
    assert_eq!(
        sim.robots[0].stats.whistles_held, 1,
        "{:?}",
        sim.robots[0].stats
    );
    (during, sim.state_of(1), senders)
}

in_both_leagues! {
    fn an_unsure_team_waits_and_a_later_robots_sighting_rejects_the_next_fields_whistle(league) {
        // Without the hold (sure = min) the first three's 2-50 % would have moved the team at
        // once.
        let (during, after, _) = unsure_robots_then_a_later_look(league, 4, (3.0, -3.0), true);
        assert_eq!(during, GameState::Set);
        assert_eq!(after, GameState::Set, "the next field's whistle moved the team");
    }
}

in_both_leagues! {
    fn while_the_team_is_unsure_every_robot_that_hears_the_whistle_announces_it(league) {
        // Robot 3, on the same line, leaves the team unsure. Three robots had announced, which
        // is enough for an agreement: without the doubt its announcement would be dropped.
        let (_, after, senders) = unsure_robots_then_a_later_look(league, 4, (-5.5, 0.9), false);
        assert!(senders.contains(&3), "robot 3 did not announce: {senders:?}");
        assert_eq!(after, GameState::Playing, "nothing said it was not ours");
    }
}

in_both_leagues! {
    fn an_unsure_team_that_hears_nothing_more_acts_when_its_hold_ends(league) {
        // Two robots only: nobody else can look. In SET while the hold runs (450 ms after the
        // whistle began, hold 500 ms), PLAYING after it.
        let (during, after, _) = unsure_robots_then_a_later_look(league, 2, (3.0, -3.0), true);
        assert_eq!(during, GameState::Set, "the team did not wait");
        assert_eq!(after, GameState::Playing, "the team never acted");
    }
}
