//! The simulated grasp task of the expected-deviation learner (papers 000
//! and 001): the learner sets up a trial in the simulated scene, the scene
//! reports the reward of eq. 10, and demonstration requests go to a teacher
//! (the simulated one or a person through `apprentice teach grasp`).
//!
//! A trial: the learner moves the arm to the primitive's start, publishes a
//! [`GraspTrial`] with phase `BEGIN` (the scene places the object and starts
//! watching the hand), executes the primitive as a `PosePath` through the
//! daemon, then publishes phase `CLOSE`: the scene closes the hand and
//! answers with a [`GraspOutcome`] for that `trial_id`.

use iceoryx2::prelude::*;

/// [`GraspTrial::phase`] values.
pub mod grasp_phase {
    /// Place the object and start watching the hand.
    pub const BEGIN: u32 = 1;
    /// Close the hand now and report the outcome.
    pub const CLOSE: u32 = 2;
    /// Forget the trial (the motion was refused or failed): no outcome.
    pub const ABORT: u32 = 3;
}

/// What a trial came to, [`GraspOutcome::result`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspResult {
    /// Grasped; `value_m` is the object's displacement.
    Grasped = 1,
    /// Closed beside the object; `value_m` is the distance to it.
    Missed = 2,
    /// The hand went below the table clearance at `sample_index`.
    Collision = 3,
    /// The hand left the workspace box at `sample_index`.
    Workspace = 4,
    /// The trial was closed without any hand sample (no joint state).
    NoSamples = 5,
}

impl GraspResult {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => Self::Grasped,
            2 => Self::Missed,
            3 => Self::Collision,
            4 => Self::Workspace,
            5 => Self::NoSamples,
            _ => return None,
        })
    }

    /// Lower-case name for reports (the headless mode's names).
    pub fn name(self) -> &'static str {
        match self {
            Self::Grasped => "grasped",
            Self::Missed => "missed",
            Self::Collision => "collision",
            Self::Workspace => "workspace",
            Self::NoSamples => "no_samples",
        }
    }
}

/// The scene of one trial (eq. 10's parameters).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::GraspSceneSpec/1")]
pub struct GraspSceneSpec {
    /// Object position on the table (x, y), base frame, m.
    pub object_base_p_m: [f64; 2],
    /// Object radius, m.
    pub object_radius_m: f64,
    /// Object height, m.
    pub object_height_m: f64,
    /// Table height, base frame, m.
    pub table_z_m: f64,
    /// Grasp centre minus flange position, base frame, m (the robot's hand
    /// differs from the teacher's).
    pub hand_offset_m: [f64; 3],
    /// Lowest allowed grasp-centre height above the table, m.
    pub table_clearance_m: f64,
    /// Objects nearer than this to the grasp centre are grasped, m.
    pub capture_radius_m: f64,
    /// Workspace box (grasp centre), base frame, m.
    pub workspace_min_m: [f64; 3],
    /// Workspace box (grasp centre), base frame, m.
    pub workspace_max_m: [f64; 3],
}

const _: () = assert!(core::mem::size_of::<GraspSceneSpec>() == 128);

/// Learner -> scene: set up, close or abort a trial.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::GraspTrial/1")]
pub struct GraspTrial {
    /// CLOCK_MONOTONIC time, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// The learner's trial id (> 0).
    pub trial_id: u64,
    /// [`grasp_phase`] value.
    pub phase: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The scene (read at `BEGIN`).
    pub scene: GraspSceneSpec,
}

const _: () = assert!(core::mem::size_of::<GraspTrial>() == 160);

/// Scene -> learner: the reward of a closed trial.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::GraspOutcome/1")]
pub struct GraspOutcome {
    /// CLOCK_MONOTONIC time, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// The trial this answers.
    pub trial_id: u64,
    /// Eq. 10: 1 - displacement, 0 missed, -1 collision or workspace.
    pub reward: f64,
    /// Displacement (grasped) or distance (missed), m.
    pub value_m: f64,
    /// Grasp centre when the hand closed, base frame, m.
    pub grasp_base_p_m: [f64; 3],
    /// Hand samples (joint states) watched during the trial.
    pub samples: u64,
    /// [`GraspResult`] as u32.
    pub result: u32,
    /// The sample at which a collision or workspace failure happened.
    pub sample_index: u32,
}

const _: () = assert!(core::mem::size_of::<GraspOutcome>() == 80);

/// Samples in a [`GraspDemonstration`]: 10.24 s at 100 Hz.
pub const MAX_DEMO_SAMPLES: usize = 1024;

/// Learner -> teachers: please demonstrate a grasp of an object here.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::DemoRequest/1")]
pub struct DemoRequest {
    /// CLOCK_MONOTONIC time, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher (a repeated request keeps its id).
    pub seq: u64,
    /// The learner's request id (> 0); the answer echoes it.
    pub request_id: u64,
    /// The robot's object (x, y), base frame, m.
    pub object_base_p_m: [f64; 2],
    /// The trial that asks, for the log.
    pub trial: u64,
    /// The decision's indicator: the expected degraded value of the best
    /// known action (NaN with no successful trial yet).
    pub degraded_value: f64,
    /// Seed for a simulated teacher's noise (the headless mode's, so both
    /// modes imitate the same demonstration); a person ignores it.
    pub teacher_seed: u64,
}

const _: () = assert!(core::mem::size_of::<DemoRequest>() == 64);

/// One sample of a demonstrated hand trajectory.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("apprentice::DemoSample/1")]
pub struct DemoSample {
    /// Time from the demonstration's start, s.
    pub t_s: f64,
    /// Hand position, base frame, m.
    pub base_p_m: [f64; 3],
    /// Hand opening, 0 (closed) to 1 (open).
    pub opening: f64,
}

const _: () = assert!(core::mem::size_of::<DemoSample>() == 40);

/// [`GraspDemonstration::status`] values.
pub mod demo_status {
    /// `samples` hold the demonstration.
    pub const OK: u32 = 0;
    /// The teacher declined; the learner practises instead.
    pub const DECLINED: u32 = 1;
}

/// Teacher -> learner: a demonstrated grasp.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::GraspDemonstration/1")]
pub struct GraspDemonstration {
    /// CLOCK_MONOTONIC time, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// The request this answers.
    pub request_id: u64,
    /// Samples in use.
    pub sample_count: u32,
    /// [`demo_status`] value.
    pub status: u32,
    /// The trajectory, times increasing.
    pub samples: [DemoSample; MAX_DEMO_SAMPLES],
}

impl Default for GraspDemonstration {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            request_id: 0,
            sample_count: 0,
            status: demo_status::OK,
            samples: [DemoSample::default(); MAX_DEMO_SAMPLES],
        }
    }
}

impl GraspDemonstration {
    /// The samples in use (clamped to the slots).
    pub fn samples_in_use(&self) -> &[DemoSample] {
        &self.samples[..(self.sample_count as usize).min(MAX_DEMO_SAMPLES)]
    }
}

const _: () = assert!(core::mem::size_of::<GraspDemonstration>() == 32 + 40 * MAX_DEMO_SAMPLES);
