//! The 20 gesture features of `models/gesture/FEATURES.md` (v1), transcribed from
//! `models/gesture/features.py`: computed in f64, returned as f32.

use core::f64::consts::PI;

/// COCO-17 indices (MoveNet order).
pub const NOSE: usize = 0;
pub const LEYE: usize = 1;
pub const REYE: usize = 2;
pub const LEAR: usize = 3;
pub const REAR: usize = 4;
pub const LSHO: usize = 5;
pub const RSHO: usize = 6;
pub const LELB: usize = 7;
pub const RELB: usize = 8;
pub const LWRI: usize = 9;
pub const RWRI: usize = 10;
pub const LHIP: usize = 11;
pub const RHIP: usize = 12;

pub const N_FEATURES: usize = 20;
/// A joint is present iff its values are finite and its score is at least this.
pub const SCORE_MIN: f64 = 0.25;
/// Torso length fallback = 1.7 x shoulder width when no hip is present.
pub const SHOULDER_TO_TORSO: f64 = 1.7;
/// A torso length at or below this counts as "no scale".
pub const MIN_SCALE: f64 = 1e-6;

/// One skeleton: `(x, y, score)` per COCO-17 joint, x right, y down, isotropic units.
pub type Keypoints = [[f32; 3]; 17];

/// The feature vector and the quantities the `ready` guard needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Features {
    pub values: [f32; N_FEATURES],
    /// Torso length `L` (0 if none).
    pub scale: f64,
    pub has_head: bool,
}

impl Features {
    /// The model author's guard: `ready` needs both wrists, a head point and a usable torso
    /// scale (a skeleton without that geometry carries no evidence of raised hands).
    pub fn ready_evidence(&self) -> bool {
        self.values[16] == 1.0 && self.values[17] == 1.0 && self.has_head && self.scale > MIN_SCALE
    }
}

/// Wraps a difference of two atan2 values into (-pi, pi].
pub fn wrap_pi(t: f64) -> f64 {
    if t > PI {
        t - 2.0 * PI
    } else if t <= -PI {
        t + 2.0 * PI
    } else {
        t
    }
}

/// theta = atan2(C - B) - atan2(A - B), wrapped to (-pi, pi], over pi -> (-1, 1].
pub fn joint_angle(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let t = (c[1] - b[1]).atan2(c[0] - b[0]) - (a[1] - b[1]).atan2(a[0] - b[0]);
    wrap_pi(t) / PI
}

fn mean(points: &[[f64; 2]]) -> [f64; 2] {
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
    [sx / n, sy / n]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// `present(j) = isfinite(x, y, score) && score >= 0.25`.
pub fn present(kp: &Keypoints, j: usize) -> bool {
    kp[j].iter().all(|v| v.is_finite()) && f64::from(kp[j][2]) >= SCORE_MIN
}

pub fn compute(kp: &Keypoints) -> Features {
    let p: [bool; 17] = core::array::from_fn(|j| present(kp, j));
    let xy: [[f64; 2]; 17] = core::array::from_fn(|j| [f64::from(kp[j][0]), f64::from(kp[j][1])]);
    let mut f = [0.0f64; N_FEATURES];

    // 0-3: the paper's joint angles.
    for (i, (a, b, c)) in [
        (LHIP, LSHO, LELB),
        (RHIP, RSHO, RELB),
        (LSHO, LELB, LWRI),
        (RSHO, RELB, RWRI),
    ]
    .into_iter()
    .enumerate()
    {
        if p[a] && p[b] && p[c] {
            f[i] = joint_angle(xy[a], xy[b], xy[c]);
        }
    }

    // Head point: nose, else the mean of the present eyes, else of the present ears.
    let head = if p[NOSE] {
        Some(xy[NOSE])
    } else {
        [[LEYE, REYE], [LEAR, REAR]].into_iter().find_map(|group| {
            let pts: Vec<[f64; 2]> = group.iter().filter(|&&j| p[j]).map(|&j| xy[j]).collect();
            (!pts.is_empty()).then(|| mean(&pts))
        })
    };
    let hips: Vec<[f64; 2]> = [LHIP, RHIP]
        .iter()
        .filter(|&&j| p[j])
        .map(|&j| xy[j])
        .collect();

    // Scale L: shoulder-mid to hip-mid; fallbacks per FEATURES.md.
    let mut scale = 0.0;
    if p[LSHO] && p[RSHO] {
        let smid = mean(&[xy[LSHO], xy[RSHO]]);
        scale = if hips.is_empty() {
            SHOULDER_TO_TORSO * dist(xy[LSHO], xy[RSHO])
        } else {
            dist(mean(&hips), smid)
        };
    } else if !hips.is_empty() && (p[LSHO] || p[RSHO]) {
        let s = if p[LSHO] { xy[LSHO] } else { xy[RSHO] };
        scale = dist(mean(&hips), s);
    }

    if scale > MIN_SCALE {
        for (k, (sho, elb, wri)) in [(LSHO, LELB, LWRI), (RSHO, RELB, RWRI)]
            .into_iter()
            .enumerate()
        {
            if p[sho] && p[wri] {
                f[4 + k] = (xy[sho][1] - xy[wri][1]) / scale;
                f[8 + k] = (xy[wri][0] - xy[sho][0]) / scale;
            }
            if let Some(h) = head
                && p[wri]
            {
                f[6 + k] = (h[1] - xy[wri][1]) / scale;
            }
            if p[sho] && p[elb] {
                f[10 + k] = (xy[sho][1] - xy[elb][1]) / scale;
            }
        }
    }

    for (k, j) in [LSHO, RSHO, LELB, RELB, LWRI, RWRI].into_iter().enumerate() {
        f[12 + k] = if p[j] { 1.0 } else { 0.0 };
    }
    f[18] = if head.is_some() { 1.0 } else { 0.0 };
    f[19] = if hips.is_empty() { 0.0 } else { 1.0 };
    Features {
        values: f.map(|v| v as f32),
        scale,
        has_head: head.is_some(),
    }
}
