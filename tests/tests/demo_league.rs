//! `supervisor demo` in both leagues: the real processes on the embedded scene, the demo's
//! team and GameController speaking the league's packets. In each, the team acts on the
//! kick-off whistle (PLAYING) while the GameController still says SET; the HSL demo expects the
//! GameController's confirmation within its 10 s hidden kick-off.

use std::process::{Command, Stdio};
use std::time::Duration;

fn demo(league: &str) -> String {
    let mut cmd = Command::new(refsense_tests::bin("supervisor"));
    cmd.args(["demo", "--league", league])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut p = refsense_tests::Proc::spawn(&format!("demo {league}"), cmd);
    let mut out = p.child.stdout.take().expect("stdout");
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).map(|_| s)
    });
    let status = p.wait(Duration::from_secs(90));
    let text = reader.join().expect("reader").expect("utf-8 output");
    assert!(status.success(), "demo --league {league}: {status}\n{text}");
    text
}

/// The seconds until the GameController's expected confirmation on the first decision line
/// that acts on PLAYING while the GameController says SET.
fn playing_ahead_of_set(text: &str) -> f64 {
    let line = text
        .lines()
        .find(|l| {
            l.contains("TEAM DECISION")
                && l.contains("act on PLAYING")
                && l.contains("(GameController says SET)")
        })
        .unwrap_or_else(|| panic!("no PLAYING decision ahead of SET:\n{text}"));
    let after = line
        .split("expected to confirm in ")
        .nth(1)
        .unwrap_or_else(|| panic!("no expected confirmation: {line}"));
    after
        .trim_end_matches(" s")
        .parse()
        .unwrap_or_else(|e| panic!("{e}: {line}"))
}

#[test]
fn the_kick_off_whistle_moves_the_team_ahead_of_the_gamecontroller_in_both_leagues() {
    // HSL: confirmation within 8-10 s (v19); SPL: within 13-15 s (v18).
    for &league in refsense_spl::League::ALL {
        let text = demo(league.name());
        let banner = format!("v{} packets", league.control_version());
        assert!(
            text.contains(&format!("({league})")) && text.contains(&banner),
            "{text}"
        );
        let hidden_s = league.kick_off_hidden_ms() as f64 / 1000.0;
        let wait = playing_ahead_of_set(&text);
        assert!(
            (hidden_s - 2.0..=hidden_s).contains(&wait),
            "{league}: confirmation in {wait} s"
        );
    }
}
