//! SIGTERM becomes one sticky shutdown request: the process does not die, a blocked wait ends
//! with `Wake::Shutdown`, and every later question (any thread) says "shut down".
//! One test in this file: the request cannot be taken back within a process.

use std::net::UdpSocket;
use std::time::Duration;

use refsense_transport::{WaitableSocket, Waiter, Wake, shutdown_requested};

#[test]
fn sigterm_ends_a_blocked_wait_and_stays_requested_for_every_thread() {
    let socket = WaitableSocket::new(UdpSocket::bind("127.0.0.1:0").unwrap());
    let waiter = Waiter::new().unwrap();
    let _on_socket = waiter.attach_socket(&socket).unwrap();
    assert!(!shutdown_requested());

    let pid = std::process::id();
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        // SAFETY: kill(2) with a valid signal number only sends the signal.
        let sent = unsafe { libc::kill(pid as i32, libc::SIGTERM) };
        assert_eq!(sent, 0);
    });
    // The signal may land on either thread; the wait notices within its own timeout at the
    // latest, so loop on timeouts instead of assuming which thread gets it.
    let mut wake = Wake::Timeout;
    for _ in 0..200 {
        wake = waiter.wait(Duration::from_millis(100)).unwrap();
        if !matches!(wake, Wake::Timeout) {
            break;
        }
    }
    killer.join().unwrap();
    assert!(matches!(wake, Wake::Shutdown), "{wake:?}");
    assert!(shutdown_requested());
    assert!(std::thread::spawn(shutdown_requested).join().unwrap());
    assert!(matches!(
        waiter.wait(Duration::ZERO).unwrap(),
        Wake::Shutdown
    ));
}
