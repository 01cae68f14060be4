//! Cycle traces: what each daemon loop cycle consumed, for deterministic
//! re-execution of a recording.
//!
//! The IK and task loops are pure steps over their inputs (the cycle's
//! time, the newest peer samples, requests from the daemon's own threads).
//! Peer samples are on the bus and in a recording; which of them a cycle
//! saw, and the inputs that never cross the bus (mode requests, motion
//! requests, the IK thread's mode and fault counter), are not. Each cycle
//! publishes one trace naming them by `seq` (bus samples) or carrying
//! them (daemon-internal inputs), so a replay feeds the same step the same
//! inputs and must get the recorded outputs bit for bit
//! (`apprentice replay --reexecute`).
//!
//! Nothing reads the traces in the control path: only recorders.

use iceoryx2::prelude::*;

use crate::MAX_JOINTS;

/// Bits of [`IkCycleTrace::flags`] and [`TaskCycleTrace::flags`].
pub mod trace_flags {
    /// A joint state was handed to the step (`joint_state_seq`).
    pub const HAS_JOINT_STATE: u32 = 1 << 0;
    /// A setpoint was handed to the IK step (`setpoint_seq`).
    pub const HAS_SETPOINT: u32 = 1 << 1;
    /// The cycle published a command / setpoint (`output_seq`).
    pub const HAS_OUTPUT: u32 = 1 << 2;
    /// More mode requests arrived in the cycle than the trace holds, or
    /// frames were consumed out of order: the cycle cannot be re-executed.
    pub const INCOMPLETE: u32 = 1 << 3;
    /// A task model was handed to the task step (`model_seq`).
    pub const HAS_MODEL: u32 = 1 << 4;
    /// A motion request was taken this cycle (`motion_*`).
    pub const HAS_MOTION: u32 = 1 << 5;
    /// The motion request has an orientation (`motion_quat_xyzw`).
    pub const MOTION_HAS_ORIENTATION: u32 = 1 << 6;
    /// The motion request has a speed (`motion_speed_m_s`).
    pub const MOTION_HAS_SPEED: u32 = 1 << 7;
    /// A path was found for the motion request (`motion_path_id`).
    pub const PATH_FOUND: u32 = 1 << 8;
    /// Obstacle tracks were handed to the IK step (`tracks_seq`).
    pub const HAS_TRACKS: u32 = 1 << 9;
}

/// Mode requests in an [`IkCycleTrace`].
pub const MAX_TRACED_MODE_REQUESTS: usize = 4;

/// Mode request codes in [`IkCycleTrace::mode_requests`].
pub mod traced_mode_request {
    /// Stop and hold.
    pub const HOLD: u32 = 1;
    /// Continue tracking.
    pub const RESUME: u32 = 2;
    /// Emergency stop.
    pub const ESTOP: u32 = 3;
    /// Clear the e-stop latch.
    pub const RESET: u32 = 4;
}

/// One IK cycle's inputs (daemon IK thread, every cycle, 250 Hz).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::IkCycleTrace/2")]
pub struct IkCycleTrace {
    /// The cycle's time given to the step (its wake-up), CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// Cycle counter, from 1 at the thread's start.
    pub seq: u64,
    /// `seq` of the joint state handed to the step (`HAS_JOINT_STATE`).
    pub joint_state_seq: u64,
    /// `seq` of the setpoint handed to the step (`HAS_SETPOINT`).
    pub setpoint_seq: u64,
    /// `seq` of the command the cycle published (`HAS_OUTPUT`).
    pub output_seq: u64,
    /// Mode requests applied before the step, in order
    /// ([`traced_mode_request`] codes).
    pub mode_requests: [u32; MAX_TRACED_MODE_REQUESTS],
    /// Number of `mode_requests` in use.
    pub mode_request_count: u32,
    /// [`trace_flags`] bits.
    pub flags: u32,
    /// `seq` of the obstacle tracks handed to the step (`HAS_TRACKS`).
    pub tracks_seq: u64,
}

impl Default for IkCycleTrace {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            joint_state_seq: 0,
            setpoint_seq: 0,
            output_seq: 0,
            mode_requests: [0; MAX_TRACED_MODE_REQUESTS],
            mode_request_count: 0,
            flags: 0,
            tracks_seq: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<IkCycleTrace>() == 72);
const _: () = assert!(core::mem::align_of::<IkCycleTrace>() == 8);

/// Goal kinds in [`TaskCycleTrace::motion_kind`].
pub mod traced_motion {
    /// A flange pose (`motion_position_m`, maybe `motion_quat_xyzw`,
    /// posture in `motion_q_rad`).
    pub const CARTESIAN: u32 = 1;
    /// A joint configuration (`motion_q_rad`).
    pub const JOINT: u32 = 2;
    /// The configured task.
    pub const TASK: u32 = 3;
    /// A client path (`motion_path_id`, posture in `motion_q_rad`).
    pub const PATH: u32 = 4;
}

/// One task cycle's inputs (daemon task thread, every cycle, 50 Hz).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::TaskCycleTrace/3")]
pub struct TaskCycleTrace {
    /// The cycle's time given to the step (its wake-up), CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// Cycle counter, from 1 at the thread's start.
    pub seq: u64,
    /// `seq` of the joint state taken (`HAS_JOINT_STATE`).
    pub joint_state_seq: u64,
    /// `seq` of the first camera frame handed to the pipeline this cycle.
    pub first_frame_seq: u64,
    /// `seq` of the last one.
    pub last_frame_seq: u64,
    /// Camera frames handed to the pipeline this cycle (consecutive `seq`s
    /// from `first_frame_seq`; otherwise `INCOMPLETE`).
    pub frame_count: u32,
    /// The IK thread's mode as the cycle read it (`DaemonMode`).
    pub mode: u32,
    /// The IK thread's fault word as the cycle read it
    /// (`count << 8 | ErrorCode`).
    pub fault_word: u64,
    /// `seq` of the task model taken (`HAS_MODEL`).
    pub model_seq: u64,
    /// `stamp_ns` of that model (with `model_seq`, names the sample).
    pub model_stamp_ns: u64,
    /// `seq` of the setpoint the cycle published (`HAS_OUTPUT`).
    pub output_seq: u64,
    /// Motion requests taken this cycle (the newest one is below; older
    /// ones were cancelled unseen).
    pub motion_requests: u32,
    /// [`traced_motion`] kind of the newest request (`HAS_MOTION`).
    pub motion_kind: u32,
    /// Its motion id.
    pub motion_id: u64,
    /// Its path id (`PATH`).
    pub motion_path_id: u64,
    /// Its peak speed, m/s (`MOTION_HAS_SPEED`).
    pub motion_speed_m_s: f64,
    /// Its goal position, base frame, m (`CARTESIAN`).
    pub motion_position_m: [f64; 3],
    /// Its goal orientation, base frame, x y z w (`MOTION_HAS_ORIENTATION`).
    pub motion_quat_xyzw: [f64; 4],
    /// Its joint goal or posture, rad.
    pub motion_q_rad: [f64; MAX_JOINTS],
    /// [`trace_flags`] bits.
    pub flags: u32,
    /// Live time of the step (from the cycle's start, after the wake-up
    /// and the connection of peers that joined, to the step's return,
    /// before this trace is sent), µs, saturating: what
    /// re-execution compares its own step time with.
    pub step_us: u32,
    /// The IK loop's separation-monitor speed scale the step was given.
    pub speed_scale: f64,
}

impl Default for TaskCycleTrace {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            joint_state_seq: 0,
            first_frame_seq: 0,
            last_frame_seq: 0,
            frame_count: 0,
            mode: 0,
            fault_word: 0,
            model_seq: 0,
            model_stamp_ns: 0,
            output_seq: 0,
            motion_requests: 0,
            motion_kind: 0,
            motion_id: 0,
            motion_path_id: 0,
            motion_speed_m_s: 0.0,
            motion_position_m: [0.0; 3],
            motion_quat_xyzw: [0.0, 0.0, 0.0, 1.0],
            motion_q_rad: [0.0; MAX_JOINTS],
            flags: 0,
            step_us: 0,
            speed_scale: 1.0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<TaskCycleTrace>() == 248);
const _: () = assert!(core::mem::align_of::<TaskCycleTrace>() == 8);
