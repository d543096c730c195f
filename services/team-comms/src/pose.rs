//! The robot's own field pose (`robot/pose`, from its localisation): fresh, stale or absent.
//! The whistle gate turns head-frame azimuths into field bearings with it, the gesture policy
//! takes the kick-in side from its heading, and status packets and team messages report it.
//! Without a fresh, confident pose every user falls back (logged once per change, so a robot
//! whose localisation is lost says so).

use refsense_msgs::RobotPose;

use crate::config::FieldConfig;
use crate::time::NS_PER_MS;

/// What the robot knows about its pose right now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseState {
    /// Nothing was ever published on `robot/pose`.
    Absent,
    /// The last pose is older than `field.pose_max_age_ms` or below its confidence floor.
    Stale,
    Fresh,
}

#[derive(Debug, Clone)]
pub struct PoseTracker {
    max_age_ms: u64,
    min_confidence: f32,
    /// The latest pose and its local arrival time.
    pose: Option<(RobotPose, u64)>,
    /// The state last logged, so a change is logged once.
    logged: Option<PoseState>,
}

impl PoseTracker {
    pub fn new(config: &FieldConfig) -> PoseTracker {
        PoseTracker {
            max_age_ms: config.pose_max_age_ms,
            min_confidence: config.min_pose_confidence,
            pose: None,
            logged: None,
        }
    }

    pub fn set(&mut self, now_ns: u64, pose: RobotPose) {
        self.pose = Some((pose, now_ns));
    }

    pub fn state(&self, now_ns: u64) -> PoseState {
        match &self.pose {
            None => PoseState::Absent,
            Some((p, at)) => {
                if p.is_usable()
                    && p.confidence >= self.min_confidence
                    && now_ns <= at + self.max_age_ms * NS_PER_MS
                {
                    PoseState::Fresh
                } else {
                    PoseState::Stale
                }
            }
        }
    }

    /// The pose when it is fresh; logs once whenever that changes.
    pub fn fresh(&mut self, now_ns: u64) -> Option<RobotPose> {
        let state = self.state(now_ns);
        if self.logged != Some(state) {
            match state {
                PoseState::Fresh => tracing::info!(
                    "robot/pose fresh: whistle bearings are checked against the field"
                ),
                PoseState::Stale => tracing::warn!(
                    max_age_ms = self.max_age_ms,
                    min_confidence = self.min_confidence,
                    "robot/pose stale or unsure: falling back to the whistle's distance and the configured heading"
                ),
                PoseState::Absent => tracing::info!(
                    "no robot/pose yet: whistles are checked by distance only; kick-ins use the configured heading"
                ),
            }
            self.logged = Some(state);
        }
        (state == PoseState::Fresh).then(|| self.pose.expect("fresh implies a pose").0)
    }

    /// The fresh pose, or `heading_rad` at the field centre (status packets, kick-in side)
    /// when the robot's software publishes none.
    pub fn fresh_or_default(&mut self, now_ns: u64, heading_rad: f32) -> RobotPose {
        self.fresh(now_ns).unwrap_or(RobotPose {
            theta_rad: heading_rad,
            ball_age_s: -1.0,
            ..RobotPose::default()
        })
    }

    /// The head's heading in the field frame (torso heading + head yaw): where "left" in the
    /// camera image points; `heading_rad` without a fresh pose.
    pub fn head_heading_rad(&mut self, now_ns: u64, heading_rad: f32) -> f32 {
        self.fresh(now_ns)
            .map_or(heading_rad, |p| p.theta_rad + p.head_yaw_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresh_then_stale_by_age_and_confidence() {
        let mut t = PoseTracker::new(&FieldConfig::default());
        assert_eq!(t.state(0), PoseState::Absent);
        let pose = RobotPose {
            y_m: 2.0,
            confidence: 0.9,
            ..RobotPose::default()
        };
        t.set(0, pose);
        assert_eq!(t.state(NS_PER_MS), PoseState::Fresh);
        assert_eq!(t.fresh(NS_PER_MS), Some(pose));
        let later = 10_000 * NS_PER_MS;
        assert_eq!(t.state(later), PoseState::Stale);
        assert_eq!(t.fresh_or_default(later, 1.0).theta_rad, 1.0);
        t.set(
            later,
            RobotPose {
                confidence: 0.1,
                ..pose
            },
        );
        assert_eq!(t.state(later), PoseState::Stale);
    }
}
