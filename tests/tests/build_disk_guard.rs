//! `scripts/env.sh`, sourced before every build, keeps the shared build dir from filling the
//! disk (README, "Two commands"): with less than `REFSENSE_MIN_FREE_GB` free it removes the
//! incremental state, then, if that is not enough, the whole build dir, saying each step; with
//! enough free it touches nothing.

use std::path::Path;
use std::process::Command;

fn source_env(build_dir: &Path, min_free_gb: &str) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new("bash")
        .arg("-c")
        .arg("set -euo pipefail; source scripts/env.sh")
        .current_dir(&root)
        .env("CARGO_BUILD_BUILD_DIR", build_dir)
        .env("REFSENSE_MIN_FREE_GB", min_free_gb)
        .output()
        .expect("running bash");
    assert!(out.status.success(), "sourcing scripts/env.sh: {out:?}");
    String::from_utf8(out.stderr).unwrap()
}

#[test]
fn the_build_dir_is_cleared_step_by_step_only_when_the_disk_is_short() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("build");
    let incremental = dir.join("debug/incremental");
    std::fs::create_dir_all(&incremental).unwrap();
    std::fs::write(dir.join("debug/kept"), b"x").unwrap();

    // Enough free (0 GB wanted): nothing happens.
    let said = source_env(&dir, "0");
    assert!(said.is_empty(), "{said}");
    assert!(incremental.is_dir() && dir.join("debug/kept").is_file());

    // Never enough (more than any disk): both steps, each said.
    let said = source_env(&dir, "100000000");
    assert!(said.contains("removing its incremental state"), "{said}");
    assert!(said.contains("removing the build dir"), "{said}");
    assert!(!dir.exists(), "the build dir is gone");
}
