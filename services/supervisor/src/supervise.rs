//! Process supervision: start every service, restart the ones that exit (with backoff and a
//! crash-loop guard), clean up stale iceoryx2 resources of dead processes, publish the live
//! state for `supervisor status`, and stop everything on request with no orphans.

use std::os::unix::process::{CommandExt as _, ExitStatusExt as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use crate::config::{PipelineConfig, Restart, ServiceConfig};

/// What `supervisor status` prints per service.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ServiceStatus {
    pub name: String,
    pub pid: Option<u32>,
    /// `running`, `backoff` (waiting to restart), `crash-loop` (restarting slowly),
    /// `exited` (finished, not restarted) or `stopped`.
    pub state: String,
    pub restarts: u32,
    /// Seconds since the current process started (0 when not running).
    pub uptime_s: f64,
    /// How the last process ended, e.g. `exit 0`, `signal 9`.
    pub last_exit: Option<String>,
}

/// The file the running supervisor keeps up to date.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StateFile {
    pub supervisor_pid: u32,
    pub updated_unix_s: f64,
    pub services: Vec<ServiceStatusRecord>,
}

/// Like [`ServiceStatus`] but with the start time, so uptime is computed when read.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ServiceStatusRecord {
    pub name: String,
    pub pid: Option<u32>,
    pub state: String,
    pub restarts: u32,
    pub started_unix_s: Option<f64>,
    pub last_exit: Option<String>,
}

impl ServiceStatusRecord {
    pub fn at(&self, now_unix_s: f64) -> ServiceStatus {
        ServiceStatus {
            name: self.name.clone(),
            pid: self.pid,
            state: self.state.clone(),
            restarts: self.restarts,
            uptime_s: self
                .started_unix_s
                .map_or(0.0, |t| ((now_unix_s - t).max(0.0) * 10.0).round() / 10.0),
            last_exit: self.last_exit.clone(),
        }
    }
}

pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

#[derive(Debug)]
enum Phase {
    Running {
        child: Child,
        since: Instant,
        started_unix_s: f64,
    },
    Waiting {
        until: Instant,
    },
    Exited,
}

#[derive(Debug)]
struct Managed {
    config: ServiceConfig,
    binary: PathBuf,
    phase: Phase,
    restarts: u32,
    consecutive_failures: u32,
    recent_restarts: Vec<Instant>,
    last_exit: Option<String>,
}

#[derive(Debug)]
pub struct Supervisor {
    config: PipelineConfig,
    services: Vec<Managed>,
    iox_config: Option<refsense_transport::Config>,
}

fn describe(status: std::process::ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

impl Supervisor {
    pub fn new(config: PipelineConfig) -> anyhow::Result<Supervisor> {
        let bin_dir = match &config.supervisor.bin_dir {
            Some(d) => d.clone(),
            None => std::env::current_exe()
                .context("cannot find the supervisor's own path")?
                .parent()
                .map(Path::to_path_buf)
                .context("supervisor binary has no directory")?,
        };
        let mut services = Vec::new();
        for svc in &config.services {
            let binary = match &svc.binary {
                Some(b) if b.is_absolute() => b.clone(),
                Some(b) => bin_dir.join(b),
                None => bin_dir.join(&svc.name),
            };
            anyhow::ensure!(
                binary.is_file(),
                "service {:?}: binary {} not found (build it with `cargo build --bins`)",
                svc.name,
                binary.display()
            );
            services.push(Managed {
                config: svc.clone(),
                binary,
                phase: Phase::Waiting {
                    until: Instant::now(),
                },
                restarts: 0,
                consecutive_failures: 0,
                recent_restarts: Vec::new(),
                last_exit: None,
            });
        }
        Ok(Supervisor {
            config,
            services,
            iox_config: refsense_transport::config().ok(),
        })
    }

    /// Supervises until `stop_requested()` says so (`refsense_transport::shutdown_requested`
    /// in the binary); then stops every child. Returns when all are gone.
    pub fn run(&mut self, stop_requested: impl Fn() -> bool) -> anyhow::Result<()> {
        self.cleanup_stale();
        let mut last_write = Instant::now() - Duration::from_secs(10);
        while !stop_requested() {
            let changed = self.step();
            if changed || last_write.elapsed() >= Duration::from_secs(1) {
                self.write_state()?;
                last_write = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.stop_all();
        self.write_state()?;
        Ok(())
    }

    /// True once no service is running or due to restart (every one exited for good).
    pub fn finished(&self) -> bool {
        self.services
            .iter()
            .all(|s| matches!(s.phase, Phase::Exited))
    }

    /// One supervision step: reap exits, schedule and perform restarts. Returns whether
    /// anything changed.
    pub fn step(&mut self) -> bool {
        let mut changed = false;
        let mut someone_died = false;
        let now = Instant::now();
        let sup = self.config.supervisor.clone();
        for m in &mut self.services {
            match &mut m.phase {
                Phase::Running { child, since, .. } => match child.try_wait() {
                    Ok(Some(status)) => {
                        let ran = since.elapsed();
                        let exit = describe(status);
                        let failed = !status.success();
                        tracing::warn!(service = %m.config.name, %exit, ran_s = ran.as_secs_f64(), "service exited");
                        m.last_exit = Some(exit);
                        someone_died = true;
                        changed = true;
                        let restart = match m.config.restart {
                            Restart::Always => true,
                            Restart::OnFailure => failed,
                            Restart::Never => false,
                        };
                        if !restart {
                            m.phase = Phase::Exited;
                            continue;
                        }
                        if ran >= Duration::from_secs(sup.healthy_after_s) {
                            m.consecutive_failures = 0;
                        }
                        m.consecutive_failures += 1;
                        let window = Duration::from_secs(sup.crash_loop_window_s);
                        m.recent_restarts
                            .retain(|t| now.duration_since(*t) < window);
                        let delay = if m.recent_restarts.len() as u32 >= sup.crash_loop_restarts {
                            tracing::error!(service = %m.config.name, restarts = m.recent_restarts.len(), "crash loop: restarting slowly");
                            Duration::from_millis(sup.backoff_max_ms)
                        } else {
                            let exp = (m.consecutive_failures - 1).min(16);
                            Duration::from_millis(
                                (sup.backoff_initial_ms << exp).min(sup.backoff_max_ms),
                            )
                        };
                        m.phase = Phase::Waiting { until: now + delay };
                    }
                    Ok(None) => {}
                    Err(e) => {
                        tracing::error!(service = %m.config.name, error = %e, "cannot poll child")
                    }
                },
                Phase::Waiting { .. } | Phase::Exited => {}
            }
        }
        if someone_died {
            self.cleanup_stale();
        }
        for i in 0..self.services.len() {
            let due = matches!(self.services[i].phase, Phase::Waiting { until } if until <= now);
            if due {
                changed = true;
                let first = self.services[i].last_exit.is_none();
                if let Err(e) = self.spawn(i) {
                    let m = &mut self.services[i];
                    tracing::error!(service = %m.config.name, error = %e, "cannot start");
                    m.last_exit = Some(format!("spawn failed: {e}"));
                    m.phase = Phase::Waiting {
                        until: now + Duration::from_millis(sup.backoff_max_ms),
                    };
                } else if !first {
                    let m = &mut self.services[i];
                    m.restarts += 1;
                    m.recent_restarts.push(now);
                }
            }
        }
        changed
    }

    fn spawn(&mut self, i: usize) -> anyhow::Result<()> {
        let m = &mut self.services[i];
        let mut cmd = Command::new(&m.binary);
        cmd.args(&m.config.args).envs(&m.config.env);
        // SAFETY: only async-signal-safe calls between fork and exec: prctl and getppid.
        unsafe {
            cmd.pre_exec(|| {
                // The child dies with the supervisor, even if the supervisor is SIGKILLed:
                // no orphans keep the microphone or shared memory.
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() == 1 {
                    return Err(std::io::Error::other("supervisor already gone"));
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("spawning {}", m.binary.display()))?;
        tracing::info!(service = %m.config.name, pid = child.id(), "started");
        m.phase = Phase::Running {
            child,
            since: Instant::now(),
            started_unix_s: unix_now(),
        };
        Ok(())
    }

    fn cleanup_stale(&self) {
        if let Some(c) = &self.iox_config {
            let n = refsense_transport::cleanup_dead_nodes(c);
            if n > 0 {
                tracing::info!(
                    nodes = n,
                    "removed stale iceoryx2 resources of dead processes"
                );
            }
        }
    }

    /// SIGTERM to every child, SIGKILL to those still alive after the timeout, then clean up.
    pub fn stop_all(&mut self) {
        for m in &mut self.services {
            if let Phase::Running { child, .. } = &m.phase {
                // SAFETY: kill(2) with a pid we spawned and have not reaped yet.
                unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline =
            Instant::now() + Duration::from_millis(self.config.supervisor.stop_timeout_ms);
        loop {
            let mut alive = 0;
            for m in &mut self.services {
                if let Phase::Running { child, .. } = &mut m.phase {
                    match child.try_wait() {
                        Ok(Some(status)) => {
                            m.last_exit = Some(describe(status));
                            m.phase = Phase::Exited;
                        }
                        _ if Instant::now() >= deadline => {
                            tracing::warn!(service = %m.config.name, "did not stop in time; killing");
                            let _ = child.kill();
                            let _ = child.wait();
                            m.last_exit = Some("signal 9".into());
                            m.phase = Phase::Exited;
                        }
                        _ => alive += 1,
                    }
                } else {
                    m.phase = Phase::Exited;
                }
            }
            if alive == 0 {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.cleanup_stale();
    }

    pub fn status(&self) -> Vec<ServiceStatusRecord> {
        self.services
            .iter()
            .map(|m| {
                let (pid, state, started) = match &m.phase {
                    Phase::Running {
                        child,
                        started_unix_s,
                        ..
                    } => (Some(child.id()), "running", Some(*started_unix_s)),
                    Phase::Waiting { .. } => {
                        let window =
                            Duration::from_secs(self.config.supervisor.crash_loop_window_s);
                        let recent = m
                            .recent_restarts
                            .iter()
                            .filter(|t| t.elapsed() < window)
                            .count() as u32;
                        let s = if recent >= self.config.supervisor.crash_loop_restarts {
                            "crash-loop"
                        } else {
                            "backoff"
                        };
                        (None, s, None)
                    }
                    Phase::Exited => (None, "exited", None),
                };
                ServiceStatusRecord {
                    name: m.config.name.clone(),
                    pid,
                    state: state.into(),
                    restarts: m.restarts,
                    started_unix_s: started,
                    last_exit: m.last_exit.clone(),
                }
            })
            .collect()
    }

    fn write_state(&self) -> anyhow::Result<()> {
        let state = StateFile {
            supervisor_pid: std::process::id(),
            updated_unix_s: unix_now(),
            services: self.status(),
        };
        let path = &self.config.supervisor.state_file;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_vec_pretty(&state)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}

/// Reads the state file of a running supervisor and returns the per-service status.
pub fn read_status(state_file: &Path) -> anyhow::Result<Vec<ServiceStatus>> {
    let text = std::fs::read_to_string(state_file).with_context(|| {
        format!(
            "no supervisor state at {} (is `supervisor run` running with this config?)",
            state_file.display()
        )
    })?;
    let state: StateFile = serde_json::from_str(&text)
        .with_context(|| format!("corrupt supervisor state file {}", state_file.display()))?;
    // SAFETY: kill(pid, 0) only checks that the process exists.
    let alive = unsafe { libc::kill(state.supervisor_pid as i32, 0) } == 0;
    let now = unix_now();
    Ok(state
        .services
        .iter()
        .map(|r| {
            let mut s = r.at(now);
            if !alive {
                s.state = "stopped".into();
                s.pid = None;
                s.uptime_s = 0.0;
            }
            s
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline(dir: &Path, services: &str) -> PipelineConfig {
        let text = format!(
            "[supervisor]\nstate_file = \"{}\"\nbackoff_initial_ms = 20\nbackoff_max_ms = 400\n\
             crash_loop_restarts = 3\ncrash_loop_window_s = 30\n{services}",
            dir.join("state.json").display()
        );
        PipelineConfig::parse(&text).unwrap()
    }

    fn run_for(sup: &mut Supervisor, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            sup.step();
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_crash_looping_service_is_backed_off_and_reported() {
        let dir = tempfile::tempdir().unwrap();
        let mut sup = Supervisor::new(pipeline(
            dir.path(),
            "[[service]]\nname = \"fails\"\nbinary = \"/bin/false\"\n",
        ))
        .unwrap();
        run_for(&mut sup, Duration::from_millis(1500));
        let s = &sup.status()[0];
        // 20, 40, 80, 160 ms backoff, then the crash-loop guard holds it at 400 ms: a tight
        // loop would have restarted it ~100 times in 1.5 s.
        assert!((3..=8).contains(&s.restarts), "restarts = {}", s.restarts);
        assert_eq!(s.last_exit.as_deref(), Some("exit 1"));
        assert!(
            s.state == "crash-loop" || s.state == "running",
            "state = {}",
            s.state
        );
        sup.stop_all();
    }

    #[test]
    fn on_failure_services_that_finish_cleanly_stay_exited() {
        let dir = tempfile::tempdir().unwrap();
        let mut sup = Supervisor::new(pipeline(
            dir.path(),
            "[[service]]\nname = \"done\"\nbinary = \"/bin/true\"\nrestart = \"on-failure\"\n",
        ))
        .unwrap();
        run_for(&mut sup, Duration::from_millis(300));
        assert!(sup.finished());
        let s = &sup.status()[0];
        assert_eq!((s.state.as_str(), s.restarts), ("exited", 0));
    }

    #[test]
    fn a_missing_binary_is_reported_at_start_with_its_path() {
        let dir = tempfile::tempdir().unwrap();
        let e = Supervisor::new(pipeline(
            dir.path(),
            "[[service]]\nname = \"ghost\"\nbinary = \"/nonexistent/ghost\"\n",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("/nonexistent/ghost"), "{e}");
    }
}
