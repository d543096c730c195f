//! A WAV through `capture` -> `audio-feature` -> this test as separate processes over iceoryx2.

use std::time::Duration;

use refsense_dsp::{FeatureStream, wav};
use refsense_msgs::{AudioChunk, Spectrum, Stage};
use refsense_tests::{Proc, isolate, wait_for};
use refsense_transport::Transport;

fn scene(dir: &std::path::Path, channels: usize, rate: u32, seconds: f32) -> std::path::PathBuf {
    let n = (seconds * rate as f32) as usize;
    let mut rng = refsense_dsp::synth::Rng::new(7);
    let channels: Vec<Vec<f32>> = (0..channels)
        .map(|c| {
            let mut x = vec![0.0; n];
            refsense_dsp::synth::add_crowd(&mut x, rate, 0.02, &mut rng);
            refsense_dsp::synth::add_whistle(&mut x, rate, 0.5, 0.4, 3000.0 + 50.0 * c as f32, 0.3);
            x
        })
        .collect();
    let path = dir.join(format!("scene-{}ch-{rate}.wav", channels.len()));
    wav::write_i16(&path, rate, &channels).unwrap();
    path
}

/// The offline STFT of a file: the same FeatureStream, fed the whole file at once.
fn offline(path: &std::path::Path) -> Vec<Vec<[f32; 513]>> {
    let audio = wav::read(path).unwrap();
    let mut s = FeatureStream::new(audio.sample_rate_hz, audio.channels.len(), 512).unwrap();
    let refs: Vec<&[f32]> = audio.channels.iter().map(Vec::as_slice).collect();
    let mut frames = Vec::new();
    s.push(&refs, &mut |f| frames.push(f.features.clone()));
    frames
}

fn run_pipeline(channels: usize, rate: u32) {
    let prefix = isolate(&format!("audio{channels}x{rate}"));
    let dir = tempfile::tempdir().unwrap();
    let wav_path = scene(dir.path(), channels, rate, 2.0);
    let expected = offline(&wav_path);

    let transport = Transport::new("test-subscriber").unwrap();
    let spectra = transport.subscriber::<Spectrum>().unwrap();
    let chunks = transport.subscriber::<AudioChunk>().unwrap();
    let mut chunk_seqs = Vec::new();
    let mut feature = Proc::start("audio-feature", &[]);
    // Give audio-feature time to subscribe before the first chunk.
    std::thread::sleep(Duration::from_millis(300));
    let mut capture = Proc::start(
        "capture",
        &["--wav", wav_path.to_str().unwrap(), "--pace", "realtime"],
    );

    let mut got: Vec<(u64, u64, Vec<[f32; 513]>)> = Vec::new();
    wait_for(Duration::from_secs(20), || {
        while let Some(s) = spectra.receive() {
            let p = s.payload();
            let h = s.header();
            assert_eq!(
                h.stages().len(),
                2,
                "capture and audio-feature stamped the header"
            );
            assert_eq!(h.stages()[0].stage(), Some(Stage::AudioCapture));
            assert_eq!(h.stages()[1].stage(), Some(Stage::AudioFeature));
            assert!(h.capture_ns <= h.stages()[0].received_ns);
            assert_eq!(usize::from(p.channels), expected[0].len(), "channel count");
            got.push((
                h.seq,
                p.frame_index,
                p.features[..usize::from(p.channels)].to_vec(),
            ));
        }
        while let Some(c) = chunks.receive() {
            chunk_seqs.push(c.header().seq);
        }
        (got.len() >= expected.len()).then_some(())
    })
    .unwrap_or_else(|| panic!("got {} of {} spectra ({prefix})", got.len(), expected.len()));
    assert!(capture.wait(Duration::from_secs(10)).success());
    feature.terminate();
    assert!(
        feature.wait(Duration::from_secs(5)).success(),
        "clean exit on SIGTERM"
    );

    while let Some(c) = chunks.receive() {
        chunk_seqs.push(c.header().seq);
    }
    let frames = (2.0 * rate as f32) as usize;
    assert_eq!(
        chunk_seqs.len(),
        frames.div_ceil(1024),
        "every chunk arrived"
    );
    assert!(
        chunk_seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
        "chunk sequence numbers have no gap"
    );
    assert_eq!(chunks.lost(), 0);
    assert_eq!(got.len(), expected.len(), "exactly the offline frame count");
    assert_eq!(spectra.lost(), 0, "no spectrum lost");
    for (i, (seq, index, features)) in got.iter().enumerate() {
        assert_eq!(*seq, i as u64, "spectrum sequence numbers have no gap");
        assert_eq!(*index, i as u64, "frame indices have no gap");
        let max_err = features
            .iter()
            .zip(&expected[i])
            .flat_map(|(a, b)| a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs()))
            .fold(0.0f32, f32::max);
        assert!(max_err <= 1e-5, "frame {i}: max abs error {max_err}");
    }
}

// One test per file: the iceoryx2 prefix lives in the process environment, and `cargo test`
// runs the tests of one file as threads of one process.
#[test]
fn live_spectra_equal_the_offline_stft_with_no_chunk_or_spectrum_lost_for_3_to_8_channels_at_16_to_48_khz()
 {
    run_pipeline(4, 48_000);
    // A 44.1 kHz source is resampled to 48 kHz the same way live and offline.
    run_pipeline(4, 44_100);
    // Other robots' microphone arrays (the HSL's arm64 robots): 3 to 8 channels, 16 to 48 kHz,
    // with no code change (what capture reads is what the chunk says).
    run_pipeline(3, 16_000);
    run_pipeline(8, 32_000);
}
