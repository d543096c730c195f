//! Guards the one-way cost of an iceoryx2 hop through refsense-transport (publish in place +
//! notify + WaitSet wake-up) for an audio chunk and a 614,400-byte YUYV frame, against the same
//! bytes over a Unix domain socket, publisher and subscriber in separate processes.
//! Prints a table of p50/p99 one-way latencies and the socket/iceoryx2 ratio.
//!
//! Run: `cargo bench -p refsense-tests --bench ipc_hop`

use std::io::{Read as _, Write as _};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::Command;
use std::time::Duration;

use refsense_msgs::{
    AUDIO_MAX_FRAMES, AudioChunk, CameraFrame, Header, PixelFormat, Stage, Topic, monotonic_ns,
};
use refsense_transport::{Transport, Waiter};

const ROLE: &str = "REFSENSE_IPC_BENCH_ROLE";
const SAMPLES: usize = 600;
const PERIOD: Duration = Duration::from_millis(4);
const YUYV_BYTES: usize = 640 * 480 * 2;
const AUDIO_BYTES: usize = 4 * AUDIO_MAX_FRAMES * 4;

#[derive(Clone, Copy)]
enum Payload {
    Audio,
    Frame,
}

impl Payload {
    fn name(self) -> &'static str {
        match self {
            Payload::Audio => "audio chunk (4 ch x 1024 f32, 16 KiB)",
            Payload::Frame => "YUYV frame 640x480 (614,400 B)",
        }
    }
    fn bytes(self) -> usize {
        match self {
            Payload::Audio => AUDIO_BYTES,
            Payload::Frame => YUYV_BYTES,
        }
    }
    fn tag(self) -> &'static str {
        match self {
            Payload::Audio => "audio",
            Payload::Frame => "frame",
        }
    }
}

fn percentile(v: &mut [u64], p: f64) -> f64 {
    v.sort_unstable();
    v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3
}

fn publish_iox<T: Topic>(fill: impl Fn(&mut T, u8)) {
    let transport = Transport::new("bench-pub").unwrap();
    let mut publisher = transport.publisher::<T>().unwrap();
    std::thread::sleep(Duration::from_millis(500)); // let the subscriber connect
    for i in 0..SAMPLES + 20 {
        publisher
            .publish(
                Header::default(),
                Stage::CameraCapture,
                monotonic_ns(),
                |p| fill(p, i as u8),
            )
            .unwrap();
        std::thread::sleep(PERIOD);
    }
}

fn child_main(role: &str) {
    match role {
        "iox-audio" => publish_iox::<AudioChunk>(|c, v| {
            c.frames = AUDIO_MAX_FRAMES as u32;
            c.channels = 4;
            c.samples[..4 * AUDIO_MAX_FRAMES].fill(f32::from(v));
        }),
        "iox-frame" => publish_iox::<CameraFrame>(|f, v| {
            f.width = 640;
            f.height = 480;
            f.format = PixelFormat::Yuyv as u32;
            f.stride = 1280;
            f.bytes_used = YUYV_BYTES as u32;
            f.data[..YUYV_BYTES].fill(v);
        }),
        r if r.starts_with("uds-") => {
            let (size, path) = r[4..].split_once(':').unwrap();
            let size: usize = size.parse().unwrap();
            let mut s = UnixStream::connect(path).unwrap();
            let mut buf = vec![0u8; size + 8];
            for i in 0..SAMPLES + 20 {
                buf[8..].fill(i as u8);
                let t0 = monotonic_ns();
                buf[..8].copy_from_slice(&t0.to_le_bytes());
                s.write_all(&buf).unwrap();
                std::thread::sleep(PERIOD);
            }
        }
        _ => panic!("unknown role {role}"),
    }
}

fn spawn(role: &str) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .env(ROLE, role)
        .spawn()
        .unwrap()
}

fn measure_iox<T: Topic>(payload: Payload) -> Vec<u64> {
    let transport = Transport::new("bench-sub").unwrap();
    let sub = transport.subscriber::<T>().unwrap();
    let mut child = spawn(&format!("iox-{}", payload.tag()));
    let mut lat = Vec::new();
    let mut seen = 0;
    Waiter::new()
        .unwrap()
        .run(
            &[&sub],
            Some(Duration::from_secs(5)),
            || -> Result<_, refsense_transport::TransportError> {
                while let Some(s) = sub.receive() {
                    let now = monotonic_ns();
                    seen += 1;
                    if seen > 20 {
                        lat.push(now - s.header().stages()[0].published_ns);
                    }
                }
                Ok(if lat.len() >= SAMPLES {
                    core::ops::ControlFlow::Break(())
                } else {
                    core::ops::ControlFlow::Continue(())
                })
            },
        )
        .unwrap();
    child.wait().unwrap();
    lat
}

fn measure_uds(payload: Payload) -> Vec<u64> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hop.sock");
    let listener = UnixListener::bind(&path).unwrap();
    let mut child = spawn(&format!("uds-{}:{}", payload.bytes(), path.display()));
    let (mut s, _) = listener.accept().unwrap();
    let mut buf = vec![0u8; payload.bytes() + 8];
    let mut lat = Vec::new();
    for i in 0..SAMPLES + 20 {
        s.read_exact(&mut buf).unwrap();
        let now = monotonic_ns();
        if i >= 20 {
            lat.push(now - u64::from_le_bytes(buf[..8].try_into().unwrap()));
        }
    }
    child.wait().unwrap();
    lat
}

fn main() {
    if let Ok(role) = std::env::var(ROLE) {
        child_main(&role);
        return;
    }
    if std::env::args().any(|a| a == "--list") {
        return; // `cargo bench -- --list` / nextest probing
    }
    // SAFETY: set before any thread starts; the children inherit the isolated prefix.
    unsafe {
        std::env::set_var(
            refsense_transport::PREFIX_ENV,
            format!("rsbench{}_", std::process::id()),
        )
    };
    println!(
        "one-way latency, publisher and subscriber in separate processes, {SAMPLES} samples every {PERIOD:?}"
    );
    println!(
        "{:<40} {:>14} {:>14} {:>14} {:>14} {:>9}",
        "payload", "iox2 p50 us", "iox2 p99 us", "uds p50 us", "uds p99 us", "uds/iox2"
    );
    for payload in [Payload::Audio, Payload::Frame] {
        let mut iox = match payload {
            Payload::Audio => measure_iox::<AudioChunk>(payload),
            Payload::Frame => measure_iox::<CameraFrame>(payload),
        };
        let mut uds = measure_uds(payload);
        let (i50, i99) = (percentile(&mut iox, 0.5), percentile(&mut iox, 0.99));
        let (u50, u99) = (percentile(&mut uds, 0.5), percentile(&mut uds, 0.99));
        println!(
            "{:<40} {i50:>14.1} {i99:>14.1} {u50:>14.1} {u99:>14.1} {:>8.2}x",
            payload.name(),
            u50 / i50
        );
    }
}
