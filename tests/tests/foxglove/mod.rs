//! What the Foxglove tests (`foxglove_record.rs`, `foxglove_live.rs`) share: the test's own
//! event and decision publishers, and the test input.

// Each test file uses a part of it.
#![allow(dead_code)]

use std::path::Path;

use refsense_msgs::{GameStateDecision, GestureEvent, Header, Stage, WhistleEvent, monotonic_ns};
use refsense_transport::{Publisher, Transport};

/// Stands in for whistle-inference / pose-inference / team-comms where a test needs an event
/// or a decision without the model or the network behind it.
pub struct Events {
    pub whistles: Publisher<WhistleEvent>,
    pub gestures: Publisher<GestureEvent>,
    pub decisions: Publisher<GameStateDecision>,
}

impl Events {
    pub fn new(transport: &Transport) -> Events {
        Events {
            whistles: transport.publisher().unwrap(),
            gestures: transport.publisher().unwrap(),
            decisions: transport.publisher().unwrap(),
        }
    }

    pub fn whistle(&mut self) {
        let now = monotonic_ns();
        self.whistles
            .publish(
                Header::captured(now, 0),
                Stage::WhistleInference,
                now,
                |e| {
                    *e = WhistleEvent {
                        start_ns: now.saturating_sub(500_000_000),
                        end_ns: now,
                        confidence: 0.9,
                        channel_mask: 0b1111,
                        channels_used: 4,
                        peak_frequency_hz: 3150.0,
                        ..WhistleEvent::default()
                    }
                },
            )
            .unwrap();
    }

    pub fn gesture(&mut self) {
        let now = monotonic_ns();
        self.gestures
            .publish(Header::captured(now, 0), Stage::PoseInference, now, |g| {
                *g = GestureEvent {
                    first_frame_ns: now.saturating_sub(1_000_000_000),
                    last_frame_ns: now,
                    frames: 12,
                    probability: 0.8,
                    gesture: refsense_msgs::Gesture::KickInLeft as u8,
                    ..GestureEvent::default()
                }
            })
            .unwrap();
    }

    /// A decision for `state` (a `GameState` code).
    pub fn decision(&mut self, state: u8) {
        let now = monotonic_ns();
        self.decisions
            .publish(Header::captured(now, 0), Stage::TeamComms, now, |d| {
                *d = GameStateDecision {
                    since_ns: now,
                    confidence: 0.95,
                    state,
                    gc_state: 0,
                    source: refsense_msgs::DecisionSource::OwnSignal as u8,
                    kicking_team: 255,
                    ..GameStateDecision::default()
                }
            })
            .unwrap();
    }
}

/// Real frames of a person: `copies` of each of three test images.
pub fn images(dir: &Path, copies: usize) {
    refsense_tests::pipeline::write_images(dir, copies);
}
