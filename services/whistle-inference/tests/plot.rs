//! `whistle-inference plot` and the progress bars: the picture shows the detected whistle where
//! it is, bad input gives a clear error, and piped `detect` output carries no progress bytes.

mod common;

use std::process::Command;

use refsense_dsp::synth;
use refsense_plot::testing::{assert_json_lines_without_progress, assert_plot_refuses};
use whistle_inference::plot::{self, EVENT_ALPHA, EVENT_RGB};

const EXE: &str = env!("CARGO_BIN_EXE_whistle-inference");

/// `EVENT_RGB` at `EVENT_ALPHA` over white, within rounding.
fn is_event_shade(p: &image::Rgb<u8>) -> bool {
    let want = |c: u8| 255.0 * (1.0 - EVENT_ALPHA) + f64::from(c) * EVENT_ALPHA;
    let [r, g, b] = p.0;
    [(r, EVENT_RGB.0), (g, EVENT_RGB.1), (b, EVENT_RGB.2)]
        .iter()
        .all(|&(got, c)| (f64::from(got) - want(c)).abs() <= 3.0)
}

#[test]
fn plot_of_a_synthetic_whistle_shades_its_event_and_draws_a_spectrogram() {
    let Some(model) = common::shipped_model("plot") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut x = common::crowd(2, 3.0, 0.02, 11);
    for ch in &mut x {
        synth::add_whistle(ch, common::RATE, 1.2, 0.6, 3150.0, 0.25);
    }
    let wav = common::write(dir.path(), "whistle.wav", &x);
    let png = dir.path().join("whistle.png");
    let mut det = whistle_inference::Detector::load(&model).unwrap();
    let opts = plot::Options::default();
    let (trace, layout) = plot::plot_file(&mut det, &wav, &png, &opts).unwrap();

    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (opts.width, opts.height));
    let events = &trace.report.events;
    assert_eq!(events.len(), 1, "one whistle: {events:?}");
    let (start, end) = (events[0].start_s, events[0].end_s);
    assert!(start > 1.0 && end < 2.0, "event at {start}-{end} s");

    // Probability panel, at p = 0.3 (below the curve during the whistle, off the grid lines).
    let y = layout.y_of_probability(0.3) as u32;
    let inside = layout.x_of((start + end) / 2.0) as u32;
    assert!(
        is_event_shade(img.get_pixel(inside, y)),
        "event span not shaded at ({inside}, {y}): {:?}",
        img.get_pixel(inside, y)
    );
    let shaded: Vec<u32> = (layout.probability.0..layout.probability.2)
        .map(|x| x as u32)
        .filter(|&x| is_event_shade(img.get_pixel(x, y)))
        .collect();
    let (lo, hi) = (layout.x_of(start) as u32, layout.x_of(end) as u32);
    assert!(
        shaded.iter().all(|&x| x + 2 >= lo && x <= hi + 2),
        "shading outside {lo}..{hi}: {:?}..{:?}",
        shaded.first(),
        shaded.last()
    );
    // The probability curve (trill dips, the rise and fall) crosses this row in a few columns.
    assert!(
        shaded.len() as u32 * 10 >= (hi - lo) * 9,
        "span {lo}..{hi}: only {} columns shaded",
        shaded.len()
    );

    // The spectrogram is a picture, not a flat fill: many colours, and the whistle band at
    // 3150 Hz brighter than 6 kHz noise during the whistle.
    let (sx0, sy0, sx1, sy1) = layout.spectrogram;
    let mut colours = std::collections::HashSet::new();
    for py in (sy0..sy1).step_by(3) {
        for px in (sx0..sx1).step_by(3) {
            colours.insert(img.get_pixel(px as u32, py as u32).0);
        }
    }
    assert!(colours.len() > 100, "{} colours", colours.len());
    let y_of_hz = |hz: f64| (sy1 - 1) - ((hz / 8000.0) * f64::from(sy1 - sy0 - 1)) as i32;
    let lum = |p: &image::Rgb<u8>| p.0.iter().map(|&c| u32::from(c)).sum::<u32>();
    let band = lum(img.get_pixel(inside, y_of_hz(3150.0) as u32));
    let noise = lum(img.get_pixel(inside, y_of_hz(6000.0) as u32));
    assert!(band > noise + 150, "whistle band {band} vs noise {noise}");
}

#[test]
fn plot_of_a_missing_or_broken_file_names_it_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.wav");
    std::fs::write(&text, b"definitely not RIFF").unwrap();
    let missing = dir.path().join("missing.wav");
    let short = common::write(dir.path(), "short.wav", &[vec![0.1; 500]]);
    for (file, what) in [
        (&text, "not a WAV"),
        (&missing, "not found"),
        (&short, "shorter than one STFT window"),
    ] {
        assert_plot_refuses(EXE, file, what);
    }
}

#[test]
fn plot_rejects_a_channel_the_file_does_not_have() {
    let dir = tempfile::tempdir().unwrap();
    let wav = common::write(dir.path(), "two.wav", &common::crowd(2, 1.0, 0.02, 3));
    let out = Command::new(EXE)
        .arg("plot")
        .arg(&wav)
        .args(["--channel", "5", "-o"])
        .arg(dir.path().join("x.png"))
        .output()
        .unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success());
    assert!(
        stderr.contains("two.wav")
            && stderr.contains("--channel 5")
            && stderr.contains("2 channel"),
        "{stderr}"
    );
}

#[test]
fn piped_detect_prints_json_lines_only_and_no_progress_bar() {
    let Some(model) = common::shipped_model("piped_detect") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let files: Vec<_> = (0..3)
        .map(|i| {
            common::write(
                dir.path(),
                &format!("f{i}.wav"),
                &common::crowd(1, 1.0, 0.02, 20 + i),
            )
        })
        .collect();
    let out = Command::new(EXE)
        .arg("--model")
        .arg(&model)
        .arg("detect")
        .args(&files)
        .output()
        .unwrap();
    let files: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    assert_json_lines_without_progress(&out, &files, "files");
}
