//! Imitation (paper 001, section 5.2): the primitive's parameters from a
//! demonstrated trajectory, 23 in closed form and the other 8 by
//! Nelder-Mead on eq. 7.
//!
//! # Closed form (23)
//!
//! - Points: the first, the last and the highest sample (start, goal, via).
//! - Directions: the chord over the first, around the via and over the last
//!   `DIRECTION_WINDOW_M` of the path.
//! - Hand: the opening at the via sample, the largest opening and its
//!   distance from the goal.
//! - Accelerations: chosen so that each segment takes the demonstrated
//!   time over the demonstrated path length `s`: from rest at constant
//!   acceleration `a_1 = 2 s_1 / t_1^2` (so the via speed is
//!   `v_via = 2 s_1 / t_1`), then cruising at `v_via` and braking at `a_2`
//!   over `d_b`, which takes `(s_2 + d_b) / v_via`: `d_b = t_2 v_via - s_2`
//!   (clamped to `(0, s_2]`), `a_2 = v_via^2 / (2 d_b)`.
//!
//! # Iterative (8): eq. 7
//!
//! ```text
//! c(theta) = dist(T_D, T_R(theta)) + lambda (1 - t_D / t_R(theta))^2
//! ```
//!
//! `dist`: the mean over the demonstration's samples of the squared
//! distance to the generated path (point to polyline: "a point-to-line
//! metric"), m^2; `t_D`, `t_R` the durations. Minimised over the two theta,
//! the four tangent scales and the two offsets with `argmin`'s Nelder-Mead
//! from theta 0.5, tangent scales 1.5 / 0.5 and zero offsets; parameters
//! outside their domain or a movement that does not arrive cost
//! `INVALID_COST` plus the size of the violation, so the simplex turns back.

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use nalgebra::Vector3;

use super::primitive::{Generation, ITERATIVE, PARAMETER_COUNT, Primitive, PrimitiveError};

/// Length of path over which the tangent directions are measured, m.
pub const DIRECTION_WINDOW_M: f64 = 0.02;

/// Cost of parameters the primitive refuses.
pub const INVALID_COST: f64 = 10.0;

/// Why a demonstration cannot be imitated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImitationError {
    /// Too short, mismatched or non-finite data.
    #[error("demonstration: {0}")]
    BadDemonstration(String),
    /// The closed-form parameters do not make a valid primitive.
    #[error("closed-form parameters: {0}")]
    Primitive(#[from] PrimitiveError),
    /// The optimiser failed.
    #[error("Nelder-Mead: {0}")]
    Optimiser(String),
}

/// A demonstrated grasp: samples of time, hand position and opening.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstrated {
    /// Time, s, increasing.
    pub t_s: Vec<f64>,
    /// Hand position, base frame, m.
    pub p_m: Vec<Vector3<f64>>,
    /// Hand opening, [0, 1].
    pub opening: Vec<f64>,
}

impl Demonstrated {
    /// Checks the samples: the same number of each, at least 5, finite,
    /// times increasing.
    pub fn check(&self) -> Result<(), ImitationError> {
        let n = self.p_m.len();
        if n < 5 || self.t_s.len() != n || self.opening.len() != n {
            return Err(ImitationError::BadDemonstration(format!(
                "{} times, {n} positions, {} openings: need the same number, at least 5",
                self.t_s.len(),
                self.opening.len()
            )));
        }
        for i in 0..n {
            if !(self.t_s[i].is_finite()
                && self.p_m[i].iter().all(|v| v.is_finite())
                && self.opening[i].is_finite())
            {
                return Err(ImitationError::BadDemonstration(format!(
                    "sample {i} is not finite"
                )));
            }
            if i > 0 && self.t_s[i] <= self.t_s[i - 1] {
                return Err(ImitationError::BadDemonstration(format!(
                    "time goes backwards at sample {i}"
                )));
            }
        }
        Ok(())
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0) - self.t_s.first().copied().unwrap_or(0.0)
    }
}

/// Path length between samples `i` and `j`, m.
fn arc(p: &[Vector3<f64>], i: usize, j: usize) -> f64 {
    p[i..=j].windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// The 23 closed-form parameters; the 8 iterative ones at their start
/// values (theta 0.5, tangent scales 1.5 / 0.5, no offsets).
pub fn closed_form(d: &Demonstrated) -> Result<Primitive, ImitationError> {
    d.check()?;
    let p = &d.p_m;
    let n = p.len();
    let iv = (1..n - 1)
        .max_by(|&a, &b| p[a].z.total_cmp(&p[b].z))
        .ok_or_else(|| ImitationError::BadDemonstration("no interior sample".into()))?;
    let ahead = |from: usize| {
        (from + 1..n)
            .find(|&k| (p[k] - p[from]).norm() >= DIRECTION_WINDOW_M)
            .unwrap_or(n - 1)
    };
    let behind = |to: usize| {
        (0..to)
            .rev()
            .find(|&k| (p[to] - p[k]).norm() >= DIRECTION_WINDOW_M)
            .unwrap_or(0)
    };
    let half = DIRECTION_WINDOW_M / 2.0;
    let via_a = (iv + 1..n)
        .find(|&k| (p[k] - p[iv]).norm() >= half)
        .unwrap_or(n - 1);
    let via_b = (0..iv)
        .rev()
        .find(|&k| (p[iv] - p[k]).norm() >= half)
        .unwrap_or(0);
    let imax = (0..n)
        .max_by(|&a, &b| d.opening[a].total_cmp(&d.opening[b]))
        .unwrap_or(0);
    let (t1, t2) = (d.t_s[iv] - d.t_s[0], d.t_s[n - 1] - d.t_s[iv]);
    let (s1, s2) = (arc(p, 0, iv), arc(p, iv, n - 1));
    let a1 = 2.0 * s1 / (t1 * t1);
    let v_via = 2.0 * s1 / t1;
    let d_b = (t2 * v_via - s2).clamp(1e-3 * s2, s2);
    let a2 = v_via * v_via / (2.0 * d_b);
    let prim = Primitive {
        start_m: p[0],
        via_m: p[iv],
        goal_m: p[n - 1],
        start_dir: p[ahead(0)] - p[0],
        via_dir: p[via_a] - p[via_b],
        goal_dir: p[n - 1] - p[behind(n - 1)],
        opening_at_via: d.opening[iv].clamp(0.0, 1.0),
        opening_max: d.opening[imax].clamp(0.0, 1.0),
        opening_max_at_m: (p[imax] - p[n - 1]).norm(),
        accel_m_s2: [a1, a2],
        theta: [0.5, 0.5],
        tangent_scale: [[1.5, 0.5], [1.5, 0.5]],
        offset_m: [0.0, 0.0],
    };
    prim.validate()?;
    Ok(prim)
}

/// Squared distance from `q` to the segment `a`-`b`.
fn point_segment_sq(q: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((q - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - q).norm_squared()
}

/// `dist(T_D, T_R)` of eq. 7: mean squared distance of the demonstration's
/// samples to the generated polyline, m^2.
pub fn path_distance(demo: &[Vector3<f64>], generated: &[Vector3<f64>]) -> f64 {
    if generated.len() < 2 {
        return f64::INFINITY;
    }
    let sum: f64 = demo
        .iter()
        .map(|q| {
            generated
                .windows(2)
                .map(|w| point_segment_sq(q, &w[0], &w[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    sum / demo.len().max(1) as f64
}

/// Eq. 7 for a complete parameter set.
pub fn cost(d: &Demonstrated, prim: &Primitive, g: &Generation, lambda: f64) -> f64 {
    match prim.generate(g) {
        Ok(poses) => {
            let path: Vec<Vector3<f64>> = poses.iter().map(|p| p.p_m).collect();
            let t_r = poses.last().map_or(0.0, |p| p.t_s);
            path_distance(&d.p_m, &path) + lambda * (1.0 - d.duration_s() / t_r).powi(2)
        }
        Err(PrimitiveError::BadParameter { value, .. }) => INVALID_COST + value.abs().min(1e3),
        Err(PrimitiveError::NoArrival { remaining_m, .. }) => INVALID_COST + remaining_m,
        Err(PrimitiveError::BadConfig(_)) => f64::INFINITY,
    }
}

/// Options of [`imitate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImitationOptions {
    /// lambda of eq. 7.
    pub lambda: f64,
    /// Nelder-Mead iterations at most (the paper's Fig. 3 runs 150).
    pub max_iterations: u64,
    /// Stop when the simplex's cost spread falls below this.
    pub sd_tolerance: f64,
    /// How the movement is sampled.
    pub generation: Generation,
}

impl Default for ImitationOptions {
    fn default() -> Self {
        Self {
            lambda: 1.0,
            max_iterations: 150,
            sd_tolerance: 1e-10,
            generation: Generation::default(),
        }
    }
}

/// The imitated primitive and how the fit went.
#[derive(Debug, Clone, PartialEq)]
pub struct Imitation {
    /// All 31 parameters.
    pub primitive: Primitive,
    /// Eq. 7 at the start (closed form plus the iterative start values).
    pub cost_start: f64,
    /// Eq. 7 at the result.
    pub cost: f64,
    /// Nelder-Mead iterations run.
    pub iterations: u64,
    /// Best cost after each iteration (Fig. 3).
    pub history: Vec<f64>,
}

struct Eq7<'a> {
    demo: &'a Demonstrated,
    base: [f64; PARAMETER_COUNT],
    opts: ImitationOptions,
}

impl Eq7<'_> {
    fn primitive(&self, x: &[f64]) -> Primitive {
        let mut all = self.base;
        for (k, &i) in ITERATIVE.iter().enumerate() {
            all[i] = x[k];
        }
        Primitive::from_array(&all)
    }
}

impl CostFunction for Eq7<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Self::Param) -> Result<f64, argmin::core::Error> {
        Ok(cost(
            self.demo,
            &self.primitive(x),
            &self.opts.generation,
            self.opts.lambda,
        ))
    }
}

/// Imitates `demo`: closed form, then Nelder-Mead on the 8 others.
pub fn imitate(demo: &Demonstrated, opts: &ImitationOptions) -> Result<Imitation, ImitationError> {
    let start = closed_form(demo)?;
    let base = start.to_array();
    let x0: Vec<f64> = ITERATIVE.iter().map(|&i| base[i]).collect();
    // The initial simplex: each parameter moved by a step of its scale.
    let steps = [0.2, 0.2, 0.5, 0.3, 0.5, 0.3, 0.01, 0.01];
    let mut simplex = vec![x0.clone()];
    for (k, s) in steps.iter().enumerate() {
        let mut v = x0.clone();
        v[k] += s;
        simplex.push(v);
    }
    let problem = Eq7 {
        demo,
        base,
        opts: *opts,
    };
    let cost_start =
        CostFunction::cost(&problem, &x0).map_err(|e| ImitationError::Optimiser(e.to_string()))?;
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(opts.sd_tolerance)
        .map_err(|e| ImitationError::Optimiser(e.to_string()))?;
    let history = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let res = Executor::new(problem, solver)
        .configure(|s| s.max_iters(opts.max_iterations))
        .add_observer(
            HistoryObserver(history.clone()),
            argmin::core::observers::ObserverMode::Always,
        )
        .run()
        .map_err(|e| ImitationError::Optimiser(e.to_string()))?;
    let history = history.lock().map(|h| h.clone()).unwrap_or_default();
    let state = res.state();
    let best = state
        .get_best_param()
        .cloned()
        .ok_or_else(|| ImitationError::Optimiser("no parameters".into()))?;
    let iterations = state.get_iter();
    let c = state.get_best_cost();
    let problem = Eq7 {
        demo,
        base,
        opts: *opts,
    };
    Ok(Imitation {
        primitive: problem.primitive(&best),
        cost_start,
        cost: c,
        iterations,
        history,
    })
}

/// Records the best cost after each iteration.
struct HistoryObserver(std::sync::Arc<std::sync::Mutex<Vec<f64>>>);

impl<I: State<Float = f64>> argmin::core::observers::Observe<I> for HistoryObserver {
    fn observe_iter(
        &mut self,
        state: &I,
        _kv: &argmin::core::KV,
    ) -> Result<(), argmin::core::Error> {
        if let Ok(mut h) = self.0.lock() {
            h.push(state.get_best_cost());
        }
        Ok(())
    }
}
