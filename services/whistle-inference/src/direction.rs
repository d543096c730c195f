//! Where a whistle comes from: its direction from the phase differences between the head
//! microphones (SRP-PHAT), and its distance from how coherent the wave front still is.
//!
//! # Direction
//! For every frame of a whistle and every pair (i, j) of healthy channels, the cross spectrum
//! `X_i · conj(X_j)` of the direction band is normalised to unit magnitude (PHAT: only the phase
//! is kept, so a loud bin does not outvote the others) and summed over the whistle's frames, on
//! the bins around the whistle's peak (within [`DirectionConfig::peak_halfwidth_bins`] of the
//! frame's strongest bin and no more than [`DirectionConfig::bin_floor_db`] below it). A plane
//! wave from the unit direction `u` delays channel i against channel j by
//! `τ_ij = (p_i − p_j)·u / c`, so the mean phase-aligned power
//!
//! `SRP(u) = mean over pairs and bins of Re(R_ij(f) · exp(−j 2π f τ_ij(u)))`
//!
//! is 1 for a perfectly coherent wave from `u`. It is searched over azimuth (5° grid, refined
//! to 1°) and elevation (0-60°: the referee's whistle is above the robot's head), and the best
//! azimuth is reported in the head frame (x forward, y left, counter-clockwise).
//!
//! The NAO's microphones are 10-12 cm apart, more than half a wavelength at whistle pitch, so
//! one pair alone is ambiguous; the sum over all pairs (three baselines in different
//! directions) and over the whistle's frequency spread leaves one main peak. Its height over
//! the best direction more than [`SIDELOBE_SEPARATION_DEG`] away says how sure the answer is.
//!
//! `direction_confidence` = `clamp(coherence, 0, 1) · clamp((coherence − sidelobe) /`
//! [`FULL_CONFIDENCE_MARGIN`]`, 0, 1)` · the channel factor (1 with four healthy microphones,
//! 0.5 with three: one fewer baseline). Even a perfect plane wave has side lobes of 0.4-0.97 of
//! its peak on this array at whistle pitch (a narrow band, 10-12 cm baselines), depending on
//! where it comes from, so the margin, not the ratio, says how far noise must move the
//! answer: a whistle from a nearly ambiguous direction gets a low confidence, as it should.
//! Fewer than three healthy channels (or all on a line) give no direction at all: confidence 0,
//! never a guessed angle.
//!
//! # Distance
//! Two cues. The whistle's level at its peak bins (`level_db`) falls ~6 dB per doubling of the
//! distance (less in a reverberant hall); referees' whistles differ by a few dB. And in a hall
//! the direct sound falls with distance while the reverberation stays, so the coherence at the
//! found direction falls with distance (past the hall's critical distance, a few metres).
//! `distance_m = exp(a + b · coherence + c · level_db)`, clamped to
//! [`DistanceModel::min_m`]..[`DistanceModel::max_m`], with `a`, `b`, `c` fitted on the fit
//! half of the simulated hall (`whistle-inference hall-eval`, `models/whistle/hall/README.md`).
//! `a` holds the microphones' sensitivity: on a robot whose microphones differ from the
//! simulation's scale, `a` must be calibrated (one whistle at a known distance: `a += ln(true /
//! estimate)`).

use refsense_dsp::{BAND_BINS, BAND_LO_BIN, BandBins, FULL_SCALE_POWER};

pub use refsense_spl::field::{angle_diff, wrap_pi};

use crate::detector::{BIN_HZ, MAX_CHANNELS};

/// Speed of sound at ~20 °C, m/s.
pub const SPEED_OF_SOUND: f32 = 343.0;
/// A second peak counts as a rival direction only this far (in azimuth) from the best one.
pub const SIDELOBE_SEPARATION_DEG: f32 = 25.0;
/// The peak-over-side-lobe margin (in SRP units, peak <= 1) that counts as fully sure.
pub const FULL_CONFIDENCE_MARGIN: f32 = 0.25;
const COARSE_STEP_DEG: f32 = 5.0;
const ELEVATIONS_DEG: [f32; 5] = [0.0, 15.0, 30.0, 45.0, 60.0];

/// Microphone positions in the head frame (x forward, y left, z up), metres, in channel order.
#[derive(Debug, Clone, PartialEq)]
pub struct MicArray {
    pub positions: Vec<[f32; 3]>,
}

impl MicArray {
    /// The NAO head's four microphones (Aldebaran's published positions relative to the head
    /// chain's end transform, head 4.0), in the order NAOqi's ALAudioDevice delivers them:
    /// left, right, front, rear.
    pub fn nao() -> MicArray {
        MicArray {
            positions: vec![
                [-0.0195, 0.0606, 0.0331],
                [-0.0195, -0.0606, 0.0331],
                [0.0489, 0.0, 0.076],
                [-0.046, 0.0, 0.0814],
            ],
        }
    }

    /// Parses `x,y,z;x,y,z;...` (metres, channel order).
    pub fn parse(s: &str) -> Result<MicArray, String> {
        let mut positions = Vec::new();
        for (i, part) in s.split(';').enumerate() {
            let v: Vec<f32> = part
                .split(',')
                .map(|t| t.trim().parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|e| {
                    format!("microphone {i}: {e} in {part:?}, expected x,y,z in metres")
                })?;
            let [x, y, z] = v[..] else {
                return Err(format!(
                    "microphone {i}: {} values in {part:?}, expected x,y,z in metres",
                    v.len()
                ));
            };
            if !(x.is_finite() && y.is_finite() && z.is_finite())
                || x.abs().max(y.abs()).max(z.abs()) > 1.0
            {
                return Err(format!(
                    "microphone {i}: {part:?} is not a position within 1 m of the head"
                ));
            }
            positions.push([x, y, z]);
        }
        if positions.len() > MAX_CHANNELS {
            return Err(format!(
                "{} microphones given, at most {MAX_CHANNELS}",
                positions.len()
            ));
        }
        Ok(MicArray { positions })
    }
}

/// `distance = exp(a + b · coherence + c · level_db)`, clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceModel {
    pub a: f32,
    pub b: f32,
    pub c: f32,
    pub min_m: f32,
    pub max_m: f32,
}

impl Default for DistanceModel {
    /// Fitted on the simulated hall's fit half (`whistle-inference --direction-frames 8
    /// hall-eval SCENES --half fit` prints the fit; `models/whistle/hall/README.md`): the
    /// level carries nearly all of it (-0.09 per dB: ~0.9 dB per 10 % of distance).
    fn default() -> DistanceModel {
        DistanceModel {
            a: -0.588,
            b: -0.096,
            c: -0.0898,
            min_m: 0.5,
            max_m: 30.0,
        }
    }
}

impl DistanceModel {
    pub fn distance_m(&self, coherence: f32, level_db: f32) -> f32 {
        (self.a + self.b * coherence + self.c * level_db)
            .exp()
            .clamp(self.min_m, self.max_m)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct DirectionConfig {
    pub mics: MicArray,
    /// Bins on each side of a frame's strongest bin that take part.
    pub peak_halfwidth_bins: usize,
    /// Bins more than this many dB below the strongest one of the window are left out.
    pub bin_floor_db: f32,
    /// Only a whistle's first frames count: the direct sound arrives before the hall's
    /// reflections build up (the precedence effect); later frames add mostly reverberation.
    /// Default 8 (85 ms), chosen on the simulated hall's fit half: median azimuth error at
    /// SNR >= 10 dB 1.6 deg with 8 frames, 4.9 deg with all of them.
    pub max_frames: u32,
    pub distance: DistanceModel,
}

impl Default for DirectionConfig {
    fn default() -> DirectionConfig {
        DirectionConfig {
            mics: MicArray::nao(),
            peak_halfwidth_bins: 3,
            bin_floor_db: 12.0,
            max_frames: 8,
            distance: DistanceModel::default(),
        }
    }
}

/// What [`DirectionAccumulator::estimate`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Direction {
    /// Head frame, counter-clockwise from straight ahead, (-pi, pi].
    pub azimuth_rad: f32,
    pub elevation_rad: f32,
    pub confidence: f32,
    pub coherence: f32,
    /// Best SRP more than [`SIDELOBE_SEPARATION_DEG`] away from the peak.
    pub sidelobe: f32,
    /// Mean power of the frames' peak bins over the healthy microphones, dB.
    pub level_db: f32,
    pub distance_m: f32,
    /// Channels that took part.
    pub channels: u8,
    /// The next best directions, strongest first: local maxima of the steered response (over
    /// elevations) more than [`SIDELOBE_SEPARATION_DEG`] from the best one and from each
    /// other, as (azimuth, response). On this small array at whistle pitch a wrong bearing is
    /// most often one of these side lobes, so a listener that weighs them (the team's
    /// posterior) need not treat a wrong bearing as pointing anywhere.
    pub rivals: [Option<(f32, f32)>; RIVALS],
}

/// How many side lobes a [`Direction`] reports.
pub const RIVALS: usize = 2;

/// Sums PHAT-weighted cross spectra over the frames of one whistle.
#[derive(Debug, Clone)]
pub struct DirectionAccumulator {
    /// Per channel pair (i < j, in `pairs` order): summed unit cross spectra.
    cross: Vec<BandBins>,
    count: Vec<[u32; BAND_BINS]>,
    pairs: Vec<(usize, usize)>,
    frames: u32,
    /// Sum over the frames of the mean peak-bin power per healthy microphone.
    power: f64,
}

impl Default for DirectionAccumulator {
    fn default() -> Self {
        Self::new()
    }
}

impl DirectionAccumulator {
    pub fn new() -> DirectionAccumulator {
        let mut pairs = Vec::new();
        for i in 0..MAX_CHANNELS {
            for j in i + 1..MAX_CHANNELS {
                pairs.push((i, j));
            }
        }
        DirectionAccumulator {
            cross: vec![[[0.0; 2]; BAND_BINS]; pairs.len()],
            count: vec![[0; BAND_BINS]; pairs.len()],
            pairs,
            frames: 0,
            power: 0.0,
        }
    }

    pub fn reset(&mut self) {
        if self.frames == 0 {
            return;
        }
        for c in &mut self.cross {
            *c = [[0.0; 2]; BAND_BINS];
        }
        for c in &mut self.count {
            *c = [0; BAND_BINS];
        }
        self.frames = 0;
        self.power = 0.0;
    }

    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Adds one whistle frame: `band[c]` per channel, `used_mask` = the healthy channels,
    /// `peak_bin` = the frame's strongest whistle bin (STFT bin index).
    pub fn add(
        &mut self,
        cfg: &DirectionConfig,
        band: &[BandBins],
        used_mask: u8,
        peak_bin: Option<u16>,
    ) {
        if self.frames >= cfg.max_frames {
            return;
        }
        let Some(w) = PeakWindow::of(cfg, band, used_mask, peak_bin) else {
            return;
        };
        let n = w.channels;
        let healthy = |c: usize| used_mask >> c & 1 == 1;
        let mut added = false;
        for (k, &(i, j)) in self.pairs.iter().enumerate() {
            if i >= n || j >= n || !healthy(i) || !healthy(j) {
                continue;
            }
            for (b, &p) in w.power.iter().enumerate().take(w.hi + 1).skip(w.lo) {
                if p < w.floor {
                    continue;
                }
                let [ar, ai] = band[i][b];
                let [br, bi] = band[j][b];
                // X_i · conj(X_j)
                let (re, im) = (ar * br + ai * bi, ai * br - ar * bi);
                let mag = (re * re + im * im).sqrt();
                if !(mag > 0.0 && mag.is_finite()) {
                    continue;
                }
                self.cross[k][b][0] += re / mag;
                self.cross[k][b][1] += im / mag;
                self.count[k][b] += 1;
                added = true;
            }
        }
        if added {
            self.frames += 1;
            self.power += w.whistle_power();
        }
    }

    /// The direction of the frames added so far, or `None` without three healthy microphones
    /// off one line.
    pub fn estimate(&self, cfg: &DirectionConfig) -> Option<Direction> {
        let mics = &cfg.mics.positions;
        let mut channels = 0u8;
        let mut terms: Vec<Term> = Vec::new();
        for (k, &(i, j)) in self.pairs.iter().enumerate() {
            let mut any = false;
            for b in 0..BAND_BINS {
                let n = self.count[k][b];
                if n == 0 {
                    continue;
                }
                any = true;
                let d = [
                    mics[i][0] - mics[j][0],
                    mics[i][1] - mics[j][1],
                    mics[i][2] - mics[j][2],
                ];
                let omega = 2.0 * core::f32::consts::PI * (BAND_LO_BIN + b) as f32 * BIN_HZ
                    / SPEED_OF_SOUND;
                terms.push(Term {
                    d: [d[0] * omega, d[1] * omega, d[2] * omega],
                    re: self.cross[k][b][0] / n as f32,
                    im: self.cross[k][b][1] / n as f32,
                });
            }
            if any {
                channels |= 1 << i | 1 << j;
            }
        }
        let used: Vec<usize> = (0..MAX_CHANNELS)
            .filter(|c| channels >> c & 1 == 1)
            .collect();
        if used.len() < 3 || !spans_a_plane(mics, &used) || terms.is_empty() {
            return None;
        }
        let srp = |az: f32, el: f32| -> f32 {
            let u = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let mut s = 0.0;
            for t in &terms {
                let phase = t.d[0] * u[0] + t.d[1] * u[1] + t.d[2] * u[2];
                let (sin, cos) = phase.sin_cos();
                s += t.re * cos + t.im * sin;
            }
            s / terms.len() as f32
        };
        // Coarse grid, remembering the best value (and its elevation) per azimuth for the
        // side-lobe test and the rivals.
        let steps = (360.0 / COARSE_STEP_DEG) as usize;
        let mut per_az = vec![f32::NEG_INFINITY; steps];
        let mut per_az_el = vec![0.0f32; steps];
        for (a, (slot, slot_el)) in per_az.iter_mut().zip(per_az_el.iter_mut()).enumerate() {
            let az = (a as f32 * COARSE_STEP_DEG).to_radians();
            for el in ELEVATIONS_DEG {
                let v = srp(az, el.to_radians());
                if v > *slot {
                    *slot = v;
                    *slot_el = el.to_radians();
                }
            }
        }
        // Refine: 1° in azimuth, 5° in elevation around a coarse peak.
        let refine = |a: usize| -> (f32, f32, f32) {
            let (az0, el0) = ((a as f32 * COARSE_STEP_DEG).to_radians(), per_az_el[a]);
            let mut best = (az0, el0, per_az[a]);
            for da in -5..=5 {
                for de in -3..=3 {
                    let az = az0 + (da as f32).to_radians();
                    let el = (el0 + (5.0 * de as f32).to_radians()).clamp(0.0, 75f32.to_radians());
                    let v = srp(az, el);
                    if v > best.2 {
                        best = (az, el, v);
                    }
                }
            }
            best
        };
        // The first of equal maxima, as the grid is walked.
        let top = (0..steps).fold(0, |best, a| if per_az[a] > per_az[best] { a } else { best });
        let (az, el, coherence) = refine(top);
        // Local maxima of the coarse response, strongest first, each far enough from the best
        // and from the rivals already taken.
        let mut peaks: Vec<usize> = (0..steps)
            .filter(|&a| {
                let (prev, next) = (per_az[(a + steps - 1) % steps], per_az[(a + 1) % steps]);
                per_az[a] >= prev && per_az[a] > next
            })
            .collect();
        peaks.sort_by(|&a, &b| per_az[b].total_cmp(&per_az[a]));
        let far = (SIDELOBE_SEPARATION_DEG).to_radians();
        let mut rivals = [None; RIVALS];
        let mut taken = vec![az];
        for a in peaks {
            let Some(slot) = rivals.iter_mut().find(|r| r.is_none()) else {
                break;
            };
            let (raz, _, v) = refine(a);
            if taken.iter().all(|&t| angle_diff(raz, t).abs() > far) {
                *slot = Some((wrap_pi(raz), v));
                taken.push(raz);
            }
        }
        let sidelobe = per_az
            .iter()
            .enumerate()
            .filter(|(a, _)| {
                angle_diff((*a as f32 * COARSE_STEP_DEG).to_radians(), az).abs()
                    > SIDELOBE_SEPARATION_DEG.to_radians()
            })
            .map(|(_, v)| *v)
            .fold(f32::NEG_INFINITY, f32::max);
        let sharpness = ((coherence - sidelobe.max(0.0)) / FULL_CONFIDENCE_MARGIN).clamp(0.0, 1.0);
        let channel_factor = ((used.len() as f32 - 2.0) / 2.0).min(1.0);
        let confidence = coherence.clamp(0.0, 1.0) * sharpness * channel_factor;
        // dB re a full-scale sine's peak bin (the STFT's own 0 dB).
        let mean = self.power / f64::from(self.frames.max(1));
        let level_db = (10.0 * (mean / f64::from(FULL_SCALE_POWER)).max(1e-30).log10()) as f32;
        Some(Direction {
            azimuth_rad: wrap_pi(az),
            elevation_rad: el,
            confidence,
            coherence,
            sidelobe,
            level_db,
            distance_m: cfg.distance.distance_m(coherence, level_db),
            channels,
            rivals,
        })
    }
}

/// One frame's bins around its whistle peak: the window [`DirectionAccumulator::add`] phases
/// and the frame's whistle power.
#[derive(Debug, Clone)]
struct PeakWindow {
    lo: usize,
    hi: usize,
    /// Mean power of the healthy channels per band bin (set within `lo..=hi`).
    power: [f32; BAND_BINS],
    /// Bins below this carry noise, not the whistle.
    floor: f32,
    channels: usize,
    healthy: usize,
}

impl PeakWindow {
    fn of(
        cfg: &DirectionConfig,
        band: &[BandBins],
        used_mask: u8,
        peak_bin: Option<u16>,
    ) -> Option<PeakWindow> {
        let peak = usize::from(peak_bin?);
        let n = band.len().min(MAX_CHANNELS).min(cfg.mics.positions.len());
        if !(BAND_LO_BIN..BAND_LO_BIN + BAND_BINS).contains(&peak) || n < 2 {
            return None;
        }
        let centre = peak - BAND_LO_BIN;
        let lo = centre.saturating_sub(cfg.peak_halfwidth_bins);
        let hi = (centre + cfg.peak_halfwidth_bins).min(BAND_BINS - 1);
        // Sum of the healthy channels' power per bin of the window; bins far below its
        // strongest carry noise, not the whistle.
        let healthy = |c: usize| used_mask >> c & 1 == 1;
        let mut power = [0.0f32; BAND_BINS];
        for (b, p) in power.iter_mut().enumerate().take(hi + 1).skip(lo) {
            *p = (0..n)
                .filter(|&c| healthy(c))
                .map(|c| band[c][b][0] * band[c][b][0] + band[c][b][1] * band[c][b][1])
                .sum();
        }
        let strongest = power[lo..=hi].iter().copied().fold(0.0f32, f32::max);
        if strongest <= 0.0 || !strongest.is_finite() {
            return None;
        }
        Some(PeakWindow {
            lo,
            hi,
            power,
            floor: strongest * 10f32.powf(-cfg.bin_floor_db / 10.0),
            channels: n,
            healthy: (0..n).filter(|&c| healthy(c)).count().max(1),
        })
    }

    /// The whistle's power in the window per healthy microphone.
    fn whistle_power(&self) -> f64 {
        let sum: f64 = self.power[self.lo..=self.hi]
            .iter()
            .filter(|&&p| p >= self.floor)
            .map(|&p| f64::from(p))
            .sum();
        sum / self.healthy as f64
    }
}

/// The whistle's power at a frame's peak bins per healthy microphone (the quantity
/// [`Direction::level_db`] averages), or `None` where the frame has no usable peak.
pub fn frame_power(
    cfg: &DirectionConfig,
    band: &[BandBins],
    used_mask: u8,
    peak_bin: Option<u16>,
) -> Option<f32> {
    PeakWindow::of(cfg, band, used_mask, peak_bin).map(|w| w.whistle_power() as f32)
}

/// One (pair, bin) of the steered response: the pair's baseline scaled by the bin's wave
/// number, and its mean unit cross spectrum.
#[derive(Debug, Clone, Copy)]
struct Term {
    d: [f32; 3],
    re: f32,
    im: f32,
}

/// True when some three of the channels are not on one line in the horizontal plane (an
/// azimuth needs two independent baselines).
fn spans_a_plane(mics: &[[f32; 3]], used: &[usize]) -> bool {
    for (x, &a) in used.iter().enumerate() {
        for (y, &b) in used.iter().enumerate().skip(x + 1) {
            for &c in &used[y + 1..] {
                let (p, q, r) = (mics[a], mics[b], mics[c]);
                let area = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
                if area.abs() > 1e-4 {
                    return true;
                }
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The band bins of a plane wave from (azimuth, elevation) at the given bins: unit
    /// magnitude, phase -omega * t_c with t_c = -p_c.u / c (closer microphones hear it first).
    fn plane_wave(mics: &MicArray, az: f32, el: f32, bins: &[usize]) -> Vec<BandBins> {
        let u = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        mics.positions
            .iter()
            .map(|p| {
                let mut band = [[0.0f32; 2]; BAND_BINS];
                for &b in bins {
                    let f = (BAND_LO_BIN + b) as f32 * BIN_HZ;
                    let t = -(p[0] * u[0] + p[1] * u[1] + p[2] * u[2]) / SPEED_OF_SOUND;
                    let phase = -2.0 * core::f32::consts::PI * f * t;
                    band[b] = [phase.cos(), phase.sin()];
                }
                band
            })
            .collect()
    }

    #[test]
    fn a_plane_wave_is_found_from_every_azimuth() {
        let cfg = DirectionConfig::default();
        let mut confidences = Vec::new();
        for az_deg in (-180..180).step_by(15) {
            for el_deg in [0.0f32, 20.0, 40.0] {
                let mut acc = DirectionAccumulator::new();
                // A whistle wandering over 2.9-3.3 kHz (bins 62-70) over five frames.
                for k in 0..5usize {
                    let peak = 62 + 2 * k;
                    let band = plane_wave(
                        &cfg.mics,
                        (az_deg as f32).to_radians(),
                        el_deg.to_radians(),
                        &[peak - 41, peak - 40, peak - 39],
                    );
                    acc.add(&cfg, &band, 0b1111, Some(peak as u16));
                }
                let d = acc
                    .estimate(&cfg)
                    .expect("four microphones give a direction");
                let err = angle_diff(d.azimuth_rad, (az_deg as f32).to_radians()).to_degrees();
                assert!(
                    err.abs() <= 2.0,
                    "az {az_deg} el {el_deg}: got {:.1} deg",
                    d.azimuth_rad.to_degrees()
                );
                assert!(d.coherence > 0.95, "coherence {}", d.coherence);
                assert!(
                    d.confidence > 0.1,
                    "az {az_deg} el {el_deg}: confidence {}",
                    d.confidence
                );
                confidences.push(d.confidence);
            }
        }
        // Most directions are far from ambiguous.
        confidences.sort_by(f32::total_cmp);
        let median = confidences[confidences.len() / 2];
        assert!(median > 0.4, "median confidence {median}");
    }

    #[test]
    fn fewer_than_three_microphones_give_no_angle_and_three_give_less_confidence() {
        let cfg = DirectionConfig::default();
        let az = 70f32.to_radians();
        let band = plane_wave(&cfg.mics, az, 0.2, &[24, 25, 26]);
        let mut two = DirectionAccumulator::new();
        two.add(&cfg, &band, 0b0011, Some(65));
        assert_eq!(two.estimate(&cfg), None);
        let mut three = DirectionAccumulator::new();
        let mut four = DirectionAccumulator::new();
        // The rear microphone dead: the detector leaves it out of used_mask.
        three.add(&cfg, &band, 0b0111, Some(65));
        four.add(&cfg, &band, 0b1111, Some(65));
        let (d3, d4) = (three.estimate(&cfg).unwrap(), four.estimate(&cfg).unwrap());
        assert!(angle_diff(d3.azimuth_rad, az).to_degrees().abs() < 3.0);
        assert!(d3.confidence < d4.confidence);
        // No frames, or a peak outside the band: nothing.
        assert_eq!(DirectionAccumulator::new().estimate(&cfg), None);
        let mut off = DirectionAccumulator::new();
        off.add(&cfg, &band, 0b1111, Some(300));
        assert_eq!(off.frames(), 0);
    }

    #[test]
    fn diffuse_noise_gives_low_coherence_and_no_confidence() {
        let cfg = DirectionConfig::default();
        let mut acc = DirectionAccumulator::new();
        let mut state = 12345u32;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as f32 / u32::MAX as f32 * 2.0 * core::f32::consts::PI
        };
        for _ in 0..40 {
            let band: Vec<BandBins> = (0..4)
                .map(|_| {
                    let mut b = [[0.0f32; 2]; BAND_BINS];
                    for v in b.iter_mut() {
                        let p = rnd();
                        *v = [p.cos(), p.sin()];
                    }
                    b
                })
                .collect();
            acc.add(&cfg, &band, 0b1111, Some(65));
        }
        let d = acc.estimate(&cfg).unwrap();
        assert!(d.coherence < 0.35, "coherence {}", d.coherence);
        assert!(d.distance_m > 8.0, "distance {}", d.distance_m);
    }

    #[test]
    fn microphone_positions_parse_with_clear_errors() {
        let m = MicArray::parse("0,0.05,0; 0,-0.05,0;0.05,0,0").unwrap();
        assert_eq!(m.positions.len(), 3);
        assert!(
            MicArray::parse("0,0")
                .unwrap_err()
                .contains("expected x,y,z")
        );
        assert!(
            MicArray::parse("0,0,x")
                .unwrap_err()
                .contains("microphone 0")
        );
        assert!(MicArray::parse("5,0,0").unwrap_err().contains("within 1 m"));
    }
}
