//! `soak [--minutes M] [--sample-s S] [--fps F] [--rss-tolerance-kib K] [--json FILE]`: the
//! full pipeline under `supervisor run` at real-time pace on looped replay input for M minutes
//! (default 30, fractions allowed). Every S seconds (default 60) it samples RSS, file
//! descriptors and mapped shared memory of every process, iceoryx2's files for the run's
//! prefix, latency percentiles per topic (capture time in the header -> this process), and
//! samples received / lost (the transport's count and an independent count of sequence gaps);
//! at the end it prints the tables, then checks, and exits 1 naming every violation:
//! - no sample lost on any topic (this process's subscribers: transport count and sequence
//!   gaps) nor on the pipeline's internal inputs (the `*_lost` counts audio-feature,
//!   whistle-inference and pose-inference log when they stop; team-comms' overflow warning);
//! - no restart, every pid unchanged;
//! - every process flat as `refsense_tests::flat` defines it (RSS over the second half within
//!   K KiB, default 1024; fds and /dev/shm mappings not grown), and the iceoryx2 files too;
//! - a clean stop: every service exits by itself, one iceoryx2 file left (this process's own).
//!
//! Run it with the service binaries beside it or from the target directory:
//! `cargo build --bins && target/debug/soak --minutes 30`; CI runs 2 minutes
//! (`tests/tests/soak_short.rs`).

use std::io::Write as _;
use std::time::{Duration, Instant};

use refsense_spl::State;
use refsense_tests::Proc;
use refsense_tests::pipeline::{Fixture, GameController, Options, SERVICES, TOPICS, Taps, pid_of};
use refsense_tests::probe::{ProcSample, iox_files, percentile, proc_sample};
use serde_json::{Value, json};

struct Args {
    minutes: f64,
    sample_s: u64,
    fps: f64,
    rss_tolerance_kib: u64,
    json: Option<std::path::PathBuf>,
}

fn args() -> Args {
    let mut a = Args {
        minutes: 30.0,
        sample_s: 60,
        fps: 5.0,
        rss_tolerance_kib: refsense_tests::flat::RSS_TOLERANCE_KIB,
        json: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().unwrap_or_else(|| panic!("{k} needs a value"));
        match k.as_str() {
            "--minutes" => a.minutes = v().parse().expect("--minutes M"),
            "--sample-s" => a.sample_s = v().parse().expect("--sample-s S"),
            "--fps" => a.fps = v().parse().expect("--fps F"),
            "--rss-tolerance-kib" => {
                a.rss_tolerance_kib = v().parse().expect("--rss-tolerance-kib K")
            }
            "--json" => a.json = Some(v().into()),
            "-h" | "--help" => {
                println!(
                    "soak [--minutes M (30)] [--sample-s S (60)] [--fps F (5)] \
                     [--rss-tolerance-kib K (1024)] [--json FILE]"
                );
                std::process::exit(0);
            }
            other => panic!("unknown argument {other}"),
        }
    }
    assert!(a.sample_s >= 1, "--sample-s must be at least 1");
    a
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// (label, pid) of every process of the pipeline: the supervisor and each service.
fn processes(f: &Fixture) -> Vec<(String, Option<u32>)> {
    let status = f.status();
    let mut v = vec![("supervisor".to_string(), f.supervisor_pid())];
    for s in SERVICES {
        v.push((s.to_string(), pid_of(&status, s)));
    }
    v
}

/// The services' own subscribers and the count each logs when it stops.
const INTERNAL_INPUTS: [(&str, &str); 3] = [
    ("audio-feature", "chunks_lost"),
    ("whistle-inference", "spectra_lost"),
    ("pose-inference", "frames_lost"),
];
/// team-comms warns with this when its whistle or gesture subscriber overflowed.
const TEAM_COMMS_LOSS: &str = "lost to subscriber overflow";

/// The log lines the loss checks read.
fn loss_line(line: &str) -> bool {
    line.contains("_lost=") || line.contains(TEAM_COMMS_LOSS)
}

/// `key=N` in a tracing line.
fn field(line: &str, key: &str) -> Option<u64> {
    line.split_whitespace()
        .find_map(|t| t.strip_prefix(key)?.strip_prefix('='))
        .and_then(|v| v.parse().ok())
}

fn main() {
    let args = args();
    let prefix = refsense_tests::isolate("soak");
    let fixture = Fixture::new(&Options {
        fps: args.fps,
        ..Options::default()
    });
    let mut taps = Taps::new("soak");
    taps.keep_latency = true;
    let gc = GameController::start(&fixture, State::Playing);
    let config = fixture.config.to_str().expect("UTF-8 path").to_string();
    let (mut sup, log) =
        Proc::start_teeing_stderr("supervisor", &["run", "--config", &config], loss_line);
    assert!(
        taps.wait_all_flowing(Duration::from_secs(60)),
        "the pipeline did not start: {:?}",
        taps.logs.iter().map(|l| l.received).collect::<Vec<_>>()
    );
    // Start counting from a clean slate once everything runs.
    std::thread::sleep(Duration::from_secs(2));
    taps.drain();
    for l in &mut taps.logs {
        l.latency_ms.clear();
    }
    let start_received: Vec<u64> = taps.logs.iter().map(|l| l.received).collect();
    let start_missing: Vec<u64> = taps.logs.iter().map(|l| l.missing()).collect();
    let start_lost = taps.lost();
    let initial = processes(&fixture);
    let samples = ((args.minutes * 60.0) / args.sample_s as f64)
        .ceil()
        .max(1.0) as u64;
    eprintln!(
        "soak: prefix {prefix}, {} minutes, {samples} samples every {} s, camera {} fps, load {}",
        args.minutes,
        args.sample_s,
        args.fps,
        load_average()
    );

    let mut rows: Vec<Value> = Vec::new();
    let mut per_process: Vec<Vec<ProcSample>> = vec![Vec::new(); initial.len()];
    let mut iox_counts: Vec<u64> = Vec::new();
    let mut violations: Vec<String> = Vec::new();
    let t0 = Instant::now();
    let mut json_out = args
        .json
        .as_ref()
        .map(|p| std::fs::File::create(p).expect("creating the JSON log"));
    for k in 1..=samples {
        let end = t0 + Duration::from_secs(args.sample_s * k);
        while Instant::now() < end {
            taps.drain();
            std::thread::sleep(Duration::from_millis(20));
            assert!(sup.is_running(), "the supervisor exited");
        }
        taps.drain();
        let now = processes(&fixture);
        let procs: Vec<Value> = now
            .iter()
            .zip(&initial)
            .zip(&mut per_process)
            .map(|(((name, pid), (_, pid0)), series)| {
                if pid != pid0 {
                    violations.push(format!(
                        "{name}: pid {pid0:?} -> {pid:?} at {} s",
                        args.sample_s * k
                    ));
                }
                let s = pid.and_then(proc_sample).unwrap_or_default();
                series.push(s);
                json!({"name": name, "pid": pid, "rss_kib": s.rss_kib, "fds": s.fds,
                       "shm_maps": s.shm_maps, "threads": s.threads})
            })
            .collect();
        let lost = taps.lost();
        let topics: Vec<Value> = TOPICS
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let l = &mut taps.logs[i];
                let n = l.latency_ms.len();
                let p50 = percentile(&mut l.latency_ms, 50.0);
                let p99 = percentile(&mut l.latency_ms, 99.0);
                let max = percentile(&mut l.latency_ms, 100.0);
                l.latency_ms.clear();
                json!({"topic": t, "n": n, "p50_ms": p50, "p99_ms": p99, "max_ms": max,
                       "received": l.received - start_received[i],
                       "lost_transport": lost[i] - start_lost[i],
                       "missing_seq": l.missing() - start_missing[i]})
            })
            .collect();
        let status = fixture.status();
        let restarts: u64 = status.iter().filter_map(|s| s["restarts"].as_u64()).sum();
        let iox = iox_files(&prefix);
        iox_counts.push(iox.total() as u64);
        let row = json!({
            "t_s": args.sample_s * k,
            "load": load_average(),
            "restarts": restarts,
            "iox_shm_files": iox.shm,
            "iox_tmp_files": iox.tmp,
            "gc_status_packets": gc.status_received.load(std::sync::atomic::Ordering::Relaxed),
            "processes": procs,
            "topics": topics,
        });
        eprintln!("{row}");
        if let Some(f) = &mut json_out {
            let _ = writeln!(f, "{row}");
        }
        rows.push(row);
    }
    sup.terminate();
    let clean_exit = sup.wait(Duration::from_secs(20)).success();
    drop(taps);
    std::thread::sleep(Duration::from_millis(200));
    let left = iox_files(&prefix);
    report(&rows, clean_exit, left.total());

    // The checks.
    let last = rows.last().expect("at least one sample");
    for t in last["topics"].as_array().expect("topics") {
        for key in ["lost_transport", "missing_seq"] {
            if t[key].as_u64() != Some(0) {
                violations.push(format!("{}: {key} = {}", t["topic"], t[key]));
            }
        }
        if t["received"].as_u64() == Some(0) && t["topic"] != "team/decision" {
            violations.push(format!("{}: nothing received", t["topic"]));
        }
    }
    if last["restarts"].as_u64() != Some(0) {
        violations.push(format!("restarts during the soak: {}", last["restarts"]));
    }
    let lines = log.lock().expect("log list lock").clone();
    for (service, key) in INTERNAL_INPUTS {
        let stop = format!("{service} stopped");
        match lines
            .iter()
            .rev()
            .find(|l| l.contains(&stop))
            .and_then(|l| field(l, key))
        {
            Some(0) => {}
            Some(n) => violations.push(format!("{service}: {key}={n} (its input subscriber)")),
            None => violations.push(format!(
                "{service}: no `{stop} ... {key}=N` line: its loss is unknown (did it stop by itself?)"
            )),
        }
    }
    for l in lines.iter().filter(|l| l.contains(TEAM_COMMS_LOSS)) {
        violations.push(format!("team-comms: {l}"));
    }
    for ((name, _), series) in initial.iter().zip(&per_process) {
        violations.extend(refsense_tests::flat::violations(
            name,
            series,
            args.rss_tolerance_kib,
        ));
    }
    let tail = iox_counts
        .len()
        .saturating_sub(refsense_tests::flat::END_SAMPLES);
    let iox_end = iox_counts[tail..].iter().min().copied().unwrap_or(0);
    let iox_mid = iox_counts[iox_counts.len() / 2];
    if iox_end > iox_mid {
        violations.push(format!(
            "iceoryx2 files grew over the second half: {iox_mid} -> {iox_end}"
        ));
    }
    if !clean_exit {
        violations.push("the supervisor did not exit cleanly".into());
    }
    if left.total() > 1 {
        violations.push(format!(
            "{} iceoryx2 files left after the stop (1 expected: this process's own)",
            left.total()
        ));
    }
    if violations.is_empty() {
        println!(
            "\nsoak: PASS ({} samples over {} s: no loss, no restart, flat RSS (second half within {} KiB), fds and shared memory)",
            rows.len(),
            args.sample_s * rows.len() as u64,
            args.rss_tolerance_kib
        );
    } else {
        println!("\nsoak: FAIL");
        for v in &violations {
            println!("  {v}");
        }
        std::process::exit(1);
    }
}

fn report(minutes: &[Value], clean_exit: bool, left_files: usize) {
    let names: Vec<String> = minutes[0]["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .map(|p| p["name"].as_str().unwrap_or("?").to_string())
        .collect();
    println!("\nResident memory (MiB) / open fds / mapped /dev/shm files per process, per sample");
    print!("{:>6} {:>14}", "t (s)", "load");
    for n in &names {
        print!(" {:>20}", n);
    }
    println!(" {:>9} {:>8}", "iox files", "restarts");
    for m in minutes {
        print!("{:>6} {:>14}", m["t_s"], m["load"].as_str().unwrap_or(""));
        for p in m["processes"].as_array().expect("processes") {
            let rss = p["rss_kib"].as_f64().unwrap_or(0.0) / 1024.0;
            print!(" {:>9.1} {:>4} {:>5}", rss, p["fds"], p["shm_maps"]);
        }
        println!(
            " {:>9} {:>8}",
            m["iox_shm_files"].as_u64().unwrap_or(0) + m["iox_tmp_files"].as_u64().unwrap_or(0),
            m["restarts"]
        );
    }
    println!(
        "\nEnd-to-end latency per sample interval (capture time in the header -> the soak's subscriber), ms: p50 / p99 / max"
    );
    print!("{:>6}", "t (s)");
    for t in TOPICS {
        print!(" {:>24}", t);
    }
    println!();
    for m in minutes {
        print!("{:>6}", m["t_s"]);
        for t in m["topics"].as_array().expect("topics") {
            print!(
                " {:>7.2} {:>7.2} {:>8.2}",
                t["p50_ms"].as_f64().unwrap_or(0.0),
                t["p99_ms"].as_f64().unwrap_or(0.0),
                t["max_ms"].as_f64().unwrap_or(0.0)
            );
        }
        println!();
    }
    let last = minutes.last().expect("at least one minute");
    println!(
        "\nSamples over the whole run (after start-up): received, lost (transport count), missing sequence numbers (independent count)"
    );
    for t in last["topics"].as_array().expect("topics") {
        println!(
            "  {:<16} {:>9} received {:>6} lost {:>6} missing",
            t["topic"].as_str().unwrap_or(""),
            t["received"],
            t["lost_transport"],
            t["missing_seq"]
        );
    }
    let first = &minutes[0];
    println!("\nGrowth, first -> last sample");
    for (a, b) in first["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .zip(last["processes"].as_array().expect("processes"))
    {
        let rss = |p: &Value| p["rss_kib"].as_i64().unwrap_or(0);
        let fds = |p: &Value| p["fds"].as_i64().unwrap_or(0);
        let shm = |p: &Value| p["shm_maps"].as_i64().unwrap_or(0);
        println!(
            "  {:<18} RSS {:>+8} KiB ({} -> {} KiB), fds {:+}, shm maps {:+}, same pid: {}",
            a["name"].as_str().unwrap_or(""),
            rss(b) - rss(a),
            rss(a),
            rss(b),
            fds(b) - fds(a),
            shm(b) - shm(a),
            a["pid"] == b["pid"]
        );
    }
    println!(
        "  iceoryx2 files: {} -> {}; after the supervisor stopped: {left_files}; supervisor exit clean: {clean_exit}",
        first["iox_shm_files"].as_u64().unwrap_or(0) + first["iox_tmp_files"].as_u64().unwrap_or(0),
        last["iox_shm_files"].as_u64().unwrap_or(0) + last["iox_tmp_files"].as_u64().unwrap_or(0),
    );
}
