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
pub mod schedule;
pub mod service;
pub mod temporal;

use std::path::PathBuf;

/// A shipped model (`MOVENET_MODEL`, `GESTURE_MODEL`), found at run time
/// (`refsense_models::find`: `$REFSENSE_MODELS`, `./models`, or beside the executable's
/// install or target directory); the error names every place searched.
pub fn default_model(in_checkout: &str) -> anyhow::Result<PathBuf> {
    let relative = in_checkout.strip_prefix("models/").unwrap_or(in_checkout);
    Ok(refsense_models::find(relative)?)
}

/// The shipped models' paths in a checkout (tests join them to the repository root).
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
