//! The game-state decision published to the robot's behaviour: the GameController's state, or
//! a referee signal the team acts on before the GameController shows it (an override), until
//! the GameController confirms it, moves on, or the signal is rolled back.

use refsense_msgs::{DecisionSource, GameStateDecision};
use refsense_spl::{KICKING_TEAM_NONE, SetPlay, State};

use crate::consensus::bit;
use crate::gc::GcView;
use crate::time::ms;

/// A referee signal the team acts on before the GameController shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Override {
    KickOffWhistle,
    GoalWhistle,
    ReadyGesture,
    KickInGesture,
}

/// One decision, as the service keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub state: State,
    pub source: DecisionSource,
    pub since_ns: u64,
    /// When the GameController should show the signal (0: not expected, e.g. a kick-in).
    pub expected_gc_ns: u64,
    pub confidence: f32,
    pub set_play: SetPlay,
    pub kicking_team: u8,
    pub supporters: u32,
}

// `stopped` is not part of a decision: it is the GameController's, published as it is now
// (a referee signal never says play stopped or resumed).

impl Decision {
    /// The GameController's own view as a decision.
    pub fn following(gc: &GcView, now_ns: u64, source: DecisionSource) -> Decision {
        Decision {
            state: gc.state,
            source,
            since_ns: if source == DecisionSource::GameController {
                gc.state_since_ns
            } else {
                now_ns
            },
            expected_gc_ns: 0,
            confidence: 1.0,
            set_play: gc.set_play,
            kicking_team: gc.kicking_team,
            supporters: 0,
        }
    }

    pub fn payload(&self, gc: Option<&GcView>) -> GameStateDecision {
        GameStateDecision {
            since_ns: self.since_ns,
            expected_gc_confirmation_ns: self.expected_gc_ns,
            confidence: self.confidence,
            state: self.state.code(),
            gc_state: gc.map_or(State::Initial, |g| g.state).code(),
            set_play: self.set_play.code(),
            kicking_team: self.kicking_team,
            source: self.source as u8,
            stopped: u8::from(gc.is_some_and(|g| g.stopped)),
            _reserved: [0; 2],
            supporters_mask: self.supporters,
        }
    }
}

/// Whose signal a decision rests on: ours when this robot (`me`) is among the supporters.
pub fn source_of(supporters: u32, me: u8) -> DecisionSource {
    if supporters & bit(me) != 0 {
        DecisionSource::OwnSignal
    } else {
        DecisionSource::Teammates
    }
}

/// The current decision, the override it rests on, and what was last published.
#[derive(Debug)]
pub struct Decider {
    current: Decision,
    override_: Option<Override>,
    published: Option<GameStateDecision>,
}

impl Default for Decider {
    fn default() -> Self {
        Decider {
            current: Decision {
                state: State::Initial,
                source: DecisionSource::GameController,
                since_ns: 0,
                expected_gc_ns: 0,
                confidence: 0.0,
                set_play: SetPlay::None,
                kicking_team: KICKING_TEAM_NONE,
                supporters: 0,
            },
            override_: None,
            published: None,
        }
    }
}

impl Decider {
    pub fn current(&self) -> &Decision {
        &self.current
    }

    pub fn overridden(&self) -> Option<Override> {
        self.override_
    }

    pub fn is_overridden(&self) -> bool {
        self.override_.is_some()
    }

    /// Act on a referee signal.
    pub fn take_override(&mut self, kind: Override, decision: Decision) {
        self.override_ = Some(kind);
        self.current = decision;
    }

    /// Back to the GameController's view (the override, if any, is dropped).
    pub fn follow(&mut self, gc: Option<GcView>, now_ns: u64, source: DecisionSource) {
        self.override_ = None;
        if let Some(gc) = gc {
            self.current = Decision::following(&gc, now_ns, source);
        }
    }

    /// Whether a whistle or ready override waited longer than its expected GameController
    /// confirmation plus `grace_ms`.
    pub fn confirmation_overdue(&self, now_ns: u64, grace_ms: u64) -> bool {
        matches!(
            self.override_,
            Some(Override::KickOffWhistle | Override::GoalWhistle | Override::ReadyGesture)
        ) && self.current.expected_gc_ns > 0
            && now_ns > self.current.expected_gc_ns + ms(grace_ms)
    }

    /// The decision to publish, when it differs from the last one published (nothing before the
    /// first control packet).
    pub fn changed(&mut self, gc: Option<GcView>) -> Option<GameStateDecision> {
        let gc = gc?;
        let payload = self.current.payload(Some(&gc));
        (self.published != Some(payload)).then(|| {
            self.published = Some(payload);
            payload
        })
    }
}
