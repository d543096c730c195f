//! The iceoryx2 side of the real binary: a whistle published on `refsense/whistle/event`
//! reaches team-comms, and its decision comes back on `refsense/team/decision` with the latency
//! header carried through. One robot alone on the field acts on its own whistle. Runs on a
//! private iceoryx2 prefix; the child is stopped on every exit path.

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use refsense_msgs::{
    DecisionSource, GameState, GameStateDecision, Header, Stage, WhistleEvent, monotonic_ns,
};
use refsense_spl::{ControlPacket, State};
use refsense_transport::Transport;

#[test]
fn a_whistle_event_over_iceoryx2_comes_back_as_a_published_decision() {
    let prefix = format!("rstc{}_", std::process::id());
    // SAFETY: this test binary has a single test and sets the variable before any thread that
    // reads the environment exists; the child gets the same prefix.
    unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, &prefix) };
    let control_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let team_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let status_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("robot.toml");
    std::fs::write(
        &config,
        format!(
            "team_number = 24\nplayer_number = 1\nplayers_per_team = 1\n[network]\n\
             control_bind = \"127.0.0.1:{control_port}\"\nteam_bind = \"127.0.0.1:{team_port}\"\n\
             team_destinations = [\"127.0.0.1:{team_port}\"]\nstatus_port = {status_port}\n"
        ),
    )
    .unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_team-comms"));
    cmd.args(["run", "--config"])
        .arg(&config)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null());
    // Stopped (SIGTERM, so it removes its iceoryx2 resources) on every exit path.
    let _team_comms = refsense_tests::Proc::spawn("team-comms", cmd);

    let transport = Transport::new("team-comms-test").unwrap();
    let mut whistles = transport.publisher::<WhistleEvent>().unwrap();
    let decisions = transport.subscriber::<GameStateDecision>().unwrap();
    let gc = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut packet = ControlPacket::new_game(24, 5, 1);
    let mut send = |state: State| {
        packet.state = state;
        packet.packet_number = packet.packet_number.wrapping_add(1);
        gc.send_to(&packet.encode().unwrap(), ("127.0.0.1", control_port))
            .unwrap();
    };

    let deadline = Instant::now() + Duration::from_secs(20);
    let mut latest: Option<(Header, GameStateDecision)> = None;
    let receive = |latest: &mut Option<(Header, GameStateDecision)>| {
        while let Some(s) = decisions.receive() {
            *latest = Some((*s.header(), *s.payload()));
        }
    };
    // Wait for the robot to follow the GameController into SET.
    loop {
        assert!(Instant::now() < deadline, "no SET decision: {latest:?}");
        send(State::Set);
        std::thread::sleep(Duration::from_millis(100));
        receive(&mut latest);
        if latest.is_some_and(|(_, d)| d.state == GameState::Set as u8) {
            break;
        }
    }
    let t0 = monotonic_ns();
    whistles
        .publish(
            Header::captured(t0, 9),
            Stage::WhistleInference,
            t0,
            |w: &mut WhistleEvent| {
                *w = WhistleEvent {
                    start_ns: t0,
                    end_ns: t0,
                    confidence: 0.9,
                    channel_mask: 0b1111,
                    channels_used: 4,
                    ..WhistleEvent::default()
                }
            },
        )
        .unwrap();
    loop {
        assert!(Instant::now() < deadline, "no PLAYING decision: {latest:?}");
        std::thread::sleep(Duration::from_millis(20));
        receive(&mut latest);
        if latest.is_some_and(|(_, d)| d.state == GameState::Playing as u8) {
            break;
        }
    }
    let (header, d) = latest.unwrap();
    assert_eq!(d.gc_state, GameState::Set as u8);
    assert_eq!(d.source, DecisionSource::OwnSignal as u8);
    assert_eq!(d.since_ns, t0);
    assert_eq!(d.expected_gc_confirmation_ns, t0 + 15_000_000_000);
    assert_eq!(d.supporters_mask, 1);
    // The latency header went through: capture time and both stages.
    assert_eq!(header.capture_ns, t0);
    assert_eq!(header.stream_id, 9);
    let stages: Vec<Option<Stage>> = header.stages().iter().map(|s| s.stage()).collect();
    assert_eq!(
        stages,
        [Some(Stage::WhistleInference), Some(Stage::TeamComms)]
    );
}
