//! One `Waiter` over a topic and UDP sockets: a datagram wakes a blocked wait and names its
//! socket, a published sample names its subscriber, and nothing ready is a timeout.
//! One test in this file: it sets the iceoryx2 prefix in the process environment.

use std::net::UdpSocket;
use std::time::Duration;

use refsense_msgs::{Header, Stage, WhistleEvent};
use refsense_transport::{PREFIX_ENV, Transport, WaitableSocket, Waiter, Wake};

/// Long enough never to be hit on a loaded machine: the test checks what wakes, not how fast.
const PATIENCE: Duration = Duration::from_secs(20);

fn send_later(to: std::net::SocketAddr, bytes: &'static [u8]) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        let sender = UdpSocket::bind("127.0.0.1:0").expect("bind a sender");
        sender.send_to(bytes, to).expect("send a datagram");
    })
}

#[test]
fn a_udp_datagram_or_a_sample_wakes_the_wait_and_says_which_attachment_fired() {
    let prefix = format!("rstransport{}_", std::process::id());
    // SAFETY: the only test in this binary, and it sets the variable before any thread starts.
    unsafe { std::env::set_var(PREFIX_ENV, &prefix) };
    let transport = Transport::new("transport-wait-test").unwrap();
    let whistles = transport.subscriber::<WhistleEvent>().unwrap();
    let mut publisher = transport.publisher::<WhistleEvent>().unwrap();
    let control = WaitableSocket::new(UdpSocket::bind("127.0.0.1:0").unwrap());
    let team = WaitableSocket::from(UdpSocket::bind("127.0.0.1:0").unwrap());

    let waiter = Waiter::new().unwrap();
    let on_whistle = waiter.attach(&whistles).unwrap();
    let on_control = waiter.attach_socket(&control).unwrap();
    let on_team = waiter.attach_socket(&team).unwrap();

    assert!(matches!(
        waiter.wait(Duration::from_millis(20)).unwrap(),
        Wake::Timeout
    ));

    // A datagram sent while the wait blocks wakes it, and only its socket fired.
    let sender = send_later(team.local_addr().unwrap(), b"team message");
    let Wake::Ready(fired) = waiter.wait(PATIENCE).unwrap() else {
        panic!("a datagram should wake the wait");
    };
    sender.join().unwrap();
    assert!(fired.contains(&on_team));
    assert!(!fired.contains(&on_control) && !fired.contains(&on_whistle));
    assert_eq!((fired.sockets(), fired.topics()), (1, 0));
    let mut buf = [0u8; 64];
    let (n, _) = team.recv_from(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"team message");
    // Read, so nothing is ready any more.
    assert!(matches!(
        waiter.wait(Duration::from_millis(20)).unwrap(),
        Wake::Timeout
    ));

    // A published sample wakes the subscriber's attachment; its wake-up is cleared for us.
    publisher
        .publish(Header::captured(1, 0), Stage::WhistleInference, 1, |e| {
            *e = WhistleEvent {
                confidence: 0.9,
                ..WhistleEvent::default()
            }
        })
        .unwrap();
    let Wake::Ready(fired) = waiter.wait(PATIENCE).unwrap() else {
        panic!("a sample should wake the wait");
    };
    assert!(fired.contains(&on_whistle) && !fired.contains(&on_team));
    assert_eq!((fired.sockets(), fired.topics()), (0, 1));
    let sample = whistles.receive().expect("the sample that woke us");
    assert_eq!(sample.payload().confidence, 0.9);
    assert_eq!(sample.header().seq, 0);
    assert_eq!(
        sample.header().stages()[0].stage(),
        Some(Stage::WhistleInference)
    );
    drop(sample);
    assert!(whistles.receive().is_none());
    assert!(matches!(
        waiter.wait(Duration::from_millis(20)).unwrap(),
        Wake::Timeout
    ));

    // A detached socket no longer wakes the wait.
    drop(on_team);
    let sender = send_later(team.local_addr().unwrap(), b"ignored");
    sender.join().unwrap();
    assert!(matches!(
        waiter.wait(Duration::from_millis(50)).unwrap(),
        Wake::Timeout
    ));
    drop(on_control);
}
