//! The only home of refsense's IPC payload types, the common latency header and the service
//! names. Every type here is `#[repr(C)]`, fixed-size, heap-free and carries a stable type name,
//! so binaries built at different times agree on the bytes in shared memory.

mod codes;
mod header;
pub mod latency;
mod payloads;
pub mod raw;

pub use header::{Header, MAX_STAGES, Stage, StageStamp, monotonic_ns};
pub use payloads::*;

use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// A topic: one payload type bound to one iceoryx2 service and its limits.
///
/// The first process that creates a service fixes its limits, so they live here, next to the
/// type, instead of in each service's builder code.
///
/// # Safety
/// Implementors must be plain old data: every bit pattern (including all zeroes) is a valid
/// value. The transport hands out payloads in shared memory that hold the bytes of an earlier
/// sample and lets the producer overwrite only what it needs.
pub unsafe trait Topic: ZeroCopySend + core::fmt::Debug + Sized + 'static {
    /// iceoryx2 service name; the paired event service appends `/event`.
    const SERVICE: &'static str;
    /// Samples a late subscriber receives on connect (a restarted consumer resumes at once).
    const HISTORY: usize;
    /// Samples buffered per subscriber before the oldest is overwritten (and counted as lost).
    const SUBSCRIBER_BUFFER: usize;
    /// Publishers that may exist at once (a restarted producer overlaps its dead predecessor
    /// until node clean-up).
    const MAX_PUBLISHERS: usize = 2;
    /// Subscribers that may exist at once (services, profiler, recorder, tests).
    const MAX_SUBSCRIBERS: usize = 8;
}

macro_rules! topic {
    ($ty:ty, $name:literal, history = $h:expr, buffer = $b:expr) => {
        // SAFETY: the payload is built only from integers, floats and arrays of them (checked
        // by the layout tests), for which every bit pattern is valid.
        unsafe impl Topic for $ty {
            const SERVICE: &'static str = $name;
            const HISTORY: usize = $h;
            const SUBSCRIBER_BUFFER: usize = $b;
        }
    };
}

// Audio chunks arrive every ~21 ms; a consumer may stall for ~1 s before samples are lost.
topic!(AudioChunk, "refsense/audio/chunk", history = 0, buffer = 48);
// Spectra: 93.75 frames/s at hop 512.
topic!(
    Spectrum,
    "refsense/audio/spectrum",
    history = 0,
    buffer = 96
);
// Frames are big; a consumer that falls behind should see the newest frame, not old ones.
topic!(
    CameraFrame,
    "refsense/camera/frame",
    history = 1,
    buffer = 2
);
topic!(
    WhistleEvent,
    "refsense/whistle/event",
    history = 4,
    buffer = 16
);
topic!(
    KeypointSet,
    "refsense/pose/keypoints",
    history = 1,
    buffer = 32
);
topic!(
    GestureEvent,
    "refsense/gesture/event",
    history = 4,
    buffer = 16
);
// The behaviour wants the latest decision the moment it (re)connects.
topic!(
    GameStateDecision,
    "refsense/team/decision",
    history = 1,
    buffer = 16
);

// The robot's software publishes its pose at its own rate (typically 30-100 Hz); team-comms
// wants the newest one the moment it (re)connects.
topic!(RobotPose, "refsense/robot/pose", history = 1, buffer = 16);

/// Nanoseconds per millisecond, for the `_ns` times of [`monotonic_ns`] and the headers.
pub const NS_PER_MS: u64 = 1_000_000;

/// What every topic's service name starts with.
pub const SERVICE_PREFIX: &str = "refsense/";

/// A service name without [`SERVICE_PREFIX`] (`whistle/event`), for tables and traces.
pub fn short_service_name(service: &str) -> &str {
    service.strip_prefix(SERVICE_PREFIX).unwrap_or(service)
}

/// Names of every topic, for tools (profiler, recorder, supervisor) that list them.
pub const ALL_SERVICES: [&str; 8] = [
    AudioChunk::SERVICE,
    Spectrum::SERVICE,
    CameraFrame::SERVICE,
    WhistleEvent::SERVICE,
    KeypointSet::SERVICE,
    GestureEvent::SERVICE,
    GameStateDecision::SERVICE,
    RobotPose::SERVICE,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_name_starts_with_the_prefix_and_is_unique() {
        for (i, s) in ALL_SERVICES.iter().enumerate() {
            assert!(s.starts_with(SERVICE_PREFIX), "{s}");
            assert!(!ALL_SERVICES[..i].contains(s), "{s} listed twice");
        }
        assert_eq!(short_service_name(WhistleEvent::SERVICE), "whistle/event");
        assert_eq!(short_service_name("other"), "other");
    }
}
