//! What the bus world and the arm world share: a trial as both modes saw
//! it ([`BusTrial`]), the daemon requests a primitive runs as, and which
//! stops say nothing about the primitive.
//!
//! Pure: no IPC, no OS.

use serde::Serialize;
use shm_schemas::{
    CartesianTarget, CommandKind, CommandRequest, MAX_PATH_POSES, PathPose, PosePath, target_flags,
};

use crate::iedl::grasp::GraspScene;
use crate::iedl::primitive::{Generation, Pose, Primitive};

/// Peak speed of the move back to a primitive's start, m/s (the daemon's
/// setpoint limit is 1 m/s).
pub const APPROACH_SPEED_M_S: f64 = 0.5;

/// One trial as both modes saw it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusTrial {
    /// 0-based, in execution order.
    pub index: usize,
    /// The object, m.
    pub object_m: [f64; 2],
    /// The offsets executed, m.
    pub offset_m: [f64; 2],
    /// Eq. 10 as the scene judged the measured hand.
    pub reward: f64,
    /// What happened on the bus.
    pub result: &'static str,
    /// Eq. 10 on the generated poses (the headless mode's reward).
    pub headless_reward: f64,
    /// What the headless mode says happened.
    pub headless_result: &'static str,
    /// The daemon's reason when it refused or stopped the primitive.
    pub daemon_error: Option<String>,
    /// Runs stopped by a fault of the system, not of the primitive (a
    /// stale joint state on a stalled host, a following error), and
    /// repeated.
    pub retries: usize,
    /// Why the last repeated run stopped.
    pub retry_reason: Option<String>,
    /// Poses in the path sent, and their interval, s.
    pub path_poses: usize,
    /// Interval of the path's poses, s.
    pub path_dt_s: f64,
    /// The path's slow-down for the IK to follow it
    /// ([`crate::iedl::tracking`]; 1: none).
    pub tracking_stretch: f64,
    /// The largest flange deviation from the path, in space, predicted at
    /// that stretch (exact servo), m.
    pub tracking_error_m: f64,
    /// Wall time of the trial, s.
    pub wall_s: f64,
}

impl BusTrial {
    /// Trial `index` before it runs: judged headless on its poses, failed
    /// until it has run.
    pub fn new(index: usize, scene: &GraspScene, prim: &Primitive, g: &Generation) -> Self {
        let headless = crate::iedl::grasp::evaluate(scene, prim, g);
        Self {
            index,
            object_m: scene.object_m,
            offset_m: prim.offset_m,
            reward: -1.0,
            result: "invalid",
            headless_reward: headless.reward,
            headless_result: headless.result.name(),
            daemon_error: None,
            retries: 0,
            retry_reason: None,
            path_poses: 0,
            path_dt_s: 0.0,
            tracking_stretch: 1.0,
            tracking_error_m: 0.0,
            wall_s: 0.0,
        }
    }
}

/// The interval of a primitive's poses the daemon accepts: the
/// primitive's own, or slower where it moves faster than the daemon's
/// setpoint limits (the same path, so the same reward).
pub fn accepted_dt_s(poses: &[Pose], g: &Generation) -> f64 {
    g.dt_s
        * crate::iedl::grasp::time_stretch(poses, g.dt_s, crate::iedl::grasp::daemon_path_limits())
}

/// Largest predicted deviation of the flange from a path, in space (an
/// exact servo through the daemon's IK), m: well inside the scene's
/// capture radius, so every mode judges the same hand path.
pub const TRACKING_TOLERANCE_M: f64 = 0.003;

/// A motion stopped for a reason that says nothing about the primitive.
pub fn is_system_fault(code: shm_schemas::ErrorCode) -> bool {
    use shm_schemas::ErrorCode as E;
    matches!(
        code,
        E::JointStateStale | E::FollowingError | E::Cancelled | E::NotReady
    )
}

/// Runs of a trial before a system fault counts as the trial's failure.
pub const MAX_RUNS: usize = 3;

/// `poses` into `p`'s poses at a multiple of their interval `dt_s` that
/// fits (the id and stamp are the caller's).
pub fn fill_path(p: &mut PosePath, poses: &[Pose], dt_s: f64) {
    if poses.is_empty() {
        p.pose_count = 0;
        return;
    }
    let stride = poses.len().div_ceil(MAX_PATH_POSES - 1).max(1);
    p.dt_ns = (dt_s * stride as f64 * 1e9).round() as u64;
    let mut n = 0;
    let last = poses.len() - 1;
    for (k, pose) in poses.iter().enumerate() {
        if k % stride != 0 && k != last {
            continue;
        }
        // The last pose keeps the grid: it holds one interval after the
        // one before it (a shorter final step, slower than the primitive's
        // own braking, never faster).
        let q = pose.orientation.quaternion().coords;
        p.poses[n] = PathPose {
            base_p_ee_m: pose.p_m.into(),
            base_quat_ee_xyzw: [q[0], q[1], q[2], q[3]],
            hand_opening: pose.opening,
        };
        n += 1;
    }
    p.pose_count = n as u32;
}

/// A joint move to `q_rad`.
pub fn joints_request(q_rad: &[f64]) -> CommandRequest {
    let n = q_rad.len().min(shm_schemas::MAX_JOINTS);
    let mut req = CommandRequest {
        kind: CommandKind::MoveJoints as u32,
        joint_count: n as u32,
        ..CommandRequest::default()
    };
    req.q_target_rad[..n].copy_from_slice(&q_rad[..n]);
    req
}

/// The move to a primitive's first pose (its orientation included).
pub fn approach_request(first: &Pose) -> CommandRequest {
    let q = first.orientation.quaternion().coords;
    CommandRequest {
        kind: CommandKind::MoveCartesian as u32,
        target: CartesianTarget {
            base_p_target_m: first.p_m.into(),
            base_quat_target_xyzw: [q[0], q[1], q[2], q[3]],
            flags: target_flags::HAS_ORIENTATION,
            // The way back to the start is not part of the trial.
            max_speed_m_s: APPROACH_SPEED_M_S,
            ..CartesianTarget::default()
        },
        ..CommandRequest::default()
    }
}
