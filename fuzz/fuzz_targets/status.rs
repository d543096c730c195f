//! Status packet parser: never panics; what it accepts re-encodes to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use refsense_spl::StatusPacket;

fuzz_target!(|data: &[u8]| {
    if let Ok(s) = StatusPacket::parse(data) {
        assert_eq!(&s.encode().expect("accepted packets encode")[..], data);
    }
});
