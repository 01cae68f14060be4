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
//! rows merged with the deviation box). A backtracking line search on the
//! true cost (`alpha = 1, 1/2, 1/4`) keeps the iterate feasible (convex
//! combination of two feasible points) and the cost decreasing. An
//! infeasible iterate (warm start after a disturbance) drops the trust
//! region for that iteration and takes the full step to feasibility.
//!
//! # Real-time iteration
//!
//! The solver is built once in [`Mpc::new`] with the full sparsity pattern
//! (structural zeros stored, presolve off) and updated in place with
//! `update_P`/`update_q`/`update_A`/`update_b` (`A` once per cycle, the rest
//! per SQP iteration). Each cycle warm starts from the previous solution
//! shifted by one step and runs [`MpcConfig::sqp_iterations`] iterations.
//! When an obstacle sits near the nominal path and the warm start has not yet
//! chosen a side, two initial guesses, one deviating to each side, are
//! iterated and the cheaper is kept, so an obstacle exactly on the path
//! (where the gradient in the normal plane vanishes: a saddle) cannot stall
//! the plan in front of it.
//!
//! Pure: no IPC, no OS.

pub mod frame;
pub mod utility;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

pub use frame::NormalFrame;
pub use utility::{
    ClassError, GaussianTerm, ObstacleClass, ObstacleDims, ObstaclesFull, PredictedObstacles,
    clearance_m,
};

/// Constraint rows per horizon step: 6 action, 6 workspace, 4 box.
const ROWS_PER_STEP: usize = 16;
/// Floor of the projected curvature, relative to `2 w_a`.
const CURVATURE_FLOOR: f64 = 1e-9;
/// A gradient below this (cost units per m) counts as stationary.
const GRADIENT_ZERO: f64 = 1e-12;

/// Tolerances and limits of the clarabel QP solves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpTolerances {
    /// Absolute duality gap.
    pub gap_abs: f64,
    /// Relative duality gap.
    pub gap_rel: f64,
    /// Primal/dual feasibility.
    pub feas: f64,
    /// Interior-point iterations per QP.
    pub max_iter: u32,
}

impl Default for QpTolerances {
    fn default() -> Self {
        // Looser than clarabel's 1e-8 defaults: the QP is a local model of
        // a nonlinear cost, re-solved every 20 ms; see the report in
        // tests/mpc.rs for the effect on time and cost.
        Self {
            gap_abs: 1e-7,
            gap_rel: 1e-6,
            feas: 1e-7,
            max_iter: 50,
        }
    }
}

/// MPC parameters. Lengths in m, weights in cost units (the attraction per
/// m^2, so a 0.1 m deviation costs `0.01 w_a`).
#[derive(Debug, Clone, PartialEq)]
pub struct MpcConfig {
    /// Prediction horizon t_p (steps); the plan has t_p + 1 points.
    pub horizon_steps: usize,
    /// Obstacles the MPC accepts per cycle.
    pub max_obstacles: usize,
    /// Longest nominal trajectory (samples) [`Mpc::set_nominal`] accepts.
    pub max_nominal_len: usize,
    /// Attraction weight w_a, 1/m^2.
    pub attraction_per_m2: f64,
    /// Action-smoothness weight w_s, 1/m^2.
    pub smoothness_per_m2: f64,
    /// Largest per-step displacement per base axis, m.
    pub max_action_m: Vector3<f64>,
    /// Workspace box, lower corner, base frame, m.
    pub workspace_min_m: Vector3<f64>,
    /// Workspace box, upper corner, base frame, m.
    pub workspace_max_m: Vector3<f64>,
    /// Largest deviation from the nominal per normal-plane coordinate, m.
    pub max_deviation_m: f64,
    /// Trust-region half-width per coordinate and SQP iteration, m.
    pub trust_region_m: f64,
    /// Constraints are tightened by this much (m) so that the QP's
    /// feasibility tolerance cannot push the plan outside the true bounds.
    pub constraint_margin_m: f64,
    /// SQP iterations per cycle (real-time iteration: 1-2).
    pub sqp_iterations: usize,
    /// An SQP step below this (max norm, m) counts as converged.
    pub step_tolerance_m: f64,
    /// Evaluate both sides of an obstacle near the path.
    pub both_sides: bool,
    /// An obstacle "is near the path" when its term at a nominal point
    /// exceeds this fraction of its weight.
    pub side_influence_fraction: f64,
    /// Tangent used when the nominal trajectory never moves.
    pub fallback_tangent: Vector3<f64>,
    /// clarabel settings.
    pub qp: QpTolerances,
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon_steps: 15,
            max_obstacles: 10,
            max_nominal_len: 4096,
            attraction_per_m2: 100.0,
            smoothness_per_m2: 20.0,
            max_action_m: Vector3::repeat(0.01),
            workspace_min_m: Vector3::new(-0.8, -0.8, 0.0),
            workspace_max_m: Vector3::new(0.8, 0.8, 1.0),
            max_deviation_m: 0.3,
            trust_region_m: 0.05,
            constraint_margin_m: 1e-6,
            sqp_iterations: 2,
            step_tolerance_m: 1e-5,
            both_sides: true,
            side_influence_fraction: 0.05,
            fallback_tangent: Vector3::z(),
            qp: QpTolerances::default(),
        }
    }
}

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
    /// QP solves.
    pub qp_solves: u32,
    /// True when the two-sided evaluation ran this cycle.
    pub sides_evaluated: bool,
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

/// The MPC: solver, buffers and warm-start state. Lifecycle: `new` ->
/// `set_nominal` -> `step` per cycle.
pub struct Mpc {
    cfg: MpcConfig,
    terms: Vec<GaussianTerm>,
    nominal: Vec<Vector3<f64>>,
    frames: Vec<NormalFrame>,
    h: usize,
    solver: DefaultSolver<f64>,
    p_vals: Vec<f64>,
    a_vals: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    // Per-cycle data.
    zeta: Vec<Vector3<f64>>,
    basis: Vec<NormalFrame>,
    prev_dev: Vector3<f64>,
    current: Vector3<f64>,
    hess: Vec<Matrix2<f64>>,
    // Iterates.
    u: Vec<f64>,
    u_trial: Vec<f64>,
    u_best: Vec<f64>,
    u_ws: Vec<f64>,
    delta: Vec<f64>,
    influence: Vec<f64>,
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

fn bad(field: &'static str, value: impl std::fmt::Debug) -> MpcError {
    MpcError::Config {
        field,
        value: format!("{value:?}"),
    }
}

/// Upper-triangular pattern of P: block tridiagonal in 2x2 blocks. Column
/// `(t, c)` holds rows `(t-1, 0), (t-1, 1)` (t > 0) then `(t, 0..=c)`.
fn p_pattern(h: usize) -> CscMatrix<f64> {
    let n = 2 * h;
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    colptr.push(0);
    for t in 0..h {
        for c in 0..2 {
            if t > 0 {
                rowval.push(2 * t - 2);
                rowval.push(2 * t - 1);
            }
            for r in 0..=c {
                rowval.push(2 * t + r);
            }
            colptr.push(rowval.len());
        }
    }
    let nz = rowval.len();
    CscMatrix::new(n, n, colptr, rowval, vec![1.0; nz])
}

/// Pattern of A. Rows of step t start at `16 t`: action `<=` (0..3),
/// action `>=` (3..6), workspace `<=` (6..9), workspace `>=` (9..12), box
/// `<=` (12 + c), box `>=` (14 + c). Column `(t, c)` touches the action,
/// workspace and box rows of step t and the action rows of step t+1.
fn a_pattern(h: usize) -> CscMatrix<f64> {
    let n = 2 * h;
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    colptr.push(0);
    for t in 0..h {
        for c in 0..2 {
            let base = ROWS_PER_STEP * t;
            rowval.extend(base..base + 12);
            rowval.push(base + 12 + c);
            rowval.push(base + 14 + c);
            if t + 1 < h {
                let next = ROWS_PER_STEP * (t + 1);
                rowval.extend(next..next + 6);
            }
            colptr.push(rowval.len());
        }
    }
    let nz = rowval.len();
    CscMatrix::new(ROWS_PER_STEP * h, n, colptr, rowval, vec![1.0; nz])
}

impl Mpc {
    /// Builds the solver (full sparsity pattern) and all buffers.
    /// `classes[i]` is obstacle class id `i`.
    pub fn new(cfg: MpcConfig, classes: &[ObstacleClass]) -> Result<Self, MpcError> {
        if cfg.horizon_steps == 0 || cfg.horizon_steps > 200 {
            return Err(bad("horizon_steps", cfg.horizon_steps));
        }
        if cfg.max_nominal_len == 0 {
            return Err(bad("max_nominal_len", cfg.max_nominal_len));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(cfg.attraction_per_m2) {
            return Err(bad("attraction_per_m2", cfg.attraction_per_m2));
        }
        if !(cfg.smoothness_per_m2.is_finite() && cfg.smoothness_per_m2 >= 0.0) {
            return Err(bad("smoothness_per_m2", cfg.smoothness_per_m2));
        }
        if !cfg
            .max_action_m
            .iter()
            .all(|v| positive(*v - cfg.constraint_margin_m))
        {
            return Err(bad("max_action_m", cfg.max_action_m));
        }
        let span = cfg.workspace_max_m - cfg.workspace_min_m;
        if !span
            .iter()
            .all(|v| positive(*v - 2.0 * cfg.constraint_margin_m))
        {
            return Err(bad(
                "workspace_min_m/workspace_max_m",
                (cfg.workspace_min_m, cfg.workspace_max_m),
            ));
        }
        if !positive(cfg.max_deviation_m) {
            return Err(bad("max_deviation_m", cfg.max_deviation_m));
        }
        if !positive(cfg.trust_region_m) {
            return Err(bad("trust_region_m", cfg.trust_region_m));
        }
        if !(cfg.constraint_margin_m.is_finite() && cfg.constraint_margin_m >= 0.0) {
            return Err(bad("constraint_margin_m", cfg.constraint_margin_m));
        }
        if cfg.sqp_iterations == 0 {
            return Err(bad("sqp_iterations", cfg.sqp_iterations));
        }
        if !positive(cfg.fallback_tangent.norm()) {
            return Err(bad("fallback_tangent", cfg.fallback_tangent));
        }
        let terms = classes
            .iter()
            .enumerate()
            .map(|(index, c)| {
                GaussianTerm::new(c).map_err(|source| MpcError::Class { index, source })
            })
            .collect::<Result<Vec<_>, _>>()?;

        let h = cfg.horizon_steps + 1;
        let n = 2 * h;
        let m = ROWS_PER_STEP * h;
        let p = p_pattern(h);
        let a = a_pattern(h);
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            // Equilibration is computed once from the set-up data and
            // reapplied on every update; with placeholder set-up values it
            // would be arbitrary, and the problem is well scaled anyway.
            .equilibrate_enable(false)
            .tol_gap_abs(cfg.qp.gap_abs)
            .tol_gap_rel(cfg.qp.gap_rel)
            .tol_feas(cfg.qp.feas)
            .max_iter(cfg.qp.max_iter)
            .build()
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        let q = vec![0.0; n];
        let b = vec![1.0; m];
        let cones = [NonnegativeConeT(m)];
        let p_vals = p.nzval.clone();
        let a_vals = a.nzval.clone();
        let solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(MpcError::Solver(
                "in-place data updates are not allowed".into(),
            ));
        }
        let frame0 = NormalFrame {
            tangent: Vector3::x(),
            n1: Vector3::y(),
            n2: Vector3::z(),
        };
        Ok(Self {
            nominal: Vec::with_capacity(cfg.max_nominal_len),
            frames: Vec::with_capacity(cfg.max_nominal_len),
            terms,
            h,
            solver,
            p_vals,
            a_vals,
            q,
            b,
            zeta: vec![Vector3::zeros(); h],
            basis: vec![frame0; h],
            prev_dev: Vector3::zeros(),
            current: Vector3::zeros(),
            hess: vec![Matrix2::zeros(); h],
            u: vec![0.0; n],
            u_trial: vec![0.0; n],
            u_best: vec![0.0; n],
            u_ws: vec![0.0; n],
            delta: vec![0.0; n],
            influence: vec![0.0; h],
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
        frame::compute_frames(points, &self.cfg.fallback_tangent, &mut self.frames);
        self.reset();
        Ok(())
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
    /// No allocation in this crate's code (see tests/mpc.rs for the
    /// measurement including clarabel), no lock, no syscall. Bounded: at most
    /// `2 sqp_iterations + 1` QP solves.
    pub fn step(&mut self, input: &MpcInput<'_>) -> MpcOutcome {
        let mut out = MpcOutcome {
            status: MpcStatus::Solved,
            cost: f64::NAN,
            sqp_iterations: 0,
            qp_iterations: 0,
            qp_solves: 0,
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
            self.u_ws[i] = if warm == self.h {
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
        let result = match side {
            None => {
                self.u.copy_from_slice(&self.u_ws);
                self.sqp(obs, &mut out)
            }
            Some((j, e3)) => {
                out.sides_evaluated = true;
                let mut best: Option<(f64, Result<MpcStatus, MpcFailure>)> = None;
                for sign in [1.0, -1.0] {
                    self.seed_side(obs, j, &e3, sign);
                    let r = self.sqp(obs, &mut out);
                    if r.is_ok() {
                        let c = self.cost(obs, &self.u);
                        if best.as_ref().is_none_or(|(bc, _)| c < *bc) {
                            best = Some((c, r));
                            self.u_best.copy_from_slice(&self.u);
                        }
                    } else if best.is_none() && sign < 0.0 {
                        best = Some((f64::INFINITY, r));
                    }
                }
                match best {
                    Some((c, r)) if c.is_finite() => {
                        self.u.copy_from_slice(&self.u_best);
                        r
                    }
                    Some((_, r)) => r,
                    None => Err(MpcFailure::Numerical),
                }
            }
        };
        match result {
            Ok(status) => {
                self.fill_plan();
                if !self.plan_is_valid() {
                    return self.fail(out, MpcFailure::InvalidPlan);
                }
                out.status = status;
                out.cost = self.cost(obs, &self.u);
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

    /// Per-cycle data: nominal points, frames, A values, `x_{-1}` offset.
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
        let last = self.nominal.len() - 1;
        for t in 0..self.h {
            let i = (input.index + t).min(last);
            self.zeta[t] = self.nominal[i];
            self.basis[t] = self.frames[i];
        }
        let prev = if input.index == 0 {
            0
        } else {
            (input.index - 1).min(last)
        };
        self.current = input.current_m;
        self.prev_dev = input.current_m - self.nominal[prev];
        // A values in pattern order (see `a_pattern`).
        let mut k = 0;
        for t in 0..self.h {
            for c in 0..2 {
                let v = *self.basis[t].axis(c);
                for s in [1.0, -1.0, 1.0, -1.0] {
                    for i in 0..3 {
                        self.a_vals[k] = s * v[i];
                        k += 1;
                    }
                }
                self.a_vals[k] = 1.0;
                self.a_vals[k + 1] = -1.0;
                k += 2;
                if t + 1 < self.h {
                    for s in [-1.0, 1.0] {
                        for i in 0..3 {
                            self.a_vals[k] = s * v[i];
                            k += 1;
                        }
                    }
                }
            }
        }
        debug_assert_eq!(k, self.a_vals.len());
        self.solver
            .update_A(&self.a_vals)
            .map_err(|_| MpcFailure::Numerical)?;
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
        let (wa, ws) = (self.cfg.attraction_per_m2, self.cfg.smoothness_per_m2);
        let mut f = 0.0;
        let mut prev = self.prev_dev;
        for t in 0..self.h {
            let dev = self.basis[t].offset(u[2 * t], u[2 * t + 1]);
            f += wa * dev.norm_squared() + ws * (dev - prev).norm_squared();
            prev = dev;
            f += self.obstacle_cost(obs, t, &(self.zeta[t] + dev));
        }
        f
    }

    /// Gradient into `self.q`, convexified Hessian blocks into `self.hess`,
    /// P values into `self.p_vals`.
    fn linearise(&mut self, obs: &PredictedObstacles) {
        let (wa, ws) = (self.cfg.attraction_per_m2, self.cfg.smoothness_per_m2);
        let floor = CURVATURE_FLOOR * 2.0 * wa;
        self.q.fill(0.0);
        let mut prev = self.prev_dev;
        for t in 0..self.h {
            let f = self.basis[t];
            let (u0, u1) = (self.u[2 * t], self.u[2 * t + 1]);
            let dev = f.offset(u0, u1);
            let x = self.zeta[t] + dev;
            let mut g3 = Vector3::zeros();
            let mut h3 = Matrix3::zeros();
            for j in 0..obs.len() {
                let term = &self.terms[obs.class(j)];
                if t == 0 {
                    term.accumulate(&x, obs.filtered(j), 1.0, &mut g3, &mut h3);
                } else {
                    let s = obs.samples(j, t);
                    let scale = 1.0 / s.len() as f64;
                    for y in s {
                        term.accumulate(&x, y, scale, &mut g3, &mut h3);
                    }
                }
            }
            // Smoothness of action t: w_s |dev_t - dev_{t-1}|^2.
            let dd = (dev - prev) * (2.0 * ws);
            g3 += dd;
            if t > 0 {
                let pf = self.basis[t - 1];
                self.q[2 * t - 2] -= pf.n1.dot(&dd);
                self.q[2 * t - 1] -= pf.n2.dot(&dd);
            }
            prev = dev;
            self.q[2 * t] += f.n1.dot(&g3) + 2.0 * wa * u0;
            self.q[2 * t + 1] += f.n2.dot(&g3) + 2.0 * wa * u1;
            // Reduced obstacle Hessian plus attraction, projected PSD.
            let hn1 = h3 * f.n1;
            let hn2 = h3 * f.n2;
            let m = Matrix2::new(
                f.n1.dot(&hn1) + 2.0 * wa,
                f.n1.dot(&hn2),
                f.n2.dot(&hn1),
                f.n2.dot(&hn2) + 2.0 * wa,
            );
            let m = (m + m.transpose()) * 0.5;
            let eig = m.symmetric_eigen();
            let l = eig.eigenvalues.map(|v| v.max(floor));
            self.hess[t] =
                eig.eigenvectors * Matrix2::from_diagonal(&l) * eig.eigenvectors.transpose();
        }
        // P values in pattern order (see `p_pattern`).
        let mut k = 0;
        for t in 0..self.h {
            let smooth_diag = if t + 1 < self.h { 4.0 * ws } else { 2.0 * ws };
            for c in 0..2 {
                if t > 0 {
                    let pf = self.basis[t - 1];
                    let nc = self.basis[t].axis(c);
                    self.p_vals[k] = -2.0 * ws * pf.n1.dot(nc);
                    self.p_vals[k + 1] = -2.0 * ws * pf.n2.dot(nc);
                    k += 2;
                }
                for r in 0..=c {
                    let mut v = self.hess[t][(r, c)];
                    if r == c {
                        v += smooth_diag;
                    }
                    self.p_vals[k] = v;
                    k += 1;
                }
            }
        }
        debug_assert_eq!(k, self.p_vals.len());
    }

    /// Constraint right-hand sides at the iterate; returns the largest
    /// violation of the tightened constraints at `D = 0` (trust region off).
    fn fill_b(&mut self, trust: Option<f64>) -> f64 {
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
            let base = ROWS_PER_STEP * t;
            for i in 0..3 {
                self.b[base + i] = amax[i] - mg - a[i];
                self.b[base + 3 + i] = amax[i] - mg + a[i];
                self.b[base + 6 + i] = hi[i] - mg - x[i];
                self.b[base + 9 + i] = x[i] - lo[i] - mg;
            }
            for c in 0..2 {
                let u = self.u[2 * t + c];
                self.b[base + 12 + c] = dmax - u;
                self.b[base + 14 + c] = dmax + u;
            }
            for r in base..base + ROWS_PER_STEP {
                worst = worst.max(-self.b[r]);
            }
            if let Some(r) = trust {
                for c in 0..2 {
                    self.b[base + 12 + c] = self.b[base + 12 + c].min(r);
                    self.b[base + 14 + c] = self.b[base + 14 + c].min(r);
                }
            }
        }
        worst
    }

    /// Runs the SQP from `self.u`.
    fn sqp(
        &mut self,
        obs: &PredictedObstacles,
        out: &mut MpcOutcome,
    ) -> Result<MpcStatus, MpcFailure> {
        let n = 2 * self.h;
        for _ in 0..self.cfg.sqp_iterations {
            out.sqp_iterations += 1;
            self.linearise(obs);
            let violation = self.fill_b(None);
            let feasible = violation <= self.cfg.constraint_margin_m;
            if feasible && self.q.iter().all(|g| g.abs() <= GRADIENT_ZERO) {
                // Stationary and feasible: the QP step is zero.
                return Ok(MpcStatus::Solved);
            }
            let trust = feasible.then_some(self.cfg.trust_region_m);
            self.fill_b(trust);
            let mut status = self.solve_qp(out)?;
            if status == SolverStatus::PrimalInfeasible && trust.is_some() {
                self.fill_b(None);
                status = self.solve_qp(out)?;
            }
            match status {
                SolverStatus::Solved | SolverStatus::AlmostSolved => {}
                SolverStatus::MaxIterations | SolverStatus::MaxTime => {}
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    return Err(MpcFailure::Infeasible);
                }
                _ => return Err(MpcFailure::Numerical),
            }
            self.delta.copy_from_slice(&self.solver.solution.x);
            if !self.delta.iter().all(|v| v.is_finite()) {
                return Err(MpcFailure::Numerical);
            }
            // Line search on the true cost.
            let f0 = self.cost(obs, &self.u);
            let mut accepted = 0.0;
            for alpha in [1.0, 0.5, 0.25] {
                for i in 0..n {
                    self.u_trial[i] = self.u[i] + alpha * self.delta[i];
                }
                if !feasible || self.cost(obs, &self.u_trial) < f0 {
                    accepted = alpha;
                    break;
                }
            }
            if accepted == 0.0 {
                return Ok(MpcStatus::Solved);
            }
            std::mem::swap(&mut self.u, &mut self.u_trial);
            let step = self.delta.iter().fold(0.0f64, |m, d| m.max(d.abs())) * accepted;
            if feasible && step < self.cfg.step_tolerance_m {
                return Ok(MpcStatus::Solved);
            }
        }
        // One more check of the final iterate's feasibility happens in
        // `plan_is_valid`.
        Ok(MpcStatus::MaxIterations)
    }

    fn solve_qp(&mut self, out: &mut MpcOutcome) -> Result<SolverStatus, MpcFailure> {
        self.solver
            .update_P(&self.p_vals)
            .map_err(|_| MpcFailure::Numerical)?;
        self.solver
            .update_q(&self.q)
            .map_err(|_| MpcFailure::Numerical)?;
        self.solver
            .update_b(&self.b)
            .map_err(|_| MpcFailure::Numerical)?;
        self.solver.solve();
        out.qp_solves += 1;
        out.qp_iterations += self.solver.solution.iterations;
        Ok(self.solver.solution.status)
    }

    /// Finds the most influential obstacle near the nominal path that the
    /// warm start has not yet passed on either side. Returns the obstacle,
    /// the step of its peak influence and the side direction (3-D, unit).
    fn side_candidate(&mut self, obs: &PredictedObstacles) -> Option<(usize, Vector3<f64>)> {
        let mut best: Option<(usize, usize, f64)> = None;
        for j in 0..obs.len() {
            let term = &self.terms[obs.class(j)];
            if term.weight <= 0.0 {
                continue;
            }
            for t in 0..self.h {
                let y = Self::mean_position(obs, j, t);
                let g = term.value(&self.zeta[t], &y) / term.weight;
                if g >= self.cfg.side_influence_fraction && best.is_none_or(|(_, _, bg)| g > bg) {
                    // Undecided: the warm start deviates by less than half a
                    // sigma towards the obstacle's side at this step.
                    let (dir, sigma) = self.side_direction(term, &y, t);
                    let dev = self.basis[t].offset(self.u_ws[2 * t], self.u_ws[2 * t + 1]);
                    if dev.dot(&dir).abs() < 0.5 * sigma {
                        best = Some((j, t, g));
                    }
                }
            }
        }
        let (j, t, _) = best?;
        let term = self.terms[obs.class(j)];
        let (dir, _) = self.side_direction(&term, &Self::mean_position(obs, j, t), t);
        Some((j, dir))
    }

    fn mean_position(obs: &PredictedObstacles, j: usize, t: usize) -> Vector3<f64> {
        if t == 0 {
            *obs.filtered(j)
        } else {
            let s = obs.samples(j, t);
            s.iter().sum::<Vector3<f64>>() / s.len() as f64
        }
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
    /// equilibrium deviation there (see [`clearance_m`]).
    fn seed_side(&mut self, obs: &PredictedObstacles, j: usize, dir: &Vector3<f64>, sign: f64) {
        self.u.copy_from_slice(&self.u_ws);
        let term = self.terms[obs.class(j)];
        let wa = self.cfg.attraction_per_m2;
        let dmax = self.cfg.max_deviation_m;
        for t in 0..self.h {
            let y = Self::mean_position(obs, j, t);
            self.influence[t] = term.value(&self.zeta[t], &y);
        }
        for t in 0..self.h {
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
            let ratio = self.influence[t] / (2.0 * wa * sigma * sigma);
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
    use super::*;
    use clarabel::algebra::TriangularMatrixChecks;

    #[test]
    fn sparsity_patterns_are_sorted_upper_triangular_and_complete() {
        let h = 4;
        let p = p_pattern(h);
        assert!(p.check_format().is_ok());
        assert!(p.is_triu());
        let a = a_pattern(h);
        assert!(a.check_format().is_ok());
        assert_eq!(a.m, ROWS_PER_STEP * h);
    }
}
