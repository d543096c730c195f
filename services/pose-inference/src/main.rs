//! `pose-inference`: `refsense/camera/frame` -> `refsense/pose/keypoints` and
//! `refsense/gesture/event`; `detect`, the same code run offline on image files; `plot`, one
//! image drawn with its region, skeleton and gesture.

use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand};
use refsense_msgs::{
    CameraFrame, GameStateDecision, GestureEvent, Header, KeypointSet, Stage, monotonic_ns,
};
use refsense_transport::{Transport, Waiter};

use pose_inference::frame::RegionSpec;
use pose_inference::pipeline::{Pose, PosePipeline};
use pose_inference::plot;
use pose_inference::schedule::{ScheduleConfig, Watch};
use pose_inference::service::{FrameId, FrameResult, PoseService};
use pose_inference::temporal::{TemporalConfig, TemporalFilter};
use pose_inference::{GESTURE_MODEL, MOVENET_MODEL, default_model};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Referee gestures from camera frames (MoveNet + joint-angle MLP)"
)]
struct Args {
    /// MoveNet SinglePose Lightning ONNX (default: models/movenet/...).
    #[arg(long, global = true)]
    movenet: Option<PathBuf>,
    /// Gesture MLP ONNX (default: models/gesture/gesture-mlp.onnx).
    #[arg(long, global = true)]
    gesture_model: Option<PathBuf>,
    /// Frames of the same class before a gesture counts (the paper: 4).
    #[arg(long, default_value_t = 4, global = true)]
    min_frames: u32,
    /// A longer gap between two frames restarts the count.
    #[arg(long, default_value_t = 400, global = true)]
    max_gap_ms: u64,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the service (the default).
    Run {
        /// Referee region: `paper` (centre quarter of the width, lower half: the source
        /// paper's fixed region), `full`, or X,Y,W,H in frame pixels.
        #[arg(long, default_value = "paper")]
        roi: RegionSpec,
        /// Which frames to look at: `always`, or `signals`: only while the referee may be
        /// signalling by team-comms' decision (STANDBY; a set play with the kicking team
        /// hidden), and every frame until a decision has arrived.
        #[arg(long, default_value = "always")]
        watch: Watch,
        /// Frames looked at per second at most (0 = every frame); must leave the frames closer
        /// together than --max-gap-ms.
        #[arg(long, default_value_t = 0.0)]
        rate_hz: f64,
    },
    /// Print one JSON line per image: gesture, probability, keypoints in image pixels.
    Detect {
        /// Region X,Y,W,H in image pixels (`paper`, `full`); default: the whole image.
        #[arg(long, default_value = "full")]
        roi: RegionSpec,
        /// The images are consecutive frames: `gesture` applies the temporal rule and
        /// `frame_gesture` is the single-frame answer.
        #[arg(long)]
        sequence: bool,
        /// Frame rate the sequence was taken at (for the frame times of the rule).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        images: Vec<PathBuf>,
    },
    /// Draw one image with the referee region, the skeleton and the gesture (PNG).
    Plot {
        image: PathBuf,
        /// The PNG to write.
        #[arg(short, long)]
        out: PathBuf,
        /// Region X,Y,W,H in image pixels (`paper`, `full`), as for `detect`.
        #[arg(long, default_value = "full")]
        roi: RegionSpec,
    },
}

fn main() -> std::process::ExitCode {
    refsense_cli::init_logging("pose-inference");
    let args = Args::parse();
    let temporal = TemporalConfig {
        min_frames: args.min_frames,
        max_gap_ns: args.max_gap_ms * 1_000_000,
    };
    let load = || {
        let movenet = match args.movenet.clone() {
            Some(p) => p,
            None => default_model(MOVENET_MODEL)?,
        };
        let mlp = match args.gesture_model.clone() {
            Some(p) => p,
            None => default_model(GESTURE_MODEL)?,
        };
        PosePipeline::load(&movenet, &mlp)
    };
    let result = match args.command {
        None => load().and_then(|p| run(p, RegionSpec::Paper, temporal, ScheduleConfig::default())),
        Some(Command::Run {
            roi,
            watch,
            rate_hz,
        }) => {
            let schedule = ScheduleConfig { watch, rate_hz };
            schedule
                .check(args.max_gap_ms)
                .map_err(anyhow::Error::msg)
                .and_then(|()| load())
                .and_then(|p| run(p, roi, temporal, schedule))
        }
        Some(Command::Detect {
            roi,
            sequence,
            fps,
            ref images,
        }) => load().and_then(|p| detect(p, roi, sequence, fps, temporal, images)),
        Some(Command::Plot {
            ref image,
            ref out,
            mut roi,
        }) => load().and_then(|mut p| {
            let pose = plot::plot_file(&mut p, &mut roi, image, out)?;
            let c = &pose.classification;
            eprintln!(
                "pose-inference plot: {} -> {} ({} {:.2})",
                image.display(),
                out.display(),
                c.gesture.name(),
                c.probability
            );
            Ok(std::process::ExitCode::SUCCESS)
        }),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pose-inference: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(
    pipeline: PosePipeline,
    region: RegionSpec,
    temporal: TemporalConfig,
    schedule: ScheduleConfig,
) -> anyhow::Result<std::process::ExitCode> {
    let transport = Transport::new("pose-inference")?;
    let frames = transport.subscriber::<CameraFrame>()?;
    let decisions = transport.subscriber::<GameStateDecision>()?;
    let mut keypoints = transport.publisher::<KeypointSet>()?;
    let mut events = transport.publisher::<GestureEvent>()?;
    let mut service = PoseService::new(pipeline, region, temporal).with_schedule(schedule);
    tracing::info!(
        ?region,
        min_frames = temporal.min_frames,
        watch = ?schedule.watch,
        rate_hz = schedule.rate_hz,
        "recognising referee gestures"
    );
    let mut watching = service.watching();
    Waiter::new()?.run(&[&frames, &decisions], None, || -> anyhow::Result<_> {
        while let Some(d) = decisions.receive() {
            service.decision(*d.payload());
        }
        if service.watching() != watching {
            watching = service.watching();
            match watching {
                Some(why) => tracing::info!(why, "looking for the referee"),
                None => tracing::info!("not looking for the referee: no signal expected"),
            }
        }
        let Some(sample) = service.newest(|| frames.receive()) else {
            return Ok(core::ops::ControlFlow::Continue(()));
        };
        let received_ns = monotonic_ns();
        let in_header = *sample.header();
        let id = FrameId {
            stream_id: in_header.stream_id,
            capture_ns: in_header.capture_ns,
        };
        let result = service.process(id, sample.payload())?;
        drop(sample);
        let (pose, event) = match result {
            FrameResult::Pose { pose, event } => (pose, event),
            FrameResult::Unreadable(e) => {
                tracing::warn!(seq = in_header.seq, error = %e, "camera frame dropped");
                return Ok(core::ops::ControlFlow::Continue(()));
            }
            FrameResult::NotLooked(_) => return Ok(core::ops::ControlFlow::Continue(())),
        };
        keypoints.publish(
            Header::derived_from(&in_header),
            Stage::PoseInference,
            received_ns,
            |k| pose.write_into(in_header.seq, k),
        )?;
        if let Some(event) = event {
            let header = Header::derived_from(&in_header);
            events.publish(header, Stage::PoseInference, received_ns, |e| *e = event)?;
            tracing::info!(
                gesture = pose.classification.gesture.name(),
                frames = event.frames,
                probability = event.probability,
                latency = %header.describe(monotonic_ns()),
                "gesture"
            );
        }
        Ok(core::ops::ControlFlow::Continue(()))
    })?;
    let counts = service.counts();
    tracing::info!(
        processed = counts.processed,
        skipped = counts.skipped,
        not_watching = counts.not_watching,
        paced = counts.paced,
        bad = counts.unreadable,
        frames_lost = frames.lost(),
        events = events.published(),
        "pose-inference stopped"
    );
    Ok(std::process::ExitCode::SUCCESS)
}

fn pose_json(file: &Path, pose: &Pose) -> serde_json::Map<String, serde_json::Value> {
    let c = &pose.classification;
    let mut m = serde_json::Map::new();
    m.insert("file".into(), file.display().to_string().into());
    m.insert("gesture".into(), c.gesture.name().into());
    m.insert("probability".into(), serde_json::json!(c.probability));
    m.insert(
        "keypoints".into(),
        serde_json::json!(
            pose.keypoints
                .iter()
                .map(|k| k.to_vec())
                .collect::<Vec<_>>()
        ),
    );
    m.insert("roi".into(), serde_json::json!(pose.letterbox.roi.as_f32()));
    m
}

fn detect(
    mut pipeline: PosePipeline,
    mut region: RegionSpec,
    sequence: bool,
    fps: f64,
    temporal: TemporalConfig,
    images: &[PathBuf],
) -> anyhow::Result<std::process::ExitCode> {
    if images.is_empty() {
        anyhow::bail!(
            "no images given: pose-inference detect [--roi X,Y,W,H] [--sequence] IMAGE..."
        );
    }
    let mut rule = TemporalFilter::new(temporal);
    let period_ns = (1e9 / fps.max(1e-3)) as u64;
    let mut failed = 0usize;
    let bar = refsense_cli::progress_bar(images.len(), "images");
    for (i, file) in images.iter().enumerate() {
        bar.set_position(i as u64);
        bar.set_message(file.display().to_string());
        let result = plot::detect_image(&mut pipeline, &mut region, file).map(|(_, pose)| pose);
        let pose = match result {
            Ok(p) => p,
            Err(e) => {
                bar.suspend(|| eprintln!("pose-inference: {e:#}"));
                failed += 1;
                // A missing frame breaks "consecutive".
                rule.reset();
                continue;
            }
        };
        let mut m = pose_json(file, &pose);
        if sequence {
            let c = &pose.classification;
            let step = rule.push(c.gesture, c.probability, i as u64 * period_ns);
            m.insert("frame_gesture".into(), c.gesture.name().into());
            m.insert("frame_probability".into(), serde_json::json!(c.probability));
            m.insert("gesture".into(), step.gesture.name().into());
            // Confirmed: the run's mean probability; otherwise the frame's p(none).
            let p = if step.gesture == refsense_msgs::Gesture::None {
                c.probabilities[3]
            } else {
                step.run_probability
            };
            m.insert("probability".into(), serde_json::json!(p));
            m.insert("run_frames".into(), serde_json::json!(step.run_frames));
        }
        bar.suspend(|| println!("{}", serde_json::Value::Object(m)));
    }
    bar.finish_and_clear();
    if failed > 0 {
        eprintln!(
            "pose-inference: {failed} of {} images could not be read",
            images.len()
        );
        return Ok(std::process::ExitCode::FAILURE);
    }
    Ok(std::process::ExitCode::SUCCESS)
}
