//! Shared test helpers: the model files, scene generation and WAV writing.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use refsense_dsp::synth::{self, Rng};

pub const RATE: u32 = 48_000;

pub fn models_dir() -> PathBuf {
    PathBuf::from(whistle_inference::MODELS_DIR)
}

/// The shipped model (or `$WHISTLE_TEST_MODEL`, to run the scene tests against another
/// model), or `None` with a message saying why the test is skipped.
pub fn shipped_model(test: &str) -> Option<PathBuf> {
    let p = std::env::var_os("WHISTLE_TEST_MODEL").map_or_else(
        || PathBuf::from(whistle_inference::DEFAULT_MODEL),
        PathBuf::from,
    );
    if p.is_file() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED {test}: {} not found (the training side has not exported it yet)",
            p.display()
        );
        None
    }
}

/// `n` channels of crowd noise, `dur_s` long, different per channel.
pub fn crowd(n: usize, dur_s: f32, amp: f32, seed: u64) -> Vec<Vec<f32>> {
    (0..n)
        .map(|c| {
            let mut rng = Rng::new(seed + c as u64);
            let mut x = vec![0.0f32; (dur_s * RATE as f32) as usize];
            synth::add_crowd(&mut x, RATE, amp, &mut rng);
            x
        })
        .collect()
}

pub fn write(dir: &Path, name: &str, channels: &[Vec<f32>]) -> PathBuf {
    let p = dir.join(name);
    refsense_dsp::wav::write_i16(&p, RATE, channels).unwrap();
    p
}
