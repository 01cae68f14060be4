//! The simulated grasp task (paper 000, section VI; paper 001, 6.2), from
//! the learner's side: a primitive's trial in the scene of
//! [`apprentice_sim_world::grasp`] (the one reward model of both modes:
//! the headless mode evaluates the generated poses, the full system the
//! measured flange), and the outcome class that says which GP it trains.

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
