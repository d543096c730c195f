//! The one wrapper around iceoryx2: typed publishers and subscribers built from each
//! [`Topic`]'s limits, an event service paired with every topic so consumers sleep in a
//! WaitSet (together with UDP sockets, if they have any), in-place writes, sequence-gap loss
//! counting, and one shutdown request per process from SIGTERM/SIGINT. Logging set-up lives
//! in `refsense-cli`; iceoryx2's own log level is set here.
//!
//! No iceoryx2 type appears in this crate's API: services see [`Received`] (header and payload
//! in place), [`Waiter`] / [`Wake`] and [`shutdown_requested`].
//!
//! Waiting on topics and sockets in one loop:
//! ```no_run
//! use std::time::Duration;
//! use refsense_msgs::WhistleEvent;
//! use refsense_transport::{Transport, Waiter, WaitableSocket, Wake};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let transport = Transport::new("example")?;
//! let whistles = transport.subscriber::<WhistleEvent>()?;
//! let control = WaitableSocket::new(std::net::UdpSocket::bind("0.0.0.0:3838")?);
//! let waiter = Waiter::new()?;
//! let on_whistle = waiter.attach(&whistles)?;
//! let on_control = waiter.attach_socket(&control)?;
//! loop {
//!     match waiter.wait(Duration::from_millis(100))? {
//!         Wake::Shutdown => break,
//!         Wake::Timeout => { /* tick */ }
//!         Wake::Ready(fired) => {
//!             if fired.contains(&on_whistle) {
//!                 while let Some(w) = whistles.receive() {
//!                     let _ = (w.header(), w.payload());
//!                 }
//!             }
//!             if fired.contains(&on_control) {
//!                 let mut buf = [0u8; 2048];
//!                 let _ = control.recv_from(&mut buf)?;
//!             }
//!         }
//!     }
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Isolation: the environment variable `REFSENSE_IOX_PREFIX` (default `iox2_`) prefixes every
//! shared-memory resource, so tests and several pipelines can run side by side.

mod ports;
mod shutdown;
mod wait;

use core::ops::ControlFlow;
use core::time::Duration;
use std::sync::Once;

use iceoryx2::node::NodeState;
use iceoryx2::prelude::*;
use refsense_msgs::{Header, Topic};

pub use ports::{Publisher, PublisherId, Received, Subscriber};
pub use shutdown::{handle_shutdown_signals, shutdown_requested};
pub use wait::{Attachment, Fired, WaitableSocket, Waiter, Wake, Wakeable};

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
    #[error("failed to install the SIGTERM/SIGINT handler: {0}")]
    Signals(String),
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
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("RUST_LOG").is_none() {
            set_log_level(LogLevel::Error);
        }
    });
}

/// The iceoryx2 configuration of this process's pipeline (opaque): the default, with the
/// prefix taken from `REFSENSE_IOX_PREFIX`.
#[derive(Debug, Clone)]
pub struct Config(iceoryx2::config::Config);

/// The configuration every refsense process uses (see [`Config`]).
pub fn config() -> Result<Config, TransportError> {
    quiet_iceoryx2_logs();
    let mut config = iceoryx2::config::Config::global_config().clone();
    if let Ok(prefix) = std::env::var(PREFIX_ENV) {
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| TransportError::Prefix {
                prefix: prefix.clone(),
                reason: reason(e),
            })?;
    }
    Ok(Config(config))
}

/// Removes what processes that died without cleaning up left in shared memory. Returns how many
/// dead nodes were cleaned.
pub fn cleanup_dead_nodes(config: &Config) -> usize {
    let mut cleaned = 0;
    let listed = Node::<ipc::Service>::list(&config.0, |state| {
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
    /// Creates this process's node and installs the SIGTERM/SIGINT handlers behind
    /// [`shutdown_requested`].
    pub fn new(node_name: &str) -> Result<Transport, TransportError> {
        handle_shutdown_signals()?;
        Transport::with_signals(node_name, SignalHandlingMode::HandleTerminationRequests)
    }

    /// Creates a node for a library inside someone else's program (`refsense-client` in a
    /// team's robot framework): no signal handler is installed, so the program's own SIGINT /
    /// SIGTERM handling stays as it was, and [`Transport::sleep`] never reports a shutdown.
    pub fn embedded(node_name: &str) -> Result<Transport, TransportError> {
        Transport::with_signals(node_name, SignalHandlingMode::Disabled)
    }

    fn with_signals(
        node_name: &str,
        signals: SignalHandlingMode,
    ) -> Result<Transport, TransportError> {
        let config = config()?.0;
        let name = NodeName::new(node_name).map_err(|e| TransportError::Node {
            node: node_name.into(),
            reason: reason(e),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(signals)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::Node {
                node: node_name.into(),
                reason: reason(e),
            })?;
        Ok(Transport { node })
    }

    /// Sleeps for `duration` (pacing a replay, a camera's frame interval); `Break` at once
    /// when shutdown is requested, also during the sleep. To only ask, use
    /// [`shutdown_requested`].
    pub fn sleep(&self, duration: Duration) -> ControlFlow<()> {
        // iceoryx2 reports the termination request it saw as an error; the request itself is
        // in `shutdown_requested` either way.
        let _ = self.node.wait(duration);
        if shutdown_requested() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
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
        let service = self.service::<T>()?;
        let publisher = service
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
            subscribers: core::cell::RefCell::new(Vec::new()),
            service,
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
            last: Default::default(),
            received: Default::default(),
            lost: Default::default(),
        })
    }
}
