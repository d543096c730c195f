//! Guards the latency from a whistle detection on one robot to the decision on its teammates
//! (iceoryx2 event -> robot A -> team message over loopback UDP -> robot B/C decision).
//!
//! Three real `team-comms` processes: robot 1 subscribes to `WhistleEvent` over iceoryx2 on a
//! private prefix (this bench publishes there), robots 2 and 3 only talk UDP. The whistle policy
//! is set to one robot so a single detection decides, which isolates the transport path.
//! Times: this process's CLOCK_MONOTONIC at publish vs. the teammate's CLOCK_MONOTONIC when it
//! printed the decision (same machine, same clock). Prints p50/p90/p99/max.

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use refsense_msgs::{Header, Stage, WhistleEvent, monotonic_ns};
use refsense_spl::{ControlPacket, State};
use refsense_transport::Transport;

const ROBOTS: u8 = 3;

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn main() {
    let iterations: usize = std::env::var("BENCH_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200);
    let prefix = format!("rsbench{}_", std::process::id());
    // SAFETY: single-threaded at this point; the variable is read by Transport::new below and
    // by the children, which inherit it.
    unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, &prefix) };
    let dir = tempfile::tempdir().unwrap();
    let control: Vec<u16> = (0..ROBOTS).map(|_| free_port()).collect();
    let team: Vec<u16> = (0..ROBOTS).map(|_| free_port()).collect();
    let destinations = team
        .iter()
        .map(|p| format!("\"127.0.0.1:{p}\""))
        .collect::<Vec<_>>()
        .join(", ");
    let (tx, rx) = mpsc::channel::<(u8, String, u64)>();
    // Each stopped when dropped: SIGTERM lets robot 1 remove its iceoryx2 resources.
    let mut children = Vec::new();
    for i in 0..usize::from(ROBOTS) {
        let player = i as u8 + 1;
        let config = format!(
            "team_number = 24\nplayer_number = {player}\nplayers_per_team = {ROBOTS}\n\
             [whistle]\nmin_robots = 1\nwindow_ms = 5\n[budget]\nwhistle_refractory_ms = 0\ncopies = 1\n\
             backoff_per_rank_ms = 0\nfloor = 0\nreserve_per_minute = 0\n\
             [network]\ncontrol_bind = \"127.0.0.1:{}\"\nteam_bind = \"127.0.0.1:{}\"\n\
             team_destinations = [{destinations}]\nstatus_port = {}\n\
             [test]\nprint_events = true\nno_iceoryx = {}\n",
            control[i],
            team[i],
            free_port(),
            player != 1
        );
        let path = dir.path().join(format!("r{player}.toml"));
        std::fs::write(&path, config).unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_team-comms"));
        cmd.args(["run", "--config"])
            .arg(&path)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped());
        let mut child = refsense_tests::Proc::spawn(&format!("team-comms {player}"), cmd);
        let out = child.child.stdout.take().unwrap();
        let tx = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                    continue;
                };
                if v["event"] == "decision" {
                    let state = v["state"].as_str().unwrap_or("").to_string();
                    let _ = tx.send((player, state, v["t_ns"].as_u64().unwrap_or(0)));
                }
            }
        });
        children.push(child);
    }
    let transport = Transport::new("team-comms-bench").expect("iceoryx2 node");
    let mut whistles = transport
        .publisher::<WhistleEvent>()
        .expect("whistle publisher");
    let gc = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut packet = ControlPacket::new_game(24, 5, ROBOTS);
    let mut send = |state: State| {
        packet.state = state;
        packet.packet_number = packet.packet_number.wrapping_add(1);
        for p in &control {
            gc.send_to(&packet.encode().unwrap(), ("127.0.0.1", *p))
                .unwrap();
        }
    };
    // Let the robots start and see the game.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        send(State::Ready);
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut latencies_us: Vec<Vec<f64>> = vec![Vec::new(); usize::from(ROBOTS)];
    let mut missed = 0;
    for _ in 0..iterations {
        send(State::Ready);
        std::thread::sleep(Duration::from_millis(5));
        send(State::Set);
        std::thread::sleep(Duration::from_millis(20));
        while rx.try_recv().is_ok() {}
        let t0 = monotonic_ns();
        let e = WhistleEvent {
            start_ns: t0,
            end_ns: t0,
            confidence: 0.9,
            channel_mask: 0b1111,
            channels_used: 4,
            ..WhistleEvent::default()
        };
        whistles
            .publish(Header::captured(t0, 1), Stage::WhistleInference, t0, |w| {
                *w = e
            })
            .expect("publish whistle");
        let mut got = 0;
        let deadline = Instant::now() + Duration::from_millis(500);
        while got < ROBOTS && Instant::now() < deadline {
            if let Ok((player, state, t)) = rx.recv_timeout(Duration::from_millis(50))
                && state == "PLAYING"
            {
                latencies_us[usize::from(player - 1)].push((t.saturating_sub(t0)) as f64 / 1e3);
                got += 1;
            }
        }
        missed += usize::from(ROBOTS - got);
    }
    println!(
        "detection on robot 1 (iceoryx2) -> decision printed by each robot, {iterations} runs"
    );
    println!("| robot | path | n | p50 us | p90 us | p99 us | max us |");
    println!("|---|---|---|---|---|---|---|");
    for (i, l) in latencies_us.iter_mut().enumerate() {
        l.sort_by(f64::total_cmp);
        let q = |p: f64| {
            l.get(((l.len() as f64 - 1.0) * p).round() as usize)
                .copied()
        };
        let path = if i == 0 {
            "own (iceoryx2 -> logic)"
        } else {
            "teammate (+ UDP loopback)"
        };
        println!(
            "| {} | {path} | {} | {:.0} | {:.0} | {:.0} | {:.0} |",
            i + 1,
            l.len(),
            q(0.5).unwrap_or(f64::NAN),
            q(0.9).unwrap_or(f64::NAN),
            q(0.99).unwrap_or(f64::NAN),
            q(1.0).unwrap_or(f64::NAN)
        );
    }
    println!("missed decisions: {missed}");
    drop(children);
    refsense_transport::cleanup_dead_nodes(&refsense_transport::config().unwrap());
}
