//! `observe profile`: per topic, the latency of every stage since capture (wait and work, from
//! the header stamps), message rate and losses; per service process, CPU time per message.
//! Fed by the caller's receive loop, so it needs no shared memory itself and is unit-tested
//! with made-up headers.

use std::collections::HashMap;
use std::fmt::Write as _;

use refsense_msgs::latency::{LatencyStats, Row, table_header, table_row};
use refsense_msgs::{
    AudioChunk, CameraFrame, GestureEvent, Header, Spectrum, Stage, Topic as _, WhistleEvent,
    short_service_name,
};
use serde::Serialize;

use crate::procs::{self, ServiceProc};
use crate::trace::Trace;

/// Which messages count as "handled" by a service binary, for CPU time per message.
pub fn handled_topics(binary: &str) -> &'static [&'static str] {
    match binary {
        "capture" => &[AudioChunk::SERVICE, CameraFrame::SERVICE],
        "audio-feature" => &[AudioChunk::SERVICE],
        "whistle-inference" => &[Spectrum::SERVICE],
        "pose-inference" => &[CameraFrame::SERVICE],
        "team-comms" => &[WhistleEvent::SERVICE, GestureEvent::SERVICE],
        // The profiler itself handles everything it receives.
        _ => &[],
    }
}

/// The binary whose process stamps `stage`.
pub fn stage_binary(stage: Stage) -> &'static str {
    match stage {
        Stage::AudioCapture | Stage::CameraCapture => "capture",
        Stage::AudioFeature => "audio-feature",
        Stage::WhistleInference => "whistle-inference",
        Stage::PoseInference => "pose-inference",
        Stage::TeamComms => "team-comms",
        // Not a refsense process: the robot's own software (its localisation).
        Stage::Robot => "robot",
    }
}

#[derive(Debug, Default)]
struct Counts {
    stats: LatencyStats,
    messages: u64,
    lost_base: u64,
    first_rx_ns: Option<u64>,
    last_rx_ns: u64,
}

#[derive(Debug)]
struct TopicStats {
    topic: &'static str,
    /// Name of the stage that published the last sample (the topic's producer).
    producer: Option<&'static str>,
    window: Counts,
    total: Counts,
}

/// One row of a report's latency table.
#[derive(Debug, Serialize)]
pub struct RowReport {
    pub kind: &'static str,
    pub label: String,
    pub n: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl From<&Row> for RowReport {
    fn from(r: &Row) -> RowReport {
        let ms = |ns: u64| (ns as f64 / 1e3).round() / 1e3;
        RowReport {
            kind: r.kind.name(),
            label: r.label.clone(),
            n: r.summary.n,
            p50_ms: ms(r.summary.p50_ns),
            p99_ms: ms(r.summary.p99_ns),
            max_ms: ms(r.summary.max_ns),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct TopicReport {
    pub topic: &'static str,
    pub producer: Option<&'static str>,
    pub messages: u64,
    pub rate_hz: f64,
    /// Sequence gaps seen by the profiler's subscriber (overflow or a producer restart).
    pub lost: u64,
    pub latency: Vec<RowReport>,
}

#[derive(Debug, Serialize)]
pub struct ProcReport {
    pub name: String,
    pub pid: u32,
    pub cpu_ms: f64,
    pub cpu_percent: f64,
    /// Messages of `per_message_of` seen in the window.
    pub messages: u64,
    pub cpu_us_per_message: Option<f64>,
    pub per_message_of: Vec<&'static str>,
}

/// One block of output: the last interval, or (`kind` = "total") the whole run.
#[derive(Debug, Serialize)]
pub struct Report {
    pub kind: &'static str,
    pub prefix: String,
    /// Seconds since the profiler started, at the end of the window.
    pub t_s: f64,
    pub window_s: f64,
    pub topics: Vec<TopicReport>,
    pub processes: Vec<ProcReport>,
}

#[derive(Debug, Default)]
struct CpuBase {
    window: HashMap<u32, u64>,
    total: HashMap<u32, u64>,
}

#[derive(Debug)]
pub struct Profiler {
    prefix: String,
    topics: Vec<TopicStats>,
    started_ns: u64,
    window_start_ns: u64,
    ns_per_tick: u64,
    cpu: CpuBase,
    procs: Vec<ServiceProc>,
    /// Every process seen in the run and its latest CPU ticks (it may have exited by the end).
    seen: std::collections::BTreeMap<u32, (&'static str, u64)>,
    pub trace: Option<Trace>,
}

impl Profiler {
    pub fn new(prefix: String, topics: &[&'static str], now_ns: u64) -> anyhow::Result<Profiler> {
        let mut p = Profiler {
            prefix,
            topics: topics
                .iter()
                .map(|t| TopicStats {
                    topic: t,
                    producer: None,
                    window: Counts::default(),
                    total: Counts::default(),
                })
                .collect(),
            started_ns: now_ns,
            window_start_ns: now_ns,
            ns_per_tick: procs::ns_per_tick()?,
            cpu: CpuBase::default(),
            procs: Vec::new(),
            seen: Default::default(),
            trace: None,
        };
        p.refresh_procs();
        Ok(p)
    }

    /// Re-reads the service processes (they may restart) and baselines the new ones' CPU time.
    fn refresh_procs(&mut self) {
        self.procs = procs::services_on(&self.prefix);
        let me = std::process::id();
        let mut pids: Vec<u32> = self.procs.iter().map(|p| p.pid).collect();
        pids.push(me);
        for pid in pids {
            if let Some(s) = procs::read_stat(pid) {
                self.cpu.window.entry(pid).or_insert(s.cpu_ticks);
                self.cpu.total.entry(pid).or_insert(s.cpu_ticks);
            }
        }
        self.note_ticks();
        if let Some(t) = &mut self.trace {
            for p in &self.procs {
                t.name_process(p.pid, &format!("{} (pid {})", p.name, p.pid));
            }
        }
    }

    /// Remembers the current CPU ticks of every known process, for the whole run's report.
    fn note_ticks(&mut self) {
        for p in &self.procs {
            if let Some(s) = procs::read_stat(p.pid) {
                self.seen.insert(p.pid, (p.name, s.cpu_ticks));
            }
        }
    }

    /// The pid of the process that stamps `stage` (a synthetic one when not found).
    fn pid_of(&self, stage: Stage) -> u32 {
        let bin = stage_binary(stage);
        self.procs
            .iter()
            .find(|p| p.name == bin)
            .map_or(1_000_000 + stage as u32, |p| p.pid)
    }

    /// Records one received sample of `topic` (index into the topics given to `new`).
    pub fn add(&mut self, topic: usize, header: &Header, received_ns: u64) {
        let last = header.stages().last().and_then(|s| s.stage());
        let pid = last.map(|s| self.pid_of(s));
        let t = &mut self.topics[topic];
        t.producer = last.map(Stage::name).or(t.producer);
        for c in [&mut t.window, &mut t.total] {
            c.stats.add(header, received_ns);
            c.messages += 1;
            c.first_rx_ns.get_or_insert(received_ns);
            c.last_rx_ns = received_ns;
        }
        if let (Some(trace), Some(stage), Some(pid)) = (&mut self.trace, last, pid) {
            trace.add(t.topic, stage, pid, header, received_ns);
        }
    }

    /// The report of the window since the last call (`lost[i]`: the subscriber's loss counter of
    /// topic i now); starts the next window.
    pub fn interval_report(&mut self, lost: &[u64], now_ns: u64) -> Report {
        self.note_ticks();
        let r = self.report(false, lost, now_ns);
        for (t, l) in self.topics.iter_mut().zip(lost) {
            t.window = Counts {
                lost_base: *l,
                ..Counts::default()
            };
        }
        self.window_start_ns = now_ns;
        self.cpu.window.clear();
        self.refresh_procs();
        r
    }

    /// The report of the whole run.
    pub fn total_report(&mut self, lost: &[u64], now_ns: u64) -> Report {
        self.note_ticks();
        self.report(true, lost, now_ns)
    }

    fn report(&self, total: bool, lost: &[u64], now_ns: u64) -> Report {
        let start = if total {
            self.started_ns
        } else {
            self.window_start_ns
        };
        let window_s = (now_ns.saturating_sub(start) as f64 / 1e9).max(1e-9);
        let mut topics = Vec::new();
        for (t, l) in self.topics.iter().zip(lost) {
            let c = if total { &t.total } else { &t.window };
            if c.messages == 0 && l.saturating_sub(c.lost_base) == 0 {
                continue;
            }
            // The whole run's rate is over the span the topic was active (not the start-up).
            let span_s = match (total, c.first_rx_ns) {
                (true, Some(first)) if c.messages > 1 => {
                    c.last_rx_ns.saturating_sub(first) as f64 / 1e9 * c.messages as f64
                        / (c.messages - 1) as f64
                }
                _ => window_s,
            };
            topics.push(TopicReport {
                topic: t.topic,
                producer: t.producer,
                messages: c.messages,
                rate_hz: (c.messages as f64 / span_s.max(1e-9) * 10.0).round() / 10.0,
                lost: l.saturating_sub(c.lost_base),
                latency: c.stats.rows().iter().map(RowReport::from).collect(),
            });
        }
        let count = |names: &[&str]| -> u64 {
            self.topics
                .iter()
                .filter(|t| names.contains(&t.topic))
                .map(|t| {
                    if total {
                        t.total.messages
                    } else {
                        t.window.messages
                    }
                })
                .sum()
        };
        let base = if total {
            &self.cpu.total
        } else {
            &self.cpu.window
        };
        let mut processes = Vec::new();
        let me = std::process::id();
        let mut rows: Vec<(String, u32, Vec<&'static str>)> = if total {
            self.seen
                .iter()
                .map(|(pid, (name, _))| (name.to_string(), *pid, handled_topics(name).to_vec()))
                .collect()
        } else {
            self.procs
                .iter()
                .map(|p| (p.name.to_string(), p.pid, handled_topics(p.name).to_vec()))
                .collect()
        };
        rows.push((
            "observe (this profiler)".into(),
            me,
            self.topics.iter().map(|t| t.topic).collect(),
        ));
        for (name, pid, handles) in rows {
            let now_ticks = procs::read_stat(pid)
                .map(|s| s.cpu_ticks)
                .or_else(|| self.seen.get(&pid).map(|(_, t)| *t));
            let (Some(ticks), Some(b)) = (now_ticks, base.get(&pid)) else {
                continue;
            };
            let cpu_ns = ticks.saturating_sub(*b) * self.ns_per_tick;
            let messages = count(&handles);
            processes.push(ProcReport {
                name,
                pid,
                cpu_ms: cpu_ns as f64 / 1e6,
                cpu_percent: (cpu_ns as f64 / 1e9 / window_s * 1000.0).round() / 10.0,
                messages,
                cpu_us_per_message: (messages > 0)
                    .then(|| (cpu_ns as f64 / 1e3 / messages as f64 * 10.0).round() / 10.0),
                per_message_of: handles,
            });
        }
        Report {
            kind: if total { "total" } else { "interval" },
            prefix: self.prefix.clone(),
            t_s: (now_ns.saturating_sub(self.started_ns) as f64 / 1e9 * 100.0).round() / 100.0,
            window_s: (window_s * 100.0).round() / 100.0,
            topics,
            processes,
        }
    }
}

impl Report {
    /// The report as text tables (the demo's latency table per topic, then the processes).
    pub fn text(&self) -> String {
        let mut out = String::new();
        let what = if self.kind == "total" {
            format!("whole run, {:.1} s", self.window_s)
        } else {
            format!("t={:.1} s, last {:.1} s", self.t_s, self.window_s)
        };
        let _ = writeln!(out, "refsense profile  prefix {}  {what}", self.prefix);
        if self.topics.is_empty() {
            let _ = writeln!(out, "  (no messages yet)");
        }
        for t in &self.topics {
            let _ = writeln!(
                out,
                "\n{}  from {}  {} msgs  {:.1} msg/s  lost {}",
                t.topic,
                t.producer.unwrap_or("?"),
                t.messages,
                t.rate_hz,
                t.lost
            );
            out.push_str(&table_header());
            for r in &t.latency {
                let s = refsense_msgs::latency::Summary {
                    n: r.n,
                    p50_ns: (r.p50_ms * 1e6) as u64,
                    p99_ns: (r.p99_ms * 1e6) as u64,
                    max_ns: (r.max_ms * 1e6) as u64,
                };
                out.push_str(&table_row(&r.label, &s));
            }
        }
        let _ = writeln!(
            out,
            "\n{:<24} {:>8} {:>9} {:>7} {:>8} {:>12}  per message of",
            "process", "pid", "cpu ms", "cpu %", "msgs", "cpu µs/msg"
        );
        for p in &self.processes {
            let per = p
                .cpu_us_per_message
                .map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
            let of: Vec<&str> = p
                .per_message_of
                .iter()
                .map(|t| short_service_name(t))
                .collect();
            let of = if of.len() > 3 {
                "every topic".to_string()
            } else {
                of.join(" + ")
            };
            let _ = writeln!(
                out,
                "{:<24} {:>8} {:>9.1} {:>7.1} {:>8} {:>12}  {of}",
                p.name, p.pid, p.cpu_ms, p.cpu_percent, p.messages, per
            );
        }
        out
    }
}

/// Options of `observe profile`.
#[derive(Debug)]
pub struct ProfileOptions {
    pub prefix: String,
    /// The `supervisor demo` being profiled: the profile ends when it does.
    pub follow_pid: Option<u32>,
    pub topics: Vec<&'static str>,
    pub json: bool,
    pub duration: Option<std::time::Duration>,
    pub interval: std::time::Duration,
    pub trace: Option<std::path::PathBuf>,
}

/// Subscribes to the topics and prints a report every interval until SIGINT/SIGTERM, the end
/// of `duration` or the end of the followed process; then the whole run and the trace file.
pub fn run(opts: &ProfileOptions) -> anyhow::Result<()> {
    use std::io::{IsTerminal as _, Write as _};
    use std::time::{Duration, Instant};

    let transport = refsense_transport::Transport::new("observe-profile")?;
    let subs = crate::ports::subscribe(&transport, &opts.topics)?;
    let topics: Vec<&'static str> = subs.iter().map(|s| s.info().service).collect();
    let mut profiler = Profiler::new(opts.prefix.clone(), &topics, refsense_msgs::monotonic_ns())?;
    if opts.trace.is_some() {
        profiler.trace = Some(Trace::default());
        profiler.refresh_procs();
    }
    let tty = std::io::stdout().is_terminal() && !opts.json;
    let print = |r: &Report, final_block: bool| {
        let mut out = std::io::stdout().lock();
        if opts.json {
            let _ = writeln!(out, "{}", serde_json::to_string(r).expect("plain JSON"));
        } else {
            if tty && !final_block {
                // Clear the screen and go home: the block refreshes in place.
                let _ = write!(out, "\x1b[H\x1b[2J");
            }
            let _ = writeln!(out, "{}", r.text());
            if tty && !final_block {
                let _ = writeln!(out, "(Ctrl-C ends and prints the whole run)");
            }
        }
        let _ = out.flush();
    };
    if !opts.json {
        eprintln!(
            "observe profile: prefix {}, {} topics, every {:.1} s",
            opts.prefix,
            topics.len(),
            opts.interval.as_secs_f64()
        );
    }
    let started = Instant::now();
    let mut next_report = started + opts.interval;
    let mut follow_gone: Option<Instant> = None;
    let sources: Vec<&dyn refsense_transport::Wakeable> =
        subs.iter().map(|s| s.wakeable()).collect();
    let lost = |subs: &[Box<dyn crate::ports::AnySubscriber>]| -> Vec<u64> {
        subs.iter().map(|s| s.lost()).collect()
    };
    refsense_transport::Waiter::new()?.run(
        &sources,
        Some(Duration::from_millis(50)),
        || -> anyhow::Result<_> {
            for (i, s) in subs.iter().enumerate() {
                s.drain(&mut |h, _payload, received_ns| profiler.add(i, h, received_ns));
            }
            let now = Instant::now();
            if now >= next_report {
                next_report += opts.interval;
                let r = profiler.interval_report(&lost(&subs), refsense_msgs::monotonic_ns());
                print(&r, false);
            }
            if opts.duration.is_some_and(|d| started.elapsed() >= d) {
                return Ok(core::ops::ControlFlow::Break(()));
            }
            if let Some(pid) = opts.follow_pid
                && !crate::procs::alive(pid)
            {
                // Let what is still in flight arrive, then end with the followed process.
                let gone = *follow_gone.get_or_insert(now);
                if gone.elapsed() > Duration::from_millis(300) {
                    return Ok(core::ops::ControlFlow::Break(()));
                }
            }
            Ok(core::ops::ControlFlow::Continue(()))
        },
    )?;
    let total = profiler.total_report(&lost(&subs), refsense_msgs::monotonic_ns());
    print(&total, true);
    if let (Some(path), Some(trace)) = (&opts.trace, &profiler.trace) {
        trace.write(path)?;
        eprintln!(
            "observe profile: wrote {} ({} slices{}): open it in ui.perfetto.dev or chrome://tracing",
            path.display(),
            trace.len(),
            if trace.dropped > 0 {
                format!(", {} messages over the limit left out", trace.dropped)
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(capture: u64) -> Header {
        let mut h = Header::captured(capture, 1);
        h.push_stage(
            Stage::AudioCapture,
            capture + 21_000_000,
            capture + 21_010_000,
        );
        h.push_stage(
            Stage::AudioFeature,
            capture + 21_200_000,
            capture + 21_300_000,
        );
        h
    }

    #[test]
    fn reports_rate_latency_and_losses_per_window() {
        let topics = ["refsense/audio/spectrum"];
        let mut p = Profiler::new("rstest_".into(), &topics, 0).unwrap();
        for i in 0..10u64 {
            let c = i * 10_000_000;
            p.add(0, &header(c), c + 21_500_000);
        }
        let r = p.interval_report(&[2], 1_000_000_000);
        assert_eq!(r.topics.len(), 1);
        let t = &r.topics[0];
        assert_eq!((t.messages, t.lost, t.rate_hz), (10, 2, 10.0));
        assert_eq!(t.producer, Some("audio-feature"));
        let work = t
            .latency
            .iter()
            .find(|r| r.label == "work in audio-feature")
            .unwrap();
        assert_eq!(work.p50_ms, 0.1);
        let e2e = t.latency.iter().find(|r| r.kind == "end_to_end").unwrap();
        assert_eq!(e2e.max_ms, 21.5);
        assert!(
            r.text()
                .contains("refsense/audio/spectrum  from audio-feature  10 msgs")
        );
        // The next window starts empty and counts only new losses.
        let r2 = p.interval_report(&[2], 2_000_000_000);
        assert!(r2.topics.is_empty());
        let total = p.total_report(&[3], 2_000_000_000);
        assert_eq!((total.topics[0].messages, total.topics[0].lost), (10, 3));
        assert!(
            total.processes.iter().any(|p| p.pid == std::process::id()),
            "the profiler reports its own CPU time"
        );
    }
}
