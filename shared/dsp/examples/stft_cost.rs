//! Runs N STFT feature frames, for instruction counting under valgrind (stable on a noisy
//! machine, unlike wall time): `valgrind --tool=callgrind target/release/examples/stft_cost 10000`.

use refsense_dsp::{BINS, Stft, WINDOW};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10_000);
    let x: Vec<f32> = (0..WINDOW)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    let mut stft = Stft::new();
    let mut out = [0.0; BINS];
    let mut acc = 0.0;
    for _ in 0..n {
        acc += stft.frame(&x, &mut out).max_db + out[7];
    }
    println!("{acc}");
}
