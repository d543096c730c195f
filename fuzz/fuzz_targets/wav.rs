//! WAV reading (`refsense_dsp::wav`, used by `capture --wav` and `audio-feature extract`).
//! The checks live in `refsense_fuzzing::wav`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The reader takes a path (as the services do): one file per fuzzing process, in memory.
    thread_local! {
        static PATH: std::path::PathBuf = std::path::Path::new("/dev/shm")
            .join(format!("refsense-fuzz-{}.wav", std::process::id()));
    }
    PATH.with(|path| refsense_fuzzing::wav(data, path));
});
