//! Guards the cost of one STFT feature frame (target <= 5 us median on the dev machine) and of
//! streaming a 21 ms chunk of 4-channel audio through resampling + STFT.

use criterion::{Criterion, criterion_group, criterion_main};
use refsense_dsp::{BINS, FeatureStream, Stft, WINDOW};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let x: Vec<f32> = (0..WINDOW)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    let mut stft = Stft::new();
    let mut out = [0.0; BINS];
    c.bench_function("stft_frame_1024", |b| {
        b.iter(|| black_box(stft.frame(black_box(&x), &mut out)))
    });

    let chunk: Vec<f32> = (0..1024).map(|i| (i as f32 * 0.37).sin() * 0.3).collect();
    for rate in [48_000u32, 44_100] {
        let mut stream = FeatureStream::new(rate, 4, 512).unwrap();
        c.bench_function(
            &format!("feature_stream_4ch_1024_frames_from_{rate}hz"),
            |b| {
                b.iter(|| {
                    let refs: [&[f32]; 4] = [&chunk, &chunk, &chunk, &chunk];
                    let mut n = 0;
                    stream.push(&refs, &mut |f| n += f.features.len());
                    black_box(n)
                })
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
