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
