//! Wire formats of the RoboCup SPL and Humanoid Soccer League: the GameController's control
//! packet (`RGme`, SPL v18 and HSL v19: [`League`] says which, and what else differs), the
//! robot's status packet (`RGrt` v4, both leagues) and refsense's own team message (within the
//! league's limit: 128 bytes SPL, 512 bytes HSL).
//!
//! Every parser validates header, version, length and field ranges, returns a typed error and
//! never panics on any input (property-tested on arbitrary bytes and fuzzed in `fuzz/`).
//! Byte layouts follow `../shared/docs/spl-protocol.md`: little-endian and packed.

mod control;
pub mod field;
mod league;
mod status;
mod team;

pub use control::{
    CONTROL_HEADER, CONTROL_PACKET_SIZE, CONTROL_VERSION, CompetitionPhase, CompetitionType,
    ControlError, ControlKind, ControlPacket, Division, GamePhase, KICKING_TEAM_NONE,
    MONITOR_HEADER, Penalty, PlayerInfo, SetPlay, State, TeamColour, TeamInfo, Variant,
    parse_control, parse_control_any,
};
pub use league::{League, UnknownLeague};
pub use status::{STATUS_HEADER, STATUS_PACKET_SIZE, STATUS_VERSION, StatusError, StatusPacket};
pub use team::{
    GestureAnnouncement, GestureKind, MAX_RELAYED, MAX_RELAYED_MESSAGE_BYTES, NO_RIVAL, Relayed,
    RelayedSighting, RobotStatus, TEAM_MESSAGE_MAGIC, TEAM_MESSAGE_VERSION, TeamMessage,
    TeamMessageError, TimeReference, WhistleAnnouncement, WhistleSource, to_mm, to_mrad,
};

/// Players per team in the packet (`MAX_NUM_PLAYERS`); player numbers are 1..=20.
pub const MAX_NUM_PLAYERS: usize = 20;
/// UDP port the GameController broadcasts control packets to.
pub const CONTROL_PORT: u16 = 3838;
/// UDP port of the GameController that status packets go to (unicast).
pub const STATUS_PORT: u16 = 3939;
/// Team messages go to `TEAM_PORT_BASE + team number` (broadcast only).
pub const TEAM_PORT_BASE: u16 = 10000;
/// The SPL's limit (`League::Spl2025.team_message_max_bytes()`): larger team messages score
/// the team 0 goals.
pub const TEAM_MESSAGE_MAX_BYTES: usize = 128;

/// The UDP port of a team's messages.
pub fn team_port(team_number: u8) -> u16 {
    TEAM_PORT_BASE + u16::from(team_number)
}

pub(crate) fn u16_le(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

pub(crate) fn i16_le(b: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([b[at], b[at + 1]])
}

pub(crate) fn f32_le(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

pub(crate) fn i32_le(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
