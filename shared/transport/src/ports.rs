//! Typed ports: publishers that number and stamp samples written in place, subscribers that
//! count lost samples, and the received-sample view.

use core::cell::{Cell, RefCell};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use refsense_msgs::{Header, Stage, Topic, monotonic_ns};

use crate::{TransportError, reason};

/// Publishes `T` samples, numbering them and stamping the publishing stage.
#[derive(Debug)]
pub struct Publisher<T: Topic> {
    pub(crate) publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, Header>,
    pub(crate) notifier: Notifier<ipc::Service>,
    pub(crate) seq: u64,
    /// The subscribers the service had at the last [`Publisher::update_connections`].
    pub(crate) subscribers: RefCell<Vec<iceoryx2::identifiers::UniqueSubscriberId>>,
    pub(crate) service:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, Header>,
}

impl<T: Topic> Publisher<T> {
    /// Loans a sample in shared memory, lets `fill` write the payload in place (no copy of big
    /// payloads), stamps `stage` (received at `received_ns`, published now) into `header`, sends
    /// it and wakes the subscribers. The payload `fill` sees holds stale bytes of an earlier
    /// sample: it must set every field it means. Returns the sample's sequence number.
    pub fn publish(
        &mut self,
        mut header: Header,
        stage: Stage,
        received_ns: u64,
        fill: impl FnOnce(&mut T),
    ) -> Result<u64, TransportError> {
        self.send(fill, |seq| {
            header.seq = seq;
            header.push_stage(stage, received_ns, monotonic_ns());
            header
        })
    }

    /// Like [`Publisher::publish`], but sends `header` as given, with only `seq` set: for samples
    /// whose stages are already stamped (replay of a recording, forwarding). Returns the
    /// sample's sequence number.
    pub fn publish_stamped(
        &mut self,
        header: Header,
        fill: impl FnOnce(&mut T),
    ) -> Result<u64, TransportError> {
        self.send(fill, |seq| {
            let mut header = header;
            header.seq = seq;
            header
        })
    }

    /// Loans a sample, lets `fill` write the payload, sets the header `header(seq)` returns
    /// (called after `fill`, so a publish stamp taken there covers the fill), sends it and wakes
    /// the subscribers.
    fn send(
        &mut self,
        fill: impl FnOnce(&mut T),
        header: impl FnOnce(u64) -> Header,
    ) -> Result<u64, TransportError> {
        let io = |op, e: String| TransportError::Io {
            service: T::SERVICE,
            op,
            reason: e,
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| io("loan", reason(e)))?;
        // SAFETY: `T: Topic` is plain old data, so every bit pattern is a valid `T`; the pool is
        // mmap'ed shared memory that the OS zero-fills and earlier samples only overwrote with
        // valid `T`s, so the bytes are initialised.
        let mut sample = unsafe { sample.assume_init() };
        fill(sample.payload_mut());
        let seq = self.seq;
        *sample.user_header_mut() = header(seq);
        sample.send().map_err(|e| io("send", reason(e)))?;
        self.seq += 1;
        // A missed wake-up only delays the consumer to its next wake-up; the sample is sent.
        if let Err(e) = self.notifier.notify() {
            tracing::warn!(service = T::SERVICE, ?e, "notify failed");
        }
        Ok(seq)
    }

    /// Connects subscribers that came since the last send, hands them the topic's history
    /// (iceoryx2 does this only when the publisher acts) and wakes them, so they read it now:
    /// a publisher that sends rarely but promises late joiners its latest sample
    /// (`team/decision`) calls this every cycle. Cheap when nobody came (one pass over the
    /// service's few subscribers); wakes only when one of them is new. New by id, not by
    /// count: a behaviour that restarts between two calls leaves the count as it was.
    pub fn update_connections(&self) {
        use iceoryx2::port::update_connections::UpdateConnections as _;
        use iceoryx2::service::port_factory::PortFactory as _;
        let mut known = self.subscribers.borrow_mut();
        let before = known.len();
        let mut now = Vec::with_capacity(before + 1);
        self.service.dynamic_config().list_subscribers(|s| {
            now.push(s.subscriber_id);
            CallbackProgression::Continue
        });
        let came = now.iter().any(|id| !known.contains(id));
        *known = now;
        if !came {
            return;
        }
        if let Err(e) = self.publisher.update_connections() {
            tracing::warn!(
                service = T::SERVICE,
                ?e,
                "connecting new subscribers failed"
            );
        }
        if let Err(e) = self.notifier.notify() {
            tracing::warn!(service = T::SERVICE, ?e, "notify failed");
        }
    }

    /// Sequence number the next sample will carry (= samples published so far).
    pub fn published(&self) -> u64 {
        self.seq
    }
}

/// Which publisher sent a sample: unique among the publishers alive at once, and a restarted
/// producer's new publisher gets a new one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PublisherId(u128);

/// A received sample: its header and payload, read in place in shared memory until this is
/// dropped (drop it soon: a subscriber holds at most two at once).
pub struct Received<T: Topic> {
    sample: Sample<ipc::Service, T, Header>,
}

impl<T: Topic> Received<T> {
    /// The common header: capture time, sequence number, stage stamps.
    pub fn header(&self) -> &Header {
        self.sample.user_header()
    }

    pub fn payload(&self) -> &T {
        self.sample.payload()
    }

    pub fn publisher(&self) -> PublisherId {
        PublisherId(self.sample.origin().value())
    }
}

impl<T: Topic> core::fmt::Debug for Received<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Received")
            .field("header", self.header())
            .field("payload", self.payload())
            .finish()
    }
}

/// Receives `T` samples and counts the ones lost to overflow (sequence gaps).
#[derive(Debug)]
pub struct Subscriber<T: Topic> {
    pub(crate) subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, Header>,
    pub(crate) listener: Listener<ipc::Service>,
    /// Publisher and seq of the last sample received.
    // Cells: `receive` takes `&self`, so a subscriber can be attached to a `Waiter` and read
    // inside the waiter's step at the same time.
    pub(crate) last: Cell<Option<(PublisherId, u64)>>,
    pub(crate) received: Cell<u64>,
    pub(crate) lost: Cell<u64>,
}

impl<T: Topic> Subscriber<T> {
    /// The next sample, or `None` when none is waiting. A broken connection is logged and read
    /// as "nothing waiting": the publisher's restart reconnects it.
    pub fn receive(&self) -> Option<Received<T>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let sample = Received { sample };
                let origin = sample.publisher();
                let seq = sample.header().seq;
                if let Some((last_origin, last_seq)) = self.last.get()
                    && last_origin == origin
                    && seq > last_seq + 1
                {
                    self.lost.set(self.lost.get() + seq - last_seq - 1);
                }
                self.last.set(Some((origin, seq)));
                self.received.set(self.received.get() + 1);
                Some(sample)
            }
            Ok(None) => None,
            Err(e) => {
                tracing::warn!(service = T::SERVICE, ?e, "receive failed");
                None
            }
        }
    }

    /// The descriptor that becomes readable when a publisher notifies this subscriber's
    /// topic: for an outside event loop (epoll, poll, a framework's reactor). It belongs to the
    /// subscriber (never close it); after it fired, call [`Subscriber::clear_wakeups`] and then
    /// [`Subscriber::receive`] until `None`.
    pub fn wakeup_fd(&self) -> std::os::fd::BorrowedFd<'_> {
        use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased as _;
        // SAFETY: the listener owns the descriptor and keeps it open while it lives; the
        // borrow returned is tied to `self`, so it cannot outlive the listener, and nobody
        // closes it through the borrow.
        unsafe {
            std::os::fd::BorrowedFd::borrow_raw(self.listener.file_descriptor().native_handle())
        }
    }

    /// Clears the "data waiting" signal behind [`Subscriber::wakeup_fd`]. Clear first, then
    /// receive: a sample that arrives in between is read now and leaves one extra wake-up,
    /// never a sample without one.
    pub fn clear_wakeups(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Samples lost between two received ones of the same publisher.
    pub fn lost(&self) -> u64 {
        self.lost.get()
    }

    pub fn received(&self) -> u64 {
        self.received.get()
    }
}
