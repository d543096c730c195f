//! The team-comms state machine on a byte-driven sequence of inputs: each step reads an op byte
//! and a time step, then the op's own bytes (a raw or a well-formed GameController packet or
//! teammate message, an own whistle, gesture or pose, a tick, a long silence), and feeds
//! `TeamComms::process(now, input)` as the service loop does, in each league's profile. Never a
//! panic (overflow checks on in the corpus test's debug build); what comes out is well formed.

use std::net::{IpAddr, Ipv4Addr};

use refsense_msgs::{GameState, GestureEvent, RobotPose, WhistleEvent};
use refsense_spl::{
    ControlPacket, GestureAnnouncement, GestureKind, League, Penalty, SetPlay, State, StatusPacket,
    TeamMessage, TimeReference, WhistleAnnouncement, WhistleSource,
};
use team_comms::{Config, Input, TeamComms};

use refsense_msgs::NS_PER_MS;

/// Reads the fuzz input front to back; past its end every read is `None` or zero.
struct Bytes<'a>(&'a [u8]);

impl<'a> Bytes<'a> {
    fn u8(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }
    fn byte(&mut self) -> u8 {
        self.u8().unwrap_or(0)
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.byte(), self.byte()])
    }
    fn i16(&mut self) -> i16 {
        self.u16() as i16
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }
    /// A value in [0, 1].
    fn unit(&mut self) -> f32 {
        f32::from(self.byte()) / 255.0
    }
    /// Any f32 bit pattern: NaN and infinities included.
    fn f32_bits(&mut self) -> f32 {
        f32::from_bits(self.i32() as u32)
    }
    fn take(&mut self, n: usize) -> &'a [u8] {
        let (a, b) = self.0.split_at(n.min(self.0.len()));
        self.0 = b;
        a
    }
    fn pick<T: Copy>(&mut self, all: &[T]) -> T {
        all[usize::from(self.byte()) % all.len()]
    }
}

/// The sender of a datagram: the GameController's host, another host, or a teammate's SPL
/// address (`10.0.<team>.<player>`), so the trust rules see pinned, foreign and bound senders.
fn sender(b: &mut Bytes, team: u8) -> IpAddr {
    match b.byte() % 4 {
        0 => IpAddr::V4(Ipv4Addr::new(10, 0, 0, 1)),
        1 => IpAddr::V4(Ipv4Addr::new(10, 0, 0, 66)),
        2 => IpAddr::V4(Ipv4Addr::LOCALHOST),
        _ => IpAddr::V4(Ipv4Addr::new(10, 0, team, b.byte() % 8)),
    }
}

/// Runs one input sequence through a `TeamComms` with the default config (team 24, player 1)
/// of each league.
pub fn team_comms(data: &[u8]) {
    for &league in League::ALL {
        team_comms_in(league, data);
    }
}

fn team_comms_in(league: League, data: &[u8]) {
    let config = Config::from_toml_with("", Some(league)).expect("the league's defaults");
    let (team, me) = (config.team_number, config.player_number);
    let max_bytes = league.team_message_max_bytes();
    let (states, set_plays, penalties): (Vec<State>, Vec<SetPlay>, Vec<Penalty>) = (
        State::all_in(league).collect(),
        SetPlay::all_in(league).collect(),
        Penalty::all_in(league).collect(),
    );
    let mut tc = TeamComms::new(config);
    let mut b = Bytes(data);
    // CLOCK_MONOTONIC of a robot up for a while: whistles may start before it.
    let mut now: u64 = 3_600_000 * NS_PER_MS;
    let mut gc = ControlPacket::new_game_in(league, team, team.wrapping_add(1), 7);
    let mut messages_out = 0u64;
    while let Some(op) = b.u8() {
        now += u64::from(b.byte()) * 10 * NS_PER_MS;
        let encoded;
        let input = match op % 9 {
            0 => {
                let n = usize::from(b.byte());
                let from = sender(&mut b, team);
                Input::Control {
                    bytes: b.take(n),
                    from,
                }
            }
            1 => {
                let n = usize::from(b.byte());
                let from = sender(&mut b, team);
                Input::Team {
                    bytes: b.take(n),
                    from,
                }
            }
            2 => {
                gc.packet_number = gc.packet_number.wrapping_add(1);
                gc.state = b.pick(&states);
                gc.set_play = b.pick(&set_plays);
                gc.kicking_team = b.pick(&[team, team.wrapping_add(1), 255]);
                gc.secs_remaining = b.i16();
                gc.first_half = b.byte() & 1 == 1;
                let t = &mut gc.teams[usize::from(b.byte() & 1)];
                t.message_budget = b.u16();
                let p = &mut t.players[usize::from(b.byte()) % t.players.len()];
                p.penalty = b.pick(&penalties);
                p.secs_till_unpenalised = b.byte();
                encoded = gc.encode().expect("values of the league encode");
                Input::Control {
                    bytes: &encoded,
                    from: sender(&mut b, team),
                }
            }
            3 => {
                let m = teammate_message(&mut b, team);
                match m.encode() {
                    Ok(bytes) => encoded = bytes,
                    Err(_) => continue,
                }
                Input::Team {
                    bytes: &encoded,
                    from: sender(&mut b, team),
                }
            }
            4 => {
                let start_ns = now.saturating_sub(u64::from(b.u16()) * NS_PER_MS);
                let used = b.byte() % 9;
                Input::Whistle(WhistleEvent {
                    start_ns,
                    end_ns: now,
                    confidence: b.unit(),
                    channel_mask: b.byte(),
                    channels_used: used,
                    kind: b.byte() & 1,
                    azimuth_rad: b.f32_bits(),
                    direction_confidence: b.unit(),
                    distance_m: b.f32_bits(),
                    ..WhistleEvent::default()
                })
            }
            5 => Input::Gesture(GestureEvent {
                first_frame_ns: now.saturating_sub(u64::from(b.u16()) * NS_PER_MS),
                last_frame_ns: now,
                frames: u32::from(b.byte()),
                probability: b.unit(),
                gesture: b.byte(),
                _reserved: [0; 7],
            }),
            6 => Input::Pose(RobotPose {
                x_m: b.f32_bits(),
                y_m: b.f32_bits(),
                theta_rad: b.f32_bits(),
                confidence: b.unit(),
                head_yaw_rad: b.f32_bits(),
                ball_x_m: b.f32_bits(),
                ball_y_m: b.f32_bits(),
                ball_age_s: b.f32_bits(),
                fallen: b.byte() & 1,
                _reserved: [0; 7],
            }),
            7 => Input::Tick,
            _ => {
                // A long silence: a GameController or teammate gone for up to 65 s.
                now += u64::from(b.u16()) * NS_PER_MS;
                Input::Tick
            }
        };
        let out = tc.process(now, input);
        for m in &out.team_messages {
            assert!(m.len() <= max_bytes, "{} bytes", m.len());
            let parsed = TeamMessage::parse(m).expect("what we send parses");
            assert_eq!((parsed.team_number, parsed.player_number), (team, me));
        }
        messages_out += out.team_messages.len() as u64;
        if let Some(s) = &out.status {
            StatusPacket::parse(s).expect("our status packet parses");
        }
        if let Some(d) = &out.decision {
            assert!(GameState::from_code(d.state).is_some(), "{d:?}");
        }
        assert_eq!(tc.stats.team_sent, messages_out, "sent = counted");
    }
}

/// A well-formed message of our team from any player number (our own included: an echo).
fn teammate_message(b: &mut Bytes<'_>, team: u8) -> TeamMessage {
    let flags = b.byte();
    TeamMessage {
        player_number: 1 + b.byte() % 20,
        team_number: team,
        counter: b.u16(),
        time_reference: if flags & 1 == 0 {
            TimeReference::GcPacket(b.byte())
        } else {
            TimeReference::SendTime
        },
        whistle: (flags & 2 != 0).then(|| {
            let used = b.byte() % 9;
            WhistleAnnouncement {
                offset_ms: b.i32(),
                confidence: b.unit(),
                channels_voted: b.byte() % (used + 1),
                channels_used: used,
                source: (flags & 4 != 0).then(|| WhistleSource {
                    x_mm: b.i16(),
                    y_mm: b.i16(),
                    bearing_mrad: b.i16() % 3143,
                    distance_dm: b.byte(),
                    confidence: b.byte(),
                    rivals_mrad: [(); 2].map(|_| match b.byte() % 4 {
                        0 => b.i16() % 3143,
                        _ => refsense_spl::NO_RIVAL,
                    }),
                }),
                relayed: Default::default(),
            }
        }),
        gesture: (flags & 8 != 0).then(|| GestureAnnouncement {
            offset_ms: b.i32(),
            probability: b.unit(),
            kind: b.pick(&[
                GestureKind::Ready,
                GestureKind::KickInOwnTeam,
                GestureKind::KickInOpponent,
            ]),
        }),
        status: None,
    }
}
