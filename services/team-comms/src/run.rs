//! `team-comms run`: one thread, one wait. The control and team sockets (and the test inject
//! socket), and the whistle, gesture and pose subscribers are attached to one iceoryx2 WaitSet
//! ([`refsense_transport::Waiter`]). Each wake-up reads what is ready, stamps each datagram
//! with its arrival time (the common clock depends on it), hands every input to
//! [`TeamComms`] and acts on its output: the decision is published first (the own robot's
//! behaviour), then team messages are broadcast and status packets go to the pinned
//! GameController. SIGTERM/SIGINT end the wait and the service exits 0.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use anyhow::{Context, Result};
use refsense_msgs::{
    GameStateDecision, GestureEvent, Header, NS_PER_MS, RobotPose, Stage, WhistleEvent,
    monotonic_ns,
};
use refsense_transport::{Publisher, Subscriber, Transport, WaitableSocket, Waiter, Wake};

use crate::config::Config;
use crate::hooks::{Injection, Loss, injected_event};
use crate::service::{Input, Output, TeamComms};

/// Datagrams read from one socket per wake-up at most, so a flood on one port cannot starve
/// the other or the subscribers (the socket stays ready and the next wait returns at once).
const MAX_DATAGRAMS_PER_WAKE: usize = 64;
/// The longest wait without a deadline: the stats line and the shutdown check need no more.
const MAX_WAIT: Duration = Duration::from_millis(100);

/// The iceoryx2 side: the robot's own events in (the decision publisher is kept apart: the
/// waiter borrows the subscribers for the whole run).
struct Ports {
    _transport: Transport,
    whistles: Subscriber<WhistleEvent>,
    gestures: Subscriber<GestureEvent>,
    poses: Subscriber<RobotPose>,
}

impl Ports {
    fn new(player: u8) -> Result<(Ports, Publisher<GameStateDecision>)> {
        let transport = Transport::new(&format!("team-comms-{player}"))
            .context("failed to create the iceoryx2 node")?;
        let decisions = transport
            .publisher()
            .context("failed to create the decision publisher")?;
        let ports = Ports {
            whistles: transport
                .subscriber()
                .context("failed to subscribe to whistle events")?,
            gestures: transport
                .subscriber()
                .context("failed to subscribe to gesture events")?,
            poses: transport
                .subscriber()
                .context("failed to subscribe to the robot's pose")?,
            _transport: transport,
        };
        Ok((ports, decisions))
    }
}

/// Where the outputs go.
struct Sinks {
    player: u8,
    print: bool,
    destinations: Vec<SocketAddr>,
    status_port: u16,
    status_socket: UdpSocket,
}

impl Sinks {
    /// Acts on one output; `input` is the latency header and arrival of the iceoryx2 sample
    /// that caused it, if one did.
    fn emit(
        &self,
        logic: &TeamComms,
        team: &UdpSocket,
        decisions: Option<&mut Publisher<GameStateDecision>>,
        input: Option<(Header, u64)>,
        out: Output,
    ) {
        if let Some(d) = out.decision {
            let now = monotonic_ns();
            if let Some(publisher) = decisions {
                let (header, received) = match input {
                    Some((h, t)) => (Header::derived_from(&h), t),
                    None => (Header::captured(now, 0), now),
                };
                if let Err(e) = publisher.publish(header, Stage::TeamComms, received, |p| *p = d) {
                    tracing::warn!(error = %e, "decision publish failed");
                }
            }
            let line = d.to_json(self.player, now);
            if self.print {
                print_line(&line);
            }
            tracing::info!(state = d.state_name(), source = d.source_name(), "decision");
        }
        for bytes in &out.team_messages {
            for dest in &self.destinations {
                if let Err(e) = team.send_to(bytes, dest) {
                    tracing::warn!(%dest, error = %e, "team message send failed");
                }
            }
            if self.print {
                print_line(&serde_json::json!({
                    "event": "team_sent", "player": self.player, "bytes": bytes.len(),
                    "budget_left": logic.budget_left(),
                }));
            }
        }
        if let (Some(status), Some(gc)) = (out.status, out.game_controller) {
            let to = SocketAddr::new(gc, self.status_port);
            if let Err(e) = self.status_socket.send_to(&status, to) {
                tracing::debug!(%to, error = %e, "status send failed");
            }
        }
    }
}

fn print_line(v: &serde_json::Value) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{v}");
    let _ = out.flush();
}

/// A non-blocking socket bound to `addr`, ready for the waiter.
fn bind(addr: &str, what: &str) -> Result<WaitableSocket> {
    let socket = UdpSocket::bind(addr).with_context(|| format!("failed to bind {what} {addr}"))?;
    socket
        .set_nonblocking(true)
        .with_context(|| format!("failed to make the {what} non-blocking"))?;
    Ok(WaitableSocket::new(socket))
}

/// Reads at most [`MAX_DATAGRAMS_PER_WAKE`] datagrams from `socket`, each with its sender and
/// arrival time.
fn read_datagrams(
    socket: &UdpSocket,
    buf: &mut [u8],
    loss: &mut Option<Loss>,
    mut each: impl FnMut(&[u8], SocketAddr, u64),
) {
    for _ in 0..MAX_DATAGRAMS_PER_WAKE {
        match socket.recv_from(buf) {
            Ok((n, from)) => {
                let now = monotonic_ns();
                if loss.as_mut().is_some_and(Loss::drop_next) {
                    continue;
                }
                each(&buf[..n], from, now);
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => return,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => {
                tracing::warn!(error = %e, "udp receive failed");
                return;
            }
        }
    }
}

/// What the service listens on: the sockets and, unless `test.no_iceoryx`, the robot's own
/// events (the waiter borrows all of them for the whole run).
struct Inputs {
    control: WaitableSocket,
    team: WaitableSocket,
    inject: Option<WaitableSocket>,
    ports: Option<Ports>,
}

/// The sockets, subscribers and sinks of `config`, and the decision publisher.
fn open(config: &Config) -> Result<(Inputs, Sinks, Option<Publisher<GameStateDecision>>)> {
    let team_bind = team_bind(config);
    let destinations: Vec<SocketAddr> = if config.network.team_destinations.is_empty() {
        vec![SocketAddr::from(([255, 255, 255, 255], config.team_port()))]
    } else {
        config
            .network
            .team_destinations
            .iter()
            .map(|d| {
                d.parse()
                    .with_context(|| format!("invalid network.team_destinations entry {d:?}"))
            })
            .collect::<Result<_>>()?
    };
    let control = bind(&config.network.control_bind, "control port")?;
    let team = bind(&team_bind, "team port")?;
    team.set_broadcast(true)
        .context("failed to allow broadcast on the team socket")?;
    let inject = if config.test.inject_bind.is_empty() {
        None
    } else {
        Some(bind(&config.test.inject_bind, "inject port")?)
    };
    let sinks = Sinks {
        player: config.player_number,
        print: config.test.print_events,
        destinations,
        status_port: config.network.status_port,
        status_socket: UdpSocket::bind("0.0.0.0:0").context("failed to bind the status socket")?,
    };
    let (ports, decisions) = if config.test.no_iceoryx {
        (None, None)
    } else {
        let (p, d) = Ports::new(config.player_number)?;
        (Some(p), Some(d))
    };
    let inputs = Inputs {
        control,
        team,
        inject,
        ports,
    };
    Ok((inputs, sinks, decisions))
}

fn team_bind(config: &Config) -> String {
    if config.network.team_bind.is_empty() {
        format!("0.0.0.0:{}", config.team_port())
    } else {
        config.network.team_bind.clone()
    }
}

/// The service between wake-ups: the logic and where its outputs go.
struct Service {
    logic: TeamComms,
    sinks: Sinks,
    decisions: Option<Publisher<GameStateDecision>>,
}

impl Service {
    /// One input into the logic, its output out; `header` is the latency header and arrival
    /// of the iceoryx2 sample it came in, if it did.
    fn process(
        &mut self,
        team: &UdpSocket,
        t: u64,
        input: Input<'_>,
        header: Option<(Header, u64)>,
    ) {
        let out = self.logic.process(t, input);
        self.sinks
            .emit(&self.logic, team, self.decisions.as_mut(), header, out);
    }

    /// Everything that is ready on `inputs` (at most [`MAX_DATAGRAMS_PER_WAKE`] per socket).
    fn read_ready(&mut self, inputs: &Inputs, loss: &mut Option<Loss>) {
        let mut buf = [0u8; 2048];
        let team = &inputs.team;
        read_datagrams(&inputs.control, &mut buf, loss, |bytes, from, t| {
            let from = from.ip();
            self.process(team, t, Input::Control { bytes, from }, None);
        });
        read_datagrams(team, &mut buf, loss, |bytes, from, t| {
            let from = from.ip();
            self.process(team, t, Input::Team { bytes, from }, None);
        });
        if let Some(s) = &inputs.inject {
            read_datagrams(s, &mut buf, &mut None, |line, _, t| {
                let (input, header) = match injected_event(line, t) {
                    Ok(Injection::Whistle(h, e)) => (Input::Whistle(e), Some((h, t))),
                    Ok(Injection::Gesture(h, e)) => (Input::Gesture(e), Some((h, t))),
                    Ok(Injection::Pose(p)) => (Input::Pose(p), None),
                    Err(e) => {
                        tracing::warn!(error = %format!("{e:#}"), "ignored injected line");
                        return;
                    }
                };
                self.process(team, t, input, header);
            });
        }
        if let Some(p) = &inputs.ports {
            // The robot's own events, each with the header of the sample it came in.
            let own = std::iter::from_fn(|| {
                let t = monotonic_ns();
                p.whistles
                    .receive()
                    .map(|s| (Input::Whistle(*s.payload()), *s.header(), t))
                    .or_else(|| {
                        p.gestures
                            .receive()
                            .map(|s| (Input::Gesture(*s.payload()), *s.header(), t))
                    })
            });
            for (input, header, t) in own {
                self.process(team, t, input, Some((header, t)));
            }
            // Only the newest pose matters.
            let mut newest = None;
            while let Some(s) = p.poses.receive() {
                newest = Some(*s.payload());
            }
            if let Some(pose) = newest {
                self.process(team, monotonic_ns(), Input::Pose(pose), None);
            }
        }
    }

    fn stats_line(&self) -> serde_json::Value {
        serde_json::json!({
            "event": "stats", "player": self.sinks.player, "stats": self.logic.stats,
            "budget_left": self.logic.budget_left(),
        })
    }
}

/// Runs the service until SIGTERM/SIGINT.
pub fn run(config: Config) -> Result<()> {
    config
        .validate()
        .map_err(|e| anyhow::anyhow!(e))
        .context("invalid configuration")?;
    let (inputs, sinks, decisions) = open(&config)?;
    let mut loss = (config.test.rx_drop_probability > 0.0).then(|| {
        Loss::new(
            config.test.rx_drop_probability,
            config.test.rx_drop_seed ^ u64::from(config.player_number),
        )
    });
    let waiter = Waiter::new().context("failed to create the wait set")?;
    let mut attachments = vec![
        waiter.attach_socket(&inputs.control)?,
        waiter.attach_socket(&inputs.team)?,
    ];
    if let Some(s) = &inputs.inject {
        attachments.push(waiter.attach_socket(s)?);
    }
    if let Some(p) = &inputs.ports {
        attachments.push(waiter.attach(&p.whistles)?);
        attachments.push(waiter.attach(&p.gestures)?);
        attachments.push(waiter.attach(&p.poses)?);
    }
    tracing::info!(
        league = %config.league,
        team = config.team_number,
        player = config.player_number,
        control = %config.network.control_bind,
        team_port = %team_bind(&config),
        "team-comms running"
    );
    let stats_every_ns = config.test.stats_interval_ms.saturating_mul(NS_PER_MS);
    let mut next_stats_ns = 0;
    let mut service = Service {
        logic: TeamComms::new(config),
        sinks,
        decisions,
    };
    loop {
        let now = monotonic_ns();
        if service.sinks.print && stats_every_ns > 0 && now >= next_stats_ns {
            print_line(&service.stats_line());
            next_stats_ns = now + stats_every_ns;
        }
        // A behaviour (re)connecting gets the latest decision now, not at the next change.
        if let Some(d) = &service.decisions {
            d.update_connections();
        }
        let deadline = service.logic.next_deadline_ns(now);
        let timeout = Duration::from_nanos(deadline.saturating_sub(now)).min(MAX_WAIT);
        match waiter.wait(timeout)? {
            Wake::Shutdown => break,
            Wake::Timeout => service.process(&inputs.team, monotonic_ns(), Input::Tick, None),
            Wake::Ready(_) => service.read_ready(&inputs, &mut loss),
        }
    }
    drop(attachments);
    if let Some(p) = &inputs.ports
        && p.whistles.lost() + p.gestures.lost() > 0
    {
        tracing::warn!(
            whistles = p.whistles.lost(),
            gestures = p.gestures.lost(),
            "events lost to subscriber overflow"
        );
    }
    if service.sinks.print {
        print_line(&service.stats_line());
    }
    tracing::info!(stats = ?service.logic.stats, "team-comms stopped");
    Ok(())
}
