//! Model-predictive task generation over the cotangent space of the nominal
//! trajectory (paper 002, sections 4-5, eq. 1-3 and 5-7).
//!
//! # Formulation
//!
//! At cycle `k` the MPC plans the `H = t_p + 1` positions
//! `x_t = x(k+t)`, `t = 0..t_p`; `x_0` is the next task-space setpoint and
//! `x_{-1}` is the current (planned) end-effector position. Each point is
//! restricted to the normal plane of the nominal trajectory zeta^N at its
//! index ([`frame`]):
//!
//! ```text
//! x_t = zeta_{k+t} + n1_{k+t} u_{t,0} + n2_{k+t} u_{t,1} = zeta_t + B_t u_t,  u_t in R^2
//! ```
//!
//! (indices past the end of zeta^N hold its last sample). The decision
//! vector is `u = (u_0, .., u_{t_p})`, 2 H values. The cost is the utility
//! function of eq. 3 summed over the horizon, feedback (eq. 5) at `t = 0`
//! and feed-forward (eq. 6) for `t >= 1`, plus a smoothness term:
//!
//! ```text
//! f(u) = sum_t [ w_a |x_t - zeta_t|^2                                  (attraction, eq. 1)
//!              + w_s |(x_t - x_{t-1}) - (zeta_t - zeta_{t-1})|^2         (action smoothness)
//!              + sum_j G_j(x_t, y_hat_{j,0})              for t = 0     (feedback, eq. 5)
//!              + sum_j 1/n_s sum_s G_j(x_t, y~_{j,t,s})   for t >= 1    (feed-forward, eq. 6) ]
//! G_j(x, y) = w_j exp(-0.5 (x - y)^T P^T theta_j^-1 P (x - y))            ([`utility`])
//! ```
//!
//! with `zeta_{-1} = zeta_{k-1}` (the smoothness term compares each action
//! with the nominal action, so the nominal trajectory itself costs zero and
//! a deviation decays back to it). Unlike eq. 6 the attraction is applied at
//! every horizon step, otherwise the future points would be unbounded in
//! the cost. Constraints (eq. 7), for every `t`:
//!
//! ```text
//! a_t = x_t - x_{t-1},   |a_{t,i}| <= a_max_i - margin        (action, per axis)
//! lo_i + margin <= x_{t,i} <= hi_i - margin                   (workspace box)
//! |u_{t,c}| <= d_max                                          (deviation box)
//! ```
//!
//! # Convexification (SQP)
//!
//! Each iteration solves, at the iterate `u`, the QP in the step `D`
//!
//! ```text
//! min 0.5 D^T P D + grad f(u)^T D   s.t. constraints at u + D,  |D| <= r (trust region)
//! ```
//!
//! The attraction and smoothness terms are quadratic and enter `P` exactly
//! (block tridiagonal, 2x2 blocks). For the Gaussian terms the exact Hessian
//! `g (S d)(S d)^T - g S` is indefinite near an obstacle, so per horizon
//! step the 2x2 block `2 w_a I + B_t^T (sum of obstacle Hessians) B_t` is
//! projected onto the PSD cone (eigenvalues clamped to a tiny positive
//! floor). The sum, not each term, is projected: the attraction's
//! curvature cancels part of the obstacle's negative curvature, so the model
//! stays as close to the true Hessian as convexity allows, and where the
//! true Hessian is PSD (outside the obstacle's core) the model is exact
//! Newton. `P` is therefore PSD and every QP is convex. Directions where the
//! curvature was clamped are bounded by the trust-region box (`[I; -I]`
//! rows merged with the deviation box: one row pair per variable, the
//! tighter of the two bounds). A backtracking line search on the true cost
//! (`alpha = 1, 1/2, 1/4`) keeps the iterate feasible (convex combination
//! of two feasible points) and the cost decreasing. An infeasible iterate
//! (warm start after a disturbance) drops the trust region for that
//! iteration and takes the full step to feasibility.
//!
//! # Solving the QP
//!
//! P is positive definite (the attraction and the smoothness keep it so
//! after the projection), so three exact paths, cheapest first:
//!
//! 1. the unconstrained Newton step `-P^-1 grad` by block elimination of
//!    the block tridiagonal P (O(H)); when it satisfies every row it is the
//!    QP's solution ([`MpcConfig::newton_shortcut`]);
//! 2. otherwise the dense dual active-set method of Goldfarb and Idnani
//!    (as in quadprog), which starts from that same minimiser and adds the
//!    violated rows one at a time: the QPs have a few active rows (action
//!    bounds while swerving, the trust region near an obstacle's core) out
//!    of 256, so it costs a few microseconds ([`MpcConfig::active_set_qp`]);
//! 3. clarabel, when the active-set method gives up (not numerically
//!    positive definite, infeasible, iteration limit); it also decides
//!    infeasibility. Its workspace rows (6 per step) are needed only near
//!    the workspace boundary: when none of them can bind anywhere inside
//!    the step's box (checked exactly per row from the box bounds, see
//!    [`MpcConfig::drop_slack_workspace_rows`]) a second, smaller instance
//!    without them solves the QP (160 instead of 256 rows for `t_p = 15`).
//!
//! # Real-time iteration
//!
//! Both clarabel instances are built once in [`Mpc::new`] with their full
//! sparsity patterns (structural zeros stored, presolve off), solved once
//! there (clarabel builds its timer maps on the first solve), and updated in
//! place with `update_P`/`update_q`/`update_A`/`update_b` (`A` once per
//! cycle and instance, the rest per solve). Each cycle warm starts from the
//! previous solution shifted by one step and runs one SQP iteration, a
//! further one (up to [`MpcConfig::sqp_iterations`]) only while the last
//! step was larger than [`MpcConfig::sqp_continue_step_m`] (the plan keeps
//! improving over the following cycles). When an obstacle sits near the
//! nominal path and the warm start has not yet chosen a side, two initial
//! guesses, one deviating to each side, are iterated and the cheaper is
//! kept, so an obstacle exactly on the path (where the gradient in the
//! normal plane vanishes: a saddle) cannot stall the plan in front of it.
//! For a column obstacle (a spatial class with a height, see
//! [`utility`]) a third guess passes over its top: beside a column the term
//! has no vertical gradient, so no local step would find that way.
//!
//! The Gaussian terms are evaluated once per iterate: the linearisation
//! also yields the iterate's exact cost (same terms, same summation order
//! as the line search), and per-cycle obstacle means are computed once.
//! The bench `tgp` measures every choice (`ablation_*` keys).
//!
//! Pure: no IPC, no OS.

mod active_set;
mod config;
pub mod frame;
mod qp;
pub mod utility;

use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder, IPSolver, SolverStatus};
use nalgebra::{Matrix2, Vector2, Vector3};

use active_set::{DualActiveSet, DualQpFailure, SparseRow};
pub use config::{MpcConfig, QpTolerances};
pub use frame::NormalFrame;
use qp::{Layout, Qp, fill_a, p_pattern};
pub use utility::{
    ClassError, GaussianTerm, ObstacleClass, ObstacleDims, ObstaclesFull, PredictedObstacles,
    clearance_m, weight_for_clearance,
};

/// Action rows per horizon step (3 axes, both signs).
const ACTION_ROWS: usize = 6;
/// Workspace rows per horizon step (3 axes, both signs).
const WORKSPACE_ROWS: usize = 6;
/// Box rows per horizon step (2 coordinates, both signs).
const BOX_ROWS: usize = 4;
/// Rows per step of the full layout, the order [`Mpc::fill_b`] computes.
const FULL_ROWS_PER_STEP: usize = ACTION_ROWS + WORKSPACE_ROWS + BOX_ROWS;
/// Floor of the projected curvature, relative to `2 w_a`.
const CURVATURE_FLOOR: f64 = 1e-9;
/// A gradient below this (cost units per m) counts as stationary.
const GRADIENT_ZERO: f64 = 1e-12;

/// Setup errors.
#[derive(Debug, thiserror::Error)]
pub enum MpcError {
    /// A configuration value is out of range.
    #[error("invalid MPC config: {field} = {value}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value, formatted.
        value: String,
    },
    /// An obstacle class is invalid.
    #[error("obstacle class {index}: {source}")]
    Class {
        /// Class id.
        index: usize,
        /// What is wrong.
        #[source]
        source: ClassError,
    },
    /// The nominal trajectory is empty, too long or not finite.
    #[error("nominal trajectory: {0}")]
    Nominal(&'static str),
    /// clarabel rejected the problem set-up.
    #[error("QP solver set-up: {0}")]
    Solver(String),
}

/// Outcome of one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcStatus {
    /// The SQP converged (last step below the tolerance); the plan is valid.
    Solved,
    /// The iteration budget ran out first (the usual case with real-time
    /// iteration while avoiding); the plan is valid and improves next cycle.
    MaxIterations,
    /// No valid plan: [`Mpc::plan`] holds the last good plan, shifted.
    Failed(MpcFailure),
}

impl MpcStatus {
    /// True when the plan was computed this cycle.
    pub fn is_ok(&self) -> bool {
        !matches!(self, MpcStatus::Failed(_))
    }
}

/// Why a cycle failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcFailure {
    /// [`Mpc::set_nominal`] was not called.
    NoNominal,
    /// Input shape, class id or a non-finite value.
    BadInput,
    /// The constraints cannot be met (e.g. the nominal itself leaves the
    /// workspace or exceeds the action bound).
    Infeasible,
    /// clarabel reported a numerical error.
    Numerical,
    /// The computed plan did not pass validation.
    InvalidPlan,
}

/// Statistics of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcOutcome {
    /// Status.
    pub status: MpcStatus,
    /// True cost f(u) of the plan.
    pub cost: f64,
    /// SQP iterations run (both candidates counted).
    pub sqp_iterations: u32,
    /// Total clarabel interior-point iterations.
    pub qp_iterations: u32,
    /// clarabel QP solves.
    pub qp_solves: u32,
    /// QP solves without the workspace rows (they could not bind).
    pub reduced_qp_solves: u32,
    /// QPs solved by the unconstrained Newton step (no clarabel solve).
    pub newton_steps: u32,
    /// QPs solved by the dual active-set method (no clarabel solve).
    pub active_set_solves: u32,
    /// Rows added or dropped by the dual active-set method.
    pub active_set_iterations: u32,
    /// QPs the dual active-set method gave up on (clarabel solved them).
    pub active_set_fallbacks: u32,
    /// True when the two-sided evaluation ran this cycle.
    pub sides_evaluated: bool,
}

/// How one SQP run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SqpEnd {
    /// Stationary, no descent step, or a step below the tolerance.
    Converged,
    /// The real-time iteration's cut-off: a small step, the next cycle
    /// goes on from here.
    RealTime,
    /// The iteration budget ran out.
    Budget,
}

impl SqpEnd {
    fn status(self) -> MpcStatus {
        match self {
            Self::Converged => MpcStatus::Solved,
            Self::RealTime | Self::Budget => MpcStatus::MaxIterations,
        }
    }
}

/// Inputs of one cycle.
#[derive(Debug, Clone, Copy)]
pub struct MpcInput<'a> {
    /// Nominal index of the first planned point `x(k)`.
    pub index: usize,
    /// Current (planned) end-effector position `x(k-1)`, base frame, m.
    pub current_m: Vector3<f64>,
    /// Filtered and predicted obstacles.
    pub obstacles: &'a PredictedObstacles,
}

/// The MPC: solvers, buffers and warm-start state. Lifecycle: `new` ->
/// `set_nominal` -> `step` per cycle.
pub struct Mpc {
    cfg: MpcConfig,
    terms: Vec<GaussianTerm>,
    nominal: Vec<Vector3<f64>>,
    frames: Vec<NormalFrame>,
    h: usize,
    full: Qp,
    reduced: Option<Qp>,
    p_vals: Vec<f64>,
    /// P in 2x2 blocks: diagonal block of step t, and the coupling block
    /// `P[(t-1, .), (t, .)]` (index t, unused at 0).
    p_diag: Vec<Matrix2<f64>>,
    p_off: Vec<Matrix2<f64>>,
    /// Block elimination scratch of the Newton step.
    schur_inv: Vec<Matrix2<f64>>,
    schur_rhs: Vec<Vector2<f64>>,
    /// The dual active-set solver, P dense (column-major) and the rows.
    dual: DualActiveSet,
    p_dense: Vec<f64>,
    rows: Vec<SparseRow>,
    q: Vec<f64>,
    /// Constraint right-hand sides at the iterate in the full layout,
    /// without the trust region (see `fill_b`).
    b_full: Vec<f64>,
    /// Cycle counter (1 after the first `prepare`).
    cycle: u64,
    // Per-cycle data.
    zeta: Vec<Vector3<f64>>,
    basis: Vec<NormalFrame>,
    prev_dev: Vector3<f64>,
    current: Vector3<f64>,
    /// Mean obstacle position per obstacle and step, index `j h + t`.
    means: Vec<Vector3<f64>>,
    /// Term value at the nominal point per obstacle and step, `j h + t`.
    influence: Vec<f64>,
    /// Per-step lift of the over-the-column guess, m (`seed_over`).
    lift: Vec<f64>,
    /// Attraction multiplier per nominal point (`set_anchors`).
    anchor_scale: Vec<f64>,
    /// Attraction weight per horizon step this cycle, 1/m^2.
    wa_t: Vec<f64>,
    // Iterates.
    u: Vec<f64>,
    /// Exact cost f(u) of `u` (set by `sqp`).
    u_cost: f64,
    u_trial: Vec<f64>,
    u_best: Vec<f64>,
    u_ws: Vec<f64>,
    delta: Vec<f64>,
    // Plans.
    plan: Vec<Vector3<f64>>,
    good: Vec<Vector3<f64>>,
    has_good: bool,
    last_index: Option<usize>,
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("cfg", &self.cfg)
            .field("horizon_points", &self.h)
            .finish_non_exhaustive()
    }
}

/// The most SQP iterations a task period may run
/// ([`MpcConfig::sqp_iterations`]; `bench/` measures 1 to 10).
pub const MAX_SQP_ITERATIONS: usize = 20;

fn bad(field: &'static str, value: impl std::fmt::Debug) -> MpcError {
    MpcError::Config {
        field,
        value: format!("{value:?}"),
    }
}

/// Projects the symmetric 2x2 matrix `m` onto `{M : M >= floor I}` in the
/// Frobenius norm (eigenvalues clamped to `floor`), in closed form:
/// `M - l2 I = (l1 - l2) P1` with `P1` the projector onto the eigenvector
/// of the larger eigenvalue `l1`.
fn project_psd(m: &Matrix2<f64>, floor: f64) -> Matrix2<f64> {
    let (a, b, d) = (m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]);
    let mid = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let (l1, l2) = (mid + r, mid - r);
    if l2 >= floor {
        return Matrix2::new(a, b, b, d);
    }
    if l1 <= floor || r <= 0.0 {
        return Matrix2::identity() * floor;
    }
    // P1 = (M - l2 I) / (l1 - l2), l1 - l2 = 2 r.
    let s = (l1 - floor) / (2.0 * r);
    Matrix2::new(floor + s * (a - l2), s * b, s * b, floor + s * (d - l2))
}

impl Mpc {
    /// Builds the solvers (full sparsity patterns) and all buffers.
    /// `classes[i]` is obstacle class id `i`.
    pub fn new(cfg: MpcConfig, classes: &[ObstacleClass]) -> Result<Self, MpcError> {
        cfg.validate()?;
        let qp = cfg.qp;
        let terms = classes
            .iter()
            .enumerate()
            .map(|(index, c)| {
                GaussianTerm::new(c).map_err(|source| MpcError::Class { index, source })
            })
            .collect::<Result<Vec<_>, _>>()?;

        let h = cfg.horizon_steps + 1;
        let n = 2 * h;
        let p = p_pattern(h);
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            // Equilibration is computed once from the set-up data and
            // reapplied on every update; the set-up values are placeholders
            // (the problem is well scaled anyway: m and 1/m^2 weights).
            .equilibrate_enable(qp.equilibrate)
            .tol_gap_abs(qp.gap_abs)
            .tol_gap_rel(qp.gap_rel)
            .tol_feas(qp.feas)
            .tol_ktratio(qp.ktratio)
            .max_iter(qp.max_iter)
            .iterative_refinement_enable(qp.refinement_steps > 0)
            .iterative_refinement_max_iter(qp.refinement_steps.max(1))
            .static_regularization_constant(qp.static_regularization)
            .build()
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        let full = Qp::new(h, Layout::Full, &p, &settings)?;
        let reduced = if cfg.drop_slack_workspace_rows {
            Some(Qp::new(h, Layout::Reduced, &p, &settings)?)
        } else {
            None
        };
        let frame0 = NormalFrame {
            tangent: Vector3::x(),
            n1: Vector3::y(),
            n2: Vector3::z(),
        };
        let per_obstacle = cfg.max_obstacles * h;
        Ok(Self {
            nominal: Vec::with_capacity(cfg.max_nominal_len),
            frames: Vec::with_capacity(cfg.max_nominal_len),
            terms,
            h,
            full,
            reduced,
            p_vals: p.nzval.clone(),
            p_diag: vec![Matrix2::zeros(); h],
            p_off: vec![Matrix2::zeros(); h],
            schur_inv: vec![Matrix2::zeros(); h],
            schur_rhs: vec![Vector2::zeros(); h],
            dual: DualActiveSet::new(n, FULL_ROWS_PER_STEP * h),
            p_dense: vec![0.0; n * n],
            rows: Vec::with_capacity(FULL_ROWS_PER_STEP * h),
            q: vec![0.0; n],
            b_full: vec![0.0; FULL_ROWS_PER_STEP * h],
            cycle: 0,
            zeta: vec![Vector3::zeros(); h],
            basis: vec![frame0; h],
            prev_dev: Vector3::zeros(),
            current: Vector3::zeros(),
            means: vec![Vector3::zeros(); per_obstacle],
            influence: vec![0.0; per_obstacle],
            lift: vec![0.0; h],
            anchor_scale: Vec::with_capacity(cfg.max_nominal_len),
            wa_t: vec![cfg.attraction_per_m2; h],
            u: vec![0.0; n],
            u_cost: f64::NAN,
            u_trial: vec![0.0; n],
            u_best: vec![0.0; n],
            u_ws: vec![0.0; n],
            delta: vec![0.0; n],
            plan: vec![Vector3::zeros(); h],
            good: vec![Vector3::zeros(); h],
            has_good: false,
            last_index: None,
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// An obstacle buffer shaped for this MPC (setup; allocates).
    pub fn obstacle_buffer(&self, samples_per_step: usize) -> PredictedObstacles {
        PredictedObstacles::new(
            self.cfg.max_obstacles,
            self.cfg.horizon_steps,
            samples_per_step,
        )
    }

    /// Sets the nominal trajectory zeta^N (positions at the task period,
    /// base frame, m) and computes its normal-plane frames. Resets the warm
    /// start and the last good plan.
    ///
    /// # Real-time
    /// No allocation (buffers hold `max_nominal_len` samples), O(len).
    pub fn set_nominal(&mut self, points: &[Vector3<f64>]) -> Result<(), MpcError> {
        if points.is_empty() {
            return Err(MpcError::Nominal("empty"));
        }
        if points.len() > self.cfg.max_nominal_len {
            return Err(MpcError::Nominal("longer than max_nominal_len"));
        }
        if !points.iter().all(|p| p.iter().all(|v| v.is_finite())) {
            return Err(MpcError::Nominal("not finite"));
        }
        self.nominal.clear();
        self.nominal.extend_from_slice(points);
        self.anchor_scale.clear();
        self.anchor_scale.resize(points.len(), 1.0);
        frame::compute_frames(points, &self.cfg.fallback_tangent, &mut self.frames);
        self.reset();
        Ok(())
    }

    /// Marks the nominal points at `anchors` (indices; out-of-range ones are
    /// ignored) as places the task needs exactly, a grasp or a release:
    /// within [`MpcConfig::anchor_radius_m`] of one the attraction rises
    /// linearly to [`MpcConfig::anchor_attraction_scale`] times w_a at it,
    /// so an obstacle held beside the object bends the approach less (beyond
    /// the paper, whose attraction is uniform; in GP terms the demonstrations
    /// agree there). Replaces earlier anchors; `set_nominal` clears them.
    ///
    /// # Real-time
    /// No allocation, O(len x anchors).
    pub fn set_anchors(&mut self, anchors: impl Iterator<Item = usize> + Clone) {
        let (scale, radius) = (self.cfg.anchor_attraction_scale, self.cfg.anchor_radius_m);
        for (i, p) in self.nominal.iter().enumerate() {
            let d = anchors
                .clone()
                .filter_map(|a| self.nominal.get(a))
                .map(|a| (p - a).norm())
                .fold(f64::INFINITY, f64::min);
            self.anchor_scale[i] = 1.0 + (scale - 1.0) * (1.0 - d / radius).max(0.0);
        }
    }

    /// Attraction multiplier per nominal point (1 away from anchors).
    pub fn anchor_scale(&self) -> &[f64] {
        &self.anchor_scale
    }

    /// The nominal trajectory.
    pub fn nominal(&self) -> &[Vector3<f64>] {
        &self.nominal
    }

    /// Normal-plane frame at nominal index `i` (clamped to the end).
    pub fn frame(&self, i: usize) -> &NormalFrame {
        &self.frames[i.min(self.frames.len().saturating_sub(1))]
    }

    /// Forgets the warm start (the next cycle starts cold, on the nominal)
    /// and the last good plan.
    pub fn reset(&mut self) {
        self.last_index = None;
        self.has_good = false;
        self.u.fill(0.0);
    }

    /// The plan of the last cycle: `t_p + 1` positions, the first is the
    /// next setpoint. After a failure this is [`last_good_plan`](Self::last_good_plan).
    pub fn plan(&self) -> &[Vector3<f64>] {
        &self.plan
    }

    /// The last valid plan, shifted by one step per cycle since it was
    /// computed (the last point is held). `None` before the first success.
    pub fn last_good_plan(&self) -> Option<&[Vector3<f64>]> {
        self.has_good.then_some(&self.good[..])
    }

    /// Normal-plane coordinates of the plan, `(u_{t,0}, u_{t,1})` per step.
    pub fn deviations(&self) -> &[f64] {
        &self.u
    }

    /// Runs one MPC cycle.
    ///
    /// # Real-time
    /// No allocation in this crate's code (a clarabel solve, the fallback,
    /// allocates one timer map, see tests/daemon/mpc.rs and `rt::alloc_counter`),
    /// no lock, no syscall. Bounded: at most `2 (4 p + sqp_iterations - p)`
    /// QPs, `p` = `side_probe_iterations` (0: `sqp_iterations`): the
    /// previous plan, two sides and over the columns probed with `p`
    /// iterations each, the winner the rest, each iteration possibly
    /// retried without the trust region; each QP at most `8 (t_p + 1)`
    /// active-set iterations and one clarabel solve.
    pub fn step(&mut self, input: &MpcInput<'_>) -> MpcOutcome {
        self.step_with(input, None)
    }

    /// [`step`](Self::step) from the warm start `u_start` (normal-plane
    /// deviations, `2 (t_p + 1)` values, clamped to the deviation bound)
    /// instead of the previous solution shifted: to re-solve a recorded
    /// problem (bench `tgp`). `None` if `u_start` has the wrong length.
    pub fn step_from(&mut self, input: &MpcInput<'_>, u_start: &[f64]) -> Option<MpcOutcome> {
        (u_start.len() == 2 * self.h).then(|| self.step_with(input, Some(u_start)))
    }

    fn step_with(&mut self, input: &MpcInput<'_>, u_start: Option<&[f64]>) -> MpcOutcome {
        let mut out = MpcOutcome {
            status: MpcStatus::Solved,
            cost: f64::NAN,
            sqp_iterations: 0,
            qp_iterations: 0,
            qp_solves: 0,
            reduced_qp_solves: 0,
            newton_steps: 0,
            active_set_solves: 0,
            active_set_iterations: 0,
            active_set_fallbacks: 0,
            sides_evaluated: false,
        };
        if let Err(f) = self.prepare(input) {
            return self.fail(out, f);
        }
        let obs = input.obstacles;
        // Warm start: previous solution shifted by the index advance.
        let warm = match self.last_index {
            Some(last) if input.index >= last && input.index - last <= self.h => input.index - last,
            _ => self.h,
        };
        let n = 2 * self.h;
        for i in 0..n {
            let src = i + 2 * warm;
            self.u_ws[i] = if let Some(u) = u_start {
                u[i]
            } else if warm == self.h {
                0.0
            } else if src < n {
                self.u[src]
            } else {
                self.u[n - 2 + (i % 2)]
            };
        }
        let dmax = self.cfg.max_deviation_m;
        for v in &mut self.u_ws {
            *v = v.clamp(-dmax, dmax);
        }

        let side = if self.cfg.both_sides {
            self.side_candidate(obs)
        } else {
            None
        };
        let full = self.cfg.sqp_iterations;
        let result = match side {
            None => {
                self.u.copy_from_slice(&self.u_ws);
                self.sqp(obs, &mut out, full)
            }
            Some((j, e3)) => {
                out.sides_evaluated = true;
                // Each candidate gets `side_probe_iterations` of the budget
                // and only the winner the rest: the candidates' full runs
                // were the task loop's slowest cycles (bench `tgp`,
                // `worst_mpc_path`), and one iteration already ranks them
                // (`ablation_side_probe_*`).
                let probe = match self.cfg.side_probe_iterations {
                    0 => full,
                    p => p.min(full),
                };
                // (cost compared, true cost, result) of the best so far.
                let mut best: Option<(f64, f64, Result<SqpEnd, MpcFailure>)> = None;
                // The incumbent (the previous plan, when there is one) is a
                // candidate too, and another must beat it by the hysteresis:
                // without it the plan flips between passing beside and over
                // from cycle to cycle while the costs are close, faster
                // than an arm follows (seen through the real processes).
                let incumbent = self.cfg.switch_hysteresis > 0.0 && warm < self.h;
                // 2: the incumbent; +1, -1: either side of obstacle j;
                // 0: over the columns.
                for kind in [2.0, 1.0, -1.0, 0.0] {
                    if kind == 2.0 {
                        if !incumbent {
                            continue;
                        }
                        self.u.copy_from_slice(&self.u_ws);
                    } else if kind == 0.0 {
                        if !self.cfg.over_columns || !self.seed_over(obs) {
                            continue;
                        }
                    } else {
                        self.seed_side(obs, j, &e3, kind);
                    }
                    let r = self.sqp(obs, &mut out, probe);
                    if r.is_ok() {
                        let c = self.u_cost;
                        let compared = if kind == 2.0 {
                            c - self.cfg.switch_hysteresis * c.abs()
                        } else {
                            c
                        };
                        if best.as_ref().is_none_or(|(bc, _, _)| compared < *bc) {
                            best = Some((compared, c, r));
                            self.u_best.copy_from_slice(&self.u);
                        }
                    } else if best.is_none() && kind == -1.0 {
                        best = Some((f64::INFINITY, f64::INFINITY, r));
                    }
                }
                match best {
                    Some((_, c, r)) if c.is_finite() => {
                        self.u.copy_from_slice(&self.u_best);
                        self.u_cost = c;
                        if r == Ok(SqpEnd::Budget) && full > probe {
                            self.sqp(obs, &mut out, full - probe)
                        } else {
                            r
                        }
                    }
                    Some((_, _, r)) => r,
                    None => Err(MpcFailure::Numerical),
                }
            }
        };
        match result.map(SqpEnd::status) {
            Ok(status) => {
                self.fill_plan();
                if !self.plan_is_valid() {
                    return self.fail(out, MpcFailure::InvalidPlan);
                }
                out.status = status;
                out.cost = self.u_cost;
                self.good.copy_from_slice(&self.plan);
                self.has_good = true;
                self.last_index = Some(input.index);
                out
            }
            Err(f) => self.fail(out, f),
        }
    }

    fn fail(&mut self, mut out: MpcOutcome, f: MpcFailure) -> MpcOutcome {
        out.status = MpcStatus::Failed(f);
        if self.has_good {
            self.good.rotate_left(1);
            let h = self.h;
            if h >= 2 {
                self.good[h - 1] = self.good[h - 2];
            }
            self.plan.copy_from_slice(&self.good);
        }
        // The warm start no longer matches the executed plan.
        self.last_index = None;
        out
    }

    /// Per-cycle data: nominal points, frames, `x_{-1}` offset, obstacle
    /// means.
    fn prepare(&mut self, input: &MpcInput<'_>) -> Result<(), MpcFailure> {
        if self.nominal.is_empty() {
            return Err(MpcFailure::NoNominal);
        }
        let obs = input.obstacles;
        if obs.horizon_steps() != self.cfg.horizon_steps
            || obs.len() > self.cfg.max_obstacles
            || (0..obs.len()).any(|j| obs.class(j) >= self.terms.len())
            || !obs.all_finite()
            || !input.current_m.iter().all(|v| v.is_finite())
        {
            return Err(MpcFailure::BadInput);
        }
        // New A values for this cycle (loaded into a solver when used).
        self.cycle += 1;
        let last = self.nominal.len() - 1;
        for t in 0..self.h {
            let i = (input.index + t).min(last);
            self.zeta[t] = self.nominal[i];
            self.basis[t] = self.frames[i];
            self.wa_t[t] = self.cfg.attraction_per_m2 * self.anchor_scale[i];
        }
        let prev = if input.index == 0 {
            0
        } else {
            (input.index - 1).min(last)
        };
        self.current = input.current_m;
        self.prev_dev = input.current_m - self.nominal[prev];
        let h = self.h;
        for j in 0..obs.len() {
            self.means[j * h] = *obs.filtered(j);
            for t in 1..h {
                let s = obs.samples(j, t);
                self.means[j * h + t] = s.iter().sum::<Vector3<f64>>() / s.len() as f64;
            }
        }
        Ok(())
    }

    #[inline]
    fn point(&self, u: &[f64], t: usize) -> Vector3<f64> {
        self.zeta[t] + self.basis[t].offset(u[2 * t], u[2 * t + 1])
    }

    /// Sum of the Gaussian terms at `x` for horizon step `t`.
    fn obstacle_cost(&self, obs: &PredictedObstacles, t: usize, x: &Vector3<f64>) -> f64 {
        let mut f = 0.0;
        for j in 0..obs.len() {
            let term = &self.terms[obs.class(j)];
            if t == 0 {
                f += term.value(x, obs.filtered(j));
            } else {
                let s = obs.samples(j, t);
                let mut acc = 0.0;
                for y in s {
                    acc += term.value(x, y);
                }
                f += acc / s.len() as f64;
            }
        }
        f
    }

    /// The true cost f(u).
    fn cost(&self, obs: &PredictedObstacles, u: &[f64]) -> f64 {
        let ws = self.cfg.smoothness_per_m2;
        let mut f = 0.0;
        let mut prev = self.prev_dev;
        for t in 0..self.h {
            let wa = self.wa_t[t];
            let dev = self.basis[t].offset(u[2 * t], u[2 * t + 1]);
            f += wa * dev.norm_squared() + ws * (dev - prev).norm_squared();
            prev = dev;
            f += self.obstacle_cost(obs, t, &(self.zeta[t] + dev));
        }
        f
    }

    /// Gradient into `self.q`, the convexified Hessian into `self.p_vals`;
    /// returns the true cost f(u) at the iterate, bit for bit what
    /// [`cost`](Self::cost) returns (same terms in the same order), so that
    /// every Gaussian term is evaluated once per iterate.
    fn linearise(&mut self, obs: &PredictedObstacles) -> f64 {
        let ws = self.cfg.smoothness_per_m2;
        let floor = CURVATURE_FLOOR * 2.0 * self.cfg.attraction_per_m2;
        self.q.fill(0.0);
        let mut prev = self.prev_dev;
        let mut cost = 0.0;
        let mut k = 0;
        for t in 0..self.h {
            let wa = self.wa_t[t];
            let f = self.basis[t];
            let (u0, u1) = (self.u[2 * t], self.u[2 * t + 1]);
            let dev = f.offset(u0, u1);
            let x = self.zeta[t] + dev;
            // Obstacle terms reduced to the normal plane: gradient `grad`,
            // Hessian `hess` = sum g (B^T S d)(B^T S d)^T - sum g B^T S B.
            let mut obstacles = 0.0;
            let mut grad = Vector2::zeros();
            let mut hess = Matrix2::zeros();
            for j in 0..obs.len() {
                let term = &self.terms[obs.class(j)];
                // Sums of g over the points where d's z varies (curvature
                // S) and where it does not (beside a column: J S J).
                let (mut g_z, mut g_flat) = (0.0, 0.0);
                if t == 0 {
                    let (d, z_varies) = term.offset(&x, obs.filtered(j));
                    let (sd, v) = term.sd_and_value(&d, z_varies);
                    obstacles += v;
                    let p = Vector2::new(f.n1.dot(&sd), f.n2.dot(&sd));
                    grad -= p * v;
                    hess += p * p.transpose() * v;
                    if z_varies {
                        g_z = v;
                    } else {
                        g_flat = v;
                    }
                } else {
                    let samples = obs.samples(j, t);
                    let scale = 1.0 / samples.len() as f64;
                    let mut acc = 0.0;
                    for y in samples {
                        let (d, z_varies) = term.offset(&x, y);
                        let (sd, v) = term.sd_and_value(&d, z_varies);
                        acc += v;
                        let g = v * scale;
                        let p = Vector2::new(f.n1.dot(&sd), f.n2.dot(&sd));
                        grad -= p * g;
                        hess += p * p.transpose() * g;
                        if z_varies {
                            g_z += g;
                        } else {
                            g_flat += g;
                        }
                    }
                    // The same expression as `obstacle_cost`.
                    obstacles += acc / samples.len() as f64;
                }
                for (g_sum, z_varies) in [(g_z, true), (g_flat, false)] {
                    if g_sum != 0.0 {
                        let s = term.curvature(z_varies);
                        let (sn1, sn2) = (s * f.n1, s * f.n2);
                        let o = f.n1.dot(&sn2);
                        hess -= Matrix2::new(f.n1.dot(&sn1), o, o, f.n2.dot(&sn2)) * g_sum;
                    }
                }
            }
            // The same expression and order as `cost`.
            cost += wa * dev.norm_squared() + ws * (dev - prev).norm_squared();
            cost += obstacles;
            // Smoothness of action t: w_s |dev_t - dev_{t-1}|^2.
            let dd = (dev - prev) * (2.0 * ws);
            if t > 0 {
                let pf = self.basis[t - 1];
                self.q[2 * t - 2] -= pf.n1.dot(&dd);
                self.q[2 * t - 1] -= pf.n2.dot(&dd);
            }
            prev = dev;
            self.q[2 * t] += f.n1.dot(&dd) + grad[0] + 2.0 * wa * u0;
            self.q[2 * t + 1] += f.n2.dot(&dd) + grad[1] + 2.0 * wa * u1;
            // Reduced obstacle Hessian plus attraction, projected PSD.
            let m = project_psd(&(hess + Matrix2::identity() * (2.0 * wa)), floor);
            // P values of step t's columns in pattern order (see
            // `p_pattern`): the coupling to step t-1, then the diagonal block.
            let smooth_diag = if t + 1 < self.h { 4.0 * ws } else { 2.0 * ws };
            self.p_diag[t] = m + Matrix2::identity() * smooth_diag;
            if t > 0 {
                let pf = self.basis[t - 1];
                self.p_off[t] = Matrix2::new(
                    pf.n1.dot(&f.n1),
                    pf.n1.dot(&f.n2),
                    pf.n2.dot(&f.n1),
                    pf.n2.dot(&f.n2),
                ) * (-2.0 * ws);
            }
            for c in 0..2 {
                if t > 0 {
                    let pf = self.basis[t - 1];
                    let nc = f.axis(c);
                    self.p_vals[k] = -2.0 * ws * pf.n1.dot(nc);
                    self.p_vals[k + 1] = -2.0 * ws * pf.n2.dot(nc);
                    k += 2;
                }
                for r in 0..=c {
                    let mut v = m[(r, c)];
                    if r == c {
                        v += smooth_diag;
                    }
                    self.p_vals[k] = v;
                    k += 1;
                }
            }
        }
        debug_assert_eq!(k, self.p_vals.len());
        debug_assert_eq!(cost.to_bits(), self.cost(obs, &self.u).to_bits());
        cost
    }

    /// Constraint right-hand sides at the iterate (`D = 0`, no trust
    /// region) into `b_full`; returns the largest violation of the
    /// tightened constraints.
    fn fill_b(&mut self) -> f64 {
        let cfg = &self.cfg;
        let mg = cfg.constraint_margin_m;
        let amax = cfg.max_action_m;
        let (lo, hi) = (cfg.workspace_min_m, cfg.workspace_max_m);
        let dmax = cfg.max_deviation_m;
        let mut worst: f64 = 0.0;
        let mut prev = self.current;
        for t in 0..self.h {
            let x = self.point(&self.u, t);
            let a = x - prev;
            prev = x;
            let b = &mut self.b_full[FULL_ROWS_PER_STEP * t..FULL_ROWS_PER_STEP * (t + 1)];
            for i in 0..3 {
                b[i] = amax[i] - mg - a[i];
                b[3 + i] = amax[i] - mg + a[i];
                b[6 + i] = hi[i] - mg - x[i];
                b[9 + i] = x[i] - lo[i] - mg;
            }
            for c in 0..2 {
                let u = self.u[2 * t + c];
                b[12 + c] = dmax - u;
                b[14 + c] = dmax + u;
            }
            for v in b.iter() {
                worst = worst.max(-v);
            }
        }
        worst
    }

    /// True when some workspace row could bind inside the step's box (the
    /// deviation box intersected with the trust region `r`): its largest
    /// change over the box reaches its right-hand side. Exact per row.
    fn workspace_can_bind(&self, r: f64) -> bool {
        for t in 0..self.h {
            let b = &self.b_full[FULL_ROWS_PER_STEP * t..FULL_ROWS_PER_STEP * (t + 1)];
            // The step's box: -below_c <= D_c <= above_c.
            let above = [b[12].min(r), b[13].min(r)];
            let below = [b[14].min(r), b[15].min(r)];
            let f = &self.basis[t];
            for i in 0..3 {
                let coef = [f.n1[i], f.n2[i]];
                let (mut up, mut down) = (0.0, 0.0);
                for c in 0..2 {
                    if coef[c] >= 0.0 {
                        up += coef[c] * above[c];
                        down += coef[c] * below[c];
                    } else {
                        up -= coef[c] * below[c];
                        down -= coef[c] * above[c];
                    }
                }
                if up >= b[6 + i] || down >= b[9 + i] {
                    return true;
                }
            }
        }
        false
    }

    /// Runs the SQP from `self.u`; leaves its cost in `self.u_cost`.
    fn sqp(
        &mut self,
        obs: &PredictedObstacles,
        out: &mut MpcOutcome,
        budget: usize,
    ) -> Result<SqpEnd, MpcFailure> {
        let n = 2 * self.h;
        for _ in 0..budget {
            out.sqp_iterations += 1;
            let f0 = self.linearise(obs);
            self.u_cost = f0;
            let violation = self.fill_b();
            let feasible = violation <= self.cfg.constraint_margin_m;
            if feasible && self.q.iter().all(|g| g.abs() <= GRADIENT_ZERO) {
                // Stationary and feasible: the QP step is zero.
                return Ok(SqpEnd::Converged);
            }
            let trust = feasible.then_some(self.cfg.trust_region_m);
            let mut status = self.solve_qp(trust, out)?;
            if status == SolverStatus::PrimalInfeasible && trust.is_some() {
                status = self.solve_qp(None, out)?;
            }
            match status {
                SolverStatus::Solved | SolverStatus::AlmostSolved => {}
                SolverStatus::MaxIterations | SolverStatus::MaxTime => {}
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    return Err(MpcFailure::Infeasible);
                }
                _ => return Err(MpcFailure::Numerical),
            }
            if !self.delta.iter().all(|v| v.is_finite()) {
                return Err(MpcFailure::Numerical);
            }
            // Line search on the true cost.
            let mut accepted = 0.0;
            for alpha in [1.0, 0.5, 0.25] {
                for i in 0..n {
                    self.u_trial[i] = self.u[i] + alpha * self.delta[i];
                }
                let c = self.cost(obs, &self.u_trial);
                if !feasible || c < f0 {
                    accepted = alpha;
                    self.u_cost = c;
                    break;
                }
            }
            if accepted == 0.0 {
                return Ok(SqpEnd::Converged);
            }
            std::mem::swap(&mut self.u, &mut self.u_trial);
            let step = self.delta.iter().fold(0.0f64, |m, d| m.max(d.abs())) * accepted;
            if feasible && step < self.cfg.step_tolerance_m {
                return Ok(SqpEnd::Converged);
            }
            if feasible && step <= self.cfg.sqp_continue_step_m {
                // Real-time iteration: good enough for this cycle, the next
                // cycle continues from here.
                return Ok(SqpEnd::RealTime);
            }
        }
        // One more check of the final iterate's feasibility happens in
        // `plan_is_valid`.
        Ok(SqpEnd::Budget)
    }

    /// Solves the QP at the iterate with the trust region `trust` (none:
    /// only the true constraints); the step goes to `self.delta`.
    fn solve_qp(
        &mut self,
        trust: Option<f64>,
        out: &mut MpcOutcome,
    ) -> Result<SolverStatus, MpcFailure> {
        let r = trust.unwrap_or(f64::INFINITY);
        if self.cfg.newton_shortcut && self.newton_step() && self.step_is_feasible(r) {
            out.newton_steps += 1;
            return Ok(SolverStatus::Solved);
        }
        if self.cfg.active_set_qp {
            let r = self.solve_active_set(r);
            out.active_set_iterations += self.dual.iterations;
            if r.is_ok() {
                out.active_set_solves += 1;
                return Ok(SolverStatus::Solved);
            }
            out.active_set_fallbacks += 1;
        }
        let use_reduced = self.reduced.is_some() && trust.is_some() && !self.workspace_can_bind(r);
        let qp = match (&mut self.reduced, use_reduced) {
            (Some(qp), true) => qp,
            _ => &mut self.full,
        };
        if qp.a_cycle != self.cycle {
            fill_a(&self.basis, qp.layout, &mut qp.a_vals);
            qp.solver
                .update_A(&qp.a_vals)
                .map_err(|_| MpcFailure::Numerical)?;
            qp.a_cycle = self.cycle;
        }
        // Right-hand sides in this layout, the box rows clipped to the
        // trust region.
        let rps = qp.layout.rows_per_step();
        let bo = qp.layout.box_offset();
        for t in 0..self.h {
            let src = &self.b_full[FULL_ROWS_PER_STEP * t..FULL_ROWS_PER_STEP * (t + 1)];
            let dst = &mut qp.b[rps * t..rps * (t + 1)];
            dst[..ACTION_ROWS].copy_from_slice(&src[..ACTION_ROWS]);
            if qp.layout.has_workspace() {
                dst[ACTION_ROWS..ACTION_ROWS + WORKSPACE_ROWS]
                    .copy_from_slice(&src[ACTION_ROWS..ACTION_ROWS + WORKSPACE_ROWS]);
            }
            for i in 0..BOX_ROWS {
                dst[bo + i] = src[FULL_ROWS_PER_STEP - BOX_ROWS + i].min(r);
            }
        }
        qp.solver
            .update_P(&self.p_vals)
            .map_err(|_| MpcFailure::Numerical)?;
        qp.solver
            .update_q(&self.q)
            .map_err(|_| MpcFailure::Numerical)?;
        qp.solver
            .update_b(&qp.b)
            .map_err(|_| MpcFailure::Numerical)?;
        qp.solver.solve();
        out.qp_solves += 1;
        out.reduced_qp_solves += u32::from(qp.layout == Layout::Reduced);
        out.qp_iterations += qp.solver.solution.iterations;
        self.delta.copy_from_slice(&qp.solver.solution.x);
        Ok(qp.solver.solution.status)
    }

    /// The unconstrained minimiser `D = -P^-1 q` of the QP into
    /// `self.delta`, by block elimination of the block tridiagonal P
    /// (2x2 blocks). False when a Schur complement is not positive
    /// definite (P is, up to rounding, so only near-singular blocks fail).
    fn newton_step(&mut self) -> bool {
        let h = self.h;
        let mut s = self.p_diag[0];
        let mut y = -Vector2::new(self.q[0], self.q[1]);
        for t in 0..h {
            if t > 0 {
                // S_t = D_t - C_t^T S_{t-1}^-1 C_t, y_t = -q_t - C_t^T S_{t-1}^-1 y_{t-1}.
                let l = self.p_off[t].transpose() * self.schur_inv[t - 1];
                s = self.p_diag[t] - l * self.p_off[t];
                y = -Vector2::new(self.q[2 * t], self.q[2 * t + 1]) - l * self.schur_rhs[t - 1];
            }
            let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
            if !(s[(0, 0)] > 0.0 && det > 0.0 && det.is_finite()) {
                return false;
            }
            self.schur_inv[t] = Matrix2::new(s[(1, 1)], -s[(0, 1)], -s[(1, 0)], s[(0, 0)]) / det;
            self.schur_rhs[t] = y;
        }
        let mut next = Vector2::zeros();
        for t in (0..h).rev() {
            let mut rhs = self.schur_rhs[t];
            if t + 1 < h {
                rhs -= self.p_off[t + 1] * next;
            }
            next = self.schur_inv[t] * rhs;
            self.delta[2 * t] = next[0];
            self.delta[2 * t + 1] = next[1];
        }
        self.delta.iter().all(|v| v.is_finite())
    }

    /// The QP by the dual active-set method; the step goes to `self.delta`.
    fn solve_active_set(&mut self, r: f64) -> Result<(), DualQpFailure> {
        let (h, n) = (self.h, 2 * self.h);
        // P dense from its blocks (see `linearise`).
        self.p_dense.fill(0.0);
        for t in 0..h {
            for (rr, cc) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                self.p_dense[(2 * t + cc) * n + 2 * t + rr] = self.p_diag[t][(rr, cc)];
                if t > 0 {
                    let v = self.p_off[t][(rr, cc)];
                    self.p_dense[(2 * t + cc) * n + 2 * t - 2 + rr] = v;
                    self.p_dense[(2 * t - 2 + rr) * n + 2 * t + cc] = v;
                }
            }
        }
        // Two coordinates per step, coupled to the neighbouring steps only.
        self.dual.factor(&self.p_dense, 3)?;
        // The rows of the full layout (see `fill_b`), the box clipped to
        // the trust region.
        self.rows.clear();
        for t in 0..h {
            let b = &self.b_full[FULL_ROWS_PER_STEP * t..FULL_ROWS_PER_STEP * (t + 1)];
            let f = &self.basis[t];
            for sign in [1.0, -1.0] {
                let k = if sign > 0.0 { 0 } else { 3 };
                for i in 0..3 {
                    let mut row = SparseRow {
                        b: b[k + i],
                        ..SparseRow::default()
                    };
                    row.push(2 * t, sign * f.n1[i]);
                    row.push(2 * t + 1, sign * f.n2[i]);
                    if t > 0 {
                        let pf = &self.basis[t - 1];
                        row.push(2 * t - 2, -sign * pf.n1[i]);
                        row.push(2 * t - 1, -sign * pf.n2[i]);
                    }
                    self.rows.push(row);
                    let mut row = SparseRow {
                        b: b[6 + k + i],
                        ..SparseRow::default()
                    };
                    row.push(2 * t, sign * f.n1[i]);
                    row.push(2 * t + 1, sign * f.n2[i]);
                    if row.len == 0 && row.b >= 0.0 {
                        // Constant and satisfied: never binds.
                        continue;
                    }
                    self.rows.push(row);
                }
                for c in 0..2 {
                    let mut row = SparseRow {
                        b: b[12 + 2 * (k / 3) + c].min(r),
                        ..SparseRow::default()
                    };
                    row.push(2 * t + c, sign);
                    self.rows.push(row);
                }
            }
        }
        let max_iterations = 4 * n as u32;
        self.dual
            .solve(&self.q, &self.rows, &mut self.delta, max_iterations)?;
        if self.delta.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(DualQpFailure::NotPositiveDefinite)
        }
    }

    /// True when the step `self.delta` satisfies every row of the QP: the
    /// tightened constraints (`b_full`) and the trust region `r`.
    fn step_is_feasible(&self, r: f64) -> bool {
        let mut prev = Vector3::zeros();
        for t in 0..self.h {
            let b = &self.b_full[FULL_ROWS_PER_STEP * t..FULL_ROWS_PER_STEP * (t + 1)];
            let (d0, d1) = (self.delta[2 * t], self.delta[2 * t + 1]);
            if d0 > b[12].min(r) || d1 > b[13].min(r) || -d0 > b[14].min(r) || -d1 > b[15].min(r) {
                return false;
            }
            let x = self.basis[t].offset(d0, d1);
            let a = x - prev;
            prev = x;
            for i in 0..3 {
                if a[i] > b[i] || -a[i] > b[3 + i] || x[i] > b[6 + i] || -x[i] > b[9 + i] {
                    return false;
                }
            }
        }
        true
    }

    /// Finds the most influential obstacle near the nominal path that
    /// threatens the warm start and that the warm start has not yet passed
    /// on either side. Returns the obstacle and the side direction (3-D,
    /// unit) at the step of its peak influence. Fills `self.influence`.
    fn side_candidate(&mut self, obs: &PredictedObstacles) -> Option<(usize, Vector3<f64>)> {
        let h = self.h;
        let threat_m2 = self.cfg.side_threat_sigmas * self.cfg.side_threat_sigmas;
        let mut best: Option<(usize, usize, f64)> = None;
        for j in 0..obs.len() {
            let term = self.terms[obs.class(j)];
            for t in 0..h {
                let y = self.means[j * h + t];
                let v = term.value(&self.zeta[t], &y);
                self.influence[j * h + t] = v;
                if term.weight <= 0.0 {
                    continue;
                }
                let g = v / term.weight;
                if g >= self.cfg.side_influence_fraction && best.is_none_or(|(_, _, bg)| g > bg) {
                    // Undecided: the warm start deviates by less than half a
                    // sigma towards the obstacle's side at this step; and
                    // threatened: it is within `side_threat_sigmas` of it.
                    let (dir, sigma) = self.side_direction(&term, &y, t);
                    let dev = self.basis[t].offset(self.u_ws[2 * t], self.u_ws[2 * t + 1]);
                    let (d, _) = term.offset(&(self.zeta[t] + dev), &y);
                    let threatened = d.dot(&(term.inv_theta * d)) < threat_m2;
                    // Decided, too: the warm start passes over a column.
                    let over = term.top_m > 0.0
                        && self.zeta[t].z + dev.z - y.z - term.top_m
                            > 0.5 * term.sigma_along(&Vector3::z());
                    if threatened && !over && dev.dot(&dir).abs() < 0.5 * sigma {
                        best = Some((j, t, g));
                    }
                }
            }
        }
        let (j, t, _) = best?;
        let term = self.terms[obs.class(j)];
        let (dir, _) = self.side_direction(&term, &self.means[j * h + t], t);
        Some((j, dir))
    }

    /// Unit direction in the normal plane at step `t` along which the term
    /// of an obstacle at `y` decreases (away from it), or its steepest axis
    /// when the obstacle is exactly on the path; and the term's sigma along it.
    fn side_direction(
        &self,
        term: &GaussianTerm,
        y: &Vector3<f64>,
        t: usize,
    ) -> (Vector3<f64>, f64) {
        let f = &self.basis[t];
        let sd = term.inv_theta * (self.zeta[t] - y);
        let (a, b) = f.coords(&sd);
        let v = Vector2::new(a, b);
        let m = Matrix2::new(
            f.n1.dot(&(term.inv_theta * f.n1)),
            f.n1.dot(&(term.inv_theta * f.n2)),
            f.n2.dot(&(term.inv_theta * f.n1)),
            f.n2.dot(&(term.inv_theta * f.n2)),
        );
        let scale = m.amax().max(f64::MIN_POSITIVE);
        let e = if v.norm() > 1e-6 * scale * 1e-3 {
            v.normalize()
        } else {
            let eig = m.symmetric_eigen();
            let i = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
                0
            } else {
                1
            };
            eig.eigenvectors.column(i).into_owned()
        };
        let dir = f.offset(e[0], e[1]);
        (dir, term.sigma_along(&dir))
    }

    /// Sets `self.u` to the warm start with the deviation along `dir` at the
    /// steps the obstacle influences replaced by `sign` times the static
    /// equilibrium deviation there (see [`clearance_m`]). Uses the
    /// influences `side_candidate` computed.
    fn seed_side(&mut self, obs: &PredictedObstacles, j: usize, dir: &Vector3<f64>, sign: f64) {
        self.u.copy_from_slice(&self.u_ws);
        let term = self.terms[obs.class(j)];
        let dmax = self.cfg.max_deviation_m;
        for t in 0..self.h {
            let wa = self.wa_t[t];
            let f = self.basis[t];
            let (a, b) = f.coords(dir);
            let e = Vector2::new(a, b);
            if e.norm() < 1e-3 {
                continue;
            }
            let e = e.normalize();
            let e3 = f.offset(e[0], e[1]);
            let sigma = term.sigma_along(&e3);
            if !sigma.is_finite() {
                continue;
            }
            let ratio = self.influence[j * self.h + t] / (2.0 * wa * sigma * sigma);
            if ratio <= 1.0 {
                continue;
            }
            let c = sign * sigma * (2.0 * ratio.ln()).sqrt();
            let (u0, u1) = (self.u[2 * t], self.u[2 * t + 1]);
            let along = e[0] * u0 + e[1] * u1;
            self.u[2 * t] = (u0 + (c - along) * e[0]).clamp(-dmax, dmax);
            self.u[2 * t + 1] = (u1 + (c - along) * e[1]).clamp(-dmax, dmax);
        }
    }

    /// Sets `self.u` to the warm start lifted over the columns near the
    /// path: at the steps an obstacle with a column influences (as in
    /// `side_candidate`: its term at the nominal point is at least
    /// `side_influence_fraction` of its weight), the point rises (along the
    /// normal plane's upward direction) to two vertical sigmas above the
    /// highest such top, ramped before and after at 80 % of the vertical
    /// action bound. False (nothing seeded) when no column needs it or the
    /// path cannot be lifted there (vertical).
    fn seed_over(&mut self, obs: &PredictedObstacles) -> bool {
        self.u.copy_from_slice(&self.u_ws);
        let h = self.h;
        // Lift needed per step, m of height, then ramped.
        self.lift.fill(0.0);
        let mut any = false;
        for j in 0..obs.len() {
            let term = self.terms[obs.class(j)];
            let sigma_z = term.sigma_along(&Vector3::z());
            if term.top_m <= 0.0 || !sigma_z.is_finite() {
                continue;
            }
            let min_influence = self.cfg.side_influence_fraction * term.weight;
            for t in 0..h {
                if self.influence[j * h + t] < min_influence {
                    continue;
                }
                let target_z = self.means[j * h + t].z + term.top_m + 2.0 * sigma_z;
                let z = self.point(&self.u, t).z;
                if target_z > z {
                    self.lift[t] = self.lift[t].max(target_z - z);
                    any = true;
                }
            }
        }
        if !any {
            return false;
        }
        let rate = 0.8 * self.cfg.max_action_m.z;
        for t in (0..h.saturating_sub(1)).rev() {
            self.lift[t] = self.lift[t].max(self.lift[t + 1] - rate);
        }
        for t in 1..h {
            self.lift[t] = self.lift[t].max(self.lift[t - 1] - rate);
        }
        let dmax = self.cfg.max_deviation_m;
        let mut lifted = false;
        for t in 0..h {
            let f = self.basis[t];
            let (a, b) = f.coords(&Vector3::z());
            let e = Vector2::new(a, b);
            // The normal plane's steepest upward direction; its rise per
            // metre is |e| (1 for a horizontal path).
            if e.norm() < 0.3 || self.lift[t] <= 0.0 {
                continue;
            }
            let c = self.lift[t] / e.norm();
            let e = e.normalize();
            self.u[2 * t] = (self.u[2 * t] + c * e[0]).clamp(-dmax, dmax);
            self.u[2 * t + 1] = (self.u[2 * t + 1] + c * e[1]).clamp(-dmax, dmax);
            lifted = true;
        }
        lifted
    }

    fn fill_plan(&mut self) {
        for t in 0..self.h {
            self.plan[t] = self.point(&self.u, t);
        }
    }

    /// Finite, inside the workspace box, actions within the bound.
    fn plan_is_valid(&self) -> bool {
        let cfg = &self.cfg;
        let mut prev = self.current;
        for x in &self.plan {
            if !x.iter().all(|v| v.is_finite()) {
                return false;
            }
            let a = x - prev;
            prev = *x;
            for i in 0..3 {
                if x[i] < cfg.workspace_min_m[i]
                    || x[i] > cfg.workspace_max_m[i]
                    || a[i].abs() > cfg.max_action_m[i]
                {
                    return false;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::qp::a_pattern;
    use super::*;
    use clarabel::algebra::TriangularMatrixChecks;

    #[test]
    fn sparsity_patterns_are_sorted_upper_triangular_and_complete() {
        let h = 4;
        let p = p_pattern(h);
        assert!(p.check_format().is_ok());
        assert!(p.is_triu());
        for (layout, rows) in [(Layout::Full, 16), (Layout::Reduced, 10)] {
            let a = a_pattern(h, layout);
            assert!(a.check_format().is_ok());
            assert_eq!(a.m, rows * h);
            let frames = vec![
                NormalFrame {
                    tangent: Vector3::x(),
                    n1: Vector3::y(),
                    n2: Vector3::z(),
                };
                h
            ];
            let mut vals = a.nzval.clone();
            fill_a(&frames, layout, &mut vals);
        }
    }

    #[test]
    fn closed_form_psd_projection_matches_the_eigen_decomposition() {
        let floor = 1e-7;
        for m in [
            Matrix2::new(3.0, 1.0, 1.0, 2.0),
            Matrix2::new(-3.0, 0.5, 0.5, 2.0),
            Matrix2::new(-3.0, 0.0, 0.0, -1.0),
            Matrix2::new(1.0, 2.0, 2.0, 1.0),
            Matrix2::new(0.0, 0.0, 0.0, 0.0),
            Matrix2::new(200.0, -1e-3, -1e-3, -150.0),
        ] {
            let eig = m.symmetric_eigen();
            let l = eig.eigenvalues.map(|v: f64| v.max(floor));
            let want = eig.eigenvectors * Matrix2::from_diagonal(&l) * eig.eigenvectors.transpose();
            let got = project_psd(&m, floor);
            assert!(
                (got - want).amax() <= 1e-12 * (1.0 + m.amax()),
                "{m} {got} {want}"
            );
        }
    }
}
