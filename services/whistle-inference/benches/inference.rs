//! Per-frame inference time, single thread: the shipped model next to the previously shipped
//! `small` model and the paper-reference model, each with both engines (refsense's direct
//! runner and tract) side by side, in one run. Input: real feature frames of the demo scene (crowd, gear whine, beep,
//! whistles). Prints a summary table (median of 2000 single-frame calls each, plus the batched
//! 4-channel call per frame and the MACs from MANIFEST.toml), then the criterion groups.
//!
//! `cargo bench -p whistle-inference --bench inference`

use std::path::Path;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use refsense_dsp::{BINS, DEFAULT_HOP, FeatureStream, MODEL_SAMPLE_RATE_HZ};
use whistle_inference::manifest::Manifest;
use whistle_inference::model::Engine;
use whistle_inference::{DEFAULT_MODEL, PREVIOUS_MODEL, REFERENCE_MODEL, WhistleModel};

fn frames() -> Vec<[f32; BINS]> {
    let (x, _) = refsense_dsp::synth::demo_scene();
    let mut fs = FeatureStream::new(MODEL_SAMPLE_RATE_HZ, x.len(), DEFAULT_HOP).unwrap();
    let refs: Vec<&[f32]> = x.iter().map(Vec::as_slice).collect();
    let mut out = Vec::new();
    let mut push = |f: &refsense_dsp::FeatureFrame| out.extend_from_slice(&f.features);
    fs.push(&refs, &mut push);
    fs.finish(&mut push);
    out
}

fn models() -> Vec<(&'static str, &'static str)> {
    let mut v = Vec::new();
    for (name, p) in [
        ("shipped", DEFAULT_MODEL),
        ("previous", PREVIOUS_MODEL),
        ("reference", REFERENCE_MODEL),
    ] {
        if Path::new(p).is_file() {
            v.push((name, p));
        } else {
            eprintln!("bench: {p} not found, skipped");
        }
    }
    v
}

fn median_us(mut f: impl FnMut(), n: usize) -> f64 {
    for _ in 0..n / 10 {
        f();
    }
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[n / 2]
}

fn summary(frames: &[[f32; BINS]]) {
    println!(
        "\n| model | engine | median per frame, batch 1 | per frame in a 4-channel batch | tract / direct (4-channel) | MACs/frame |"
    );
    println!("|---|---|---|---|---|---|");
    for (name, path) in models() {
        let mut m = WhistleModel::load(path).unwrap();
        m.warm_up(4).unwrap();
        let macs = Manifest::beside(Path::new(path))
            .and_then(|p| Manifest::read(&p).ok())
            .and_then(|mf| {
                mf.entry_for(Path::new(path))
                    .and_then(|(_, e)| e.macs_per_frame)
            })
            .map_or("n/a (no manifest)".to_string(), |m| m.to_string());
        let mut out = Vec::new();
        let mut i = 0;
        // Interleaved, so both engines see the same machine load.
        let mut rows = Vec::new();
        for engine in [Engine::Direct, Engine::Tract] {
            let mut run = |batch: &[[f32; BINS]], out: &mut Vec<f32>| match engine {
                Engine::Direct => m.infer_direct(batch, out).unwrap(),
                Engine::Tract => m.infer_tract(batch, out).unwrap(),
            };
            let one = median_us(
                || {
                    i = (i + 1) % frames.len();
                    run(std::slice::from_ref(&frames[i]), &mut out);
                    std::hint::black_box(&out);
                },
                2000,
            );
            let four = median_us(
                || {
                    i = (i + 4) % (frames.len() - 4);
                    run(&frames[i..i + 4], &mut out);
                    std::hint::black_box(&out);
                },
                1000,
            ) / 4.0;
            rows.push((engine, one, four));
        }
        let ratio = rows[1].2 / rows[0].2;
        for (engine, one, four) in rows {
            println!(
                "| {name} ({}) | {} | {:.4} ms | {:.4} ms | {} | {macs} |",
                Path::new(path).file_name().unwrap().to_string_lossy(),
                engine.name(),
                one / 1e3,
                four / 1e3,
                if engine == Engine::Tract {
                    format!("{ratio:.2}")
                } else {
                    "-".into()
                },
            );
        }
    }
    println!();
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    summary(&frames);
    let mut g = c.benchmark_group("whistle_inference_per_frame");
    for (name, path) in models() {
        let mut m = WhistleModel::load(path).unwrap();
        m.warm_up(4).unwrap();
        let mut i = 0;
        g.bench_function(format!("{name}/batch1"), |b| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                m.infer_one(&frames[i]).unwrap()
            })
        });
        let mut out = Vec::new();
        g.bench_function(format!("{name}/direct/batch4_(4 frames)"), |b| {
            b.iter(|| {
                i = (i + 4) % (frames.len() - 4);
                m.infer_direct(&frames[i..i + 4], &mut out).unwrap();
                out[0]
            })
        });
        g.bench_function(format!("{name}/tract/batch4_(4 frames)"), |b| {
            b.iter(|| {
                i = (i + 4) % (frames.len() - 4);
                m.infer_tract(&frames[i..i + 4], &mut out).unwrap();
                out[0]
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
