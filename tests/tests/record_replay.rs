//! `observe record` keeps a whistle run (WAV -> `capture` -> `audio-feature` ->
//! `whistle-inference`) in an MCAP file; `observe replay` of its audio chunks on a fresh iceoryx2
//! prefix drives new `audio-feature` and `whistle-inference` processes to the same whistle events.
//! Files that are not MCAP, cut short or missing are reported by name.

use std::io::{BufRead as _, BufReader};
use std::process::Command;
use std::time::Duration;

use refsense_msgs::WhistleEvent;
use refsense_tests::{Proc, bin, isolate, json_lines, unique_prefix, wait_for};
use refsense_transport::Transport;

/// One STFT hop at 48 kHz: the resolution of whistle start and end times.
const HOP_NS: i64 = 512 * 1_000_000_000 / 48_000;

fn observe(args: &[&str]) -> std::process::Output {
    Command::new(bin("observe"))
        .args(args)
        .output()
        .expect("run observe (build it with `cargo build --workspace --bins`)")
}

#[test]
fn a_recorded_whistle_run_replays_into_the_same_whistle_events() {
    isolate("recordA");
    let dir = tempfile::tempdir().unwrap();
    let (channels, whistles) = refsense_dsp::synth::demo_scene();
    let wav = dir.path().join("scene.wav");
    refsense_dsp::wav::write_i16(&wav, 48_000, &channels).unwrap();
    let rec = dir.path().join("run.mcap");

    // Run 1: the live pipeline, recorded.
    let inference = Proc::start_ready("whistle-inference", &["run"], Some("model loaded"));
    let feature = Proc::start_ready("audio-feature", &[], None);
    let mut recorder = Proc::start(
        "observe",
        &[
            "record",
            "-o",
            rec.to_str().unwrap(),
            "--topics",
            "audio/chunk,audio/spectrum,whistle/event",
        ],
    );
    let mut recorder_out = BufReader::new(recorder.child.stdout.take().unwrap());
    let mut line = String::new();
    recorder_out.read_line(&mut line).unwrap();
    assert!(line.contains("\"recording\""), "recorder ready: {line}");
    let mut capture = Proc::start(
        "capture",
        &["--wav", wav.to_str().unwrap(), "--pace", "realtime"],
    );
    assert!(capture.wait(Duration::from_secs(30)).success());
    // whistle-inference closes a whistle still open at the end after 300 ms of no input.
    std::thread::sleep(Duration::from_millis(1_000));
    recorder.terminate();
    assert!(recorder.wait(Duration::from_secs(10)).success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut recorder_out, &mut rest).unwrap();
    let summary: serde_json::Value = serde_json::from_str(rest.trim()).unwrap();
    let chunks = summary["messages"]["refsense/audio/chunk"]
        .as_u64()
        .unwrap();
    assert!(chunks > 250, "6 s of 1024-frame chunks recorded: {summary}");
    drop((inference, feature));

    let info = &json_lines("observe", &["info", rec.to_str().unwrap()])[0];
    assert_eq!(info["complete"], true, "{info}");
    for c in info["channels"].as_array().unwrap() {
        assert_eq!(c["replayable"], true, "{c}");
    }
    let recorded: Vec<(i64, i64, u8)> = json_lines(
        "observe",
        &["dump", rec.to_str().unwrap(), "--topics", "whistle/event"],
    )
    .iter()
    .map(|m| {
        let stages = m["header"]["stages"].as_array().unwrap().len();
        assert_eq!(stages, 3, "capture, feature and inference stamps kept: {m}");
        let p = &m["payload"];
        (
            p["start_ns"].as_i64().unwrap(),
            p["end_ns"].as_i64().unwrap(),
            p["kind"].as_u64().unwrap_or_else(|| panic!("no kind: {m}")) as u8,
        )
    })
    .collect();
    assert_eq!(
        recorded.len(),
        2 * whistles.len(),
        "the recorded run saw an onset and a whole event per whistle: {recorded:?}"
    );

    // Run 2: a fresh prefix, new processes, the recorded chunks instead of capture.
    // SAFETY: no thread of this test reads the environment concurrently.
    unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, unique_prefix("recordB")) };
    let transport = Transport::new("record-replay-test").unwrap();
    let events = transport.subscriber::<WhistleEvent>().unwrap();
    let spectra = transport.subscriber::<refsense_msgs::Spectrum>().unwrap();
    let _inference = Proc::start_ready("whistle-inference", &["run"], Some("model loaded"));
    let _feature = Proc::start_ready("audio-feature", &[], None);
    let replay = observe(&[
        "replay",
        rec.to_str().unwrap(),
        "--topics",
        "audio/chunk",
        "--speed",
        "realtime",
    ]);
    assert!(
        replay.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let replayed: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap();
    assert_eq!(
        replayed["replayed"]["refsense/audio/chunk"].as_u64(),
        Some(chunks)
    );
    assert_eq!(
        replayed["skipped"]["refsense/whistle/event"]["reason"],
        "not in --topics"
    );
    let offset = replayed["time_offset_ns"].as_i64().unwrap();
    let mut got = Vec::new();
    let mut frames = Vec::new();
    wait_for(Duration::from_secs(10), || {
        while let Some(s) = spectra.receive() {
            frames.push(s.payload().frame_index);
        }
        while let Some(e) = events.receive() {
            got.push(*e.payload());
        }
        (got.len() >= recorded.len()).then_some(())
    });
    let recorded_spectra = summary["messages"]["refsense/audio/spectrum"]
        .as_u64()
        .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    while let Some(e) = events.receive() {
        got.push(*e.payload());
    }
    assert_eq!(
        got.len(),
        recorded.len(),
        "as many events as recorded: {got:?} vs {recorded:?}; replay: {replayed}; spectra seen \
         by the test {} (lost {}), recorded {recorded_spectra}, first frame indices {:?}",
        frames.len(),
        spectra.lost(),
        &frames[..frames.len().min(5)]
    );
    for (e, (start, end, kind)) in got.iter().zip(&recorded) {
        // Replay moved every recorded time by `offset`; the events must line up with it.
        let (s, en) = (e.start_ns as i64 - offset, e.end_ns as i64 - offset);
        assert!(
            (s - start).abs() <= HOP_NS && (en - end).abs() <= HOP_NS && e.kind == *kind,
            "replayed event {s}..{en} kind {} vs recorded {start}..{end} kind {kind} (ns, \
             recording clock)",
            e.kind
        );
    }

    // Bad files: named, with what was expected; a file cut short is readable up to the cut.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not a recording").unwrap();
    let out = observe(&["replay", junk.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("junk.mcap") && err.contains("is not an MCAP file"),
        "{err}"
    );
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let info = &json_lines("observe", &["info", cut.to_str().unwrap()])[0];
    assert_eq!(info["complete"], false, "{info}");
    let kept = info["messages"].as_u64().unwrap();
    assert!(kept > 0 && kept < chunks * 3, "{info}");
    let head = dir.path().join("head.mcap");
    std::fs::write(&head, &bytes[..20]).unwrap();
    let out = observe(&["dump", head.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("head.mcap") && err.contains("no readable message"),
        "{err}"
    );
    let out = observe(&["info", dir.path().join("missing.mcap").to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot open"));
}
