//! What both golden tests need: the reference folder beside the checkout (or a SKIPPED line),
//! and the MANIFEST's `key=value` vocabulary.

use std::path::{Path, PathBuf};

/// `../shared/data/gamecontroller/<name>` when its `MANIFEST.txt` is there; otherwise prints
/// why the test skipped.
pub fn golden_dir(name: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/gamecontroller")
        .join(name);
    if dir.join("MANIFEST.txt").is_file() {
        Some(dir)
    } else {
        eprintln!(
            "SKIPPED: ../shared/data/gamecontroller/{name} not found (looked in {})",
            dir.display()
        );
        None
    }
}

/// The value after `key=` (spaces after `=` allowed): a word, or a `[...]` list.
pub fn value<'a>(text: &'a str, key: &str) -> &'a str {
    let pattern = format!("{key}=");
    let start = text
        .match_indices(&pattern)
        .map(|(i, _)| i)
        .find(|&i| i == 0 || !text.as_bytes()[i - 1].is_ascii_alphanumeric())
        .unwrap_or_else(|| panic!("manifest entry lacks {key}: {text}"))
        + pattern.len();
    let rest = text[start..].trim_start();
    if rest.starts_with('[') {
        &rest[..=rest.find(']').expect("unterminated list in manifest")]
    } else {
        rest.split_whitespace().next().unwrap_or("")
    }
}

pub fn list(text: &str) -> Vec<f64> {
    text.trim_matches(['[', ']'])
        .split(',')
        .map(|v| v.trim().parse().expect("number in manifest list"))
        .collect()
}

pub fn num<T: std::str::FromStr>(text: &str, key: &str) -> T
where
    T::Err: std::fmt::Debug,
{
    value(text, key).parse().expect("number in manifest")
}

/// The status packet a MANIFEST's `status_p3_t24` line describes, built by refsense, checked
/// byte for byte against the GameController's `status_p3_t24.bin` in `dir` (both leagues send
/// the same `RGrt` v4).
pub fn check_status_packet(dir: &Path, line: &str) {
    use refsense_spl::StatusPacket;
    let pose = list(value(line, "pose"));
    let ball = list(value(line, "ball"));
    let built = StatusPacket {
        player_number: num(line, "player"),
        team_number: num(line, "team"),
        fallen: num(line, "fallen"),
        pose: [pose[0] as f32, pose[1] as f32, pose[2] as f32],
        ball_age_s: num(line, "ballAge"),
        ball_mm: [ball[0] as f32, ball[1] as f32],
    };
    assert_eq!(
        (built.player_number, built.team_number, built.fallen),
        (3, 24, false)
    );
    let official = std::fs::read(dir.join("status_p3_t24.bin")).expect("status packet readable");
    assert_eq!(built.encode().unwrap().as_slice(), official.as_slice());
    assert_eq!(StatusPacket::parse(&official), Ok(built));
}
