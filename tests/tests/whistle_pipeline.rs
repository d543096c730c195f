//! A WAV through `capture` -> `audio-feature` -> `whistle-inference` -> this test as separate
//! processes over iceoryx2: the whistle in the scene becomes one whistle event at its time, and
//! the gear whine and the beep in the same scene do not.

use std::time::Duration;

use refsense_msgs::{Spectrum, Stage, WhistleEvent};
use refsense_tests::{Proc, isolate, wait_for};
use refsense_transport::Transport;

#[test]
fn the_demo_scene_gives_one_whistle_event_per_whistle_through_three_processes() {
    isolate("whistle");
    let dir = tempfile::tempdir().unwrap();
    let (channels, whistles) = refsense_dsp::synth::demo_scene();
    let wav = dir.path().join("scene.wav");
    refsense_dsp::wav::write_i16(&wav, 48_000, &channels).unwrap();

    let transport = Transport::new("whistle-test").unwrap();
    let events = transport.subscriber::<WhistleEvent>().unwrap();
    let spectra = transport.subscriber::<Spectrum>().unwrap();
    let _inference = Proc::start("whistle-inference", &["run"]);
    let _feature = Proc::start("audio-feature", &[]);
    std::thread::sleep(Duration::from_millis(500));
    let mut capture = Proc::start(
        "capture",
        &["--wav", wav.to_str().unwrap(), "--pace", "realtime"],
    );

    let mut stream_start_ns = None;
    let mut got = Vec::new();
    wait_for(Duration::from_secs(20), || {
        while let Some(s) = spectra.receive() {
            stream_start_ns.get_or_insert(s.payload().start_ns);
        }
        while let Some(e) = events.receive() {
            let stages: Vec<_> = e.header().stages().iter().map(|s| s.stage()).collect();
            assert_eq!(
                stages,
                [
                    Some(Stage::AudioCapture),
                    Some(Stage::AudioFeature),
                    Some(Stage::WhistleInference)
                ],
                "the event carries the latency of every stage since capture"
            );
            got.push(*e.payload());
        }
        (got.len() >= 2 * whistles.len() && !capture.is_running()).then_some(())
    })
    .unwrap_or_else(|| {
        panic!(
            "got {} whistle events, expected {}",
            got.len(),
            whistles.len()
        )
    });
    // Anything still in flight after the input ended would be a false event.
    std::thread::sleep(Duration::from_millis(700));
    while let Some(e) = events.receive() {
        got.push(*e.payload());
    }
    // Each whistle is announced at its onset, then as a whole; nothing for whine or beep.
    let (onsets, got): (Vec<WhistleEvent>, Vec<WhistleEvent>) =
        got.into_iter().partition(WhistleEvent::is_onset);
    assert_eq!(
        got.len(),
        whistles.len(),
        "one whole event per whistle, none for whine or beep: {got:?}"
    );
    assert_eq!(
        onsets.iter().map(|e| e.start_ns).collect::<Vec<_>>(),
        got.iter().map(|e| e.start_ns).collect::<Vec<_>>(),
        "one onset announcement per whistle, with its start: {onsets:?}"
    );
    let t0 = stream_start_ns.expect("spectra seen") as f64;
    for (e, (start, end)) in got.iter().zip(&whistles) {
        let (s, en) = ((e.start_ns as f64 - t0) / 1e9, (e.end_ns as f64 - t0) / 1e9);
        assert!(
            (s - f64::from(*start)).abs() < 0.25,
            "event starts at {s:.2} s, whistle at {start}"
        );
        assert!(
            (en - f64::from(*end)).abs() < 0.25,
            "event ends at {en:.2} s, whistle at {end}"
        );
        assert!(e.confidence > 0.5);
        assert!(e.channels_voted() >= 2, "several microphones heard it");
    }
}
