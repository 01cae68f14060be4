//! Discrete dynamic movement primitives (DMP), the imitation level of paper
//! 002: a demonstration turned into a point-to-point attractor that can be
//! replayed to a new start, a new goal and a new duration.
//!
//! The formulation is the one of `movement_primitives` 0.9.1
//! (`movement_primitives.dmp.DMP`, DFKI) with its defaults, reproduced
//! operation by operation so that its goldens
//! (`scripts/goldens/dmp_goldens.py`) agree to rounding.
//!
//! # Equations (per dimension d; reference function names in brackets)
//!
//! ```text
//! canonical system   tau z' = -alpha_z z,  z(0) = 1
//!                    z(t) = exp(-alpha_z t / tau),  alpha_z = -ln(0.01)      [phase, canonical_system_alpha(0.01, tau, 0)]
//! basis              c_i = z(i tau / (N - 1)),  i = 0..N-1                     [ForcingTerm._init_rbfs]
//!                    h_i = -ln(0.8) / (c_{i+1} - c_i)^2,  h_{N-1} = h_{N-2}
//!                    psi_i(z) = exp(-h_i (z - c_i)^2)                          [ForcingTerm._activations]
//! forcing term       f_d(z) = z sum_i w_{d,i} psi_i(z) / sum_i psi_i(z)       [ForcingTerm.forcing_term]
//! transformation     tau^2 y_d'' = alpha_y (beta_y (g_d - y_d) - tau y_d') + f_d(z)   [_dmp_acc]
//! ```
//!
//! `tau` is the execution time (s), `g` the goal, `y0` the start, `N` the
//! number of weights per dimension, `alpha_y = 25`, `beta_y = 6.25`
//! (critically damped) by default. Unlike Ijspeert's original, the forcing
//! term is *not* scaled by `g - y0`: a new goal moves the end point, it does
//! not stretch the shape. The start only enters as the initial state.
//!
//! ## Imitation  [`DMP.imitate` -> `dmp_imitate`, `determine_forces`, `ridge_regression`]
//!
//! ```text
//! tau = t_end - t_0,  y0 = y(t_0),  g = y(t_end)
//! y'  = G(y) / G(t),  y'_end = 0 (unless allow_final_velocity)      G = numpy.gradient with unit spacing:
//! y'' = G(y') / G(t), y''_end = 0                                      central differences, one-sided at the ends
//! F_{k,d} = tau^2 y''_{k,d} - alpha_y (beta_y (g_d - y_{k,d}) - tau y'_{k,d})
//! X_{i,k} = z_k psi_i(z_k) / sum_j psi_j(z_k),  z_k = z(t_k - t_0)
//! W^T = pinv(X X^T + lambda I) X F       (pinv by SVD, singular values <= 1e-15 s_max dropped)
//! ```
//!
//! ## Rollout  [`DMP.open_loop` -> `dmp_open_loop`, `dmp_step_rk4`]
//!
//! Samples `t_k = k dt` for `k < ceil((tau + dt) / dt)` (numpy's
//! `arange(0, tau + dt, dt)`, so the last sample can lie up to one step
//! past `tau`); one fourth-order Runge-Kutta step per interval (the
//! reference's default step function, `rk4`/`rk4-cython`; its `int_dt` is
//! not used by RK4), `h = t_k - t_{k-1}`:
//!
//! ```text
//! K0 = a(y, y', z(t_k))              a(y, v, z) = (alpha_y (beta_y (g - y) - tau v) + f(z)) / tau^2
//! K1 = a(y + h/2 y',  y' + h/2 K0, z(t_k + h/2))
//! K2 = a(y + h/2 C1,  y' + h/2 K1, z(t_k + h/2))      C1 = y' + h/2 K0,  C2 = y' + h/2 K1
//! K3 = a(y + h C2,    y' + h K2,   z(t_k + h))
//! y  <- y + h (y' + h/6 (K0 + K1 + K2)),   y' <- y' + h/6 (K0 + 2 K1 + 2 K2 + K3)
//! ```
//!
//! Note the phase times: the reference evaluates the forcing term at
//! `t_k, t_k + h/2, t_k + h` for the step *ending* at `t_k`, i.e. one step
//! late. This is reproduced on purpose (the goldens come from it); it makes
//! the forcing lag by `dt`, a first-order error in `dt`: reproducing the
//! golden demonstration (20 weights) is off by up to 5.6 mm at
//! `dt = 0.01 s` and 0.54 mm at `dt = 0.001 s`, against 0.06 mm at either
//! with the phase taken at the step start. Use a small `dt_s` when the
//! reproduction accuracy matters.
//!
//! A different execution time rebuilds the basis for the new `tau` (the
//! reference's `execution_time_` setter) and keeps the weights, so the whole
//! motion is time-scaled.
//!
//! # Where this differs from the reference (on purpose)
//!
//! * Demonstration times are shifted to start at 0. The reference computes
//!   the regression basis centres from `i tau / (N - 1)` without adding
//!   `t_0` (its comment: "lower_border is 0"), so for `t_0 != 0` it fits a
//!   shifted basis; for `t_0 = 0` (the goldens) both are identical.
//! * `alpha_y`, `beta_y` are one value for all dimensions (the reference
//!   also takes one per dimension); smooth scaling, coupling terms and the
//!   tracking-error gain (all off by default there) are not implemented.
//! * Inputs are validated (the reference mostly is not) and the rollout
//!   also returns velocities (the RK4 state) and accelerations (the
//!   transformation system at each sample).
//! * Linear algebra is nalgebra's SVD, not LAPACK: results agree to
//!   rounding times the condition number of `X X^T`.

use nalgebra::{DMatrix, SVD};
use serde::{Deserialize, Serialize};
use shm_schemas::{DmpModel, MAX_DMP_WEIGHTS_PER_DIM};

/// Phase reached at the end of the execution (the reference's
/// `canonical_system_alpha(0.01, ...)`).
pub const GOAL_PHASE: f64 = 0.01;
/// Value of one basis function at the neighbouring centre (the reference's
/// `overlap`, fixed at 0.8 by `DMP`).
pub const RBF_OVERLAP: f64 = 0.8;
/// The reference's default time between rollout samples (`DMP(dt=0.01)`).
pub const REFERENCE_DT_S: f64 = 0.01;
/// Fewest demonstration samples accepted: an acceleration needs three.
pub const MIN_SAMPLES: usize = 3;
/// Most weights per dimension accepted (the regression is an N x N SVD).
pub const MAX_WEIGHTS_PER_DIM: usize = 1000;
/// Most rollout samples accepted, so a tiny `dt_s` cannot exhaust memory.
pub const MAX_ROLLOUT_SAMPLES: usize = 1_000_000;
/// numpy's `pinv` default cutoff relative to the largest singular value.
const PINV_RCOND: f64 = 1e-15;
/// SVD iteration cap (nalgebra's own default is unbounded).
const SVD_MAX_ITERATIONS: usize = 10_000;

/// `alpha_z` of the canonical system, so that `z(tau) = GOAL_PHASE`.
pub fn alpha_z() -> f64 {
    -GOAL_PHASE.ln()
}

/// Phase `z(t) = exp(-alpha_z t / tau)` of the canonical system.
pub fn phase(t_s: f64, execution_time_s: f64) -> f64 {
    // Same operation order as the reference: (-alpha * (t - 0)) / tau.
    (-alpha_z() * t_s / execution_time_s).exp()
}

/// Why a DMP cannot be learned or rolled out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DmpError {
    /// Not enough demonstration samples to differentiate twice.
    #[error("demonstration has {samples} sample(s), need at least {min}")]
    TooFewSamples {
        /// Samples given.
        samples: usize,
        /// Minimum.
        min: usize,
    },
    /// Times and positions differ in length.
    #[error("{times} time stamp(s) but {positions} position sample(s)")]
    LengthMismatch {
        /// Time stamps given.
        times: usize,
        /// Position samples given.
        positions: usize,
    },
    /// Positions with zero dimensions.
    #[error("positions have no dimensions")]
    NoDimensions,
    /// A vector has the wrong number of dimensions.
    #[error("{what} has {found} dimension(s), expected {expected}")]
    DimensionMismatch {
        /// Which input.
        what: String,
        /// Dimensions expected.
        expected: usize,
        /// Dimensions found.
        found: usize,
    },
    /// A NaN or infinity in an input.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which value.
        what: String,
    },
    /// Time stamps must increase strictly (they divide the differences).
    #[error("time stamps must increase strictly: t[{index}] = {time_s} s after {previous_s} s")]
    NonMonotonicTimes {
        /// Index of the offending stamp.
        index: usize,
        /// The stamp before it, s.
        previous_s: f64,
        /// The offending stamp, s.
        time_s: f64,
    },
    /// A duration or step that is not a positive finite number.
    #[error("{what} = {value_s} s must be a positive finite number")]
    NonPositiveDuration {
        /// Which duration.
        what: &'static str,
        /// Its value, s.
        value_s: f64,
    },
    /// The rollout step is longer than the movement.
    #[error("dt = {dt_s} s is longer than the execution time {execution_time_s} s")]
    StepLongerThanDuration {
        /// Step, s.
        dt_s: f64,
        /// Execution time, s.
        execution_time_s: f64,
    },
    /// The rollout would have too many samples.
    #[error("rollout of {execution_time_s} s at dt = {dt_s} s exceeds {max} samples")]
    TooManySamples {
        /// Execution time, s.
        execution_time_s: f64,
        /// Step, s.
        dt_s: f64,
        /// Limit.
        max: usize,
    },
    /// A configuration value out of its domain.
    #[error("config {name} = {value}: {requirement}")]
    InvalidConfig {
        /// Field name.
        name: &'static str,
        /// Its value (as f64, counts included).
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
    /// Weights given to [`Dmp::from_weights`] do not fill n_dims x n_weights.
    #[error("{found} weight(s) given, expected {expected} (n_dims x n_weights_per_dim)")]
    WeightCount {
        /// Expected count.
        expected: usize,
        /// Found count.
        found: usize,
    },
    /// The regression produced non-finite numbers (inputs too large?).
    #[error("weight regression failed: {0}")]
    Regression(&'static str),
    /// The integration blew up (step too large for alpha_y, or huge inputs).
    #[error("rollout diverged (non-finite state) at t = {time_s} s; try a smaller dt")]
    Diverged {
        /// Time of the first non-finite sample, s.
        time_s: f64,
    },
}

/// Learning and integration parameters; `Default` is the reference's
/// (`DMP(n_dims)`, `imitate(T, Y)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DmpConfig {
    /// Basis functions per dimension, N (> 1).
    pub n_weights_per_dim: usize,
    /// Transformation system gain alpha_y (> 0).
    pub alpha_y: f64,
    /// Transformation system gain beta_y (> 0); alpha_y / 4 is critically damped.
    pub beta_y: f64,
    /// Ridge coefficient lambda of the weight regression (>= 0).
    pub regularization: f64,
    /// Keep the demonstration's final velocity in the target forces
    /// instead of forcing it to zero.
    pub allow_final_velocity: bool,
}

impl Default for DmpConfig {
    fn default() -> Self {
        Self {
            n_weights_per_dim: 10,
            alpha_y: 25.0,
            beta_y: 6.25,
            regularization: 0.0,
            allow_final_velocity: false,
        }
    }
}

impl DmpConfig {
    /// Checks every field's domain.
    pub fn validate(&self) -> Result<(), DmpError> {
        let n = self.n_weights_per_dim;
        if !(2..=MAX_WEIGHTS_PER_DIM).contains(&n) {
            return Err(DmpError::InvalidConfig {
                name: "n_weights_per_dim",
                value: n as f64,
                requirement: "must be between 2 and MAX_WEIGHTS_PER_DIM (1000)",
            });
        }
        for (name, value) in [("alpha_y", self.alpha_y), ("beta_y", self.beta_y)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DmpError::InvalidConfig {
                    name,
                    value,
                    requirement: "must be a positive finite number",
                });
            }
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return Err(DmpError::InvalidConfig {
                name: "regularization",
                value: self.regularization,
                requirement: "must be a finite number >= 0",
            });
        }
        Ok(())
    }
}

/// A sampled open-loop rollout. Positions are in the demonstration's units
/// (m for Cartesian paths), velocities per s, accelerations per s^2; one row
/// per sample.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rollout {
    /// Sample times from 0, s.
    pub times_s: Vec<f64>,
    /// Positions, `[sample][dim]`.
    pub positions: Vec<Vec<f64>>,
    /// Velocities (the integrator state), `[sample][dim]`.
    pub velocities: Vec<Vec<f64>>,
    /// Accelerations of the transformation system at each sample, `[sample][dim]`.
    pub accelerations: Vec<Vec<f64>>,
}

/// A learned DMP: the weights plus the demonstration's start, goal and
/// duration (the defaults of a rollout).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dmp {
    config: DmpConfig,
    n_dims: usize,
    /// Row-major `[dim][weight]`, like the reference's `get_weights()`.
    weights: Vec<f64>,
    start: Vec<f64>,
    goal: Vec<f64>,
    execution_time_s: f64,
}

/// Radial basis over the phase for one execution time.
struct Basis {
    centers: Vec<f64>,
    widths: Vec<f64>,
}

impl Basis {
    /// `ForcingTerm._init_rbfs` with `start_t = 0`; `n >= 2` and
    /// `execution_time_s > 0` are the caller's checks.
    fn new(n: usize, execution_time_s: f64) -> Self {
        let log_overlap = -RBF_OVERLAP.ln();
        let step_s = execution_time_s / (n - 1) as f64;
        let centers: Vec<f64> = (0..n)
            .map(|i| phase(i as f64 * step_s, execution_time_s))
            .collect();
        let mut widths: Vec<f64> = centers
            .windows(2)
            .map(|c| {
                let diff = c[1] - c[0];
                log_overlap / (diff * diff)
            })
            .collect();
        if let Some(&last) = widths.last() {
            widths.push(last);
        }
        Self { centers, widths }
    }

    /// Normalised activations `psi_i(z) / sum_j psi_j(z)`.
    fn activations(&self, z: f64) -> Vec<f64> {
        let mut a: Vec<f64> = self
            .centers
            .iter()
            .zip(&self.widths)
            .map(|(c, w)| {
                let d = z - c;
                (-w * (d * d)).exp()
            })
            .collect();
        let sum: f64 = a.iter().sum();
        for v in &mut a {
            *v /= sum;
        }
        a
    }
}

/// `numpy.gradient` with unit spacing and `edge_order=1`; `v.len() >= 2`.
fn gradient(v: &[f64]) -> Vec<f64> {
    let n = v.len();
    let mut out = vec![0.0; n];
    if n < 2 {
        return out;
    }
    out[0] = v[1] - v[0];
    out[n - 1] = v[n - 1] - v[n - 2];
    for (o, w) in out[1..n - 1].iter_mut().zip(v.windows(3)) {
        *o = (w[2] - w[0]) / 2.0;
    }
    out
}

fn check_finite(values: &[f64], what: impl Fn(usize) -> String) -> Result<(), DmpError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(DmpError::NonFinite { what: what(i) }),
        None => Ok(()),
    }
}

fn check_duration(what: &'static str, value_s: f64) -> Result<(), DmpError> {
    if value_s.is_finite() && value_s > 0.0 {
        Ok(())
    } else {
        Err(DmpError::NonPositiveDuration { what, value_s })
    }
}

/// Moore-Penrose pseudo-inverse as numpy's `pinv` (SVD, relative cutoff).
fn pinv(a: DMatrix<f64>) -> Result<DMatrix<f64>, DmpError> {
    let svd = SVD::try_new_unordered(a, true, true, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or(DmpError::Regression("SVD did not converge"))?;
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(DmpError::Regression("SVD without singular vectors")),
    };
    let s = svd.singular_values;
    let s_max = s.iter().copied().fold(0.0, f64::max);
    let cutoff = PINV_RCOND * s_max;
    let mut v_s = v_t.transpose();
    for (mut col, &sv) in v_s.column_iter_mut().zip(s.iter()) {
        let inv = if sv > cutoff { 1.0 / sv } else { 0.0 };
        col *= inv;
    }
    Ok(v_s * u.transpose())
}

impl Dmp {
    /// Learns the weights from one demonstration (`DMP.imitate`): start and
    /// goal are its first and last sample, the execution time its duration.
    ///
    /// `positions[k]` is the sample at `times_s[k]`, all of the same
    /// dimension.
    pub fn imitate<P: AsRef<[f64]>>(
        times_s: &[f64],
        positions: &[P],
        config: DmpConfig,
    ) -> Result<Self, DmpError> {
        config.validate()?;
        let n_samples = times_s.len();
        if positions.len() != n_samples {
            return Err(DmpError::LengthMismatch {
                times: n_samples,
                positions: positions.len(),
            });
        }
        if n_samples < MIN_SAMPLES {
            return Err(DmpError::TooFewSamples {
                samples: n_samples,
                min: MIN_SAMPLES,
            });
        }
        check_finite(times_s, |i| format!("times_s[{i}]"))?;
        for (i, w) in times_s.windows(2).enumerate() {
            if w[1] <= w[0] {
                return Err(DmpError::NonMonotonicTimes {
                    index: i + 1,
                    previous_s: w[0],
                    time_s: w[1],
                });
            }
        }
        let n_dims = positions.first().map_or(0, |p| p.as_ref().len());
        if n_dims == 0 {
            return Err(DmpError::NoDimensions);
        }
        for (k, p) in positions.iter().enumerate() {
            let p = p.as_ref();
            if p.len() != n_dims {
                return Err(DmpError::DimensionMismatch {
                    what: format!("positions[{k}]"),
                    expected: n_dims,
                    found: p.len(),
                });
            }
            check_finite(p, |d| format!("positions[{k}][{d}]"))?;
        }

        // Times from 0 (see the module doc); exact when times_s[0] == 0.
        let t0 = times_s[0];
        let t: Vec<f64> = times_s.iter().map(|ti| ti - t0).collect();
        let tau = t[n_samples - 1];
        check_duration("demonstration duration", tau)?;
        let dt = gradient(&t);

        // determine_forces
        let alpha = config.alpha_y;
        let beta = config.beta_y;
        let mut forces = DMatrix::<f64>::zeros(n_samples, n_dims);
        let mut start = Vec::with_capacity(n_dims);
        let mut goal = Vec::with_capacity(n_dims);
        for d in 0..n_dims {
            let y: Vec<f64> = positions.iter().map(|p| p.as_ref()[d]).collect();
            let mut yd: Vec<f64> = gradient(&y).iter().zip(&dt).map(|(g, h)| g / h).collect();
            if !config.allow_final_velocity {
                yd[n_samples - 1] = 0.0;
            }
            let mut ydd: Vec<f64> = gradient(&yd).iter().zip(&dt).map(|(g, h)| g / h).collect();
            ydd[n_samples - 1] = 0.0;
            let g = y[n_samples - 1];
            for k in 0..n_samples {
                forces[(k, d)] = tau * tau * ydd[k] - alpha * (beta * (g - y[k]) - yd[k] * tau);
            }
            start.push(y[0]);
            goal.push(g);
        }

        // design_matrix + ridge_regression
        let n_w = config.n_weights_per_dim;
        let basis = Basis::new(n_w, tau);
        let mut x = DMatrix::<f64>::zeros(n_w, n_samples);
        for (k, &tk) in t.iter().enumerate() {
            let z = phase(tk, tau);
            for (i, a) in basis.activations(z).into_iter().enumerate() {
                x[(i, k)] = z * a;
            }
        }
        if !forces.iter().chain(x.iter()).all(|v| v.is_finite()) {
            return Err(DmpError::Regression(
                "non-finite target forces (inputs too large?)",
            ));
        }
        let mut gram = &x * x.transpose();
        for i in 0..n_w {
            gram[(i, i)] += config.regularization;
        }
        let w_t = (pinv(gram)? * &x) * &forces; // n_w x n_dims
        if !w_t.iter().all(|v| v.is_finite()) {
            return Err(DmpError::Regression("non-finite weights"));
        }
        let weights = (0..n_dims)
            .flat_map(|d| (0..n_w).map(move |i| (i, d)))
            .map(|ij| w_t[ij])
            .collect();

        Ok(Self {
            config,
            n_dims,
            weights,
            start,
            goal,
            execution_time_s: tau,
        })
    }

    /// Rebuilds a DMP from published parts (weights row-major
    /// `[dim][weight]`, as [`Dmp::weights`] returns them).
    pub fn from_weights(
        config: DmpConfig,
        weights: Vec<f64>,
        start: Vec<f64>,
        goal: Vec<f64>,
        execution_time_s: f64,
    ) -> Result<Self, DmpError> {
        config.validate()?;
        let n_dims = start.len();
        if n_dims == 0 {
            return Err(DmpError::NoDimensions);
        }
        if goal.len() != n_dims {
            return Err(DmpError::DimensionMismatch {
                what: "goal".into(),
                expected: n_dims,
                found: goal.len(),
            });
        }
        let expected = n_dims.saturating_mul(config.n_weights_per_dim);
        if weights.len() != expected {
            return Err(DmpError::WeightCount {
                expected,
                found: weights.len(),
            });
        }
        check_finite(&weights, |i| format!("weights[{i}]"))?;
        check_finite(&start, |d| format!("start[{d}]"))?;
        check_finite(&goal, |d| format!("goal[{d}]"))?;
        check_duration("execution_time_s", execution_time_s)?;
        Ok(Self {
            config,
            n_dims,
            weights,
            start,
            goal,
            execution_time_s,
        })
    }

    /// Open-loop rollout (`configure(start_y, goal_y)`, `execution_time_`,
    /// `dt_`, `open_loop()`), sampled at `k dt_s` from 0 to `execution_time_s`
    /// (see the module doc for the grid and the integrator).
    pub fn rollout(
        &self,
        start: &[f64],
        goal: &[f64],
        execution_time_s: f64,
        dt_s: f64,
    ) -> Result<Rollout, DmpError> {
        for (what, v) in [("start", start), ("goal", goal)] {
            if v.len() != self.n_dims {
                return Err(DmpError::DimensionMismatch {
                    what: what.into(),
                    expected: self.n_dims,
                    found: v.len(),
                });
            }
            check_finite(v, |d| format!("{what}[{d}]"))?;
        }
        check_duration("execution_time_s", execution_time_s)?;
        check_duration("dt_s", dt_s)?;
        if dt_s > execution_time_s {
            return Err(DmpError::StepLongerThanDuration {
                dt_s,
                execution_time_s,
            });
        }
        // np.arange(0.0, tau + dt, dt): length ceil((stop - start) / step),
        // values start + k * (second - first).
        let length_f = ((execution_time_s + dt_s) - 0.0) / dt_s;
        if !(length_f.is_finite() && length_f <= MAX_ROLLOUT_SAMPLES as f64) {
            return Err(DmpError::TooManySamples {
                execution_time_s,
                dt_s,
                max: MAX_ROLLOUT_SAMPLES,
            });
        }
        let length = length_f.ceil() as usize;
        let delta_s = (0.0 + dt_s) - 0.0;
        let times_s: Vec<f64> = (0..length).map(|k| 0.0 + k as f64 * delta_s).collect();

        let system = System {
            basis: Basis::new(self.config.n_weights_per_dim, execution_time_s),
            weights: &self.weights,
            n_weights_per_dim: self.config.n_weights_per_dim,
            goal,
            alpha_y: self.config.alpha_y,
            beta_y: self.config.beta_y,
            tau: execution_time_s,
        };

        let mut y = start.to_vec();
        let mut yd = vec![0.0; self.n_dims];
        let mut positions = Vec::with_capacity(length);
        let mut velocities = Vec::with_capacity(length);
        let mut accelerations = Vec::with_capacity(length);
        let mut last_t = 0.0;
        for (k, &t) in times_s.iter().enumerate() {
            if k > 0 {
                system.rk4_step(last_t, t, &mut y, &mut yd);
            }
            let ydd = system.acceleration(&y, &yd, t);
            if !y.iter().chain(&yd).chain(&ydd).all(|v| v.is_finite()) {
                return Err(DmpError::Diverged { time_s: t });
            }
            positions.push(y.clone());
            velocities.push(yd.clone());
            accelerations.push(ydd);
            last_t = t;
        }
        Ok(Rollout {
            times_s,
            positions,
            velocities,
            accelerations,
        })
    }

    /// Rollout with the demonstration's start, goal and duration.
    pub fn reproduce(&self, dt_s: f64) -> Result<Rollout, DmpError> {
        self.rollout(&self.start, &self.goal, self.execution_time_s, dt_s)
    }

    /// All weights, row-major `[dim][weight]` (the reference's `get_weights()`).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The weights of one dimension, `None` past the last one.
    pub fn weights_of_dim(&self, dim: usize) -> Option<&[f64]> {
        let n = self.config.n_weights_per_dim;
        self.weights
            .get(dim.checked_mul(n)?..dim.checked_add(1)?.checked_mul(n)?)
    }

    /// Demonstration start (its first sample).
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// Demonstration goal (its last sample).
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// Demonstration duration, s.
    pub fn execution_time_s(&self) -> f64 {
        self.execution_time_s
    }

    /// Number of dimensions.
    pub fn n_dims(&self) -> usize {
        self.n_dims
    }

    /// The configuration it was learned with.
    pub fn config(&self) -> &DmpConfig {
        &self.config
    }

    /// The wire form inside a task model; `None` unless the DMP is 3-D with
    /// 2..=[`MAX_DMP_WEIGHTS_PER_DIM`] weights per dimension.
    pub fn to_wire(&self) -> Option<DmpModel> {
        let n = self.config.n_weights_per_dim;
        if self.n_dims != 3 || !(2..=MAX_DMP_WEIGHTS_PER_DIM).contains(&n) {
            return None;
        }
        let mut m = DmpModel {
            execution_time_s: self.execution_time_s,
            alpha_y: self.config.alpha_y,
            beta_y: self.config.beta_y,
            base_p_start_m: [self.start[0], self.start[1], self.start[2]],
            base_p_goal_m: [self.goal[0], self.goal[1], self.goal[2]],
            weights_per_dim: n as u32,
            ..DmpModel::default()
        };
        for dim in 0..3 {
            m.weights[dim * MAX_DMP_WEIGHTS_PER_DIM..dim * MAX_DMP_WEIGHTS_PER_DIM + n]
                .copy_from_slice(&self.weights[dim * n..(dim + 1) * n]);
        }
        Some(m)
    }

    /// Rebuilds a DMP from its wire form (a peer rolling a published model
    /// out to another goal); `None` for a model that carries no DMP.
    pub fn from_wire(m: &DmpModel) -> Option<Result<Self, DmpError>> {
        let n = m.weights_per_dim as usize;
        if n == 0 {
            return None;
        }
        if n > MAX_DMP_WEIGHTS_PER_DIM {
            return Some(Err(DmpError::WeightCount {
                expected: MAX_DMP_WEIGHTS_PER_DIM,
                found: n,
            }));
        }
        let weights = (0..3)
            .flat_map(|dim| {
                m.weights[dim * MAX_DMP_WEIGHTS_PER_DIM..dim * MAX_DMP_WEIGHTS_PER_DIM + n]
                    .iter()
                    .copied()
            })
            .collect();
        let config = DmpConfig {
            n_weights_per_dim: n,
            alpha_y: m.alpha_y,
            beta_y: m.beta_y,
            ..DmpConfig::default()
        };
        Some(Self::from_weights(
            config,
            weights,
            m.base_p_start_m.to_vec(),
            m.base_p_goal_m.to_vec(),
            m.execution_time_s,
        ))
    }
}

/// Transformation system for one rollout (fixed goal and execution time).
struct System<'a> {
    basis: Basis,
    weights: &'a [f64],
    n_weights_per_dim: usize,
    goal: &'a [f64],
    alpha_y: f64,
    beta_y: f64,
    tau: f64,
}

impl System<'_> {
    /// `f(z)` for every dimension.
    fn forcing(&self, z: f64) -> Vec<f64> {
        let a = self.basis.activations(z);
        self.weights
            .chunks_exact(self.n_weights_per_dim)
            .map(|w| z * w.iter().zip(&a).map(|(wi, ai)| wi * ai).sum::<f64>())
            .collect()
    }

    /// `_dmp_acc` without coupling, tracking or smooth scaling.
    fn acc(&self, y: &[f64], v: &[f64], f: &[f64]) -> Vec<f64> {
        let tau2 = self.tau * self.tau;
        self.goal
            .iter()
            .zip(y)
            .zip(v)
            .zip(f)
            .map(|(((g, y), v), f)| {
                (self.alpha_y * (self.beta_y * (g - y) - self.tau * v) + f) / tau2
            })
            .collect()
    }

    /// Acceleration at time `t_s` in state (`y`, `v`).
    fn acceleration(&self, y: &[f64], v: &[f64], t_s: f64) -> Vec<f64> {
        self.acc(y, v, &self.forcing(phase(t_s, self.tau)))
    }

    /// `dmp_step_rk4` from `last_t` to `t`, phases at `t, t + h/2, t + h`
    /// as in the reference (see the module doc).
    fn rk4_step(&self, last_t: f64, t: f64, y: &mut [f64], yd: &mut [f64]) {
        let h = t - last_t;
        let h_2 = 0.5 * h;
        let f0 = self.forcing(phase(t, self.tau));
        let f1 = self.forcing(phase(t + h_2, self.tau));
        let f2 = self.forcing(phase(t + h, self.tau));
        let axpy = |x: &[f64], s: f64, d: &[f64]| -> Vec<f64> {
            x.iter().zip(d).map(|(x, d)| x + s * d).collect()
        };

        let c0 = yd.to_vec();
        let k0 = self.acc(y, &c0, &f0);
        let c1 = axpy(yd, h_2, &k0);
        let k1 = self.acc(&axpy(y, h_2, &c0), &c1, &f1);
        let c2 = axpy(yd, h_2, &k1);
        let k2 = self.acc(&axpy(y, h_2, &c1), &c2, &f1);
        let c3 = axpy(yd, h, &k2);
        let k3 = self.acc(&axpy(y, h, &c2), &c3, &f2);

        let h_6 = h / 6.0;
        for (d, (yi, ydi)) in y.iter_mut().zip(yd.iter_mut()).enumerate() {
            *yi += h * (*ydi + h_6 * (k0[d] + k1[d] + k2[d]));
            *ydi += h_6 * (k0[d] + 2.0 * k1[d] + 2.0 * k2[d] + k3[d]);
        }
    }
}
