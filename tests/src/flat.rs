//! What "flat" means when the soak and the fault suite assert that a process does not leak:
//! compared are the value half-way through the run and the value at its end, where the end
//! value is the smallest of the last [`END_SAMPLES`] samples, so something held for a moment (a
//! file open while an image is decoded, a buffer of the frame in flight) does not count but
//! anything kept does.
//! - RSS: the end value may exceed the half-way value by at most the tolerance
//!   ([`RSS_TOLERANCE_KIB`] unless the caller states another);
//! - open fds and mapped `/dev/shm` files: the end value may not exceed the half-way value.

use crate::probe::ProcSample;

/// RSS growth allowed over the second half of a run. The 30-minute soak measured +8 KiB in the
/// worst process and 0 in the others; a leak of one audio chunk's worth (1 KiB) per chunk grows
/// by ~2.8 MiB a minute, one camera frame per frame by ~3 MiB a second.
pub const RSS_TOLERANCE_KIB: u64 = 1024;

/// Samples at the end of a run of which the smallest is the end value.
pub const END_SAMPLES: usize = 3;

/// Why `samples` (one process, in time order) are not flat; empty when they are. Needs at
/// least `2 * END_SAMPLES` samples to tell a trend from a moment.
pub fn violations(name: &str, samples: &[ProcSample], rss_tolerance_kib: u64) -> Vec<String> {
    if samples.len() < 2 * END_SAMPLES {
        return vec![format!(
            "{name}: {} samples, too few to judge (at least {})",
            samples.len(),
            2 * END_SAMPLES
        )];
    }
    let mid = samples[samples.len() / 2];
    let tail = &samples[samples.len() - END_SAMPLES..];
    let end = |f: fn(&ProcSample) -> u64| tail.iter().map(f).min().expect("END_SAMPLES > 0");
    let mut v = Vec::new();
    let rss = end(|s| s.rss_kib);
    if rss > mid.rss_kib + rss_tolerance_kib {
        v.push(format!(
            "{name}: RSS grew by {} KiB over the second half ({} -> {} KiB; tolerance {} KiB)",
            rss - mid.rss_kib,
            mid.rss_kib,
            rss,
            rss_tolerance_kib
        ));
    }
    let fds = end(|s| s.fds as u64);
    if fds > mid.fds as u64 {
        v.push(format!(
            "{name}: open fds grew over the second half ({} -> {fds})",
            mid.fds
        ));
    }
    let shm = end(|s| s.shm_maps as u64);
    if shm > mid.shm_maps as u64 {
        v.push(format!(
            "{name}: mapped /dev/shm files grew over the second half ({} -> {shm})",
            mid.shm_maps
        ));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(rss: impl Fn(usize) -> u64, fds: impl Fn(usize) -> usize) -> Vec<ProcSample> {
        (0..12)
            .map(|i| ProcSample {
                rss_kib: rss(i),
                fds: fds(i),
                shm_maps: 12,
                threads: 4,
            })
            .collect()
    }

    #[test]
    fn a_steady_process_with_a_passing_spike_is_flat() {
        let s = series(
            |i| 30_000 + if i == 11 { 4096 } else { 0 },
            |i| 67 + (i == 10) as usize,
        );
        assert!(violations("p", &s, RSS_TOLERANCE_KIB).is_empty());
    }

    #[test]
    fn a_process_that_keeps_memory_or_fds_is_not_flat() {
        let leak = series(|i| 30_000 + 500 * i as u64, |_| 67);
        assert_eq!(violations("p", &leak, RSS_TOLERANCE_KIB).len(), 1, "RSS");
        let fds = series(|_| 30_000, |i| 67 + i / 8);
        assert_eq!(violations("p", &fds, RSS_TOLERANCE_KIB).len(), 1, "fds");
    }

    #[test]
    fn too_few_samples_are_a_violation_not_a_pass() {
        let s = series(|_| 1, |_| 1);
        assert_eq!(violations("p", &s[..3], RSS_TOLERANCE_KIB).len(), 1);
    }
}
