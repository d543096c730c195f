//! Property tests: no parser panics on any input, and encode/decode round-trips.

use proptest::prelude::*;
use refsense_spl::{
    CompetitionPhase, CompetitionType, ControlKind, ControlPacket, Division, GamePhase,
    GestureAnnouncement, GestureKind, KICKING_TEAM_NONE, League, Penalty, PlayerInfo, Relayed,
    RelayedSighting, RobotStatus, STATUS_PACKET_SIZE, SetPlay, State, StatusPacket,
    TEAM_MESSAGE_MAX_BYTES, TeamColour, TeamInfo, TeamMessage, TimeReference, Variant,
    WhistleAnnouncement, WhistleSource, parse_control, parse_control_any,
};

fn pick<T: Copy + std::fmt::Debug + 'static>(all: &'static [T]) -> impl Strategy<Value = T> {
    proptest::sample::select(all)
}

fn league() -> impl Strategy<Value = League> {
    pick(League::ALL)
}

fn player(league: League) -> impl Strategy<Value = PlayerInfo> {
    let extra: u8 = if league == League::Hsl2026 { 255 } else { 0 };
    (
        proptest::sample::select(Penalty::all_in(league).collect::<Vec<_>>()),
        any::<u8>(),
        0..=extra,
        0..=extra,
    )
        .prop_map(
            |(penalty, secs_till_unpenalised, warnings, cautions)| PlayerInfo {
                penalty,
                secs_till_unpenalised,
                warnings,
                cautions,
            },
        )
}

fn variant(league: League) -> BoxedStrategy<Variant> {
    match league {
        League::Spl2025 => (pick(CompetitionPhase::ALL), pick(CompetitionType::ALL))
            .prop_map(|(competition_phase, competition_type)| Variant::Spl2025 {
                competition_phase,
                competition_type,
            })
            .boxed(),
        League::Hsl2026 => (pick(Division::ALL), any::<bool>())
            .prop_map(|(division, stopped)| Variant::Hsl2026 { division, stopped })
            .boxed(),
    }
}

fn team(league: League, number: u8) -> impl Strategy<Value = TeamInfo> {
    (
        pick(TeamColour::ALL),
        pick(TeamColour::ALL),
        0u8..=20,
        any::<u8>(),
        any::<u8>(),
        any::<u16>(),
        any::<u16>(),
        proptest::array::uniform20(player(league)),
    )
        .prop_map(
            move |(fc, gc, goalkeeper, score, penalty_shot, single_shots, budget, players)| {
                TeamInfo {
                    team_number: number,
                    field_player_colour: fc,
                    goalkeeper_colour: gc,
                    goalkeeper,
                    score,
                    penalty_shot,
                    single_shots,
                    message_budget: budget,
                    players,
                }
            },
        )
}

/// Any valid packet of either league.
fn control() -> impl Strategy<Value = ControlPacket> {
    (league(), any::<u8>(), any::<u8>())
        .prop_filter("distinct teams", |(_, a, b)| a != b)
        .prop_flat_map(|(league, a, b)| {
            (
                (
                    prop_oneof![Just(ControlKind::Robots), Just(ControlKind::Monitor)],
                    any::<u8>(),
                    1u8..=20,
                    variant(league),
                    pick(GamePhase::ALL),
                    proptest::sample::select(State::all_in(league).collect::<Vec<_>>()),
                    proptest::sample::select(SetPlay::all_in(league).collect::<Vec<_>>()),
                ),
                (
                    any::<bool>(),
                    prop_oneof![Just(a), Just(b), Just(KICKING_TEAM_NONE)],
                    any::<i16>(),
                    any::<i16>(),
                    team(league, a),
                    team(league, b),
                ),
            )
        })
        .prop_map(
            |(
                (kind, packet_number, ppt, variant, gphase, state, set_play),
                (first_half, kicking_team, secs, sec2, t0, t1),
            )| ControlPacket {
                kind,
                variant,
                packet_number,
                players_per_team: ppt,
                game_phase: gphase,
                state,
                set_play,
                first_half,
                kicking_team,
                secs_remaining: secs,
                secondary_time: sec2,
                teams: [t0, t1],
            },
        )
}

fn unit() -> impl Strategy<Value = f32> {
    0.0f32..=1.0
}

fn team_message() -> impl Strategy<Value = TeamMessage> {
    let source = (
        any::<i16>(),
        any::<i16>(),
        -3142i16..=3142,
        any::<u8>(),
        any::<u8>(),
        // Rival bearings: none (most sources) or an angle.
        proptest::array::uniform2(prop_oneof![
            3 => Just(refsense_spl::NO_RIVAL),
            1 => -3142i16..=3142,
        ]),
    )
        .prop_map(|(x, y, b, d, c, r)| WhistleSource {
            x_mm: x,
            y_mm: y,
            bearing_mrad: b,
            distance_dm: d,
            confidence: c,
            rivals_mrad: r,
        });
    let whistle = (
        any::<i32>(),
        unit(),
        0u8..=8,
        0u8..=8,
        proptest::option::of(source.clone()),
        proptest::collection::vec((1u8..=20, source), 0..=19),
    )
        .prop_map(|(o, c, a, b, source, relays)| {
            let mut relayed = Relayed::default();
            for (player, source) in relays {
                relayed.push(RelayedSighting { player, source });
            }
            WhistleAnnouncement {
                offset_ms: o,
                confidence: c,
                channels_voted: a.min(b),
                channels_used: a.max(b),
                source,
                relayed,
            }
        });
    let gesture = (
        any::<i32>(),
        unit(),
        prop_oneof![
            Just(GestureKind::Ready),
            Just(GestureKind::KickInOwnTeam),
            Just(GestureKind::KickInOpponent)
        ],
    )
        .prop_map(|(offset_ms, probability, kind)| GestureAnnouncement {
            offset_ms,
            probability,
            kind,
        });
    let status = (
        any::<i16>(),
        any::<i16>(),
        any::<i16>(),
        any::<bool>(),
        any::<u8>(),
    )
        .prop_map(|(x, y, t, fallen, age)| RobotStatus {
            pose_x_mm: x,
            pose_y_mm: y,
            pose_theta_mrad: t,
            fallen,
            ball_age_ds: age,
        });
    (
        1u8..=20,
        0u8..=254,
        any::<u16>(),
        prop_oneof![
            Just(TimeReference::SendTime),
            any::<u8>().prop_map(TimeReference::GcPacket)
        ],
        proptest::option::of(whistle),
        proptest::option::of(gesture),
        proptest::option::of(status),
    )
        .prop_map(
            |(player_number, team_number, counter, time_reference, whistle, gesture, status)| {
                TeamMessage {
                    player_number,
                    team_number,
                    counter,
                    time_reference,
                    whistle: whistle.map(|mut w| {
                        // A sender never relays itself.
                        let mut relayed = Relayed::default();
                        for r in w.relayed.iter().filter(|r| r.player != player_number) {
                            relayed.push(*r);
                        }
                        w.relayed = relayed;
                        w
                    }),
                    gesture,
                    status,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn parsers_never_panic_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..260)) {
        for &league in League::ALL {
            let _ = parse_control_any(&bytes, league);
        }
        let _ = StatusPacket::parse(&bytes);
        let _ = TeamMessage::parse(&bytes);
    }

    #[test]
    fn parsers_never_panic_on_right_sized_bytes_with_valid_headers(
        league in league(),
        mut control in proptest::collection::vec(any::<u8>(), 198),
        mut status in proptest::collection::vec(any::<u8>(), STATUS_PACKET_SIZE),
        mut team in proptest::collection::vec(any::<u8>(), 9..40),
    ) {
        control.truncate(league.control_packet_size());
        control[..4].copy_from_slice(b"RGme");
        control[4] = league.control_version();
        status[..5].copy_from_slice(b"RGrt\x04");
        team[..3].copy_from_slice(b"RF\x01");
        let _ = parse_control(&control, league);
        let _ = StatusPacket::parse(&status);
        let _ = TeamMessage::parse(&team);
    }

    #[test]
    fn control_packets_round_trip(p in control()) {
        let bytes = p.encode().unwrap();
        prop_assert_eq!(bytes.len(), p.league().control_packet_size());
        prop_assert_eq!(parse_control_any(&bytes, p.league()), Ok(p));
    }

    #[test]
    fn accepted_control_bytes_re_encode_identically(p in control(), at in 0usize..198, v in any::<u8>()) {
        let mut bytes = p.encode().unwrap();
        let at = at % bytes.len();
        bytes[at] = v;
        if let Ok(q) = parse_control_any(&bytes, p.league()) {
            prop_assert_eq!(q.encode().unwrap(), bytes);
        }
    }

    #[test]
    fn status_packets_round_trip(
        player in 1u8..=20, team in any::<u8>(), fallen in any::<bool>(),
        pose in proptest::array::uniform3(-1e5f32..1e5), age in -1f32..1e4,
        ball in proptest::array::uniform2(-1e5f32..1e5),
    ) {
        let s = StatusPacket { player_number: player, team_number: team, fallen, pose, ball_age_s: age, ball_mm: ball };
        prop_assert_eq!(StatusPacket::parse(&s.encode().unwrap()), Ok(s));
    }

    #[test]
    fn team_messages_round_trip_within_the_leagues_limits(m in team_message()) {
        let bytes = m.encode().unwrap();
        // Without relayed sightings within the SPL's limit, with them within the HSL's.
        if m.whistle.is_none_or(|w| w.relayed.is_empty()) {
            prop_assert!(bytes.len() <= TEAM_MESSAGE_MAX_BYTES);
        }
        prop_assert!(bytes.len() <= League::Hsl2026.team_message_max_bytes());
        prop_assert_eq!(bytes.len(), m.encoded_len());
        prop_assert_eq!(TeamMessage::parse(&bytes), Ok(m));
    }

    #[test]
    fn accepted_team_bytes_re_encode_identically(m in team_message(), at in 0usize..36, v in any::<u8>()) {
        let mut bytes = m.encode().unwrap();
        let at = at % bytes.len();
        bytes[at] = v;
        if let Ok(q) = TeamMessage::parse(&bytes) {
            // NaN payload bits aside (rejected anyway), parsing is injective.
            prop_assert_eq!(q.encode().unwrap(), bytes);
        }
    }
}
