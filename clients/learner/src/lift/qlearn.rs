//! Guided Q-learning for keeping a shared table level (paper 003, III.B,
//! eq. 13-14 and Algorithm 1), on a simulated lift.
//!
//! # The simulated lift
//!
//! A table of length `table_length_m` is held by a person at one end
//! (height `Z1`) and the robot at the other (`Z2`). The person lifts and
//! lowers their end along a scripted, noisy profile: rest, a minimum-jerk
//! lift by about `lift_height_m` over about `lift_duration_s`, a hold, the
//! same way down, again and again; each cycle draws its height and
//! durations within the configured jitter, and every measurement of the
//! person's end carries tremor (`person_noise_m`). One learning iteration
//! is one control period `step_s`: the robot observes the table's
//! inclination, moves its hand by one of the action steps while the person
//! keeps moving, and is rewarded.
//!
//! - Inclination `theta = atan((Z1 - Z2) / table_length_m)`: positive when
//!   the person's end is higher.
//! - State (Fig. 4): `N` bins (odd, 5 by default) of width
//!   `inclination_bin_rad` centred on level: state `(N - 1) / 2` is
//!   `|theta| < bin / 2`, the outer two everything beyond; index 0 is the
//!   person's end lowest.
//! - Actions: the robot's hand moves up or down by `hand_steps_m` (5 by
//!   default: big and small steps down, stay, small and big steps up).
//! - Reward, eq. 13: `r = |Z2 - Z1|_t - |Z2 - Z1|_{t+1}`, m: positive
//!   when the table became more level over the iteration.
//! - When the inclination exceeds `reset_inclination_rad` the person stops
//!   and the table is levelled again (the robot's hand is put at the
//!   person's height): the transition is terminal (no bootstrap in eq. 14)
//!   and counted.
//!
//! # Predicting the person (beyond the paper)
//!
//! The paper's robot "only behaves as a follower" and names predicting the
//! person's motion as future work. With `state_input = predicted` the
//! state is binned from the inclination the table *will* have at the end of
//! the step if the robot stays: the person's end extrapolated one step at
//! its mean velocity over the last `prediction_window_steps`
//! ([`PersonPredictor`]). Everything else is unchanged (eq. 13 on the
//! measured heights, eq. 14, Algorithm 1, the optimal policy's
//! construction, which levels the state's representative inclination), so
//! the two inputs compare on the same experiments.
//!
//! # Learning
//!
//! Eq. 14, `Q(s,a) += alpha [r + gamma max_a' Q(s',a') - Q(s,a)]`, from a
//! zero table. Exploration ([`Exploration`]) is Algorithm 1's (the least
//! visited action of the current state, ties broken at random) or uniform
//! random. Both explore for the whole run; what is measured is whether the
//! greedy policy of the table being learned is the optimal one.
//!
//! # The optimal policy, and what "reached" means
//!
//! [`optimal_policy`] is built from the geometry, independently of any
//! learning: for each state the action whose step is nearest to the hand
//! motion that levels the table at the state's representative inclination
//! (its centre; for the two outer states, the middle of the range between
//! their inner edge and the reset inclination). With the defaults this is
//! "big step towards level, small step towards level, stay, ..." (the
//! diagonal). The tests check it against value iteration on a model of the
//! simulated lift estimated by Monte Carlo ([`estimate_model`],
//! [`value_iteration`]).
//!
//! The greedy policy *equals the optimal policy* when, in every state, the
//! optimal action's Q value is strictly larger than every other action's
//! (a tie, including an all-zero row of a state never visited, does not
//! count). "Iterations to the optimal policy" is the first iteration after
//! whose update that holds.
//!
//! Eq. 13's reward telescopes: the discounted return from `t` is
//! `|e_t| - (1 - gamma) sum_k gamma^(k-1) |e_(t+k)|`, so the difference
//! between policies shrinks with `(1 - gamma)`; a discount near 1 makes
//! every policy look alike (with the defaults, from about 0.9 value
//! iteration no longer finds the geometric policy). The default 0.2 keeps
//! them apart.
//!
//! Pure: no IPC, no OS.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The simulated lift's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiftSimConfig {
    /// Distance between the two held ends, m.
    pub table_length_m: f64,
    /// One learning iteration (control period), s.
    pub step_s: f64,
    /// Nominal height the person lifts their end by, m.
    pub lift_height_m: f64,
    /// Each cycle's height is drawn uniformly within +- this, m.
    pub lift_height_jitter_m: f64,
    /// Nominal duration of the lift (and of the lowering), s.
    pub lift_duration_s: f64,
    /// Each lift's and lowering's duration within +- this, s.
    pub lift_duration_jitter_s: f64,
    /// The person holds the table still this long at the top and at the
    /// bottom, s.
    pub hold_s: f64,
    /// Tremor of the person's end (std of each measurement), m.
    pub person_noise_m: f64,
    /// Beyond this inclination the table is levelled again (terminal), rad.
    pub reset_inclination_rad: f64,
}

impl Default for LiftSimConfig {
    fn default() -> Self {
        Self {
            table_length_m: 0.8,
            step_s: 0.1,
            lift_height_m: 0.2,
            lift_height_jitter_m: 0.03,
            lift_duration_s: 8.0,
            lift_duration_jitter_s: 1.6,
            hold_s: 1.0,
            person_noise_m: 0.001,
            // 4 cm of height difference over the 0.8 m table.
            reset_inclination_rad: (0.04f64 / 0.8).atan(),
        }
    }
}

/// The learner's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QLearningConfig {
    /// Inclination states N (odd, at least 3).
    pub states: usize,
    /// Width of each inclination bin, rad (below pi/2).
    pub inclination_bin_rad: f64,
    /// The actions: the robot's hand moves up (positive) or down by these,
    /// m; distinct, each within +-1 m, one of them 0 (stay).
    pub hand_steps_m: Vec<f64>,
    /// Eq. 14's alpha, in (0, 1].
    pub learning_rate: f64,
    /// Eq. 14's gamma, in [0, 1).
    pub discount: f64,
    /// What the state's inclination is computed from: the measured table
    /// (the paper) or the table one step ahead with the person's motion
    /// predicted (beyond the paper, its future work).
    pub state_input: StateInput,
    /// The predicted person's velocity is their mean motion over this many
    /// past steps (1 to [`PersonPredictor::MAX_WINDOW_STEPS`]).
    pub prediction_window_steps: usize,
}

/// What the learner's state (Fig. 4) is computed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StateInput {
    /// The table's inclination as measured now (paper 003).
    #[default]
    Measured,
    /// The inclination the table will have at the end of the step if the
    /// robot stays, with the person's end extrapolated at its recent
    /// velocity ([`PersonPredictor`]).
    Predicted,
}

impl Default for QLearningConfig {
    fn default() -> Self {
        Self {
            states: 5,
            // A bin is 1 cm of height difference over the 0.8 m table.
            inclination_bin_rad: (0.01f64 / 0.8).atan(),
            hand_steps_m: vec![-0.025, -0.01, 0.0, 0.01, 0.025],
            learning_rate: 0.5,
            discount: 0.2,
            state_input: StateInput::Measured,
            // 0.4 s. A 1-step velocity follows the tremor; from 3 to 8
            // steps the mean and p95 are alike, and from 4 on every window
            // measured keeps the worst step over 20 people within the
            // stated bound (3 does not; docs/RESULTS.md, "Beyond the
            // paper").
            prediction_window_steps: 4,
        }
    }
}

/// The lift experiment's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct LiftConfig {
    /// The simulated lift.
    pub sim: LiftSimConfig,
    /// The learner.
    pub learning: QLearningConfig,
    /// The experiments.
    pub experiment: ExperimentConfig,
}

/// How the experiments of Fig. 8 run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Iterations per experiment (the paper: 100).
    pub iterations: usize,
    /// A second, longer run per seed to measure how long each exploration
    /// needs when it is not cut at `iterations` (0: not run).
    pub extended_iterations: usize,
    /// Length of the closed-loop run of the learned policy, s.
    pub closed_loop_s: f64,
    /// The stated bound the closed-loop runs are judged against: the share
    /// of steps with |inclination| within it is reported, rad.
    pub inclination_bound_rad: f64,
    /// The learning budgets of the closed-loop comparison of the learners
    /// (tabular and continuous, measured and predicted state), iterations,
    /// ascending.
    pub curve_iterations: Vec<usize>,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            iterations: 100,
            extended_iterations: 2000,
            closed_loop_s: 120.0,
            // 1.5 bins: 1.5 cm of height difference over the 0.8 m table,
            // the inner edge of the outer states.
            inclination_bound_rad: (0.015f64 / 0.8).atan(),
            curve_iterations: vec![10, 20, 40, 100, 400],
        }
    }
}

/// The most inclination states accepted (the Q table is states x actions).
pub const MAX_STATES: usize = 1001;
/// The most actions accepted.
pub const MAX_ACTIONS: usize = 64;
/// The most iterations of one run accepted (each is a simulated step; a
/// million take seconds, 1e12 would allocate terabytes).
pub const MAX_ITERATIONS: usize = 1_000_000;

/// A setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiftError {
    /// A setting is out of range: the key, its value and the rule.
    #[error("lift config: {key} = {value}: {rule}")]
    Config {
        /// Dotted key, e.g. `learning.discount`.
        key: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        rule: &'static str,
    },
    /// A Q table does not match the configuration.
    #[error("Q table is {got_states} x {got_actions}, the configuration has {states} x {actions}")]
    TableShape {
        /// The table's states.
        got_states: usize,
        /// The table's actions.
        got_actions: usize,
        /// Configured states.
        states: usize,
        /// Configured actions.
        actions: usize,
    },
}

fn check(
    ok: bool,
    key: &'static str,
    value: impl ToString,
    rule: &'static str,
) -> Result<(), LiftError> {
    if ok {
        Ok(())
    } else {
        Err(LiftError::Config {
            key,
            value: value.to_string(),
            rule,
        })
    }
}

impl LiftConfig {
    /// Checks every value.
    pub fn validate(&self) -> Result<(), LiftError> {
        let s = &self.sim;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        check(
            pos(s.table_length_m) && s.table_length_m <= 10.0,
            "sim.table_length_m",
            s.table_length_m,
            "in (0, 10] m",
        )?;
        check(
            s.step_s.is_finite() && (1e-3..=10.0).contains(&s.step_s),
            "sim.step_s",
            s.step_s,
            "in [0.001, 10] s",
        )?;
        check(
            nonneg(s.lift_height_m) && s.lift_height_m <= 2.0,
            "sim.lift_height_m",
            s.lift_height_m,
            "in [0, 2] m",
        )?;
        check(
            nonneg(s.lift_height_jitter_m) && s.lift_height_jitter_m <= s.lift_height_m,
            "sim.lift_height_jitter_m",
            s.lift_height_jitter_m,
            "finite, >= 0 and at most lift_height_m",
        )?;
        check(
            pos(s.lift_duration_s) && s.lift_duration_s <= 600.0,
            "sim.lift_duration_s",
            s.lift_duration_s,
            "in (0, 600] s",
        )?;
        check(
            nonneg(s.lift_duration_jitter_s) && s.lift_duration_jitter_s < s.lift_duration_s,
            "sim.lift_duration_jitter_s",
            s.lift_duration_jitter_s,
            "finite, >= 0 and less than lift_duration_s",
        )?;
        check(
            nonneg(s.hold_s) && s.hold_s <= 600.0,
            "sim.hold_s",
            s.hold_s,
            "in [0, 600] s",
        )?;
        check(
            nonneg(s.person_noise_m) && s.person_noise_m <= 1.0,
            "sim.person_noise_m",
            s.person_noise_m,
            "in [0, 1] m",
        )?;
        check(
            pos(s.reset_inclination_rad) && s.reset_inclination_rad < std::f64::consts::FRAC_PI_2,
            "sim.reset_inclination_rad",
            s.reset_inclination_rad,
            "in (0, pi/2)",
        )?;
        let l = &self.learning;
        check(
            l.states >= 3 && l.states % 2 == 1 && l.states <= MAX_STATES,
            "learning.states",
            l.states,
            "odd, 3 to 1001 (a level state in the middle)",
        )?;
        check(
            pos(l.inclination_bin_rad) && l.inclination_bin_rad < std::f64::consts::FRAC_PI_2,
            "learning.inclination_bin_rad",
            l.inclination_bin_rad,
            "in (0, pi/2)",
        )?;
        let outer_edge = (l.states as f64 / 2.0 - 1.0) * l.inclination_bin_rad;
        check(
            s.reset_inclination_rad > outer_edge,
            "sim.reset_inclination_rad",
            s.reset_inclination_rad,
            "beyond the outer states' inner edge ((states/2 - 1) inclination_bin_rad)",
        )?;
        let steps = format!("{:?}", l.hand_steps_m);
        check(
            (2..=MAX_ACTIONS).contains(&l.hand_steps_m.len()),
            "learning.hand_steps_m",
            &steps,
            "2 to 64 actions",
        )?;
        check(
            l.hand_steps_m
                .iter()
                .all(|v| v.is_finite() && v.abs() <= 1.0),
            "learning.hand_steps_m",
            &steps,
            "finite, each within +-1 m",
        )?;
        check(
            l.hand_steps_m.contains(&0.0),
            "learning.hand_steps_m",
            &steps,
            "one action must be 0 (stay)",
        )?;
        let mut sorted = l.hand_steps_m.clone();
        sorted.sort_by(f64::total_cmp);
        check(
            sorted.windows(2).all(|w| w[0] < w[1]),
            "learning.hand_steps_m",
            &steps,
            "distinct",
        )?;
        check(
            l.learning_rate > 0.0 && l.learning_rate <= 1.0,
            "learning.learning_rate",
            l.learning_rate,
            "in (0, 1]",
        )?;
        check(
            l.discount >= 0.0 && l.discount < 1.0,
            "learning.discount",
            l.discount,
            "in [0, 1)",
        )?;
        check(
            (1..=PersonPredictor::MAX_WINDOW_STEPS).contains(&l.prediction_window_steps),
            "learning.prediction_window_steps",
            l.prediction_window_steps,
            "1 to 32",
        )?;
        let e = &self.experiment;
        check(
            (1..=MAX_ITERATIONS).contains(&e.iterations),
            "experiment.iterations",
            e.iterations,
            "1 to 1000000",
        )?;
        check(
            e.extended_iterations == 0
                || (e.iterations..=MAX_ITERATIONS).contains(&e.extended_iterations),
            "experiment.extended_iterations",
            e.extended_iterations,
            "0, or iterations to 1000000",
        )?;
        check(
            pos(e.closed_loop_s) && e.closed_loop_s / s.step_s <= MAX_ITERATIONS as f64,
            "experiment.closed_loop_s",
            e.closed_loop_s,
            "finite, > 0 and at most 1000000 steps of sim.step_s",
        )?;
        let curve = format!("{:?}", e.curve_iterations);
        check(
            !e.curve_iterations.is_empty()
                && e.curve_iterations.windows(2).all(|w| w[0] < w[1])
                && e.curve_iterations.iter().all(|n| (1..=100_000).contains(n)),
            "experiment.curve_iterations",
            &curve,
            "ascending, each 1 to 100000",
        )?;
        check(
            pos(e.inclination_bound_rad),
            "experiment.inclination_bound_rad",
            e.inclination_bound_rad,
            "finite and > 0",
        )?;
        Ok(())
    }
}

/// The state of an inclination (Fig. 4): `round(theta / bin)` shifted so
/// the level state is `(N - 1) / 2`, clamped to the outer states.
pub fn state_of(inclination_rad: f64, cfg: &QLearningConfig) -> usize {
    let c = (cfg.states / 2) as i64;
    let k = (inclination_rad / cfg.inclination_bin_rad).round();
    let k = if k.is_finite() { k as i64 } else { 0 };
    (k.clamp(-c, c) + c) as usize
}

/// The optimal policy by construction (see the module docs): per state, the
/// action index whose step best levels the table at the state's
/// representative inclination.
pub fn optimal_policy(cfg: &LiftConfig) -> Vec<usize> {
    let l = &cfg.learning;
    let c = (l.states / 2) as f64;
    (0..l.states)
        .map(|s| {
            let k = s as f64 - c;
            let theta = if k.abs() == c {
                k.signum()
                    * 0.5
                    * ((c - 0.5) * l.inclination_bin_rad + cfg.sim.reset_inclination_rad)
            } else {
                k * l.inclination_bin_rad
            };
            // Z1 - Z2 = L tan(theta): the robot's end must rise by that.
            let levelling_m = cfg.sim.table_length_m * theta.tan();
            nearest(&l.hand_steps_m, levelling_m)
        })
        .collect()
}

fn nearest(steps: &[f64], target: f64) -> usize {
    let mut best = 0;
    for (i, v) in steps.iter().enumerate() {
        if (v - target).abs() < (steps[best] - target).abs() {
            best = i;
        }
    }
    best
}

/// One cycle of the person's scripted profile.
#[derive(Debug, Clone, Copy)]
struct Cycle {
    start_s: f64,
    height_m: f64,
    lift_s: f64,
    lower_s: f64,
    hold_s: f64,
}

impl Cycle {
    fn draw(cfg: &LiftSimConfig, start_s: f64, rng: &mut ChaCha8Rng) -> Self {
        let j = |rng: &mut ChaCha8Rng, w: f64| {
            if w > 0.0 {
                rng.random_range(-w..=w)
            } else {
                0.0
            }
        };
        Self {
            start_s,
            height_m: cfg.lift_height_m + j(rng, cfg.lift_height_jitter_m),
            lift_s: cfg.lift_duration_s + j(rng, cfg.lift_duration_jitter_s),
            lower_s: cfg.lift_duration_s + j(rng, cfg.lift_duration_jitter_s),
            hold_s: cfg.hold_s,
        }
    }

    fn duration_s(&self) -> f64 {
        2.0 * self.hold_s + self.lift_s + self.lower_s
    }

    /// The person's end above its rest height at `t_s`, m.
    fn height_at(&self, t_s: f64) -> f64 {
        let mj = |u: f64| {
            let u = u.clamp(0.0, 1.0);
            u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
        };
        let mut t = t_s - self.start_s;
        if t < self.hold_s {
            return 0.0;
        }
        t -= self.hold_s;
        if t < self.lift_s {
            return self.height_m * mj(t / self.lift_s);
        }
        t -= self.lift_s;
        if t < self.hold_s {
            return self.height_m;
        }
        t -= self.hold_s;
        self.height_m * (1.0 - mj(t / self.lower_s))
    }
}

/// The simulated person: their end of the table along the scripted, noisy
/// profile of the module docs (rest, minimum-jerk lift, hold, lowering,
/// each cycle drawn within the jitter), measured with tremor.
///
/// [`LiftSim`] uses it for learning; `apprentice demo lift` runs it against
/// the real daemon, so both see the same person for the same seed.
#[derive(Debug, Clone)]
pub struct ScriptedPerson {
    cfg: LiftSimConfig,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
    cycle: Cycle,
    t_s: f64,
    /// The person's end above its rest height, measured (with tremor), m.
    z_m: f64,
}

impl ScriptedPerson {
    /// A person at a random phase of their first cycle; `cfg` must have
    /// been validated.
    pub fn new(cfg: &LiftSimConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let first = Cycle::draw(cfg, 0.0, &mut rng);
        let t_s = rng.random_range(0.0..first.duration_s());
        let noise = (cfg.person_noise_m > 0.0)
            .then(|| Normal::new(0.0, cfg.person_noise_m).ok())
            .flatten();
        let mut p = Self {
            cfg: cfg.clone(),
            rng,
            noise,
            cycle: first,
            t_s,
            z_m: 0.0,
        };
        p.z_m = p.measure();
        p
    }

    fn measure(&mut self) -> f64 {
        while self.t_s >= self.cycle.start_s + self.cycle.duration_s() {
            let start = self.cycle.start_s + self.cycle.duration_s();
            self.cycle = Cycle::draw(&self.cfg, start, &mut self.rng);
        }
        let tremor = match &self.noise {
            Some(n) => n.sample(&mut self.rng),
            None => 0.0,
        };
        self.cycle.height_at(self.t_s) + tremor
    }

    /// Moves on by `dt_s` along the profile and measures again; returns
    /// the new height, m.
    pub fn advance(&mut self, dt_s: f64) -> f64 {
        self.t_s += dt_s;
        self.z_m = self.measure();
        self.z_m
    }

    /// `Z1`: the person's end above its rest height, as last measured, m.
    pub fn z_m(&self) -> f64 {
        self.z_m
    }

    /// The person's time along the profile, s.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }
}

/// Predicts the person's end one step ahead from its recent measurements:
/// the last height plus the mean motion per step over a window (constant
/// velocity). The window averages the tremor: the velocity of a window of
/// `w` steps carries `sqrt(2) person_noise_m / w` of it.
#[derive(Debug, Clone, PartialEq)]
pub struct PersonPredictor {
    /// The last heights, oldest first, at most `MAX_WINDOW_STEPS + 1`, m.
    heights_m: VecDeque<f64>,
}

impl PersonPredictor {
    /// The longest velocity window, steps.
    pub const MAX_WINDOW_STEPS: usize = 32;

    /// A predictor that has seen one height (so predicts no motion yet).
    pub fn new(z_m: f64) -> Self {
        let mut heights_m = VecDeque::with_capacity(Self::MAX_WINDOW_STEPS + 1);
        heights_m.push_back(z_m);
        Self { heights_m }
    }

    /// The next measured height, m.
    pub fn push(&mut self, z_m: f64) {
        if self.heights_m.len() > Self::MAX_WINDOW_STEPS {
            self.heights_m.pop_front();
        }
        self.heights_m.push_back(z_m);
    }

    /// The last height, m.
    pub fn last_m(&self) -> f64 {
        self.heights_m[self.heights_m.len() - 1]
    }

    /// The height one step after the last, m, with the velocity over the
    /// last `window_steps` steps (fewer while fewer were seen; clamped to
    /// 1..=[`Self::MAX_WINDOW_STEPS`]).
    pub fn next_m(&self, window_steps: usize) -> f64 {
        let n = self.heights_m.len();
        let last = self.last_m();
        let w = window_steps.clamp(1, Self::MAX_WINDOW_STEPS).min(n - 1);
        if w == 0 {
            return last;
        }
        last + (last - self.heights_m[n - 1 - w]) / w as f64
    }
}

/// What one iteration of the simulated lift did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LiftStep {
    /// Eq. 13, m.
    pub reward_m: f64,
    /// The inclination at the end of the iteration (before any levelling), rad.
    pub inclination_rad: f64,
    /// It exceeded the reset inclination: the table was levelled again.
    pub reset: bool,
}

/// The simulated lift: the [`ScriptedPerson`] at one end, the robot's hand
/// (moved exactly by the action's step) at the other.
#[derive(Debug, Clone)]
pub struct LiftSim {
    cfg: LiftSimConfig,
    person: ScriptedPerson,
    predictor: PersonPredictor,
    /// The robot's end, m.
    robot_z_m: f64,
}

impl LiftSim {
    /// A lift at a random phase of the person's first cycle, the table
    /// level; `cfg` must have been validated.
    pub fn new(cfg: &LiftSimConfig, seed: u64) -> Self {
        let person = ScriptedPerson::new(cfg, seed);
        Self {
            cfg: cfg.clone(),
            robot_z_m: person.z_m(),
            predictor: PersonPredictor::new(person.z_m()),
            person,
        }
    }

    /// `Z1`, the person's end, m.
    pub fn person_z_m(&self) -> f64 {
        self.person.z_m()
    }

    /// `Z2`, the robot's end, m.
    pub fn robot_z_m(&self) -> f64 {
        self.robot_z_m
    }

    /// Simulated time, s.
    pub fn t_s(&self) -> f64 {
        self.person.t_s()
    }

    /// The table's inclination now, rad (positive: the person's end higher).
    pub fn inclination_rad(&self) -> f64 {
        inclination_rad(self.person.z_m(), self.robot_z_m, self.cfg.table_length_m)
    }

    /// The inclination the learner's state is computed from
    /// ([`QLearningConfig::state_input`]), rad.
    pub fn state_inclination_rad(&self, l: &QLearningConfig) -> f64 {
        state_inclination_rad(l, &self.predictor, self.robot_z_m, self.cfg.table_length_m)
    }

    /// One iteration: the robot's hand moves by `hand_step_m` while the
    /// person moves on for `step_s`.
    pub fn step(&mut self, hand_step_m: f64) -> LiftStep {
        let before = (self.robot_z_m - self.person.z_m()).abs();
        let person_z_m = self.person.advance(self.cfg.step_s);
        self.predictor.push(person_z_m);
        self.robot_z_m += hand_step_m;
        let after = (self.robot_z_m - person_z_m).abs();
        let inclination_rad = self.inclination_rad();
        let reset = inclination_rad.abs() > self.cfg.reset_inclination_rad;
        if reset {
            self.robot_z_m = person_z_m;
        }
        LiftStep {
            reward_m: before - after, // eq. 13
            inclination_rad,
            reset,
        }
    }
}

/// The table's inclination from its two ends' heights, rad:
/// `atan((Z1 - Z2) / L)`, positive when the person's end (`Z1`) is higher.
pub fn inclination_rad(person_z_m: f64, robot_z_m: f64, table_length_m: f64) -> f64 {
    ((person_z_m - robot_z_m) / table_length_m).atan()
}

/// The inclination the learner's state is computed from, rad: the table as
/// measured (the person's last height) or, with
/// [`StateInput::Predicted`], with the person's end one step ahead.
pub fn state_inclination_rad(
    l: &QLearningConfig,
    person: &PersonPredictor,
    robot_z_m: f64,
    table_length_m: f64,
) -> f64 {
    let person_z_m = match l.state_input {
        StateInput::Measured => person.last_m(),
        StateInput::Predicted => person.next_m(l.prediction_window_steps),
    };
    inclination_rad(person_z_m, robot_z_m, table_length_m)
}

/// How exploring actions are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exploration {
    /// Algorithm 1: the least visited action of the current state (ties at
    /// random).
    Guided,
    /// Uniformly random actions.
    Random,
}

/// The tabular action values and visit counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QTable {
    /// States.
    pub states: usize,
    /// Actions.
    pub actions: usize,
    /// `Q(s, a)` at `s * actions + a`, m.
    pub q_m: Vec<f64>,
    /// `Visit(s, a)`, same layout.
    pub visits: Vec<u32>,
}

impl QTable {
    /// All zero (Algorithm 1, lines 1-2).
    pub fn new(states: usize, actions: usize) -> Self {
        Self {
            states,
            actions,
            q_m: vec![0.0; states * actions],
            visits: vec![0; states * actions],
        }
    }

    /// `Q(s, a)`.
    pub fn q(&self, s: usize, a: usize) -> f64 {
        self.q_m[s * self.actions + a]
    }

    /// `Q(s, .)`.
    pub fn row(&self, s: usize) -> &[f64] {
        &self.q_m[s * self.actions..(s + 1) * self.actions]
    }

    /// The strictly best action of `s` (`None` on a tie for the best).
    pub fn greedy(&self, s: usize) -> Option<usize> {
        let row = self.row(s);
        let (mut best, mut tie) = (0, false);
        for a in 1..row.len() {
            if row[a] > row[best] {
                best = a;
                tie = false;
            } else if row[a] == row[best] {
                tie = true;
            }
        }
        (!tie).then_some(best)
    }

    /// Eq. 14 for one transition; `next` is `None` for a terminal one.
    pub fn update(
        &mut self,
        s: usize,
        a: usize,
        reward_m: f64,
        next: Option<usize>,
        alpha: f64,
        gamma: f64,
    ) {
        let future = next.map_or(0.0, |n| {
            self.row(n)
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
        });
        let i = s * self.actions + a;
        self.q_m[i] += alpha * (reward_m + gamma * future - self.q_m[i]);
    }

    /// States whose strict greedy action is the policy's.
    pub fn states_matching(&self, policy: &[usize]) -> usize {
        policy
            .iter()
            .enumerate()
            .filter(|&(s, &a)| self.greedy(s) == Some(a))
            .count()
    }
}

/// The learned policy as a controller: the hand step for the current
/// inclination (the greedy action; on a tie the smallest step among the
/// tied, so an unlearned state does not move the hand).
pub fn policy_hand_step_m(
    q: &QTable,
    inclination_rad: f64,
    cfg: &QLearningConfig,
) -> Result<f64, LiftError> {
    if q.states != cfg.states || q.actions != cfg.hand_steps_m.len() {
        return Err(LiftError::TableShape {
            got_states: q.states,
            got_actions: q.actions,
            states: cfg.states,
            actions: cfg.hand_steps_m.len(),
        });
    }
    let s = state_of(inclination_rad, cfg);
    let row = q.row(s);
    let best = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let step = cfg
        .hand_steps_m
        .iter()
        .zip(row)
        .filter(|(_, v)| **v == best)
        .map(|(h, _)| *h)
        .min_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(0.0);
    Ok(step)
}

/// One learning run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearningRun {
    /// Exploration used.
    pub exploration: Exploration,
    /// The first iteration (1-based) after which the greedy policy was the
    /// optimal one (`None`: never).
    pub iterations_to_optimal: Option<usize>,
    /// The first iteration from which it stayed optimal to the end (`None`:
    /// not optimal at the end).
    pub settled_at: Option<usize>,
    /// States whose greedy action was optimal after each iteration.
    pub optimal_states: Vec<usize>,
    /// The first iteration after which every action of every state had
    /// been tried at least once (`None`: never).
    pub all_visited_at: Option<usize>,
    /// Levelling resets.
    pub resets: usize,
    /// The iterations (1-based) that ended in a levelling reset.
    pub reset_iterations: Vec<usize>,
    /// The final table.
    pub q: QTable,
}

impl LearningRun {
    /// Levelling resets in the first `iterations` iterations.
    pub fn resets_within(&self, iterations: usize) -> usize {
        self.reset_iterations
            .iter()
            .filter(|&&i| i <= iterations)
            .count()
    }
}

/// Runs Algorithm 1 (or random exploration) for `iterations` on a lift
/// seeded with `seed`; `cfg` is validated first.
pub fn learn(
    cfg: &LiftConfig,
    exploration: Exploration,
    iterations: usize,
    seed: u64,
) -> Result<LearningRun, LiftError> {
    cfg.validate()?;
    let l = &cfg.learning;
    let optimal = optimal_policy(cfg);
    let actions = l.hand_steps_m.len();
    let mut sim = LiftSim::new(&cfg.sim, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0A11_6E0D);
    let mut q = QTable::new(l.states, actions);
    let mut optimal_states = Vec::with_capacity(iterations);
    let (mut first, mut resets, mut reset_iterations) = (None, 0, Vec::new());
    let mut all_visited_at = None;
    let mut ties = Vec::with_capacity(actions);
    for i in 1..=iterations {
        let s = state_of(sim.state_inclination_rad(l), l); // line 5
        let a = match exploration {
            // Line 6: argmin over Visit(s, .), ties at random.
            Exploration::Guided => {
                let row = &q.visits[s * actions..(s + 1) * actions];
                let least = row.iter().copied().min().unwrap_or(0);
                ties.clear();
                ties.extend((0..actions).filter(|&a| row[a] == least));
                ties[rng.random_range(0..ties.len())]
            }
            Exploration::Random => rng.random_range(0..actions),
        };
        let step = sim.step(l.hand_steps_m[a]); // line 7
        q.visits[s * actions + a] += 1; // line 8
        let next = (!step.reset).then(|| state_of(sim.state_inclination_rad(l), l));
        q.update(s, a, step.reward_m, next, l.learning_rate, l.discount); // lines 9-10
        if step.reset {
            resets += 1;
            reset_iterations.push(i);
        }
        let matching = q.states_matching(&optimal);
        if matching == l.states && first.is_none() {
            first = Some(i);
        }
        if all_visited_at.is_none() && q.visits.iter().all(|&v| v > 0) {
            all_visited_at = Some(i);
        }
        optimal_states.push(matching);
    }
    let settled_at = optimal_states
        .iter()
        .rposition(|&m| m != l.states)
        .map_or(Some(1), |last_bad| {
            (last_bad + 1 < iterations).then_some(last_bad + 2)
        });
    Ok(LearningRun {
        exploration,
        iterations_to_optimal: first,
        settled_at,
        optimal_states,
        all_visited_at,
        resets,
        reset_iterations,
        q,
    })
}

/// A model of the binned lift estimated from simulated transitions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiftModel {
    /// States.
    pub states: usize,
    /// Actions.
    pub actions: usize,
    /// Mean reward of `(s, a)`, m, at `s * actions + a`.
    pub reward_m: Vec<f64>,
    /// `P(s' | s, a)` at `(s * actions + a) * states + s'` (terminal
    /// transitions excluded, so rows sum to `1 - terminal`).
    pub transition: Vec<f64>,
    /// Probability that `(s, a)` ends in a levelling reset.
    pub terminal: Vec<f64>,
    /// Samples of each `(s, a)`.
    pub samples: Vec<usize>,
}

/// Estimates the binned lift's model from `samples` iterations under
/// uniformly random actions (the behaviour the states are visited under
/// does shape the within-bin distribution: the binned lift is not exactly
/// Markov).
pub fn estimate_model(cfg: &LiftConfig, samples: usize, seed: u64) -> Result<LiftModel, LiftError> {
    cfg.validate()?;
    let l = &cfg.learning;
    let (ns, na) = (l.states, l.hand_steps_m.len());
    let mut sim = LiftSim::new(&cfg.sim, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x30DE1);
    let mut reward = vec![0.0; ns * na];
    let mut trans = vec![0.0; ns * na * ns];
    let mut terminal = vec![0.0; ns * na];
    let mut count = vec![0usize; ns * na];
    for _ in 0..samples {
        let s = state_of(sim.state_inclination_rad(l), l);
        let a = rng.random_range(0..na);
        let st = sim.step(l.hand_steps_m[a]);
        let i = s * na + a;
        count[i] += 1;
        reward[i] += st.reward_m;
        if st.reset {
            terminal[i] += 1.0;
        } else {
            trans[i * ns + state_of(sim.state_inclination_rad(l), l)] += 1.0;
        }
    }
    for i in 0..ns * na {
        let n = count[i].max(1) as f64;
        reward[i] /= n;
        terminal[i] /= n;
        for p in &mut trans[i * ns..(i + 1) * ns] {
            *p /= n;
        }
    }
    Ok(LiftModel {
        states: ns,
        actions: na,
        reward_m: reward,
        transition: trans,
        terminal,
        samples: count,
    })
}

/// Value iteration on a model: `Q*(s,a) = R(s,a) + gamma sum_s' P(s'|s,a)
/// max_a' Q*(s',a')` to a change below `tol`; returns `Q*`.
pub fn value_iteration(model: &LiftModel, gamma: f64, tol: f64, max_iter: usize) -> QTable {
    let (ns, na) = (model.states, model.actions);
    let mut q = QTable::new(ns, na);
    for _ in 0..max_iter {
        let v: Vec<f64> = (0..ns)
            .map(|s| q.row(s).iter().copied().fold(f64::NEG_INFINITY, f64::max))
            .collect();
        let mut change = 0.0f64;
        for i in 0..ns * na {
            let future: f64 = (0..ns).map(|n| model.transition[i * ns + n] * v[n]).sum();
            let new = model.reward_m[i] + gamma * future;
            change = change.max((new - q.q_m[i]).abs());
            q.q_m[i] = new;
        }
        if change < tol {
            break;
        }
    }
    q
}
