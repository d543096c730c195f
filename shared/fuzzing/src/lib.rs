//! What each fuzz target asserts, as one function per target: `fuzz/fuzz_targets/*.rs` call
//! these on libFuzzer's input (nightly, sanitizers), and `tests/corpus.rs` replays every file of
//! `fuzz/corpus/<target>/` through the same function on every `cargo test`, so a committed
//! corpus file that panics or breaks a round trip fails CI.

use std::path::Path;

mod team_comms_inputs;

pub use team_comms_inputs::team_comms;

/// One target's check: the input, and a file path it may write (the WAV and MCAP readers take
/// paths, as the services do).
pub type Check = fn(&[u8], &Path);

/// The fuzz targets (the `[[bin]]`s of `fuzz/Cargo.toml`) and their check.
pub const TARGETS: &[(&str, Check)] = &[
    ("control", |d, _| control(d)),
    ("status", |d, _| status(d)),
    ("team_message", |d, _| team_message(d)),
    ("wav", wav),
    ("image", |d, _| image(d)),
    ("supervisor_config", |d, _| supervisor_config(d)),
    ("team_config", |d, _| team_config(d)),
    ("mcap", mcap),
    ("team_comms", |d, _| team_comms(d)),
];

/// Control packet parser, in each league's layout: never panics; what it accepts re-encodes to
/// the same bytes.
pub fn control(data: &[u8]) {
    use refsense_spl::{League, parse_control, parse_control_any};
    for &league in League::ALL {
        let _ = parse_control(data, league);
        if let Ok(p) = parse_control_any(data, league) {
            assert_eq!(p.encode().as_deref(), Ok(data));
        }
    }
}

/// Status packet parser: never panics; what it accepts re-encodes to the same bytes.
pub fn status(data: &[u8]) {
    if let Ok(s) = refsense_spl::StatusPacket::parse(data) {
        assert_eq!(&s.encode().expect("accepted packets encode")[..], data);
    }
}

/// Team message parser: never panics; what it accepts re-encodes to the same bytes and fits
/// the 128-byte limit.
pub fn team_message(data: &[u8]) {
    use refsense_spl::{TEAM_MESSAGE_MAX_BYTES, TeamMessage};
    if let Ok(m) = TeamMessage::parse(data) {
        let bytes = m.encode().expect("accepted messages encode");
        assert_eq!(bytes, data);
        assert!(bytes.len() <= TEAM_MESSAGE_MAX_BYTES);
    }
}

/// WAV reading (`refsense_dsp::wav`, used by `capture --wav` and `audio-feature extract`): any
/// bytes give samples or a `WavError`, never a panic, an endless loop or a huge allocation;
/// what it reads stays within the header's promise, and integer PCM in [-1, 1] (float files
/// pass their values through: out-of-range, infinite and NaN samples included).
pub fn wav(data: &[u8], scratch: &Path) {
    use refsense_dsp::wav::{Format, WavStream};
    std::fs::write(scratch, data).expect("writing the fuzz input");
    if let Ok(mut stream) = WavStream::open(scratch) {
        let channels = stream.channels();
        let integer = stream.format() != Format::Float32;
        assert!((1..=8).contains(&channels));
        let total = stream.frames_total();
        let mut buf = vec![Vec::new(); channels];
        let mut read = 0u64;
        loop {
            match stream.read_chunk(1024, &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    read += n as u64;
                    assert!(read <= total, "read {read} frames of {total}");
                    for ch in &buf {
                        assert_eq!(ch.len(), n);
                        assert!(!integer || ch.iter().all(|x| (-1.0..=1.0).contains(x)));
                    }
                }
            }
        }
        let _ = refsense_dsp::wav::read(scratch);
    }
}

/// The image decoding path of `capture --images` (`camera_images::load_frame_image`) and
/// `pose-inference detect`: the same `image` calls on arbitrary bytes: decode with the format
/// guessed from the content, convert to RGB8, scale to fit 640x480 with an even width. Must
/// give an image or an error, never a panic or an allocation past the decoder's limits.
pub fn image(data: &[u8]) {
    let Ok(reader) = image::ImageReader::new(std::io::Cursor::new(data)).with_guessed_format()
    else {
        return;
    };
    let Ok(img) = reader.decode() else {
        return;
    };
    let img = img.to_rgb8();
    let (w, h) = img.dimensions();
    let s = (640.0 / f64::from(w)).min(480.0 / f64::from(h)).min(1.0);
    let nw = (((f64::from(w) * s) as u32) & !1).max(2);
    let nh = ((f64::from(h) * s) as u32).max(1);
    let out = image::imageops::resize(&img, nw, nh, image::imageops::FilterType::Triangle);
    assert!(out.width() <= 640 && out.height() <= 480);
    assert_eq!(out.as_raw().len(), (nw * nh * 3) as usize);
}

/// `supervisor`'s pipeline config (TOML): any text is accepted and valid, or rejected with an
/// error, never a panic.
pub fn supervisor_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = supervisor::config::PipelineConfig::parse(text) {
        assert!(!c.services.is_empty());
        assert!(c.supervisor.backoff_initial_ms >= 1);
    }
}

/// `team-comms`' config (TOML): any text parses or is rejected, and validation never panics.
pub fn team_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = team_comms::config::Config::from_toml(text)
        && c.validate().is_ok()
    {
        assert!((1..=20).contains(&c.player_number));
        let _ = c.team_port();
    }
}

/// The MCAP reader of `observe` (`observe info`, `observe dump`; `observe replay` reads with
/// the same `read_messages`): any file gives a summary or an error naming the file, never a
/// panic; a message count is the same for both readers.
pub fn mcap(data: &[u8], scratch: &Path) {
    std::fs::write(scratch, data).expect("writing the fuzz input");
    let info = observe::replay::info(scratch);
    let mut sink = Vec::new();
    let dump = observe::replay::dump(scratch, None, &mut sink);
    match (info, dump) {
        (Ok(info), Ok(end)) => {
            assert_eq!(info["messages"].as_u64(), Some(end.messages));
            assert_eq!(info["complete"].as_bool(), Some(end.truncated.is_none()));
            let lines = sink
                .split(|b| *b == b'\n')
                .filter(|l| !l.is_empty())
                .count();
            assert_eq!(lines as u64, end.messages, "one JSON line per message");
        }
        (Err(a), Err(b)) => {
            let file = scratch.display().to_string();
            assert!(a.to_string().contains(&file), "{a:#}");
            assert!(b.to_string().contains(&file), "{b:#}");
        }
        (a, b) => panic!("info and dump disagree: {a:?} / {b:?}"),
    }
}
