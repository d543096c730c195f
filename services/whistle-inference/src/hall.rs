//! `hall-eval`: the whistle's direction, distance and "is it ours" on the simulated competition
//! hall (`models/whistle/hall/`, rendered to a directory with `scenes.jsonl`).
//!
//! Every scene is one 4-channel recording at the robot's head: a referee whistle on the own
//! field or on another one, crowd and robot noise, sometimes a second whistle elsewhere. The
//! scenes are split by index: even = **fit** (the distance model's two constants are fitted
//! there and nowhere else), odd = **test** (every reported figure). The detector, direction and
//! field test are the live code: [`crate::offline::detect_file`] and
//! [`refsense_spl::field::WhistleGate`].

use std::io::BufRead as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use refsense_spl::field::{Field, Sighting, TeamModel, WhistleGate, WhistleVerdict};
use serde::{Deserialize, Serialize};

use crate::Detector;
use crate::offline::{Event, detect_file};

/// Which half of the scenes a report is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Half {
    /// Even scene indices: the distance model is fitted and any setting is chosen here.
    Fit,
    /// Odd scene indices: every reported figure.
    Test,
}

#[derive(Debug, Clone, Deserialize)]
struct Pose2 {
    x: f32,
    y: f32,
    theta: f32,
}

/// One more robot of a multi-robot scene (`simulate.py --robots K`).
#[derive(Debug, Clone, Deserialize)]
struct RobotView {
    file: String,
    robot: Pose2,
    azimuth_rad: f32,
    distance_m: f32,
    whistle_start_s: f64,
    whistle_end_s: f64,
}

#[derive(Debug, Clone, Deserialize)]
struct Scene {
    /// All robots of the scene, robot 0 first (absent: robot 0 alone).
    #[serde(default)]
    robots: Vec<RobotView>,
    file: String,
    on_own_field: bool,
    robot: Pose2,
    azimuth_rad: f32,
    distance_m: f32,
    snr_db: f32,
    whistle_start_s: f64,
    whistle_end_s: f64,
}

/// The team test's model ([`refsense_spl::field::TeamModel`]) a report used.
#[derive(Debug, Clone, Serialize)]
pub struct TeamSettings {
    pub bearing_right: f32,
    pub bearing_kappa: f32,
    pub distance_sigma: f32,
    pub loudness_sigma: f32,
    pub extent_m: f32,
    pub step_m: f32,
    pub min_ours: f32,
    pub rival_right: [f32; 2],
    pub bearing_range_m: f32,
    pub sure_ours: f32,
    pub hold_s: f32,
}

impl TeamSettings {
    fn of(gate: &WhistleGate) -> TeamSettings {
        let t = gate.team;
        TeamSettings {
            bearing_right: t.bearing_right,
            bearing_kappa: t.bearing_kappa,
            distance_sigma: t.distance_sigma,
            loudness_sigma: t.loudness_sigma,
            extent_m: t.extent_m,
            step_m: t.step_m,
            min_ours: t.min_ours,
            rival_right: t.rival_right,
            bearing_range_m: t.bearing_range_m,
            sure_ours: t.sure_ours,
            hold_s: t.hold_s,
        }
    }
}

/// Team models to score side by side on the same detections (`hall-eval --team-sweep`): every
/// combination of the listed values, each setting not listed as the gate has it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TeamSweep {
    axes: Vec<(String, Vec<Vec<f32>>)>,
}

impl TeamSweep {
    const KEYS: [&'static str; 9] = [
        "bearing_range_m",
        "bearing_right",
        "bearing_kappa",
        "distance_sigma",
        "loudness_sigma",
        "min_ours",
        "rival_right",
        "sure_ours",
        "hold_s",
    ];

    /// `key=v,v;key=v,...`, keys of [`refsense_spl::field::TeamModel`]; `rival_right` values
    /// are `first:second`.
    pub fn parse(text: &str) -> anyhow::Result<TeamSweep> {
        let mut axes = Vec::new();
        for part in text.split(';').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, values) = part
                .split_once('=')
                .with_context(|| format!("team sweep {part:?}: expected key=value,value"))?;
            let key = key.trim();
            anyhow::ensure!(
                Self::KEYS.contains(&key),
                "team sweep: unknown key {key:?}, expected one of {:?}",
                Self::KEYS
            );
            let width = if key == "rival_right" { 2 } else { 1 };
            let values = values
                .split(',')
                .map(|v| {
                    let nums = v
                        .split(':')
                        .map(|x| x.trim().parse::<f32>())
                        .collect::<Result<Vec<f32>, _>>()
                        .ok()
                        .filter(|n| {
                            n.len() == width
                                && n.iter().all(|x| {
                                    x.is_finite()
                                        || (key == "bearing_range_m" && *x == f32::INFINITY)
                                })
                        });
                    nums.with_context(|| {
                        format!("team sweep {key}: {v:?} is not {width} number(s) split by ':'")
                    })
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            axes.push((key.to_string(), values));
        }
        Ok(TeamSweep { axes })
    }

    pub fn is_empty(&self) -> bool {
        self.axes.is_empty()
    }

    /// The one model of a sweep with a single value per key, applied to `base`.
    pub fn single(&self, base: &TeamModel) -> anyhow::Result<TeamModel> {
        match self.models(base)[..] {
            [m] => Ok(m),
            ref ms => anyhow::bail!("expected one value per key, got {} models", ms.len()),
        }
    }

    /// Every combination, applied to `base`.
    fn models(&self, base: &TeamModel) -> Vec<TeamModel> {
        let mut out = vec![*base];
        for (key, values) in &self.axes {
            out = out
                .iter()
                .flat_map(|m| {
                    values.iter().map(move |v| {
                        let mut m = *m;
                        match key.as_str() {
                            "bearing_right" => m.bearing_right = v[0],
                            "bearing_kappa" => m.bearing_kappa = v[0],
                            "distance_sigma" => m.distance_sigma = v[0],
                            "loudness_sigma" => m.loudness_sigma = v[0],
                            "min_ours" => m.min_ours = v[0],
                            "bearing_range_m" => m.bearing_range_m = v[0],
                            "sure_ours" => m.sure_ours = v[0],
                            "hold_s" => m.hold_s = v[0],
                            _ => m.rival_right = [v[0], v[1]],
                        }
                        m
                    })
                })
                .collect();
        }
        out
    }
}

/// One team model of a sweep and what it decided on the report's half.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub team: TeamSettings,
    pub own_kept: (usize, usize),
    pub other_rejected: (usize, usize),
    /// Announcements the team read before it decided, over all those whistles.
    pub announcements: usize,
    /// Whistles on which the robots' own calls differ ([`team_splits`]).
    pub splits: usize,
}

/// One scene's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct SceneResult {
    pub file: String,
    pub fit_half: bool,
    pub on_own_field: bool,
    pub snr_db: f32,
    pub distance_m: f32,
    pub detected: bool,
    /// Estimated azimuth, head frame, degrees.
    pub azimuth_deg: Option<f32>,
    pub azimuth_error_deg: Option<f32>,
    pub direction_confidence: Option<f32>,
    pub coherence: Option<f32>,
    pub level_db: Option<f32>,
    pub distance_estimate_m: Option<f32>,
    /// Kept as ours with the robot's pose / with the distance alone (None: not detected).
    pub kept_with_pose: Option<bool>,
    pub kept_without_pose: Option<bool>,
    /// Multi-robot scenes: whether the team acts on the whistle ([`Report::team_robots`] of
    /// them, the report's team model; None: fewer than two of them detected it).
    pub team_acts: Option<bool>,
    /// Multi-robot scenes: every robot's view, robot 0 first (empty for one robot).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub robots: Vec<RobotResult>,
}

/// One robot's view of a multi-robot scene: where it stood, the truth, and what it heard.
#[derive(Debug, Clone, Serialize)]
pub struct RobotResult {
    pub x_m: f32,
    pub y_m: f32,
    pub theta_rad: f32,
    pub azimuth_deg: f32,
    pub distance_m: f32,
    /// Its event over the scene's whistle, when it detected one.
    pub event: Option<Event>,
    /// Its own test of that event (with its pose), as team-comms runs it.
    pub kept: Option<bool>,
    /// Its sighting of that event (what its announcement would carry).
    #[serde(skip)]
    pub sighting: Option<Sighting>,
    /// Every event of its recording over the scene's whistle, in time order, with its own
    /// test: a whistle the detector split in two (another field's, then ours) is two.
    #[serde(skip)]
    pub heard: Vec<Heard>,
}

/// One event a robot heard over the scene's whistle, judged as team-comms judges it.
#[derive(Debug, Clone, Copy)]
pub struct Heard {
    pub start_s: f64,
    pub kept: bool,
    pub sighting: Option<Sighting>,
}

#[derive(Debug, Clone, Serialize)]
pub struct AzimuthRow {
    pub snr_db: String,
    pub scenes: usize,
    pub with_direction: usize,
    pub median_error_deg: Option<f32>,
    pub p90_error_deg: Option<f32>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub scenes: usize,
    /// The half the figures below are about, and its size.
    pub half: Half,
    pub test_scenes: usize,
    /// The gate the verdicts came from.
    pub margin_m: f32,
    pub distance_tolerance: f32,
    pub min_direction_confidence: f32,
    pub team: TeamSettings,
    /// Distance model `ln d = a + b coherence + c level_db` fitted on the fit half.
    pub fitted_distance_model: Option<[f32; 3]>,
    /// The distance model the detector ran with (the shipped default unless overridden).
    pub used_distance_model: [f32; 3],
    pub own_field_detected: (usize, usize),
    pub other_field_detected: (usize, usize),
    pub azimuth_by_snr: Vec<AzimuthRow>,
    /// Median |ln(estimate / true)| on the reported half (0.405 = a factor of 1.5).
    pub distance_median_abs_log_error: Option<f32>,
    /// Of the detected test whistles: (kept, detected) on the own field and (rejected,
    /// detected) on other fields, with and without the pose.
    pub own_kept_with_pose: (usize, usize),
    pub other_rejected_with_pose: (usize, usize),
    pub own_kept_without_pose: (usize, usize),
    pub other_rejected_without_pose: (usize, usize),
    /// Multi-robot scenes, the team of the first `team_robots` robots: of the whistles that two
    /// or more of them detected, (the team acts, such whistles) on the own field and (the team
    /// does not act, such whistles) on other fields, as team-comms decides (each robot's own
    /// test; two or more keepers; the team's posterior over their sightings).
    pub team_robots: usize,
    pub team_own_kept: (usize, usize),
    pub team_other_rejected: (usize, usize),
    /// Announcements the team read before it decided, over all those whistles.
    pub team_announcements: usize,
    /// Whistles on which the robots' own calls differ: the team splits.
    pub team_splits: usize,
    /// `--team-sweep`: the same team decisions under other team models.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub team_sweep: Vec<SweepRow>,
    pub results: Vec<SceneResult>,
}

/// One robot's own test of its event, as team-comms runs it: its sighting (pose + azimuth,
/// when confident enough) and whether the gate keeps it.
fn judge(gate: &WhistleGate, robot: &Pose2, e: &Event) -> (bool, Option<Sighting>) {
    let sighting = gate.sighting(
        (robot.x, robot.y, robot.theta),
        e.azimuth_deg.map(f32::to_radians),
        e.rivals.iter().map(|r| r[0].to_radians()),
        e.direction_confidence.unwrap_or(0.0),
        e.distance_m,
    );
    let ours = gate.check(sighting.as_ref(), e.distance_m) == WhistleVerdict::Ours;
    (ours, sighting)
}

/// Every robot's view of a multi-robot scene, robot 0's events already detected.
fn robot_views(
    det: &mut Detector,
    dir: &Path,
    s: &Scene,
    gate: &WhistleGate,
    robot0: &[Event],
) -> anyhow::Result<Vec<RobotResult>> {
    let mut out = Vec::with_capacity(s.robots.len());
    for (k, r) in s.robots.iter().enumerate() {
        let report;
        let events = if k == 0 {
            robot0
        } else {
            report = detect_file(det, &dir.join(&r.file), false)?;
            &report.events[..]
        };
        let event = target_event(events, r.whistle_start_s, r.whistle_end_s).cloned();
        let judged = event.as_ref().map(|e| judge(gate, &r.robot, e));
        let heard = overlapping(events, r.whistle_start_s, r.whistle_end_s)
            .map(|e| {
                let (kept, sighting) = judge(gate, &r.robot, e);
                Heard {
                    start_s: e.start_s,
                    kept,
                    sighting,
                }
            })
            .collect();
        out.push(RobotResult {
            x_m: r.robot.x,
            y_m: r.robot.y,
            theta_rad: r.robot.theta,
            azimuth_deg: r.azimuth_rad.to_degrees(),
            distance_m: r.distance_m,
            event,
            kept: judged.map(|j| j.0),
            sighting: judged.and_then(|j| j.1),
            heard,
        });
    }
    Ok(out)
}

/// When a robot's whistle announcement reaches its teammates after the whistle's start, s:
/// the onset after the debounce (3 hops of 10.7 ms and the 21 ms window), audio buffering and
/// a Wi-Fi hop, taken on the late side...
const ANNOUNCE_DELAY_S: f64 = 0.15;
/// ...plus team-comms' backoff per rank among the active players (`budget.backoff_per_rank_ms`
/// default): robot k of a scene (player k + 1) speaks k x 25 ms later.
const BACKOFF_PER_RANK_S: f64 = 0.025;

/// Whether the team acts on one multi-robot scene's whistle, as team-comms decides with
/// `team_robots` robots on the field (the scene's first ones). Each robot's events over the
/// whistle reach the team in the order their announcements arrive ([`ANNOUNCE_DELAY_S`],
/// [`BACKOFF_PER_RANK_S`]), those its own test kept; a robot's newer event replaces its older
/// one. As soon as two robots hold one, they agree and the team's call
/// ([`WhistleGate::call_team`]) on their sightings decides: ours, the team acts; not ours,
/// both are forgotten and the next events may still agree (our referee's whistle, split from
/// the next field's that was still sounding); unsure, every announcement that arrives within
/// the hold is one more look, and at its end the team acts. Returns whether the team acts and
/// how many announcements it read up to its decision; `None` when fewer than two robots
/// detected the whistle (no team decision to make).
fn team_verdict(
    gate: &WhistleGate,
    views: &[RobotResult],
    team_robots: usize,
) -> Option<(bool, usize)> {
    verdict_of(gate, views, team_robots, None)
}

/// How soon a robot's own whistle reaches its own team-comms after the whistle's start, s
/// (the onset after the debounce, no backoff, no Wi-Fi).
const OWN_ONSET_S: f64 = 0.05;

/// Whether the team's robots can decide differently on the scene's whistle: each robot makes
/// its own call, from its own detection (at once) and its teammates' announcements (as they
/// arrive). `true` when some robot acts and another does not: the team splits (the robots
/// that move in SET are penalised, the others lose the kick-off).
fn team_splits(gate: &WhistleGate, views: &[RobotResult], team_robots: usize) -> bool {
    let n = views.len().min(team_robots);
    let mut calls =
        (0..n).filter_map(|listener| verdict_of(gate, views, team_robots, Some(listener)));
    calls
        .next()
        .is_some_and(|first| calls.any(|c| c.0 != first.0))
}

/// [`team_verdict`] as `listener` sees it (its own events at [`OWN_ONSET_S`]); `None`: as a
/// robot that heard nothing itself.
fn verdict_of(
    gate: &WhistleGate,
    views: &[RobotResult],
    team_robots: usize,
    listener: Option<usize>,
) -> Option<(bool, usize)> {
    let views = &views[..views.len().min(team_robots)];
    if views.iter().filter(|v| v.event.is_some()).count() < 2 {
        return None;
    }
    let arrival = |k: usize, h: &Heard| {
        if Some(k) == listener {
            h.start_s + OWN_ONSET_S
        } else {
            h.start_s + ANNOUNCE_DELAY_S + BACKOFF_PER_RANK_S * k as f64
        }
    };
    let mut heard: Vec<(usize, &Heard)> = views
        .iter()
        .enumerate()
        .flat_map(|(k, v)| v.heard.iter().filter(|h| h.kept).map(move |h| (k, h)))
        .collect();
    // Stable: robots whose announcements arrive together in scene order.
    heard.sort_by(|a, b| arrival(a.0, a.1).total_cmp(&arrival(b.0, b.1)));
    let mut held: Vec<(usize, &Heard)> = Vec::new();
    let mut rejected: Vec<(usize, &Heard)> = Vec::new();
    // The end of an unsure agreement's hold.
    let mut pending: Option<f64> = None;
    let mut read = 0;
    for (k, h) in heard {
        let now = arrival(k, h);
        if pending.is_some_and(|end| now > end) {
            return Some((true, read));
        }
        read += 1;
        held.retain(|(r, _)| *r != k);
        held.push((k, h));
        if held.len() >= 2 {
            // The agreement's sightings, and those of rejected detections of other robots:
            // they still say where this whistle was.
            let sightings: Vec<Sighting> = held
                .iter()
                .chain(
                    rejected
                        .iter()
                        .filter(|(r, _)| held.iter().all(|(k, _)| k != r)),
                )
                .filter_map(|(_, h)| h.sighting)
                .collect();
            let start = held
                .iter()
                .map(|(_, h)| h.start_s)
                .fold(f64::INFINITY, f64::min);
            let end = start + f64::from(gate.team.hold_s);
            match gate.call_team(&sightings, now >= end) {
                Some(WhistleVerdict::Ours) => return Some((true, read)),
                None => pending = Some(end),
                Some(WhistleVerdict::NotOurs(_)) => {
                    pending = None;
                    rejected.retain(|(r, _)| held.iter().all(|(k, _)| k != r));
                    rejected.append(&mut held);
                }
            }
        }
    }
    Some((pending.is_some(), read))
}

/// How long `e` overlaps the interval grown by 0.1 s either side, s (negative: apart).
fn overlap_s(e: &Event, start: f64, end: f64) -> f64 {
    e.end_s.min(end + 0.1) - e.start_s.max(start - 0.1)
}

/// The events that overlap the interval (with 0.1 s either side), in time order.
fn overlapping(events: &[Event], start: f64, end: f64) -> impl Iterator<Item = &Event> {
    events
        .iter()
        .filter(move |e| overlap_s(e, start, end) > 0.0)
}

fn read_scenes(path: &Path) -> anyhow::Result<Vec<Scene>> {
    let f =
        std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.with_context(|| format!("{}: read failed", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let s: Scene = serde_json::from_str(&line).with_context(|| {
            format!(
                "{} line {}: expected a scene object with file, on_own_field, robot {{x, y, theta}}, \
                 azimuth_rad, distance_m, snr_db, whistle_start_s, whistle_end_s",
                path.display(),
                i + 1
            )
        })?;
        out.push(s);
    }
    if out.is_empty() {
        anyhow::bail!("{}: no scenes", path.display());
    }
    Ok(out)
}

/// The event that overlaps the scene's whistle most.
fn target_event(events: &[Event], start: f64, end: f64) -> Option<&Event> {
    overlapping(events, start, end)
        .map(|e| (e, overlap_s(e, start, end)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(e, _)| e)
}

fn percentile(v: &mut [f32], p: f32) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let i = ((v.len() - 1) as f32 * p).round() as usize;
    Some(v[i])
}

/// Least squares `y = a + b x1 + c x2` (normal equations, 3 x 3).
fn fit_plane(points: &[(f32, f32, f32)]) -> Option<[f32; 3]> {
    if points.len() < 4 {
        return None;
    }
    let mut m = [[0.0f64; 4]; 3];
    for &(x1, x2, y) in points {
        let row = [1.0, f64::from(x1), f64::from(x2)];
        for (mi, ri) in m.iter_mut().zip(row) {
            for (mij, rj) in mi.iter_mut().zip(row) {
                *mij += ri * rj;
            }
            mi[3] += ri * f64::from(y);
        }
    }
    // Gauss-Jordan with partial pivoting.
    for col in 0..3 {
        let p = (col..3).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[p][col].abs() < 1e-12 {
            return None;
        }
        m.swap(col, p);
        let pivot = m[col];
        for (r, row) in m.iter_mut().enumerate() {
            if r != col {
                let f = row[col] / pivot[col];
                for (x, p) in row.iter_mut().zip(pivot).skip(col) {
                    *x -= f * p;
                }
            }
        }
    }
    Some([0, 1, 2].map(|i| (m[i][3] / m[i][i]) as f32))
}

/// Runs every scene of `scenes` (its WAVs are resolved beside it).
pub fn evaluate(
    det: &mut Detector,
    scenes_path: &Path,
    gate: &WhistleGate,
    half: Half,
    team_robots: usize,
    sweep: &TeamSweep,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Report> {
    let scenes = read_scenes(scenes_path)?;
    let team_robots = team_robots.min(scenes.iter().map(|s| s.robots.len()).max().unwrap_or(1));
    let dir: PathBuf = scenes_path
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    bar.set_length(scenes.len() as u64);
    let mut results = Vec::new();
    for (i, s) in scenes.iter().enumerate() {
        bar.set_message(s.file.clone());
        let report = detect_file(det, &dir.join(&s.file), false)?;
        let e = target_event(&report.events, s.whistle_start_s, s.whistle_end_s);
        let views = if s.robots.len() >= 2 {
            robot_views(det, &dir, s, gate, &report.events)?
        } else {
            Vec::new()
        };
        let azimuth = e.and_then(|e| e.azimuth_deg);
        let distance = e.and_then(|e| e.distance_m);
        let verdict_with_pose = e.map(|e| judge(gate, &s.robot, e).0);
        let verdict_without_pose = e.map(|_| gate.check(None, distance) == WhistleVerdict::Ours);
        results.push(SceneResult {
            file: s.file.clone(),
            fit_half: i % 2 == 0,
            on_own_field: s.on_own_field,
            snr_db: s.snr_db,
            distance_m: s.distance_m,
            detected: e.is_some(),
            azimuth_deg: azimuth,
            azimuth_error_deg: azimuth.map(|a| {
                refsense_spl::field::angle_diff(a.to_radians(), s.azimuth_rad)
                    .to_degrees()
                    .abs()
            }),
            direction_confidence: e.and_then(|e| e.direction_confidence),
            coherence: e.and_then(|e| e.coherence),
            level_db: e.and_then(|e| e.level_db),
            distance_estimate_m: distance,
            kept_with_pose: verdict_with_pose,
            kept_without_pose: verdict_without_pose,
            team_acts: team_verdict(gate, &views, team_robots).map(|v| v.0),
            robots: views,
        });
        bar.inc(1);
    }
    let fit: Vec<(f32, f32, f32)> = results
        .iter()
        .filter(|r| r.fit_half)
        .filter_map(|r| Some((r.coherence?, r.level_db?, r.distance_m.max(0.1).ln())))
        .collect();
    let test: Vec<&SceneResult> = results
        .iter()
        .filter(|r| r.fit_half == (half == Half::Fit))
        .collect();
    let bins: [(&str, f32, f32); 5] = [
        ("< 0", f32::NEG_INFINITY, 0.0),
        ("0-10", 0.0, 10.0),
        ("10-20", 10.0, 20.0),
        (">= 20", 20.0, f32::INFINITY),
        (">= 10", 10.0, f32::INFINITY),
    ];
    let azimuth_by_snr = bins
        .iter()
        .map(|(name, lo, hi)| {
            let in_bin: Vec<&&SceneResult> = test
                .iter()
                .filter(|r| r.detected && r.snr_db >= *lo && r.snr_db < *hi)
                .collect();
            let mut errs: Vec<f32> = in_bin.iter().filter_map(|r| r.azimuth_error_deg).collect();
            AzimuthRow {
                snr_db: (*name).into(),
                scenes: in_bin.len(),
                with_direction: errs.len(),
                median_error_deg: percentile(&mut errs, 0.5),
                p90_error_deg: percentile(&mut errs, 0.9),
            }
        })
        .collect();
    let mut log_err: Vec<f32> = test
        .iter()
        .filter_map(|r| r.distance_estimate_m.map(|d| (d / r.distance_m).ln().abs()))
        .collect();
    let count = |own: bool, f: &dyn Fn(&SceneResult) -> Option<bool>, want: bool| {
        let rows: Vec<bool> = test
            .iter()
            .filter(|r| r.on_own_field == own)
            .filter_map(|r| f(r))
            .collect();
        (rows.iter().filter(|k| **k == want).count(), rows.len())
    };
    let detected = |own: bool| {
        let rows: Vec<&&SceneResult> = test.iter().filter(|r| r.on_own_field == own).collect();
        (rows.iter().filter(|r| r.detected).count(), rows.len())
    };
    let (team_own, team_other, team_announcements, team_splits) =
        team_counts(gate, &test, team_robots);
    let team_sweep = if sweep.is_empty() {
        Vec::new()
    } else {
        sweep
            .models(&gate.team)
            .into_iter()
            .map(|team| {
                let g = WhistleGate { team, ..*gate };
                let (own_kept, other_rejected, announcements, splits) =
                    team_counts(&g, &test, team_robots);
                SweepRow {
                    team: TeamSettings::of(&g),
                    own_kept,
                    other_rejected,
                    announcements,
                    splits,
                }
            })
            .collect()
    };
    let used = det.direction_config.distance;
    Ok(Report {
        scenes: results.len(),
        half,
        test_scenes: test.len(),
        margin_m: gate.margin_m,
        distance_tolerance: gate.distance_tolerance,
        min_direction_confidence: gate.min_direction_confidence,
        team: TeamSettings::of(gate),
        fitted_distance_model: fit_plane(&fit),
        used_distance_model: [used.a, used.b, used.c],
        own_field_detected: detected(true),
        other_field_detected: detected(false),
        azimuth_by_snr,
        distance_median_abs_log_error: percentile(&mut log_err, 0.5),
        own_kept_with_pose: count(true, &|r| r.kept_with_pose, true),
        other_rejected_with_pose: count(false, &|r| r.kept_with_pose, false),
        own_kept_without_pose: count(true, &|r| r.kept_without_pose, true),
        other_rejected_without_pose: count(false, &|r| r.kept_without_pose, false),
        team_robots,
        team_own_kept: team_own,
        team_other_rejected: team_other,
        team_announcements,
        team_splits,
        team_sweep,
        results,
    })
}

/// The team's decisions over `scenes` with `gate`: (acted, whistles) of our field and (not
/// acted, whistles) of other fields, of the whistles two or more robots detected.
fn team_counts(
    gate: &WhistleGate,
    scenes: &[&SceneResult],
    team_robots: usize,
) -> ((usize, usize), (usize, usize), usize, usize) {
    let (mut own, mut other, mut read, mut splits) = ((0, 0), (0, 0), 0, 0);
    for r in scenes {
        let Some((ours, n)) = team_verdict(gate, &r.robots, team_robots) else {
            continue;
        };
        let t = if r.on_own_field { &mut own } else { &mut other };
        t.0 += usize::from(ours == r.on_own_field);
        t.1 += 1;
        read += n;
        splits += usize::from(team_splits(gate, &r.robots, team_robots));
    }
    (own, other, read, splits)
}

/// The gate `hall-eval` tests with: the SPL field, as team-comms configures it by default.
pub fn default_gate() -> WhistleGate {
    WhistleGate::new(Field::SPL_2025)
}

/// The report as Markdown tables (what `models/whistle/hall/README.md` quotes).
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let pct = |(a, b): (usize, usize)| {
        if b == 0 {
            "-".to_string()
        } else {
            format!("{a} / {b} ({:.1} %)", 100.0 * a as f64 / b as f64)
        }
    };
    let opt = |v: Option<f32>| v.map_or("-".into(), |v| format!("{v:.1}"));
    let per_whistle = |n: usize, whistles: usize| {
        if whistles == 0 {
            "-".to_string()
        } else {
            format!("{:.2}", n as f64 / whistles as f64)
        }
    };
    s += &format!(
        "{} scenes, {} in the {:?} half. Gate: margin {} m, distance tolerance x{}, min direction confidence {}, team model {:?}. Distance model used: ln d = {:.3} + {:.3} coherence + {:.4} level_db; fitted on the fit half: {}\n\n",
        r.scenes,
        r.test_scenes,
        r.half,
        r.margin_m,
        r.distance_tolerance,
        r.min_direction_confidence,
        r.team,
        r.used_distance_model[0],
        r.used_distance_model[1],
        r.used_distance_model[2],
        r.fitted_distance_model.map_or("-".into(), |[a, b, c]| format!(
            "{a:.3} + {b:.3} coherence + {c:.4} level_db (--distance-model {a:.3},{b:.3},{c:.4})"
        ))
    );
    s += "| SNR dB | detected whistles | with a direction | median azimuth error | p90 azimuth error |\n|---|---|---|---|---|\n";
    for row in &r.azimuth_by_snr {
        s += &format!(
            "| {} | {} | {} | {} deg | {} deg |\n",
            row.snr_db,
            row.scenes,
            row.with_direction,
            opt(row.median_error_deg),
            opt(row.p90_error_deg)
        );
    }
    s += &format!(
        "\nDetected ({:?} half): own field {}, other fields {}. Distance: median |ln(estimate/true)| {}.\n\n",
        r.half,
        pct(r.own_field_detected),
        pct(r.other_field_detected),
        r.distance_median_abs_log_error
            .map_or("-".into(), |v| format!("{v:.3} (x{:.2})", v.exp()))
    );
    s += "| of the detected whistles | with the robot's pose | distance only |\n|---|---|---|\n";
    s += &format!(
        "| own field kept | {} | {} |\n| other fields rejected | {} | {} |\n",
        pct(r.own_kept_with_pose),
        pct(r.own_kept_without_pose),
        pct(r.other_rejected_with_pose),
        pct(r.other_rejected_without_pose)
    );
    if r.team_own_kept.1 + r.team_other_rejected.1 > 0 {
        s += &format!(
            "\nTeam of {} robots (whistles two or more of them detected; kept = the team acts): own field kept {}, other fields rejected {}; {} announcements read per whistle; the robots' own calls differ on {} whistles.\n",
            r.team_robots,
            pct(r.team_own_kept),
            pct(r.team_other_rejected),
            per_whistle(
                r.team_announcements,
                r.team_own_kept.1 + r.team_other_rejected.1
            ),
            r.team_splits
        );
    }
    if !r.team_sweep.is_empty() {
        s += "\n| bearing_right | bearing_kappa | distance_sigma | loudness_sigma | rival_right | bearing_range_m | min_ours | sure_ours | hold_s | own field kept | other fields rejected | announcements per whistle | robots' calls differ |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for row in &r.team_sweep {
            let t = &row.team;
            s += &format!(
                "| {} | {} | {} | {} | {}:{} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                t.bearing_right,
                t.bearing_kappa,
                t.distance_sigma,
                t.loudness_sigma,
                t.rival_right[0],
                t.rival_right[1],
                t.bearing_range_m,
                t.min_ours,
                t.sure_ours,
                t.hold_s,
                pct(row.own_kept),
                pct(row.other_rejected),
                per_whistle(row.announcements, row.own_kept.1 + row.other_rejected.1),
                row.splits
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether the team acts on the scene (None: no team decision).
    fn acts(gate: &WhistleGate, views: &[RobotResult], team_robots: usize) -> Option<bool> {
        team_verdict(gate, views, team_robots).map(|v| v.0)
    }

    /// Robot at (x, y) facing +x that heard a whistle at `target` `start_s` into the scene,
    /// from the right direction and distance, with direction confidence `confidence`.
    fn view(x: f32, y: f32, target: (f32, f32), start_s: f64, confidence: f32) -> RobotResult {
        let (dx, dy) = (target.0 - x, target.1 - y);
        let mut v = RobotResult {
            x_m: x,
            y_m: y,
            theta_rad: 0.0,
            azimuth_deg: dy.atan2(dx).to_degrees(),
            distance_m: dx.hypot(dy),
            event: Some(Event {
                start_s,
                end_s: start_s + 0.3,
                confidence: 0.9,
                peak_frequency_hz: None,
                channel_mask: None,
                channels_used: None,
                azimuth_deg: Some(dy.atan2(dx).to_degrees()),
                direction_confidence: Some(confidence),
                coherence: Some(0.5),
                level_db: Some(-30.0),
                distance_m: Some(dx.hypot(dy)),
                rivals: Vec::new(),
            }),
            kept: None,
            sighting: None,
            heard: Vec::new(),
        };
        judged(&mut v);
        v
    }

    /// The robot's own test of its event, as `robot_views` records it.
    fn judged(v: &mut RobotResult) {
        let pose = Pose2 {
            x: v.x_m,
            y: v.y_m,
            theta: v.theta_rad,
        };
        let j = v.event.as_ref().map(|e| judge(&default_gate(), &pose, e));
        v.kept = j.map(|j| j.0);
        v.sighting = j.and_then(|j| j.1);
        v.heard = v
            .event
            .iter()
            .zip(j)
            .map(|(e, (kept, sighting))| Heard {
                start_s: e.start_s,
                kept,
                sighting,
            })
            .collect();
    }

    #[test]
    fn an_unsure_team_reads_the_announcements_that_arrive_within_its_hold() {
        let mut gate = default_gate();
        gate.team.sure_ours = 0.5;
        gate.team.hold_s = 0.5;
        // Robots 0 and 1 on the line toward the next field's whistle, no distance: unsure.
        // Robot 2 hears it `late_s` later from (3, -3), which places it.
        let next = (11.9, 1.0);
        let scene = |late_s: f64| -> Vec<RobotResult> {
            [
                (-4.0, 1.0, 1.0),
                (-1.0, 0.8, 1.0),
                (3.0, -3.0, 1.0 + late_s),
            ]
            .iter()
            .map(|&(x, y, t)| {
                let mut v = view(x, y, next, t, 0.2);
                v.event.as_mut().unwrap().distance_m = None;
                judged(&mut v);
                v
            })
            .collect()
        };
        let s = scene(0.1);
        let pair: Vec<Sighting> = s[..2].iter().filter_map(|v| v.sighting).collect();
        assert_eq!(gate.call_team(&pair, false), None, "the premise: unsure");
        // Within the hold: all three read, not ours.
        assert_eq!(team_verdict(&gate, &s, 7), Some((false, 3)));
        // Robot 2's announcement arrives after the hold (start + 0.15 s + 2 x 25 ms > 1.5 s):
        // the team acted on the pair.
        assert_eq!(team_verdict(&gate, &scene(0.4), 7), Some((true, 2)));
        // Every robot's own call agrees: robot 2 sees its own sighting at once and rejects, the
        // others read it within the hold.
        assert!(!team_splits(&gate, &s, 7));
        // Without the hold (sure = min) the pair decides at once, and robot 2, whose own
        // sighting and robot 0's meet off our field, does not act: the team splits.
        gate.team.sure_ours = gate.team.min_ours;
        assert_eq!(team_verdict(&gate, &s, 7), Some((true, 2)));
        assert!(team_splits(&gate, &s, 7));
    }

    #[test]
    fn the_team_decides_on_its_first_two_keepers_as_team_comms_does() {
        let gate = default_gate();
        let robots = [(-2.0, -2.5), (3.0, -1.0), (0.0, 3.0)];
        let team = |target: (f32, f32)| -> Vec<RobotResult> {
            robots
                .iter()
                .enumerate()
                .map(|(k, &(x, y))| view(x, y, target, 1.0 + 0.01 * k as f64, 0.2))
                .collect()
        };
        // Unsure bearings (each robot keeps it alone) that meet on the next field: the team
        // does not act; on our referee at (2, -3) it does.
        assert_eq!(acts(&gate, &team((11.9, 1.0)), 7), Some(false));
        assert_eq!(acts(&gate, &team((2.0, -3.0)), 7), Some(true));
        // The third robot's bearing is wrong but comes last: the first two decide.
        let mut ours = team((2.0, -3.0));
        ours[2].event.as_mut().unwrap().azimuth_deg = Some(170.0);
        judged(&mut ours[2]);
        assert_eq!(acts(&gate, &ours, 7), Some(true));
        // A third keeper that heard the next field's whistle after the first two heard ours is
        // not among the two (the posterior would shrug it off anyway, as above).
        let mut late = team((2.0, -3.0));
        late[2] = view(0.0, 3.0, (11.9, 1.0), 1.5, 0.2);
        assert_eq!(acts(&gate, &late, 7), Some(true));
        // One robot on the team, or one detection: no team decision.
        assert_eq!(acts(&gate, &team((2.0, -3.0)), 1), None);
        let mut one = team((2.0, -3.0));
        one[1].event = None;
        one[2].event = None;
        judged(&mut one[1]);
        judged(&mut one[2]);
        assert_eq!(acts(&gate, &one, 7), None);
        // Two detections, but one robot's own confident test rejects it: one keeper, no act.
        let mut far = team((2.0, -3.0));
        far.truncate(2);
        let e = far[0].event.as_mut().unwrap();
        e.direction_confidence = Some(0.9);
        e.distance_m = Some(12.0);
        judged(&mut far[0]);
        assert_eq!(acts(&gate, &far, 7), Some(false));
    }

    #[test]
    fn after_the_next_fields_whistle_is_rejected_ours_split_from_it_still_counts() {
        let gate = default_gate();
        let robots = [(-2.0, -2.5), (3.0, -1.0), (0.0, 3.0)];
        // Each robot first hears the next field's whistle (kept alone: unsure bearings), then
        // ours, which the detector split from it.
        let both = |ours_too: bool| -> Vec<RobotResult> {
            robots
                .iter()
                .enumerate()
                .map(|(k, &(x, y))| {
                    let first = view(x, y, (11.9, 1.0), 1.0 + 0.01 * k as f64, 0.2);
                    let mut v = view(x, y, (2.0, -3.0), 1.5 + 0.01 * k as f64, 0.2);
                    v.heard.insert(0, first.heard[0]);
                    if !ours_too {
                        v.heard.truncate(1);
                    }
                    v
                })
                .collect()
        };
        assert_eq!(acts(&gate, &both(true), 7), Some(true));
        assert_eq!(acts(&gate, &both(false), 7), Some(false));
    }

    #[test]
    fn a_team_sweep_is_every_combination_of_its_values_over_the_gate() {
        let base = default_gate().team;
        let sweep = TeamSweep::parse("min_ours=0.01,0.02,0.05; rival_right=0:0,0.2:0.1").unwrap();
        let models = sweep.models(&base);
        assert_eq!(models.len(), 6);
        assert_eq!(models[1].min_ours, 0.01);
        assert_eq!(models[1].rival_right, [0.2, 0.1]);
        assert_eq!(models[4].min_ours, 0.05);
        assert_eq!(models[4].rival_right, [0.0, 0.0]);
        assert!(models.iter().all(|m| m.bearing_kappa == base.bearing_kappa));
        assert_eq!(TeamSweep::parse("").unwrap().models(&base), vec![base]);
        // `--team`: one value per key, or an error.
        let one = TeamSweep::parse("hold_s=0.3; sure_ours=0.2; bearing_range_m=10").unwrap();
        let m = one.single(&base).unwrap();
        assert_eq!((m.hold_s, m.sure_ours, m.bearing_range_m), (0.3, 0.2, 10.0));
        // No fall-off is an infinite range; no other setting may be infinite.
        let flat = TeamSweep::parse("bearing_range_m=inf")
            .unwrap()
            .single(&base);
        assert_eq!(flat.unwrap().bearing_range_m, f32::INFINITY);
        assert!(TeamSweep::parse("min_ours=inf").is_err());
        assert!(sweep.single(&base).is_err());
        for bad in [
            "min_ours",
            "kappa=3",
            "min_ours=x",
            "rival_right=0.2",
            "min_ours=0.1:0.2",
        ] {
            let e = TeamSweep::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with("team sweep"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_robots_rival_directions_become_field_bearings_of_its_sighting() {
        let mut v = view(1.0, -2.0, (11.9, 1.0), 1.0, 0.3);
        v.theta_rad = 0.5;
        v.event.as_mut().unwrap().rivals = vec![[170.0, 0.8], [-20.0, 0.4]];
        judged(&mut v);
        let s = v.heard[0].sighting.unwrap();
        let want = [170f32, -20.0].map(|a| refsense_spl::field::wrap_pi(0.5 + a.to_radians()));
        for (got, want) in s.rivals.iter().zip(want) {
            assert!((got.unwrap() - want).abs() < 1e-5, "{got:?} {want}");
        }
    }

    #[test]
    fn the_distance_fit_recovers_a_plane_and_refuses_a_degenerate_one() {
        let pts: Vec<(f32, f32, f32)> = (0..20)
            .map(|i| {
                let (c, l) = (i as f32 * 0.05, -40.0 + (i * 7 % 11) as f32);
                (c, l, -0.5 - 0.2 * c - 0.09 * l)
            })
            .collect();
        let [a, b, c] = fit_plane(&pts).unwrap();
        assert!((a + 0.5).abs() < 1e-3 && (b + 0.2).abs() < 1e-3 && (c + 0.09).abs() < 1e-4);
        // Level constant: the level's coefficient is not determined.
        let flat: Vec<(f32, f32, f32)> = (0..10).map(|i| (i as f32, -30.0, 1.0)).collect();
        assert_eq!(fit_plane(&flat), None);
    }
}
