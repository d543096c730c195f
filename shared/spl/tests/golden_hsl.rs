//! Conformance against real packets from the 2026 Humanoid Soccer League GameController (6.0.1)
//! (`../shared/data/gamecontroller/hsl-2026/` and its `middle_advanced_24v5/`, described by
//! their `MANIFEST.txt`): every packet decodes to the values the GameController held, re-encodes
//! byte for byte, is refused by the SPL profile with an error naming its version, and the
//! status packet refsense builds equals the GameController's. Without `../shared` this test
//! says it skipped and passes.

mod common;
use common::{golden_dir, list, num, value};

use std::path::Path;

use refsense_spl::{
    ControlError, ControlKind, ControlPacket, Division, League, Penalty, Variant, parse_control,
    parse_control_any,
};

const HSL: League = League::Hsl2026;

struct Scenario {
    stem: String,
    players: String,
    monitor: String,
    monitor_same: bool,
}

struct Manifest {
    competition: String,
    scenarios: Vec<Scenario>,
    status: Option<String>,
}

fn manifest(dir: &Path) -> Manifest {
    let text = std::fs::read_to_string(dir.join("MANIFEST.txt")).expect("MANIFEST.txt readable");
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let meta = lines.next().expect("manifest header line");
    let mut m = Manifest {
        competition: value(meta, "competition").to_string(),
        scenarios: Vec::new(),
        status: None,
    };
    for line in lines {
        if line.starts_with("status_p3_t24") {
            m.status = Some(line.to_string());
            continue;
        }
        let cols: Vec<&str> = line.split(" | ").map(str::trim).collect();
        assert_eq!(cols.len(), 5, "unexpected manifest line: {line}");
        let body = |c: &str| {
            c.split_once(':')
                .expect("players(...): values")
                .1
                .to_string()
        };
        m.scenarios.push(Scenario {
            stem: cols[0].to_string(),
            players: body(cols[2]),
            monitor: body(cols[3]),
            monitor_same: cols[4].contains("same"),
        });
    }
    m
}

/// playersPerTeam and the division each competition sends.
fn competition(name: &str) -> (u8, Division) {
    match name {
        "small_advanced" => (7, Division::Small),
        "small_foundation" => (4, Division::Small),
        "middle_advanced" => (5, Division::Middle),
        "middle_foundation" => (3, Division::Middle),
        "large_advanced" => (5, Division::Large),
        "large_foundation" => (3, Division::Large),
        other => panic!("unknown competition {other}"),
    }
}

fn wire_list(
    p: &ControlPacket,
    team: usize,
    f: impl Fn(&refsense_spl::PlayerInfo) -> u8,
) -> Vec<f64> {
    p.teams[team].players[..7]
        .iter()
        .map(|pl| f64::from(f(pl)))
        .collect()
}

/// Every value the MANIFEST gives for one packet.
fn check(p: &ControlPacket, want: &str, ctx: &str) {
    assert_eq!(p.state.name().to_uppercase(), value(want, "state"), "{ctx}");
    assert_eq!(u8::from(p.stopped()), num::<u8>(want, "stopped"), "{ctx}");
    assert_eq!(
        p.set_play.wire_code(HSL),
        Some(num::<u8>(want, "setPlay")),
        "{ctx}"
    );
    assert_eq!(p.kicking_team, num::<u8>(want, "kickingTeam"), "{ctx}");
    assert_eq!(p.secs_remaining, num::<i16>(want, "secs"), "{ctx}");
    assert_eq!(p.secondary_time, num::<i16>(want, "sec2"), "{ctx}");
    assert_eq!(
        p.teams[0].message_budget,
        num::<u16>(want, "budget0"),
        "{ctx}"
    );
    assert_eq!(p.game_phase.code(), num::<u8>(want, "phase"), "{ctx}");
    assert_eq!(
        u8::from(p.first_half),
        num::<u8>(want, "firstHalf"),
        "{ctx}"
    );
    assert_eq!(
        format!("{}/{}", p.teams[0].team_number, p.teams[1].team_number),
        value(want, "teams"),
        "{ctx}"
    );
    assert_eq!(
        format!("{}:{}", p.teams[0].score, p.teams[1].score),
        value(want, "score"),
        "{ctx}"
    );
    for team in 0..2 {
        let pen = wire_list(p, team, |pl| pl.penalty.wire_code(HSL).unwrap());
        assert_eq!(
            pen,
            list(value(want, &format!("pen{team}"))),
            "{ctx}: penalties {team}"
        );
        let stu = wire_list(p, team, |pl| pl.secs_till_unpenalised);
        assert_eq!(
            stu,
            list(value(want, &format!("stu{team}"))),
            "{ctx}: timers {team}"
        );
    }
}

fn check_dir(dir: &Path) -> usize {
    let m = manifest(dir);
    assert_eq!(m.scenarios.len(), 18, "{}: 18 scenarios", dir.display());
    let (ppt, division) = competition(&m.competition);
    let mut checked = 0;
    for s in &m.scenarios {
        let read = |kind: &str| {
            let file = dir.join(format!("{}.{kind}.bin", s.stem));
            std::fs::read(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()))
        };
        let (players, monitor) = (read("players"), read("monitor"));
        let ctx = format!("{}/{}", m.competition, s.stem);

        let p = parse_control(&players, HSL).unwrap_or_else(|e| panic!("{ctx}.players: {e}"));
        assert_eq!(p.kind, ControlKind::Robots, "{ctx}");
        check(&p, &s.players, &format!("{ctx}.players"));
        assert_eq!(players.len(), num::<usize>(&s.players, "len"), "{ctx}");
        assert_eq!(p.version(), num::<u8>(&s.players, "ver"), "{ctx}");
        assert_eq!(p.packet_number, num::<u8>(&s.players, "pkt"), "{ctx}");
        assert_eq!(p.players_per_team, ppt, "{ctx}");
        assert!(
            matches!(p.variant, Variant::Hsl2026 { division: d, .. } if d == division),
            "{ctx}: {:?}",
            p.variant
        );
        for t in &p.teams {
            assert!(
                t.players[usize::from(ppt)..]
                    .iter()
                    .all(|pl| pl.penalty == Penalty::Substitute),
                "{ctx}: players above {ppt} are substitutes"
            );
        }

        // Robots never act on the monitor's true state; tools can read it.
        assert_eq!(
            parse_control(&monitor, HSL),
            Err(ControlError::MonitorPacket),
            "{ctx}"
        );
        let q = parse_control_any(&monitor, HSL).unwrap_or_else(|e| panic!("{ctx}.monitor: {e}"));
        assert_eq!(q.kind, ControlKind::Monitor, "{ctx}");
        check(&q, &s.monitor, &format!("{ctx}.monitor"));
        assert_eq!(players[4..] == monitor[4..], s.monitor_same, "{ctx}");

        for (bytes, packet) in [(&players, p), (&monitor, q)] {
            // What we parse, we write back byte for byte...
            assert_eq!(packet.encode().unwrap(), *bytes, "{ctx} re-encodes");
            // ...and a robot in the SPL profile refuses it, naming what it got.
            let e = parse_control(bytes, League::Spl2025).unwrap_err();
            assert!(
                matches!(
                    e,
                    ControlError::OtherLeague {
                        got: 19,
                        size: 198,
                        ..
                    }
                ),
                "{ctx}: {e}"
            );
            assert!(e.to_string().contains("version 19"), "{e}");
            assert!(e.to_string().contains("spl-2025"), "{e}");
            checked += 1;
        }
    }
    checked
}

#[test]
fn every_hsl_packet_of_both_competitions_decodes_to_its_manifest_values() {
    let Some(dir) = golden_dir("hsl-2026") else {
        return;
    };
    let small = check_dir(&dir);
    let middle = check_dir(&dir.join("middle_advanced_24v5"));
    assert_eq!(
        (small, middle),
        (36, 36),
        "18 players + 18 monitor packets each"
    );
}

#[test]
fn hsl_status_packet_is_byte_identical_to_the_gamecontrollers() {
    let Some(dir) = golden_dir("hsl-2026") else {
        return;
    };
    let line = manifest(&dir)
        .status
        .expect("manifest describes status_p3_t24");
    common::check_status_packet(&dir, &line);
}
