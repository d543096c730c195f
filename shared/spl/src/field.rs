//! Is a whistle ours? Field geometry and the test of a whistle's bearing and distance against
//! the robot's own field.
//!
//! Field frame (SPL): origin at the centre of the own field, x toward the opponent goal, y to
//! the left, angles counter-clockwise from +x. The referee stands on the field or on its
//! border strip, so a whistle of our game comes from inside the carpet rectangle
//! (`length + 2 border` x `width + 2 border`), give or take [`WhistleGate::margin_m`].
//!
//! Three tests, the strongest that the evidence allows:
//! 1. **The team's sightings** ([`TeamModel`]): two or more robots' positions, bearings and
//!    distance estimates make a posterior over where the whistle was, in a square around our
//!    field. A bearing is right with some chance, each of the direction finder's two next-best
//!    directions (rivals: a reflection often wins) with a smaller one, and anything otherwise
//!    (reverberation turns far bearings nearly random); the distance estimates share one unknown factor, the
//!    whistle's loudness, so their *ratios* say where it was even when the referee blows
//!    softly or hard. A far whistle's bearings are less often right
//!    ([`TeamModel::bearing_range_m`]), so bearings that meet nowhere say "far". When less than
//!    [`TeamModel::min_ours`] of the posterior lies on our carpet (grown by the margin), the
//!    whistle is another field's; below [`TeamModel::sure_ours`] the team is unsure and waits
//!    for more robots' sightings, up to [`TeamModel::hold_s`] ([`WhistleGate::call_team`]).
//! 2. **Bearing and distance**: one robot's confident ray leaves the carpet after `t_out`
//!    metres; a whistle estimated to be farther than that (allowing for the estimate's error,
//!    [`WhistleGate::distance_tolerance`]) is beyond the edge of our field. A ray that never
//!    touches the carpet (a robot outside it, looking away) is not ours either.
//! 3. **Distance alone** (no pose, or no direction): farther than
//!    [`WhistleGate::max_distance_m`] (default: the carpet's diagonal) is not ours.
//!
//! Without any of that evidence a whistle is accepted, as before.

/// Wraps an angle to (-pi, pi].
pub fn wrap_pi(a: f32) -> f32 {
    let tau = 2.0 * core::f32::consts::PI;
    let mut r = a % tau;
    if r > core::f32::consts::PI {
        r -= tau;
    } else if r <= -core::f32::consts::PI {
        r += tau;
    }
    r
}

/// `a − b` wrapped to (-pi, pi].
pub fn angle_diff(a: f32, b: f32) -> f32 {
    wrap_pi(a - b)
}

/// The carpet a game is played on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Field {
    /// Goal line to goal line, m.
    pub length_m: f32,
    /// Side line to side line, m.
    pub width_m: f32,
    /// Carpet beyond the lines, m.
    pub border_m: f32,
}

impl Field {
    /// SPL 2025: 9 m x 6 m inside the lines, 0.7 m border strip.
    pub const SPL_2025: Field = Field {
        length_m: 9.0,
        width_m: 6.0,
        border_m: 0.7,
    };

    /// Half extents of the carpet grown by `margin`.
    fn half(&self, margin: f32) -> (f32, f32) {
        (
            self.length_m / 2.0 + self.border_m + margin,
            self.width_m / 2.0 + self.border_m + margin,
        )
    }

    /// Whether (x, y) is on the carpet grown by `margin`.
    pub fn contains(&self, x: f32, y: f32, margin: f32) -> bool {
        let (hx, hy) = self.half(margin);
        x.abs() <= hx && y.abs() <= hy
    }

    /// The carpet's diagonal: no whistle of our game is farther from a robot on it.
    pub fn diagonal_m(&self) -> f32 {
        let (hx, hy) = self.half(0.0);
        2.0 * hx.hypot(hy)
    }

    /// Where the ray from (x, y) along `bearing` is on the carpet grown by `margin`: the
    /// interval `[t_in, t_out]` of distances along it, or `None` if it misses.
    pub fn ray_interval(&self, x: f32, y: f32, bearing: f32, margin: f32) -> Option<(f32, f32)> {
        let (hx, hy) = self.half(margin);
        let (dx, dy) = (bearing.cos(), bearing.sin());
        let (mut lo, mut hi) = (0.0f32, f32::INFINITY);
        for (p, d, h) in [(x, dx, hx), (y, dy, hy)] {
            if d.abs() < 1e-9 {
                if p.abs() > h {
                    return None;
                }
                continue;
            }
            let (a, b) = ((-h - p) / d, (h - p) / d);
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        }
        (lo <= hi).then_some((lo, hi))
    }
}

/// One robot's view of a whistle, in the field frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    pub x_m: f32,
    pub y_m: f32,
    /// Field bearing to the whistle (robot heading + head yaw + azimuth).
    pub bearing_rad: f32,
    /// Estimated distance, when known.
    pub distance_m: Option<f32>,
    /// How sure the direction finder is of the bearing, 0..=1. A lone robot's test uses a
    /// bearing only from [`WhistleGate::min_direction_confidence`] on; the team test weighs
    /// every bearing by [`TeamModel`]'s odds instead.
    pub direction_confidence: f32,
    /// Field bearings of the direction finder's next-best directions, strongest first
    /// (`None`: no such rival). In a reverberant hall the best direction is often a
    /// reflection and the whistle is at one of these: the team test gives each its own
    /// chance ([`TeamModel::rival_right`]); a lone robot's test ignores them.
    pub rivals: [Option<f32>; 2],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WhistleVerdict {
    /// Nothing says it is not ours.
    Ours,
    /// The evidence puts it off our field; the text says which evidence.
    NotOurs(&'static str),
}

/// The rules of the module doc, with their tolerances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhistleGate {
    pub field: Field,
    /// How far beyond the carpet the referee may stand, m.
    pub margin_m: f32,
    /// Distance alone: farther than this is not ours.
    pub max_distance_m: f32,
    /// A distance estimate may be this many times the true distance: a whistle is beyond a
    /// limit only when `estimate / tolerance` is.
    pub distance_tolerance: f32,
    /// A lone robot's test does not use a direction less confident than this as a bearing
    /// (the distance still is).
    pub min_direction_confidence: f32,
    /// The team test.
    pub team: TeamModel,
}

/// What the team test assumes about the robots' sightings of one whistle, and how sure it
/// must be that the whistle was on our field.
///
/// The defaults were chosen on the fit half of the simulated hall's 7-robot scenes
/// (`models/whistle/hall/README.md`, "The team's posterior"; `rival_right` and `bearing_kappa`
/// 200 in "Rival directions in the team message"; `min_ours`, `sure_ours`, `hold_s` and
/// `bearing_range_m` in "An unsure team waits": each time the most rejection at the most own
/// whistles acted on); nothing was chosen on the test half.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeamModel {
    /// Chance that a robot's bearing points at the whistle; otherwise it points anywhere.
    pub bearing_right: f32,
    /// Concentration (von Mises kappa) of a right bearing about the true one: 100 is a
    /// spread of about 6 degrees, 200 of 4.
    pub bearing_kappa: f32,
    /// Spread of one robot's ln(distance estimate / true distance) about the factor the
    /// team's estimates share.
    pub distance_sigma: f32,
    /// Spread of that shared factor's logarithm: how much louder or softer than usual the
    /// referee blew.
    pub loudness_sigma: f32,
    /// Half side of the square, centred on our field, a whistle may come from, m.
    pub extent_m: f32,
    /// Grid step of the posterior, m.
    pub step_m: f32,
    /// The whistle is ours when at least this share of the posterior lies on our carpet.
    pub min_ours: f32,
    /// Chance that the whistle is at a sighting's first / second rival direction instead
    /// (von Mises about it, the same `bearing_kappa`). A sighting without that rival gives
    /// its chance to "anywhere". `bearing_right` plus these is at most 1.
    pub rival_right: [f32; 2],
    /// How the chances fall with distance: a whistle r metres from the robot is in one of its
    /// directions with the chances above times `range / (range + r)` (a far whistle reaches the
    /// microphones mostly as reverberation). Infinite: they do not fall.
    pub bearing_range_m: f32,
    /// The team acts on the first two robots' agreement at once only when at least this
    /// share of the posterior lies on our carpet; between [`TeamModel::min_ours`] and this it
    /// waits up to [`TeamModel::hold_s`] for more robots' sightings, each one a new look
    /// ([`WhistleGate::call_team`]). Equal to `min_ours`: no waiting.
    pub sure_ours: f32,
    /// How long after the whistle's start (the agreement's earliest detection) an unsure
    /// team waits for more sightings before it acts on what it has, s.
    pub hold_s: f32,
}

impl Default for TeamModel {
    fn default() -> TeamModel {
        TeamModel {
            bearing_right: 0.6,
            bearing_kappa: 200.0,
            distance_sigma: 0.3,
            loudness_sigma: 0.4,
            extent_m: 25.0,
            step_m: 0.5,
            min_ours: 0.05,
            rival_right: [0.2, 0.1],
            bearing_range_m: 30.0,
            sure_ours: 0.1,
            hold_s: 0.3,
        }
    }
}

/// One sighting's bearing model: the chance that the whistle is in one of its directions,
/// and for each direction, (cos, sin, peak density).
type Lobes = (f64, Vec<(f64, f64, f64)>);

/// Closer than this to a robot, its bearing says nothing and its distance is this (m).
const NEAR_M: f32 = 0.3;

impl TeamModel {
    /// The share of the posterior over where the whistle was that lies on `field`'s carpet
    /// grown by `margin_m` (uniform prior over the square; robots' errors independent but
    /// for the shared loudness). Sightings with a non-finite position or bearing are left
    /// out, and so are non-finite distances. `None` for no usable sighting or a degenerate
    /// model.
    pub fn ours_probability(
        &self,
        field: &Field,
        margin_m: f32,
        sightings: &[Sighting],
    ) -> Option<f64> {
        let sightings: Vec<Sighting> = sightings
            .iter()
            .filter(|s| s.x_m.is_finite() && s.y_m.is_finite() && s.bearing_rad.is_finite())
            .map(|s| Sighting {
                distance_m: s.distance_m.filter(|d| d.is_finite() && *d > 0.0),
                ..*s
            })
            .collect();
        let n = (2.0 * self.extent_m / self.step_m).floor();
        if sightings.is_empty() || !(1.0..=4000.0).contains(&n) {
            return None;
        }
        let n = n as usize + 1;
        let q = f64::from(self.bearing_right.clamp(0.0, 1.0));
        let q_rival = self
            .rival_right
            .map(|r| f64::from(r.clamp(0.0, 1.0)).min(1.0 - q));
        let q_rival = [q_rival[0], q_rival[1].min(1.0 - q - q_rival[0])];
        let kappa = f64::from(self.bearing_kappa.max(0.0));
        // The von Mises density's peak per unit chance (large-kappa form).
        let unit_peak = (kappa / core::f64::consts::TAU).sqrt();
        let var = f64::from(self.distance_sigma).powi(2).max(1e-6);
        let shared = f64::from(self.loudness_sigma).powi(2);
        let with_distance = sightings.iter().filter(|s| s.distance_m.is_some()).count() as f64;
        let shrink = shared / (var * (var + with_distance * shared));
        // Per sighting: the chance that its bearing is nowhere near, spread over the circle,
        // and (unit vector, peak) of each direction the whistle may be in.
        let unit = |b: f32| (f64::from(b.cos()), f64::from(b.sin()));
        let lobes: Vec<Lobes> = sightings
            .iter()
            .map(|s| {
                let mut dirs = vec![(unit(s.bearing_rad), q)];
                for (r, qr) in s.rivals.iter().zip(q_rival) {
                    if let Some(b) = r.filter(|b| b.is_finite()) {
                        dirs.push((unit(b), qr));
                    }
                }
                let lobe_total = dirs.iter().map(|d| d.1).sum::<f64>();
                let dirs = dirs
                    .into_iter()
                    .filter(|d| d.1 > 0.0)
                    .map(|((c, sn), w)| (c, sn, w * unit_peak))
                    .collect();
                (lobe_total, dirs)
            })
            .collect();
        // How a direction's chances fall with the whistle's distance r: range / (range + r).
        let range = f64::from(self.bearing_range_m);
        let near_share = |r: f64| {
            if range.is_finite() && range > 0.0 {
                range / (range + r)
            } else {
                1.0
            }
        };
        let (hx, hy) = field.half(margin_m);
        let mut log_post = Vec::with_capacity(n * n);
        let mut best = f64::NEG_INFINITY;
        for i in 0..n {
            let x = f64::from(-self.extent_m) + i as f64 * f64::from(self.step_m);
            for j in 0..n {
                let y = f64::from(-self.extent_m) + j as f64 * f64::from(self.step_m);
                let (mut l, mut su, mut suu) = (0.0f64, 0.0f64, 0.0f64);
                for (s, (lobe_total, dirs)) in sightings.iter().zip(&lobes) {
                    let (dx, dy) = (x - f64::from(s.x_m), y - f64::from(s.y_m));
                    let r = dx.hypot(dy);
                    let h = near_share(r);
                    let mut p = (1.0 - h * lobe_total).max(0.0) / core::f64::consts::TAU;
                    for &(c, sn, peak) in dirs {
                        let cos_off = if r < f64::from(NEAR_M) {
                            1.0
                        } else {
                            (dx * c + dy * sn) / r
                        };
                        p += h * peak * (kappa * (cos_off - 1.0)).exp();
                    }
                    l += p.ln();
                    if let Some(d) = s.distance_m {
                        let u = f64::from(d).ln() - r.max(f64::from(NEAR_M)).ln();
                        su += u;
                        suu += u * u;
                    }
                }
                l -= 0.5 * (suu / var - shrink * su * su);
                best = best.max(l);
                log_post.push((l, x.abs() <= f64::from(hx) && y.abs() <= f64::from(hy)));
            }
        }
        if !best.is_finite() {
            return None;
        }
        let (mut on, mut all) = (0.0f64, 0.0f64);
        for (l, inside) in log_post {
            let w = (l - best).exp();
            all += w;
            if inside {
                on += w;
            }
        }
        Some(on / all)
    }
}

impl WhistleGate {
    pub fn new(field: Field) -> WhistleGate {
        WhistleGate {
            field,
            margin_m: 0.5,
            max_distance_m: field.diagonal_m(),
            distance_tolerance: 1.5,
            // Chosen on the simulated hall's fit half (models/whistle/hall/README.md): below
            // 0.5 a lone robot's wrong bearings drop our own whistles (98.8 % kept at 0.5, 91 %
            // at 0.2).
            min_direction_confidence: 0.5,
            team: TeamModel::default(),
        }
    }

    /// A robot's sighting from its field pose (`heading_rad` = body heading + head yaw), a
    /// whistle's head-frame azimuth and its rivals' (the next-best directions, strongest
    /// first; the first two count); `None` when there is no azimuth. A NaN confidence is 0, a
    /// non-finite rival none.
    pub fn sighting(
        &self,
        (x_m, y_m, heading_rad): (f32, f32, f32),
        azimuth_rad: Option<f32>,
        rival_azimuths: impl IntoIterator<Item = f32>,
        direction_confidence: f32,
        distance_m: Option<f32>,
    ) -> Option<Sighting> {
        let azimuth = azimuth_rad.filter(|a| a.is_finite())?;
        let mut rivals = [None; 2];
        for (slot, a) in rivals.iter_mut().zip(rival_azimuths) {
            *slot = a.is_finite().then(|| wrap_pi(heading_rad + a));
        }
        Some(Sighting {
            x_m,
            y_m,
            bearing_rad: wrap_pi(heading_rad + azimuth),
            rivals,
            distance_m,
            direction_confidence: if direction_confidence.is_nan() {
                0.0
            } else {
                direction_confidence.clamp(0.0, 1.0)
            },
        })
    }

    /// Whether a lone robot's test may use the sighting's bearing.
    pub fn confident(&self, s: &Sighting) -> bool {
        s.direction_confidence >= self.min_direction_confidence
    }

    /// One robot's evidence: its sighting if it knows its pose and the bearing is confident
    /// enough, else only the distance.
    pub fn check(&self, sighting: Option<&Sighting>, distance_m: Option<f32>) -> WhistleVerdict {
        let tolerance = self.distance_tolerance.max(1.0);
        if let Some(s) = sighting.filter(|s| self.confident(s)) {
            let Some((t_in, t_out)) =
                self.field
                    .ray_interval(s.x_m, s.y_m, s.bearing_rad, self.margin_m)
            else {
                return WhistleVerdict::NotOurs("its bearing misses our field");
            };
            return match s.distance_m {
                Some(d) if d / tolerance > t_out || d * tolerance < t_in => {
                    WhistleVerdict::NotOurs("its distance along its bearing is off our field")
                }
                _ => WhistleVerdict::Ours,
            };
        }
        match distance_m {
            Some(d) if d / tolerance > self.max_distance_m => {
                WhistleVerdict::NotOurs("it is farther than our field reaches")
            }
            _ => WhistleVerdict::Ours,
        }
    }

    /// The team's evidence: not ours when less than [`TeamModel::min_ours`] of the
    /// posterior over where the whistle was lies on our carpet (grown by the margin). Fewer
    /// than two sightings are no team evidence (each robot's own [`WhistleGate::check`] has
    /// judged its sighting already): ours.
    pub fn check_team(&self, sightings: &[Sighting]) -> WhistleVerdict {
        self.call_team(sightings, true)
            .unwrap_or(WhistleVerdict::Ours)
    }

    /// The team's call on the sightings it holds so far: not ours below
    /// [`TeamModel::min_ours`], ours from [`TeamModel::sure_ours`] on, and in between ours
    /// only once the hold is over (`hold_over`); `None`: wait for more sightings. Fewer than
    /// two sightings, or no posterior, are no team evidence: ours.
    pub fn call_team(&self, sightings: &[Sighting], hold_over: bool) -> Option<WhistleVerdict> {
        if sightings.len() < 2 {
            return Some(WhistleVerdict::Ours);
        }
        match self.ours_probability(sightings) {
            Some(p) if p < f64::from(self.team.min_ours) => Some(WhistleVerdict::NotOurs(
                "the team's sightings put it off our field",
            )),
            Some(p) if !hold_over && p < f64::from(self.team.sure_ours) => None,
            _ => Some(WhistleVerdict::Ours),
        }
    }

    /// [`TeamModel::ours_probability`] with this gate's field and margin.
    pub fn ours_probability(&self, sightings: &[Sighting]) -> Option<f64> {
        self.team
            .ours_probability(&self.field, self.margin_m, sightings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::FRAC_PI_2;

    fn gate() -> WhistleGate {
        WhistleGate::new(Field::SPL_2025)
    }

    #[test]
    fn ray_leaves_the_carpet_where_the_geometry_says() {
        let f = Field::SPL_2025;
        // From the centre toward +y: the carpet ends at 3 + 0.7 m.
        let (t_in, t_out) = f.ray_interval(0.0, 0.0, FRAC_PI_2, 0.0).unwrap();
        assert_eq!(t_in, 0.0);
        assert!((t_out - 3.7).abs() < 1e-5);
        // From outside (y = 10) looking away: misses; looking back: enters at 6.3 m.
        assert!(f.ray_interval(0.0, 10.0, FRAC_PI_2, 0.0).is_none());
        let (t_in, t_out) = f.ray_interval(0.0, 10.0, -FRAC_PI_2, 0.0).unwrap();
        assert!((t_in - 6.3).abs() < 1e-5 && (t_out - 13.7).abs() < 1e-5);
        assert!((f.diagonal_m() - 10.4f32.hypot(7.4)).abs() < 1e-5);
    }

    #[test]
    fn a_whistle_beyond_the_side_line_is_not_ours_one_inside_is() {
        let g = gate();
        let robot = |d: Option<f32>| Sighting {
            x_m: 1.0,
            y_m: 2.0,
            bearing_rad: FRAC_PI_2,
            distance_m: d,
            direction_confidence: 0.8,
            rivals: [None; 2],
        };
        // The carpet (plus margin) ends 2.2 m away along +y.
        assert_eq!(g.check(Some(&robot(Some(2.0))), None), WhistleVerdict::Ours);
        assert!(matches!(
            g.check(Some(&robot(Some(6.0))), None),
            WhistleVerdict::NotOurs(_)
        ));
        // 3 m is within the tolerance (3 / 1.5 = 2 m < 2.2 m): kept.
        assert_eq!(g.check(Some(&robot(Some(3.0))), None), WhistleVerdict::Ours);
        // No distance: one bearing from inside the field always touches it.
        assert_eq!(g.check(Some(&robot(None)), None), WhistleVerdict::Ours);
        // A bearing below the confidence floor is not used: only the distance counts.
        let mut unsure = robot(Some(6.0));
        unsure.direction_confidence = 0.2;
        assert_eq!(g.check(Some(&unsure), Some(6.0)), WhistleVerdict::Ours);
        assert!(matches!(
            g.check(Some(&unsure), Some(30.0)),
            WhistleVerdict::NotOurs(_)
        ));
    }

    #[test]
    fn distance_alone_rejects_only_beyond_the_diagonal() {
        let g = gate();
        assert_eq!(g.check(None, Some(12.0)), WhistleVerdict::Ours);
        assert!(matches!(
            g.check(None, Some(30.0)),
            WhistleVerdict::NotOurs(_)
        ));
        assert_eq!(g.check(None, None), WhistleVerdict::Ours);
    }

    /// A robot at (x, y) that hears a whistle at (tx, ty) from the right direction,
    /// `distance_scale` times as far as it is (None: no distance), with confidence 0.1 (below
    /// the lone robot's floor).
    fn sees(x: f32, y: f32, (tx, ty): (f32, f32), distance_scale: Option<f32>) -> Sighting {
        Sighting {
            x_m: x,
            y_m: y,
            bearing_rad: (ty - y).atan2(tx - x),
            distance_m: distance_scale.map(|k| k * (tx - x).hypot(ty - y)),
            direction_confidence: 0.1,
            rivals: [None; 2],
        }
    }

    /// The gate with a fixed team model: these tests are about the mechanism, not about the
    /// tuned defaults (the policies in team-comms run those).
    fn team_gate() -> WhistleGate {
        let mut g = gate();
        g.team = TeamModel {
            bearing_right: 0.6,
            bearing_kappa: 100.0,
            distance_sigma: 0.3,
            loudness_sigma: 0.4,
            extent_m: 25.0,
            step_m: 0.5,
            min_ours: 0.01,
            rival_right: [0.0, 0.0],
            bearing_range_m: f32::INFINITY,
            sure_ours: 0.01,
            hold_s: 0.0,
        };
        g
    }

    #[test]
    fn a_rival_direction_can_carry_the_whistle_off_our_field_a_reflection_cannot_keep_it() {
        let with_rivals = {
            let mut g = team_gate();
            g.team.rival_right = [0.2, 0.1];
            g
        };
        let bearing = |(x, y): (f32, f32), (tx, ty): (f32, f32)| (ty - y).atan2(tx - x);
        // Robot A hears the next field's whistle right (no rival); B and C hear its reflection
        // best, and their best bearings meet on our field (off A's ray); the whistle is their
        // first rival.
        let (next, echo) = ((11.9, 1.0), (0.0, -2.5));
        let robots = [(2.0, 2.5), (-3.0, 1.0), (-1.0, -2.5)];
        let scene = |truth: (f32, f32), best: [(f32, f32); 3], rival: [Option<(f32, f32)>; 3]| {
            let mut s = robots.map(|p| sees(p.0, p.1, truth, None));
            for k in 0..3 {
                s[k].bearing_rad = bearing(robots[k], best[k]);
                s[k].rivals[0] = rival[k].map(|r| bearing(robots[k], r));
            }
            s
        };
        let s = scene(next, [next, echo, echo], [None, Some(next), Some(next)]);
        assert_eq!(team_gate().check_team(&s), WhistleVerdict::Ours);
        assert!(
            matches!(with_rivals.check_team(&s), WhistleVerdict::NotOurs(_)),
            "{:?}",
            with_rivals.ours_probability(&s)
        );
        // 0.4 % on our carpet with the rivals, 3.3 % without (min_ours 1 %).
        assert!(with_rivals.ours_probability(&s).unwrap() < 0.005);
        // Our referee on the side line: every best bearing right, the rivals on the next
        // field. The rivals do not take it away (26 % on our carpet).
        let side = (1.0, 3.5);
        let s = scene(side, [side; 3], [Some(next); 3]);
        assert_eq!(with_rivals.check_team(&s), WhistleVerdict::Ours);
        assert!(with_rivals.ours_probability(&s).unwrap() > 0.2);
        // Without a rival, its chance is "anywhere": the same as the model without rivals
        // but for bearing_right's share.
        let plain = robots.map(|p| sees(p.0, p.1, next, None));
        let (a, b) = (
            team_gate().ours_probability(&plain).unwrap(),
            with_rivals.ours_probability(&plain).unwrap(),
        );
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }

    #[test]
    fn the_team_places_the_whistle_where_its_sightings_meet() {
        let g = team_gate();
        let team = |target: (f32, f32), k: Option<f32>| {
            [(-2.0, 0.0), (3.0, -1.0), (-3.5, 2.5), (1.0, 2.0)].map(|(x, y)| sees(x, y, target, k))
        };
        // The next field over (11.9 m along x), and a whistle on its near penalty area.
        let (next, near_next) = ((11.9, 1.0), (9.0, -1.5));
        // Distances as they are (1), half (a referee blowing hard), twice, or none.
        for k in [None, Some(1.0), Some(0.5), Some(2.0)] {
            // Estimates at half the distance put the whistle near the next field's line
            // within reach of our carpet: too close to call, and the test keeps it.
            let targets: &[(f32, f32)] = if k == Some(0.5) {
                &[next]
            } else {
                &[next, near_next]
            };
            for &target in targets {
                let s = team(target, k);
                // Each bearing alone crosses our carpet, so a lone robot keeps it...
                assert_eq!(g.check(Some(&s[0]), None), WhistleVerdict::Ours);
                // ...but together they meet off it, however loud the referee blew.
                assert!(
                    matches!(g.check_team(&s), WhistleVerdict::NotOurs(_)),
                    "{target:?} {k:?}: {:?}",
                    g.ours_probability(&s)
                );
            }
            // Our referee on the side line, and in a corner of the border strip.
            for target in [(1.0, 3.5), (-5.0, -3.5)] {
                let s = team(target, k);
                assert_eq!(g.check_team(&s), WhistleVerdict::Ours, "{target:?} {k:?}");
            }
        }
        // One sighting is no team evidence.
        assert_eq!(g.check_team(&team(next, None)[..1]), WhistleVerdict::Ours);
    }

    #[test]
    fn one_wrong_bearing_does_not_move_the_whistle_off_our_field() {
        let g = team_gate();
        let target = (2.0, -3.0);
        let mut s = [(-2.0, 0.0), (3.0, 1.0), (-3.5, 2.5), (4.0, -1.0)]
            .map(|(x, y)| sees(x, y, target, Some(1.2)));
        // Reverberation: one robot's bearing points 120 degrees away (toward the next field).
        s[1].bearing_rad += 120f32.to_radians();
        assert_eq!(g.check_team(&s), WhistleVerdict::Ours);
        // A bearing 8 degrees off is a right bearing.
        s[1].bearing_rad -= 112f32.to_radians();
        assert!(g.ours_probability(&s).unwrap() > 0.5);
    }

    #[test]
    fn distance_ratios_place_a_whistle_that_bearings_cannot() {
        // Bearings never right: only the distances speak. Robots at both ends of our field
        // hear the whistle 2.5 m from one of them and 6 m from the other (x 2 for a loud
        // referee): between them, on our field.
        let mut g = team_gate();
        g.team.bearing_right = 0.0;
        let s = |d0: f32, d1: f32| {
            [(-4.0, 0.0, d0), (4.0, 0.0, d1)].map(|(x, y, d)| Sighting {
                x_m: x,
                y_m: y,
                bearing_rad: 0.0,
                distance_m: Some(d),
                direction_confidence: 0.0,
                rivals: [None; 2],
            })
        };
        assert!(g.ours_probability(&s(2.5, 6.0)).unwrap() > 0.3);
        // Every robot about as far from it, at any loudness: far away, most likely not
        // on our field.
        assert!(g.ours_probability(&s(9.0, 9.5)).unwrap() < g.team.min_ours as f64 * 4.0);
    }

    #[test]
    fn an_unsure_team_waits_for_more_sightings_until_its_hold_is_over() {
        let mut g = team_gate();
        g.team.sure_ours = 0.5;
        // Two unsure robots on the line toward the next field's whistle: their bearings barely
        // cross, and the posterior is between min_ours and sure_ours.
        let next = (11.9, 1.0);
        let pair = [sees(-4.0, 1.0, next, None), sees(-1.0, 0.8, next, None)];
        let p = g.ours_probability(&pair).unwrap();
        assert!((0.01..0.5).contains(&p), "{p}");
        assert_eq!(g.call_team(&pair, false), None);
        assert_eq!(g.call_team(&pair, true), Some(WhistleVerdict::Ours));
        assert_eq!(g.check_team(&pair), WhistleVerdict::Ours);
        // A third robot off the line places it: not ours, hold or not.
        let three = [pair[0], pair[1], sees(3.0, -3.0, next, None)];
        for over in [false, true] {
            assert!(matches!(
                g.call_team(&three, over),
                Some(WhistleVerdict::NotOurs(_))
            ));
        }
        // Sure from the start: ours at once. One sighting is no team evidence.
        let side = (1.0, 3.5);
        let sure = [
            sees(-2.0, 0.0, side, Some(1.0)),
            sees(3.0, -1.0, side, Some(1.0)),
        ];
        assert_eq!(g.call_team(&sure, false), Some(WhistleVerdict::Ours));
        assert_eq!(g.call_team(&pair[..1], false), Some(WhistleVerdict::Ours));
        // sure_ours = min_ours: never waits (the previous behaviour).
        g.team.sure_ours = g.team.min_ours;
        assert_eq!(g.call_team(&pair, false), Some(WhistleVerdict::Ours));
    }

    #[test]
    fn bearings_that_meet_nowhere_say_far_when_far_bearings_are_less_often_right() {
        let near = team_gate();
        let mut ranged = team_gate();
        ranged.team.bearing_range_m = 10.0;
        // Four robots on our field whose bearings point every which way: reverberation.
        let robots = [(-2.0, 0.0), (3.0, -1.0), (-3.5, 2.5), (1.0, 2.0)];
        let scattered: Vec<Sighting> = robots
            .iter()
            .zip([0.3f32, 2.2, -1.9, -0.6])
            .map(|(&(x, y), b)| Sighting {
                bearing_rad: b,
                ..sees(x, y, (0.0, 0.0), None)
            })
            .collect();
        let (p_near, p_ranged) = (
            near.ours_probability(&scattered).unwrap(),
            ranged.ours_probability(&scattered).unwrap(),
        );
        // Right bearings everywhere: such a whistle is about as likely anywhere in the
        // square, so our carpet keeps its share; with the fall-off it is more likely far.
        assert!(p_ranged < 0.5 * p_near, "{p_ranged} {p_near}");
        // Our referee on the side line, every bearing right: ours either way.
        let side = robots.map(|(x, y)| sees(x, y, (1.0, 3.5), None));
        assert!(ranged.ours_probability(&side).unwrap() > 0.5);
        // A range far beyond the square is the model without the fall-off.
        let mut huge = team_gate();
        huge.team.bearing_range_m = 1e9;
        let p_huge = huge.ours_probability(&scattered).unwrap();
        assert!((p_huge - p_near).abs() < 1e-6 * p_near, "{p_huge} {p_near}");
    }

    #[test]
    fn the_team_test_refuses_a_degenerate_grid() {
        let mut g = gate();
        g.team.step_m = 0.0;
        let s = [sees(0.0, 0.0, (1.0, 1.0), None); 2];
        assert_eq!(g.ours_probability(&s), None);
        assert_eq!(g.check_team(&s), WhistleVerdict::Ours);
        // A sighting with a NaN position or an infinite distance is left out, not poison.
        let g = team_gate();
        let next = [(-2.0, 0.0), (3.0, -1.0)].map(|(x, y)| sees(x, y, (11.9, 1.0), Some(1.0)));
        let mut bad = next[0];
        bad.x_m = f32::NAN;
        let mut far = next[1];
        far.distance_m = Some(f32::INFINITY);
        let p = g.ours_probability(&[next[0], next[1], bad]).unwrap();
        assert_eq!(p, g.ours_probability(&next).unwrap());
        assert!(g.ours_probability(&[next[0], far]).unwrap().is_finite());
    }
}
