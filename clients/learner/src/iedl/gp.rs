//! GP regression over the joint state-action space with an ARD RBF kernel
//! (paper 000, eq. 1-3), updated one trial at a time.
//!
//! # Model
//!
//! ```text
//! k(a, b) = s_f^2 exp(-1/2 sum_d ((a_d - b_d) / w_d)^2)        (ARD RBF, widths w_d)
//! y_i = f(x_i) + e,  e ~ N(0, s_n^2),  f ~ GP(m_0, k)
//! L L^T = K + s_n^2 I,   z = L^-1 (y - m_0),   alpha = L^-T z
//! mu(x*)      = m_0 + k*^T alpha
//! sigma^2(x*) = s_f^2 - v^T v,   L v = k*          (the latent f, without s_n^2)
//! ```
//!
//! The hyperparameters are fixed (the papers set the widths by hand: 0.2
//! and 0.02 for the object location, 0.02 and 0.002 for the motion
//! parameters, for the successful and the failed trials).
//!
//! # Incremental update
//!
//! A new example `(x_n, y_n)` extends the factor by one row instead of
//! refactoring (O(n^2) instead of O(n^3)):
//!
//! ```text
//! l = L^-1 k(X, x_n),   d = sqrt(s_f^2 + s_n^2 - l^T l),   L' = [[L, 0], [l^T, d]]
//! z_n = (y_n - m_0 - l^T z) / d
//! ```
//!
//! and `alpha` is re-solved from `z` (one O(n^2) back substitution). The
//! factor is stored packed by rows. The golden test compares with
//! scikit-learn's `GaussianProcessRegressor` (`scripts/goldens/iedl_gp_goldens.py`)
//! and the incremental factor with a batch Cholesky.
//!
//! # Gradients
//!
//! For the Rprop searches over the action (eq. 8, 9):
//! `d mu / d x_d = sum_i alpha_i dk_i / d x_d` and
//! `d sigma^2 / d x_d = -2 sum_i w_i dk_i / d x_d` with `w = L^-T v`, where
//! `dk_i / d x_d = -k_i (x_d - x_i,d) / w_d^2`.

/// Why a GP cannot be built or updated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpError {
    /// A kernel parameter is out of its domain.
    #[error("kernel {name} = {value}: {rule}")]
    BadKernel {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        rule: &'static str,
    },
    /// An input has the wrong number of dimensions.
    #[error("input has {got} dimensions, the GP {want}")]
    Dimension {
        /// Given.
        got: usize,
        /// Expected.
        want: usize,
    },
    /// A non-finite input or target.
    #[error("example {index}: {what} is not finite")]
    NotFinite {
        /// Index the example would have had.
        index: usize,
        /// "input" or "target".
        what: &'static str,
    },
    /// The new example makes the kernel matrix singular (an input repeated
    /// with too little noise).
    #[error(
        "example {index} makes the kernel matrix singular (pivot {pivot:e}): an input repeated without observation noise?"
    )]
    Singular {
        /// Index of the example.
        index: usize,
        /// The squared pivot.
        pivot: f64,
    },
}

/// The ARD RBF kernel plus observation noise and the prior mean.
#[derive(Debug, Clone, PartialEq)]
pub struct ArdKernel {
    /// Signal variance s_f^2 (> 0).
    pub signal_variance: f64,
    /// Kernel width w_d per input dimension (> 0).
    pub widths: Vec<f64>,
    /// Observation noise variance s_n^2 (>= 0).
    pub noise_variance: f64,
    /// Prior mean m_0 (the value predicted far from every example).
    pub prior_mean: f64,
}

impl ArdKernel {
    fn validate(&self) -> Result<(), GpError> {
        let bad = |name, value, rule| Err(GpError::BadKernel { name, value, rule });
        if !(self.signal_variance.is_finite() && self.signal_variance > 0.0) {
            return bad(
                "signal_variance",
                self.signal_variance,
                "must be finite and > 0",
            );
        }
        if !(self.noise_variance.is_finite() && self.noise_variance >= 0.0) {
            return bad(
                "noise_variance",
                self.noise_variance,
                "must be finite and >= 0",
            );
        }
        if !self.prior_mean.is_finite() {
            return bad("prior_mean", self.prior_mean, "must be finite");
        }
        if self.widths.is_empty() {
            return bad(
                "widths",
                0.0,
                "need one width per input dimension, at least one",
            );
        }
        for &w in &self.widths {
            if !(w.is_finite() && w > 0.0) {
                return bad("widths", w, "each must be finite and > 0");
            }
        }
        Ok(())
    }

    /// `k(a, b)`.
    pub fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        let r2: f64 = a
            .iter()
            .zip(b)
            .zip(&self.widths)
            .map(|((x, y), w)| ((x - y) / w).powi(2))
            .sum();
        self.signal_variance * (-0.5 * r2).exp()
    }
}

/// Mean and latent variance at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Posterior mean.
    pub mean: f64,
    /// Posterior variance of f (without the observation noise), >= 0.
    pub variance: f64,
}

impl Prediction {
    /// Posterior standard deviation.
    pub fn std(&self) -> f64 {
        self.variance.sqrt()
    }
}

/// A GP that grows by one example at a time.
#[derive(Debug, Clone)]
pub struct IncrementalGp {
    kernel: ArdKernel,
    /// Inputs, row-major, `dim` per example.
    x: Vec<f64>,
    y: Vec<f64>,
    /// The Cholesky factor, packed by rows: row i holds L[i][0..=i].
    l: Vec<f64>,
    /// `L^-1 y` and `L^-1 1`: `z = z_y - m_0 z_1` for any prior mean.
    z_y: Vec<f64>,
    z_1: Vec<f64>,
    alpha: Vec<f64>,
}

fn row(i: usize) -> usize {
    i * (i + 1) / 2
}

impl IncrementalGp {
    /// An empty GP (it predicts the prior).
    pub fn new(kernel: ArdKernel) -> Result<Self, GpError> {
        kernel.validate()?;
        Ok(Self {
            kernel,
            x: Vec::new(),
            y: Vec::new(),
            l: Vec::new(),
            z_y: Vec::new(),
            z_1: Vec::new(),
            alpha: Vec::new(),
        })
    }

    /// Input dimensions.
    pub fn dim(&self) -> usize {
        self.kernel.widths.len()
    }

    /// Examples held.
    pub fn len(&self) -> usize {
        self.y.len()
    }

    /// No example yet.
    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// The kernel.
    pub fn kernel(&self) -> &ArdKernel {
        &self.kernel
    }

    /// Input `i`.
    pub fn input(&self, i: usize) -> &[f64] {
        &self.x[i * self.dim()..(i + 1) * self.dim()]
    }

    /// Target `i`.
    pub fn target(&self, i: usize) -> f64 {
        self.y[i]
    }

    fn check_input(&self, x: &[f64], index: usize) -> Result<(), GpError> {
        if x.len() != self.dim() {
            return Err(GpError::Dimension {
                got: x.len(),
                want: self.dim(),
            });
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(GpError::NotFinite {
                index,
                what: "input",
            });
        }
        Ok(())
    }

    /// `L^-1 b` (forward substitution over the first `b.len()` rows).
    fn forward(&self, b: &mut [f64]) {
        for i in 0..b.len() {
            let r = &self.l[row(i)..row(i) + i + 1];
            let s: f64 = r[..i].iter().zip(&b[..i]).map(|(a, c)| a * c).sum();
            b[i] = (b[i] - s) / r[i];
        }
    }

    /// `L^-T b` (back substitution).
    fn backward(&self, b: &mut [f64]) {
        let n = b.len();
        for i in (0..n).rev() {
            let mut s = 0.0;
            for (j, bj) in b.iter().enumerate().skip(i + 1) {
                s += self.l[row(j) + i] * bj;
            }
            b[i] = (b[i] - s) / self.l[row(i) + i];
        }
    }

    /// `k(X, x)`.
    fn cross(&self, x: &[f64]) -> Vec<f64> {
        (0..self.len())
            .map(|i| self.kernel.eval(self.input(i), x))
            .collect()
    }

    /// Adds one example; O(n^2). A refused example changes nothing.
    pub fn add(&mut self, x: &[f64], y: f64) -> Result<(), GpError> {
        let n = self.len();
        self.check_input(x, n)?;
        if !y.is_finite() {
            return Err(GpError::NotFinite {
                index: n,
                what: "target",
            });
        }
        let mut l = self.cross(x);
        self.forward(&mut l);
        let pivot = self.kernel.signal_variance + self.kernel.noise_variance
            - l.iter().map(|v| v * v).sum::<f64>();
        // Relative to the diagonal: below this the new row is a numerical
        // copy of an old one.
        let floor = 1e-12 * (self.kernel.signal_variance + self.kernel.noise_variance);
        if pivot.is_nan() || pivot <= floor {
            return Err(GpError::Singular { index: n, pivot });
        }
        let d = pivot.sqrt();
        let dot = |z: &[f64]| l.iter().zip(z).map(|(a, b)| a * b).sum::<f64>();
        let z_y = (y - dot(&self.z_y)) / d;
        let z_1 = (1.0 - dot(&self.z_1)) / d;
        self.l.extend_from_slice(&l);
        self.l.push(d);
        self.x.extend_from_slice(x);
        self.y.push(y);
        self.z_y.push(z_y);
        self.z_1.push(z_1);
        self.solve_alpha();
        Ok(())
    }

    /// `alpha = L^-T (z_y - m_0 z_1)`, O(n^2).
    fn solve_alpha(&mut self) {
        let m0 = self.kernel.prior_mean;
        let mut alpha: Vec<f64> = self
            .z_y
            .iter()
            .zip(&self.z_1)
            .map(|(a, b)| a - m0 * b)
            .collect();
        self.backward(&mut alpha);
        self.alpha = alpha;
    }

    /// Changes the prior mean (for example to the mean of the targets, as
    /// scikit-learn's `normalize_y` does), O(n^2): the factor is kept.
    pub fn set_prior_mean(&mut self, prior_mean: f64) -> Result<(), GpError> {
        if !prior_mean.is_finite() {
            return Err(GpError::BadKernel {
                name: "prior_mean",
                value: prior_mean,
                rule: "must be finite",
            });
        }
        self.kernel.prior_mean = prior_mean;
        self.solve_alpha();
        Ok(())
    }

    /// The posterior mean at every training input, `m_0 + K alpha`
    /// (without the noise term on the diagonal), O(n^2 d) for all.
    pub fn means_at_inputs(&self) -> Vec<f64> {
        let n = self.len();
        (0..n)
            .map(|i| {
                let xi = self.input(i);
                self.kernel.prior_mean
                    + (0..n)
                        .map(|j| self.kernel.eval(xi, self.input(j)) * self.alpha[j])
                        .sum::<f64>()
            })
            .collect()
    }

    /// Mean of the targets (0 without any).
    pub fn target_mean(&self) -> f64 {
        if self.y.is_empty() {
            0.0
        } else {
            self.y.iter().sum::<f64>() / self.y.len() as f64
        }
    }

    /// Mean and latent variance at `x`.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        self.check_input(x, self.len())?;
        let k = self.cross(x);
        let mean =
            self.kernel.prior_mean + k.iter().zip(&self.alpha).map(|(a, b)| a * b).sum::<f64>();
        let mut v = k;
        self.forward(&mut v);
        let variance =
            (self.kernel.signal_variance - v.iter().map(|a| a * a).sum::<f64>()).max(0.0);
        Ok(Prediction { mean, variance })
    }

    /// [`predict`](Self::predict) plus the gradients of the mean and of the
    /// standard deviation with respect to every input dimension (written to
    /// `d_mean` and `d_std`, each `dim()` long). Where the standard deviation
    /// is 0 its gradient is reported as 0.
    pub fn predict_with_gradient(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_std: &mut [f64],
    ) -> Result<Prediction, GpError> {
        self.check_input(x, self.len())?;
        let dim = self.dim();
        if d_mean.len() != dim || d_std.len() != dim {
            return Err(GpError::Dimension {
                got: d_mean.len().min(d_std.len()),
                want: dim,
            });
        }
        let k = self.cross(x);
        let mean =
            self.kernel.prior_mean + k.iter().zip(&self.alpha).map(|(a, b)| a * b).sum::<f64>();
        let mut w = k.clone();
        self.forward(&mut w);
        let variance =
            (self.kernel.signal_variance - w.iter().map(|a| a * a).sum::<f64>()).max(0.0);
        self.backward(&mut w);
        let std = variance.sqrt();
        for d in 0..dim {
            let inv_w2 = 1.0 / self.kernel.widths[d].powi(2);
            let (mut dm, mut dv) = (0.0, 0.0);
            for (i, ki) in k.iter().enumerate() {
                let dk = -ki * (x[d] - self.x[i * dim + d]) * inv_w2;
                dm += self.alpha[i] * dk;
                dv += -2.0 * w[i] * dk;
            }
            d_mean[d] = dm;
            d_std[d] = if std > 0.0 { dv / (2.0 * std) } else { 0.0 };
        }
        Ok(Prediction { mean, variance })
    }

    /// The Cholesky factor as a dense lower-triangular matrix (tests).
    pub fn factor(&self) -> nalgebra::DMatrix<f64> {
        let n = self.len();
        nalgebra::DMatrix::from_fn(n, n, |i, j| if j <= i { self.l[row(i) + j] } else { 0.0 })
    }
}
