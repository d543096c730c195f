//! `team-comms run`: UDP sockets and iceoryx2 ports around [`TeamComms`]. One thread per input
//! socket stamps each datagram with its arrival time (the common clock depends on it) and hands
//! it to the main loop, which owns the logic and every output.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result};
use refsense_msgs::{
    DecisionSource, GameState, GameStateDecision, Gesture, GestureEvent, Header, RobotPose,
    WhistleEvent, monotonic_ns,
};
use serde::Deserialize;

use crate::config::Config;
use crate::service::{Input, TeamComms};

const MS: u64 = 1_000_000;

/// Datagrams and events waiting for the main loop. A sender flooding a port faster than the
/// loop handles packets fills this; further datagrams are dropped and counted (the queue used
/// to be unbounded: a flood grew memory without limit).
const RX_QUEUE: usize = 1024;

enum Event {
    Control(Vec<u8>, SocketAddr, u64),
    Team(Vec<u8>, u64),
    Whistle(Header, WhistleEvent, u64),
    Gesture(Header, GestureEvent, u64),
    Pose(RobotPose, u64),
    Stop,
}

/// Simulated receive loss (test hook): xorshift64*, deterministic per seed.
#[derive(Debug)]
struct Loss {
    probability: f64,
    state: u64,
}

impl Loss {
    fn new(probability: f64, seed: u64) -> Loss {
        Loss {
            probability,
            state: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
        }
    }

    fn drop_next(&mut self) -> bool {
        if self.probability <= 0.0 {
            return false;
        }
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        let r = self.state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        (r as f64 / (1u64 << 53) as f64) < self.probability
    }
}

/// A whistle or gesture injected as a JSON line over loopback UDP (tests, demo).
#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Injected {
    Whistle {
        #[serde(default)]
        age_ms: u64,
        confidence: f32,
        #[serde(default = "four")]
        channels_voted: u8,
        #[serde(default = "four")]
        channels_used: u8,
        /// Head-frame direction, degrees counter-clockwise; absent = no direction.
        #[serde(default)]
        azimuth_deg: Option<f32>,
        #[serde(default)]
        distance_m: Option<f32>,
    },
    /// The robot's field pose, as its software would publish on `robot/pose`.
    Pose {
        x_m: f32,
        y_m: f32,
        theta_rad: f32,
        #[serde(default = "full")]
        confidence: f32,
        #[serde(default)]
        head_yaw_rad: f32,
    },
    Gesture {
        kind: String,
        #[serde(default)]
        age_ms: u64,
        probability: f32,
    },
    Stop,
}

fn four() -> u8 {
    4
}

fn full() -> f32 {
    1.0
}

fn injected_event(line: &[u8], now_ns: u64) -> Result<Event> {
    let injected: Injected = serde_json::from_slice(line).context("invalid injected event")?;
    Ok(match injected {
        Injected::Whistle {
            age_ms,
            confidence,
            channels_voted,
            channels_used,
            azimuth_deg,
            distance_m,
        } => {
            let start_ns = now_ns.saturating_sub(age_ms.saturating_mul(MS));
            let e = WhistleEvent {
                start_ns,
                end_ns: now_ns,
                confidence,
                channel_mask: ((1u16 << channels_voted.min(8)) - 1) as u8,
                channels_used,
                azimuth_rad: azimuth_deg.map_or(0.0, f32::to_radians),
                direction_confidence: if azimuth_deg.is_some() { 1.0 } else { 0.0 },
                distance_m: distance_m.unwrap_or(0.0),
                ..WhistleEvent::default()
            };
            Event::Whistle(Header::captured(start_ns, 0), e, now_ns)
        }
        Injected::Gesture {
            kind,
            age_ms,
            probability,
        } => {
            let gesture = Gesture::ALL
                .into_iter()
                .find(|g| g.name() == kind)
                .with_context(|| format!("unknown gesture {kind:?}"))?;
            let first = now_ns.saturating_sub(age_ms * MS);
            let e = GestureEvent {
                first_frame_ns: first,
                last_frame_ns: now_ns,
                frames: 4,
                probability,
                gesture: gesture as u8,
                _reserved: [0; 7],
            };
            Event::Gesture(Header::captured(first, 0), e, now_ns)
        }
        Injected::Pose {
            x_m,
            y_m,
            theta_rad,
            confidence,
            head_yaw_rad,
        } => Event::Pose(
            RobotPose {
                x_m,
                y_m,
                theta_rad,
                confidence,
                head_yaw_rad,
                ball_age_s: -1.0,
                ..RobotPose::default()
            },
            now_ns,
        ),
        Injected::Stop => Event::Stop,
    })
}

fn spawn_udp_reader(
    name: &str,
    socket: UdpSocket,
    tx: mpsc::SyncSender<Event>,
    overflow: Arc<AtomicU64>,
    loss: Option<Arc<Mutex<Loss>>>,
    make: impl Fn(Vec<u8>, SocketAddr, u64) -> Option<Event> + Send + 'static,
) -> Result<()> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            let mut buf = [0u8; 2048];
            loop {
                match socket.recv_from(&mut buf) {
                    Ok((n, from)) => {
                        let now = monotonic_ns();
                        if let Some(l) = &loss
                            && l.lock().map(|mut l| l.drop_next()).unwrap_or(false)
                        {
                            continue;
                        }
                        if let Some(e) = make(buf[..n].to_vec(), from, now) {
                            match tx.try_send(e) {
                                Ok(()) => {}
                                Err(mpsc::TrySendError::Full(_)) => {
                                    overflow.fetch_add(1, Ordering::Relaxed);
                                }
                                Err(mpsc::TrySendError::Disconnected(_)) => return,
                            }
                        }
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, "udp receive failed");
                        std::thread::sleep(Duration::from_millis(10));
                    }
                }
            }
        })
        .with_context(|| format!("failed to start the {name} thread"))?;
    Ok(())
}

/// The iceoryx2 side: a thread that sleeps on the whistle and gesture subscribers and forwards
/// events; the decision publisher lives on the main thread.
mod iox {
    use super::*;
    use core::ops::ControlFlow;
    use refsense_transport::{Publisher, Transport, TransportError, Waiter};

    /// Returns the thread's handle: join it after setting `quit`, so its iceoryx2 node is
    /// dropped (and its shared memory removed) before the process exits.
    pub fn spawn_subscriber(
        node: String,
        tx: mpsc::SyncSender<Event>,
        quit: Arc<AtomicBool>,
    ) -> Result<std::thread::JoinHandle<()>> {
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
        let handle = std::thread::Builder::new()
            .name("iox-rx".into())
            .spawn(move || {
                let setup = || -> Result<_, TransportError> {
                    let t = Transport::new(&node)?;
                    let w = t.subscriber::<WhistleEvent>()?;
                    let g = t.subscriber::<GestureEvent>()?;
                    let p = t.subscriber::<RobotPose>()?;
                    Ok((t, w, g, p, Waiter::new()?))
                };
                let (_transport, whistles, gestures, poses, waiter) = match setup() {
                    Ok(x) => {
                        let _ = ready_tx.send(Ok(()));
                        x
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                let result = waiter.run::<TransportError>(
                    &[&whistles, &gestures, &poses],
                    Some(Duration::from_millis(100)),
                    || {
                        while let Some(s) = whistles.receive() {
                            let e = Event::Whistle(*s.user_header(), *s.payload(), monotonic_ns());
                            if tx.send(e).is_err() {
                                return Ok(ControlFlow::Break(()));
                            }
                        }
                        while let Some(s) = gestures.receive() {
                            let e = Event::Gesture(*s.user_header(), *s.payload(), monotonic_ns());
                            if tx.send(e).is_err() {
                                return Ok(ControlFlow::Break(()));
                            }
                        }
                        // Only the newest pose matters.
                        let mut newest = None;
                        while let Some(s) = poses.receive() {
                            newest = Some(*s.payload());
                        }
                        if let Some(p) = newest
                            && tx.send(Event::Pose(p, monotonic_ns())).is_err()
                        {
                            return Ok(ControlFlow::Break(()));
                        }
                        if quit.load(Ordering::Relaxed) {
                            return Ok(ControlFlow::Break(()));
                        }
                        Ok(ControlFlow::Continue(()))
                    },
                );
                if let Err(e) = result {
                    tracing::error!(error = %e, "iceoryx2 wait failed");
                }
                if whistles.lost() + gestures.lost() > 0 {
                    tracing::warn!(
                        whistles = whistles.lost(),
                        gestures = gestures.lost(),
                        "events lost to subscriber overflow"
                    );
                }
                // SIGTERM/SIGINT (or the main loop ended): stop the main loop too.
                let _ = tx.send(Event::Stop);
            })
            .context("failed to start the iceoryx2 thread")?;
        ready_rx
            .recv()
            .context("iceoryx2 thread died during setup")?
            .map_err(|e| anyhow::anyhow!(e))
            .context("failed to subscribe to whistle and gesture events")?;
        Ok(handle)
    }

    pub struct DecisionPort {
        pub transport: Transport,
        pub publisher: Publisher<GameStateDecision>,
    }

    pub fn decision_port(node: &str) -> Result<DecisionPort> {
        let transport = Transport::new(node).context("failed to create the iceoryx2 node")?;
        let publisher = transport
            .publisher::<GameStateDecision>()
            .context("failed to create the decision publisher")?;
        Ok(DecisionPort {
            transport,
            publisher,
        })
    }
}

fn source_name(code: u8) -> &'static str {
    DecisionSource::from_code(code).map_or("?", DecisionSource::name)
}

fn state_name(code: u8) -> &'static str {
    GameState::from_code(code).map_or("?", GameState::name)
}

fn print_line(v: &serde_json::Value) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{v}");
    let _ = out.flush();
}

fn bind(addr: &str, what: &str) -> Result<UdpSocket> {
    let socket = UdpSocket::bind(addr).with_context(|| format!("failed to bind {what} {addr}"))?;
    Ok(socket)
}

/// Runs the service until SIGTERM/SIGINT (or an injected `stop`).
pub fn run(config: Config) -> Result<()> {
    config
        .validate()
        .map_err(|e| anyhow::anyhow!(e))
        .context("invalid configuration")?;
    let player = config.player_number;
    let team_bind = if config.network.team_bind.is_empty() {
        format!("0.0.0.0:{}", config.team_port())
    } else {
        config.network.team_bind.clone()
    };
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
    let team_tx = team
        .try_clone()
        .context("failed to clone the team socket")?;
    let status_socket = bind("0.0.0.0:0", "status socket")?;

    let (tx, rx) = mpsc::sync_channel::<Event>(RX_QUEUE);
    let overflow = Arc::new(AtomicU64::new(0));
    let loss = (config.test.rx_drop_probability > 0.0).then(|| {
        Arc::new(Mutex::new(Loss::new(
            config.test.rx_drop_probability,
            config.test.rx_drop_seed ^ u64::from(player),
        )))
    });
    spawn_udp_reader(
        "control-rx",
        control,
        tx.clone(),
        overflow.clone(),
        loss.clone(),
        |b, from, t| Some(Event::Control(b, from, t)),
    )?;
    spawn_udp_reader(
        "team-rx",
        team,
        tx.clone(),
        overflow.clone(),
        loss,
        |b, _, t| Some(Event::Team(b, t)),
    )?;
    if !config.test.inject_bind.is_empty() {
        let inject = bind(&config.test.inject_bind, "inject port")?;
        spawn_udp_reader(
            "inject-rx",
            inject,
            tx.clone(),
            overflow.clone(),
            None,
            |b, _, t| match injected_event(&b, t) {
                Ok(e) => Some(e),
                Err(e) => {
                    tracing::warn!(error = %format!("{e:#}"), "ignored injected line");
                    None
                }
            },
        )?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let mut iox_thread = None;
    let mut decisions = if config.test.no_iceoryx {
        for signal in [libc_sigterm(), libc_sigint()] {
            signal_hook::flag::register(signal, stop.clone())
                .context("failed to install the signal handler")?;
        }
        None
    } else {
        iox_thread = Some(iox::spawn_subscriber(
            format!("team-comms-{player}-rx"),
            tx.clone(),
            stop.clone(),
        )?);
        Some(iox::decision_port(&format!("team-comms-{player}"))?)
    };
    drop(tx);

    tracing::info!(
        team = config.team_number,
        player,
        control = %config.network.control_bind,
        team_port = %team_bind,
        "team-comms running"
    );
    let print = config.test.print_events;
    let status_port = config.network.status_port;
    let mut logic = TeamComms::new(config);
    let mut gc_address: Option<SocketAddr> = None;
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(d) = &decisions
            && d.transport.sleep(Duration::ZERO).is_break()
        {
            break;
        }
        let now = monotonic_ns();
        let wait = Duration::from_nanos(logic.next_deadline_ns(now).saturating_sub(now))
            .min(Duration::from_millis(100));
        let (input_header, out) = match rx.recv_timeout(wait) {
            Ok(Event::Control(bytes, from, t)) => {
                let before = logic.stats.control_accepted;
                let out = logic.process(t, Input::Control(&bytes));
                if logic.stats.control_accepted > before {
                    gc_address = Some(from);
                }
                (None, out)
            }
            Ok(Event::Team(bytes, t)) => (None, logic.process(t, Input::Team(&bytes))),
            Ok(Event::Whistle(h, e, t)) => (Some((h, t)), logic.process(t, Input::Whistle(e))),
            Ok(Event::Gesture(h, e, t)) => (Some((h, t)), logic.process(t, Input::Gesture(e))),
            Ok(Event::Pose(p, t)) => (None, logic.process(t, Input::Pose(p))),
            Ok(Event::Stop) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => (None, logic.process(now, Input::Tick)),
        };
        // The own robot's behaviour first: publishing takes microseconds, the sends do not.
        if let Some(d) = out.decision {
            let now = monotonic_ns();
            if let Some(port) = &mut decisions {
                let (header, received) = match input_header {
                    Some((h, t)) => (Header::derived_from(&h), t),
                    None => (Header::captured(now, 0), now),
                };
                let published = port.publisher.publish(
                    header,
                    refsense_msgs::Stage::TeamComms,
                    received,
                    |p| *p = d,
                );
                if let Err(e) = published {
                    tracing::warn!(error = %e, "decision publish failed");
                }
            }
            if print {
                print_line(&d.to_json(player, now));
            }
            tracing::info!(
                state = state_name(d.state),
                source = source_name(d.source),
                "decision"
            );
        }
        for bytes in &out.team_messages {
            for dest in &destinations {
                if let Err(e) = team_tx.send_to(bytes, dest) {
                    tracing::warn!(%dest, error = %e, "team message send failed");
                }
            }
            if print {
                print_line(&serde_json::json!({
                    "event": "team_sent", "player": player, "bytes": bytes.len(),
                    "budget_left": logic.budget_left(),
                }));
            }
        }
        if let (Some(status), Some(gc)) = (out.status, gc_address) {
            let to = SocketAddr::new(gc.ip(), status_port);
            if let Err(e) = status_socket.send_to(&status, to) {
                tracing::debug!(%to, error = %e, "status send failed");
            }
        }
    }
    let rx_queue_overflow = overflow.load(Ordering::Relaxed);
    if print {
        print_line(&serde_json::json!({
            "event": "stats", "player": player, "stats": logic.stats,
            "rx_queue_overflow": rx_queue_overflow,
        }));
    }
    tracing::info!(stats = ?logic.stats, rx_queue_overflow, "team-comms stopped");
    // Unblocks an iceoryx2 thread waiting on a full queue, so the join below cannot hang.
    drop(rx);
    stop.store(true, Ordering::Relaxed);
    drop(decisions);
    if let Some(t) = iox_thread
        && t.join().is_err()
    {
        tracing::warn!("the iceoryx2 thread panicked");
    }
    Ok(())
}

fn libc_sigterm() -> i32 {
    signal_hook::consts::SIGTERM
}

fn libc_sigint() -> i32 {
    signal_hook::consts::SIGINT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_loss_drops_about_the_configured_fraction() {
        let mut l = Loss::new(0.3, 42);
        let dropped = (0..10_000).filter(|_| l.drop_next()).count();
        assert!((2_700..3_300).contains(&dropped), "{dropped}");
    }

    #[test]
    fn injected_lines_become_events() {
        let e = injected_event(br#"{"whistle":{"confidence":0.9}}"#, 1_000 * MS).unwrap();
        assert!(matches!(e, Event::Whistle(_, w, _) if w.channel_mask == 0b1111));
        let e = injected_event(
            br#"{"gesture":{"kind":"ready","probability":0.8,"age_ms":100}}"#,
            1_000 * MS,
        )
        .unwrap();
        assert!(matches!(e, Event::Gesture(_, g, _) if g.first_frame_ns == 900 * MS));
        assert!(injected_event(br#"{"gesture":{"kind":"wave","probability":0.8}}"#, 0).is_err());
        assert!(matches!(
            injected_event(br#""stop""#, 0).unwrap(),
            Event::Stop
        ));
    }
}
