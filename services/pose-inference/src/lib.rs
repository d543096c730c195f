//! Camera frames -> referee region -> MoveNet keypoints -> joint-angle features -> gesture MLP
//! -> the 4-frame rule -> gesture events. Plain structs, so the offline `detect` command, the
//! tests and the benchmark run the same code as the service.

pub mod classifier;
pub mod features;
pub mod frame;
pub mod kernels;
pub mod movenet;
pub mod onnx;
pub mod pipeline;
pub mod plot;
pub mod service;
pub mod temporal;

use std::path::PathBuf;

/// Default model locations: relative to the working directory (the repository root, as the
/// demo runs), else the source tree this binary was built from.
pub fn default_model(relative: &str) -> PathBuf {
    let here = PathBuf::from(relative);
    if here.is_file() {
        return here;
    }
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(relative)
}

pub const MOVENET_MODEL: &str = "models/movenet/movenet-singlepose-lightning-v4.onnx";
pub const GESTURE_MODEL: &str = "models/gesture/gesture-mlp.onnx";

/// Loads an image file (PNG or JPEG) as RGB8, with the file name in every error.
pub fn load_image(path: &std::path::Path) -> anyhow::Result<image::RgbImage> {
    use anyhow::Context as _;
    let reader = image::ImageReader::open(path)
        .with_context(|| format!("{}: cannot open", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let img = reader
        .decode()
        .with_context(|| format!("{}: not a readable PNG/JPEG image", path.display()))?;
    Ok(img.to_rgb8())
}
