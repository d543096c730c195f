//! Type-erased access to topics, for tools that handle every topic alike (profiler, recorder,
//! replay): visit each topic type by name, and view a payload or header as the bytes it is in
//! shared memory.

use crate::{
    AudioChunk, CameraFrame, GameStateDecision, GestureEvent, Header, KeypointSet, RobotPose,
    Spectrum, Topic, WhistleEvent,
};

/// Something done once per topic type, e.g. creating a subscriber for each.
pub trait TopicVisitor {
    fn visit<T: Topic>(&mut self);
}

/// Calls `v.visit::<T>()` for every topic, in [`crate::ALL_SERVICES`] order.
pub fn visit_all_topics(v: &mut impl TopicVisitor) {
    v.visit::<AudioChunk>();
    v.visit::<Spectrum>();
    v.visit::<CameraFrame>();
    v.visit::<WhistleEvent>();
    v.visit::<KeypointSet>();
    v.visit::<GestureEvent>();
    v.visit::<GameStateDecision>();
    v.visit::<RobotPose>();
}

/// The stable iceoryx2 type name of a topic's payload (`refsense::AudioChunk.v1`): two binaries
/// agree on the bytes exactly when they agree on this name.
pub fn type_name<T: Topic>() -> &'static str {
    // SAFETY: `type_name` is unsafe only for implementors (who promise a stable layout); calling
    // it just returns the name the derive put there.
    unsafe { <T as iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend>::type_name() }
}

/// The bytes of a payload as they are in shared memory.
pub fn payload_bytes<T: Topic>(payload: &T) -> &[u8] {
    // SAFETY: `T: Topic` is plain old data without padding (every payload's size equals the sum
    // of its fields, checked by the layout tests), so all `size_of::<T>()` bytes are initialised
    // and reading them as `u8` is valid for the lifetime of `payload`.
    unsafe { core::slice::from_raw_parts((payload as *const T).cast::<u8>(), size_of::<T>()) }
}

/// Overwrites a payload with `bytes` (e.g. read from a recording). `Err` with the expected size
/// when `bytes` has another length.
pub fn copy_payload_from<T: Topic>(payload: &mut T, bytes: &[u8]) -> Result<(), usize> {
    if bytes.len() != size_of::<T>() {
        return Err(size_of::<T>());
    }
    // SAFETY: `T: Topic` is plain old data: every bit pattern is a valid `T`, so any
    // `size_of::<T>()` bytes written over it leave a valid value; the regions cannot overlap
    // (`payload` is borrowed mutably).
    unsafe {
        core::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            (payload as *mut T).cast::<u8>(),
            size_of::<T>(),
        )
    };
    Ok(())
}

/// Bytes of the common header (`Header` is `repr(C)` without padding).
pub const HEADER_BYTES: usize = size_of::<Header>();

/// The header's bytes, little-endian on every platform refsense runs on.
pub fn header_bytes(header: &Header) -> &[u8] {
    // SAFETY: `Header` is plain old data without padding (layout test in `header.rs`: 24 bytes
    // of fields + 24 per stamp, each stamp 2+6+8+8 bytes), so every byte is initialised.
    unsafe { core::slice::from_raw_parts((header as *const Header).cast::<u8>(), HEADER_BYTES) }
}

/// A header from bytes written by [`header_bytes`]; `None` when `bytes` is too short.
pub fn header_from_bytes(bytes: &[u8]) -> Option<Header> {
    let bytes = bytes.get(..HEADER_BYTES)?;
    let mut h = Header::default();
    // SAFETY: `Header` is plain old data (integers only), so any bytes form a valid value; the
    // destination is a local of exactly HEADER_BYTES bytes.
    unsafe {
        core::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            (&mut h as *mut Header).cast::<u8>(),
            HEADER_BYTES,
        )
    };
    Some(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ALL_SERVICES, Stage};
    use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

    #[test]
    fn visits_every_topic_in_the_listed_order() {
        struct Names(Vec<&'static str>);
        impl TopicVisitor for Names {
            fn visit<T: Topic>(&mut self) {
                self.0.push(T::SERVICE);
            }
        }
        let mut n = Names(Vec::new());
        visit_all_topics(&mut n);
        assert_eq!(n.0, ALL_SERVICES);
    }

    /// The names iceoryx2 matches services by: a process built against another iceoryx2 crate
    /// layout (msgs names only the trait crates, transport the runtime) must still agree.
    #[test]
    fn every_topic_keeps_its_stable_type_name() {
        struct Names(Vec<&'static str>);
        impl TopicVisitor for Names {
            fn visit<T: Topic>(&mut self) {
                self.0.push(type_name::<T>());
            }
        }
        let mut n = Names(Vec::new());
        visit_all_topics(&mut n);
        assert_eq!(
            n.0,
            [
                "refsense::AudioChunk.v1",
                "refsense::Spectrum.v2",
                "refsense::CameraFrame.v1",
                "refsense::WhistleEvent.v3",
                "refsense::KeypointSet.v1",
                "refsense::GestureEvent.v1",
                "refsense::GameStateDecision.v1",
                "refsense::RobotPose.v1",
            ]
        );
        // SAFETY: `type_name` is unsafe only for implementors; this only reads it.
        let header = unsafe { <Header as ZeroCopySend>::type_name() };
        assert_eq!(header, "refsense::Header.v1");
    }

    #[test]
    fn payload_and_header_bytes_round_trip() {
        let e = WhistleEvent {
            start_ns: 7,
            end_ns: 9,
            confidence: 0.5,
            channel_mask: 3,
            channels_used: 4,
            ..WhistleEvent::default()
        };
        let mut back = WhistleEvent::default();
        copy_payload_from(&mut back, payload_bytes(&e)).unwrap();
        assert_eq!(back, e);
        assert_eq!(copy_payload_from(&mut back, &[0; 3]), Err(56));
        let mut h = Header::captured(11, 2);
        h.push_stage(Stage::AudioFeature, 12, 13);
        assert_eq!(header_from_bytes(header_bytes(&h)), Some(h));
        assert_eq!(header_from_bytes(&[0; 10]), None);
        assert_eq!(type_name::<WhistleEvent>(), "refsense::WhistleEvent.v3");
    }
}
