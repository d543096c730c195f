//! Bad WAV input gives a clear error naming the file and the problem, a non-zero exit code,
//! and never a panic — in the live replay (`capture --wav`) and offline (`audio-feature extract`).

use std::path::Path;
use std::process::Command;

use refsense_tests::{bin, isolate};

fn fixtures(dir: &Path) -> Vec<(std::path::PathBuf, &'static str)> {
    let good = dir.join("good.wav");
    refsense_dsp::wav::write_i16(&good, 48_000, &[vec![0.1; 48_000]]).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.join("truncated.wav");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let not_wav = dir.join("notes.wav");
    std::fs::write(&not_wav, "referee notes, not audio").unwrap();
    let eight_bit = dir.join("eight-bit.wav");
    write_8bit_wav(&eight_bit, 48_000, &[0x10; 100]);
    let missing = dir.join("missing.wav");
    vec![
        (truncated, "truncated"),
        (not_wav, "not a WAV"),
        (eight_bit, "unsupported sample format 8-bit integer"),
        (missing, "not found"),
    ]
}

// An 8-bit PCM WAV, written by hand: the project's writer only makes 16-bit files.
fn write_8bit_wav(path: &Path, rate: u32, data: &[u8]) {
    let mut f = Vec::new();
    f.extend_from_slice(b"RIFF");
    f.extend_from_slice(&(36 + data.len() as u32).to_le_bytes());
    f.extend_from_slice(b"WAVEfmt ");
    f.extend_from_slice(&16u32.to_le_bytes());
    f.extend_from_slice(&1u16.to_le_bytes()); // PCM
    f.extend_from_slice(&1u16.to_le_bytes()); // mono
    f.extend_from_slice(&rate.to_le_bytes());
    f.extend_from_slice(&rate.to_le_bytes()); // bytes per second
    f.extend_from_slice(&1u16.to_le_bytes()); // block align
    f.extend_from_slice(&8u16.to_le_bytes()); // bits per sample
    f.extend_from_slice(b"data");
    f.extend_from_slice(&(data.len() as u32).to_le_bytes());
    f.extend_from_slice(data);
    std::fs::write(path, f).unwrap();
}

fn check(out: std::process::Output, file: &Path, problem: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}: exit code 0", file.display());
    assert_ne!(out.status.code(), Some(101), "panicked: {stderr}");
    assert!(!stderr.contains("panicked"), "panicked: {stderr}");
    let name = file.file_name().unwrap().to_str().unwrap();
    assert!(
        stderr.contains(name),
        "error does not name {name}: {stderr}"
    );
    assert!(
        stderr.contains(problem),
        "error does not say {problem:?}: {stderr}"
    );
}

#[test]
fn capture_and_offline_extract_reject_bad_wav_files_clearly() {
    isolate("badinput");
    let dir = tempfile::tempdir().unwrap();
    for (file, problem) in fixtures(dir.path()) {
        let out = Command::new(bin("capture"))
            .args(["--wav", file.to_str().unwrap(), "--pace", "fast"])
            .output()
            .unwrap();
        check(out, &file, problem);
    }
    // Offline, each bad file is reported and the good one still processed.
    let cases = fixtures(dir.path());
    let good = dir.path().join("good.wav");
    for (file, problem) in &cases {
        let out = Command::new(bin("audio-feature"))
            .args(["extract", file.to_str().unwrap(), good.to_str().unwrap()])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(
            stdout.contains("good.wav"),
            "the good file was still processed: {stdout}"
        );
        check(out, file, problem);
    }
}
