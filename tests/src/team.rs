//! Team messages as a teammate would send them (team-comms' tests on the wire and in-process).

use refsense_spl::{TeamMessage, TimeReference, WhistleAnnouncement};

/// A message of `player` of `team` announcing a whistle `offset_ms` from its send time, heard
/// on all four microphones with `confidence`; no gesture, no status (add them to the result).
pub fn whistle_message(
    team: u8,
    player: u8,
    counter: u16,
    offset_ms: i32,
    confidence: f32,
) -> TeamMessage {
    TeamMessage {
        player_number: player,
        team_number: team,
        counter,
        time_reference: TimeReference::SendTime,
        whistle: Some(WhistleAnnouncement {
            offset_ms,
            confidence,
            channels_voted: 4,
            channels_used: 4,
            source: None,
            relayed: Default::default(),
        }),
        gesture: None,
        status: None,
    }
}
