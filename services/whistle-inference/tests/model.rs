//! Both engines (refsense's direct runner and tract) vs the training framework's reference
//! vectors, the two engines against each other over many inputs and every batch size, and
//! model load errors.

mod common;

use std::path::Path;

use refsense_dsp::BINS;
use whistle_inference::WhistleModel;

#[derive(serde::Deserialize)]
struct Reference {
    input_shape: Vec<usize>,
    input: Vec<f32>,
    output: Vec<f32>,
}

fn check_reference(model_file: &str) {
    let dir = common::models_dir();
    let onnx = dir.join(model_file);
    let json = dir.join(model_file.replace(".onnx", ".reference.json"));
    if !onnx.is_file() || !json.is_file() {
        eprintln!(
            "SKIPPED reference check for {model_file}: {} or {} not found (not exported yet)",
            onnx.display(),
            json.display()
        );
        return;
    }
    let r: Reference = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r.input_shape.len(), 2);
    assert_eq!(r.input_shape[1], BINS);
    let k = r.input_shape[0];
    assert_eq!(r.input.len(), k * BINS);
    assert_eq!(r.output.len(), k);
    let frames: Vec<[f32; BINS]> = r
        .input
        .chunks(BINS)
        .map(|c| c.try_into().unwrap())
        .collect();
    let mut m = WhistleModel::load(&onnx).unwrap();
    assert!(m.has_direct(), "{model_file}: the direct engine runs it");
    // Each engine batched (as the service runs the channels) and one frame at a time, and
    // whatever `infer` picks.
    let (mut direct, mut tract, mut auto) = (Vec::new(), Vec::new(), Vec::new());
    m.infer_direct(&frames, &mut direct).unwrap();
    m.infer_tract(&frames, &mut tract).unwrap();
    m.infer(&frames, &mut auto).unwrap();
    let mut worst = 0.0f32;
    for (i, f) in frames.iter().enumerate() {
        let mut one = Vec::new();
        m.infer_direct(std::slice::from_ref(f), &mut one).unwrap();
        let direct_one = one[0];
        m.infer_tract(std::slice::from_ref(f), &mut one).unwrap();
        for (engine, got) in [
            ("direct", direct[i]),
            ("direct, one frame", direct_one),
            ("tract", tract[i]),
            ("tract, one frame", one[0]),
            ("infer", auto[i]),
            ("infer_one", m.infer_one(f).unwrap()),
        ] {
            let err = (got - r.output[i]).abs();
            worst = worst.max(err);
            assert!(
                err <= 1e-5,
                "{model_file} frame {i}: {engine} {got}, reference {}",
                r.output[i]
            );
        }
    }
    eprintln!("{model_file}: {k} frames, max abs error {worst:e}");
}

/// The direct engine against tract over `count` frames of a model (noise of every level, tone
/// ridges anywhere in the band, sparse spikes, constant frames, the check frames), each frame
/// in one batch of size 1..=8 in turn (the lanes of a partial group are padding), to 1e-5.
fn engines_agree(model_file: &str, count: usize) {
    let onnx = common::models_dir().join(model_file);
    let mut m = WhistleModel::load(&onnx).unwrap();
    let mut rng = refsense_dsp::synth::Rng::new(0x9e37_79b9);
    let mut rnd = move || rng.uniform();
    let mut frames = whistle_inference::model::check_frames();
    while frames.len() < count {
        let level = rnd();
        let kind = frames.len() % 4;
        let ridge = 20.0 + rnd() * 480.0;
        let width = 0.5 + rnd() * 6.0;
        frames.push(core::array::from_fn(|i| {
            let x = match kind {
                0 => level * rnd(),
                1 => {
                    let d = (i as f32 - ridge) / width;
                    0.4 * level * rnd() + (-d * d).exp()
                }
                2 => (rnd() > 0.97) as u8 as f32,
                _ => level,
            };
            x.clamp(0.0, 1.0)
        }));
    }
    let (mut direct, mut tract) = (Vec::new(), Vec::new());
    let mut worst = 0.0f32;
    let mut start = 0;
    for n in (1..=8).cycle() {
        if start >= frames.len() {
            break;
        }
        let chunk = &frames[start..(start + n).min(frames.len())];
        start += n;
        m.infer_direct(chunk, &mut direct).unwrap();
        m.infer_tract(chunk, &mut tract).unwrap();
        assert_eq!(direct.len(), chunk.len());
        for (i, (d, t)) in direct.iter().zip(&tract).enumerate() {
            worst = worst.max((d - t).abs());
            assert!(
                (d - t).abs() <= 1e-5,
                "{model_file} batch {n} frame {i}: direct {d}, tract {t}"
            );
        }
    }
    eprintln!(
        "{model_file}: direct vs tract over {} frames, max abs difference {worst:e}",
        frames.len()
    );
}

#[test]
fn direct_engine_agrees_with_tract_over_many_inputs_and_batch_sizes() {
    for model in [
        "whistle-ckcnn-tiny.onnx",
        "whistle-ckcnn-tiny-v4.onnx",
        "whistle-ckcnn-small.onnx",
    ] {
        engines_agree(model, 2_000);
    }
    // The paper's architecture: ~50x the work per frame.
    engines_agree("whistle-ckcnn-reference.onnx", 200);
}

#[test]
fn shipped_model_matches_reference_vectors() {
    check_reference("whistle-ckcnn-tiny.onnx");
}

#[test]
fn previous_tiny_v4_model_matches_reference_vectors() {
    check_reference("whistle-ckcnn-tiny-v4.onnx");
}

#[test]
fn previous_small_model_matches_reference_vectors() {
    check_reference("whistle-ckcnn-small.onnx");
}

#[test]
fn reference_model_matches_reference_vectors() {
    check_reference("whistle-ckcnn-reference.onnx");
}

#[test]
fn load_errors_name_the_file_and_the_contract() {
    let e = WhistleModel::load(Path::new("/nonexistent/whistle.onnx"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nonexistent/whistle.onnx") && e.contains("[N, 513]"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"not a protobuf at all").unwrap();
    let e = format!("{:#}", WhistleModel::load(&junk).unwrap_err());
    assert!(e.contains("junk.onnx"), "{e}");
}

#[test]
fn models_that_break_the_io_contract_are_rejected_at_load() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    for (file, what) in [
        ("wrong-input-512.onnx", "does not accept f32 [N, 513]"),
        ("wrong-output-2.onnx", "output is"),
    ] {
        let e = format!("{:#}", WhistleModel::load(fixtures.join(file)).unwrap_err());
        assert!(
            e.contains(file) && e.contains(what) && e.contains("expected input `spectrum`"),
            "{e}"
        );
    }
}

/// Which engine runs when `REFSENSE_WHISTLE_ENGINE` does not force one: tract on CPUs with FMA,
/// the direct one without (the NAO), for every batch size.
#[test]
fn the_engine_follows_the_rule() {
    use whistle_inference::model::{Engine, cpu_has_fma};
    let onnx = common::models_dir().join("whistle-ckcnn-tiny.onnx");
    let m = WhistleModel::load(&onnx).unwrap();
    assert!(
        m.has_direct(),
        "the direct engine loads and agrees with tract"
    );
    // Without FMA (the NAO) the direct engine runs every batch; with FMA tract does.
    let want = if cpu_has_fma() {
        Engine::Tract
    } else {
        Engine::Direct
    };
    assert_eq!(m.engine(), want);
}
