//! `capture`: microphone (ALSA) or WAV replay -> `refsense/audio/chunk`; camera (V4L2) or
//! image replay -> `refsense/camera/frame` on its own thread. Either part is optional.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use refsense_msgs::{AudioChunk, Header, Stage, monotonic_ns};
use refsense_transport::Transport;

use capture::alsa_source::{AlsaConfig, AlsaFormat, AlsaSource};
use capture::wav_source::WavSource;
use capture::{AudioSource, Pace, Poll};
use capture::{camera, camera_images};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Captures microphone audio and camera frames into refsense's shared memory"
)]
struct Args {
    /// Replay this WAV file instead of a microphone.
    #[arg(long, conflicts_with = "alsa_device")]
    wav: Option<PathBuf>,
    /// Replay pace.
    #[arg(long, value_enum, default_value = "realtime")]
    pace: Pace,
    /// Replay the WAV file / the images again and again.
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
    /// V4L2 camera device (NAO V6: /dev/video0 top, /dev/video1 bottom).
    #[arg(long, conflicts_with = "images")]
    camera_device: Option<PathBuf>,
    /// Pixel format asked of the camera device (NAO V6: yuyv; USB cameras often mjpg).
    #[arg(long, value_enum, default_value = "yuyv")]
    camera_fourcc: capture::camera_formats::DeviceFormat,
    #[arg(long, default_value_t = 640)]
    camera_width: u32,
    #[arg(long, default_value_t = 480)]
    camera_height: u32,
    /// Replay these PNG/JPEG files as camera frames (directories: their images by name).
    #[arg(long, num_args = 1..)]
    images: Vec<PathBuf>,
    /// Camera frame rate (V4L2 request, or the replay rate).
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Pixel format of the published camera frames.
    #[arg(long, value_enum, default_value = "yuyv")]
    camera_format: camera::OutputFormat,
}

/// Starts the camera thread, if a camera source was given.
fn start_camera(
    args: &Args,
) -> anyhow::Result<Option<std::thread::JoinHandle<anyhow::Result<()>>>> {
    let format = args.camera_format;
    let open: OpenCamera = if !args.images.is_empty() {
        // Checked here, so a wrong path fails before anything starts.
        let files = camera_images::collect_images(&args.images)?;
        let source = camera::ImageSource::new(files, args.fps, args.looping)?;
        Box::new(move || Ok(Box::new(source) as Box<dyn camera::FrameSource>))
    } else if let Some(device) = &args.camera_device {
        open_v4l2(device.clone(), args)?
    } else {
        return Ok(None);
    };
    let handle = std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || camera::run_camera(open, format))
        .context("starting the camera thread")?;
    Ok(Some(handle))
}

type OpenCamera = Box<dyn FnOnce() -> anyhow::Result<Box<dyn camera::FrameSource>> + Send>;

#[cfg(feature = "v4l2")]
fn open_v4l2(device: PathBuf, args: &Args) -> anyhow::Result<OpenCamera> {
    let config = camera::V4l2Config {
        device,
        width: args.camera_width,
        height: args.camera_height,
        fps: args.fps.round().max(1.0) as u32,
        format: args.camera_fourcc,
    };
    Ok(Box::new(move || {
        Ok(Box::new(camera::V4l2Source::open(config)?) as Box<dyn camera::FrameSource>)
    }))
}

#[cfg(not(feature = "v4l2"))]
fn open_v4l2(device: PathBuf, args: &Args) -> anyhow::Result<OpenCamera> {
    let _ = (args.camera_width, args.camera_height, args.camera_fourcc);
    anyhow::bail!(
        "--camera-device {}: this capture was built without V4L2 support; rebuild with \
         `cargo build -p capture --features v4l2` (needs libclang for the V4L2 bindings)",
        device.display()
    )
}

fn join_camera(handle: std::thread::JoinHandle<anyhow::Result<()>>) -> anyhow::Result<()> {
    match handle.join() {
        Ok(r) => r.context("camera capture failed"),
        Err(_) => anyhow::bail!("the camera thread panicked"),
    }
}

fn main() -> anyhow::Result<()> {
    refsense_cli::init_logging("capture");
    let args = Args::parse();
    let camera = start_camera(&args)?;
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
        (None, None) => match camera {
            Some(handle) => return join_camera(handle),
            None => anyhow::bail!(
                "give a source: --wav FILE or --alsa-device NAME (audio), --images PATH... or \
                 --camera-device DEV (camera)"
            ),
        },
    };
    let mut camera = camera;
    let transport = Transport::new("capture")?;
    let mut publisher = transport.publisher::<AudioChunk>()?;
    tracing::info!(service = "capture", "publishing audio chunks");
    loop {
        if refsense_transport::shutdown_requested() {
            break;
        }
        // A failed camera ends the process (the supervisor restarts it); one that just ran
        // out of images lets the audio go on.
        if camera.as_ref().is_some_and(|h| h.is_finished()) {
            let handle = camera.take().expect("checked above");
            join_camera(handle)?;
        }
        let mut sink = |block: &capture::Block| -> anyhow::Result<()> {
            let received_ns = monotonic_ns();
            let header = Header::captured(block.capture_ns, block.stream_id);
            publisher.publish(header, Stage::AudioCapture, received_ns, |chunk| {
                block.write_into(chunk)
            })?;
            Ok(())
        };
        match source.next(&mut sink).context("audio source failed")? {
            Poll::Delivered | Poll::Retry => {}
            Poll::Wait(d) => {
                if transport.sleep(d).is_break() {
                    break;
                }
            }
            Poll::End => {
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
    match camera {
        Some(handle) => join_camera(handle),
        None => Ok(()),
    }
}
