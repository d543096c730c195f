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
use refsense_msgs::{Header, Spectrum, WhistleEvent, monotonic_ns};
use refsense_transport::{Transport, Waiter};

use crate::config::{PipelineConfig, Restart, ServiceConfig, SupervisorConfig};
use crate::supervise::Supervisor;

/// Latency samples of one path through the pipeline, in nanoseconds.
#[derive(Debug, Default)]
pub struct LatencyStats {
    per_stage_work: BTreeMap<String, Vec<u64>>,
    per_hop_wait: BTreeMap<String, Vec<u64>>,
    end_to_end: Vec<u64>,
}

impl LatencyStats {
    pub fn add(&mut self, header: &Header, received_ns: u64) {
        let mut prev_end = header.capture_ns;
        let mut prev_name = "capture time".to_string();
        for s in header.stages() {
            let name = s.stage().map_or("?", |s| s.name()).to_string();
            self.per_hop_wait
                .entry(format!("{prev_name} -> {name}"))
                .or_default()
                .push(s.received_ns.saturating_sub(prev_end));
            self.per_stage_work
                .entry(name.clone())
                .or_default()
                .push(s.processing_ns());
            prev_end = s.published_ns;
            prev_name = name;
        }
        self.per_hop_wait
            .entry(format!("{prev_name} -> consumer"))
            .or_default()
            .push(received_ns.saturating_sub(prev_end));
        self.end_to_end.push(header.age_ns(received_ns));
    }

    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<48} {:>7} {:>10} {:>10} {:>10}\n",
            "", "n", "p50 ms", "p99 ms", "max ms"
        );
        let mut row = |label: &str, v: &[u64]| {
            let mut v = v.to_vec();
            v.sort_unstable();
            if v.is_empty() {
                return;
            }
            let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e6;
            out.push_str(&format!(
                "{label:<48} {:>7} {:>10.3} {:>10.3} {:>10.3}\n",
                v.len(),
                q(0.5),
                q(0.99),
                q(1.0)
            ));
        };
        for (k, v) in &self.per_stage_work {
            row(&format!("work in {k}"), v);
        }
        for (k, v) in &self.per_hop_wait {
            row(&format!("wait {k}"), v);
        }
        row(
            "end to end (capture of chunk -> consumer)",
            &self.end_to_end,
        );
        out
    }
}

fn write_demo_wav(dir: &Path) -> anyhow::Result<(PathBuf, Vec<(f32, f32)>)> {
    let (channels, whistles) = refsense_dsp::synth::demo_scene();
    let path = dir.join("demo-scene.wav");
    refsense_dsp::wav::write_i16(&path, refsense_dsp::MODEL_SAMPLE_RATE_HZ, &channels)?;
    Ok((path, whistles))
}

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
    // Capture last, so every consumer is listening before the first chunk.
    services.push(service(
        "capture",
        vec![
            "--wav".into(),
            wav.display().to_string(),
            "--pace".into(),
            "realtime".into(),
        ],
        Restart::OnFailure,
    ));
    let config = PipelineConfig {
        supervisor: supervisor_config,
        services,
    };

    let transport = Transport::new("demo-monitor")?;
    let spectra = transport.subscriber::<Spectrum>()?;
    let whistles_sub = transport.subscriber::<WhistleEvent>()?;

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
        &[&spectra, &whistles_sub],
        Some(Duration::from_millis(100)),
        || -> anyhow::Result<_> {
            let now = monotonic_ns();
            while let Some(s) = spectra.receive() {
                let h = *s.user_header();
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
                let h = *w.user_header();
                whistle_stats.add(&h, now);
                let e = w.payload();
                let t0 = first_ns.unwrap_or(e.start_ns);
                println!(
                    "  WHISTLE {:.2}-{:.2} s  confidence {:.2}  channels {}/{}  peak {:.0} Hz | latency {}",
                    e.start_ns.saturating_sub(t0) as f64 / 1e9,
                    e.end_ns.saturating_sub(t0) as f64 / 1e9,
                    e.confidence,
                    e.channels_voted(),
                    e.channels_used,
                    e.peak_frequency_hz,
                    h.describe(now)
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
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
