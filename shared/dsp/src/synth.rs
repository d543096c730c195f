//! Deterministic test and demo signals: a referee's pea whistle, crowd-like babble, robot gear
//! whine, beeps. Not training data (that lives in `models/whistle/`); enough physics that the
//! demo and the scene tests exercise the real detector the way the field does.

use std::f32::consts::TAU;

/// Small deterministic PRNG (xorshift64*), so scenes are identical on every machine.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Approximately standard normal (sum of 4 uniforms).
    pub fn normal(&mut self) -> f32 {
        (0..4).map(|_| self.uniform()).sum::<f32>() * 1.732 - 3.464
    }
}

/// Adds a pea whistle: f0 toggling between two pitches at ~30 Hz (the pea's trill), an attack
/// glide, amplitude modulation and a second harmonic 25 dB down.
pub fn add_whistle(out: &mut [f32], rate: u32, start_s: f32, dur_s: f32, f0: f32, amp: f32) {
    let rate_f = rate as f32;
    let start = (start_s * rate_f) as usize;
    let n = ((dur_s * rate_f) as usize).min(out.len().saturating_sub(start));
    let mut phase = 0.0f32;
    for i in 0..n {
        let t = i as f32 / rate_f;
        let glide = 1.0 - 0.06 * (-t / 0.03).exp();
        let trill = (TAU * 31.0 * t).sin();
        let f = f0 * glide + 110.0 * trill.signum() * 0.5;
        phase += TAU * f / rate_f;
        let env = (t / 0.02).min(1.0) * ((dur_s - t) / 0.03).clamp(0.0, 1.0);
        let am = 1.0 - 0.35 * (0.5 + 0.5 * trill);
        out[start + i] += amp * env * am * (phase.sin() + 0.056 * (2.0 * phase).sin());
    }
}

/// Adds a constant sine (an electronic beep, or a whine when `f` is the gear band).
pub fn add_tone(out: &mut [f32], rate: u32, start_s: f32, dur_s: f32, f: f32, amp: f32) {
    let start = (start_s * rate as f32) as usize;
    let n = ((dur_s * rate as f32) as usize).min(out.len().saturating_sub(start));
    for i in 0..n {
        let env = (i as f32 / 200.0).min(1.0) * ((n - i) as f32 / 200.0).min(1.0);
        out[start + i] += amp * env * (TAU * f * i as f32 / rate as f32).sin();
    }
}

/// Robot gear whine: 1.9-2.25 kHz sweeping with the joint speed, with harmonics.
pub fn add_gear_whine(out: &mut [f32], rate: u32, start_s: f32, dur_s: f32, amp: f32) {
    let start = (start_s * rate as f32) as usize;
    let n = ((dur_s * rate as f32) as usize).min(out.len().saturating_sub(start));
    let mut phase = 0.0f32;
    for i in 0..n {
        let t = i as f32 / rate as f32;
        let f = 2075.0 + 175.0 * (TAU * 0.7 * t).sin();
        phase += TAU * f / rate as f32;
        let env = (t / 0.05).min(1.0) * ((dur_s - t) / 0.05).clamp(0.0, 1.0);
        out[start + i] += amp * env * (phase.sin() + 0.3 * (2.0 * phase).sin());
    }
}

/// Adds crowd-like babble: low-passed noise with syllable-rate amplitude modulation and a few
/// voiced harmonics (f0 100-300 Hz up to 4 kHz).
pub fn add_crowd(out: &mut [f32], rate: u32, amp: f32, rng: &mut Rng) {
    let mut lp = 0.0f32;
    let voices: Vec<(f32, f32)> = (0..6)
        .map(|_| (100.0 + 200.0 * rng.uniform(), 2.0 + 4.0 * rng.uniform()))
        .collect();
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f32 / rate as f32;
        lp += 0.15 * (rng.normal() - lp);
        let mut v = 0.0;
        for &(f0, syl) in &voices {
            let gate = (0.5 + 0.5 * (TAU * syl * t).sin()).powi(2);
            for h in 1..12 {
                v += gate * (TAU * f0 * h as f32 * t).sin() / (h * h) as f32;
            }
        }
        *o += amp * (lp + 0.08 * v);
    }
}

/// The demo's embedded input: 4 microphones at 48 kHz, 6 s of crowd noise with robot gear
/// whine, a beep, and two referee whistles (kick-off at 1.5 s, goal at 4.0 s).
/// Returns the channels and the whistle intervals (start_s, end_s).
pub fn demo_scene() -> (Vec<Vec<f32>>, Vec<(f32, f32)>) {
    demo_scene_heard_by(1)
}

/// The demo's scene as robot `player`'s (1-based) microphones record it: the same whistles,
/// beep and crowd, but the crowd noise this robot's own (other seeds) and the gear whine only
/// where it is this robot's own gear (robot 1's). Robot 1's is [`demo_scene`].
pub fn demo_scene_heard_by(player: u64) -> (Vec<Vec<f32>>, Vec<(f32, f32)>) {
    let rate = crate::MODEL_SAMPLE_RATE_HZ;
    let n = 6 * rate as usize;
    let whistles = vec![(1.5, 2.1), (4.0, 4.45)];
    let channels = (0..4)
        .map(|c| {
            let mut rng = Rng::new(100 * player + c as u64);
            let mut x = vec![0.0f32; n];
            add_crowd(&mut x, rate, 0.02, &mut rng);
            if player == 1 {
                add_gear_whine(&mut x, rate, 0.3, 0.9, 0.03);
            }
            add_tone(&mut x, rate, 3.0, 0.3, 1000.0, 0.05);
            // Each microphone hears the whistle a little differently.
            let gain = 0.25 + 0.05 * c as f32;
            for &(s, e) in &whistles {
                add_whistle(&mut x, rate, s, e - s, 3150.0, gain);
            }
            x
        })
        .collect();
    (channels, whistles)
}
