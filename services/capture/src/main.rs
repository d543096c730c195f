//! `capture`: microphone (ALSA) or WAV replay -> `refsense/audio/chunk`.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use clap::Parser;
use refsense_msgs::{AudioChunk, Header, Stage, monotonic_ns};
use refsense_transport::Transport;

use capture::alsa_source::{AlsaConfig, AlsaFormat, AlsaSource};
use capture::wav_source::WavSource;
use capture::{AudioSource, Next, Pace};

#[derive(Debug, Parser)]
#[command(version, about = "Captures microphone audio into refsense's shared memory")]
struct Args {
    /// Replay this WAV file instead of a microphone.
    #[arg(long, conflicts_with = "alsa_device")]
    wav: Option<PathBuf>,
    /// Replay pace.
    #[arg(long, value_enum, default_value = "realtime")]
    pace: Pace,
    /// Replay the file again and again.
    #[arg(long = "loop")]
    looping: bool,
    /// ALSA capture device (NAO V6: "hw:0" or "default").
    #[arg(long)]
    alsa_device: Option<String>,
    #[arg(long, default_value_t = 4)]
    channels: u32,
    #[arg(long, default_value_t = 48_000)]
    rate: u32,
    #[arg(long, value_enum, default_value = "s16")]
    format: AlsaFormat,
    /// Frames per chunk (at most 1024).
    #[arg(long, default_value_t = 1024)]
    frames: usize,
}

fn main() -> anyhow::Result<()> {
    refsense_transport::init_logging("capture");
    let args = Args::parse();
    let mut source: Box<dyn AudioSource> = match (&args.wav, &args.alsa_device) {
        (Some(path), _) => Box::new(WavSource::open(
            path.clone(),
            args.pace,
            args.looping,
            args.frames,
        )?),
        (None, Some(device)) => Box::new(AlsaSource::open(AlsaConfig {
            device: device.clone(),
            channels: args.channels,
            sample_rate_hz: args.rate,
            format: args.format,
            period_frames: args.frames,
        })?),
        (None, None) => anyhow::bail!("give an audio source: --wav FILE or --alsa-device NAME"),
    };
    let transport = Transport::new("capture")?;
    let mut publisher = transport.publisher::<AudioChunk>()?;
    tracing::info!(service = "capture", "publishing audio chunks");
    loop {
        if transport.sleep(Duration::ZERO).is_break() {
            break;
        }
        match source.next().context("audio source failed")? {
            Next::Block(block) => {
                let received_ns = monotonic_ns();
                let header = Header::captured(block.capture_ns, block.stream_id);
                publisher.publish(header, Stage::AudioCapture, received_ns, |chunk| {
                    block.write_into(chunk)
                })?;
            }
            Next::Retry => {}
            Next::End => {
                tracing::info!(chunks = publisher.published(), "end of input");
                break;
            }
        }
    }
    tracing::info!(
        chunks = publisher.published(),
        recovered_errors = source.recovered_errors(),
        "capture stopped"
    );
    Ok(())
}
