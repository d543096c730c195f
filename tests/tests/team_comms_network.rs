//! Who may talk to team-comms, over real UDP sockets on loopback: control packets count only
//! for our own team and only on the control port, team messages only from our team and only
//! on the team port; everything else is dropped and counted. A flood of hostile packets on
//! both ports (junk, other teams, a teammate announcing whistles in the future and kick-ins
//! without end) neither stops it nor grows its memory, and it still answers the
//! GameController afterwards. A silent GameController: team-comms keeps running on the last
//! state it was told and follows the GameController again when it comes back.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use refsense_spl::{
    ControlKind, ControlPacket, GestureAnnouncement, GestureKind, State, TeamMessage,
};
use refsense_tests::jsonl::{LiveLines, stat};
use refsense_tests::pipeline::{TEAM, TeamPorts};
use refsense_tests::probe::proc_sample;
use refsense_tests::status::StatusListener;
use refsense_tests::{team, wait_for};

fn teammate(player: u8, counter: u16, whistle_ms: i32, gesture: bool) -> Vec<u8> {
    let mut m = team::whistle_message(TEAM, player, counter, whistle_ms, 0.9);
    m.gesture = gesture.then_some(GestureAnnouncement {
        offset_ms: i32::from(counter % 1000),
        probability: 0.9,
        kind: GestureKind::KickInOwnTeam,
    });
    m.encode().unwrap()
}

#[test]
fn team_comms_drops_and_counts_foreign_and_hostile_packets_and_survives_a_flood() {
    let dir = tempfile::tempdir().unwrap();
    let ports = TeamPorts::free();
    let (control_port, status_port, team_port, sink_port) =
        (ports.control, ports.status, ports.team, ports.sink);
    let config = dir.path().join("robot.toml");
    std::fs::write(
        &config,
        ports.config(
            "127.0.0.1",
            "",
            "[test]\nprint_events = true\nstats_interval_ms = 100\nno_iceoryx = true\n",
        ),
    )
    .unwrap();
    let status = StatusListener::on(SocketAddr::from(([127, 0, 0, 1], status_port)), TEAM);
    let _sink = UdpSocket::bind(("127.0.0.1", sink_port)).unwrap();
    let (mut tc, lines) =
        LiveLines::start("team-comms", &["run", "--config", config.to_str().unwrap()]);
    let pid = tc.pid();
    let gc = UdpSocket::bind("127.0.0.1:0").unwrap();
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    let control = ("127.0.0.1", control_port);
    let team = ("127.0.0.1", team_port);
    std::thread::sleep(Duration::from_millis(300));
    assert!(tc.is_running(), "team-comms did not start");

    // Another game's GameController: dropped, no answer.
    let other = ControlPacket::new_game(3, 4, 5);
    for _ in 0..20 {
        gc.send_to(&other.encode().unwrap(), control).unwrap();
    }
    lines.stats_when("another game's GameController", |v| {
        stat(v, "control_other_team") == 20 && stat(v, "control_accepted") == 0
    });
    std::thread::sleep(Duration::from_millis(1200));
    assert_eq!(status.count(), 0, "answered another team's GameController");

    // Ours: it answers with status packets.
    let mut packet = ControlPacket::new_game(TEAM, 5, 5);
    packet.state = State::Playing;
    let send_gc = |packet: &mut ControlPacket| {
        gc.send_to(&packet.encode().unwrap(), control).unwrap();
        packet.packet_number = packet.packet_number.wrapping_add(1);
    };
    send_gc(&mut packet);
    assert!(
        wait_for(Duration::from_secs(3), || (status.count() > 0)
            .then_some(()))
        .is_some(),
        "no status packet for our own GameController"
    );
    lines.stats_when("our GameController", |v| stat(v, "control_accepted") == 1);

    // The wrong senders and the wrong ports.
    let foreign = TeamMessage {
        team_number: 5,
        ..TeamMessage::parse(&teammate(2, 0, 0, false)).unwrap()
    }
    .encode()
    .unwrap();
    let mut monitor = packet;
    monitor.kind = ControlKind::Monitor;
    for i in 0..10u16 {
        peer.send_to(&foreign, team).unwrap(); // other team: team_other_team
        peer.send_to(b"not a team message", team).unwrap(); // team_invalid
        peer.send_to(&packet.encode().unwrap(), team).unwrap(); // control on the team port: team_invalid
        peer.send_to(&teammate(1, i, 0, false), team).unwrap(); // own number: team_own_echo
        peer.send_to(&teammate(2, i, 0, false), control).unwrap(); // team msg on the control port
        gc.send_to(&monitor.encode().unwrap(), control).unwrap(); // monitor packet: control_invalid
    }
    let s = lines.stats_when("the wrong senders and ports", |v| {
        stat(v, "team_other_team") == 10
            && stat(v, "team_invalid") == 20
            && stat(v, "team_own_echo") == 10
            && stat(v, "control_invalid") == 20
    });
    assert_eq!(stat(&s, "team_accepted"), 0, "{s}");
    assert_eq!(stat(&s, "control_accepted"), 1, "{s}");
    for i in 0..3u16 {
        peer.send_to(&teammate(2, 100 + i, -5, false), team)
            .unwrap(); // a real teammate
    }
    lines.stats_when("a real teammate", |v| stat(v, "team_accepted") == 3);

    // The flood: two senders as fast as they can for 3 s, one per port.
    let rss_before = proc_sample(pid).unwrap().rss_kib;
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let mut floods = Vec::new();
    for target in [team_port, control_port] {
        let (stop, sent) = (stop.clone(), sent.clone());
        floods.push(std::thread::spawn(move || {
            let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
            let other = ControlPacket::new_game(3, 4, 5).encode().unwrap();
            let mut i: u32 = 0;
            while !stop.load(Ordering::Relaxed) {
                let bytes = match i % 4 {
                    // A teammate announcing whistles ever further in the future and kick-ins
                    // without end: must not pile up in its memory.
                    0 | 1 => teammate(
                        2,
                        i as u16,
                        (i as i32).wrapping_mul(1500).rem_euclid(i32::MAX),
                        true,
                    ),
                    2 => other.to_vec(),
                    _ => vec![(i % 251) as u8; (i % 200) as usize],
                };
                if socket.send_to(&bytes, ("127.0.0.1", target)).is_ok() {
                    sent.fetch_add(1, Ordering::Relaxed);
                }
                i = i.wrapping_add(1);
            }
        }));
    }
    let mut rss_max = rss_before;
    let flood_start = Instant::now();
    while flood_start.elapsed() < Duration::from_secs(3) {
        assert!(tc.is_running(), "team-comms exited during the flood");
        rss_max = rss_max.max(proc_sample(pid).map_or(0, |s| s.rss_kib));
        if flood_start.elapsed().as_millis() % 500 < 20 {
            send_gc(&mut packet);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    stop.store(true, Ordering::Relaxed);
    for f in floods {
        f.join().unwrap();
    }
    let flood_sent = sent.load(Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(500));
    let rss_after = proc_sample(pid).unwrap().rss_kib;
    assert!(tc.is_running(), "team-comms exited after the flood");
    assert!(
        rss_max < rss_before + 16 * 1024,
        "RSS grew from {rss_before} to {rss_max} KiB during the flood"
    );

    // The flood was read and dropped: team messages from the teammate with a future whistle
    // (or a replayed counter), junk on both ports, another game's packets.
    let s = lines.stats_when("the flood", |v| {
        stat(v, "team_future") + stat(v, "team_replayed") > 0
            && stat(v, "team_invalid") > 20
            && stat(v, "control_other_team") > 20
    });
    assert_eq!(stat(&s, "team_accepted"), 3, "the flood was accepted: {s}");

    // It still serves the GameController.
    let answered = status.count();
    send_gc(&mut packet);
    assert!(
        wait_for(Duration::from_secs(3), || {
            (status.count() > answered).then_some(())
        })
        .is_some(),
        "no status packet after the flood"
    );

    // A silent GameController for 6 s: team-comms stays up on the last state (and keeps
    // answering the last address it knows, as the GameController may come back); when the
    // GameController comes back with a new state, the decision follows it.
    let silent_from = status.count();
    std::thread::sleep(Duration::from_secs(6));
    assert!(
        tc.is_running(),
        "team-comms exited with the GameController silent"
    );
    let status_while_silent = status.count() - silent_from;
    assert!(
        status_while_silent >= 8,
        "status packets stopped while the GameController was silent: {status_while_silent} in 6 s at 2/s"
    );
    assert_eq!(
        lines.latest("decision").expect("a decision")["gc_state"],
        "PLAYING",
        "the last state was not kept while the GameController was silent"
    );
    packet.state = State::Ready;
    send_gc(&mut packet);
    std::thread::sleep(Duration::from_millis(500));

    tc.terminate();
    assert!(tc.wait(Duration::from_secs(5)).success());
    let last_decision = lines.latest("decision").expect("a decision");
    assert_eq!(last_decision["gc_state"], "READY", "{last_decision}");
    let s = lines.latest("stats").expect("the final stats");
    let counted: u64 = [
        "control_accepted",
        "control_invalid",
        "control_other_team",
        "team_accepted",
        "team_invalid",
        "team_other_team",
        "team_own_echo",
        "team_future",
        "team_replayed",
    ]
    .iter()
    .map(|k| stat(&s, k))
    .sum();
    // What the kernel's socket buffers dropped never reached team-comms; what did was counted.
    assert!(
        counted > 100 && counted <= flood_sent + 200,
        "counted {counted} of {flood_sent} flood datagrams: {s}"
    );
    eprintln!(
        "flood: {flood_sent} datagrams in 3 s; team-comms counted {counted} datagrams in all \
         (the rest never left the kernel's socket buffer); RSS {rss_before} -> max {rss_max} -> \
         {rss_after} KiB; {status_while_silent} status packets while the GameController was \
         silent 6 s"
    );
}
