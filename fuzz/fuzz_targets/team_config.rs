//! `team-comms`' config (TOML): parses or is rejected; validation never panics.
//! The checks live in `refsense_fuzzing::team_config`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| refsense_fuzzing::team_config(data));
