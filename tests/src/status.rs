//! A status-packet listener: counts the valid status packets of one team arriving at one
//! address (the GameController's side of team-comms' answers).

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use refsense_spl::StatusPacket;

/// Counts status packets of `team` received on `addr` until dropped.
#[derive(Debug)]
pub struct StatusListener {
    count: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl StatusListener {
    pub fn on(addr: SocketAddr, team: u8) -> StatusListener {
        let socket = UdpSocket::bind(addr).unwrap_or_else(|e| panic!("cannot bind {addr}: {e}"));
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let count = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (c, s) = (count.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while !s.load(Ordering::Relaxed) {
                if let Ok((n, _)) = socket.recv_from(&mut buf)
                    && StatusPacket::parse(&buf[..n]).is_ok_and(|p| p.team_number == team)
                {
                    c.fetch_add(1, Ordering::Relaxed);
                }
            }
        });
        StatusListener { count, stop }
    }

    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }
}

impl Drop for StatusListener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}
