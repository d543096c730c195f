//! Test and demo hooks of `team-comms run`, off unless configured (`[test]`): simulated receive
//! loss, and whistle, gesture and pose events injected as JSON lines on a loopback UDP port
//! (the config refuses any other address). Nothing here can end the service.

use anyhow::{Context, Result};
use refsense_msgs::{Gesture, GestureEvent, Header, RobotPose, WhistleEvent};
use serde::Deserialize;

use crate::time::NS_PER_MS as MS;

/// Simulated receive loss (test hook): xorshift64*, deterministic per seed.
#[derive(Debug)]
pub(crate) struct Loss {
    probability: f64,
    state: u64,
}

impl Loss {
    pub(crate) fn new(probability: f64, seed: u64) -> Loss {
        Loss {
            probability,
            state: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
        }
    }

    pub(crate) fn drop_next(&mut self) -> bool {
        if self.probability <= 0.0 {
            return false;
        }
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        let r = self.state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        (r as f64 / (1u64 << 53) as f64) < self.probability
    }
}

/// What an injected line becomes: an own whistle or gesture (with the latency header a real
/// sample would carry), or the robot's pose.
#[derive(Debug)]
pub(crate) enum Injection {
    Whistle(Header, WhistleEvent),
    Gesture(Header, GestureEvent),
    Pose(RobotPose),
}

/// A whistle or gesture injected as a JSON line over loopback UDP (tests, demo).
#[derive(Debug, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Injected {
    Whistle {
        #[serde(default)]
        age_ms: u64,
        confidence: f32,
        #[serde(default = "all_four_channels")]
        channels_voted: u8,
        #[serde(default = "all_four_channels")]
        channels_used: u8,
        /// Head-frame direction, degrees counter-clockwise; absent = no direction.
        #[serde(default)]
        azimuth_deg: Option<f32>,
        #[serde(default)]
        distance_m: Option<f32>,
    },
    /// The robot's field pose, as its software would publish on `robot/pose`.
    Pose {
        x_m: f32,
        y_m: f32,
        theta_rad: f32,
        #[serde(default = "full")]
        confidence: f32,
        #[serde(default)]
        head_yaw_rad: f32,
    },
    Gesture {
        kind: String,
        #[serde(default)]
        age_ms: u64,
        probability: f32,
    },
}

fn all_four_channels() -> u8 {
    4
}

fn full() -> f32 {
    1.0
}

pub(crate) fn injected_event(line: &[u8], now_ns: u64) -> Result<Injection> {
    let injected: Injected = serde_json::from_slice(line).context("invalid injected event")?;
    Ok(match injected {
        Injected::Whistle {
            age_ms,
            confidence,
            channels_voted,
            channels_used,
            azimuth_deg,
            distance_m,
        } => {
            let start_ns = now_ns.saturating_sub(age_ms.saturating_mul(MS));
            let e = WhistleEvent {
                start_ns,
                end_ns: now_ns,
                confidence,
                channel_mask: ((1u16 << channels_voted.min(8)) - 1) as u8,
                channels_used,
                azimuth_rad: azimuth_deg.map_or(0.0, f32::to_radians),
                direction_confidence: if azimuth_deg.is_some() { 1.0 } else { 0.0 },
                distance_m: distance_m.unwrap_or(0.0),
                ..WhistleEvent::default()
            };
            Injection::Whistle(Header::captured(start_ns, 0), e)
        }
        Injected::Gesture {
            kind,
            age_ms,
            probability,
        } => {
            let gesture = Gesture::ALL
                .iter()
                .copied()
                .find(|g| g.name() == kind)
                .with_context(|| format!("unknown gesture {kind:?}"))?;
            let first = now_ns.saturating_sub(age_ms.saturating_mul(MS));
            let e = GestureEvent {
                first_frame_ns: first,
                last_frame_ns: now_ns,
                frames: 4,
                probability,
                gesture: gesture as u8,
                _reserved: [0; 7],
            };
            Injection::Gesture(Header::captured(first, 0), e)
        }
        Injected::Pose {
            x_m,
            y_m,
            theta_rad,
            confidence,
            head_yaw_rad,
        } => Injection::Pose(RobotPose {
            x_m,
            y_m,
            theta_rad,
            confidence,
            head_yaw_rad,
            ball_age_s: -1.0,
            ..RobotPose::default()
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_loss_drops_about_the_configured_fraction() {
        let mut l = Loss::new(0.3, 42);
        let dropped = (0..10_000).filter(|_| l.drop_next()).count();
        assert!((2_700..3_300).contains(&dropped), "{dropped}");
    }

    #[test]
    fn injected_lines_become_events() {
        let e = injected_event(br#"{"whistle":{"confidence":0.9}}"#, 1_000 * MS).unwrap();
        assert!(matches!(e, Injection::Whistle(_, w) if w.channel_mask == 0b1111));
        let e = injected_event(
            br#"{"gesture":{"kind":"ready","probability":0.8,"age_ms":100}}"#,
            1_000 * MS,
        )
        .unwrap();
        assert!(matches!(e, Injection::Gesture(_, g) if g.first_frame_ns == 900 * MS));
        assert!(injected_event(br#"{"gesture":{"kind":"wave","probability":0.8}}"#, 0).is_err());
        // Nothing injected ends the service (only SIGTERM/SIGINT do).
        assert!(injected_event(br#""stop""#, 0).is_err());
        // Ages that overflow are clamped to the start of the clock.
        let e = injected_event(
            br#"{"gesture":{"kind":"ready","probability":0.8,"age_ms":18446744073709551615}}"#,
            1_000 * MS,
        )
        .unwrap();
        assert!(matches!(e, Injection::Gesture(_, g) if g.first_frame_ns == 0));
    }
}
