//! Gaussian-process regression over one input (time or phase): the
//! mimicking level of paper 002 (section 3), the smooth nominal trajectory
//! zeta^N with its variance from a few noisy demonstrations.
//!
//! # Model
//!
//! ```text
//! k(a, b) = c exp(-(a - b)^2 / (2 l^2)) + s_n^2 [a == b]     (ConstantKernel * RBF + WhiteKernel)
//! K = k(X, X) + jitter I,  L L^T = K,  alpha = K^-1 y~
//! mean(x*) = y_mean + y_std k(x*, X) alpha
//! var(x*)  = y_std^2 (k(x*, x*) - v^T v),  L v = k(X, x*)
//! log p(y~ | X, theta) = -1/2 y~^T alpha - sum_i log L_ii - n/2 log 2 pi
//! ```
//!
//! with `y~ = (y - y_mean) / y_std` (targets normalised, as scikit-learn's
//! `normalize_y=True`; the population standard deviation), and the
//! hyperparameters `theta = (log c, log l, log s_n^2)` chosen by maximising
//! the log marginal likelihood with L-BFGS (`argmin`) using its analytic
//! gradient `1/2 tr((alpha alpha^T - K^-1) dK/dtheta)`. The predictive
//! variance includes the white-noise term at the query point (what
//! scikit-learn's `predict(return_std=True)` returns);
//! [`Gp::predict_latent`] leaves it out (the variance of the mean function).
//!
//! The golden test compares with scikit-learn's `GaussianProcessRegressor`
//! (`scripts/goldens/gp_goldens.py`).

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::{DMatrix, DVector};

/// Why a GP cannot be fitted or evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpError {
    /// Inputs and targets differ in length, or there are none.
    #[error("{inputs} input(s) and {targets} target(s): need the same number, at least one")]
    Shape {
        /// Inputs given.
        inputs: usize,
        /// Targets given.
        targets: usize,
    },
    /// A non-finite input or target.
    #[error("{what} {index} is not finite")]
    NotFinite {
        /// "input" or "target".
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// A hyperparameter is not a positive finite number.
    #[error("kernel {name} = {value} must be a positive finite number")]
    BadKernel {
        /// The hyperparameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The kernel matrix is not numerically positive definite.
    #[error("the kernel matrix is not positive definite (duplicate inputs with too little noise?)")]
    NotPositiveDefinite,
    /// The hyperparameter search failed.
    #[error("hyperparameter search failed: {0}")]
    Optimiser(String),
}

/// Hyperparameters of `c * RBF(l) + WhiteKernel(s_n^2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kernel {
    /// Signal variance c (of the normalised targets).
    pub signal_variance: f64,
    /// RBF length scale l, input units.
    pub length_scale: f64,
    /// White-noise variance s_n^2 (of the normalised targets).
    pub noise_variance: f64,
}

impl Kernel {
    fn check(&self) -> Result<(), GpError> {
        for (name, value) in [
            ("signal_variance", self.signal_variance),
            ("length_scale", self.length_scale),
            ("noise_variance", self.noise_variance),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(GpError::BadKernel { name, value });
            }
        }
        Ok(())
    }

    /// `(log c, log l, log s_n^2)`, scikit-learn's `kernel.theta`.
    pub fn theta(&self) -> [f64; 3] {
        [
            self.signal_variance.ln(),
            self.length_scale.ln(),
            self.noise_variance.ln(),
        ]
    }

    /// From `(log c, log l, log s_n^2)`.
    pub fn from_theta(theta: &[f64; 3]) -> Self {
        Self {
            signal_variance: theta[0].exp(),
            length_scale: theta[1].exp(),
            noise_variance: theta[2].exp(),
        }
    }

    fn rbf(&self, a: f64, b: f64) -> f64 {
        let d = (a - b) / self.length_scale;
        self.signal_variance * (-0.5 * d * d).exp()
    }
}

/// Fitting options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Added to the kernel matrix's diagonal for numerical stability
    /// (scikit-learn's `alpha`, default 1e-10).
    pub jitter: f64,
    /// Maximise the marginal likelihood over the hyperparameters (from the
    /// given kernel); `false` keeps the kernel as given.
    pub optimise: bool,
    /// Bounds of every hyperparameter (c, l, s_n^2), as scikit-learn's
    /// default `(1e-5, 1e5)`; an optimum outside is clamped onto them.
    pub bounds: (f64, f64),
    /// Bounds of the length scale alone (within `bounds`), input units:
    /// a smoothness prior. The search is penalised outside them (a steep
    /// quadratic in log space) and the result clamped onto them.
    pub length_scale_bounds: (f64, f64),
    /// L-BFGS iterations at most.
    pub max_iterations: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            jitter: 1e-10,
            optimise: true,
            bounds: (1e-5, 1e5),
            length_scale_bounds: (1e-5, 1e5),
            max_iterations: 200,
        }
    }
}

/// A fitted GP.
#[derive(Debug, Clone)]
pub struct Gp {
    x: Vec<f64>,
    kernel: Kernel,
    y_mean: f64,
    y_std: f64,
    /// Lower Cholesky factor of K.
    l: DMatrix<f64>,
    alpha: DVector<f64>,
    log_marginal_likelihood: f64,
}

/// The normalised problem the hyperparameter search works on.
struct Problem<'a> {
    x: &'a [f64],
    y: DVector<f64>,
    jitter: f64,
    /// log of the length-scale bounds.
    log_l: (f64, f64),
}

/// Steepness of the penalty outside the length-scale bounds (log units).
const BOUND_PENALTY: f64 = 1e4;

impl Problem<'_> {
    /// Penalty and its derivative for log length scale `t`.
    fn bound_penalty(&self, t: f64) -> (f64, f64) {
        let excess = if t < self.log_l.0 {
            t - self.log_l.0
        } else if t > self.log_l.1 {
            t - self.log_l.1
        } else {
            0.0
        };
        (
            BOUND_PENALTY * excess * excess,
            2.0 * BOUND_PENALTY * excess,
        )
    }
}

/// `c RBF(l)` over `x` (no noise).
fn rbf_matrix(x: &[f64], kernel: &Kernel) -> DMatrix<f64> {
    let n = x.len();
    let mut r = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in 0..=i {
            let v = kernel.rbf(x[i], x[j]);
            r[(i, j)] = v;
            r[(j, i)] = v;
        }
    }
    r
}

/// `K = R + (s_n^2 + jitter) I`.
fn with_noise(mut r: DMatrix<f64>, kernel: &Kernel, jitter: f64) -> DMatrix<f64> {
    for i in 0..r.nrows() {
        r[(i, i)] += kernel.noise_variance + jitter;
    }
    r
}

/// Log marginal likelihood of `y` and `alpha = K^-1 y` from K's Cholesky
/// factorisation.
fn lml_of(chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>, y: &DVector<f64>) -> (f64, DVector<f64>) {
    let alpha = chol.solve(y);
    let log_det_half: f64 = chol.l_dirty().diagonal().iter().map(|v| v.ln()).sum();
    let n = y.len() as f64;
    let lml = -0.5 * y.dot(&alpha) - log_det_half - 0.5 * n * (2.0 * std::f64::consts::PI).ln();
    (lml, alpha)
}

/// Log marginal likelihood and its gradient in theta.
fn lml_and_gradient(p: &Problem, kernel: &Kernel, want_gradient: bool) -> Option<(f64, [f64; 3])> {
    let n = p.x.len();
    let r = rbf_matrix(p.x, kernel); // the RBF part, c included
    let chol = with_noise(r.clone(), kernel, p.jitter).cholesky()?;
    let (lml, alpha) = lml_of(&chol, &p.y);
    if !want_gradient {
        return Some((lml, [0.0; 3]));
    }
    // W = alpha alpha^T - K^-1; grad_i = 1/2 sum(W o dK_i).
    let k_inv = chol.inverse();
    let mut g = [0.0; 3];
    let l2 = kernel.length_scale * kernel.length_scale;
    for i in 0..n {
        for j in 0..n {
            let w = alpha[i] * alpha[j] - k_inv[(i, j)];
            let d = p.x[i] - p.x[j];
            g[0] += w * r[(i, j)];
            g[1] += w * r[(i, j)] * d * d / l2;
            if i == j {
                g[2] += w * kernel.noise_variance;
            }
        }
    }
    Some((lml, g.map(|v| 0.5 * v)))
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, theta: &Self::Param) -> Result<f64, argmin::core::Error> {
        let kernel = Kernel::from_theta(&[theta[0], theta[1], theta[2]]);
        // A kernel that is not positive definite is infinitely unlikely.
        let (penalty, _) = self.bound_penalty(theta[1]);
        // Per point: the same optimum, and gradients of order one, so the
        // line search's first step stays where the kernel is defined.
        let n = self.x.len() as f64;
        Ok(lml_and_gradient(self, &kernel, false).map_or(f64::INFINITY, |(l, _)| penalty - l / n))
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, theta: &Self::Param) -> Result<Vec<f64>, argmin::core::Error> {
        let kernel = Kernel::from_theta(&[theta[0], theta[1], theta[2]]);
        match lml_and_gradient(self, &kernel, true) {
            Some((_, g)) => {
                let (_, dp) = self.bound_penalty(theta[1]);
                let n = self.x.len() as f64;
                Ok(vec![-g[0] / n, dp - g[1] / n, -g[2] / n])
            }
            None => Err(argmin::core::Error::msg(
                "kernel matrix not positive definite",
            )),
        }
    }
}

impl Gp {
    /// Fits targets `y` at inputs `x` (any order; repeated inputs are fine
    /// with noise), from `kernel` (the start of the search when
    /// `options.optimise`).
    pub fn fit(
        x: &[f64],
        y: &[f64],
        kernel: Kernel,
        options: &FitOptions,
    ) -> Result<Self, GpError> {
        if x.len() != y.len() || x.is_empty() {
            return Err(GpError::Shape {
                inputs: x.len(),
                targets: y.len(),
            });
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(GpError::NotFinite {
                what: "input",
                index: i,
            });
        }
        if let Some(i) = y.iter().position(|v| !v.is_finite()) {
            return Err(GpError::NotFinite {
                what: "target",
                index: i,
            });
        }
        kernel.check()?;
        let n = y.len() as f64;
        let y_mean = y.iter().sum::<f64>() / n;
        let var = y.iter().map(|v| (v - y_mean).powi(2)).sum::<f64>() / n;
        // scikit-learn's _handle_zeros_in_scale: a constant target keeps scale 1.
        let y_std = if var.sqrt() < 10.0 * f64::EPSILON {
            1.0
        } else {
            var.sqrt()
        };
        let y_norm = DVector::from_iterator(y.len(), y.iter().map(|v| (v - y_mean) / y_std));
        let l_lo = options.length_scale_bounds.0.max(options.bounds.0);
        let l_hi = options.length_scale_bounds.1.min(options.bounds.1);
        let problem = Problem {
            x,
            y: y_norm.clone(),
            jitter: options.jitter,
            log_l: (l_lo.ln(), l_hi.ln()),
        };
        let kernel = if options.optimise {
            let start = kernel.theta().to_vec();
            let linesearch = MoreThuenteLineSearch::new();
            let solver = LBFGS::new(linesearch, 10)
                .with_tolerance_grad(1e-12)
                .and_then(|s| s.with_tolerance_cost(1e-15))
                .map_err(|e| GpError::Optimiser(e.to_string()))?;
            let result = Executor::new(problem, solver)
                .configure(|s| s.param(start).max_iters(options.max_iterations))
                .ctrlc(false)
                .timer(false)
                .run()
                .map_err(|e| GpError::Optimiser(e.to_string()))?;
            let best = result
                .state()
                .get_best_param()
                .cloned()
                .ok_or_else(|| GpError::Optimiser("no parameter found".into()))?;
            let (lo, hi) = (options.bounds.0.ln(), options.bounds.1.ln());
            let clamp = |v: f64| v.clamp(lo, hi);
            let l = best[1].clamp(l_lo.ln(), l_hi.ln());
            Kernel::from_theta(&[clamp(best[0]), clamp(l), clamp(best[2])])
        } else {
            kernel
        };
        Self::build(x, y_mean, y_std, &y_norm, kernel, options.jitter)
    }

    fn build(
        x: &[f64],
        y_mean: f64,
        y_std: f64,
        y_norm: &DVector<f64>,
        kernel: Kernel,
        jitter: f64,
    ) -> Result<Self, GpError> {
        let chol = with_noise(rbf_matrix(x, &kernel), &kernel, jitter)
            .cholesky()
            .ok_or(GpError::NotPositiveDefinite)?;
        let (lml, alpha) = lml_of(&chol, y_norm);
        let l = chol.l();
        Ok(Self {
            x: x.to_vec(),
            kernel,
            y_mean,
            y_std,
            l,
            alpha,
            log_marginal_likelihood: lml,
        })
    }

    /// The kernel in use (fitted or given).
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Log marginal likelihood of the normalised targets at the kernel in use.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.log_marginal_likelihood
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True without training points (never: `fit` refuses that).
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The target mean and scale used to normalise.
    pub fn normalisation(&self) -> (f64, f64) {
        (self.y_mean, self.y_std)
    }

    /// Mean and predictive variance (white noise included) at `xs`.
    pub fn predict(&self, xs: &[f64]) -> (Vec<f64>, Vec<f64>) {
        self.predict_with(xs, self.kernel.noise_variance)
    }

    /// Mean and variance of the latent function (no white noise) at `xs`.
    pub fn predict_latent(&self, xs: &[f64]) -> (Vec<f64>, Vec<f64>) {
        self.predict_with(xs, 0.0)
    }

    fn predict_with(&self, xs: &[f64], noise: f64) -> (Vec<f64>, Vec<f64>) {
        let n = self.x.len();
        let mut mean = Vec::with_capacity(xs.len());
        let mut var = Vec::with_capacity(xs.len());
        let mut kx = DVector::zeros(n);
        for &q in xs {
            for i in 0..n {
                kx[i] = self.kernel.rbf(q, self.x[i]);
            }
            mean.push(self.y_mean + self.y_std * kx.dot(&self.alpha));
            // v = L^-1 k(X, x*); the factor is lower triangular and positive
            // on the diagonal (it came from a Cholesky factorisation).
            let v = self
                .l
                .solve_lower_triangular(&kx)
                .unwrap_or_else(|| DVector::zeros(n));
            let prior = self.kernel.signal_variance + noise;
            var.push((prior - v.norm_squared()).max(0.0) * self.y_std * self.y_std);
        }
        (mean, var)
    }
}
