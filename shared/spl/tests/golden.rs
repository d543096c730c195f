//! Conformance against real packets from the official GameController3 core
//! (`../shared/data/gamecontroller/golden/`, described by its `MANIFEST.txt`). The vectors are
//! reference material beside the checkout, not part of the project: without them this test says
//! it skipped and passes.

use std::collections::BTreeMap;
use std::path::Path;

use refsense_spl::{ControlError, ControlKind, League, parse_control, parse_control_any};

const SPL: League = League::Spl2025;

mod common;
use common::{golden_dir, list, num, value};

struct Expected {
    players: String,
    monitor: String,
}

fn manifest(dir: &Path) -> (BTreeMap<String, Expected>, String) {
    let text = std::fs::read_to_string(dir.join("MANIFEST.txt")).expect("MANIFEST.txt readable");
    let mut scenarios = BTreeMap::new();
    let mut status = None;
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let cols: Vec<&str> = line.split(" | ").collect();
        if cols.len() == 4 {
            scenarios.insert(
                cols[0].trim().to_string(),
                Expected {
                    players: cols[2].trim().to_string(),
                    monitor: cols[3].trim().to_string(),
                },
            );
        } else if line.starts_with("status_p3_t24") {
            status = Some(line.to_string());
        } else {
            panic!("unexpected manifest line: {line}");
        }
    }
    (scenarios, status.expect("manifest describes status_p3_t24"))
}

fn check_players_packet(name: &str, bytes: &[u8], expected: &str) {
    let p =
        parse_control(bytes, SPL).unwrap_or_else(|e| panic!("{name}.players.bin rejected: {e}"));
    let ctx = format!("{name}.players.bin vs manifest `{expected}`");
    assert_eq!(p.kind, ControlKind::Robots, "{ctx}");
    assert_eq!(
        p.state.name().to_uppercase(),
        value(expected, "state"),
        "{ctx}"
    );
    assert_eq!(p.set_play.code(), num::<u8>(expected, "setPlay"), "{ctx}");
    assert_eq!(p.kicking_team, num::<u8>(expected, "kickingTeam"), "{ctx}");
    assert_eq!(p.secs_remaining, num::<i16>(expected, "secs"), "{ctx}");
    assert_eq!(p.secondary_time, num::<i16>(expected, "sec2"), "{ctx}");
    assert_eq!(
        p.teams[0].message_budget,
        num::<u16>(expected, "budget0"),
        "{ctx}"
    );
    for team in 0..2 {
        let want = list(value(expected, &format!("pen{team}")));
        assert_eq!(want.len(), 7, "{ctx}");
        let got: Vec<f64> = p.teams[team].players[..7]
            .iter()
            .map(|pl| f64::from(pl.penalty.code()))
            .collect();
        assert_eq!(got, want, "{ctx}: penalties of team {team}");
    }
}

fn check_monitor_packet(name: &str, bytes: &[u8], expected: &str) {
    let ctx = format!("{name}.monitor.bin vs manifest `{expected}`");
    // Robots must not act on the true-state view...
    assert_eq!(
        parse_control(bytes, SPL),
        Err(ControlError::MonitorPacket),
        "{ctx}"
    );
    // ...but tools can read it.
    let p = parse_control_any(bytes, SPL)
        .unwrap_or_else(|e| panic!("{name}.monitor.bin rejected: {e}"));
    assert_eq!(p.kind, ControlKind::Monitor, "{ctx}");
    assert_eq!(
        p.state.name().to_uppercase(),
        value(expected, "state"),
        "{ctx}"
    );
    assert_eq!(p.kicking_team, num::<u8>(expected, "kickingTeam"), "{ctx}");
}

#[test]
fn every_golden_packet_decodes_to_its_manifest_values() {
    let Some(dir) = golden_dir("golden") else {
        return;
    };
    let (scenarios, _) = manifest(&dir);
    assert_eq!(scenarios.len(), 14, "the manifest lists 14 scenarios");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).expect("golden dir readable") {
        let path = entry.expect("dir entry").path();
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        let Some(stem) = file.strip_suffix(".bin") else {
            continue;
        };
        let bytes = std::fs::read(&path).expect("packet readable");
        if let Some(name) = stem.strip_suffix(".players") {
            let e = scenarios
                .get(name)
                .unwrap_or_else(|| panic!("{file} not in manifest"));
            check_players_packet(name, &bytes, &e.players);
        } else if let Some(name) = stem.strip_suffix(".monitor") {
            let e = scenarios
                .get(name)
                .unwrap_or_else(|| panic!("{file} not in manifest"));
            check_monitor_packet(name, &bytes, &e.monitor);
        } else {
            assert_eq!(stem, "status_p3_t24", "unknown golden file {file}");
            continue;
        }
        // What we parse, we write back byte for byte.
        let p = parse_control_any(&bytes, SPL).unwrap();
        assert_eq!(
            p.encode().unwrap().as_slice(),
            bytes.as_slice(),
            "{file} re-encodes"
        );
        checked += 1;
    }
    assert_eq!(checked, 28, "14 players + 14 monitor packets");
}

#[test]
fn status_packet_is_byte_identical_to_the_gamecontrollers() {
    let Some(dir) = golden_dir("golden") else {
        return;
    };
    let (_, line) = manifest(&dir);
    common::check_status_packet(&dir, &line);
}
