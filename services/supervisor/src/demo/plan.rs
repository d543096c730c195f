//! What the demo runs: the scene and camera frames it writes, and the services it starts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;

use crate::config::{PipelineConfig, Restart, ServiceConfig, SupervisorConfig};

use super::team::TeamSim;

/// The demo's camera replay rate: the 19 frames twice in about the 6 s of audio.
const DEMO_FPS: &str = "6";

/// A service with the demo's defaults: the binary of the same name, no extra environment.
pub fn service(name: &str, args: Vec<String>, restart: Restart) -> ServiceConfig {
    ServiceConfig {
        name: name.into(),
        binary: None,
        args,
        env: BTreeMap::new(),
        restart,
    }
}

/// The demo's input files and pipeline, laid out in a fresh directory.
#[derive(Debug)]
pub struct DemoPlan {
    pub dir: PathBuf,
    pub pipeline: PipelineConfig,
    /// Which optional stages are there (their binaries were built).
    pub whistle: bool,
    pub pose: bool,
    pub team: Option<TeamSim>,
}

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

impl DemoPlan {
    /// Writes the inputs into `dir` and plans every service whose binary is in `bin_dir` (else
    /// beside this executable); robot 2's pipeline runs on iceoryx2 prefix `robot2_prefix`.
    pub fn new(
        dir: PathBuf,
        bin_dir: Option<PathBuf>,
        robot2_prefix: String,
        league: refsense_spl::League,
    ) -> anyhow::Result<DemoPlan> {
        let (wav, whistles) = write_demo_wav(&dir)?;
        println!(
            "refsense demo: embedded 6 s scene, 4 microphones at 48 kHz: crowd noise, gear whine at 0.3-1.2 s, a 1 kHz beep at 3.0 s,"
        );
        println!(
            "               referee whistles at {whistles:?} s  (input {})",
            wav.display()
        );
        let mut supervisor = SupervisorConfig {
            state_file: dir.join("supervisor.json"),
            bin_dir: bin_dir.clone(),
            ..SupervisorConfig::default()
        };
        supervisor.stop_timeout_ms = 2_000;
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
            let team = TeamSim::new(&dir, robot2_prefix, league)?;
            services.extend(team.services());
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
        if let Some(team) = &team {
            services.push(team.capture());
        }
        services.push(service("capture", capture_args, Restart::OnFailure));
        Ok(DemoPlan {
            dir,
            pipeline: PipelineConfig {
                supervisor,
                services,
            },
            whistle,
            pose,
            team,
        })
    }
}
