//! The Rust form of `examples/cpp/follow.cpp`, for frameworks written in Rust (HULKs-style):
//! waits on the client, prints every whistle, gesture and decision with its latency since
//! capture, and publishes a fixed pose 10 times a second.
//!
//! `cargo run -p refsense-client --example follow -- [X Y THETA]` beside a running pipeline
//! (`REFSENSE_IOX_PREFIX` as the pipeline's).

use std::time::{Duration, Instant};

use refsense_client::{Client, Gesture, RobotPose, WhistleEvent};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<f32> = std::env::args()
        .skip(1)
        .map(|a| a.parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("follow [X Y THETA]: {e}"))?;
    let pose = match args[..] {
        [] => None,
        [x_m, y_m, theta_rad] => Some(RobotPose {
            x_m,
            y_m,
            theta_rad,
            confidence: 0.9,
            ball_age_s: -1.0,
            ..RobotPose::default()
        }),
        _ => return Err("follow [X Y THETA]: give all three or none".into()),
    };
    let mut client = Client::connect("follow-rust")?;
    let ms = |ns: u64| ns as f64 / 1e6;
    let mut last_pose = Instant::now() - Duration::from_secs(1);
    loop {
        client.wait(Some(Duration::from_millis(100)))?;
        while let Some(w) = client.poll_whistle() {
            let kind = if w.value.kind == WhistleEvent::ONSET {
                "onset"
            } else {
                "whole"
            };
            println!(
                "whistle {kind} confidence {:.2}, {:.1} ms after capture",
                w.value.confidence,
                ms(w.latency_ns())
            );
        }
        while let Some(g) = client.poll_gesture() {
            let name = Gesture::from_code(g.value.gesture).map_or("?", Gesture::name);
            println!("gesture {name}, {:.1} ms after capture", ms(g.latency_ns()));
        }
        if let Some(d) = client.poll_decision() {
            println!(
                "act on {} (GameController: {}, from {}), {:.1} ms after capture",
                d.value.state_name(),
                d.value.gc_state_name(),
                d.value.source_name(),
                ms(d.latency_ns())
            );
        }
        if let Some(p) = &pose
            && last_pose.elapsed() >= Duration::from_millis(100)
        {
            client.publish_pose(p)?;
            last_pose = Instant::now();
        }
    }
}
