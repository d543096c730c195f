//! `refsense-client`: the robot software's side of refsense, for a team's own framework.
//!
//! It takes what refsense tells the robot — the latest game-state decision
//! (`team/decision`), whistle events and gesture events, each with its capture time and
//! latency — and publishes what refsense needs from the robot: its field pose, whether it has
//! fallen and the ball (`robot/pose`), which team-comms uses for the status packets, the
//! kick-in side and the whistle's bearing on the field.
//!
//! Everything goes through refsense's iceoryx2 shared memory (zero-copy: a sample is read in
//! place and only the small event struct is copied out); this crate hides iceoryx2. It installs
//! no signal handler, starts no thread and never blocks unless [`Client::wait`] is called.
//!
//! - Rust frameworks use [`Client`] directly.
//! - C and C++ frameworks link `librefsense_client.so` (or `.a`) against
//!   `include/refsense_client.h`, the same API as C functions ([`ffi`]).
//!
//! Waiting: [`Client::wakeup_fd`] is one descriptor that becomes readable when any of the three
//! topics has something new (an epoll set over their listeners), for the framework's own event
//! loop; or [`Client::wait`] blocks on it with a timeout. After a wake-up, poll each topic until
//! it returns `None`.
//!
//! ```no_run
//! use refsense_client::{Client, RobotPose};
//! let mut client = Client::connect("behaviour")?;
//! loop {
//!     client.wait(Some(std::time::Duration::from_millis(100)))?;
//!     while let Some(w) = client.poll_whistle() {
//!         println!("whistle {:.2}, {} ms after capture", w.value.confidence, w.latency_ns() / 1_000_000);
//!     }
//!     if let Some(d) = client.poll_decision() {
//!         println!("act on {}", d.value.state_name());
//!     }
//!     client.publish_pose(&RobotPose { x_m: -1.0, confidence: 0.9, ..RobotPose::default() })?;
//! }
//! # Ok::<(), refsense_client::ClientError>(())
//! ```
//!
//! Use one [`Client`] from one thread at a time; a framework with several threads that need
//! refsense gives each its own client.

use std::os::fd::{AsFd, AsRawFd as _, BorrowedFd, FromRawFd as _, OwnedFd};
use std::time::Duration;

pub use refsense_msgs::{
    DecisionSource, GameState, GameStateDecision, Gesture, GestureEvent, Header, RobotPose,
    WhistleEvent, monotonic_ns,
};
use refsense_msgs::{Stage, Topic};
use refsense_transport::{Publisher, Subscriber, Transport, TransportError};

pub mod ffi;

/// Why a [`Client`] call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("refsense transport: {0}")]
    Transport(#[from] TransportError),
    #[error("refsense-client: {op}: {source}")]
    Os {
        op: &'static str,
        source: std::io::Error,
    },
    /// A pose field that refsense cannot use; nothing was published.
    #[error(
        "refsense-client: robot pose field `{field}` is {value}, expected {expected}; pose not published"
    )]
    InvalidPose {
        field: &'static str,
        value: f32,
        expected: &'static str,
    },
}

/// A received value with the pipeline's timing: when its oldest input was captured, when the
/// last stage published it and when this client took it (all CLOCK_MONOTONIC ns, the clock of
/// [`monotonic_ns`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    pub value: T,
    /// The publisher's sequence number (a gap is a lost sample).
    pub seq: u64,
    pub capture_ns: u64,
    pub published_ns: u64,
    pub received_ns: u64,
}

impl<T> Stamped<T> {
    /// Capture to this client: everything the pipeline added, the transport included.
    pub fn latency_ns(&self) -> u64 {
        self.received_ns.saturating_sub(self.capture_ns)
    }

    /// The last stage's publish to this client: the hop into the robot's software.
    pub fn transport_ns(&self) -> u64 {
        self.received_ns.saturating_sub(self.published_ns)
    }
}

/// Counters of one client, for the framework's own diagnostics (also the C struct
/// `RefsenseClientStats`).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ClientStats {
    pub decisions: u64,
    pub whistles: u64,
    pub gestures: u64,
    pub poses_published: u64,
    /// Poses refused by [`Client::publish_pose`] (a field out of range).
    pub poses_invalid: u64,
    /// Samples lost between two received ones (this client read too slowly: the topics keep
    /// the newest 16 events).
    pub lost: u64,
}

/// One connection of the robot's software to refsense.
#[derive(Debug)]
pub struct Client {
    decisions: Subscriber<GameStateDecision>,
    whistles: Subscriber<WhistleEvent>,
    gestures: Subscriber<GestureEvent>,
    pose: Publisher<RobotPose>,
    /// Readable when any of the three subscribers' listeners is.
    epoll: OwnedFd,
    latest: Option<Stamped<GameStateDecision>>,
    stats: ClientStats,
    // Last: the ports above must go before the node they belong to.
    _transport: Transport,
}

fn os_error(op: &'static str) -> ClientError {
    ClientError::Os {
        op,
        source: std::io::Error::last_os_error(),
    }
}

fn stamped<T: Topic + Copy>(r: &refsense_transport::Received<T>) -> Stamped<T> {
    let h = r.header();
    Stamped {
        value: *r.payload(),
        seq: h.seq,
        capture_ns: h.capture_ns,
        published_ns: h.stages().last().map_or(h.capture_ns, |s| s.published_ns),
        received_ns: monotonic_ns(),
    }
}

impl Client {
    /// Connects to the refsense pipeline of this machine (the iceoryx2 prefix in
    /// `REFSENSE_IOX_PREFIX`, as the services use). `name` names this node in iceoryx2's
    /// listings (letters, digits, `-`, `_`). Works whether or not the pipeline runs yet: the
    /// topics connect when their publishers come, and the latest decision arrives at once
    /// (the decision topic keeps it for late joiners).
    pub fn connect(name: &str) -> Result<Client, ClientError> {
        let transport = Transport::embedded(name)?;
        let decisions = transport.subscriber::<GameStateDecision>()?;
        let whistles = transport.subscriber::<WhistleEvent>()?;
        let gestures = transport.subscriber::<GestureEvent>()?;
        let pose = transport.publisher::<RobotPose>()?;
        // SAFETY: epoll_create1 has no preconditions; a non-negative result is a new descriptor
        // that nothing else owns.
        let raw = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        if raw < 0 {
            return Err(os_error("epoll_create1"));
        }
        // SAFETY: `raw` is a fresh descriptor owned by nobody else (checked above).
        let epoll = unsafe { OwnedFd::from_raw_fd(raw) };
        for fd in [
            decisions.wakeup_fd().as_raw_fd(),
            whistles.wakeup_fd().as_raw_fd(),
            gestures.wakeup_fd().as_raw_fd(),
        ] {
            let mut event = libc::epoll_event {
                events: libc::EPOLLIN as u32,
                u64: fd as u64,
            };
            // SAFETY: both descriptors are open (the subscribers own `fd` and outlive the epoll
            // set: fields drop in order, `epoll` after them is harmless either way) and `event`
            // is a valid epoll_event for the call.
            if unsafe { libc::epoll_ctl(epoll.as_raw_fd(), libc::EPOLL_CTL_ADD, fd, &mut event) }
                < 0
            {
                return Err(os_error("epoll_ctl"));
            }
        }
        let mut client = Client {
            decisions,
            whistles,
            gestures,
            pose,
            epoll,
            latest: None,
            stats: ClientStats::default(),
            _transport: transport,
        };
        // A decision kept for late joiners is there already, without a wake-up.
        client.poll_decision();
        Ok(client)
    }

    /// The newest decision published since the last call (older ones in between are skipped:
    /// only the newest counts), or `None` when there is none.
    pub fn poll_decision(&mut self) -> Option<Stamped<GameStateDecision>> {
        self.decisions.clear_wakeups();
        let mut newest = None;
        while let Some(r) = self.decisions.receive() {
            self.stats.decisions += 1;
            newest = Some(stamped(&r));
        }
        self.stats.lost = self.lost();
        if newest.is_some() {
            self.latest = newest;
        }
        newest
    }

    /// The newest decision this client has seen (also one taken by an earlier
    /// [`Client::poll_decision`]), or `None` before the first.
    pub fn latest_decision(&self) -> Option<&Stamped<GameStateDecision>> {
        self.latest.as_ref()
    }

    /// The next whistle event in order (`ONSET` when the debounce is met, `WHOLE` when the
    /// whistle ended), or `None` when none is waiting.
    pub fn poll_whistle(&mut self) -> Option<Stamped<WhistleEvent>> {
        self.whistles.clear_wakeups();
        let r = self.whistles.receive()?;
        self.stats.whistles += 1;
        self.stats.lost = self.lost();
        Some(stamped(&r))
    }

    /// The next gesture event in order, or `None` when none is waiting.
    pub fn poll_gesture(&mut self) -> Option<Stamped<GestureEvent>> {
        self.gestures.clear_wakeups();
        let r = self.gestures.receive()?;
        self.stats.gestures += 1;
        self.stats.lost = self.lost();
        Some(stamped(&r))
    }

    fn lost(&self) -> u64 {
        self.decisions.lost() + self.whistles.lost() + self.gestures.lost()
    }

    /// Publishes the robot's pose (own-team field frame: metres from the centre, +x towards
    /// the opponent goal; θ and head yaw in radians) measured at `pose`'s time, now. Publish
    /// at the localisation's rate: team-comms treats a pose older than 1 s (its
    /// `field.pose_max_age_ms`) as stale and falls back to the configured heading. A lost
    /// localisation publishes `confidence = 0`, not garbage: a non-finite position, heading
    /// or head yaw, or a confidence outside [0, 1], is refused with
    /// [`ClientError::InvalidPose`] and counted. Returns the sample's sequence number.
    pub fn publish_pose(&mut self, pose: &RobotPose) -> Result<u64, ClientError> {
        if let Err(e) = check_pose(pose) {
            self.stats.poses_invalid += 1;
            return Err(e);
        }
        let now = monotonic_ns();
        let seq = self
            .pose
            .publish(Header::captured(now, 0), Stage::Robot, now, |p| *p = *pose)?;
        self.stats.poses_published += 1;
        Ok(seq)
    }

    /// One descriptor, readable when any of the decision, whistle and gesture topics has a
    /// sample waiting: add it to the framework's epoll/poll set. It stays readable until the
    /// topic that woke it is polled; it belongs to the client (do not close it).
    pub fn wakeup_fd(&self) -> BorrowedFd<'_> {
        self.epoll.as_fd()
    }

    /// Blocks until something may be waiting (`Ok(true)`: poll the topics) or `timeout` passes
    /// (`Ok(false)`; `None` waits without end). A signal that interrupts the wait returns
    /// `Ok(false)`, so the framework's own signal handling stays in charge.
    pub fn wait(&self, timeout: Option<Duration>) -> Result<bool, ClientError> {
        let ms = timeout.map_or(-1, |t| i32::try_from(t.as_millis()).unwrap_or(i32::MAX));
        let mut pfd = libc::pollfd {
            fd: self.epoll.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `pfd` is one valid pollfd for the duration of the call.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(ClientError::Os {
                op: "poll",
                source: e,
            });
        }
        Ok(n > 0)
    }

    pub fn stats(&self) -> ClientStats {
        self.stats
    }
}

fn check_pose(p: &RobotPose) -> Result<(), ClientError> {
    for (field, value) in [
        ("x_m", p.x_m),
        ("y_m", p.y_m),
        ("theta_rad", p.theta_rad),
        ("head_yaw_rad", p.head_yaw_rad),
    ] {
        if !value.is_finite() {
            return Err(ClientError::InvalidPose {
                field,
                value,
                expected: "a finite number",
            });
        }
    }
    if !(0.0..=1.0).contains(&p.confidence) {
        return Err(ClientError::InvalidPose {
            field: "confidence",
            value: p.confidence,
            expected: "0 (lost) to 1",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_with_a_non_finite_or_out_of_range_field_is_refused_by_name() {
        let good = RobotPose {
            confidence: 0.8,
            ball_age_s: f32::NAN,
            ..RobotPose::default()
        };
        assert!(
            check_pose(&good).is_ok(),
            "a ball never seen (NaN age) is fine"
        );
        let cases: [(&str, RobotPose); 5] = [
            (
                "x_m",
                RobotPose {
                    x_m: f32::NAN,
                    ..good
                },
            ),
            (
                "y_m",
                RobotPose {
                    y_m: f32::INFINITY,
                    ..good
                },
            ),
            (
                "theta_rad",
                RobotPose {
                    theta_rad: f32::NAN,
                    ..good
                },
            ),
            (
                "head_yaw_rad",
                RobotPose {
                    head_yaw_rad: f32::NEG_INFINITY,
                    ..good
                },
            ),
            (
                "confidence",
                RobotPose {
                    confidence: 1.5,
                    ..good
                },
            ),
        ];
        for (field, pose) in cases {
            let e = check_pose(&pose).expect_err(field);
            assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
        }
    }
}
