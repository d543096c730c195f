//! `supervisor`'s pipeline config (TOML): valid, or rejected with an error, never a panic.
//! The checks live in `refsense_fuzzing::supervisor_config`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| refsense_fuzzing::supervisor_config(data));
