//! `audio-feature`: `refsense/audio/chunk` -> `refsense/audio/spectrum`; and `extract`, the
//! same feature code run offline on WAV files.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use refsense_dsp::{DEFAULT_HOP, FeatureStream, wav::WavStream};
use refsense_msgs::{AudioChunk, Header, Spectrum, Stage, monotonic_ns};
use refsense_transport::{Transport, Waiter};

use audio_feature::AudioFeature;

#[derive(Debug, Parser)]
#[command(version, about = "STFT features of the microphone stream")]
struct Args {
    /// Samples between frames (at 48 kHz).
    #[arg(long, default_value_t = DEFAULT_HOP, global = true)]
    hop: usize,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the service (the default).
    Run,
    /// Write the features of WAV files: little-endian f32, frames x channels x 513, to
    /// `--out` (one file), and print one JSON line per file.
    Extract {
        files: Vec<PathBuf>,
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn main() -> std::process::ExitCode {
    refsense_cli::init_logging("audio-feature");
    let args = Args::parse();
    let result = match args.command.unwrap_or(Command::Run) {
        Command::Run => run(args.hop),
        Command::Extract { files, out } => extract(&files, out.as_deref(), args.hop),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("audio-feature: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(hop: usize) -> anyhow::Result<std::process::ExitCode> {
    let mut features = AudioFeature::new(hop)?;
    let transport = Transport::new("audio-feature")?;
    let chunks = transport.subscriber::<AudioChunk>()?;
    let mut spectra = transport.publisher::<Spectrum>()?;
    tracing::info!(hop, "turning audio chunks into spectra");
    Waiter::new()?.run(&[&chunks], None, || -> anyhow::Result<_> {
        while let Some(sample) = chunks.receive() {
            let received_ns = monotonic_ns();
            let in_header = *sample.header();
            let mut failure = None;
            features.process(
                in_header.stream_id,
                in_header.capture_ns,
                sample.payload(),
                &mut |frame, start_ns| {
                    let header = Header::derived_from(&in_header);
                    if let Err(e) = spectra.publish(header, Stage::AudioFeature, received_ns, |s| {
                        s.write_frame(frame, hop, start_ns)
                    }) {
                        failure = Some(e);
                    }
                },
            );
            if let Some(e) = failure {
                return Err(e.into());
            }
        }
        Ok(core::ops::ControlFlow::Continue(()))
    })?;
    tracing::info!(
        spectra = spectra.published(),
        chunks_received = chunks.received(),
        chunks_lost = chunks.lost(),
        stream_restarts = features.restarts,
        "audio-feature stopped"
    );
    Ok(std::process::ExitCode::SUCCESS)
}

fn extract(
    files: &[PathBuf],
    out: Option<&std::path::Path>,
    hop: usize,
) -> anyhow::Result<std::process::ExitCode> {
    let mut sink = match out {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut failed = false;
    let bar = refsense_cli::progress_bar(files.len(), "files");
    for file in files {
        bar.set_message(file.display().to_string());
        match extract_one(file, hop, sink.as_mut()) {
            Ok((frames, channels, rate)) => bar.suspend(|| {
                println!(
                    "{}",
                    serde_json::json!({"file": file, "frames": frames, "channels": channels,
                        "sample_rate_hz": rate, "bins": refsense_dsp::BINS, "hop": hop})
                )
            }),
            Err(e) => {
                bar.suspend(|| eprintln!("audio-feature: {e:#}"));
                failed = true;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(s) = sink.as_mut() {
        s.flush()?;
    }
    Ok(if failed {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    })
}

fn extract_one(
    file: &std::path::Path,
    hop: usize,
    mut sink: Option<&mut std::io::BufWriter<std::fs::File>>,
) -> anyhow::Result<(u64, usize, u32)> {
    let mut wav = WavStream::open(file)?;
    let mut stream = FeatureStream::new(wav.sample_rate_hz(), wav.channels(), hop)
        .with_context(|| format!("{}", file.display()))?;
    let mut chunk = vec![Vec::new(); wav.channels()];
    let mut frames = 0u64;
    let mut io_error = None;
    let mut on_frame = |f: &refsense_dsp::FeatureFrame| {
        frames += 1;
        if let Some(s) = sink.as_mut() {
            for ch in &f.features {
                for v in ch {
                    if let Err(e) = s.write_all(&v.to_le_bytes()) {
                        io_error = Some(e);
                    }
                }
            }
        }
    };
    while wav.read_chunk(1024, &mut chunk)? > 0 {
        let refs: Vec<&[f32]> = chunk.iter().map(Vec::as_slice).collect();
        stream.push(&refs, &mut on_frame);
    }
    stream.finish(&mut on_frame);
    if let Some(e) = io_error {
        return Err(e).context("writing features");
    }
    Ok((frames, wav.channels(), wav.sample_rate_hz()))
}
