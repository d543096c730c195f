//! The GameController's control packet (`RoboCupGameControlData`, `RGme`, v18, 118 bytes).

use crate::{MAX_NUM_PLAYERS, i16_le, u16_le};

/// Header of packets for robots.
pub const CONTROL_HEADER: [u8; 4] = *b"RGme";
/// Header of the GameController's monitor view (the true, undelayed state). Robots never get it.
pub const MONITOR_HEADER: [u8; 4] = *b"RGTD";
/// The version this crate's layout is for (the humanoid league's v20 has another layout).
pub const CONTROL_VERSION: u8 = 18;
pub const CONTROL_PACKET_SIZE: usize = 118;
/// `kickingTeam` when no team kicks or the GameController hides it (free kicks, Champions Cup).
pub const KICKING_TEAM_NONE: u8 = 255;

const TEAM_OFFSETS: [usize; 2] = [18, 68];
const TEAM_SIZE: usize = 50;

/// Why a control packet was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    #[error("wrong length: {got} bytes, a control packet has {CONTROL_PACKET_SIZE}")]
    WrongLength { got: usize },
    #[error("wrong header {got:?}, expected \"RGme\"")]
    WrongHeader { got: [u8; 4] },
    #[error(
        "monitor packet (header \"RGTD\"): the GameController's true-state view, not for robots"
    )]
    MonitorPacket,
    #[error("unsupported version {got}, expected {expected}")]
    WrongVersion { got: u8, expected: u8 },
    #[error("invalid {field} = {value}")]
    InvalidField { field: &'static str, value: u8 },
    #[error("team {team}: invalid {field} = {value}")]
    InvalidTeamField {
        team: usize,
        field: &'static str,
        value: u8,
    },
    #[error("team {team} player {player}: unknown penalty code {code}")]
    UnknownPenalty { team: usize, player: u8, code: u8 },
    #[error("both teams have number {number}")]
    DuplicateTeamNumber { number: u8 },
    #[error("kicking team {kicking} is neither team {home} nor {away} nor 255")]
    UnknownKickingTeam { kicking: u8, home: u8, away: u8 },
}

/// Declares a `#[repr(u8)]` enum with `from_code`, `code` and a lower-case `name`.
macro_rules! code_enum {
    ($(#[$m:meta])* $name:ident { $($variant:ident = $code:literal => $word:literal),+ $(,)? }) => {
        $(#[$m])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name { $($variant = $code),+ }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            pub fn from_code(code: u8) -> Option<$name> {
                match code { $($code => Some($name::$variant),)+ _ => None }
            }

            pub fn code(self) -> u8 {
                self as u8
            }

            /// The name used in logs and JSON.
            pub fn name(self) -> &'static str {
                match self { $($name::$variant => $word),+ }
            }
        }
    };
}

code_enum!(
    /// `state`
    State {
        Initial = 0 => "initial",
        Ready = 1 => "ready",
        Set = 2 => "set",
        Playing = 3 => "playing",
        Finished = 4 => "finished",
        Standby = 5 => "standby",
    }
);

code_enum!(
    /// `setPlay`
    SetPlay {
        None = 0 => "none",
        GoalKick = 1 => "goal_kick",
        PushingFreeKick = 2 => "pushing_free_kick",
        CornerKick = 3 => "corner_kick",
        KickIn = 4 => "kick_in",
        PenaltyKick = 5 => "penalty_kick",
    }
);

code_enum!(
    /// `gamePhase`
    GamePhase {
        Normal = 0 => "normal",
        PenaltyShootout = 1 => "penalty_shootout",
        Overtime = 2 => "overtime",
        Timeout = 3 => "timeout",
    }
);

code_enum!(
    /// `competitionPhase`
    CompetitionPhase {
        RoundRobin = 0 => "round_robin",
        Playoff = 1 => "playoff",
    }
);

code_enum!(
    /// `competitionType`
    CompetitionType {
        Normal = 0 => "normal",
        MostPasses = 1 => "most_passes",
    }
);

code_enum!(
    /// `fieldPlayerColour` / `goalkeeperColour` (`TEAM_BLUE` ... `TEAM_GRAY`).
    TeamColour {
        Blue = 0 => "blue",
        Red = 1 => "red",
        Yellow = 2 => "yellow",
        Black = 3 => "black",
        White = 4 => "white",
        Green = 5 => "green",
        Orange = 6 => "orange",
        Purple = 7 => "purple",
        Brown = 8 => "brown",
        Gray = 9 => "gray",
    }
);

code_enum!(
    /// A player's `penalty`. Codes 12 and 13 are unused in v18 and rejected.
    Penalty {
        None = 0 => "none",
        IllegalBallContact = 1 => "illegal_ball_contact",
        PlayerPushing = 2 => "player_pushing",
        IllegalMotionInSet = 3 => "illegal_motion_in_set",
        InactivePlayer = 4 => "inactive_player",
        IllegalPosition = 5 => "illegal_position",
        LeavingTheField = 6 => "leaving_the_field",
        RequestForPickup = 7 => "request_for_pickup",
        LocalGameStuck = 8 => "local_game_stuck",
        IllegalPositionInSet = 9 => "illegal_position_in_set",
        PlayerStance = 10 => "player_stance",
        IllegalMotionInStandby = 11 => "illegal_motion_in_standby",
        Substitute = 14 => "substitute",
        Manual = 15 => "manual",
    }
);

/// Which header a packet carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControlKind {
    /// `RGme`: what robots receive (delayed state, hidden kicking team).
    Robots,
    /// `RGTD`: the GameController's monitor view with the true state.
    Monitor,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlayerInfo {
    pub penalty: Penalty,
    /// Seconds until the penalty ends (0 when not penalised).
    pub secs_till_unpenalised: u8,
}

impl Default for PlayerInfo {
    fn default() -> Self {
        PlayerInfo {
            penalty: Penalty::None,
            secs_till_unpenalised: 0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TeamInfo {
    pub team_number: u8,
    pub field_player_colour: TeamColour,
    pub goalkeeper_colour: TeamColour,
    /// Player number of the goalkeeper, 1..=20; 0 = none.
    pub goalkeeper: u8,
    pub score: u8,
    /// Penalty shots taken in a penalty shoot-out.
    pub penalty_shot: u8,
    /// Bit i set: penalty shot i scored.
    pub single_shots: u16,
    /// Team messages the team may still send this game.
    pub message_budget: u16,
    /// Index = player number - 1.
    pub players: [PlayerInfo; MAX_NUM_PLAYERS],
}

impl TeamInfo {
    /// The player with number `number` (1..=20).
    pub fn player(&self, number: u8) -> Option<&PlayerInfo> {
        self.players.get(usize::from(number).checked_sub(1)?)
    }
}

/// One control packet, every field typed and validated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlPacket {
    pub kind: ControlKind,
    pub version: u8,
    /// Wraps at 255; +1 per packet the GameController sends.
    pub packet_number: u8,
    pub players_per_team: u8,
    pub competition_phase: CompetitionPhase,
    pub competition_type: CompetitionType,
    pub game_phase: GamePhase,
    pub state: State,
    pub set_play: SetPlay,
    pub first_half: bool,
    /// Team number; [`KICKING_TEAM_NONE`] = none or hidden.
    pub kicking_team: u8,
    pub secs_remaining: i16,
    pub secondary_time: i16,
    pub teams: [TeamInfo; 2],
}

/// Parses a packet for robots (`RGme`). A monitor packet (`RGTD`) is rejected with
/// [`ControlError::MonitorPacket`]: its state is not delayed, so a robot acting on it would
/// act on information the rules deliberately withhold.
pub fn parse_control(bytes: &[u8], expected_version: u8) -> Result<ControlPacket, ControlError> {
    let packet = parse_control_any(bytes, expected_version)?;
    match packet.kind {
        ControlKind::Robots => Ok(packet),
        ControlKind::Monitor => Err(ControlError::MonitorPacket),
    }
}

/// Parses a packet for robots (`RGme`) or a monitor packet (`RGTD`), telling which in `kind`.
/// For tools (`team-comms decode`) and tests, never for a robot's decisions.
pub fn parse_control_any(
    bytes: &[u8],
    expected_version: u8,
) -> Result<ControlPacket, ControlError> {
    if bytes.len() != CONTROL_PACKET_SIZE {
        return Err(ControlError::WrongLength { got: bytes.len() });
    }
    let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
    let kind = match header {
        CONTROL_HEADER => ControlKind::Robots,
        MONITOR_HEADER => ControlKind::Monitor,
        got => return Err(ControlError::WrongHeader { got }),
    };
    if bytes[4] != expected_version {
        return Err(ControlError::WrongVersion {
            got: bytes[4],
            expected: expected_version,
        });
    }
    let field = |name: &'static str, value: u8| ControlError::InvalidField { field: name, value };
    let players_per_team = bytes[6];
    if players_per_team == 0 || usize::from(players_per_team) > MAX_NUM_PLAYERS {
        return Err(field("playersPerTeam", players_per_team));
    }
    let competition_phase =
        CompetitionPhase::from_code(bytes[7]).ok_or(field("competitionPhase", bytes[7]))?;
    let competition_type =
        CompetitionType::from_code(bytes[8]).ok_or(field("competitionType", bytes[8]))?;
    let game_phase = GamePhase::from_code(bytes[9]).ok_or(field("gamePhase", bytes[9]))?;
    let state = State::from_code(bytes[10]).ok_or(field("state", bytes[10]))?;
    let set_play = SetPlay::from_code(bytes[11]).ok_or(field("setPlay", bytes[11]))?;
    let first_half = match bytes[12] {
        0 => false,
        1 => true,
        v => return Err(field("firstHalf", v)),
    };
    let teams = [
        parse_team(bytes, 0, TEAM_OFFSETS[0])?,
        parse_team(bytes, 1, TEAM_OFFSETS[1])?,
    ];
    let (home, away) = (teams[0].team_number, teams[1].team_number);
    if home == away {
        return Err(ControlError::DuplicateTeamNumber { number: home });
    }
    let kicking_team = bytes[13];
    if kicking_team != KICKING_TEAM_NONE && kicking_team != home && kicking_team != away {
        return Err(ControlError::UnknownKickingTeam {
            kicking: kicking_team,
            home,
            away,
        });
    }
    Ok(ControlPacket {
        kind,
        version: bytes[4],
        packet_number: bytes[5],
        players_per_team,
        competition_phase,
        competition_type,
        game_phase,
        state,
        set_play,
        first_half,
        kicking_team,
        secs_remaining: i16_le(bytes, 14),
        secondary_time: i16_le(bytes, 16),
        teams,
    })
}

fn parse_team(bytes: &[u8], team: usize, at: usize) -> Result<TeamInfo, ControlError> {
    let b = &bytes[at..at + TEAM_SIZE];
    let invalid =
        |field: &'static str, value: u8| ControlError::InvalidTeamField { team, field, value };
    let field_player_colour =
        TeamColour::from_code(b[1]).ok_or(invalid("fieldPlayerColour", b[1]))?;
    let goalkeeper_colour = TeamColour::from_code(b[2]).ok_or(invalid("goalkeeperColour", b[2]))?;
    if usize::from(b[3]) > MAX_NUM_PLAYERS {
        return Err(invalid("goalkeeper", b[3]));
    }
    let mut players = [PlayerInfo::default(); MAX_NUM_PLAYERS];
    for (i, p) in players.iter_mut().enumerate() {
        let code = b[10 + 2 * i];
        *p = PlayerInfo {
            penalty: Penalty::from_code(code).ok_or(ControlError::UnknownPenalty {
                team,
                player: i as u8 + 1,
                code,
            })?,
            secs_till_unpenalised: b[11 + 2 * i],
        };
    }
    Ok(TeamInfo {
        team_number: b[0],
        field_player_colour,
        goalkeeper_colour,
        goalkeeper: b[3],
        score: b[4],
        penalty_shot: b[5],
        single_shots: u16_le(b, 6),
        message_budget: u16_le(b, 8),
        players,
    })
}

impl ControlPacket {
    /// The team with number `team_number`, if it plays in this game.
    pub fn team(&self, team_number: u8) -> Option<&TeamInfo> {
        self.teams.iter().find(|t| t.team_number == team_number)
    }

    /// The other team of the game.
    pub fn opponent_of(&self, team_number: u8) -> Option<&TeamInfo> {
        if self.team(team_number).is_some() {
            self.teams.iter().find(|t| t.team_number != team_number)
        } else {
            None
        }
    }

    /// The 118 bytes of this packet (for GameController emulators and tests).
    pub fn encode(&self) -> [u8; CONTROL_PACKET_SIZE] {
        let mut b = [0u8; CONTROL_PACKET_SIZE];
        b[..4].copy_from_slice(match self.kind {
            ControlKind::Robots => &CONTROL_HEADER,
            ControlKind::Monitor => &MONITOR_HEADER,
        });
        b[4] = self.version;
        b[5] = self.packet_number;
        b[6] = self.players_per_team;
        b[7] = self.competition_phase.code();
        b[8] = self.competition_type.code();
        b[9] = self.game_phase.code();
        b[10] = self.state.code();
        b[11] = self.set_play.code();
        b[12] = u8::from(self.first_half);
        b[13] = self.kicking_team;
        b[14..16].copy_from_slice(&self.secs_remaining.to_le_bytes());
        b[16..18].copy_from_slice(&self.secondary_time.to_le_bytes());
        for (team, at) in self.teams.iter().zip(TEAM_OFFSETS) {
            let t = &mut b[at..at + TEAM_SIZE];
            t[0] = team.team_number;
            t[1] = team.field_player_colour.code();
            t[2] = team.goalkeeper_colour.code();
            t[3] = team.goalkeeper;
            t[4] = team.score;
            t[5] = team.penalty_shot;
            t[6..8].copy_from_slice(&team.single_shots.to_le_bytes());
            t[8..10].copy_from_slice(&team.message_budget.to_le_bytes());
            for (i, p) in team.players.iter().enumerate() {
                t[10 + 2 * i] = p.penalty.code();
                t[11 + 2 * i] = p.secs_till_unpenalised;
            }
        }
        b
    }

    /// A plausible packet for robots: INITIAL, first half, 10 minutes, 1200 messages each,
    /// players beyond `players_per_team` substitutes (as the GameController sends them).
    pub fn new_game(home: u8, away: u8, players_per_team: u8) -> ControlPacket {
        let team = |number: u8, colour: TeamColour, keeper: TeamColour| {
            let mut players = [PlayerInfo::default(); MAX_NUM_PLAYERS];
            for p in players.iter_mut().skip(usize::from(players_per_team)) {
                p.penalty = Penalty::Substitute;
            }
            TeamInfo {
                team_number: number,
                field_player_colour: colour,
                goalkeeper_colour: keeper,
                goalkeeper: 1,
                score: 0,
                penalty_shot: 0,
                single_shots: 0,
                message_budget: 1200,
                players,
            }
        };
        ControlPacket {
            kind: ControlKind::Robots,
            version: CONTROL_VERSION,
            packet_number: 0,
            players_per_team,
            competition_phase: CompetitionPhase::RoundRobin,
            competition_type: CompetitionType::Normal,
            game_phase: GamePhase::Normal,
            state: State::Initial,
            set_play: SetPlay::None,
            first_half: true,
            kicking_team: home,
            secs_remaining: 600,
            secondary_time: 0,
            teams: [
                team(home, TeamColour::Blue, TeamColour::Yellow),
                team(away, TeamColour::Red, TeamColour::Black),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_game_round_trips_through_the_wire_format() {
        let p = ControlPacket::new_game(24, 5, 7);
        assert_eq!(parse_control(&p.encode(), CONTROL_VERSION), Ok(p));
    }

    #[test]
    fn rejects_wrong_length_header_and_version() {
        let bytes = ControlPacket::new_game(24, 5, 7).encode();
        assert_eq!(
            parse_control(&bytes[..117], 18),
            Err(ControlError::WrongLength { got: 117 })
        );
        let mut b = bytes;
        b[0] = b'X';
        assert!(matches!(
            parse_control(&b, 18),
            Err(ControlError::WrongHeader { .. })
        ));
        assert_eq!(
            parse_control(&bytes, 20),
            Err(ControlError::WrongVersion {
                got: 18,
                expected: 20
            })
        );
    }

    #[test]
    fn version_is_configurable() {
        let mut p = ControlPacket::new_game(24, 5, 7);
        p.version = 19;
        assert_eq!(parse_control(&p.encode(), 19).map(|q| q.version), Ok(19));
    }

    #[test]
    fn monitor_packets_are_not_for_robots() {
        let mut p = ControlPacket::new_game(24, 5, 7);
        p.kind = ControlKind::Monitor;
        assert_eq!(
            parse_control(&p.encode(), 18),
            Err(ControlError::MonitorPacket)
        );
        assert_eq!(parse_control_any(&p.encode(), 18), Ok(p));
    }

    #[test]
    fn rejects_out_of_range_fields_and_team_numbers() {
        let base = ControlPacket::new_game(24, 5, 7).encode();
        let with = |at: usize, v: u8| {
            let mut b = base;
            b[at] = v;
            parse_control(&b, 18)
        };
        assert_eq!(
            with(10, 6),
            Err(ControlError::InvalidField {
                field: "state",
                value: 6
            })
        );
        assert!(with(11, 6).is_err());
        assert!(with(12, 2).is_err());
        assert!(with(6, 0).is_err());
        assert!(with(6, 21).is_err());
        assert_eq!(
            with(13, 7),
            Err(ControlError::UnknownKickingTeam {
                kicking: 7,
                home: 24,
                away: 5
            })
        );
        assert_eq!(
            with(68, 24),
            Err(ControlError::DuplicateTeamNumber { number: 24 })
        );
        assert_eq!(
            with(18 + 10 + 2, 12),
            Err(ControlError::UnknownPenalty {
                team: 0,
                player: 2,
                code: 12
            })
        );
        assert!(with(18 + 3, 21).is_err());
        assert!(with(68 + 1, 10).is_err());
    }
}
