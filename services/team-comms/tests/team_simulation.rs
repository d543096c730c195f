//! Five real `team-comms` processes on loopback (each robot on its own ports), a GameController
//! emitter sending real-format control packets and counting team messages like the real one,
//! whistles and gestures injected over loopback UDP, and 30 % receive loss in every robot; once
//! in each league's profile (SPL 2025: STANDBY and the ready gesture; HSL 2026: v19 packets, the
//! 10 s hidden kick-off, goals sent at once, `stopped` set plays with the kicking team shown).
//! Every child is killed when the test ends or fails; every wait has a hard deadline.

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use refsense_spl::{ControlPacket, League, SetPlay, State, StatusPacket, Variant};
use serde_json::Value;

const TEAM: u8 = 24;
const ROBOTS: u8 = 5;

/// Messages left late in the second half: twice the reserve (SPL 12 + 4/min, HSL 120 + 40/min:
/// 20 and 200 with 2 minutes left), so the budget rules bind.
fn budget(league: League) -> u16 {
    match league {
        League::Spl2025 => 40,
        League::Hsl2026 => 400,
    }
}

struct Robot {
    /// Stopped when the robot is dropped (also on a failing assertion).
    proc: refsense_tests::Proc,
    inject: String,
    events: Arc<Mutex<Vec<Value>>>,
    /// Reads the child's stdout into `events` until the child closes it.
    reader: Option<std::thread::JoinHandle<()>>,
}

/// The robots (each child stopped when dropped, so a failing assertion leaves no process
/// behind) and their config files.
struct Team {
    robots: Vec<Robot>,
    _dir: tempfile::TempDir,
}

fn free_port() -> u16 {
    refsense_tests::pipeline::free_udp_port()
}

struct Gc {
    packet: Mutex<ControlPacket>,
    stop: AtomicBool,
    /// Sizes of the team messages seen on the team monitor port.
    team_messages: Mutex<Vec<usize>>,
    /// (player, arrival) of valid status packets.
    status: Mutex<Vec<(u8, Instant)>>,
    invalid_status: Mutex<u32>,
    /// Lowest budget ever reported.
    lowest_budget: Mutex<i32>,
}

fn start_team(league: League, control_ports: &[u16], status_port: u16, monitor_port: u16) -> Team {
    let dir = tempfile::tempdir().unwrap();
    let team_ports: Vec<u16> = (0..ROBOTS).map(|_| free_port()).collect();
    let mut destinations: Vec<String> = team_ports
        .iter()
        .map(|p| format!("\"127.0.0.1:{p}\""))
        .collect();
    destinations.push(format!("\"127.0.0.1:{monitor_port}\""));
    let mut robots = Vec::new();
    for i in 0..usize::from(ROBOTS) {
        let player = i as u8 + 1;
        let inject = format!("127.0.0.1:{}", free_port());
        let config = format!(
            "league = \"{league}\"\nteam_number = {TEAM}\nplayer_number = {player}\n\
             players_per_team = {ROBOTS}\n\
             [network]\ncontrol_bind = \"127.0.0.1:{}\"\nstatus_port = {status_port}\n\
             status_rate_hz = 2.0\nteam_bind = \"127.0.0.1:{}\"\nteam_destinations = [{}]\n\
             [test]\nrx_drop_probability = 0.3\nrx_drop_seed = 7\ninject_bind = \"{inject}\"\n\
             print_events = true\nno_iceoryx = true\n",
            control_ports[i],
            team_ports[i],
            destinations.join(", ")
        );
        let path = dir.path().join(format!("robot{player}.toml"));
        std::fs::write(&path, config).unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_team-comms"));
        cmd.args(["run", "--config"])
            .arg(&path)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        let mut proc = refsense_tests::Proc::spawn(&format!("team-comms {player}"), cmd);
        let events = Arc::new(Mutex::new(Vec::new()));
        let out = proc.child.stdout.take().unwrap();
        let sink = events.clone();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    sink.lock().unwrap().push(v);
                }
            }
        });
        robots.push(Robot {
            proc,
            inject,
            events,
            reader: Some(reader),
        });
    }
    Team { robots, _dir: dir }
}

fn run_gc(gc: Arc<Gc>, socket: UdpSocket, monitor: UdpSocket, control_ports: Vec<u16>) {
    let s2 = socket.try_clone().unwrap();
    let g2 = gc.clone();
    // Status packets come back to the sender of the control packets.
    std::thread::spawn(move || {
        s2.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let mut buf = [0u8; 256];
        while !g2.stop.load(Ordering::Relaxed) {
            if let Ok((n, _)) = s2.recv_from(&mut buf) {
                match StatusPacket::parse(&buf[..n]) {
                    Ok(s) if s.team_number == TEAM => g2
                        .status
                        .lock()
                        .unwrap()
                        .push((s.player_number, Instant::now())),
                    _ => *g2.invalid_status.lock().unwrap() += 1,
                }
            }
        }
    });
    let g3 = gc.clone();
    // Like the real GameController: count the team's messages against its budget.
    std::thread::spawn(move || {
        monitor
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let mut buf = [0u8; 2048];
        while !g3.stop.load(Ordering::Relaxed) {
            if let Ok((n, _)) = monitor.recv_from(&mut buf) {
                g3.team_messages.lock().unwrap().push(n);
                let mut p = g3.packet.lock().unwrap();
                let left = i32::from(p.teams[0].message_budget) - 1;
                let mut low = g3.lowest_budget.lock().unwrap();
                *low = (*low).min(left);
                p.teams[0].message_budget = left.max(0) as u16;
            }
        }
    });
    std::thread::spawn(move || {
        while !gc.stop.load(Ordering::Relaxed) {
            let bytes = {
                let mut p = gc.packet.lock().unwrap();
                p.packet_number = p.packet_number.wrapping_add(1);
                p.encode().expect("the league's values")
            };
            for port in &control_ports {
                let _ = socket.send_to(&bytes, ("127.0.0.1", *port));
            }
            // Another game's packet on the same port: must be ignored.
            let league = gc.packet.lock().unwrap().league();
            let other = ControlPacket::new_game_in(league, 3, 4, 5)
                .encode()
                .expect("a new game encodes");
            let _ = socket.send_to(&other, ("127.0.0.1", control_ports[0]));
            std::thread::sleep(Duration::from_millis(500));
        }
    });
}

/// Asks a robot to stop (it prints its stats and exits 0).
fn sigterm(robot: &Robot) {
    // SAFETY: kill(2) on our own child's pid; no memory is shared.
    unsafe {
        libc::kill(robot.proc.pid() as i32, libc::SIGTERM);
    }
}

fn inject(robot: &Robot, line: &str) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.send_to(line.as_bytes(), &robot.inject).unwrap();
}

/// The latest decided state of a robot.
fn state_of(robot: &Robot) -> Option<String> {
    decision_of(robot).map(|d| d["state"].as_str().unwrap_or("?").to_string())
}

fn wait_until(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if ok() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    eprintln!("timed out after {timeout:?} waiting for {what}");
    false
}

/// Everything the robots printed (after asking them for their stats), for the failure message.
fn dump(robots: &[Robot]) -> String {
    for r in robots {
        sigterm(r);
    }
    std::thread::sleep(Duration::from_millis(500));
    let mut s = String::new();
    for (i, r) in robots.iter().enumerate() {
        for e in r.events.lock().unwrap().iter() {
            s.push_str(&format!("robot {}: {e}\n", i + 1));
        }
    }
    s
}

macro_rules! assert_waited {
    ($robots:expr, $($arg:tt)*) => {
        if !wait_until($($arg)*) {
            panic!("{}", dump($robots));
        }
    };
}

fn set_state(gc: &Gc, state: State) {
    gc.packet.lock().unwrap().state = state;
}

#[test]
fn five_robots_agree_on_referee_signals_despite_loss_within_the_budget_spl_2025() {
    simulate(League::Spl2025);
}

#[test]
fn five_robots_agree_on_referee_signals_despite_loss_within_the_budget_hsl_2026() {
    simulate(League::Hsl2026);
}

/// The latest decision of a robot.
fn decision_of(robot: &Robot) -> Option<Value> {
    robot
        .events
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|e| e["event"] == "decision")
        .cloned()
}

fn simulate(league: League) {
    let budget = budget(league);
    let control_ports: Vec<u16> = (0..ROBOTS).map(|_| free_port()).collect();
    let gc_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let status_port = gc_socket.local_addr().unwrap().port();
    let monitor = UdpSocket::bind("127.0.0.1:0").unwrap();
    let monitor_port = monitor.local_addr().unwrap().port();
    let mut packet = ControlPacket::new_game_in(league, TEAM, 5, ROBOTS);
    packet.teams[0].message_budget = budget;
    // Late in the second half: the reserve is half of the messages left.
    packet.first_half = false;
    packet.secs_remaining = 120;
    packet.state = State::Ready;
    let gc = Arc::new(Gc {
        packet: Mutex::new(packet),
        stop: AtomicBool::new(false),
        team_messages: Mutex::new(Vec::new()),
        status: Mutex::new(Vec::new()),
        invalid_status: Mutex::new(0),
        lowest_budget: Mutex::new(i32::from(budget)),
    });
    let team = start_team(league, &control_ports, status_port, monitor_port);
    let started = Instant::now();
    run_gc(gc.clone(), gc_socket, monitor, control_ports);
    let r = &team.robots;

    assert_waited!(
        r,
        "every robot to follow the GameController",
        Duration::from_secs(10),
        || { r.iter().all(|x| state_of(x).as_deref() == Some("READY")) }
    );
    set_state(&gc, State::Set);
    assert_waited!(r, "SET", Duration::from_secs(10), || {
        r.iter().all(|x| state_of(x).as_deref() == Some("SET"))
    });
    std::thread::sleep(Duration::from_millis(300));

    // One robot's false whistle (e.g. from the next field) does not move the team.
    inject(&r[2], r#"{"whistle":{"confidence":0.95}}"#);
    std::thread::sleep(Duration::from_secs(2));
    for (i, x) in r.iter().enumerate() {
        assert_eq!(state_of(x).as_deref(), Some("SET"), "robot {} moved", i + 1);
    }

    // The real kick-off whistle: four of five robots hear it.
    for i in [0, 1, 3, 4] {
        inject(&r[i], r#"{"whistle":{"confidence":0.9}}"#);
    }
    assert_waited!(
        r,
        "the team to agree on PLAYING",
        Duration::from_secs(5),
        || { r.iter().all(|x| state_of(x).as_deref() == Some("PLAYING")) }
    );
    for x in r {
        let events = x.events.lock().unwrap();
        let d = events
            .iter()
            .rev()
            .find(|e| e["event"] == "decision")
            .unwrap();
        assert_eq!(d["gc_state"], "SET", "decided ahead of the GameController");
        assert!(["own_signal", "teammates"].contains(&d["source"].as_str().unwrap()));
        assert!(d["expected_gc_confirmation_ns"].as_u64().unwrap() > 0);
    }

    // The GameController confirms (SPL 15 s, HSL 10 s after the whistle; sooner here).
    set_state(&gc, State::Playing);
    assert_waited!(
        r,
        "the GameController's confirmation",
        Duration::from_secs(5),
        || {
            r.iter().all(|x| {
                x.events
                    .lock()
                    .unwrap()
                    .iter()
                    .rev()
                    .find(|e| e["event"] == "decision")
                    .is_some_and(|d| d["source"] == "game_controller" && d["state"] == "PLAYING")
            })
        }
    );
    match league {
        League::Spl2025 => ready_gesture_in_standby(&gc, r),
        League::Hsl2026 => hsl_whistles_and_set_plays(&gc, r),
    }

    for x in r {
        sigterm(x);
    }
    let elapsed = started.elapsed();
    let mut team = team;
    for (i, x) in team.robots.iter_mut().enumerate() {
        let end = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(status) = x.proc.child.try_wait().unwrap() {
                assert!(status.success(), "robot {} exited with {status}", i + 1);
                // Its last lines (the final stats) are read once the reader sees the pipe close.
                if let Some(reader) = x.reader.take() {
                    reader.join().expect("stdout reader");
                }
                break;
            }
            assert!(Instant::now() < end, "robot {} did not stop", i + 1);
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    gc.stop.store(true, Ordering::Relaxed);

    let max_bytes = league.team_message_max_bytes();
    let sizes = gc.team_messages.lock().unwrap().clone();
    assert!(!sizes.is_empty());
    assert!(sizes.iter().all(|&n| n <= max_bytes), "{sizes:?}");
    let lowest = *gc.lowest_budget.lock().unwrap();
    assert!(lowest >= 0, "budget exceeded: {lowest}");
    assert!(
        sizes.len() <= usize::from(budget),
        "{} messages for a budget of {budget}",
        sizes.len()
    );
    // Robots' own view: every message they sent was valid and within budget.
    for x in &team.robots {
        let events = x.events.lock().unwrap();
        for e in events.iter().filter(|e| e["event"] == "team_sent") {
            assert!(e["bytes"].as_u64().unwrap() as usize <= max_bytes);
        }
        assert!(
            events.iter().any(|e| e["event"] == "stats"),
            "final stats line"
        );
    }
    // Status packets: valid, at most 2 per second per robot, and flowing.
    assert_eq!(*gc.invalid_status.lock().unwrap(), 0);
    let status = gc.status.lock().unwrap();
    for p in 1..=ROBOTS {
        let times: Vec<Instant> = status.iter().filter(|s| s.0 == p).map(|s| s.1).collect();
        assert!(
            times.len() >= 3,
            "player {p}: {} status packets",
            times.len()
        );
        assert!(
            times.len() as f64 <= 2.0 * elapsed.as_secs_f64() + 1.0,
            "player {p} sent status too often"
        );
    }
    // Another team's control packets were dropped and counted by robot 1.
    let events = team.robots[0].events.lock().unwrap();
    let stats = events.iter().find(|e| e["event"] == "stats").unwrap();
    assert!(stats["stats"]["control_other_team"].as_u64().unwrap() > 0);
}

/// HSL: a whistle in PLAYING is not a goal the team acts on (the GameController sends goals
/// at once); a throw-in stops play and shows the kicking team, which the decision carries,
/// and a kick-in gesture does not overrule it.
fn hsl_whistles_and_set_plays(gc: &Gc, r: &[Robot]) {
    for i in [0, 1, 3, 4] {
        inject(&r[i], r#"{"whistle":{"confidence":0.9}}"#);
    }
    std::thread::sleep(Duration::from_secs(2));
    for (i, x) in r.iter().enumerate() {
        assert_eq!(
            state_of(x).as_deref(),
            Some("PLAYING"),
            "robot {} moved",
            i + 1
        );
    }
    {
        let mut p = gc.packet.lock().unwrap();
        p.set_play = SetPlay::ThrowIn;
        p.kicking_team = 5;
        p.variant = Variant::Hsl2026 {
            division: refsense_spl::Division::Small,
            stopped: true,
        };
    }
    let throw_in = |x: &Robot| {
        decision_of(x).is_some_and(|d| {
            d["stopped"] == true
                && d["set_play"] == u64::from(SetPlay::ThrowIn.code())
                && d["kicking_team"] == 5
        })
    };
    assert_waited!(r, "the stopped throw-in", Duration::from_secs(10), || {
        r.iter().all(throw_in)
    });
    inject(
        &r[1],
        r#"{"gesture":{"kind":"kick_in_left","probability":0.95}}"#,
    );
    inject(&r[1], r#"{"gesture":{"kind":"ready","probability":0.95}}"#);
    std::thread::sleep(Duration::from_secs(1));
    for (i, x) in r.iter().enumerate() {
        assert!(throw_in(x), "robot {}: {:?}", i + 1, decision_of(x));
    }
}

/// SPL: a ready gesture in STANDBY (after a goal the flow is READY again, but STANDBY is where
/// the ready gesture lives) moves the team, the first mover first.
fn ready_gesture_in_standby(gc: &Gc, r: &[Robot]) {
    set_state(gc, State::Standby);
    assert_waited!(r, "STANDBY", Duration::from_secs(10), || {
        r.iter().all(|x| state_of(x).as_deref() == Some("STANDBY"))
    });
    std::thread::sleep(Duration::from_millis(300));
    // Two robots see the ready gesture.
    inject(&r[1], r#"{"gesture":{"kind":"ready","probability":0.9}}"#);
    inject(&r[3], r#"{"gesture":{"kind":"ready","probability":0.8}}"#);
    let ready = |x: &Robot| state_of(x).as_deref() == Some("READY");
    // Player 5 is the sacrificial first mover; the rest follow 3 s later. Under 30 % loss a
    // robot may miss all 3 copies of both announcements (< 0.1 %), so 4 of 5 are required.
    wait_until("the team to walk in", Duration::from_secs(6), || {
        r.iter().all(ready)
    });
    let walked: Vec<usize> = (0..r.len()).filter(|&i| ready(&r[i])).collect();
    assert!(walked.len() >= 4, "only {walked:?} walked in\n{}", dump(r));
    let ready_at = |x: &Robot| {
        x.events
            .lock()
            .unwrap()
            .iter()
            .find(|e| {
                e["event"] == "decision" && e["state"] == "READY" && e["gc_state"] == "STANDBY"
            })
            .and_then(|e| e["t_ns"].as_u64())
    };
    if let Some(first) = ready_at(&r[4]) {
        for x in &r[..4] {
            if let Some(t) = ready_at(x) {
                assert!(
                    t > first + 2_000_000_000,
                    "a follower moved with the first mover"
                );
            }
        }
    }
}
