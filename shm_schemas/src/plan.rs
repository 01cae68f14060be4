//! The MPC's plan: where the task loop means to take the flange over its
//! horizon, one sample per task cycle while a task runs
//! (`apprentice/mpc_plan`), for recorders and viewers. Nothing in the
//! control path reads it.

use iceoryx2::prelude::*;

/// Point slots in [`MpcPlan`]: the MPC's horizon (at most 32 steps) plus
/// its first point.
pub const MAX_PLAN_POINTS: usize = 33;

/// Bits of [`MpcPlan::flags`].
pub mod plan_flags {
    /// The MPC solved this cycle; without it the points are the last good
    /// plan, shifted one step per cycle since it was made.
    pub const SOLVED: u32 = 1 << 0;
}

/// The MPC's plan of one task cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::MpcPlan/1")]
pub struct MpcPlan {
    /// CLOCK_MONOTONIC time of the task cycle that made it, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// The motion (the `RunTask` request) it belongs to.
    pub motion_id: u64,
    /// Time between two points, ns (the task period).
    pub step_ns: u64,
    /// Flange positions, base frame, m: x y z of point 0 (the setpoint of
    /// this cycle), of point 1, ...
    pub base_p_m: [f64; 3 * MAX_PLAN_POINTS],
    /// Points in use, 0..=[`MAX_PLAN_POINTS`].
    pub point_count: u32,
    /// [`plan_flags`] bits.
    pub flags: u32,
}

impl Default for MpcPlan {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            motion_id: 0,
            step_ns: 0,
            base_p_m: [0.0; 3 * MAX_PLAN_POINTS],
            point_count: 0,
            flags: 0,
        }
    }
}

impl MpcPlan {
    /// Point `i` (x, y, z), if in use (whatever `point_count` a peer wrote).
    pub fn point(&self, i: usize) -> Option<[f64; 3]> {
        (i < (self.point_count as usize).min(MAX_PLAN_POINTS)).then(|| {
            [
                self.base_p_m[3 * i],
                self.base_p_m[3 * i + 1],
                self.base_p_m[3 * i + 2],
            ]
        })
    }
}

const _: () = assert!(core::mem::size_of::<MpcPlan>() == 32 + 8 * 3 * MAX_PLAN_POINTS + 8);
const _: () = assert!(core::mem::align_of::<MpcPlan>() == 8);
