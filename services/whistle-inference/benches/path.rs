//! The whole whistle path per 4-channel frame, single thread: STFT (`FeatureStream`) + the
//! shipped CKCNN on all four channels + fusion + debounce, with the direction estimate (the
//! PHAT cross spectra of every whistle frame and the SRP search at each event's onset and end,
//! and the splitter's watch for a second whistle), with the splitter off, and without any
//! direction (the frames carry no phase band, as before the direction existed), measured side
//! by side in one run, interleaved, on the demo scene (crowd, gear whine, beep, whistles; 4
//! microphones with the head's inter-mic delays).
//!
//! Prints a table of medians over repeated passes of the scene (per frame = pass time / frames)
//! and the ratio, then the criterion groups.
//!
//! `cargo bench -p whistle-inference --bench path`

use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use refsense_dsp::{DEFAULT_HOP, FeatureStream, MODEL_SAMPLE_RATE_HZ};
use whistle_inference::{DEFAULT_MODEL, Detector, FrameRef};

/// One pass of the scene through the path; returns (frames, events, located events).
fn pass(det: &mut Detector, audio: &[Vec<f32>], with_direction: bool) -> (u64, u32, u32) {
    let mut fs = FeatureStream::new(MODEL_SAMPLE_RATE_HZ, audio.len(), DEFAULT_HOP).unwrap();
    det.reset();
    let (mut frames, mut events, mut located) = (0u64, 0u32, 0u32);
    let mut on_frame = |f: &refsense_dsp::FeatureFrame| {
        let level: [f32; 4] = std::array::from_fn(|c| f.stats.get(c).map_or(0.0, |s| s.level_dbfs));
        let clip: [f32; 4] =
            std::array::from_fn(|c| f.stats.get(c).map_or(0.0, |s| s.clip_fraction));
        let n = f.features.len().min(4);
        let frame = FrameRef {
            start_ns: f.index * DEFAULT_HOP as u64 * 1_000_000_000
                / u64::from(MODEL_SAMPLE_RATE_HZ),
            features: &f.features[..n],
            level_dbfs: &level[..n],
            clip_fraction: &clip[..n],
            band: if with_direction { &f.band[..n] } else { &[] },
        };
        let step = det.process(&frame).unwrap();
        frames += 1;
        if let Some(e) = step.events.closed {
            events += 1;
            located += u32::from(e.azimuth().is_some());
        }
    };
    let mut chunk: Vec<&[f32]> = Vec::with_capacity(audio.len());
    let len = audio[0].len();
    let mut at = 0;
    while at < len {
        let end = (at + DEFAULT_HOP).min(len);
        chunk.clear();
        chunk.extend(audio.iter().map(|c| &c[at..end]));
        fs.push(&chunk, &mut on_frame);
        at = end;
    }
    fs.finish(&mut on_frame);
    (frames, events, located)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn summary(audio: &[Vec<f32>]) {
    let mut with = Detector::load(DEFAULT_MODEL).unwrap();
    let mut unsplit = Detector::load(DEFAULT_MODEL).unwrap();
    unsplit.split_config.enabled = false;
    let mut without = Detector::load(DEFAULT_MODEL).unwrap();
    let (frames, events, located) = pass(&mut with, audio, true);
    let (_, events_unsplit, located_unsplit) = pass(&mut unsplit, audio, true);
    let (_, events_without, located_without) = pass(&mut without, audio, false);
    let (mut a, mut u, mut b) = (Vec::new(), Vec::new(), Vec::new());
    let per_frame = |s: Instant| s.elapsed().as_secs_f64() * 1e6 / frames as f64;
    for _ in 0..15 {
        let s = Instant::now();
        std::hint::black_box(pass(&mut with, audio, true));
        a.push(per_frame(s));
        let s = Instant::now();
        std::hint::black_box(pass(&mut unsplit, audio, true));
        u.push(per_frame(s));
        let s = Instant::now();
        std::hint::black_box(pass(&mut without, audio, false));
        b.push(per_frame(s));
    }
    let (ma, mu, mb) = (median(a), median(u), median(b));
    println!(
        "\nwhistle path, {} channels, {frames} frames per pass, 15 interleaved passes",
        audio.len()
    );
    println!("| path | median per 4-channel frame | events (with a direction) |");
    println!("|---|---|---|");
    println!(
        "| STFT + CKCNN + fusion + debounce + direction + splitter | {ma:.1} µs | {events} ({located}) |"
    );
    println!("| the same, splitter off | {mu:.1} µs | {events_unsplit} ({located_unsplit}) |");
    println!(
        "| STFT + CKCNN + fusion + debounce, no direction | {mb:.1} µs | {events_without} ({located_without}) |"
    );
    println!("| ratio with / without direction | {:.3} | |", ma / mb);
    println!("| ratio splitter on / off | {:.3} | |\n", ma / mu);
}

fn bench(c: &mut Criterion) {
    let (audio, _) = refsense_dsp::synth::demo_scene();
    summary(&audio);
    let mut g = c.benchmark_group("whistle_path_scene");
    g.sample_size(10);
    for (name, dir) in [("with_direction", true), ("without_direction", false)] {
        let mut det = Detector::load(DEFAULT_MODEL).unwrap();
        g.bench_function(name, |b| b.iter(|| pass(&mut det, &audio, dir)));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
