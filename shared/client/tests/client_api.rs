//! The Rust API over real iceoryx2 services on an isolated prefix: the wake-up descriptor fires
//! for each topic and is quiet once polled; values come with their header's times; the
//! decision kept for late joiners arrives once its publisher updates its connections; a pose reaches `robot/pose` stamped by
//! the robot stage; a bad pose is refused and nothing is published.

use std::os::fd::AsRawFd as _;
use std::time::Duration;

use refsense_client::{
    Client, ClientError, GameStateDecision, GestureEvent, Header, RobotPose, WhistleEvent,
};
use refsense_msgs::Stage;
use refsense_tests::isolate;
use refsense_transport::Transport;

fn readable(client: &Client) -> bool {
    let mut pfd = libc_pollfd(client.wakeup_fd().as_raw_fd());
    // SAFETY: one valid pollfd, zero timeout.
    unsafe { libc::poll(&mut pfd, 1, 0) > 0 }
}

fn libc_pollfd(fd: i32) -> libc::pollfd {
    libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    }
}

#[test]
fn events_wake_the_descriptor_arrive_stamped_and_poses_are_published() {
    let _prefix = isolate("client-api");
    let transport = Transport::new("test-client-api").unwrap();
    let mut decisions = transport.publisher::<GameStateDecision>().unwrap();
    let mut whistles = transport.publisher::<WhistleEvent>().unwrap();
    let mut gestures = transport.publisher::<GestureEvent>().unwrap();
    let poses = transport.subscriber::<RobotPose>().unwrap();

    // A decision published before the client connects: kept for late joiners.
    decisions
        .publish(Header::captured(1_000, 1), Stage::TeamComms, 2_000, |d| {
            *d = GameStateDecision {
                state: 2,
                ..GameStateDecision::default()
            }
        })
        .unwrap();
    let mut client = Client::connect("test-client").unwrap();
    // team-comms does this every cycle (at most 100 ms apart).
    decisions.update_connections();
    assert!(
        client.wait(Some(Duration::from_secs(2))).unwrap(),
        "woken by the kept decision"
    );
    let d = client
        .poll_decision()
        .expect("the decision kept for late joiners");
    assert_eq!(d.value.state, 2);
    assert_eq!(d.capture_ns, 1_000);
    assert_eq!(client.latest_decision(), Some(&d));
    assert!(!readable(&client), "nothing new yet");
    assert!(
        !client.wait(Some(Duration::from_millis(20))).unwrap(),
        "a timeout"
    );

    whistles
        .publish(
            Header::captured(5_000, 1),
            Stage::WhistleInference,
            6_000,
            |w| {
                *w = WhistleEvent {
                    confidence: 0.9,
                    kind: WhistleEvent::ONSET,
                    ..WhistleEvent::default()
                }
            },
        )
        .unwrap();
    assert!(
        client.wait(Some(Duration::from_secs(2))).unwrap(),
        "woken by the whistle"
    );
    let w = client.poll_whistle().expect("the whistle");
    assert_eq!(w.value.confidence, 0.9);
    assert_eq!(w.capture_ns, 5_000);
    assert!(
        w.published_ns >= 6_000 && w.received_ns >= w.published_ns,
        "{w:?}"
    );
    assert!(w.latency_ns() >= w.transport_ns());
    assert!(client.poll_whistle().is_none());
    assert!(!readable(&client), "quiet once polled");

    for g in [2u8, 3] {
        gestures
            .publish(
                Header::captured(7_000, 1),
                Stage::PoseInference,
                7_000,
                |e| {
                    *e = GestureEvent {
                        gesture: g,
                        ..GestureEvent::default()
                    }
                },
            )
            .unwrap();
    }
    for state in [1u8, 3] {
        decisions
            .publish(Header::captured(8_000, 1), Stage::TeamComms, 8_000, |d| {
                *d = GameStateDecision {
                    state,
                    ..GameStateDecision::default()
                }
            })
            .unwrap();
    }
    assert!(readable(&client));
    let order: Vec<u8> = std::iter::from_fn(|| client.poll_gesture())
        .map(|g| g.value.gesture)
        .collect();
    assert_eq!(order, [2, 3], "gestures in order, none lost");
    assert_eq!(
        client.poll_decision().map(|d| d.value.state),
        Some(3),
        "only the newest"
    );
    assert!(client.poll_decision().is_none());
    assert_eq!(client.latest_decision().map(|d| d.value.state), Some(3));
    assert!(!readable(&client));

    let pose = RobotPose {
        x_m: -2.0,
        theta_rad: 1.0,
        confidence: 0.8,
        ..RobotPose::default()
    };
    client.publish_pose(&pose).unwrap();
    let got = poses.receive().expect("the pose on robot/pose");
    assert_eq!(*got.payload(), pose);
    assert_eq!(
        got.header().stages().last().map(|s| s.stage()),
        Some(Some(Stage::Robot))
    );
    let bad = RobotPose {
        theta_rad: f32::NAN,
        ..pose
    };
    assert!(matches!(
        client.publish_pose(&bad),
        Err(ClientError::InvalidPose {
            field: "theta_rad",
            ..
        })
    ));
    assert!(
        poses.receive().is_none(),
        "nothing published for a bad pose"
    );
    let stats = client.stats();
    assert_eq!(
        (
            stats.decisions,
            stats.whistles,
            stats.gestures,
            stats.poses_published,
            stats.poses_invalid,
            stats.lost
        ),
        (3, 1, 2, 1, 1, 0)
    );
}
