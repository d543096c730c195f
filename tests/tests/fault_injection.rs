//! The full pipeline under `supervisor run` at real-time pace (WAV and image replay, team-comms
//! with a GameController on loopback): SIGKILL each service in turn, for several rounds, then
//! two at a time. Every time: the supervisor restarts exactly the killed service, its output
//! flows again (samples from the new publisher), no other process stops, the
//! iceoryx2 files of the dead process are cleaned, and no survivor, nor the supervisor, nor
//! this test's subscribing process, gains file descriptors, shared-memory mappings or memory.
//! Memory of the services: a survivor's RSS over all the peer restarts it lived through (within
//! [`SERVICE_RSS_TOLERANCE_KIB`]), and each restarted service's RSS against the original
//! process's (within [`RESTARTED_RSS_TOLERANCE_KIB`]).
//!
//! `REFSENSE_FAULT_ROUNDS=N` sets the rounds (CI: 3; the figures in docs/robustness.md: 20).
//! The measured times from SIGKILL to the first new sample are printed at the end; the 1 s
//! target is asserted only with `REFSENSE_FAULT_RESUME_LIMIT_MS=1000` (a wall-clock bound).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use refsense_spl::State;
use refsense_tests::pipeline::{
    Fixture, GameController, Options, SERVICES, Taps, outputs_of, pid_of, service,
};
use refsense_tests::probe::{ProcSample, iox_file_names, iox_files, percentile, proc_sample};
use refsense_tests::{isolate, wait_for};
use serde_json::Value;

fn rounds() -> usize {
    std::env::var("REFSENSE_FAULT_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3)
}

fn pids(status: &[Value]) -> BTreeMap<String, u32> {
    SERVICES
        .iter()
        .filter_map(|s| pid_of(status, s).map(|p| (s.to_string(), p)))
        .collect()
}

fn restarts(status: &[Value], name: &str) -> u64 {
    service(status, name)["restarts"].as_u64().unwrap()
}

/// RSS a service may gain over all the peer restarts it survives. Measured: +1,440 KiB at most
/// across one peer restart in a 20-round run (pose-inference's working set moves with the frame
/// in flight), +196 KiB over a survivor's whole life in a CI run; a leak per reconnection adds
/// up past this within a few rounds.
const SERVICE_RSS_TOLERANCE_KIB: u64 = 4 * 1024;

/// RSS a restarted service may hold above the original process (measured 3 s after its
/// start): up to +2.6 MiB measured (audio-feature); something inherited or stale per restart
/// (a frame buffer, a second model) is more.
const RESTARTED_RSS_TOLERANCE_KIB: u64 = 8 * 1024;

/// Waits until `pid` holds no more fds and shm mappings than `before`, and no more than
/// `rss_tolerance_kib` above its RSS (a transient file, such as the next image being decoded,
/// or a frame's buffer, is allowed to come and go).
fn settles_to(
    pid: u32,
    before: ProcSample,
    rss_tolerance_kib: u64,
) -> Result<ProcSample, ProcSample> {
    let mut last = ProcSample::default();
    // A survivor lets go of a dead peer's segment only after the supervisor has cleaned up the
    // dead node and the survivor's next connection update has run; on a loaded CI machine that
    // took more than 3 s (team-comms fds 86 -> 88, shm maps 19 -> 20 at 3 s, 2026-12-21). A leak
    // never settles, so the longer wait hides none.
    wait_for(Duration::from_secs(10), || {
        last = proc_sample(pid)?;
        (last.fds <= before.fds
            && last.shm_maps <= before.shm_maps
            && last.rss_kib <= before.rss_kib + rss_tolerance_kib)
            .then_some(last)
    })
    .ok_or(last)
}

struct Run {
    fixture: Fixture,
    taps: Taps,
    prefix: String,
    iox_baseline: usize,
    iox_names: std::collections::BTreeSet<String>,
    max_connections: usize,
    /// Per service: time from SIGKILL to the first sample of its new process.
    resume: BTreeMap<String, Vec<Duration>>,
    rss_growth_kib: Vec<(String, i64)>,
    /// Per survivor pid: (service, RSS when first seen surviving a kill, latest RSS).
    survivor_rss: BTreeMap<u32, (String, u64, u64)>,
}

impl Run {
    fn status(&self) -> Vec<Value> {
        self.fixture.status()
    }

    /// SIGKILLs `victims` together and checks everything the module doc promises.
    fn kill(&mut self, victims: &[&str]) {
        let before = self.status();
        let before_pids = pids(&before);
        let survivors: Vec<(String, u32, ProcSample)> = before_pids
            .iter()
            .filter(|(n, _)| !victims.contains(&n.as_str()))
            .map(|(n, &p)| (n.clone(), p, proc_sample(p).expect("survivor alive")))
            .collect();
        self.taps.drain();
        self.taps.mark();
        let killed_at = Instant::now();
        for v in victims {
            // SAFETY: kill(2) on a pid the supervisor reported for our own pipeline.
            unsafe { libc::kill(before_pids[*v] as i32, libc::SIGKILL) };
        }
        let resumed = wait_for(Duration::from_secs(60), || {
            self.taps.drain();
            victims
                .iter()
                .map(|v| {
                    outputs_of(v)
                        .iter()
                        .map(|t| self.taps.log(t).new_origin_at)
                        .collect::<Option<Vec<Instant>>>()
                        .map(|at| at.into_iter().max().unwrap() - killed_at)
                })
                .collect::<Option<Vec<Duration>>>()
        })
        .unwrap_or_else(|| {
            panic!(
                "{victims:?} killed: output did not resume within 60 s; status {:?}",
                self.status()
            )
        });
        for (v, d) in victims.iter().zip(resumed) {
            self.resume.entry(v.to_string()).or_default().push(d);
        }

        let after = wait_for(Duration::from_secs(5), || {
            let s = self.status();
            victims
                .iter()
                .all(|v| {
                    service(&s, v)["state"] == "running"
                        && restarts(&s, v) == restarts(&before, v) + 1
                })
                .then_some(s)
        })
        .unwrap_or_else(|| panic!("{victims:?} not reported restarted: {:?}", self.status()));
        for v in victims {
            let s = service(&after, v);
            assert_eq!(s["last_exit"], "signal 9", "{s}");
            assert_ne!(pid_of(&after, v), Some(before_pids[*v]), "{s}");
        }
        for (name, pid, sample) in &survivors {
            assert_eq!(
                pid_of(&after, name),
                Some(*pid),
                "{name} stopped when {victims:?} were killed"
            );
            assert_eq!(restarts(&after, name), restarts(&before, name), "{name}");
            if let Err(now) = settles_to(*pid, *sample, SERVICE_RSS_TOLERANCE_KIB) {
                panic!(
                    "{name} (survivor of {victims:?}) holds more than before: {sample:?} -> {now:?}"
                );
            }
            let now = proc_sample(*pid).unwrap();
            self.rss_growth_kib
                .push((name.clone(), now.rss_kib as i64 - sample.rss_kib as i64));
            let e = self
                .survivor_rss
                .entry(*pid)
                .or_insert((name.clone(), sample.rss_kib, 0));
            e.2 = now.rss_kib;
            assert!(
                e.2 <= e.1 + SERVICE_RSS_TOLERANCE_KIB,
                "{name} (pid {pid}) RSS grew from {} to {} KiB over the peer restarts it survived",
                e.1,
                e.2
            );
        }
        // The dead processes' node records, port tags and segments are gone again.
        let mut files = iox_files(&self.prefix);
        let clean = wait_for(Duration::from_secs(3), || {
            files = iox_files(&self.prefix);
            (files.total() <= self.iox_baseline).then_some(())
        });
        // Idle publishers (gesture events never come here) keep a connection to each dead
        // subscriber until they next send: bounded by the kills since their own start.
        self.max_connections = self.max_connections.max(files.connections);
        if clean.is_none() {
            let now = iox_file_names(&self.prefix);
            panic!(
                "stale iceoryx2 files after killing {victims:?}: {files:?}, baseline {}; new: {:?}, gone: {:?}",
                self.iox_baseline,
                now.difference(&self.iox_names).collect::<Vec<_>>(),
                self.iox_names.difference(&now).collect::<Vec<_>>()
            );
        }
        // The crash-loop guard must not see a service that keeps running between kills.
        std::thread::sleep(Duration::from_millis(1500));
    }
}

#[test]
fn every_service_killed_again_and_again_is_restarted_cleanly_and_its_data_flows_again() {
    let prefix = isolate("faults");
    let rounds = rounds();
    let fixture = Fixture::new(&Options::default());
    let mut taps = Taps::new("fault-test");
    let _gc = GameController::start(&fixture, State::Playing);
    let mut sup = fixture.start_supervisor();
    assert!(
        taps.wait_all_flowing(Duration::from_secs(60)),
        "pipeline did not start: {:?}, status {:?}",
        taps.logs.iter().map(|l| l.received).collect::<Vec<_>>(),
        fixture.status()
    );
    // Steady state: let every process reach its working set before the baselines.
    let warm = Instant::now();
    while warm.elapsed() < Duration::from_secs(3) {
        taps.drain();
        std::thread::sleep(Duration::from_millis(20));
    }
    let sup_pid = fixture.supervisor_pid().unwrap();
    let me = std::process::id();
    let long_lived_before = [
        ("supervisor", proc_sample(sup_pid).unwrap()),
        ("test subscriber", proc_sample(me).unwrap()),
    ];
    let initial = pids(&fixture.status());
    let per_service_before: BTreeMap<String, ProcSample> = initial
        .iter()
        .map(|(n, &p)| (n.clone(), proc_sample(p).unwrap()))
        .collect();
    // The steady-state count: a connection can be made a moment after the first samples.
    let mut iox_baseline = 0;
    for _ in 0..10 {
        taps.drain();
        iox_baseline = iox_baseline.max(iox_files(&prefix).total());
        std::thread::sleep(Duration::from_millis(100));
    }
    let lost_before = taps.lost();
    let connections_baseline = iox_files(&prefix).connections;

    let mut run = Run {
        fixture,
        taps,
        prefix: prefix.clone(),
        iox_baseline,
        iox_names: iox_file_names(&prefix),
        max_connections: 0,
        resume: BTreeMap::new(),
        rss_growth_kib: Vec::new(),
        survivor_rss: BTreeMap::new(),
    };
    let started = Instant::now();
    for _ in 0..rounds {
        for s in SERVICES {
            run.kill(&[s]);
        }
    }
    run.kill(&["audio-feature", "pose-inference"]);
    run.kill(&["capture", "whistle-inference"]);
    let fault_time = started.elapsed();

    // Every new process holds what the original held: nothing inherited, nothing stale.
    let final_status = run.status();
    let mut report = String::new();
    for (name, pid) in pids(&final_status) {
        let before = per_service_before[&name];
        let after = settles_to(pid, before, RESTARTED_RSS_TOLERANCE_KIB).unwrap_or_else(|now| {
            panic!("{name} after restarts holds more than the original: {before:?} -> {now:?}")
        });
        report += &format!(
            "  {name:<18} fds {} -> {}, shm maps {} -> {}, RSS {} -> {} KiB, restarts {}\n",
            before.fds,
            after.fds,
            before.shm_maps,
            after.shm_maps,
            before.rss_kib,
            after.rss_kib,
            restarts(&final_status, &name)
        );
    }
    for ((what, before), pid) in long_lived_before.iter().zip([sup_pid, me]) {
        // RSS is asserted below, with its own bound.
        let after = settles_to(pid, *before, u64::MAX / 2)
            .unwrap_or_else(|now| panic!("{what} leaked: {before:?} -> {now:?}"));
        let growth = after.rss_kib as i64 - before.rss_kib as i64;
        report += &format!(
            "  {what:<18} fds {} -> {}, shm maps {} -> {}, RSS {} -> {} KiB ({growth:+})\n",
            before.fds, after.fds, before.shm_maps, after.shm_maps, before.rss_kib, after.rss_kib
        );
        // Generous: a leak of even one small allocation per restart shows over 100+ restarts
        // only as a trend; this catches a leak of a buffer or a segment per restart.
        assert!(growth < 8 * 1024, "{what} RSS grew by {growth} KiB");
    }

    let mut table = String::new();
    let mut worst = Duration::ZERO;
    for (name, times) in &run.resume {
        let mut ms: Vec<f64> = times.iter().map(|d| d.as_secs_f64() * 1e3).collect();
        let max = percentile(&mut ms, 100.0);
        worst = worst.max(*times.iter().max().unwrap());
        table += &format!(
            "  {name:<18} kills {:>3}  resume p50 {:>6.0} ms  max {:>6.0} ms\n",
            ms.len(),
            percentile(&mut ms, 50.0),
            max
        );
    }
    let max_survivor_rss = run
        .rss_growth_kib
        .iter()
        .map(|(_, g)| *g)
        .max()
        .unwrap_or(0);
    let max_survival_rss = run
        .survivor_rss
        .values()
        .map(|(_, first, last)| *last as i64 - *first as i64)
        .max()
        .unwrap_or(0);
    let iox_files_now = iox_files(&prefix);
    eprintln!(
        "fault injection: {rounds} rounds x {} services + 2 pairs in {:.0} s\n\
         time from SIGKILL to the first sample of the new process:\n{table}\
         processes before/after:\n{report}\
         largest survivor RSS change across one peer restart: {max_survivor_rss:+} KiB, \
         over all the restarts a survivor lived through: {max_survival_rss:+} KiB\n\
         iceoryx2 files (without connections): baseline {iox_baseline}, now {iox_files_now:?}; \
         connection segments: baseline {connections_baseline}, at most {}\n\
         samples lost on the test's subscribers during the faults: {:?} (before: {lost_before:?})",
        SERVICES.len(),
        fault_time.as_secs_f64(),
        run.max_connections,
        run.taps.lost(),
    );
    // The 1 s target is a figure to report, not a CI assertion (house style: no wall-clock
    // maxima in tests; on the loaded 2-core CI machine MoveNet alone takes seconds to load).
    // `REFSENSE_FAULT_RESUME_LIMIT_MS=1000` turns it into one on a quiet machine.
    if let Some(limit) = std::env::var("REFSENSE_FAULT_RESUME_LIMIT_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .map(Duration::from_millis)
    {
        assert!(
            worst < limit,
            "a service's data took {worst:?} to flow again:\n{table}"
        );
    }

    // SIGTERM: every service stops by itself (no SIGKILL after the stop timeout), nothing is
    // left behind.
    sup.terminate();
    assert!(sup.wait(Duration::from_secs(20)).success());
    let stopped = run.status();
    for s in &stopped {
        assert_eq!(s["last_exit"], "exit 0", "not a clean stop: {s}");
    }
    for pid in pids(&final_status).values() {
        // SAFETY: kill(pid, 0) only probes for existence.
        let alive = unsafe { libc::kill(*pid as i32, 0) } == 0;
        assert!(!alive, "{pid} outlived the supervisor");
    }
    drop(run.taps);
    let left = iox_files(&prefix);
    // What remains is this process's own iceoryx2 bookkeeping (one global segment per prefix
    // and process), removed when it exits.
    assert!(
        left.total() <= 1 && left.connections == 0,
        "iceoryx2 files left: {left:?}"
    );
}
