//! Is a whistle ours? The robot's pose (from `robot/pose`, see [`crate::pose`]) turns a
//! whistle's head-frame azimuth into a field bearing; [`refsense_spl::field::WhistleGate`]
//! tests bearings and distances against the own field. A whistle that this robot's own
//! confident bearing and distance put on the next field is dropped before it is announced or
//! counted. Every announced whistle carries the sender's sighting, confident or not; when the
//! team's sightings of one whistle put it off our field (the posterior of
//! [`refsense_spl::field::TeamModel`]), they cancel the team's agreement. Without a fresh pose
//! the test falls back to the distance alone.

use refsense_msgs::{RobotPose, WhistleEvent};
use refsense_spl::field::{Field, Sighting, WhistleGate, WhistleVerdict};

use crate::config::FieldConfig;

#[derive(Debug, Clone)]
pub struct WhistleSources {
    config: FieldConfig,
    gate: WhistleGate,
}

impl WhistleSources {
    pub fn new(config: FieldConfig) -> WhistleSources {
        let field = Field {
            length_m: config.length_m,
            width_m: config.width_m,
            border_m: config.border_m,
        };
        let mut gate = WhistleGate::new(field);
        gate.margin_m = config.margin_m;
        gate.distance_tolerance = config.distance_tolerance;
        gate.min_direction_confidence = config.min_direction_confidence;
        gate.team.min_ours = config.team_min_ours;
        gate.team.rival_right = config.team_rival_right;
        gate.team.bearing_range_m = config.team_bearing_range_m;
        gate.team.sure_ours = config.team_sure_ours;
        gate.team.hold_s = config.team_hold_ms as f32 / 1000.0;
        if config.max_distance_m > 0.0 {
            gate.max_distance_m = config.max_distance_m;
        }
        WhistleSources { config, gate }
    }

    /// This robot's sighting of its own whistle event in the field frame, when its pose is
    /// fresh (`pose`) and the event has a direction (with its confidence).
    pub fn own_sighting(&self, pose: Option<RobotPose>, e: &WhistleEvent) -> Option<Sighting> {
        let pose = pose?;
        self.gate.sighting(
            (pose.x_m, pose.y_m, pose.theta_rad + pose.head_yaw_rad),
            e.azimuth(),
            e.rivals().map(|(az, _)| az),
            e.direction_confidence,
            e.distance(),
        )
    }

    /// Whether this robot's own whistle is ours, with the sighting that said so.
    pub fn judge_own(
        &self,
        pose: Option<RobotPose>,
        e: &WhistleEvent,
    ) -> (WhistleVerdict, Option<Sighting>) {
        if !self.config.enabled {
            return (WhistleVerdict::Ours, None);
        }
        let sighting = self.own_sighting(pose, e);
        (self.gate.check(sighting.as_ref(), e.distance()), sighting)
    }

    /// A teammate's sighting, tested on its own.
    pub fn judge_teammate(&self, s: &Sighting) -> WhistleVerdict {
        if !self.config.enabled {
            return WhistleVerdict::Ours;
        }
        self.gate.check(Some(s), s.distance_m)
    }

    /// The team's call on its sightings of one whistle so far (two or more must place it on
    /// our field): `None` while it is unsure and the hold is not over (`hold_over`).
    pub fn call_team(&self, sightings: &[Sighting], hold_over: bool) -> Option<WhistleVerdict> {
        if !self.config.enabled {
            return Some(WhistleVerdict::Ours);
        }
        self.gate.call_team(sightings, hold_over)
    }

    /// The gate the configuration makes: its field, tolerances and team model.
    pub fn gate(&self) -> &WhistleGate {
        &self.gate
    }

    /// How long an unsure team waits for more sightings after a whistle's start, ms.
    pub fn hold_ms(&self) -> u64 {
        self.config.team_hold_ms
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::PoseTracker;
    use crate::time::NS_PER_MS as MS;

    fn pose(x: f32, y: f32, theta: f32) -> RobotPose {
        RobotPose {
            x_m: x,
            y_m: y,
            theta_rad: theta,
            confidence: 0.9,
            ..RobotPose::default()
        }
    }

    fn whistle(azimuth_deg: f32, distance_m: f32) -> WhistleEvent {
        WhistleEvent {
            confidence: 0.9,
            azimuth_rad: azimuth_deg.to_radians(),
            direction_confidence: 0.8,
            distance_m,
            ..WhistleEvent::default()
        }
    }

    #[test]
    fn pose_and_bearing_reject_the_next_field_and_keep_our_referee() {
        let w = WhistleSources::new(FieldConfig::default());
        // Robot at (0, 2) facing +x; a whistle to its left (+y) 8 m away is beyond the side
        // line (1.7 m + border + margin away); 1.5 m away it is ours.
        let p = Some(pose(0.0, 2.0, 0.0));
        assert!(matches!(
            w.judge_own(p, &whistle(90.0, 8.0)).0,
            WhistleVerdict::NotOurs(_)
        ));
        assert_eq!(w.judge_own(p, &whistle(90.0, 1.5)).0, WhistleVerdict::Ours);
        // The same 8 m straight ahead (toward the far goal, 5.2 m + 0.5 away): within the
        // estimate's tolerance, kept.
        assert_eq!(w.judge_own(p, &whistle(0.0, 8.0)).0, WhistleVerdict::Ours);
    }

    #[test]
    fn a_stale_pose_falls_back_to_distance() {
        let w = WhistleSources::new(FieldConfig::default());
        let mut t = PoseTracker::new(&FieldConfig::default());
        t.set(0, pose(0.0, 2.0, 0.0));
        let later = 10_000 * MS;
        let p = t.fresh(later);
        assert_eq!(p, None);
        // 8 m is within the field's reach by distance alone.
        assert_eq!(w.judge_own(p, &whistle(90.0, 8.0)).0, WhistleVerdict::Ours);
        assert!(matches!(
            w.judge_own(p, &whistle(90.0, 30.0)).0,
            WhistleVerdict::NotOurs(_)
        ));
    }

    #[test]
    fn no_direction_no_bearing_test() {
        let w = WhistleSources::new(FieldConfig::default());
        let p = Some(pose(0.0, 2.0, 0.0));
        let mut e = whistle(90.0, 8.0);
        e.direction_confidence = 0.0;
        assert!(w.own_sighting(p, &e).is_none());
        assert_eq!(w.judge_own(p, &e).0, WhistleVerdict::Ours);
    }

    #[test]
    fn disabled_accepts_everything() {
        let w = WhistleSources::new(FieldConfig {
            enabled: false,
            ..FieldConfig::default()
        });
        assert_eq!(
            w.judge_own(Some(pose(0.0, 2.0, 0.0)), &whistle(90.0, 30.0))
                .0,
            WhistleVerdict::Ours
        );
    }
}
