//! The demo's window on the pipeline: subscribes to every topic, prints one line per event
//! (spectra once per half second) with its latency, and ends with the per-stage tables.

use refsense_msgs::{
    GameStateDecision, Gesture, GestureEvent, Header, KeypointSet, RobotPose, Spectrum, Stage,
    Topic, WhistleEvent, latency::LatencyStats, monotonic_ns,
};
use refsense_transport::{Publisher, Subscriber, Transport, Wakeable};

/// The example of what a robot's localisation does: publish its field pose on `robot/pose`
/// (team-comms uses it for the status packet, the kick-in side and the whistle's field test).
fn demo_pose() -> RobotPose {
    RobotPose {
        x_m: -1.5,
        y_m: 0.5,
        theta_rad: 0.0,
        confidence: 0.9,
        ball_age_s: -1.0,
        ..RobotPose::default()
    }
}

/// The demo's ports (the waiter borrows them while [`DemoMonitor`] prints).
#[derive(Debug)]
pub struct MonitorPorts {
    spectra: Subscriber<Spectrum>,
    whistles: Subscriber<WhistleEvent>,
    decisions: Subscriber<GameStateDecision>,
    keypoints: Subscriber<KeypointSet>,
    gestures: Subscriber<GestureEvent>,
}

impl MonitorPorts {
    pub fn new(transport: &Transport) -> anyhow::Result<MonitorPorts> {
        Ok(MonitorPorts {
            spectra: transport.subscriber::<Spectrum>()?,
            whistles: transport.subscriber::<WhistleEvent>()?,
            decisions: transport.subscriber::<GameStateDecision>()?,
            keypoints: transport.subscriber::<KeypointSet>()?,
            gestures: transport.subscriber::<GestureEvent>()?,
        })
    }

    /// What the demo waits on.
    pub fn sources(&self) -> [&dyn Wakeable; 5] {
        [
            &self.spectra,
            &self.whistles,
            &self.decisions,
            &self.keypoints,
            &self.gestures,
        ]
    }
}

/// Per-topic latency and the clock of the printed times.
#[derive(Debug)]
pub struct DemoMonitor {
    poses: Publisher<RobotPose>,
    spectrum_stats: LatencyStats,
    whistle_stats: LatencyStats,
    keypoint_stats: LatencyStats,
    gesture_stats: LatencyStats,
    decision_stats: LatencyStats,
    frames: u64,
    /// Capture time of the first frame seen: time zero of every printed time.
    first_ns: Option<u64>,
    last_print: u64,
    last_pose_ns: u64,
}

impl DemoMonitor {
    pub fn new(transport: &Transport) -> anyhow::Result<DemoMonitor> {
        Ok(DemoMonitor {
            poses: transport.publisher::<RobotPose>()?,
            spectrum_stats: LatencyStats::default(),
            whistle_stats: LatencyStats::default(),
            keypoint_stats: LatencyStats::default(),
            gesture_stats: LatencyStats::default(),
            decision_stats: LatencyStats::default(),
            frames: 0,
            first_ns: None,
            last_print: 0,
            last_pose_ns: 0,
        })
    }

    /// Publishes the robot pose (10 Hz) and prints everything that arrived.
    pub fn step(&mut self, ports: &MonitorPorts) -> anyhow::Result<()> {
        let now = monotonic_ns();
        if now >= self.last_pose_ns + 100_000_000 {
            self.last_pose_ns = now;
            let pose = demo_pose();
            self.poses
                .publish(Header::captured(now, 0), Stage::Robot, now, |p| *p = pose)?;
        }
        self.spectra(ports, now);
        self.whistles(ports, now);
        self.keypoints(ports, now);
        self.gestures(ports, now);
        self.decisions(ports, now);
        Ok(())
    }

    fn spectra(&mut self, ports: &MonitorPorts, now: u64) {
        drain(&ports.spectra, &mut self.spectrum_stats, now, |&h, p| {
            self.frames += 1;
            let t0 = *self.first_ns.get_or_insert(p.start_ns);
            let t = (p.start_ns.saturating_sub(t0)) as f64 / 1e9;
            // One line per half second of audio: what audio-feature produced.
            if self.frames == 1 || p.frame_index >= self.last_print + 47 {
                self.last_print = p.frame_index;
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
        });
    }

    fn whistles(&mut self, ports: &MonitorPorts, now: u64) {
        drain(&ports.whistles, &mut self.whistle_stats, now, |&h, e| {
            let t0 = self.first_ns.unwrap_or(e.start_ns);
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
                return;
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
        });
    }

    fn keypoints(&mut self, ports: &MonitorPorts, now: u64) {
        drain(&ports.keypoints, &mut self.keypoint_stats, now, |&h, k| {
            let t0 = *self.first_ns.get_or_insert(h.capture_ns);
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
        });
    }

    fn gestures(&mut self, ports: &MonitorPorts, now: u64) {
        drain(&ports.gestures, &mut self.gesture_stats, now, |&h, g| {
            let t0 = self.first_ns.unwrap_or(g.first_frame_ns);
            println!(
                "  GESTURE {} in {} consecutive frames {:.2}-{:.2} s, probability {:.2} | latency {}",
                Gesture::from_code(g.gesture).map_or("?", Gesture::name),
                g.frames,
                g.first_frame_ns.saturating_sub(t0) as f64 / 1e9,
                g.last_frame_ns.saturating_sub(t0) as f64 / 1e9,
                g.probability,
                h.describe(now)
            );
        });
    }

    fn decisions(&mut self, ports: &MonitorPorts, now: u64) {
        drain(&ports.decisions, &mut self.decision_stats, now, |_, d| {
            let t0 = self.first_ns.unwrap_or(d.since_ns);
            println!(
                "  TEAM DECISION (robot 1): act on {} since {:.2} s (GameController says {}), because: {}, confidence {:.2}, supporters {:#b}{}",
                d.state_name(),
                d.since_ns.saturating_sub(t0) as f64 / 1e9,
                d.gc_state_name(),
                d.source_name(),
                d.confidence,
                d.supporters_mask,
                if d.expected_gc_confirmation_ns > 0 {
                    format!(
                        ", GameController expected to confirm in {:.1} s",
                        d.expected_gc_confirmation_ns.saturating_sub(now) as f64 / 1e9
                    )
                } else {
                    String::new()
                }
            );
        });
    }

    /// The closing counts and per-stage latency tables of the stages that ran.
    pub fn print_summary(&self, ports: &MonitorPorts, whistle: bool, pose: bool, team: bool) {
        println!(
            "\nspectra received: {} (lost: {})",
            self.frames,
            ports.spectra.lost()
        );
        println!(
            "\nper-stage latency, spectra (audio-feature output):\n{}",
            self.spectrum_stats.table()
        );
        if whistle {
            println!("whistle events received: {}", ports.whistles.received());
            println!(
                "per-stage latency, whistle events:\n{}",
                self.whistle_stats.table()
            );
        }
        if pose {
            println!(
                "keypoint sets received: {} (lost: {}), gesture events: {}",
                ports.keypoints.received(),
                ports.keypoints.lost(),
                ports.gestures.received()
            );
            println!(
                "per-stage latency, keypoint sets (pose-inference output):\n{}",
                self.keypoint_stats.table()
            );
            println!(
                "per-stage latency, gesture events:\n{}",
                self.gesture_stats.table()
            );
        }
        if team {
            println!("team decisions received: {}", ports.decisions.received());
            println!(
                "per-stage latency, team decisions:\n{}",
                self.decision_stats.table()
            );
        }
    }
}

/// Takes every waiting sample of `sub`: adds its latency to `stats`, then shows it to `print`.
fn drain<T: Topic>(
    sub: &Subscriber<T>,
    stats: &mut LatencyStats,
    now: u64,
    mut print: impl FnMut(&Header, &T),
) {
    while let Some(sample) = sub.receive() {
        let h = *sample.header();
        stats.add(&h, now);
        print(&h, sample.payload());
    }
}
