//! Corrupted model files: `whistle-inference` and `pose-inference` (the services, as the
//! supervisor starts them) refuse to start with a truncated ONNX file or a model of the wrong
//! shape, exit non-zero without a panic, and name the file and the shape they expected.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use refsense_tests::pipeline::models_dir;
use refsense_tests::{Proc, bin, isolate};

fn truncated(dir: &Path, model: &Path) -> PathBuf {
    let bytes = std::fs::read(model).unwrap();
    let out = dir.join(format!(
        "truncated-{}",
        model.file_name().unwrap().to_str().unwrap()
    ));
    std::fs::write(&out, &bytes[..bytes.len() / 2]).unwrap();
    out
}

fn refuses(binary: &str, args: &[&str], bad: &Path, expected: &str) {
    refuses_with_env(binary, args, &[], bad, expected);
}

/// `binary args` with `env` set exits non-zero at start without a panic, its error naming
/// `bad`'s file name and `expected`; returns its stderr.
fn refuses_with_env(
    binary: &str,
    args: &[&str],
    env: &[(&str, &Path)],
    bad: &Path,
    expected: &str,
) -> String {
    let mut cmd = Command::new(bin(binary));
    cmd.args(args)
        .envs(env.iter().copied())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    let mut p = Proc::spawn(binary, cmd);
    // Fails at start: long before the first input would arrive.
    let status = p.wait(Duration::from_secs(60));
    let mut stderr = String::new();
    use std::io::Read as _;
    p.child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(!status.success(), "{binary} started with {}", bad.display());
    assert_ne!(status.code(), Some(101), "{binary} panicked: {stderr}");
    assert!(!stderr.contains("panicked"), "{binary} panicked: {stderr}");
    let name = bad.file_name().unwrap().to_str().unwrap();
    assert!(
        stderr.contains(name) && stderr.contains(expected),
        "{binary}: the error does not name {name} and {expected:?}: {stderr}"
    );
    stderr
}

#[test]
fn truncated_or_wrongly_shaped_models_are_refused_at_start_naming_file_and_shape() {
    isolate("badmodels");
    let dir = tempfile::tempdir().unwrap();
    let models = models_dir();
    let whistle = models.join("whistle/whistle-ckcnn-tiny.onnx");
    let movenet = models.join("movenet/movenet-singlepose-lightning-v4.onnx");
    let gesture = models.join("gesture/gesture-mlp.onnx");
    let whistle_fixtures =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../services/whistle-inference/tests/fixtures");
    let s = |p: &Path| p.to_str().unwrap().to_string();

    // whistle-inference: input `spectrum` f32 [N, 513], output `probability` f32 [N, 1].
    let cut = truncated(dir.path(), &whistle);
    refuses(
        "whistle-inference",
        &["--model", &s(&cut)],
        &cut,
        "[N, 513]",
    );
    let wrong = whistle_fixtures.join("wrong-input-512.onnx");
    refuses(
        "whistle-inference",
        &["--model", &s(&wrong)],
        &wrong,
        "[N, 513]",
    );
    let wrong = whistle_fixtures.join("wrong-output-2.onnx");
    refuses(
        "whistle-inference",
        &["--model", &s(&wrong)],
        &wrong,
        "[N, 1]",
    );
    refuses(
        "whistle-inference",
        &["--model", &s(&gesture)],
        &gesture,
        "[N, 513]",
    );

    // pose-inference: MoveNet int32 [1, 192, 192, 3] -> [1, 1, 17, 3]; MLP [1, 20] -> [1, 4].
    let cut = truncated(dir.path(), &movenet);
    let g = s(&gesture);
    refuses(
        "pose-inference",
        &["--movenet", &s(&cut), "--gesture-model", &g],
        &cut,
        "[1, 192, 192, 3]",
    );
    let cut = truncated(dir.path(), &gesture);
    refuses(
        "pose-inference",
        &["--movenet", &s(&movenet), "--gesture-model", &s(&cut)],
        &cut,
        "[1, 20]",
    );
    refuses(
        "pose-inference",
        &["--movenet", &s(&gesture), "--gesture-model", &g],
        &gesture,
        "[1, 192, 192, 3]",
    );
    refuses(
        "pose-inference",
        &["--movenet", &s(&movenet), "--gesture-model", &s(&whistle)],
        &whistle,
        "[1, 20]",
    );
}

#[test]
fn without_a_model_argument_and_no_models_directory_the_services_exit_naming_where_they_looked() {
    isolate("nomodels");
    let empty = tempfile::tempdir().unwrap();
    for (binary, file) in [
        ("whistle-inference", "whistle/whistle-ckcnn-tiny.onnx"),
        (
            "pose-inference",
            "movenet/movenet-singlepose-lightning-v4.onnx",
        ),
    ] {
        let searched = empty.path().join(file);
        let stderr = refuses_with_env(
            binary,
            &[],
            &[("REFSENSE_MODELS", empty.path())],
            &searched,
            &searched.display().to_string(),
        );
        assert!(stderr.contains("REFSENSE_MODELS"), "{binary}: {stderr}");
    }
}
