//! team-comms configuration (TOML). Every key has a default; see README.md for the meaning.

use serde::Deserialize;

pub use crate::trust::{TeammateRule, TrustConfig};
use refsense_spl::League;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Competition {
    /// 45 s ready delay, READY never sent (STANDBY -> SET), kicking team hidden on free kicks.
    ChampionsCup,
    /// 35 s ready delay, READY is sent.
    ChallengeShield,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The league's GameController, team messages and rules: `"spl-2025"` (the default) or
    /// `"hsl-2026"` (`league.rs` lists what it changes, including other defaults).
    #[serde(deserialize_with = "league_by_name")]
    pub league: League,
    pub team_number: u8,
    pub player_number: u8,
    /// Robots of the team on the field when the GameController has not told us yet.
    pub players_per_team: u8,
    /// SPL only (the HSL has no STANDBY, so no ready delay).
    pub competition: Competition,
    /// Length of a half, for the budget reserve.
    pub half_duration_s: u32,
    /// This robot's heading in its own-team field frame (+x towards the opponent goal), rad.
    /// Used to turn a kick-in gesture's image direction into a team while no fresh
    /// `robot/pose` is published (then the pose's heading is used).
    pub heading_rad: f32,
    /// The own field, for telling our referee's whistle from the next field's.
    pub field: FieldConfig,
    pub network: NetworkConfig,
    pub budget: BudgetConfig,
    pub whistle: WhistleConfig,
    pub gesture: GestureConfig,
    pub decision: DecisionConfig,
    /// Who may talk to us: the GameController's host, the teammates' addresses.
    pub trust: TrustConfig,
    pub test: TestConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            league: League::Spl2025,
            team_number: 24,
            player_number: 1,
            players_per_team: 7,
            competition: Competition::ChampionsCup,
            half_duration_s: 600,
            heading_rad: core::f32::consts::FRAC_PI_2,
            field: FieldConfig::default(),
            network: NetworkConfig::default(),
            budget: BudgetConfig::default(),
            whistle: WhistleConfig::default(),
            gesture: GestureConfig::default(),
            decision: DecisionConfig::default(),
            trust: TrustConfig::default(),
            test: TestConfig::default(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworkConfig {
    /// Where control packets arrive (GameController broadcasts to port 3838).
    pub control_bind: String,
    /// GameController port for status packets (sent to the control packets' source address).
    pub status_port: u16,
    /// Status packets per second: 1..=2 (the GameController accepts at most 2).
    pub status_rate_hz: f32,
    /// Where teammates' messages arrive; empty = `0.0.0.0:<10000 + team>`.
    pub team_bind: String,
    /// Where team messages go; empty = `255.255.255.255:<10000 + team>` (broadcast only: unicast
    /// between robots is forbidden). Tests list loopback addresses, one per robot.
    pub team_destinations: Vec<String>,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig {
            control_bind: format!("0.0.0.0:{}", refsense_spl::CONTROL_PORT),
            status_port: refsense_spl::STATUS_PORT,
            status_rate_hz: 1.0,
            team_bind: String::new(),
            team_destinations: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BudgetConfig {
    /// Never spend below this many messages (teammates may be sending at the same time).
    pub floor: u16,
    /// Optional traffic (repeat copies, status) keeps `floor + reserve_per_minute * minutes
    /// left in the game` for the signals still to come.
    pub reserve_per_minute: f32,
    /// Copies of each announcement (the first counts against `floor`, the rest against the
    /// reserve): 2 copies survive 30 % loss 91 % of the time.
    pub copies: u8,
    pub copy_interval_ms: u64,
    /// Copies of a ready-gesture announcement: a missed ready gesture costs the whole walk-in,
    /// and there is one per STANDBY.
    pub ready_copies: u8,
    /// A robot that heard the whistle stays silent only when this many more robots than the
    /// whistle policy needs have already announced it (robustness against lost messages).
    pub extra_announcers: u8,
    /// Per-player back-off before announcing, times the robot's rank among the active players,
    /// so the first announcement usually arrives before the others decide whether to speak.
    pub backoff_per_rank_ms: u64,
    pub whistle_refractory_ms: u64,
    pub ready_refractory_ms: u64,
    pub kick_in_refractory_ms: u64,
    /// Seconds between periodic status messages; 0 = none (they cost budget).
    pub status_message_interval_s: u64,
}

impl Default for BudgetConfig {
    fn default() -> Self {
        BudgetConfig {
            floor: 12,
            reserve_per_minute: 4.0,
            copies: 2,
            copy_interval_ms: 100,
            ready_copies: 3,
            extra_announcers: 1,
            backoff_per_rank_ms: 25,
            whistle_refractory_ms: 5_000,
            ready_refractory_ms: 10_000,
            kick_in_refractory_ms: 5_000,
            status_message_interval_s: 0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WhistleMode {
    /// At least `min_robots` distinct active robots within `window_ms`.
    Count,
    /// As `Count`, and the sum of confidence x (channels voted / channels used) >= `min_weight`.
    Weighted,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WhistleConfig {
    pub mode: WhistleMode,
    pub min_robots: u8,
    pub min_weight: f32,
    pub window_ms: u64,
    /// Own detections below this confidence are ignored.
    pub min_confidence: f32,
    /// Delay the GameController adds after kick-off and goal whistles.
    pub gc_delay_ms: u64,
}

impl Default for WhistleConfig {
    fn default() -> Self {
        WhistleConfig {
            mode: WhistleMode::Count,
            min_robots: 2,
            min_weight: 1.0,
            window_ms: 1_000,
            min_confidence: 0.5,
            gc_delay_ms: 15_000,
        }
    }
}

/// The own field and the tolerances of the whistle-source test (`whistle_source.rs`).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldConfig {
    /// Drop whistles whose bearing and distance put them off the own field.
    pub enabled: bool,
    pub length_m: f32,
    pub width_m: f32,
    pub border_m: f32,
    /// How far beyond the carpet the referee may stand.
    pub margin_m: f32,
    /// Without a pose: whistles estimated farther than this are dropped (0 = the carpet's
    /// diagonal, 12.7 m on an SPL field).
    pub max_distance_m: f32,
    /// The distance estimate may be this many times the true distance.
    pub distance_tolerance: f32,
    /// A lone robot's test does not use whistle directions below this confidence (the team
    /// test weighs every direction).
    pub min_direction_confidence: f32,
    /// The team test: a whistle is ours when at least this share of the team's posterior over
    /// where it was lies on our carpet (`refsense_spl::field::TeamModel::min_ours`). Higher
    /// rejects more of the next field's whistles and drops more of ours.
    pub team_min_ours: f32,
    /// The team test: chances that a whistle is at a sighting's first / second rival
    /// direction instead of its best one (`TeamModel::rival_right`); with the best one's 0.6
    /// at most 1 in all.
    pub team_rival_right: [f32; 2],
    /// The team test: a whistle this far from a robot is in one of its directions with half
    /// the chances of a near one (`TeamModel::bearing_range_m`; `inf` = no fall-off).
    pub team_bearing_range_m: f32,
    /// The team test: below this share of the posterior on our carpet (and from
    /// `team_min_ours` on) the team waits for more robots' sightings before it acts
    /// (`TeamModel::sure_ours`); equal to `team_min_ours` = no waiting.
    pub team_sure_ours: f32,
    /// ...for up to this long after the whistle's start, then acts on what it has
    /// (`TeamModel::hold_s`); at most `whistle.window_ms`.
    pub team_hold_ms: u64,
    /// A pose older than this is stale.
    pub pose_max_age_ms: u64,
    /// Poses below this localisation confidence are not used.
    pub min_pose_confidence: f32,
}

impl Default for FieldConfig {
    fn default() -> Self {
        let f = refsense_spl::field::Field::SPL_2025;
        let gate = refsense_spl::field::WhistleGate::new(f);
        FieldConfig {
            enabled: true,
            length_m: f.length_m,
            width_m: f.width_m,
            border_m: f.border_m,
            margin_m: gate.margin_m,
            max_distance_m: 0.0,
            distance_tolerance: gate.distance_tolerance,
            min_direction_confidence: gate.min_direction_confidence,
            team_min_ours: gate.team.min_ours,
            team_rival_right: gate.team.rival_right,
            team_bearing_range_m: gate.team.bearing_range_m,
            team_sure_ours: gate.team.sure_ours,
            team_hold_ms: (gate.team.hold_s * 1000.0).round() as u64,
            pose_max_age_ms: 1_000,
            min_pose_confidence: 0.3,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GestureConfig {
    pub min_probability: f32,
    /// Player that moves first on a ready gesture; 0 = the highest-numbered active player.
    pub first_mover: u8,
    /// How long the others wait for an illegal-motion-in-standby penalty before following.
    pub follow_delay_ms: u64,
    /// Kick-in gestures this long before the GameController shows the set play still count.
    pub kick_in_lead_ms: u64,
}

impl Default for GestureConfig {
    fn default() -> Self {
        GestureConfig {
            min_probability: 0.6,
            first_mover: 0,
            follow_delay_ms: 3_000,
            kick_in_lead_ms: 3_000,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecisionConfig {
    /// A referee-triggered state the GameController has not confirmed this long after the
    /// expected confirmation is withdrawn.
    pub confirmation_grace_ms: u64,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        DecisionConfig {
            confirmation_grace_ms: 5_000,
        }
    }
}

/// Hooks for tests and the demo; all off by default.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TestConfig {
    /// Drop this fraction of received control and team packets (simulated loss).
    pub rx_drop_probability: f64,
    pub rx_drop_seed: u64,
    /// Also accept whistle/gesture events as JSON lines on this UDP address (loopback only:
    /// anything else is refused at start-up).
    pub inject_bind: String,
    /// Print every decision change and every sent team message as a JSON line on stdout.
    pub print_events: bool,
    /// With `print_events`: also print the counters (a `stats` line) this often; 0 = only
    /// when the service stops.
    pub stats_interval_ms: u64,
    /// Do not use iceoryx2 (no whistle/gesture subscriptions, no decision publisher).
    pub no_iceoryx: bool,
}

impl Config {
    /// A config file's text over the defaults of its `league`.
    pub fn from_toml(text: &str) -> Result<Config, toml::de::Error> {
        Config::from_toml_with(text, None)
    }

    /// As [`Config::from_toml`], with `league` (the command line's) replacing the file's.
    /// The file is read once as it is (so an unknown key or a wrong type is reported with its
    /// line), then laid over the league's defaults (`league::config_defaults`).
    pub fn from_toml_with(text: &str, league: Option<League>) -> Result<Config, toml::de::Error> {
        let own: Config = toml::from_str(text)?;
        let league = league.unwrap_or(own.league);
        let defaults = crate::league::config_defaults(league);
        if defaults.is_empty() && own.league == league {
            return Ok(own);
        }
        let mut table: toml::Table = toml::from_str(defaults)?;
        merge(&mut table, toml::from_str(text)?);
        table.insert("league".into(), league.name().into());
        toml::Value::Table(table).try_into()
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(1..=20).contains(&self.player_number) {
            return Err(format!(
                "player_number {} is not in 1..=20",
                self.player_number
            ));
        }
        if self.team_number == 255 {
            return Err("team_number 255 is reserved".into());
        }
        if !(1.0..=2.0).contains(&self.network.status_rate_hz) {
            return Err(format!(
                "network.status_rate_hz {} must be 1..=2 (the GameController accepts <= 2/s)",
                self.network.status_rate_hz
            ));
        }
        if self.budget.copies == 0 || self.budget.ready_copies == 0 {
            return Err("budget.copies and budget.ready_copies must be >= 1".into());
        }
        if !(0.0..1.0).contains(&self.test.rx_drop_probability) {
            return Err("test.rx_drop_probability must be in [0, 1)".into());
        }
        for (key, v) in [
            ("whistle.min_confidence", self.whistle.min_confidence),
            ("gesture.min_probability", self.gesture.min_probability),
            (
                "field.min_direction_confidence",
                self.field.min_direction_confidence,
            ),
            ("field.min_pose_confidence", self.field.min_pose_confidence),
            ("field.team_min_ours", self.field.team_min_ours),
            ("field.team_rival_right", self.field.team_rival_right[0]),
            ("field.team_rival_right", self.field.team_rival_right[1]),
            ("field.team_sure_ours", self.field.team_sure_ours),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{key} {v} is not a probability in [0, 1]"));
            }
        }
        let right = refsense_spl::field::TeamModel::default().bearing_right;
        let [r1, r2] = self.field.team_rival_right;
        if right + r1 + r2 > 1.0 + 1e-6 {
            return Err(format!(
                "field.team_rival_right [{r1}, {r2}]: with the best direction's {right} the chances add up to more than 1"
            ));
        }
        let f = &self.field;
        if f.team_sure_ours < f.team_min_ours {
            return Err(format!(
                "field.team_sure_ours {} is below field.team_min_ours {}: the team would act on whistles it rejects",
                f.team_sure_ours, f.team_min_ours
            ));
        }
        if f.team_hold_ms > self.whistle.window_ms {
            return Err(format!(
                "field.team_hold_ms {} is longer than whistle.window_ms {}: later sightings no longer join the agreement",
                f.team_hold_ms, self.whistle.window_ms
            ));
        }
        if f.team_bearing_range_m.is_nan() || f.team_bearing_range_m <= 0.0 {
            return Err(format!(
                "field.team_bearing_range_m {} must be > 0 m (inf: no fall-off)",
                f.team_bearing_range_m
            ));
        }
        if self.whistle.min_robots == 0 || self.whistle.window_ms == 0 {
            return Err(format!(
                "whistle.min_robots {} and whistle.window_ms {} must be >= 1",
                self.whistle.min_robots, self.whistle.window_ms
            ));
        }
        if !(self.whistle.min_weight >= 0.0 && self.whistle.min_weight.is_finite()) {
            return Err(format!(
                "whistle.min_weight {} must be a finite number >= 0",
                self.whistle.min_weight
            ));
        }
        if !self.heading_rad.is_finite() {
            return Err(format!("heading_rad {} must be finite", self.heading_rad));
        }
        let f = &self.field;
        for (key, v) in [("field.length_m", f.length_m), ("field.width_m", f.width_m)] {
            if !(v > 0.0 && v <= 100.0) {
                return Err(format!("{key} {v} must be a length in (0, 100] m"));
            }
        }
        for (key, v) in [
            ("field.border_m", f.border_m),
            ("field.margin_m", f.margin_m),
            ("field.max_distance_m", f.max_distance_m),
        ] {
            if !(0.0..=100.0).contains(&v) {
                return Err(format!("{key} {v} must be in [0, 100] m"));
            }
        }
        if !(1.0..=10.0).contains(&f.distance_tolerance) {
            return Err(format!(
                "field.distance_tolerance {} must be in [1, 10]",
                f.distance_tolerance
            ));
        }
        self.trust.validate()?;
        if !self.test.inject_bind.is_empty() {
            let loopback = self
                .test
                .inject_bind
                .parse::<std::net::SocketAddr>()
                .is_ok_and(|a| a.ip().is_loopback());
            if !loopback {
                return Err(format!(
                    "test.inject_bind {:?} must be a loopback address with a port (127.0.0.1:PORT): \
                     it accepts whistle and gesture events without any check",
                    self.test.inject_bind
                ));
            }
        }
        Ok(())
    }

    pub fn team_port(&self) -> u16 {
        refsense_spl::team_port(self.team_number)
    }
}

/// `over`'s keys replace `base`'s; tables merge key by key.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

fn league_by_name<'de, D: serde::Deserializer<'de>>(d: D) -> Result<League, D::Error> {
    String::deserialize(d)?
        .parse()
        .map_err(serde::de::Error::custom)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_config_takes_the_defaults_and_is_valid() {
        let c = Config::from_toml("").unwrap();
        assert_eq!(c.network.status_port, 3939);
        assert_eq!(c.league, League::Spl2025);
        c.validate().unwrap();
    }

    #[test]
    fn config_keys_parse_and_unknown_keys_are_rejected() {
        let c = Config::from_toml(
            "team_number = 5\nplayer_number = 3\ncompetition = \"challenge_shield\"\n\
             [whistle]\nmode = \"weighted\"\nmin_weight = 1.5\n",
        )
        .unwrap();
        assert_eq!(c.competition, Competition::ChallengeShield);
        assert_eq!(c.whistle.mode, WhistleMode::Weighted);
        assert_eq!(c.team_port(), 10005);
        assert!(Config::from_toml("tean_number = 5").is_err());
    }

    #[test]
    fn out_of_range_values_are_refused_with_the_key_named() {
        for (text, key) in [
            (
                "[whistle]\nmin_confidence = 1.5\n",
                "whistle.min_confidence",
            ),
            (
                "[gesture]\nmin_probability = -0.1\n",
                "gesture.min_probability",
            ),
            ("[whistle]\nmin_robots = 0\n", "whistle.min_robots"),
            ("[whistle]\nmin_weight = nan\n", "whistle.min_weight"),
            ("[field]\nteam_min_ours = 1.5\n", "field.team_min_ours"),
            ("[field]\nteam_sure_ours = 0.01\n", "field.team_sure_ours"),
            ("[field]\nteam_hold_ms = 2000\n", "field.team_hold_ms"),
            (
                "[field]\nteam_bearing_range_m = -3\n",
                "field.team_bearing_range_m",
            ),
            (
                "[field]\nteam_bearing_range_m = nan\n",
                "field.team_bearing_range_m",
            ),
            (
                "[field]\nteam_rival_right = [0.3, -0.1]\n",
                "field.team_rival_right",
            ),
            (
                "[field]\nteam_rival_right = [0.3, 0.3]\n",
                "field.team_rival_right",
            ),
            ("player_number = 0\n", "player_number"),
        ] {
            let e = Config::from_toml(text).unwrap().validate().unwrap_err();
            assert!(e.contains(key), "{text}: {e}");
        }
    }

    #[test]
    fn inject_bind_must_be_loopback() {
        let mut c = Config::default();
        for ok in ["127.0.0.1:5000", "[::1]:5000"] {
            c.test.inject_bind = ok.into();
            c.validate().unwrap();
        }
        for bad in ["0.0.0.0:5000", "10.0.24.1:5000", "127.0.0.1"] {
            c.test.inject_bind = bad.into();
            assert!(
                c.validate().unwrap_err().contains("test.inject_bind"),
                "{bad}"
            );
        }
    }

    #[test]
    fn status_rate_above_two_per_second_is_refused() {
        let mut c = Config::default();
        c.network.status_rate_hz = 3.0;
        assert!(c.validate().is_err());
    }
}
