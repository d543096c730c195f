//! Team message parser: never panics; what it accepts re-encodes to the same bytes and fits the
//! 128-byte limit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use refsense_spl::{TEAM_MESSAGE_MAX_BYTES, TeamMessage};

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = TeamMessage::parse(data) {
        let bytes = m.encode().expect("accepted messages encode");
        assert_eq!(bytes, data);
        assert!(bytes.len() <= TEAM_MESSAGE_MAX_BYTES);
    }
});
