//! The GameController's control packet (`RoboCupGameControlData`, header `RGme`) in both
//! leagues' layouts: SPL v18 (118 bytes) and HSL v19 (198 bytes). One [`ControlPacket`] type
//! for both: what differs is the [`Variant`] (bytes 7 and 8), the team and robot sizes, and the
//! codes of states, set plays and penalties ([`League`] has the table).

use crate::league::League;
use crate::{MAX_NUM_PLAYERS, i16_le, u16_le};

/// Header of packets for robots.
pub const CONTROL_HEADER: [u8; 4] = *b"RGme";
/// Header of the GameController's monitor view (the true, undelayed state). Robots never get it.
pub const MONITOR_HEADER: [u8; 4] = *b"RGTD";
/// The SPL 2025 version (`League::Spl2025.control_version()`).
pub const CONTROL_VERSION: u8 = 18;
/// The SPL 2025 size (`League::Spl2025.control_packet_size()`).
pub const CONTROL_PACKET_SIZE: usize = 118;
/// `kickingTeam` when no team kicks or the GameController hides it (free kicks, Champions Cup).
/// team-comms copies it into the decision, whose "unknown" is the same value.
pub const KICKING_TEAM_NONE: u8 = refsense_msgs::KICKING_TEAM_UNKNOWN;

/// Where the two teams start, how long a team and a robot entry are.
#[derive(Debug, Clone, Copy)]
struct Layout {
    team_offsets: [usize; 2],
    team_size: usize,
    robot_size: usize,
}

impl Layout {
    fn of(league: League) -> Layout {
        match league {
            League::Spl2025 => Layout {
                team_offsets: [18, 68],
                team_size: 50,
                robot_size: 2,
            },
            League::Hsl2026 => Layout {
                team_offsets: [18, 108],
                team_size: 90,
                robot_size: 4,
            },
        }
    }
}

/// Why a control packet was rejected (or cannot be encoded).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    #[error("wrong length: {got} bytes, a {league} control packet (version {version}) has {expected}", version = league.control_version(), expected = league.control_packet_size())]
    WrongLength { got: usize, league: League },
    #[error("wrong header {got:?}, expected \"RGme\"")]
    WrongHeader { got: [u8; 4] },
    #[error(
        "monitor packet (header \"RGTD\"): the GameController's true-state view, not for robots"
    )]
    MonitorPacket,
    #[error(
        "control packet version {got} ({size} bytes) is the {other} GameController's, but the \
         league configured is {league} (version {expected}): set league = \"{other}\" if this \
         robot plays in that league",
        expected = league.control_version()
    )]
    OtherLeague {
        got: u8,
        size: usize,
        other: League,
        league: League,
    },
    #[error("unsupported version {got}, expected {expected} ({league})", expected = league.control_version())]
    WrongVersion { got: u8, league: League },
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
    #[error("{field} {value} does not exist in {league}")]
    NotInLeague {
        field: &'static str,
        value: &'static str,
        league: League,
    },
}

macro_rules! wire_code {
    (-) => {
        None
    };
    ($code:literal) => {
        Some($code)
    };
}

/// Declares a [`refsense_msgs::code_enum!`] whose wire codes differ per league: `code` is refsense's own
/// (the SPL code where the SPL has the value; what `shared/msgs` publishes), `wire_code` the
/// league's (`-`: the league does not have it).
macro_rules! league_enum {
    ($(#[$m:meta])* $name:ident {
        $($variant:ident = $code:literal => $word:literal, spl $spl:tt, hsl $hsl:tt);+ $(;)?
    }) => {
        refsense_msgs::code_enum!($(#[$m])* pub enum $name: u8 { $($variant = $code => $word),+ });

        impl $name {
            /// The code `league`'s GameController uses, `None` if the league has no such value.
            pub fn wire_code(self, league: League) -> Option<u8> {
                match league {
                    League::Spl2025 => match self { $($name::$variant => wire_code!($spl)),+ },
                    League::Hsl2026 => match self { $($name::$variant => wire_code!($hsl)),+ },
                }
            }

            pub fn from_wire(league: League, code: u8) -> Option<$name> {
                $name::ALL.iter().copied().find(|v| v.wire_code(league) == Some(code))
            }

            /// The values `league` has.
            pub fn all_in(league: League) -> impl Iterator<Item = $name> {
                $name::ALL.iter().copied().filter(move |v| v.wire_code(league).is_some())
            }
        }
    };
}

league_enum!(
    /// `state`. The HSL has no STANDBY.
    State {
        Initial = 0 => "initial", spl 0, hsl 0;
        Ready = 1 => "ready", spl 1, hsl 1;
        Set = 2 => "set", spl 2, hsl 2;
        Playing = 3 => "playing", spl 3, hsl 3;
        Finished = 4 => "finished", spl 4, hsl 4;
        Standby = 5 => "standby", spl 5, hsl -;
    }
);

league_enum!(
    /// `setPlay`. The HSL sends a kick-off as `None`.
    SetPlay {
        None = 0 => "none", spl 0, hsl 0;
        GoalKick = 1 => "goal_kick", spl 1, hsl 5;
        PushingFreeKick = 2 => "pushing_free_kick", spl 2, hsl -;
        CornerKick = 3 => "corner_kick", spl 3, hsl 6;
        KickIn = 4 => "kick_in", spl 4, hsl -;
        PenaltyKick = 5 => "penalty_kick", spl 5, hsl 3;
        DirectFreeKick = 6 => "direct_free_kick", spl -, hsl 1;
        IndirectFreeKick = 7 => "indirect_free_kick", spl -, hsl 2;
        ThrowIn = 8 => "throw_in", spl -, hsl 4;
    }
);

refsense_msgs::code_enum!(
    /// `gamePhase` (the same codes in both leagues; the HSL calls overtime "extra time").
    pub enum GamePhase: u8 {
        Normal = 0 => "normal",
        PenaltyShootout = 1 => "penalty_shootout",
        Overtime = 2 => "overtime",
        Timeout = 3 => "timeout",
    }
);

refsense_msgs::code_enum!(
    /// SPL `competitionPhase`
    pub enum CompetitionPhase: u8 {
        RoundRobin = 0 => "round_robin",
        Playoff = 1 => "playoff",
    }
);

refsense_msgs::code_enum!(
    /// SPL `competitionType`
    pub enum CompetitionType: u8 {
        Normal = 0 => "normal",
        MostPasses = 1 => "most_passes",
    }
);

refsense_msgs::code_enum!(
    /// HSL `competitionType`: the division (field and robot size class).
    pub enum Division: u8 {
        Small = 0 => "small",
        Middle = 1 => "middle",
        Large = 2 => "large",
    }
);

refsense_msgs::code_enum!(
    /// `fieldPlayerColour` / `goalkeeperColour` (`TEAM_BLUE` ... `TEAM_GRAY`, both leagues).
    pub enum TeamColour: u8 {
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

league_enum!(
    /// A player's `penalty`. SPL codes 12 and 13 are unused in v18 and rejected; the HSL's
    /// codes are all different (a penalty with the same meaning keeps one name).
    Penalty {
        None = 0 => "none", spl 0, hsl 0;
        IllegalBallContact = 1 => "illegal_ball_contact", spl 1, hsl -;
        PlayerPushing = 2 => "player_pushing", spl 2, hsl 9;
        IllegalMotionInSet = 3 => "illegal_motion_in_set", spl 3, hsl 2;
        InactivePlayer = 4 => "inactive_player", spl 4, hsl -;
        IllegalPosition = 5 => "illegal_position", spl 5, hsl 1;
        LeavingTheField = 6 => "leaving_the_field", spl 6, hsl 7;
        RequestForPickup = 7 => "request_for_pickup", spl 7, hsl 5;
        LocalGameStuck = 8 => "local_game_stuck", spl 8, hsl 3;
        IllegalPositionInSet = 9 => "illegal_position_in_set", spl 9, hsl -;
        PlayerStance = 10 => "player_stance", spl 10, hsl -;
        IllegalMotionInStandby = 11 => "illegal_motion_in_standby", spl 11, hsl -;
        Substitute = 14 => "substitute", spl 14, hsl 11;
        Manual = 15 => "manual", spl 15, hsl -;
        IncapableRobot = 16 => "incapable_robot", spl -, hsl 4;
        BallHolding = 17 => "ball_holding", spl -, hsl 6;
        PlayingWithArmsHands = 18 => "playing_with_arms_hands", spl -, hsl 8;
        SentOff = 19 => "sent_off", spl -, hsl 10;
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

/// What the two layouts carry in bytes 7 and 8; it also says which league's packet this is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// SPL v18: `competitionPhase`, `competitionType`.
    Spl2025 {
        competition_phase: CompetitionPhase,
        competition_type: CompetitionType,
    },
    /// HSL v19: `competitionType` (the division) and `stopped` (play stopped for a set play or
    /// by hand: every timer frozen until play resumes).
    Hsl2026 { division: Division, stopped: bool },
}

impl Variant {
    pub fn league(self) -> League {
        match self {
            Variant::Spl2025 { .. } => League::Spl2025,
            Variant::Hsl2026 { .. } => League::Hsl2026,
        }
    }

    /// A league's variant for a normal game (SPL round robin, HSL small division).
    pub fn default_for(league: League) -> Variant {
        match league {
            League::Spl2025 => Variant::Spl2025 {
                competition_phase: CompetitionPhase::RoundRobin,
                competition_type: CompetitionType::Normal,
            },
            League::Hsl2026 => Variant::Hsl2026 {
                division: Division::Small,
                stopped: false,
            },
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlayerInfo {
    pub penalty: Penalty,
    /// Seconds until the penalty ends (0 when not penalised).
    pub secs_till_unpenalised: u8,
    /// HSL only (0 in SPL packets).
    pub warnings: u8,
    /// HSL only (0 in SPL packets).
    pub cautions: u8,
}

impl Default for PlayerInfo {
    fn default() -> Self {
        PlayerInfo {
            penalty: Penalty::None,
            secs_till_unpenalised: 0,
            warnings: 0,
            cautions: 0,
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
    /// The league's fields of bytes 7 and 8; the packet's league and layout.
    pub variant: Variant,
    /// Wraps at 255; +1 per packet the GameController sends.
    pub packet_number: u8,
    pub players_per_team: u8,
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

/// Parses a packet for robots (`RGme`) of `league`. A monitor packet (`RGTD`) is rejected with
/// [`ControlError::MonitorPacket`]: its state is not delayed, so a robot acting on it would
/// act on information the rules deliberately withhold.
pub fn parse_control(bytes: &[u8], league: League) -> Result<ControlPacket, ControlError> {
    let packet = parse_control_any(bytes, league)?;
    match packet.kind {
        ControlKind::Robots => Ok(packet),
        ControlKind::Monitor => Err(ControlError::MonitorPacket),
    }
}

/// Parses a packet for robots (`RGme`) or a monitor packet (`RGTD`) of `league`, telling which
/// in `kind`. For tools (`team-comms decode`) and tests, never for a robot's decisions.
pub fn parse_control_any(bytes: &[u8], league: League) -> Result<ControlPacket, ControlError> {
    if bytes.len() < 5 {
        return Err(ControlError::WrongLength {
            got: bytes.len(),
            league,
        });
    }
    let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
    let kind = match header {
        CONTROL_HEADER => ControlKind::Robots,
        MONITOR_HEADER => ControlKind::Monitor,
        got => return Err(ControlError::WrongHeader { got }),
    };
    let version = bytes[4];
    if version != league.control_version() {
        return Err(match League::from_control_version(version) {
            Some(other) => ControlError::OtherLeague {
                got: version,
                size: bytes.len(),
                other,
                league,
            },
            None => ControlError::WrongVersion {
                got: version,
                league,
            },
        });
    }
    if bytes.len() != league.control_packet_size() {
        return Err(ControlError::WrongLength {
            got: bytes.len(),
            league,
        });
    }
    let field = |name: &'static str, value: u8| ControlError::InvalidField { field: name, value };
    let players_per_team = bytes[6];
    if players_per_team == 0 || usize::from(players_per_team) > MAX_NUM_PLAYERS {
        return Err(field("playersPerTeam", players_per_team));
    }
    let flag = |name: &'static str, value: u8| match value {
        0 => Ok(false),
        1 => Ok(true),
        v => Err(field(name, v)),
    };
    let variant = match league {
        League::Spl2025 => Variant::Spl2025 {
            competition_phase: CompetitionPhase::from_code(bytes[7])
                .ok_or(field("competitionPhase", bytes[7]))?,
            competition_type: CompetitionType::from_code(bytes[8])
                .ok_or(field("competitionType", bytes[8]))?,
        },
        League::Hsl2026 => Variant::Hsl2026 {
            division: Division::from_code(bytes[7]).ok_or(field("competitionType", bytes[7]))?,
            stopped: flag("stopped", bytes[8])?,
        },
    };
    let game_phase = GamePhase::from_code(bytes[9]).ok_or(field("gamePhase", bytes[9]))?;
    let state = State::from_wire(league, bytes[10]).ok_or(field("state", bytes[10]))?;
    let set_play = SetPlay::from_wire(league, bytes[11]).ok_or(field("setPlay", bytes[11]))?;
    let first_half = flag("firstHalf", bytes[12])?;
    let layout = Layout::of(league);
    let teams = [
        parse_team(bytes, league, layout, 0)?,
        parse_team(bytes, league, layout, 1)?,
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
        variant,
        packet_number: bytes[5],
        players_per_team,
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

fn parse_team(
    bytes: &[u8],
    league: League,
    layout: Layout,
    team: usize,
) -> Result<TeamInfo, ControlError> {
    let at = layout.team_offsets[team];
    let b = &bytes[at..at + layout.team_size];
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
        let r = &b[10 + layout.robot_size * i..10 + layout.robot_size * (i + 1)];
        let code = r[0];
        *p = PlayerInfo {
            penalty: Penalty::from_wire(league, code).ok_or(ControlError::UnknownPenalty {
                team,
                player: i as u8 + 1,
                code,
            })?,
            secs_till_unpenalised: r[1],
            warnings: r.get(2).copied().unwrap_or(0),
            cautions: r.get(3).copied().unwrap_or(0),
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
    pub fn league(&self) -> League {
        self.variant.league()
    }

    /// The wire `version` (18 SPL, 19 HSL).
    pub fn version(&self) -> u8 {
        self.league().control_version()
    }

    /// HSL: play is stopped (a set play not yet resumed, or stopped by hand); always false in
    /// the SPL, whose GameController has no such flag.
    pub fn stopped(&self) -> bool {
        matches!(self.variant, Variant::Hsl2026 { stopped: true, .. })
    }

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

    /// The bytes of this packet in its league's layout (for GameController emulators and
    /// tests), or which value the league does not have (a STANDBY in an HSL packet, say).
    pub fn encode(&self) -> Result<Vec<u8>, ControlError> {
        let league = self.league();
        let not_in = |field: &'static str, value: &'static str| ControlError::NotInLeague {
            field,
            value,
            league,
        };
        let mut b = vec![0u8; league.control_packet_size()];
        b[..4].copy_from_slice(match self.kind {
            ControlKind::Robots => &CONTROL_HEADER,
            ControlKind::Monitor => &MONITOR_HEADER,
        });
        b[4] = league.control_version();
        b[5] = self.packet_number;
        b[6] = self.players_per_team;
        (b[7], b[8]) = match self.variant {
            Variant::Spl2025 {
                competition_phase,
                competition_type,
            } => (competition_phase.code(), competition_type.code()),
            Variant::Hsl2026 { division, stopped } => (division.code(), u8::from(stopped)),
        };
        b[9] = self.game_phase.code();
        b[10] = self
            .state
            .wire_code(league)
            .ok_or(not_in("state", self.state.name()))?;
        b[11] = self
            .set_play
            .wire_code(league)
            .ok_or(not_in("setPlay", self.set_play.name()))?;
        b[12] = u8::from(self.first_half);
        b[13] = self.kicking_team;
        b[14..16].copy_from_slice(&self.secs_remaining.to_le_bytes());
        b[16..18].copy_from_slice(&self.secondary_time.to_le_bytes());
        let layout = Layout::of(league);
        for (team, at) in self.teams.iter().zip(layout.team_offsets) {
            let t = &mut b[at..at + layout.team_size];
            t[0] = team.team_number;
            t[1] = team.field_player_colour.code();
            t[2] = team.goalkeeper_colour.code();
            t[3] = team.goalkeeper;
            t[4] = team.score;
            t[5] = team.penalty_shot;
            t[6..8].copy_from_slice(&team.single_shots.to_le_bytes());
            t[8..10].copy_from_slice(&team.message_budget.to_le_bytes());
            for (i, p) in team.players.iter().enumerate() {
                let r = &mut t[10 + layout.robot_size * i..10 + layout.robot_size * (i + 1)];
                r[0] = p
                    .penalty
                    .wire_code(league)
                    .ok_or(not_in("penalty", p.penalty.name()))?;
                r[1] = p.secs_till_unpenalised;
                if layout.robot_size == 4 {
                    r[2] = p.warnings;
                    r[3] = p.cautions;
                } else if p.warnings != 0 || p.cautions != 0 {
                    return Err(not_in("warnings/cautions", "non-zero"));
                }
            }
        }
        Ok(b)
    }

    /// A plausible SPL packet for robots: see [`ControlPacket::new_game_in`].
    pub fn new_game(home: u8, away: u8, players_per_team: u8) -> ControlPacket {
        ControlPacket::new_game_in(League::Spl2025, home, away, players_per_team)
    }

    /// A plausible packet of `league` for robots: INITIAL, first half, 10 minutes, the league's
    /// message budget for each team, players beyond `players_per_team` substitutes (as the
    /// GameController sends them).
    pub fn new_game_in(league: League, home: u8, away: u8, players_per_team: u8) -> ControlPacket {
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
                message_budget: league.message_budget(),
                players,
            }
        };
        ControlPacket {
            kind: ControlKind::Robots,
            variant: Variant::default_for(league),
            packet_number: 0,
            players_per_team,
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

    const SPL: League = League::Spl2025;
    const HSL: League = League::Hsl2026;

    #[test]
    fn new_game_round_trips_through_the_wire_format_in_both_leagues() {
        for &league in League::ALL {
            let p = ControlPacket::new_game_in(league, 24, 5, 7);
            let bytes = p.encode().unwrap();
            assert_eq!(bytes.len(), league.control_packet_size());
            assert_eq!(parse_control(&bytes, league), Ok(p));
        }
    }

    #[test]
    fn rejects_wrong_length_header_and_version() {
        let bytes = ControlPacket::new_game(24, 5, 7).encode().unwrap();
        assert_eq!(
            parse_control(&bytes[..117], SPL),
            Err(ControlError::WrongLength {
                got: 117,
                league: SPL
            })
        );
        let mut b = bytes.clone();
        b[0] = b'X';
        assert!(matches!(
            parse_control(&b, SPL),
            Err(ControlError::WrongHeader { .. })
        ));
        let mut b = bytes;
        b[4] = 20;
        assert_eq!(
            parse_control(&b, SPL),
            Err(ControlError::WrongVersion {
                got: 20,
                league: SPL
            })
        );
    }

    #[test]
    fn the_other_leagues_packet_is_refused_naming_its_version_and_the_league_configured() {
        let hsl = ControlPacket::new_game_in(HSL, 24, 5, 7).encode().unwrap();
        let e = parse_control(&hsl, SPL).unwrap_err();
        assert_eq!(
            e,
            ControlError::OtherLeague {
                got: 19,
                size: 198,
                other: HSL,
                league: SPL
            }
        );
        let text = e.to_string();
        assert!(
            text.contains("version 19") && text.contains("spl-2025"),
            "{text}"
        );
        let spl = ControlPacket::new_game(24, 5, 7).encode().unwrap();
        let text = parse_control(&spl, HSL).unwrap_err().to_string();
        assert!(
            text.contains("version 18") && text.contains("hsl-2026"),
            "{text}"
        );
    }

    #[test]
    fn hsl_has_no_standby_and_its_own_codes() {
        let mut p = ControlPacket::new_game_in(HSL, 24, 5, 7);
        p.state = State::Standby;
        assert!(matches!(
            p.encode(),
            Err(ControlError::NotInLeague { field: "state", .. })
        ));
        p.state = State::Playing;
        p.set_play = SetPlay::ThrowIn;
        p.variant = Variant::Hsl2026 {
            division: Division::Middle,
            stopped: true,
        };
        p.teams[1].players[2].penalty = Penalty::IllegalMotionInSet;
        p.teams[1].players[2].warnings = 1;
        let b = p.encode().unwrap();
        assert_eq!((b[7], b[8], b[10], b[11]), (1, 1, 3, 4));
        assert_eq!(b[108 + 10 + 4 * 2], 2, "HSL motion in set is code 2");
        assert_eq!(b[108 + 10 + 4 * 2 + 2], 1, "warnings");
        let q = parse_control(&b, HSL).unwrap();
        assert!(q.stopped());
        assert_eq!(q, p);
        let mut b = b;
        b[10] = 5;
        assert_eq!(
            parse_control(&b, HSL),
            Err(ControlError::InvalidField {
                field: "state",
                value: 5
            })
        );
    }

    #[test]
    fn monitor_packets_are_not_for_robots() {
        let mut p = ControlPacket::new_game(24, 5, 7);
        p.kind = ControlKind::Monitor;
        let b = p.encode().unwrap();
        assert_eq!(parse_control(&b, SPL), Err(ControlError::MonitorPacket));
        assert_eq!(parse_control_any(&b, SPL), Ok(p));
    }

    #[test]
    fn rejects_out_of_range_fields_and_team_numbers() {
        let base = ControlPacket::new_game(24, 5, 7).encode().unwrap();
        let with = |at: usize, v: u8| {
            let mut b = base.clone();
            b[at] = v;
            parse_control(&b, SPL)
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

    #[test]
    fn every_wire_code_maps_to_one_value_per_league() {
        for &league in League::ALL {
            for code in 0..=255u8 {
                if let Some(s) = SetPlay::from_wire(league, code) {
                    assert_eq!(s.wire_code(league), Some(code));
                }
                if let Some(p) = Penalty::from_wire(league, code) {
                    assert_eq!(p.wire_code(league), Some(code));
                }
            }
        }
        assert_eq!(State::all_in(HSL).count(), 5);
        assert_eq!(Penalty::all_in(HSL).count(), 12);
        assert_eq!(SetPlay::all_in(HSL).count(), 7);
        // The SPL's codes are refsense's own codes.
        for p in Penalty::all_in(SPL) {
            assert_eq!(p.wire_code(SPL), Some(p.code()));
        }
    }
}
