//! Subscribers and publishers for topics chosen by name at run time: one typed port per topic
//! behind a small object-safe trait, so profile, record and replay loop over "all topics"
//! without repeating a match over the payload types.

use std::any::Any;

use anyhow::Context as _;
use refsense_msgs::raw::{self, TopicVisitor, visit_all_topics};
use refsense_msgs::{
    GameStateDecision, GestureEvent, Header, Spectrum, Topic, WhistleEvent, monotonic_ns,
};
use refsense_transport::{Publisher, Subscriber, Transport, Wakeable};

/// Every topic name, in the order of `refsense_msgs::ALL_SERVICES`.
pub fn all_topics() -> Vec<&'static str> {
    refsense_msgs::ALL_SERVICES.to_vec()
}

/// Resolves user topic names: the full name (`refsense/audio/chunk`) or the part after
/// `refsense/` (`audio/chunk`). An unknown name is an error that lists the known ones.
pub fn resolve_topics(names: Option<&[String]>) -> anyhow::Result<Vec<&'static str>> {
    let Some(names) = names else {
        return Ok(all_topics());
    };
    let mut out = Vec::new();
    for n in names {
        let n = n.trim();
        let found = all_topics()
            .into_iter()
            .find(|t| *t == n || refsense_msgs::short_service_name(t) == n)
            .with_context(|| {
                format!(
                    "unknown topic {n:?}; known topics: {}",
                    all_topics().join(", ")
                )
            })?;
        if !out.contains(&found) {
            out.push(found);
        }
    }
    Ok(out)
}

/// What every payload type offers a type-erased tool.
pub struct TopicInfo {
    pub service: &'static str,
    pub type_name: &'static str,
    pub payload_size: usize,
    pub subscriber_buffer: usize,
}

impl std::fmt::Debug for TopicInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.service, self.type_name)
    }
}

fn info_of<T: Topic>() -> TopicInfo {
    TopicInfo {
        service: T::SERVICE,
        type_name: raw::type_name::<T>(),
        payload_size: size_of::<T>(),
        subscriber_buffer: T::SUBSCRIBER_BUFFER,
    }
}

/// Layout facts of the topic named `service`, `None` for an unknown name.
pub fn topic_info(service: &str) -> Option<TopicInfo> {
    struct Find<'a>(&'a str, Option<TopicInfo>);
    impl TopicVisitor for Find<'_> {
        fn visit<T: Topic>(&mut self) {
            if T::SERVICE == self.0 {
                self.1 = Some(info_of::<T>());
            }
        }
    }
    let mut f = Find(service, None);
    visit_all_topics(&mut f);
    f.1
}

/// A subscriber of some topic, seen as header + payload bytes.
pub trait AnySubscriber {
    fn info(&self) -> &TopicInfo;
    /// Calls `f(header, payload bytes, receive time)` for every waiting sample.
    fn drain(&self, f: &mut dyn FnMut(&Header, &[u8], u64));
    /// Samples lost to overflow or restarts (sequence gaps), as counted by the transport.
    fn lost(&self) -> u64;
    fn wakeable(&self) -> &dyn Wakeable;
}

struct Sub<T: Topic> {
    info: TopicInfo,
    sub: Subscriber<T>,
}

impl<T: Topic> AnySubscriber for Sub<T> {
    fn info(&self) -> &TopicInfo {
        &self.info
    }

    fn drain(&self, f: &mut dyn FnMut(&Header, &[u8], u64)) {
        while let Some(s) = self.sub.receive() {
            let now = monotonic_ns();
            f(s.header(), raw::payload_bytes(s.payload()), now);
        }
    }

    fn lost(&self) -> u64 {
        self.sub.lost()
    }

    fn wakeable(&self) -> &dyn Wakeable {
        &self.sub
    }
}

/// Subscribers for `topics` (names from [`resolve_topics`]).
pub fn subscribe(
    transport: &Transport,
    topics: &[&str],
) -> anyhow::Result<Vec<Box<dyn AnySubscriber>>> {
    struct Subscribers;
    impl PortKind for Subscribers {
        type Port = dyn AnySubscriber;
        fn open<T: Topic>(transport: &Transport) -> anyhow::Result<Box<Self::Port>> {
            Ok(Box::new(Sub {
                info: info_of::<T>(),
                sub: transport.subscriber::<T>()?,
            }))
        }
    }
    open_ports::<Subscribers>(transport, topics)
}

/// One kind of type-erased port, opened for a topic type chosen at run time.
trait PortKind {
    type Port: ?Sized;
    fn open<T: Topic>(transport: &Transport) -> anyhow::Result<Box<Self::Port>>;
}

/// Opens a `K` port for every topic in `topics`; the first error ends it.
fn open_ports<K: PortKind>(
    transport: &Transport,
    topics: &[&str],
) -> anyhow::Result<Vec<Box<K::Port>>> {
    struct Open<'a, K: PortKind> {
        transport: &'a Transport,
        topics: &'a [&'a str],
        out: anyhow::Result<Vec<Box<K::Port>>>,
    }
    impl<K: PortKind> TopicVisitor for Open<'_, K> {
        fn visit<T: Topic>(&mut self) {
            let Ok(out) = &mut self.out else { return };
            if !self.topics.contains(&T::SERVICE) {
                return;
            }
            match K::open::<T>(self.transport) {
                Ok(port) => out.push(port),
                Err(e) => self.out = Err(e),
            }
        }
    }
    let mut o = Open::<K> {
        transport,
        topics,
        out: Ok(Vec::new()),
    };
    visit_all_topics(&mut o);
    o.out
}

/// A publisher of some topic that sends recorded header + payload bytes.
pub trait AnyPublisher {
    fn info(&self) -> &TopicInfo;
    /// Publishes `payload` (exactly the payload's size) with `header` as recorded, every
    /// CLOCK_MONOTONIC time in header and payload moved by `shift_ns`.
    fn publish(&mut self, header: &Header, payload: &[u8], shift_ns: i64) -> anyhow::Result<()>;
}

struct Pub<T: Topic> {
    info: TopicInfo,
    publisher: Publisher<T>,
}

impl<T: Topic> AnyPublisher for Pub<T> {
    fn info(&self) -> &TopicInfo {
        &self.info
    }

    fn publish(&mut self, header: &Header, payload: &[u8], shift_ns: i64) -> anyhow::Result<()> {
        let mut bad_size = None;
        self.publisher
            .publish_stamped(
                shift_header(header, shift_ns),
                |p| match raw::copy_payload_from(p, payload) {
                    Ok(()) => shift_payload_times(p, shift_ns),
                    Err(expected) => bad_size = Some(expected),
                },
            )
            .with_context(|| format!("publishing on {}", T::SERVICE))?;
        if let Some(expected) = bad_size {
            // The size is checked per channel before replay starts; this is a broken invariant.
            anyhow::bail!(
                "{}: payload of {} bytes, expected {expected}",
                T::SERVICE,
                payload.len()
            );
        }
        Ok(())
    }
}

/// Publishers for `topics`.
pub fn publishers(
    transport: &Transport,
    topics: &[&str],
) -> anyhow::Result<Vec<Box<dyn AnyPublisher>>> {
    struct Publishers;
    impl PortKind for Publishers {
        type Port = dyn AnyPublisher;
        fn open<T: Topic>(transport: &Transport) -> anyhow::Result<Box<Self::Port>> {
            Ok(Box::new(Pub {
                info: info_of::<T>(),
                publisher: transport.publisher::<T>()?,
            }))
        }
    }
    open_ports::<Publishers>(transport, topics)
}

fn shift(t: u64, by: i64) -> u64 {
    if t == 0 {
        0
    } else {
        t.saturating_add_signed(by)
    }
}

/// The header with capture time and every stage stamp moved by `by` ns.
pub fn shift_header(h: &Header, by: i64) -> Header {
    let mut out = *h;
    out.capture_ns = shift(h.capture_ns, by);
    for s in out.stages.iter_mut().take(h.stages().len()) {
        s.received_ns = shift(s.received_ns, by);
        s.published_ns = shift(s.published_ns, by);
    }
    out
}

/// Moves the CLOCK_MONOTONIC fields of the payload types that carry one (0 = unset stays 0).
fn shift_payload_times<T: Topic>(p: &mut T, by: i64) {
    if by == 0 {
        return;
    }
    let any = p as &mut dyn Any;
    if let Some(s) = any.downcast_mut::<Spectrum>() {
        s.start_ns = shift(s.start_ns, by);
    } else if let Some(e) = any.downcast_mut::<WhistleEvent>() {
        e.start_ns = shift(e.start_ns, by);
        e.end_ns = shift(e.end_ns, by);
    } else if let Some(g) = any.downcast_mut::<GestureEvent>() {
        g.first_frame_ns = shift(g.first_frame_ns, by);
        g.last_frame_ns = shift(g.last_frame_ns, by);
    } else if let Some(d) = any.downcast_mut::<GameStateDecision>() {
        d.since_ns = shift(d.since_ns, by);
        d.expected_gc_confirmation_ns = shift(d.expected_gc_confirmation_ns, by);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use refsense_msgs::Stage;

    #[test]
    fn topic_names_resolve_with_or_without_the_project_prefix() {
        let t = resolve_topics(Some(&[
            "audio/chunk".into(),
            "refsense/whistle/event".into(),
        ]))
        .unwrap();
        assert_eq!(t, ["refsense/audio/chunk", "refsense/whistle/event"]);
        let e = resolve_topics(Some(&["audio/chunks".into()])).unwrap_err();
        assert!(e.to_string().contains("known topics: refsense/audio/chunk"));
        assert_eq!(resolve_topics(None).unwrap().len(), 8);
    }

    #[test]
    fn shifting_moves_every_stamp_and_payload_time_but_not_unset_ones() {
        let mut h = Header::captured(1_000, 3);
        h.push_stage(Stage::AudioCapture, 2_000, 3_000);
        let s = shift_header(&h, 500);
        assert_eq!(s.capture_ns, 1_500);
        assert_eq!(
            (s.stages()[0].received_ns, s.stages()[0].published_ns),
            (2_500, 3_500)
        );
        assert_eq!(s.stages[1].received_ns, 0, "unused stamps stay zero");
        let mut d = GameStateDecision {
            since_ns: 10,
            ..GameStateDecision::default()
        };
        shift_payload_times(&mut d, -4);
        assert_eq!((d.since_ns, d.expected_gc_confirmation_ns), (6, 0));
    }

    #[test]
    fn topic_info_knows_the_layout() {
        let i = topic_info("refsense/whistle/event").unwrap();
        assert_eq!(
            (i.type_name, i.payload_size),
            ("refsense::WhistleEvent.v3", 56)
        );
        assert!(topic_info("nope").is_none());
    }
}
