//! Timed pose paths: a client's motion (a motion primitive's output) that
//! the daemon plays back through its task loop, first-order hold and IK.
//!
//! A client publishes a [`PosePath`] on `apprentice/motion/path`, then sends
//! a `FollowPath` command naming its `path_id`. The daemon validates the
//! whole path before it answers (every pose finite, unit quaternions,
//! inside the workspace box, no step faster than its speed limit, the last
//! pose reachable); an accepted path is approached from the current pose
//! and then played at its own timing.

use iceoryx2::prelude::*;

/// Pose slots in a [`PosePath`]: 10.24 s at 20 ms.
pub const MAX_PATH_POSES: usize = 512;

/// One pose of a path.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::PathPose/1")]
pub struct PathPose {
    /// Flange position in the base frame, m.
    pub base_p_ee_m: [f64; 3],
    /// Flange orientation in the base frame, unit quaternion x y z w.
    pub base_quat_ee_xyzw: [f64; 4],
    /// Hand opening, 0 (closed) to 1 (open). Carried for a gripper driver;
    /// the daemon does not act on it.
    pub hand_opening: f64,
}

impl Default for PathPose {
    fn default() -> Self {
        Self {
            base_p_ee_m: [0.0; 3],
            base_quat_ee_xyzw: [0.0, 0.0, 0.0, 1.0],
            hand_opening: 0.0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<PathPose>() == 64);

/// A path of flange poses at a fixed interval.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::PosePath/1")]
pub struct PosePath {
    /// CLOCK_MONOTONIC time of publication, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// The client's id for this path (> 0); `FollowPath` names it.
    pub path_id: u64,
    /// Time between consecutive poses, ns.
    pub dt_ns: u64,
    /// Poses in use (2 ..= [`MAX_PATH_POSES`]).
    pub pose_count: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The poses; pose `i` holds at `i * dt_ns` after playback starts.
    pub poses: [PathPose; MAX_PATH_POSES],
}

impl Default for PosePath {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            path_id: 0,
            dt_ns: 0,
            pose_count: 0,
            reserved: 0,
            poses: [PathPose::default(); MAX_PATH_POSES],
        }
    }
}

impl PosePath {
    /// The poses in use (clamped to the slots, whatever `pose_count` says).
    pub fn poses_in_use(&self) -> &[PathPose] {
        &self.poses[..(self.pose_count as usize).min(MAX_PATH_POSES)]
    }
}

const _: () = assert!(core::mem::size_of::<PosePath>() == 40 + 64 * MAX_PATH_POSES);
const _: () = assert!(core::mem::align_of::<PosePath>() == 8);
