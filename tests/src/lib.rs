//! The test kit of every test that starts real binaries (this crate's multi-process tests, the
//! services' own process tests and benches, as a dev-dependency): where the binaries are, an
//! isolated iceoryx2 prefix per test, [`Proc`], the one guard of a child process (stopped on
//! every exit path), JSON-lines output, and waiting with a hard timeout.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub mod flat;
pub mod jsonl;
pub mod pipeline;
pub mod probe;
pub mod status;
pub mod team;

/// Directory holding this checkout's binaries (`<target-dir>/<profile>/`). The target dir is
/// the one this test crate was built with: `CARGO_TARGET_DIR` at build time, else the
/// checkout's own `target/` (`scripts/env.sh` shares only cargo's build dir between clones, so
/// another clone's binaries are never the ones tested). The services lying beside this
/// executable (the `soak` tool, or a copy of the binaries) win, and `REFSENSE_BIN_DIR`
/// overrides everything.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let own = exe.parent().expect("executable has a directory");
    let dir = if let Some(d) = std::env::var_os("REFSENSE_BIN_DIR") {
        PathBuf::from(d)
    } else if own.join("supervisor").is_file() {
        own.to_path_buf()
    } else {
        // The profile directory holding `deps/<test>`: `debug`, `release`, ...
        let profile = own
            .parent()
            .and_then(|p| p.file_name())
            .expect("test binaries live in <dir>/<profile>/deps");
        let target = option_env!("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../target")));
        target.join(profile)
    };
    for name in [
        "capture",
        "audio-feature",
        "whistle-inference",
        "supervisor",
    ] {
        assert!(
            dir.join(name).is_file(),
            "{} missing: build the binaries first (`cargo build --workspace --bins`)",
            dir.join(name).display()
        );
    }
    dir
}

pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A unique iceoryx2 prefix, so tests running in parallel never share services.
pub fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let tag: String = test
        .chars()
        .filter(char::is_ascii_alphanumeric)
        .take(8)
        .collect();
    format!("rst{tag}{}x{nanos}_", std::process::id())
}

/// Sets this process's prefix (call first in each test binary's test; the test harness runs
/// each integration-test file as its own process under nextest).
pub fn isolate(test: &str) -> String {
    let prefix = unique_prefix(test);
    // SAFETY: called at the start of a test before it starts threads that read the environment.
    unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, &prefix) };
    prefix
}

/// A child process that is stopped when dropped, also when the test panics: SIGTERM, so it
/// removes its iceoryx2 resources, then SIGKILL if it is still running after
/// [`Proc::STOP_GRACE`].
#[derive(Debug)]
pub struct Proc {
    pub name: String,
    pub child: Child,
}

impl Proc {
    /// How long [`Proc::stop`] and the drop wait after SIGTERM before SIGKILL.
    pub const STOP_GRACE: Duration = Duration::from_secs(3);

    /// Starts workspace binary `name` with `args` (stdout piped, stderr inherited).
    pub fn start(name: &str, args: &[&str]) -> Proc {
        let mut cmd = Command::new(bin(name));
        cmd.args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        Proc::spawn(name, cmd)
    }

    /// Starts `cmd` as the guarded child called `name` (any program, any stdio).
    pub fn spawn(name: &str, mut cmd: Command) -> Proc {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Proc {
            name: name.into(),
            child,
        }
    }

    /// Like [`Proc::start`], but the child's stderr (and that of the processes it starts) is
    /// copied line by line to this process's stderr by a thread, and the lines for which
    /// `keep` is true are collected in the returned list (log lines a test asserts on).
    pub fn start_teeing_stderr(
        name: &str,
        args: &[&str],
        keep: fn(&str) -> bool,
    ) -> (Proc, std::sync::Arc<std::sync::Mutex<Vec<String>>>) {
        use std::io::BufRead as _;
        let mut cmd = Command::new(bin(name));
        cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut p = Proc::spawn(name, cmd);
        let stderr = p.child.stderr.take().expect("stderr is piped");
        let kept = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let out = kept.clone();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                eprintln!("{line}");
                if keep(&line) {
                    out.lock().expect("log list lock").push(line);
                }
            }
        });
        (p, kept)
    }

    /// Starts workspace binary `name` (logs at info, stdout discarded) and returns once it
    /// logged `ready_log` (if any) and then sleeps in its wait set (state S in /proc, 10 polls
    /// in a row): a service that loads a model slowly on a loaded machine misses no early
    /// sample.
    pub fn start_ready(name: &str, args: &[&str], ready_log: Option<&'static str>) -> Proc {
        use std::io::BufRead as _;
        let mut cmd = Command::new(bin(name));
        cmd.args(args)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let mut p = Proc::spawn(name, cmd);
        let stderr = p.child.stderr.take().expect("stderr is piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                eprintln!("{line}");
                if ready_log.is_some_and(|r| line.contains(r)) {
                    let _ = tx.send(());
                }
            }
        });
        if ready_log.is_some() {
            rx.recv_timeout(Duration::from_secs(120))
                .unwrap_or_else(|_| panic!("{name} did not log {ready_log:?}"));
        }
        let pid = p.pid();
        let mut sleeping = 0;
        wait_for(Duration::from_secs(60), || {
            let state = probe::proc_stat(pid).map(|s| s.0);
            sleeping = if state == Some('S') { sleeping + 1 } else { 0 };
            std::thread::sleep(Duration::from_millis(20));
            (sleeping >= 10).then_some(())
        })
        .unwrap_or_else(|| panic!("{name} never went idle"));
        p
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Waits for exit, at most `timeout`; kills it and panics past that.
    pub fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("{} did not exit within {timeout:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub fn terminate(&mut self) {
        // SAFETY: kill(2) on our own, unreaped child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
    }

    /// SIGTERM, then SIGKILL after `grace` if it still runs; reaps it. `None` when it had to be
    /// killed, else its exit status.
    pub fn stop(&mut self, grace: Duration) -> Option<std::process::ExitStatus> {
        if let Ok(Some(s)) = self.child.try_wait() {
            return Some(s);
        }
        self.terminate();
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop(Proc::STOP_GRACE);
    }
}

/// Polls `f` until it returns `Some`, at most `timeout`.
pub fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Runs workspace binary `name` with `args`, asserts it succeeded (showing its stderr if not)
/// and parses its standard output as JSON lines (the CLI contract of `status`, `detect`, ...).
pub fn json_lines<S: AsRef<std::ffi::OsStr>>(name: &str, args: &[S]) -> Vec<serde_json::Value> {
    let out = Command::new(bin(name))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {name}: {e}"));
    assert!(
        out.status.success(),
        "{name} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("JSON lines are UTF-8")
        .lines()
        .map(|l| {
            serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: bad JSON line {l:?}: {e}"))
        })
        .collect()
}
