//! The team-comms state machine: bytes -> a sequence of inputs to `TeamComms::process`; never
//! a panic, and what comes out (team messages, status packets, decisions) is well formed.
//! The checks live in `refsense_fuzzing::team_comms`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| refsense_fuzzing::team_comms(data));
