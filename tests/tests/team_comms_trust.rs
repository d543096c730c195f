//! Trust on the wire, over real UDP sockets on loopback with several source addresses
//! (127.0.0.x: every one of them is this machine's loopback): one team-comms (player 1),
//! its GameController on 127.0.0.10, teammates 2 and 3 on 127.0.0.2 and 127.0.0.3 (a
//! `trust.teammate_addresses` table), and hostile hosts elsewhere. Each case asserts its own
//! counters as soon as it is over (team-comms prints its counters every 100 ms):
//! - a spoofed GameController on another host changes neither the decision nor where status
//!   packets go;
//! - teammates' numbers from a foreign address move nobody;
//! - a flood of fake and replayed teammates leaves the budget and our own announcement intact,
//!   and the real teammates still move the team;
//! - a silent GameController: the last state and the budget are kept and status packets keep
//!   flowing to it; after `gc_silence_ms` a restarted GameController on a new host is
//!   followed.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::time::Duration;

use refsense_spl::{ControlPacket, State};
use refsense_tests::jsonl::{LiveLines, stat};
use refsense_tests::pipeline::{TEAM, TeamPorts, free_udp_port};
use refsense_tests::status::StatusListener;
use refsense_tests::{team, wait_for};

fn host(last: u8) -> IpAddr {
    IpAddr::V4(Ipv4Addr::new(127, 0, 0, last))
}

fn socket_on(last: u8) -> UdpSocket {
    UdpSocket::bind(SocketAddr::new(host(last), 0))
        .unwrap_or_else(|e| panic!("cannot bind 127.0.0.{last}: {e}"))
}

fn whistle_message(player: u8, counter: u16) -> Vec<u8> {
    team::whistle_message(TEAM, player, counter, -50, 0.95)
        .encode()
        .unwrap()
}

fn decided_state(lines: &LiveLines) -> String {
    lines
        .latest("decision")
        .map_or(String::new(), |d| d["state"].as_str().unwrap().to_owned())
}

#[test]
fn team_comms_listens_only_to_its_game_controller_and_its_teammates() {
    let dir = tempfile::tempdir().unwrap();
    let ports = TeamPorts::free();
    let inject_port = free_udp_port();
    let (control_port, status_port, team_port, sink_port) =
        (ports.control, ports.status, ports.team, ports.sink);
    let config = dir.path().join("robot.toml");
    std::fs::write(
        &config,
        ports.config(
            "0.0.0.0",
            "players_per_team = 3\n",
            &format!(
                "[budget]\nwhistle_refractory_ms = 0\n\
                 [trust]\ngc_silence_ms = 2000\nteammates = \"table\"\n\
                 teammate_addresses = {{ 2 = \"127.0.0.2\", 3 = \"127.0.0.3\" }}\n\
                 [test]\nprint_events = true\nstats_interval_ms = 100\nno_iceoryx = true\n\
                 inject_bind = \"127.0.0.1:{inject_port}\"\n"
            ),
        ),
    )
    .unwrap();
    let real_status = StatusListener::on(SocketAddr::new(host(10), status_port), TEAM);
    let spoof_status = StatusListener::on(SocketAddr::new(host(66), status_port), TEAM);
    let restarted_status = StatusListener::on(SocketAddr::new(host(11), status_port), TEAM);
    let _sink = UdpSocket::bind(("127.0.0.1", sink_port)).unwrap();
    let (mut tc, lines) =
        LiveLines::start("team-comms", &["run", "--config", config.to_str().unwrap()]);
    let control = SocketAddr::from(([127, 0, 0, 1], control_port));
    let team = SocketAddr::from(([127, 0, 0, 1], team_port));
    let inject = SocketAddr::from(([127, 0, 0, 1], inject_port));
    lines.stats_when("start-up", |_| true);
    assert!(tc.is_running(), "team-comms did not start");

    // Our GameController on 127.0.0.10: SET, a budget of 100. It is pinned, answered.
    let gc = socket_on(10);
    let mut packet = ControlPacket::new_game(TEAM, 5, 3);
    packet.state = State::Set;
    packet.teams[0].message_budget = 100;
    let send_gc = |socket: &UdpSocket, packet: &mut ControlPacket| {
        socket.send_to(&packet.encode().unwrap(), control).unwrap();
        packet.packet_number = packet.packet_number.wrapping_add(1);
    };
    for _ in 0..3 {
        send_gc(&gc, &mut packet);
        std::thread::sleep(Duration::from_millis(100));
    }
    lines.stats_when("the real GameController", |v| {
        stat(v, "control_accepted") == 3 && v["budget_left"] == 100
    });
    assert_eq!(decided_state(&lines), "SET");
    assert!(
        wait_for(Duration::from_secs(2), || (real_status.count() > 0)
            .then_some(()))
        .is_some(),
        "no status packet to the real GameController"
    );

    // 1. A spoofed GameController on 127.0.0.66 says FINISHED with no budget left.
    let spoofer = socket_on(66);
    let mut fake = packet;
    fake.state = State::Finished;
    fake.teams[0].message_budget = 0;
    for _ in 0..10 {
        send_gc(&spoofer, &mut fake);
        std::thread::sleep(Duration::from_millis(20));
    }
    send_gc(&gc, &mut packet);
    let s = lines.stats_when("the spoofed GameController", |v| {
        stat(v, "control_foreign_sender") == 10 && stat(v, "control_accepted") == 4
    });
    assert_eq!(s["budget_left"], 100, "the spoofer's budget was taken: {s}");
    assert_eq!(
        decided_state(&lines),
        "SET",
        "the spoofer moved the decision"
    );
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(
        spoof_status.count(),
        0,
        "status packets went to the spoofer"
    );

    // 2. Teammates 2 and 3 announcing a whistle from a foreign host (127.0.0.99): the two
    //    would meet the consensus, but nobody moves.
    let fake_mates = socket_on(99);
    for c in 0..5 {
        fake_mates.send_to(&whistle_message(2, c), team).unwrap();
        fake_mates.send_to(&whistle_message(3, c), team).unwrap();
    }
    let s = lines.stats_when("fake teammates", |v| stat(v, "team_wrong_address") == 10);
    assert_eq!(stat(&s, "team_accepted"), 0, "{s}");
    assert_eq!(
        decided_state(&lines),
        "SET",
        "fake teammates moved the decision"
    );

    // 3. A flood: thousands of fake teammates, and a real teammate's message replayed (from
    //    its own address). The budget stays; then our own whistle is announced, and with the
    //    real teammate 2 the team moves to PLAYING.
    let mate2 = socket_on(2);
    let replayed = whistle_message(2, 500);
    mate2.send_to(&replayed, team).unwrap();
    for c in 0..2_000u16 {
        let _ = fake_mates.send_to(&whistle_message(3, c), team);
        let _ = mate2.send_to(&replayed, team);
        if c % 200 == 0 {
            send_gc(&gc, &mut packet);
        }
    }
    let s = lines.stats_when("the flood", |v| {
        stat(v, "team_wrong_address") + stat(v, "team_replayed") >= 200
            && stat(v, "team_accepted") == 1
    });
    assert_eq!(s["budget_left"], 100, "the flood spent our budget: {s}");
    assert_eq!(
        decided_state(&lines),
        "SET",
        "one teammate's replayed whistle moved the team"
    );
    // Let the replayed whistle's consensus window (1 s) pass.
    std::thread::sleep(Duration::from_millis(1_200));
    send_gc(&gc, &mut packet);
    let sent_before = lines.count("team_sent");
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .send_to(br#"{"whistle":{"confidence":0.95,"age_ms":50}}"#, inject)
        .unwrap();
    mate2.send_to(&whistle_message(2, 501), team).unwrap();
    assert!(
        wait_for(Duration::from_secs(3), || (decided_state(&lines)
            == "PLAYING")
            .then_some(()))
        .is_some(),
        "our whistle and the real teammate's did not move the team: {:?}",
        lines.latest("stats")
    );
    assert!(
        lines.count("team_sent") > sent_before,
        "our own announcement was refused after the flood"
    );

    // 4. The GameController falls silent (1.5 s, less than gc_silence_ms): the last state and
    //    the budget are kept, status packets keep going to it, and a new host is refused.
    packet.state = State::Playing;
    send_gc(&gc, &mut packet);
    assert!(
        wait_for(Duration::from_secs(3), || lines.latest("decision").filter(
            |d| d["source"] == "game_controller" && d["state"] == "PLAYING"
        ))
        .is_some(),
        "the GameController's PLAYING was not followed"
    );
    let budget = lines.stats_when("before the silence", |_| true)["budget_left"].clone();
    let answered = real_status.count();
    std::thread::sleep(Duration::from_millis(1_500));
    let s = lines.stats_when("the silence", |_| true);
    assert!(
        tc.is_running(),
        "team-comms exited with the GameController silent"
    );
    assert_eq!(s["budget_left"], budget, "the budget changed while silent");
    assert_eq!(decided_state(&lines), "PLAYING");
    assert!(
        real_status.count() >= answered + 2,
        "status packets stopped while the GameController was silent ({} -> {})",
        answered,
        real_status.count()
    );
    let restarted = socket_on(11);
    let mut new_game = packet;
    new_game.state = State::Ready;
    send_gc(&restarted, &mut new_game);
    let foreign_before = stat(&s, "control_foreign_sender");
    lines.stats_when("a new host while the pinned one may come back", |v| {
        stat(v, "control_foreign_sender") == foreign_before + 1
    });
    assert_eq!(decided_state(&lines), "PLAYING");

    // 5. Silent longer than gc_silence_ms: the restarted GameController on 127.0.0.11 is the
    //    GameController now, its state is followed and status packets go to it.
    std::thread::sleep(Duration::from_millis(800));
    send_gc(&restarted, &mut new_game);
    assert!(
        wait_for(Duration::from_secs(3), || (decided_state(&lines)
            == "READY")
            .then_some(()))
        .is_some(),
        "the restarted GameController was not followed"
    );
    assert!(
        wait_for(Duration::from_secs(3), || (restarted_status.count() > 0)
            .then_some(()))
        .is_some(),
        "no status packet to the restarted GameController"
    );

    tc.terminate();
    assert!(tc.wait(Duration::from_secs(5)).success());
}
