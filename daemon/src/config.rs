//! Daemon configuration (TOML). The embedded default is
//! `config/daemon.toml`; a file given with `--config` replaces it whole, and
//! every value is checked with an error naming the file and the key.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The embedded default configuration.
pub const DEFAULT_TOML: &str = include_str!("../../config/daemon.toml");

/// A configuration that could not be read or is invalid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is over the size limit.
    #[error("config file {path} is {size} bytes; the limit is {limit} bytes")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// TOML syntax error or unknown / mistyped key.
    #[error("config {origin}: {message}")]
    Parse {
        /// File name or `<embedded>`.
        origin: String,
        /// The parser's message (it names line, column and key).
        message: String,
    },
    /// A safety parameter outside its documented range.
    #[error("config {origin}: `{key}` = {value} is outside {range}: {why}")]
    OutOfRange {
        /// File name or `<embedded>`.
        origin: String,
        /// Dotted key.
        key: &'static str,
        /// The value as written.
        value: String,
        /// The allowed range, with its unit.
        range: String,
        /// What the bound protects.
        why: &'static str,
    },
    /// A value outside its allowed range.
    #[error("config {origin}: `{key}` = {value}: {reason}")]
    Invalid {
        /// File name or `<embedded>`.
        origin: String,
        /// Dotted key.
        key: &'static str,
        /// The value as written.
        value: String,
        /// What is allowed.
        reason: &'static str,
    },
}

/// CPU indices `ik_loop.cpu_affinity` may name: below the kernel's
/// `CPU_SETSIZE` (glibc's 1024), the bound `sched_setaffinity` takes.
pub const MAX_CPU_INDEX: usize = 1024;

/// Hard-RT IK loop settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IkLoopSection {
    /// Loop rate, Hz (50..=1000).
    pub rate_hz: f64,
    /// SCHED_FIFO priority of the IK thread (1..=99).
    pub fifo_priority: i32,
    /// CPUs the IK thread is pinned to (empty: no pinning).
    pub cpu_affinity: Vec<usize>,
    /// `mlockall` the process.
    pub lock_memory: bool,
    /// Cycles without fresh joint state before the safe hold (>= 1).
    pub stale_cycles: u32,
    /// Position gain of the differential IK, 1/s.
    pub position_gain_1_s: f64,
    /// Orientation gain of the differential IK, 1/s.
    pub orientation_gain_1_s: f64,
    /// Null-space posture gain, 1/s.
    pub posture_gain_1_s: f64,
    /// Largest change of commanded joint velocity, rad/s^2 (keep it below
    /// the drive's acceleration limit so it can follow).
    pub joint_accel_limit_rad_s2: f64,
    /// Deceleration the position feedback plans for, m/s^2 (the feedback
    /// speed is capped at sqrt(2 a |error|)).
    pub position_brake_accel_m_s2: f64,
    /// Deceleration the orientation feedback plans for, rad/s^2.
    pub orientation_brake_accel_rad_s2: f64,
}

/// Soft-RT task loop settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskLoopSection {
    /// Loop rate, Hz (10..=200).
    pub rate_hz: f64,
    /// SCHED_FIFO priority (below the IK thread), 0 for none.
    pub fifo_priority: i32,
    /// Peak flange speed of generated motions, m/s.
    pub max_speed_m_s: f64,
    /// Peak flange angular speed, rad/s.
    pub max_angular_speed_rad_s: f64,
    /// Arrival tolerance on position, m.
    pub arrival_position_tolerance_m: f64,
    /// Arrival tolerance on orientation, rad.
    pub arrival_orientation_tolerance_rad: f64,
    /// Arrival tolerance on each joint for joint-space moves, rad.
    pub arrival_joint_tolerance_rad: f64,
    /// How long after the planned end a motion may take to arrive, s.
    pub arrival_timeout_s: f64,
    /// Oldest camera frame a task may plan on, s: older (frames stopped,
    /// arriving too late) is a protective stop. At most
    /// [`PERCEPTION_MAX_AGE_LIMIT_S`].
    pub perception_max_age_s: f64,
}

/// The largest `task_loop.perception_max_age_s` accepted, s. The
/// constant-velocity Kalman filter coasts between frames; an unmodelled
/// acceleration `a` makes its prediction `a t^2 / 2` wrong after `t`. At
/// twice the filter's process noise (2 x 2.0 m/s^2, config/task.toml) that
/// error reaches the spread the MPC already plans with at the end of its
/// horizon (sigma_b + sigma_a x 15 steps = 0.035 m) after
/// sqrt(0.035 / 2) = 0.13 s. Older knowledge is not planned on.
pub const PERCEPTION_MAX_AGE_LIMIT_S: f64 = 0.13;

/// Safety settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    /// Lower corner of the Cartesian workspace box, base frame, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the Cartesian workspace box, base frame, m.
    #[serde(deserialize_with = "crate::exact::array")]
    pub workspace_max_m: [f64; 3],
    /// Margin inside the joint limits for joint targets, rad.
    pub joint_limit_margin_rad: f64,
    /// Largest setpoint linear speed the IK loop accepts, m/s.
    pub setpoint_max_speed_m_s: f64,
    /// Largest setpoint angular speed the IK loop accepts, rad/s.
    pub setpoint_max_angular_speed_rad_s: f64,
    /// Command minus measurement beyond which the servo counts as not
    /// following (fault hold), rad.
    pub following_error_limit_rad: f64,
}

/// Whole daemon configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Built-in robot name (`panda`, `ur5`) or a URDF path.
    pub robot: String,
    /// Status publish rate, Hz.
    pub status_rate_hz: f64,
    /// IK loop.
    pub ik_loop: IkLoopSection,
    /// Task loop.
    pub task_loop: TaskLoopSection,
    /// Safety.
    pub safety: SafetySection,
    /// Speed and separation monitoring.
    pub ssm: SsmSection,
    /// Relaxations for simulation and tests (absent: none).
    #[serde(default)]
    pub simulation: SimulationSection,
}

/// `[simulation]`: safety checks a simulation or a test may relax. Without
/// `relaxed = true` a config that relaxes one is refused; with it, the
/// daemon logs each relaxation at start and raises
/// `safety_flags::SIMULATION_RELAXED` in every status.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSection {
    /// Allow `ik_loop.stale_cycles` up to [`RELAXED_STALE_S`] and
    /// `ssm.enabled = false`.
    pub relaxed: bool,
}

/// Longest joint-state staleness (`ik_loop.stale_cycles / rate_hz`)
/// accepted, s: 5 cycles at 250 Hz. A drive that has not reported for
/// longer is not being watched.
pub const SAFE_STALE_S: f64 = 0.02;

/// With `[simulation] relaxed = true`: the longest staleness accepted, s
/// (a shared VM stalls for tens of ms; the rt tests use 50 cycles).
pub const RELAXED_STALE_S: f64 = 1.0;

/// Every coordinate of the workspace box is within this of the base, m
/// (the arms here reach under 1 m; a box of +-1e300 m checks nothing).
pub const WORKSPACE_LIMIT_M: f64 = 2.0;

/// `[ssm]`: speed and separation monitoring (ISO/TS 15066 5.5.4) in the IK
/// loop; see [`crate::safety::ssm`] for the terms.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SsmSection {
    /// Monitor on.
    pub enabled: bool,
    /// Obstacle speed while a track's speed is not measured, m/s (ISO 13855).
    pub human_speed_bound_m_s: f64,
    /// A track's speed counts as measured below this velocity sigma, m/s.
    pub measured_velocity_sigma_max_m_s: f64,
    /// Standard deviations added to measured speeds and positions.
    pub sigma_factor: f64,
    /// Intrusion distance C, m.
    pub intrusion_distance_m: f64,
    /// Fixed part of the sensing uncertainty Z_d, m.
    pub sensing_uncertainty_m: f64,
    /// Robot position uncertainty Z_r, m.
    pub robot_uncertainty_m: f64,
    /// Radius of the monitored sphere around the flange, m.
    pub robot_radius_m: f64,
    /// Radius of the spheres strung along the links, m
    /// ([`crate::robot::body`]).
    pub link_radius_m: f64,
    /// Drive latency (command to motion), s.
    pub drive_latency_s: f64,
    /// Separation beyond S_p(0) that ends a separation stop, m.
    pub resume_margin_m: f64,
    /// Tracks older than this stop the arm, s.
    pub tracks_max_age_s: f64,
    /// Radius around the flange's vertical in which the arm hides an
    /// obstacle from the top-down camera, m.
    pub occlusion_radius_m: f64,
}

/// What the monitor adds to C + Z_d + Z_r for a static, tracked obstacle:
/// 2 sigma of its position (3.3 to 4.4 mm in the Kalman filter's steady
/// state at 5 mm measurement noise) and its speed bound |v| + 2 sigma_v
/// (~0.2 m/s from sigma_v ~0.07 m/s) times the reaction time (~45 ms), m.
pub const STATIC_TRACK_ALLOWANCE_M: f64 = 0.02;

impl SsmSection {
    /// The clearance beyond the flange sphere and the obstacle that the
    /// planner keeps from a static obstacle so that the monitor neither
    /// stops the arm beside it nor keeps it stopped there after a stop:
    /// S_p at standstill (C + Z_d + Z_r + [`STATIC_TRACK_ALLOWANCE_M`]) +
    /// the resume margin, m; 0 with the monitor off.
    pub fn standstill_clearance_m(&self) -> f64 {
        if !self.enabled {
            return 0.0;
        }
        self.intrusion_distance_m
            + self.sensing_uncertainty_m
            + self.robot_uncertainty_m
            + STATIC_TRACK_ALLOWANCE_M
            + self.resume_margin_m
    }

    /// The monitor's configuration for an IK loop at `ik_period_s`
    /// stopping at `joint_accel_limit_rad_s2`.
    pub fn monitor_config(
        &self,
        ik_period_s: f64,
        joint_accel_limit_rad_s2: f64,
    ) -> crate::safety::ssm::SsmConfig {
        crate::safety::ssm::SsmConfig {
            section: *self,
            ik_period_s,
            joint_accel_limit_rad_s2,
        }
    }
}

const MAX_CONFIG_BYTES: u64 = 1 << 20;

impl DaemonConfig {
    /// The embedded default.
    pub fn embedded() -> Self {
        // The embedded file is tested below; failing here is a build defect.
        Self::from_toml(DEFAULT_TOML, "<embedded>").expect("embedded config/daemon.toml is valid")
    }

    /// Reads and checks a file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let meta = std::fs::metadata(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        if meta.len() > MAX_CONFIG_BYTES {
            return Err(ConfigError::TooLarge {
                path: path.to_owned(),
                size: meta.len(),
                limit: MAX_CONFIG_BYTES,
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and checks TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let c: DaemonConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        c.check(origin)?;
        Ok(c)
    }

    /// The relaxations of `[simulation]` in force (for the log), empty
    /// without `relaxed = true`.
    pub fn relaxations(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.simulation.relaxed {
            return out;
        }
        let stale_s = f64::from(self.ik_loop.stale_cycles) / self.ik_loop.rate_hz;
        if stale_s > SAFE_STALE_S {
            out.push(format!(
                "ik_loop.stale_cycles = {} ({:.0} ms, beyond the {:.0} ms of a watched drive)",
                self.ik_loop.stale_cycles,
                stale_s * 1e3,
                SAFE_STALE_S * 1e3
            ));
        }
        if !self.ssm.enabled {
            out.push("ssm.enabled = false (no speed and separation monitoring)".to_owned());
        }
        out
    }

    /// Checks every value (as [`from_toml`](Self::from_toml) does); call
    /// it again after overriding a field (e.g. the IK rate).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] or [`ConfigError::OutOfRange`], naming
    /// `origin` and the key.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        self.check(origin)
    }

    fn check(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: &'static str, value: String, reason: &'static str| ConfigError::Invalid {
            origin: origin.to_owned(),
            key,
            value,
            reason,
        };
        // A safety bound: `lo < v <= hi` (`lo_open`) or `lo <= v <= hi`.
        let bound = |key: &'static str,
                     v: f64,
                     (lo, lo_open): (f64, bool),
                     hi: f64,
                     unit: &str,
                     why: &'static str| {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange {
                    origin: origin.to_owned(),
                    key,
                    value: format!("{v:?}"),
                    range: format!("{}{lo}, {hi}] {unit}", if lo_open { "(" } else { "[" }),
                    why,
                })
            }
        };
        let k = &self.ik_loop;
        if !(50.0..=1000.0).contains(&k.rate_hz) {
            return Err(bad(
                "ik_loop.rate_hz",
                k.rate_hz.to_string(),
                "must be 50..=1000",
            ));
        }
        if !(1..=99).contains(&k.fifo_priority) {
            return Err(bad(
                "ik_loop.fifo_priority",
                k.fifo_priority.to_string(),
                "must be 1..=99",
            ));
        }
        // Checked here, not only when pinning: `--no-rt` drops the pinning,
        // and a file that names a CPU no kernel has must not pass then.
        if let Some(cpu) = k.cpu_affinity.iter().find(|&&c| c >= MAX_CPU_INDEX) {
            return Err(bad(
                "ik_loop.cpu_affinity",
                format!("{cpu} in {:?}", k.cpu_affinity),
                "each CPU index must be below 1024 (CPU_SETSIZE)",
            ));
        }
        if k.stale_cycles == 0 {
            return Err(bad("ik_loop.stale_cycles", "0".into(), "must be >= 1"));
        }
        let stale_s = f64::from(k.stale_cycles) / k.rate_hz;
        let max_stale_s = if self.simulation.relaxed {
            RELAXED_STALE_S
        } else {
            SAFE_STALE_S
        };
        if stale_s > max_stale_s {
            return Err(ConfigError::OutOfRange {
                origin: origin.to_owned(),
                key: "ik_loop.stale_cycles",
                value: k.stale_cycles.to_string(),
                range: format!(
                    "1 ..= {} cycles at {} Hz ({:.0} ms{})",
                    (max_stale_s * k.rate_hz).floor(),
                    k.rate_hz,
                    max_stale_s * 1e3,
                    if self.simulation.relaxed {
                        ", [simulation] relaxed"
                    } else {
                        "; up to 1 s with [simulation] relaxed = true"
                    }
                ),
                why: "the joint-state watchdog: a drive silent for longer is not watched",
            });
        }
        if !self.ssm.enabled && !self.simulation.relaxed {
            return Err(bad(
                "ssm.enabled",
                "false".into(),
                "switches speed and separation monitoring off: only with [simulation] relaxed = true",
            ));
        }
        bound(
            "ik_loop.joint_accel_limit_rad_s2",
            k.joint_accel_limit_rad_s2,
            (0.0, true),
            50.0,
            "rad/s^2",
            "every stop decelerates at it: a higher one is not a controlled stop",
        )?;
        bound(
            "ik_loop.position_brake_accel_m_s2",
            k.position_brake_accel_m_s2,
            (0.0, true),
            10.0,
            "m/s^2",
            "the feedback's planned deceleration",
        )?;
        bound(
            "ik_loop.orientation_brake_accel_rad_s2",
            k.orientation_brake_accel_rad_s2,
            (0.0, true),
            50.0,
            "rad/s^2",
            "the feedback's planned deceleration",
        )?;
        for (key, v) in [
            ("ik_loop.position_gain_1_s", k.position_gain_1_s),
            ("ik_loop.orientation_gain_1_s", k.orientation_gain_1_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v * (1.0 / k.rate_hz) <= 1.0) {
                return Err(bad(key, v.to_string(), "must be > 0 and gain/rate_hz <= 1"));
            }
        }
        if !(k.posture_gain_1_s.is_finite() && k.posture_gain_1_s >= 0.0) {
            return Err(bad(
                "ik_loop.posture_gain_1_s",
                k.posture_gain_1_s.to_string(),
                "must be >= 0",
            ));
        }
        let t = &self.task_loop;
        if !(10.0..=200.0).contains(&t.rate_hz) || t.rate_hz > k.rate_hz {
            return Err(bad(
                "task_loop.rate_hz",
                t.rate_hz.to_string(),
                "must be 10..=200 and not above ik_loop.rate_hz",
            ));
        }
        if !(0..=99).contains(&t.fifo_priority) || (t.fifo_priority >= k.fifo_priority) {
            return Err(bad(
                "task_loop.fifo_priority",
                t.fifo_priority.to_string(),
                "must be 0..=99 and below ik_loop.fifo_priority",
            ));
        }
        bound(
            "task_loop.max_speed_m_s",
            t.max_speed_m_s,
            (0.0, true),
            2.0,
            "m/s",
            "the flange speed of generated motions",
        )?;
        bound(
            "task_loop.max_angular_speed_rad_s",
            t.max_angular_speed_rad_s,
            (0.0, true),
            std::f64::consts::TAU,
            "rad/s",
            "the flange angular speed of generated motions",
        )?;
        bound(
            "task_loop.arrival_timeout_s",
            t.arrival_timeout_s,
            (0.0, true),
            60.0,
            "s",
            "how long a motion may miss its goal before it fails",
        )?;
        for (key, v) in [
            (
                "task_loop.arrival_position_tolerance_m",
                t.arrival_position_tolerance_m,
            ),
            (
                "task_loop.arrival_orientation_tolerance_rad",
                t.arrival_orientation_tolerance_rad,
            ),
            (
                "task_loop.arrival_joint_tolerance_rad",
                t.arrival_joint_tolerance_rad,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, v.to_string(), "must be a positive number"));
            }
        }
        // A frame period (30 Hz) plus a task period must fit, or every
        // task would stop at once.
        if !(t.perception_max_age_s.is_finite()
            && (0.05..=PERCEPTION_MAX_AGE_LIMIT_S).contains(&t.perception_max_age_s))
        {
            return Err(bad(
                "task_loop.perception_max_age_s",
                t.perception_max_age_s.to_string(),
                "must be 0.05 ..= 0.13 s (see PERCEPTION_MAX_AGE_LIMIT_S: older obstacle knowledge is not planned on)",
            ));
        }
        let m = &self.ssm;
        for (key, v, lo, hi) in [
            (
                "ssm.human_speed_bound_m_s",
                m.human_speed_bound_m_s,
                0.1,
                5.0,
            ),
            (
                "ssm.measured_velocity_sigma_max_m_s",
                m.measured_velocity_sigma_max_m_s,
                0.0,
                2.0,
            ),
            ("ssm.sigma_factor", m.sigma_factor, 0.0, 6.0),
            ("ssm.intrusion_distance_m", m.intrusion_distance_m, 0.0, 1.0),
            (
                "ssm.sensing_uncertainty_m",
                m.sensing_uncertainty_m,
                0.0,
                0.5,
            ),
            ("ssm.robot_uncertainty_m", m.robot_uncertainty_m, 0.0, 0.5),
            ("ssm.robot_radius_m", m.robot_radius_m, 0.0, 0.5),
            ("ssm.link_radius_m", m.link_radius_m, 0.03, 0.5),
            ("ssm.drive_latency_s", m.drive_latency_s, 0.0, 0.1),
            ("ssm.resume_margin_m", m.resume_margin_m, 0.0, 0.5),
            ("ssm.tracks_max_age_s", m.tracks_max_age_s, 0.02, 1.0),
            ("ssm.occlusion_radius_m", m.occlusion_radius_m, 0.0, 1.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(ConfigError::Invalid {
                    origin: origin.to_owned(),
                    key,
                    value: v.to_string(),
                    reason: "out of range (see config/daemon.toml for each key's range)",
                });
            }
        }
        let s = &self.safety;
        for axis in 0..3 {
            for (key, v) in [
                ("safety.workspace_min_m", s.workspace_min_m[axis]),
                ("safety.workspace_max_m", s.workspace_max_m[axis]),
            ] {
                bound(
                    key,
                    v,
                    (-WORKSPACE_LIMIT_M, false),
                    WORKSPACE_LIMIT_M,
                    "m on every axis",
                    "the box every setpoint and IK target must lie in",
                )?;
            }
            if s.workspace_min_m[axis] >= s.workspace_max_m[axis] {
                return Err(bad(
                    "safety.workspace_min_m",
                    format!("{:?} .. {:?}", s.workspace_min_m, s.workspace_max_m),
                    "each min must be below its max",
                ));
            }
        }
        if !(s.joint_limit_margin_rad.is_finite() && (0.0..0.2).contains(&s.joint_limit_margin_rad))
        {
            return Err(bad(
                "safety.joint_limit_margin_rad",
                s.joint_limit_margin_rad.to_string(),
                "must be 0 <= margin < 0.2",
            ));
        }
        bound(
            "safety.setpoint_max_speed_m_s",
            s.setpoint_max_speed_m_s,
            (0.0, true),
            2.0,
            "m/s",
            "setpoints faster than this are refused",
        )?;
        bound(
            "safety.setpoint_max_angular_speed_rad_s",
            s.setpoint_max_angular_speed_rad_s,
            (0.0, true),
            2.0 * std::f64::consts::TAU,
            "rad/s",
            "setpoints turning faster than this are refused",
        )?;
        bound(
            "safety.following_error_limit_rad",
            s.following_error_limit_rad,
            (0.0, true),
            0.5,
            "rad",
            "a servo this far from its command is a fault hold",
        )?;
        if s.setpoint_max_speed_m_s < t.max_speed_m_s {
            return Err(bad(
                "safety.setpoint_max_speed_m_s",
                s.setpoint_max_speed_m_s.to_string(),
                "must be at least task_loop.max_speed_m_s",
            ));
        }
        if !(self.status_rate_hz.is_finite() && (1.0..=100.0).contains(&self.status_rate_hz)) {
            return Err(bad(
                "status_rate_hz",
                self.status_rate_hz.to_string(),
                "must be 1..=100",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_default_is_valid() {
        let c = DaemonConfig::embedded();
        assert_eq!(c.robot, "panda");
        assert_eq!(c.ik_loop.rate_hz, 250.0);
        assert_eq!(c.task_loop.rate_hz, 50.0);
    }

    #[test]
    fn unknown_keys_are_refused_with_their_name() {
        let text = DEFAULT_TOML.replace("[ik_loop]", "[ik_loop]\nrate_hzz = 3");
        let e = DaemonConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("rate_hzz"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        let text = DEFAULT_TOML.replace("rate_hz = 250", "rate_hz = 5000");
        let e = DaemonConfig::from_toml(&text, "y.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ik_loop.rate_hz") && e.contains("5000"), "{e}");
        let text = DEFAULT_TOML.replace("fifo_priority = 40", "fifo_priority = 90");
        let e = DaemonConfig::from_toml(&text, "y.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("task_loop.fifo_priority"), "{e}");
        let text = DEFAULT_TOML.replace(
            "position_brake_accel_m_s2 = 1.0",
            "position_brake_accel_m_s2 = -1.0",
        );
        let e = DaemonConfig::from_toml(&text, "y.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ik_loop.position_brake_accel_m_s2") && e.contains("-1"),
            "{e}"
        );
    }

    fn refused(text: &str) -> String {
        DaemonConfig::from_toml(text, "z.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_safety_parameter_outside_its_range_is_refused_with_file_key_and_range() {
        for (from, to, key) in [
            (
                "stale_cycles = 3",
                "stale_cycles = 4294967295",
                "ik_loop.stale_cycles",
            ),
            (
                "stale_cycles = 3",
                "stale_cycles = 6",
                "ik_loop.stale_cycles",
            ),
            (
                "following_error_limit_rad = 0.25",
                "following_error_limit_rad = 1e300",
                "safety.following_error_limit_rad",
            ),
            (
                "workspace_max_m = [0.9, 0.9, 1.2]",
                "workspace_max_m = [1e300, 0.9, 1.2]",
                "safety.workspace_max_m",
            ),
            (
                "workspace_min_m = [-0.9, -0.9, 0.02]",
                "workspace_min_m = [-0.9, -1e300, 0.02]",
                "safety.workspace_min_m",
            ),
            (
                "joint_accel_limit_rad_s2 = 8.0",
                "joint_accel_limit_rad_s2 = 1e9",
                "ik_loop.joint_accel_limit_rad_s2",
            ),
            (
                "setpoint_max_speed_m_s = 1.0",
                "setpoint_max_speed_m_s = 100.0",
                "safety.setpoint_max_speed_m_s",
            ),
            (
                "max_speed_m_s = 0.25",
                "max_speed_m_s = nan",
                "task_loop.max_speed_m_s",
            ),
        ] {
            assert!(DEFAULT_TOML.contains(from), "{from}");
            let e = refused(&DEFAULT_TOML.replacen(from, to, 1));
            assert!(
                e.contains("z.toml") && e.contains(key) && e.contains("is outside"),
                "{to}: {e}"
            );
        }
    }

    #[test]
    fn a_cpu_no_kernel_has_is_refused_with_the_key_even_where_pinning_is_dropped() {
        // Mutation round 6: 2^63 passed, because `--no-rt` clears the
        // pinning before the only check (at sched_setaffinity).
        let line = DEFAULT_TOML
            .lines()
            .find(|l| l.starts_with("cpu_affinity"))
            .expect("the default names cpu_affinity");
        for to in [
            "cpu_affinity = [9223372036854775808]",
            "cpu_affinity = [0, 1024]",
        ] {
            let e = refused(&DEFAULT_TOML.replacen(line, to, 1));
            assert!(
                e.contains("z.toml") && e.contains("ik_loop.cpu_affinity") && e.contains("1024"),
                "{to}: {e}"
            );
        }
        let ok = DEFAULT_TOML.replacen(line, "cpu_affinity = [1023]", 1);
        assert!(DaemonConfig::from_toml(&ok, "z.toml").is_ok());
    }

    #[test]
    fn a_workspace_corner_with_a_fourth_number_is_refused_not_cut_to_three() {
        // toml 0.9 alone takes the first three numbers (crate::exact).
        let e = refused(&DEFAULT_TOML.replacen(
            "workspace_max_m = [0.9, 0.9, 1.2]",
            "workspace_max_m = [0.9, 0.9, 1.2, 1.0]",
            1,
        ));
        assert!(
            e.contains("z.toml") && e.contains("workspace_max_m") && e.contains("invalid length 4"),
            "{e}"
        );
    }

    #[test]
    fn relaxing_a_safety_check_needs_the_simulation_opt_in_which_is_then_listed() {
        let stale = DEFAULT_TOML.replace("stale_cycles = 3", "stale_cycles = 50");
        let e = refused(&stale);
        assert!(e.contains("[simulation] relaxed = true"), "{e}");
        let off = DEFAULT_TOML.replace("enabled = true", "enabled = false");
        let e = refused(&off);
        assert!(
            e.contains("ssm.enabled") && e.contains("[simulation]"),
            "{e}"
        );
        let both = stale
            .replace("enabled = true", "enabled = false")
            .replace("relaxed = false", "relaxed = true");
        let c = DaemonConfig::from_toml(&both, "sim.toml").unwrap();
        let r = c.relaxations();
        assert_eq!(r.len(), 2, "{r:?}");
        assert!(
            r[0].contains("200 ms") && r[1].contains("ssm.enabled"),
            "{r:?}"
        );
        // Even relaxed, the watchdog stays on: 1 s at most.
        let e = refused(&both.replace("stale_cycles = 50", "stale_cycles = 251"));
        assert!(
            e.contains("ik_loop.stale_cycles") && e.contains("1000 ms"),
            "{e}"
        );
        // The default relaxes nothing, and the section may be left out.
        assert!(DaemonConfig::embedded().relaxations().is_empty());
        let i = DEFAULT_TOML.find("\n[simulation]\n").unwrap();
        DaemonConfig::from_toml(&DEFAULT_TOML[..i], "x").unwrap();
    }

    #[test]
    fn an_override_is_checked_as_the_file_is() {
        let mut c = DaemonConfig::embedded();
        // 3 cycles are 12 ms at 250 Hz, 60 ms at 50 Hz.
        c.ik_loop.rate_hz = 50.0;
        let e = c.validate("cli").unwrap_err().to_string();
        assert!(e.contains("ik_loop.stale_cycles"), "{e}");
    }

    #[test]
    fn missing_file_is_a_clear_error() {
        let e = DaemonConfig::from_file(Path::new("/nonexistent/daemon.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/daemon.toml"), "{e}");
    }
}
