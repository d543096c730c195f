//! `refsense_msgs::GameState` (in the decision payload) and `refsense_spl::State` (the control
//! packet) are two enums for one fact: the GameController's state codes. This ties them.

use refsense_msgs::GameState;
use refsense_spl::State;

#[test]
fn every_control_packet_state_has_the_same_code_and_name_in_the_decision_payload() {
    for &state in State::ALL {
        let msg = GameState::from_code(state.code())
            .unwrap_or_else(|| panic!("{state:?} (code {}) missing in msgs", state.code()));
        assert_eq!(msg as u8, state.code());
        assert!(
            msg.name().eq_ignore_ascii_case(state.name()),
            "{msg:?} is named {} in msgs and {} in spl",
            msg.name(),
            state.name()
        );
    }
}

#[test]
fn the_decision_payload_has_no_state_the_control_packet_lacks() {
    for code in 0..=u8::MAX {
        assert_eq!(
            GameState::from_code(code).is_some(),
            State::from_code(code).is_some(),
            "code {code}"
        );
    }
}
