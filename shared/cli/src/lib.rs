//! What every refsense binary sets up before its real work: `tracing` to stderr and progress
//! bars for the offline multi-file commands. No IPC here: a tool that never touches shared
//! memory can log like the services do.

/// Sets up `tracing` for a binary: stderr, level from `RUST_LOG` (default `info`), ANSI colours
/// only on a terminal. iceoryx2's own logs arrive through the same subscriber
/// (`refsense-transport` sets their level).
pub fn init_logging(service: &'static str) {
    use std::io::IsTerminal as _;
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
    tracing::debug!(service, "logging initialised");
}

/// A progress bar over `len` items (`unit`: "files", "images") on stderr for the offline
/// commands; indicatif draws nothing when stderr is not a terminal, so piped and logged runs
/// (and the tests) see no progress bytes.
pub fn progress_bar(len: usize, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{bar:30}} {{pos}}/{{len}} {unit}, {{eta}} left  {{wide_msg}}"
        ))
        .expect("the progress template is valid"),
    );
    bar
}
