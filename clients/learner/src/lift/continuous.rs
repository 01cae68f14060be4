//! Continuous states and actions for the lift (beyond paper 003; its
//! future work: "using continuous state-action representation can make the
//! robot's action smoother").
//!
//! - State: the signed height difference `d = Z1 - Z2`, m, of the state's
//!   inclination (measured, or predicted as `learning.state_input` says),
//!   not a bin of it.
//! - Action: any hand step in `[-a_max, a_max]`, `a_max` the largest of the
//!   tabular steps (25 mm by default), not one of five.
//! - Reward and target: eq. 13 and eq. 14's `r + gamma max_a' Q(d', a')`,
//!   terminal at a levelling reset, as in the tabular learner.
//! - Q is quadratic in `(d, a)`: `Q = theta . [1, u, v, u^2, u v, v^2]`
//!   with `u = d / s`, `v = a / s` and `s` the height difference of one
//!   inclination bin (so the features are of order 1). With gamma 0 the
//!   best step levels the table, `a = d +` the person's expected motion;
//!   eq. 13's `-|d + dp - a|` is fitted by `-(d - a + c)^2` up to terms in
//!   `d` alone, which the features hold. The greedy step is then affine in
//!   `d`: a proportional controller whose gain and offset come from the
//!   rewards.
//! - Fit: fitted Q iteration (least squares with a small ridge, the targets
//!   recomputed from the last fit until it stops changing) over all the
//!   transitions explored so far. A batch fit is exact for its data and
//!   stable where semi-gradient steps on a quadratic need a tuned step size.
//! - Exploration: uniformly random steps in `[-a_max, a_max]`. Algorithm
//!   1's visit counts need discrete actions; random exploration is the
//!   paper's baseline.
//!
//! Pure: no IPC, no OS.

use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::qlearn::{LiftConfig, LiftError, LiftSim};

/// Features of the quadratic Q.
pub const FEATURES: usize = 6;

/// Ridge on the normal equations (features of order 1): keeps a fit on
/// fewer than [`FEATURES`] transitions defined, at a millionth of one
/// transition's weight (the constant feature is 1 in every one).
const RIDGE: f64 = 1e-6;

/// Fitted Q iteration stops when no parameter moved more than this.
const FIT_TOLERANCE: f64 = 1e-12;

/// At most this many sweeps (with gamma 0.2 the targets settle in ~20).
const MAX_SWEEPS: usize = 200;

/// A quadratic action-value function over a continuous height difference
/// and hand step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct QuadraticQ {
    /// Weights of `[1, u, v, u^2, u v, v^2]`, m (eq. 13's unit).
    pub theta: [f64; FEATURES],
    /// The feature scale `s`, m.
    pub scale_m: f64,
    /// The largest hand step, m.
    pub max_step_m: f64,
}

/// One explored transition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Transition {
    /// Height difference `Z1 - Z2` of the state, m.
    pub d_m: f64,
    /// The hand step taken, m.
    pub a_m: f64,
    /// Eq. 13, m.
    pub reward_m: f64,
    /// The next state's height difference, m (`None`: a levelling reset).
    pub next_d_m: Option<f64>,
}

fn features(scale_m: f64, d_m: f64, a_m: f64) -> SVector<f64, FEATURES> {
    let (u, v) = (d_m / scale_m, a_m / scale_m);
    SVector::from([1.0, u, v, u * u, u * v, v * v])
}

impl QuadraticQ {
    /// `Q(d, a)`, m.
    pub fn value(&self, d_m: f64, a_m: f64) -> f64 {
        SVector::from(self.theta).dot(&features(self.scale_m, d_m, a_m))
    }

    /// The greedy hand step for the height difference `d_m`, m, within
    /// `[-max_step_m, max_step_m]`, and its value.
    pub fn greedy(&self, d_m: f64) -> (f64, f64) {
        let t = &self.theta;
        let u = d_m / self.scale_m;
        let v_max = (self.max_step_m / self.scale_m).abs();
        if !(u.is_finite() && v_max.is_finite()) {
            return (0.0, self.value(d_m, 0.0));
        }
        // Q as a function of v: t2 v + t4 u v + t5 v^2 + terms in u.
        let (b, k) = (t[2] + t[4] * u, t[5]);
        let mut best = (-self.max_step_m, self.value(d_m, -self.max_step_m));
        let mut consider = |a_m: f64| {
            let q = self.value(d_m, a_m);
            if q > best.1 {
                best = (a_m, q);
            }
        };
        consider(self.max_step_m);
        if k < 0.0 {
            consider((-b / (2.0 * k)).clamp(-v_max, v_max) * self.scale_m);
        }
        best
    }

    /// The learned policy as a controller: the hand step for the state's
    /// inclination, m.
    pub fn hand_step_m(&self, inclination_rad: f64, table_length_m: f64) -> f64 {
        let d_m = table_length_m * inclination_rad.tan();
        if d_m.is_finite() {
            self.greedy(d_m).0
        } else {
            0.0
        }
    }
}

/// Explores the simulated lift for `iterations` with uniformly random hand
/// steps in `[-a_max, a_max]` (seeded as the tabular learner: the same
/// person for the same seed); `cfg` is validated first.
pub fn explore(
    cfg: &LiftConfig,
    iterations: usize,
    seed: u64,
) -> Result<Vec<Transition>, LiftError> {
    cfg.validate()?;
    let l = &cfg.learning;
    let length_m = cfg.sim.table_length_m;
    let a_max = max_step_m(cfg);
    let mut sim = LiftSim::new(&cfg.sim, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x00C0_4714);
    let mut out = Vec::with_capacity(iterations);
    for _ in 0..iterations {
        let d_m = length_m * sim.state_inclination_rad(l).tan();
        let a_m = rng.random_range(-a_max..=a_max);
        let step = sim.step(a_m);
        let next_d_m = (!step.reset).then(|| length_m * sim.state_inclination_rad(l).tan());
        out.push(Transition {
            d_m,
            a_m,
            reward_m: step.reward_m,
            next_d_m,
        });
    }
    Ok(out)
}

/// The largest tabular hand step, m: the continuous action's bound.
pub fn max_step_m(cfg: &LiftConfig) -> f64 {
    cfg.learning
        .hand_steps_m
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
}

/// The feature scale: one inclination bin's height difference, m.
pub fn scale_m(cfg: &LiftConfig) -> f64 {
    cfg.sim.table_length_m * cfg.learning.inclination_bin_rad.tan()
}

/// Fitted Q iteration on `transitions` with eq. 14's discount (`cfg`'s),
/// from a zero Q; `cfg` is validated first.
pub fn fit(cfg: &LiftConfig, transitions: &[Transition]) -> Result<QuadraticQ, LiftError> {
    cfg.validate()?;
    let gamma = cfg.learning.discount;
    let mut q = QuadraticQ {
        theta: [0.0; FEATURES],
        scale_m: scale_m(cfg),
        max_step_m: max_step_m(cfg),
    };
    let mut gram = SMatrix::<f64, FEATURES, FEATURES>::identity() * RIDGE;
    let phis: Vec<SVector<f64, FEATURES>> = transitions
        .iter()
        .map(|t| features(q.scale_m, t.d_m, t.a_m))
        .collect();
    for phi in &phis {
        gram += phi * phi.transpose();
    }
    let Some(chol) = gram.cholesky() else {
        // The ridge keeps the Gram matrix positive definite; a non-finite
        // transition is what can break it.
        return Err(LiftError::Config {
            key: "the explored transitions (from the [sim] settings)",
            value: format!("{} transitions", transitions.len()),
            rule: "must have finite height differences, steps and rewards",
        });
    };
    for _ in 0..MAX_SWEEPS {
        let mut rhs = SVector::<f64, FEATURES>::zeros();
        for (t, phi) in transitions.iter().zip(&phis) {
            let future = t.next_d_m.map_or(0.0, |d| q.greedy(d).1);
            rhs += phi * (t.reward_m + gamma * future);
        }
        let theta = chol.solve(&rhs);
        let moved = theta
            .iter()
            .zip(&q.theta)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        q.theta = theta.into();
        if moved < FIT_TOLERANCE {
            break;
        }
    }
    Ok(q)
}

/// Explores for `iterations` and fits: the continuous learner's policy
/// after that budget.
pub fn learn_continuous(
    cfg: &LiftConfig,
    iterations: usize,
    seed: u64,
) -> Result<QuadraticQ, LiftError> {
    fit(cfg, &explore(cfg, iterations, seed)?)
}
