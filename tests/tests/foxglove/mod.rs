//! What the Foxglove tests (`foxglove_record.rs`, `foxglove_live.rs`) share: starting a service
//! once it is ready, the test's own event and decision publishers, and the test input.

// Each test file uses a part of it.
#![allow(dead_code)]

use std::io::{BufRead as _, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use refsense_msgs::{GameStateDecision, GestureEvent, Header, Stage, WhistleEvent, monotonic_ns};
use refsense_tests::{Proc, bin, wait_for};
use refsense_transport::{Publisher, Transport};

/// Starts a service and returns once it logged `ready_log` (if any) and then sleeps in its wait
/// set (state S in /proc, 10 polls in a row), so it misses no early sample.
pub fn start_ready(name: &str, args: &[&str], ready_log: Option<&'static str>) -> Proc {
    let mut cmd = Command::new(bin(name));
    cmd.args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut p = Proc::spawn(name, cmd);
    let stderr = p.child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("{line}");
            if ready_log.is_some_and(|r| line.contains(r)) {
                let _ = tx.send(());
            }
        }
    });
    let pid = p.pid();
    if ready_log.is_some() {
        rx.recv_timeout(Duration::from_secs(120))
            .unwrap_or_else(|_| panic!("{name} did not log {ready_log:?}"));
    }
    let mut sleeping = 0;
    wait_for(Duration::from_secs(60), || {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let state = stat
            .rsplit(')')
            .next()
            .and_then(|r| r.split_whitespace().next());
        sleeping = if state == Some("S") { sleeping + 1 } else { 0 };
        std::thread::sleep(Duration::from_millis(20));
        (sleeping >= 10).then_some(())
    })
    .unwrap_or_else(|| panic!("{name} never went idle"));
    p
}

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
