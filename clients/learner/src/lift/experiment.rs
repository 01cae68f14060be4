//! Paper 003's Fig. 8 over seeds: how many iterations guided (Algorithm 1)
//! and random exploration need before the greedy policy of the table being
//! learned is the optimal one, and the learned policy run in closed loop on
//! the simulated lift. Beyond the paper, the same with the other state
//! input ([`VariantReport`]), and each learner's policy after a range of
//! budgets in closed loop ([`closed_loop_curves`]: tabular and continuous,
//! measured and predicted).
//!
//! Each seed runs once for `max(iterations, extended_iterations)`
//! iterations; the first `iterations` of that run are exactly the run the
//! paper's budget would give (the learner and the lift draw from their own
//! seeded streams), so the budgeted figures and the uncensored ones come
//! from the same runs.

use serde::Serialize;

use super::qlearn::{
    Exploration, LearningRun, LiftConfig, LiftError, LiftSim, QTable, StateInput, learn,
    optimal_policy, policy_hand_step_m, state_of,
};

/// One exploration's figures over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExplorationReport {
    /// The exploration.
    pub exploration: Exploration,
    /// Per seed: the first iteration after which the greedy policy was
    /// optimal, within the budget (`None`: not within it).
    pub iterations_to_optimal: Vec<Option<usize>>,
    /// Seeds that reached it within the budget.
    pub reached: usize,
    /// Mean iterations to the optimal policy, a seed that did not reach it
    /// counting as budget + 1 (so a lower bound when some did not).
    pub mean_iterations_censored: f64,
    /// Median, the same way.
    pub median_iterations_censored: f64,
    /// Mean over the seeds that reached it only (NaN if none).
    pub mean_iterations_reached: f64,
    /// Seeds whose greedy policy was optimal at the end of the budget.
    pub optimal_at_budget: usize,
    /// Per seed: the first iteration from which it stayed optimal to the
    /// end of the budget.
    pub settled_at: Vec<Option<usize>>,
    /// Per seed, with the extended budget (empty if not run).
    pub extended_iterations_to_optimal: Vec<Option<usize>>,
    /// Seeds that reached it within the extended budget.
    pub extended_reached: usize,
    /// Mean with the extended budget (not reached: extended budget + 1).
    pub extended_mean_iterations: f64,
    /// Median with the extended budget.
    pub extended_median_iterations: f64,
    /// Mean over the seeds of the number of states whose greedy action is
    /// optimal, after each iteration of the budget.
    pub mean_optimal_states: Vec<f64>,
    /// The first seed's states with the optimal greedy action, per
    /// iteration of the budget (the paper's single-experiment plot).
    pub first_seed_optimal_states: Vec<usize>,
    /// Fraction of the seeds that had reached the optimal policy by each
    /// iteration of the longer budget.
    pub reached_fraction: Vec<f64>,
    /// Mean levelling resets within the budget.
    pub mean_resets: f64,
}

/// Inclination statistics of a closed-loop run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosedLoopStats {
    /// Who controlled the robot's hand.
    pub controller: &'static str,
    /// The person's time covered, s.
    pub duration_s: f64,
    /// Decision steps.
    pub steps: usize,
    /// Lift-and-lower cycles the person made (about).
    pub person_cycles: f64,
    /// Highest the person lifted their end, m.
    pub person_max_height_m: f64,
    /// Mean |inclination|, rad.
    pub mean_abs_inclination_rad: f64,
    /// RMS inclination, rad.
    pub rms_inclination_rad: f64,
    /// 95th percentile of |inclination|, rad.
    pub p95_abs_inclination_rad: f64,
    /// Largest |inclination|, rad.
    pub max_abs_inclination_rad: f64,
    /// Share of the iterations in the level state.
    pub level_fraction: f64,
    /// The stated inclination bound, rad.
    pub bound_rad: f64,
    /// Share of the steps with |inclination| within `bound_rad`.
    pub within_bound_fraction: f64,
    /// Levelling resets (the inclination exceeded the reset limit).
    pub resets: usize,
    /// Mean |height difference| of the two ends, m.
    pub mean_abs_height_difference_m: f64,
    /// RMS of the change of the hand step from one decision to the next,
    /// m: how jerky the robot's hand is (0 for a constant step).
    pub rms_hand_step_change_m: f64,
}

/// The lift experiment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiftReport {
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Iterations per experiment (the paper: 100).
    pub iterations: usize,
    /// The longer budget (0: not run).
    pub extended_iterations: usize,
    /// Inclination states.
    pub states: usize,
    /// Bin width, rad.
    pub inclination_bin_rad: f64,
    /// The actions' hand steps, m.
    pub hand_steps_m: Vec<f64>,
    /// The optimal action of each state (by construction).
    pub optimal_policy: Vec<usize>,
    /// The optimal hand step of each state, m.
    pub optimal_hand_steps_m: Vec<f64>,
    /// Algorithm 1.
    pub guided: ExplorationReport,
    /// Random exploration.
    pub random: ExplorationReport,
    /// Where the closed-loop table came from.
    pub closed_loop_table: String,
    /// That table's greedy policy is the optimal one.
    pub closed_loop_table_optimal: bool,
    /// The learned policy while the person lifts and lowers; the optimal
    /// policy; and a robot that holds still, for scale.
    pub closed_loop: Vec<ClosedLoopStats>,
    /// The same experiments with the other state input (beyond the paper:
    /// predicting the person, or the paper's measured state when the
    /// configuration predicts).
    pub variant: VariantReport,
    /// Beyond the paper: the tabular and the continuous learner's
    /// policies after each budget, in closed loop.
    pub closed_loop_curves: Vec<ClosedLoopCurve>,
}

/// Who learned a closed-loop curve's policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Learner {
    /// Tabular Q-learning with Algorithm 1 (the paper).
    TabularGuided,
    /// The continuous state and hand step, random exploration
    /// ([`super::continuous`]).
    ContinuousRandom,
}

/// The policy each learner has after each budget, in closed loop: per
/// seed, learned on that seed and run for `closed_loop_s` against that
/// seed's person (`seed + 0xC105ED`, as `apprentice demo lift`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosedLoopCurve {
    /// The learner.
    pub learner: Learner,
    /// Its state input.
    pub state_input: StateInput,
    /// The learning budgets, iterations.
    pub iterations: Vec<usize>,
    /// Per budget, the mean over the seeds of each run's mean |inclination|,
    /// rad.
    pub mean_abs_inclination_rad: Vec<f64>,
    /// Per budget, the mean over the seeds of each run's p95, rad.
    pub p95_abs_inclination_rad: Vec<f64>,
    /// Per budget, the largest |inclination| of any run, rad.
    pub max_abs_inclination_rad: Vec<f64>,
    /// Per budget, the mean over the seeds of the RMS hand-step change, m.
    pub rms_hand_step_change_m: Vec<f64>,
    /// Per budget, levelling resets over all runs.
    pub resets: Vec<usize>,
}

/// The closed-loop curves of the tabular and the continuous learner, each
/// with the measured and the predicted state (`tick` once per seed).
pub fn closed_loop_curves(
    cfg: &LiftConfig,
    seeds: &[u64],
    mut tick: impl FnMut(),
) -> Result<Vec<ClosedLoopCurve>, LiftError> {
    cfg.validate()?;
    let budgets = &cfg.experiment.curve_iterations;
    let longest = budgets.iter().copied().max().unwrap_or(0);
    let inputs = [StateInput::Measured, StateInput::Predicted];
    let learners = [Learner::TabularGuided, Learner::ContinuousRandom];
    // [learner][input][budget] -> per-seed stats.
    let mut stats: Vec<Vec<Vec<Vec<ClosedLoopStats>>>> =
        vec![vec![vec![Vec::with_capacity(seeds.len()); budgets.len()]; 2]; 2];
    for &seed in seeds {
        let person = seed.wrapping_add(0x00C1_05ED);
        for (ii, &input) in inputs.iter().enumerate() {
            let mut c = cfg.clone();
            c.learning.state_input = input;
            let l = &c.learning;
            let length_m = c.sim.table_length_m;
            let explored = super::continuous::explore(&c, longest, seed)?;
            for (bi, &n) in budgets.iter().enumerate() {
                let tab = learn(&c, Exploration::Guided, n, seed)?.q;
                stats[0][ii][bi].push(closed_loop(
                    &c,
                    "tabular",
                    person,
                    c.experiment.closed_loop_s,
                    |inc| policy_hand_step_m(&tab, inc, l),
                )?);
                let q = super::continuous::fit(&c, &explored[..n])?;
                stats[1][ii][bi].push(closed_loop(
                    &c,
                    "continuous",
                    person,
                    c.experiment.closed_loop_s,
                    |inc| Ok(q.hand_step_m(inc, length_m)),
                )?);
            }
        }
        tick();
    }
    let mean = |runs: &[ClosedLoopStats], f: fn(&ClosedLoopStats) -> f64| {
        runs.iter().map(f).sum::<f64>() / runs.len().max(1) as f64
    };
    let mut curves = Vec::new();
    for (li, &learner) in learners.iter().enumerate() {
        for (ii, &state_input) in inputs.iter().enumerate() {
            let per = &stats[li][ii];
            curves.push(ClosedLoopCurve {
                learner,
                state_input,
                iterations: budgets.clone(),
                mean_abs_inclination_rad: per
                    .iter()
                    .map(|r| mean(r, |s| s.mean_abs_inclination_rad))
                    .collect(),
                p95_abs_inclination_rad: per
                    .iter()
                    .map(|r| mean(r, |s| s.p95_abs_inclination_rad))
                    .collect(),
                max_abs_inclination_rad: per
                    .iter()
                    .map(|r| {
                        r.iter()
                            .map(|s| s.max_abs_inclination_rad)
                            .fold(0.0, f64::max)
                    })
                    .collect(),
                rms_hand_step_change_m: per
                    .iter()
                    .map(|r| mean(r, |s| s.rms_hand_step_change_m))
                    .collect(),
                resets: per
                    .iter()
                    .map(|r| r.iter().map(|s| s.resets).sum())
                    .collect(),
            });
        }
    }
    Ok(curves)
}

/// Fig. 8 for `cfg`'s state input, and its first seed's guided table and
/// the optimal policy in closed loop against the person `loop_seed`
/// (`labels`: the two controllers' names).
fn state_input_report(
    cfg: &LiftConfig,
    seeds: &[u64],
    total: usize,
    loop_seed: u64,
    labels: [&'static str; 2],
    tick: &mut impl FnMut(),
) -> Result<VariantReport, LiftError> {
    let (guided, random, guided_runs) = explorations(cfg, seeds, total, tick)?;
    let table = &guided_runs[0].q;
    Ok(VariantReport {
        state_input: cfg.learning.state_input,
        prediction_window_steps: cfg.learning.prediction_window_steps,
        closed_loop_table_optimal: table.states_matching(&optimal_policy(cfg))
            == cfg.learning.states,
        closed_loop: vec![
            closed_loop_of(cfg, labels[0], Some(table), loop_seed)?,
            closed_loop_of(cfg, labels[1], None, loop_seed)?,
        ],
        guided,
        random,
    })
}

/// Fig. 8 and the closed loop again with the other [`StateInput`], on the
/// same seeds and the same person.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariantReport {
    /// The state input of this variant.
    pub state_input: StateInput,
    /// Its velocity window, steps (used when predicting).
    pub prediction_window_steps: usize,
    /// Algorithm 1.
    pub guided: ExplorationReport,
    /// Random exploration.
    pub random: ExplorationReport,
    /// That table's greedy policy is the optimal one.
    pub closed_loop_table_optimal: bool,
    /// The learned policy (guided, first seed) and the optimal policy, in
    /// closed loop with the same person as the main report's.
    pub closed_loop: Vec<ClosedLoopStats>,
}

/// Both explorations on every seed; the guided runs are returned too.
fn explorations(
    cfg: &LiftConfig,
    seeds: &[u64],
    total: usize,
    tick: &mut impl FnMut(),
) -> Result<(ExplorationReport, ExplorationReport, Vec<LearningRun>), LiftError> {
    let mut guided_runs = Vec::with_capacity(seeds.len());
    let mut random_runs = Vec::with_capacity(seeds.len());
    for (exploration, runs) in [
        (Exploration::Guided, &mut guided_runs),
        (Exploration::Random, &mut random_runs),
    ] {
        for &seed in seeds {
            runs.push(learn(cfg, exploration, total, seed)?);
            tick();
        }
    }
    Ok((
        summarise(Exploration::Guided, &guided_runs, cfg, total),
        summarise(Exploration::Random, &random_runs, cfg, total),
        guided_runs,
    ))
}

/// The learned table (`None`: the optimal policy) in closed loop.
fn closed_loop_of(
    cfg: &LiftConfig,
    controller: &'static str,
    table: Option<&QTable>,
    seed: u64,
) -> Result<ClosedLoopStats, LiftError> {
    let l = &cfg.learning;
    let optimal = optimal_policy(cfg);
    closed_loop(
        cfg,
        controller,
        seed,
        cfg.experiment.closed_loop_s,
        |inc| match table {
            Some(q) => policy_hand_step_m(q, inc, l),
            None => Ok(l.hand_steps_m[optimal[state_of(inc, l)]]),
        },
    )
}

fn censored(levels: &[Option<usize>], budget: usize) -> (f64, f64) {
    let mut v: Vec<f64> = levels
        .iter()
        .map(|l| l.unwrap_or(budget + 1) as f64)
        .collect();
    let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
    (mean, crate::iedl::experiment::median(&mut v))
}

fn summarise(
    exploration: Exploration,
    runs: &[LearningRun],
    cfg: &LiftConfig,
    total: usize,
) -> ExplorationReport {
    let budget = cfg.experiment.iterations;
    let states = cfg.learning.states;
    let within: Vec<Option<usize>> = runs
        .iter()
        .map(|r| r.iterations_to_optimal.filter(|&i| i <= budget))
        .collect();
    let (mean_c, median_c) = censored(&within, budget);
    let reached: Vec<f64> = within.iter().flatten().map(|&i| i as f64).collect();
    let settled_at: Vec<Option<usize>> = runs
        .iter()
        .map(|r| {
            let o = &r.optimal_states[..budget];
            match o.iter().rposition(|&m| m != states) {
                None => Some(1),
                Some(last) if last + 1 < budget => Some(last + 2),
                Some(_) => None,
            }
        })
        .collect();
    let extended = cfg.experiment.extended_iterations > 0;
    let ext: Vec<Option<usize>> = if extended {
        runs.iter().map(|r| r.iterations_to_optimal).collect()
    } else {
        Vec::new()
    };
    let (ext_mean, ext_median) = if extended {
        censored(&ext, total)
    } else {
        (f64::NAN, f64::NAN)
    };
    let n = runs.len().max(1) as f64;
    let mut mean_optimal_states = vec![0.0; budget];
    for r in runs {
        for (m, &o) in mean_optimal_states.iter_mut().zip(&r.optimal_states) {
            *m += o as f64 / n;
        }
    }
    let reached_fraction = (1..=total)
        .map(|i| {
            runs.iter()
                .filter(|r| r.iterations_to_optimal.is_some_and(|f| f <= i))
                .count() as f64
                / n
        })
        .collect();
    let mean_resets = runs
        .iter()
        .map(|r| r.resets_within(budget) as f64)
        .sum::<f64>()
        / n;
    ExplorationReport {
        exploration,
        reached: reached.len(),
        mean_iterations_censored: mean_c,
        median_iterations_censored: median_c,
        mean_iterations_reached: if reached.is_empty() {
            f64::NAN
        } else {
            reached.iter().sum::<f64>() / reached.len() as f64
        },
        optimal_at_budget: runs
            .iter()
            .filter(|r| r.optimal_states.get(budget - 1) == Some(&states))
            .count(),
        settled_at,
        extended_reached: ext.iter().flatten().count(),
        extended_iterations_to_optimal: ext,
        extended_mean_iterations: ext_mean,
        extended_median_iterations: ext_median,
        mean_optimal_states,
        first_seed_optimal_states: runs
            .first()
            .map(|r| r.optimal_states[..budget].to_vec())
            .unwrap_or_default(),
        reached_fraction,
        mean_resets,
        iterations_to_optimal: within,
    }
}

/// Runs Fig. 8's experiment for both explorations on every seed (`tick`
/// after each run), then the learned policy in closed loop; then both again
/// with the other state input ([`VariantReport`]); then the closed-loop
/// curves ([`closed_loop_curves`]): `tick` is called `5 * seeds.len()`
/// times.
pub fn lift_report(
    cfg: &LiftConfig,
    seeds: &[u64],
    mut tick: impl FnMut(),
) -> Result<LiftReport, LiftError> {
    cfg.validate()?;
    if seeds.is_empty() {
        return Err(LiftError::Config {
            key: "seeds",
            value: "[]".into(),
            rule: "at least one seed",
        });
    }
    let total = cfg
        .experiment
        .iterations
        .max(cfg.experiment.extended_iterations);
    let loop_seed = seeds[0].wrapping_add(0x00C1_05ED);
    let l = &cfg.learning;
    let main = state_input_report(
        cfg,
        seeds,
        total,
        loop_seed,
        ["learned (guided, first seed)", "optimal policy"],
        &mut tick,
    )?;
    let still = closed_loop(
        cfg,
        "robot holds still",
        loop_seed,
        cfg.experiment.closed_loop_s,
        |_| Ok(0.0),
    )?;
    let mut other = cfg.clone();
    other.learning.state_input = match l.state_input {
        StateInput::Measured => StateInput::Predicted,
        StateInput::Predicted => StateInput::Measured,
    };
    let labels = match other.learning.state_input {
        StateInput::Predicted => [
            "learned, predicted state (guided, first seed)",
            "optimal policy, predicted state",
        ],
        StateInput::Measured => [
            "learned, measured state (guided, first seed)",
            "optimal policy, measured state",
        ],
    };
    let variant = state_input_report(&other, seeds, total, loop_seed, labels, &mut tick)?;
    let optimal = optimal_policy(cfg);
    let mut closed_loop = main.closed_loop;
    closed_loop.push(still);
    Ok(LiftReport {
        seeds: seeds.to_vec(),
        iterations: cfg.experiment.iterations,
        extended_iterations: cfg.experiment.extended_iterations,
        states: l.states,
        inclination_bin_rad: l.inclination_bin_rad,
        hand_steps_m: l.hand_steps_m.clone(),
        optimal_hand_steps_m: optimal.iter().map(|&a| l.hand_steps_m[a]).collect(),
        optimal_policy: optimal,
        guided: main.guided,
        random: main.random,
        closed_loop_table: format!(
            "guided exploration, seed {}, after {total} iterations",
            seeds[0]
        ),
        closed_loop_table_optimal: main.closed_loop_table_optimal,
        closed_loop,
        variant,
        closed_loop_curves: closed_loop_curves(cfg, seeds, tick)?,
    })
}

/// Collects the inclination statistics of a closed-loop run, one decision
/// step at a time (the simulated lift here, the daemon's measured flange in
/// `apprentice demo lift`).
#[derive(Debug, Clone)]
pub struct InclinationLog {
    table_length_m: f64,
    cycle_s: f64,
    bound_rad: f64,
    level: usize,
    learning: super::qlearn::QLearningConfig,
    abs_inc: Vec<f64>,
    sum_sq: f64,
    resets: usize,
    level_n: usize,
    within_n: usize,
    dz_sum: f64,
    person_max: f64,
    last_step_m: Option<f64>,
    step_change_sq: f64,
    step_changes: usize,
}

impl InclinationLog {
    /// An empty log for `cfg` (validated); `bound_rad` is the stated
    /// inclination bound the within-bound share is counted against.
    pub fn new(cfg: &LiftConfig, bound_rad: f64) -> Self {
        Self {
            table_length_m: cfg.sim.table_length_m,
            cycle_s: 2.0 * (cfg.sim.hold_s + cfg.sim.lift_duration_s),
            bound_rad,
            level: cfg.learning.states / 2,
            learning: cfg.learning.clone(),
            abs_inc: Vec::new(),
            sum_sq: 0.0,
            resets: 0,
            level_n: 0,
            within_n: 0,
            dz_sum: 0.0,
            person_max: 0.0,
            last_step_m: None,
            step_change_sq: 0.0,
            step_changes: 0,
        }
    }

    /// One decision step's outcome: the hand step taken (m), the
    /// inclination at its end (rad), whether it exceeded the reset
    /// inclination, the person's height (m).
    pub fn push(&mut self, hand_step_m: f64, inclination_rad: f64, reset: bool, person_z_m: f64) {
        if let Some(last) = self.last_step_m {
            self.step_change_sq += (hand_step_m - last).powi(2);
            self.step_changes += 1;
        }
        self.last_step_m = Some(hand_step_m);
        let a = inclination_rad.abs();
        self.abs_inc.push(a);
        self.sum_sq += inclination_rad * inclination_rad;
        self.resets += usize::from(reset);
        self.level_n += usize::from(state_of(inclination_rad, &self.learning) == self.level);
        self.within_n += usize::from(a <= self.bound_rad);
        self.dz_sum += self.table_length_m * a.tan();
        self.person_max = self.person_max.max(person_z_m);
    }

    /// Steps pushed.
    pub fn len(&self) -> usize {
        self.abs_inc.len()
    }

    /// No step pushed yet.
    pub fn is_empty(&self) -> bool {
        self.abs_inc.is_empty()
    }

    /// The statistics over the steps pushed (`duration_s` of the person's
    /// time they covered).
    pub fn stats(&self, controller: &'static str, duration_s: f64) -> ClosedLoopStats {
        let n = self.abs_inc.len();
        let nf = n.max(1) as f64;
        let mut sorted = self.abs_inc.clone();
        sorted.sort_by(f64::total_cmp);
        let p95 = if n == 0 {
            0.0
        } else {
            sorted[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1]
        };
        ClosedLoopStats {
            controller,
            duration_s,
            steps: n,
            person_cycles: duration_s / self.cycle_s,
            person_max_height_m: self.person_max,
            mean_abs_inclination_rad: sorted.iter().sum::<f64>() / nf,
            rms_inclination_rad: (self.sum_sq / nf).sqrt(),
            p95_abs_inclination_rad: p95,
            max_abs_inclination_rad: sorted.last().copied().unwrap_or(0.0),
            level_fraction: self.level_n as f64 / nf,
            bound_rad: self.bound_rad,
            within_bound_fraction: self.within_n as f64 / nf,
            resets: self.resets,
            mean_abs_height_difference_m: self.dz_sum / nf,
            rms_hand_step_change_m: (self.step_change_sq / self.step_changes.max(1) as f64).sqrt(),
        }
    }
}

/// Runs a controller (the state's inclination, measured or predicted as
/// `cfg.learning.state_input` says, rad -> hand step, m) on the simulated
/// lift for `duration_s` and collects the (measured) inclination
/// statistics.
pub fn closed_loop(
    cfg: &LiftConfig,
    controller: &'static str,
    seed: u64,
    duration_s: f64,
    mut hand_step_m: impl FnMut(f64) -> Result<f64, LiftError>,
) -> Result<ClosedLoopStats, LiftError> {
    cfg.validate()?;
    let mut sim = LiftSim::new(&cfg.sim, seed);
    let n = (duration_s / cfg.sim.step_s).ceil().max(1.0) as usize;
    let mut log = InclinationLog::new(cfg, cfg.experiment.inclination_bound_rad);
    let t0 = sim.t_s();
    for _ in 0..n {
        let inc = sim.state_inclination_rad(&cfg.learning);
        let a_m = hand_step_m(inc)?;
        let step = sim.step(a_m);
        log.push(a_m, step.inclination_rad, step.reset, sim.person_z_m());
    }
    Ok(log.stats(controller, sim.t_s() - t0))
}
