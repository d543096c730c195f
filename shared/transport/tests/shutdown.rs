//! SIGTERM becomes one sticky shutdown request: the process does not die, and every later
//! question (any thread) says "shut down".
//! One test in this file: the request cannot be taken back within a process.

use std::time::Duration;

use refsense_transport::{handle_shutdown_signals, shutdown_requested};

#[test]
fn sigterm_is_a_shutdown_request_every_thread_sees() {
    handle_shutdown_signals().unwrap();
    assert!(!shutdown_requested());
    let pid = std::process::id() as i32;
    // SAFETY: kill(2) with a valid signal number only sends the signal.
    let sent = unsafe { libc::kill(pid, libc::SIGTERM) };
    assert_eq!(sent, 0);
    for _ in 0..2000 {
        if shutdown_requested() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(shutdown_requested());
    assert!(std::thread::spawn(shutdown_requested).join().unwrap());
}
