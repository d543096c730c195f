//! The live capture paths, not file replay: `capture --alsa-device` through alsa-lib (always:
//! its user-space `file` plugin over the `null` PCM needs no sound card), through the kernel's
//! `snd-aloop` loopback card when it is loaded, and `capture --camera-device` through a
//! `v4l2loopback` camera when there is one. Where a device is missing the test says
//! `SKIPPED: <why>` and passes.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use refsense_msgs::{AudioChunk, CameraFrame, Stage};
use refsense_tests::{Proc, bin, isolate};
use refsense_transport::Transport;

const RATE: u32 = 48_000;
const CHANNELS: usize = 4;

/// The test signal: every sample says where it is (frame index and channel), so any chunk can
/// be checked on its own whatever the subscriber missed.
fn sample(frame: u64, channel: usize) -> i16 {
    (((frame * 7 + channel as u64 * 1000) % 30_000) as i32 - 15_000) as i16
}

fn write_raw(path: &Path, frames: u64) {
    let mut bytes = Vec::with_capacity(frames as usize * CHANNELS * 2);
    for f in 0..frames {
        for c in 0..CHANNELS {
            bytes.extend_from_slice(&sample(f, c).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

fn start_capture(args: &[&str], home: Option<&Path>) -> Proc {
    let mut cmd = Command::new(bin("capture"));
    cmd.args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    if let Some(home) = home {
        // alsa-lib reads ~/.asoundrc: the test's PCM definitions, for this child only.
        cmd.env("HOME", home);
    }
    Proc::spawn("capture", cmd)
}

/// Receives chunks for up to `timeout` and returns (chunks whose samples all match the test
/// signal, chunks that did not, every chunk seen).
fn check_chunks(
    sub: &refsense_transport::Subscriber<AudioChunk>,
    data_frames: u64,
    timeout: Duration,
    want_exact: usize,
) -> (usize, Vec<String>, usize) {
    let deadline = Instant::now() + timeout;
    let (mut exact, mut bad, mut seen) = (0, Vec::new(), 0);
    while Instant::now() < deadline && exact < want_exact {
        let Some(s) = sub.receive() else {
            std::thread::yield_now();
            continue;
        };
        seen += 1;
        let p = s.payload();
        let h = s.header();
        assert_eq!(p.sample_rate_hz, RATE);
        assert_eq!(p.channels as usize, CHANNELS);
        assert_eq!(h.stages()[0].stage(), Some(Stage::AudioCapture));
        let first = p.first_frame;
        if first + u64::from(p.frames) > data_frames {
            continue; // past the end of the data (the slave PCM's silence)
        }
        let mismatch = (0..CHANNELS).find_map(|c| {
            p.channel(c).iter().enumerate().find_map(|(k, &v)| {
                let want = f32::from(sample(first + k as u64, c)) / 32_768.0;
                (v != want).then(|| format!("frame {} ch {c}: {v} != {want}", first + k as u64))
            })
        });
        match mismatch {
            None => exact += 1,
            Some(m) => bad.push(m),
        }
    }
    (exact, bad, seen)
}

#[test]
fn alsa_capture_delivers_the_exact_samples_of_the_device() {
    isolate("alsa_file_plugin");
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("mics.raw");
    let data_frames = 10 * u64::from(RATE);
    write_raw(&raw, data_frames);
    // A capture PCM in user space: `null` produces the timing-free stream, the `file` plugin
    // replaces its samples by the file's (S16_LE, 4 ch interleaved). Everything capture does with
    // a real card happens: snd_pcm_open, hw params, readi, conversion, publishing.
    std::fs::write(
        dir.path().join(".asoundrc"),
        format!(
            "pcm.refsense_mics {{\n type file\n slave.pcm \"null\"\n file \"/dev/null\"\n \
             infile \"{}\"\n format \"raw\"\n}}\n",
            raw.display()
        ),
    )
    .unwrap();

    let transport = Transport::new("test-live-alsa").unwrap();
    let chunks = transport.subscriber::<AudioChunk>().unwrap();
    let mut capture = start_capture(
        &[
            "--alsa-device",
            "refsense_mics",
            "--channels",
            "4",
            "--rate",
            "48000",
            "--format",
            "s16",
        ],
        Some(dir.path()),
    );
    let (exact, bad, seen) = check_chunks(&chunks, data_frames, Duration::from_secs(20), 50);
    assert!(
        capture.is_running(),
        "capture exited while the device was open"
    );
    capture.terminate();
    capture.wait(Duration::from_secs(5));
    assert!(bad.is_empty(), "samples differ from the device's: {bad:?}");
    assert!(
        exact >= 50,
        "only {exact} complete chunks of device data among {seen} chunks"
    );
}

/// The card index of the `snd-aloop` loopback card, from /proc/asound/cards.
fn loopback_card() -> Result<u32, String> {
    let cards = std::fs::read_to_string("/proc/asound/cards").map_err(|e| {
        format!("/proc/asound/cards: {e}: this kernel has no ALSA (try `sudo modprobe snd-aloop`)")
    })?;
    cards
        .lines()
        .find(|l| l.contains("Loopback"))
        .and_then(|l| l.split_whitespace().next()?.parse().ok())
        .ok_or_else(|| "no Loopback card in /proc/asound/cards (`sudo modprobe snd-aloop`)".into())
}

#[test]
fn alsa_capture_through_the_snd_aloop_loopback_card() {
    isolate("alsa_aloop");
    let card = match loopback_card() {
        Ok(c) => c,
        Err(why) => return println!("SKIPPED: snd-aloop: {why}"),
    };
    if Command::new("aplay").arg("--version").output().is_err() {
        return println!("SKIPPED: snd-aloop: `aplay` not found (apt-get install alsa-utils)");
    }
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("mics.raw");
    let data_frames = 5 * u64::from(RATE);
    write_raw(&raw, data_frames);
    let transport = Transport::new("test-live-aloop").unwrap();
    let chunks = transport.subscriber::<AudioChunk>().unwrap();
    // What is played into hw:N,0 comes out of hw:N,1 bit for bit; the samples are checked
    // against the signal relative to the first sample heard, since playback starts later.
    let device = format!("hw:{card},1");
    let mut capture = start_capture(
        &[
            "--alsa-device",
            &device,
            "--channels",
            "4",
            "--rate",
            "48000",
        ],
        None,
    );
    std::thread::sleep(Duration::from_millis(500));
    let mut play = Command::new("aplay");
    play.args([
        "-q",
        "-D",
        &format!("hw:{card},0"),
        "-t",
        "raw",
        "-f",
        "S16_LE",
    ])
    .args(["-c", "4", "-r", "48000"])
    .arg(&raw);
    // Stopped on every exit path, like the services.
    let mut play = Proc::spawn("aplay", play);
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut heard: Vec<Vec<f32>> = vec![Vec::new(); CHANNELS];
    while Instant::now() < deadline && heard[0].len() < RATE as usize {
        if let Some(s) = chunks.receive() {
            let p = s.payload();
            for (c, h) in heard.iter_mut().enumerate() {
                h.extend_from_slice(p.channel(c));
            }
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let _ = play.child.wait();
    capture.terminate();
    capture.wait(Duration::from_secs(5));
    let start = heard[0]
        .iter()
        .position(|&v| v != 0.0)
        .expect("nothing but silence came out of the loopback card");
    let first = (0..30_000u64)
        .find(|&f| f32::from(sample(f, 0)) / 32_768.0 == heard[0][start])
        .expect("the first sample heard is not part of the signal");
    for (c, h) in heard.iter().enumerate() {
        for (k, &v) in h[start..].iter().take(RATE as usize / 2).enumerate() {
            assert_eq!(
                v,
                f32::from(sample(first + k as u64, c)) / 32_768.0,
                "ch {c} +{k}"
            );
        }
    }
}

/// A `v4l2loopback` device: /sys/class/video4linux/videoN whose name the module gave it.
fn loopback_camera() -> Result<PathBuf, String> {
    let dir = Path::new("/sys/class/video4linux");
    let entries = std::fs::read_dir(dir).map_err(|e| {
        format!(
            "{}: {e}: no V4L2 in this kernel (`sudo modprobe v4l2loopback`)",
            dir.display()
        )
    })?;
    for e in entries.flatten() {
        let name = std::fs::read_to_string(e.path().join("name")).unwrap_or_default();
        let module = std::fs::read_link(e.path().join("device/driver/module")).ok();
        let is_loopback = module.is_some_and(|m| m.ends_with("v4l2loopback"))
            || name.to_lowercase().contains("dummy");
        if is_loopback {
            return Ok(Path::new("/dev").join(e.file_name()));
        }
    }
    Err("no v4l2loopback device (`sudo modprobe v4l2loopback`)".into())
}

#[test]
fn v4l2_capture_through_a_v4l2loopback_camera() {
    isolate("v4l2_loopback");
    let device = match loopback_camera() {
        Ok(d) => d,
        Err(why) => return println!("SKIPPED: v4l2loopback: {why}"),
    };
    // This capture must have been built with the V4L2 feature.
    let probe = Command::new(bin("capture"))
        .args(["--camera-device", "/nonexistent"])
        .output()
        .unwrap();
    if String::from_utf8_lossy(&probe.stderr).contains("without V4L2 support") {
        return println!(
            "SKIPPED: v4l2loopback: capture built without the `v4l2` feature \
             (cargo build -p capture --features v4l2)"
        );
    }
    if Command::new("ffmpeg").arg("-version").output().is_err() {
        return println!("SKIPPED: v4l2loopback: `ffmpeg` (the frame writer) not found");
    }
    let transport = Transport::new("test-live-v4l2").unwrap();
    let frames = transport.subscriber::<CameraFrame>().unwrap();
    let mut writer = Command::new("ffmpeg");
    writer
        .args(["-loglevel", "error", "-re", "-f", "lavfi", "-i"])
        .args([
            "testsrc=size=640x480:rate=30",
            "-t",
            "20",
            "-pix_fmt",
            "yuyv422",
            "-f",
            "v4l2",
        ])
        .arg(&device);
    let mut writer = Proc::spawn("ffmpeg", writer);
    std::thread::sleep(Duration::from_millis(1000));
    let mut capture = start_capture(&["--camera-device", device.to_str().unwrap()], None);
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut got = 0;
    while Instant::now() < deadline && got < 10 {
        if let Some(s) = frames.receive() {
            let p = s.payload();
            assert_eq!((p.width, p.height), (640, 480));
            assert_eq!(p.pixels().len(), 640 * 480 * 2);
            assert!(
                p.pixels().iter().any(|&b| b != p.pixels()[0]),
                "a blank frame"
            );
            got += 1;
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    capture.terminate();
    capture.wait(Duration::from_secs(5));
    writer.stop(Duration::from_secs(1));
    assert!(got >= 10, "{got} frames from {}", device.display());
}
