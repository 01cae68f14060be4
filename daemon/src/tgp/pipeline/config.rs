//! The task file (`config/task.toml`, `--task-config`): its sections and
//! the checks it must pass before a [`super::TaskGenerator`] is built.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

use crate::tgp::kalman::{KalmanConfig, KalmanConfigError, MAX_HORIZON, MAX_SAMPLES};
use crate::tgp::mpc::{MpcConfig, ObstacleClass, ObstacleDims, clearance_m};
use crate::tgp::tracker::{MAX_TRACKS, TrackerConfig, TrackerConfigError};
use crate::tgp::{MIN_JERK_PEAK_RATE, min_jerk};

/// The embedded default, `config/task.toml`.
pub const EMBEDDED_TASK_TOML: &str = include_str!("../../../../config/task.toml");

/// The waypoints of the pick-and-place transfer in config/task.toml.
pub const TRANSFER_WAYPOINTS: [&str; 3] = ["above-object", "lift", "above-goal"];

/// Most waypoints in `[task]`.
pub const MAX_WAYPOINTS: usize = 64;

/// `[mpc]`: the [`MpcConfig`] values that matter; the rest keep their
/// defaults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcSection {
    /// Prediction horizon t_p, steps (= `kalman.horizon_steps`).
    pub horizon_steps: usize,
    /// Attraction weight w_a, 1/m^2.
    pub attraction_per_m2: f64,
    /// Attraction multiple at a `wait` waypoint (>= 1), ...
    pub wait_attraction_scale: f64,
    /// ... falling linearly to 1 over this distance from it, m.
    pub wait_attraction_radius_m: f64,
    /// Action-smoothness weight w_s, 1/m^2.
    pub smoothness_per_m2: f64,
    /// Per-axis action bound per period, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub max_action_m: [f64; 3],
    /// Workspace box, lower corner, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub workspace_min_m: [f64; 3],
    /// Workspace box, upper corner, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub workspace_max_m: [f64; 3],
    /// Largest deviation per normal-plane coordinate, m.
    pub max_deviation_m: f64,
    /// SQP trust region, m.
    pub trust_region_m: f64,
    /// SQP iterations per cycle.
    pub sqp_iterations: usize,
}

/// `[[obstacle_term]]`: the utility term of one tracker class.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleTermConfig {
    /// Tracker class name (same order as `[[tracker.classes]]`).
    pub class: String,
    /// Horizontal standard deviation (x and y), m.
    pub sigma_m: f64,
    /// Vertical standard deviation, m; 0 makes the term planar (it ignores
    /// the flange height). Otherwise theta = diag(sigma^2, sigma^2,
    /// sigma_z^2) around a column of height `top_m` on the obstacle's foot
    /// (see `mpc::utility`): the term is planar beside the column and fades
    /// above its top, so the flange can pass over a short obstacle.
    pub sigma_z_m: f64,
    /// Height of that column above the table, m (>= 0; 0: a point at the
    /// foot; only with `sigma_z_m` > 0).
    pub top_m: f64,
    /// Peak value of the term (cost units).
    pub weight: f64,
}

/// One `[[task.waypoints]]` entry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Name, for logs.
    pub name: String,
    /// Flange position, base frame, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub p_m: [f64; 3],
    /// Time held at the waypoint, s.
    pub dwell_s: f64,
    /// Hold the nominal index here until the setpoint arrives.
    pub wait: bool,
}

/// `[task]`: the nominal pick-and-place task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSection {
    /// Peak speed of each minimum-jerk segment, m/s.
    pub cruise_speed_m_s: f64,
    /// Shortest segment, s.
    pub min_segment_s: f64,
    /// Flange sphere radius, m.
    pub flange_radius_m: f64,
    /// Required clearance beyond obstacle radius + flange radius, m.
    pub min_clearance_margin_m: f64,
    /// Largest distance of the start position from waypoint 0, m.
    pub start_tolerance_m: f64,
    /// Arrival tolerance at `wait` waypoints and at the end, m.
    pub arrival_tolerance_m: f64,
    /// Longest hold at a `wait` waypoint, s.
    pub wait_timeout_s: f64,
    /// Time scaling: when the last plan came closer than this to an
    /// obstacle's prediction, m, the progress rate along the nominal is
    /// re-chosen (negative: never).
    pub retime_below_separation_m: f64,
    /// Longest stretch of re-timed progress, s (then the normal rate
    /// resumes, so a parked obstacle cannot stall the task).
    pub max_retime_s: f64,
    /// Waypoints, 2..=[`MAX_WAYPOINTS`].
    pub waypoints: Vec<Waypoint>,
}

/// The whole task-generation configuration (`config/task.toml`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Task period, s.
    pub period_s: f64,
    /// `[tracker]`.
    pub tracker: TrackerConfig,
    /// `[kalman]`.
    pub kalman: KalmanConfig,
    /// `[mpc]`.
    pub mpc: MpcSection,
    /// `[[obstacle_term]]`, one per tracker class.
    pub obstacle_term: Vec<ObstacleTermConfig>,
    /// `[task]`.
    pub task: TaskSection,
}

/// A task configuration that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TaskConfigError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// File.
        file: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, a missing or unknown key, or a wrong type.
    #[error("{file}: {source}")]
    Parse {
        /// File.
        file: String,
        /// Cause (with line and key).
        #[source]
        source: toml::de::Error,
    },
    /// A value is out of range or inconsistent.
    #[error("{file}: `{key}` = {value}: {problem}")]
    Invalid {
        /// File.
        file: String,
        /// Key, dotted.
        key: String,
        /// Value, formatted.
        value: String,
        /// What is wrong.
        problem: String,
    },
}

impl TaskConfig {
    /// The embedded `config/task.toml`.
    pub fn embedded() -> Result<Self, TaskConfigError> {
        Self::parse(EMBEDDED_TASK_TOML, "config/task.toml (embedded)")
    }

    /// Reads and validates a task file.
    pub fn from_file(path: &Path) -> Result<Self, TaskConfigError> {
        let file = path.display().to_string();
        let text = crate::files::read_to_string_limited(path, crate::files::MAX_CONFIG_FILE_BYTES)
            .map_err(|source| TaskConfigError::Io {
                file: file.clone(),
                source,
            })?;
        Self::parse(&text, &file)
    }

    /// Parses and validates TOML text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, TaskConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|source| TaskConfigError::Parse {
            file: file.to_string(),
            source,
        })?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Moves the pick-and-place transfer (the waypoints named in
    /// [`TRANSFER_WAYPOINTS`]) to height `z_m`; returns how many moved.
    /// The shipped transfer passes over the columns; the tests of the MPC's
    /// avoidance plan it below their tops.
    pub fn set_transfer_z_m(&mut self, z_m: f64) -> usize {
        let mut moved = 0;
        for w in &mut self.task.waypoints {
            if TRANSFER_WAYPOINTS.contains(&w.name.as_str()) {
                w.p_m[2] = z_m;
                moved += 1;
            }
        }
        moved
    }

    /// The [`MpcConfig`] this file describes.
    pub fn mpc_config(&self) -> MpcConfig {
        let m = &self.mpc;
        MpcConfig {
            horizon_steps: m.horizon_steps,
            max_obstacles: self.tracker.max_tracks,
            attraction_per_m2: m.attraction_per_m2,
            anchor_attraction_scale: m.wait_attraction_scale,
            anchor_radius_m: m.wait_attraction_radius_m,
            smoothness_per_m2: m.smoothness_per_m2,
            max_action_m: Vector3::from(m.max_action_m),
            workspace_min_m: Vector3::from(m.workspace_min_m),
            workspace_max_m: Vector3::from(m.workspace_max_m),
            max_deviation_m: m.max_deviation_m,
            trust_region_m: m.trust_region_m,
            sqp_iterations: m.sqp_iterations,
            ..MpcConfig::default()
        }
    }

    /// The MPC obstacle classes (index = tracker class id).
    pub fn obstacle_classes(&self) -> Vec<ObstacleClass> {
        self.obstacle_term
            .iter()
            .map(|t| {
                if t.sigma_z_m > 0.0 {
                    let mut c =
                        ObstacleClass::isotropic(ObstacleDims::Spatial, t.sigma_m, t.weight);
                    c.theta_m2[(2, 2)] = t.sigma_z_m * t.sigma_z_m;
                    c.top_m = t.top_m;
                    c
                } else {
                    ObstacleClass::isotropic(ObstacleDims::Planar, t.sigma_m, t.weight)
                }
            })
            .collect()
    }

    /// Clearance (m, flange centre to obstacle axis) the term of class
    /// `class_id` keeps at equilibrium against the attraction; `None` if it
    /// does not deflect the path.
    pub fn class_clearance_m(&self, class_id: usize) -> Option<f64> {
        let t = self.obstacle_term.get(class_id)?;
        clearance_m(t.sigma_m, t.weight, self.mpc.attraction_per_m2)
    }

    /// The nominal trajectory zeta^N and, per sample, the waypoint index it
    /// holds at when the sample is the last dwell sample of a `wait`
    /// waypoint (else `None`). See the module docs.
    pub fn nominal(&self) -> (Vec<Vector3<f64>>, Vec<Option<usize>>) {
        let t = &self.task;
        let mut pts = Vec::new();
        let mut gates = Vec::new();
        let dwell = |pts: &mut Vec<Vector3<f64>>, gates: &mut Vec<Option<usize>>, i: usize| {
            let w = &t.waypoints[i];
            let n = (w.dwell_s / self.period_s).round() as usize;
            let p = Vector3::from(w.p_m);
            for _ in 0..n {
                pts.push(p);
                gates.push(None);
            }
            if w.wait
                && let Some(g) = gates.last_mut()
            {
                *g = Some(i);
            }
        };
        pts.push(Vector3::from(t.waypoints[0].p_m));
        gates.push(None);
        dwell(&mut pts, &mut gates, 0);
        for i in 1..t.waypoints.len() {
            let p0 = Vector3::from(t.waypoints[i - 1].p_m);
            let p1 = Vector3::from(t.waypoints[i].p_m);
            let dur =
                (MIN_JERK_PEAK_RATE * (p1 - p0).norm() / t.cruise_speed_m_s).max(t.min_segment_s);
            let n = (dur / self.period_s).ceil().max(1.0) as usize;
            for k in 1..=n {
                let (s, _) = min_jerk(k as f64 / n as f64);
                pts.push(p0 + (p1 - p0) * s);
                gates.push(None);
            }
            dwell(&mut pts, &mut gates, i);
            if t.waypoints[i].wait && t.waypoints[i].dwell_s / self.period_s < 0.5 {
                // No dwell sample: gate at the arrival sample.
                if let Some(g) = gates.last_mut() {
                    *g = Some(i);
                }
            }
        }
        (pts, gates)
    }

    pub(super) fn validate(&self, file: &str) -> Result<(), TaskConfigError> {
        let bad =
            |key: &str, value: &dyn std::fmt::Debug, problem: &str| TaskConfigError::Invalid {
                file: file.to_string(),
                key: key.to_string(),
                value: format!("{value:?}"),
                problem: problem.to_string(),
            };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(self.period_s) && self.period_s <= 1.0) {
            return Err(bad("period_s", &self.period_s, "must be in (0, 1]"));
        }
        self.tracker
            .validate()
            .map_err(|e: TrackerConfigError| bad("tracker", &"..", &e.to_string()))?;
        if self.tracker.max_tracks > MAX_TRACKS {
            return Err(bad(
                "tracker.max_tracks",
                &self.tracker.max_tracks,
                "too many",
            ));
        }
        self.kalman.validate().map_err(|e: KalmanConfigError| {
            bad(&format!("kalman.{}", e.field()), &"..", &e.to_string())
        })?;
        if (self.kalman.dt_s - self.period_s).abs() > 1e-12 {
            return Err(bad("kalman.dt_s", &self.kalman.dt_s, "must equal period_s"));
        }
        if self.kalman.horizon_steps != self.mpc.horizon_steps
            || self.mpc.horizon_steps > MAX_HORIZON
        {
            return Err(bad(
                "mpc.horizon_steps",
                &self.mpc.horizon_steps,
                "must equal kalman.horizon_steps (at most 32)",
            ));
        }
        if self.kalman.samples_per_step > MAX_SAMPLES {
            return Err(bad(
                "kalman.samples_per_step",
                &self.kalman.samples_per_step,
                "too many",
            ));
        }
        let m = &self.mpc;
        let max_sqp = crate::tgp::mpc::MAX_SQP_ITERATIONS;
        if !(1..=max_sqp).contains(&m.sqp_iterations) {
            return Err(bad(
                "mpc.sqp_iterations",
                &m.sqp_iterations,
                &format!("must be in 1..={max_sqp} (each is a QP solve in one task period)"),
            ));
        }
        if !m.max_action_m.iter().all(|v| pos(*v)) {
            return Err(bad("mpc.max_action_m", &m.max_action_m, "must be > 0"));
        }
        if !(0..3).all(|i| {
            m.workspace_min_m[i].is_finite()
                && m.workspace_max_m[i].is_finite()
                && m.workspace_min_m[i] < m.workspace_max_m[i]
        }) {
            return Err(bad(
                "mpc.workspace_min_m",
                &(m.workspace_min_m, m.workspace_max_m),
                "must be finite and below mpc.workspace_max_m",
            ));
        }
        if !(m.wait_attraction_scale.is_finite() && m.wait_attraction_scale >= 1.0) {
            return Err(bad(
                "mpc.wait_attraction_scale",
                &m.wait_attraction_scale,
                "must be >= 1 (1: off)",
            ));
        }
        if !(m.wait_attraction_radius_m.is_finite() && m.wait_attraction_radius_m > 0.0) {
            return Err(bad(
                "mpc.wait_attraction_radius_m",
                &m.wait_attraction_radius_m,
                "must be > 0",
            ));
        }
        // The MPC's own ranges (weights, trust region, ...): the daemon
        // would refuse them when it builds the MPC; the learner builds none.
        if let Err(crate::tgp::mpc::MpcError::Config { field, value }) =
            self.mpc_config().validate()
        {
            return Err(bad(
                &format!("mpc.{field}"),
                &value,
                "out of range (see config/task.toml)",
            ));
        }
        if self.obstacle_term.len() != self.tracker.classes.len() {
            return Err(bad(
                "obstacle_term",
                &self.obstacle_term.len(),
                "needs one entry per tracker class",
            ));
        }
        let t = &self.task;
        for (i, (term, class)) in self
            .obstacle_term
            .iter()
            .zip(&self.tracker.classes)
            .enumerate()
        {
            let key = |k: &str| format!("obstacle_term[{i}].{k}");
            if term.class != class.name {
                return Err(bad(
                    &key("class"),
                    &term.class,
                    &format!("must name tracker class {i}, {:?}", class.name),
                ));
            }
            if !pos(term.sigma_m) {
                return Err(bad(&key("sigma_m"), &term.sigma_m, "must be > 0"));
            }
            if !(term.sigma_z_m.is_finite() && term.sigma_z_m >= 0.0) {
                return Err(bad(
                    &key("sigma_z_m"),
                    &term.sigma_z_m,
                    "must be >= 0 (0: planar term)",
                ));
            }
            if !(term.top_m.is_finite() && term.top_m >= 0.0) {
                return Err(bad(&key("top_m"), &term.top_m, "must be >= 0"));
            }
            if term.top_m > 0.0 && term.sigma_z_m == 0.0 {
                return Err(bad(
                    &key("top_m"),
                    &term.top_m,
                    "needs sigma_z_m > 0 (a planar term has no height)",
                ));
            }
            if !(term.weight.is_finite() && term.weight >= 0.0) {
                return Err(bad(&key("weight"), &term.weight, "must be >= 0"));
            }
            let need = class.radius_m + t.flange_radius_m + t.min_clearance_margin_m;
            let have = clearance_m(term.sigma_m, term.weight, m.attraction_per_m2);
            if have.is_none_or(|c| c < need) {
                return Err(bad(
                    &key("weight"),
                    &term.weight,
                    &format!(
                        "the term's clearance {have:?} m is below radius + flange radius + margin = {need:.3} m"
                    ),
                ));
            }
            // Above a column the term fades with sigma_z: the same balance
            // against the attraction sets how high the path passes over its
            // top, and that must keep the flange sphere and the margin too.
            if term.top_m > 0.0 {
                let need_z = t.flange_radius_m + t.min_clearance_margin_m;
                let have_z = clearance_m(term.sigma_z_m, term.weight, m.attraction_per_m2);
                if have_z.is_none_or(|c| c < need_z) {
                    return Err(bad(
                        &key("sigma_z_m"),
                        &term.sigma_z_m,
                        &format!(
                            "the term's clearance above the top {have_z:?} m is below flange radius + margin = {need_z:.3} m"
                        ),
                    ));
                }
            }
        }
        for (k, v) in [
            ("task.cruise_speed_m_s", t.cruise_speed_m_s),
            ("task.min_segment_s", t.min_segment_s),
            ("task.flange_radius_m", t.flange_radius_m),
            ("task.start_tolerance_m", t.start_tolerance_m),
            ("task.arrival_tolerance_m", t.arrival_tolerance_m),
            ("task.wait_timeout_s", t.wait_timeout_s),
        ] {
            if !pos(v) {
                return Err(bad(k, &v, "must be finite and > 0"));
            }
        }
        if !(t.min_clearance_margin_m.is_finite() && t.min_clearance_margin_m >= 0.0) {
            return Err(bad(
                "task.min_clearance_margin_m",
                &t.min_clearance_margin_m,
                "must be >= 0",
            ));
        }
        if !(t.retime_below_separation_m.is_finite() && t.retime_below_separation_m <= 0.5) {
            return Err(bad(
                "task.retime_below_separation_m",
                &t.retime_below_separation_m,
                "must be finite and <= 0.5 (negative: never re-time)",
            ));
        }
        if !(t.max_retime_s.is_finite() && (0.0..=60.0).contains(&t.max_retime_s)) {
            return Err(bad(
                "task.max_retime_s",
                &t.max_retime_s,
                "must be in 0..=60",
            ));
        }
        if t.waypoints.len() < 2 || t.waypoints.len() > MAX_WAYPOINTS {
            return Err(bad(
                "task.waypoints",
                &t.waypoints.len(),
                "needs 2..=64 waypoints",
            ));
        }
        for (i, w) in t.waypoints.iter().enumerate() {
            let inside = (0..3).all(|a| {
                w.p_m[a].is_finite()
                    && w.p_m[a] > m.workspace_min_m[a]
                    && w.p_m[a] < m.workspace_max_m[a]
            });
            if !inside {
                return Err(bad(
                    &format!("task.waypoints[{i}].p_m"),
                    &w.p_m,
                    "must be inside the MPC workspace",
                ));
            }
            if !(w.dwell_s.is_finite() && (0.0..=10.0).contains(&w.dwell_s)) {
                return Err(bad(
                    &format!("task.waypoints[{i}].dwell_s"),
                    &w.dwell_s,
                    "must be in 0..=10",
                ));
            }
        }
        let (pts, _) = self.nominal();
        for (i, w) in pts.windows(2).enumerate() {
            let a = w[1] - w[0];
            if (0..3).any(|k| a[k].abs() > 0.9 * m.max_action_m[k]) {
                return Err(bad(
                    "task.cruise_speed_m_s",
                    &t.cruise_speed_m_s,
                    &format!(
                        "nominal step {i} ({:.4} m) exceeds 90 % of mpc.max_action_m",
                        a.amax()
                    ),
                ));
            }
        }
        if pts.len() > MpcConfig::default().max_nominal_len {
            return Err(bad(
                "task.waypoints",
                &pts.len(),
                "nominal trajectory too long",
            ));
        }
        Ok(())
    }
}
