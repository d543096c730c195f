//! The positive gesture path across processes: a real image sequence (pose2sim cam02 frames
//! 8-26, `models/movenet/extract_sequence.py`: a person standing, raising the right arm toward
//! image-left from frame 14, about horizontal (a kick-in by the gesture definition) from
//! frame 19) through `capture --images` -> `pose-inference run --roi`
//! -> this test. Exactly one `kick_in_left` event, after 4 consecutive frames of it, with the
//! frame times of that run and both stages stamped in the header; the standing frames before
//! give none.

use std::path::{Path, PathBuf};
use std::time::Duration;

use refsense_msgs::{Gesture, GestureEvent, KeypointSet, Stage};
use refsense_tests::{Proc, isolate, wait_for};
use refsense_transport::Transport;

/// f008..f026: 6 standing frames, 5 with the arm rising (inside the definition's margin band:
/// either answer is right), then 8 with the arm held out.
const FIRST_ARM_FRAME: usize = 6;
/// The referee region in image pixels (360x640 images) around the person.
const ROI_IMAGE: [f32; 4] = [40.0, 100.0, 280.0, 300.0];
/// Capture fits 360x640 images into the 640x480 frame: 270x480 at the top left, factor 0.75.
const FIT: f32 = 0.75;

fn sequence() -> Vec<PathBuf> {
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/movenet/testdata/kick_in_cam02");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    v.sort();
    assert_eq!(v.len(), 19, "f008..f026 in {}", dir.display());
    v
}

#[test]
fn held_arm_through_capture_and_pose_inference_gives_one_kick_in_event() {
    let prefix = isolate("gesture-event");
    let files = sequence();
    let dir = tempfile::tempdir().unwrap();
    for f in &files {
        std::fs::copy(f, dir.path().join(f.file_name().unwrap())).unwrap();
    }
    let roi = ROI_IMAGE.map(|v| v * FIT);
    let roi_arg = format!("{},{},{},{}", roi[0], roi[1], roi[2], roi[3]);

    let transport = Transport::new("test-gesture-event").unwrap();
    let keypoints = transport.subscriber::<KeypointSet>().unwrap();
    let events = transport.subscriber::<GestureEvent>().unwrap();
    let mut pose = Proc::start(
        "pose-inference",
        &[
            "run",
            "--roi",
            &roi_arg,
            "--min-frames",
            "4",
            // 3 frames/s: a loaded machine must not break the run by a late frame.
            "--max-gap-ms",
            "1000",
        ],
    );
    std::thread::sleep(Duration::from_millis(2500));
    assert!(pose.is_running(), "pose-inference started");
    // pose-inference takes the newest frame: a slow rate so a loaded machine sees every frame.
    let mut capture = Proc::start(
        "capture",
        &[
            "--images",
            dir.path().to_str().unwrap(),
            "--fps",
            "3",
            "--camera-format",
            "yuyv",
        ],
    );

    let mut sets: Vec<KeypointSet> = Vec::new();
    let mut capture_ns: Vec<u64> = Vec::new();
    let mut got = Vec::new();
    let mut drain = |sets: &mut Vec<KeypointSet>, got: &mut Vec<_>| {
        while let Some(s) = keypoints.receive() {
            capture_ns.push(s.header().capture_ns);
            sets.push(*s.payload());
        }
        while let Some(e) = events.receive() {
            let h = e.header();
            let stages: Vec<_> = h.stages().iter().map(|s| s.stage()).collect();
            got.push((*e.payload(), stages, h.capture_ns));
        }
    };
    wait_for(Duration::from_secs(40), || {
        drain(&mut sets, &mut got);
        (sets.len() >= files.len()).then_some(())
    })
    .unwrap_or_else(|| {
        panic!(
            "got {} of {} keypoint sets ({prefix})",
            sets.len(),
            files.len()
        )
    });
    assert!(capture.wait(Duration::from_secs(10)).success());
    std::thread::sleep(Duration::from_millis(300));
    drain(&mut sets, &mut got);
    pose.terminate();
    assert!(pose.wait(Duration::from_secs(5)).success());

    let frame_classes: Vec<Option<Gesture>> = sets
        .iter()
        .map(|k| Gesture::from_code(k.frame_gesture))
        .collect();
    for (i, k) in sets.iter().enumerate() {
        assert_eq!(k.frame_seq, i as u64, "every frame, in order");
        assert_eq!(k.roi, roi, "frame {i}: the configured region");
    }
    assert!(
        frame_classes[..FIRST_ARM_FRAME]
            .iter()
            .all(|c| *c == Some(Gesture::None)),
        "standing frames: {frame_classes:?}"
    );
    assert_eq!(got.len(), 1, "one event for one held gesture: {got:?}");
    let (e, stages, event_capture_ns) = &got[0];
    assert_eq!(Gesture::from_code(e.gesture), Some(Gesture::KickInLeft));
    assert_eq!(
        e.frames, 4,
        "published when the 4th consecutive frame agrees"
    );
    assert!(e.probability > 0.5, "{e:?}");
    // The run's frames are frames the test saw classified as kick_in_left, 4 in a row.
    let first = capture_ns.iter().position(|&t| t == e.first_frame_ns);
    let last = capture_ns.iter().position(|&t| t == e.last_frame_ns);
    let (first, last) = (
        first.expect("first frame time"),
        last.expect("last frame time"),
    );
    assert_eq!(last - first, 3, "{first}..{last}");
    assert!(
        first >= FIRST_ARM_FRAME,
        "not before the arm is out: {first}"
    );
    assert!(
        frame_classes[first..=last]
            .iter()
            .all(|c| *c == Some(Gesture::KickInLeft)),
        "{frame_classes:?}"
    );
    assert_eq!(
        *event_capture_ns, e.last_frame_ns,
        "the header carries the deciding frame"
    );
    assert_eq!(
        stages,
        &[Some(Stage::CameraCapture), Some(Stage::PoseInference)],
        "both stages stamped"
    );
}
