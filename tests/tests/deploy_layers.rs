//! Every robot layer in `deploy/robots/` resolves against `deploy/pipeline.toml`
//! (`supervisor check`), and each service accepts the arguments it gets there: the SPL NAO
//! layer and the HSL arm64 layer (league, microphone array, camera format) are configuration
//! only.

use std::path::Path;
use std::process::Command;

#[test]
fn every_robot_layer_resolves_and_each_service_accepts_its_arguments() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut layers: Vec<_> = std::fs::read_dir(root.join("deploy/robots"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    layers.sort();
    assert!(layers.len() >= 2, "{layers:?}");
    let mut leagues = Vec::new();
    for layer in &layers {
        let out = Command::new(refsense_tests::bin("supervisor"))
            .args(["check", "--config"])
            .arg(root.join("deploy/pipeline.toml"))
            .arg("--robot")
            .arg(layer)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}: {}",
            layer.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        for line in String::from_utf8(out.stdout).unwrap().lines() {
            let s: serde_json::Value = serde_json::from_str(line).unwrap();
            let name = s["name"].as_str().unwrap();
            let args: Vec<String> = s["args"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_str().unwrap().to_string())
                .collect();
            if name == "team-comms" {
                let at = args.iter().position(|a| a == "--league").unwrap();
                leagues.push(args[at + 1].clone());
            }
            // Each service parses the arguments it would start with (clap checks names,
            // values and enums in order, before anything opens a device): a --help after them
            // prints the help only when everything before it parsed (a bad value exits 2).
            let mut check = args.clone();
            check.push("--help".into());
            let out = Command::new(refsense_tests::bin(name))
                .args(&check)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{} {name} {args:?}: {}",
                layer.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    leagues.sort();
    leagues.dedup();
    assert_eq!(leagues, ["hsl-2026", "spl-2025"]);
}
