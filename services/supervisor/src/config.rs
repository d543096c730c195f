//! `deploy/pipeline.toml`: which services run, with which arguments and restart policy.
//! Unknown keys and out-of-range values are rejected with the key named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::Deserialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// Restart whenever the process exits (a long-running service).
    #[default]
    Always,
    /// Restart only after a non-zero exit or a signal (a replay that may finish).
    OnFailure,
    Never,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceConfig {
    pub name: String,
    /// Executable; default: the service name, looked up beside the supervisor binary.
    pub binary: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    #[serde(default)]
    pub restart: Restart,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Where `supervisor status` reads the live state.
    #[serde(default = "default_state_file")]
    pub state_file: PathBuf,
    /// First restart delay; doubles per consecutive failure.
    #[serde(default = "default_backoff_initial_ms")]
    pub backoff_initial_ms: u64,
    #[serde(default = "default_backoff_max_ms")]
    pub backoff_max_ms: u64,
    /// A process that ran this long is healthy again: its backoff resets.
    #[serde(default = "default_healthy_after_s")]
    pub healthy_after_s: u64,
    /// More restarts than this within `crash_loop_window_s` is reported as a crash loop and
    /// restarted only at `backoff_max_ms` intervals.
    #[serde(default = "default_crash_loop_restarts")]
    pub crash_loop_restarts: u32,
    #[serde(default = "default_crash_loop_window_s")]
    pub crash_loop_window_s: u64,
    /// How long a stopping service gets between SIGTERM and SIGKILL.
    #[serde(default = "default_stop_timeout_ms")]
    pub stop_timeout_ms: u64,
    /// Directory of the service binaries; default: the supervisor's own directory.
    pub bin_dir: Option<PathBuf>,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        toml::from_str("").expect("every supervisor key has a default")
    }
}

fn default_state_file() -> PathBuf {
    std::env::temp_dir().join("refsense-supervisor.json")
}
fn default_backoff_initial_ms() -> u64 {
    100
}
fn default_backoff_max_ms() -> u64 {
    10_000
}
fn default_healthy_after_s() -> u64 {
    10
}
fn default_crash_loop_restarts() -> u32 {
    5
}
fn default_crash_loop_window_s() -> u64 {
    30
}
fn default_stop_timeout_ms() -> u64 {
    3_000
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    #[serde(rename = "service", default)]
    pub services: Vec<ServiceConfig>,
}

impl PipelineConfig {
    pub fn load(path: &Path) -> anyhow::Result<PipelineConfig> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read pipeline config {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("invalid pipeline config {}", path.display()))
    }

    pub fn parse(text: &str) -> anyhow::Result<PipelineConfig> {
        let config: PipelineConfig = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    fn validate(&self) -> anyhow::Result<()> {
        let s = &self.supervisor;
        anyhow::ensure!(
            (1..=600_000).contains(&s.backoff_initial_ms),
            "supervisor.backoff_initial_ms = {}: expected 1 to 600000",
            s.backoff_initial_ms
        );
        anyhow::ensure!(
            s.backoff_max_ms >= s.backoff_initial_ms && s.backoff_max_ms <= 600_000,
            "supervisor.backoff_max_ms = {}: expected backoff_initial_ms to 600000",
            s.backoff_max_ms
        );
        anyhow::ensure!(
            s.crash_loop_restarts >= 1,
            "supervisor.crash_loop_restarts = 0: expected at least 1"
        );
        anyhow::ensure!(
            (1..=60_000).contains(&s.stop_timeout_ms),
            "supervisor.stop_timeout_ms = {}: expected 1 to 60000",
            s.stop_timeout_ms
        );
        anyhow::ensure!(!self.services.is_empty(), "no [[service]] entries");
        let mut seen = std::collections::BTreeSet::new();
        for (i, svc) in self.services.iter().enumerate() {
            anyhow::ensure!(
                !svc.name.is_empty()
                    && svc
                        .name
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'),
                "service[{i}].name = {:?}: expected letters, digits, '-' or '_'",
                svc.name
            );
            anyhow::ensure!(
                seen.insert(svc.name.clone()),
                "service[{i}].name = {:?}: duplicate service name",
                svc.name
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_shipped_pipeline() {
        let text = include_str!("../../../deploy/pipeline.toml");
        let c = PipelineConfig::parse(text).unwrap();
        assert!(c.services.iter().any(|s| s.name == "audio-feature"));
    }

    #[test]
    fn unknown_keys_are_rejected_with_the_key_named() {
        let e =
            PipelineConfig::parse("[[service]]\nname = \"x\"\nrestrat = \"never\"\n").unwrap_err();
        assert!(format!("{e:#}").contains("restrat"), "{e:#}");
        let e = PipelineConfig::parse("[supervisor]\nbackof_max_ms = 3\n").unwrap_err();
        assert!(format!("{e:#}").contains("backof_max_ms"), "{e:#}");
    }

    #[test]
    fn out_of_range_values_are_rejected_with_the_key_named() {
        let e = PipelineConfig::parse(
            "[supervisor]\nbackoff_initial_ms = 0\n[[service]]\nname = \"a\"\n",
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("backoff_initial_ms"), "{e:#}");
        let e = PipelineConfig::parse("[[service]]\nname = \"a\"\n[[service]]\nname = \"a\"\n")
            .unwrap_err();
        assert!(format!("{e:#}").contains("duplicate"), "{e:#}");
    }
}
