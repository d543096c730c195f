//! What a process holds, read from `/proc` (open file descriptors, resident memory, mapped
//! shared-memory segments), what iceoryx2 left on disk for a prefix, and latency percentiles:
//! the measurements of the fault-injection tests and the soak.

use std::path::Path;

/// One look at a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ProcSample {
    pub fds: usize,
    pub rss_kib: u64,
    /// Distinct `/dev/shm` files mapped into the process.
    pub shm_maps: usize,
    pub threads: usize,
}

/// Reads `/proc/<pid>`; `None` once the process is gone.
pub fn proc_sample(pid: u32) -> Option<ProcSample> {
    let base = Path::new("/proc").join(pid.to_string());
    let fds = std::fs::read_dir(base.join("fd")).ok()?.count();
    let status = std::fs::read_to_string(base.join("status")).ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    let maps = std::fs::read_to_string(base.join("maps")).ok()?;
    let mut shm: Vec<&str> = maps
        .lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .filter(|p| p.starts_with("/dev/shm/"))
        .collect();
    shm.sort_unstable();
    shm.dedup();
    Some(ProcSample {
        fds,
        rss_kib: field("VmRSS:"),
        shm_maps: shm.len(),
        threads: field("Threads:") as usize,
    })
}

/// A process's state letter (`R`, `S`, ...) and its CPU time (utime + stime, clock ticks) from
/// `/proc/<pid>/stat`; `None` once it is gone.
pub fn proc_stat(pid: u32) -> Option<(char, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the parenthesised name: field 3 (state) is index 0, utime and stime 11 and 12.
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let state = fields.first()?.chars().next()?;
    let tick = |i: usize| fields.get(i).and_then(|v| v.parse::<u64>().ok());
    Some((state, tick(11)? + tick(12)?))
}

/// iceoryx2's files for `prefix`: `/dev/shm/<prefix>*` and files named `<prefix>*` anywhere
/// under `/tmp/iceoryx2` (node and service records, port tags, event files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IoxFiles {
    /// `/dev/shm` segments other than publisher-to-subscriber connections.
    pub shm: usize,
    /// `*.connection` segments: a publisher removes its connection to a dead subscriber only
    /// when it next updates its connections (when it sends), so an idle publisher keeps one
    /// per dead subscriber until then.
    pub connections: usize,
    pub tmp: usize,
}

impl IoxFiles {
    /// Everything but the connections.
    pub fn total(&self) -> usize {
        self.shm + self.tmp
    }
}

/// The paths behind [`iox_files`], to name what was left behind.
pub fn iox_file_names(prefix: &str) -> std::collections::BTreeSet<String> {
    fn walk(dir: &Path, prefix: &str, out: &mut std::collections::BTreeSet<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                walk(&path, prefix, out);
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                out.insert(path.display().to_string());
            }
        }
    }
    let mut out = std::collections::BTreeSet::new();
    walk(Path::new("/dev/shm"), prefix, &mut out);
    walk(Path::new("/tmp/iceoryx2"), prefix, &mut out);
    out
}

pub fn iox_files(prefix: &str) -> IoxFiles {
    fn walk(dir: &Path, prefix: &str, n: &mut usize) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                walk(&path, prefix, n);
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                *n += 1;
            }
        }
    }
    let (mut shm, mut connections) = (0, 0);
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(prefix) {
            if name.ends_with(".connection") {
                connections += 1;
            } else {
                shm += 1;
            }
        }
    }
    let mut tmp = 0;
    walk(Path::new("/tmp/iceoryx2"), prefix, &mut tmp);
    IoxFiles {
        shm,
        connections,
        tmp,
    }
}

/// p-th percentile (0..=100) of `values` by nearest rank; 0 when empty.
pub fn percentile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * values.len() as f64).ceil() as usize;
    values[rank.clamp(1, values.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_has_fds_and_memory() {
        let s = proc_sample(std::process::id()).unwrap();
        assert!(s.fds >= 3 && s.rss_kib > 0 && s.threads >= 1, "{s:?}");
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&mut v, 50.0), 50.0);
        assert_eq!(percentile(&mut v, 99.0), 99.0);
        assert_eq!(percentile(&mut v, 100.0), 100.0);
        assert_eq!(percentile(&mut [], 50.0), 0.0);
    }
}
