//! The live service without shared memory: [`PoseService::process`] takes one camera frame (its
//! stream, capture time and pixels) and gives the keypoints to publish and, on the frame a
//! gesture is confirmed, its event. `main.rs` only moves frames in and results out.

use refsense_msgs::{CameraFrame, GameStateDecision, GestureEvent};

use crate::frame::{FrameError, FrameView, RegionSpec, Roi, RoiProvider};
use crate::pipeline::{Pose, PosePipeline};
use crate::schedule::{Schedule, ScheduleConfig, Verdict};
use crate::temporal::{TemporalConfig, TemporalFilter};

/// One frame to a pose: [`PosePipeline`] in the service, a stand-in in tests.
pub trait Poser {
    fn pose(&mut self, frame: &FrameView<'_>, roi: Roi) -> anyhow::Result<Pose>;
}

impl Poser for PosePipeline {
    fn pose(&mut self, frame: &FrameView<'_>, roi: Roi) -> anyhow::Result<Pose> {
        self.process(frame, roi)
    }
}

/// Which camera frame this is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameId {
    /// A new stream (capture restarted) starts the 4-frame count afresh.
    pub stream_id: u32,
    pub capture_ns: u64,
}

/// What one frame gave.
// The large variant is the common one: boxing it would allocate for every frame.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum FrameResult {
    /// The frame's bytes are not a frame (bad format or geometry): counted, nothing published.
    Unreadable(FrameError),
    Pose {
        pose: Pose,
        /// Set on the frame at which a gesture reaches the rule's frame count.
        event: Option<GestureEvent>,
    },
    /// The schedule passed over the frame (no signal expected now, or too soon after the last
    /// one looked at): nothing computed, nothing published.
    NotLooked(Verdict),
}

/// Frames processed, skipped for a newer one, unreadable, and passed over by the schedule.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub processed: u64,
    pub skipped: u64,
    pub unreadable: u64,
    /// No referee signal expected ([`Verdict::NotWatching`]).
    pub not_watching: u64,
    /// Above the rate cap ([`Verdict::Paced`]).
    pub paced: u64,
}

/// The referee-gesture service: region, pose, and the temporal rule over one camera stream.
#[derive(Debug)]
pub struct PoseService<P> {
    poser: P,
    region: RegionSpec,
    rule: TemporalFilter,
    schedule: Schedule,
    stream: Option<u32>,
    counts: Counts,
}

impl<P: Poser> PoseService<P> {
    pub fn new(poser: P, region: RegionSpec, temporal: TemporalConfig) -> PoseService<P> {
        PoseService {
            poser,
            region,
            rule: TemporalFilter::new(temporal),
            schedule: Schedule::new(ScheduleConfig::default()),
            stream: None,
            counts: Counts::default(),
        }
    }

    /// Looks at frames only as `config` says ([`crate::schedule`]); by default every frame.
    pub fn with_schedule(mut self, config: ScheduleConfig) -> PoseService<P> {
        self.schedule = Schedule::new(config);
        self
    }

    /// The team's newest decision, for the schedule.
    pub fn decision(&mut self, decision: GameStateDecision) {
        self.schedule.decision(decision);
    }

    /// Why frames are looked at now (`None`: they are not).
    pub fn watching(&self) -> Option<&'static str> {
        self.schedule.watching()
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Of the frames waiting, only the newest is worth processing: a stale frame is worth less
    /// than a fresh one, and a slow robot must not fall further and further behind the camera.
    /// Takes frames from `next` until it has none; counts the skipped ones.
    pub fn newest<T>(&mut self, mut next: impl FnMut() -> Option<T>) -> Option<T> {
        let mut latest = None;
        while let Some(frame) = next() {
            if latest.replace(frame).is_some() {
                self.counts.skipped += 1;
            }
        }
        latest
    }

    /// One camera frame, if the schedule looks at it: region, pose, and the rule (reset first
    /// if the stream changed). An error is the model's (unrecoverable); an unreadable frame is
    /// a result.
    pub fn process(&mut self, id: FrameId, frame: &CameraFrame) -> anyhow::Result<FrameResult> {
        match self.schedule.verdict(id.capture_ns) {
            Verdict::Look => {}
            v @ Verdict::NotWatching => {
                self.counts.not_watching += 1;
                return Ok(FrameResult::NotLooked(v));
            }
            v @ Verdict::Paced => {
                self.counts.paced += 1;
                return Ok(FrameResult::NotLooked(v));
            }
        }
        let view = match FrameView::from_camera(frame) {
            Ok(v) => v,
            Err(e) => {
                self.counts.unreadable += 1;
                return Ok(FrameResult::Unreadable(e));
            }
        };
        self.process_view(id, &view)
    }

    /// [`PoseService::process`] for a frame already checked.
    pub fn process_view(
        &mut self,
        id: FrameId,
        view: &FrameView<'_>,
    ) -> anyhow::Result<FrameResult> {
        if self.stream != Some(id.stream_id) {
            self.rule.reset();
            self.stream = Some(id.stream_id);
        }
        let roi = self.region.roi(view.width, view.height, id.capture_ns);
        let pose = self.poser.pose(view, roi)?;
        self.counts.processed += 1;
        let c = &pose.classification;
        let event = self
            .rule
            .push(c.gesture, c.probability, id.capture_ns)
            .event;
        Ok(FrameResult::Pose { pose, event })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Letterbox;
    use crate::pipeline::Classification;
    use refsense_msgs::{Gesture, PixelFormat};

    /// Answers each frame with the next gesture of a script and records the regions it got.
    struct Script {
        gestures: Vec<Gesture>,
        rois: Vec<Roi>,
    }

    impl Poser for Script {
        fn pose(&mut self, _frame: &FrameView<'_>, roi: Roi) -> anyhow::Result<Pose> {
            self.rois.push(roi);
            let gesture = self.gestures.remove(0);
            let keypoints = [[0.0; 3]; 17];
            Ok(Pose {
                keypoints,
                letterbox: Letterbox::new(roi),
                classification: Classification {
                    features: crate::features::compute(&keypoints),
                    probabilities: [0.0; 4],
                    gesture,
                    probability: 0.9,
                },
            })
        }
    }

    const PIXELS: [u8; 8 * 4 * 3] = [0; 8 * 4 * 3];

    fn view() -> FrameView<'static> {
        FrameView::new(PixelFormat::Rgb24, 8, 4, 24, &PIXELS).unwrap()
    }

    fn service(gestures: Vec<Gesture>) -> PoseService<Script> {
        let script = Script {
            gestures,
            rois: Vec::new(),
        };
        PoseService::new(script, RegionSpec::Full, TemporalConfig::default())
    }

    fn events(s: &mut PoseService<Script>, frames: &[(u32, u64)]) -> Vec<bool> {
        frames
            .iter()
            .map(|&(stream_id, capture_ns)| {
                let id = FrameId {
                    stream_id,
                    capture_ns,
                };
                match s.process_view(id, &view()).unwrap() {
                    FrameResult::Pose { event, .. } => event.is_some(),
                    other => panic!("{other:?}"),
                }
            })
            .collect()
    }

    use refsense_msgs::NS_PER_MS;

    #[test]
    fn a_gesture_counts_on_its_fourth_consecutive_frame_once() {
        let mut s = service(vec![Gesture::Ready; 6]);
        let frames: Vec<_> = (0..6).map(|k| (1, k * 100 * NS_PER_MS)).collect();
        assert_eq!(
            events(&mut s, &frames),
            [false, false, false, true, false, false]
        );
        assert_eq!(s.counts().processed, 6);
    }

    #[test]
    fn a_new_stream_starts_the_count_afresh() {
        let mut s = service(vec![Gesture::Ready; 7]);
        let frames = [
            (1, 0),
            (1, 100 * NS_PER_MS),
            (1, 200 * NS_PER_MS),
            (2, 300 * NS_PER_MS),
            (2, 400 * NS_PER_MS),
            (2, 500 * NS_PER_MS),
            (2, 600 * NS_PER_MS),
        ];
        assert_eq!(
            events(&mut s, &frames),
            [false, false, false, false, false, false, true]
        );
    }

    #[test]
    fn the_region_is_chosen_for_each_frame_size() {
        let mut s = service(vec![Gesture::None]);
        events(&mut s, &[(1, 0)]);
        assert_eq!(s.poser.rois, [Roi::full(8, 4)]);
    }

    #[test]
    fn only_the_newest_waiting_frame_is_kept_and_the_others_are_counted() {
        let mut s = service(vec![]);
        let mut waiting = vec![3, 2, 1];
        assert_eq!(s.newest(|| waiting.pop()), Some(3));
        assert_eq!(s.counts().skipped, 2);
        assert_eq!(s.newest(|| None::<u32>), None);
        assert_eq!(s.counts().skipped, 2);
    }

    fn rgb_frame() -> Box<CameraFrame> {
        let mut frame = Box::new(CameraFrame {
            width: 8,
            height: 4,
            format: PixelFormat::Rgb24 as u32,
            stride: 24,
            bytes_used: 96,
            _reserved: 0,
            data: [0; refsense_msgs::FRAME_MAX_BYTES],
        });
        frame.data[..96].fill(128);
        frame
    }

    #[test]
    fn with_signals_watched_frames_wait_for_standby_and_a_gesture_still_counts_at_5_hz() {
        use crate::schedule::Watch;
        use refsense_msgs::{GameState, GameStateDecision};
        let mut s = service(vec![Gesture::Ready; 12]).with_schedule(ScheduleConfig {
            watch: Watch::Signals,
            rate_hz: 5.0,
        });
        let frame = rgb_frame();
        let at = |k: u64| FrameId {
            stream_id: 1,
            capture_ns: k * 1_000 * NS_PER_MS / 30,
        };
        s.decision(GameStateDecision {
            state: GameState::Playing.code(),
            ..GameStateDecision::default()
        });
        for k in 0..30 {
            assert_eq!(
                s.process(at(k), &frame).unwrap(),
                FrameResult::NotLooked(Verdict::NotWatching)
            );
        }
        assert_eq!(s.watching(), None);
        s.decision(GameStateDecision {
            state: GameState::Standby.code(),
            ..GameStateDecision::default()
        });
        let mut event_at = None;
        for k in 30..60 {
            if let FrameResult::Pose { event: Some(_), .. } = s.process(at(k), &frame).unwrap() {
                event_at.get_or_insert(k);
            }
        }
        // Frames 30, 36, 42, 48 looked at (every sixth of 30 fps): the fourth confirms.
        assert_eq!(event_at, Some(48));
        let c = s.counts();
        assert_eq!((c.processed, c.not_watching, c.paced), (5, 30, 25));
    }

    #[test]
    fn an_unreadable_frame_is_counted_and_not_an_error() {
        let mut s = service(vec![]);
        let frame = CameraFrame {
            width: 8,
            height: 4,
            format: 99,
            stride: 24,
            bytes_used: 0,
            _reserved: 0,
            data: [0; refsense_msgs::FRAME_MAX_BYTES],
        };
        let id = FrameId {
            stream_id: 1,
            capture_ns: 0,
        };
        assert!(matches!(
            s.process(id, &frame).unwrap(),
            FrameResult::Unreadable(FrameError::Format(99))
        ));
        assert_eq!(s.counts().unreadable, 1);
    }
}
