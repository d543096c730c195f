//! An image directory through `capture --images` -> `pose-inference` -> this test, as separate
//! processes over iceoryx2: a keypoint set for every frame, with the latency header, keypoints
//! that agree with the offline `detect` of the same images, and no gesture event for frames
//! that show no referee signal (pose2sim: a person standing, lunging, swinging an arm).
//!
//! The positive path (a real held-arm sequence -> one kick-in event) is `gesture_event.rs`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use refsense_msgs::{Gesture, GestureEvent, KeypointSet, Stage};
use refsense_tests::{Proc, isolate, json_lines, wait_for};
use refsense_transport::Transport;

const FRAMES: [&str; 3] = [
    "pose2sim_cam01_f010.png",
    "pose2sim_cam01_f050.png",
    "pose2sim_cam01_f090.png",
];
const COPIES: usize = 4;

fn testdata() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/movenet/testdata")
}

/// Hip midpoint of `detect`'s keypoints for each source image, in image pixels.
fn offline_hips() -> Vec<(f64, f64, f64)> {
    let files: Vec<PathBuf> = FRAMES.iter().map(|f| testdata().join(f)).collect();
    let mut args = vec![PathBuf::from("detect")];
    args.extend(files);
    json_lines("pose-inference", &args)
        .into_iter()
        .map(|v| {
            let k = |j: usize, c: usize| v["keypoints"][j][c].as_f64().unwrap();
            let score = (k(11, 2) + k(12, 2)) / 2.0;
            (
                (k(11, 0) + k(12, 0)) / 2.0,
                (k(11, 1) + k(12, 1)) / 2.0,
                score,
            )
        })
        .collect()
}

fn run(format: &str) {
    let prefix = isolate(&format!("gesture{format}"));
    let dir = tempfile::tempdir().unwrap();
    // Frame n = FRAMES[n / COPIES]: names sort in that order.
    let mut n = 0;
    for f in FRAMES {
        for _ in 0..COPIES {
            std::fs::copy(
                testdata().join(f),
                dir.path().join(format!("frame{n:03}.png")),
            )
            .unwrap();
            n += 1;
        }
    }
    let expected_hips = offline_hips();

    let transport = Transport::new("test-gesture").unwrap();
    let keypoints = transport.subscriber::<KeypointSet>().unwrap();
    let events = transport.subscriber::<GestureEvent>().unwrap();
    let mut pose = Proc::start("pose-inference", &["run", "--roi", "full"]);
    // Model load and subscription before the first frame.
    std::thread::sleep(Duration::from_millis(2500));
    assert!(pose.is_running(), "pose-inference started");
    let mut capture = Proc::start(
        "capture",
        &[
            "--images",
            dir.path().to_str().unwrap(),
            // pose-inference takes the newest frame only (live, a stale frame is worth less than
            // a fresh one): a slow rate so even a loaded CI machine processes every frame.
            "--fps",
            "3",
            "--camera-format",
            format,
        ],
    );

    let mut got: Vec<(u64, KeypointSet)> = Vec::new();
    let mut gestures = Vec::new();
    wait_for(Duration::from_secs(30), || {
        while let Some(s) = keypoints.receive() {
            let h = s.header();
            assert_eq!(
                h.stages().len(),
                2,
                "capture(camera) and pose-inference stamped"
            );
            assert_eq!(h.stages()[0].stage(), Some(Stage::CameraCapture));
            assert_eq!(h.stages()[1].stage(), Some(Stage::PoseInference));
            assert!(h.capture_ns <= h.stages()[0].received_ns);
            assert!(h.stages()[1].published_ns >= h.stages()[1].received_ns);
            got.push((h.seq, *s.payload()));
        }
        while let Some(e) = events.receive() {
            gestures.push(*e.payload());
        }
        (got.len() >= n).then_some(())
    })
    .unwrap_or_else(|| panic!("got {} of {n} keypoint sets ({prefix})", got.len()));
    assert!(
        capture.wait(Duration::from_secs(10)).success(),
        "capture ends after the images"
    );
    std::thread::sleep(Duration::from_millis(300));
    while let Some(e) = events.receive() {
        gestures.push(*e.payload());
    }
    pose.terminate();
    assert!(
        pose.wait(Duration::from_secs(5)).success(),
        "clean exit on SIGTERM"
    );

    let frame_seqs: Vec<u64> = got.iter().map(|(_, k)| k.frame_seq).collect();
    assert_eq!(
        frame_seqs,
        (0..n as u64).collect::<Vec<_>>(),
        "every frame, in order"
    );
    for (i, (_, k)) in got.iter().enumerate() {
        // 360x640 images are scaled to fit the 640x480 frame: 270x480, factor 0.75.
        assert_eq!(k.roi, [0.0, 0.0, 270.0, 480.0], "frame {i}");
        assert_eq!(
            Gesture::from_code(k.frame_gesture),
            Some(Gesture::None),
            "frame {i}"
        );
        let sum: f32 = k.probabilities.iter().sum();
        assert!((sum - 1.0).abs() < 1e-3);
        let (x, y, score) = expected_hips[i / COPIES];
        if score > 0.5 {
            let hx = f64::from(k.keypoints[11][0] + k.keypoints[12][0]) / 2.0;
            let hy = f64::from(k.keypoints[11][1] + k.keypoints[12][1]) / 2.0;
            assert!(
                (hx - 0.75 * x).abs() < 10.0 && (hy - 0.75 * y).abs() < 10.0,
                "frame {i}: hips at {hx:.1},{hy:.1}, offline {:.1},{:.1}",
                0.75 * x,
                0.75 * y
            );
        }
    }
    assert!(
        gestures.is_empty(),
        "no referee signal in these frames: {gestures:?}"
    );
}

// One test for both formats: `isolate` sets this process's prefix, so two tests running in
// parallel threads of one binary would share services.
#[test]
fn image_directory_through_capture_and_pose_inference() {
    run("yuyv");
    run("rgb");
}
