//! The ablation: recorded MPC steps replayed under each solver choice.

use std::time::Instant;

use apprentice_bench::{Breather, SampleStats};
use apprentice_daemon::rt::alloc_counter::{
    count_allocations_in, task_step_heap_allocations, task_step_pool_allocations,
};
use apprentice_daemon::tgp::mpc::{
    Mpc, MpcConfig, MpcInput, ObstacleClass, PredictedObstacles, QpTolerances,
};
use nalgebra::Vector3;

use crate::MpcCounters;
use crate::baseline::no_worse;

/// One iteration's MPC input, for replays.
pub(crate) struct RecordedStep {
    pub(crate) index: usize,
    pub(crate) current: Vector3<f64>,
    /// First obstacle in `Recording::obstacles` and their count.
    pub(crate) first: usize,
    pub(crate) count: usize,
}

/// The MPC inputs of every iteration of the run (warm-up included).
pub(crate) struct Recording {
    pub(crate) samples_per_step: usize,
    pub(crate) steps: Vec<RecordedStep>,
    /// Class id and filtered position per obstacle.
    pub(crate) obstacles: Vec<(usize, Vector3<f64>)>,
    /// Per obstacle its `t_p n_s` predicted samples, step-major.
    pub(crate) samples: Vec<Vector3<f64>>,
}

impl Recording {
    pub(crate) fn with_capacity(steps: usize, samples_per_step: usize) -> Self {
        Self {
            samples_per_step,
            steps: Vec::with_capacity(steps),
            obstacles: Vec::with_capacity(2 * steps),
            samples: Vec::new(),
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.steps.len()
    }

    pub(crate) fn push(&mut self, index: usize, current: Vector3<f64>, obs: &PredictedObstacles) {
        let first = self.obstacles.len();
        for j in 0..obs.len() {
            self.obstacles.push((obs.class(j), *obs.filtered(j)));
            for t in 1..=obs.horizon_steps() {
                self.samples.extend_from_slice(obs.samples(j, t));
            }
        }
        self.steps.push(RecordedStep {
            index,
            current,
            first,
            count: obs.len(),
        });
    }

    /// Fills `obs` with step `s`'s obstacles; returns its index and current
    /// position.
    pub(crate) fn load(&self, s: usize, obs: &mut PredictedObstacles) -> (usize, Vector3<f64>) {
        let st = &self.steps[s];
        let sps = self.samples_per_step;
        let per = obs.horizon_steps() * sps;
        obs.clear();
        for o in st.first..st.first + st.count {
            let (class, y) = self.obstacles[o];
            let Ok(j) = obs.push(class, y) else {
                break;
            };
            for t in 1..=obs.horizon_steps() {
                let at = o * per + (t - 1) * sps;
                obs.samples_mut(j, t)
                    .copy_from_slice(&self.samples[at..at + sps]);
            }
        }
        (st.index, st.current)
    }
}

/// Figures of one replay.
pub(crate) struct ReplayResult {
    pub(crate) stats: SampleStats,
    /// Times of the cycles with and without the two-sided evaluation.
    pub(crate) two_sided: SampleStats,
    pub(crate) one_sided: SampleStats,
    /// Mean cost over the timed steps that produced a plan.
    pub(crate) cost_mean: f64,
    /// Cost per timed step (NaN when the step failed).
    pub(crate) costs: Vec<f64>,
    pub(crate) qp_solves_mean: f64,
    pub(crate) reduced_qp_solves_mean: f64,
    pub(crate) newton_steps_mean: f64,
    pub(crate) active_set_solves_mean: f64,
    pub(crate) active_set_iterations_mean: f64,
    pub(crate) active_set_fallbacks: u64,
    pub(crate) qp_iterations_mean: f64,
    pub(crate) sides: u64,
    pub(crate) failed: u64,
    /// Allocations of the timed steps that reached the system heap, and
    /// those the task pool served (the steps run counted, on the pool's
    /// owner thread).
    pub(crate) heap_allocations: u64,
    pub(crate) pool_allocations: u64,
}

/// The MPC alone with `cfg` on the recorded inputs (closed loop as
/// recorded: the current position is the run's, the warm start its own).
pub(crate) fn replay(
    rec: &Recording,
    cfg: &MpcConfig,
    classes: &[ObstacleClass],
    nom: &[Vector3<f64>],
    warmup: usize,
) -> Result<ReplayResult, String> {
    let mut mpc = Mpc::new(cfg.clone(), classes).map_err(|e| e.to_string())?;
    mpc.set_nominal(nom).map_err(|e| e.to_string())?;
    let mut obs = mpc.obstacle_buffer(rec.samples_per_step);
    let mut ns = Vec::with_capacity(rec.len());
    let (mut ns_two, mut ns_one) = (Vec::new(), Vec::with_capacity(rec.len()));
    let mut costs = Vec::with_capacity(rec.len());
    let mut sum = MpcCounters::default();
    let (mut active_set, mut active_set_iterations, mut fallbacks) = (0u64, 0u64, 0u64);
    let (mut cost, mut ok, mut iters) = (0.0, 0u64, 0u64);
    let (mut heap, mut pool) = (0u64, 0u64);
    let mut breather = Breather::new();
    for s in 0..rec.len() {
        breather.between_steps();
        let (index, current) = rec.load(s, &mut obs);
        let (h0, p0) = (task_step_heap_allocations(), task_step_pool_allocations());
        let t0 = Instant::now();
        let o = count_allocations_in(|| {
            mpc.step(&MpcInput {
                index,
                current_m: current,
                obstacles: &obs,
            })
        });
        let dt = t0.elapsed().as_nanos() as u64;
        if s < warmup {
            continue;
        }
        heap += task_step_heap_allocations() - h0;
        pool += task_step_pool_allocations() - p0;
        ns.push(dt);
        if o.sides_evaluated {
            ns_two.push(dt);
        } else {
            ns_one.push(dt);
        }
        sum.note(&o);
        active_set += u64::from(o.active_set_solves);
        active_set_iterations += u64::from(o.active_set_iterations);
        fallbacks += u64::from(o.active_set_fallbacks);
        iters += u64::from(o.qp_iterations);
        if o.status.is_ok() {
            cost += o.cost;
            ok += 1;
            costs.push(o.cost);
        } else {
            costs.push(f64::NAN);
        }
    }
    let n = ns.len().max(1) as f64;
    Ok(ReplayResult {
        stats: SampleStats::of(&ns),
        two_sided: SampleStats::of(&ns_two),
        one_sided: SampleStats::of(&ns_one),
        cost_mean: cost / ok.max(1) as f64,
        costs,
        qp_solves_mean: sum.qp_solves as f64 / n,
        reduced_qp_solves_mean: sum.reduced_qp_solves as f64 / n,
        newton_steps_mean: sum.newton_steps as f64 / n,
        active_set_solves_mean: active_set as f64 / n,
        active_set_iterations_mean: active_set_iterations as f64 / n,
        active_set_fallbacks: fallbacks,
        qp_iterations_mean: iters as f64 / n,
        sides: sum.sides,
        failed: sum.failed,
        heap_allocations: heap,
        pool_allocations: pool,
    })
}

/// `repeats` rounds of replays of every variant, round-robin (a burst of
/// load on the machine then hits all variants alike); keeps each variant's
/// least disturbed (smallest mean time) replay: the noise only ever adds
/// time, the costs are the same in every round.
pub(crate) fn replay_all(
    rec: &Recording,
    variants: &[(String, MpcConfig)],
    classes: &[ObstacleClass],
    nom: &[Vector3<f64>],
    warmup: usize,
    repeats: usize,
) -> Result<Vec<ReplayResult>, String> {
    let mut best: Vec<ReplayResult> = Vec::with_capacity(variants.len());
    for round in 0..repeats.max(1) {
        for (i, (_, cfg)) in variants.iter().enumerate() {
            let r = replay(rec, cfg, classes, nom, warmup)?;
            if round == 0 {
                best.push(r);
            } else if r.stats.mean_ns < best[i].stats.mean_ns {
                best[i] = r;
            }
        }
    }
    Ok(best)
}

/// Fraction of the COBYLA instances (timed step, COBYLA's cost) where
/// `costs` (per timed step) is no worse than COBYLA's.
pub(crate) fn fraction_le_cobyla(costs: &[f64], cobyla: &[(usize, f64)]) -> f64 {
    let n = cobyla.len().max(1) as f64;
    let le = cobyla
        .iter()
        .filter(|&&(i, c)| costs.get(i).is_some_and(|&s| no_worse(s, c)))
        .count();
    le as f64 / n
}

/// The solver choices measured one by one.
#[derive(Clone, Copy)]
pub(crate) enum Choice {
    /// QP gap / feasibility tolerances (with the constraint margin that
    /// absorbs the feasibility error).
    QpTolerances,
    /// Iterative-refinement steps per KKT solve.
    Refinement,
    /// The QP without the workspace rows when they cannot bind.
    ReducedRows,
    /// Real-time iteration: a second SQP iteration only after a large step.
    Rti,
    /// Two-sided evaluation only when the obstacle threatens the warm start.
    SideThreat,
    /// Each two-sided candidate probed with part of the budget, the winner
    /// given the rest.
    SideProbe,
    /// The unconstrained Newton step when it satisfies every row.
    NewtonShortcut,
    /// The dual active-set QP method before clarabel.
    ActiveSet,
}

pub(crate) const CHOICES: [(&str, Choice); 8] = [
    ("active_set", Choice::ActiveSet),
    ("qp_tolerances", Choice::QpTolerances),
    ("refinement", Choice::Refinement),
    ("reduced_rows", Choice::ReducedRows),
    ("rti", Choice::Rti),
    ("side_threat", Choice::SideThreat),
    ("side_probe", Choice::SideProbe),
    ("newton_shortcut", Choice::NewtonShortcut),
];

/// `cfg` with `choice` taken from `from`.
pub(crate) fn with_choice(cfg: &MpcConfig, choice: Choice, from: &MpcConfig) -> MpcConfig {
    let mut c = cfg.clone();
    match choice {
        Choice::QpTolerances => {
            c.qp = QpTolerances {
                refinement_steps: cfg.qp.refinement_steps,
                ..from.qp
            };
            c.constraint_margin_m = from.constraint_margin_m;
        }
        Choice::Refinement => c.qp.refinement_steps = from.qp.refinement_steps,
        Choice::ReducedRows => c.drop_slack_workspace_rows = from.drop_slack_workspace_rows,
        Choice::Rti => c.sqp_continue_step_m = from.sqp_continue_step_m,
        Choice::SideThreat => c.side_threat_sigmas = from.side_threat_sigmas,
        Choice::SideProbe => c.side_probe_iterations = from.side_probe_iterations,
        Choice::NewtonShortcut => c.newton_shortcut = from.newton_shortcut,
        Choice::ActiveSet => c.active_set_qp = from.active_set_qp,
    }
    c
}

/// The replayed variants: untuned, chosen, each choice left out of the
/// chosen solver and added alone to the untuned one, then sweeps around
/// the chosen values.
pub(crate) fn ablation_variants(chosen: &MpcConfig) -> Vec<(String, MpcConfig)> {
    let untuned = chosen.untuned();
    let mut v = vec![
        ("untuned".to_string(), untuned.clone()),
        ("chosen".to_string(), chosen.clone()),
    ];
    for (name, choice) in CHOICES {
        v.push((
            format!("without_{name}"),
            with_choice(chosen, choice, &untuned),
        ));
        v.push((
            format!("only_{name}"),
            with_choice(&untuned, choice, chosen),
        ));
    }
    // clarabel's settings, measured where clarabel solves every constrained
    // QP (the chosen solver without the active-set method); the margin is
    // 2 feas, at least the chosen one.
    let mut clarabel = chosen.clone();
    clarabel.active_set_qp = false;
    v.push(("clarabel".to_string(), clarabel.clone()));
    for (name, gap_abs, gap_rel, feas) in [
        ("1e-8", 1e-8, 1e-8, 1e-8),
        ("1e-7", 1e-7, 1e-6, 1e-7),
        ("1e-6", 1e-6, 1e-5, 1e-6),
        ("1e-5", 1e-5, 1e-4, 1e-5),
        ("1e-4", 1e-4, 1e-3, 1e-4),
    ] {
        let mut c = clarabel.clone();
        c.qp.gap_abs = gap_abs;
        c.qp.gap_rel = gap_rel;
        c.qp.feas = feas;
        c.constraint_margin_m = (2.0 * feas).max(chosen.constraint_margin_m);
        v.push((format!("clarabel_tol_{name}"), c));
    }
    for steps in [0u32, 1, 2, 10] {
        let mut c = clarabel.clone();
        c.qp.refinement_steps = steps;
        v.push((format!("clarabel_refinement_{steps}"), c));
    }
    for max_iter in [8u32, 12, 20] {
        let mut c = clarabel.clone();
        c.qp.max_iter = max_iter;
        v.push((format!("clarabel_max_iter_{max_iter}"), c));
    }
    for (name, reg) in [("1e-7", 1e-7), ("1e-6", 1e-6)] {
        let mut c = clarabel.clone();
        c.qp.static_regularization = reg;
        v.push((format!("clarabel_static_reg_{name}"), c));
    }
    let mut c = clarabel.clone();
    c.qp.ktratio = 1e-3;
    v.push(("clarabel_ktratio_1e-3".to_string(), c));
    let mut c = clarabel.clone();
    c.qp.equilibrate = true;
    v.push(("clarabel_equilibrate".to_string(), c));
    let mut c = clarabel.clone();
    c.drop_slack_workspace_rows = false;
    v.push(("clarabel_all_rows".to_string(), c));
    // The real-time iteration and the two-sided evaluation, on the chosen
    // solver.
    for (name, step_m) in [
        ("always_2", 0.0),
        ("0p5mm", 0.5e-3),
        ("1mm", 1e-3),
        ("2mm", 2e-3),
        ("5mm", 5e-3),
        ("always_1", f64::INFINITY),
    ] {
        let mut c = chosen.clone();
        c.sqp_continue_step_m = step_m;
        v.push((format!("rti_{name}"), c));
    }
    for (name, sigmas) in [
        ("0p5", 0.5),
        ("1", 1.0),
        ("1p5", 1.5),
        ("2", 2.0),
        ("inf", f64::INFINITY),
    ] {
        let mut c = chosen.clone();
        c.side_threat_sigmas = sigmas;
        v.push((format!("side_threat_{name}_sigma"), c));
    }
    // 0: every candidate to the whole budget.
    for n in [0, 1] {
        let mut c = chosen.clone();
        c.side_probe_iterations = n;
        v.push((format!("side_probe_{n}"), c));
    }
    let mut c = chosen.clone();
    c.both_sides = false;
    v.push(("one_side_only".to_string(), c));
    let mut c = chosen.clone();
    c.over_columns = false;
    v.push(("no_over_candidate".to_string(), c));
    // The SQP iteration budget per cycle (the real-time-iteration cut-off
    // as chosen).
    for n in [1, 3, 5, 10] {
        let mut c = chosen.clone();
        c.sqp_iterations = n;
        v.push((format!("sqp_budget_{n}"), c));
    }
    v
}
