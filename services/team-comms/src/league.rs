//! What the league (`league = "spl-2025"` or `"hsl-2026"`) changes in team-comms.
//!
//! - **The defaults of the config**: [`config_defaults`] is a TOML table per league laid under
//!   the file (a key the file sets wins), so a config never has to repeat them.
//! - **The rules the policies ask**, all from [`League`]: which control packets are accepted
//!   (v18 / v19), the team message's size limit, whether a STANDBY (and so a ready gesture)
//!   exists, which whistles the GameController hides (SPL: kick-off and goal, 15 s; HSL: only
//!   the kick-off, 10 s) and whether it hides the kicking team of a set play.
//!
//! | rule | spl-2025 | hsl-2026 | where |
//! |---|---|---|---|
//! | control packet | v18, 118 B | v19, 198 B (`stopped`, division) | `service.rs` `on_control` |
//! | kick-off whistle (SET → PLAYING) | acted on, GameController shows it 15 s later | acted on, shown 10 s later | `whistle.rs`, `[whistle] gc_delay_ms` |
//! | goal whistle (PLAYING → READY) | acted on (hidden 15 s) | ignored: the GameController sends the goal at once, and a whistle in PLAYING is as often a stoppage | `whistle.rs` `matters` |
//! | ready gesture (STANDBY → READY) | acted on | no STANDBY: never expected, ignored | `gesture.rs` `ready_matters` |
//! | kick-in gesture | names the hidden kicking team | the kicking team is shown: ignored, the GameController is the truth | `service.rs` `on_own_gesture` |
//! | `stopped` | never set | published in the decision (`stopped`): the behaviour must not play | `gc.rs`, `decision.rs` |
//! | team message | ≤ 128 B | ≤ 512 B | `outbox.rs` |
//! | budget | 1,200 (+60/extra minute) | 12,000 (+600): floor, reserve and copies scaled | `budget.rs`, [`config_defaults`] |

pub use refsense_spl::League;

/// The config defaults `league` changes, as TOML (empty: the built-in defaults, which are the
/// SPL 2025 ones).
pub fn config_defaults(league: League) -> &'static str {
    match league {
        League::Spl2025 => "",
        League::Hsl2026 => {
            r#"
[whistle]
# Robots see SET for 10 s after the kick-off whistle (delayAfterPlaying).
gc_delay_ms = 10000

[budget]
# Ten times the SPL's budget (12,000 a game): keep ten times the floor and reserve, and send
# one more copy of each announcement (3 copies survive 30 % loss 97 % of the time).
floor = 120
reserve_per_minute = 40.0
copies = 3
"#
        }
    }
}

/// Whether a whistle in PLAYING can be a goal the GameController does not show yet.
pub fn goal_whistle_matters(league: League) -> bool {
    league.goal_hidden_ms() > 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;

    #[test]
    fn league_defaults_are_valid_toml_for_the_config() {
        for &league in League::ALL {
            let c = Config::from_toml_with(&format!("league = \"{league}\""), None).unwrap();
            assert_eq!(c.league, league);
            c.validate().unwrap();
        }
    }

    #[test]
    fn the_hsl_profile_changes_only_what_it_must_and_the_file_wins() {
        let spl = Config::default();
        let hsl = Config::from_toml_with("league = \"hsl-2026\"", None).unwrap();
        assert_eq!(spl.whistle.gc_delay_ms, 15_000);
        assert_eq!(hsl.whistle.gc_delay_ms, 10_000);
        assert_eq!((hsl.budget.floor, hsl.budget.copies), (120, 3));
        assert_eq!(hsl.whistle.min_robots, spl.whistle.min_robots);
        let own = Config::from_toml_with(
            "league = \"hsl-2026\"\n[budget]\nfloor = 50\n[whistle]\nmin_robots = 3\n",
            None,
        )
        .unwrap();
        assert_eq!((own.budget.floor, own.budget.copies), (50, 3));
        assert_eq!(
            (own.whistle.min_robots, own.whistle.gc_delay_ms),
            (3, 10_000)
        );
        // The command line's league wins over the file's.
        let cli = Config::from_toml_with("league = \"spl-2025\"", Some(League::Hsl2026)).unwrap();
        assert_eq!((cli.league, cli.budget.floor), (League::Hsl2026, 120));
    }

    #[test]
    fn an_unknown_league_is_refused_naming_the_known_ones() {
        let e = Config::from_toml_with("league = \"spl\"", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("spl-2025") && e.contains("hsl-2026"), "{e}");
    }
}
