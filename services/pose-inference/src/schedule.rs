//! When to look for the referee. A gesture frame costs ~500 M instructions on the NAO's Atom
//! (~263 ms of one of its four cores, docs/nao.md), and the referee signals only at known
//! moments of a game (docs/spl-protocol.md):
//! - the ready signal (both hands over the head, held 2 s) in STANDBY;
//! - a free kick's team (one arm horizontal, held ~5 s) while a set play runs whose kicking
//!   team the GameController hides (255).
//!
//! [`Watch::Signals`] runs MoveNet only then, from team-comms' decision (`team/decision`), and
//! looks at every frame until a decision has arrived (a robot without team-comms still sees
//! the referee). [`Watch::Always`] looks at every frame. A rate cap paces the frames looked at
//! either way; the 4-frame rule needs the frames closer together than its maximum gap, which
//! [`ScheduleConfig::check`] enforces.

use refsense_msgs::{GameState, GameStateDecision, KICKING_TEAM_UNKNOWN};

/// Which frames are worth a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watch {
    /// Every frame (up to the rate cap).
    Always,
    /// Only while the referee may be signalling, by team-comms' decision.
    Signals,
}

impl std::str::FromStr for Watch {
    type Err = String;
    fn from_str(s: &str) -> Result<Watch, String> {
        match s {
            "always" => Ok(Watch::Always),
            "signals" => Ok(Watch::Signals),
            other => Err(format!(
                "`{other}`: expected `always` or `signals` (STANDBY and set plays with the \
                 kicking team hidden)"
            )),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleConfig {
    pub watch: Watch,
    /// Frames looked at per second at most; 0 = every frame that arrives.
    pub rate_hz: f64,
}

impl Default for ScheduleConfig {
    fn default() -> ScheduleConfig {
        ScheduleConfig {
            watch: Watch::Always,
            rate_hz: 0.0,
        }
    }
}

impl ScheduleConfig {
    /// The rate must be a number >= 0, and frames at that rate must come closer together than
    /// the 4-frame rule's maximum gap, or no gesture could ever be confirmed.
    pub fn check(&self, max_gap_ms: u64) -> Result<(), String> {
        if !(self.rate_hz.is_finite() && self.rate_hz >= 0.0) {
            return Err(format!(
                "--rate-hz {}: expected a number >= 0 (0 = every frame)",
                self.rate_hz
            ));
        }
        if self.rate_hz > 0.0 && 1_000.0 / self.rate_hz >= max_gap_ms as f64 {
            return Err(format!(
                "--rate-hz {} puts {:.0} ms between frames, not below --max-gap-ms {max_gap_ms}: \
                 the 4-frame rule could never confirm a gesture",
                self.rate_hz,
                1_000.0 / self.rate_hz
            ));
        }
        Ok(())
    }

    fn period_ns(&self) -> u64 {
        if self.rate_hz > 0.0 {
            (1e9 / self.rate_hz) as u64
        } else {
            0
        }
    }
}

/// What to do with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Look,
    /// No gesture is expected now.
    NotWatching,
    /// Too soon after the last frame looked at.
    Paced,
}

#[derive(Debug, Clone)]
pub struct Schedule {
    config: ScheduleConfig,
    decision: Option<GameStateDecision>,
    last_look_ns: Option<u64>,
}

impl Schedule {
    pub fn new(config: ScheduleConfig) -> Schedule {
        Schedule {
            config,
            decision: None,
            last_look_ns: None,
        }
    }

    /// The team's newest decision.
    pub fn decision(&mut self, decision: GameStateDecision) {
        self.decision = Some(decision);
    }

    /// Why frames are looked at now; `None` when no referee signal is expected.
    pub fn watching(&self) -> Option<&'static str> {
        if self.config.watch == Watch::Always {
            return Some("always");
        }
        let Some(d) = self.decision else {
            return Some("no team decision yet");
        };
        if d.state == GameState::Standby.code() {
            Some("STANDBY: the ready signal")
        } else if d.set_play != 0 && d.kicking_team == KICKING_TEAM_UNKNOWN {
            Some("a set play with the kicking team hidden")
        } else {
            None
        }
    }

    /// The frame captured at `capture_ns`: look at it (and count it as looked at), or not.
    pub fn verdict(&mut self, capture_ns: u64) -> Verdict {
        if self.watching().is_none() {
            return Verdict::NotWatching;
        }
        let period = self.config.period_ns();
        // A tenth of the period early still counts: at 30 fps and 5 Hz every sixth frame,
        // not every seventh because one arrives a few microseconds short of 200 ms.
        let soon = self
            .last_look_ns
            .is_some_and(|last| capture_ns >= last && capture_ns - last + period / 10 < period);
        if soon {
            return Verdict::Paced;
        }
        self.last_look_ns = Some(capture_ns);
        Verdict::Look
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use refsense_msgs::NS_PER_MS;

    fn decision(state: GameState, set_play: u8, kicking_team: u8) -> GameStateDecision {
        GameStateDecision {
            state: state.code(),
            gc_state: state.code(),
            set_play,
            kicking_team,
            ..GameStateDecision::default()
        }
    }

    fn signals(rate_hz: f64) -> Schedule {
        Schedule::new(ScheduleConfig {
            watch: Watch::Signals,
            rate_hz,
        })
    }

    #[test]
    fn signals_are_watched_in_standby_and_in_set_plays_with_the_team_hidden_only() {
        let mut s = signals(0.0);
        assert!(s.watching().is_some(), "before any decision");
        for &state in GameState::ALL {
            for (set_play, team) in [
                (0, 5),
                (0, KICKING_TEAM_UNKNOWN),
                (4, 5),
                (4, KICKING_TEAM_UNKNOWN),
                (7, KICKING_TEAM_UNKNOWN),
            ] {
                s.decision(decision(state, set_play, team));
                let want =
                    state == GameState::Standby || (set_play != 0 && team == KICKING_TEAM_UNKNOWN);
                assert_eq!(
                    s.watching().is_some(),
                    want,
                    "{state:?} set play {set_play} team {team}"
                );
                let v = s.verdict(0);
                assert_eq!(v == Verdict::Look, want, "{v:?}");
            }
        }
    }

    #[test]
    fn always_watches_whatever_the_game_does() {
        let mut s = Schedule::new(ScheduleConfig::default());
        s.decision(decision(GameState::Playing, 0, 5));
        assert_eq!(s.verdict(0), Verdict::Look);
        assert_eq!(s.verdict(1), Verdict::Look, "no rate cap by default");
    }

    #[test]
    fn the_rate_cap_looks_at_every_sixth_frame_of_30_fps_at_5_hz() {
        let mut s = signals(5.0);
        let looked: Vec<u64> = (0..60u64)
            .map(|k| k * 1_000 * NS_PER_MS / 30)
            .filter(|&t| s.verdict(t) == Verdict::Look)
            .collect();
        assert_eq!(looked.len(), 10, "{looked:?}");
        assert!(
            looked
                .windows(2)
                .all(|w| w[1] - w[0] == 200 * NS_PER_MS || w[1] - w[0] == 200 * NS_PER_MS - 1)
        );
    }

    #[test]
    fn a_clock_going_back_does_not_stop_the_looking() {
        let mut s = signals(5.0);
        assert_eq!(s.verdict(1_000 * NS_PER_MS), Verdict::Look);
        assert_eq!(
            s.verdict(10 * NS_PER_MS),
            Verdict::Look,
            "a restarted capture clock"
        );
    }

    #[test]
    fn a_rate_too_low_for_the_rule_or_not_a_number_is_refused_by_name() {
        let cfg = |rate_hz| ScheduleConfig {
            watch: Watch::Signals,
            rate_hz,
        };
        assert!(cfg(5.0).check(400).is_ok());
        assert!(cfg(0.0).check(400).is_ok());
        let e = cfg(2.5).check(400).unwrap_err();
        assert!(
            e.contains("--rate-hz 2.5") && e.contains("400 ms") && e.contains("--max-gap-ms"),
            "{e}"
        );
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            assert!(
                cfg(bad)
                    .check(400)
                    .unwrap_err()
                    .contains("expected a number")
            );
        }
        let e = "sometimes".parse::<Watch>().unwrap_err();
        assert!(
            e.contains("`sometimes`") && e.contains("always") && e.contains("signals"),
            "{e}"
        );
    }
}
