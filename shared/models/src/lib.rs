//! Where a service finds a shipped model (`models/<relative>`) at run time, so no binary carries
//! the path of the checkout that built it: `$REFSENSE_MODELS` when set (and only there), else
//! `models/` in the working directory, else a `models/` directory beside the executable's
//! install (`<prefix>/bin/<exe>` -> `<prefix>/models`, as `deploy/install.sh` lays it out) or
//! above a cargo target directory (`target/debug/<exe>`, `target/<triple>/release/<exe>`,
//! `target/debug/deps/<test>` -> the checkout's `models/`).

use std::path::{Path, PathBuf};

/// Environment variable naming the models directory.
pub const MODELS_ENV: &str = "REFSENSE_MODELS";

/// Ancestors of the executable's directory searched for `models/`: itself, `..` (install
/// layout), `../..` (`target/debug`), `../../..` (`target/debug/deps`, `target/<triple>/release`).
const EXE_LEVELS: usize = 4;

#[derive(Debug, thiserror::Error)]
#[error("model {relative} not found; searched: {} (set ${MODELS_ENV} to the models directory, or pass the file)", .searched.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
pub struct NotFound {
    pub relative: String,
    pub searched: Vec<PathBuf>,
}

/// The file `models/<relative>` (e.g. `whistle/whistle-ckcnn-tiny.onnx`), searched as the
/// module doc says; the error names every place looked at.
pub fn find(relative: &str) -> Result<PathBuf, NotFound> {
    let env = std::env::var_os(MODELS_ENV).map(PathBuf::from);
    let exe = std::env::current_exe().ok();
    find_in(relative, env.as_deref(), exe.as_deref())
}

/// [`find`] with the environment and the executable given (for tests).
pub fn find_in(
    relative: &str,
    env: Option<&Path>,
    exe: Option<&Path>,
) -> Result<PathBuf, NotFound> {
    let candidates: Vec<PathBuf> = match env {
        Some(dir) => vec![dir.join(relative)],
        None => std::iter::once(PathBuf::from("models").join(relative))
            .chain(
                exe.and_then(Path::parent)
                    .into_iter()
                    .flat_map(Path::ancestors)
                    .take(EXE_LEVELS)
                    .map(|d| d.join("models").join(relative)),
            )
            .collect(),
    };
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| NotFound {
            relative: relative.into(),
            searched: candidates,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"").unwrap();
    }

    #[test]
    fn an_installed_binary_finds_the_models_beside_its_bin_directory() {
        let d = tempfile::tempdir().unwrap();
        touch(&d.path().join("models/whistle/m.onnx"));
        let exe = d.path().join("bin/whistle-inference");
        let found = find_in("whistle/m.onnx", None, Some(&exe)).unwrap();
        assert_eq!(found, d.path().join("models/whistle/m.onnx"));
    }

    #[test]
    fn a_checkout_build_and_its_tests_find_the_checkouts_models() {
        let d = tempfile::tempdir().unwrap();
        touch(&d.path().join("models/gesture/g.onnx"));
        for exe in [
            "target/debug/pose-inference",
            "target/debug/deps/pipeline-0123",
        ] {
            let found = find_in("gesture/g.onnx", None, Some(&d.path().join(exe))).unwrap();
            assert_eq!(found, d.path().join("models/gesture/g.onnx"), "{exe}");
        }
    }

    #[test]
    fn the_environment_variable_is_the_only_place_when_set_and_the_error_names_it() {
        let d = tempfile::tempdir().unwrap();
        touch(&d.path().join("models/whistle/m.onnx"));
        let exe = d.path().join("bin/x");
        let elsewhere = d.path().join("elsewhere");
        let e = find_in("whistle/m.onnx", Some(&elsewhere), Some(&exe)).unwrap_err();
        assert_eq!(e.searched, vec![elsewhere.join("whistle/m.onnx")]);
        assert!(e.to_string().contains("REFSENSE_MODELS"), "{e}");
    }

    #[test]
    fn not_found_lists_every_place_searched() {
        let d = tempfile::tempdir().unwrap();
        let e = find_in("none.onnx", None, Some(&d.path().join("a/b/c/exe"))).unwrap_err();
        assert_eq!(e.searched.len(), 1 + EXE_LEVELS, "{e}");
        assert!(e.to_string().contains("none.onnx"), "{e}");
    }
}
