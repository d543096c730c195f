//! A whistle's direction through the whole offline path (4-channel WAV -> FeatureStream's
//! direction band -> model -> fusion -> debounce -> SRP-PHAT): plane waves from known
//! directions at the NAO head's microphones, in crowd noise, with and without dead channels.

mod common;

use refsense_dsp::synth;
use whistle_inference::Detector;
use whistle_inference::direction::{MicArray, SPEED_OF_SOUND, angle_diff};
use whistle_inference::offline::{Event, detect_file};

use common::{RATE, crowd, shipped_model, write};

/// Oversampling of the rendering: delays are whole samples at 16 x 48 kHz (1.3 us; the NAO's
/// largest inter-microphone delay is ~350 us).
const OVER: usize = 16;

/// 4 channels of crowd noise plus one whistle arriving from (azimuth, elevation) as a plane
/// wave: each microphone hears it delayed by -p.u / c.
fn scene(azimuth_deg: f32, elevation_deg: f32, noise: f32, seed: u64) -> Vec<Vec<f32>> {
    scene_of(
        &[Whistle {
            azimuth_deg,
            elevation_deg,
            start_s: 0.8,
            dur_s: 0.7,
            f0: 3100.0,
            amp: 0.25,
        }],
        2.5,
        noise,
        seed,
    )
}

struct Whistle {
    azimuth_deg: f32,
    elevation_deg: f32,
    start_s: f32,
    dur_s: f32,
    f0: f32,
    amp: f32,
}

/// `dur` seconds of 4-channel crowd noise plus plane-wave whistles.
fn scene_of(whistles: &[Whistle], dur: f32, noise: f32, seed: u64) -> Vec<Vec<f32>> {
    let mut out = crowd(4, dur, noise, seed);
    for w in whistles {
        let (az, el) = (w.azimuth_deg.to_radians(), w.elevation_deg.to_radians());
        let u = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let mut fine = vec![0.0f32; (dur * (RATE as usize * OVER) as f32) as usize];
        synth::add_whistle(
            &mut fine,
            RATE * OVER as u32,
            w.start_s,
            w.dur_s,
            w.f0,
            w.amp,
        );
        for (c, p) in MicArray::nao().positions.iter().enumerate() {
            let delay_s = -(p[0] * u[0] + p[1] * u[1] + p[2] * u[2]) / SPEED_OF_SOUND;
            // The earliest microphone still starts after 0: shift everything by 1 ms.
            let shift = ((delay_s + 0.001) * (RATE as usize * OVER) as f32).round() as usize;
            for (i, v) in out[c].iter_mut().enumerate() {
                let j = (i * OVER).wrapping_sub(shift);
                if j < fine.len() {
                    *v += fine[j];
                }
            }
        }
    }
    out
}

fn the_whistle(channels: &[Vec<f32>], name: &str) -> Option<Event> {
    let model = shipped_model(name)?;
    let dir = tempfile::tempdir().unwrap();
    let wav = write(dir.path(), &format!("{name}.wav"), channels);
    let mut det = Detector::load(&model).unwrap();
    let r = detect_file(&mut det, &wav, true).unwrap();
    eprintln!("{}", serde_json::to_string(&r).unwrap());
    assert_eq!(r.events.len(), 1, "{name}: {:?}", r.events);
    Some(r.events[0].clone())
}

#[test]
fn whistles_from_every_side_are_located_within_a_few_degrees() {
    for (k, az) in [-150.0f32, -90.0, -30.0, 0.0, 45.0, 120.0, 180.0]
        .into_iter()
        .enumerate()
    {
        let Some(e) = the_whistle(&scene(az, 20.0, 0.02, 40 + k as u64), "direction_all_sides")
        else {
            return;
        };
        let got = e
            .azimuth_deg
            .expect("four healthy microphones give a direction");
        let err = angle_diff(got.to_radians(), az.to_radians()).to_degrees();
        assert!(
            err.abs() <= 6.0,
            "azimuth {az}: got {got:.1} (error {err:.1})"
        );
        // Positive, but low where the array is nearly ambiguous at this pitch (45 deg here).
        assert!(e.direction_confidence.unwrap() > 0.05, "{e:?}");
        assert!(e.coherence.unwrap() > 0.6, "{e:?}");
        assert!(e.distance_m.is_some());
    }
}

#[test]
fn a_dead_microphone_lowers_the_confidence_and_two_dead_ones_give_no_angle() {
    let mut x = scene(60.0, 20.0, 0.02, 7);
    let Some(full) = the_whistle(&x, "direction_four") else {
        return;
    };
    x[3].iter_mut().for_each(|v| *v = 0.0);
    let three = the_whistle(&x, "direction_three").unwrap();
    let got = three
        .azimuth_deg
        .expect("three microphones still span the plane");
    assert!(
        angle_diff(got.to_radians(), 60f32.to_radians())
            .to_degrees()
            .abs()
            <= 8.0,
        "{got}"
    );
    assert!(three.direction_confidence.unwrap() < full.direction_confidence.unwrap());
    x[2].iter_mut().for_each(|v| *v = 0.0);
    let two = the_whistle(&x, "direction_two").unwrap();
    assert_eq!(
        two.azimuth_deg, None,
        "two microphones cannot tell front from back"
    );
    assert_eq!(two.direction_confidence, None);
}

#[test]
fn a_mono_recording_has_no_direction_and_no_distance() {
    let x = scene(0.0, 20.0, 0.02, 3);
    let Some(e) = the_whistle(&x[..1], "direction_mono") else {
        return;
    };
    assert_eq!(e.azimuth_deg, None);
    assert_eq!(e.distance_m, None);
}

#[test]
fn a_louder_whistle_that_starts_during_another_is_an_event_of_its_own() {
    // The next field's whistle from -100 deg first; ours from 60 deg, 11 dB louder, starts
    // while it still sounds.
    let x = scene_of(
        &[
            Whistle {
                azimuth_deg: -100.0,
                elevation_deg: 10.0,
                start_s: 0.5,
                dur_s: 1.3,
                f0: 3100.0,
                amp: 0.1,
            },
            Whistle {
                azimuth_deg: 60.0,
                elevation_deg: 20.0,
                start_s: 1.1,
                dur_s: 0.6,
                f0: 3600.0,
                amp: 0.35,
            },
        ],
        2.5,
        0.01,
        11,
    );
    let Some(model) = shipped_model("direction_split") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let wav = write(dir.path(), "split.wav", &x);
    let near = |e: &Event, az: f32| {
        let got = e.azimuth_deg.expect("a direction");
        angle_diff(got.to_radians(), az.to_radians())
            .to_degrees()
            .abs()
            <= 8.0
    };
    let mut det = Detector::load(&model).unwrap();
    let r = detect_file(&mut det, &wav, true).unwrap();
    eprintln!("{}", serde_json::to_string(&r).unwrap());
    assert_eq!(r.events.len(), 2, "{:?}", r.events);
    let (first, second) = (&r.events[0], &r.events[1]);
    assert!(near(first, -100.0) && near(second, 60.0), "{:?}", r.events);
    assert!((first.start_s - 0.5).abs() < 0.05, "{first:?}");
    assert!((second.start_s - 1.1).abs() < 0.06, "{second:?}");
    assert!(
        (first.end_s - second.start_s).abs() < 1e-6,
        "{:?}",
        r.events
    );
    // Without the splitter it is one event, and its direction is the first whistle's.
    let mut det = Detector::load(&model).unwrap();
    det.split_config.enabled = false;
    let r = detect_file(&mut det, &wav, true).unwrap();
    assert_eq!(r.events.len(), 1, "{:?}", r.events);
    assert!(near(&r.events[0], -100.0), "{:?}", r.events);
}
