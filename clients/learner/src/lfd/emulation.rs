//! Emulation (paper 002, section 4, eq. 1-4): the trajectory the utility
//! function implies for static obstacles, and the obstacle-term covariance
//! theta per class learned from demonstrations.
//!
//! # The utility function and its solution trajectory
//!
//! At every sample `k` of the nominal trajectory zeta^N the point `x_k` is
//! restricted to the normal plane of zeta^N at `k` (`x_k = zeta_k + B_k u_k`,
//! [`apprentice_daemon::tgp::mpc::frame`]) and minimises eq. 3,
//!
//! ```text
//! U(x_k) = w_a |x_k - zeta_k|^2 + sum_j G_j(x_k, y_j)
//! ```
//!
//! with the very Gaussian terms the daemon's MPC evaluates
//! ([`apprentice_daemon::tgp::mpc::utility::GaussianTerm`]:
//! `w_j exp(-1/2 d^T theta_j^-1 d)`), so a theta learned here means in the
//! MPC what it meant while learning. The minimisation is a damped Newton
//! iteration in the plane (Hessian projected onto the PSD cone, backtracking
//! on U), warm-started at the previous sample's solution: the solution
//! trajectory zeta_U follows one side of an obstacle continuously instead of
//! jumping between local minima. At the first sample, and wherever the
//! warm start sits on a saddle (an obstacle right on the path), both sides
//! along the direction of negative curvature are tried and the lower kept.
//!
//! # Learning theta (eq. 4)
//!
//! `theta = argmin sum_d sum_k (|e(k)|_2 + |e(k)|_inf)` with
//! `e(k) = zeta_U(k) - zeta_d(k)` over the pairs of the DTW alignment of
//! zeta_U (for demonstration d's obstacles) with demonstration d. theta
//! stays symmetric positive definite through its Cholesky factor with a
//! log diagonal, `theta = L L^T`, `L = [[e^a, 0], [b, e^c]]`: the table-plane
//! block of the class (a column's height and vertical spread cannot be seen
//! from demonstrations that pass beside it and are kept from the model).
//! L-BFGS (`argmin`) runs on that unconstrained parameterisation with
//! central-difference gradients (the DTW alignment makes the loss piecewise
//! smooth; the paper uses minConf's L-BFGS the same way).
//!
//! # Figures (footnote 2 of the paper)
//!
//! `MSE_d = 1/t_d sum_k |zeta_d(k) - zeta^N(k)|^2`, `MSE_U = 1/t_d sum_k
//! |zeta_d(k) - zeta_U(k)|^2`, with each demonstration sample `k` compared
//! with the points DTW pairs it with ([`aligned_error`]), and
//! `Pr = (MSE_d - MSE_U) / MSE_d * 100`: the share of the demonstrated
//! deviation from the nominal trajectory the learned utility reproduces.
//! MSE_R is MSE_U at the learned theta. The worst error the report gives
//! comes from the same per-sample values.
//!
//! # When the data do not determine theta
//!
//! [`Sensitivity`]: the rise of eq. 4's loss when a principal sigma of the
//! learned theta changes by 10 %. Below [`MIN_LOSS_RISE`] the pipeline
//! keeps the configured theta and says why.
//!
//! The reading of eq. 3 (the 1/2, the units, the column) is documented in
//! docs/RESULTS.md, "The reading of eq. 3"; `scripts/goldens/eq3_demos.py`
//! generates demonstrations from it independently.

use apprentice_daemon::tgp::mpc::frame::{NormalFrame, compute_frames_over};
use apprentice_daemon::tgp::mpc::utility::{GaussianTerm, ObstacleClass};
use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector2, Vector3};

/// Why a trajectory cannot be generated or theta learned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EmulationError {
    /// The nominal trajectory has fewer than two samples or a non-finite one.
    #[error("the nominal trajectory needs at least 2 finite samples (has {0})")]
    BadNominal(usize),
    /// An obstacle names a class that does not exist.
    #[error("obstacle {obstacle} is of class {class}, but there are {classes} classes")]
    UnknownClass {
        /// Index of the obstacle.
        obstacle: usize,
        /// Its class index.
        class: usize,
        /// Number of classes.
        classes: usize,
    },
    /// A class's theta, weight or height is not valid.
    #[error("class {class}: {reason}")]
    BadClass {
        /// The class index.
        class: usize,
        /// What is wrong.
        reason: String,
    },
    /// No demonstration shows an obstacle of the class to learn.
    #[error("no demonstration shows an obstacle of class {0}")]
    NoDemonstrations(usize),
    /// A demonstration is empty or not finite.
    #[error("demonstration {0} is empty or not finite")]
    BadDemonstration(usize),
    /// The optimiser failed.
    #[error("theta search failed: {0}")]
    Optimiser(String),
    /// DTW failed.
    #[error("alignment: {0}")]
    Alignment(String),
    /// The simulated teacher's avoidance jumps (eq. 3's pointwise minimiser
    /// leaves a branch that folds): no person moves like that.
    #[error(
        "the teacher's path around the obstacle jumps {:.1} mm at phase {phase:.2} (at most {:.1} mm between samples): place the obstacle further from the path",
        .step_m * 1e3, .limit_m * 1e3
    )]
    TeacherJump {
        /// The largest step between consecutive path samples, m.
        step_m: f64,
        /// Where, as a phase in [0, 1].
        phase: f64,
        /// The limit, m.
        limit_m: f64,
    },
}

/// A static obstacle: its class and position in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticObstacle {
    /// Index into the classes.
    pub class: usize,
    /// Position, base frame, m (the foot of a column).
    pub base_p_m: Vector3<f64>,
}

/// The utility function of eq. 3 around one nominal trajectory.
#[derive(Debug, Clone)]
pub struct Utility {
    nominal: Vec<Vector3<f64>>,
    frames: Vec<NormalFrame>,
    attraction_per_m2: f64,
}

/// Path length each normal plane's tangent spans, m: the nominal is a GP
/// mean whose sub-millimetre wiggle at the slow ends would otherwise tilt
/// the planes there ([`compute_frames_over`]); mid-path, where samples are
/// millimetres apart, it is the neighbour difference.
const TANGENT_BASELINE_M: f64 = 0.01;
/// Newton iterations per sample at most.
const MAX_NEWTON: usize = 60;
/// A Newton step shorter than this ends the iteration, m.
const STEP_TOL_M: f64 = 1e-12;
/// Smallest curvature kept when projecting the Hessian, 1/m^2.
const MIN_CURVATURE: f64 = 1e-9;
/// Longest Newton step, m: where the curvature was clamped (near a saddle)
/// the Newton step is meaningless in length, only in direction.
const MAX_STEP_M: f64 = 0.01;

impl Utility {
    /// The utility around `nominal` with attraction weight `w_a` (1/m^2).
    pub fn new(nominal: &[Vector3<f64>], attraction_per_m2: f64) -> Result<Self, EmulationError> {
        if nominal.len() < 2 || nominal.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(EmulationError::BadNominal(nominal.len()));
        }
        let mut frames = Vec::new();
        compute_frames_over(nominal, TANGENT_BASELINE_M, &Vector3::z(), &mut frames);
        Ok(Self {
            nominal: nominal.to_vec(),
            frames,
            attraction_per_m2,
        })
    }

    /// The nominal trajectory.
    pub fn nominal(&self) -> &[Vector3<f64>] {
        &self.nominal
    }

    fn terms(
        classes: &[ObstacleClass],
        obstacles: &[StaticObstacle],
    ) -> Result<Vec<(GaussianTerm, Vector3<f64>)>, EmulationError> {
        obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let class = classes.get(o.class).ok_or(EmulationError::UnknownClass {
                    obstacle: i,
                    class: o.class,
                    classes: classes.len(),
                })?;
                let term = GaussianTerm::new(class).map_err(|e| EmulationError::BadClass {
                    class: o.class,
                    reason: e.to_string(),
                })?;
                Ok((term, o.base_p_m))
            })
            .collect()
    }

    /// U, its gradient and (PSD-projected) Hessian in the plane at sample `k`.
    fn local(
        &self,
        k: usize,
        u: &Vector2<f64>,
        terms: &[(GaussianTerm, Vector3<f64>)],
    ) -> (f64, Vector2<f64>, Matrix2<f64>) {
        let f = &self.frames[k];
        let b = nalgebra::Matrix3x2::from_columns(&[f.n1, f.n2]);
        let x = self.nominal[k] + b * u;
        let wa = self.attraction_per_m2;
        let mut value = wa * u.norm_squared();
        let mut g3 = Vector3::zeros();
        let mut h3 = Matrix3::zeros();
        for (term, y) in terms {
            value += term.accumulate(&x, y, 1.0, &mut g3, &mut h3);
        }
        let grad = u * (2.0 * wa) + b.transpose() * g3;
        let hess = Matrix2::identity() * (2.0 * wa) + b.transpose() * h3 * b;
        (value, grad, hess)
    }

    fn value(&self, k: usize, u: &Vector2<f64>, terms: &[(GaussianTerm, Vector3<f64>)]) -> f64 {
        let f = &self.frames[k];
        let x = self.nominal[k] + f.offset(u.x, u.y);
        let mut v = self.attraction_per_m2 * u.norm_squared();
        for (term, y) in terms {
            v += term.value(&x, y);
        }
        v
    }

    /// Damped Newton from `u` at sample `k`.
    fn descend(
        &self,
        k: usize,
        mut u: Vector2<f64>,
        terms: &[(GaussianTerm, Vector3<f64>)],
    ) -> (Vector2<f64>, f64) {
        let (mut value, _, _) = self.local(k, &u, terms);
        for _ in 0..MAX_NEWTON {
            let (v, grad, hess) = self.local(k, &u, terms);
            value = v;
            let eig = SymmetricEigen::new(hess);
            let mut inv = Matrix2::zeros();
            for i in 0..2 {
                let l = eig.eigenvalues[i].max(MIN_CURVATURE);
                let e = eig.eigenvectors.column(i);
                inv += e * e.transpose() / l;
            }
            let mut step = -(inv * grad);
            if step.norm() > MAX_STEP_M {
                step *= MAX_STEP_M / step.norm();
            }
            let mut alpha = 1.0;
            let mut moved = false;
            while alpha > 1e-9 {
                let trial = u + step * alpha;
                let tv = self.value(k, &trial, terms);
                if tv < value {
                    u = trial;
                    value = tv;
                    moved = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !moved || step.norm() * alpha < STEP_TOL_M {
                break;
            }
        }
        (u, value)
    }

    /// The solution trajectory zeta_U for `obstacles` of `classes`.
    pub fn solve(
        &self,
        classes: &[ObstacleClass],
        obstacles: &[StaticObstacle],
    ) -> Result<Vec<Vector3<f64>>, EmulationError> {
        let terms = Self::terms(classes, obstacles)?;
        let mut out = Vec::with_capacity(self.nominal.len());
        let mut u = Vector2::zeros();
        for k in 0..self.nominal.len() {
            let (mut best, mut best_v) = self.descend(k, u, &terms);
            // On a saddle (negative curvature left at the warm start) try
            // both sides along the direction of negative curvature.
            let (_, _, hess) = self.local(k, &best, &terms);
            let eig = SymmetricEigen::new(hess);
            let (i_min, l_min) = if eig.eigenvalues[0] < eig.eigenvalues[1] {
                (0, eig.eigenvalues[0])
            } else {
                (1, eig.eigenvalues[1])
            };
            if l_min < 0.0 {
                let dir: Vector2<f64> = eig.eigenvectors.column(i_min).into();
                let reach = (1.0 / -l_min).sqrt().min(0.5);
                for s in [1.0, -1.0] {
                    let (c, v) = self.descend(k, best + dir * (s * reach), &terms);
                    if v < best_v {
                        best = c;
                        best_v = v;
                    }
                }
            }
            u = best;
            out.push(self.nominal[k] + self.frames[k].offset(u.x, u.y));
        }
        Ok(out)
    }
}

impl Utility {
    /// The solution trajectory that follows the demonstration's side of
    /// every obstacle: at each sample the local minimiser of U reached by
    /// descending from where `guide` crosses the sample's normal plane.
    ///
    /// Which side of an obstacle to pass is a discrete choice the
    /// demonstrator made; [`solve`](Self::solve) makes its own, and where it
    /// differs a small change of theta flips a whole arc of the trajectory,
    /// so the loss of eq. 4 jumps. Descending from the demonstration keeps
    /// the choice and the loss continuous in theta.
    pub fn solve_guided(
        &self,
        classes: &[ObstacleClass],
        obstacles: &[StaticObstacle],
        guide: &[Vector3<f64>],
    ) -> Result<Vec<Vector3<f64>>, EmulationError> {
        let terms = Self::terms(classes, obstacles)?;
        let mut out = Vec::with_capacity(self.nominal.len());
        for k in 0..self.nominal.len() {
            let f = &self.frames[k];
            let z = self.nominal[k];
            // The crossing nearest to the previous solution, if it is near
            // it; else the previous solution itself. Nearest to the plane
            // is not enough: on a bent path a normal plane also cuts the
            // guide on the other side of the bend, and near the slow ends
            // a plane the guide never reaches still cuts it in the middle.
            // A seed there descends to another minimum (measured on
            // clients/learner/tests/data/eq3: reproductions with samples
            // 10 to 20 cm from the demonstration, MSE_U ten to a hundred
            // times the noise).
            let (anchor, reach) = match (k.checked_sub(1), out.last()) {
                (Some(j), Some(prev)) => (*prev, GUIDE_REACH_M + (z - self.nominal[j]).norm()),
                _ => (z, f64::INFINITY),
            };
            let start = plane_crossing(f, &z, &anchor, guide)
                .filter(|p| (p - anchor).norm() <= reach)
                .unwrap_or(anchor);
            let (u0, u1) = f.coords(&(start - z));
            let seed = Vector2::new(u0, u1);
            let (u, _) = self.descend(k, seed, &terms);
            out.push(z + f.offset(u.x, u.y));
        }
        Ok(out)
    }
}

/// Where `guide` crosses the normal plane `f` of the nominal sample `z`
/// nearest to `anchor` (linear between the two guide samples on either
/// side of the plane), if it crosses at all.
fn plane_crossing(
    f: &NormalFrame,
    z: &Vector3<f64>,
    anchor: &Vector3<f64>,
    guide: &[Vector3<f64>],
) -> Option<Vector3<f64>> {
    guide
        .windows(2)
        .filter_map(|s| {
            let a = f.tangent.dot(&(s[0] - z));
            let b = f.tangent.dot(&(s[1] - z));
            ((a <= 0.0 && b >= 0.0) || (a >= 0.0 && b <= 0.0)).then(|| {
                let t = if a == b { 0.0 } else { a / (a - b) };
                s[0] + (s[1] - s[0]) * t
            })
        })
        .map(|p| ((p - anchor).norm(), p))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, p)| p)
}

/// How far the guide's crossing may lie from the previous sample's
/// solution (beyond the nominal's own step) to seed the next one, m.
const GUIDE_REACH_M: f64 = 0.02;

/// The table-plane covariance from its Cholesky parameters
/// `(a, b, c)`: `L = [[e^a, 0], [b, e^c]]`, `theta = L L^T`.
pub fn theta_from_params(p: &[f64; 3]) -> Matrix2<f64> {
    let l = Matrix2::new(p[0].exp(), 0.0, p[1], p[2].exp());
    l * l.transpose()
}

/// The Cholesky parameters of an SPD table-plane covariance (`None` when
/// it is not SPD).
pub fn params_from_theta(theta: &Matrix2<f64>) -> Option<[f64; 3]> {
    let c = theta.cholesky()?;
    let l = c.l();
    Some([l[(0, 0)].ln(), l[(1, 0)], l[(1, 1)].ln()])
}

/// `class` with its table-plane block replaced by `theta_xy`.
pub fn with_planar_theta(class: &ObstacleClass, theta_xy: &Matrix2<f64>) -> ObstacleClass {
    let mut c = *class;
    c.theta_m2.fixed_view_mut::<2, 2>(0, 0).copy_from(theta_xy);
    c
}

/// A demonstration with static obstacles, for learning.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleDemo {
    /// The demonstrated flange positions, base frame, m (timing is not
    /// needed: DTW aligns).
    pub base_p_m: Vec<Vector3<f64>>,
    /// The obstacles present.
    pub obstacles: Vec<StaticObstacle>,
}

/// Alignment of `generated` with `demo`: the DTW path's pairs.
fn aligned(
    generated: &[Vector3<f64>],
    demo: &[Vector3<f64>],
) -> Result<Vec<(usize, usize)>, EmulationError> {
    let a: Vec<[f64; 3]> = generated.iter().map(|p| [p.x, p.y, p.z]).collect();
    let b: Vec<[f64; 3]> = demo.iter().map(|p| [p.x, p.y, p.z]).collect();
    crate::lfd::dtw::warping_path(&a, &b, None)
        .map(|(path, _)| path)
        .map_err(|e| EmulationError::Alignment(e.to_string()))
}

/// Eq. 4's loss for one demonstration: sum over the aligned pairs of
/// `|e|_2 + |e|_inf`.
pub fn eq4_loss(generated: &[Vector3<f64>], demo: &[Vector3<f64>]) -> Result<f64, EmulationError> {
    let path = aligned(generated, demo)?;
    Ok(path
        .iter()
        .map(|&(i, j)| {
            let e = generated[i] - demo[j];
            e.norm() + e.amax()
        })
        .sum())
}

/// How far a demonstration is from a trajectory over their DTW alignment
/// (footnote 2 of the paper; [`aligned_error`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignedError {
    /// `1/t_d sum_k e_k^2`, m^2: MSE_d with the nominal, MSE_U with zeta_U.
    pub mse_m2: f64,
    /// `max_k e_k`, m: the demonstration sample farthest from its aligned
    /// points.
    pub max_m: f64,
}

/// Footnote 2's error of demonstration `demo` against `trajectory`: DTW
/// (squared Euclidean, the paper's alignment) pairs the two; `e_k^2` of
/// demonstration sample `k` is the mean squared distance over the pairs
/// that contain it, so every one of the demonstration's `t_d` samples
/// counts once. The MSE and the largest error come from the same `e_k`,
/// so a report cannot give one fit a small worst error and a large MSE
/// (`scripts/goldens/eq3_demos.py` computes the same, independently).
pub fn aligned_error(
    trajectory: &[Vector3<f64>],
    demo: &[Vector3<f64>],
) -> Result<AlignedError, EmulationError> {
    let path = aligned(trajectory, demo)?;
    let mut sq = vec![0.0; demo.len()];
    let mut pairs = vec![0u32; demo.len()];
    for &(i, j) in &path {
        sq[j] += (trajectory[i] - demo[j]).norm_squared();
        pairs[j] += 1;
    }
    let (mut sum, mut max) = (0.0, 0.0f64);
    for (s, n) in sq.iter().zip(&pairs) {
        // A warping path visits every sample of both series.
        let e2 = s / f64::from((*n).max(1));
        sum += e2;
        max = max.max(e2);
    }
    Ok(AlignedError {
        mse_m2: sum / demo.len().max(1) as f64,
        max_m: max.sqrt(),
    })
}

/// How zeta_U and a demonstration are aligned for eq. 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlignBy {
    /// The paper: DTW with the squared Euclidean distance (dtaidistance's),
    /// then eq. 4's sum over that path. The path changes in jumps as theta
    /// moves, and so does the sum (it is not what the path minimises).
    Euclidean,
    /// DTW whose local cost is eq. 4's own `|e|_2 + |e|_inf`: the loss is
    /// then the minimum over warping paths, continuous in theta, which the
    /// quasi-Newton search needs (measured in `tests/emulation.rs`).
    Eq4Cost,
}

/// Eq. 4's loss over the DTW path that minimises it (see
/// [`AlignBy::Eq4Cost`]); two rows of O(m) memory.
pub fn eq4_loss_min_path(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    let m = b.len();
    if a.is_empty() || m == 0 {
        return f64::INFINITY;
    }
    let cost = |i: usize, j: usize| {
        let e = a[i] - b[j];
        e.norm() + e.amax()
    };
    let mut prev = vec![f64::INFINITY; m];
    let mut cur = vec![f64::INFINITY; m];
    for i in 0..a.len() {
        for j in 0..m {
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let up = if i > 0 { prev[j] } else { f64::INFINITY };
                let left = if j > 0 { cur[j - 1] } else { f64::INFINITY };
                let diag = if i > 0 && j > 0 {
                    prev[j - 1]
                } else {
                    f64::INFINITY
                };
                up.min(left).min(diag)
            };
            cur[j] = best + cost(i, j);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1]
}

/// Options of [`learn_theta`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnOptions {
    /// Alignment of eq. 4.
    pub align: AlignBy,
    /// L-BFGS iterations at most.
    pub max_iterations: u64,
    /// Central-difference step in the Cholesky parameters.
    pub gradient_step: f64,
    /// Start L-BFGS from the best point of a coarse grid over the sigmas
    /// and the correlation (and the class's current theta) instead of the
    /// current theta alone: eq. 4 is not convex in theta and the paper
    /// notes that the search converges only from some starts.
    pub grid_start: bool,
    /// After L-BFGS, polish with Nelder-Mead from a small simplex around
    /// its result (see `learn_theta`).
    pub simplex_polish: bool,
}

/// Grid of the start search: sigmas (m) per axis and correlations.
const GRID_SIGMA_M: [f64; 6] = [0.015, 0.022, 0.032, 0.045, 0.065, 0.095];
const GRID_RHO: [f64; 6] = [-0.6, -0.3, -0.1, 0.1, 0.3, 0.6];

impl Default for LearnOptions {
    fn default() -> Self {
        Self {
            align: AlignBy::Eq4Cost,
            max_iterations: 60,
            gradient_step: 1e-3,
            grid_start: true,
            simplex_polish: true,
        }
    }
}

/// What learning found.
#[derive(Debug, Clone, PartialEq)]
pub struct Learned {
    /// The learned table-plane covariance, m^2.
    pub theta_xy_m2: Matrix2<f64>,
    /// Eq. 4's loss at the start (divided by the demonstrations' total
    /// sample count: the mean over samples of `|e|_2 + |e|_inf`, m).
    pub loss_start: f64,
    /// The same at the learned theta, m.
    pub loss: f64,
    /// L-BFGS iterations run.
    pub iterations: u64,
    /// Loss evaluations (each one solution trajectory per demonstration).
    pub evaluations: u64,
    /// Per demonstration, footnote 2's figures at the learned theta.
    pub figures: Vec<DemoFigures>,
    /// Per demonstration, the reproduction zeta_U those figures are of.
    pub reproductions: Vec<Vec<Vector3<f64>>>,
    /// How much the data pin theta down ([`Sensitivity`]).
    pub sensitivity: Sensitivity,
}

/// How much eq. 4's loss rises when the learned theta's principal standard
/// deviations are changed by [`SENSITIVITY_STEP`] (the mean of the rise for
/// a larger and a smaller one, relative to the loss at the optimum).
///
/// A rise near zero means the demonstrations do not determine that spread:
/// the obstacles are too far from the paths to bend them, or the
/// demonstrations that pass them are too few; any number returned there
/// would be the optimiser's start, not something learned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensitivity {
    /// Unit direction of the major principal axis, table plane.
    pub major_axis: Vector2<f64>,
    /// Relative rise of the loss for the major (0) and minor (1) sigma.
    pub rise: [f64; 2],
}

/// Relative change of each principal sigma in [`Sensitivity`].
pub const SENSITIVITY_STEP: f64 = 0.1;
/// The least relative rise of eq. 4's loss for a [`SENSITIVITY_STEP`]
/// change of a principal sigma for theta to count as learned. Measured on
/// clients/learner/tests/data/eq3 (tests/learner/emulation_independent.rs):
/// obstacles at 2 to 3 sigma from the path give rises of 80 to 300 %; at
/// 4.5 to 5.5 sigma 1.2 and 3.3 % (and theta within 1.3 %); at 7 to 8
/// sigma, where nothing bends, 0.03 % (and a theta 30 % off).
pub const MIN_LOSS_RISE: f64 = 0.005;

fn loss_sensitivity(
    problem: &Eq4<'_>,
    theta: &Matrix2<f64>,
    loss: f64,
) -> Result<Sensitivity, EmulationError> {
    let e = SymmetricEigen::new(*theta);
    let (i, j) = if e.eigenvalues[0] >= e.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let axes = [
        e.eigenvectors.column(i).into_owned(),
        e.eigenvectors.column(j).into_owned(),
    ];
    let var = [e.eigenvalues[i].max(0.0), e.eigenvalues[j].max(0.0)];
    let mut rise = [0.0; 2];
    for (a, r) in rise.iter_mut().enumerate() {
        let mut sum = 0.0;
        for f in [1.0 + SENSITIVITY_STEP, 1.0 - SENSITIVITY_STEP] {
            let mut t = Matrix2::zeros();
            for b in 0..2 {
                let v = if a == b { var[b] * f * f } else { var[b] };
                t += axes[b] * axes[b].transpose() * v;
            }
            let p = params_from_theta(&t).ok_or(EmulationError::BadClass {
                class: problem.class,
                reason: "a perturbed theta is not positive definite".into(),
            })?;
            sum += problem.loss(&p)?;
        }
        *r = if loss > 0.0 {
            (0.5 * sum - loss) / loss
        } else {
            f64::INFINITY
        };
    }
    Ok(Sensitivity {
        major_axis: axes[0],
        rise,
    })
}

impl Learned {
    /// Mean MSE_U over the demonstrations (the paper's MSE_R), m^2.
    pub fn mse_r(&self) -> f64 {
        mse_r(&self.figures)
    }

    /// The paper's Pr over the demonstrations ([`pr_percent`]).
    pub fn pr_percent(&self) -> f64 {
        pr_percent(&self.figures)
    }
}

/// Footnote 2's figures of one demonstration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoFigures {
    /// The demonstration against the nominal (MSE_d and its worst sample).
    pub to_nominal: AlignedError,
    /// The demonstration against the reproduction zeta_U (MSE_U).
    pub to_reproduction: AlignedError,
}

/// The reproduction zeta_U of `demo` for `classes` ([`Utility::solve_guided`])
/// and its figures.
pub fn demo_figures(
    utility: &Utility,
    classes: &[ObstacleClass],
    demo: &ObstacleDemo,
) -> Result<(Vec<Vector3<f64>>, DemoFigures), EmulationError> {
    let z = utility.solve_guided(classes, &demo.obstacles, &demo.base_p_m)?;
    let f = DemoFigures {
        to_nominal: aligned_error(utility.nominal(), &demo.base_p_m)?,
        to_reproduction: aligned_error(&z, &demo.base_p_m)?,
    };
    Ok((z, f))
}

/// The paper's MSE_R: the mean MSE_U over the demonstrations, m^2.
pub fn mse_r(figures: &[DemoFigures]) -> f64 {
    figures
        .iter()
        .map(|f| f.to_reproduction.mse_m2)
        .sum::<f64>()
        / figures.len().max(1) as f64
}

/// `Pr = (MSE_d - MSE_U) / MSE_d * 100` over the demonstrations' sums (each
/// demonstration weighs by its deviation; 0 where nothing deviates).
pub fn pr_percent(figures: &[DemoFigures]) -> f64 {
    let d: f64 = figures.iter().map(|f| f.to_nominal.mse_m2).sum();
    let u: f64 = figures.iter().map(|f| f.to_reproduction.mse_m2).sum();
    if d > 0.0 { (d - u) / d * 100.0 } else { 0.0 }
}

struct Eq4<'a> {
    utility: &'a Utility,
    classes: &'a [ObstacleClass],
    class: usize,
    demos: &'a [&'a ObstacleDemo],
    samples: f64,
    align: AlignBy,
    step: f64,
    evaluations: &'a std::cell::Cell<u64>,
}

/// The Cholesky parameters stay in a box: sigmas from 1 mm to 1 m, the
/// off-diagonal factor within +-1 m. Outside it the loss is the loss at the
/// nearest point of the box plus a steep quadratic, so a long line-search
/// step comes back instead of failing on an underflowing exponential.
const PARAM_LO: [f64; 3] = [-6.907_755_278_982_137, -1.0, -6.907_755_278_982_137];
const PARAM_HI: [f64; 3] = [0.0, 1.0, 0.0];
const PARAM_PENALTY: f64 = 1e3;

impl Eq4<'_> {
    /// Eq. 4's sum, divided by the demonstrations' total sample count (a
    /// constant: same minimiser, and gradients of order one for L-BFGS's
    /// first step).
    fn loss(&self, p: &[f64]) -> Result<f64, EmulationError> {
        self.evaluations.set(self.evaluations.get() + 1);
        let mut q = [0.0; 3];
        let mut outside = 0.0;
        for i in 0..3 {
            q[i] = p[i].clamp(PARAM_LO[i], PARAM_HI[i]);
            outside += (p[i] - q[i]).powi(2);
        }
        let theta = theta_from_params(&q);
        let mut classes = self.classes.to_vec();
        classes[self.class] = with_planar_theta(&self.classes[self.class], &theta);
        let mut total = 0.0;
        for d in self.demos {
            let z = self
                .utility
                .solve_guided(&classes, &d.obstacles, &d.base_p_m)?;
            total += match self.align {
                AlignBy::Euclidean => eq4_loss(&z, &d.base_p_m)?,
                AlignBy::Eq4Cost => eq4_loss_min_path(&z, &d.base_p_m),
            };
        }
        Ok(total / self.samples + PARAM_PENALTY * outside)
    }
}

impl argmin::core::CostFunction for Eq4<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        self.loss(p).map_err(argmin::core::Error::from)
    }
}

impl argmin::core::Gradient for Eq4<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        let mut g = vec![0.0; p.len()];
        for i in 0..p.len() {
            let mut a = p.clone();
            let mut b = p.clone();
            a[i] += self.step;
            b[i] -= self.step;
            g[i] = (self.loss(&a)? - self.loss(&b)?) / (2.0 * self.step);
        }
        Ok(g)
    }
}

/// Learns the table-plane theta of class `class` from the demonstrations
/// that show an obstacle of it (eq. 4), starting from the class's current
/// theta. The other classes stay as given.
pub fn learn_theta(
    utility: &Utility,
    classes: &[ObstacleClass],
    class: usize,
    demos: &[ObstacleDemo],
    options: &LearnOptions,
) -> Result<Learned, EmulationError> {
    use argmin::core::{Executor, State};
    use argmin::solver::linesearch::BacktrackingLineSearch;
    use argmin::solver::linesearch::condition::ArmijoCondition;
    use argmin::solver::quasinewton::LBFGS;

    let start_class = classes.get(class).ok_or(EmulationError::UnknownClass {
        obstacle: 0,
        class,
        classes: classes.len(),
    })?;
    for (i, d) in demos.iter().enumerate() {
        if d.base_p_m.is_empty() || d.base_p_m.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(EmulationError::BadDemonstration(i));
        }
    }
    let used: Vec<&ObstacleDemo> = demos
        .iter()
        .filter(|d| d.obstacles.iter().any(|o| o.class == class))
        .collect();
    if used.is_empty() {
        return Err(EmulationError::NoDemonstrations(class));
    }
    let theta0: Matrix2<f64> = start_class.theta_m2.fixed_view::<2, 2>(0, 0).into_owned();
    let p0 = params_from_theta(&theta0).ok_or(EmulationError::BadClass {
        class,
        reason: "theta is not positive definite".into(),
    })?;
    let evaluations = std::cell::Cell::new(0);
    let problem = Eq4 {
        utility,
        classes,
        class,
        demos: &used,
        samples: used.iter().map(|d| d.base_p_m.len()).sum::<usize>() as f64,
        align: options.align,
        step: options.gradient_step,
        evaluations: &evaluations,
    };
    let loss_start = problem.loss(&p0)?;
    let mut p0 = p0;
    if options.grid_start {
        let mut best = loss_start;
        for sx in GRID_SIGMA_M {
            for sy in GRID_SIGMA_M {
                for rho in GRID_RHO {
                    let c = rho * sx * sy;
                    let Some(p) = params_from_theta(&Matrix2::new(sx * sx, c, c, sy * sy)) else {
                        continue;
                    };
                    let l = problem.loss(&p)?;
                    if l < best {
                        best = l;
                        p0 = p;
                    }
                }
            }
        }
    }
    let grid_evaluations = evaluations.get();
    evaluations.set(0);
    // Backtracking (Armijo) rather than More-Thuente: the loss is piecewise
    // smooth (DTW alignment, where deflection begins), and the curvature
    // condition of a Wolfe search fails on its kinks.
    let armijo =
        ArmijoCondition::new(1e-4).map_err(|e| EmulationError::Optimiser(e.to_string()))?;
    let solver = LBFGS::new(BacktrackingLineSearch::new(armijo), 7)
        .with_tolerance_grad(1e-8)
        .and_then(|s| s.with_tolerance_cost(1e-12))
        .map_err(|e| EmulationError::Optimiser(e.to_string()))?;
    let result = Executor::new(problem, solver)
        .configure(|s| s.param(p0.to_vec()).max_iters(options.max_iterations))
        .ctrlc(false)
        .timer(false)
        .run()
        .map_err(|e| EmulationError::Optimiser(e.to_string()))?;
    let iterations = result.state().get_iter();
    let lbfgs_best = result
        .state()
        .get_best_param()
        .cloned()
        .ok_or_else(|| EmulationError::Optimiser("no parameter found".into()))?;
    let mut best = lbfgs_best.clone();
    if options.simplex_polish {
        // Nelder-Mead from a small simplex around the L-BFGS point: the
        // loss has kinks (where the DTW path or the side of a sample
        // changes) on which the quasi-Newton search stops early.
        use argmin::solver::neldermead::NelderMead;
        let problem = result
            .problem
            .problem
            .ok_or_else(|| EmulationError::Optimiser("problem lost".into()))?;
        let mut simplex = vec![lbfgs_best.clone()];
        for i in 0..3 {
            let mut v = lbfgs_best.clone();
            v[i] += 0.05;
            simplex.push(v);
        }
        let nm = NelderMead::new(simplex)
            .with_sd_tolerance(1e-7)
            .map_err(|e| EmulationError::Optimiser(e.to_string()))?;
        let polished = Executor::new(problem, nm)
            .configure(|s| s.max_iters(options.max_iterations * 3))
            .ctrlc(false)
            .timer(false)
            .run()
            .map_err(|e| EmulationError::Optimiser(e.to_string()))?;
        if let Some(p) = polished.state().get_best_param() {
            best = p.clone();
        }
    }
    let evaluations = evaluations.get() + grid_evaluations;
    let clamp = |i: usize| best[i].clamp(PARAM_LO[i], PARAM_HI[i]);
    let theta = theta_from_params(&[clamp(0), clamp(1), clamp(2)]);
    let mut learned_classes = classes.to_vec();
    learned_classes[class] = with_planar_theta(start_class, &theta);
    let samples: usize = used.iter().map(|d| d.base_p_m.len()).sum();
    let mut loss = 0.0;
    let mut figures = Vec::with_capacity(used.len());
    let mut reproductions = Vec::with_capacity(used.len());
    for d in &used {
        let (z, f) = demo_figures(utility, &learned_classes, d)?;
        loss += match options.align {
            AlignBy::Euclidean => eq4_loss(&z, &d.base_p_m)?,
            AlignBy::Eq4Cost => eq4_loss_min_path(&z, &d.base_p_m),
        } / samples as f64;
        figures.push(f);
        reproductions.push(z);
    }
    let sensitivity = {
        let check = Eq4 {
            utility,
            classes,
            class,
            demos: &used,
            samples: samples as f64,
            align: options.align,
            step: options.gradient_step,
            evaluations: &std::cell::Cell::new(0),
        };
        loss_sensitivity(&check, &theta, loss)?
    };
    Ok(Learned {
        sensitivity,
        theta_xy_m2: theta,
        loss_start,
        loss,
        iterations,
        evaluations,
        figures,
        reproductions,
    })
}
