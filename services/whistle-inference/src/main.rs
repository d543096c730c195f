//! `whistle-inference`: `refsense/audio/spectrum` -> `refsense/whistle/event`; `detect`, the
//! same detector run offline on WAV files; `eval`, its metrics on labelled recordings; `plot`, a
//! picture of one file's spectrogram, probability and events.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args as ClapArgs, Parser, Subcommand};
use refsense_msgs::{Header, Spectrum, Stage, WhistleEvent, monotonic_ns};
use refsense_transport::{Transport, Waiter};

use whistle_inference::{
    Detector, FrameRef, MicArray, WhistleModel, config_for, eval, hall, offline, plot,
};

#[derive(Debug, Parser)]
#[command(version, about = "Referee whistle detection (CKCNN on tract)")]
struct Args {
    #[command(flatten)]
    detector: DetectorArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

/// The detector's command-line settings (model, fusion, debounce, direction); threshold and
/// debounce default to the model's MANIFEST.toml.
#[derive(Debug, ClapArgs)]
struct DetectorArgs {
    /// ONNX model: input `spectrum` f32 [N, 513], output `probability` f32 [N, 1] (default:
    /// whistle/whistle-ckcnn-tiny.onnx in $REFSENSE_MODELS, ./models, or the models/ directory
    /// beside the install or the target directory).
    #[arg(long, global = true)]
    model: Option<PathBuf>,
    /// Per-channel frame probability at which a channel votes (default: manifest).
    #[arg(long, global = true)]
    threshold: Option<f32>,
    /// Consecutive positive fused frames before a whistle counts (default: manifest).
    #[arg(long, global = true)]
    debounce_frames: Option<u32>,
    /// Negative frames an open whistle survives.
    #[arg(long, global = true)]
    hangover_frames: Option<u32>,
    /// No new whistle within this many seconds after one ended.
    #[arg(long, global = true)]
    refractory_s: Option<f64>,
    /// A whistle is reported at the latest after this many seconds.
    #[arg(long, global = true)]
    max_event_s: Option<f64>,
    /// Channels quieter than this (dBFS RMS) are silent and left out.
    #[arg(long, global = true)]
    min_level_dbfs: Option<f32>,
    /// Channels with more clipped samples than this fraction are left out.
    #[arg(long, global = true)]
    max_clip_fraction: Option<f32>,
    /// Fraction of the healthy channels that must vote.
    #[arg(long, global = true)]
    min_vote_fraction: Option<f32>,
    /// Microphone positions in the head frame (x forward, y left, z up, metres), in channel
    /// order: `x,y,z;x,y,z;...` (default: the NAO head's left, right, front, rear).
    #[arg(long, global = true, value_parser = MicArray::parse)]
    mic_positions: Option<MicArray>,
    /// Distance model `ln d = a + b * coherence + c * level_db` as `a,b,c` (default: the one
    /// fitted on the simulated hall).
    #[arg(long, global = true, value_parser = parse_triple)]
    distance_model: Option<[f32; 3]>,
    /// Frames from a whistle's start that its direction is estimated from (default: 8).
    #[arg(long, global = true)]
    direction_frames: Option<u32>,
    /// Never split a whistle in two when a second one starts while it sounds (default: split;
    /// `whistle_inference::split`).
    #[arg(long, global = true)]
    no_split: bool,
    /// A frame this many dB above the frames before it may be a second whistle's onset
    /// (default: 4).
    #[arg(long, global = true)]
    split_jump_db: Option<f32>,
    /// The second whistle's first frames must stay this many dB above the level before it
    /// (default: 2).
    #[arg(long, global = true)]
    split_sustain_db: Option<f32>,
    /// ... and its direction this many degrees from the first whistle's (default: 25).
    #[arg(long, global = true)]
    split_turn_deg: Option<f32>,
}

fn parse_triple(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{e} in {s:?}, expected a,b,c"))?;
    match v[..] {
        [a, b, c] if v.iter().all(|x| x.is_finite()) => Ok([a, b, c]),
        _ => Err(format!("{s:?}: expected three finite numbers a,b,c")),
    }
}

impl DetectorArgs {
    fn detector(&self) -> anyhow::Result<Detector> {
        let path = whistle_inference::model_path(self.model.clone())?;
        let (mut c, source) = config_for(&path)?;
        let set = |dst: &mut f32, v: Option<f32>| {
            if let Some(v) = v {
                *dst = v;
            }
        };
        set(&mut c.threshold, self.threshold);
        set(&mut c.min_level_dbfs, self.min_level_dbfs);
        set(&mut c.max_clip_fraction, self.max_clip_fraction);
        set(&mut c.min_vote_fraction, self.min_vote_fraction);
        c.debounce_frames = self.debounce_frames.unwrap_or(c.debounce_frames);
        c.hangover_frames = self.hangover_frames.unwrap_or(c.hangover_frames);
        c.refractory_s = self.refractory_s.unwrap_or(c.refractory_s);
        c.max_event_s = self.max_event_s.unwrap_or(c.max_event_s);
        let model = WhistleModel::load(&path)?;
        tracing::info!(
            model = %path.display(),
            engine = model.engine().name(),
            settings = %source,
            config = ?c,
            "model loaded"
        );
        let mut det = Detector::new(model, c);
        if let Some(m) = &self.mic_positions {
            det.direction_config.mics = m.clone();
        }
        if let Some(n) = self.direction_frames {
            det.direction_config.max_frames = n.max(1);
        }
        let split = &mut det.split_config;
        split.enabled = !self.no_split;
        set(&mut split.onset_jump_db, self.split_jump_db);
        set(&mut split.sustain_db, self.split_sustain_db);
        set(&mut split.min_turn_deg, self.split_turn_deg);
        if let Some([a, b, c]) = self.distance_model {
            det.direction_config.distance.a = a;
            det.direction_config.distance.b = b;
            det.direction_config.distance.c = c;
        }
        Ok(det)
    }
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the service (the default).
    Run,
    /// Detect whistles in WAV files: one JSON line per file.
    Detect {
        files: Vec<PathBuf>,
        /// Add peak frequency and channels to every event.
        #[arg(long)]
        verbose: bool,
    },
    /// Clip- and frame-level metrics on labelled recordings (one JSON object).
    Eval {
        #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/whistle/labels/runswift2015.csv"))]
        labels: PathBuf,
        /// CSV with columns file,split (the subset column); none: all labelled clips.
        #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/whistle/labels/split.csv"))]
        split: PathBuf,
        /// Which split to evaluate ("" = every clip).
        #[arg(long, default_value = "val")]
        subset: String,
        #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/whistle/runswift2015-robot-triggered"))]
        data: PathBuf,
    },
    /// Direction, distance and other-field rejection on the simulated competition hall
    /// (`models/whistle/hall/`): one JSON object on stdout, Markdown tables on stderr.
    HallEval {
        /// `scenes.jsonl` written by `models/whistle/hall/simulate.py` (WAVs beside it).
        scenes: PathBuf,
        /// Print every scene's result in the JSON too.
        #[arg(long)]
        per_scene: bool,
        /// The half the figures are reported on: `test` (odd scenes; the report) or `fit`
        /// (even scenes; the only half any setting is chosen on).
        #[arg(long, default_value = "test")]
        half: hall::Half,
        /// Gate: how far beyond the carpet the referee may stand, m (default: the shipped gate).
        #[arg(long)]
        margin_m: Option<f32>,
        /// Gate: how many times the true distance an estimate may be.
        #[arg(long)]
        distance_tolerance: Option<f32>,
        /// Gate: directions below this confidence are not used as bearings.
        #[arg(long)]
        min_direction_confidence: Option<f32>,
        /// Team test: the robots of a multi-robot scene on the team (its first ones; default
        /// all).
        #[arg(long, default_value_t = usize::MAX)]
        team_robots: usize,
        /// Team test: chance that a bearing points at the whistle.
        #[arg(long)]
        bearing_right: Option<f32>,
        /// Team test: von Mises concentration of a right bearing.
        #[arg(long)]
        bearing_kappa: Option<f32>,
        /// Team test: spread of one robot's ln(distance estimate / true distance).
        #[arg(long)]
        distance_sigma: Option<f32>,
        /// Team test: spread of the loudness factor all robots' estimates share (ln).
        #[arg(long)]
        loudness_sigma: Option<f32>,
        /// Team test: the least share of the posterior on our carpet that is ours.
        #[arg(long)]
        min_ours: Option<f32>,
        /// Team test: chances that the whistle is at a sighting's first / second rival
        /// direction, `first,second`.
        #[arg(long, value_delimiter = ',', num_args = 2)]
        rival_right: Option<Vec<f32>>,
        /// Team test: the team model, `key=v;key=v` with the keys of `--team-sweep`, one value
        /// each (after the flags above).
        #[arg(long, value_parser = hall::TeamSweep::parse)]
        team: Option<hall::TeamSweep>,
        /// Also score these team models on the same detections, every combination:
        /// `key=v,v;key=v` with keys bearing_right, bearing_kappa, distance_sigma,
        /// loudness_sigma, min_ours, rival_right (values `first:second`), bearing_range_m,
        /// sure_ours, hold_s.
        #[arg(long, value_parser = hall::TeamSweep::parse)]
        team_sweep: Option<hall::TeamSweep>,
    },
    /// Draw one WAV file: spectrogram, whistle probability over time, detected events (PNG).
    Plot {
        file: PathBuf,
        /// The PNG to write.
        #[arg(short, long)]
        out: PathBuf,
        /// Channel whose spectrogram is drawn.
        #[arg(long, default_value_t = 0)]
        channel: usize,
        /// Top of the frequency axis.
        #[arg(long, default_value_t = 8000.0)]
        max_hz: f32,
        #[arg(long, default_value_t = 1400)]
        width: u32,
        #[arg(long, default_value_t = 800)]
        height: u32,
    },
}

fn main() -> ExitCode {
    refsense_cli::init_logging("whistle-inference");
    let args = Args::parse();
    let result = match args.command.unwrap_or(Command::Run) {
        Command::Run => run(&args.detector),
        Command::Detect { files, verbose } => detect(&args.detector, &files, verbose),
        Command::Eval {
            labels,
            split,
            subset,
            data,
        } => run_eval(&args.detector, &labels, &split, &subset, &data),
        Command::HallEval {
            scenes,
            per_scene,
            half,
            margin_m,
            distance_tolerance,
            min_direction_confidence,
            team_robots,
            bearing_right,
            bearing_kappa,
            distance_sigma,
            loudness_sigma,
            min_ours,
            rival_right,
            team,
            team_sweep,
        } => {
            let mut gate = hall::default_gate();
            gate.margin_m = margin_m.unwrap_or(gate.margin_m);
            gate.distance_tolerance = distance_tolerance.unwrap_or(gate.distance_tolerance);
            gate.min_direction_confidence =
                min_direction_confidence.unwrap_or(gate.min_direction_confidence);
            let t = &mut gate.team;
            t.bearing_right = bearing_right.unwrap_or(t.bearing_right);
            t.bearing_kappa = bearing_kappa.unwrap_or(t.bearing_kappa);
            t.distance_sigma = distance_sigma.unwrap_or(t.distance_sigma);
            t.loudness_sigma = loudness_sigma.unwrap_or(t.loudness_sigma);
            t.min_ours = min_ours.unwrap_or(t.min_ours);
            if let Some(r) = rival_right {
                t.rival_right = [r[0], r[1]];
            }
            let model = team.map(|m| m.single(t)).transpose();
            match model {
                Ok(m) => {
                    if let Some(m) = m {
                        gate.team = m;
                    }
                    run_hall_eval(
                        &args.detector,
                        &scenes,
                        per_scene,
                        half,
                        team_robots,
                        &gate,
                        &team_sweep.unwrap_or_default(),
                    )
                }
                Err(e) => Err(e.context("--team")),
            }
        }
        Command::Plot {
            file,
            out,
            channel,
            max_hz,
            width,
            height,
        } => {
            let opts = plot::Options {
                channel,
                width,
                height,
                max_hz,
            };
            run_plot(&args.detector, &file, &out, &opts)
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("whistle-inference: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(settings: &DetectorArgs) -> anyhow::Result<ExitCode> {
    let mut det = settings.detector()?;
    det.model.warm_up(4)?;
    let transport = Transport::new("whistle-inference")?;
    let spectra = transport.subscriber::<Spectrum>()?;
    let mut events = transport.publisher::<WhistleEvent>()?;
    // The last spectrum's header and receive time: an event still open when the stream stops is
    // closed after `IDLE` and carries that header.
    let mut last: Option<(Header, u64)> = None;
    const IDLE: Duration = Duration::from_millis(300);
    let mut publish = |event: WhistleEvent, header: &Header, received_ns: u64| {
        tracing::info!(
            start_ns = event.start_ns,
            duration_ms = (event.end_ns - event.start_ns) / 1_000_000,
            confidence = event.confidence,
            channels = event.channel_mask,
            peak_hz = event.peak_frequency_hz,
            azimuth_deg = event.azimuth().map(f32::to_degrees),
            direction_confidence = event.direction_confidence,
            distance_m = event.distance(),
            onset = event.is_onset(),
            "whistle"
        );
        events.publish(
            Header::derived_from(header),
            Stage::WhistleInference,
            received_ns,
            |e| *e = event,
        )
    };
    Waiter::new()?.run(&[&spectra], Some(Duration::from_millis(100)), || {
        let mut got = false;
        while let Some(sample) = spectra.receive() {
            got = true;
            let received_ns = monotonic_ns();
            let header = *sample.header();
            let s = sample.payload();
            if s.channels == 0 {
                continue;
            }
            let step = det.process(&FrameRef::from_spectrum(s))?;
            for e in [step.events.closed, step.events.onset]
                .into_iter()
                .flatten()
            {
                publish(e, &header, received_ns)?;
            }
            last = Some((header, received_ns));
        }
        if !got
            && let Some((header, at)) = last
            && monotonic_ns().saturating_sub(at) > IDLE.as_nanos() as u64
        {
            if let Some(e) = det.finish() {
                publish(e, &header, monotonic_ns())?;
            }
            last = None;
        }
        anyhow::Ok(core::ops::ControlFlow::Continue(()))
    })?;
    tracing::info!(
        events = events.published(),
        spectra_received = spectra.received(),
        spectra_lost = spectra.lost(),
        "whistle-inference stopped"
    );
    Ok(ExitCode::SUCCESS)
}

fn detect(settings: &DetectorArgs, files: &[PathBuf], verbose: bool) -> anyhow::Result<ExitCode> {
    if files.is_empty() {
        anyhow::bail!("detect: no files given");
    }
    let mut det = settings.detector()?;
    let mut failed = false;
    let bar = refsense_cli::progress_bar(files.len(), "files");
    for file in files {
        bar.set_message(file.display().to_string());
        match offline::detect_file(&mut det, file, verbose) {
            Ok(r) => {
                let line = serde_json::to_string(&r)?;
                bar.suspend(|| println!("{line}"));
            }
            Err(e) => {
                bar.suspend(|| eprintln!("whistle-inference: {e:#}"));
                failed = true;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

fn run_eval(
    settings: &DetectorArgs,
    labels: &std::path::Path,
    split: &std::path::Path,
    subset: &str,
    data: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    if !data.is_dir() {
        eprintln!(
            "whistle-inference eval: skipped: data directory {} not found",
            data.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let split = split.is_file().then_some(split);
    let labels = eval::read_labels(labels, split)?;
    let mut det = settings.detector()?;
    let bar = refsense_cli::progress_bar(0, "files");
    let rep = eval::evaluate(&mut det, &labels, data, subset, &bar)?;
    bar.finish_and_clear();
    println!("{}", serde_json::to_string_pretty(&rep)?);
    Ok(if rep.failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn run_hall_eval(
    settings: &DetectorArgs,
    scenes: &std::path::Path,
    per_scene: bool,
    half: hall::Half,
    team_robots: usize,
    gate: &refsense_spl::field::WhistleGate,
    sweep: &hall::TeamSweep,
) -> anyhow::Result<ExitCode> {
    if !scenes.is_file() {
        anyhow::bail!(
            "{}: not found; expected the scenes.jsonl that models/whistle/hall/simulate.py writes",
            scenes.display()
        );
    }
    let mut det = settings.detector()?;
    let bar = refsense_cli::progress_bar(0, "scenes");
    let mut rep = hall::evaluate(&mut det, scenes, gate, half, team_robots, sweep, &bar)?;
    bar.finish_and_clear();
    eprintln!("{}", hall::markdown(&rep));
    if !per_scene {
        rep.results.clear();
    }
    println!("{}", serde_json::to_string_pretty(&rep)?);
    Ok(ExitCode::SUCCESS)
}

fn run_plot(
    settings: &DetectorArgs,
    file: &std::path::Path,
    out: &std::path::Path,
    opts: &plot::Options,
) -> anyhow::Result<ExitCode> {
    let mut det = settings.detector()?;
    let (trace, _) = plot::plot_file(&mut det, file, out, opts)?;
    eprintln!(
        "whistle-inference plot: {} -> {} ({} frames, {} whistle(s))",
        file.display(),
        out.display(),
        trace.frames(),
        trace.report.events.len()
    );
    Ok(ExitCode::SUCCESS)
}
