//! Chrome trace / Perfetto JSON of a profiling window: one "X" (complete) event per stage per
//! message, on the process that did the work (pid = the service's pid, one track per topic), so
//! ui.perfetto.dev or chrome://tracing shows the pipeline's timeline.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;

use anyhow::Context as _;
use refsense_msgs::{Header, Stage};
use serde_json::json;

/// Events kept at most (~100 MB of JSON): a longer window keeps its beginning.
const MAX_EVENTS: usize = 1_000_000;

#[derive(Debug, Clone, PartialEq)]
struct Slice {
    name: String,
    cat: &'static str,
    pid: u32,
    tid: u32,
    start_ns: u64,
    dur_ns: u64,
    args: serde_json::Value,
}

#[derive(Debug, Default)]
pub struct Trace {
    slices: Vec<Slice>,
    process_names: BTreeMap<u32, String>,
    /// (pid, tid) -> track name.
    thread_names: BTreeMap<(u32, u32), String>,
    /// End of the last slice per track.
    track_end: BTreeMap<(u32, u32), u64>,
    pub dropped: u64,
}

fn short(topic: &str) -> &str {
    refsense_msgs::short_service_name(topic)
}

impl Trace {
    pub fn name_process(&mut self, pid: u32, name: &str) {
        self.process_names.insert(pid, name.to_string());
    }

    fn track(&mut self, pid: u32, name: String) -> u32 {
        if let Some((&(_, tid), _)) = self
            .thread_names
            .iter()
            .find(|((p, _), n)| *p == pid && **n == name)
        {
            return tid;
        }
        let tid = self.thread_names.keys().filter(|(p, _)| *p == pid).count() as u32 + 1;
        self.thread_names.insert((pid, tid), name);
        tid
    }

    /// Adds the work and the wait before it of the stage that published this sample of `topic`
    /// (earlier stages were added when their own topic's samples arrived).
    pub fn add(&mut self, topic: &str, stage: Stage, pid: u32, header: &Header, _received_ns: u64) {
        if self.slices.len() + 2 > MAX_EVENTS {
            self.dropped += 1;
            return;
        }
        self.process_names
            .entry(pid)
            .or_insert_with(|| stage.name().to_string());
        let stages = header.stages();
        let Some(last) = stages.last() else { return };
        let prev_end = stages
            .len()
            .checked_sub(2)
            .map_or(header.capture_ns, |i| stages[i].published_ns);
        let work_tid = self.track(pid, format!("{} work", short(topic)));
        let wait_tid = self.track(pid, format!("{} wait for input", short(topic)));
        let args = json!({
            "seq": header.seq,
            "stream_id": header.stream_id,
            "since_capture_ms": last.published_ns.saturating_sub(header.capture_ns) as f64 / 1e6,
        });
        // Slices on one track must not overlap (the viewers nest or reject them): each starts
        // no earlier than the previous one on its track ended. Two outputs of one input (two
        // spectra per chunk) so share the wait once, and the second output's work is the time
        // after the first was published.
        let push = |t: &mut Trace, name: String, cat, tid, start: u64, end: u64| {
            let start = start.max(t.track_end.get(&(pid, tid)).copied().unwrap_or(0));
            if cat == "wait" && end <= start {
                return;
            }
            t.track_end.insert((pid, tid), end.max(start));
            t.slices.push(Slice {
                name,
                cat,
                pid,
                tid,
                start_ns: start,
                dur_ns: end.saturating_sub(start),
                args: args.clone(),
            });
        };
        push(
            self,
            format!("wait {}", short(topic)),
            "wait",
            wait_tid,
            prev_end,
            last.received_ns,
        );
        push(
            self,
            format!("{} #{}", short(topic), header.seq),
            "work",
            work_tid,
            last.received_ns,
            last.published_ns,
        );
    }

    pub fn len(&self) -> usize {
        self.slices.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slices.is_empty()
    }

    /// The trace as Chrome trace JSON; times in µs from the earliest event.
    pub fn to_json(&self) -> serde_json::Value {
        let origin = self.slices.iter().map(|s| s.start_ns).min().unwrap_or(0);
        let us = |ns: u64| ns as f64 / 1e3;
        let mut events = Vec::with_capacity(self.slices.len() + self.thread_names.len() + 8);
        for (pid, name) in &self.process_names {
            events.push(
                json!({"ph": "M", "name": "process_name", "pid": pid, "tid": 0,
                "args": {"name": name}}),
            );
        }
        for ((pid, tid), name) in &self.thread_names {
            events.push(
                json!({"ph": "M", "name": "thread_name", "pid": pid, "tid": tid,
                "args": {"name": name}}),
            );
            events.push(
                json!({"ph": "M", "name": "thread_sort_index", "pid": pid, "tid": tid,
                "args": {"sort_index": tid}}),
            );
        }
        for s in &self.slices {
            events.push(
                json!({"ph": "X", "name": s.name, "cat": s.cat, "pid": s.pid,
                "tid": s.tid, "ts": us(s.start_ns - origin), "dur": us(s.dur_ns), "args": s.args}),
            );
        }
        json!({
            "traceEvents": events,
            "displayTimeUnit": "ms",
            "otherData": {
                "source": "refsense observe profile",
                "clock": "CLOCK_MONOTONIC",
                "origin_monotonic_ns": origin,
                "events_dropped_over_limit": self.dropped,
            }
        })
    }

    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let file =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = std::io::BufWriter::new(file);
        serde_json::to_writer(&mut w, &self.to_json())
            .with_context(|| format!("writing {}", path.display()))?;
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_work_slice_per_message_and_shared_waits_once() {
        let mut t = Trace::default();
        let mut chunk = Header::captured(1_000_000, 1);
        chunk.push_stage(Stage::AudioCapture, 22_000_000, 22_100_000);
        for seq in 0..2 {
            let mut s = chunk;
            s.seq = seq;
            s.push_stage(Stage::AudioFeature, 22_300_000, 22_400_000 + seq * 50_000);
            t.add("refsense/audio/spectrum", Stage::AudioFeature, 42, &s, 0);
        }
        // Two work slices, one wait (both spectra came from the same chunk).
        assert_eq!(t.len(), 3);
        let v = t.to_json();
        let events = v["traceEvents"].as_array().unwrap();
        let x: Vec<_> = events.iter().filter(|e| e["ph"] == "X").collect();
        assert_eq!(x.len(), 3);
        let wait = x.iter().find(|e| e["cat"] == "wait").unwrap();
        assert_eq!(wait["ts"], 0.0);
        assert_eq!(wait["dur"], 200.0);
        assert_eq!(wait["pid"], 42);
        let names: Vec<_> = events
            .iter()
            .filter(|e| e["name"] == "thread_name")
            .map(|e| e["args"]["name"].as_str().unwrap().to_string())
            .collect();
        assert!(names.contains(&"audio/spectrum work".to_string()));
    }
}
