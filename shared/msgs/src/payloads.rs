//! Payload types. Enumerations are stored as `u8` codes (an invalid discriminant read from
//! shared memory would be undefined behaviour; an unknown code is just `None`).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

// ---------------------------------------------------------------------------------------------
// Audio
// ---------------------------------------------------------------------------------------------

/// Channels one audio chunk can carry (NAO V6: 4; WAV replay: up to 8).
pub const AUDIO_MAX_CHANNELS: usize = 8;
/// Frames (samples per channel) one audio chunk can carry: 21 ms at 48 kHz.
pub const AUDIO_MAX_FRAMES: usize = 1024;

/// Sample format of the source, kept for diagnostics; samples are always f32 in [-1, 1].
#[repr(u16)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleFormat {
    S16 = 1,
    S24 = 2,
    S32 = 3,
    F32 = 4,
}

impl SampleFormat {
    pub fn from_code(code: u16) -> Option<SampleFormat> {
        [Self::S16, Self::S24, Self::S32, Self::F32]
            .into_iter()
            .find(|f| *f as u16 == code)
    }
}

/// A block of multi-channel audio, planar: channel `c` occupies
/// `samples[c * AUDIO_MAX_FRAMES .. c * AUDIO_MAX_FRAMES + frames]`.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("refsense::AudioChunk.v1")]
pub struct AudioChunk {
    pub sample_rate_hz: u32,
    pub channels: u16,
    /// [`SampleFormat`] code of the device or file.
    pub source_format: u16,
    pub frames: u32,
    pub _reserved: u32,
    /// Index (per channel) of the first frame since the stream started: gaps are visible.
    pub first_frame: u64,
    pub samples: [f32; AUDIO_MAX_CHANNELS * AUDIO_MAX_FRAMES],
}

impl AudioChunk {
    pub fn channel(&self, c: usize) -> &[f32] {
        let start = c * AUDIO_MAX_FRAMES;
        &self.samples[start..start + (self.frames as usize).min(AUDIO_MAX_FRAMES)]
    }

    pub fn channel_mut(&mut self, c: usize) -> &mut [f32] {
        let start = c * AUDIO_MAX_FRAMES;
        let n = (self.frames as usize).min(AUDIO_MAX_FRAMES);
        &mut self.samples[start..start + n]
    }
}

/// Bins of one spectrum frame: a 1024-sample real FFT.
pub const SPECTRUM_BINS: usize = 513;
/// Channels one spectrum frame can carry.
pub const SPECTRUM_MAX_CHANNELS: usize = AUDIO_MAX_CHANNELS;
/// First STFT bin of the direction band carried as complex values (1875 Hz at 48 kHz).
pub const SPECTRUM_BAND_LO_BIN: usize = 40;
/// Complex bins of the direction band (40..104 = 1875-4828 Hz): the phases between the
/// microphones that give a whistle's direction.
pub const SPECTRUM_BAND_BINS: usize = 64;

/// One STFT frame of every channel, already in the model's feature scale
/// (see `models/whistle/FEATURES.md`).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("refsense::Spectrum.v2")]
pub struct Spectrum {
    /// STFT frame number in the stream: frame k starts at sample k * hop (at `sample_rate_hz`).
    pub frame_index: u64,
    /// Rate of the samples the STFT ran on (after resampling).
    pub sample_rate_hz: u32,
    pub window: u32,
    pub hop: u32,
    pub channels: u16,
    pub _reserved: u16,
    /// CLOCK_MONOTONIC time of the frame's first sample (extrapolated from the audio chunks'
    /// capture times), so detections carry real start and end times.
    pub start_ns: u64,
    /// Normalised features in [0, 1], per channel.
    pub features: [[f32; SPECTRUM_BINS]; SPECTRUM_MAX_CHANNELS],
    /// Maximum dBFS over the bins (the normalisation reference): dB = features*80 - 80 + max.
    pub frame_max_db: [f32; SPECTRUM_MAX_CHANNELS],
    /// RMS level of the frame's samples in dBFS: a dead channel reads near -inf.
    pub level_dbfs: [f32; SPECTRUM_MAX_CHANNELS],
    /// Fraction of the frame's samples at full scale: a clipped channel reads high.
    pub clip_fraction: [f32; SPECTRUM_MAX_CHANNELS],
    /// Per channel: the complex STFT bins `[re, im]` of the direction band
    /// ([`SPECTRUM_BAND_LO_BIN`]..), in the FFT's own scale.
    pub band: [[[f32; 2]; SPECTRUM_BAND_BINS]; SPECTRUM_MAX_CHANNELS],
}

impl Spectrum {
    /// Start time of this frame relative to the stream start.
    pub fn start_s(&self) -> f64 {
        self.frame_index as f64 * f64::from(self.hop) / f64::from(self.sample_rate_hz.max(1))
    }

    /// Writes one STFT feature frame (hop `hop`, first sample at `start_ns`) into a stale
    /// loaned spectrum, setting every field a consumer reads: what audio-feature publishes and
    /// what a test standing in for it publishes.
    pub fn write_frame(&mut self, frame: &refsense_dsp::FeatureFrame, hop: usize, start_ns: u64) {
        self.frame_index = frame.index;
        self.sample_rate_hz = refsense_dsp::MODEL_SAMPLE_RATE_HZ;
        self.window = refsense_dsp::WINDOW as u32;
        self.hop = hop as u32;
        self.channels = frame.features.len() as u16;
        self._reserved = 0;
        self.start_ns = start_ns;
        for (c, (f, s)) in frame.features.iter().zip(&frame.stats).enumerate() {
            self.features[c] = *f;
            self.frame_max_db[c] = s.max_db;
            self.level_dbfs[c] = s.level_dbfs;
            self.clip_fraction[c] = s.clip_fraction;
        }
        for (dst, band) in self.band.iter_mut().zip(&frame.band) {
            *dst = *band;
        }
    }
}

// The spectrum holds the STFT's frames: its bins and direction band are the STFT's.
const _: () = assert!(
    refsense_dsp::BINS == SPECTRUM_BINS
        && refsense_dsp::BAND_LO_BIN == SPECTRUM_BAND_LO_BIN
        && refsense_dsp::BAND_BINS == SPECTRUM_BAND_BINS
);

// ---------------------------------------------------------------------------------------------
// Camera
// ---------------------------------------------------------------------------------------------

pub const FRAME_MAX_WIDTH: usize = 640;
pub const FRAME_MAX_HEIGHT: usize = 480;
/// Bytes for the largest frame: RGB24 640x480 (YUYV needs 2/3 of it).
pub const FRAME_MAX_BYTES: usize = FRAME_MAX_WIDTH * FRAME_MAX_HEIGHT * 3;
const _: () = assert!(FRAME_MAX_BYTES >= 640 * 480 * 2, "a YUYV frame must fit");

#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// YUV 4:2:2 packed as Y0 U Y1 V, the NAO camera's native format.
    Yuyv = 1,
    Rgb24 = 2,
}

impl PixelFormat {
    pub fn from_code(code: u32) -> Option<PixelFormat> {
        [Self::Yuyv, Self::Rgb24]
            .into_iter()
            .find(|f| *f as u32 == code)
    }

    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Yuyv => 2,
            PixelFormat::Rgb24 => 3,
        }
    }
}

/// `x.round().clamp(0.0, 255.0) as u8` for the |x| < 2^23 the colour conversions produce,
/// without `f32::round`: on the baseline x86-64 target (no SSE4.1) that is a libm call, three per
/// pixel, and it was most of the YUYV crop's time. Truncation plus the fraction's test is the
/// same round-half-away-from-zero (the conversions' tests compare it on every input).
#[inline(always)]
fn round_to_u8(x: f32) -> u8 {
    let t = x as i32; // toward zero
    let frac = x - t as f32; // exact: x and t are within 1 of each other
    let r = t + i32::from(frac >= 0.5) - i32::from(frac <= -0.5);
    r.clamp(0, 255) as u8
}

/// YUYV frames use BT.601 full range (JFIF; what the NAO's camera and V4L2 YUYV webcams
/// deliver). Producer and consumer must agree on it, so the conversion lives here, once.
#[inline]
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let (y, u, v) = (f32::from(y), f32::from(u) - 128.0, f32::from(v) - 128.0);
    let c = round_to_u8;
    [
        c(y + 1.402 * v),
        c(y - 0.344_136 * u - 0.714_136 * v),
        c(y + 1.772 * u),
    ]
}

/// RGB -> BT.601 full range YUV, the inverse of [`yuv_to_rgb`].
#[inline]
pub fn rgb_to_yuv(r: u8, g: u8, b: u8) -> [u8; 3] {
    let (r, g, b) = (f32::from(r), f32::from(g), f32::from(b));
    let c = round_to_u8;
    [
        c(0.299 * r + 0.587 * g + 0.114 * b),
        c(-0.168_736 * r - 0.331_264 * g + 0.5 * b + 128.0),
        c(0.5 * r - 0.418_688 * g - 0.081_312 * b + 128.0),
    ]
}

/// One camera frame, written in place into shared memory by capture.
#[repr(C)]
#[derive(Debug, ZeroCopySend)]
#[type_name("refsense::CameraFrame.v1")]
pub struct CameraFrame {
    pub width: u32,
    pub height: u32,
    /// [`PixelFormat`] code.
    pub format: u32,
    /// Bytes per row.
    pub stride: u32,
    pub bytes_used: u32,
    pub _reserved: u32,
    pub data: [u8; FRAME_MAX_BYTES],
}

impl CameraFrame {
    pub fn pixels(&self) -> &[u8] {
        &self.data[..(self.bytes_used as usize).min(FRAME_MAX_BYTES)]
    }
}

// ---------------------------------------------------------------------------------------------
// Detections
// ---------------------------------------------------------------------------------------------

/// A debounced whistle. Times are CLOCK_MONOTONIC of the robot that heard it.
///
/// The live service announces every whistle twice with the same `start_ns`: an
/// [`WhistleEvent::ONSET`] event as soon as the debounce is met (a few frames into the whistle,
/// so the team can act while the referee is still blowing), then the [`WhistleEvent::WHOLE`]
/// event when it ends. Offline `detect` gives whole events only.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("refsense::WhistleEvent.v3")]
pub struct WhistleEvent {
    pub start_ns: u64,
    /// WHOLE: the end of the whistle. ONSET: the end of the newest frame so far.
    pub end_ns: u64,
    /// Fused probability in [0, 1] (ONSET: over the frames so far).
    pub confidence: f32,
    /// Bit c set: channel c voted for the whistle.
    pub channel_mask: u8,
    /// Channels that were healthy (not dead, clipped or silent) and took part in the vote.
    pub channels_used: u8,
    /// [`WhistleEvent::WHOLE`] or [`WhistleEvent::ONSET`].
    pub kind: u8,
    pub _reserved: u8,
    pub peak_frequency_hz: f32,
    /// Direction of the whistle in the robot's head frame, radians counter-clockwise from
    /// straight ahead, in (-pi, pi]. Meaningful only when `direction_confidence > 0`.
    pub azimuth_rad: f32,
    /// 0 = no direction (fewer than three healthy microphones, or no coherent wave front);
    /// up to 1 = one sharp, coherent direction.
    pub direction_confidence: f32,
    /// Estimated distance to the whistle in metres; 0 or NaN = unknown.
    pub distance_m: f32,
    /// Phase coherence of the wave front over the microphone pairs at the found direction,
    /// in [-1, 1]: near 1 for a close whistle, low for a far one in a reverberant hall
    /// (the direct sound is weak against the reverberation); the distance comes from it
    /// and from `level_db`.
    pub coherence: f32,
    /// The whistle's power at its peak bins, mean over the healthy microphones and its frames,
    /// dB re a full-scale sine's bin power (`whistle_inference::direction`); 0 with no
    /// direction. Falls ~6 dB per doubling of distance, so with the referee's whistle
    /// loudness it gives the distance.
    pub level_db: f32,
    /// The next best directions, strongest first: side lobes of the steered response more
    /// than 25 deg from the best direction (on the NAO's small array at whistle pitch a wrong
    /// bearing is most often one of them). Head frame, units of [`WhistleEvent::RIVAL_RAD`];
    /// meaningful where `rival_strength > 0`.
    pub rival_azimuth: [i16; 2],
    /// Each rival's steered response as a fraction of the best direction's, times 255
    /// (0 = no rival). These four bytes were reserved (zero) before: a reader built earlier
    /// ignores them and an earlier writer's events have no rivals, so the type keeps its name.
    pub rival_strength: [u8; 2],
    pub _reserved2: u16,
}

impl WhistleEvent {
    /// The whole whistle, from its start to its end.
    pub const WHOLE: u8 = 0;
    /// The whistle has lasted the debounce time and is still going.
    pub const ONSET: u8 = 1;

    pub fn channels_voted(&self) -> u32 {
        self.channel_mask.count_ones()
    }

    pub fn is_onset(&self) -> bool {
        self.kind == WhistleEvent::ONSET
    }

    /// The azimuth, when the event has a direction.
    pub fn azimuth(&self) -> Option<f32> {
        (self.direction_confidence > 0.0 && self.azimuth_rad.is_finite())
            .then_some(self.azimuth_rad)
    }

    /// One unit of `rival_azimuth`: pi / 32767 rad.
    pub const RIVAL_RAD: f32 = core::f32::consts::PI / 32767.0;

    /// The rival directions as (azimuth rad, strength 0-1 of the best's), strongest first;
    /// none without a direction.
    pub fn rivals(&self) -> impl Iterator<Item = (f32, f32)> + '_ {
        let has = self.azimuth().is_some();
        self.rival_azimuth
            .iter()
            .zip(self.rival_strength)
            .filter(move |(_, s)| has && *s > 0)
            .map(|(&a, s)| (f32::from(a) * Self::RIVAL_RAD, f32::from(s) / 255.0))
    }

    /// Stores up to two rivals (azimuth rad, strength 0-1 of the best's).
    pub fn set_rivals(&mut self, rivals: impl IntoIterator<Item = (f32, f32)>) {
        self.rival_azimuth = [0; 2];
        self.rival_strength = [0; 2];
        for (k, (az, strength)) in rivals.into_iter().take(2).enumerate() {
            if !(az.is_finite() && strength.is_finite()) {
                continue;
            }
            let az = (az + core::f32::consts::PI).rem_euclid(2.0 * core::f32::consts::PI)
                - core::f32::consts::PI;
            self.rival_azimuth[k] = (az / Self::RIVAL_RAD).round().clamp(-32767.0, 32767.0) as i16;
            self.rival_strength[k] = (strength.clamp(0.0, 1.0) * 255.0).round().max(1.0) as u8;
        }
    }

    /// The distance estimate in metres, when the event has one.
    pub fn distance(&self) -> Option<f32> {
        (self.distance_m > 0.0 && self.distance_m.is_finite()).then_some(self.distance_m)
    }
}

// ---------------------------------------------------------------------------------------------
// The robot's own state (published by the robot's software, read by team-comms)
// ---------------------------------------------------------------------------------------------

/// Where the robot stands on the field, from its own localisation, plus what the SPL status
/// packet reports about it. Field frame (SPL): origin at the centre of the robot's own field,
/// x toward the opponent goal, y to the left, theta counter-clockwise from +x.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("refsense::RobotPose.v1")]
pub struct RobotPose {
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
    /// Localisation confidence in [0, 1]; 0 = lost (the pose is not used).
    pub confidence: f32,
    /// Head yaw relative to the torso, radians (the microphones turn with the head).
    pub head_yaw_rad: f32,
    /// Ball position relative to the robot, metres (x forward, y left).
    pub ball_x_m: f32,
    pub ball_y_m: f32,
    /// Seconds since the ball was seen; negative or NaN = never.
    pub ball_age_s: f32,
    /// 1 = the robot has fallen.
    pub fallen: u8,
    pub _reserved: [u8; 7],
}

impl RobotPose {
    /// The pose, when it can be trusted at all.
    pub fn is_usable(&self) -> bool {
        self.confidence > 0.0
            && [self.x_m, self.y_m, self.theta_rad, self.head_yaw_rad]
                .iter()
                .all(|v| v.is_finite())
    }
}

/// COCO-17 keypoint order as MoveNet gives it.
pub const KEYPOINTS: usize = 17;

/// The COCO-17 skeleton's bones between [`KEYPOINTS`] (MoveNet's joint order), for drawing:
/// the pictures of `pose-inference plot` and the Foxglove keypoint view.
pub const COCO_BONES: [(usize, usize); 18] = [
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
    (0, 5),
    (0, 6),
    (5, 7),
    (7, 9),
    (6, 8),
    (8, 10),
    (5, 6),
    (5, 11),
    (6, 12),
    (11, 12),
    (11, 13),
    (13, 15),
    (12, 14),
    (14, 16),
];

crate::code_enum!(
    /// A referee gesture (`KeypointSet::frame_gesture`, `GestureEvent::gesture`).
    pub enum Gesture: u8 {
        None = 0 => "none",
        Ready = 1 => "ready",
        KickInLeft = 2 => "kick_in_left",
        KickInRight = 3 => "kick_in_right",
    }
);

/// MoveNet keypoints of one frame, in frame pixels, with the per-frame classification.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("refsense::KeypointSet.v1")]
pub struct KeypointSet {
    /// Header seq of the camera frame these keypoints came from.
    pub frame_seq: u64,
    /// (x_px, y_px, score) per COCO-17 joint.
    pub keypoints: [[f32; 3]; KEYPOINTS],
    /// Referee region in frame pixels: x, y, width, height.
    pub roi: [f32; 4],
    /// Per-frame class probabilities in [`Gesture`] code order.
    pub probabilities: [f32; 4],
    /// [`Gesture`] code of the single-frame answer.
    pub frame_gesture: u8,
    pub _reserved: [u8; 3],
}

/// A gesture seen in enough consecutive frames.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("refsense::GestureEvent.v1")]
pub struct GestureEvent {
    pub first_frame_ns: u64,
    pub last_frame_ns: u64,
    pub frames: u32,
    pub probability: f32,
    /// [`Gesture`] code.
    pub gesture: u8,
    pub _reserved: [u8; 7],
}

// ---------------------------------------------------------------------------------------------
// Team decision
// ---------------------------------------------------------------------------------------------

crate::code_enum!(
    /// GameController states (control packet v18 codes; `refsense_spl::State` is the packet's
    /// own enum, and spl's `tests/msgs_codes.rs` ties the two).
    pub enum GameState: u8 {
        Initial = 0 => "INITIAL",
        Ready = 1 => "READY",
        Set = 2 => "SET",
        Playing = 3 => "PLAYING",
        Finished = 4 => "FINISHED",
        Standby = 5 => "STANDBY",
    }
);

crate::code_enum!(
    /// Why the team acts on a state.
    pub enum DecisionSource: u8 {
        GameController = 0 => "game_controller",
        OwnSignal = 1 => "own_signal",
        Teammates = 2 => "teammates",
        /// A referee-triggered state was withdrawn (e.g. a motion-in-set penalty after a
        /// whistle).
        RolledBack = 3 => "rolled_back",
    }
);

/// [`GameStateDecision::kicking_team`] when no team kicks or the GameController hides it (the
/// control packet's own value, `refsense_spl::KICKING_TEAM_NONE`, is this one).
pub const KICKING_TEAM_UNKNOWN: u8 = 255;

/// The state the robot's behaviour should act on.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("refsense::GameStateDecision.v1")]
pub struct GameStateDecision {
    /// CLOCK_MONOTONIC time since which this state holds.
    pub since_ns: u64,
    /// When the GameController is expected to confirm it (0 = never / unknown).
    pub expected_gc_confirmation_ns: u64,
    pub confidence: f32,
    /// [`GameState`] code the team should act on.
    pub state: u8,
    /// [`GameState`] code the GameController last said.
    pub gc_state: u8,
    /// Set play, refsense's code (`refsense_spl::SetPlay::code`: the SPL v18 codes 0-5, and
    /// 6 direct free kick, 7 indirect free kick, 8 throw-in for the HSL's), 0 = none.
    pub set_play: u8,
    /// Team number that kicks, [`KICKING_TEAM_UNKNOWN`] = unknown/hidden.
    pub kicking_team: u8,
    /// [`DecisionSource`] code.
    pub source: u8,
    /// 1 = play is stopped (HSL: a set play not yet resumed, every timer frozen): the robot
    /// must not play the ball. Always 0 in the SPL.
    pub stopped: u8,
    pub _reserved: [u8; 2],
    /// Robots (bit = player number - 1) whose signals support the decision.
    pub supporters_mask: u32,
}

impl GameStateDecision {
    /// Name of the state to act on (`?` for an unknown code).
    pub fn state_name(&self) -> &'static str {
        GameState::from_code(self.state).map_or("?", GameState::name)
    }

    /// Name of the state the GameController last said.
    pub fn gc_state_name(&self) -> &'static str {
        GameState::from_code(self.gc_state).map_or("?", GameState::name)
    }

    /// Name of the [`DecisionSource`].
    pub fn source_name(&self) -> &'static str {
        DecisionSource::from_code(self.source).map_or("?", DecisionSource::name)
    }

    /// The decision as `player`'s JSON line at `t_ns` (`team-comms --print`; the demo and the
    /// tests read these).
    pub fn to_json(&self, player: u8, t_ns: u64) -> serde_json::Value {
        serde_json::json!({
            "event": "decision",
            "player": player,
            "t_ns": t_ns,
            "state": self.state_name(),
            "gc_state": self.gc_state_name(),
            "source": self.source_name(),
            "since_ns": self.since_ns,
            "expected_gc_confirmation_ns": self.expected_gc_confirmation_ns,
            "confidence": self.confidence,
            "set_play": self.set_play,
            "stopped": self.stopped != 0,
            "kicking_team": self.kicking_team,
            "supporters_mask": self.supporters_mask,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    /// The fast rounding gives `f32::round` + clamp on every input of both conversions.
    #[test]
    fn colour_conversions_round_as_f32_round_does_on_every_input() {
        let c = |x: f32| x.round().clamp(0.0, 255.0) as u8;
        for a in 0..=255u8 {
            for b in 0..=255u8 {
                for d in 0..=255u8 {
                    let (y, u, v) = (f32::from(a), f32::from(b) - 128.0, f32::from(d) - 128.0);
                    let want = [
                        c(y + 1.402 * v),
                        c(y - 0.344_136 * u - 0.714_136 * v),
                        c(y + 1.772 * u),
                    ];
                    assert_eq!(yuv_to_rgb(a, b, d), want, "yuv {a} {b} {d}");
                    let (r, g, bl) = (f32::from(a), f32::from(b), f32::from(d));
                    let want = [
                        c(0.299 * r + 0.587 * g + 0.114 * bl),
                        c(-0.168_736 * r - 0.331_264 * g + 0.5 * bl + 128.0),
                        c(0.5 * r - 0.418_688 * g - 0.081_312 * bl + 128.0),
                    ];
                    assert_eq!(rgb_to_yuv(a, b, d), want, "rgb {a} {b} {d}");
                }
            }
        }
        for x in [
            -0.5f32,
            -0.49999997,
            0.49999997,
            0.5,
            1.5,
            2.5,
            254.5,
            255.49998,
            300.0,
        ] {
            assert_eq!(round_to_u8(x), c(x), "{x}");
        }
    }

    #[test]
    fn payload_sizes_are_fixed() {
        assert_eq!(
            size_of::<AudioChunk>(),
            24 + 4 * AUDIO_MAX_CHANNELS * AUDIO_MAX_FRAMES
        );
        assert_eq!(
            size_of::<Spectrum>(),
            32 + 4 * SPECTRUM_BINS * SPECTRUM_MAX_CHANNELS
                + 3 * 4 * SPECTRUM_MAX_CHANNELS
                + 8 * SPECTRUM_BAND_BINS * SPECTRUM_MAX_CHANNELS
        );
        assert_eq!(size_of::<CameraFrame>(), 24 + FRAME_MAX_BYTES);
        assert_eq!(size_of::<WhistleEvent>(), 56);
        assert_eq!(size_of::<RobotPose>(), 40);
        assert_eq!(size_of::<KeypointSet>(), 8 + 17 * 12 + 16 + 16 + 4);
        assert_eq!(size_of::<GestureEvent>(), 32);
        assert_eq!(size_of::<GameStateDecision>(), 32);
        assert_eq!(align_of::<AudioChunk>(), 8);
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_are_none() {
        for &g in Gesture::ALL {
            assert_eq!(Gesture::from_code(g as u8), Some(g));
        }
        assert_eq!(Gesture::from_code(200), None);
        assert_eq!(GameState::from_code(5), Some(GameState::Standby));
        assert_eq!(GameState::from_code(6), None);
        for code in 0..=3 {
            let source = DecisionSource::from_code(code).unwrap();
            assert_eq!(source as u8, code);
            assert!(!source.name().is_empty());
        }
        assert_eq!(DecisionSource::from_code(4), None);
        assert_eq!(PixelFormat::from_code(1), Some(PixelFormat::Yuyv));
        assert_eq!(SampleFormat::from_code(0), None);
        assert_eq!(
            DecisionSource::from_code(3),
            Some(DecisionSource::RolledBack)
        );
    }

    #[test]
    fn audio_channels_are_planar_with_a_fixed_stride() {
        // SAFETY: AudioChunk is plain old data; all-zero is a valid value.
        let mut chunk: Box<AudioChunk> = Box::new(unsafe { core::mem::zeroed() });
        chunk.frames = 4;
        chunk.channels = 2;
        chunk.channel_mut(1).copy_from_slice(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(chunk.samples[AUDIO_MAX_FRAMES + 2], 3.0);
        assert_eq!(chunk.channel(0), &[0.0; 4]);
    }

    #[test]
    fn whistle_rivals_round_trip_and_need_a_direction() {
        let mut e = WhistleEvent {
            azimuth_rad: 0.5,
            direction_confidence: 0.7,
            ..WhistleEvent::default()
        };
        assert_eq!(e.rivals().count(), 0);
        e.set_rivals([(-2.0, 0.9), (3.5, 0.4), (1.0, 1.0)]);
        let r: Vec<(f32, f32)> = e.rivals().collect();
        assert_eq!(r.len(), 2, "{r:?}");
        assert!(
            (r[0].0 + 2.0).abs() < 1e-3 && (r[0].1 - 0.9).abs() < 0.01,
            "{r:?}"
        );
        // 3.5 rad wraps to 3.5 - 2 pi; strengths are clamped to 0-1.
        assert!(
            (r[1].0 - (3.5 - 2.0 * core::f32::consts::PI)).abs() < 1e-3,
            "{r:?}"
        );
        e.set_rivals([(f32::NAN, 0.5), (0.2, 2.0)]);
        let r: Vec<(f32, f32)> = e.rivals().collect();
        assert_eq!(r.len(), 1, "{r:?}");
        assert!((r[0].0 - 0.2).abs() < 1e-3 && r[0].1 == 1.0, "{r:?}");
        // Without a direction there are no rivals either.
        e.direction_confidence = 0.0;
        assert_eq!(e.rivals().count(), 0);
    }
}
