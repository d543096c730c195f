//! The leagues refsense plays in, and every wire and rule fact that differs between them.
//!
//! | | `spl-2025` | `hsl-2026` |
//! |---|---|---|
//! | GameController | GameController3 (SPL) | HSL GameController 6.0.1 |
//! | control packet | `RGme` v18, 118 bytes, team 50 bytes, robot 2 bytes | `RGme` v19, 198 bytes, team 90 bytes, robot 4 bytes (+ warnings, cautions) |
//! | bytes 7, 8 | competitionPhase, competitionType | competitionType (division small/middle/large), `stopped` |
//! | states | INITIAL, READY, SET, PLAYING, FINISHED, STANDBY | no STANDBY (a timeout is INITIAL + gamePhase 3) |
//! | set plays, penalties | SPL codes | HSL codes (throw-in, direct/indirect free kick; substitute 11) |
//! | team message | at most 128 bytes | at most 512 bytes |
//! | message budget | 1,200 per team and game, +60 per extra minute | 12,000, +600 per extra minute |
//! | hidden from robots | READY (45/35 s), kick-off and goal (15 s), free kicks' kicking team | only the kick-off: SET for 10 s after the whistle |
//! | status packet | `RGrt` v4, 32 bytes | the same |

/// A league profile: which GameController, which wire formats, which rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum League {
    /// The RoboCup Standard Platform League, 2025 rules (NAO V6).
    #[default]
    Spl2025,
    /// The RoboCup Humanoid Soccer League, 2026 rules (HSL GameController 6.0.1).
    Hsl2026,
}

impl League {
    pub const ALL: &'static [League] = &[League::Spl2025, League::Hsl2026];

    /// The name used in configs, logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            League::Spl2025 => "spl-2025",
            League::Hsl2026 => "hsl-2026",
        }
    }

    pub fn from_name(name: &str) -> Option<League> {
        League::ALL.iter().copied().find(|l| l.name() == name)
    }

    /// `version` of its control packets.
    pub fn control_version(self) -> u8 {
        match self {
            League::Spl2025 => 18,
            League::Hsl2026 => 19,
        }
    }

    /// The league whose control packets have this version.
    pub fn from_control_version(version: u8) -> Option<League> {
        League::ALL
            .iter()
            .copied()
            .find(|l| l.control_version() == version)
    }

    /// Bytes of a control packet.
    pub fn control_packet_size(self) -> usize {
        match self {
            League::Spl2025 => 118,
            League::Hsl2026 => 198,
        }
    }

    /// The largest team message the rules allow.
    pub fn team_message_max_bytes(self) -> usize {
        match self {
            League::Spl2025 => 128,
            League::Hsl2026 => 512,
        }
    }

    /// Team messages per team and game at kick-off.
    pub fn message_budget(self) -> u16 {
        match self {
            League::Spl2025 => 1200,
            League::Hsl2026 => 12000,
        }
    }

    /// Messages added per minute of extra time.
    pub fn budget_per_extra_minute(self) -> u16 {
        match self {
            League::Spl2025 => 60,
            League::Hsl2026 => 600,
        }
    }

    /// Whether the GameController has a STANDBY state (the ready gesture's state).
    pub fn has_standby(self) -> bool {
        self == League::Spl2025
    }

    /// How long robots keep seeing SET after the kick-off whistle, ms.
    pub fn kick_off_hidden_ms(self) -> u64 {
        match self {
            League::Spl2025 => 15_000,
            League::Hsl2026 => 10_000,
        }
    }

    /// How long robots keep seeing PLAYING after a goal whistle, ms (0: sent at once).
    pub fn goal_hidden_ms(self) -> u64 {
        match self {
            League::Spl2025 => 15_000,
            League::Hsl2026 => 0,
        }
    }

    /// Whether the GameController may hide the kicking team of a set play from robots.
    pub fn hides_kicking_team(self) -> bool {
        self == League::Spl2025
    }
}

/// A league name that is none of [`League::ALL`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown league {got:?}, expected one of spl-2025, hsl-2026")]
pub struct UnknownLeague {
    pub got: String,
}

impl core::str::FromStr for League {
    type Err = UnknownLeague;

    /// The league of a name (configs, command lines).
    fn from_str(name: &str) -> Result<League, UnknownLeague> {
        League::from_name(name).ok_or_else(|| UnknownLeague { got: name.into() })
    }
}

impl core::fmt::Display for League {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_versions_round_trip() {
        for &l in League::ALL {
            assert_eq!(League::from_name(l.name()), Some(l));
            assert_eq!(League::from_control_version(l.control_version()), Some(l));
        }
        assert_eq!(League::from_name("spl"), None);
        let e = "spl".parse::<League>().unwrap_err().to_string();
        for l in League::ALL {
            assert!(e.contains(l.name()), "{e}");
        }
        assert_eq!(League::from_control_version(20), None);
    }
}
