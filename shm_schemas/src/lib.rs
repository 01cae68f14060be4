//! # Apprentice bus contract
//!
//! The `#[repr(C)]` payloads that every Apprentice process (Rust, Python through
//! ctypes, C++) exchanges over iceoryx2, the service names, and the quality of
//! service each service is created with. There is no control logic here.
//!
//! ## Conventions
//!
//! - Every payload carries `stamp_ns` (CLOCK_MONOTONIC, nanoseconds) and `seq`
//!   (incremented by one per sample by its publisher), so receivers can reject
//!   stale, duplicated or reordered samples.
//! - Fixed-size arrays only; arrays of joints have [`MAX_JOINTS`] slots and a
//!   `joint_count` saying how many are in use (unused slots are zero).
//! - Units and frames are part of field names: `q_rad`, `qd_rad_s`, `tau_nm`,
//!   `base_p_ee_m` (position of the end effector, in metres, in the robot base
//!   frame), `base_quat_ee_xyzw` (unit quaternion, x y z w order).
//! - Frames: `base` is the robot's base link (the URDF root); `ee` is the
//!   flange (`panda_link8` for the Panda, `tool0` for the UR5).
//! - Type names are versioned (`apprentice::JointState/1`). A change to a
//!   layout bumps the version, so old and new peers refuse each other instead of
//!   misreading bytes.
//!
//! `docs/SCHEMAS.md` documents the byte layouts for non-Rust clients.
//!
//! ```
//! use shm_schemas::{JointState, MAX_JOINTS};
//! let s = JointState::default();
//! assert_eq!(s.q_rad.len(), MAX_JOINTS);
//! assert_eq!(core::mem::size_of::<JointState>(), 224);
//! ```
#![warn(missing_docs)]

pub mod grasp;
pub mod model;
pub mod motion;
pub mod plan;
pub mod services;
pub mod trace;
pub mod tracks;
pub mod world;

pub use grasp::{
    DemoRequest, DemoSample, GraspDemonstration, GraspOutcome, GraspResult, GraspSceneSpec,
    GraspTrial, MAX_DEMO_SAMPLES, demo_status, grasp_phase,
};
pub use motion::{MAX_PATH_POSES, PathPose, PosePath};
pub use trace::{
    IkCycleTrace, MAX_TRACED_MODE_REQUESTS, TaskCycleTrace, trace_flags, traced_mode_request,
    traced_motion,
};

pub use model::{
    ClassDims, DmpModel, MAX_DMP_WEIGHTS_PER_DIM, MAX_MODEL_CLASSES, MAX_MODEL_POINTS,
    ModelRejection, ObstacleClassModel, TaskModel, model_point_flags,
};
pub use plan::{MAX_PLAN_POINTS, MpcPlan, plan_flags};
pub use tracks::{MAX_TRACKED_OBSTACLES, ObstacleTracks, TrackedObstacle};
pub use world::{
    CameraFrameHeader, ENCODING_RGB8, MAX_OBSTACLES, ObstacleTruth, WorldTruth, world_flags,
};

use iceoryx2::prelude::*;

/// Joint slots in every joint array on the bus.
pub const MAX_JOINTS: usize = 8;

// ---------------------------------------------------------------------------
// Joint state (servo -> daemon, 250 Hz)
// ---------------------------------------------------------------------------

/// Bits of [`JointState::status_flags`].
pub mod joint_state_flags {
    /// The servo's command watchdog fired: it holds position on its own.
    pub const WATCHDOG_HOLD: u32 = 1 << 0;
    /// A fault is being injected (latency, noise or drops): test runs only.
    pub const FAULT_INJECTION_ACTIVE: u32 = 1 << 1;
    /// At least one joint is at its acceleration or effort limit.
    pub const SATURATED: u32 = 1 << 2;
    /// The servo has not received any command since it started.
    pub const NO_COMMAND_YET: u32 = 1 << 3;
}

/// Measured joint state, published by the servo (or the hardware driver).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::JointState/1")]
pub struct JointState {
    /// CLOCK_MONOTONIC time of the measurement, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// Joint positions, rad (m for prismatic joints).
    pub q_rad: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s.
    pub qd_rad_s: [f64; MAX_JOINTS],
    /// Joint efforts, N m.
    pub tau_nm: [f64; MAX_JOINTS],
    /// Number of joints in use.
    pub joint_count: u32,
    /// [`joint_state_flags`] bits.
    pub status_flags: u32,
    /// Sequence number of the last [`JointCommand`] the servo applied.
    pub last_command_seq: u64,
}

impl Default for JointState {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            q_rad: [0.0; MAX_JOINTS],
            qd_rad_s: [0.0; MAX_JOINTS],
            tau_nm: [0.0; MAX_JOINTS],
            joint_count: 0,
            status_flags: 0,
            last_command_seq: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<JointState>() == 224);
const _: () = assert!(core::mem::align_of::<JointState>() == 8);

// ---------------------------------------------------------------------------
// Joint command (daemon IK thread -> servo, 250 Hz)
// ---------------------------------------------------------------------------

/// How the servo should use a [`JointCommand`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointCommandMode {
    /// Track `q_rad` with `qd_ff_rad_s` as velocity feed-forward.
    Position = 0,
    /// Hold `q_rad` with zero velocity (safe hold, e-stop).
    Hold = 1,
}

impl JointCommandMode {
    /// Decodes the wire value; `None` for an unknown mode.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Position),
            1 => Some(Self::Hold),
            _ => None,
        }
    }
}

/// A joint position command with velocity feed-forward.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::JointCommand/3")]
pub struct JointCommand {
    /// CLOCK_MONOTONIC time the command was computed, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// Commanded joint positions, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Feed-forward joint velocities, rad/s.
    pub qd_ff_rad_s: [f64; MAX_JOINTS],
    /// Number of joints in use.
    pub joint_count: u32,
    /// [`JointCommandMode`] as u32.
    pub mode: u32,
    /// `stamp_ns` of the newest camera frame this command reflects: the
    /// [`TaskSetpoint::source_frame_stamp_ns`] of the setpoint the IK tracked
    /// (0: the command does not come from a camera-driven setpoint, e.g. a
    /// hold or a point-to-point motion).
    pub source_frame_stamp_ns: u64,
    /// `stamp_ns` of the newest joint state the sender had accepted when it
    /// computed this command (0: none). A servo follows only commands
    /// computed from its own states: one restarted under a daemon that is
    /// still holding the previous servo's position drops those commands.
    pub source_state_stamp_ns: u64,
}

impl Default for JointCommand {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            q_rad: [0.0; MAX_JOINTS],
            qd_ff_rad_s: [0.0; MAX_JOINTS],
            joint_count: 0,
            mode: JointCommandMode::Hold as u32,
            source_frame_stamp_ns: 0,
            source_state_stamp_ns: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<JointCommand>() == 168);
const _: () = assert!(core::mem::align_of::<JointCommand>() == 8);

// ---------------------------------------------------------------------------
// Cartesian target (client -> daemon, inside a command request)
// ---------------------------------------------------------------------------

/// Bits of [`CartesianTarget::flags`].
pub mod target_flags {
    /// `base_quat_target_xyzw` is meaningful; otherwise orientation is kept.
    pub const HAS_ORIENTATION: u32 = 1 << 0;
}

/// A desired flange pose in the robot base frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::CartesianTarget/1")]
pub struct CartesianTarget {
    /// CLOCK_MONOTONIC time the target was issued, ns.
    pub stamp_ns: u64,
    /// Sample counter of the issuer.
    pub seq: u64,
    /// Flange position in the base frame, m.
    pub base_p_target_m: [f64; 3],
    /// Flange orientation in the base frame, unit quaternion x y z w.
    pub base_quat_target_xyzw: [f64; 4],
    /// Peak Cartesian speed for the motion, m/s; 0 selects the daemon default.
    pub max_speed_m_s: f64,
    /// [`target_flags`] bits.
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Default for CartesianTarget {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            base_p_target_m: [0.0; 3],
            base_quat_target_xyzw: [0.0, 0.0, 0.0, 1.0],
            max_speed_m_s: 0.0,
            flags: 0,
            reserved: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<CartesianTarget>() == 88);
const _: () = assert!(core::mem::align_of::<CartesianTarget>() == 8);

// ---------------------------------------------------------------------------
// Task-space setpoint (soft-RT 50 Hz loop -> hard-RT IK loop)
// ---------------------------------------------------------------------------

/// Bits of [`TaskSetpoint::flags`].
pub mod setpoint_flags {
    /// `q_posture_rad` is a valid null-space posture reference.
    pub const POSTURE_VALID: u32 = 1 << 0;
    /// This is the last setpoint of a motion: the pose is the goal.
    pub const FINAL: u32 = 1 << 1;
    /// A protective stop: the task loop's obstacle knowledge is older than
    /// its bound (`task_loop.perception_max_age_s`). The IK loop stops and
    /// holds (`safety_flags::PERCEPTION_STALE`); the pose is not tracked.
    pub const PERCEPTION_STALE: u32 = 1 << 2;
}

/// One sample of the task-space reference stream.
///
/// The IK loop applies a first-order hold: between samples it uses
/// `base_p_ee_m + base_v_ee_m_s * (t - stamp_ns)` (and the same for the
/// orientation with `base_w_ee_rad_s`), for at most `valid_for_ns`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::TaskSetpoint/2")]
pub struct TaskSetpoint {
    /// CLOCK_MONOTONIC time at which the pose holds, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// Motion this setpoint belongs to (0: none).
    pub motion_id: u64,
    /// How long after `stamp_ns` the sample may be extrapolated, ns.
    pub valid_for_ns: u64,
    /// Flange position in the base frame, m.
    pub base_p_ee_m: [f64; 3],
    /// Flange orientation in the base frame, unit quaternion x y z w.
    pub base_quat_ee_xyzw: [f64; 4],
    /// Flange linear velocity in the base frame, m/s.
    pub base_v_ee_m_s: [f64; 3],
    /// Flange angular velocity in the base frame, rad/s.
    pub base_w_ee_rad_s: [f64; 3],
    /// Null-space posture reference, rad (when `POSTURE_VALID`).
    pub q_posture_rad: [f64; MAX_JOINTS],
    /// Number of joints in `q_posture_rad`.
    pub joint_count: u32,
    /// [`setpoint_flags`] bits.
    pub flags: u32,
    /// `stamp_ns` of the newest camera frame the tracker had processed when
    /// the plan this setpoint comes from was made, whether or not it
    /// measured an obstacle (0: none, e.g. a point-to-point motion or no
    /// frame yet).
    pub source_frame_stamp_ns: u64,
}

impl Default for TaskSetpoint {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            motion_id: 0,
            valid_for_ns: 0,
            base_p_ee_m: [0.0; 3],
            base_quat_ee_xyzw: [0.0, 0.0, 0.0, 1.0],
            base_v_ee_m_s: [0.0; 3],
            base_w_ee_rad_s: [0.0; 3],
            q_posture_rad: [0.0; MAX_JOINTS],
            joint_count: 0,
            flags: 0,
            source_frame_stamp_ns: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<TaskSetpoint>() == 216);
const _: () = assert!(core::mem::align_of::<TaskSetpoint>() == 8);

// ---------------------------------------------------------------------------
// Daemon status (daemon non-RT thread -> anyone, 10 Hz)
// ---------------------------------------------------------------------------

/// The daemon's operating mode, [`DaemonStatus::mode`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DaemonMode {
    /// Waiting for the first joint state; no joint command is published.
    Starting = 0,
    /// Holding the measured pose, no motion requested.
    Idle = 1,
    /// Following the task-space setpoint stream.
    Tracking = 2,
    /// Holding: on an operator's `hold`, after a fault hold cleared, after
    /// `reset`, after a refused IK output or a protective stop; only
    /// `resume` continues.
    Hold = 3,
    /// Safe hold after a fault (stale joint state, following error); clears
    /// by itself once fresh state arrives, into `Hold`.
    FaultHold = 4,
    /// Emergency stop, latched until `reset`.
    EStop = 5,
}

impl DaemonMode {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::Starting,
            1 => Self::Idle,
            2 => Self::Tracking,
            3 => Self::Hold,
            4 => Self::FaultHold,
            5 => Self::EStop,
            _ => return None,
        })
    }

    /// Lower-case name for humans and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Idle => "idle",
            Self::Tracking => "tracking",
            Self::Hold => "hold",
            Self::FaultHold => "fault_hold",
            Self::EStop => "estop",
        }
    }
}

/// Bits of [`DaemonStatus::safety_flags`] (sticky until the next status).
pub mod safety_flags {
    /// No fresh joint state for 3 IK cycles.
    pub const JOINT_STATE_STALE: u32 = 1 << 0;
    /// The setpoint stream is older than its validity.
    pub const SETPOINT_STALE: u32 = 1 << 1;
    /// An IK output failed validation and was replaced by a hold.
    pub const COMMAND_REJECTED: u32 = 1 << 2;
    /// The e-stop latch is set.
    pub const ESTOP_LATCHED: u32 = 1 << 3;
    /// The IK thread runs without SCHED_FIFO (no RT privileges).
    pub const NO_RT_PRIORITY: u32 = 1 << 4;
    /// A received sample had the wrong joint count, non-finite values or
    /// out-of-bounds contents.
    pub const BAD_PEER_SAMPLE: u32 = 1 << 5;
    /// The servo did not follow the commands (following error): fault hold.
    pub const FOLLOWING_ERROR: u32 = 1 << 6;
    /// The task loop's obstacle knowledge (camera frames) was older than
    /// its bound during a task: protective stop, then hold until `resume`.
    pub const PERCEPTION_STALE: u32 = 1 << 7;
    /// Speed and separation monitoring: an obstacle is closer than the
    /// protective separation distance even at standstill: the arm is
    /// stopped (a monitored standstill; it goes on by itself once the
    /// separation is restored, ISO/TS 15066 5.5.4).
    pub const SEPARATION_STOP: u32 = 1 << 8;
    /// Speed and separation monitoring scaled the arm's speed down this
    /// cycle (`DaemonStatus::ssm_speed_scale` < 1).
    pub const SPEED_SCALED: u32 = 1 << 9;
    /// The daemon runs with `[simulation] relaxed = true`: a safety check
    /// is relaxed for simulation or tests (the log names which).
    pub const SIMULATION_RELAXED: u32 = 1 << 10;

    /// Every flag with its snake-case name (for humans, JSON and the
    /// ROS 2 diagnostics), in bit order.
    pub const NAMES: [(u32, &str); 11] = [
        (JOINT_STATE_STALE, "joint_state_stale"),
        (SETPOINT_STALE, "setpoint_stale"),
        (COMMAND_REJECTED, "command_rejected"),
        (ESTOP_LATCHED, "estop_latched"),
        (NO_RT_PRIORITY, "no_rt_priority"),
        (BAD_PEER_SAMPLE, "bad_peer_sample"),
        (FOLLOWING_ERROR, "following_error"),
        (PERCEPTION_STALE, "perception_stale"),
        (SEPARATION_STOP, "separation_stop"),
        (SPEED_SCALED, "speed_scaled"),
        (SIMULATION_RELAXED, "simulation_relaxed"),
    ];
}

/// Bits of [`DaemonStatus::ik_flags`] (of the last IK step).
pub mod ik_flags {
    /// Damping was raised near a singularity.
    pub const NEAR_SINGULAR: u32 = 1 << 0;
    /// At least one joint was held at a position limit.
    pub const JOINT_LIMIT_ACTIVE: u32 = 1 << 1;
    /// The step was scaled to respect joint velocity limits.
    pub const VELOCITY_LIMITED: u32 = 1 << 2;
    /// The target could not be reached exactly; best feasible motion.
    pub const TARGET_NOT_REACHED: u32 = 1 << 3;
}

/// Progress of the current motion, [`DaemonStatus::motion_state`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionState {
    /// No motion has been requested.
    None = 0,
    /// Moving toward the target.
    Moving = 1,
    /// Within tolerance of the target.
    Arrived = 2,
    /// Stopped before arrival; `motion_error` says why.
    Failed = 3,
}

impl MotionState {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::None,
            1 => Self::Moving,
            2 => Self::Arrived,
            3 => Self::Failed,
            _ => return None,
        })
    }

    /// Lower-case name for humans and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Moving => "moving",
            Self::Arrived => "arrived",
            Self::Failed => "failed",
        }
    }
}

/// Percentiles of one latency figure over the status window, ns.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::LatencySummary/1")]
pub struct LatencySummary {
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

/// Daemon health and loop statistics.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::DaemonStatus/5")]
pub struct DaemonStatus {
    /// CLOCK_MONOTONIC time of the status, ns.
    pub stamp_ns: u64,
    /// Sample counter.
    pub seq: u64,
    /// IK cycles run since start.
    pub ik_cycles: u64,
    /// Cycles whose step finished after the next deadline.
    pub ik_overruns: u64,
    /// Deadlines skipped after overruns (never caught up).
    pub ik_skipped_cycles: u64,
    /// Times the joint state went stale.
    pub stale_events: u64,
    /// IK outputs or requests refused by the safety layer.
    pub rejected_commands: u64,
    /// Current or last motion id (0: none).
    pub motion_id: u64,
    /// Heap allocations made inside IK steps since start (must stay 0;
    /// counted by the daemon's counting allocator).
    pub ik_step_allocations: u64,
    /// IK period, ns.
    pub ik_period_ns: u64,
    /// Measured IK loop rate over the last window, Hz.
    pub ik_rate_hz: f64,
    /// Wake-up lateness of the IK thread since start, ns.
    pub ik_lateness: LatencySummary,
    /// Compute time of one IK cycle (read, IK, safety, publish) since start, ns.
    pub ik_compute: LatencySummary,
    /// Measured joint positions, rad.
    pub q_measured_rad: [f64; MAX_JOINTS],
    /// Last commanded joint positions, rad.
    pub q_command_rad: [f64; MAX_JOINTS],
    /// Measured flange position (FK of `q_measured_rad`), base frame, m.
    pub base_p_ee_m: [f64; 3],
    /// Measured flange orientation, base frame, x y z w.
    pub base_quat_ee_xyzw: [f64; 4],
    /// Current motion goal position, base frame, m.
    pub base_p_goal_m: [f64; 3],
    /// Flange position error to the goal, m.
    pub goal_position_error_m: f64,
    /// Flange orientation error to the goal, rad.
    pub goal_orientation_error_rad: f64,
    /// [`DaemonMode`] as u32.
    pub mode: u32,
    /// [`safety_flags`] bits.
    pub safety_flags: u32,
    /// [`ik_flags`] bits.
    pub ik_flags: u32,
    /// [`MotionState`] as u32.
    pub motion_state: u32,
    /// [`ErrorCode`] why the motion failed, as u32 (0 while fine).
    pub motion_error: u32,
    /// Number of joints of the loaded robot.
    pub joint_count: u32,
    /// Task-generation (50 Hz) cycles run since start.
    pub task_cycles: u64,
    /// Task cycles that finished after their next deadline.
    pub task_overruns: u64,
    /// Compute time of one task-generation cycle since start, ns.
    pub task_compute: LatencySummary,
    /// Id of the task model in use ([`TaskModel::model_id`]; 0: the
    /// daemon's built-in model from its task config).
    pub model_id: u64,
    /// Id of a validated model waiting for the running task to end (0: none).
    pub model_pending_id: u64,
    /// Task models adopted since start.
    pub models_adopted: u64,
    /// Task models rejected by validation since start.
    pub models_rejected: u64,
    /// Id of the last rejected model (0: none yet).
    pub model_rejected_id: u64,
    /// The offending value of the last rejection (see [`ModelRejection`]).
    pub model_rejection_value: f64,
    /// The limit the offending value broke (see [`ModelRejection`]).
    pub model_rejection_limit: f64,
    /// [`ModelRejection`] of the last rejection, as u32 (0: none yet).
    pub model_rejection: u32,
    /// Point or class index of the last rejection, -1 when none.
    pub model_rejection_index: i32,
    /// Axis (0..2) or theta entry (0..8, row-major) of the last rejection,
    /// -1 when none.
    pub model_rejection_axis: i32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Speed and separation monitoring: the separation S of the pair that
    /// limits the speed most at the last IK cycle (a sphere of the robot's
    /// body, the flange's or a link's, and a tracked obstacle), m (infinite
    /// when none is tracked).
    pub ssm_separation_m: f64,
    /// The protective separation distance S_p for that obstacle at the
    /// commanded speed, m.
    pub ssm_protective_distance_m: f64,
    /// Speed scale the monitor applied at the last IK cycle (1: none, 0:
    /// stopped).
    pub ssm_speed_scale: f64,
    /// Smallest separation S of any sphere of the body from any tracked
    /// obstacle while the arm was commanded to move, since the daemon
    /// started, m.
    pub ssm_min_separation_m: f64,
    /// Entries into a separation stop since the daemon started.
    pub ssm_stops: u64,
    /// IK cycles spent in a separation stop since the daemon started.
    pub ssm_stop_cycles: u64,
    /// IK cycles whose speed the monitor scaled down, since start.
    pub ssm_scaled_cycles: u64,
    /// Age of the newest camera frame fused by the task loop, ns
    /// (u64::MAX: none yet).
    pub perception_frame_age_ns: u64,
    /// Camera frames lost between those the task loop saw (seq gaps).
    pub perception_frames_missed: u64,
    /// Camera frames too old or out of order on arrival (not fused).
    pub perception_frames_late: u64,
    /// The slowest task cycle since start: its cycle number (0: none yet).
    pub task_worst_cycle: u64,
    /// Its compute time (as in `task_compute`), ns.
    pub task_worst_compute_ns: u64,
    /// Its phases, ns: ingest (camera frames through the tracker), plan
    /// (Kalman prediction and MPC, or the motion's sample), publish
    /// (setpoint and tracks). The rest of its compute time went outside the
    /// step (the trace's send).
    pub task_worst_stage_ns: [u64; 3],
    /// Camera frames that cycle fused.
    pub task_worst_frames: u32,
    /// Its longest part ([`TaskStage`]).
    pub task_worst_stage: u32,
}

/// The part of a task cycle that took longest
/// ([`DaemonStatus::task_worst_stage`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum TaskStage {
    /// No task cycle yet.
    None = 0,
    /// Camera frames through the tracker.
    Ingest = 1,
    /// Kalman prediction and MPC, or the motion's sample.
    Plan = 2,
    /// The setpoint and the tracks sent.
    Publish = 3,
    /// Outside the step: the trace's send.
    Outside = 4,
}

impl TaskStage {
    /// From the status field; `None` for an unknown value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::None,
            1 => Self::Ingest,
            2 => Self::Plan,
            3 => Self::Publish,
            4 => Self::Outside,
            _ => return None,
        })
    }

    /// Its name in status output.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Ingest => "ingest",
            Self::Plan => "plan",
            Self::Publish => "publish",
            Self::Outside => "outside",
        }
    }
}

impl Default for DaemonStatus {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            ik_cycles: 0,
            ik_overruns: 0,
            ik_skipped_cycles: 0,
            stale_events: 0,
            rejected_commands: 0,
            motion_id: 0,
            ik_step_allocations: 0,
            ik_period_ns: 0,
            ik_rate_hz: 0.0,
            ik_lateness: LatencySummary::default(),
            ik_compute: LatencySummary::default(),
            q_measured_rad: [0.0; MAX_JOINTS],
            q_command_rad: [0.0; MAX_JOINTS],
            base_p_ee_m: [0.0; 3],
            base_quat_ee_xyzw: [0.0, 0.0, 0.0, 1.0],
            base_p_goal_m: [0.0; 3],
            goal_position_error_m: 0.0,
            goal_orientation_error_rad: 0.0,
            mode: DaemonMode::Starting as u32,
            safety_flags: 0,
            ik_flags: 0,
            motion_state: MotionState::None as u32,
            motion_error: 0,
            joint_count: 0,
            task_cycles: 0,
            task_overruns: 0,
            task_compute: LatencySummary::default(),
            model_id: 0,
            model_pending_id: 0,
            models_adopted: 0,
            models_rejected: 0,
            model_rejected_id: 0,
            model_rejection_value: 0.0,
            model_rejection_limit: 0.0,
            model_rejection: ModelRejection::None as u32,
            model_rejection_index: -1,
            model_rejection_axis: -1,
            reserved: 0,
            ssm_separation_m: f64::INFINITY,
            ssm_protective_distance_m: 0.0,
            ssm_speed_scale: 1.0,
            ssm_min_separation_m: f64::INFINITY,
            ssm_stops: 0,
            ssm_stop_cycles: 0,
            ssm_scaled_cycles: 0,
            perception_frame_age_ns: u64::MAX,
            perception_frames_missed: 0,
            perception_frames_late: 0,
            task_worst_cycle: 0,
            task_worst_compute_ns: 0,
            task_worst_stage_ns: [0; 3],
            task_worst_frames: 0,
            task_worst_stage: TaskStage::None as u32,
        }
    }
}

const _: () = assert!(core::mem::size_of::<LatencySummary>() == 32);
const _: () = assert!(core::mem::size_of::<DaemonStatus>() == 648);
const _: () = assert!(core::mem::align_of::<DaemonStatus>() == 8);

// ---------------------------------------------------------------------------
// Commands: request / response
// ---------------------------------------------------------------------------

/// What a [`CommandRequest`] asks for.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// Move the flange to `target` (Cartesian).
    MoveCartesian = 1,
    /// Move the joints to `q_target_rad`.
    MoveJoints = 2,
    /// Stop and hold the current pose.
    Hold = 3,
    /// Leave `Hold` (of any origin) into `Idle`: the only way out of a hold.
    Resume = 4,
    /// Emergency stop: hold and latch until `Reset`.
    EStop = 5,
    /// Clear the e-stop latch (the arm stays in `Hold` until `Resume`).
    Reset = 6,
    /// Run the configured task (pick-and-place around moving obstacles) from
    /// the current pose; progress as a motion in the status.
    RunTask = 7,
    /// Approach and play the `PosePath` published with `path_id`
    /// (`apprentice/motion/path`); progress as a motion in the status.
    FollowPath = 8,
}

impl CommandKind {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => Self::MoveCartesian,
            2 => Self::MoveJoints,
            3 => Self::Hold,
            4 => Self::Resume,
            5 => Self::EStop,
            6 => Self::Reset,
            7 => Self::RunTask,
            8 => Self::FollowPath,
            _ => return None,
        })
    }
}

/// Typed result of a command, [`CommandResponse::error`]; also used for
/// [`DaemonStatus::motion_error`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    /// Accepted.
    Ok = 0,
    /// A value was NaN or infinite (`detail_index` says which).
    NonFinite = 1,
    /// The target position is outside the configured workspace box
    /// (`detail_index` = axis 0..2, `detail_value` = the value, m).
    OutsideWorkspace = 2,
    /// A joint target is outside its limits (`detail_index` = joint,
    /// `detail_value` = the value, rad).
    OutsideJointLimits = 3,
    /// No joint configuration within limits reaches the target
    /// (`detail_value` = best position error found, m).
    Unreachable = 4,
    /// The e-stop latch is set; only `Reset` is accepted.
    EStopLatched = 5,
    /// The daemon has no joint state yet, or it is stale.
    NotReady = 6,
    /// The quaternion is not of unit length (`detail_value` = its norm).
    InvalidQuaternion = 7,
    /// Unknown `kind`.
    UnknownCommand = 8,
    /// `joint_count` does not match the robot (`detail_value` = expected).
    WrongJointCount = 9,
    /// The motion stopped because the joint state went stale.
    JointStateStale = 10,
    /// The motion was cancelled by `hold`, `estop` or a newer motion.
    Cancelled = 11,
    /// The daemon could not hand the command to its loops.
    Internal = 12,
    /// The daemon is in `Hold` (an operator's, or one it entered by
    /// itself): only `resume` continues.
    OnHold = 13,
    /// `max_speed_m_s` is negative, non-finite or below 1 mm/s
    /// (`detail_value` = the value).
    InvalidSpeed = 14,
    /// The motion stopped because an IK output failed validation.
    CommandRejected = 15,
    /// The motion stopped because the servo did not follow the commands.
    FollowingError = 16,
    /// `FollowPath` named a `path_id` the daemon has not received
    /// (`detail_value` = the newest id it has, 0 for none).
    UnknownPath = 17,
    /// A path's `pose_count` or `dt_ns` is out of range (`detail_index` 0:
    /// the count, 1: the interval in s; `detail_value` = the value).
    BadPath = 18,
    /// A path moves faster than the speed limit between pose
    /// `detail_index` - 1 and `detail_index` (`detail_value` = the speed,
    /// m/s or rad/s).
    PathTooFast = 19,
    /// `seq` is not greater than the last one accepted from this client:
    /// a duplicated, reordered or replayed request (`detail_value` = that
    /// last `seq`).
    ReplayedRequest = 20,
    /// `stamp_ns` is older than the daemon accepts, or ahead of its clock
    /// (`detail_value` = the request's age, s; negative: from the future).
    StaleRequest = 21,
    /// The task stopped (a protective stop, then hold) because the newest
    /// camera frame was older than `task_loop.perception_max_age_s`, or
    /// none had arrived: the daemon does not plan around obstacles it can
    /// no longer see (`detail_value` in a response: unused).
    PerceptionStale = 22,
    /// The command could not cross the link to the robot's host
    /// (`apprentice link`): no heartbeat from the robot's link within its
    /// timeout, no clock estimate yet, or no answer within the link's
    /// request timeout; whether a request that timed out was served is
    /// unknown (`detail_value` = seconds since the robot's last heartbeat,
    /// -1 for none yet).
    LinkDown = 23,
}

impl ErrorCode {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::Ok,
            1 => Self::NonFinite,
            2 => Self::OutsideWorkspace,
            3 => Self::OutsideJointLimits,
            4 => Self::Unreachable,
            5 => Self::EStopLatched,
            6 => Self::NotReady,
            7 => Self::InvalidQuaternion,
            8 => Self::UnknownCommand,
            9 => Self::WrongJointCount,
            10 => Self::JointStateStale,
            11 => Self::Cancelled,
            12 => Self::Internal,
            13 => Self::OnHold,
            14 => Self::InvalidSpeed,
            15 => Self::CommandRejected,
            16 => Self::FollowingError,
            17 => Self::UnknownPath,
            18 => Self::BadPath,
            19 => Self::PathTooFast,
            20 => Self::ReplayedRequest,
            21 => Self::StaleRequest,
            22 => Self::PerceptionStale,
            23 => Self::LinkDown,
            _ => return None,
        })
    }

    /// Snake-case name for humans and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::NonFinite => "non_finite",
            Self::OutsideWorkspace => "outside_workspace",
            Self::OutsideJointLimits => "outside_joint_limits",
            Self::Unreachable => "unreachable",
            Self::EStopLatched => "estop_latched",
            Self::NotReady => "not_ready",
            Self::InvalidQuaternion => "invalid_quaternion",
            Self::UnknownCommand => "unknown_command",
            Self::WrongJointCount => "wrong_joint_count",
            Self::JointStateStale => "joint_state_stale",
            Self::Cancelled => "cancelled",
            Self::Internal => "internal",
            Self::OnHold => "on_hold",
            Self::InvalidSpeed => "invalid_speed",
            Self::CommandRejected => "command_rejected",
            Self::FollowingError => "following_error",
            Self::UnknownPath => "unknown_path",
            Self::BadPath => "bad_path",
            Self::PathTooFast => "path_too_fast",
            Self::ReplayedRequest => "replayed_request",
            Self::StaleRequest => "stale_request",
            Self::PerceptionStale => "perception_stale",
            Self::LinkDown => "link_down",
        }
    }
}

/// The limits the daemon enforces, so a client can check a request before
/// it sends it. Published once at start on `apprentice/limits` (history 1:
/// a late subscriber gets it too).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::DaemonLimits/1")]
pub struct DaemonLimits {
    /// CLOCK_MONOTONIC time of publication, ns.
    pub stamp_ns: u64,
    /// Sample counter (1: the daemon's start).
    pub seq: u64,
    /// Lower corner of the box the flange must stay in, base frame, m.
    pub workspace_min_m: [f64; 3],
    /// Upper corner of that box, base frame, m.
    pub workspace_max_m: [f64; 3],
    /// Lower joint position limits, rad.
    pub joint_lower_rad: [f64; MAX_JOINTS],
    /// Upper joint position limits, rad.
    pub joint_upper_rad: [f64; MAX_JOINTS],
    /// Joint velocity limits, rad/s.
    pub joint_velocity_rad_s: [f64; MAX_JOINTS],
    /// A `MoveJoints` target must stay this far inside the position
    /// limits, rad.
    pub joint_limit_margin_rad: f64,
    /// Largest change of commanded joint velocity per second (also every
    /// controlled stop's deceleration), rad/s^2.
    pub joint_accel_limit_rad_s2: f64,
    /// Fastest flange speed of a setpoint or between two path poses, m/s.
    pub setpoint_max_speed_m_s: f64,
    /// Fastest flange rotation of a setpoint or between two path poses,
    /// rad/s.
    pub setpoint_max_angular_speed_rad_s: f64,
    /// |command - measurement| beyond this is a fault hold, rad.
    pub following_error_limit_rad: f64,
    /// Oldest `CommandRequest.stamp_ns` accepted when served, ns.
    pub request_max_age_ns: u64,
    /// Furthest ahead of the daemon's clock a request may be stamped, ns.
    pub request_max_lead_ns: u64,
    /// No fresh joint state for this long is a fault hold, ns.
    pub joint_state_max_age_ns: u64,
    /// Oldest camera frame a task plans on, ns.
    pub perception_max_age_ns: u64,
    /// IK period, ns.
    pub ik_period_ns: u64,
    /// Task period, ns (a `TaskModel`'s `period_ns` must equal it).
    pub task_period_ns: u64,
    /// Obstacle classes of the tracker (a `TaskModel`'s `class_count` must
    /// equal it).
    pub tracker_class_count: u32,
    /// Joints of the robot.
    pub joint_count: u32,
}

impl Default for DaemonLimits {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            workspace_min_m: [0.0; 3],
            workspace_max_m: [0.0; 3],
            joint_lower_rad: [0.0; MAX_JOINTS],
            joint_upper_rad: [0.0; MAX_JOINTS],
            joint_velocity_rad_s: [0.0; MAX_JOINTS],
            joint_limit_margin_rad: 0.0,
            joint_accel_limit_rad_s2: 0.0,
            setpoint_max_speed_m_s: 0.0,
            setpoint_max_angular_speed_rad_s: 0.0,
            following_error_limit_rad: 0.0,
            request_max_age_ns: 0,
            request_max_lead_ns: 0,
            joint_state_max_age_ns: 0,
            perception_max_age_ns: 0,
            ik_period_ns: 0,
            task_period_ns: 0,
            tracker_class_count: 0,
            joint_count: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<DaemonLimits>() == 352);
const _: () = assert!(core::mem::align_of::<DaemonLimits>() == 8);

/// A command to the daemon.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::CommandRequest/2")]
pub struct CommandRequest {
    /// CLOCK_MONOTONIC time of the request, ns.
    pub stamp_ns: u64,
    /// Request counter of the client; echoed in the response.
    pub seq: u64,
    /// Target for `MoveCartesian`.
    pub target: CartesianTarget,
    /// Joint target for `MoveJoints`, rad.
    pub q_target_rad: [f64; MAX_JOINTS],
    /// Number of joints in `q_target_rad`.
    pub joint_count: u32,
    /// [`CommandKind`] as u32.
    pub kind: u32,
    /// Path for `FollowPath` ([`PosePath::path_id`]).
    pub path_id: u64,
}

impl Default for CommandRequest {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            target: CartesianTarget::default(),
            q_target_rad: [0.0; MAX_JOINTS],
            joint_count: 0,
            kind: 0,
            path_id: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<CommandRequest>() == 184);
const _: () = assert!(core::mem::align_of::<CommandRequest>() == 8);

/// The daemon's answer to a [`CommandRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::CommandResponse/1")]
pub struct CommandResponse {
    /// CLOCK_MONOTONIC time of the response, ns.
    pub stamp_ns: u64,
    /// `seq` of the request this answers.
    pub request_seq: u64,
    /// Motion id given to an accepted move (0 otherwise).
    pub motion_id: u64,
    /// The offending value for errors that have one (see [`ErrorCode`]).
    pub detail_value: f64,
    /// The offending index (joint or axis), -1 when none.
    pub detail_index: i32,
    /// [`ErrorCode`] as u32.
    pub error: u32,
}

impl Default for CommandResponse {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            request_seq: 0,
            motion_id: 0,
            detail_value: 0.0,
            detail_index: -1,
            error: ErrorCode::Ok as u32,
        }
    }
}

const _: () = assert!(core::mem::size_of::<CommandResponse>() == 40);
const _: () = assert!(core::mem::align_of::<CommandResponse>() == 8);

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::offset_of;

    #[test]
    fn type_names_are_versioned_and_module_free() {
        let names = unsafe {
            [
                JointState::type_name(),
                JointCommand::type_name(),
                CartesianTarget::type_name(),
                TaskSetpoint::type_name(),
                DaemonStatus::type_name(),
                CommandRequest::type_name(),
                CommandResponse::type_name(),
                TaskModel::type_name(),
                ObstacleClassModel::type_name(),
                DmpModel::type_name(),
                PathPose::type_name(),
                PosePath::type_name(),
                GraspSceneSpec::type_name(),
                GraspTrial::type_name(),
                GraspOutcome::type_name(),
                DemoRequest::type_name(),
                DemoSample::type_name(),
                GraspDemonstration::type_name(),
            ]
        };
        for n in names {
            assert!(n.starts_with("apprentice::"), "{n}");
            let version = n.rsplit('/').next().unwrap_or("");
            assert!(version.parse::<u32>().is_ok_and(|v| v >= 1), "{n}");
            assert_eq!(n.matches("::").count(), 1, "{n}");
        }
    }

    #[test]
    fn offsets_match_the_documented_layout() {
        // docs/SCHEMAS.md documents these offsets (tests/layout_doc.rs checks it).
        assert_eq!(offset_of!(JointState, q_rad), 16);
        assert_eq!(offset_of!(JointState, qd_rad_s), 80);
        assert_eq!(offset_of!(JointState, tau_nm), 144);
        assert_eq!(offset_of!(JointState, joint_count), 208);
        assert_eq!(offset_of!(JointState, status_flags), 212);
        assert_eq!(offset_of!(JointState, last_command_seq), 216);
        assert_eq!(offset_of!(JointCommand, joint_count), 144);
        assert_eq!(offset_of!(JointCommand, mode), 148);
        assert_eq!(offset_of!(JointCommand, source_frame_stamp_ns), 152);
        assert_eq!(offset_of!(JointCommand, source_state_stamp_ns), 160);
        assert_eq!(offset_of!(CartesianTarget, max_speed_m_s), 72);
        assert_eq!(offset_of!(TaskSetpoint, q_posture_rad), 136);
        assert_eq!(offset_of!(TaskSetpoint, flags), 204);
        assert_eq!(offset_of!(TaskSetpoint, source_frame_stamp_ns), 208);
        assert_eq!(offset_of!(DaemonStatus, ik_lateness), 88);
        assert_eq!(offset_of!(DaemonStatus, q_measured_rad), 152);
        assert_eq!(offset_of!(DaemonStatus, mode), 376);
        assert_eq!(offset_of!(DaemonStatus, model_id), 448);
        assert_eq!(offset_of!(DaemonStatus, model_rejection), 504);
        assert_eq!(offset_of!(TaskModel, base_p_nominal_m), 32);
        assert_eq!(
            offset_of!(TaskModel, point_flags),
            32 + 24 * MAX_MODEL_POINTS
        );
        assert_eq!(offset_of!(TaskModel, point_count), 58144);
        assert_eq!(offset_of!(TaskModel, dmp), 58152);
        assert_eq!(offset_of!(DmpModel, weights), 72);
        assert_eq!(offset_of!(DmpModel, weights_per_dim), 1608);
        assert_eq!(offset_of!(CommandRequest, target), 16);
        assert_eq!(offset_of!(CommandRequest, q_target_rad), 104);
        assert_eq!(offset_of!(CommandRequest, kind), 172);
        assert_eq!(offset_of!(CommandRequest, path_id), 176);
        assert_eq!(offset_of!(PosePath, poses), 40);
        assert_eq!(offset_of!(GraspTrial, scene), 32);
        assert_eq!(offset_of!(GraspOutcome, result), 72);
        assert_eq!(offset_of!(GraspDemonstration, samples), 32);
        assert_eq!(offset_of!(CommandResponse, error), 36);
    }

    #[test]
    fn enums_round_trip_through_their_wire_values() {
        for v in 0..32 {
            if let Some(k) = ErrorCode::from_u32(v) {
                assert_eq!(k as u32, v);
            }
            if let Some(k) = CommandKind::from_u32(v) {
                assert_eq!(k as u32, v);
            }
            if let Some(k) = DaemonMode::from_u32(v) {
                assert_eq!(k as u32, v);
            }
            if let Some(k) = MotionState::from_u32(v) {
                assert_eq!(k as u32, v);
            }
            if let Some(k) = ModelRejection::from_u32(v) {
                assert_eq!(k as u32, v);
            }
            if let Some(k) = ClassDims::from_u32(v) {
                assert_eq!(k as u32, v);
            }
            if let Some(k) = GraspResult::from_u32(v) {
                assert_eq!(k as u32, v);
            }
        }
        assert_eq!(ErrorCode::from_u32(99), None);
    }
}
