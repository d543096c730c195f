//! The image decoding path of `capture --images` and `pose-inference detect`.
//! The checks live in `refsense_fuzzing::image`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| refsense_fuzzing::image(data));
