//! `tgp`: the task-generation process of paper 002 (Table 1: 10,000
//! iterations of detection, tracking, Kalman filter and optimisation, there
//! solved by COBYLA) with the real stages, against COBYLA on the same MPC
//! problems in the same run.
//!
//! Phases, one after the other, all on one pinned SCHED_FIFO thread:
//!
//! 1. set-up (not timed): a seeded scene of `apprentice-sim-world` with two
//!    obstacles crossing a pick-and-place path, rendered ahead into a ring of
//!    preallocated 320x240 RGB8 frames (the scene is periodic with the ring,
//!    so the wrap does not move the obstacles); the obstacle terms are the
//!    daemon's columns (`--terms columns`, transfer at 13 cm: the MPC tries
//!    both sides and over the top) or the paper's planar Gaussians
//!    (`--terms planar`, transfer at 25 cm);
//! 2. the TGP loop, `--iterations` times, each timed per stage:
//!    `Tracker::process` on the frame (detection + association) ->
//!    the pipeline's `ObstacleEstimator` (one `KalmanTrack` per confirmed
//!    track: predict, update; `UncertaintySampler::predict_and_sample`) ->
//!    `PredictedObstacles` ->
//!    `Mpc::step` (clarabel SQP, warm started, closed loop: the first planned
//!    point becomes the next current position); after each iteration a
//!    fixed workload about as long is timed too (`host_spin_*`, the
//!    baseline in the same run: what the host's stalls add to a maximum);
//!    between iterations the thread rests 1 ms per 5 ms of work
//!    (`Breather`; `--back-to-back` turns it off): a FIFO thread that never
//!    sleeps is preempted by the kernel for up to 50 ms a second, which was
//!    this bench's 47 ms "MPC step" (`PACE_REASON`); the slowest iteration
//!    is reported with its stage and solver path (`worst_*`), and a maximum
//!    more than 10x the host workload's is flagged (`unexplained_max`);
//! 3. COBYLA (`cobyla` crate) on `--cobyla-instances` of those MPC problems,
//!    evenly spread over the run: same start (the SQP's warm start, i.e. the
//!    previous plan shifted by one step, before the SQP's own two-sided
//!    seeding), same constraints (action bound, workspace box, deviation
//!    box, tightened by the same margin), same cost (this file's
//!    re-implementation of the MPC objective, checked against the MPC's
//!    reported cost on every solved iteration); and the same SQP run to
//!    convergence from the same start (`sqp_converged_*`: up to 20
//!    iterations, no real-time-iteration cut-off), so that the cost of
//!    real-time iteration (at most 2 iterations a cycle, the plan improving
//!    over the following cycles) is told apart from the solver's;
//! 4. scaling: the MPC alone with 1, 2, 5 and 10 synthetic obstacles
//!    (predicted and sampled by the real Kalman code), `--scaling-iterations`
//!    each, plus COBYLA on a few of those problems.
//!
//! 5. ablation (`--no-ablation` skips it): the MPC alone replaying the
//!    run's inputs (nominal index, current position, obstacles of every
//!    iteration, warm-up included) per solver variant: the untuned solver
//!    (the solver before tuning: clarabel for every QP, all rows, always
//!    two SQP iterations, tolerances 1e-7/1e-6/1e-7 with refinement), the
//!    chosen one, the chosen one without each choice, the untuned one with
//!    only that choice, clarabel's settings where clarabel solves every
//!    constrained QP, and sweeps of the real-time-iteration threshold and
//!    the two-sided threat radius (`ablation_<variant>_*`). Every variant
//!    sees the same problems, so its costs are directly comparable (also
//!    with COBYLA's on the instances of phase 3); its times are of the MPC
//!    alone (warmer caches than inside the TGP loop), the least disturbed
//!    of `--ablation-repeats` round-robin rounds. The replayed steps run
//!    counted on the task-pool thread (`_heap_allocations`,
//!    `_pool_allocations`).
//!
//! The daemon's counting allocator is the global allocator and the bench
//! thread claims the task pool, as the daemon's task thread does; each
//! stage runs inside `count_allocations_in`, so
//! `{tracker,kalman,mpc}_heap_allocations` count the timed stages'
//! allocations that reached the system heap (clarabel's per-solve timer map
//! is served by the pool: `tgp_pool_allocations`).

use std::time::Instant;

use apprentice_bench::{
    Breather, Figures, Out, PACE_REASON, SampleStats, goal, lock_memory, nproc, setup_rt_thread,
};
use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, TASK_POOL_BLOCK_BYTES, TASK_POOL_BLOCKS, claim_task_pool,
    count_allocations_in, last_task_step_heap_allocation, pool_free_blocks, pool_min_free_blocks,
    task_step_heap_allocations, task_step_pool_allocations,
};
use apprentice_daemon::tgp::estimator::ObstacleEstimator;
use apprentice_daemon::tgp::kalman::{
    CvModel, KalmanConfig, KalmanTrack, Prediction, State, UncertaintySampler,
};
use apprentice_daemon::tgp::mpc::{
    Mpc, MpcConfig, MpcInput, MpcOutcome, MpcStatus, ObstacleClass, ObstacleDims,
    PredictedObstacles,
};
use apprentice_daemon::tgp::tracker::{Tracker, TrackerOutput};
use clap::Parser;
use nalgebra::Vector3;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Task-generation period, s (the paper's 50 Hz TGP).
mod ablation;
mod baseline;
mod scene;

use ablation::{Recording, ablation_variants, fraction_le_cobyla, replay_all};
use baseline::{
    CobylaSettings, Comparison, CostModel, Problem, check_cobyla_convention, compare,
    converged_config, put_comparison, say_comparison, warm_start,
};
use scene::{
    column_classes, mpc_classes, mpc_config, nominal, render_ring, scene, tracker_config,
    weight_for_clearance,
};

const DT_S: f64 = 0.02;
/// Paper 002, Table 1 (COBYLA, 10,000 iterations), µs.
const PAPER_MEAN_US: f64 = 1503.4;
const PAPER_STD_US: f64 = 1332.7;
const PAPER_MIN_US: f64 = 650.0;
const PAPER_MAX_US: f64 = 16703.0;
/// Isotropic covariance of both obstacle classes in the utility, m.
const SIGMA_M: f64 = 0.04;
/// Uncertainty bound of the predicted samples, sigma_t = a t + b (3.5 cm at
/// t = 15). `KalmanConfig`'s defaults (1 cm + 1 cm/step) are meant for its
/// default horizon of 5; at the MPC's horizon of 15 they reach 16 cm and the
/// freshly drawn samples then change the problem by more than the SQP moves
/// per cycle. These are the values of the task config in progress
/// (`config/task.toml`).
const SIGMA_A_M_PER_STEP: f64 = 0.002;
const SIGMA_B_M: f64 = 0.005;
/// Pick and place positions (the default scene's object and goal box), m.
const PICK_XY_M: [f64; 2] = [0.45, 0.2];
const PLACE_XY_M: [f64; 2] = [0.45, -0.25];
const LOW_Z_M: f64 = 0.10;
/// Transfer height with planar terms (the paper's: height does not matter).
const HIGH_Z_M: f64 = 0.25;
/// Transfer height with the daemon's column terms: the task's 13 cm, below
/// both obstacles' tops (0.15, 0.12 m), so passing over is a real choice.
const COLUMN_TRANSFER_Z_M: f64 = 0.13;
/// Iterations of the fixed workload timed after every TGP iteration (about
/// as long as one, so both are as exposed to the host's stalls): its spread
/// is the host's (preemption, vCPU stalls), the same thread in the same
/// moments, so a TGP maximum can be told from a stall.
const SPIN_ITERATIONS: u64 = 15_000;

/// A fixed workload with no memory traffic: `n` dependent LCG steps (each
/// through `black_box`, so the compiler cannot fold the loop).
fn spin_work(n: u64) -> u64 {
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..n {
        x = std::hint::black_box(x)
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
    }
    x
}

/// Relative tolerance of "the SQP's cost is no worse than COBYLA's".
const COST_REL_TOL: f64 = 1e-6;
/// Obstacle counts of the scaling phase.
const SCALING_COUNTS: [usize; 4] = [1, 2, 5, 10];

/// The task-generation process (tracker + Kalman + MPC) per stage, against
/// COBYLA on the same MPC problems.
#[derive(Debug, Parser)]
#[command(name = "tgp")]
struct Args {
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
    /// Timed TGP iterations (the paper's Table 1 has 10,000).
    #[arg(long, default_value_t = 10_000)]
    iterations: usize,
    /// Untimed iterations before them (tracks are confirmed after 3 frames).
    #[arg(long, default_value_t = 100)]
    warmup: usize,
    /// MPC problems of the run re-solved by COBYLA (evenly spread; 0: none).
    #[arg(long, default_value_t = 500)]
    cobyla_instances: usize,
    /// COBYLA's initial simplex size (rhobeg), m.
    #[arg(long, default_value_t = 0.01, value_parser = apprentice_daemon::numeric::finite)]
    cobyla_rhobeg_m: f64,
    /// COBYLA's final simplex size (rhoend, via xtol_abs), m.
    #[arg(long, default_value_t = 1e-5, value_parser = apprentice_daemon::numeric::finite)]
    cobyla_xtol_m: f64,
    /// COBYLA's budget of objective evaluations.
    #[arg(long, default_value_t = 20_000)]
    cobyla_maxeval: usize,
    /// MPC steps per obstacle count in the scaling phase (0: skip it).
    #[arg(long, default_value_t = 1_000)]
    scaling_iterations: usize,
    /// COBYLA instances per obstacle count in the scaling phase.
    #[arg(long, default_value_t = 20)]
    scaling_cobyla_instances: usize,
    /// Frames rendered ahead (the scene's period is 5 s = 250 frames).
    #[arg(long, default_value_t = 250)]
    ring_frames: usize,
    /// Obstacles in the scene, 2..=10 (issue 20's goals: also 10).
    #[arg(long, default_value_t = 2)]
    obstacles: usize,
    /// Every obstacle's speed, m/s, 0.01..=2.0 (default: the scene's, 0.12
    /// and 0.15; issue 20's goals: also 2.0).
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    obstacle_speed: Option<f64>,
    /// SQP iterations each two-sided candidate gets before the winner runs
    /// the rest (`MpcConfig::side_probe_iterations`; 0: each candidate the
    /// whole budget, the solver before 2026-12-25). Default: the MPC's.
    #[arg(long)]
    side_probe_iterations: Option<usize>,
    /// Seed of the scene (camera noise) and of the uncertainty samples.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// SCHED_FIFO priority of the bench thread.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo_priority: i32,
    /// Run without SCHED_FIFO.
    #[arg(long)]
    no_fifo: bool,
    /// CPU the bench thread is pinned to.
    #[arg(long, default_value_t = 1)]
    cpu: usize,
    /// Skip the solver ablation (phase 5).
    #[arg(long)]
    no_ablation: bool,
    /// Rounds of ablation replays (round-robin over the variants); each
    /// variant's least disturbed replay is reported.
    #[arg(long, default_value_t = 3)]
    ablation_repeats: usize,
    /// Run the TGP loop's iterations back to back, without the rests that
    /// keep the thread under the kernel's RT budget (reproduces the 47-50
    /// ms maxima of runs longer than about 0.95 s).
    #[arg(long)]
    back_to_back: bool,
    /// Obstacle terms of the TGP loop (and its COBYLA problems): `columns`,
    /// the daemon's (config/task.toml: columns with a height, so the MPC
    /// also tries passing over them; transfer at 13 cm), or `planar`, the
    /// paper's planar Gaussians (transfer at 25 cm, height ignored). The
    /// scaling phase always uses one planar class.
    #[arg(long, value_enum, default_value_t = Terms::Columns)]
    terms: Terms,
}

/// `--terms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Terms {
    Columns,
    Planar,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("tgp: {e}");
        std::process::exit(1);
    }
}

// ----------------------------------------------------- Kalman stage ----

type Pred = Prediction<{ apprentice_daemon::tgp::kalman::MAX_HORIZON }, 16>;

fn fill_samples(obs: &mut PredictedObstacles, j: usize, pred: &Pred, z: f64) {
    for t in 1..=obs.horizon_steps().min(pred.steps()) {
        let src = pred.samples_m(t);
        for (dst, s) in obs.samples_mut(j, t).iter_mut().zip(src) {
            *dst = Vector3::new(s.x, s.y, z);
        }
    }
}

// ------------------------------------------------------------ the run ----

#[derive(Default)]
struct MpcCounters {
    solved: u64,
    max_iterations: u64,
    failed: u64,
    sides: u64,
    sqp_iterations: u64,
    qp_solves: u64,
    reduced_qp_solves: u64,
    newton_steps: u64,
    active_set_solves: u64,
    active_set_fallbacks: u64,
    /// |our cost - MPC's cost| over solved steps.
    cost_max_abs_diff: f64,
    cost_max_rel_diff: f64,
    cost_checks: u64,
}

impl MpcCounters {
    fn note(&mut self, o: &MpcOutcome) {
        match o.status {
            MpcStatus::Solved => self.solved += 1,
            MpcStatus::MaxIterations => self.max_iterations += 1,
            MpcStatus::Failed(_) => self.failed += 1,
        }
        self.sides += u64::from(o.sides_evaluated);
        self.sqp_iterations += u64::from(o.sqp_iterations);
        self.qp_solves += u64::from(o.qp_solves);
        self.reduced_qp_solves += u64::from(o.reduced_qp_solves);
        self.newton_steps += u64::from(o.newton_steps);
        self.active_set_solves += u64::from(o.active_set_solves);
        self.active_set_fallbacks += u64::from(o.active_set_fallbacks);
    }

    fn check_cost(&mut self, ours: f64, mpc: f64) {
        let d = (ours - mpc).abs();
        self.cost_max_abs_diff = self.cost_max_abs_diff.max(d);
        self.cost_max_rel_diff = self.cost_max_rel_diff.max(d / mpc.abs().max(1e-12));
        self.cost_checks += 1;
    }

    fn put(&self, f: &mut Figures, prefix: &str, steps: usize) {
        let n = steps.max(1) as f64;
        f.set(&format!("{prefix}solved"), self.solved);
        f.set(&format!("{prefix}max_iterations"), self.max_iterations);
        f.set(&format!("{prefix}failed"), self.failed);
        f.set(&format!("{prefix}sides_evaluated"), self.sides);
        f.set(
            &format!("{prefix}sqp_iterations_mean"),
            self.sqp_iterations as f64 / n,
        );
        f.set(
            &format!("{prefix}qp_solves_mean"),
            self.qp_solves as f64 / n,
        );
        f.set(
            &format!("{prefix}reduced_qp_solves_mean"),
            self.reduced_qp_solves as f64 / n,
        );
        f.set(
            &format!("{prefix}newton_steps_mean"),
            self.newton_steps as f64 / n,
        );
        f.set(
            &format!("{prefix}active_set_solves_mean"),
            self.active_set_solves as f64 / n,
        );
        f.set(
            &format!("{prefix}active_set_fallbacks"),
            self.active_set_fallbacks,
        );
        f.set(&format!("{prefix}cost_check_steps"), self.cost_checks);
        f.set(
            &format!("{prefix}cost_check_max_abs_diff"),
            self.cost_max_abs_diff,
        );
        f.set(
            &format!("{prefix}cost_check_max_rel_diff"),
            self.cost_max_rel_diff,
        );
    }
}

/// Evenly spread `k` of `n` indices (all when `k >= n`).
fn spread(n: usize, k: usize) -> Vec<usize> {
    if k == 0 || n == 0 {
        return Vec::new();
    }
    let k = k.min(n);
    (0..k).map(|i| i * n / k).collect()
}

fn run(args: &Args) -> Result<(), String> {
    let out = Out {
        json_only: args.json,
    };
    if args.iterations == 0 || args.ring_frames == 0 {
        return Err("--iterations and --ring-frames must be > 0".into());
    }
    if args.cpu >= nproc() {
        return Err(format!(
            "--cpu {} does not exist ({} CPUs)",
            args.cpu,
            nproc()
        ));
    }
    check_cobyla_convention()?;
    let cobyla_settings = CobylaSettings {
        rhobeg_m: args.cobyla_rhobeg_m,
        xtol_m: args.cobyla_xtol_m,
        maxeval: args.cobyla_maxeval,
    };

    // ---- set-up (not timed) ----
    if let Some(v) = args.obstacle_speed
        && !(0.01..=2.0).contains(&v)
    {
        return Err(format!(
            "--obstacle-speed {v}: must be within 0.01..=2.0 m/s"
        ));
    }
    let world_cfg = scene(args.seed, args.obstacles, args.obstacle_speed)?;
    let ring = render_ring(&world_cfg, args.ring_frames);
    let mut tracker = Tracker::new(tracker_config(&world_cfg)).map_err(|e| e.to_string())?;
    let mut tracks = TrackerOutput::default();
    let horizon = MpcConfig::default().horizon_steps;
    let kalman_cfg = KalmanConfig {
        dt_s: DT_S,
        horizon_steps: horizon,
        sigma_a_m_per_step: SIGMA_A_M_PER_STEP,
        sigma_b_m: SIGMA_B_M,
        seed: args.seed,
        ..KalmanConfig::default()
    };
    // The pipeline's own estimator (tgp::estimator), not a copy of it.
    let mut kalman = ObstacleEstimator::new(&kalman_cfg, world_cfg.obstacle_class.len())
        .map_err(|e| e.to_string())?;
    let table_z_m = world_cfg.table.z_m;
    let steps_total = args.warmup + args.iterations;
    let nominal_len = steps_total + horizon + 2;
    let high_z_m = match args.terms {
        Terms::Columns => COLUMN_TRANSFER_Z_M,
        Terms::Planar => HIGH_Z_M,
    };
    let nom = nominal(
        nominal_len.max(args.scaling_iterations + horizon + 2),
        high_z_m,
    );
    let mut mcfg = mpc_config(horizon, nom.len());
    if let Some(p) = args.side_probe_iterations {
        mcfg.side_probe_iterations = p;
        mcfg.validate()
            .map_err(|e| format!("--side-probe-iterations {p}: {e}"))?;
    }
    let classes = match args.terms {
        Terms::Columns => column_classes(&world_cfg)?,
        Terms::Planar => mpc_classes(&world_cfg, mcfg.attraction_per_m2),
    };
    let model = CostModel::new(&mcfg, &classes)?;
    let mut mpc = Mpc::new(mcfg.clone(), &classes).map_err(|e| e.to_string())?;
    mpc.set_nominal(&nom).map_err(|e| e.to_string())?;
    let mut obs = mpc.obstacle_buffer(kalman_cfg.samples_per_step);
    let n_u = 2 * (horizon + 1);
    let mut u_ws = vec![0.0; n_u];
    let cobyla_at = spread(args.iterations, args.cobyla_instances);
    let mut problems: Vec<Problem> = Vec::with_capacity(cobyla_at.len());
    let mut tracker_ns = vec![0u64; args.iterations];
    let mut kalman_ns = vec![0u64; args.iterations];
    let mut mpc_ns = vec![0u64; args.iterations];
    let mut total_ns = vec![0u64; args.iterations];
    let mut spin_ns = vec![0u64; args.iterations];
    // The slowest MPC step's outcome (which path made it slow).
    let mut slowest_mpc: Option<(u64, usize, MpcOutcome)> = None;
    // The slowest whole iteration's MPC outcome.
    let mut slowest_total: Option<(u64, usize, MpcOutcome)> = None;
    let mut obstacle_counts = vec![0u32; args.iterations];
    let mut counters = MpcCounters::default();
    let mut frame_errors = 0u64;

    out.say(format!(
        "tgp: {} iterations (+{} warm-up), {}x{} frames ({} rendered ahead), MPC horizon {} (2x{} variables), {} Kalman samples/step; COBYLA on {} instances; CPU {}, SCHED_FIFO {}",
        args.iterations,
        args.warmup,
        ring.header.width_px,
        ring.header.height_px,
        ring.frames.len(),
        horizon,
        horizon + 1,
        kalman_cfg.samples_per_step,
        cobyla_at.len(),
        args.cpu,
        if args.no_fifo { "off".to_owned() } else { args.fifo_priority.to_string() }
    ));
    if ring.wrap_jump_m > 0.005 {
        eprintln!(
            "tgp: WARNING: the scene is not periodic with the ring: obstacles jump {:.4} m at the wrap",
            ring.wrap_jump_m
        );
    }

    let locked = lock_memory();
    if let Err(e) = &locked {
        eprintln!("tgp: WARNING: {e}");
    }
    let rt = setup_rt_thread(
        (!args.no_fifo).then_some(args.fifo_priority),
        Some(args.cpu),
    );
    for e in &rt.refused {
        eprintln!("tgp: WARNING: {e}");
    }
    if !args.no_fifo && !rt.fifo {
        eprintln!(
            "tgp: WARNING: running WITHOUT SCHED_FIFO; figures include preemption by everything else"
        );
    }

    // The task pool, as the daemon's task thread claims it: clarabel's
    // per-solve timer map is served from it.
    let pool_claimed = claim_task_pool();
    if !pool_claimed {
        eprintln!("tgp: WARNING: the task pool is already claimed; every allocation is counted");
    }

    // ---- the TGP loop ----
    let mut current = nom[0];
    let mut last_ok: Option<usize> = None;
    let mut header = ring.header;
    let mut next_problem = 0;
    let mut recording = Recording::with_capacity(
        if args.no_ablation { 0 } else { steps_total },
        kalman_cfg.samples_per_step,
    );
    let heap_before = task_step_heap_allocations();
    let mut heap_stage = [0u64; 3];
    let mut pool_timed = 0u64;
    let mut pool_free_after_warmup = pool_free_blocks();
    let mut pool_min_free_after_warmup = pool_min_free_blocks();
    let mut breather = Breather::new();
    for k in 0..steps_total {
        if !args.back_to_back {
            breather.between_steps();
        }
        let frame = &ring.frames[k % ring.frames.len()];
        header.stamp_ns = (k as u64 + 1) * (DT_S * 1e9) as u64;
        header.seq = k as u64;
        let timed = k >= args.warmup;
        let i = k.wrapping_sub(args.warmup);
        if k == args.warmup {
            pool_free_after_warmup = pool_free_blocks();
            pool_min_free_after_warmup = pool_min_free_blocks();
        }
        let capture = timed && cobyla_at.get(next_problem) == Some(&i);
        if capture {
            warm_start(&mpc, last_ok, k, &mut u_ws);
        }
        // Each stage in its own counted section, to attribute allocations.
        let pool0 = task_step_pool_allocations();
        let h0 = task_step_heap_allocations();
        let t0 = Instant::now();
        let frame_ok =
            count_allocations_in(|| tracker.process(&header, frame, &mut tracks).is_ok());
        let t1 = Instant::now();
        let h1 = task_step_heap_allocations();
        count_allocations_in(|| {
            // One task period per frame; the frame's stamp is the clock.
            kalman.absorb(&tracks);
            kalman.advance(tracks.stamp_ns, 1);
            kalman.fill(&mut obs, table_z_m);
        });
        let t2 = Instant::now();
        let h2 = task_step_heap_allocations();
        let outcome = count_allocations_in(|| {
            mpc.step(&MpcInput {
                index: k,
                current_m: current,
                obstacles: &obs,
            })
        });
        let t3 = Instant::now();
        let h3 = task_step_heap_allocations();
        let pool3 = task_step_pool_allocations();
        if !args.no_ablation {
            recording.push(k, current, &obs);
        }
        frame_errors += u64::from(!frame_ok);
        if capture {
            // The captured problem must be the one the MPC just solved: the
            // obstacles buffer is still this cycle's.
            let mut p = CostModel::capture(&mpc, k, current, &obs, &u_ws);
            p.u_sqp = mpc.deviations().to_vec();
            p.sqp_cost = outcome.cost;
            p.sqp_ns = (t3 - t2).as_nanos() as u64;
            p.sides = outcome.sides_evaluated;
            p.front_ns = (t2 - t0).as_nanos() as u64;
            p.step = i;
            if outcome.status.is_ok() {
                problems.push(p);
            }
            next_problem += 1;
        }
        if outcome.status.is_ok() {
            last_ok = Some(k);
            let p = CostModel::capture(&mpc, k, current, &obs, &[]);
            counters.check_cost(model.cost(&p, mpc.deviations()), outcome.cost);
        } else {
            last_ok = None;
        }
        current = mpc.plan()[0];
        if timed {
            heap_stage[0] += h1 - h0;
            heap_stage[1] += h2 - h1;
            heap_stage[2] += h3 - h2;
            pool_timed += pool3 - pool0;
            counters.note(&outcome);
            tracker_ns[i] = (t1 - t0).as_nanos() as u64;
            kalman_ns[i] = (t2 - t1).as_nanos() as u64;
            mpc_ns[i] = (t3 - t2).as_nanos() as u64;
            if slowest_mpc
                .as_ref()
                .is_none_or(|(ns, _, _)| mpc_ns[i] > *ns)
            {
                slowest_mpc = Some((mpc_ns[i], i, outcome));
            }
            total_ns[i] = (t3 - t0).as_nanos() as u64;
            if slowest_total
                .as_ref()
                .is_none_or(|(ns, _, _)| total_ns[i] > *ns)
            {
                slowest_total = Some((total_ns[i], i, outcome));
            }
            obstacle_counts[i] = obs.len() as u32;
            let t4 = Instant::now();
            std::hint::black_box(spin_work(SPIN_ITERATIONS));
            spin_ns[i] = t4.elapsed().as_nanos() as u64;
        }
    }
    let heap_total = task_step_heap_allocations() - heap_before;
    let pool_free_end = pool_free_blocks();
    let pool_min_free_end = pool_min_free_blocks();
    let heap_in_timed: u64 = heap_stage.iter().sum();
    let total = SampleStats::of(&total_ns);
    let st_tracker = SampleStats::of(&tracker_ns);
    let st_kalman = SampleStats::of(&kalman_ns);
    let st_mpc = SampleStats::of(&mpc_ns);
    out.say(total.line("TGP total"));
    let spin = SampleStats::of(&spin_ns);
    out.say(spin.line("host baseline (fixed spin)"));
    if let Some((ns, i, o)) = &slowest_mpc {
        out.say(format!(
            "  slowest MPC step: {:.1} us at iteration {i}: {o:?}",
            *ns as f64 * 1e-3
        ));
    }
    let worst = slowest_total.map(|(_, i, o)| Worst::of(i, &tracker_ns, &kalman_ns, &mpc_ns, &o));
    if let Some(w) = &worst {
        out.say(format!(
            "  slowest iteration: {i}, {stage} ({tr:.1} / {ka:.1} / {mp:.1} us tracker / Kalman / MPC), MPC path: {path}",
            i = w.iteration,
            stage = w.stage,
            tr = w.tracker_us,
            ka = w.kalman_us,
            mp = w.mpc_us,
            path = w.mpc_path
        ));
    }
    // A maximum far beyond the host workload's in the same thread and run
    // is the code's, not the host's.
    let unexplained_max = total.max_ns > 10 * spin.max_ns;
    if unexplained_max {
        out.say(format!(
            "  UNEXPLAINED MAX: {:.1} us, more than 10x the host workload's {:.1} us",
            total.max_ns as f64 * 1e-3,
            spin.max_ns as f64 * 1e-3
        ));
    }
    out.say(st_tracker.line("  detect + track"));
    out.say(st_kalman.line("  Kalman + prediction"));
    out.say(st_mpc.line("  MPC (clarabel SQP)"));
    let obs_mean = obstacle_counts.iter().map(|&v| v as f64).sum::<f64>() / args.iterations as f64;
    let obs_max = obstacle_counts.iter().copied().max().unwrap_or(0);
    out.say(format!(
        "  MPC: {} solved, {} max-iterations, {} failed, {} two-sided; obstacles per cycle mean {:.2} max {}; cost re-implementation vs MPC: max |diff| {:.3e} (rel {:.3e}) over {} steps; {} heap allocations in timed stages (tracker {}, Kalman {}, MPC {})",
        counters.solved,
        counters.max_iterations,
        counters.failed,
        counters.sides,
        obs_mean,
        obs_max,
        counters.cost_max_abs_diff,
        counters.cost_max_rel_diff,
        counters.cost_checks,
        heap_in_timed,
        heap_stage[0],
        heap_stage[1],
        heap_stage[2]
    ));
    out.say(format!(
        "  task pool ({TASK_POOL_BLOCKS} x {TASK_POOL_BLOCK_BYTES} B, claimed {pool_claimed}): {pool_timed} allocations in the timed stages; blocks in use after warm-up {} (peak {}), at the end {} (peak {}); newest heap allocation in a step: {:?}",
        TASK_POOL_BLOCKS as u32 - pool_free_after_warmup,
        TASK_POOL_BLOCKS as u32 - pool_min_free_after_warmup,
        TASK_POOL_BLOCKS as u32 - pool_free_end,
        TASK_POOL_BLOCKS as u32 - pool_min_free_end,
        last_task_step_heap_allocation()
    ));

    // ---- COBYLA on the same problems ----
    out.say(format!(
        "COBYLA on {} of the run's MPC problems (rhobeg {} m, xtol {} m, maxeval {}) from the SQP's warm start",
        problems.len(),
        cobyla_settings.rhobeg_m,
        cobyla_settings.xtol_m,
        cobyla_settings.maxeval
    ));
    let mut conv = Mpc::new(converged_config(&mcfg), &classes).map_err(|e| e.to_string())?;
    conv.set_nominal(&nom).map_err(|e| e.to_string())?;
    let cmp = compare(
        &model,
        &problems,
        &cobyla_settings,
        &mut conv,
        &out,
        "scene",
    );
    say_comparison(&out, "scene", &cmp);
    let tgp_cobyla = SampleStats::of(&cmp.total_cobyla_ns);
    out.say(tgp_cobyla.line("TGP total with COBYLA"));

    // ---- scaling ----
    let mut scaling = Vec::new();
    if args.scaling_iterations > 0 {
        for &n in &SCALING_COUNTS {
            let r = scaling_run(args, n, &nom, &mcfg, &kalman_cfg, &cobyla_settings, &out)?;
            scaling.push((n, r));
        }
    }

    // ---- ablation ----
    let mut ablation = Vec::new();
    if !args.no_ablation {
        out.say(format!(
            "ablation: the MPC alone replaying the run's {} inputs per variant, best of {} round-robin rounds (mean / p50 / p99 / max us, mean cost over the {} timed steps, fraction of the COBYLA instances no worse than COBYLA)",
            recording.len(),
            args.ablation_repeats.max(1),
            args.iterations
        ));
        let variants = ablation_variants(&mcfg);
        let results = replay_all(
            &recording,
            &variants,
            &classes,
            &nom,
            args.warmup,
            args.ablation_repeats,
        )?;
        for ((name, _), r) in variants.into_iter().zip(results) {
            out.say(format!(
                "  {name:<30} {:7.1} {:7.1} {:7.1} {:7.1} us (two-sided {:7.1} us)  cost {:.6} <= COBYLA {:.2}  clarabel {:.3} (reduced {:.3}) IPM iterations {:.2}  Newton {:.3}  active set {:.3} ({:.2} iterations, {} fallbacks)  two-sided {}  failed {}",
                r.stats.mean_ns / 1e3,
                r.stats.p50_ns as f64 / 1e3,
                r.stats.p99_ns as f64 / 1e3,
                r.stats.max_ns as f64 / 1e3,
                r.two_sided.mean_ns / 1e3,
                r.cost_mean,
                fraction_le_cobyla(&r.costs, &cmp.cobyla_costs),
                r.qp_solves_mean,
                r.reduced_qp_solves_mean,
                r.qp_iterations_mean,
                r.newton_steps_mean,
                r.active_set_solves_mean,
                r.active_set_iterations_mean,
                r.active_set_fallbacks,
                r.sides,
                r.failed
            ));
            out.say(format!(
                "  {:<30} heap allocations {}, pool allocations {}",
                "", r.heap_allocations, r.pool_allocations
            ));
            ablation.push((name, r));
        }
    }

    // ---- figures ----
    let mut f = Figures::new("tgp");
    f.host();
    f.set("iterations", args.iterations);
    f.set(
        "terms",
        match args.terms {
            Terms::Columns => "columns",
            Terms::Planar => "planar",
        },
    );
    f.set("warmup", args.warmup);
    f.set("frame_width_px", ring.header.width_px);
    f.set("frame_height_px", ring.header.height_px);
    f.set("ring_frames", ring.frames.len());
    f.set("ring_wrap_jump_m", ring.wrap_jump_m);
    f.set("scene_obstacles", args.obstacles as u64);
    f.set("scene_obstacle_speed_m_s", args.obstacle_speed);
    f.set("mpc_side_probe_iterations", mcfg.side_probe_iterations);
    f.set("frame_errors", frame_errors);
    f.set("horizon_steps", horizon);
    f.set("kalman_samples_per_step", kalman_cfg.samples_per_step);
    f.set("obstacles_per_cycle_mean", obs_mean);
    f.set("obstacles_per_cycle_max", obs_max);
    f.set("fifo", rt.fifo);
    f.set("fifo_priority", args.fifo_priority);
    f.set("pinned", rt.pinned);
    f.set("cpu", args.cpu);
    f.set("memory_locked", locked.is_ok());
    f.set("paper_cobyla_mean_us", PAPER_MEAN_US);
    f.set("paper_cobyla_std_us", PAPER_STD_US);
    f.set("paper_cobyla_min_us", PAPER_MIN_US);
    f.set("paper_cobyla_max_us", PAPER_MAX_US);
    f.stats("total", &total);
    f.stats("host_spin", &spin);
    f.set("rests", !args.back_to_back);
    f.set("rests_reason", PACE_REASON);
    f.set("unexplained_max", unexplained_max);
    if let Some(w) = &worst {
        f.set("worst_iteration", w.iteration);
        f.set("worst_stage", w.stage);
        f.set("worst_tracker_us", w.tracker_us);
        f.set("worst_kalman_us", w.kalman_us);
        f.set("worst_mpc_us", w.mpc_us);
        f.set("worst_mpc_path", w.mpc_path.as_str());
    }
    // The goals of docs/BENCHMARKS.md (issue 20), columns scene.
    f.set("goal_total_mean_le_80us", goal(total.mean_ns <= 80_000.0));
    f.set("goal_total_p999_le_300us", goal(total.p999_ns <= 300_000));
    f.set(
        "goal_total_max_le_1ms",
        if total.max_ns <= 1_000_000 {
            "pass"
        } else if spin.max_ns >= 1_000_000 {
            // The goal holds "whenever the same run's host workload max is
            // below 1 ms": here it was not.
            "host_stall"
        } else {
            "fail"
        },
    );
    f.set("host_spin_iterations", SPIN_ITERATIONS);
    f.stats("tracker", &st_tracker);
    f.stats("kalman", &st_kalman);
    f.stats("mpc", &st_mpc);
    f.set(
        "ratio_total_mean_to_paper",
        (total.mean_ns / 1e3 / PAPER_MEAN_US * 1e3).round() / 1e3,
    );
    counters.put(&mut f, "mpc_", args.iterations);
    f.set("tgp_heap_allocations", heap_in_timed);
    f.set("tgp_pool_claimed", pool_claimed);
    f.set("tgp_pool_allocations", pool_timed);
    f.set("tgp_pool_block_bytes", TASK_POOL_BLOCK_BYTES);
    f.set("tgp_pool_blocks", TASK_POOL_BLOCKS);
    f.set(
        "tgp_pool_blocks_in_use_after_warmup",
        TASK_POOL_BLOCKS as u32 - pool_free_after_warmup,
    );
    f.set(
        "tgp_pool_blocks_peak_after_warmup",
        TASK_POOL_BLOCKS as u32 - pool_min_free_after_warmup,
    );
    f.set(
        "tgp_pool_blocks_in_use_end",
        TASK_POOL_BLOCKS as u32 - pool_free_end,
    );
    f.set(
        "tgp_pool_blocks_peak_end",
        TASK_POOL_BLOCKS as u32 - pool_min_free_end,
    );
    f.set("tracker_heap_allocations", heap_stage[0]);
    f.set("kalman_heap_allocations", heap_stage[1]);
    f.set("mpc_heap_allocations", heap_stage[2]);
    f.set("tgp_heap_allocations_incl_warmup", heap_total);
    f.set("kalman_tracks_dropped", kalman.dropped());
    f.set(
        "cobyla_start",
        "the SQP's warm start (previous plan shifted one step, clamped), before the SQP's two-sided seeding",
    );
    f.set("cobyla_subset", cmp.instances < args.iterations);
    f.set("cobyla_rhobeg_m", cobyla_settings.rhobeg_m);
    f.set("cobyla_xtol_m", cobyla_settings.xtol_m);
    f.set("cobyla_maxeval", cobyla_settings.maxeval);
    f.set("cost_rel_tol", COST_REL_TOL);
    put_comparison(&mut f, "", &cmp);
    f.stats("total_with_cobyla", &tgp_cobyla);
    for (n, r) in &scaling {
        let prefix = format!("scale_n{n}_");
        f.stats(&format!("{prefix}mpc"), &SampleStats::of(&r.mpc_ns));
        r.counters.put(&mut f, &prefix, r.mpc_ns.len());
        put_comparison(&mut f, &prefix, &r.cmp);
    }
    f.set("scaling_iterations", args.scaling_iterations);
    for (name, r) in &ablation {
        let prefix = format!("ablation_{name}_");
        f.set(&format!("{prefix}mpc_mean_us"), r.stats.mean_ns / 1e3);
        f.set(&format!("{prefix}mpc_p50_us"), r.stats.p50_ns as f64 / 1e3);
        f.set(&format!("{prefix}mpc_p99_us"), r.stats.p99_ns as f64 / 1e3);
        f.set(
            &format!("{prefix}mpc_p999_us"),
            r.stats.p999_ns as f64 / 1e3,
        );
        f.set(&format!("{prefix}mpc_max_us"), r.stats.max_ns as f64 / 1e3);
        f.set(
            &format!("{prefix}two_sided_mpc_mean_us"),
            r.two_sided.mean_ns / 1e3,
        );
        f.set(
            &format!("{prefix}one_sided_mpc_mean_us"),
            r.one_sided.mean_ns / 1e3,
        );
        f.set(&format!("{prefix}cost_mean"), r.cost_mean);
        f.set(
            &format!("{prefix}cost_le_cobyla_fraction"),
            fraction_le_cobyla(&r.costs, &cmp.cobyla_costs),
        );
        f.set(&format!("{prefix}qp_solves_per_cycle"), r.qp_solves_mean);
        f.set(
            &format!("{prefix}reduced_qp_solves_per_cycle"),
            r.reduced_qp_solves_mean,
        );
        f.set(
            &format!("{prefix}newton_steps_per_cycle"),
            r.newton_steps_mean,
        );
        f.set(
            &format!("{prefix}active_set_solves_per_cycle"),
            r.active_set_solves_mean,
        );
        f.set(
            &format!("{prefix}active_set_iterations_per_cycle"),
            r.active_set_iterations_mean,
        );
        f.set(
            &format!("{prefix}active_set_fallback_solves"),
            r.active_set_fallbacks,
        );
        f.set(
            &format!("{prefix}ipm_iterations_per_cycle"),
            r.qp_iterations_mean,
        );
        f.set(&format!("{prefix}two_sided_cycles"), r.sides);
        f.set(&format!("{prefix}failed_cycles"), r.failed);
        f.set(&format!("{prefix}heap_allocations"), r.heap_allocations);
        f.set(&format!("{prefix}pool_allocations"), r.pool_allocations);
    }
    out.finish(&f);
    Ok(())
}

/// The slowest iteration of the TGP loop: where its time went.
struct Worst {
    iteration: usize,
    stage: &'static str,
    tracker_us: f64,
    kalman_us: f64,
    mpc_us: f64,
    mpc_path: String,
}

impl Worst {
    fn of(i: usize, tracker: &[u64], kalman: &[u64], mpc: &[u64], o: &MpcOutcome) -> Self {
        let (tr, ka, mp) = (tracker[i], kalman[i], mpc[i]);
        let stage = if mp >= tr && mp >= ka {
            "mpc"
        } else if tr >= ka {
            "tracker"
        } else {
            "kalman"
        };
        Self {
            iteration: i,
            stage,
            tracker_us: tr as f64 * 1e-3,
            kalman_us: ka as f64 * 1e-3,
            mpc_us: mp as f64 * 1e-3,
            mpc_path: format!(
                "{:?}: {} SQP iterations, {} Newton steps, {} active-set solves ({} iterations, {} fallbacks), {} clarabel solves ({} IPM iterations), two-sided {}",
                o.status,
                o.sqp_iterations,
                o.newton_steps,
                o.active_set_solves,
                o.active_set_iterations,
                o.active_set_fallbacks,
                o.qp_solves,
                o.qp_iterations,
                o.sides_evaluated
            ),
        }
    }
}

struct ScalingResult {
    mpc_ns: Vec<u64>,
    counters: MpcCounters,
    cmp: Comparison,
}

/// Obstacle `j` of `n` at time `t_s`: a disc sweeping across the transfer
/// segment (x = 0.45) at its own y in [-0.2, 0.15], 0.1..0.2 m/s, phases
/// spread so that some are always near the path. Returns (position, velocity).
fn synthetic_obstacle(j: usize, n: usize, t_s: f64) -> ([f64; 2], [f64; 2]) {
    let y = -0.2 + 0.35 * (j as f64 + 0.5) / n as f64;
    let amp = 0.15;
    let omega = (0.1 + 0.1 * (j % 3) as f64 / 2.0) / amp;
    let phase = j as f64 * 2.0 * std::f64::consts::PI / n as f64;
    let (s, c) = (omega * t_s + phase).sin_cos();
    ([PICK_XY_M[0] + amp * s, y], [amp * omega * c, 0.0])
}

fn scaling_run(
    args: &Args,
    n: usize,
    nom: &[Vector3<f64>],
    mcfg: &MpcConfig,
    kalman_cfg: &KalmanConfig,
    cobyla_settings: &CobylaSettings,
    out: &Out,
) -> Result<ScalingResult, String> {
    let classes = [ObstacleClass::isotropic(
        ObstacleDims::Planar,
        SIGMA_M,
        weight_for_clearance(0.10, mcfg.attraction_per_m2),
    )];
    let model = CostModel::new(mcfg, &classes)?;
    let mut mpc = Mpc::new(mcfg.clone(), &classes).map_err(|e| e.to_string())?;
    mpc.set_nominal(nom).map_err(|e| e.to_string())?;
    let cv = CvModel::new(kalman_cfg).map_err(|e| e.to_string())?;
    let mut sampler = UncertaintySampler::new(kalman_cfg).map_err(|e| e.to_string())?;
    let mut pred = Pred::new();
    let mut obs = mpc.obstacle_buffer(kalman_cfg.samples_per_step);
    let n_u = 2 * (mcfg.horizon_steps + 1);
    let mut u_ws = vec![0.0; n_u];
    let at = spread(args.scaling_iterations, args.scaling_cobyla_instances);
    let mut problems = Vec::with_capacity(at.len());
    let mut mpc_ns = Vec::with_capacity(args.scaling_iterations);
    let mut counters = MpcCounters::default();
    let mut current = nom[0];
    let mut last_ok = None;
    let mut next = 0;
    let mut breather = Breather::new();
    for k in 0..args.scaling_iterations {
        breather.between_steps();
        obs.clear();
        for j in 0..n {
            let (p, v) = synthetic_obstacle(j, n, k as f64 * DT_S);
            let kf = KalmanTrack::from_state(
                &cv,
                &State::new(p[0], p[1], v[0], v[1]),
                &cv.initial_covariance(),
            );
            sampler.predict_and_sample(&kf, &mut pred);
            let j = obs
                .push(0, Vector3::new(p[0], p[1], 0.0))
                .map_err(|e| e.to_string())?;
            fill_samples(&mut obs, j, &pred, 0.0);
        }
        let capture = at.get(next) == Some(&k);
        if capture {
            warm_start(&mpc, last_ok, k, &mut u_ws);
        }
        let t0 = Instant::now();
        let o = mpc.step(&MpcInput {
            index: k,
            current_m: current,
            obstacles: &obs,
        });
        let ns = t0.elapsed().as_nanos() as u64;
        mpc_ns.push(ns);
        counters.note(&o);
        if o.status.is_ok() {
            last_ok = Some(k);
            let p = CostModel::capture(&mpc, k, current, &obs, &[]);
            counters.check_cost(model.cost(&p, mpc.deviations()), o.cost);
        } else {
            last_ok = None;
        }
        if capture {
            if o.status.is_ok() {
                let mut p = CostModel::capture(&mpc, k, current, &obs, &u_ws);
                p.u_sqp = mpc.deviations().to_vec();
                p.sqp_cost = o.cost;
                p.sqp_ns = ns;
                p.sides = o.sides_evaluated;
                problems.push(p);
            }
            next += 1;
        }
        current = mpc.plan()[0];
    }
    let label = format!("{n} obstacles");
    out.say(SampleStats::of(&mpc_ns).line(&format!("MPC, {label}")));
    let mut conv = Mpc::new(converged_config(mcfg), &classes).map_err(|e| e.to_string())?;
    conv.set_nominal(nom).map_err(|e| e.to_string())?;
    let cmp = compare(&model, &problems, cobyla_settings, &mut conv, out, &label);
    say_comparison(out, &label, &cmp);
    out.say(format!(
        "  {label}: cost re-implementation vs MPC max |diff| {:.3e}; {} failed",
        counters.cost_max_abs_diff, counters.failed
    ));
    Ok(ScalingResult {
        mpc_ns,
        counters,
        cmp,
    })
}
