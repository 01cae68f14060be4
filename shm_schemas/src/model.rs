//! The task model: the nominal trajectory and the obstacle-term covariances
//! a learner (or `apprentice model push`) hands to the daemon's task loop.
//!
//! One [`TaskModel`] sample is one complete model. The daemon validates it
//! and adopts it at a task-cycle boundary when no task is running (a model
//! arriving mid-task waits, `DaemonStatus::model_pending_id`); a refused
//! model leaves the old one in use and is reported in
//! `DaemonStatus::model_rejection` as a [`ModelRejection`].

use iceoryx2::prelude::*;

/// Capacity of [`TaskModel::base_p_nominal_m`], points (41 s at 50 Hz).
pub const MAX_MODEL_POINTS: usize = 2048;

/// Capacity of [`TaskModel::classes`] (the tracker's class limit).
pub const MAX_MODEL_CLASSES: usize = 8;

/// Capacity of [`DmpModel::weights`] per dimension.
pub const MAX_DMP_WEIGHTS_PER_DIM: usize = 64;

/// Bits of [`TaskModel::point_flags`].
pub mod model_point_flags {
    /// Hold the nominal index at this point until the setpoint is within the
    /// daemon's arrival tolerance of it (or its wait timeout passed): the
    /// `wait` of a `[[task.waypoints]]` entry, e.g. for a grasp.
    pub const WAIT: u32 = 1 << 0;
}

/// Axes an obstacle class acts on, [`ObstacleClassModel::dims`].
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClassDims {
    /// Table-plane obstacle: only base x and y; the top-left 2x2 block of
    /// `theta_m2` is used.
    Planar = 2,
    /// Full 3-D obstacle: all of `theta_m2`.
    Spatial = 3,
}

impl ClassDims {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            2 => Some(Self::Planar),
            3 => Some(Self::Spatial),
            _ => None,
        }
    }

    /// Lower-case name for humans and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Planar => "planar",
            Self::Spatial => "spatial",
        }
    }
}

/// The utility term of one obstacle class: `w exp(-0.5 d^T theta^-1 d)`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::ObstacleClassModel/2")]
pub struct ObstacleClassModel {
    /// Covariance theta, 3x3 row-major, base frame, m^2; symmetric positive
    /// definite (for a planar class: its top-left 2x2 block).
    pub theta_m2: [f64; 9],
    /// Peak value of the term (cost units; the MPC's attraction is in 1/m^2).
    pub weight: f64,
    /// [`ClassDims`] as u32.
    pub dims: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Spatial classes: height of the vertical column the term is flat
    /// along, m above the obstacle's position (its foot on the table); the
    /// term fades with theta's z variance above it. 0: a point (the Gaussian
    /// of the paper). Finite, >= 0. Planar classes ignore it.
    pub top_m: f64,
}

impl Default for ObstacleClassModel {
    fn default() -> Self {
        Self {
            theta_m2: [0.0; 9],
            weight: 0.0,
            dims: ClassDims::Planar as u32,
            reserved: 0,
            top_m: 0.0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<ObstacleClassModel>() == 96);
const _: () = assert!(core::mem::align_of::<ObstacleClassModel>() == 8);

/// The discrete DMP the learner trained on the nominal trajectory (paper
/// 002, imitation), so a peer can roll it out to another start, goal or
/// duration itself. The basis is the `movement_primitives` one: `N =
/// weights_per_dim` Gaussians with centres `exp(-alpha_z i / (N - 1) ...)`
/// on the canonical phase, `alpha_z = -ln 0.01`, overlap 0.8 (see the
/// learner's `dmp` module); the rollout needs only the fields here.
/// `weights_per_dim` = 0: the model carries no DMP (the nominal is given
/// as points only).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::DmpModel/1")]
pub struct DmpModel {
    /// Duration of the demonstrated movement tau, s (> 0 when carried).
    pub execution_time_s: f64,
    /// Transformation-system gain alpha_y, 1/s^2 scale (> 0).
    pub alpha_y: f64,
    /// Transformation-system gain beta_y (> 0).
    pub beta_y: f64,
    /// Start the DMP was trained from, base frame, m.
    pub base_p_start_m: [f64; 3],
    /// Goal the DMP was trained to, base frame, m.
    pub base_p_goal_m: [f64; 3],
    /// Forcing-term weights, `[dim * MAX_DMP_WEIGHTS_PER_DIM + i]` for dim
    /// x, y, z; the first `weights_per_dim` of each dimension are used.
    pub weights: [f64; 3 * MAX_DMP_WEIGHTS_PER_DIM],
    /// Weights in use per dimension, 0 (no DMP) or 2..=
    /// [`MAX_DMP_WEIGHTS_PER_DIM`].
    pub weights_per_dim: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl Default for DmpModel {
    fn default() -> Self {
        Self {
            execution_time_s: 0.0,
            alpha_y: 0.0,
            beta_y: 0.0,
            base_p_start_m: [0.0; 3],
            base_p_goal_m: [0.0; 3],
            weights: [0.0; 3 * MAX_DMP_WEIGHTS_PER_DIM],
            weights_per_dim: 0,
            reserved: 0,
        }
    }
}

const _: () = assert!(core::mem::size_of::<DmpModel>() == 1616);
const _: () = assert!(core::mem::align_of::<DmpModel>() == 8);

/// A complete task model: nominal trajectory, per-point flags, one
/// obstacle term per tracker class and the DMP the nominal came from.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("apprentice::TaskModel/3")]
pub struct TaskModel {
    /// CLOCK_MONOTONIC time the model was published, ns.
    pub stamp_ns: u64,
    /// Sample counter of the publisher.
    pub seq: u64,
    /// Model id chosen by the publisher, > 0 (0 names the daemon's built-in
    /// model); reported back in `DaemonStatus::model_id`.
    pub model_id: u64,
    /// Sampling period of the nominal trajectory, ns; must equal the
    /// daemon's task period (20 ms).
    pub period_ns: u64,
    /// Nominal trajectory zeta^N, base frame, m: point `i` is
    /// `[3 i], [3 i + 1], [3 i + 2]` (x, y, z); the first `point_count`
    /// points are used, one per task period.
    pub base_p_nominal_m: [f64; 3 * MAX_MODEL_POINTS],
    /// [`model_point_flags`] bits per point.
    pub point_flags: [u32; MAX_MODEL_POINTS],
    /// Obstacle term per tracker class (index = class id); the first
    /// `class_count` are used.
    pub classes: [ObstacleClassModel; MAX_MODEL_CLASSES],
    /// Points in use, 2..=[`MAX_MODEL_POINTS`].
    pub point_count: u32,
    /// Classes in use; must equal the daemon tracker's class count.
    pub class_count: u32,
    /// The DMP behind the nominal, if the publisher learned one (the daemon
    /// validates it but executes the nominal points).
    pub dmp: DmpModel,
}

impl Default for TaskModel {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            seq: 0,
            model_id: 0,
            period_ns: 0,
            base_p_nominal_m: [0.0; 3 * MAX_MODEL_POINTS],
            point_flags: [0; MAX_MODEL_POINTS],
            classes: [ObstacleClassModel::default(); MAX_MODEL_CLASSES],
            point_count: 0,
            class_count: 0,
            dmp: DmpModel::default(),
        }
    }
}

impl TaskModel {
    /// Point `i` (x, y, z), m. Panics when `i >= MAX_MODEL_POINTS`.
    pub fn point(&self, i: usize) -> [f64; 3] {
        [
            self.base_p_nominal_m[3 * i],
            self.base_p_nominal_m[3 * i + 1],
            self.base_p_nominal_m[3 * i + 2],
        ]
    }

    /// Sets point `i` (x, y, z), m. Panics when `i >= MAX_MODEL_POINTS`.
    pub fn set_point(&mut self, i: usize, p: [f64; 3]) {
        self.base_p_nominal_m[3 * i..3 * i + 3].copy_from_slice(&p);
    }
}

const _: () = assert!(core::mem::size_of::<TaskModel>() == 59768);
const _: () = assert!(core::mem::align_of::<TaskModel>() == 8);

/// Why the daemon refused a [`TaskModel`], `DaemonStatus::model_rejection`.
/// `index`, `axis`, `value` and `limit` are the status's
/// `model_rejection_index`, `_axis`, `_value` and `_limit`.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelRejection {
    /// No model was rejected yet.
    None = 0,
    /// `model_id` is 0 (reserved for the built-in model).
    InvalidId = 1,
    /// `period_ns` is not the task period (`value` = it, `limit` = the
    /// daemon's period, ns).
    WrongPeriod = 2,
    /// Fewer than 2 points (`value` = `point_count`, `limit` = 2).
    TooFewPoints = 3,
    /// More points than the capacity (`value` = `point_count`, `limit` =
    /// the capacity).
    TooManyPoints = 4,
    /// A coordinate is NaN or infinite (`index` = point, `axis`).
    NonFinitePoint = 5,
    /// A point is not strictly inside the MPC workspace box (`index` =
    /// point, `axis`, `value` = the coordinate, `limit` = the bound it
    /// crossed, m).
    OutsideWorkspace = 6,
    /// Two consecutive points are farther apart along an axis than the MPC's
    /// per-step action bound (`index` = the later point, `axis`, `value` =
    /// the step, `limit` = the bound, m).
    StepTooLarge = 7,
    /// Unknown `point_flags` bits (`index` = point, `value` = the flags).
    UnknownPointFlags = 8,
    /// `class_count` differs from the tracker's classes (`value` = it,
    /// `limit` = the tracker's count).
    WrongClassCount = 9,
    /// `dims` is not a [`ClassDims`] (`index` = class, `value` = dims).
    BadDims = 10,
    /// A theta entry is NaN or infinite (`index` = class, `axis` = entry
    /// 0..8, row-major).
    ThetaNotFinite = 11,
    /// Theta is not symmetric (`index` = class, `axis` = entry r * 3 + c,
    /// `value` = |theta_rc - theta_cr|, m^2).
    ThetaNotSymmetric = 12,
    /// Theta (its used block) is not positive definite (`index` = class,
    /// `value` = its smallest eigenvalue, m^2).
    ThetaNotPositiveDefinite = 13,
    /// The weight is negative or not finite (`index` = class, `value`).
    BadWeight = 14,
    /// The daemon could not set its MPC up with the new classes (internal).
    SolverSetup = 15,
    /// The daemon has no task pipeline to load a model into.
    NoPipeline = 16,
    /// `top_m` is negative or not finite (`index` = class, `value` = it, m).
    BadTop = 17,
    /// `model_id` is not newer than the model in use or pending (`value` =
    /// it, `limit` = the newest id the daemon holds).
    NotNewer = 18,
    /// The DMP is malformed (`index` = the field: 0 `weights_per_dim`, 1
    /// `execution_time_s`, 2 `alpha_y`, 3 `beta_y`, 4 `base_p_start_m`, 5
    /// `base_p_goal_m`, 6 `weights`; `axis` = the entry or -1, `value` =
    /// it).
    BadDmp = 19,
    /// An obstacle term cannot keep the clearance the daemon requires
    /// beside its class (radius + flange radius + the separation
    /// monitor's standstill distance) at any weight the MPC can use: its
    /// theta is too narrow (`index` = class, `value` = the smallest
    /// planar standard deviation, `limit` = the clearance, m).
    ClearanceUnreachable = 20,
}

impl ModelRejection {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::None,
            1 => Self::InvalidId,
            2 => Self::WrongPeriod,
            3 => Self::TooFewPoints,
            4 => Self::TooManyPoints,
            5 => Self::NonFinitePoint,
            6 => Self::OutsideWorkspace,
            7 => Self::StepTooLarge,
            8 => Self::UnknownPointFlags,
            9 => Self::WrongClassCount,
            10 => Self::BadDims,
            11 => Self::ThetaNotFinite,
            12 => Self::ThetaNotSymmetric,
            13 => Self::ThetaNotPositiveDefinite,
            14 => Self::BadWeight,
            15 => Self::SolverSetup,
            16 => Self::NoPipeline,
            17 => Self::BadTop,
            18 => Self::NotNewer,
            19 => Self::BadDmp,
            20 => Self::ClearanceUnreachable,
            _ => return None,
        })
    }

    /// Snake-case name for humans and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::InvalidId => "invalid_id",
            Self::WrongPeriod => "wrong_period",
            Self::TooFewPoints => "too_few_points",
            Self::TooManyPoints => "too_many_points",
            Self::NonFinitePoint => "non_finite_point",
            Self::OutsideWorkspace => "outside_workspace",
            Self::StepTooLarge => "step_too_large",
            Self::UnknownPointFlags => "unknown_point_flags",
            Self::WrongClassCount => "wrong_class_count",
            Self::BadDims => "bad_dims",
            Self::ThetaNotFinite => "theta_not_finite",
            Self::ThetaNotSymmetric => "theta_not_symmetric",
            Self::ThetaNotPositiveDefinite => "theta_not_positive_definite",
            Self::BadWeight => "bad_weight",
            Self::SolverSetup => "solver_setup",
            Self::NoPipeline => "no_pipeline",
            Self::BadTop => "bad_top",
            Self::NotNewer => "not_newer",
            Self::BadDmp => "bad_dmp",
            Self::ClearanceUnreachable => "clearance_unreachable",
        }
    }
}
