//! The models reach the locked-test clip metrics `MANIFEST.toml` reports for them (issue #13),
//! through the same `eval` path as `whistle-inference eval --subset test` (features, tract,
//! fusion, debounce; threshold and debounce from the manifest). Exact counts: a model, label,
//! split or decision change that moves one test clip fails here.

use std::path::{Path, PathBuf};

use whistle_inference::{Detector, eval};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn count(entry: &toml::Value, key: &str) -> u64 {
    entry
        .get(key)
        .and_then(toml::Value::as_integer)
        .unwrap_or_else(|| panic!("MANIFEST.toml entry lacks {key}")) as u64
}

fn check(name: &str, entry: &toml::Value, labels: &[eval::Label], data: &Path) {
    let models = workspace().join("models/whistle");
    let file = models.join(entry["file"].as_str().unwrap());
    let mut det = Detector::load(&file).unwrap();
    let rep = eval::evaluate(
        &mut det,
        labels,
        data,
        "test",
        &indicatif::ProgressBar::hidden(),
    )
    .unwrap();
    eprintln!(
        "{name}: locked test clip {:?}, frame P {:.4} R {:.4}, gear_only triggered {:?}",
        rep.clip, rep.frame.precision, rep.frame.recall, rep.gear_only_triggered
    );
    assert!(
        rep.failed.is_empty(),
        "{name}: clips failed: {:?}",
        rep.failed
    );
    assert_eq!(
        rep.clips as u64,
        count(entry, "locked_test_clips"),
        "{name}: clips"
    );
    let got = (rep.clip.tp, rep.clip.fp, rep.clip.fn_, rep.clip.tn);
    let want = (
        count(entry, "locked_test_clip_tp"),
        count(entry, "locked_test_clip_fp"),
        count(entry, "locked_test_clip_fn"),
        count(entry, "locked_test_clip_tn"),
    );
    assert_eq!(got, want, "{name}: locked-test clip (TP, FP, FN, TN)");
    assert_eq!(
        rep.gear_only_triggered.len() as u64,
        count(entry, "locked_test_gear_only_triggered"),
        "{name}: gear_only clips triggered {:?}",
        rep.gear_only_triggered
    );
    let f1 = entry["locked_test_clip_f1"].as_float().unwrap();
    assert!(
        rep.clip.f1 >= f1 - 5e-5,
        "{name}: clip F1 {} < reported {f1}",
        rep.clip.f1
    );
}

#[test]
fn models_reach_their_reported_locked_test_clip_metrics() {
    let ws = workspace();
    let data = ws.join("../shared/data/whistle/runswift2015-robot-triggered");
    if !data.is_dir() {
        eprintln!("SKIPPED: ../shared absent ({} not found)", data.display());
        return;
    }
    let models = ws.join("models/whistle");
    let labels = eval::read_labels(
        &models.join("labels/runswift2015.csv"),
        Some(&models.join("labels/split.csv")),
    )
    .unwrap();
    assert!(
        labels.iter().any(|l| l.split.as_deref() == Some("test")),
        "split.csv has no test split"
    );
    let manifest: toml::Value =
        toml::from_str(&std::fs::read_to_string(models.join("MANIFEST.toml")).unwrap()).unwrap();
    let shipped = manifest["shipped"].as_str().unwrap();
    let entries = manifest["models"].as_table().unwrap();
    // The shipped model must have reported numbers; every other entry that reports them is checked too.
    assert!(
        entries[shipped].get("locked_test_clip_tp").is_some(),
        "the shipped model ({shipped}) reports no locked-test numbers"
    );
    let mut checked = 0;
    for (name, entry) in entries {
        if entry.get("locked_test_clip_tp").is_some() {
            check(name, entry, &labels, &data);
            checked += 1;
        }
    }
    assert!(checked >= 1);
}

/// Either engine gives the same evaluation, byte for byte, on the locked test and val clips
/// (the claim of `services/whistle-inference/README.md`, "Two engines"): the direct engine the
/// NAO runs decides as tract does.
#[test]
fn eval_prints_the_same_json_with_either_engine() {
    let data = workspace().join("../shared/data/whistle/runswift2015-robot-triggered");
    if !data.is_dir() {
        eprintln!("SKIPPED: ../shared absent ({} not found)", data.display());
        return;
    }
    for subset in ["test", "val"] {
        let run = |engine: &str| {
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_whistle-inference"))
                .args(["eval", "--subset", subset])
                .env("REFSENSE_WHISTLE_ENGINE", engine)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "eval --subset {subset} with {engine}: {out:?}"
            );
            String::from_utf8(out.stdout).unwrap()
        };
        let (direct, tract) = (run("direct"), run("tract"));
        assert!(direct.contains("\"clips\""), "{direct}");
        assert_eq!(direct, tract, "eval --subset {subset}: direct vs tract");
    }
}
