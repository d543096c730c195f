//! `team-comms decode`: one JSON line per valid file, a named error per invalid one, exit 1.

use std::process::Command;

use refsense_spl::{ControlPacket, StatusPacket, TeamMessage};

#[test]
fn decode_prints_valid_files_and_names_the_invalid_ones() {
    let dir = tempfile::tempdir().unwrap();
    let control = dir.path().join("control.bin");
    let status = dir.path().join("status.bin");
    let team = dir.path().join("team.bin");
    let short = dir.path().join("short.bin");
    let mut p = ControlPacket::new_game(24, 5, 7);
    p.state = refsense_spl::State::Standby;
    std::fs::write(&control, p.encode().unwrap()).unwrap();
    let s = StatusPacket {
        player_number: 3,
        team_number: 24,
        fallen: false,
        pose: [1.0, 2.0, 0.5],
        ball_age_s: -1.0,
        ball_mm: [0.0, 0.0],
    };
    std::fs::write(&status, s.encode().unwrap()).unwrap();
    std::fs::write(&team, TeamMessage::largest().encode().unwrap()).unwrap();
    std::fs::write(&short, &p.encode().unwrap()[..100]).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_team-comms"))
        .arg("decode")
        .args([&control, &short, &status, &team])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["kind"], "control");
    assert_eq!(lines[0]["state"], "standby");
    assert_eq!(lines[0]["teams"][1]["team_number"], 5);
    assert_eq!(lines[0]["teams"][0]["players"][0]["penalty"], "none");
    assert_eq!(lines[1]["kind"], "status");
    assert_eq!(lines[1]["player_number"], 3);
    assert_eq!(lines[2]["kind"], "team_message");
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(
        stderr.contains("short.bin") && stderr.contains("wrong length: 100 bytes"),
        "{stderr}"
    );
}

#[test]
fn decode_reads_the_gamecontroller_golden_packets() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/gamecontroller/golden"
    );
    let Ok(entries) = std::fs::read_dir(dir) else {
        eprintln!("SKIPPED: ../shared/data/gamecontroller/golden not found");
        return;
    };
    let mut files: Vec<_> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    files.sort();
    let out = Command::new(env!("CARGO_BIN_EXE_team-comms"))
        .arg("decode")
        .args(&files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let kinds: Vec<String> = stdout
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["kind"].to_string())
        .collect();
    assert_eq!(kinds.len(), 29);
    assert_eq!(kinds.iter().filter(|k| *k == "\"control\"").count(), 14);
    assert_eq!(kinds.iter().filter(|k| *k == "\"monitor\"").count(), 14);
    assert_eq!(kinds.iter().filter(|k| *k == "\"status\"").count(), 1);
}

#[test]
fn decode_reads_both_leagues_golden_packets_with_the_same_keys() {
    let root = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/gamecontroller"
    );
    let bins = |dir: &str| -> Option<Vec<std::path::PathBuf>> {
        let mut files: Vec<_> = std::fs::read_dir(format!("{root}/{dir}"))
            .ok()?
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "bin"))
            .collect();
        files.sort();
        Some(files)
    };
    let (Some(spl), Some(hsl), Some(hsl_middle)) = (
        bins("golden"),
        bins("hsl-2026"),
        bins("hsl-2026/middle_advanced_24v5"),
    ) else {
        eprintln!("SKIPPED: ../shared/data/gamecontroller/{{golden,hsl-2026}} not found");
        return;
    };
    let decode = |files: &[std::path::PathBuf], league: Option<&str>| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_team-comms"));
        cmd.arg("decode");
        if let Some(l) = league {
            cmd.args(["--league", l]);
        }
        cmd.args(files).output().unwrap()
    };
    let out = decode(&[spl.clone(), hsl.clone(), hsl_middle].concat(), None);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let controls: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|v| v["kind"] == "control" || v["kind"] == "monitor")
        .collect();
    assert_eq!(controls.len(), 28 + 36 + 36);
    let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    for v in &controls {
        assert_eq!(keys(v), keys(controls[0]), "{v}");
    }
    let hsl_lines: Vec<_> = controls
        .iter()
        .filter(|v| v["league"] == "hsl-2026")
        .collect();
    assert_eq!(hsl_lines.len(), 72);
    assert!(hsl_lines.iter().all(|v| v["version"] == 19));
    assert!(hsl_lines.iter().any(|v| v["stopped"] == true), "14_stopped");
    assert!(hsl_lines.iter().any(|v| v["competition_type"] == "middle"));
    assert!(hsl_lines.iter().any(|v| v["set_play"] == "throw_in"));
    // With the SPL profile named, every HSL control packet is refused by version and league.
    let out = decode(&hsl, Some("spl-2025"));
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(
        stderr.matches("version 19").count(),
        36,
        "one error per HSL control packet:\n{stderr}"
    );
    assert!(stderr.contains("spl-2025"), "{stderr}");
}
