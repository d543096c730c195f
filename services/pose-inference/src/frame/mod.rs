//! Frame geometry and pixels: the referee region ([`roi`]), the frame's pixels ([`pixels`]),
//! and the MoveNet letterbox with its inverse ([`letterbox`]).

mod letterbox;
mod pixels;
mod roi;

pub use letterbox::Letterbox;
pub use pixels::{FrameError, FrameView, rgb_to_yuv, rgb_to_yuyv, yuv_to_rgb};
pub use roi::{RegionSpec, Roi, RoiProvider};

/// MoveNet Lightning's square input side.
pub const INPUT_SIDE: usize = 192;
/// Bytes of one letterboxed RGB input.
pub const INPUT_BYTES: usize = INPUT_SIDE * INPUT_SIDE * 3;
