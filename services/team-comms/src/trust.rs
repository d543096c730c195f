//! Who may talk to us. SPL has no authentication, so this is what the network allows:
//! - the GameController is pinned per game to one host (the first valid sender, or one within
//!   a configured address or subnet); another host's packets are dropped and counted, and a
//!   new host is taken only after the pinned one has been silent for `gc_silence_ms` (a
//!   GameController restart), logged once;
//! - a teammate's player number is bound to its source address (the SPL convention
//!   `10.0.<team>.<player>`, a table, or the first address seen); a message from another
//!   address, or one that replays a counter this player already sent, is dropped and counted.

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr};

use serde::Deserialize;

use crate::time::ms;

/// An address or a subnet (`10.0.0.1`, `10.0.0.0/24`, `::1`, `fd00::/8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Subnet {
    base: IpAddr,
    prefix: u8,
}

impl Subnet {
    pub fn parse(text: &str) -> Result<Subnet, String> {
        let (addr, prefix) = match text.split_once('/') {
            Some((a, p)) => (a, Some(p)),
            None => (text, None),
        };
        let base: IpAddr = addr
            .trim()
            .parse()
            .map_err(|_| format!("'{text}' is not an IP address or subnet (a.b.c.d[/n])"))?;
        let max = if base.is_ipv4() { 32 } else { 128 };
        let prefix = match prefix {
            None => max,
            Some(p) => p
                .trim()
                .parse::<u8>()
                .ok()
                .filter(|&p| p <= max)
                .ok_or_else(|| format!("'{text}': prefix length must be 0..={max}"))?,
        };
        Ok(Subnet { base, prefix })
    }

    pub fn contains(&self, ip: IpAddr) -> bool {
        fn bits(ip: IpAddr) -> (u128, u8) {
            match ip {
                IpAddr::V4(a) => (u128::from(u32::from(a)), 32),
                IpAddr::V6(a) => match a.to_ipv4_mapped() {
                    Some(v4) => (u128::from(u32::from(v4)), 32),
                    None => (u128::from(a), 128),
                },
            }
        }
        let ((b, bw), (a, aw)) = (bits(self.base), bits(ip));
        if bw != aw {
            return false;
        }
        let shift = u32::from(bw - self.prefix.min(bw));
        let (b, a) = if shift >= 128 {
            (0, 0)
        } else {
            (b >> shift, a >> shift)
        };
        a == b
    }
}

/// `[trust]` in the team-comms config.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrustConfig {
    /// The GameController's address or subnet; empty: the first valid sender of the game.
    pub game_controller: String,
    /// A pinned GameController silent this long may be replaced by another host (a restart
    /// of the GameController, possibly on another laptop).
    pub gc_silence_ms: u64,
    /// How a teammate's player number is tied to its source address.
    pub teammates: TeammateRule,
    /// `teammates = "table"`: player number → address.
    pub teammate_addresses: BTreeMap<String, String>,
    /// A player silent this long may start again with any counter (its robot restarted).
    pub counter_reset_ms: u64,
}

impl Default for TrustConfig {
    fn default() -> Self {
        TrustConfig {
            game_controller: String::new(),
            gc_silence_ms: 5_000,
            teammates: TeammateRule::Learn,
            teammate_addresses: BTreeMap::new(),
            counter_reset_ms: 10_000,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeammateRule {
    /// `10.0.<team>.<player>`, the SPL convention.
    Convention,
    /// `teammate_addresses`.
    Table,
    /// The first address a player number is seen from, for the rest of the run.
    Learn,
}

impl TrustConfig {
    /// Checks the keys; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if !self.game_controller.is_empty() {
            Subnet::parse(&self.game_controller)
                .map_err(|e| format!("trust.game_controller: {e}"))?;
        }
        self.table()?;
        if self.teammates == TeammateRule::Table && self.teammate_addresses.is_empty() {
            return Err(
                "trust.teammates = \"table\" needs trust.teammate_addresses (player = \"address\")"
                    .into(),
            );
        }
        Ok(())
    }

    fn table(&self) -> Result<[Option<IpAddr>; 20], String> {
        let mut table = [None; 20];
        for (player, addr) in &self.teammate_addresses {
            let p: usize = player
                .parse()
                .ok()
                .filter(|p| (1..=20).contains(p))
                .ok_or_else(|| {
                    format!(
                        "trust.teammate_addresses: key '{player}' is not a player number 1..=20"
                    )
                })?;
            table[p - 1] = Some(addr.parse().map_err(|_| {
                format!("trust.teammate_addresses.{player}: '{addr}' is not an IP address")
            })?);
        }
        Ok(table)
    }
}

/// What [`GcPin::admit`] says of a valid control packet's sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GcSender {
    /// The pinned GameController (or the first one, now pinned).
    Pinned,
    /// Another host: drop the packet.
    Foreign,
}

/// The GameController of this game.
#[derive(Debug, Clone)]
pub struct GcPin {
    allowed: Option<Subnet>,
    silence_ns: u64,
    /// The pinned host and the local arrival of its latest packet.
    pinned: Option<(IpAddr, u64)>,
    /// Foreign hosts already logged, so a stray GameController is logged once, not at 2 Hz.
    logged_foreign: Vec<IpAddr>,
}

impl GcPin {
    pub fn new(config: &TrustConfig) -> GcPin {
        GcPin {
            allowed: (!config.game_controller.is_empty())
                .then(|| Subnet::parse(&config.game_controller).expect("validated config")),
            silence_ns: ms(config.gc_silence_ms),
            pinned: None,
            logged_foreign: Vec::new(),
        }
    }

    pub fn pinned(&self) -> Option<IpAddr> {
        self.pinned.map(|(ip, _)| ip)
    }

    /// Judges the sender of a valid control packet for our team arriving at `now_ns`.
    pub fn admit(&mut self, from: IpAddr, now_ns: u64) -> GcSender {
        if self.allowed.is_some_and(|s| !s.contains(from)) {
            self.log_foreign(from, "outside trust.game_controller");
            return GcSender::Foreign;
        }
        match self.pinned {
            Some((ip, _)) if ip == from => {}
            Some((_, last)) if now_ns < last + self.silence_ns => {
                self.log_foreign(from, "another host is the pinned GameController");
                return GcSender::Foreign;
            }
            Some((ip, _)) => {
                tracing::warn!(old = %ip, new = %from, "the pinned GameController fell silent: following the new one");
                self.logged_foreign.clear();
            }
            None => tracing::info!(gc = %from, "GameController pinned"),
        }
        self.pinned = Some((from, now_ns));
        GcSender::Pinned
    }

    fn log_foreign(&mut self, from: IpAddr, why: &str) {
        if !self.logged_foreign.contains(&from) && self.logged_foreign.len() < 64 {
            self.logged_foreign.push(from);
            tracing::warn!(sender = %from, why, "control packets dropped");
        }
    }
}

/// Why a teammate's message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TeammateReject {
    /// The player number does not belong to this source address.
    Address,
    /// The counter was already seen from this player (a replayed message).
    Replay,
}

/// The teammates' source addresses and message counters.
#[derive(Debug, Clone)]
pub struct Teammates {
    rule: TeammateRule,
    team_number: u8,
    addresses: [Option<IpAddr>; 20],
    counter_reset_ns: u64,
    /// Per player: the newest counter and the local time it arrived.
    counters: [Option<(u16, u64)>; 20],
}

impl Teammates {
    pub fn new(config: &TrustConfig, team_number: u8) -> Teammates {
        Teammates {
            rule: config.teammates,
            team_number,
            addresses: config.table().expect("validated config"),
            counter_reset_ns: ms(config.counter_reset_ms),
            counters: [None; 20],
        }
    }

    /// The address `player` must send from, when known.
    pub fn address_of(&self, player: u8) -> Option<IpAddr> {
        match self.rule {
            TeammateRule::Convention => {
                Some(IpAddr::V4(Ipv4Addr::new(10, 0, self.team_number, player)))
            }
            TeammateRule::Table | TeammateRule::Learn => self
                .addresses
                .get(usize::from(player).wrapping_sub(1))
                .copied()
                .flatten(),
        }
    }

    /// Admits a message of `player` (1..=20) with `counter` from `from`, arriving at `now_ns`.
    pub fn admit(
        &mut self,
        player: u8,
        counter: u16,
        from: IpAddr,
        now_ns: u64,
    ) -> Result<(), TeammateReject> {
        let i = usize::from(player).wrapping_sub(1);
        if i >= 20 {
            return Err(TeammateReject::Address);
        }
        match self.address_of(player) {
            Some(ip) if same_host(ip, from) => {}
            None if self.rule == TeammateRule::Learn => {
                tracing::info!(player, address = %from, "teammate's address learned");
                self.addresses[i] = Some(from);
            }
            _ => return Err(TeammateReject::Address),
        }
        if let Some((last, at)) = self.counters[i] {
            // Newer in the wrap-around sense, or the robot restarted after a silence.
            let newer = (counter.wrapping_sub(last) as i16) > 0;
            if !newer && now_ns < at + self.counter_reset_ns {
                return Err(TeammateReject::Replay);
            }
        }
        self.counters[i] = Some((counter, now_ns));
        Ok(())
    }
}

/// The same host, also when one side is an IPv4-mapped IPv6 address.
fn same_host(a: IpAddr, b: IpAddr) -> bool {
    a.to_canonical() == b.to_canonical()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    #[test]
    fn subnets_contain_what_they_should() {
        let s = Subnet::parse("10.0.0.0/24").unwrap();
        assert!(s.contains(ip("10.0.0.7")));
        assert!(!s.contains(ip("10.0.1.7")));
        assert!(s.contains(ip("::ffff:10.0.0.9")));
        assert!(Subnet::parse("10.0.0.1").unwrap().contains(ip("10.0.0.1")));
        assert!(!Subnet::parse("10.0.0.1").unwrap().contains(ip("10.0.0.2")));
        assert!(
            Subnet::parse("0.0.0.0/0")
                .unwrap()
                .contains(ip("192.168.1.1"))
        );
        assert!(Subnet::parse("fd00::/8").unwrap().contains(ip("fd12::1")));
        for bad in ["10.0.0", "10.0.0.0/33", "x", "10.0.0.0/"] {
            assert!(Subnet::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_first_gc_is_pinned_until_it_falls_silent() {
        let mut pin = GcPin::new(&TrustConfig::default());
        let s = 1_000_000_000;
        assert_eq!(pin.admit(ip("10.0.0.1"), 0), GcSender::Pinned);
        assert_eq!(pin.admit(ip("10.0.0.66"), s), GcSender::Foreign);
        assert_eq!(pin.admit(ip("10.0.0.1"), 2 * s), GcSender::Pinned);
        // Silent 4.9 s: still pinned; 5 s: the new host takes over.
        assert_eq!(pin.admit(ip("10.0.0.66"), 6_900_000_000), GcSender::Foreign);
        assert_eq!(pin.admit(ip("10.0.0.66"), 7 * s), GcSender::Pinned);
        assert_eq!(pin.pinned(), Some(ip("10.0.0.66")));
        assert_eq!(pin.admit(ip("10.0.0.1"), 8 * s), GcSender::Foreign);
    }

    #[test]
    fn a_configured_subnet_refuses_every_other_host() {
        let mut pin = GcPin::new(&TrustConfig {
            game_controller: "10.0.0.0/24".into(),
            ..TrustConfig::default()
        });
        assert_eq!(pin.admit(ip("10.0.24.5"), 0), GcSender::Foreign);
        assert_eq!(pin.pinned(), None);
        assert_eq!(pin.admit(ip("10.0.0.2"), 1), GcSender::Pinned);
    }

    #[test]
    fn teammates_are_bound_to_their_addresses() {
        let conv = TrustConfig {
            teammates: TeammateRule::Convention,
            ..TrustConfig::default()
        };
        let mut t = Teammates::new(&conv, 24);
        assert_eq!(t.admit(3, 1, ip("10.0.24.3"), 0), Ok(()));
        assert_eq!(
            t.admit(3, 2, ip("10.0.24.4"), 0),
            Err(TeammateReject::Address)
        );
        assert_eq!(
            t.admit(21, 2, ip("10.0.24.21"), 0),
            Err(TeammateReject::Address)
        );

        let mut learn = Teammates::new(&TrustConfig::default(), 24);
        assert_eq!(learn.admit(2, 1, ip("127.0.0.2"), 0), Ok(()));
        assert_eq!(
            learn.admit(2, 2, ip("127.0.0.9"), 0),
            Err(TeammateReject::Address)
        );
        assert_eq!(learn.admit(2, 2, ip("127.0.0.2"), 0), Ok(()));

        let mut table = TrustConfig {
            teammates: TeammateRule::Table,
            ..TrustConfig::default()
        };
        table
            .teammate_addresses
            .insert("4".into(), "192.168.1.4".into());
        table.validate().unwrap();
        let mut t = Teammates::new(&table, 24);
        assert_eq!(t.admit(4, 1, ip("192.168.1.4"), 0), Ok(()));
        assert_eq!(
            t.admit(5, 1, ip("192.168.1.5"), 0),
            Err(TeammateReject::Address)
        );
    }

    #[test]
    fn replayed_counters_are_dropped_until_the_robot_may_have_restarted() {
        let mut t = Teammates::new(&TrustConfig::default(), 24);
        let a = ip("127.0.0.2");
        assert_eq!(t.admit(2, 65_535, a, 0), Ok(()));
        assert_eq!(t.admit(2, 0, a, 1), Ok(()), "the counter wraps");
        assert_eq!(t.admit(2, 0, a, 2), Err(TeammateReject::Replay));
        assert_eq!(t.admit(2, 65_000, a, 3), Err(TeammateReject::Replay));
        // Silent for 10 s: a restarted robot counts from 0 again.
        assert_eq!(t.admit(2, 0, a, 10_000_000_002), Ok(()));
    }

    #[test]
    fn bad_trust_keys_are_named() {
        for (c, key) in [
            (
                TrustConfig {
                    game_controller: "10.0.0.300".into(),
                    ..TrustConfig::default()
                },
                "trust.game_controller",
            ),
            (
                TrustConfig {
                    teammates: TeammateRule::Table,
                    ..TrustConfig::default()
                },
                "trust.teammate_addresses",
            ),
        ] {
            let e = c.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        let mut c = TrustConfig::default();
        c.teammate_addresses.insert("0".into(), "10.0.0.1".into());
        assert!(c.validate().unwrap_err().contains("player number"));
    }
}
