//! The service as a process: spectra of the demo scene published over iceoryx2 (an isolated
//! prefix) -> `whistle-inference run` -> WhistleEvents with the right times and the latency
//! header of the spectrum that closed each event.

mod common;

use std::io::BufRead as _;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use refsense_dsp::{DEFAULT_HOP, FeatureStream, MODEL_SAMPLE_RATE_HZ, WINDOW};
use refsense_msgs::{Header, Spectrum, Stage, WhistleEvent, monotonic_ns};
use refsense_transport::{PREFIX_ENV, Transport};

#[test]
fn service_publishes_debounced_events_with_the_latency_header() {
    let Some(model) = common::shipped_model("service") else {
        return;
    };
    let prefix = format!(
        "wi_test_{}_{}",
        std::process::id(),
        monotonic_ns() % 1_000_000
    );
    // SAFETY: the only test in this binary; set before any thread that reads the environment.
    unsafe { std::env::set_var(PREFIX_ENV, &prefix) };
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_whistle-inference"));
    cmd.arg("--model")
        .arg(&model)
        .arg("run")
        .env(PREFIX_ENV, &prefix)
        .env("RUST_LOG", "info")
        .stderr(Stdio::piped());
    let mut child = refsense_tests::Proc::spawn("whistle-inference", cmd);
    let stderr = child.child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("[whistle-inference] {line}");
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(30);
    while !rx
        .recv_timeout(deadline.saturating_duration_since(Instant::now()))
        .expect("whistle-inference did not start")
        .contains("model loaded")
    {}

    let transport = Transport::new("whistle-test").unwrap();
    let mut spectra = transport.publisher::<Spectrum>().unwrap();
    let events = transport.subscriber::<WhistleEvent>().unwrap();
    std::thread::sleep(Duration::from_millis(500)); // let the service subscribe

    let (x, whistles) = refsense_dsp::synth::demo_scene();
    let mut fs = FeatureStream::new(MODEL_SAMPLE_RATE_HZ, x.len(), DEFAULT_HOP).unwrap();
    let mut frames = Vec::new();
    let refs: Vec<&[f32]> = x.iter().map(Vec::as_slice).collect();
    fs.push(&refs, &mut |f| frames.push(f.clone()));
    let base = monotonic_ns();
    let start_of = |k: u64| base + k * DEFAULT_HOP as u64 * 1_000_000_000 / 48_000;
    for f in &frames {
        let start_ns = start_of(f.index);
        // capture_ns marks which spectrum a header came from.
        let header = Header::captured(start_ns, 1);
        spectra
            .publish(header, Stage::AudioFeature, monotonic_ns(), |s| {
                s.write_frame(f, DEFAULT_HOP, start_ns)
            })
            .unwrap();
        std::thread::sleep(Duration::from_micros(1500));
    }
    let mut all = Vec::new();
    let until = Instant::now() + Duration::from_secs(5);
    while all.len() < 2 * whistles.len() && Instant::now() < until {
        while let Some(s) = events.receive() {
            all.push((*s.payload(), *s.header()));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Every whistle: first its onset announcement, a few frames in, then the whole whistle.
    let (onsets, got): (Vec<_>, Vec<_>) = all.iter().partition(|(e, _)| e.is_onset());
    assert_eq!(got.len(), whistles.len(), "{all:?}");
    assert_eq!(onsets.len(), whistles.len(), "{all:?}");
    for (k, ((onset, oh), (whole, wh))) in onsets.iter().zip(&got).enumerate() {
        let at = |e: &WhistleEvent| all.iter().position(|(x, _)| x == e).unwrap();
        assert!(
            at(onset) < at(whole),
            "whistle {k}: onset published first: {all:?}"
        );
        assert_eq!(onset.start_ns, whole.start_ns, "whistle {k}");
        let lead_s = (whole.end_ns - onset.end_ns) as f64 / 1e9;
        assert!(
            (onset.end_ns - onset.start_ns) < 100_000_000 && lead_s > 0.15,
            "whistle {k}: onset within 0.1 s of the start, {lead_s:.3} s before the end: {onset:?} {whole:?}"
        );
        assert!(oh.capture_ns < wh.capture_ns, "whistle {k}: {oh:?} {wh:?}");
    }
    for ((e, h), &(s, end)) in got.iter().zip(&whistles) {
        let rel = |ns: u64| (ns - base) as f64 / 1e9;
        assert!(
            (rel(e.start_ns) - f64::from(s)).abs() < 0.12,
            "{e:?} vs {s}"
        );
        assert!(
            (rel(e.end_ns) - f64::from(end)).abs() < 0.2,
            "{e:?} vs {end}"
        );
        assert!(e.confidence >= 0.5 && e.channels_used == 4 && e.channel_mask != 0);
        assert!((2500.0..4000.0).contains(&e.peak_frequency_hz), "{e:?}");
        // The header is the closing spectrum's: captured after the event's last frame.
        assert!(h.capture_ns > e.end_ns - (WINDOW as u64 * 1_000_000_000 / 48_000));
        let stages: Vec<_> = h.stages().iter().map(|s| s.stage()).collect();
        assert_eq!(
            stages,
            [Some(Stage::AudioFeature), Some(Stage::WhistleInference)]
        );
    }
    let status = child.stop(Duration::from_secs(10));
    assert!(
        status.is_some_and(|s| s.success()),
        "clean exit on SIGTERM: {status:?}"
    );
}
