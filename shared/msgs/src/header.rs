//! The common user header: sequence number, capture time and one stamp per stage, so every
//! consumer knows the latency of every stage since capture.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// How many stages one header can record (capture -> feature -> inference -> team uses 4).
pub const MAX_STAGES: usize = 8;

crate::code_enum!(
    /// The pipeline stages that stamp headers. Stored as `u16` in shared memory.
    pub enum Stage: u16 {
        AudioCapture = 1 => "capture(audio)",
        AudioFeature = 2 => "audio-feature",
        WhistleInference = 3 => "whistle-inference",
        CameraCapture = 4 => "capture(camera)",
        PoseInference = 5 => "pose-inference",
        TeamComms = 6 => "team-comms",
        /// The robot's own software (e.g. its localisation publishing `robot/pose`).
        Robot = 7 => "robot",
    }
);

/// When one stage took the input (`received_ns`) and published its output (`published_ns`),
/// both CLOCK_MONOTONIC.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("refsense::StageStamp.v1")]
pub struct StageStamp {
    pub stage: u16,
    pub _reserved: [u16; 3],
    pub received_ns: u64,
    pub published_ns: u64,
}

impl StageStamp {
    pub fn stage(&self) -> Option<Stage> {
        Stage::from_code(self.stage)
    }

    pub fn processing_ns(&self) -> u64 {
        self.published_ns.saturating_sub(self.received_ns)
    }
}

/// The user header of every refsense sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("refsense::Header.v1")]
pub struct Header {
    /// Per publisher, starting at 0, +1 per sample: a gap is a lost sample.
    pub seq: u64,
    /// CLOCK_MONOTONIC time at which the oldest input sample of this data was captured.
    pub capture_ns: u64,
    /// Identifies one run of the source (changes when a device re-opens or a capture restarts),
    /// so consumers reset stream state instead of splicing two streams.
    pub stream_id: u32,
    pub stage_count: u32,
    pub stages: [StageStamp; MAX_STAGES],
}

impl Header {
    /// A header for freshly captured data.
    pub fn captured(capture_ns: u64, stream_id: u32) -> Header {
        Header {
            capture_ns,
            stream_id,
            ..Header::default()
        }
    }

    /// A header for data derived from `input`: keeps capture time, stream and stage history.
    /// The transport sets `seq` when it publishes.
    pub fn derived_from(input: &Header) -> Header {
        Header { seq: 0, ..*input }
    }

    /// Records one stage. Beyond `MAX_STAGES` the oldest stamps are kept and the newest dropped:
    /// a pipeline that deep is a configuration error the layout test guards against.
    pub fn push_stage(&mut self, stage: Stage, received_ns: u64, published_ns: u64) {
        let i = self.stage_count as usize;
        if i < MAX_STAGES {
            self.stages[i] = StageStamp {
                stage: stage as u16,
                _reserved: [0; 3],
                received_ns,
                published_ns,
            };
            self.stage_count += 1;
        }
    }

    pub fn stages(&self) -> &[StageStamp] {
        &self.stages[..(self.stage_count as usize).min(MAX_STAGES)]
    }

    /// End-to-end latency from capture to `now_ns`.
    pub fn age_ns(&self, now_ns: u64) -> u64 {
        now_ns.saturating_sub(self.capture_ns)
    }

    /// Human-readable per-stage split: `capture(audio) 0.1 ms -> hop 0.03 ms -> ...`.
    pub fn describe(&self, now_ns: u64) -> String {
        let mut out = String::new();
        let mut prev_end = self.capture_ns;
        for s in self.stages() {
            let name = s.stage().map_or("?", Stage::name);
            if !out.is_empty() {
                out.push_str(" | ");
            }
            out.push_str(&format!(
                "{name}: wait {:.3} ms + work {:.3} ms",
                ms(s.received_ns.saturating_sub(prev_end)),
                ms(s.processing_ns())
            ));
            prev_end = s.published_ns;
        }
        out.push_str(&format!(" | total {:.3} ms", ms(self.age_ns(now_ns))));
        out
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// CLOCK_MONOTONIC in nanoseconds: the one clock all processes on a robot share.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    assert_eq!(rc, 0, "CLOCK_MONOTONIC must be readable");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_has_a_stable_layout() {
        assert_eq!(core::mem::size_of::<StageStamp>(), 24);
        assert_eq!(core::mem::size_of::<Header>(), 24 + 24 * MAX_STAGES);
        assert_eq!(core::mem::align_of::<Header>(), 8);
    }

    #[test]
    fn derived_header_keeps_capture_time_and_stage_history() {
        let mut h = Header::captured(1_000, 7);
        h.seq = 41;
        h.push_stage(Stage::AudioCapture, 1_000, 2_000);
        let mut d = Header::derived_from(&h);
        d.push_stage(Stage::AudioFeature, 2_500, 3_000);
        assert_eq!(d.seq, 0);
        assert_eq!(d.capture_ns, 1_000);
        assert_eq!(d.stream_id, 7);
        assert_eq!(d.stages().len(), 2);
        assert_eq!(d.stages()[1].stage(), Some(Stage::AudioFeature));
        assert_eq!(d.stages()[1].processing_ns(), 500);
        assert_eq!(d.age_ns(5_000), 4_000);
    }

    #[test]
    fn push_stage_beyond_capacity_keeps_the_first_stamps() {
        let mut h = Header::default();
        for i in 0..(MAX_STAGES as u64 + 3) {
            h.push_stage(Stage::TeamComms, i, i + 1);
        }
        assert_eq!(h.stages().len(), MAX_STAGES);
        assert_eq!(h.stages()[0].received_ns, 0);
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
    }
}
