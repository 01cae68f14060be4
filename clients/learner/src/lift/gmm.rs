//! Generalising several demonstrations with a Gaussian mixture over time
//! and position and Gaussian mixture regression (paper 003, III.A.2 and
//! eq. 3-9, after Calinon et al.).
//!
//! - [`normalise`]: each demonstration resampled to the same number of
//!   steps (100 in the paper) by linear interpolation in its own time, so
//!   demonstrations of different lengths and speeds line up by phase.
//! - [`Gmm`]: a K-component mixture over `(phase, x, y, z)` (eq. 3-4), the
//!   phase `t_j = j / (steps - 1)` dimensionless in [0, 1] and the position
//!   in m. Fitted by expectation-maximisation ([`Gmm::fit_em`]) from a
//!   time-split ([`Gmm::time_split`]) or k-means ([`Gmm::kmeans`])
//!   initialisation, with `reg_covar` added to every covariance's diagonal
//!   after each M-step (scikit-learn's `reg_covar`) so a component that
//!   collapses onto the converged grasp point stays invertible. The EM loop
//!   is scikit-learn's: E-step, M-step, stop when the mean log-likelihood
//!   of the E-step changes by less than `tol`. (With `reg_covar > 0` the
//!   M-step is no longer the likelihood's maximiser, so the likelihood may
//!   dip slightly between iterations, as scikit-learn's does.)
//! - [`Gmm::regress`]: GMR, the position's conditional mean (eq. 6, 8-9)
//!   and covariance given the phase. Eq. 9 combines the components'
//!   covariances with `beta^2` (the covariance of the weighted sum of
//!   independent Gaussians); [`GmrPoint::mixture_covariance_m2`] is the
//!   mixture's own covariance (law of total covariance, Calinon's later
//!   form), which also counts the spread between the components' means.
//!
//! Pure: no IPC, no OS.

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The number of steps the paper normalises every demonstration to.
pub const PAPER_STEPS: usize = 100;

/// How the mixture is initialised before EM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum GmmInit {
    /// K equal phase intervals; each component is the sample mean and
    /// covariance of its interval's points, weighted by their share.
    TimeSplit,
    /// k-means++ seeding and Lloyd iterations on the raw (phase, x, y, z)
    /// data; each component from its cluster as in an M-step.
    KMeans {
        /// Seed of the k-means++ draws.
        seed: u64,
    },
}

/// GMM/GMR settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GmmConfig {
    /// Mixture components K.
    pub components: usize,
    /// Steps every demonstration is resampled to.
    pub steps: usize,
    /// Added to every covariance's diagonal (phase^2 and m^2 alike).
    pub reg_covar: f64,
    /// EM iterations at most.
    pub max_iter: usize,
    /// EM stops when the mean log-likelihood per point changes by less.
    pub tol: f64,
    /// Initialisation.
    pub init: GmmInit,
}

impl Default for GmmConfig {
    fn default() -> Self {
        Self {
            components: 5,
            steps: PAPER_STEPS,
            reg_covar: 1e-6,
            max_iter: 200,
            tol: 1e-8,
            init: GmmInit::TimeSplit,
        }
    }
}

impl GmmConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), GmmError> {
        let bad = |what: String| Err(GmmError::Config(what));
        if self.components == 0 {
            return bad("components = 0: at least one".into());
        }
        if self.steps < 2 {
            return bad(format!("steps = {}: at least 2", self.steps));
        }
        if self.components > self.steps {
            return bad(format!(
                "components = {} > steps = {}: some phase intervals would be empty",
                self.components, self.steps
            ));
        }
        if !(self.reg_covar.is_finite() && self.reg_covar >= 0.0) {
            return bad(format!("reg_covar = {}: finite and >= 0", self.reg_covar));
        }
        if self.max_iter == 0 {
            return bad("max_iter = 0: at least one iteration".into());
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return bad(format!("tol = {}: finite and >= 0", self.tol));
        }
        Ok(())
    }
}

/// Why a mixture could not be fitted or a demonstration normalised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GmmError {
    /// A setting is out of range.
    #[error("GMM config: {0}")]
    Config(String),
    /// A demonstration cannot be resampled.
    #[error("demonstration {demo}: {reason}")]
    Demo {
        /// 0-based demonstration.
        demo: usize,
        /// What is wrong.
        reason: String,
    },
    /// No data.
    #[error("no demonstrations")]
    Empty,
    /// A component's covariance is not positive definite (raise reg_covar).
    #[error("component {component}: covariance not positive definite (raise reg_covar)")]
    Singular {
        /// 0-based component.
        component: usize,
    },
    /// An initialisation produced an empty component.
    #[error("component {component}: no points to initialise it from")]
    EmptyComponent {
        /// 0-based component.
        component: usize,
    },
}

/// Resamples one demonstration (`t_s` strictly increasing, positions in m)
/// to `steps` points equally spaced in its time, by linear interpolation.
pub fn normalise(t_s: &[f64], p_m: &[[f64; 3]], steps: usize) -> Result<Vec<[f64; 3]>, String> {
    if t_s.len() != p_m.len() {
        return Err(format!("{} times but {} positions", t_s.len(), p_m.len()));
    }
    if t_s.len() < 2 || steps < 2 {
        return Err(format!(
            "{} sample(s) to {steps} steps: at least 2 of each",
            t_s.len()
        ));
    }
    for (i, w) in t_s.windows(2).enumerate() {
        if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
            return Err(format!(
                "t_s[{}] = {} does not increase after {}",
                i + 1,
                w[1],
                w[0]
            ));
        }
    }
    if let Some(i) = p_m.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(format!("position {i} is not finite"));
    }
    let (t0, t1) = (t_s[0], t_s[t_s.len() - 1]);
    let mut out = Vec::with_capacity(steps);
    let mut seg = 0;
    for j in 0..steps {
        let t = if j + 1 == steps {
            t1
        } else {
            t0 + (t1 - t0) * j as f64 / (steps - 1) as f64
        };
        while seg + 2 < t_s.len() && t_s[seg + 1] < t {
            seg += 1;
        }
        let (ta, tb) = (t_s[seg], t_s[seg + 1]);
        let u = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
        let (a, b) = (p_m[seg], p_m[seg + 1]);
        out.push([
            a[0] + u * (b[0] - a[0]),
            a[1] + u * (b[1] - a[1]),
            a[2] + u * (b[2] - a[2]),
        ]);
    }
    Ok(out)
}

/// The phase of step `j` of `steps`: `j / (steps - 1)`.
pub fn phase(j: usize, steps: usize) -> f64 {
    j as f64 / (steps.max(2) - 1) as f64
}

/// Stacks normalised demonstrations into `(phase, x, y, z)` points, the
/// demonstrations one after the other.
pub fn dataset(normalised: &[Vec<[f64; 3]>]) -> Vec<Vector4<f64>> {
    normalised
        .iter()
        .flat_map(|d| {
            let n = d.len();
            d.iter()
                .enumerate()
                .map(move |(j, p)| Vector4::new(phase(j, n), p[0], p[1], p[2]))
        })
        .collect()
}

/// A Gaussian mixture over `(phase, x, y, z)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gmm {
    /// Priors `pi_k`, summing to 1.
    pub weights: Vec<f64>,
    /// Centres `mu_k = (mu_T, mu_S)`.
    pub means: Vec<Vector4<f64>>,
    /// Covariances `Sigma_k` (eq. 4's blocks: index 0 is time).
    pub covariances: Vec<Matrix4<f64>>,
}

/// How EM went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EmTrace {
    /// Iterations run (E-step + M-step each).
    pub iterations: usize,
    /// The change fell below `tol`.
    pub converged: bool,
    /// Mean log-likelihood per point at each E-step (of the parameters
    /// before that iteration's M-step).
    pub log_likelihood_per_iteration: Vec<f64>,
    /// Mean log-likelihood per point of the final parameters.
    pub log_likelihood: f64,
}

const LN_2PI: f64 = 1.837_877_066_409_345_5;

fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// Weights, means and covariances from responsibilities (scikit-learn's
/// M-step: `N_k` gets `10 eps`, weights normalised, `reg` on the diagonal).
fn m_step(data: &[Vector4<f64>], resp: &[Vec<f64>], k: usize, reg: f64) -> Gmm {
    let mut nk = vec![10.0 * f64::EPSILON; k];
    let mut means = vec![Vector4::zeros(); k];
    for (x, r) in data.iter().zip(resp) {
        for c in 0..k {
            nk[c] += r[c];
            means[c] += x * r[c];
        }
    }
    for c in 0..k {
        means[c] /= nk[c];
    }
    let mut covariances = vec![Matrix4::zeros(); k];
    for (x, r) in data.iter().zip(resp) {
        for c in 0..k {
            let d = x - means[c];
            covariances[c] += (d * d.transpose()) * r[c];
        }
    }
    for c in 0..k {
        covariances[c] /= nk[c];
        for i in 0..4 {
            covariances[c][(i, i)] += reg;
        }
    }
    let total: f64 = nk.iter().sum();
    Gmm {
        weights: nk.iter().map(|n| n / total).collect(),
        means,
        covariances,
    }
}

impl Gmm {
    /// Number of components.
    pub fn components(&self) -> usize {
        self.weights.len()
    }

    /// Each component the sample mean and (biased, 1/n) covariance of the
    /// points labelled with it, plus `reg` on the diagonal, weighted by its
    /// share of the points.
    fn hard(data: &[Vector4<f64>], label: &[usize], k: usize, reg: f64) -> Result<Self, GmmError> {
        let mut counts = vec![0usize; k];
        let mut means = vec![Vector4::zeros(); k];
        for (x, &l) in data.iter().zip(label) {
            counts[l] += 1;
            means[l] += x;
        }
        if let Some(component) = counts.iter().position(|&c| c == 0) {
            return Err(GmmError::EmptyComponent { component });
        }
        for (m, &c) in means.iter_mut().zip(&counts) {
            *m /= c as f64;
        }
        let mut covariances = vec![Matrix4::zeros(); k];
        for (x, &l) in data.iter().zip(label) {
            let d = x - means[l];
            covariances[l] += d * d.transpose();
        }
        for (s, &c) in covariances.iter_mut().zip(&counts) {
            *s /= c as f64;
            for i in 0..4 {
                s[(i, i)] += reg;
            }
        }
        let n = data.len() as f64;
        Ok(Self {
            weights: counts.iter().map(|&c| c as f64 / n).collect(),
            means,
            covariances,
        })
    }

    /// Time-split initialisation: point `i` goes to interval
    /// `min(floor((t_i - t_min) / (t_max - t_min) K), K - 1)`; each component
    /// is its interval's sample mean and (biased, 1/n) covariance plus
    /// `reg` on the diagonal, weighted by the interval's share of points.
    pub fn time_split(data: &[Vector4<f64>], k: usize, reg: f64) -> Result<Self, GmmError> {
        if data.is_empty() {
            return Err(GmmError::Empty);
        }
        if k == 0 {
            return Err(GmmError::Config("components = 0".into()));
        }
        let (t0, t1) = data
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x[0]), b.max(x[0]))
            });
        let span = (t1 - t0).max(f64::MIN_POSITIVE);
        let label: Vec<usize> = data
            .iter()
            .map(|x| (((x[0] - t0) / span * k as f64).floor() as usize).min(k - 1))
            .collect();
        Self::hard(data, &label, k, reg)
    }

    /// k-means initialisation: k-means++ seeding (seeded), Lloyd iterations
    /// until the labels stop changing (at most 300), then each component
    /// from its cluster as [`Gmm::time_split`] does from its interval.
    pub fn kmeans(data: &[Vector4<f64>], k: usize, reg: f64, seed: u64) -> Result<Self, GmmError> {
        if data.is_empty() {
            return Err(GmmError::Empty);
        }
        if k == 0 || k > data.len() {
            return Err(GmmError::Config(format!(
                "components = {k} for {} points",
                data.len()
            )));
        }
        let label = kmeans_labels(data, k, seed);
        Self::hard(data, &label, k, reg)
    }

    /// Per-component `ln(pi_k N(x; mu_k, Sigma_k))` of every point.
    fn weighted_log_prob(&self, data: &[Vector4<f64>]) -> Result<Vec<Vec<f64>>, GmmError> {
        let k = self.components();
        let mut chol = Vec::with_capacity(k);
        for (c, s) in self.covariances.iter().enumerate() {
            let l = s.cholesky().ok_or(GmmError::Singular { component: c })?;
            let log_det = 2.0 * l.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
            chol.push((l, log_det));
        }
        Ok(data
            .iter()
            .map(|x| {
                (0..k)
                    .map(|c| {
                        let (l, log_det) = &chol[c];
                        let d = x - self.means[c];
                        let z = l.l().solve_lower_triangular(&d).unwrap_or(d * f64::NAN);
                        self.weights[c].ln() - 0.5 * (4.0 * LN_2PI + log_det + z.norm_squared())
                    })
                    .collect()
            })
            .collect())
    }

    /// Mean log-likelihood per point (scikit-learn's `score`).
    pub fn mean_log_likelihood(&self, data: &[Vector4<f64>]) -> Result<f64, GmmError> {
        let w = self.weighted_log_prob(data)?;
        Ok(w.iter().map(|v| log_sum_exp(v)).sum::<f64>() / data.len().max(1) as f64)
    }

    /// Posterior responsibilities of every point.
    pub fn responsibilities(&self, data: &[Vector4<f64>]) -> Result<Vec<Vec<f64>>, GmmError> {
        Ok(self
            .weighted_log_prob(data)?
            .into_iter()
            .map(|v| {
                let norm = log_sum_exp(&v);
                v.iter().map(|x| (x - norm).exp()).collect()
            })
            .collect())
    }

    /// EM from `self` (the initialisation): E-step, M-step, until the
    /// E-step's mean log-likelihood changes by less than `tol` or
    /// `max_iter` iterations.
    pub fn fit_em(
        mut self,
        data: &[Vector4<f64>],
        reg: f64,
        max_iter: usize,
        tol: f64,
    ) -> Result<(Self, EmTrace), GmmError> {
        if data.is_empty() {
            return Err(GmmError::Empty);
        }
        let k = self.components();
        let mut trace = EmTrace {
            iterations: 0,
            converged: false,
            log_likelihood_per_iteration: Vec::new(),
            log_likelihood: f64::NAN,
        };
        let mut lower = f64::NEG_INFINITY;
        for _ in 0..max_iter {
            let prev = lower;
            let w = self.weighted_log_prob(data)?;
            let mut sum = 0.0;
            let resp: Vec<Vec<f64>> = w
                .iter()
                .map(|v| {
                    let norm = log_sum_exp(v);
                    sum += norm;
                    v.iter().map(|x| (x - norm).exp()).collect()
                })
                .collect();
            lower = sum / data.len() as f64;
            self = m_step(data, &resp, k, reg);
            trace.iterations += 1;
            trace.log_likelihood_per_iteration.push(lower);
            if (lower - prev).abs() < tol {
                trace.converged = true;
                break;
            }
        }
        trace.log_likelihood = self.mean_log_likelihood(data)?;
        Ok((self, trace))
    }

    /// Initialises as `cfg.init` says and runs EM.
    pub fn fit(data: &[Vector4<f64>], cfg: &GmmConfig) -> Result<(Self, EmTrace), GmmError> {
        cfg.validate()?;
        let init = match cfg.init {
            GmmInit::TimeSplit => Self::time_split(data, cfg.components, cfg.reg_covar)?,
            GmmInit::KMeans { seed } => Self::kmeans(data, cfg.components, cfg.reg_covar, seed)?,
        };
        init.fit_em(data, cfg.reg_covar, cfg.max_iter, cfg.tol)
    }

    /// GMR at phase `t` (eq. 5-9).
    pub fn regress(&self, t: f64) -> GmrPoint {
        let k = self.components();
        let mut log_b = Vec::with_capacity(k);
        let mut cond = Vec::with_capacity(k);
        for c in 0..k {
            let (mu, s) = (&self.means[c], &self.covariances[c]);
            let stt = s[(0, 0)];
            let s_st = Vector3::new(s[(1, 0)], s[(2, 0)], s[(3, 0)]);
            let s_ss: Matrix3<f64> = s.fixed_view::<3, 3>(1, 1).into_owned();
            let dt = t - mu[0];
            log_b.push(self.weights[c].ln() - 0.5 * (LN_2PI + stt.ln() + dt * dt / stt));
            let mean = Vector3::new(mu[1], mu[2], mu[3]) + s_st * (dt / stt); // eq. 6
            let cov = s_ss - s_st * s_st.transpose() / stt; // eq. 7
            cond.push((mean, cov));
        }
        let norm = log_sum_exp(&log_b);
        let beta: Vec<f64> = log_b.iter().map(|v| (v - norm).exp()).collect();
        let mut mean = Vector3::zeros();
        let mut cov = Matrix3::zeros();
        let mut second = Matrix3::zeros();
        for (b, (m, s)) in beta.iter().zip(&cond) {
            mean += m * *b; // eq. 9
            cov += s * (b * b); // eq. 9
            second += (s + m * m.transpose()) * *b;
        }
        GmrPoint {
            phase: t,
            mean_m: mean,
            covariance_m2: cov,
            mixture_covariance_m2: second - mean * mean.transpose(),
            beta,
        }
    }
}

/// The conditional distribution of the position at one phase.
#[derive(Debug, Clone, PartialEq)]
pub struct GmrPoint {
    /// The phase, in [0, 1].
    pub phase: f64,
    /// Eq. 9's mean, m.
    pub mean_m: Vector3<f64>,
    /// Eq. 9's covariance (`sum beta_k^2 Sigma_k`), m^2.
    pub covariance_m2: Matrix3<f64>,
    /// The mixture's covariance (law of total covariance), m^2.
    pub mixture_covariance_m2: Matrix3<f64>,
    /// Each component's responsibility `beta_k` for this phase (eq. 8).
    pub beta: Vec<f64>,
}

/// The generalised trajectory: GMR at every step's phase.
#[derive(Debug, Clone, PartialEq)]
pub struct Generalised {
    /// The fitted mixture.
    pub gmm: Gmm,
    /// How EM went.
    pub em: EmTrace,
    /// GMR at `phase(j, steps)` for every step.
    pub points: Vec<GmrPoint>,
}

/// Normalises the demonstrations (each `(t_s, positions m)`), fits the
/// mixture and regresses every step.
pub fn generalise(
    demos: &[(Vec<f64>, Vec<[f64; 3]>)],
    cfg: &GmmConfig,
) -> Result<Generalised, GmmError> {
    cfg.validate()?;
    if demos.is_empty() {
        return Err(GmmError::Empty);
    }
    let normalised = demos
        .iter()
        .enumerate()
        .map(|(demo, (t, p))| {
            normalise(t, p, cfg.steps).map_err(|reason| GmmError::Demo { demo, reason })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let data = dataset(&normalised);
    let (gmm, em) = Gmm::fit(&data, cfg)?;
    let points = (0..cfg.steps)
        .map(|j| gmm.regress(phase(j, cfg.steps)))
        .collect();
    Ok(Generalised { gmm, em, points })
}

fn kmeans_labels(data: &[Vector4<f64>], k: usize, seed: u64) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = data.len();
    let mut centres = vec![data[rng.random_range(0..n)]];
    let mut d2: Vec<f64> = data
        .iter()
        .map(|x| (x - centres[0]).norm_squared())
        .collect();
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        let next = if total > 0.0 {
            let mut u = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, d) in d2.iter().enumerate() {
                if u < *d {
                    pick = i;
                    break;
                }
                u -= d;
            }
            pick
        } else {
            rng.random_range(0..n)
        };
        centres.push(data[next]);
        for (d, x) in d2.iter_mut().zip(data) {
            *d = d.min((x - data[next]).norm_squared());
        }
    }
    let mut label = vec![usize::MAX; n];
    for _ in 0..300 {
        let mut changed = false;
        for (i, x) in data.iter().enumerate() {
            let best = (0..k)
                .min_by(|&a, &b| {
                    (x - centres[a])
                        .norm_squared()
                        .total_cmp(&(x - centres[b]).norm_squared())
                })
                .unwrap_or(0);
            if label[i] != best {
                label[i] = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        let mut sum = vec![Vector4::zeros(); k];
        let mut count = vec![0usize; k];
        for (x, &l) in data.iter().zip(&label) {
            sum[l] += x;
            count[l] += 1;
        }
        for c in 0..k {
            if count[c] > 0 {
                centres[c] = sum[c] / count[c] as f64;
            }
        }
    }
    label
}
