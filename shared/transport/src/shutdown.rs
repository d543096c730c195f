//! One shutdown request per process: SIGTERM/SIGINT set a flag every thread and every loop
//! reads with [`shutdown_requested`].
//!
//! iceoryx2 counts termination signals itself, but hands each one to the first node or WaitSet
//! that asks (it swaps its flag), so a second thread would never see it. The flag here is
//! sticky: once set, every caller sees it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, LazyLock, OnceLock};

use crate::TransportError;

static REQUESTED: LazyLock<Arc<AtomicBool>> = LazyLock::new(|| Arc::new(AtomicBool::new(false)));
static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();

/// Installs the SIGTERM/SIGINT handlers behind [`shutdown_requested`] (once per process; later
/// calls return the first call's result). [`crate::Transport::new`] and [`crate::Waiter::new`]
/// call it; a process without either (the supervisor, team-comms without iceoryx2) calls it
/// at start, so a signal during start-up is not the default "terminate".
pub fn handle_shutdown_signals() -> Result<(), TransportError> {
    INSTALLED
        .get_or_init(|| {
            // iceoryx2's handler first: it installs itself with a plain sigaction, which would
            // replace ours; installed after it, ours chains to it, so iceoryx2's nodes and
            // WaitSets still wake up and report the termination request.
            if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
                REQUESTED.store(true, Ordering::Relaxed);
            }
            for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(signal, Arc::clone(&REQUESTED))
                    .map_err(|e| format!("signal {signal}: {e}"))?;
            }
            Ok(())
        })
        .clone()
        .map_err(TransportError::Signals)
}

/// True once SIGTERM or SIGINT arrived: the loop should
/// finish its cycle, clean up and exit 0. Cheap (one atomic load): call it every cycle.
pub fn shutdown_requested() -> bool {
    // Logged once: after the first call the result is settled.
    if INSTALLED.get().is_none()
        && let Err(e) = handle_shutdown_signals()
    {
        tracing::error!(error = %e, "cannot watch for SIGTERM/SIGINT");
    }
    REQUESTED.load(Ordering::Relaxed)
}
