//! Every committed fuzz corpus file (`fuzz/corpus/<target>/*`) through its target's check, on
//! the stable toolchain: what a fuzzing campaign found and kept stays a regression test. Each
//! target of `fuzz/Cargo.toml` must have a check and a non-empty corpus, and each corpus a
//! target.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use refsense_fuzzing::TARGETS;

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

/// The `[[bin]]` names of `fuzz/Cargo.toml`.
fn fuzz_targets() -> BTreeSet<String> {
    let manifest = std::fs::read_to_string(fuzz_dir().join("Cargo.toml")).expect("fuzz/Cargo.toml");
    let mut names = BTreeSet::new();
    let mut in_bin = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_bin = line == "[[bin]]";
        } else if in_bin && let Some(v) = line.strip_prefix("name = ") {
            names.insert(v.trim_matches('"').to_string());
        }
    }
    names
}

#[test]
fn every_fuzz_target_has_a_check_and_a_committed_corpus() {
    let checks: BTreeSet<String> = TARGETS.iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        fuzz_targets(),
        checks,
        "fuzz/Cargo.toml [[bin]]s vs refsense_fuzzing::TARGETS"
    );
    let corpora: BTreeSet<String> = std::fs::read_dir(fuzz_dir().join("corpus"))
        .expect("fuzz/corpus")
        .map(|e| {
            e.expect("corpus entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    assert_eq!(corpora, checks, "fuzz/corpus/ directories vs the targets");
}

#[test]
fn every_committed_fuzz_corpus_file_passes_its_targets_checks() {
    let scratch = tempfile::tempdir().expect("temporary directory");
    let mut failures = Vec::new();
    for (target, check) in TARGETS {
        let dir = fuzz_dir().join("corpus").join(target);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.expect("corpus entry").path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{}: empty corpus", dir.display());
        let path = scratch.path().join(format!("{target}.input"));
        for file in &files {
            let data = std::fs::read(file).expect("reading a corpus file");
            if let Err(panic) = std::panic::catch_unwind(|| check(&data, &path)) {
                let why = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                failures.push(format!("{}: {why}", file.display()));
            }
        }
        eprintln!("{target}: {} corpus files", files.len());
    }
    assert!(
        failures.is_empty(),
        "corpus files that fail their target:\n{}",
        failures.join("\n")
    );
}

/// A stable-toolchain floor under the `team_comms` target between fuzzing campaigns: random
/// byte strings (xorshift, fixed seed) as input sequences.
#[test]
fn random_input_sequences_never_break_the_team_comms_state_machine() {
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for _ in 0..300 {
        let len = (next() % 1024) as usize;
        let data: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        refsense_fuzzing::team_comms(&data);
    }
}

/// Writes the hand-made seeds of `fuzz/corpus/mcap/` (run with `--ignored` to regenerate):
/// a recording as `observe record` writes it (refsense channels, header + payload bytes),
/// LZ4-compressed and not, one cut short in the middle of a record, and one with a foreign
/// channel and a message shorter than the header.
#[test]
#[ignore = "writes fuzz/corpus/mcap/; run by hand to regenerate the seeds"]
fn writes_the_mcap_seed_corpus() {
    use refsense_msgs::Topic as _;
    use refsense_msgs::raw::{HEADER_BYTES, header_bytes};
    use std::collections::BTreeMap;

    fn recording(compress: bool, odd: bool) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let options = mcap::WriteOptions::new()
            .profile(observe::format::PROFILE)
            .compression(compress.then_some(mcap::Compression::Lz4));
        let mut w = mcap::Writer::with_options(&mut out, options).expect("MCAP writer");
        let mut channels = Vec::new();
        for topic in [
            refsense_msgs::WhistleEvent::SERVICE,
            refsense_msgs::GameStateDecision::SERVICE,
        ] {
            let info = observe::ports::topic_info(topic).expect("known topic");
            let (name, data) = observe::format::schema(&info);
            let schema = w
                .add_schema(&name, observe::format::SCHEMA_ENCODING, &data)
                .expect("schema");
            let channel = w
                .add_channel(
                    schema,
                    topic,
                    observe::format::MESSAGE_ENCODING,
                    &observe::format::channel_metadata(&info),
                )
                .expect("channel");
            channels.push((channel, info.payload_size));
        }
        if odd {
            let foreign = w
                .add_channel(0, "/camera/image", "cdr", &BTreeMap::new())
                .expect("foreign channel");
            channels.push((foreign, 3));
        }
        for i in 0..3u64 {
            for &(channel, size) in &channels {
                let mut header = refsense_msgs::Header {
                    seq: i,
                    capture_ns: 1_000_000 * i,
                    ..Default::default()
                };
                header.push_stage(refsense_msgs::Stage::AudioCapture, 10 * i, 10 * i + 5);
                let mut data = header_bytes(&header).to_vec();
                data.resize(HEADER_BYTES + size, 0x11);
                if odd && i == 1 {
                    data.truncate(HEADER_BYTES / 2);
                }
                let h = mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: i as u32,
                    log_time: 1_000 + i,
                    publish_time: 900 + i,
                };
                w.write_to_known_channel(&h, &data).expect("message");
            }
        }
        w.finish().expect("finishing the MCAP file");
        drop(w);
        out.into_inner()
    }
    let dir = fuzz_dir().join("corpus/mcap");
    std::fs::create_dir_all(&dir).expect("fuzz/corpus/mcap");
    let plain = recording(false, false);
    std::fs::write(dir.join("seed-plain.mcap"), &plain).expect("seed");
    std::fs::write(dir.join("seed-lz4.mcap"), recording(true, false)).expect("seed");
    std::fs::write(dir.join("seed-cut.mcap"), &plain[..plain.len() * 2 / 3]).expect("seed");
    std::fs::write(dir.join("seed-odd.mcap"), recording(false, true)).expect("seed");
}
