//! The full pipeline under `supervisor run` on replayed input, for the fault-injection tests
//! and the soak: a WAV with a referee whistle in every second and an image directory through
//! `capture`, `audio-feature`, `whistle-inference`, `pose-inference`, and `team-comms` with a
//! GameController on loopback; taps that subscribe to every topic and remember which
//! publisher each sample came from.

use std::collections::BTreeSet;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use refsense_msgs::{
    AudioChunk, CameraFrame, GameStateDecision, Header, KeypointSet, Spectrum, WhistleEvent,
    monotonic_ns,
};
use refsense_spl::{ControlPacket, State, StatusPacket};
use refsense_transport::{Subscriber, Transport};
use serde_json::Value;

use crate::{Proc, json_lines, wait_for};

/// The services in the order the fault-injection rounds kill them.
pub const SERVICES: [&str; 5] = [
    "capture",
    "audio-feature",
    "whistle-inference",
    "pose-inference",
    "team-comms",
];

pub const TEAM: u8 = 24;
/// The other team in the [`GameController`]'s packets.
pub const OPPONENT: u8 = 5;

/// A loopback UDP port that was free a moment ago, for a child process to bind.
///
/// Taken below Linux's ephemeral range (32768-60999), in a block of its own per test process
/// (by pid): a port the kernel hands out for `bind(0)` (every other test's sockets) can then
/// never be one a child was told to bind. Before, it was such a port itself, and another
/// test's socket sometimes took it before the child bound it ("Address already in use",
/// seen once in a CI rehearsal, 2026-12-22). Falls back to `bind(0)` if the block is used up.
pub fn free_udp_port() -> u16 {
    use std::sync::atomic::{AtomicU16, Ordering};
    const FIRST: u32 = 20_000;
    const BLOCK: u16 = 40;
    const BLOCKS: u32 = 300;
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let base = FIRST + (std::process::id() % BLOCKS) * u32::from(BLOCK);
    while let k @ 0..BLOCK = NEXT.fetch_add(1, Ordering::Relaxed) {
        let port = (base + u32::from(k)) as u16;
        if UdpSocket::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free loopback UDP port")
}

/// The loopback ports of one team-comms under test: where it takes control packets, where its
/// status packets go, where it takes team messages, and where its own team messages go.
#[derive(Debug, Clone, Copy)]
pub struct TeamPorts {
    pub control: u16,
    pub status: u16,
    pub team: u16,
    pub sink: u16,
}

impl TeamPorts {
    pub fn free() -> TeamPorts {
        TeamPorts {
            control: free_udp_port(),
            status: free_udp_port(),
            team: free_udp_port(),
            sink: free_udp_port(),
        }
    }

    /// team-comms' config for player 1 of [`TEAM`] on these ports, its sockets bound to
    /// `bind`, status packets at 2 Hz, team messages to the sink on loopback: `top` adds
    /// top-level keys, `tables` further tables.
    pub fn config(&self, bind: &str, top: &str, tables: &str) -> String {
        format!(
            "team_number = {TEAM}\nplayer_number = 1\n{top}[network]\n\
             control_bind = \"{bind}:{control}\"\nstatus_port = {status}\n\
             status_rate_hz = 2.0\nteam_bind = \"{bind}:{team}\"\n\
             team_destinations = [\"127.0.0.1:{sink}\"]\n{tables}",
            control = self.control,
            status = self.status,
            team = self.team,
            sink = self.sink,
        )
    }
}

/// Knobs of the generated pipeline.
#[derive(Debug, Clone)]
pub struct Options {
    /// Camera replay rate (MoveNet takes ~30 ms a frame here; 30 fps would take a core).
    pub fps: f64,
    /// Extra `[[service]]` tables appended to the pipeline config.
    pub extra_services: String,
    /// Extra `[supervisor]` keys.
    pub supervisor_keys: String,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            fps: 5.0,
            extra_services: String::new(),
            // A service killed every few seconds ran "long enough" (2 s) to restart quickly;
            // the crash-loop guard keeps its default of 5 restarts in 30 s.
            supervisor_keys: "backoff_initial_ms = 50\nhealthy_after_s = 2\n".into(),
        }
    }
}

/// The files of one pipeline run (kept until dropped) and its ports.
#[derive(Debug)]
pub struct Fixture {
    pub dir: tempfile::TempDir,
    pub config: PathBuf,
    pub state: PathBuf,
    pub wav: PathBuf,
    pub images: PathBuf,
    pub team_config: PathBuf,
    pub control_port: u16,
    pub status_port: u16,
    pub team_port: u16,
    pub team_sink_port: u16,
}

/// Four microphones, crowd noise and an unbroken referee whistle: with `--max-event-s 0.3`
/// whistle-inference reports one event about every 0.35 s, so its output shows it is alive.
pub fn write_whistle_wav(path: &Path, seconds: f32) {
    use refsense_dsp::synth;
    let rate = refsense_dsp::MODEL_SAMPLE_RATE_HZ;
    let n = (seconds * rate as f32) as usize;
    let channels: Vec<Vec<f32>> = (0..4)
        .map(|c| {
            let mut rng = synth::Rng::new(7 + c as u64);
            let mut x = vec![0.0f32; n];
            synth::add_crowd(&mut x, rate, 0.02, &mut rng);
            synth::add_whistle(&mut x, rate, 0.0, seconds, 3150.0, 0.25 + 0.05 * c as f32);
            x
        })
        .collect();
    refsense_dsp::wav::write_i16(path, rate, &channels).expect("writing the test WAV");
}

/// The repository's `models/` (the binaries' built-in default paths point into the clone that
/// built them, which need not be this one: the target directory is shared).
pub fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// Real frames of a person (models/movenet/testdata), copied as a sequence.
pub fn write_images(dir: &Path, copies: usize) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/movenet/testdata");
    std::fs::create_dir_all(dir).expect("creating the image directory");
    let mut n = 0;
    for f in [
        "pose2sim_cam01_f010.png",
        "pose2sim_cam01_f050.png",
        "pose2sim_cam01_f090.png",
    ] {
        for _ in 0..copies {
            std::fs::copy(src.join(f), dir.join(format!("frame{n:03}.png")))
                .expect("copying a test image");
            n += 1;
        }
    }
}

impl Fixture {
    pub fn new(options: &Options) -> Fixture {
        let dir = tempfile::tempdir().expect("temporary directory");
        let wav = dir.path().join("whistle.wav");
        write_whistle_wav(&wav, 2.0);
        let images = dir.path().join("images");
        write_images(&images, 2);
        let ports = TeamPorts::free();
        let team_config = dir.path().join("team.toml");
        std::fs::write(&team_config, ports.config("127.0.0.1", "", ""))
            .expect("writing the team-comms config");
        let state = dir.path().join("state.json");
        let config = dir.path().join("pipeline.toml");
        std::fs::write(
            &config,
            format!(
                r#"[supervisor]
state_file = "{state}"
{supervisor_keys}
[[service]]
name = "capture"
args = ["--wav", "{wav}", "--pace", "realtime", "--loop", "--images", "{images}", "--fps", "{fps}"]
[[service]]
name = "audio-feature"
[[service]]
name = "whistle-inference"
args = ["--model", "{models}/whistle/whistle-ckcnn-tiny.onnx", "--max-event-s", "0.3", "--refractory-s", "0.05"]
[[service]]
name = "pose-inference"
args = ["--movenet", "{models}/movenet/movenet-singlepose-lightning-v4.onnx", "--gesture-model", "{models}/gesture/gesture-mlp.onnx"]
[[service]]
name = "team-comms"
args = ["run", "--config", "{team}"]
{extra}"#,
                state = state.display(),
                supervisor_keys = options.supervisor_keys,
                wav = wav.display(),
                images = images.display(),
                fps = options.fps,
                team = team_config.display(),
                models = models_dir().display(),
                extra = options.extra_services,
            ),
        )
        .expect("writing the pipeline config");
        Fixture {
            dir,
            config,
            state,
            wav,
            images,
            team_config,
            control_port: ports.control,
            status_port: ports.status,
            team_port: ports.team,
            team_sink_port: ports.sink,
        }
    }

    /// `team-comms run` on this fixture's team config, returned once it waits for input.
    pub fn start_team_comms(&self) -> Proc {
        let config = self.team_config.to_str().expect("UTF-8 path");
        Proc::start_ready("team-comms", &["run", "--config", config], None)
    }

    pub fn start_supervisor(&self) -> Proc {
        Proc::start(
            "supervisor",
            &["run", "--config", self.config.to_str().expect("UTF-8 path")],
        )
    }

    /// `supervisor status` as JSON objects (empty until the state file exists).
    pub fn status(&self) -> Vec<Value> {
        supervisor_status(&self.config, &self.state)
    }

    pub fn supervisor_pid(&self) -> Option<u32> {
        let text = std::fs::read_to_string(&self.state).ok()?;
        let v: Value = serde_json::from_str(&text).ok()?;
        v["supervisor_pid"].as_u64().map(|p| p as u32)
    }
}

/// `supervisor status --config config` as JSON objects; empty until `state` (the supervisor's
/// state file) exists.
pub fn supervisor_status(config: &Path, state: &Path) -> Vec<Value> {
    if !state.exists() {
        return Vec::new();
    }
    json_lines(
        "supervisor",
        &["status", "--config", config.to_str().expect("UTF-8 path")],
    )
}

pub fn service<'a>(all: &'a [Value], name: &str) -> &'a Value {
    all.iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no service {name} in status {all:?}"))
}

pub fn pid_of(all: &[Value], name: &str) -> Option<u32> {
    service(all, name)["pid"].as_u64().map(|p| p as u32)
}

/// A GameController on loopback: control packets for our team at 2 Hz (pausable: a silent
/// GameController), counting the status packets and team messages that come back.
#[derive(Debug)]
pub struct GameController {
    stop: Arc<AtomicBool>,
    pub silent: Arc<AtomicBool>,
    pub sent: Arc<AtomicU64>,
    pub status_received: Arc<AtomicU64>,
    pub status_invalid: Arc<AtomicU64>,
    /// CLOCK_MONOTONIC of the latest valid status packet.
    pub last_status_ns: Arc<AtomicU64>,
    pub team_messages: Arc<AtomicU64>,
    /// The packet sent (its number counts up): change it to move the game on.
    pub packet: Arc<std::sync::Mutex<ControlPacket>>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl GameController {
    pub fn start(f: &Fixture, state: State) -> GameController {
        let stop = Arc::new(AtomicBool::new(false));
        let silent = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let status_received = Arc::new(AtomicU64::new(0));
        let status_invalid = Arc::new(AtomicU64::new(0));
        let last_status_ns = Arc::new(AtomicU64::new(0));
        let team_messages = Arc::new(AtomicU64::new(0));
        let mut packet = ControlPacket::new_game(TEAM, OPPONENT, 5);
        packet.state = state;
        let packet = Arc::new(std::sync::Mutex::new(packet));
        let mut threads = Vec::new();

        let status_socket =
            UdpSocket::bind(("127.0.0.1", f.status_port)).expect("binding the status port");
        status_socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .expect("socket timeout");
        let team_socket =
            UdpSocket::bind(("127.0.0.1", f.team_sink_port)).expect("binding the team sink");
        team_socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .expect("socket timeout");
        {
            let (stop, received, invalid, last) = (
                stop.clone(),
                status_received.clone(),
                status_invalid.clone(),
                last_status_ns.clone(),
            );
            threads.push(std::thread::spawn(move || {
                let mut buf = [0u8; 256];
                while !stop.load(Ordering::Relaxed) {
                    if let Ok((n, _)) = status_socket.recv_from(&mut buf) {
                        if StatusPacket::parse(&buf[..n]).is_ok() {
                            received.fetch_add(1, Ordering::Relaxed);
                            last.store(monotonic_ns(), Ordering::Relaxed);
                        } else {
                            invalid.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }));
        }
        {
            let (stop, count) = (stop.clone(), team_messages.clone());
            threads.push(std::thread::spawn(move || {
                let mut buf = [0u8; 256];
                while !stop.load(Ordering::Relaxed) {
                    if team_socket.recv_from(&mut buf).is_ok() {
                        count.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }));
        }
        {
            let (stop, silent, sent, packet) =
                (stop.clone(), silent.clone(), sent.clone(), packet.clone());
            let to = ("127.0.0.1", f.control_port);
            threads.push(std::thread::spawn(move || {
                let socket = UdpSocket::bind("127.0.0.1:0").expect("GameController socket");
                while !stop.load(Ordering::Relaxed) {
                    if !silent.load(Ordering::Relaxed) {
                        let bytes = {
                            let mut p = packet.lock().unwrap();
                            p.packet_number = p.packet_number.wrapping_add(1);
                            p.encode().expect("an SPL packet")
                        };
                        let _ = socket.send_to(&bytes, to);
                        sent.fetch_add(1, Ordering::Relaxed);
                    }
                    std::thread::sleep(Duration::from_millis(500));
                }
            }));
        }
        GameController {
            stop,
            silent,
            sent,
            status_received,
            status_invalid,
            last_status_ns,
            team_messages,
            packet,
            threads,
        }
    }
}

impl Drop for GameController {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Per-topic bookkeeping of a tap.
#[derive(Debug, Default, Clone)]
pub struct TopicLog {
    pub received: u64,
    /// Publishers seen (iceoryx2 unique publisher ids, as text).
    pub origins: BTreeSet<String>,
    /// When the first sample from a publisher unknown at the last [`Taps::mark`] arrived.
    pub new_origin_at: Option<Instant>,
    pub last_at: Option<Instant>,
    /// End-to-end latency (capture -> this tap) of the samples since the caller last cleared it.
    pub latency_ms: Vec<f64>,
    /// Per publisher: (first seq, last seq, samples received), to count gaps independently
    /// of the transport.
    pub seqs: std::collections::BTreeMap<String, (u64, u64, u64)>,
}

impl TopicLog {
    /// Sequence numbers never received, over all publishers (gaps between first and last).
    pub fn missing(&self) -> u64 {
        self.seqs
            .values()
            .map(|&(first, last, n)| (last - first + 1).saturating_sub(n))
            .sum()
    }
}

/// Subscribers on every topic of the pipeline.
#[derive(Debug)]
pub struct Taps {
    pub transport: Transport,
    pub chunks: Subscriber<AudioChunk>,
    pub spectra: Subscriber<Spectrum>,
    pub frames: Subscriber<CameraFrame>,
    pub keypoints: Subscriber<KeypointSet>,
    pub whistles: Subscriber<WhistleEvent>,
    pub decisions: Subscriber<GameStateDecision>,
    pub logs: [TopicLog; 6],
    /// Record every sample's latency (the soak); off, the tap's memory stays flat.
    pub keep_latency: bool,
    /// Publishers seen before [`Taps::mark`]; samples from others are "new".
    known: [BTreeSet<String>; 6],
}

/// Index of each topic in [`Taps::logs`].
pub const TOPICS: [&str; 6] = [
    "audio/chunk",
    "audio/spectrum",
    "camera/frame",
    "pose/keypoints",
    "whistle/event",
    "team/decision",
];

impl Taps {
    pub fn new(name: &str) -> Taps {
        let transport = Transport::new(name).expect("test iceoryx2 node");
        Taps {
            chunks: transport.subscriber().expect("chunk subscriber"),
            spectra: transport.subscriber().expect("spectrum subscriber"),
            frames: transport.subscriber().expect("frame subscriber"),
            keypoints: transport.subscriber().expect("keypoint subscriber"),
            whistles: transport.subscriber().expect("whistle subscriber"),
            decisions: transport.subscriber().expect("decision subscriber"),
            transport,
            logs: Default::default(),
            keep_latency: false,
            known: Default::default(),
        }
    }

    /// Reads everything waiting on every topic.
    pub fn drain(&mut self) {
        fn one<T: refsense_msgs::Topic>(
            sub: &Subscriber<T>,
            log: &mut TopicLog,
            known: &BTreeSet<String>,
            keep_latency: bool,
        ) {
            while let Some(s) = sub.receive() {
                let now = Instant::now();
                let origin = format!("{:?}", s.publisher());
                let header: Header = *s.header();
                drop(s);
                log.received += 1;
                log.last_at = Some(now);
                if keep_latency {
                    log.latency_ms
                        .push(monotonic_ns().saturating_sub(header.capture_ns) as f64 / 1e6);
                }
                if !known.contains(&origin) && log.new_origin_at.is_none() {
                    log.new_origin_at = Some(now);
                }
                let e = log
                    .seqs
                    .entry(origin.clone())
                    .or_insert((header.seq, header.seq, 0));
                e.0 = e.0.min(header.seq);
                e.1 = e.1.max(header.seq);
                e.2 += 1;
                log.origins.insert(origin);
            }
        }
        let keep = self.keep_latency;
        one(&self.chunks, &mut self.logs[0], &self.known[0], keep);
        one(&self.spectra, &mut self.logs[1], &self.known[1], keep);
        one(&self.frames, &mut self.logs[2], &self.known[2], keep);
        one(&self.keypoints, &mut self.logs[3], &self.known[3], keep);
        one(&self.whistles, &mut self.logs[4], &self.known[4], keep);
        one(&self.decisions, &mut self.logs[5], &self.known[5], keep);
    }

    /// From now on, only samples of publishers not seen so far count as new.
    pub fn mark(&mut self) {
        for (k, l) in self.known.iter_mut().zip(&mut self.logs) {
            k.extend(l.origins.iter().cloned());
            l.new_origin_at = None;
        }
    }

    /// Samples lost on each topic as the transport counted them (sequence gaps).
    pub fn lost(&self) -> [u64; 6] {
        [
            self.chunks.lost(),
            self.spectra.lost(),
            self.frames.lost(),
            self.keypoints.lost(),
            self.whistles.lost(),
            self.decisions.lost(),
        ]
    }

    pub fn log(&self, topic: &str) -> &TopicLog {
        let i = TOPICS
            .iter()
            .position(|t| *t == topic)
            .unwrap_or_else(|| panic!("no topic {topic}"));
        &self.logs[i]
    }

    /// Drains until every topic had a sample, at most `timeout`.
    pub fn wait_all_flowing(&mut self, timeout: Duration) -> bool {
        wait_for(timeout, || {
            self.drain();
            self.logs.iter().all(|l| l.received > 0).then_some(())
        })
        .is_some()
    }
}

/// The topics that show a service is working again after its restart (samples from a new
/// publisher). team-comms publishes a decision on its first control packet.
pub fn outputs_of(service: &str) -> &'static [&'static str] {
    match service {
        "capture" => &["audio/chunk", "camera/frame"],
        "audio-feature" => &["audio/spectrum"],
        "whistle-inference" => &["whistle/event"],
        "pose-inference" => &["pose/keypoints"],
        "team-comms" => &["team/decision"],
        _ => &[],
    }
}
