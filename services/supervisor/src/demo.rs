//! `supervisor demo`: the whole pipeline on embedded input (a generated 4-microphone scene), no
//! robot and no external files needed. Starts the real service processes under a real
//! supervisor on an isolated iceoryx2 prefix, prints what each stage produced and the
//! per-stage latency, and ends by itself.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use refsense_msgs::{
    DecisionSource, GameState, GameStateDecision, Gesture, GestureEvent, Header, KeypointSet,
    RobotPose, Spectrum, Stage, WhistleEvent, latency::LatencyStats, monotonic_ns,
};
use refsense_transport::{Transport, Waiter};

use crate::config::{PipelineConfig, Restart, ServiceConfig, SupervisorConfig};
use crate::supervise::Supervisor;

fn write_demo_wav(dir: &Path) -> anyhow::Result<(PathBuf, Vec<(f32, f32)>)> {
    let (channels, whistles) = refsense_dsp::synth::demo_scene();
    let path = dir.join("demo-scene.wav");
    refsense_dsp::wav::write_i16(&path, refsense_dsp::MODEL_SAMPLE_RATE_HZ, &channels)?;
    Ok((path, whistles))
}

/// Writes the embedded camera frames into `dir/frames`, for `capture --images`.
fn write_demo_frames(dir: &Path) -> anyhow::Result<PathBuf> {
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).with_context(|| format!("creating {}", frames.display()))?;
    for (name, bytes) in crate::demo_frames::FRAMES {
        let path = frames.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(frames)
}

/// The demo's camera replay rate: the 19 frames twice in about the 6 s of audio.
const DEMO_FPS: &str = "6";

pub fn run_demo(bin_dir: Option<PathBuf>) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("refsense-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // An isolated iceoryx2 prefix: the demo never touches a pipeline already running here.
    let prefix = format!("rsdemo{}_", std::process::id());
    // SAFETY: set before any thread is started; children inherit it.
    unsafe { std::env::set_var(refsense_transport::PREFIX_ENV, &prefix) };
    let (wav, whistles) = write_demo_wav(&dir)?;
    println!(
        "refsense demo: embedded 6 s scene, 4 microphones at 48 kHz: crowd noise, gear whine at 0.3-1.2 s, a 1 kHz beep at 3.0 s,"
    );
    println!(
        "               referee whistles at {whistles:?} s  (input {})",
        wav.display()
    );

    let service = |name: &str, args: Vec<String>, restart| ServiceConfig {
        name: name.into(),
        binary: None,
        args,
        env: BTreeMap::new(),
        restart,
    };
    let mut supervisor_config = SupervisorConfig {
        state_file: dir.join("supervisor.json"),
        bin_dir: bin_dir.clone(),
        ..SupervisorConfig::default()
    };
    supervisor_config.stop_timeout_ms = 2_000;
    let mut services = vec![service("audio-feature", vec![], Restart::Always)];
    let exe_dir = match bin_dir {
        Some(d) => d,
        None => std::env::current_exe()?
            .parent()
            .context("no exe dir")?
            .to_path_buf(),
    };
    let whistle = exe_dir.join("whistle-inference").is_file();
    if whistle {
        services.push(service("whistle-inference", vec![], Restart::Always));
    }
    let pose = exe_dir.join("pose-inference").is_file();
    if pose {
        services.push(service(
            "pose-inference",
            vec![
                "run".into(),
                "--roi".into(),
                crate::demo_frames::ROI.into(),
                "--min-frames".into(),
                "4".into(),
            ],
            Restart::Always,
        ));
    }
    let team = if whistle && exe_dir.join("team-comms").is_file() {
        let team = TeamSim::new(&dir)?;
        for (i, config) in team.configs.iter().enumerate() {
            services.push(service(
                &format!("team-comms-robot{}", i + 1),
                vec![
                    "run".into(),
                    "--config".into(),
                    config.display().to_string(),
                ],
                Restart::Always,
            ));
        }
        for s in services
            .iter_mut()
            .filter(|s| s.name.starts_with("team-comms"))
        {
            s.binary = Some(PathBuf::from("team-comms"));
            s.env.insert("RUST_LOG".into(), "warn".into());
        }
        Some(team)
    } else {
        None
    };
    // Capture last, so every consumer is listening before the first chunk.
    let mut capture_args: Vec<String> = vec![
        "--wav".into(),
        wav.display().to_string(),
        "--pace".into(),
        "realtime".into(),
    ];
    if pose {
        let frames = write_demo_frames(&dir)?.display().to_string();
        println!(
            "camera: 19 real frames (pose2sim cam02: standing, then the right arm raised and held out toward image-left) played twice at {DEMO_FPS} fps, referee region {}",
            crate::demo_frames::ROI
        );
        capture_args.extend([
            "--images".into(),
            frames.clone(),
            frames,
            "--fps".into(),
            DEMO_FPS.into(),
        ]);
    }
    services.push(service("capture", capture_args, Restart::OnFailure));
    let config = PipelineConfig {
        supervisor: supervisor_config,
        services,
    };

    let transport = Transport::new("demo-monitor")?;
    let spectra = transport.subscriber::<Spectrum>()?;
    let whistles_sub = transport.subscriber::<WhistleEvent>()?;
    let decisions = transport.subscriber::<GameStateDecision>()?;
    let keypoints = transport.subscriber::<KeypointSet>()?;
    let gestures = transport.subscriber::<GestureEvent>()?;
    // The example of what a robot's localisation does: publish its field pose on `robot/pose`
    // (team-comms uses it for the status packet, the kick-in side and the whistle's field test).
    let mut poses = transport.publisher::<RobotPose>()?;
    let demo_pose = RobotPose {
        x_m: -1.5,
        y_m: 0.5,
        theta_rad: 0.0,
        confidence: 0.9,
        ball_age_s: -1.0,
        ..RobotPose::default()
    };
    let mut last_pose_ns = 0u64;
    let mut keypoint_stats = LatencyStats::default();
    let mut gesture_stats = LatencyStats::default();
    let gc_stop = Arc::new(AtomicBool::new(false));
    let gc_thread = team
        .as_ref()
        .map(|t| t.start_game_controller(Arc::clone(&gc_stop)));
    if team.is_some() {
        println!(
            "team: 3 team-comms robots of team 24 on loopback, a GameController sending SET at 2 Hz;"
        );
        println!(
            "      robot 1 hears the pipeline's whistles, robot 2 is told the same whistle (a teammate that heard it), robot 3 hears nothing"
        );
    }
    let mut decision_stats = LatencyStats::default();

    let stop = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let sup_thread = {
        let (stop, done) = (Arc::clone(&stop), Arc::clone(&done));
        let mut sup = Supervisor::new(config)?;
        std::thread::spawn(move || -> anyhow::Result<()> {
            let mut last = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                sup.step();
                // Capture is the only service that ends: when it did, the input is over.
                if sup
                    .status()
                    .iter()
                    .any(|s| s.name == "capture" && s.state == "exited")
                {
                    done.store(true, Ordering::Relaxed);
                }
                if last.elapsed() > Duration::from_secs(1) {
                    last = Instant::now();
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            sup.stop_all();
            Ok(())
        })
    };

    let mut spectrum_stats = LatencyStats::default();
    let mut whistle_stats = LatencyStats::default();
    let mut frames = 0u64;
    let mut first_ns = None;
    let mut last_print = 0u64;
    let mut finished_at: Option<Instant> = None;
    let started = Instant::now();
    Waiter::new()?.run(
        &[&spectra, &whistles_sub, &decisions, &keypoints, &gestures],
        Some(Duration::from_millis(100)),
        || -> anyhow::Result<_> {
            let now = monotonic_ns();
            if now >= last_pose_ns + 100_000_000 {
                last_pose_ns = now;
                poses.publish(Header::captured(now, 0), Stage::Robot, now, |p| *p = demo_pose)?;
            }
            while let Some(s) = spectra.receive() {
                let h = *s.header();
                spectrum_stats.add(&h, now);
                frames += 1;
                let p = s.payload();
                let t0 = *first_ns.get_or_insert(p.start_ns);
                let t = (p.start_ns.saturating_sub(t0)) as f64 / 1e9;
                // One line per half second of audio: what audio-feature produced.
                if frames == 1 || p.frame_index >= last_print + 47 {
                    last_print = p.frame_index;
                    let (bin, _) = p.features[0]
                        .iter()
                        .enumerate()
                        .fold((0, 0.0f32), |a, (i, v)| if *v > a.1 { (i, *v) } else { a });
                    println!(
                        "  t={t:5.2}s spectrum #{:<4} {} ch, loudest bin {:3} ({:5.0} Hz), level ch0 {:6.1} dBFS | latency {}",
                        p.frame_index,
                        p.channels,
                        bin,
                        bin as f64 * 48_000.0 / 1024.0,
                        p.level_dbfs[0],
                        h.describe(now)
                    );
                }
            }
            while let Some(w) = whistles_sub.receive() {
                let h = *w.header();
                whistle_stats.add(&h, now);
                let e = w.payload();
                let t0 = first_ns.unwrap_or(e.start_ns);
                if e.is_onset() {
                    // Announced while the referee is still blowing: what team-comms acts on.
                    println!(
                        "  WHISTLE onset at {:.2} s, announced {:.0} ms into it  confidence {:.2}  channels {}/{} | latency {}",
                        e.start_ns.saturating_sub(t0) as f64 / 1e9,
                        e.end_ns.saturating_sub(e.start_ns) as f64 / 1e6,
                        e.confidence,
                        e.channels_voted(),
                        e.channels_used,
                        h.describe(now)
                    );
                    if let Some(t) = &team {
                        t.teammate_heard_whistle(
                            e.confidence,
                            now.saturating_sub(e.start_ns) / 1_000_000,
                        );
                    }
                    continue;
                }
                let direction = match (e.azimuth(), e.distance()) {
                    (Some(a), Some(d)) => format!(
                        "  from {:.0} deg (confidence {:.2}), ~{d:.1} m",
                        a.to_degrees(),
                        e.direction_confidence
                    ),
                    _ => String::new(),
                };
                println!(
                    "  WHISTLE {:.2}-{:.2} s  confidence {:.2}  channels {}/{}  peak {:.0} Hz{direction} | latency {}",
                    e.start_ns.saturating_sub(t0) as f64 / 1e9,
                    e.end_ns.saturating_sub(t0) as f64 / 1e9,
                    e.confidence,
                    e.channels_voted(),
                    e.channels_used,
                    e.peak_frequency_hz,
                    h.describe(now)
                );
            }
            while let Some(k) = keypoints.receive() {
                let h = *k.header();
                keypoint_stats.add(&h, now);
                let k = k.payload();
                let t0 = *first_ns.get_or_insert(h.capture_ns);
                let seen = k.keypoints.iter().filter(|p| p[2] >= 0.3).count();
                let class = Gesture::from_code(k.frame_gesture).map_or("?", Gesture::name);
                let p = k.probabilities[usize::from(k.frame_gesture).min(3)];
                let [lw, rw] = [9, 10].map(|j| k.keypoints[j]);
                println!(
                    "  t={:5.2}s frame #{:<3} keypoints {seen:2}/17 (score >= 0.3), wrists ({:3.0},{:3.0}) ({:3.0},{:3.0}), this frame: {class} {p:.2} | latency {}",
                    h.capture_ns.saturating_sub(t0) as f64 / 1e9,
                    k.frame_seq,
                    lw[0],
                    lw[1],
                    rw[0],
                    rw[1],
                    h.describe(now)
                );
            }
            while let Some(g) = gestures.receive() {
                let h = *g.header();
                gesture_stats.add(&h, now);
                let g = g.payload();
                let t0 = first_ns.unwrap_or(g.first_frame_ns);
                println!(
                    "  GESTURE {} in {} consecutive frames {:.2}-{:.2} s, probability {:.2} | latency {}",
                    Gesture::from_code(g.gesture).map_or("?", Gesture::name),
                    g.frames,
                    g.first_frame_ns.saturating_sub(t0) as f64 / 1e9,
                    g.last_frame_ns.saturating_sub(t0) as f64 / 1e9,
                    g.probability,
                    h.describe(now)
                );
            }
            while let Some(d) = decisions.receive() {
                let h = *d.header();
                decision_stats.add(&h, now);
                let d = d.payload();
                let name = |c| GameState::from_code(c).map_or("?", GameState::name);
                let source = match DecisionSource::from_code(d.source) {
                    Some(DecisionSource::GameController) => "GameController",
                    Some(DecisionSource::OwnSignal) => "own signal",
                    Some(DecisionSource::Teammates) => "teammates",
                    Some(DecisionSource::RolledBack) => "rolled back",
                    None => "?",
                };
                let t0 = first_ns.unwrap_or(d.since_ns);
                println!(
                    "  TEAM DECISION (robot 1): act on {} since {:.2} s (GameController says {}), because: {source}, confidence {:.2}, supporters {:#b}{}",
                    name(d.state),
                    d.since_ns.saturating_sub(t0) as f64 / 1e9,
                    name(d.gc_state),
                    d.confidence,
                    d.supporters_mask,
                    if d.expected_gc_confirmation_ns > 0 {
                        format!(", GameController expected to confirm in {:.1} s", d.expected_gc_confirmation_ns.saturating_sub(now) as f64 / 1e9)
                    } else {
                        String::new()
                    }
                );
            }
            if done.load(Ordering::Relaxed) {
                // Let the last frames drain through the pipeline.
                let at = *finished_at.get_or_insert_with(Instant::now);
                if at.elapsed() > Duration::from_millis(800) {
                    return Ok(core::ops::ControlFlow::Break(()));
                }
            }
            if started.elapsed() > Duration::from_secs(60) {
                anyhow::bail!("demo did not finish within 60 s");
            }
            Ok(core::ops::ControlFlow::Continue(()))
        },
    )?;
    stop.store(true, Ordering::Relaxed);
    gc_stop.store(true, Ordering::Relaxed);
    if let Some(g) = gc_thread {
        let _ = g.join();
    }
    sup_thread
        .join()
        .map_err(|_| anyhow::anyhow!("supervisor thread panicked"))??;

    println!("\nspectra received: {frames} (lost: {})", spectra.lost());
    println!(
        "\nper-stage latency, spectra (audio-feature output):\n{}",
        spectrum_stats.table()
    );
    if whistle {
        println!("whistle events received: {}", whistles_sub.received());
        println!(
            "per-stage latency, whistle events:\n{}",
            whistle_stats.table()
        );
    }
    if pose {
        println!(
            "keypoint sets received: {} (lost: {}), gesture events: {}",
            keypoints.received(),
            keypoints.lost(),
            gestures.received()
        );
        println!(
            "per-stage latency, keypoint sets (pose-inference output):\n{}",
            keypoint_stats.table()
        );
        println!(
            "per-stage latency, gesture events:\n{}",
            gesture_stats.table()
        );
    }
    if team.is_some() {
        println!("team decisions received: {}", decisions.received());
        println!(
            "per-stage latency, team decisions:\n{}",
            decision_stats.table()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Three team-comms robots on loopback ports and a GameController emitter.
struct TeamSim {
    configs: Vec<PathBuf>,
    control_ports: Vec<u16>,
    inject_robot2: String,
    gc_socket: std::net::UdpSocket,
}

const DEMO_TEAM: u8 = 24;

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

impl TeamSim {
    fn new(dir: &Path) -> anyhow::Result<TeamSim> {
        let gc_socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let status_port = gc_socket.local_addr()?.port();
        let control_ports = (0..3)
            .map(|_| free_port())
            .collect::<anyhow::Result<Vec<_>>>()?;
        let team_ports = (0..3)
            .map(|_| free_port())
            .collect::<anyhow::Result<Vec<_>>>()?;
        let inject_robot2 = format!("127.0.0.1:{}", free_port()?);
        let destinations: Vec<String> = team_ports
            .iter()
            .map(|p| format!("\"127.0.0.1:{p}\""))
            .collect();
        let mut configs = Vec::new();
        for i in 0..3 {
            // Robot 1 is this pipeline's robot (iceoryx2 in and out); 2 and 3 are simulated.
            let test = match i {
                0 => String::new(),
                1 => format!("[test]\nno_iceoryx = true\ninject_bind = \"{inject_robot2}\"\n"),
                _ => "[test]\nno_iceoryx = true\n".to_string(),
            };
            let text = format!(
                "team_number = {DEMO_TEAM}\nplayer_number = {}\nplayers_per_team = 3\n\
                 [network]\ncontrol_bind = \"127.0.0.1:{}\"\nstatus_port = {status_port}\n\
                 team_bind = \"127.0.0.1:{}\"\nteam_destinations = [{}]\n{test}",
                i + 1,
                control_ports[i],
                team_ports[i],
                destinations.join(", ")
            );
            let path = dir.join(format!("robot{}.toml", i + 1));
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            configs.push(path);
        }
        Ok(TeamSim {
            configs,
            control_ports,
            inject_robot2,
            gc_socket,
        })
    }

    /// Sends SET (kick-off pending) at 2 Hz, like the GameController after the walk-in.
    fn start_game_controller(&self, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
        let socket = self
            .gc_socket
            .try_clone()
            .expect("clone of a bound UDP socket");
        let ports = self.control_ports.clone();
        std::thread::spawn(move || {
            let mut packet = refsense_spl::ControlPacket::new_game(DEMO_TEAM, 5, 3);
            packet.state = refsense_spl::State::Set;
            let mut n = 0u8;
            while !stop.load(Ordering::Relaxed) {
                packet.packet_number = n;
                n = n.wrapping_add(1);
                let bytes = packet.encode();
                for p in &ports {
                    let _ = socket.send_to(&bytes, ("127.0.0.1", *p));
                }
                std::thread::sleep(Duration::from_millis(500));
            }
        })
    }

    /// Tells robot 2 it heard the whistle that started `age_ms` ago.
    fn teammate_heard_whistle(&self, confidence: f32, age_ms: u64) {
        let line = format!(
            "{{\"whistle\":{{\"confidence\":{confidence:.2},\"age_ms\":{age_ms},\"channels_voted\":4,\"channels_used\":4}}}}"
        );
        if let Ok(s) = std::net::UdpSocket::bind("127.0.0.1:0") {
            let _ = s.send_to(line.as_bytes(), &self.inject_robot2);
        }
    }
}
