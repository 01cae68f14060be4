//! The MPC's configuration: the problem's weights, bounds and iteration
//! budgets ([`MpcConfig`]) and the clarabel QP tolerances
//! ([`QpTolerances`]), checked by [`MpcConfig::validate`].

use nalgebra::Vector3;

use super::{MAX_SQP_ITERATIONS, MpcError, bad};

/// Tolerances and limits of the clarabel QP solves (the fallback of the
/// dual active-set method, or every constrained QP without it).
///
/// The task needs millimetre-level accuracy: each QP is a local model of a
/// nonlinear cost, re-solved every 20 ms, and its feasibility error is
/// absorbed by [`MpcConfig::constraint_margin_m`] (keep the margin at least
/// twice `feas`). The bench `tgp` reports the effect of each setting
/// (`ablation_clarabel_*` keys).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpTolerances {
    /// Absolute duality gap (cost units).
    pub gap_abs: f64,
    /// Relative duality gap.
    pub gap_rel: f64,
    /// Primal/dual feasibility (m for the primal residual).
    pub feas: f64,
    /// kappa/tau ratio (infeasibility detection).
    pub ktratio: f64,
    /// Interior-point iterations per QP.
    pub max_iter: u32,
    /// Iterative-refinement steps per KKT solve; 0 turns refinement off.
    pub refinement_steps: u32,
    /// Static regularisation of the KKT diagonal.
    pub static_regularization: f64,
    /// clarabel's Ruiz equilibration (computed once from the set-up
    /// placeholder values, reapplied on every update).
    pub equilibrate: bool,
}

impl QpTolerances {
    /// The settings before tuning (1e-7 / 1e-6 / 1e-7, clarabel's
    /// refinement and regularisation defaults), kept for comparison.
    pub fn untuned() -> Self {
        Self {
            gap_abs: 1e-7,
            gap_rel: 1e-6,
            feas: 1e-7,
            ktratio: 1e-6,
            max_iter: 50,
            refinement_steps: 10,
            static_regularization: 1e-8,
            equilibrate: false,
        }
    }
}

impl Default for QpTolerances {
    fn default() -> Self {
        // From the bench `tgp` ablation: iterative refinement off halves the
        // solve time at the same cost (the regularised KKT solves are
        // accurate to ~1e-8, far below the task's millimetre); looser gaps
        // save under 10 % of the iterations but need a larger margin, which
        // costs more than they save; a lower max_iter fails cycles;
        // regularisation, ktratio and equilibration change nothing.
        Self {
            gap_abs: 1e-7,
            gap_rel: 1e-6,
            feas: 1e-7,
            ktratio: 1e-6,
            max_iter: 50,
            refinement_steps: 0,
            static_regularization: 1e-8,
            equilibrate: false,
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
    /// Longest nominal trajectory (samples) [`Mpc::set_nominal`](super::Mpc::set_nominal) accepts.
    pub max_nominal_len: usize,
    /// Attraction weight w_a, 1/m^2.
    pub attraction_per_m2: f64,
    /// Near an anchor point of the nominal (a grasp, a release: see
    /// [`Mpc::set_anchors`](super::Mpc::set_anchors)) the attraction rises to this multiple of w_a
    /// (>= 1; 1: off), ...
    pub anchor_attraction_scale: f64,
    /// ... linearly in the distance from the anchor, over this radius, m.
    pub anchor_radius_m: f64,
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
    /// Most SQP iterations per cycle (per side when both are evaluated).
    pub sqp_iterations: usize,
    /// Real-time iteration: after the first SQP iteration of a cycle a
    /// further one runs only when the last accepted step (max norm) was
    /// larger than this, m; 0 runs all [`sqp_iterations`](Self::sqp_iterations).
    pub sqp_continue_step_m: f64,
    /// An SQP step below this (max norm, m) counts as converged.
    pub step_tolerance_m: f64,
    /// Solve without the workspace rows when none of them can bind inside
    /// the step's box (a smaller QP, same solution).
    pub drop_slack_workspace_rows: bool,
    /// Try the unconstrained Newton step `-P^-1 grad` first (a block
    /// tridiagonal solve): when it satisfies every row it is the QP's
    /// solution (P is positive definite) and clarabel is not called.
    pub newton_shortcut: bool,
    /// Solve the QP with the dense dual active-set method (exact, work
    /// grows with the active rows), clarabel only when it gives up.
    pub active_set_qp: bool,
    /// Evaluate both sides of an obstacle near the path.
    pub both_sides: bool,
    /// With `both_sides`: also evaluate passing over the columns near the
    /// path (classes with a height, see [`super::utility`]).
    pub over_columns: bool,
    /// With `both_sides`: the previous plan (shifted) is kept unless another
    /// candidate's cost is lower by this fraction of its cost (0: the
    /// previous plan is not a candidate, the cheapest seed wins).
    pub switch_hysteresis: f64,
    /// An obstacle "is near the path" when its term at a nominal point
    /// exceeds this fraction of its weight.
    pub side_influence_fraction: f64,
    /// ... and, for the two-sided evaluation to run, the warm start there
    /// is closer to the obstacle than this many of the term's sigmas
    /// (Mahalanobis distance: it threatens the plan). Infinite by default:
    /// a finite radius halves the two-sided cycles' share of the p99 time,
    /// but its effect on the cost depends on the scene (bench `tgp`,
    /// `ablation_side_threat_*`: -0.3 % to +1.7 % in the recordings tried).
    pub side_threat_sigmas: f64,
    /// With `both_sides`: SQP iterations each candidate gets before they
    /// are compared; the cheapest then runs the rest of
    /// [`sqp_iterations`](Self::sqp_iterations). 0: every candidate runs the
    /// whole budget (the solver before 2026-12-25: up to 4x the one-sided
    /// work in one cycle).
    pub side_probe_iterations: usize,
    /// Tangent used when the nominal trajectory never moves.
    pub fallback_tangent: Vector3<f64>,
    /// clarabel settings.
    pub qp: QpTolerances,
}

impl MpcConfig {
    /// The solver before tuning, the rest as `self` (for comparisons):
    /// clarabel solves every QP, with all rows and
    /// [`QpTolerances::untuned`]; always `sqp_iterations` iterations; the
    /// two-sided evaluation whenever the side is undecided, each candidate
    /// to the whole budget.
    pub fn untuned(&self) -> Self {
        Self {
            constraint_margin_m: 1e-6,
            sqp_continue_step_m: 0.0,
            drop_slack_workspace_rows: false,
            newton_shortcut: false,
            active_set_qp: false,
            side_threat_sigmas: f64::INFINITY,
            side_probe_iterations: 0,
            qp: QpTolerances::untuned(),
            ..self.clone()
        }
    }
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon_steps: 15,
            max_obstacles: 10,
            max_nominal_len: 4096,
            attraction_per_m2: 100.0,
            anchor_attraction_scale: 1.0,
            anchor_radius_m: 0.04,
            smoothness_per_m2: 20.0,
            max_action_m: Vector3::repeat(0.01),
            workspace_min_m: Vector3::new(-0.8, -0.8, 0.0),
            workspace_max_m: Vector3::new(0.8, 0.8, 1.0),
            max_deviation_m: 0.3,
            trust_region_m: 0.05,
            constraint_margin_m: 1e-6,
            sqp_iterations: 2,
            sqp_continue_step_m: 2e-3,
            step_tolerance_m: 1e-5,
            drop_slack_workspace_rows: true,
            newton_shortcut: true,
            active_set_qp: true,
            both_sides: true,
            over_columns: true,
            switch_hysteresis: 0.1,
            side_influence_fraction: 0.05,
            side_threat_sigmas: f64::INFINITY,
            side_probe_iterations: 1,
            fallback_tangent: Vector3::z(),
            qp: QpTolerances::default(),
        }
    }
}

impl MpcConfig {
    /// Checks every value's range (what [`Mpc::new`](super::Mpc::new) needs), without
    /// building anything: a task file is checked with it where no MPC is
    /// built (the learner).
    ///
    /// # Errors
    /// [`MpcError::Config`](super::MpcError::Config) naming the field.
    pub fn validate(&self) -> Result<(), MpcError> {
        if self.horizon_steps == 0 || self.horizon_steps > 200 {
            return Err(bad("horizon_steps", self.horizon_steps));
        }
        if self.max_nominal_len == 0 {
            return Err(bad("max_nominal_len", self.max_nominal_len));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.attraction_per_m2) {
            return Err(bad("attraction_per_m2", self.attraction_per_m2));
        }
        if !(self.anchor_attraction_scale.is_finite() && self.anchor_attraction_scale >= 1.0) {
            return Err(bad("anchor_attraction_scale", self.anchor_attraction_scale));
        }
        if !positive(self.anchor_radius_m) {
            return Err(bad("anchor_radius_m", self.anchor_radius_m));
        }
        if !(self.smoothness_per_m2.is_finite() && self.smoothness_per_m2 >= 0.0) {
            return Err(bad("smoothness_per_m2", self.smoothness_per_m2));
        }
        if !self
            .max_action_m
            .iter()
            .all(|v| positive(*v - self.constraint_margin_m))
        {
            return Err(bad("max_action_m", self.max_action_m));
        }
        let span = self.workspace_max_m - self.workspace_min_m;
        if !span
            .iter()
            .all(|v| positive(*v - 2.0 * self.constraint_margin_m))
        {
            return Err(bad(
                "workspace_min_m/workspace_max_m",
                (self.workspace_min_m, self.workspace_max_m),
            ));
        }
        if !positive(self.max_deviation_m) {
            return Err(bad("max_deviation_m", self.max_deviation_m));
        }
        if !positive(self.trust_region_m) {
            return Err(bad("trust_region_m", self.trust_region_m));
        }
        if !(self.constraint_margin_m.is_finite() && self.constraint_margin_m >= 0.0) {
            return Err(bad("constraint_margin_m", self.constraint_margin_m));
        }
        // Each iteration is a QP solve inside one 20 ms task period: a
        // budget beyond MAX_SQP_ITERATIONS is a typo, and 2^63 a hang.
        if self.sqp_iterations == 0 || self.sqp_iterations > MAX_SQP_ITERATIONS {
            return Err(bad("sqp_iterations", self.sqp_iterations));
        }
        if self.sqp_continue_step_m.is_nan() || self.sqp_continue_step_m < 0.0 {
            return Err(bad("sqp_continue_step_m", self.sqp_continue_step_m));
        }
        if !(self.switch_hysteresis.is_finite() && (0.0..1.0).contains(&self.switch_hysteresis)) {
            return Err(bad("switch_hysteresis", self.switch_hysteresis));
        }
        if self.side_threat_sigmas.is_nan() || self.side_threat_sigmas <= 0.0 {
            return Err(bad("side_threat_sigmas", self.side_threat_sigmas));
        }
        if self.side_probe_iterations > MAX_SQP_ITERATIONS {
            return Err(bad("side_probe_iterations", self.side_probe_iterations));
        }
        if !positive(self.fallback_tangent.norm()) {
            return Err(bad("fallback_tangent", self.fallback_tangent));
        }
        let qp = self.qp;
        if !(positive(qp.gap_abs) && positive(qp.gap_rel) && positive(qp.feas)) {
            return Err(bad("qp tolerances", qp));
        }
        if !(positive(qp.ktratio) && qp.max_iter > 0 && positive(qp.static_regularization)) {
            return Err(bad("qp settings", qp));
        }
        Ok(())
    }
}
