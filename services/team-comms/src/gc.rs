//! The GameController as this robot sees it: the latest state, set play and kicking team with
//! the local time each began, who is active (not penalised), penalties that just appeared, and
//! when the next status packet is due.

use refsense_spl::{ControlPacket, GamePhase, KICKING_TEAM_NONE, Penalty, SetPlay, State};

/// What the GameController last said.
#[derive(Debug, Clone, Copy)]
pub struct GcView {
    pub state: State,
    pub set_play: SetPlay,
    pub kicking_team: u8,
    pub game_phase: GamePhase,
    /// HSL: play is stopped (never in the SPL).
    pub stopped: bool,
    pub opponent: u8,
    /// Local arrival of the first packet showing `state` / `set_play`.
    pub state_since_ns: u64,
    pub set_play_since_ns: u64,
    /// Local arrival of the latest packet.
    pub packet_ns: u64,
}

/// What one accepted control packet changed.
#[derive(Debug, Clone, Copy)]
pub struct GcChange {
    pub state_changed: bool,
    pub set_play_changed: bool,
    /// When the change happened: right after the last packet that still showed the old value
    /// (packets may have been lost in between).
    pub changed_at_ns: u64,
    /// A player of ours got this penalty with this packet.
    pub motion_in_set: bool,
    pub motion_in_standby: bool,
}

#[derive(Debug)]
pub struct GameController {
    view: Option<GcView>,
    penalties: [Penalty; refsense_spl::MAX_NUM_PLAYERS],
    active_mask: u32,
    last_status_ns: Option<u64>,
}

impl GameController {
    /// Before any packet every player up to `players_per_team` counts as active.
    pub fn new(players_per_team: u8) -> GameController {
        let ppt = players_per_team.clamp(1, 20);
        GameController {
            view: None,
            penalties: [Penalty::None; refsense_spl::MAX_NUM_PLAYERS],
            active_mask: (1u32 << ppt) - 1,
            last_status_ns: None,
        }
    }

    pub fn view(&self) -> Option<GcView> {
        self.view
    }

    pub fn state_is(&self, state: State) -> bool {
        self.view.is_some_and(|g| g.state == state)
    }

    /// Bit `p - 1` set for every player `p` that the GameController shows unpenalised.
    pub fn active_mask(&self) -> u32 {
        self.active_mask
    }

    /// Takes a valid packet that carries our team (`team_number`).
    pub fn accept(&mut self, now_ns: u64, packet: &ControlPacket, team_number: u8) -> GcChange {
        let (mut motion_in_set, mut motion_in_standby) = (false, false);
        if let Some(team) = packet.team(team_number) {
            let mut active = 0;
            for (i, p) in team.players.iter().enumerate() {
                if i < usize::from(packet.players_per_team) && p.penalty == Penalty::None {
                    active |= 1 << i;
                }
                if p.penalty != self.penalties[i] {
                    motion_in_set |= p.penalty == Penalty::IllegalMotionInSet;
                    motion_in_standby |= p.penalty == Penalty::IllegalMotionInStandby;
                }
                self.penalties[i] = p.penalty;
            }
            self.active_mask = active;
        }
        let opponent = packet
            .opponent_of(team_number)
            .map_or(KICKING_TEAM_NONE, |t| t.team_number);
        let previous = self.view;
        let state_changed = previous.is_none_or(|g| g.state != packet.state);
        let set_play_changed = previous.is_none_or(|g| g.set_play != packet.set_play);
        let changed_at_ns = previous.map_or(now_ns, |g| g.packet_ns);
        self.view = Some(GcView {
            state: packet.state,
            set_play: packet.set_play,
            kicking_team: packet.kicking_team,
            game_phase: packet.game_phase,
            stopped: packet.stopped(),
            opponent,
            state_since_ns: if state_changed {
                changed_at_ns
            } else {
                previous.map_or(now_ns, |g| g.state_since_ns)
            },
            set_play_since_ns: if set_play_changed || state_changed {
                changed_at_ns
            } else {
                previous.map_or(now_ns, |g| g.set_play_since_ns)
            },
            packet_ns: now_ns,
        });
        GcChange {
            state_changed,
            set_play_changed,
            changed_at_ns,
            motion_in_set,
            motion_in_standby,
        }
    }

    /// Whether a status packet is due now (at `rate_hz`, clamped to the rules' 1-2 Hz; none
    /// before the first control packet). Call [`GameController::status_sent`] once it is sent.
    pub fn status_due(&self, now_ns: u64, rate_hz: f32) -> bool {
        let period_ns = (1e9 / f64::from(rate_hz.clamp(1.0, 2.0))) as u64;
        self.view.is_some() && self.last_status_ns.is_none_or(|t| now_ns >= t + period_ns)
    }

    pub fn status_sent(&mut self, now_ns: u64) {
        self.last_status_ns = Some(now_ns);
    }
}
