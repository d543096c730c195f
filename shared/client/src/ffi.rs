//! The C ABI of [`crate::Client`], for C and C++ frameworks: `include/refsense_client.h`
//! (generated from this file by cbindgen; `tests/header.rs` keeps the two equal).
//!
//! Conventions of every function:
//! - a `RefsenseClient*` from `refsense_client_open`, used by one thread at a time, freed with
//!   `refsense_client_close`;
//! - `int` results: `1` = a value was written to `*out`, `0` = nothing (new), negative = an
//!   error (`REFSENSE_ERROR_*`); the message is `refsense_client_last_error()` (per thread,
//!   valid until the thread's next failing call);
//! - no call blocks except `refsense_client_wait`; no call installs a signal handler or starts
//!   a thread; a panic inside is caught and reported as `REFSENSE_ERROR_INTERNAL`.
//!
//! ABI versioning: `REFSENSE_CLIENT_ABI_VERSION` is the header's version, raised whenever a
//! struct or signature changes; `refsense_client_abi_version()` is the library's. A framework
//! compares the two at start (the example does) so a stale `.so` is named, not misread.

use core::ffi::{CStr, c_char, c_int, c_void};
use std::cell::RefCell;
use std::ffi::CString;
use std::os::fd::AsRawFd as _;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Duration;

use crate::{
    Client, ClientStats, GameStateDecision, GestureEvent, RobotPose, Stamped, WhistleEvent,
};

/// The ABI version of this header.
pub const REFSENSE_CLIENT_ABI_VERSION: u32 = 1;

/// A value was written to `*out`.
pub const REFSENSE_OK_VALUE: c_int = 1;
/// Nothing new.
pub const REFSENSE_NONE: c_int = 0;
/// A pointer argument was NULL.
pub const REFSENSE_ERROR_NULL: c_int = -1;
/// An argument was out of range (e.g. a pose field): nothing was done.
pub const REFSENSE_ERROR_INVALID: c_int = -2;
/// The transport or the operating system failed.
pub const REFSENSE_ERROR_IO: c_int = -3;
/// A bug inside the library (a caught panic).
pub const REFSENSE_ERROR_INTERNAL: c_int = -4;

/// Game states (`RefsenseDecision.state`, `.gc_state`): the GameController's codes.
pub const REFSENSE_STATE_INITIAL: u8 = 0;
pub const REFSENSE_STATE_READY: u8 = 1;
pub const REFSENSE_STATE_SET: u8 = 2;
pub const REFSENSE_STATE_PLAYING: u8 = 3;
pub const REFSENSE_STATE_FINISHED: u8 = 4;
pub const REFSENSE_STATE_STANDBY: u8 = 5;

/// Gestures (`RefsenseGesture.gesture`).
pub const REFSENSE_GESTURE_NONE: u8 = 0;
pub const REFSENSE_GESTURE_READY: u8 = 1;
pub const REFSENSE_GESTURE_KICK_IN_LEFT: u8 = 2;
pub const REFSENSE_GESTURE_KICK_IN_RIGHT: u8 = 3;

/// Whistle event kinds (`RefsenseWhistle.kind`).
pub const REFSENSE_WHISTLE_WHOLE: u8 = 0;
pub const REFSENSE_WHISTLE_ONSET: u8 = 1;

/// `RefsenseDecision.kicking_team` when no team kicks or the GameController hides it.
pub const REFSENSE_KICKING_TEAM_NONE: u8 = 255;

/// An opaque connection to refsense.
#[derive(Debug)]
pub struct RefsenseClient {
    inner: Client,
}

/// Timing of a received value, CLOCK_MONOTONIC nanoseconds.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct RefsenseStamp {
    /// The publisher's sequence number (a gap is a lost sample).
    pub seq: u64,
    /// When the oldest input (audio, camera frame) of this value was captured.
    pub capture_ns: u64,
    /// When the last refsense stage published it.
    pub published_ns: u64,
    /// When this client took it.
    pub received_ns: u64,
    /// `received_ns - capture_ns`: everything the pipeline added.
    pub latency_ns: u64,
}

/// What the team should act on (`team/decision`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct RefsenseDecision {
    pub stamp: RefsenseStamp,
    /// Since when this state holds.
    pub since_ns: u64,
    /// When the GameController is expected to confirm it (0 = never or unknown).
    pub expected_gc_confirmation_ns: u64,
    pub confidence: f32,
    /// `REFSENSE_STATE_*` to act on.
    pub state: u8,
    /// `REFSENSE_STATE_*` the GameController last said.
    pub gc_state: u8,
    /// Set play, refsense's code (0 = none, 4 = kick-in, ...: refsense_spl::SetPlay).
    pub set_play: u8,
    /// Team number that kicks, `REFSENSE_KICKING_TEAM_NONE` = unknown or hidden.
    pub kicking_team: u8,
    /// Where the decision comes from (`refsense_source_name`).
    pub source: u8,
    /// 1 = play is stopped (HSL): do not play the ball.
    pub stopped: u8,
    /// Robots (bit = player number - 1) whose signals support it.
    pub supporters_mask: u32,
}

/// A whistle (`whistle/event`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct RefsenseWhistle {
    pub stamp: RefsenseStamp,
    pub start_ns: u64,
    /// WHOLE: the whistle's end; ONSET: the newest frame so far.
    pub end_ns: u64,
    /// Fused probability in [0, 1].
    pub confidence: f32,
    pub peak_frequency_hz: f32,
    /// Head-frame direction, radians counter-clockwise from straight ahead; meaningful when
    /// `direction_confidence > 0`.
    pub azimuth_rad: f32,
    pub direction_confidence: f32,
    /// Metres; 0 or NaN = unknown.
    pub distance_m: f32,
    /// `REFSENSE_WHISTLE_ONSET` (act on it) or `REFSENSE_WHISTLE_WHOLE`.
    pub kind: u8,
    /// Microphones that voted for it / took part.
    pub channels_voted: u8,
    pub channels_used: u8,
}

/// A referee gesture held for the required frames (`gesture/event`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct RefsenseGesture {
    pub stamp: RefsenseStamp,
    pub first_frame_ns: u64,
    pub last_frame_ns: u64,
    pub frames: u32,
    pub probability: f32,
    /// `REFSENSE_GESTURE_*`.
    pub gesture: u8,
}

/// The robot's pose and ball, as its localisation knows them (`robot/pose`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct RefsensePose {
    /// Own-team field frame: metres from the centre, +x towards the opponent goal.
    pub x_m: f32,
    pub y_m: f32,
    /// Heading, radians counter-clockwise from +x.
    pub theta_rad: f32,
    /// 0 = lost (refsense then ignores the pose) to 1.
    pub confidence: f32,
    /// Head yaw relative to the torso, radians.
    pub head_yaw_rad: f32,
    /// Ball relative to the robot, metres (x forward, y left).
    pub ball_x_m: f32,
    pub ball_y_m: f32,
    /// Seconds since the ball was seen; negative or NaN = never.
    pub ball_age_s: f32,
    /// 1 = fallen.
    pub fallen: u8,
}

/// Callbacks for `refsense_client_dispatch`; a NULL entry skips that kind. Each gets a
/// pointer valid during the call and `user`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct RefsenseCallbacks {
    pub on_decision: Option<extern "C" fn(decision: *const RefsenseDecision, user: *mut c_void)>,
    pub on_whistle: Option<extern "C" fn(whistle: *const RefsenseWhistle, user: *mut c_void)>,
    pub on_gesture: Option<extern "C" fn(gesture: *const RefsenseGesture, user: *mut c_void)>,
    pub user: *mut c_void,
}

fn stamp<T>(s: &Stamped<T>) -> RefsenseStamp {
    RefsenseStamp {
        seq: s.seq,
        capture_ns: s.capture_ns,
        published_ns: s.published_ns,
        received_ns: s.received_ns,
        latency_ns: s.latency_ns(),
    }
}

impl From<&Stamped<GameStateDecision>> for RefsenseDecision {
    fn from(s: &Stamped<GameStateDecision>) -> Self {
        let d = &s.value;
        RefsenseDecision {
            stamp: stamp(s),
            since_ns: d.since_ns,
            expected_gc_confirmation_ns: d.expected_gc_confirmation_ns,
            confidence: d.confidence,
            state: d.state,
            gc_state: d.gc_state,
            set_play: d.set_play,
            kicking_team: d.kicking_team,
            source: d.source,
            stopped: d.stopped,
            supporters_mask: d.supporters_mask,
        }
    }
}

impl From<&Stamped<WhistleEvent>> for RefsenseWhistle {
    fn from(s: &Stamped<WhistleEvent>) -> Self {
        let w = &s.value;
        RefsenseWhistle {
            stamp: stamp(s),
            start_ns: w.start_ns,
            end_ns: w.end_ns,
            confidence: w.confidence,
            peak_frequency_hz: w.peak_frequency_hz,
            azimuth_rad: w.azimuth_rad,
            direction_confidence: w.direction_confidence,
            distance_m: w.distance_m,
            kind: w.kind,
            channels_voted: w.channels_voted() as u8,
            channels_used: w.channels_used,
        }
    }
}

impl From<&Stamped<GestureEvent>> for RefsenseGesture {
    fn from(s: &Stamped<GestureEvent>) -> Self {
        let g = &s.value;
        RefsenseGesture {
            stamp: stamp(s),
            first_frame_ns: g.first_frame_ns,
            last_frame_ns: g.last_frame_ns,
            frames: g.frames,
            probability: g.probability,
            gesture: g.gesture,
        }
    }
}

impl From<&RefsensePose> for RobotPose {
    fn from(p: &RefsensePose) -> Self {
        RobotPose {
            x_m: p.x_m,
            y_m: p.y_m,
            theta_rad: p.theta_rad,
            confidence: p.confidence,
            head_yaw_rad: p.head_yaw_rad,
            ball_x_m: p.ball_x_m,
            ball_y_m: p.ball_y_m,
            ball_age_s: p.ball_age_s,
            fallen: p.fallen,
            ..RobotPose::default()
        }
    }
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs `f`, turning a panic into `REFSENSE_ERROR_INTERNAL` (a panic must not unwind into C).
fn guarded(what: &str, f: impl FnOnce() -> c_int) -> c_int {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(code) => code,
        Err(_) => {
            set_error(&format!("refsense-client: internal error in {what}"));
            REFSENSE_ERROR_INTERNAL
        }
    }
}

fn null(what: &str) -> c_int {
    set_error(&format!("refsense-client: {what} is NULL"));
    REFSENSE_ERROR_NULL
}

/// The library's ABI version: compare with `REFSENSE_CLIENT_ABI_VERSION`.
#[unsafe(no_mangle)]
pub extern "C" fn refsense_client_abi_version() -> u32 {
    REFSENSE_CLIENT_ABI_VERSION
}

/// The last error of this thread, as text ("" when none). Valid until this thread's next
/// failing call.
#[unsafe(no_mangle)]
pub extern "C" fn refsense_client_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Connects to the refsense pipeline on this machine (iceoryx2 prefix from
/// `REFSENSE_IOX_PREFIX`, as the services). `name`: this node's name (letters, digits, `-`,
/// `_`). Returns NULL on failure (see `refsense_client_last_error`). The pipeline need not run
/// yet: topics connect when their publishers come.
///
/// # Safety
/// `name` is NULL or a NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_open(name: *const c_char) -> *mut RefsenseClient {
    let mut out = core::ptr::null_mut();
    guarded("refsense_client_open", || {
        if name.is_null() {
            return null("name");
        }
        // SAFETY: the caller passes a NUL-terminated string (checked non-NULL above).
        let name = unsafe { CStr::from_ptr(name) };
        let Ok(name) = name.to_str() else {
            set_error("refsense-client: name is not UTF-8");
            return REFSENSE_ERROR_INVALID;
        };
        match Client::connect(name) {
            Ok(inner) => {
                out = Box::into_raw(Box::new(RefsenseClient { inner }));
                REFSENSE_OK_VALUE
            }
            Err(e) => {
                set_error(&e.to_string());
                REFSENSE_ERROR_IO
            }
        }
    });
    out
}

/// Disconnects and frees the client (NULL is ignored).
///
/// # Safety
/// `client` is NULL or from `refsense_client_open`, not used after this call.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_close(client: *mut RefsenseClient) {
    if !client.is_null() {
        guarded("refsense_client_close", || {
            // SAFETY: the caller hands back a pointer from `refsense_client_open` exactly once.
            drop(unsafe { Box::from_raw(client) });
            REFSENSE_NONE
        });
    }
}

/// Runs `f` on the client behind `client`, or reports NULL.
///
/// # Safety
/// `client` is NULL or a live pointer from `refsense_client_open`, used by one thread at a time.
unsafe fn with_client(
    what: &str,
    client: *mut RefsenseClient,
    f: impl FnOnce(&mut Client) -> c_int,
) -> c_int {
    guarded(what, || {
        // SAFETY: per this function's contract.
        match unsafe { client.as_mut() } {
            Some(c) => f(&mut c.inner),
            None => null("client"),
        }
    })
}

/// Writes `value` to `out` (or reports NULL) and returns `REFSENSE_OK_VALUE`.
///
/// # Safety
/// `out` is NULL or valid for writing a `T`.
unsafe fn write_out<T>(out: *mut T, value: T) -> c_int {
    if out.is_null() {
        return null("out");
    }
    // SAFETY: per this function's contract, checked non-NULL.
    unsafe { out.write(value) };
    REFSENSE_OK_VALUE
}

/// Writes what `poll` returns to `out`: `REFSENSE_OK_VALUE`, or `REFSENSE_NONE` for nothing.
///
/// # Safety
/// As [`with_client`] and [`write_out`].
unsafe fn poll_into<T>(
    what: &str,
    client: *mut RefsenseClient,
    out: *mut T,
    poll: impl FnOnce(&mut Client) -> Option<T>,
) -> c_int {
    // SAFETY: per this function's contract.
    unsafe {
        with_client(what, client, |c| match poll(c) {
            Some(v) => write_out(out, v),
            None => REFSENSE_NONE,
        })
    }
}

/// A descriptor that becomes readable when a decision, whistle or gesture is waiting, for the
/// framework's epoll/poll loop; it stays readable until the topic that woke it is polled.
/// Owned by the client: do not close it. Negative on a NULL client.
///
/// # Safety
/// `client` is NULL or from `refsense_client_open`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_fd(client: *const RefsenseClient) -> c_int {
    // SAFETY: the caller passes NULL or a live client.
    match unsafe { client.as_ref() } {
        Some(c) => c.inner.wakeup_fd().as_raw_fd(),
        None => null("client"),
    }
}

/// Blocks until something may be waiting (1), `timeout_ms` passed (0; negative = no end) or
/// an error (negative). A signal returns 0.
///
/// # Safety
/// `client` is NULL or from `refsense_client_open`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_wait(
    client: *mut RefsenseClient,
    timeout_ms: i32,
) -> c_int {
    // SAFETY: the caller passes NULL or a live client.
    unsafe {
        with_client("refsense_client_wait", client, |c| {
            let timeout = u64::try_from(timeout_ms).ok().map(Duration::from_millis);
            match c.wait(timeout) {
                Ok(ready) => c_int::from(ready),
                Err(e) => {
                    set_error(&e.to_string());
                    REFSENSE_ERROR_IO
                }
            }
        })
    }
}

/// The newest decision published since the last call (older ones in between skipped): 1 and
/// `*out` written, or 0.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `out` NULL or valid for writing.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_poll_decision(
    client: *mut RefsenseClient,
    out: *mut RefsenseDecision,
) -> c_int {
    // SAFETY: the caller passes NULL or live pointers.
    unsafe {
        poll_into("refsense_client_poll_decision", client, out, |c| {
            c.poll_decision().as_ref().map(RefsenseDecision::from)
        })
    }
}

/// The newest decision this client has seen, also one already polled: 1 and `*out` written,
/// or 0 before the first.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `out` NULL or valid for writing.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_latest_decision(
    client: *mut RefsenseClient,
    out: *mut RefsenseDecision,
) -> c_int {
    // SAFETY: the caller passes NULL or live pointers.
    unsafe {
        poll_into("refsense_client_latest_decision", client, out, |c| {
            c.latest_decision().map(RefsenseDecision::from)
        })
    }
}

/// The next whistle event in order: 1 and `*out` written, or 0.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `out` NULL or valid for writing.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_poll_whistle(
    client: *mut RefsenseClient,
    out: *mut RefsenseWhistle,
) -> c_int {
    // SAFETY: the caller passes NULL or live pointers.
    unsafe {
        poll_into("refsense_client_poll_whistle", client, out, |c| {
            c.poll_whistle().as_ref().map(RefsenseWhistle::from)
        })
    }
}

/// The next gesture event in order: 1 and `*out` written, or 0.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `out` NULL or valid for writing.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_poll_gesture(
    client: *mut RefsenseClient,
    out: *mut RefsenseGesture,
) -> c_int {
    // SAFETY: the caller passes NULL or live pointers.
    unsafe {
        poll_into("refsense_client_poll_gesture", client, out, |c| {
            c.poll_gesture().as_ref().map(RefsenseGesture::from)
        })
    }
}

/// Calls `callbacks` for everything waiting (whistles and gestures in order, then the newest
/// decision) and returns how many values were handed over, or a negative error.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `callbacks` NULL or a valid struct whose
/// functions may be called with its `user`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_dispatch(
    client: *mut RefsenseClient,
    callbacks: *const RefsenseCallbacks,
) -> c_int {
    // SAFETY: the caller passes NULL or a valid struct.
    let Some(cb) = (unsafe { callbacks.as_ref() }).copied() else {
        return null("callbacks");
    };
    // SAFETY: the caller passes NULL or a live client.
    unsafe {
        with_client("refsense_client_dispatch", client, |c| {
            let mut n: c_int = 0;
            while let Some(w) = c.poll_whistle() {
                if let Some(f) = cb.on_whistle {
                    f(&RefsenseWhistle::from(&w), cb.user);
                }
                n = n.saturating_add(1);
            }
            while let Some(g) = c.poll_gesture() {
                if let Some(f) = cb.on_gesture {
                    f(&RefsenseGesture::from(&g), cb.user);
                }
                n = n.saturating_add(1);
            }
            if let Some(d) = c.poll_decision() {
                if let Some(f) = cb.on_decision {
                    f(&RefsenseDecision::from(&d), cb.user);
                }
                n = n.saturating_add(1);
            }
            n
        })
    }
}

/// Publishes the robot's pose now (publish at the localisation's rate; older than 1 s is
/// stale to refsense). 0 = published; `REFSENSE_ERROR_INVALID` = a field out of range (a
/// non-finite position, heading or head yaw, a confidence outside [0, 1]), nothing published.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `pose` NULL or valid for reading.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_publish_pose(
    client: *mut RefsenseClient,
    pose: *const RefsensePose,
) -> c_int {
    // SAFETY: the caller passes NULL or a valid pose.
    let Some(pose) = (unsafe { pose.as_ref() }) else {
        return null("pose");
    };
    // SAFETY: the caller passes NULL or a live client.
    unsafe {
        with_client("refsense_client_publish_pose", client, |c| {
            match c.publish_pose(&RobotPose::from(pose)) {
                Ok(_) => REFSENSE_NONE,
                Err(e @ crate::ClientError::InvalidPose { .. }) => {
                    set_error(&e.to_string());
                    REFSENSE_ERROR_INVALID
                }
                Err(e) => {
                    set_error(&e.to_string());
                    REFSENSE_ERROR_IO
                }
            }
        })
    }
}

/// The client's counters.
///
/// # Safety
/// `client` NULL or from `refsense_client_open`; `out` NULL or valid for writing.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn refsense_client_stats(
    client: *mut RefsenseClient,
    out: *mut ClientStats,
) -> c_int {
    // SAFETY: the caller passes NULL or live pointers.
    unsafe {
        with_client("refsense_client_stats", client, |c| {
            write_out(out, c.stats())
        })
    }
}

const STATE_NAMES: [&CStr; 6] = [
    c"INITIAL",
    c"READY",
    c"SET",
    c"PLAYING",
    c"FINISHED",
    c"STANDBY",
];
const GESTURE_NAMES: [&CStr; 4] = [c"none", c"ready", c"kick_in_left", c"kick_in_right"];

fn name_of(table: &[&'static CStr], code: u8) -> *const c_char {
    table
        .get(usize::from(code))
        .copied()
        .unwrap_or(c"?")
        .as_ptr()
}

/// "INITIAL", "READY", "SET", "PLAYING", "FINISHED", "STANDBY", or "?" (static strings).
#[unsafe(no_mangle)]
pub extern "C" fn refsense_state_name(state: u8) -> *const c_char {
    name_of(&STATE_NAMES, state)
}

/// "none", "ready", "kick_in_left", "kick_in_right", or "?" (static strings).
#[unsafe(no_mangle)]
pub extern "C" fn refsense_gesture_name(gesture: u8) -> *const c_char {
    name_of(&GESTURE_NAMES, gesture)
}

/// Where a decision comes from: "game_controller", "own_signal" (this robot saw or heard it),
/// "teammates", "rolled_back" (a signal the GameController contradicted), or "?" (static).
#[unsafe(no_mangle)]
pub extern "C" fn refsense_source_name(source: u8) -> *const c_char {
    SOURCE_NAMES
        .iter()
        .find(|(code, _)| *code == source)
        .map_or(c"?", |(_, n)| *n)
        .as_ptr()
}

/// Every [`crate::DecisionSource`] code and its name (tied to `DecisionSource::name` by a test).
const SOURCE_NAMES: [(u8, &CStr); 4] = [
    (0, c"game_controller"),
    (1, c"own_signal"),
    (2, c"teammates"),
    (3, c"rolled_back"),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DecisionSource, GameState, Gesture};

    #[test]
    fn the_c_names_and_codes_are_the_pipelines() {
        for (code, name) in STATE_NAMES.iter().enumerate() {
            let s = GameState::from_code(code as u8).expect("a state code");
            assert_eq!(name.to_str().unwrap(), s.name());
        }
        assert_eq!(GameState::Playing as u8, REFSENSE_STATE_PLAYING);
        assert_eq!(GameState::Standby as u8, REFSENSE_STATE_STANDBY);
        for (code, name) in GESTURE_NAMES.iter().enumerate() {
            let g = Gesture::from_code(code as u8).expect("a gesture code");
            assert_eq!(name.to_str().unwrap(), g.name());
        }
        assert_eq!(Gesture::KickInLeft as u8, REFSENSE_GESTURE_KICK_IN_LEFT);
        for (code, name) in SOURCE_NAMES {
            let s = DecisionSource::from_code(code).expect("a source code");
            assert_eq!(name.to_str().unwrap(), s.name());
        }
        assert_eq!(refsense_msgs::WhistleEvent::ONSET, REFSENSE_WHISTLE_ONSET);
        assert_eq!(refsense_msgs::WhistleEvent::WHOLE, REFSENSE_WHISTLE_WHOLE);
        assert_eq!(
            refsense_msgs::KICKING_TEAM_UNKNOWN,
            REFSENSE_KICKING_TEAM_NONE
        );
    }

    #[test]
    fn a_panic_inside_is_an_internal_error_with_a_message_not_an_unwind_into_c() {
        assert_eq!(
            guarded("refsense_client_test", || panic!("a bug")),
            REFSENSE_ERROR_INTERNAL
        );
        // SAFETY: the last error is a NUL-terminated string owned by this thread.
        let msg = unsafe { CStr::from_ptr(refsense_client_last_error()) };
        assert!(
            msg.to_str()
                .unwrap()
                .contains("internal error in refsense_client_test"),
            "{msg:?}"
        );
    }

    #[test]
    fn null_pointers_are_errors_with_a_message_not_crashes() {
        // SAFETY: NULL is allowed by every function's contract.
        unsafe {
            assert!(refsense_client_open(core::ptr::null()).is_null());
            assert_eq!(
                refsense_client_poll_decision(core::ptr::null_mut(), core::ptr::null_mut()),
                REFSENSE_ERROR_NULL
            );
            let msg = CStr::from_ptr(refsense_client_last_error())
                .to_str()
                .unwrap();
            assert!(msg.contains("client is NULL"), "{msg}");
            assert!(refsense_client_fd(core::ptr::null()) < 0);
            refsense_client_close(core::ptr::null_mut());
        }
        // SAFETY: the names are static NUL-terminated strings.
        let name = |code| unsafe { CStr::from_ptr(refsense_state_name(code)) };
        assert_eq!(name(3), c"PLAYING");
        assert_eq!(name(200), c"?");
    }
}
