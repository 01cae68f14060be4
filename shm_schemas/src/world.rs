//! Scene payloads: the synthetic camera and the simulator's ground truth.
//!
//! Frames: `camera` is the optical frame of a pinhole camera (OpenCV
//! convention: z along the optical axis, x to the right of the image, y
//! down). Pixel (u, v) = (column, row), origin at the top-left pixel centre.

use iceoryx2::prelude::*;

/// `CameraFrameHeader::encoding`: 8-bit R, G, B per pixel, row-major.
pub const ENCODING_RGB8: u32 = 1;

/// Obstacle slots in [`WorldTruth`].
pub const MAX_OBSTACLES: usize = 10;

/// Header of one camera image; the pixels are the sample's `[u8]` payload
/// (`height_px * stride_bytes` bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::CameraFrameHeader/2")]
pub struct CameraFrameHeader {
    /// CLOCK_MONOTONIC time of exposure, ns.
    pub stamp_ns: u64,
    /// Frame counter.
    pub seq: u64,
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
    /// Bytes per image row.
    pub stride_bytes: u32,
    /// Pixel encoding ([`ENCODING_RGB8`]).
    pub encoding: u32,
    /// Focal length along x, px.
    pub fx_px: f64,
    /// Focal length along y, px.
    pub fy_px: f64,
    /// Principal point x, px.
    pub cx_px: f64,
    /// Principal point y, px.
    pub cy_px: f64,
    /// Camera position in the robot base frame, m.
    pub base_p_camera_m: [f64; 3],
    /// Camera orientation in the robot base frame, x y z w.
    pub base_quat_camera_xyzw: [f64; 4],
    /// CLOCK_MONOTONIC time the camera began to produce this image (the
    /// simulator: its wake-up, before rendering), ns; 0: not given.
    pub render_start_ns: u64,
    /// CLOCK_MONOTONIC time just before the frame was sent, ns; 0: not
    /// given. With `stamp_ns` and the time of receipt, these split the
    /// camera's latency into the scene's age, the rendering and the delivery.
    pub publish_ns: u64,
}

impl Default for CameraFrameHeader {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            width_px: 0,
            height_px: 0,
            stride_bytes: 0,
            encoding: ENCODING_RGB8,
            fx_px: 0.0,
            fy_px: 0.0,
            cx_px: 0.0,
            cy_px: 0.0,
            base_p_camera_m: [0.0; 3],
            base_quat_camera_xyzw: [0.0, 0.0, 0.0, 1.0],
            render_start_ns: 0,
            publish_ns: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<CameraFrameHeader>() == 136);
const _: () = assert!(core::mem::align_of::<CameraFrameHeader>() == 8);

/// Ground truth of one obstacle.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::ObstacleTruth/1")]
pub struct ObstacleTruth {
    /// Centre of the cylinder's base on the table, base frame, m.
    pub base_p_m: [f64; 3],
    /// Velocity, base frame, m/s.
    pub base_v_m_s: [f64; 3],
    /// Cylinder radius, m.
    pub radius_m: f64,
    /// Cylinder height, m.
    pub height_m: f64,
    /// Obstacle class (index into the scene's class list).
    pub class_id: u32,
    /// 1 when this slot holds an obstacle.
    pub active: u32,
}

const _: () = assert!(core::mem::size_of::<ObstacleTruth>() == 72);

/// Bits of [`WorldTruth::flags`].
pub mod world_flags {
    /// The object is in the gripper.
    pub const GRASPED: u32 = 1 << 0;
    /// The object rests inside the goal box.
    pub const PLACED: u32 = 1 << 1;
    /// The object fell or was released outside the goal.
    pub const DROPPED: u32 = 1 << 2;
    /// The flange is in contact with an obstacle now: its separation (the
    /// distance from the flange centre to the obstacle's surface minus the
    /// flange radius) is below 0.
    pub const IN_COLLISION: u32 = 1 << 3;
    /// The robot moves now: the flange speed (from successive measured
    /// joint states) is above the scene's `arm.standstill_speed_m_s`.
    pub const MOVING: u32 = 1 << 4;
}

/// The simulator's ground truth, for evaluation and tests only: the
/// controller never reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::WorldTruth/2")]
pub struct WorldTruth {
    /// CLOCK_MONOTONIC time, ns.
    pub stamp_ns: u64,
    /// Sample counter.
    pub seq: u64,
    /// Obstacles; the first `obstacle_count` slots are active.
    pub obstacles: [ObstacleTruth; MAX_OBSTACLES],
    /// Object position, base frame, m.
    pub object_base_p_m: [f64; 3],
    /// Goal box centre, base frame, m.
    pub goal_base_p_m: [f64; 3],
    /// Flange position (FK of the measured joints), base frame, m.
    pub ee_base_p_m: [f64; 3],
    /// Smallest separation since start (over the robot's spheres, the
    /// flange's and the links': a sphere's centre-to-obstacle-surface
    /// distance minus its radius; negative: penetration), m.
    pub min_separation_m: f64,
    /// Number of obstacles.
    pub obstacle_count: u32,
    /// Collisions counted since start: entries into contact (separation
    /// below 0), moving or not.
    pub collisions: u32,
    /// [`world_flags`] bits.
    pub flags: u32,
    /// Contacts while the robot moves, since start: a contact that begins
    /// while [`world_flags::MOVING`], or one that persists into the instant
    /// the robot starts moving, counts once (so at most `collisions`;
    /// `collisions - contacts_while_moving` are contacts at standstill).
    pub contacts_while_moving: u32,
    /// Smallest separation over the instants the robot moved, m; +inf
    /// while it has not moved.
    pub min_separation_while_moving_m: f64,
}

impl Default for WorldTruth {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            obstacles: [ObstacleTruth::default(); MAX_OBSTACLES],
            object_base_p_m: [0.0; 3],
            goal_base_p_m: [0.0; 3],
            ee_base_p_m: [0.0; 3],
            min_separation_m: f64::INFINITY,
            obstacle_count: 0,
            collisions: 0,
            flags: 0,
            contacts_while_moving: 0,
            min_separation_while_moving_m: f64::INFINITY,
        }
    }
}

const _: () = assert!(core::mem::size_of::<WorldTruth>() == 840);
const _: () = assert!(core::mem::offset_of!(WorldTruth, contacts_while_moving) == 828);
const _: () = assert!(core::mem::offset_of!(WorldTruth, min_separation_while_moving_m) == 832);
const _: () = assert!(core::mem::align_of::<WorldTruth>() == 8);
