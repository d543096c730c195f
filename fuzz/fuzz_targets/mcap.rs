//! `observe`'s MCAP reader (`observe info`, `observe dump`, `observe replay`): a summary or an
//! error naming the file, never a panic.
//! The checks live in `refsense_fuzzing::mcap`, which the workspace's corpus test also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The reader takes a path (as the services do): one file per fuzzing process, in memory.
    thread_local! {
        static PATH: std::path::PathBuf = std::path::Path::new("/dev/shm")
            .join(format!("refsense-fuzz-{}.mcap", std::process::id()));
    }
    PATH.with(|path| refsense_fuzzing::mcap(data, path));
});
