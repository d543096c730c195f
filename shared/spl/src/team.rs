//! refsense's team message: a compact, versioned announcement of referee signals (whistle,
//! gesture) and an optional small robot status. At most 48 bytes without relayed sightings (the
//! SPL's 128-byte limit), at most 296 with them (the HSL's 512-byte limit: only HSL robots
//! send them).
//!
//! Layout v1 (little-endian, packed):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 2 | magic `RF` |
//! | 2 | 1 | version = 1 |
//! | 3 | 1 | player number 1..=20 |
//! | 4 | 1 | team number (not 255) |
//! | 5 | 1 | flags: bit 0 whistle, bit 1 gesture, bit 2 status, bit 3 times refer to a GameController packet, bit 4 whistle source (only with bit 0), bit 5 relayed sightings (only with bit 0), bit 6 every whistle source (own and relayed) carries rival bearings (only with bit 4 or 5); bit 7 0 |
//! | 6 | 2 | message counter (per robot, wraps) |
//! | 8 | 1 | reference packet number (bit 3 set), else 0 |
//! | 9.. | 10 | whistle: start offset ms i32, confidence f32 [0,1], channels voted u8, channels used u8 (voted <= used <= 8) |
//! | .. | 8 (+4) | whistle source: x mm i16, y mm i16, field bearing mrad i16 [-3142, 3142], distance 0.1 m u8 (0 unknown), bearing confidence u8; with bit 6 then 2 rival field bearings mrad i16 (the direction finder's next-best directions, strongest first; -32768 = none) |
//! | .. | 1 + (9 or 13) n | relayed sightings: n (1..=19), then per teammate: player u8 (1..=20, not the sender, each once) and a whistle source as above (with its rivals with bit 6): where the sender's teammates heard the same whistle from, as the sender holds them |
//! | .. | 9 | gesture: first-frame offset ms i32, probability f32 [0,1], kind u8 (1 ready, 2 kick-in for the sender's team, 3 kick-in for the opponent) |
//! | .. | 8 | status: x mm i16, y mm i16, theta mrad i16, fallen u8 0/1, ball age 0.1 s u8 (255 = never / older) |
//!
//! Times are offsets in ms from a reference event every teammate also observed: the arrival of
//! GameController packet number N (bit 3 set), or, when the sender has no recent GameController
//! packet, the moment the message was sent (receivers then use their arrival time).

use crate::field::{Sighting, wrap_pi};
use crate::{MAX_NUM_PLAYERS, f32_le, i16_le, i32_le, u16_le};

pub const TEAM_MESSAGE_MAGIC: [u8; 2] = *b"RF";
pub const TEAM_MESSAGE_VERSION: u8 = 1;

const HEADER_SIZE: usize = 9;
const WHISTLE_SIZE: usize = 10;
const GESTURE_SIZE: usize = 9;
const STATUS_SIZE: usize = 8;
const SOURCE_SIZE: usize = 8;
/// A whistle source's rival bearings (flag bit 6).
const RIVALS_SIZE: usize = 4;
/// The wire's "no rival".
pub const NO_RIVAL: i16 = i16::MIN;

/// One whistle source's size on the wire, with or without rival bearings (flag bit 6).
const fn source_size(rivals: bool) -> usize {
    if rivals {
        SOURCE_SIZE + RIVALS_SIZE
    } else {
        SOURCE_SIZE
    }
}
/// Relayed sightings a message can carry (every other player of a 20-player team).
pub const MAX_RELAYED: usize = 19;
/// The largest message with every section and every relayed sighting: a league whose limit is
/// below it (the SPL's 128 bytes) never relays.
pub const MAX_RELAYED_MESSAGE_BYTES: usize = HEADER_SIZE
    + WHISTLE_SIZE
    + source_size(true)
    + 1
    + (1 + source_size(true)) * MAX_RELAYED
    + GESTURE_SIZE
    + STATUS_SIZE;
const FLAG_WHISTLE: u8 = 1;
const FLAG_GESTURE: u8 = 2;
const FLAG_STATUS: u8 = 4;
const FLAG_GC_REFERENCE: u8 = 8;
const FLAG_WHISTLE_SOURCE: u8 = 16;
const FLAG_RELAYED: u8 = 32;
const FLAG_RIVALS: u8 = 64;
const KNOWN_FLAGS: u8 = FLAG_WHISTLE
    | FLAG_GESTURE
    | FLAG_STATUS
    | FLAG_GC_REFERENCE
    | FLAG_WHISTLE_SOURCE
    | FLAG_RELAYED
    | FLAG_RIVALS;
const MAX_CHANNELS: u8 = 8;

/// Why a team message was rejected (or cannot be encoded).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TeamMessageError {
    #[error("too short: {got} bytes, a team message has at least {HEADER_SIZE}")]
    TooShort { got: usize },
    #[error("not a refsense team message (magic {got:?})")]
    WrongMagic { got: [u8; 2] },
    #[error("unsupported team message version {got}, expected {TEAM_MESSAGE_VERSION}")]
    WrongVersion { got: u8 },
    #[error("invalid player number {got}, expected 1..=20")]
    InvalidPlayer { got: u8 },
    #[error("invalid team number 255")]
    InvalidTeam,
    #[error("unknown flag bits {got:#04x}")]
    UnknownFlags { got: u8 },
    #[error("wrong length: {got} bytes, the flags announce {expected}")]
    WrongLength { got: usize, expected: usize },
    #[error("reference packet number {got} given without a GameController reference")]
    StrayReference { got: u8 },
    #[error("{field} = {value} is outside [0, 1]")]
    OutOfUnitRange { field: &'static str, value: f32 },
    #[error("channels voted {voted} / used {used}: need voted <= used <= 8")]
    InvalidChannels { voted: u8, used: u8 },
    #[error("unknown gesture code {got}")]
    UnknownGesture { got: u8 },
    #[error("invalid fallen value {got}")]
    InvalidFallen { got: u8 },
    #[error("invalid GameController state code {got}")]
    InvalidState { got: u8 },
    #[error("a whistle source section without a whistle")]
    StraySource,
    #[error("a relayed sightings section without a whistle")]
    StrayRelayed,
    #[error("rival bearings without a whistle source or relayed sightings")]
    StrayRivals,
    #[error("relayed sightings: {why}")]
    InvalidRelayed { why: &'static str },
    #[error("whistle bearing {got} mrad is outside [-3142, 3142]")]
    InvalidBearing { got: i16 },
    #[error("rival bearing {got} mrad is outside [-3142, 3142] and not -32768 (none)")]
    InvalidRivalBearing { got: i16 },
}

/// What the times in a message are offsets from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TimeReference {
    /// The arrival of the GameController control packet with this `packetNumber`.
    GcPacket(u8),
    /// The moment the message was sent.
    SendTime,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WhistleAnnouncement {
    /// Whistle start relative to the message's [`TimeReference`], ms.
    pub offset_ms: i32,
    pub confidence: f32,
    pub channels_voted: u8,
    pub channels_used: u8,
    /// Where the whistle came from, when the sender knew its own pose and heard a direction.
    pub source: Option<WhistleSource>,
    /// Where teammates heard the same whistle from, as the sender holds them (HSL messages
    /// only: they do not fit the SPL's 128 bytes). Receivers use them only to judge where the
    /// whistle was, never as a teammate's vote.
    pub relayed: Relayed,
}

/// A teammate's sighting of a whistle, relayed by another robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RelayedSighting {
    pub player: u8,
    pub source: WhistleSource,
}

/// Up to [`MAX_RELAYED`] relayed sightings, each player once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Relayed {
    len: u8,
    entries: [RelayedSighting; MAX_RELAYED],
}

impl Default for Relayed {
    fn default() -> Self {
        let empty = RelayedSighting {
            player: 0,
            source: WhistleSource {
                x_mm: 0,
                y_mm: 0,
                bearing_mrad: 0,
                distance_dm: 0,
                confidence: 0,
                rivals_mrad: [NO_RIVAL; 2],
            },
        };
        Relayed {
            len: 0,
            entries: [empty; MAX_RELAYED],
        }
    }
}

impl Relayed {
    /// Adds a sighting; false when full or when `player` is already in.
    pub fn push(&mut self, s: RelayedSighting) -> bool {
        if usize::from(self.len) >= MAX_RELAYED || self.iter().any(|e| e.player == s.player) {
            return false;
        }
        self.entries[usize::from(self.len)] = s;
        self.len += 1;
        true
    }

    pub fn as_slice(&self) -> &[RelayedSighting] {
        &self.entries[..usize::from(self.len)]
    }

    pub fn iter(&self) -> impl Iterator<Item = &RelayedSighting> {
        self.as_slice().iter()
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    fn encoded_len(&self, source_size: usize) -> usize {
        if self.is_empty() {
            0
        } else {
            1 + (1 + source_size) * self.len()
        }
    }
}

/// Where a teammate heard a whistle from, in the field frame (origin at the field centre, x
/// toward the opponent goal, y left): bearings from two robots cross at the referee.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WhistleSource {
    pub x_mm: i16,
    pub y_mm: i16,
    /// Field bearing from the sender to the whistle, counter-clockwise from +x.
    pub bearing_mrad: i16,
    /// 0.1 m; 0 = unknown.
    pub distance_dm: u8,
    /// Bearing confidence, 0..=255 for [0, 1].
    pub confidence: u8,
    /// Field bearings of the next-best directions, strongest first; [`NO_RIVAL`] = none.
    pub rivals_mrad: [i16; 2],
}

/// Metres as the wire's millimetres, saturating.
pub fn to_mm(m: f32) -> i16 {
    (m * 1000.0).round().clamp(-32768.0, 32767.0) as i16
}

/// Radians as the wire's milliradians, clamped to [-3142, 3142] (not wrapped).
pub fn to_mrad(rad: f32) -> i16 {
    (rad * 1000.0).round().clamp(-3142.0, 3142.0) as i16
}

impl WhistleSource {
    fn has_rivals(&self) -> bool {
        self.rivals_mrad != [NO_RIVAL; 2]
    }

    fn encode_into(&self, b: &mut Vec<u8>, with_rivals: bool) {
        b.extend_from_slice(&self.x_mm.to_le_bytes());
        b.extend_from_slice(&self.y_mm.to_le_bytes());
        b.extend_from_slice(&self.bearing_mrad.to_le_bytes());
        b.push(self.distance_dm);
        b.push(self.confidence);
        if with_rivals {
            for r in self.rivals_mrad {
                b.extend_from_slice(&r.to_le_bytes());
            }
        }
    }

    fn decode(bytes: &[u8], at: usize, with_rivals: bool) -> WhistleSource {
        WhistleSource {
            x_mm: i16_le(bytes, at),
            y_mm: i16_le(bytes, at + 2),
            bearing_mrad: i16_le(bytes, at + 4),
            distance_dm: bytes[at + 6],
            confidence: bytes[at + 7],
            rivals_mrad: if with_rivals {
                [i16_le(bytes, at + 8), i16_le(bytes, at + 10)]
            } else {
                [NO_RIVAL; 2]
            },
        }
    }

    /// A sighting as the team message carries it (bearing wrapped, distance in 0.1 m, 0.1 m
    /// to 25.5 m; confidence in 1/255).
    pub fn from_sighting(s: &Sighting) -> WhistleSource {
        WhistleSource {
            x_mm: to_mm(s.x_m),
            y_mm: to_mm(s.y_m),
            bearing_mrad: to_mrad(wrap_pi(s.bearing_rad)),
            distance_dm: s
                .distance_m
                .map_or(0, |d| (d * 10.0).round().clamp(1.0, 255.0) as u8),
            confidence: (s.direction_confidence.clamp(0.0, 1.0) * 255.0).round() as u8,
            rivals_mrad: s.rivals.map(|r| {
                r.filter(|b| b.is_finite())
                    .map_or(NO_RIVAL, |b| to_mrad(wrap_pi(b)))
            }),
        }
    }

    /// The sender's sighting, back in metres and radians.
    pub fn sighting(&self) -> Sighting {
        Sighting {
            x_m: f32::from(self.x_mm) / 1000.0,
            y_m: f32::from(self.y_mm) / 1000.0,
            bearing_rad: self.bearing_rad(),
            distance_m: self.distance_m(),
            direction_confidence: self.confidence(),
            rivals: self
                .rivals_mrad
                .map(|r| (r != NO_RIVAL).then(|| f32::from(r) / 1000.0)),
        }
    }

    pub fn bearing_rad(&self) -> f32 {
        f32::from(self.bearing_mrad) / 1000.0
    }

    pub fn distance_m(&self) -> Option<f32> {
        (self.distance_dm > 0).then(|| f32::from(self.distance_dm) / 10.0)
    }

    pub fn confidence(&self) -> f32 {
        f32::from(self.confidence) / 255.0
    }
}

refsense_msgs::code_enum!(
    /// The referee signal a gesture announces. Kick-ins are sent resolved to a team, not as
    /// the image direction the sender saw: teammates look at the referee from different
    /// headings, so "left" means nothing to them; "the sender's team kicks" does.
    pub enum GestureKind: u8 {
        Ready = 1 => "ready",
        /// Kick-in (or another hidden-team set play) for the sender's team.
        KickInOwnTeam = 2 => "kick_in_own_team",
        /// Kick-in for the opponent.
        KickInOpponent = 3 => "kick_in_opponent",
    }
);

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GestureAnnouncement {
    /// First frame of the gesture relative to the message's [`TimeReference`], ms.
    pub offset_ms: i32,
    pub probability: f32,
    pub kind: GestureKind,
}

/// A small robot status (optional: it costs budget).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotStatus {
    pub pose_x_mm: i16,
    pub pose_y_mm: i16,
    pub pose_theta_mrad: i16,
    pub fallen: bool,
    /// Ball age in 0.1 s; 255 = never seen or older than 25.4 s.
    pub ball_age_ds: u8,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeamMessage {
    pub player_number: u8,
    pub team_number: u8,
    pub counter: u16,
    pub time_reference: TimeReference,
    pub whistle: Option<WhistleAnnouncement>,
    pub gesture: Option<GestureAnnouncement>,
    pub status: Option<RobotStatus>,
}

impl WhistleAnnouncement {
    /// Every whistle source it carries: the sender's, then the relayed ones.
    fn sources(&self) -> impl Iterator<Item = &WhistleSource> {
        self.source
            .iter()
            .chain(self.relayed.iter().map(|r| &r.source))
    }

    /// Whether its sources carry rival bearings on the wire (flag bit 6): when any has one.
    fn carries_rivals(&self) -> bool {
        self.sources().any(WhistleSource::has_rivals)
    }
}

impl TeamMessage {
    /// Encoded size of this message.
    pub fn encoded_len(&self) -> usize {
        HEADER_SIZE
            + match &self.whistle {
                Some(w) => {
                    let source = source_size(w.carries_rivals());
                    WHISTLE_SIZE
                        + if w.source.is_some() { source } else { 0 }
                        + w.relayed.encoded_len(source)
                }
                None => 0,
            }
            + if self.gesture.is_some() {
                GESTURE_SIZE
            } else {
                0
            }
            + if self.status.is_some() {
                STATUS_SIZE
            } else {
                0
            }
    }

    /// The wire bytes, or why receivers would reject them.
    pub fn encode(&self) -> Result<Vec<u8>, TeamMessageError> {
        self.validate()?;
        let mut b = Vec::with_capacity(self.encoded_len());
        b.extend_from_slice(&TEAM_MESSAGE_MAGIC);
        b.push(TEAM_MESSAGE_VERSION);
        b.push(self.player_number);
        b.push(self.team_number);
        let (reference_flag, reference_packet) = match self.time_reference {
            TimeReference::GcPacket(n) => (FLAG_GC_REFERENCE, n),
            TimeReference::SendTime => (0, 0),
        };
        b.push(
            reference_flag
                | if self.whistle.is_some() {
                    FLAG_WHISTLE
                } else {
                    0
                }
                | if self.gesture.is_some() {
                    FLAG_GESTURE
                } else {
                    0
                }
                | if self.status.is_some() {
                    FLAG_STATUS
                } else {
                    0
                }
                | if self.whistle.is_some_and(|w| w.source.is_some()) {
                    FLAG_WHISTLE_SOURCE
                } else {
                    0
                }
                | if self.whistle.is_some_and(|w| !w.relayed.is_empty()) {
                    FLAG_RELAYED
                } else {
                    0
                }
                | if self.whistle.is_some_and(|w| w.carries_rivals()) {
                    FLAG_RIVALS
                } else {
                    0
                },
        );
        b.extend_from_slice(&self.counter.to_le_bytes());
        b.push(reference_packet);
        if let Some(w) = &self.whistle {
            b.extend_from_slice(&w.offset_ms.to_le_bytes());
            b.extend_from_slice(&w.confidence.to_le_bytes());
            b.push(w.channels_voted);
            b.push(w.channels_used);
            let rivals = w.carries_rivals();
            if let Some(src) = &w.source {
                src.encode_into(&mut b, rivals);
            }
            if !w.relayed.is_empty() {
                b.push(w.relayed.len);
                for r in w.relayed.iter() {
                    b.push(r.player);
                    r.source.encode_into(&mut b, rivals);
                }
            }
        }
        if let Some(g) = &self.gesture {
            b.extend_from_slice(&g.offset_ms.to_le_bytes());
            b.extend_from_slice(&g.probability.to_le_bytes());
            b.push(g.kind as u8);
        }
        if let Some(s) = &self.status {
            b.extend_from_slice(&s.pose_x_mm.to_le_bytes());
            b.extend_from_slice(&s.pose_y_mm.to_le_bytes());
            b.extend_from_slice(&s.pose_theta_mrad.to_le_bytes());
            b.push(u8::from(s.fallen));
            b.push(s.ball_age_ds);
        }
        debug_assert_eq!(b.len(), self.encoded_len(), "encoded_len must match encode");
        Ok(b)
    }

    pub fn parse(bytes: &[u8]) -> Result<TeamMessage, TeamMessageError> {
        let flags = Self::parse_header(bytes)?;
        let has = |f: u8| flags & f != 0;
        let expected = Self::expected_len(bytes, flags)?;
        if bytes.len() != expected {
            return Err(TeamMessageError::WrongLength {
                got: bytes.len(),
                expected,
            });
        }
        let time_reference = if has(FLAG_GC_REFERENCE) {
            TimeReference::GcPacket(bytes[8])
        } else if bytes[8] != 0 {
            return Err(TeamMessageError::StrayReference { got: bytes[8] });
        } else {
            TimeReference::SendTime
        };
        let mut at = HEADER_SIZE;
        let whistle = if has(FLAG_WHISTLE) {
            Some(Self::parse_whistle(bytes, flags, &mut at)?)
        } else {
            None
        };
        let gesture = if has(FLAG_GESTURE) {
            let code = bytes[at + 8];
            let g = GestureAnnouncement {
                offset_ms: i32_le(bytes, at),
                probability: f32_le(bytes, at + 4),
                kind: GestureKind::from_code(code)
                    .ok_or(TeamMessageError::UnknownGesture { got: code })?,
            };
            at += GESTURE_SIZE;
            Some(g)
        } else {
            None
        };
        let status = if has(FLAG_STATUS) {
            let fallen = match bytes[at + 6] {
                0 => false,
                1 => true,
                got => return Err(TeamMessageError::InvalidFallen { got }),
            };
            Some(RobotStatus {
                pose_x_mm: i16_le(bytes, at),
                pose_y_mm: i16_le(bytes, at + 2),
                pose_theta_mrad: i16_le(bytes, at + 4),
                fallen,
                ball_age_ds: bytes[at + 7],
            })
        } else {
            None
        };
        let message = TeamMessage {
            player_number: bytes[3],
            team_number: bytes[4],
            counter: u16_le(bytes, 6),
            time_reference,
            whistle,
            gesture,
            status,
        };
        message.validate()?;
        Ok(message)
    }

    /// Magic, version and flags; returns the flags, every one known and none without the
    /// part it qualifies.
    fn parse_header(bytes: &[u8]) -> Result<u8, TeamMessageError> {
        if bytes.len() < HEADER_SIZE {
            return Err(TeamMessageError::TooShort { got: bytes.len() });
        }
        let magic = [bytes[0], bytes[1]];
        if magic != TEAM_MESSAGE_MAGIC {
            return Err(TeamMessageError::WrongMagic { got: magic });
        }
        if bytes[2] != TEAM_MESSAGE_VERSION {
            return Err(TeamMessageError::WrongVersion { got: bytes[2] });
        }
        let flags = bytes[5];
        if flags & !KNOWN_FLAGS != 0 {
            return Err(TeamMessageError::UnknownFlags {
                got: flags & !KNOWN_FLAGS,
            });
        }
        let has = |f: u8| flags & f != 0;
        if has(FLAG_WHISTLE_SOURCE) && !has(FLAG_WHISTLE) {
            return Err(TeamMessageError::StraySource);
        }
        if has(FLAG_RELAYED) && !has(FLAG_WHISTLE) {
            return Err(TeamMessageError::StrayRelayed);
        }
        if has(FLAG_RIVALS) && !has(FLAG_WHISTLE_SOURCE) && !has(FLAG_RELAYED) {
            return Err(TeamMessageError::StrayRivals);
        }
        Ok(flags)
    }

    /// The length `flags` call for (the relayed list's count byte read from `bytes`).
    fn expected_len(bytes: &[u8], flags: u8) -> Result<usize, TeamMessageError> {
        let has = |f: u8| flags & f != 0;
        let size = |f: u8, n: usize| if has(f) { n } else { 0 };
        let source = source_size(has(FLAG_RIVALS));
        let relayed_at = HEADER_SIZE + WHISTLE_SIZE + size(FLAG_WHISTLE_SOURCE, source);
        let relayed_len = if has(FLAG_RELAYED) {
            let n = *bytes.get(relayed_at).ok_or(TeamMessageError::WrongLength {
                got: bytes.len(),
                expected: relayed_at + 1,
            })?;
            if n == 0 || usize::from(n) > MAX_RELAYED {
                return Err(TeamMessageError::InvalidRelayed {
                    why: "count must be 1..=19",
                });
            }
            1 + (1 + source) * usize::from(n)
        } else {
            0
        };
        Ok(HEADER_SIZE
            + size(FLAG_WHISTLE, WHISTLE_SIZE)
            + size(FLAG_WHISTLE_SOURCE, source)
            + relayed_len
            + size(FLAG_GESTURE, GESTURE_SIZE)
            + size(FLAG_STATUS, STATUS_SIZE))
    }

    /// The whistle part at `*at` (with its source and relayed sightings), moving `*at` past it.
    fn parse_whistle(
        bytes: &[u8],
        flags: u8,
        at: &mut usize,
    ) -> Result<WhistleAnnouncement, TeamMessageError> {
        let mut w = WhistleAnnouncement {
            offset_ms: i32_le(bytes, *at),
            confidence: f32_le(bytes, *at + 4),
            channels_voted: bytes[*at + 8],
            channels_used: bytes[*at + 9],
            source: None,
            relayed: Relayed::default(),
        };
        *at += WHISTLE_SIZE;
        let rivals = flags & FLAG_RIVALS != 0;
        let source = source_size(rivals);
        if flags & FLAG_WHISTLE_SOURCE != 0 {
            w.source = Some(WhistleSource::decode(bytes, *at, rivals));
            *at += source;
        }
        if flags & FLAG_RELAYED != 0 {
            let n = usize::from(bytes[*at]);
            *at += 1;
            for _ in 0..n {
                let r = RelayedSighting {
                    player: bytes[*at],
                    source: WhistleSource::decode(bytes, *at + 1, rivals),
                };
                if !w.relayed.push(r) {
                    return Err(TeamMessageError::InvalidRelayed {
                        why: "a player is relayed twice",
                    });
                }
                *at += 1 + source;
            }
        }
        Ok(w)
    }

    fn validate(&self) -> Result<(), TeamMessageError> {
        if self.player_number == 0 || usize::from(self.player_number) > MAX_NUM_PLAYERS {
            return Err(TeamMessageError::InvalidPlayer {
                got: self.player_number,
            });
        }
        if self.team_number == 255 {
            return Err(TeamMessageError::InvalidTeam);
        }
        let unit = |field: &'static str, value: f32| {
            if (0.0..=1.0).contains(&value) {
                Ok(())
            } else {
                Err(TeamMessageError::OutOfUnitRange { field, value })
            }
        };
        if let Some(w) = &self.whistle {
            unit("whistle confidence", w.confidence)?;
            if w.channels_voted > w.channels_used || w.channels_used > MAX_CHANNELS {
                return Err(TeamMessageError::InvalidChannels {
                    voted: w.channels_voted,
                    used: w.channels_used,
                });
            }
            for src in w.sources() {
                if !(-3142..=3142).contains(&src.bearing_mrad) {
                    return Err(TeamMessageError::InvalidBearing {
                        got: src.bearing_mrad,
                    });
                }
                if let Some(&got) = src
                    .rivals_mrad
                    .iter()
                    .find(|&&r| r != NO_RIVAL && !(-3142..=3142).contains(&r))
                {
                    return Err(TeamMessageError::InvalidRivalBearing { got });
                }
            }
            for r in w.relayed.iter() {
                if r.player == 0 || usize::from(r.player) > MAX_NUM_PLAYERS {
                    return Err(TeamMessageError::InvalidRelayed {
                        why: "player number must be 1..=20",
                    });
                }
                if r.player == self.player_number {
                    return Err(TeamMessageError::InvalidRelayed {
                        why: "the sender relays itself",
                    });
                }
            }
        }
        if let Some(g) = &self.gesture {
            unit("gesture probability", g.probability)?;
        }
        Ok(())
    }

    /// The largest message of `league`: every section present, and in the HSL also a relayed
    /// sighting of every other player.
    pub fn largest_in(league: crate::League) -> TeamMessage {
        let mut m = TeamMessage::largest();
        if league.team_message_max_bytes() >= MAX_RELAYED_MESSAGE_BYTES
            && let Some(w) = m.whistle.as_mut()
        {
            for player in 1..=MAX_RELAYED as u8 {
                w.relayed.push(RelayedSighting {
                    player,
                    source: WhistleSource {
                        x_mm: i16::MAX,
                        y_mm: i16::MIN,
                        bearing_mrad: -3142,
                        distance_dm: 255,
                        confidence: 255,
                        rivals_mrad: [3142, -3142],
                    },
                });
            }
        }
        m
    }

    /// The largest message without relayed sightings (what SPL robots send): every other
    /// section present.
    pub fn largest() -> TeamMessage {
        TeamMessage {
            player_number: 20,
            team_number: 254,
            counter: u16::MAX,
            time_reference: TimeReference::GcPacket(255),
            whistle: Some(WhistleAnnouncement {
                offset_ms: i32::MIN,
                confidence: 1.0,
                channels_voted: 8,
                channels_used: 8,
                source: Some(WhistleSource {
                    x_mm: i16::MIN,
                    y_mm: i16::MAX,
                    bearing_mrad: 3142,
                    distance_dm: 255,
                    confidence: 255,
                    rivals_mrad: [-3142, 3142],
                }),
                relayed: Relayed::default(),
            }),
            gesture: Some(GestureAnnouncement {
                offset_ms: i32::MAX,
                probability: 1.0,
                kind: GestureKind::KickInOpponent,
            }),
            status: Some(RobotStatus {
                pose_x_mm: i16::MIN,
                pose_y_mm: i16::MAX,
                pose_theta_mrad: -3142,
                fallen: true,
                ball_age_ds: 255,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TEAM_MESSAGE_MAX_BYTES;

    /// The sender's whistle source of a message that has one.
    fn source_mut(m: &mut TeamMessage) -> &mut WhistleSource {
        m.whistle.as_mut().unwrap().source.as_mut().unwrap()
    }

    #[test]
    fn largest_message_fits_the_128_byte_limit() {
        let bytes = TeamMessage::largest().encode().unwrap();
        assert_eq!(bytes.len(), 48);
        assert!(bytes.len() <= TEAM_MESSAGE_MAX_BYTES);
        assert_eq!(TeamMessage::parse(&bytes), Ok(TeamMessage::largest()));
    }

    #[test]
    fn rival_bearings_cost_four_bytes_a_source_only_when_there_are_any() {
        let with = TeamMessage::largest_in(crate::League::Hsl2026);
        let mut without = with;
        source_mut(&mut without).rivals_mrad = [NO_RIVAL; 2];
        let w = without.whistle.as_mut().unwrap();
        let mut relayed = Relayed::default();
        for r in w.relayed.iter() {
            let mut r = *r;
            r.source.rivals_mrad = [NO_RIVAL; 2];
            relayed.push(r);
        }
        w.relayed = relayed;
        // Without rivals the message is the layout before bit 6 (8-byte sources), bit 6 clear.
        let (a, b) = (with.encode().unwrap(), without.encode().unwrap());
        assert_eq!(a.len() - b.len(), 4 * 20);
        assert_eq!((a[5] & 0x40, b[5] & 0x40), (0x40, 0));
        assert_eq!(TeamMessage::parse(&b), Ok(without));
        // One rival on one relayed sighting puts all sources in the longer form.
        let mut one = without;
        let w = one.whistle.as_mut().unwrap();
        let mut relayed = w.relayed;
        relayed.entries[3].source.rivals_mrad[1] = -1200;
        w.relayed = relayed;
        let bytes = one.encode().unwrap();
        assert_eq!(bytes.len(), a.len());
        assert_eq!(TeamMessage::parse(&bytes), Ok(one));
        // Bit 6 cleared on a message that has them: refused (the relayed count is read inside
        // the sender's rivals, the length no longer matches), whichever the bytes.
        let mut cleared = a.clone();
        cleared[5] &= !0x40;
        assert!(TeamMessage::parse(&cleared).is_err());
        let mut cleared = TeamMessage::largest().encode().unwrap();
        cleared[5] &= !0x40;
        assert!(matches!(
            TeamMessage::parse(&cleared),
            Err(TeamMessageError::WrongLength { .. })
        ));
        // Bit 6 without any source to qualify.
        let mut stray = TeamMessage::largest();
        stray.whistle.as_mut().unwrap().source = None;
        let mut stray = stray.encode().unwrap();
        stray[5] |= 0x40;
        assert_eq!(
            TeamMessage::parse(&stray),
            Err(TeamMessageError::StrayRivals)
        );
        // A rival bearing must be an angle or "none".
        let mut m = TeamMessage::largest();
        source_mut(&mut m).rivals_mrad = [100, 4000];
        assert_eq!(
            m.encode(),
            Err(TeamMessageError::InvalidRivalBearing { got: 4000 })
        );
        let mut bytes = TeamMessage::largest().encode().unwrap();
        bytes[9 + 10 + 8..9 + 10 + 10].copy_from_slice(&(-3143i16).to_le_bytes());
        assert_eq!(
            TeamMessage::parse(&bytes),
            Err(TeamMessageError::InvalidRivalBearing { got: -3143 })
        );
    }

    #[test]
    fn largest_messages_fit_their_leagues_limits() {
        for &league in crate::League::ALL {
            let m = TeamMessage::largest_in(league);
            let bytes = m.encode().unwrap();
            assert!(bytes.len() <= league.team_message_max_bytes(), "{league}");
            assert_eq!(bytes.len(), m.encoded_len());
            assert_eq!(TeamMessage::parse(&bytes), Ok(m));
        }
        let hsl = TeamMessage::largest_in(crate::League::Hsl2026);
        assert_eq!(hsl.encode().unwrap().len(), 48 + 1 + 19 * 13);
        assert_eq!(MAX_RELAYED_MESSAGE_BYTES, 296);
        assert_eq!(hsl.whistle.unwrap().relayed.len(), 19);
    }

    #[test]
    fn relayed_sightings_are_checked() {
        let base = TeamMessage::largest_in(crate::League::Hsl2026);
        // The sender (player 20) relaying itself.
        let mut m = base;
        let w = m.whistle.as_mut().unwrap();
        w.relayed = Relayed::default();
        w.relayed.push(RelayedSighting {
            player: 20,
            source: w.source.unwrap(),
        });
        assert!(matches!(
            m.encode(),
            Err(TeamMessageError::InvalidRelayed { .. })
        ));
        // A player twice, a count of 0, a relay without a whistle: all refused on the wire.
        let bytes = base.encode().unwrap();
        let at = 9 + 10 + 12;
        assert_eq!(bytes[at], 19);
        let mut twice = bytes.clone();
        twice[at + 1 + 13] = twice[at + 1];
        assert!(matches!(
            TeamMessage::parse(&twice),
            Err(TeamMessageError::InvalidRelayed { .. })
        ));
        let mut zero = bytes.clone();
        zero[at] = 0;
        assert!(TeamMessage::parse(&zero).is_err());
        let mut stray = bytes.clone();
        stray[5] &= !1;
        assert!(TeamMessage::parse(&stray).is_err());
        assert!(TeamMessage::parse(&bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn rejects_truncated_padded_and_foreign_messages() {
        let bytes = TeamMessage::largest().encode().unwrap();
        assert!(matches!(
            TeamMessage::parse(&bytes[..47]),
            Err(TeamMessageError::WrongLength { .. })
        ));
        let mut padded = bytes.clone();
        padded.push(0);
        assert!(TeamMessage::parse(&padded).is_err());
        let mut foreign = bytes.clone();
        foreign[0] = b'B';
        assert!(matches!(
            TeamMessage::parse(&foreign),
            Err(TeamMessageError::WrongMagic { .. })
        ));
        let mut flags = bytes.clone();
        flags[5] |= 0x80;
        assert!(matches!(
            TeamMessage::parse(&flags),
            Err(TeamMessageError::UnknownFlags { got: 0x80 })
        ));
        let mut stray = bytes.clone();
        stray[5] &= !1;
        assert_eq!(
            TeamMessage::parse(&stray),
            Err(TeamMessageError::StraySource)
        );
        assert!(TeamMessage::parse(&bytes[..3]).is_err());
    }

    #[test]
    fn encoding_refuses_what_parsing_would_reject() {
        let mut m = TeamMessage::largest();
        m.whistle.as_mut().unwrap().confidence = f32::NAN;
        assert!(m.encode().is_err());
        let mut m = TeamMessage::largest();
        m.whistle.as_mut().unwrap().channels_voted = 9;
        assert!(m.encode().is_err());
        let mut m = TeamMessage::largest();
        m.player_number = 0;
        assert!(m.encode().is_err());
        let mut m = TeamMessage::largest();
        source_mut(&mut m).bearing_mrad = 3143;
        assert_eq!(
            m.encode(),
            Err(TeamMessageError::InvalidBearing { got: 3143 })
        );
    }

    #[test]
    fn wire_round_trip_keeps_the_sighting_to_its_resolution() {
        let s = Sighting {
            x_m: -3.25,
            y_m: 1.5,
            bearing_rad: 2.5,
            distance_m: Some(7.3),
            direction_confidence: 0.7,
            rivals: [Some(-3.1), None],
        };
        let back = WhistleSource::from_sighting(&s).sighting();
        assert!((back.rivals[0].unwrap() + 3.1).abs() < 1e-3);
        assert_eq!(back.rivals[1], None);
        assert!((back.direction_confidence - 0.7).abs() < 0.5 / 255.0 + 1e-6);
        assert!((back.x_m - s.x_m).abs() < 1e-3 && (back.y_m - s.y_m).abs() < 1e-3);
        assert!((back.bearing_rad - s.bearing_rad).abs() < 1e-3);
        assert!((back.distance_m.unwrap() - 7.3).abs() < 0.051);
        let none = Sighting {
            distance_m: None,
            ..s
        };
        assert_eq!(
            WhistleSource::from_sighting(&none).sighting().distance_m,
            None
        );
    }
}
