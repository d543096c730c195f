//! The pipeline under the supervisor: SIGKILL audio-feature, it comes back, data flows again.

use std::time::{Duration, Instant};

use refsense_msgs::Spectrum;
use refsense_tests::{Proc, isolate, json_lines, wait_for};
use refsense_transport::Transport;
use serde_json::Value;

fn status(config: &std::path::Path) -> Vec<Value> {
    json_lines(
        "supervisor",
        &["status", "--config", config.to_str().unwrap()],
    )
}

fn service<'a>(all: &'a [Value], name: &str) -> &'a Value {
    all.iter().find(|s| s["name"] == name).unwrap()
}

#[test]
fn a_killed_audio_feature_is_restarted_and_spectra_flow_again_within_a_second() {
    isolate("restart");
    let dir = tempfile::tempdir().unwrap();
    let (channels, _) = refsense_dsp::synth::demo_scene();
    let wav = dir.path().join("scene.wav");
    refsense_dsp::wav::write_i16(&wav, 48_000, &channels).unwrap();
    let config = dir.path().join("pipeline.toml");
    std::fs::write(
        &config,
        format!(
            r#"
[supervisor]
state_file = "{state}"
backoff_initial_ms = 50
[[service]]
name = "audio-feature"
[[service]]
name = "capture"
args = ["--wav", "{wav}", "--pace", "realtime", "--loop"]
"#,
            state = dir.path().join("state.json").display(),
            wav = wav.display()
        ),
    )
    .unwrap();

    let transport = Transport::new("restart-test").unwrap();
    let spectra = transport.subscriber::<Spectrum>().unwrap();
    let mut sup = Proc::start("supervisor", &["run", "--config", config.to_str().unwrap()]);

    // Wait until both run and spectra flow.
    wait_for(Duration::from_secs(10), || {
        while spectra.receive().is_some() {}
        let s = std::fs::metadata(dir.path().join("state.json"))
            .ok()
            .map(|_| status(&config))?;
        (s.iter().all(|v| v["state"] == "running") && spectra.received() > 20).then_some(())
    })
    .expect("pipeline running with spectra flowing");
    let before = status(&config);
    let capture_pid = service(&before, "capture")["pid"].as_u64().unwrap();
    let feature_pid = service(&before, "audio-feature")["pid"].as_u64().unwrap();
    assert_eq!(service(&before, "audio-feature")["restarts"], 0);

    // SAFETY: kill(2) on a pid the supervisor reported for our own pipeline.
    unsafe { libc::kill(feature_pid as i32, libc::SIGKILL) };
    let killed_at = Instant::now();
    std::thread::sleep(Duration::from_millis(30));
    while spectra.receive().is_some() {}

    let resumed = wait_for(Duration::from_secs(5), || {
        let mut got = false;
        while let Some(s) = spectra.receive() {
            got |= s.header().seq == 0 || s.payload().frame_index < 50;
        }
        got.then(|| killed_at.elapsed())
    })
    .expect("spectra flow again after the restart");
    assert!(
        resumed < Duration::from_secs(1),
        "spectra flowed again only after {resumed:?}"
    );

    let after = wait_for(Duration::from_secs(3), || {
        let s = status(&config);
        (service(&s, "audio-feature")["state"] == "running").then_some(s)
    })
    .unwrap();
    let feature = service(&after, "audio-feature");
    assert_eq!(feature["restarts"], 1, "{feature}");
    assert_ne!(feature["pid"].as_u64().unwrap(), feature_pid);
    assert_eq!(feature["last_exit"], "signal 9");
    let capture = service(&after, "capture");
    assert_eq!(
        capture["pid"].as_u64().unwrap(),
        capture_pid,
        "capture never stopped"
    );
    assert_eq!(capture["restarts"], 0);
    for s in &after {
        for key in ["name", "pid", "state", "restarts", "uptime_s"] {
            assert!(s.get(key).is_some(), "status lacks {key}: {s}");
        }
    }

    // SIGTERM stops everything, leaving no child behind.
    sup.terminate();
    assert!(sup.wait(Duration::from_secs(10)).success());
    for pid in [
        capture_pid,
        service(&after, "audio-feature")["pid"].as_u64().unwrap(),
    ] {
        // SAFETY: kill(pid, 0) only probes for existence.
        let alive = unsafe { libc::kill(pid as i32, 0) } == 0;
        assert!(!alive, "pid {pid} outlived the supervisor");
    }
    let stopped = status(&config);
    assert!(
        stopped
            .iter()
            .all(|s| s["state"] == "stopped" || s["state"] == "exited")
    );
}
