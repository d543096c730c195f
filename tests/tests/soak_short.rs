//! The soak in CI: `soak --minutes 2 --sample-s 10` (the binary `scripts/soak.sh` runs for 30
//! minutes, with the same checks): no sample lost on any topic or internal input, no restart,
//! flat RSS, fds and shared memory per process (`refsense_tests::flat`), a clean stop. A
//! service that leaks, loses samples or dies makes the soak exit 1 and this test fail.
//! `REFSENSE_SOAK_MINUTES` sets the length.

use std::process::Command;

#[test]
fn a_two_minute_soak_loses_nothing_and_every_process_stays_flat() {
    let minutes = std::env::var("REFSENSE_SOAK_MINUTES").unwrap_or_else(|_| "2".into());
    // The services are found beside the soak binary (target/<profile>/).
    refsense_tests::bin_dir();
    let out = Command::new(env!("CARGO_BIN_EXE_soak"))
        .args(["--minutes", &minutes, "--sample-s", "10"])
        .output()
        .expect("running the soak");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "the soak failed ({}):\n{stdout}\nits stderr, last part:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .rev()
            .take(40)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert!(stdout.contains("soak: PASS"), "{stdout}");
}
