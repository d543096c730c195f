//! Generated scenes through the whole offline path (WAV -> FeatureStream -> model -> fusion ->
//! debounce): whistles are found at the right time, hard negatives are not.

mod common;

use std::path::Path;

use refsense_dsp::synth;
use whistle_inference::Detector;
use whistle_inference::offline::{FileReport, detect_file};

use common::{RATE, crowd, shipped_model, write};

fn detect(model: &Path, wav: &Path) -> FileReport {
    let mut det = Detector::load(model).unwrap();
    let r = detect_file(&mut det, wav, true).unwrap();
    eprintln!("{}", serde_json::to_string(&r).unwrap());
    r
}

#[test]
fn whistle_in_crowd_noise_is_detected_at_the_right_time() {
    let Some(model) = shipped_model("whistle_in_crowd_noise") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut x = crowd(4, 4.0, 0.03, 7);
    for (c, ch) in x.iter_mut().enumerate() {
        synth::add_whistle(ch, RATE, 1.2, 0.6, 2900.0, 0.15 + 0.04 * c as f32);
    }
    let r = detect(&model, &write(dir.path(), "crowd_whistle.wav", &x));
    assert!(r.whistle);
    assert_eq!(r.events.len(), 1, "{:?}", r.events);
    let e = &r.events[0];
    assert!((1.1..=1.35).contains(&e.start_s), "start {}", e.start_s);
    assert!((1.65..=1.95).contains(&e.end_s), "end {}", e.end_s);
    assert!(e.confidence >= 0.5);
    assert_eq!(e.channels_used, Some(4));
    let peak = e.peak_frequency_hz.unwrap();
    assert!((2600.0..=3200.0).contains(&peak), "peak {peak} Hz");
}

#[test]
fn demo_scene_gives_exactly_its_two_whistles() {
    let Some(model) = shipped_model("demo_scene") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (x, whistles) = synth::demo_scene();
    let r = detect(&model, &write(dir.path(), "demo.wav", &x));
    assert_eq!(r.events.len(), whistles.len(), "{:?}", r.events);
    for (e, &(s, end)) in r.events.iter().zip(&whistles) {
        assert!(
            (e.start_s - f64::from(s)).abs() < 0.12,
            "{e:?} vs {s}-{end}"
        );
        assert!((e.end_s - f64::from(end)).abs() < 0.2, "{e:?} vs {s}-{end}");
    }
}

#[test]
fn dead_and_clipped_channels_do_not_poison_the_decision() {
    let Some(model) = shipped_model("dead_and_clipped_channels") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut x = crowd(4, 3.0, 0.03, 11);
    for ch in &mut x[2..] {
        synth::add_whistle(ch, RATE, 1.0, 0.5, 3300.0, 0.2);
    }
    x[0].iter_mut().for_each(|v| *v = 0.0); // dead mic
    // Saturated mic: a full-scale square wave with a whistle-band tone riding on it.
    for (i, v) in x[1].iter_mut().enumerate() {
        let t = i as f32 / RATE as f32;
        *v = if (std::f32::consts::TAU * 3.0 * t).sin() >= 0.0 {
            1.0
        } else {
            -1.0
        };
    }
    let r = detect(&model, &write(dir.path(), "broken.wav", &x));
    assert_eq!(r.events.len(), 1, "{:?}", r.events);
    assert_eq!(r.events[0].channels_used, Some(2));
    assert_eq!(r.events[0].channel_mask.unwrap() & 0b11, 0);
    // Exactly what the two good microphones alone give: the broken ones changed nothing.
    let alone = detect(&model, &write(dir.path(), "good_only.wav", &x[2..]));
    assert_eq!(alone.events.len(), 1, "{:?}", alone.events);
    assert_eq!(r.events[0].start_s, alone.events[0].start_s);
    assert_eq!(r.events[0].end_s, alone.events[0].end_s);
    assert!((0.9..=1.3).contains(&r.events[0].start_s), "{:?}", r.events);

    // Without the whistle, the broken channels alone raise nothing.
    let mut y = crowd(4, 3.0, 0.03, 12);
    y[0] = x[0].clone();
    y[1] = x[1].clone();
    let r = detect(&model, &write(dir.path(), "broken_quiet.wav", &y));
    assert!(!r.whistle, "{:?}", r.events);
}

#[test]
fn every_wav_format_and_rate_goes_through_the_same_path() {
    let Some(model) = shipped_model("wav_formats") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut det = Detector::load(&model).unwrap();
    for (rate, bits, float, chans) in [
        (44_100u32, 16u16, false, 1usize),
        (16_000, 24, false, 2),
        (48_000, 32, false, 8),
        (96_000, 32, true, 3),
    ] {
        let n = (3.0 * rate as f32) as usize;
        let spec = hound::WavSpec {
            channels: chans as u16,
            sample_rate: rate,
            bits_per_sample: bits,
            sample_format: if float {
                hound::SampleFormat::Float
            } else {
                hound::SampleFormat::Int
            },
        };
        let mut rng = synth::Rng::new(3);
        let mut x = vec![0.0f32; n];
        synth::add_crowd(&mut x, rate, 0.02, &mut rng);
        // Whistle below 8 kHz so it survives the 16 kHz file's band limit.
        synth::add_whistle(&mut x, rate, 1.0, 0.6, 3000.0, 0.25);
        let p = dir
            .path()
            .join(format!("w{rate}_{bits}_{float}_{chans}.wav"));
        let mut w = hound::WavWriter::create(&p, spec).unwrap();
        let scale = f64::from((1u32 << (bits - 1)) - 1);
        for v in &x {
            for _ in 0..chans {
                if float {
                    w.write_sample(*v).unwrap();
                } else {
                    w.write_sample((f64::from(*v) * scale) as i32).unwrap();
                }
            }
        }
        w.finalize().unwrap();
        let r = detect_file(&mut det, &p, false).unwrap();
        assert_eq!(r.events.len(), 1, "{}: {:?}", p.display(), r.events);
        assert!(
            (0.9..=1.15).contains(&r.events[0].start_s),
            "{}: {:?}",
            p.display(),
            r.events
        );
    }
}

fn assert_no_whistle(name: &str, x: &[Vec<f32>]) {
    let Some(model) = shipped_model(name) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let r = detect(&model, &write(dir.path(), &format!("{name}.wav"), x));
    assert!(
        !r.whistle,
        "{name}: false whistle {:?} (max p {})",
        r.events, r.max_probability
    );
}

#[test]
fn gear_whine_is_not_a_whistle() {
    let mut x = crowd(4, 4.0, 0.01, 21);
    for ch in &mut x {
        synth::add_gear_whine(ch, RATE, 0.3, 3.4, 0.08);
    }
    assert_no_whistle("gear_whine", &x);
}

#[test]
fn speech_like_babble_is_not_a_whistle() {
    let x = crowd(4, 4.0, 0.12, 31);
    assert_no_whistle("babble", &x);
}

#[test]
fn a_pure_beep_is_not_a_whistle() {
    let mut x = crowd(4, 4.0, 0.01, 41);
    for ch in &mut x {
        synth::add_tone(ch, RATE, 1.0, 0.4, 1000.0, 0.2);
        synth::add_tone(ch, RATE, 2.5, 0.4, 2000.0, 0.2);
    }
    assert_no_whistle("beep", &x);
}

#[test]
fn a_pure_beep_at_whistle_pitch_is_not_a_whistle() {
    let mut x = crowd(4, 3.0, 0.01, 51);
    for ch in &mut x {
        synth::add_tone(ch, RATE, 1.0, 0.5, 3150.0, 0.2);
    }
    assert_no_whistle("beep_3150", &x);
}
