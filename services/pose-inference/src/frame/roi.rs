//! The referee region (ROI): rectangles in frame pixels and who chooses them per frame.

/// A rectangle in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Roi {
    pub fn full(width: u32, height: u32) -> Roi {
        Roi {
            x: 0,
            y: 0,
            width,
            height,
        }
    }

    /// The source paper's fixed referee region: the centre quarter of the width, the lower half
    /// of the image (640x480 -> x 240, y 240, 160 x 240).
    pub fn paper(width: u32, height: u32) -> Roi {
        let w = (width / 4).max(1);
        Roi {
            x: (width - w.min(width)) / 2,
            y: height / 2,
            width: w.min(width),
            height: (height - height / 2).max(1),
        }
    }

    /// `X,Y,W,H` in pixels.
    pub fn parse(s: &str) -> Result<Roi, String> {
        let v: Vec<u32> = s
            .split(',')
            .map(|p| p.trim().parse::<u32>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("ROI {s:?}: expected X,Y,W,H in pixels ({e})"))?;
        match v[..] {
            [x, y, width, height] if width > 0 && height > 0 => Ok(Roi {
                x,
                y,
                width,
                height,
            }),
            _ => Err(format!(
                "ROI {s:?}: expected X,Y,W,H in pixels with W, H > 0"
            )),
        }
    }

    /// The part of this rectangle inside a `width` x `height` frame; `None` if nothing is.
    pub fn clamp(&self, width: u32, height: u32) -> Option<Roi> {
        let x1 = self.x.saturating_add(self.width).min(width);
        let y1 = self.y.saturating_add(self.height).min(height);
        (self.x < x1 && self.y < y1).then(|| Roi {
            x: self.x,
            y: self.y,
            width: x1 - self.x,
            height: y1 - self.y,
        })
    }

    pub fn as_f32(&self) -> [f32; 4] {
        [
            self.x as f32,
            self.y as f32,
            self.width as f32,
            self.height as f32,
        ]
    }
}

/// Chooses the referee region of each frame. The fixed regions are [`RegionSpec`]; a region
/// computed from the robot's pose (projecting the referee's known field position, behind the
/// touchline on the halfway line, through the camera matrix) is another implementation.
pub trait RoiProvider {
    /// The region for a `width` x `height` frame captured at `capture_ns`; must lie inside it.
    fn roi(&mut self, width: u32, height: u32, capture_ns: u64) -> Roi;
}

/// A fixed region: the whole frame, the paper's region, or a rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegionSpec {
    Full,
    Paper,
    Fixed(Roi),
}

impl core::str::FromStr for RegionSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<RegionSpec, String> {
        match s {
            "full" => Ok(RegionSpec::Full),
            "paper" => Ok(RegionSpec::Paper),
            _ => Roi::parse(s).map(RegionSpec::Fixed),
        }
    }
}

impl RoiProvider for RegionSpec {
    fn roi(&mut self, width: u32, height: u32, _capture_ns: u64) -> Roi {
        let full = Roi::full(width, height);
        match self {
            RegionSpec::Full => full,
            RegionSpec::Paper => Roi::paper(width, height),
            // A rectangle outside this frame falls back to the whole frame (logged by callers
            // that care); a partly outside one is cut to the frame.
            RegionSpec::Fixed(r) => r.clamp(width, height).unwrap_or(full),
        }
    }
}
