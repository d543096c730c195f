//! `pose-inference`: camera frames -> MoveNet keypoints -> gesture events. The models are in
//! `models/movenet/` and `models/gesture/`; the service itself is issue 4 and not built yet,
//! so this binary says so instead of pretending to run.

fn main() -> std::process::ExitCode {
    eprintln!(
        "pose-inference: not implemented yet (issue 4). The MoveNet and gesture models with \
         their reference outputs are in models/movenet and models/gesture."
    );
    std::process::ExitCode::from(2)
}
