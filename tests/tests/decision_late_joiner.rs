//! A behaviour that connects (or restarts) while the game stands still gets team-comms'
//! current decision within a cycle, not at the next change: `team/decision` keeps history 1,
//! but iceoryx2 0.10 hands it to a new subscriber only when the publisher acts, and team-comms
//! publishes only on change. Its loop calls `Publisher::update_connections` every cycle
//! (<= 100 ms); this test is what asserts that call, across processes, with a GameController on
//! loopback whose state never changes.

use std::time::Duration;

use refsense_msgs::{GameState, GameStateDecision};
use refsense_spl::State;
use refsense_tests::pipeline::{Fixture, GameController, Options};
use refsense_tests::{isolate, wait_for};
use refsense_transport::Transport;

#[test]
fn a_subscriber_joining_after_the_last_change_gets_the_decision_within_a_cycle() {
    let _prefix = isolate("decision-late-joiner");
    let f = Fixture::new(&Options::default());
    let _gc = GameController::start(&f, State::Set);
    let _team_comms = f.start_team_comms();

    // The first subscriber sees team-comms' one and only publication: SET.
    let first = Transport::new("test-first-behaviour").unwrap();
    let early = first.subscriber::<GameStateDecision>().unwrap();
    let d = wait_for(Duration::from_secs(20), || {
        early.receive().map(|s| *s.payload())
    })
    .expect("the GameController's SET as a decision");
    assert_eq!(d.gc_state, GameState::Set.code());
    // Nothing changes from here on: the GameController keeps saying SET.
    std::thread::sleep(Duration::from_millis(500));

    for join in 0..3 {
        let behaviour = Transport::new(&format!("test-late-behaviour-{join}")).unwrap();
        let late = behaviour.subscriber::<GameStateDecision>().unwrap();
        // A cycle is <= 100 ms; 2 s leaves room for a loaded machine, not for a change.
        let got = wait_for(Duration::from_secs(2), || {
            late.receive().map(|s| *s.payload())
        })
        .unwrap_or_else(|| panic!("late joiner {join}: no decision within 2 s"));
        assert_eq!(got, d, "late joiner {join} gets the current decision");
        assert!(
            early.receive().is_none(),
            "the first subscriber gets no repeat: nothing was published again"
        );
    }
}
