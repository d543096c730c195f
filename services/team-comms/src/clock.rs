//! The team's common clock: every robot receives the same GameController broadcast at nearly
//! the same moment, so "N ms after the arrival of control packet number P" means the same instant
//! on every robot. A sender expresses a detection time that way; the receiver maps it onto its
//! own CLOCK_MONOTONIC through its own arrival time of packet P, or, if it lost P, through the
//! nearest packet it did receive and the measured packet period.

use refsense_spl::TimeReference;

/// `refsense_msgs::NS_PER_MS` as a signed number, for offsets.
const NS_PER_MS: i64 = crate::time::NS_PER_MS as i64;
/// A packet number wraps after 256 packets (128 s at 2 Hz): older arrivals are ambiguous.
const MAX_REFERENCE_AGE_NS: u64 = 60_000_000_000;
/// Without a packet this recent, messages refer to their send time instead.
const MAX_SENDER_REFERENCE_AGE_NS: u64 = 5_000_000_000;
const DEFAULT_PERIOD_NS: f64 = 500_000_000.0;

#[derive(Debug, Clone)]
pub struct CommonClock {
    arrivals: [Option<u64>; 256],
    last: Option<(u8, u64)>,
    period_ns: f64,
}

impl Default for CommonClock {
    fn default() -> Self {
        CommonClock {
            arrivals: [None; 256],
            last: None,
            period_ns: DEFAULT_PERIOD_NS,
        }
    }
}

impl CommonClock {
    /// Records the arrival of control packet `packet_number` at local time `now_ns`.
    pub fn on_control(&mut self, packet_number: u8, now_ns: u64) {
        if let Some((n, t)) = self.last
            && packet_number == n.wrapping_add(1)
            && now_ns > t
        {
            let dt = (now_ns - t) as f64;
            // Slow filter: one late packet must not bend the clock.
            if dt < 4.0 * DEFAULT_PERIOD_NS {
                self.period_ns += 0.1 * (dt - self.period_ns);
            }
        }
        self.arrivals[usize::from(packet_number)] = Some(now_ns);
        self.last = Some((packet_number, now_ns));
    }

    /// How a sender at `now_ns` refers to local time `t_ns`: (reference, offset in ms).
    pub fn encode(&self, t_ns: u64, now_ns: u64) -> (TimeReference, i32) {
        match self.last {
            Some((n, arrival)) if now_ns.saturating_sub(arrival) < MAX_SENDER_REFERENCE_AGE_NS => {
                (TimeReference::GcPacket(n), offset_ms(t_ns, arrival))
            }
            _ => (TimeReference::SendTime, offset_ms(t_ns, now_ns)),
        }
    }

    /// Local time of `offset_ms` after `reference`, for a message received at `received_ns`.
    pub fn decode(&self, reference: TimeReference, offset_ms: i32, received_ns: u64) -> u64 {
        let base = match reference {
            TimeReference::SendTime => received_ns,
            TimeReference::GcPacket(p) => self.arrival_of(p, received_ns).unwrap_or(received_ns),
        };
        add_ms(base, offset_ms)
    }

    /// Local arrival time of packet `p`, measured or extrapolated from the latest packet.
    fn arrival_of(&self, p: u8, now_ns: u64) -> Option<u64> {
        if let Some(t) = self.arrivals[usize::from(p)]
            && now_ns.saturating_sub(t) < MAX_REFERENCE_AGE_NS
        {
            return Some(t);
        }
        let (n, t) = self.last?;
        // Packets between p and our latest, signed (p may be newer than what we have).
        let behind = n.wrapping_sub(p) as i8;
        let shift = f64::from(behind) * self.period_ns;
        Some((t as f64 - shift).max(0.0) as u64)
    }

    pub fn period_ns(&self) -> f64 {
        self.period_ns
    }
}

fn offset_ms(t_ns: u64, base_ns: u64) -> i32 {
    let d = (t_ns as i128 - base_ns as i128) / i128::from(NS_PER_MS);
    d.clamp(i128::from(i32::MIN), i128::from(i32::MAX)) as i32
}

fn add_ms(base_ns: u64, offset_ms: i32) -> u64 {
    (base_ns as i128 + i128::from(offset_ms) * i128::from(NS_PER_MS)).max(0) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::time::NS_PER_MS;

    #[test]
    fn two_robots_with_different_clocks_agree_on_a_detection_time() {
        // Robot A's monotonic clock is 7 s ahead of robot B's.
        let (mut a, mut b) = (CommonClock::default(), CommonClock::default());
        let skew = 7_000 * NS_PER_MS;
        for n in 0..10u8 {
            let t = 100_000 * NS_PER_MS + u64::from(n) * 500 * NS_PER_MS;
            a.on_control(n, t + skew);
            b.on_control(n, t + 2 * NS_PER_MS); // B hears the broadcast 2 ms later
        }
        let whistle_a = 104_700 * NS_PER_MS + skew;
        let (reference, offset) = a.encode(whistle_a, whistle_a + 50 * NS_PER_MS);
        assert_eq!(reference, TimeReference::GcPacket(9));
        let on_b = b.decode(reference, offset, 104_800 * NS_PER_MS);
        assert!((on_b as i64 - (104_700 * NS_PER_MS) as i64).unsigned_abs() <= 3 * NS_PER_MS);
    }

    #[test]
    fn a_lost_reference_packet_is_extrapolated_from_its_neighbours() {
        let mut b = CommonClock::default();
        for n in [250u8, 251, 252, 254, 255, 0, 1] {
            let k = (u64::from(n) + 6) % 256; // 250 -> 0 ... 1 -> 7
            b.on_control(n, 1_000_000 * NS_PER_MS + k * 500 * NS_PER_MS);
        }
        // Packet 253 was lost: k = 3.
        let t = b.decode(
            TimeReference::GcPacket(253),
            10,
            1_000_000 * NS_PER_MS + 5_000 * NS_PER_MS,
        );
        assert_eq!(
            t,
            1_000_000 * NS_PER_MS + 1_500 * NS_PER_MS + 10 * NS_PER_MS
        );
        // A packet newer than any we saw (2, k = 8).
        let t = b.decode(
            TimeReference::GcPacket(2),
            0,
            1_000_000 * NS_PER_MS + 5_000 * NS_PER_MS,
        );
        assert_eq!(t, 1_000_000 * NS_PER_MS + 4_000 * NS_PER_MS);
    }

    #[test]
    fn without_gamecontroller_times_refer_to_the_send_time() {
        let c = CommonClock::default();
        let (reference, offset) = c.encode(900 * NS_PER_MS, 1_000 * NS_PER_MS);
        assert_eq!((reference, offset), (TimeReference::SendTime, -100));
        assert_eq!(
            c.decode(reference, offset, 5_000 * NS_PER_MS),
            4_900 * NS_PER_MS
        );
    }
}
