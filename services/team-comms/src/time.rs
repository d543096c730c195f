//! Time units of the service: every time is CLOCK_MONOTONIC nanoseconds (`u64`).

pub use refsense_msgs::NS_PER_MS;

/// `ms` milliseconds in nanoseconds, saturating (config values and wire offsets come from
/// outside).
pub fn ms(ms: u64) -> u64 {
    ms.saturating_mul(NS_PER_MS)
}
