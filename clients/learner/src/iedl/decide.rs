//! Deciding and improving (paper 000, section V): the best known action
//! for a new situation (eq. 7, 8), the choice between asking for a
//! demonstration and practising (the expected degraded value against
//! delta), and the safe self-improvement step on the surface g(x) of eq. 9.
//!
//! The state-action point is `x = [s, a]`: the situation (object location)
//! first, then the action (the primitive's parameters being learned).
//!
//! # Choices the paper leaves open (documented, measured later)
//!
//! - Eq. 7 ranks the successful trials by the success GP's mean at their
//!   inputs (all at once, O(n^2)), not the mixture's (O(n^3)).
//! - Rprop is iRprop- (Igel and Huesken 2000) with the usual factors 1.2 /
//!   0.5, initial steps of a tenth of each action bound's width.
//! - `h` is a scaled softplus, `h(u) = k tau ln(1 + exp((eta - u) / tau))`:
//!   about 0 above eta, slope -k below (Fig. 4 shows a hinge with a large
//!   slope); `k` = 50, `tau` = 0.005.
//! - Goal-directed eta: `eta = clamp(Q_best - margin, eta_min, eta_max)`
//!   (it rises with the known best value; the lower bound keeps the search
//!   safe, the upper bound keeps it from freezing near the optimum);
//!   margin 0.03, eta in [0.8, 0.97]. On the fixed-object experiment (10
//!   seeds, trials to a best reward of 0.995, median): margin 0.02 never
//!   got there in 60 trials, 0.03: 19, 0.05: 18 (but a noisier tail,
//!   0.983 against 0.9987 over trials 26-35), 0.1: 59 with 16 failed
//!   trials.
//! - Escaping a local maximum: when the search improves g by less than
//!   `marginal` over its start, a second search starts from the found
//!   action plus Gaussian noise with a standard deviation proportional to
//!   `1 - Q_best` (within bounds); the one with the larger g is chosen.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::deviation::{expected_degradation, expected_improvement};
use super::gp::GpError;
use super::mixture::RewardModel;

/// Resilient backpropagation (iRprop-) for maximisation within bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Rprop {
    /// Step growth on a consistent gradient sign.
    pub eta_plus: f64,
    /// Step shrink on a sign change.
    pub eta_minus: f64,
    /// Smallest step, as a fraction of each bound's width.
    pub step_min_fraction: f64,
    /// Largest step, as a fraction of each bound's width.
    pub step_max_fraction: f64,
    /// First step, as a fraction of each bound's width.
    pub step_init_fraction: f64,
    /// Iterations.
    pub iterations: usize,
}

impl Default for Rprop {
    fn default() -> Self {
        Self {
            eta_plus: 1.2,
            eta_minus: 0.5,
            step_min_fraction: 1e-6,
            step_max_fraction: 0.25,
            step_init_fraction: 0.1,
            iterations: 100,
        }
    }
}

impl Rprop {
    /// Maximises `f` (which writes its gradient into the slice) from `x0`
    /// inside `bounds`; returns the best point seen and its value.
    pub fn maximise<E>(
        &self,
        mut f: impl FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
        x0: &[f64],
        bounds: &[(f64, f64)],
    ) -> Result<(Vec<f64>, f64), E> {
        let n = x0.len();
        let width: Vec<f64> = bounds.iter().map(|(lo, hi)| hi - lo).collect();
        let mut x: Vec<f64> = x0
            .iter()
            .zip(bounds)
            .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
            .collect();
        let mut step: Vec<f64> = width.iter().map(|w| w * self.step_init_fraction).collect();
        let mut g = vec![0.0; n];
        let mut g_prev = vec![0.0; n];
        let mut best_v = f(&x, &mut g)?;
        let mut best_x = x.clone();
        for _ in 0..self.iterations {
            for i in 0..n {
                let s = g[i] * g_prev[i];
                if s > 0.0 {
                    step[i] = (step[i] * self.eta_plus).min(width[i] * self.step_max_fraction);
                } else if s < 0.0 {
                    step[i] = (step[i] * self.eta_minus).max(width[i] * self.step_min_fraction);
                    g[i] = 0.0;
                }
                if g[i] != 0.0 {
                    x[i] = (x[i] + g[i].signum() * step[i]).clamp(bounds[i].0, bounds[i].1);
                }
            }
            g_prev.copy_from_slice(&g);
            let v = f(&x, &mut g)?;
            if v > best_v {
                best_v = v;
                best_x.copy_from_slice(&x);
            }
        }
        Ok((best_x, best_v))
    }
}

/// Configuration of the decision and the improvement step.
#[derive(Debug, Clone, PartialEq)]
pub struct DecideConfig {
    /// Dimensions of the state (the first entries of x).
    pub state_dim: usize,
    /// Bounds of each action dimension.
    pub action_bounds: Vec<(f64, f64)>,
    /// The optimal value Q_max (eq. 7): 1 for the grasp reward.
    pub q_max: f64,
    /// alpha of eq. 7, trading value against the distance of the situations.
    pub similarity_weight: f64,
    /// delta: below this expected degraded value, ask for a demonstration.
    pub delta: f64,
    /// The Rprop searches.
    pub rprop: Rprop,
    /// Weight of h in eq. 9.
    pub h_weight: f64,
    /// Slope of h below eta (per unit of value).
    pub h_slope: f64,
    /// Softness of h's knee.
    pub h_softness: f64,
    /// eta = clamp(Q_best - eta_margin, eta_min, eta_max).
    pub eta_margin: f64,
    /// Lower bound on eta.
    pub eta_min: f64,
    /// Upper bound on eta.
    pub eta_max: f64,
    /// A search that improves g by less than this counts as stuck.
    pub marginal: f64,
    /// Perturbation std = clamp(perturb_gain (1 - Q_best), min, max) times
    /// each action bound's width.
    pub perturb_gain: f64,
    /// Bounds of that fraction.
    pub perturb_fraction: (f64, f64),
}

impl DecideConfig {
    /// The papers' delta (0.8) and Q_max (1) with our defaults for the rest.
    pub fn new(state_dim: usize, action_bounds: Vec<(f64, f64)>) -> Self {
        Self {
            state_dim,
            action_bounds,
            q_max: 1.0,
            similarity_weight: 1.0,
            delta: 0.8,
            rprop: Rprop::default(),
            h_weight: 1.0,
            h_slope: 50.0,
            h_softness: 0.005,
            eta_margin: 0.03,
            eta_min: 0.8,
            eta_max: 0.97,
            marginal: 1e-4,
            perturb_gain: 1.0,
            perturb_fraction: (0.01, 0.2),
        }
    }
}

/// The best known action for a situation and what the model says of it.
#[derive(Debug, Clone, PartialEq)]
pub struct BestAction {
    /// The training example eq. 7 chose (its index among the successes).
    pub example: usize,
    /// Its action, where the search of eq. 8 started.
    pub start: Vec<f64>,
    /// a_best (eq. 8).
    pub action: Vec<f64>,
    /// Q_best = mu(s, a_best).
    pub q_best: f64,
    /// sigma(s, a_best).
    pub sigma: f64,
    /// The expected degraded value towards Q_best, mu-(x_best, Q_best).
    pub degraded_value: f64,
}

/// Ask or practise.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Not enough is known here: ask for a demonstration. `best` is the
    /// best known action if there is any successful trial at all.
    AskForDemonstration {
        /// The indicator's inputs.
        best: Option<BestAction>,
    },
    /// Safe to practise from `best`.
    Practise {
        /// The best known action.
        best: BestAction,
    },
}

fn join(s: &[f64], a: &[f64]) -> Vec<f64> {
    s.iter().chain(a).copied().collect()
}

/// The best known action in situation `s` (eq. 7 then eq. 8); `None`
/// without any successful trial.
pub fn best_known_action(
    model: &RewardModel,
    s: &[f64],
    cfg: &DecideConfig,
) -> Result<Option<BestAction>, GpError> {
    let (successes, _) = model.components();
    let ds = cfg.state_dim;
    let mut chosen: Option<(usize, f64)> = None;
    // The success GP's mean at its own inputs, all at once (O(n^2)); the
    // mixture's would need both variances at every input (O(n^3)). At a
    // successful trial the success component dominates unless a failure
    // sits within the narrow failure width of it.
    let means = successes.means_at_inputs();
    for (i, &mu) in means.iter().enumerate() {
        let xi = successes.input(i);
        let dist = xi[..ds]
            .iter()
            .zip(s)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        let c = (cfg.q_max - mu) + cfg.similarity_weight * dist;
        if chosen.is_none_or(|(_, best)| c < best) {
            chosen = Some((i, c));
        }
    }
    let Some((example, _)) = chosen else {
        return Ok(None);
    };
    let start = successes.input(example)[ds..].to_vec();
    let (action, _) = cfg.rprop.maximise(
        |a, grad| {
            let p = model.predict(&join(s, a))?;
            let std = p.prediction.std();
            for (k, g) in grad.iter_mut().enumerate() {
                *g = p.d_mean[ds + k] - p.d_std[ds + k];
            }
            Ok::<_, GpError>(p.prediction.mean - std)
        },
        &start,
        &cfg.action_bounds,
    )?;
    let p = model.predict(&join(s, &action))?.prediction;
    let q_best = p.mean;
    let sigma = p.std();
    let degraded_value = q_best - expected_degradation(q_best, sigma, q_best).value;
    Ok(Some(BestAction {
        example,
        start,
        action,
        q_best,
        sigma,
        degraded_value,
    }))
}

/// The decision for situation `s`: practise when the expected degraded
/// value of the best known action reaches delta.
pub fn decide(model: &RewardModel, s: &[f64], cfg: &DecideConfig) -> Result<Decision, GpError> {
    Ok(match best_known_action(model, s, cfg)? {
        Some(best) if best.degraded_value >= cfg.delta => Decision::Practise { best },
        best => Decision::AskForDemonstration { best },
    })
}

/// The self-improvement step's choice.
#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    /// The action to try.
    pub action: Vec<f64>,
    /// g there.
    pub g: f64,
    /// eta used.
    pub eta: f64,
    /// It came from the perturbed second search.
    pub perturbed: bool,
    /// The model's mean and std there.
    pub mean: f64,
    /// The model's std there.
    pub sigma: f64,
}

/// `h(u)` and `dh/du`.
fn threshold(u: f64, eta: f64, cfg: &DecideConfig) -> (f64, f64) {
    let t = (eta - u) / cfg.h_softness;
    // Softplus without overflow; its derivative is the logistic.
    let sp = if t > 30.0 { t } else { t.exp().ln_1p() };
    let sig = 1.0 / (1.0 + (-t).exp());
    (cfg.h_slope * cfg.h_softness * sp, -cfg.h_slope * sig)
}

/// g(x) of eq. 9 at action `a` in situation `s` and its action gradient.
pub fn surface(
    model: &RewardModel,
    s: &[f64],
    a: &[f64],
    q_best: f64,
    eta: f64,
    cfg: &DecideConfig,
    grad: &mut [f64],
) -> Result<f64, GpError> {
    let ds = cfg.state_dim;
    let p = model.predict(&join(s, a))?;
    let (mu, sigma) = (p.prediction.mean, p.prediction.std());
    let imp = expected_improvement(mu, sigma, q_best);
    let deg = expected_degradation(mu, sigma, q_best);
    let mu_minus = q_best - deg.value;
    let (h, dh) = threshold(mu_minus, eta, cfg);
    for (k, g) in grad.iter_mut().enumerate() {
        let (dm, dsd) = (p.d_mean[ds + k], p.d_std[ds + k]);
        let d_imp = imp.d_mu * dm + imp.d_sigma * dsd;
        let d_mu_minus = -(deg.d_mu * dm + deg.d_sigma * dsd);
        *g = d_imp - cfg.h_weight * dh * d_mu_minus;
    }
    Ok(imp.value - cfg.h_weight * h)
}

/// The goal-directed eta for a known best value.
pub fn eta_for(q_best: f64, cfg: &DecideConfig) -> f64 {
    (q_best - cfg.eta_margin).clamp(cfg.eta_min, cfg.eta_max)
}

/// One self-improvement step from `best` in situation `s`: Rprop ascent of
/// g (eq. 9), and a perturbed second search when the first one is stuck.
pub fn improve(
    model: &RewardModel,
    s: &[f64],
    best: &BestAction,
    cfg: &DecideConfig,
    rng: &mut impl Rng,
) -> Result<Improvement, GpError> {
    let eta = eta_for(best.q_best, cfg);
    let g_of = |a: &[f64], grad: &mut [f64]| surface(model, s, a, best.q_best, eta, cfg, grad);
    let mut scratch = vec![0.0; best.action.len()];
    let g_start = g_of(&best.action, &mut scratch)?;
    let (mut action, mut g) = cfg.rprop.maximise(g_of, &best.action, &cfg.action_bounds)?;
    let mut perturbed = false;
    if g - g_start < cfg.marginal {
        let frac = (cfg.perturb_gain * (1.0 - best.q_best))
            .clamp(cfg.perturb_fraction.0, cfg.perturb_fraction.1);
        let start: Vec<f64> = action
            .iter()
            .zip(&cfg.action_bounds)
            .map(|(v, (lo, hi))| {
                let z: f64 = StandardNormal.sample(rng);
                (v + z * frac * (hi - lo)).clamp(*lo, *hi)
            })
            .collect();
        let (a2, g2) = cfg.rprop.maximise(g_of, &start, &cfg.action_bounds)?;
        if g2 > g {
            action = a2;
            g = g2;
            perturbed = true;
        }
    }
    let p = model.predict(&join(s, &action))?.prediction;
    Ok(Improvement {
        action,
        g,
        eta,
        perturbed,
        mean: p.mean,
        sigma: p.std(),
    })
}
