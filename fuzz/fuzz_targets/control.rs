//! Control packet parser: never panics; what it accepts re-encodes to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use refsense_spl::{CONTROL_VERSION, parse_control, parse_control_any};

fuzz_target!(|data: &[u8]| {
    let _ = parse_control(data, CONTROL_VERSION);
    if let Ok(p) = parse_control_any(data, CONTROL_VERSION) {
        assert_eq!(&p.encode()[..], data);
    }
});
