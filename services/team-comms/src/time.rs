//! Time units of the service: every time is CLOCK_MONOTONIC nanoseconds (`u64`).

/// Nanoseconds per millisecond.
pub const NS_PER_MS: u64 = 1_000_000;

/// `ms` milliseconds in nanoseconds, saturating (config values and wire offsets come from
/// outside).
pub fn ms(ms: u64) -> u64 {
    ms.saturating_mul(NS_PER_MS)
}
