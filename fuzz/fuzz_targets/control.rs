//! Control packet parser: never panics; what it accepts re-encodes to the same bytes.
//! The checks live in `refsense_fuzzing::control`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| refsense_fuzzing::control(data));
