//! team-comms: the GameController (SPL 2025 or HSL 2026, `league`) and team communication for
//! one robot. The logic is [`TeamComms`], a plain struct driven by [`TeamComms::process`] that
//! routes each input to the policy owning it (`gc`, `whistle`, `gesture`, `outbox`,
//! `decision`, `pose`; `league` says what the league changes); `run` wires it to UDP and
//! iceoryx2, `decode` prints packets as JSON.

pub mod budget;
pub mod clock;
pub mod config;
pub mod consensus;
pub mod decision;
pub mod decode;
pub mod gc;
pub mod gesture;
mod hooks;
pub mod league;
pub mod outbox;
pub mod pose;
pub mod run;
pub mod service;
pub mod time;
pub mod trust;
pub mod whistle;
pub mod whistle_source;

pub use config::Config;
pub use gesture::our_team_kicks;
pub use service::{Input, Output, Stats, TeamComms};
