//! The one wrapper around iceoryx2: typed publishers and subscribers built from each
//! [`Topic`]'s limits, an event service paired with every topic so consumers sleep in a WaitSet,
//! in-place writes, sequence-gap loss counting, and SIGTERM/SIGINT handling. Logging set-up
//! lives in `refsense-cli`; iceoryx2's own log level is set here.
//!
//! Isolation: the environment variable `REFSENSE_IOX_PREFIX` (default `iox2_`) prefixes every
//! shared-memory resource, so tests and several pipelines can run side by side.

use core::cell::Cell;
use core::ops::ControlFlow;
use core::time::Duration;

use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::waitset::WaitSetRunResult;
use refsense_msgs::{Header, Stage, Topic, monotonic_ns};

pub use iceoryx2::config::Config;

/// Environment variable naming the iceoryx2 resource prefix.
pub const PREFIX_ENV: &str = "REFSENSE_IOX_PREFIX";

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("invalid iceoryx2 prefix {prefix:?} (from ${PREFIX_ENV}): {reason}")]
    Prefix { prefix: String, reason: String },
    #[error("failed to create iceoryx2 node {node:?}: {reason}")]
    Node { node: String, reason: String },
    #[error(
        "failed to open or create service {service:?}: {reason} (a stale service from an \
         incompatible build? `supervisor clean` removes it)"
    )]
    Service { service: String, reason: String },
    #[error("failed to create {port} port on {service:?}: {reason}")]
    Port {
        service: String,
        port: &'static str,
        reason: String,
    },
    #[error("failed to {op} on {service:?}: {reason}")]
    Io {
        service: &'static str,
        op: &'static str,
        reason: String,
    },
    #[error("waitset failed: {0}")]
    Wait(String),
}

fn reason(e: impl core::fmt::Debug) -> String {
    format!("{e:?}")
}

/// Runs `open` (an iceoryx2 `open_or_create`) up to 20 times, 10 ms apart: two processes
/// starting together may race to create the same service. The error is the last attempt's.
fn open_or_create_retrying<S, E: core::fmt::Debug>(
    mut open: impl FnMut() -> Result<S, E>,
) -> Result<S, String> {
    let mut last = String::new();
    for _ in 0..20 {
        match open() {
            Ok(s) => return Ok(s),
            Err(e) => {
                last = reason(e);
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    Err(last)
}

/// iceoryx2's own log level: errors only, unless `RUST_LOG` asks for more (its lines reach the
/// process's `tracing` subscriber, which filters them like ours). Without this, iceoryx2 warns
/// on every start that no config file exists (refsense configures it in code).
fn quiet_iceoryx2_logs() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("RUST_LOG").is_none() {
            set_log_level(LogLevel::Error);
        }
    });
}

/// The iceoryx2 configuration every refsense process uses: the default, with the prefix taken
/// from `REFSENSE_IOX_PREFIX`.
pub fn config() -> Result<Config, TransportError> {
    quiet_iceoryx2_logs();
    let mut config = Config::global_config().clone();
    if let Ok(prefix) = std::env::var(PREFIX_ENV) {
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| TransportError::Prefix {
                prefix: prefix.clone(),
                reason: reason(e),
            })?;
    }
    Ok(config)
}

/// Removes what processes that died without cleaning up left in shared memory. Returns how many
/// dead nodes were cleaned.
pub fn cleanup_dead_nodes(config: &Config) -> usize {
    let mut cleaned = 0;
    let listed = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            use iceoryx2::node::NodeView;
            let pid = view.details().as_ref().map(|d| d.executable().to_string());
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => tracing::warn!(?e, ?pid, "could not remove stale iceoryx2 node"),
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!(?e, "could not list iceoryx2 nodes");
    }
    cleaned
}

/// One process's connection to the pipeline.
#[derive(Debug)]
pub struct Transport {
    node: Node<ipc::Service>,
}

impl Transport {
    /// Creates this process's node. iceoryx2 installs its SIGTERM/SIGINT handlers here; loops
    /// end through [`Transport::sleep`] or [`Waiter::wait`] returning `Break`.
    pub fn new(node_name: &str) -> Result<Transport, TransportError> {
        let config = config()?;
        let name = NodeName::new(node_name).map_err(|e| TransportError::Node {
            node: node_name.into(),
            reason: reason(e),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::Node {
                node: node_name.into(),
                reason: reason(e),
            })?;
        Ok(Transport { node })
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Sleeps for `duration`; `Break` once SIGTERM/SIGINT arrived.
    pub fn sleep(&self, duration: Duration) -> ControlFlow<()> {
        match self.node.wait(duration) {
            Ok(()) => ControlFlow::Continue(()),
            Err(iceoryx2::node::NodeWaitFailure::Interrupt) => {
                // An unrelated signal (e.g. SIGCHLD); termination shows on the next call.
                self.sleep(Duration::ZERO)
            }
            Err(_) => ControlFlow::Break(()),
        }
    }

    fn service<T: Topic>(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, Header>,
        TransportError,
    > {
        let service_err = |e: String| TransportError::Service {
            service: T::SERVICE.into(),
            reason: e,
        };
        let name = ServiceName::new(T::SERVICE).map_err(|e| service_err(reason(e)))?;
        open_or_create_retrying(|| {
            self.node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .user_header::<Header>()
                .history_size(T::HISTORY)
                .subscriber_max_buffer_size(T::SUBSCRIBER_BUFFER.max(T::HISTORY))
                .subscriber_max_borrowed_samples(2)
                .max_publishers(T::MAX_PUBLISHERS)
                .max_subscribers(T::MAX_SUBSCRIBERS)
                .enable_safe_overflow(true)
                .open_or_create()
        })
        .map_err(service_err)
    }

    fn event_service<T: Topic>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, TransportError>
    {
        let service_name = format!("{}/event", T::SERVICE);
        let service_err = |e: String| TransportError::Service {
            service: service_name.clone(),
            reason: e,
        };
        let name = ServiceName::new(&service_name).map_err(|e| service_err(reason(e)))?;
        open_or_create_retrying(|| {
            self.node
                .service_builder(&name)
                .event()
                .max_notifiers(T::MAX_PUBLISHERS)
                .max_listeners(T::MAX_SUBSCRIBERS)
                .open_or_create()
        })
        .map_err(service_err)
    }

    /// A publisher for topic `T`, with its notifier.
    pub fn publisher<T: Topic>(&self) -> Result<Publisher<T>, TransportError> {
        let port_err = |port, e: String| TransportError::Port {
            service: T::SERVICE.into(),
            port,
            reason: e,
        };
        let publisher = self
            .service::<T>()?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| port_err("publisher", reason(e)))?;
        let notifier = self
            .event_service::<T>()?
            .notifier_builder()
            .create()
            .map_err(|e| port_err("notifier", reason(e)))?;
        Ok(Publisher {
            publisher,
            notifier,
            seq: 0,
        })
    }

    /// A subscriber for topic `T`, with its listener.
    pub fn subscriber<T: Topic>(&self) -> Result<Subscriber<T>, TransportError> {
        let port_err = |port, e: String| TransportError::Port {
            service: T::SERVICE.into(),
            port,
            reason: e,
        };
        let subscriber = self
            .service::<T>()?
            .subscriber_builder()
            .create()
            .map_err(|e| port_err("subscriber", reason(e)))?;
        let listener = self
            .event_service::<T>()?
            .listener_builder()
            .create()
            .map_err(|e| port_err("listener", reason(e)))?;
        Ok(Subscriber {
            subscriber,
            listener,
            last: Cell::new(None),
            received: Cell::new(0),
            lost: Cell::new(0),
        })
    }
}

/// Publishes `T` samples, numbering them and stamping the publishing stage.
#[derive(Debug)]
pub struct Publisher<T: Topic> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, Header>,
    notifier: Notifier<ipc::Service>,
    seq: u64,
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

    /// Sequence number the next sample will carry (= samples published so far).
    pub fn published(&self) -> u64 {
        self.seq
    }
}

/// A received sample: the payload stays in shared memory until this is dropped.
pub type Received<T> = Sample<ipc::Service, T, Header>;

/// Receives `T` samples and counts the ones lost to overflow (sequence gaps).
#[derive(Debug)]
pub struct Subscriber<T: Topic> {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, Header>,
    listener: Listener<ipc::Service>,
    /// Publisher and seq of the last sample received.
    // Cells: `receive` takes `&self`, so a subscriber can be attached to a `Waiter` and read
    // inside the waiter's step at the same time.
    last: Cell<Option<(iceoryx2::identifiers::UniquePublisherId, u64)>>,
    received: Cell<u64>,
    lost: Cell<u64>,
}

impl<T: Topic> Subscriber<T> {
    /// The next sample, or `None` when none is waiting. A broken connection is logged and read
    /// as "nothing waiting": the publisher's restart reconnects it.
    pub fn receive(&self) -> Option<Received<T>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let origin = sample.origin();
                let seq = sample.user_header().seq;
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

    /// Samples lost between two received ones of the same publisher.
    pub fn lost(&self) -> u64 {
        self.lost.get()
    }

    pub fn received(&self) -> u64 {
        self.received.get()
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    fn drain_wakeups(&self) {
        // Only clears the "data waiting" signal; samples are read with `receive`.
        let _ = self.listener.try_wait(|_| {});
    }
}

/// Anything a [`Waiter`] can sleep on.
pub trait Wakeable {
    fn listener(&self) -> &Listener<ipc::Service>;
    fn drain_wakeups(&self);
}

impl<T: Topic> Wakeable for Subscriber<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        Subscriber::listener(self)
    }

    fn drain_wakeups(&self) {
        Subscriber::drain_wakeups(self)
    }
}

/// Sleeps until a subscriber has data, a tick is due, or termination is requested.
#[derive(Debug)]
pub struct Waiter {
    waitset: WaitSet<ipc::Service>,
}

impl Waiter {
    pub fn new() -> Result<Waiter, TransportError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::Wait(reason(e)))?;
        Ok(Waiter { waitset })
    }

    /// Runs `step` every time one of `sources` has data or, with `tick`, at least every `tick`.
    /// `step` drains the subscribers itself. Returns when `step` breaks or on SIGTERM/SIGINT.
    pub fn run<E: From<TransportError>>(
        &self,
        sources: &[&dyn Wakeable],
        tick: Option<Duration>,
        mut step: impl FnMut() -> Result<ControlFlow<()>, E>,
    ) -> Result<(), E> {
        let mut guards = Vec::with_capacity(sources.len());
        for s in sources {
            guards.push(
                self.waitset
                    .attach_notification(s.listener())
                    .map_err(|e| TransportError::Wait(reason(e)))?,
            );
        }
        let _tick_guard = match tick {
            Some(t) => Some(
                self.waitset
                    .attach_interval(t)
                    .map_err(|e| TransportError::Wait(reason(e)))?,
            ),
            None => None,
        };
        // Samples that arrived before we attached would otherwise wait for the next wake-up.
        if step()?.is_break() {
            return Ok(());
        }
        loop {
            let mut woke = false;
            let result = self.waitset.wait_and_process_once_with_timeout(
                |_| {
                    woke = true;
                    CallbackProgression::Continue
                },
                tick.unwrap_or(Duration::from_millis(500)),
            );
            match result {
                Ok(WaitSetRunResult::TerminationRequest) | Ok(WaitSetRunResult::StopRequest) => {
                    return Ok(());
                }
                Ok(_) => {}
                Err(e) => return Err(TransportError::Wait(reason(e)).into()),
            }
            for s in sources {
                s.drain_wakeups();
            }
            let _ = woke;
            if step()?.is_break() {
                return Ok(());
            }
        }
    }
}
