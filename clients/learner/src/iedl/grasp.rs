//! The simulated grasp task (paper 000, section VI; paper 001, 6.2):
//! an object on a table, a primitive executed by the robot's hand, and the
//! reward of eq. 10.
//!
//! # Model (headless; the full system runs the same evaluation on the bus)
//!
//! - The robot's grasp centre is the commanded hand position plus a fixed
//!   `hand_offset_m` (the kinematic difference between the teacher's hand
//!   and the robot's that reinforcement learning has to compensate; paper
//!   001, 6.4: "in simulation ... we add an artificial x-offset of 15 cm").
//! - Workspace failure: a pose outside `workspace_min_m`..`workspace_max_m`.
//! - Collision: the hand below `table_clearance_m` above the table. (A
//!   hand that meets the object on its way pushes it: the displacement at
//!   the end stands for that, as in the papers, where a grasp 8 cm off
//!   still scores 0.92.)
//! - At the end the hand closes: an object within `capture_radius_m` of the
//!   grasp centre (horizontally) is drawn to it and grasped, displaced by
//!   that distance `Delta`; farther away it is missed.
//! - Reward (eq. 10): -1 collision or workspace failure, 0 missed,
//!   `1 - Delta` otherwise.
//!
//! The capture radius (10 cm) is what makes the papers' numbers
//! consistent: their imitation with the artificial offset already grasps
//! with reward 0.92, an 8 cm displacement.

use nalgebra::Vector3;

use super::mixture::Outcome;
use super::primitive::{Generation, Pose, Primitive, PrimitiveError};

/// The scene and the hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspScene {
    /// Object position on the table (x, y), base frame, m.
    pub object_m: [f64; 2],
    /// Object radius, m.
    pub object_radius_m: f64,
    /// Object height, m.
    pub object_height_m: f64,
    /// Table height, m.
    pub table_z_m: f64,
    /// Grasp centre minus commanded hand position, m.
    pub hand_offset_m: Vector3<f64>,
    /// Lowest allowed hand height above the table, m.
    pub table_clearance_m: f64,
    /// Objects nearer than this to the grasp centre are grasped, m.
    pub capture_radius_m: f64,
    /// Workspace box, m.
    pub workspace_min_m: Vector3<f64>,
    /// Workspace box, m.
    pub workspace_max_m: Vector3<f64>,
}

impl Default for GraspScene {
    fn default() -> Self {
        Self {
            object_m: [0.5, 0.0],
            object_radius_m: 0.03,
            object_height_m: 0.1,
            table_z_m: 0.0,
            hand_offset_m: Vector3::new(-0.07, 0.0, 0.0),
            table_clearance_m: 0.01,
            capture_radius_m: 0.12,
            workspace_min_m: Vector3::new(0.05, -0.7, 0.0),
            workspace_max_m: Vector3::new(0.9, 0.7, 0.9),
        }
    }
}

/// Why a trial ended as it did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrialResult {
    /// Grasped, displaced by `displacement_m`.
    Grasped {
        /// Delta, m.
        displacement_m: f64,
    },
    /// Closed the hand beside the object.
    Missed {
        /// Distance from grasp centre to the object, m.
        distance_m: f64,
    },
    /// Touched the table or swept through the object.
    Collision {
        /// Index of the pose.
        pose: usize,
    },
    /// Left the workspace.
    WorkspaceFailure {
        /// Index of the pose.
        pose: usize,
    },
    /// The primitive could not be executed (invalid parameters, no
    /// arrival): treated as a workspace failure by the reward.
    Invalid,
}

impl TrialResult {
    /// Lower-case name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Grasped { .. } => "grasped",
            Self::Missed { .. } => "missed",
            Self::Collision { .. } => "collision",
            Self::WorkspaceFailure { .. } => "workspace",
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

impl GraspScene {
    /// Evaluates generated poses.
    pub fn evaluate_poses(&self, poses: &[Pose]) -> Trial {
        let obj = Vector3::new(self.object_m[0], self.object_m[1], self.table_z_m);
        let end = poses.last().map_or(obj, |p| p.p_m);
        for (i, p) in poses.iter().enumerate() {
            let q = p.p_m + self.hand_offset_m;
            if (0..3).any(|a| q[a] < self.workspace_min_m[a] || q[a] > self.workspace_max_m[a]) {
                return fail(TrialResult::WorkspaceFailure { pose: i });
            }
            if q.z < self.table_z_m + self.table_clearance_m {
                return fail(TrialResult::Collision { pose: i });
            }
        }
        let g = end + self.hand_offset_m;
        let e = ((g.x - obj.x).powi(2) + (g.y - obj.y).powi(2)).sqrt();
        if e <= self.capture_radius_m {
            Trial {
                reward: 1.0 - e,
                outcome: Outcome::Success,
                result: TrialResult::Grasped { displacement_m: e },
            }
        } else {
            Trial {
                reward: 0.0,
                outcome: Outcome::Failure,
                result: TrialResult::Missed { distance_m: e },
            }
        }
    }

    /// Generates and evaluates a primitive.
    pub fn evaluate(&self, prim: &Primitive, g: &Generation) -> Trial {
        match prim.generate(g) {
            Ok(poses) => self.evaluate_poses(&poses),
            Err(PrimitiveError::BadParameter { .. } | PrimitiveError::NoArrival { .. }) => {
                fail(TrialResult::Invalid)
            }
            Err(PrimitiveError::BadConfig(_)) => fail(TrialResult::Invalid),
        }
    }
}

fn fail(result: TrialResult) -> Trial {
    Trial {
        reward: -1.0,
        outcome: Outcome::Failure,
        result,
    }
}
