//! `pose-inference run --watch signals --rate-hz 5` beside team-comms and a GameController on
//! loopback, every part its own process: camera frames reach MoveNet only while the referee may
//! be signalling (STANDBY; a set play with the kicking team hidden), at 5 frames a second at
//! most, and not at all in normal play. The decision travels `team/decision` over iceoryx2.

use std::time::{Duration, Instant};

use refsense_msgs::KeypointSet;
use refsense_spl::{KICKING_TEAM_NONE, SetPlay, State};
use refsense_tests::pipeline::{Fixture, GameController, Options, TEAM, models_dir};
use refsense_tests::{Proc, isolate, wait_for};
use refsense_transport::{Subscriber, Transport};

/// Keypoint sets published in the next `secs` seconds.
fn count_for(keypoints: &Subscriber<KeypointSet>, secs: f64) -> usize {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut n = 0;
    while Instant::now() < end {
        while keypoints.receive().is_some() {
            n += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    n
}

fn drain(keypoints: &Subscriber<KeypointSet>) {
    while keypoints.receive().is_some() {}
}

#[test]
fn pose_inference_looks_only_while_the_referee_may_signal_and_at_its_rate() {
    let _prefix = isolate("gesture-schedule");
    let f = Fixture::new(&Options::default());
    let gc = GameController::start(&f, State::Playing);
    let _team_comms = f.start_team_comms();
    let transport = Transport::new("test-gesture-schedule").unwrap();
    let keypoints = transport.subscriber::<KeypointSet>().unwrap();
    let models = models_dir();
    let movenet = models.join("movenet/movenet-singlepose-lightning-v4.onnx");
    let mlp = models.join("gesture/gesture-mlp.onnx");
    let (_pose, logs) = Proc::start_teeing_stderr(
        "pose-inference",
        &[
            "--movenet",
            movenet.to_str().unwrap(),
            "--gesture-model",
            mlp.to_str().unwrap(),
            "run",
            "--roi",
            "full",
            "--watch",
            "signals",
            "--rate-hz",
            "5",
        ],
        |l| l.contains("looking for the referee"),
    );
    let logged = |what: &str, times: usize| {
        wait_for(Duration::from_secs(60), || {
            let n = logs
                .lock()
                .unwrap()
                .iter()
                .filter(|l| l.contains(what))
                .count();
            (n >= times).then_some(())
        })
        .unwrap_or_else(|| {
            panic!(
                "pose-inference did not log {what:?} {times}x: {:?}",
                logs.lock().unwrap()
            )
        })
    };
    // The decision (PLAYING, no set play) has reached pose-inference.
    logged("not looking for the referee", 1);
    let _capture = Proc::start(
        "capture",
        &[
            "--images",
            f.images.to_str().unwrap(),
            "--fps",
            "10",
            "--loop",
            "--camera-format",
            "rgb",
        ],
    );
    let playing = count_for(&keypoints, 3.0);
    assert_eq!(playing, 0, "frames looked at in normal play");

    gc.packet.lock().unwrap().state = State::Standby;
    wait_for(Duration::from_secs(30), || keypoints.receive())
        .expect("keypoints in STANDBY (the ready signal)");
    let standby = count_for(&keypoints, 3.0);
    // 10 frames/s from capture, 5/s looked at: at most 15 in 3 s (+1 at either end); a loaded
    // machine may manage fewer, but not none.
    assert!(
        (2..=17).contains(&standby),
        "{standby} keypoint sets in 3 s of STANDBY"
    );

    {
        let mut p = gc.packet.lock().unwrap();
        p.state = State::Playing;
        p.set_play = SetPlay::None;
        p.kicking_team = TEAM;
    }
    logged("not looking for the referee", 2);
    std::thread::sleep(Duration::from_millis(500));
    drain(&keypoints);
    assert_eq!(
        count_for(&keypoints, 2.0),
        0,
        "frames looked at in normal play again"
    );

    // A free kick whose team only the referee shows.
    {
        let mut p = gc.packet.lock().unwrap();
        p.set_play = SetPlay::KickIn;
        p.kicking_team = KICKING_TEAM_NONE;
    }
    wait_for(Duration::from_secs(30), || keypoints.receive())
        .expect("keypoints in a kick-in with the kicking team hidden");
    logged("a set play with the kicking team hidden", 1);
}
