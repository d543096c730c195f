//! JSON lines printed by a running service (team-comms' `print_events`), collected as they
//! come, so a test can assert each case's counters right after the case.

use std::io::{BufRead as _, BufReader, Read};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;

use crate::{Proc, bin, wait_for};

/// The lines read so far from a child's stdout (a reader thread appends them).
#[derive(Debug, Clone, Default)]
pub struct LiveLines(Arc<Mutex<Vec<Value>>>);

impl LiveLines {
    /// Starts a thread reading `stdout` line by line; lines that are not JSON are skipped.
    pub fn read(stdout: impl Read + Send + 'static) -> LiveLines {
        let lines = LiveLines::default();
        let sink = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    sink.0.lock().unwrap().push(v);
                }
            }
        });
        lines
    }

    /// Starts workspace binary `name` with `args` and warnings-only logs (`RUST_LOG=warn`),
    /// reading its stdout.
    pub fn start(name: &str, args: &[&str]) -> (Proc, LiveLines) {
        let mut cmd = Command::new(bin(name));
        cmd.args(args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        let mut p = Proc::spawn(name, cmd);
        let lines = LiveLines::read(p.child.stdout.take().expect("stdout is piped"));
        (p, lines)
    }

    /// The newest line whose `event` is `event`.
    pub fn latest(&self, event: &str) -> Option<Value> {
        let lines = self.0.lock().unwrap();
        lines.iter().rev().find(|v| v["event"] == event).cloned()
    }

    /// The first line so far that satisfies `ok`.
    pub fn find(&self, ok: impl Fn(&Value) -> bool) -> Option<Value> {
        let lines = self.0.lock().unwrap();
        lines.iter().find(|v| ok(v)).cloned()
    }

    /// Forgets the lines so far: later look-ups see only what comes after.
    pub fn clear(&self) {
        self.0.lock().unwrap().clear();
    }

    /// Every line so far (for a failure message).
    pub fn all(&self) -> Vec<Value> {
        self.0.lock().unwrap().clone()
    }

    pub fn count(&self, event: &str) -> usize {
        let lines = self.0.lock().unwrap();
        lines.iter().filter(|v| v["event"] == event).count()
    }

    /// Waits (at most 3 s) for a `stats` line printed after this call that satisfies `ok`;
    /// panics naming `what` and the latest stats otherwise.
    pub fn stats_when(&self, what: &str, ok: impl Fn(&Value) -> bool) -> Value {
        let from = self.0.lock().unwrap().len();
        wait_for(Duration::from_secs(3), || {
            let lines = self.0.lock().unwrap();
            lines[from..]
                .iter()
                .filter(|v| v["event"] == "stats")
                .find(|v| ok(v))
                .cloned()
        })
        .unwrap_or_else(|| {
            panic!(
                "{what}: no such stats line within 3 s; latest {:?}",
                self.latest("stats")
            )
        })
    }
}

/// A counter of a `stats` line.
pub fn stat(v: &Value, key: &str) -> u64 {
    v["stats"][key]
        .as_u64()
        .unwrap_or_else(|| panic!("no counter {key} in {v}"))
}
