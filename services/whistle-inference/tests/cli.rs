//! `whistle-inference detect` as a user runs it: one JSON line per good file, a clear error
//! per bad file, the other files still processed, non-zero exit.

mod common;

use std::process::Command;

use refsense_dsp::synth;

const EXE: &str = env!("CARGO_BIN_EXE_whistle-inference");

#[test]
fn bad_files_are_reported_and_the_rest_still_processed() {
    let Some(model) = common::shipped_model("bad_files") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut x = common::crowd(1, 3.0, 0.02, 5);
    synth::add_whistle(&mut x[0], common::RATE, 1.0, 0.5, 3100.0, 0.25);
    let good = common::write(dir.path(), "good.wav", &x);
    let quiet = common::write(dir.path(), "quiet.wav", &common::crowd(2, 2.0, 0.02, 6));
    let text = dir.path().join("notes.wav");
    std::fs::write(&text, b"definitely not RIFF").unwrap();
    let missing = dir.path().join("missing.wav");
    let low = dir.path().join("low.wav");
    refsense_dsp::wav::write_i16(&low, 8_000, &[vec![0.0; 8000]]).unwrap();
    let cut = dir.path().join("cut.wav");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();

    let out = Command::new(EXE)
        .arg("--model")
        .arg(&model)
        .arg("detect")
        .args([&good, &text, &missing, &low, &cut, &quiet])
        .output()
        .unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success(), "exit must be non-zero");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2, "stdout: {stdout}\nstderr: {stderr}");
    assert!(lines[0]["file"].as_str().unwrap().ends_with("good.wav"));
    assert_eq!(lines[0]["whistle"], true);
    assert!(lines[0]["max_probability"].as_f64().unwrap() > 0.5);
    let ev = &lines[0]["events"][0];
    assert!(ev["start_s"].is_number() && ev["end_s"].is_number() && ev["confidence"].is_number());
    assert!(lines[1]["file"].as_str().unwrap().ends_with("quiet.wav"));
    assert_eq!(lines[1]["whistle"], false);
    assert_eq!(lines[1]["events"].as_array().unwrap().len(), 0);
    for (name, what) in [
        ("notes.wav", "not a WAV"),
        ("missing.wav", "not found"),
        ("low.wav", "8000 Hz"),
        ("cut.wav", "truncated"),
    ] {
        assert!(
            stderr.lines().any(|l| l.contains(name) && l.contains(what)),
            "no error for {name} ({what}) in:\n{stderr}"
        );
    }
}

#[test]
fn a_missing_model_is_a_clear_error() {
    let out = Command::new(EXE)
        .args(["--model", "/nonexistent/m.onnx", "detect", "x.wav"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("/nonexistent/m.onnx") && stderr.contains("[N, 513]"),
        "{stderr}"
    );
}
