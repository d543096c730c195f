//! Team message parser: never panics; what it accepts re-encodes to the same bytes and fits the
//! 128-byte limit.
//! The checks live in `refsense_fuzzing::team_message`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| refsense_fuzzing::team_message(data));
