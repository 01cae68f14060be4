//! Experiments of paper 000, headless: the simulated teacher, and the
//! fixed-object experiment (their Fig. 5 and 6): one demonstration, then
//! self-improvement of the two offset parameters, against random search.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::Serialize;

use super::decide::{DecideConfig, best_known_action, improve};
use super::gp::{ArdKernel, GpError};
use super::grasp::{GraspScene, Trial};
use super::imitation::{Demonstrated, ImitationError, ImitationOptions, imitate};
use super::mixture::RewardModel;
use super::primitive::{Generation, Primitive};

/// Why an experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// Imitating a demonstration failed.
    #[error("imitation: {0}")]
    Imitation(#[from] ImitationError),
    /// The reward model refused an example.
    #[error("reward model: {0}")]
    Model(#[from] GpError),
    /// No successful trial to improve from.
    #[error("nothing to improve: the demonstration was not a grasp ({0:?})")]
    NoSuccess(Trial),
    /// The world the trials run in failed (the bus, a peer that stopped).
    #[error("{0}")]
    World(String),
}

/// Where trials run: in-process ([`Headless`]) or through the real
/// processes (`apprentice_learner::bus::grasp_world::BusWorld`). The experiments
/// are the same code over either.
pub trait GraspWorld {
    /// A demonstration of grasping an object at `object_m` (the teacher's
    /// own object stands at a similar place), or `None` if the teacher
    /// declined. `seed` makes a simulated teacher's noise repeatable;
    /// `ask` says why the robot asks (for the log and a person).
    fn demonstrate(
        &mut self,
        object_m: [f64; 2],
        seed: u64,
        ask: &DemoAsk,
    ) -> Result<Option<Demonstrated>, ExperimentError>;

    /// Executes `prim` in `scene` and returns the scene's verdict.
    fn execute(
        &mut self,
        scene: &GraspScene,
        prim: &Primitive,
        g: &Generation,
    ) -> Result<Trial, ExperimentError>;
}

/// Why a demonstration is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoAsk {
    /// The trial that asks (0-based).
    pub trial: usize,
    /// The expected degraded value of the best known action (NaN: no
    /// successful trial yet).
    pub degraded_value: f64,
}

/// The headless world: the simulated teacher and the scene's reward on the
/// generated poses, in this process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Headless {
    /// The teacher.
    pub teacher: GraspTeacher,
}

impl GraspWorld for Headless {
    fn demonstrate(
        &mut self,
        object_m: [f64; 2],
        seed: u64,
        _ask: &DemoAsk,
    ) -> Result<Option<Demonstrated>, ExperimentError> {
        Ok(Some(self.teacher.demonstrate_near(object_m, seed)))
    }

    fn execute(
        &mut self,
        scene: &GraspScene,
        prim: &Primitive,
        g: &Generation,
    ) -> Result<Trial, ExperimentError> {
        Ok(super::grasp::evaluate(scene, prim, g))
    }
}

/// The simulated teacher: a human-like reach to the object (minimum-jerk
/// progress, a lift, hand opening and closing, positional noise), recorded
/// at 100 Hz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspTeacher {
    /// Where the hand rests before the movement, m.
    pub rest_m: Vector3<f64>,
    /// Height of the grasp above the table, m.
    pub grasp_z_m: f64,
    /// Positional noise (std per axis), m.
    pub noise_m: f64,
    /// Added to the imitated offsets (paper 001, 6.4: the teacher's and the
    /// robot's hands differ; in simulation an artificial 15 cm in x).
    pub artificial_offset_m: [f64; 2],
    /// How far from the robot's object the teacher puts his own (std per
    /// axis), m: "a similar place" (0: the same place).
    pub placement_m: f64,
}

impl Default for GraspTeacher {
    fn default() -> Self {
        Self {
            rest_m: Vector3::new(0.2, 0.3, 0.1),
            grasp_z_m: 0.05,
            noise_m: 0.0005,
            artificial_offset_m: [0.15, 0.0],
            placement_m: 0.0,
        }
    }
}

impl GraspTeacher {
    /// A demonstration for a robot whose object is at `object_m`: the
    /// teacher's object stands `placement_m` (std) away.
    pub fn demonstrate_near(&self, object_m: [f64; 2], seed: u64) -> Demonstrated {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x91ace);
        let jitter = Normal::new(0.0, self.placement_m.max(0.0))
            .unwrap_or(Normal::new(0.0, 0.0).expect("zero std"));
        let teacher_m = [
            object_m[0] + jitter.sample(&mut rng),
            object_m[1] + jitter.sample(&mut rng),
        ];
        self.demonstrate(teacher_m, seed)
    }

    /// A demonstration of grasping an object at `object_m` (x, y).
    pub fn demonstrate(&self, object_m: [f64; 2], seed: u64) -> Demonstrated {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, self.noise_m.max(0.0))
            .unwrap_or(Normal::new(0.0, 0.0).expect("zero std"));
        let goal = Vector3::new(object_m[0], object_m[1], self.grasp_z_m);
        let duration = 1.4 + 0.05 * (seed % 5) as f64;
        let lift = 0.15 + 0.01 * (seed % 5) as f64;
        let n = (duration / 0.01) as usize;
        let reach = (goal - self.rest_m).norm();
        let (mut t_s, mut p_m, mut opening) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..=n {
            let tau = i as f64 / n as f64;
            let s = 10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5);
            let mut p = self.rest_m + (goal - self.rest_m) * s;
            p.z += lift * (std::f64::consts::PI * s.powf(0.8)).sin().powi(2);
            let d = (goal - p).norm();
            let o = if d > 0.1 {
                (0.9 * (1.0 - d / reach) / 0.75).clamp(0.0, 0.9)
            } else {
                0.9 * d / 0.1
            };
            t_s.push(i as f64 * 0.01);
            p_m.push(
                p + Vector3::new(
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                ),
            );
            opening.push(o);
        }
        Demonstrated { t_s, p_m, opening }
    }
}

/// The papers' kernels over (object x, y, offset x, offset y): widths 0.2 /
/// 0.02 for successes, 0.02 / 0.002 for failures; unit signal variance,
/// prior mean 0 (the reward of a miss).
pub fn paper_reward_model() -> Result<RewardModel, GpError> {
    let k = |loc: f64, act: f64| ArdKernel {
        signal_variance: 1.0,
        widths: vec![loc, loc, act, act],
        noise_variance: 1e-6,
        prior_mean: 0.0,
    };
    RewardModel::new(k(0.2, 0.02), k(0.02, 0.002))
}

/// How actions are chosen after the demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Strategy {
    /// Ours: the expected-deviation search (eq. 9).
    ExpectedDeviation,
    /// The best action so far plus N(0, sigma^2) per offset (their Fig. 6).
    RandomSearch {
        /// sigma, m.
        sigma_m: f64,
    },
}

/// One executed trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrialRecord {
    /// Who chose the action.
    pub strategy: Strategy,
    /// 0: the imitated demonstration.
    pub trial: usize,
    /// The offsets tried, m.
    pub offset_m: [f64; 2],
    /// Eq. 10.
    pub reward: f64,
    /// Found by the perturbed second search.
    pub perturbed: bool,
}

/// The fixed-object experiment's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedObject {
    /// The scene (object position, hand offset, ...).
    pub scene: GraspScene,
    /// The teacher.
    pub teacher: GraspTeacher,
    /// Trials after the demonstration.
    pub trials: usize,
    /// Bounds of the offsets, m.
    pub offset_bounds: [(f64, f64); 2],
    /// Imitation settings.
    pub imitation: ImitationOptions,
    /// The decision and search settings (state: the object's x, y; action:
    /// the two offsets).
    pub decide: DecideConfig,
    /// The success GP's prior mean follows its data (with the fixed prior
    /// mean 0, a miss, the search creeps: median 34 trials to 0.995 instead
    /// of 19, measured over 10 seeds).
    pub success_prior_from_data: bool,
}

impl Default for FixedObject {
    fn default() -> Self {
        Self {
            scene: GraspScene::default(),
            teacher: GraspTeacher::default(),
            trials: 60,
            offset_bounds: [(-0.05, 0.3), (-0.15, 0.15)],
            imitation: ImitationOptions::default(),
            decide: DecideConfig::new(2, vec![(-0.05, 0.3), (-0.15, 0.15)]),
            success_prior_from_data: true,
        }
    }
}

/// Runs the fixed-object experiment with `strategy`.
pub fn run_fixed_object(
    cfg: &FixedObject,
    strategy: Strategy,
    seed: u64,
    world: &mut impl GraspWorld,
    mut tick: impl FnMut(&TrialRecord),
) -> Result<Vec<TrialRecord>, ExperimentError> {
    let s = cfg.scene.object_m;
    let ask = DemoAsk {
        trial: 0,
        degraded_value: f64::NAN,
    };
    let demo = loop {
        // The experiment needs its one demonstration.
        if let Some(d) = world.demonstrate(s, seed, &ask)? {
            break d;
        }
    };
    let mut prim: Primitive = imitate(&demo, &cfg.imitation)?.primitive;
    prim.offset_m[0] += cfg.teacher.artificial_offset_m[0];
    prim.offset_m[1] += cfg.teacher.artificial_offset_m[1];
    let g = Generation::default();
    let mut run = |offset: [f64; 2]| {
        let mut p = prim;
        p.offset_m = offset;
        world.execute(&cfg.scene, &p, &g)
    };
    let first = run(prim.offset_m)?;
    if first.reward <= 0.0 {
        return Err(ExperimentError::NoSuccess(first));
    }
    let mut model = paper_reward_model()?;
    if cfg.success_prior_from_data {
        model = model.with_success_prior_from_data();
    }
    let x = |a: [f64; 2]| [s[0], s[1], a[0], a[1]];
    model.add(&x(prim.offset_m), first.reward, first.outcome)?;
    let mut records = vec![TrialRecord {
        strategy,
        trial: 0,
        offset_m: prim.offset_m,
        reward: first.reward,
        perturbed: false,
    }];
    tick(&records[0]);
    let decide_cfg = &cfg.decide;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let (mut best_a, mut best_r) = (prim.offset_m, first.reward);
    for trial in 1..=cfg.trials {
        let (a, perturbed) = match strategy {
            Strategy::ExpectedDeviation => {
                let best = best_known_action(&model, &s, decide_cfg)?
                    .ok_or(ExperimentError::NoSuccess(first))?;
                let step = improve(&model, &s, &best, decide_cfg, &mut rng)?;
                ([step.action[0], step.action[1]], step.perturbed)
            }
            Strategy::RandomSearch { sigma_m } => {
                let mut a = best_a;
                for (k, v) in a.iter_mut().enumerate() {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    *v = (*v + sigma_m * z).clamp(cfg.offset_bounds[k].0, cfg.offset_bounds[k].1);
                }
                (a, false)
            }
        };
        let t = run(a)?;
        // A model refusal (a repeated noise-free input) does not stop the
        // experiment: the trial still counts.
        let _ = model.add(&x(a), t.reward, t.outcome);
        if t.reward > best_r {
            best_r = t.reward;
            best_a = a;
        }
        records.push(TrialRecord {
            strategy,
            trial,
            offset_m: a,
            reward: t.reward,
            perturbed,
        });
        tick(&records[trial]);
    }
    Ok(records)
}

/// The first trial from which the best reward so far is at least `level`
/// (`None` if never).
pub fn trials_to_level(records: &[TrialRecord], level: f64) -> Option<usize> {
    let mut best = f64::NEG_INFINITY;
    for r in records {
        best = best.max(r.reward);
        if best >= level {
            return Some(r.trial);
        }
    }
    None
}

/// Per strategy, over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StrategyReport {
    /// The strategy.
    pub strategy: Strategy,
    /// Trials until the best reward so far reached 0.995, per seed (`None`:
    /// never).
    pub trials_to_0995: Vec<Option<usize>>,
    /// Their median, a never counting as one more than the trial budget.
    pub median_trials_to_0995: f64,
    /// Mean reward of trials 26-35 (the paper: 0.998 after about 30).
    pub mean_reward_26_35: f64,
    /// Trials with a reward <= 0 (misses, collisions, workspace failures).
    pub failed_trials: usize,
    /// Mean reward per trial over the seeds (index 0: the demonstration).
    pub mean_curve: Vec<f64>,
}

/// The fixed-object experiment over several seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FixedObjectReport {
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Trials after the demonstration.
    pub trials: usize,
    /// Reward of the imitated demonstration, per seed.
    pub imitation_reward: Vec<f64>,
    /// Its mean (the paper: 0.92).
    pub imitation_reward_mean: f64,
    /// Ours, then random search with sigma 0.005 and 0.04.
    pub strategies: Vec<StrategyReport>,
    /// Every trial of the first seed, per strategy (for the plots).
    pub first_seed_trials: Vec<Vec<TrialRecord>>,
}

/// The strategies compared (their Fig. 5 and 6).
pub const COMPARED: [Strategy; 3] = [
    Strategy::ExpectedDeviation,
    Strategy::RandomSearch { sigma_m: 0.005 },
    Strategy::RandomSearch { sigma_m: 0.04 },
];

/// Runs every strategy on every seed; `tick` after each run.
pub fn fixed_object_report(
    cfg: &FixedObject,
    seeds: &[u64],
    tick: impl FnMut(),
) -> Result<FixedObjectReport, ExperimentError> {
    let teacher = cfg.teacher;
    fixed_object_report_in(cfg, seeds, || Ok(Headless { teacher }), tick)
}

/// [`fixed_object_report`] in the worlds `new_world` makes (a fresh one
/// for every seed and strategy).
pub fn fixed_object_report_in<W: GraspWorld>(
    cfg: &FixedObject,
    seeds: &[u64],
    mut new_world: impl FnMut() -> Result<W, ExperimentError>,
    mut tick: impl FnMut(),
) -> Result<FixedObjectReport, ExperimentError> {
    let mut strategies = Vec::new();
    let mut first_seed_trials = Vec::new();
    let mut imitation_reward = Vec::new();
    for (k, &strategy) in COMPARED.iter().enumerate() {
        let mut levels = Vec::new();
        let mut tails = Vec::new();
        let mut failed = 0;
        let mut curve = vec![0.0; cfg.trials + 1];
        for (i, &seed) in seeds.iter().enumerate() {
            let mut world = new_world()?;
            let r = run_fixed_object(cfg, strategy, seed, &mut world, |_| {})?;
            if k == 0 {
                imitation_reward.push(r[0].reward);
            }
            if i == 0 {
                first_seed_trials.push(r.clone());
            }
            levels.push(trials_to_level(&r, 0.995));
            let tail: Vec<f64> = r.iter().skip(26).take(10).map(|t| t.reward).collect();
            tails.push(tail.iter().sum::<f64>() / tail.len().max(1) as f64);
            failed += r.iter().filter(|t| t.reward <= 0.0).count();
            for (c, t) in curve.iter_mut().zip(&r) {
                *c += t.reward / seeds.len() as f64;
            }
            tick();
        }
        let mut sorted: Vec<usize> = levels.iter().map(|l| l.unwrap_or(cfg.trials + 1)).collect();
        sorted.sort_unstable();
        let n = sorted.len();
        let median = if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            sorted[n / 2] as f64
        } else {
            (sorted[n / 2 - 1] + sorted[n / 2]) as f64 / 2.0
        };
        strategies.push(StrategyReport {
            strategy,
            trials_to_0995: levels,
            median_trials_to_0995: median,
            mean_reward_26_35: tails.iter().sum::<f64>() / tails.len().max(1) as f64,
            failed_trials: failed,
            mean_curve: curve,
        });
    }
    let imitation_reward_mean =
        imitation_reward.iter().sum::<f64>() / imitation_reward.len().max(1) as f64;
    Ok(FixedObjectReport {
        seeds: seeds.to_vec(),
        trials: cfg.trials,
        imitation_reward,
        imitation_reward_mean,
        strategies,
        first_seed_trials,
    })
}

/// Paper 001's section 6.5 (and 000's interactive experiment): objects at
/// random places in a 10 x 60 cm area, the robot deciding at each trial
/// whether to ask for a demonstration or to practise.
#[derive(Debug, Clone, PartialEq)]
pub struct Workspace {
    /// The scene; its object position and hand offset are set per trial.
    pub scene: GraspScene,
    /// The teacher (his object stands `placement_m` from the robot's).
    pub teacher: GraspTeacher,
    /// Lower corner of the object area (x, y), m.
    pub area_min_m: [f64; 2],
    /// Upper corner, m.
    pub area_max_m: [f64; 2],
    /// Trials.
    pub trials: usize,
    /// Bounds of the offsets (relative to the object), m.
    pub offset_bounds: [(f64, f64); 2],
    /// Imitation settings.
    pub imitation: ImitationOptions,
    /// The decision and search settings.
    pub decide: DecideConfig,
}

impl Default for Workspace {
    fn default() -> Self {
        let bounds = [(-0.1, 0.3), (-0.15, 0.15)];
        Self {
            scene: GraspScene::default(),
            teacher: GraspTeacher {
                placement_m: 0.01,
                ..GraspTeacher::default()
            },
            area_min_m: [0.45, -0.3],
            area_max_m: [0.55, 0.3],
            trials: 600,
            offset_bounds: bounds,
            imitation: ImitationOptions::default(),
            decide: DecideConfig::new(2, bounds.to_vec()),
        }
    }
}

/// The robot's kinematic difference at an object position: 7 cm short in
/// x, growing by 5 cm per metre to the side, and 2 cm per metre sideways
/// (so the best offsets depend on the place, and the location kernel
/// matters).
pub fn hand_offset_at(object_m: [f64; 2]) -> Vector3<f64> {
    Vector3::new(-0.07 - 0.05 * object_m[1], 0.02 * object_m[1], 0.0)
}

/// One trial of the workspace experiment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorkspaceTrial {
    /// 0-based.
    pub trial: usize,
    /// Object position, m.
    pub object_m: [f64; 2],
    /// A demonstration was asked for.
    pub demonstrated: bool,
    /// The decision's indicator: the expected degraded value of the best
    /// known action (NaN with no successful trial yet).
    pub degraded_value: f64,
    /// The offsets executed (relative to the object), m.
    pub offset_m: [f64; 2],
    /// Eq. 10.
    pub reward: f64,
    /// What happened: grasped, missed, collision, workspace or invalid.
    pub result: &'static str,
}

/// The primitive shape of a successful trial: its base primitive (offsets
/// and goal excluded), reused to grasp elsewhere.
fn moved_to(base: &Primitive, object_m: [f64; 2], z: f64, offset_m: [f64; 2]) -> Primitive {
    let mut p = *base;
    let goal = Vector3::new(object_m[0], object_m[1], z);
    let shift = goal - base.goal_m;
    p.via_m += Vector3::new(shift.x, shift.y, 0.0);
    p.goal_m = goal;
    p.offset_m = offset_m;
    p
}

/// Runs the workspace experiment in `world`; `tick` after each trial.
pub fn run_workspace(
    cfg: &Workspace,
    seed: u64,
    world: &mut impl GraspWorld,
    mut tick: impl FnMut(&WorkspaceTrial),
) -> Result<Vec<WorkspaceTrial>, ExperimentError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut model = paper_reward_model()?.with_success_prior_from_data();
    // The base primitive of every successful trial, in the success GP's order.
    let mut shapes: Vec<Primitive> = Vec::new();
    let g = Generation::default();
    let z = cfg.teacher.grasp_z_m;
    let mut out = Vec::with_capacity(cfg.trials);
    for trial in 0..cfg.trials {
        let s = [
            cfg.area_min_m[0]
                + (cfg.area_max_m[0] - cfg.area_min_m[0]) * rand::Rng::random::<f64>(&mut rng),
            cfg.area_min_m[1]
                + (cfg.area_max_m[1] - cfg.area_min_m[1]) * rand::Rng::random::<f64>(&mut rng),
        ];
        let mut scene = cfg.scene;
        scene.object_m = s;
        scene.hand_offset_m = hand_offset_at(s);
        let decision = super::decide::decide(&model, &s, &cfg.decide)?;
        // A declined request practises from the best known action (if
        // there is one; else the teacher is asked again).
        let (asks, best) = match decision {
            super::decide::Decision::Practise { best } => (false, Some(best)),
            super::decide::Decision::AskForDemonstration { best } => (true, best),
        };
        let mut demo = None;
        if asks {
            let ask = DemoAsk {
                trial,
                degraded_value: best.as_ref().map_or(f64::NAN, |b| b.degraded_value),
            };
            let demo_seed = seed.wrapping_mul(7919).wrapping_add(trial as u64);
            loop {
                demo = world.demonstrate(s, demo_seed, &ask)?;
                if demo.is_some() || best.is_some() {
                    break;
                }
            }
        }
        let (prim, demonstrated, degraded_value, base) = match (demo, best) {
            (None, Some(best)) => {
                let step = improve(&model, &s, &best, &cfg.decide, &mut rng)?;
                let base = shapes[best.example];
                let a = [step.action[0], step.action[1]];
                (moved_to(&base, s, z, a), false, best.degraded_value, base)
            }
            (None, None) => {
                return Err(ExperimentError::World(
                    "no demonstration and no successful trial to practise from".into(),
                ));
            }
            (Some(demo), best) => {
                let imitated = imitate(&demo, &cfg.imitation)?.primitive;
                // Offsets relative to the robot's object: where the imitated
                // grasp lands, plus the artificial offset.
                let a = [
                    imitated.goal_m.x + imitated.offset_m[0] + cfg.teacher.artificial_offset_m[0]
                        - s[0],
                    imitated.goal_m.y + imitated.offset_m[1] + cfg.teacher.artificial_offset_m[1]
                        - s[1],
                ];
                let mut base = imitated;
                base.offset_m = [0.0, 0.0];
                let dv = best.map_or(f64::NAN, |b| b.degraded_value);
                (moved_to(&base, s, z, a), true, dv, base)
            }
        };
        let t = world.execute(&scene, &prim, &g)?;
        let x = [s[0], s[1], prim.offset_m[0], prim.offset_m[1]];
        if model.add(&x, t.reward, t.outcome).is_ok()
            && t.outcome == super::mixture::Outcome::Success
        {
            shapes.push(base);
        }
        out.push(WorkspaceTrial {
            trial,
            object_m: s,
            demonstrated,
            degraded_value,
            offset_m: prim.offset_m,
            reward: t.reward,
            result: t.result.name(),
        });
        tick(&out[trial]);
    }
    Ok(out)
}

/// The workspace experiment over several seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkspaceReport {
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Trials per seed.
    pub trials: usize,
    /// Demonstrations asked for, per seed (the paper: 15).
    pub demonstrations: Vec<usize>,
    /// The trial of the last demonstration, per seed (the paper: all 15
    /// within the first 42).
    pub last_demonstration_trial: Vec<Option<usize>>,
    /// Median reward over trials 500-599 (or the last 100), per seed (the
    /// paper: high performance within 600 trials; the target 0.99).
    pub median_reward_last_100: Vec<f64>,
    /// Failed trials (reward <= 0), per seed.
    pub failed_trials: Vec<usize>,
    /// Median over the seeds of the median reward in each window of 50
    /// trials (the learning curve).
    pub median_curve_50: Vec<f64>,
    /// Every trial of the first seed (for the plots).
    pub first_seed_trials: Vec<WorkspaceTrial>,
}

/// The median (NaN for none); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Runs the workspace experiment on every seed; `tick` after each trial.
pub fn workspace_report(
    cfg: &Workspace,
    seeds: &[u64],
    tick: impl FnMut(),
) -> Result<WorkspaceReport, ExperimentError> {
    let teacher = cfg.teacher;
    workspace_report_in(cfg, seeds, || Ok(Headless { teacher }), tick)
}

/// [`workspace_report`] in the worlds `new_world` makes (a fresh one for
/// every seed).
pub fn workspace_report_in<W: GraspWorld>(
    cfg: &Workspace,
    seeds: &[u64],
    mut new_world: impl FnMut() -> Result<W, ExperimentError>,
    mut tick: impl FnMut(),
) -> Result<WorkspaceReport, ExperimentError> {
    let mut r = WorkspaceReport {
        seeds: seeds.to_vec(),
        trials: cfg.trials,
        demonstrations: Vec::new(),
        last_demonstration_trial: Vec::new(),
        median_reward_last_100: Vec::new(),
        failed_trials: Vec::new(),
        median_curve_50: Vec::new(),
        first_seed_trials: Vec::new(),
    };
    let windows = cfg.trials.div_ceil(50);
    let mut per_window: Vec<Vec<f64>> = vec![Vec::new(); windows];
    for (i, &seed) in seeds.iter().enumerate() {
        let mut world = new_world()?;
        let t = run_workspace(cfg, seed, &mut world, |_| tick())?;
        r.demonstrations
            .push(t.iter().filter(|x| x.demonstrated).count());
        r.last_demonstration_trial
            .push(t.iter().filter(|x| x.demonstrated).map(|x| x.trial).max());
        let mut last: Vec<f64> = t.iter().rev().take(100).map(|x| x.reward).collect();
        r.median_reward_last_100.push(median(&mut last));
        r.failed_trials
            .push(t.iter().filter(|x| x.reward <= 0.0).count());
        for (w, chunk) in t.chunks(50).enumerate() {
            let mut v: Vec<f64> = chunk.iter().map(|x| x.reward).collect();
            per_window[w].push(median(&mut v));
        }
        if i == 0 {
            r.first_seed_trials = t;
        }
    }
    r.median_curve_50 = per_window.iter_mut().map(|v| median(v)).collect();
    Ok(r)
}
