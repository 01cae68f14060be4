//! Tracked obstacles: the task loop's estimates, for the separation monitor
//! in the IK loop (ISO/TS 15066 speed and separation monitoring), the
//! recorder and viewers.

use iceoryx2::prelude::*;

/// Track slots in [`ObstacleTracks`] (the tracker's most confirmed tracks).
pub const MAX_TRACKED_OBSTACLES: usize = 32;

/// One tracked obstacle: an upright solid cylinder standing on the table,
/// its axis at `base_p_m` (x, y; z is the table), moving with `base_v_m_s`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::TrackedObstacle/1")]
pub struct TrackedObstacle {
    /// Estimated axis position at `ObstacleTracks::stamp_ns`, base frame, m
    /// (z: the table top, the cylinder's bottom face).
    pub base_p_m: [f64; 3],
    /// Estimated velocity, base frame, m/s (z = 0).
    pub base_v_m_s: [f64; 3],
    /// Standard deviation of the position estimate, largest axis, m.
    pub position_sigma_m: f64,
    /// Standard deviation of the velocity estimate, largest axis, m/s.
    pub velocity_sigma_m_s: f64,
    /// Cylinder radius of the obstacle's class, m.
    pub radius_m: f64,
    /// Cylinder height of the obstacle's class, m.
    pub height_m: f64,
    /// `stamp_ns` of the newest camera frame that measured this obstacle
    /// (CLOCK_MONOTONIC, ns).
    pub measured_stamp_ns: u64,
    /// Tracker id (stable while the track lives).
    pub id: u32,
    /// Class index.
    pub class_id: u32,
}

impl Default for TrackedObstacle {
    fn default() -> Self {
        Self {
            base_p_m: [0.0; 3],
            base_v_m_s: [0.0; 3],
            position_sigma_m: 0.0,
            velocity_sigma_m_s: 0.0,
            radius_m: 0.0,
            height_m: 0.0,
            measured_stamp_ns: 0,
            id: 0,
            class_id: 0,
        }
    }
}

/// The task loop's obstacle estimates, one sample per task cycle
/// (`apprentice/obstacle_tracks`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::ObstacleTracks/1")]
pub struct ObstacleTracks {
    /// CLOCK_MONOTONIC time the estimates hold at, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// `stamp_ns` of the newest camera frame fused, whether or not it
    /// measured any track (0: none yet). A track whose `measured_stamp_ns`
    /// is older went unmeasured in that frame.
    pub source_frame_stamp_ns: u64,
    /// Tracks; the first `count` slots are in use.
    pub tracks: [TrackedObstacle; MAX_TRACKED_OBSTACLES],
    /// Number of tracks in use.
    pub count: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Default for ObstacleTracks {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            source_frame_stamp_ns: 0,
            tracks: [TrackedObstacle::default(); MAX_TRACKED_OBSTACLES],
            count: 0,
            reserved: 0,
        }
    }
}

impl ObstacleTracks {
    /// The tracks in use (at most [`MAX_TRACKED_OBSTACLES`], whatever
    /// `count` a peer wrote).
    pub fn active(&self) -> &[TrackedObstacle] {
        &self.tracks[..(self.count as usize).min(MAX_TRACKED_OBSTACLES)]
    }
}

const _: () = assert!(core::mem::size_of::<TrackedObstacle>() == 96);
const _: () = assert!(core::mem::size_of::<ObstacleTracks>() == 24 + 96 * 32 + 8);
const _: () = assert!(core::mem::align_of::<ObstacleTracks>() == 8);
