//! The simulated grasp task (paper 000, section VI; paper 001, 6.2), from
//! the learner's side: a primitive's trial in the scene of
//! [`apprentice_sim_world::grasp`] (the one reward model of both modes:
//! the headless mode evaluates the generated poses, the full system the
//! measured flange), and the outcome class that says which GP it trains.
//!
//! A primitive faster than the daemon accepts (its setpoint limits) is
//! slowed down uniformly before it is sent ([`time_stretch`]): the same
//! poses, so the same reward in both modes.

pub use apprentice_sim_world::grasp::{GraspResult, GraspScene};

use super::mixture::Outcome;
use super::primitive::{Generation, Pose, Primitive};

/// Why a trial ended as it did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrialResult {
    /// The scene's verdict.
    Scene(GraspResult),
    /// The primitive could not be executed (invalid parameters, no
    /// arrival, or the daemon refused its path): treated as a workspace
    /// failure by the reward.
    Invalid,
}

impl TrialResult {
    /// Lower-case name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Scene(r) => r.name(),
            Self::Invalid => "invalid",
        }
    }
}

/// A trial's reward and outcome class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// Eq. 10.
    pub reward: f64,
    /// Which GP it trains.
    pub outcome: Outcome,
    /// What happened.
    pub result: TrialResult,
}

impl Trial {
    /// The trial of a scene verdict (`None`: nothing executed, invalid).
    pub fn from_result(result: Option<GraspResult>) -> Self {
        match result {
            Some(r) => Self {
                reward: r.reward(),
                outcome: if matches!(r, GraspResult::Grasped { .. }) {
                    Outcome::Success
                } else {
                    Outcome::Failure
                },
                result: TrialResult::Scene(r),
            },
            None => Self::invalid(),
        }
    }

    /// A primitive that could not be executed.
    pub fn invalid() -> Self {
        Self {
            reward: -1.0,
            outcome: Outcome::Failure,
            result: TrialResult::Invalid,
        }
    }
}

/// The fastest flange motion the daemon accepts in a path: its embedded
/// configuration's setpoint limits (m/s, rad/s).
pub fn daemon_path_limits() -> (f64, f64) {
    static LIMITS: std::sync::OnceLock<(f64, f64)> = std::sync::OnceLock::new();
    *LIMITS.get_or_init(|| {
        let s = apprentice_daemon::config::DaemonConfig::embedded().safety;
        (s.setpoint_max_speed_m_s, s.setpoint_max_angular_speed_rad_s)
    })
}

/// The uniform time stretch (>= 1) that keeps poses sampled every `dt_s`
/// within `limits` (m/s, rad/s) between neighbours, with 2 % to spare when
/// it stretches at all. A faster primitive is the same path played slower
/// (its reward does not depend on the timing).
pub fn time_stretch(poses: &[Pose], dt_s: f64, limits: (f64, f64)) -> f64 {
    let worst = poses
        .windows(2)
        .map(|w| {
            let v = (w[1].p_m - w[0].p_m).norm() / (dt_s * limits.0);
            let turn = w[1].orientation.angle_to(&w[0].orientation) / (dt_s * limits.1);
            v.max(turn)
        })
        .fold(0.0, f64::max);
    if worst > 1.0 { worst * 1.02 } else { 1.0 }
}

/// Evaluates generated poses (the commanded hand positions).
pub fn evaluate_poses(scene: &GraspScene, poses: &[Pose]) -> Trial {
    Trial::from_result(scene.evaluate_positions(poses.iter().map(|p| p.p_m)))
}

/// Generates and evaluates a primitive (headless).
pub fn evaluate(scene: &GraspScene, prim: &Primitive, g: &Generation) -> Trial {
    match prim.generate(g) {
        Ok(poses) => evaluate_poses(scene, &poses),
        Err(_) => Trial::invalid(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn pose(t_s: f64, x_m: f64, yaw_rad: f64) -> Pose {
        Pose {
            t_s,
            p_m: Vector3::new(x_m, 0.0, 0.3),
            orientation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
            opening: 1.0,
            speed_m_s: 0.0,
        }
    }

    #[test]
    fn a_path_faster_than_the_daemon_accepts_is_slowed_to_its_limits() {
        let limits = daemon_path_limits();
        // The embedded config/daemon.toml: 1 m/s, 3 rad/s.
        assert_eq!(limits, (1.0, 3.0));
        let slow = [
            pose(0.0, 0.4, 0.0),
            pose(0.01, 0.405, 0.02),
            pose(0.02, 0.41, 0.04),
        ];
        assert_eq!(time_stretch(&slow, 0.01, limits), 1.0);
        // 1.5 cm in 10 ms: 1.5 m/s, stretched to 0.98 m/s.
        let fast = [
            pose(0.0, 0.4, 0.0),
            pose(0.01, 0.405, 0.0),
            pose(0.02, 0.42, 0.0),
        ];
        assert!((time_stretch(&fast, 0.01, limits) - 1.5 * 1.02).abs() < 1e-12);
        // 0.045 rad in 10 ms: 4.5 rad/s.
        let turning = [pose(0.0, 0.4, 0.0), pose(0.01, 0.4, 0.045)];
        assert!((time_stretch(&turning, 0.01, limits) - 1.5 * 1.02).abs() < 1e-9);
    }
}
