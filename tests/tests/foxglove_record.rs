//! `observe record` writes Foxglove view channels beside the raw ones: a short run (WAV ->
//! capture -> audio-feature -> whistle-inference, images -> capture -> pose-inference, and a
//! gesture event and decisions from this test) is recorded, and an independent reader
//! (scripts/mcap_check.py: the Python `mcap` library, Foxglove's precompiled protobuf classes,
//! a JSON-schema validator) finds every view channel with a schema Foxglove knows and decodes
//! every message. The raw channels still replay (`observe info`).

mod foxglove;

use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use foxglove::{Events, images};
use refsense_tests::pipeline::write_whistle_wav;
use refsense_tests::{Proc, isolate, json_lines};
use refsense_transport::Transport;

const VIEWS: [&str; 7] = [
    "/foxglove/camera",
    "/foxglove/keypoints",
    "/foxglove/spectrogram",
    "/foxglove/whistle",
    "/foxglove/gesture",
    "/foxglove/decision",
    "/foxglove/log",
];

/// The checker's Python: `$REFSENSE_PY`, else the venv scripts/setup.sh makes
/// (`$REFSENSE_PY_VENV`, default `$HOME/.cache/refsense-py`).
fn checker_python() -> PathBuf {
    if let Some(p) = std::env::var_os("REFSENSE_PY") {
        return PathBuf::from(p);
    }
    let venv = std::env::var_os("REFSENSE_PY_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").expect("HOME is set")).join(".cache/refsense-py")
        });
    let python = venv.join("bin/python");
    assert!(
        python.is_file(),
        "{} missing: the MCAP check needs its Python venv; run scripts/setup.sh (it installs \
         scripts/requirements-check.txt there), or set REFSENSE_PY to a python that has them",
        python.display()
    );
    python
}

fn check(python: &Path, file: &Path) -> std::process::Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/mcap_check.py");
    let mut cmd = Command::new(python);
    cmd.arg(&script).arg(file);
    for v in VIEWS {
        cmd.args(["--expect", v]);
    }
    cmd.output()
        .unwrap_or_else(|e| panic!("cannot run {} {}: {e}", python.display(), script.display()))
}

#[test]
fn a_recorded_run_has_foxglove_views_that_an_independent_reader_decodes() {
    let python = checker_python();
    isolate("foxrec");
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("whistle.wav");
    write_whistle_wav(&wav, 2.0);
    let frames = dir.path().join("images");
    images(&frames, 2);
    let rec = dir.path().join("run.mcap");

    let transport = Transport::new("foxglove-record-test").unwrap();
    let mut events = Events::new(&transport);
    let _inference = Proc::start_ready(
        "whistle-inference",
        &["run", "--max-event-s", "0.3", "--refractory-s", "0.05"],
        Some("model loaded"),
    );
    let _feature = Proc::start_ready("audio-feature", &[], None);
    let _pose = Proc::start_ready(
        "pose-inference",
        &["run", "--roi", "full"],
        Some("recognising referee gestures"),
    );
    let mut recorder = Proc::start("observe", &["record", "-o", rec.to_str().unwrap()]);
    let mut recorder_out = BufReader::new(recorder.child.stdout.take().unwrap());
    let mut line = String::new();
    recorder_out.read_line(&mut line).unwrap();
    let ready: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(
        ready["views"].as_array().unwrap().len(),
        VIEWS.len(),
        "{ready}"
    );

    let mut capture = Proc::start(
        "capture",
        &[
            "--wav",
            wav.to_str().unwrap(),
            "--pace",
            "realtime",
            "--images",
            frames.to_str().unwrap(),
            "--fps",
            "3",
        ],
    );
    events.decision(0);
    events.gesture();
    events.decision(1);
    assert!(capture.wait(Duration::from_secs(30)).success());
    // whistle-inference closes a whistle still open at the end after 300 ms of no input;
    // pose-inference finishes its last frame.
    std::thread::sleep(Duration::from_millis(1_500));
    recorder.terminate();
    assert!(recorder.wait(Duration::from_secs(10)).success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut recorder_out, &mut rest).unwrap();
    let summary: serde_json::Value = serde_json::from_str(rest.trim()).unwrap();
    eprintln!("recorder: {summary}");
    for v in VIEWS {
        assert!(
            summary["views"][v].as_u64().unwrap_or(0) > 0,
            "view {v} has messages: {summary}"
        );
    }
    assert_eq!(
        summary["views"]["/foxglove/camera"], summary["messages"]["refsense/camera/frame"],
        "one image per frame: {summary}"
    );
    assert!(
        summary["view_dropped"].as_object().unwrap().is_empty(),
        "{summary}"
    );

    let out = check(&python, &rec);
    let table = String::from_utf8_lossy(&out.stdout);
    println!("{table}");
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "mcap_check failed:\n{table}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for v in VIEWS {
        assert!(
            table.lines().any(|l| l.starts_with(v)),
            "{v} in the table:\n{table}"
        );
    }

    // The raw channels are untouched: every one replayable, the views listed apart.
    let info = &json_lines("observe", &["info", rec.to_str().unwrap()])[0];
    assert_eq!(info["complete"], true, "{info}");
    for c in info["channels"].as_array().unwrap() {
        assert_eq!(c["replayable"], true, "{c}");
    }
    assert_eq!(
        info["views"].as_array().unwrap().len(),
        VIEWS.len(),
        "{info}"
    );

    // The checker fails on a file that is not what it should be.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").unwrap();
    let out = check(&python, &junk);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("junk.mcap"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plain = dir.path().join("plain.mcap");
    let rec_plain = Command::new(refsense_tests::bin("observe"))
        .args([
            "record",
            "-o",
            plain.to_str().unwrap(),
            "--no-views",
            "--duration",
            "0.2",
        ])
        .output()
        .unwrap();
    assert!(rec_plain.status.success());
    let out = check(&python, &plain);
    assert!(!out.status.success(), "no view channel: --expect fails");
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected view channel missing"));
}
