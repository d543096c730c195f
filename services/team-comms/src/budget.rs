//! The team message budget: what may still be sent, read live from the GameController's
//! `messageBudget`, minus what this robot sent since that packet (the GameController counts it
//! only on its next packet).

use crate::config::BudgetConfig;

/// Importance of a message: announcements draw down to the floor, optional traffic (repeat
/// copies, status) keeps the reserve for the signals still to come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Priority {
    Announcement,
    Optional,
}

#[derive(Debug, Clone)]
pub struct Budget {
    config: BudgetConfig,
    half_duration_s: u32,
    gc_budget: Option<u16>,
    /// Our own messages since the last control packet. Teammates' messages are not counted:
    /// the next packet shows them, and a message we did not send (a spoofed or flooding
    /// "teammate") must never use up our budget.
    sent_since_gc: u16,
    remaining_game_s: u32,
    /// Own messages this game, for diagnostics.
    pub sent_total: u64,
    pub refused_total: u64,
}

impl Budget {
    pub fn new(config: BudgetConfig, half_duration_s: u32) -> Self {
        Budget {
            config,
            half_duration_s,
            gc_budget: None,
            sent_since_gc: 0,
            remaining_game_s: 2 * half_duration_s,
            sent_total: 0,
            refused_total: 0,
        }
    }

    /// A control packet for our team arrived.
    pub fn on_control(&mut self, message_budget: u16, secs_remaining: i16, first_half: bool) {
        self.gc_budget = Some(message_budget);
        self.sent_since_gc = 0;
        let this_half = secs_remaining.max(0) as u32;
        self.remaining_game_s = this_half + if first_half { self.half_duration_s } else { 0 };
    }

    /// Messages left according to the last packet and what we saw since.
    pub fn effective(&self) -> Option<u16> {
        self.gc_budget.map(|b| b.saturating_sub(self.sent_since_gc))
    }

    /// Messages kept for the rest of the game.
    pub fn reserve(&self) -> u16 {
        let minutes = self.remaining_game_s as f32 / 60.0;
        let r = f32::from(self.config.floor) + self.config.reserve_per_minute.max(0.0) * minutes;
        r.ceil().min(f32::from(u16::MAX)) as u16
    }

    /// Whether one message of `priority` may be sent now. Without a control packet there is no
    /// known budget, so nothing is sent.
    pub fn allows(&self, priority: Priority) -> bool {
        let Some(left) = self.effective() else {
            return false;
        };
        let keep = match priority {
            Priority::Announcement => self.config.floor,
            Priority::Optional => self.reserve(),
        };
        left > keep
    }

    /// Takes one message from the budget if allowed.
    pub fn try_spend(&mut self, priority: Priority) -> bool {
        if self.allows(priority) {
            self.sent_since_gc = self.sent_since_gc.saturating_add(1);
            self.sent_total += 1;
            true
        } else {
            self.refused_total += 1;
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn budget() -> Budget {
        Budget::new(BudgetConfig::default(), 600)
    }

    #[test]
    fn nothing_is_sent_before_the_gamecontroller_states_the_budget() {
        let mut b = budget();
        assert!(!b.try_spend(Priority::Announcement));
    }

    #[test]
    fn reserve_shrinks_as_the_game_runs_out() {
        let mut b = budget();
        b.on_control(1200, 600, true);
        assert_eq!(b.reserve(), 12 + 80);
        b.on_control(1200, 300, false);
        assert_eq!(b.reserve(), 12 + 20);
        b.on_control(1200, 0, false);
        assert_eq!(b.reserve(), 12);
    }

    #[test]
    fn optional_traffic_keeps_the_reserve_and_announcements_keep_the_floor() {
        let mut b = budget();
        b.on_control(50, 300, false); // reserve 32
        let mut optional = 0;
        while b.try_spend(Priority::Optional) {
            optional += 1;
        }
        assert_eq!(optional, 50 - 32);
        let mut announcements = 0;
        while b.try_spend(Priority::Announcement) {
            announcements += 1;
        }
        assert_eq!(announcements, 32 - 12);
        assert_eq!(b.effective(), Some(12));
    }

    #[test]
    fn only_our_own_messages_since_the_last_packet_count() {
        let mut b = budget();
        b.on_control(14, 0, false);
        assert!(b.try_spend(Priority::Announcement));
        assert!(b.try_spend(Priority::Announcement));
        assert_eq!(b.effective(), Some(12));
        assert!(!b.try_spend(Priority::Announcement));
        // The next packet counted ours and the teammates'.
        b.on_control(20, 0, false);
        assert_eq!(b.effective(), Some(20));
    }
}
