//! The C++ example (`examples/cpp/follow.cpp`), built here with the system's C++ compiler
//! against `include/refsense_client.h` and `librefsense_client.so`, follows the live pipeline
//! as a team's framework would, all separate processes over iceoryx2 and loopback UDP:
//!
//! 1. A GameController says SET; a whistle WAV through `capture` -> `audio-feature` ->
//!    `whistle-inference` -> `team-comms` becomes a whistle event and a PLAYING decision
//!    (the robot's own signal) in the C++ program, each with its latency since capture.
//! 2. Kick-in with the kicking team hidden: the referee's held arm (real frames through
//!    `capture --images` -> `pose-inference`) points to the robot's left. The C++ program
//!    publishes the robot's pose; facing the right sideline (θ = -90°) the arm points at the
//!    opponent's goal and the decision gives the kick to our team; at the next kick-in, facing
//!    the other sideline (θ = +90°), the same gesture gives it to the opponent.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use refsense_spl::{KICKING_TEAM_NONE, SetPlay, State};
use refsense_tests::jsonl::LiveLines;
use refsense_tests::pipeline::{Fixture, GameController, OPPONENT, Options, TEAM, models_dir};
use refsense_tests::{Proc, bin_dir, isolate, wait_for};
use serde_json::Value;

const CRATE: &str = env!("CARGO_MANIFEST_DIR");

/// How the example links the library.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Link {
    Shared,
    Static,
}

/// Compiles the example against the header and the library next to the binaries.
fn build_example(out: &Path, link: Link) -> PathBuf {
    let lib_dir = bin_dir();
    let lib = lib_dir.join(match link {
        Link::Shared => "librefsense_client.so",
        Link::Static => "librefsense_client.a",
    });
    assert!(
        lib.is_file(),
        "{} missing: `cargo build -p refsense-client` makes it",
        lib.display()
    );
    let exe = out.join(format!("follow-{link:?}"));
    let compiler = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    let mut cmd = Command::new(&compiler);
    cmd.args(["-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(Path::new(CRATE).join("include"))
        .arg(Path::new(CRATE).join("examples/cpp/follow.cpp"));
    match link {
        Link::Shared => cmd
            .arg("-L")
            .arg(&lib_dir)
            .arg("-lrefsense_client")
            .arg(format!("-Wl,-rpath,{}", lib_dir.display())),
        // What the Rust standard library needs from the system (the README lists it).
        Link::Static => cmd.arg(&lib).args(["-lpthread", "-ldl", "-lm", "-lrt"]),
    };
    let status = cmd.arg("-o").arg(&exe).status().unwrap_or_else(|e| {
        panic!("running the C++ compiler `{compiler}` ({e}): scripts/setup.sh installs g++")
    });
    assert!(status.success(), "{compiler} failed to build follow.cpp");
    exe
}

/// The kick-in frames of `gesture_event.rs` (a person raising the right arm to image-left and
/// holding it), copied so `capture` can replay them.
fn kick_in_frames(dir: &Path) {
    let src = Path::new(CRATE).join("../../models/movenet/testdata/kick_in_cam02");
    std::fs::create_dir_all(dir).unwrap();
    let mut n = 0;
    for e in std::fs::read_dir(&src).unwrap_or_else(|e| panic!("{}: {e}", src.display())) {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "jpg") {
            std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
            n += 1;
        }
    }
    assert_eq!(n, 19, "f008..f026 in {}", src.display());
}

struct Follow {
    proc: Proc,
    stdin: std::process::ChildStdin,
    lines: LiveLines,
}

impl Follow {
    fn send(&mut self, command: &str) {
        writeln!(self.stdin, "{command}").expect("writing to follow's stdin");
        self.stdin.flush().unwrap();
    }

    /// Waits for a line of `event` that satisfies `ok` and returns it.
    fn expect(&self, what: &str, secs: u64, ok: impl Fn(&Value) -> bool) -> Value {
        wait_for(Duration::from_secs(secs), || self.lines.find(|v| ok(v))).unwrap_or_else(|| {
            panic!(
                "{what}: not within {secs} s; follow printed {:#?}",
                self.lines.all()
            )
        })
    }
}

fn decision(v: &Value) -> Option<&Value> {
    (v["event"] == "decision").then_some(v)
}

#[test]
fn the_cpp_example_follows_a_whistle_to_a_decision_and_its_pose_turns_the_kick_in() {
    let _prefix = isolate("client-cpp");
    let f = Fixture::new(&Options::default());
    let exe = build_example(f.dir.path(), Link::Shared);
    let gc = GameController::start(&f, State::Set);
    // One robot on the network: its own whistle is enough to act on.
    let mut config = std::fs::read_to_string(&f.team_config).unwrap();
    config.push_str("[whistle]\nmin_robots = 1\n");
    std::fs::write(&f.team_config, config).unwrap();
    let team = f.team_config.to_str().unwrap();
    let _team_comms = Proc::start_ready("team-comms", &["run", "--config", team], None);
    let models = models_dir();
    let _features = Proc::start_ready("audio-feature", &[], None);
    let whistle_model = models.join("whistle/whistle-ckcnn-tiny.onnx");
    let _whistle = Proc::start_ready(
        "whistle-inference",
        &["--model", whistle_model.to_str().unwrap()],
        Some("model loaded"),
    );
    let movenet = models.join("movenet/movenet-singlepose-lightning-v4.onnx");
    let gesture_model = models.join("gesture/gesture-mlp.onnx");
    // The referee region of gesture_event.rs (image pixels x 0.75: capture fits the 360x640
    // frames into 640x480).
    let _pose = Proc::start_ready(
        "pose-inference",
        &[
            "run",
            "--movenet",
            movenet.to_str().unwrap(),
            "--gesture-model",
            gesture_model.to_str().unwrap(),
            "--roi",
            "30,75,210,225",
            "--min-frames",
            "4",
            "--max-gap-ms",
            "1000",
        ],
        None,
    );

    let mut cmd = Command::new(&exe);
    cmd.stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut proc = Proc::spawn("follow", cmd);
    let stdin = proc.child.stdin.take().unwrap();
    let lines = LiveLines::read(proc.child.stdout.take().unwrap());
    let mut follow = Follow { proc, stdin, lines };
    follow.expect("follow ready", 10, |v| {
        v["event"] == "ready" && v["abi"] == 1
    });

    // 1. The kick-off whistle.
    follow.expect("the GameController's SET through team-comms", 20, |v| {
        decision(v).is_some_and(|d| d["gc_state"] == "SET")
    });
    let _capture_audio = Proc::start(
        "capture",
        &["--wav", f.wav.to_str().unwrap(), "--pace", "realtime"],
    );
    let onset = follow.expect("a whistle onset", 30, |v| {
        v["event"] == "whistle" && v["kind"] == "onset"
    });
    assert!(onset["confidence"].as_f64().unwrap() > 0.5, "{onset}");
    assert!(onset["latency_ms"].as_f64().unwrap() > 0.0, "{onset}");
    let playing = follow.expect("PLAYING from the whistle", 10, |v| {
        decision(v).is_some_and(|d| {
            d["state"] == "PLAYING" && d["gc_state"] == "SET" && d["source"] == "own_signal"
        })
    });
    assert!(playing["latency_ms"].as_f64().unwrap() > 0.0, "{playing}");

    // 2. Two kick-ins with the kicking team hidden, the robot facing one sideline, then the
    // other.
    let mut transcript = follow.lines.all();
    follow.lines.clear();
    let frames = f.dir.path().join("kick_in");
    kick_in_frames(&frames);
    for (theta, kicking, who) in [
        (-core::f64::consts::FRAC_PI_2, TEAM, "our team"),
        (core::f64::consts::FRAC_PI_2, OPPONENT, "the opponent"),
    ] {
        {
            let mut p = gc.packet.lock().unwrap();
            p.state = State::Playing;
            p.set_play = SetPlay::None;
            p.kicking_team = TEAM;
        }
        follow.expect("normal play", 10, |v| {
            decision(v).is_some_and(|d| d["gc_state"] == "PLAYING" && d["set_play"] == 0)
        });
        follow.send(&format!("pose 0 2.5 {theta} 0.9"));
        follow.expect("the pose echoed", 5, |v| {
            v["event"] == "pose" && (v["theta_rad"].as_f64().unwrap() - theta).abs() < 1e-3
        });
        // Sightings of an earlier kick-in are older than the 3 s lead by now.
        std::thread::sleep(Duration::from_millis(3500));
        {
            let mut p = gc.packet.lock().unwrap();
            p.set_play = SetPlay::KickIn;
            p.kicking_team = KICKING_TEAM_NONE;
        }
        let mut capture = Proc::start(
            "capture",
            &[
                "--images",
                frames.to_str().unwrap(),
                "--fps",
                "3",
                "--camera-format",
                "yuyv",
            ],
        );
        follow.expect("a kick_in_left gesture", 40, |v| {
            v["event"] == "gesture"
                && v["gesture"] == "kick_in_left"
                && v["probability"].as_f64().unwrap() > 0.5
        });
        let d = follow.expect(
            &format!("the kick-in to {who} at θ = {theta:.2}"),
            10,
            |v| {
                decision(v).is_some_and(|d| {
                    d["set_play"] == SetPlay::KickIn.code() && d["source"] == "own_signal"
                }) && v["kicking_team"] == kicking
            },
        );
        assert_eq!(d["state"], "PLAYING", "{d}");
        assert!(capture.wait(Duration::from_secs(15)).success());
        // The next round looks for lines printed after this one.
        transcript.extend(follow.lines.all());
        follow.lines.clear();
    }
    let cpu = cpu_ms(follow.proc.pid());
    follow.send("quit");
    assert!(follow.proc.wait(Duration::from_secs(5)).success());
    transcript.extend(follow.lines.all());
    // What the README shows (`--no-capture`).
    for line in &transcript {
        println!("follow: {line}");
    }
    println!("follow: CPU {cpu:.0} ms over the whole run");
    let stats = follow
        .lines
        .latest("stats")
        .expect("a stats line at the end");
    assert_eq!(stats["lost"], 0, "{stats}");
    assert!(stats["poses_published"].as_u64().unwrap() >= 5, "{stats}");
}

/// user + system CPU time of a running process, ms (the clock tick is 100 Hz).
fn cpu_ms(pid: u32) -> f64 {
    refsense_tests::probe::proc_stat(pid).map_or(0, |s| s.1) as f64 * 10.0
}

/// The static library links with the system libraries the README names, and the program
/// runs: it checks the ABI, connects (no pipeline needed) and exits on `quit`.
#[test]
fn the_example_links_statically_and_runs() {
    let _prefix = isolate("client-static");
    let dir = tempfile::tempdir().unwrap();
    let exe = build_example(dir.path(), Link::Static);
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"pose 1 2 nonsense\nquit\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("\"event\":\"ready\",\"abi\":1"), "{text}");
    assert!(text.contains("\"event\":\"stats\""), "{text}");
    assert!(
        !text.contains("\"event\":\"pose\""),
        "a malformed pose command is refused: {text}"
    );
}
