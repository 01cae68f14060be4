//! Replacing the task model (nominal trajectory and obstacle terms) of a
//! running [`TaskGenerator`](super::TaskGenerator) at a cycle boundary.
//!
//! A model arrives as a [`TaskModel`] (from a learner, or
//! `apprentice model push`). [`TaskGenerator::validate_model`] checks it
//! against the generator's limits and [`TaskGenerator::try_replace_model`]
//! validates and adopts it; a refused model changes nothing and its
//! [`ModelError`] says what was wrong and where (and travels in the daemon's
//! status as a [`WireRejection`], from which a client rebuilds the same
//! message with [`ModelError::from_wire`]).
//!
//! # Cost of a swap
//!
//! - The nominal trajectory is copied into the MPC's preallocated buffers
//!   ([`Mpc::set_nominal`](crate::tgp::mpc::Mpc::set_nominal): they hold
//!   `MpcConfig::max_nominal_len` = 4096 >= [`MAX_MODEL_POINTS`] samples, so
//!   a different length needs no rebuild) and its normal-plane frames are
//!   recomputed: O(points), no allocation (the point and gate buffers come
//!   from a [`ModelScratch`] allocated once, beside the generator).
//! - New obstacle terms (theta, weight or dims differ from the ones in use)
//!   need a new [`Mpc`]: the MPC has no in-place setter for its terms, so it
//!   is rebuilt with `Mpc::new` (clarabel solver set-up, a few hundred
//!   allocations, ~0.1-1 ms) and the old one is dropped. The daemon adopts a
//!   model only between tasks, at a task-cycle boundary, never inside
//!   [`TaskGenerator::step`]; the IK thread is not involved.
//!
//! Adoption stops the generator (a new [`TaskGenerator::start`] is needed)
//! and forgets the MPC warm start.
//!
//! Pure: no IPC, no OS.

use nalgebra::{Matrix2, Matrix3, Vector3};
use shm_schemas::{
    ClassDims, DmpModel, MAX_DMP_WEIGHTS_PER_DIM, MAX_MODEL_CLASSES, MAX_MODEL_POINTS,
    ModelRejection, ObstacleClassModel, TaskModel, model_point_flags,
};

use super::{TaskConfig, TaskGenerator};
use crate::tgp::mpc::{
    ClassError, GaussianTerm, Mpc, ObstacleClass, ObstacleDims, weight_for_clearance,
};

const AXES: [&str; 3] = ["x", "y", "z"];

/// Point flags this daemon understands.
const KNOWN_POINT_FLAGS: u32 = model_point_flags::WAIT;

/// Relative tolerance of the symmetry check (as the MPC's own).
const SYMMETRY_TOL: f64 = 1e-12;

/// Tolerance of the step check, m (as the setpoint validation's).
const STEP_EPS_M: f64 = 1e-9;

/// A term is raised to the required clearance only while that clearance is
/// at most this many of its planar standard deviations: beyond, the weight
/// grows as exp(need^2 / 2 sigma^2) (e^12.5 ~ 3e5 here) and the term's
/// gradient is a cliff the MPC's linearisation cannot follow.
pub const MAX_CLEARANCE_SIGMAS: f64 = 5.0;

/// Why a [`TaskModel`] was refused. Each message names the point or class
/// and the value and limit involved.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// `model_id` is 0.
    #[error("model id 0 is reserved for the built-in model; use an id > 0")]
    InvalidId,
    /// `period_ns` is not the task period.
    #[error("period_ns = {got_ns}: the nominal must be sampled at the task period, {want_ns} ns")]
    WrongPeriod {
        /// The model's period, ns.
        got_ns: u64,
        /// The generator's, ns.
        want_ns: u64,
    },
    /// Fewer than 2 points.
    #[error("point_count = {count}: a nominal trajectory needs at least 2 points")]
    TooFewPoints {
        /// `point_count`.
        count: u32,
    },
    /// More points than fit.
    #[error("point_count = {count}: at most {capacity} points fit")]
    TooManyPoints {
        /// `point_count`.
        count: u32,
        /// The capacity.
        capacity: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {point}: {} is {value}, not a finite number", AXES[*axis])]
    NonFinitePoint {
        /// Point index.
        point: usize,
        /// Axis 0..2.
        axis: usize,
        /// The value.
        value: f64,
    },
    /// A point is not strictly inside the MPC workspace box.
    #[error("point {point}: {} = {value_m} m is {} ({bound_m} m), outside the MPC workspace", AXES[*axis], side(*value_m, *bound_m))]
    OutsideWorkspace {
        /// Point index.
        point: usize,
        /// Axis 0..2.
        axis: usize,
        /// The coordinate, m.
        value_m: f64,
        /// The workspace bound it reached or crossed, m.
        bound_m: f64,
    },
    /// Consecutive points too far apart along an axis.
    #[error("point {point}: {step_m:.4} m from point {} along {}, more than the {bound_m} m per-step action bound (mpc.max_action_m)", point - 1, AXES[*axis])]
    StepTooLarge {
        /// Index of the later point.
        point: usize,
        /// Axis 0..2.
        axis: usize,
        /// The step, m.
        step_m: f64,
        /// The MPC's per-step bound on that axis, m.
        bound_m: f64,
    },
    /// Unknown point flag bits.
    #[error("point {point}: unknown point_flags bits {flags:#x} (known: WAIT = 0x1)")]
    UnknownPointFlags {
        /// Point index.
        point: usize,
        /// The flags.
        flags: u32,
    },
    /// `class_count` differs from the tracker's.
    #[error("class_count = {count}: the tracker has {expected} classes, one obstacle term each")]
    WrongClassCount {
        /// `class_count`.
        count: u32,
        /// The tracker's class count.
        expected: usize,
    },
    /// `dims` is not a [`ClassDims`].
    #[error("class {class}: dims = {dims} is neither 2 (planar) nor 3 (spatial)")]
    BadDims {
        /// Class index.
        class: usize,
        /// The value.
        dims: u32,
    },
    /// A theta entry is NaN or infinite.
    #[error("class {class}: theta_m2[{}][{}] is {value}, not a finite number", entry / 3, entry % 3)]
    ThetaNotFinite {
        /// Class index.
        class: usize,
        /// Entry 0..8, row-major.
        entry: usize,
        /// The value.
        value: f64,
    },
    /// Theta is not symmetric.
    #[error("class {class}: theta_m2 is not symmetric: [{r}][{c}] and [{c}][{r}] differ by {asymmetry_m2:.3e} m^2", r = entry / 3, c = entry % 3)]
    ThetaNotSymmetric {
        /// Class index.
        class: usize,
        /// Entry r * 3 + c.
        entry: usize,
        /// |theta_rc - theta_cr|, m^2.
        asymmetry_m2: f64,
    },
    /// Theta (its used block) is not positive definite.
    #[error(
        "class {class}: theta_m2 is not positive definite (smallest eigenvalue of its used block {min_eigenvalue_m2:.3e} m^2)"
    )]
    ThetaNotPositiveDefinite {
        /// Class index.
        class: usize,
        /// Smallest eigenvalue, m^2.
        min_eigenvalue_m2: f64,
    },
    /// The weight is negative or not finite.
    #[error("class {class}: weight = {weight} must be finite and >= 0")]
    BadWeight {
        /// Class index.
        class: usize,
        /// The weight.
        weight: f64,
    },
    /// The column height is negative or not finite.
    #[error("class {class}: top_m = {top_m} m must be finite and >= 0")]
    BadTop {
        /// Class index.
        class: usize,
        /// The column height, m.
        top_m: f64,
    },
    /// The MPC could not be set up with the new terms.
    #[error("the MPC could not be set up with the new obstacle terms (solver set-up failed)")]
    SolverSetup,
    /// The daemon has no task pipeline.
    #[error("the daemon has no task pipeline to load a model into")]
    NoPipeline,
    /// The id is not newer than the model in use or pending.
    #[error(
        "model id {id} is not newer than model {newest}, which the daemon already holds; publish a higher id"
    )]
    NotNewer {
        /// The model's id.
        id: u64,
        /// The newest id in use or pending.
        newest: u64,
    },
    /// The term cannot keep the clearance required beside its class.
    #[error(
        "class {class}: theta is too narrow (smallest planar sigma {sigma_m:.4} m) to keep the {need_m:.3} m clearance the daemon requires beside this class (radius + flange radius + margin) at a weight the MPC can use (need <= {MAX_CLEARANCE_SIGMAS} sigma)"
    )]
    ClearanceUnreachable {
        /// Class index.
        class: usize,
        /// The smallest standard deviation of theta's planar block, m.
        sigma_m: f64,
        /// The clearance required, flange centre to obstacle axis, m.
        need_m: f64,
    },
    /// The carried DMP is malformed.
    #[error("dmp.{}{}: {value} {}", .field.name(), .entry.map_or(String::new(), |e| format!("[{e}]")), .field.rule())]
    BadDmp {
        /// The field.
        field: DmpField,
        /// The entry of an array field.
        entry: Option<usize>,
        /// The value.
        value: f64,
    },
}

/// A field of [`DmpModel`], for [`ModelError::BadDmp`] (the wire index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DmpField {
    /// `weights_per_dim`.
    WeightsPerDim = 0,
    /// `execution_time_s`.
    ExecutionTime = 1,
    /// `alpha_y`.
    AlphaY = 2,
    /// `beta_y`.
    BetaY = 3,
    /// `base_p_start_m`.
    Start = 4,
    /// `base_p_goal_m`.
    Goal = 5,
    /// `weights`.
    Weights = 6,
}

impl DmpField {
    fn from_index(i: usize) -> Option<Self> {
        use DmpField as F;
        [
            F::WeightsPerDim,
            F::ExecutionTime,
            F::AlphaY,
            F::BetaY,
            F::Start,
            F::Goal,
            F::Weights,
        ]
        .get(i)
        .copied()
    }

    /// The field's name in [`DmpModel`].
    pub fn name(self) -> &'static str {
        match self {
            Self::WeightsPerDim => "weights_per_dim",
            Self::ExecutionTime => "execution_time_s",
            Self::AlphaY => "alpha_y",
            Self::BetaY => "beta_y",
            Self::Start => "base_p_start_m",
            Self::Goal => "base_p_goal_m",
            Self::Weights => "weights",
        }
    }

    fn rule(self) -> String {
        match self {
            Self::WeightsPerDim => format!("must be 0 (no DMP) or 2..={MAX_DMP_WEIGHTS_PER_DIM}"),
            Self::ExecutionTime | Self::AlphaY | Self::BetaY => "must be finite and > 0".into(),
            Self::Start | Self::Goal | Self::Weights => "must be finite".into(),
        }
    }
}

/// Checks a carried DMP (`weights_per_dim` > 0); no DMP is valid.
fn validate_dmp(d: &DmpModel) -> Result<(), ModelError> {
    let bad = |field, entry, value| {
        Err(ModelError::BadDmp {
            field,
            entry,
            value,
        })
    };
    let n = d.weights_per_dim as usize;
    if n == 0 {
        return Ok(());
    }
    if !(2..=MAX_DMP_WEIGHTS_PER_DIM).contains(&n) {
        return bad(DmpField::WeightsPerDim, None, n as f64);
    }
    for (field, v) in [
        (DmpField::ExecutionTime, d.execution_time_s),
        (DmpField::AlphaY, d.alpha_y),
        (DmpField::BetaY, d.beta_y),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return bad(field, None, v);
        }
    }
    for (field, p) in [
        (DmpField::Start, &d.base_p_start_m),
        (DmpField::Goal, &d.base_p_goal_m),
    ] {
        if let Some(a) = p.iter().position(|v| !v.is_finite()) {
            return bad(field, Some(a), p[a]);
        }
    }
    for dim in 0..3 {
        let row = &d.weights[dim * MAX_DMP_WEIGHTS_PER_DIM..dim * MAX_DMP_WEIGHTS_PER_DIM + n];
        if let Some(i) = row.iter().position(|v| !v.is_finite()) {
            return bad(
                DmpField::Weights,
                Some(dim * MAX_DMP_WEIGHTS_PER_DIM + i),
                row[i],
            );
        }
    }
    Ok(())
}

fn side(value: f64, bound: f64) -> &'static str {
    if value < bound {
        "below the lower bound"
    } else if value > bound {
        "above the upper bound"
    } else {
        "on the bound"
    }
}

/// A [`ModelError`] as the daemon's status carries it (`model_rejection`,
/// `model_rejection_index`, `_axis`, `_value`, `_limit`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WireRejection {
    /// The code.
    pub code: ModelRejection,
    /// Point or class index, -1 when none.
    pub index: i32,
    /// Axis or theta entry, -1 when none.
    pub axis: i32,
    /// The offending value.
    pub value: f64,
    /// The limit it broke.
    pub limit: f64,
}

fn idx(i: usize) -> i32 {
    i32::try_from(i).unwrap_or(i32::MAX)
}

fn uidx(i: i32) -> Option<usize> {
    usize::try_from(i).ok()
}

impl ModelError {
    /// The wire form (see [`ModelRejection`] for what each field means).
    pub fn to_wire(&self) -> WireRejection {
        let w = |code, index: Option<usize>, axis: Option<usize>, value: f64, limit: f64| {
            WireRejection {
                code,
                index: index.map_or(-1, idx),
                axis: axis.map_or(-1, idx),
                value,
                limit,
            }
        };
        use ModelRejection as R;
        match *self {
            Self::InvalidId => w(R::InvalidId, None, None, 0.0, 0.0),
            Self::WrongPeriod { got_ns, want_ns } => {
                w(R::WrongPeriod, None, None, got_ns as f64, want_ns as f64)
            }
            Self::TooFewPoints { count } => w(R::TooFewPoints, None, None, count as f64, 2.0),
            Self::TooManyPoints { count, capacity } => {
                w(R::TooManyPoints, None, None, count as f64, capacity as f64)
            }
            Self::NonFinitePoint { point, axis, value } => {
                w(R::NonFinitePoint, Some(point), Some(axis), value, 0.0)
            }
            Self::OutsideWorkspace {
                point,
                axis,
                value_m,
                bound_m,
            } => w(
                R::OutsideWorkspace,
                Some(point),
                Some(axis),
                value_m,
                bound_m,
            ),
            Self::StepTooLarge {
                point,
                axis,
                step_m,
                bound_m,
            } => w(R::StepTooLarge, Some(point), Some(axis), step_m, bound_m),
            Self::UnknownPointFlags { point, flags } => {
                w(R::UnknownPointFlags, Some(point), None, flags as f64, 0.0)
            }
            Self::WrongClassCount { count, expected } => w(
                R::WrongClassCount,
                None,
                None,
                count as f64,
                expected as f64,
            ),
            Self::BadDims { class, dims } => w(R::BadDims, Some(class), None, dims as f64, 0.0),
            Self::ThetaNotFinite {
                class,
                entry,
                value,
            } => w(R::ThetaNotFinite, Some(class), Some(entry), value, 0.0),
            Self::ThetaNotSymmetric {
                class,
                entry,
                asymmetry_m2,
            } => w(
                R::ThetaNotSymmetric,
                Some(class),
                Some(entry),
                asymmetry_m2,
                0.0,
            ),
            Self::ThetaNotPositiveDefinite {
                class,
                min_eigenvalue_m2,
            } => w(
                R::ThetaNotPositiveDefinite,
                Some(class),
                None,
                min_eigenvalue_m2,
                0.0,
            ),
            Self::BadWeight { class, weight } => w(R::BadWeight, Some(class), None, weight, 0.0),
            Self::BadTop { class, top_m } => w(R::BadTop, Some(class), None, top_m, 0.0),
            Self::SolverSetup => w(R::SolverSetup, None, None, 0.0, 0.0),
            Self::NoPipeline => w(R::NoPipeline, None, None, 0.0, 0.0),
            Self::NotNewer { id, newest } => w(R::NotNewer, None, None, id as f64, newest as f64),
            Self::BadDmp {
                field,
                entry,
                value,
            } => w(R::BadDmp, Some(field as usize), entry, value, 0.0),
            Self::ClearanceUnreachable {
                class,
                sigma_m,
                need_m,
            } => w(R::ClearanceUnreachable, Some(class), None, sigma_m, need_m),
        }
    }

    /// Rebuilds the error from its wire form (a client showing the daemon's
    /// reason); `None` for [`ModelRejection::None`] or a malformed record.
    pub fn from_wire(w: &WireRejection) -> Option<Self> {
        use ModelRejection as R;
        let index = uidx(w.index);
        let axis = uidx(w.axis).filter(|a| *a < 3);
        let entry = uidx(w.axis).filter(|a| *a < 9);
        Some(match w.code {
            R::None => return None,
            R::InvalidId => Self::InvalidId,
            R::WrongPeriod => Self::WrongPeriod {
                got_ns: w.value as u64,
                want_ns: w.limit as u64,
            },
            R::TooFewPoints => Self::TooFewPoints {
                count: w.value as u32,
            },
            R::TooManyPoints => Self::TooManyPoints {
                count: w.value as u32,
                capacity: w.limit as usize,
            },
            R::NonFinitePoint => Self::NonFinitePoint {
                point: index?,
                axis: axis?,
                value: w.value,
            },
            R::OutsideWorkspace => Self::OutsideWorkspace {
                point: index?,
                axis: axis?,
                value_m: w.value,
                bound_m: w.limit,
            },
            R::StepTooLarge => Self::StepTooLarge {
                point: index.filter(|i| *i > 0)?,
                axis: axis?,
                step_m: w.value,
                bound_m: w.limit,
            },
            R::UnknownPointFlags => Self::UnknownPointFlags {
                point: index?,
                flags: w.value as u32,
            },
            R::WrongClassCount => Self::WrongClassCount {
                count: w.value as u32,
                expected: w.limit as usize,
            },
            R::BadDims => Self::BadDims {
                class: index?,
                dims: w.value as u32,
            },
            R::ThetaNotFinite => Self::ThetaNotFinite {
                class: index?,
                entry: entry?,
                value: w.value,
            },
            R::ThetaNotSymmetric => Self::ThetaNotSymmetric {
                class: index?,
                entry: entry?,
                asymmetry_m2: w.value,
            },
            R::ThetaNotPositiveDefinite => Self::ThetaNotPositiveDefinite {
                class: index?,
                min_eigenvalue_m2: w.value,
            },
            R::BadWeight => Self::BadWeight {
                class: index?,
                weight: w.value,
            },
            R::BadTop => Self::BadTop {
                class: index?,
                top_m: w.value,
            },
            R::SolverSetup => Self::SolverSetup,
            R::NoPipeline => Self::NoPipeline,
            R::NotNewer => Self::NotNewer {
                id: w.value as u64,
                newest: w.limit as u64,
            },
            R::BadDmp => Self::BadDmp {
                field: DmpField::from_index(index?)?,
                entry: uidx(w.axis),
                value: w.value,
            },
            R::ClearanceUnreachable => Self::ClearanceUnreachable {
                class: index?,
                sigma_m: w.value,
                need_m: w.limit,
            },
        })
    }
}

/// Buffers for [`TaskGenerator::try_replace_model`], allocated once beside
/// the generator, plus the obstacle terms the generator's MPC currently
/// uses (the MPC does not expose them).
#[derive(Debug)]
pub struct ModelScratch {
    points: Vec<Vector3<f64>>,
    gates: Vec<Option<usize>>,
    classes: Vec<ObstacleClass>,
    next_classes: Vec<ObstacleClass>,
    mpc_rebuilt: bool,
    /// Per class of the last adopted model: the weight it arrived with, if
    /// the daemon raised it to keep the required clearance.
    raised_from: Vec<Option<f64>>,
}

impl ModelScratch {
    /// Scratch for a generator built from `cfg` (allocates; setup only).
    /// Use it only with that generator: it records the obstacle terms the
    /// generator's MPC was built with.
    pub fn new(cfg: &TaskConfig) -> Self {
        let mut classes = Vec::with_capacity(MAX_MODEL_CLASSES);
        classes.extend(cfg.obstacle_classes());
        Self {
            points: Vec::with_capacity(MAX_MODEL_POINTS),
            gates: Vec::with_capacity(MAX_MODEL_POINTS),
            classes,
            next_classes: Vec::with_capacity(MAX_MODEL_CLASSES),
            mpc_rebuilt: false,
            raised_from: Vec::with_capacity(MAX_MODEL_CLASSES),
        }
    }

    /// Per class of the last successful
    /// [`TaskGenerator::try_replace_model`]: `Some(weight)` if the model's
    /// term kept less than the required clearance and the daemon raised
    /// its weight from `weight` (the new one is in [`classes`](Self::classes)).
    pub fn raised_weights(&self) -> &[Option<f64>] {
        &self.raised_from
    }

    /// Whether the last successful [`TaskGenerator::try_replace_model`]
    /// rebuilt the MPC (the obstacle terms changed).
    pub fn mpc_rebuilt(&self) -> bool {
        self.mpc_rebuilt
    }

    /// The obstacle terms in use (index = class id).
    pub fn classes(&self) -> &[ObstacleClass] {
        &self.classes
    }
}

/// The MPC class a wire class describes (call after validation).
fn class_of(c: &ObstacleClassModel) -> ObstacleClass {
    ObstacleClass {
        dims: if c.dims == ClassDims::Spatial as u32 {
            ObstacleDims::Spatial
        } else {
            ObstacleDims::Planar
        },
        theta_m2: Matrix3::from_row_slice(&c.theta_m2),
        weight: c.weight,
        top_m: c.top_m,
    }
}

/// The eigenvalues of a (validated) class's planar theta block, ascending, m^2.
fn planar_variances_m2(c: &ObstacleClassModel) -> [f64; 2] {
    let t = Matrix2::new(c.theta_m2[0], c.theta_m2[1], c.theta_m2[3], c.theta_m2[4]);
    let e = t.symmetric_eigenvalues();
    [e.min(), e.max()]
}

/// The wire form of an MPC class.
pub fn class_model(c: &ObstacleClass) -> ObstacleClassModel {
    let mut theta_m2 = [0.0; 9];
    for r in 0..3 {
        for col in 0..3 {
            theta_m2[r * 3 + col] = c.theta_m2[(r, col)];
        }
    }
    ObstacleClassModel {
        theta_m2,
        weight: c.weight,
        dims: match c.dims {
            ObstacleDims::Planar => ClassDims::Planar as u32,
            ObstacleDims::Spatial => ClassDims::Spatial as u32,
        },
        reserved: 0,
        top_m: c.top_m,
    }
}

/// The task model `cfg` describes (its nominal and obstacle terms), with id
/// `model_id`; `None` if the nominal has more than [`MAX_MODEL_POINTS`]
/// points or there are more than [`MAX_MODEL_CLASSES`] terms.
pub fn task_model_from_config(cfg: &TaskConfig, model_id: u64) -> Option<Box<TaskModel>> {
    let (points, gates) = cfg.nominal();
    let classes = cfg.obstacle_classes();
    task_model_from_parts(cfg, model_id, &points, &gates, &classes)
}

/// A task model from a nominal (positions at `cfg.period_s`, base frame, m),
/// its wait gates (`Some` = hold there, as [`TaskConfig::nominal`] returns
/// them) and obstacle classes; `None` if they do not fit.
pub fn task_model_from_parts(
    cfg: &TaskConfig,
    model_id: u64,
    points: &[Vector3<f64>],
    gates: &[Option<usize>],
    classes: &[ObstacleClass],
) -> Option<Box<TaskModel>> {
    if points.len() > MAX_MODEL_POINTS || classes.len() > MAX_MODEL_CLASSES {
        return None;
    }
    let mut m = Box::<TaskModel>::default();
    m.model_id = model_id;
    m.period_ns = (cfg.period_s * 1e9).round() as u64;
    for (i, p) in points.iter().enumerate() {
        m.set_point(i, [p.x, p.y, p.z]);
        if gates.get(i).is_some_and(Option::is_some) {
            m.point_flags[i] = model_point_flags::WAIT;
        }
    }
    for (slot, c) in m.classes.iter_mut().zip(classes) {
        *slot = class_model(c);
    }
    m.point_count = points.len() as u32;
    m.class_count = classes.len() as u32;
    Some(m)
}

/// Validates one class: dims, finite, symmetric, positive definite, weight.
fn validate_class(k: usize, c: &ObstacleClassModel) -> Result<(), ModelError> {
    let dims = ClassDims::from_u32(c.dims).ok_or(ModelError::BadDims {
        class: k,
        dims: c.dims,
    })?;
    if let Some((entry, &value)) = c.theta_m2.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ModelError::ThetaNotFinite {
            class: k,
            entry,
            value,
        });
    }
    let t = Matrix3::from_row_slice(&c.theta_m2);
    let n = if dims == ClassDims::Planar { 2 } else { 3 };
    let scale = (0..n)
        .flat_map(|r| (0..n).map(move |col| (r, col)))
        .fold(0.0f64, |m, (r, col)| m.max(t[(r, col)].abs()));
    for r in 0..n {
        for col in r + 1..n {
            let d = (t[(r, col)] - t[(col, r)]).abs();
            if d > SYMMETRY_TOL * scale {
                return Err(ModelError::ThetaNotSymmetric {
                    class: k,
                    entry: r * 3 + col,
                    asymmetry_m2: d,
                });
            }
        }
    }
    let min_eig = if n == 2 {
        let t2: Matrix2<f64> = t.fixed_view::<2, 2>(0, 0).into_owned();
        t2.symmetric_eigenvalues().min()
    } else {
        t.symmetric_eigenvalues().min()
    };
    if min_eig.is_nan() || min_eig <= 0.0 {
        return Err(ModelError::ThetaNotPositiveDefinite {
            class: k,
            min_eigenvalue_m2: min_eig,
        });
    }
    if !(c.weight.is_finite() && c.weight >= 0.0) {
        return Err(ModelError::BadWeight {
            class: k,
            weight: c.weight,
        });
    }
    let top_m = c.top_m;
    if !(top_m.is_finite() && top_m >= 0.0) {
        return Err(ModelError::BadTop { class: k, top_m });
    }
    // The MPC's own check (Cholesky) is the final word.
    match GaussianTerm::new(&class_of(c)) {
        Ok(_) => Ok(()),
        Err(ClassError::NotSpd) => Err(ModelError::ThetaNotPositiveDefinite {
            class: k,
            min_eigenvalue_m2: min_eig,
        }),
        Err(ClassError::BadWeight) => Err(ModelError::BadWeight {
            class: k,
            weight: c.weight,
        }),
        Err(ClassError::BadTop) => Err(ModelError::BadTop { class: k, top_m }),
    }
}

impl TaskGenerator {
    /// Checks `model` against this generator: `model_id` > 0, `period_ns`
    /// equal to the task period, 2..=capacity points, every coordinate
    /// finite and strictly inside the MPC workspace box, consecutive points
    /// at most the MPC's per-step action bound apart along each axis, no
    /// unknown point flags, one term per tracker class, each with a valid
    /// `dims`, a finite symmetric positive-definite theta (its used block),
    /// a finite weight >= 0 and a planar sigma wide enough to keep the
    /// required clearance (see [`MAX_CLEARANCE_SIGMAS`]), and a well-formed
    /// DMP if one is carried.
    /// The first problem found is returned. (Whether the id is newer than
    /// the model in use is the caller's check: it holds the ids.)
    ///
    /// # Real-time
    /// No allocation, no lock; O(points + classes).
    pub fn validate_model(&self, model: &TaskModel) -> Result<(), ModelError> {
        if model.model_id == 0 {
            return Err(ModelError::InvalidId);
        }
        if model.period_ns != self.period_ns {
            return Err(ModelError::WrongPeriod {
                got_ns: model.period_ns,
                want_ns: self.period_ns,
            });
        }
        let count = model.point_count;
        if count < 2 {
            return Err(ModelError::TooFewPoints { count });
        }
        let capacity = MAX_MODEL_POINTS.min(self.mpc.config().max_nominal_len);
        if count as usize > capacity {
            return Err(ModelError::TooManyPoints { count, capacity });
        }
        let mut prev = [0.0; 3];
        for i in 0..count as usize {
            let p = model.point(i);
            for (axis, &v) in p.iter().enumerate() {
                if !v.is_finite() {
                    return Err(ModelError::NonFinitePoint {
                        point: i,
                        axis,
                        value: v,
                    });
                }
            }
            for (axis, &v) in p.iter().enumerate() {
                let (lo, hi) = (self.workspace_min[axis], self.workspace_max[axis]);
                if v <= lo || v >= hi {
                    return Err(ModelError::OutsideWorkspace {
                        point: i,
                        axis,
                        value_m: v,
                        bound_m: if v <= lo { lo } else { hi },
                    });
                }
            }
            if i > 0 {
                // The axis that exceeds its bound the most.
                let worst = (0..3)
                    .map(|a| (a, (p[a] - prev[a]).abs()))
                    .filter(|&(a, d)| d > self.max_action[a] + STEP_EPS_M)
                    .max_by(|x, y| {
                        (x.1 / self.max_action[x.0]).total_cmp(&(y.1 / self.max_action[y.0]))
                    });
                if let Some((axis, step_m)) = worst {
                    return Err(ModelError::StepTooLarge {
                        point: i,
                        axis,
                        step_m,
                        bound_m: self.max_action[axis],
                    });
                }
            }
            let flags = model.point_flags[i];
            if flags & !KNOWN_POINT_FLAGS != 0 {
                return Err(ModelError::UnknownPointFlags { point: i, flags });
            }
            prev = p;
        }
        let expected = self.radii_m.len();
        if model.class_count as usize != expected {
            return Err(ModelError::WrongClassCount {
                count: model.class_count,
                expected,
            });
        }
        for (k, c) in model.classes[..expected].iter().enumerate() {
            validate_class(k, c)?;
            let need_m = self.clearance_need_m[k];
            let sigma_m = planar_variances_m2(c)[0].sqrt();
            if need_m > MAX_CLEARANCE_SIGMAS * sigma_m {
                return Err(ModelError::ClearanceUnreachable {
                    class: k,
                    sigma_m,
                    need_m,
                });
            }
        }
        validate_dmp(&model.dmp)
    }

    /// Validates `model` ([`validate_model`](Self::validate_model)) and, if
    /// it passes, makes it the generator's model: the nominal trajectory,
    /// its wait points and the obstacle terms. On an error nothing changes.
    ///
    /// Call it at a cycle boundary between tasks: the generator is stopped
    /// (a new [`start`](Self::start) is needed; tracks are kept) and the
    /// MPC's warm start is forgotten. `scratch` must come from
    /// [`ModelScratch::new`] with this generator's config.
    ///
    /// # Real-time
    /// With the obstacle terms unchanged: no allocation, no lock,
    /// O(points). New terms rebuild the MPC (allocates, ~0.1-1 ms; see the
    /// module docs): not for a real-time step.
    pub fn try_replace_model(
        &mut self,
        model: &TaskModel,
        scratch: &mut ModelScratch,
    ) -> Result<(), ModelError> {
        self.validate_model(model)?;
        let n = model.point_count as usize;
        scratch.points.clear();
        for i in 0..n {
            scratch.points.push(Vector3::from(model.point(i)));
        }
        scratch.next_classes.clear();
        let classes = &model.classes[..model.class_count as usize];
        scratch.next_classes.extend(classes.iter().map(class_of));
        // The separation monitor stops the arm closer than its standstill
        // distance: a term that would lead the path inside it is raised to
        // the required clearance (validated reachable above).
        let attraction = self.mpc.config().attraction_per_m2;
        scratch.raised_from.clear();
        for (k, c) in scratch.next_classes.iter_mut().enumerate() {
            let w = weight_for_clearance(
                planar_variances_m2(&classes[k]),
                self.clearance_need_m[k],
                attraction,
            );
            if c.weight < w {
                scratch.raised_from.push(Some(c.weight));
                c.weight = w;
            } else {
                scratch.raised_from.push(None);
            }
        }
        let rebuild = scratch.next_classes != scratch.classes;
        if rebuild {
            let mut mpc = Mpc::new(self.mpc.config().clone(), &scratch.next_classes)
                .map_err(|_| ModelError::SolverSetup)?;
            mpc.set_nominal(&scratch.points)
                .map_err(|_| ModelError::SolverSetup)?;
            // The old MPC is dropped here.
            self.mpc = mpc;
            std::mem::swap(&mut scratch.classes, &mut scratch.next_classes);
        } else {
            // Validated: non-empty, within max_nominal_len, finite; an error
            // would leave the MPC unchanged.
            self.mpc
                .set_nominal(&scratch.points)
                .map_err(|_| ModelError::SolverSetup)?;
        }
        scratch.mpc_rebuilt = rebuild;
        let flags = &model.point_flags[..n];
        self.mpc.set_anchors(
            flags
                .iter()
                .enumerate()
                .filter(|(_, f)| *f & model_point_flags::WAIT != 0)
                .map(|(i, _)| i),
        );
        if self.gates.capacity() < n {
            // Once: the gates built from the config fit only its nominal;
            // the scratch's hold the capacity.
            std::mem::swap(&mut self.gates, &mut scratch.gates);
        }
        self.gates.clear();
        self.gates.extend(
            model.point_flags[..n]
                .iter()
                .enumerate()
                .map(|(i, f)| (f & model_point_flags::WAIT != 0).then_some(i)),
        );
        self.len = n;
        self.started = false;
        self.finished = false;
        self.index = 0;
        self.waited_cycles = 0;
        self.setpoint = scratch.points[0];
        Ok(())
    }

    /// Points of the nominal in use.
    pub fn nominal_len(&self) -> usize {
        self.len
    }

    /// Whether nominal index `i` holds until the setpoint arrives (a `wait`
    /// point); false past the end.
    pub fn is_wait_point(&self, i: usize) -> bool {
        self.gates.get(i).is_some_and(Option::is_some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (TaskConfig, TaskGenerator, ModelScratch) {
        let cfg = TaskConfig::embedded().unwrap();
        let g = TaskGenerator::new(&cfg).unwrap();
        let s = ModelScratch::new(&cfg);
        (cfg, g, s)
    }

    /// A straight line from the task's start, `n` points, `step` m apart in x.
    fn line(cfg: &TaskConfig, id: u64, n: usize, step: f64) -> Box<TaskModel> {
        let p0 = Vector3::from(cfg.task.waypoints[0].p_m);
        let pts: Vec<_> = (0..n)
            .map(|i| p0 + Vector3::new(step * i as f64, 0.0, 0.0))
            .collect();
        task_model_from_parts(cfg, id, &pts, &[], &cfg.obstacle_classes()).unwrap()
    }

    #[test]
    fn the_config_model_round_trips_and_is_adopted_without_rebuilding_the_mpc() {
        let (cfg, mut g, mut s) = setup();
        let m = task_model_from_config(&cfg, 3).unwrap();
        let before: Vec<_> = g.nominal().to_vec();
        g.try_replace_model(&m, &mut s).unwrap();
        assert!(!s.mpc_rebuilt());
        assert_eq!(g.nominal(), &before[..]);
        let (_, gates) = cfg.nominal();
        for (i, gate) in gates.iter().enumerate() {
            assert_eq!(g.is_wait_point(i), gate.is_some(), "point {i}");
        }
    }

    #[test]
    fn a_shorter_nominal_replaces_the_old_and_the_task_runs_to_its_end() {
        let (cfg, mut g, mut s) = setup();
        let m = line(&cfg, 9, 40, 0.004);
        g.try_replace_model(&m, &mut s).unwrap();
        assert_eq!(g.nominal_len(), 40);
        let p0 = g.nominal()[0];
        g.start(0, p0).unwrap();
        let mut now = 0;
        let mut finished = false;
        for _ in 0..200 {
            now += 20_000_000;
            let out = g.step(now);
            if out.status == super::super::TaskStatus::Finished {
                finished = true;
                assert!((out.base_p_ee_m - g.nominal()[39]).norm() < 0.006);
                break;
            }
        }
        assert!(finished);
    }

    #[test]
    fn new_thetas_rebuild_the_mpc_and_are_remembered() {
        let (cfg, mut g, mut s) = setup();
        let mut m = task_model_from_config(&cfg, 4).unwrap();
        m.classes[1].theta_m2 = [0.003, 0.0005, 0.0, 0.0005, 0.002, 0.0, 0.0, 0.0, 1.0];
        g.try_replace_model(&m, &mut s).unwrap();
        assert!(s.mpc_rebuilt());
        assert_eq!(s.classes()[1].theta_m2[(0, 1)], 0.0005);
        // The same model again: nothing to rebuild.
        g.try_replace_model(&m, &mut s).unwrap();
        assert!(!s.mpc_rebuilt());
    }

    #[test]
    fn a_term_that_would_lead_the_path_inside_the_required_clearance_is_raised_to_it() {
        let (cfg, mut g, mut s) = setup();
        let mut m = task_model_from_config(&cfg, 5).unwrap();
        // Red's learned theta of the rt test (sigmas 63 and 41 mm) with a
        // weight that deflects the path by less than its radius.
        m.classes[0].theta_m2 = [0.0036, 0.0008, 0.0, 0.0008, 0.0020, 0.0, 0.0, 0.0, 0.0004];
        m.classes[0].weight = 10.0;
        g.try_replace_model(&m, &mut s).unwrap();
        assert_eq!(s.raised_weights(), &[Some(10.0), None]);
        let need = cfg.tracker.classes[0].radius_m
            + cfg.task.flange_radius_m
            + cfg.task.min_clearance_margin_m;
        let w = s.classes()[0].weight;
        let wa = cfg.mpc.attraction_per_m2;
        for var in planar_variances_m2(&m.classes[0]) {
            let c = crate::tgp::mpc::clearance_m(var.sqrt(), w, wa).unwrap();
            assert!(c >= need - 1e-12, "clearance {c} m < {need} m");
        }
        // Blue's term keeps its own (larger) clearance: unchanged.
        assert_eq!(s.classes()[1].weight, m.classes[1].weight);
    }

    #[test]
    fn a_term_too_narrow_for_the_required_clearance_is_refused() {
        let (cfg, mut g, mut s) = setup();
        let mut m = task_model_from_config(&cfg, 6).unwrap();
        // sigma 2 cm: red needs 0.05 + 0.04 + margin > 5 sigma.
        m.classes[0].theta_m2 = [0.0004, 0.0, 0.0, 0.0, 0.0004, 0.0, 0.0, 0.0, 0.0004];
        let e = rejected(&mut g, &mut s, &m);
        assert!(
            matches!(e, ModelError::ClearanceUnreachable { class: 0, sigma_m, need_m }
                if (sigma_m - 0.02).abs() < 1e-12 && need_m > 0.1),
            "{e}"
        );
    }

    fn rejected(g: &mut TaskGenerator, s: &mut ModelScratch, m: &TaskModel) -> ModelError {
        let before: Vec<_> = g.nominal().to_vec();
        let e = g.try_replace_model(m, s).unwrap_err();
        assert_eq!(
            g.nominal(),
            &before[..],
            "a refused model changed the nominal"
        );
        // The wire form rebuilds the same message (compared as text: NaN
        // values are not equal to themselves).
        let back = ModelError::from_wire(&e.to_wire()).map(|b| b.to_string());
        assert_eq!(back, Some(e.to_string()));
        e
    }

    #[test]
    fn a_carried_dmp_is_validated_field_by_field() {
        let (cfg, mut g, mut s) = setup();
        let mut good = task_model_from_config(&cfg, 6).unwrap();
        good.dmp = DmpModel {
            execution_time_s: 2.0,
            alpha_y: 25.0,
            beta_y: 6.25,
            base_p_start_m: [0.3, 0.0, 0.5],
            base_p_goal_m: [0.4, -0.2, 0.2],
            weights_per_dim: 30,
            ..DmpModel::default()
        };
        good.dmp.weights[MAX_DMP_WEIGHTS_PER_DIM + 29] = -12.5;
        g.try_replace_model(&good, &mut s).unwrap();

        let mut m = good.clone();
        m.dmp.weights[MAX_DMP_WEIGHTS_PER_DIM + 29] = f64::NAN;
        let e = rejected(&mut g, &mut s, &m);
        assert_eq!(e.to_string(), "dmp.weights[93]: NaN must be finite");
        // Slots past weights_per_dim are not read.
        let mut m = good.clone();
        m.dmp.weights[MAX_DMP_WEIGHTS_PER_DIM + 30] = f64::NAN;
        g.validate_model(&m).unwrap();

        let mut m = good.clone();
        m.dmp.weights_per_dim = 65;
        let e = rejected(&mut g, &mut s, &m);
        assert_eq!(
            e.to_string(),
            "dmp.weights_per_dim: 65 must be 0 (no DMP) or 2..=64"
        );
        let mut m = good.clone();
        m.dmp.execution_time_s = 0.0;
        let e = rejected(&mut g, &mut s, &m);
        assert_eq!(
            e.to_string(),
            "dmp.execution_time_s: 0 must be finite and > 0"
        );
        let mut m = good.clone();
        m.dmp.base_p_goal_m[2] = f64::INFINITY;
        let e = rejected(&mut g, &mut s, &m);
        assert_eq!(e.to_string(), "dmp.base_p_goal_m[2]: inf must be finite");
        // No DMP at all is fine.
        let mut m = good.clone();
        m.dmp = DmpModel::default();
        g.validate_model(&m).unwrap();

        // The version rule's message survives the wire too.
        let e = ModelError::NotNewer { id: 4, newest: 6 };
        assert_eq!(
            ModelError::from_wire(&e.to_wire()).map(|b| b.to_string()),
            Some(e.to_string())
        );
    }

    #[test]
    fn invalid_models_are_refused_with_what_and_where() {
        let (cfg, mut g, mut s) = setup();
        let good = task_model_from_config(&cfg, 5).unwrap();

        let mut m = good.clone();
        m.base_p_nominal_m[3 * 17 + 1] = f64::NAN;
        let e = rejected(&mut g, &mut s, &m);
        assert!(
            matches!(
                e,
                ModelError::NonFinitePoint {
                    point: 17,
                    axis: 1,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().starts_with("point 17: y is NaN"), "{e}");

        let mut m = good.clone();
        let p = m.point(16);
        m.set_point(17, [p[0], p[1] + 0.03, p[2]]);
        let e = rejected(&mut g, &mut s, &m);
        assert_eq!(
            e.to_string(),
            "point 17: 0.0300 m from point 16 along y, more than the 0.011 m per-step action bound (mpc.max_action_m)"
        );

        let mut m = good.clone();
        m.set_point(0, [0.1, 0.0, 0.59]);
        let e = rejected(&mut g, &mut s, &m);
        assert!(
            e.to_string()
                .starts_with("point 0: x = 0.1 m is below the lower bound (0.2 m)"),
            "{e}"
        );

        let mut m = good.clone();
        m.point_count = 1;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::TooFewPoints { count: 1 }
        ));
        m.point_count = 5000;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::TooManyPoints {
                count: 5000,
                capacity: 2048
            }
        ));

        let mut m = good.clone();
        m.class_count = 1;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::WrongClassCount {
                count: 1,
                expected: 2
            }
        ));

        let mut m = good.clone();
        m.classes[1].theta_m2[1] = 0.001;
        let e = rejected(&mut g, &mut s, &m);
        assert!(
            matches!(
                e,
                ModelError::ThetaNotSymmetric {
                    class: 1,
                    entry: 1,
                    ..
                }
            ),
            "{e}"
        );

        let mut m = good.clone();
        m.classes[0].theta_m2 = [0.0025, 0.0, 0.0, 0.0, -0.0025, 0.0, 0.0, 0.0, 0.0];
        let e = rejected(&mut g, &mut s, &m);
        assert!(
            matches!(e, ModelError::ThetaNotPositiveDefinite { class: 0, min_eigenvalue_m2 } if min_eigenvalue_m2 < 0.0),
            "{e}"
        );
        // A planar class ignores the z row and column, a spatial one does not.
        m.classes[0].theta_m2 = [0.0025, 0.0, 0.0, 0.0, 0.0025, 0.0, 0.0, 0.0, 0.0];
        m.classes[0].dims = ClassDims::Planar as u32;
        g.validate_model(&m).unwrap();
        m.classes[0].dims = ClassDims::Spatial as u32;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::ThetaNotPositiveDefinite { class: 0, .. }
        ));
        m.classes[0].dims = 7;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::BadDims { class: 0, dims: 7 }
        ));

        let mut m = good.clone();
        m.classes[1].weight = -1.0;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::BadWeight { class: 1, .. }
        ));
        m.classes[1].weight = f64::INFINITY;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::BadWeight { class: 1, .. }
        ));

        let mut m = good.clone();
        m.classes[0].theta_m2[4] = f64::INFINITY;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::ThetaNotFinite {
                class: 0,
                entry: 4,
                ..
            }
        ));

        let mut m = good.clone();
        m.point_flags[3] = 0x4;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::UnknownPointFlags { point: 3, flags: 4 }
        ));

        let mut m = good.clone();
        m.period_ns = 10_000_000;
        assert!(matches!(
            rejected(&mut g, &mut s, &m),
            ModelError::WrongPeriod {
                got_ns: 10_000_000,
                want_ns: 20_000_000
            }
        ));

        let mut m = good;
        m.model_id = 0;
        assert_eq!(rejected(&mut g, &mut s, &m), ModelError::InvalidId);
    }
}
