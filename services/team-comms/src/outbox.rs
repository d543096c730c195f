//! Team messages out: announcements scheduled with a per-rank backoff, dropped when the team
//! has already heard enough of them, repeated `copies` times against loss, packed one whistle
//! and one gesture per message with the periodic robot status, and sent only within the
//! message budget.

use refsense_msgs::RobotPose;
use refsense_spl::{
    GestureAnnouncement, GestureKind, League, Relayed, RobotStatus, State, TeamMessage,
    WhistleAnnouncement,
};

use crate::budget::{Budget, Priority};
use crate::clock::CommonClock;
use crate::config::BudgetConfig;
use crate::consensus::{WhistleDetection, bit};
use crate::gc::GcView;
use crate::service::Stats;
use crate::time::ms;
use crate::whistle::WhistlePolicy;

/// How long an announcement that cannot be judged yet waits before it is looked at again.
const RECHECK_MS: u64 = 50;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Announcement {
    Whistle(WhistleDetection),
    Gesture {
        time_ns: u64,
        probability: f32,
        kind: GestureKind,
    },
}

#[derive(Debug, Clone, Copy)]
struct Scheduled {
    at_ns: u64,
    what: Announcement,
    /// 0 = first copy (checked for dedup), > 0 = repeat copy.
    copy: u8,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Send,
    /// Not yet decidable: wait for the GameController state.
    Later,
    Drop,
}

/// What the outbox needs to know of the rest of the service when it flushes.
#[derive(Debug)]
pub struct TeamView<'a> {
    pub gc: Option<&'a GcView>,
    pub active_mask: u32,
    pub whistle: &'a WhistlePolicy,
    pub ready_blocked: bool,
    pub clock: &'a CommonClock,
}

#[derive(Debug)]
pub struct Outbox {
    config: BudgetConfig,
    /// The league's team message limit.
    max_bytes: usize,
    team_number: u8,
    me: u8,
    budget: Budget,
    scheduled: Vec<Scheduled>,
    counter: u16,
    last_status_message_ns: u64,
    /// Detection time of our own last announced whistle.
    own_whistle_announced_ns: Option<u64>,
    /// Last time anyone (own or teammate) announced a ready gesture / kick-in.
    ready_announced_ns: Option<u64>,
    kick_in_announced_ns: Option<u64>,
}

impl Outbox {
    pub fn new(
        league: League,
        config: BudgetConfig,
        half_duration_s: u32,
        team_number: u8,
        me: u8,
    ) -> Outbox {
        Outbox {
            max_bytes: league.team_message_max_bytes(),
            budget: Budget::new(config.clone(), half_duration_s),
            config,
            team_number,
            me,
            scheduled: Vec::new(),
            counter: 0,
            last_status_message_ns: 0,
            own_whistle_announced_ns: None,
            ready_announced_ns: None,
            kick_in_announced_ns: None,
        }
    }

    pub fn budget(&self) -> &Budget {
        &self.budget
    }

    pub fn budget_mut(&mut self) -> &mut Budget {
        &mut self.budget
    }

    pub fn next_due_ns(&self) -> Option<u64> {
        self.scheduled.iter().map(|s| s.at_ns).min()
    }

    /// Announces `what` after this robot's backoff: rank among the active players times
    /// `backoff_per_rank_ms`, so the lowest-numbered active robot speaks first and the others
    /// can see it was heard.
    pub fn announce(&mut self, now_ns: u64, active_mask: u32, what: Announcement) {
        let rank = (active_mask & (bit(self.me).wrapping_sub(1))).count_ones();
        let backoff = u64::from(rank) * ms(self.config.backoff_per_rank_ms);
        self.scheduled.push(Scheduled {
            at_ns: now_ns + backoff,
            what,
            copy: 0,
        });
    }

    /// A teammate announced a gesture of this kind: ours waits out the refractory.
    pub fn heard_gesture(&mut self, kind: GestureKind, now_ns: u64) {
        match kind {
            GestureKind::Ready => self.ready_announced_ns = Some(now_ns),
            GestureKind::KickInOwnTeam | GestureKind::KickInOpponent => {
                self.kick_in_announced_ns = Some(now_ns)
            }
        }
    }

    /// A whistle we announced turned out not to be ours: its announcement must not hold back
    /// the announcement of the next whistle (our referee's, seconds later).
    pub fn whistle_rejected(&mut self) {
        self.own_whistle_announced_ns = None;
    }

    /// Whether an announcement is still worth its message when it falls due.
    fn still_needed(&self, s: &Scheduled, now_ns: u64, team: &TeamView) -> Verdict {
        match s.what {
            Announcement::Whistle(d)
                if !team.whistle.matters(team.gc, d.time_ns)
                    && team.whistle.may_matter(team.gc, d.time_ns, now_ns) =>
            {
                Verdict::Later
            }
            _ if self.worth_sending(s, now_ns, team) => Verdict::Send,
            _ => Verdict::Drop,
        }
    }

    fn worth_sending(&self, s: &Scheduled, now_ns: u64, team: &TeamView) -> bool {
        let b = &self.config;
        match s.what {
            Announcement::Whistle(d) => {
                if !team.whistle.matters(team.gc, d.time_ns) {
                    return false;
                }
                if s.copy > 0 {
                    return true;
                }
                if self
                    .own_whistle_announced_ns
                    .is_some_and(|t| d.time_ns < t + ms(b.whistle_refractory_ms))
                {
                    return false;
                }
                // A whistle the team is unsure of: every robot's sighting is one more look.
                if team.whistle.unsure_of(d.time_ns) {
                    return true;
                }
                // What the team has already heard on the air: teammates' announcements.
                let me = bit(self.me);
                let consensus = team.whistle.consensus();
                let (mask, weight) = consensus.support_near(d.time_ns, team.active_mask);
                let announced_mask = mask & !me;
                let own_weight = if mask & me != 0 { d.weight() } else { 0.0 };
                // One announcer more than the policy needs: with 30 % loss a receiver then
                // still gets enough of them (see README).
                !consensus.satisfied(
                    announced_mask,
                    weight - own_weight,
                    team.active_mask,
                    u32::from(b.extra_announcers),
                )
            }
            Announcement::Gesture { kind, .. } => {
                let state_is = |st: State| team.gc.is_some_and(|g| g.state == st);
                let (heard, refractory_ms, matters) = match kind {
                    GestureKind::Ready => (
                        self.ready_announced_ns,
                        b.ready_refractory_ms,
                        state_is(State::Standby) && !team.ready_blocked,
                    ),
                    _ => (
                        self.kick_in_announced_ns,
                        b.kick_in_refractory_ms,
                        state_is(State::Playing),
                    ),
                };
                matters && (s.copy > 0 || heard.is_none_or(|t| now_ns >= t + ms(refractory_ms)))
            }
        }
    }

    /// The team message to broadcast now, if any: the due whistle and gesture announcements
    /// still worth sending, and the robot status when its interval is over (`pose` is asked
    /// only then).
    pub fn flush(
        &mut self,
        now_ns: u64,
        team: &TeamView,
        pose: &mut dyn FnMut() -> RobotPose,
        stats: &mut Stats,
    ) -> Vec<Vec<u8>> {
        let (due, later): (Vec<Scheduled>, Vec<Scheduled>) =
            self.scheduled.drain(..).partition(|s| s.at_ns <= now_ns);
        self.scheduled = later;
        let mut whistle = None;
        let mut gesture = None;
        let mut first_copy = false;
        for s in due {
            match self.still_needed(&s, now_ns, team) {
                Verdict::Send => {}
                Verdict::Later => {
                    self.scheduled.push(Scheduled {
                        at_ns: now_ns + ms(RECHECK_MS),
                        ..s
                    });
                    continue;
                }
                Verdict::Drop => {
                    stats.announcements_deduplicated += 1;
                    continue;
                }
            }
            match s.what {
                Announcement::Whistle(_) if whistle.is_none() => whistle = Some(s),
                Announcement::Gesture { .. } if gesture.is_none() => gesture = Some(s),
                _ => continue,
            }
            first_copy |= s.copy == 0;
        }
        let mut messages = Vec::new();
        let status_due = self.config.status_message_interval_s > 0
            && now_ns
                >= self.last_status_message_ns
                    + ms(self.config.status_message_interval_s.saturating_mul(1_000));
        if whistle.is_none() && gesture.is_none() && !status_due {
            return messages;
        }
        let priority = if first_copy {
            Priority::Announcement
        } else {
            Priority::Optional
        };
        if !self.budget.try_spend(priority) {
            stats.budget_refused += 1;
            return messages;
        }
        // Where the league's size limit has the room (HSL), a whistle announcement also carries
        // where the teammates heard it from, for robots that lost their messages.
        let relayed = match whistle.map(|s| s.what) {
            Some(Announcement::Whistle(d))
                if self.max_bytes >= refsense_spl::MAX_RELAYED_MESSAGE_BYTES =>
            {
                team.whistle.relayable(d.time_ns)
            }
            _ => Relayed::default(),
        };
        let message = self.message(
            now_ns, team.clock, whistle, gesture, status_due, pose, relayed,
        );
        match message.encode() {
            Ok(bytes) => {
                assert!(
                    bytes.len() <= self.max_bytes,
                    "team message format exceeds the league's {}-byte limit",
                    self.max_bytes
                );
                self.counter = self.counter.wrapping_add(1);
                stats.team_sent += 1;
                if status_due {
                    self.last_status_message_ns = now_ns;
                }
                for s in [whistle, gesture].into_iter().flatten() {
                    self.after_sent(&s, now_ns, team.whistle);
                }
                messages.push(bytes);
            }
            Err(e) => tracing::warn!(error = %e, "could not encode a team message"),
        }
        messages
    }

    #[allow(clippy::too_many_arguments)]
    fn message(
        &self,
        now_ns: u64,
        clock: &CommonClock,
        whistle: Option<Scheduled>,
        gesture: Option<Scheduled>,
        status_due: bool,
        pose: &mut dyn FnMut() -> RobotPose,
        relayed: Relayed,
    ) -> TeamMessage {
        let (time_reference, _) = clock.encode(now_ns, now_ns);
        let offset = |t: u64| {
            let (r, o) = clock.encode(t, now_ns);
            debug_assert_eq!(r, time_reference, "one reference per message");
            o
        };
        TeamMessage {
            player_number: self.me,
            team_number: self.team_number,
            counter: self.counter,
            time_reference,
            whistle: whistle.and_then(|s| match s.what {
                Announcement::Whistle(d) => Some(WhistleAnnouncement {
                    offset_ms: offset(d.time_ns),
                    confidence: d.confidence,
                    channels_voted: d.channels_voted,
                    channels_used: d.channels_used,
                    source: d
                        .sighting
                        .map(|s| refsense_spl::WhistleSource::from_sighting(&s)),
                    relayed,
                }),
                Announcement::Gesture { .. } => None,
            }),
            gesture: gesture.and_then(|s| match s.what {
                Announcement::Gesture {
                    time_ns,
                    probability,
                    kind,
                } => Some(GestureAnnouncement {
                    offset_ms: offset(time_ns),
                    probability,
                    kind,
                }),
                Announcement::Whistle(_) => None,
            }),
            status: status_due.then(|| {
                let p = pose();
                RobotStatus {
                    pose_x_mm: refsense_spl::to_mm(p.x_m),
                    pose_y_mm: refsense_spl::to_mm(p.y_m),
                    pose_theta_mrad: refsense_spl::to_mrad(p.theta_rad),
                    fallen: p.fallen != 0,
                    ball_age_ds: if p.ball_age_s >= 0.0 {
                        (p.ball_age_s * 10.0).round().clamp(0.0, 255.0) as u8
                    } else {
                        255
                    },
                }
            }),
        }
    }

    fn after_sent(&mut self, s: &Scheduled, now_ns: u64, whistle: &WhistlePolicy) {
        match s.what {
            // A whistle already found not to be ours is still announced (its bearing lets the
            // teammates see that too) but does not start the refractory: our referee's
            // whistle may follow within seconds.
            Announcement::Whistle(d)
                if s.copy == 0 && !whistle.consensus().is_rejected(self.me, d.time_ns) =>
            {
                self.own_whistle_announced_ns = Some(d.time_ns)
            }
            Announcement::Gesture { kind, .. } if s.copy == 0 => self.heard_gesture(kind, now_ns),
            _ => {}
        }
        let copies = match s.what {
            Announcement::Gesture {
                kind: GestureKind::Ready,
                ..
            } => self.config.ready_copies,
            _ => self.config.copies,
        };
        if s.copy + 1 < copies {
            self.scheduled.push(Scheduled {
                at_ns: now_ns + ms(self.config.copy_interval_ms),
                what: s.what,
                copy: s.copy + 1,
            });
        }
    }
}
