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

use std::cell::Cell;
use std::time::Instant;

use apprentice_bench::{Figures, Out, SampleStats, lock_memory, nproc, ratio, setup_rt_thread};
use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, TASK_POOL_BLOCK_BYTES, TASK_POOL_BLOCKS, claim_task_pool,
    count_allocations_in, last_task_step_heap_allocation, pool_free_blocks, pool_min_free_blocks,
    task_step_heap_allocations, task_step_pool_allocations,
};
use apprentice_daemon::tgp::estimator::ObstacleEstimator;
use apprentice_daemon::tgp::kalman::{
    CvModel, KalmanConfig, KalmanTrack, Prediction, State, UncertaintySampler,
};
use apprentice_daemon::tgp::min_jerk;
use apprentice_daemon::tgp::mpc::{
    GaussianTerm, Mpc, MpcConfig, MpcInput, MpcOutcome, MpcStatus, NormalFrame, ObstacleClass,
    ObstacleDims, PredictedObstacles, QpTolerances,
};
use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_daemon::tgp::tracker::{ObstacleClassConfig, Tracker, TrackerConfig, TrackerOutput};
use apprentice_sim_world::config::{Axis, MotionKind, Overrides, WorldConfig};
use apprentice_sim_world::render::Renderer;
use apprentice_sim_world::world::World;
use clap::Parser;
use nalgebra::Vector3;
use shm_schemas::CameraFrameHeader;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Task-generation period, s (the paper's 50 Hz TGP).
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

// ---------------------------------------------------------------- scene ----

/// The default scene with two obstacles that cross the pick-and-place path
/// (x = 0.45, y 0.2 -> -0.25), both periodic with 5 s: red back and forth
/// along y = 0 between x = 0.30 and 0.60 at 0.12 m/s, blue a sinusoid along
/// x about (0.45, -0.10) with amplitude 0.12 m and period 5 s. The arm blob
/// is not drawn (the nominal path's period differs from the ring's).
fn scene(seed: u64) -> Result<WorldConfig, String> {
    let mut cfg = WorldConfig::default_with(&Overrides {
        seed: Some(seed),
        ..Overrides::default()
    })
    .map_err(|e| e.to_string())?;
    cfg.arm.draw = false;
    // The person's keep-clear zones (world.toml, 10 cm around the pick spot
    // and the goal) bend the red line near the pick spot, and the ring is
    // then not periodic (a 5 cm jump at the wrap): the bench measures the
    // pipeline on the scene it had before them.
    cfg.physics.keep_clear_m = 0.0;
    if cfg.obstacle.len() < 2 {
        return Err("the default scene no longer has two obstacles".into());
    }
    cfg.obstacle.truncate(2);
    let red = &mut cfg.obstacle[0];
    red.class = "red".into();
    red.motion = MotionKind::Line;
    red.start_m = [0.30, 0.0];
    red.end_m = Some([0.60, 0.0]);
    red.speed_m_s = 0.12;
    let blue = &mut cfg.obstacle[1];
    blue.class = "blue".into();
    blue.motion = MotionKind::Sine;
    blue.start_m = [0.45, -0.10];
    blue.axis = Some(Axis::X);
    blue.amplitude_m = Some(0.12);
    blue.speed_m_s = 2.0 * std::f64::consts::PI * 0.12 / 5.0;
    cfg.validate("<tgp bench scene>")
        .map_err(|e| e.to_string())?;
    Ok(cfg)
}

/// Frames rendered ahead: one buffer each, allocated before the loop.
struct FrameRing {
    header: CameraFrameHeader,
    frames: Vec<Vec<u8>>,
    /// Largest obstacle displacement between the last frame and frame 0
    /// advanced by one period, m (how periodic the ring is).
    wrap_jump_m: f64,
}

fn render_ring(cfg: &WorldConfig, frames: usize) -> FrameRing {
    let mut world = World::new(cfg);
    let mut renderer = Renderer::new(cfg, cfg.seed);
    let mut header = CameraFrameHeader::default();
    renderer.camera().fill_header(&mut header);
    let physics_steps = (DT_S * cfg.physics.rate_hz).round().max(1.0) as usize;
    let physics_dt = DT_S / physics_steps as f64;
    let mut ring = Vec::with_capacity(frames);
    let n_obs = cfg.obstacle.len();
    let first: Vec<Option<[f64; 2]>> = (0..n_obs).map(|i| world.obstacle_position(i)).collect();
    for k in 0..frames {
        let truth = world.truth(k as u64, k as u64);
        let mut buf = vec![0u8; renderer.frame_len()];
        renderer.render_bytes(&truth, &mut buf);
        ring.push(buf);
        for _ in 0..physics_steps {
            world.step(physics_dt);
        }
    }
    let wrap_jump_m = (0..n_obs)
        .filter_map(|i| Some((first[i]?, world.obstacle_position(i)?)))
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .fold(0.0, f64::max);
    FrameRing {
        header,
        frames: ring,
        wrap_jump_m,
    }
}

fn tracker_config(cfg: &WorldConfig) -> TrackerConfig {
    let classes = cfg
        .obstacle_class
        .iter()
        .map(|k| ObstacleClassConfig {
            name: k.name.clone(),
            rgb: k.colour_rgb,
            chroma_tolerance: 0.12,
            radius_m: k.radius_m,
            height_m: k.height_m,
        })
        .collect();
    TrackerConfig {
        table_z_m: cfg.table.z_m,
        max_width_px: cfg.camera.width_px,
        max_height_px: cfg.camera.height_px,
        ..TrackerConfig::with_classes(classes)
    }
}

/// Weight of an isotropic term whose equilibrium clearance against the
/// attraction is `d` (inverse of `clearance_m`).
fn weight_for_clearance(d_m: f64, attraction: f64) -> f64 {
    2.0 * attraction * SIGMA_M * SIGMA_M * (d_m * d_m / (2.0 * SIGMA_M * SIGMA_M)).exp()
}

/// One planar class per scene class: clearance = cylinder radius + the
/// flange radius + 1 cm.
fn mpc_classes(cfg: &WorldConfig, attraction: f64) -> Vec<ObstacleClass> {
    cfg.obstacle_class
        .iter()
        .map(|k| {
            let d = k.radius_m + cfg.arm.flange_radius_m + 0.01;
            ObstacleClass::isotropic(
                ObstacleDims::Planar,
                SIGMA_M,
                weight_for_clearance(d, attraction),
            )
        })
        .collect()
}

/// The daemon's obstacle terms (config/task.toml, columns), checked to
/// name the scene's classes in the same order.
fn column_classes(cfg: &WorldConfig) -> Result<Vec<ObstacleClass>, String> {
    let task = TaskConfig::embedded().map_err(|e| e.to_string())?;
    let names: Vec<&str> = task
        .obstacle_term
        .iter()
        .map(|t| t.class.as_str())
        .collect();
    let scene: Vec<&str> = cfg.obstacle_class.iter().map(|k| k.name.as_str()).collect();
    if names != scene {
        return Err(format!(
            "task.toml's obstacle terms {names:?} do not match the scene's classes {scene:?}"
        ));
    }
    Ok(task.obstacle_classes())
}

/// A closed pick-and-place cycle sampled at 20 ms: rest at the pick, lift,
/// transfer, lower, rest at the place, lift, transfer back, lower (380
/// samples, 7.6 s, minimum-jerk segments; peak 8.4 mm per step, below the
/// 10 mm action bound), repeated to `len` samples.
fn nominal(len: usize, high_z_m: f64) -> Vec<Vector3<f64>> {
    let pick_lo = Vector3::new(PICK_XY_M[0], PICK_XY_M[1], LOW_Z_M);
    let pick_hi = Vector3::new(PICK_XY_M[0], PICK_XY_M[1], high_z_m);
    let place_lo = Vector3::new(PLACE_XY_M[0], PLACE_XY_M[1], LOW_Z_M);
    let place_hi = Vector3::new(PLACE_XY_M[0], PLACE_XY_M[1], high_z_m);
    let segments = [
        (pick_lo, pick_lo, 10),
        (pick_lo, pick_hi, 40),
        (pick_hi, place_hi, 100),
        (place_hi, place_lo, 40),
        (place_lo, place_lo, 10),
        (place_lo, place_hi, 40),
        (place_hi, pick_hi, 100),
        (pick_hi, pick_lo, 40),
    ];
    let mut cycle = Vec::new();
    for (a, b, n) in segments {
        for i in 0..n {
            let (s, _) = min_jerk(i as f64 / n as f64);
            cycle.push(a + (b - a) * s);
        }
    }
    (0..len).map(|i| cycle[i % cycle.len()]).collect()
}

fn mpc_config(horizon: usize, nominal_len: usize) -> MpcConfig {
    MpcConfig {
        horizon_steps: horizon,
        max_nominal_len: nominal_len,
        ..MpcConfig::default()
    }
}

// ------------------------------------------------------ the MPC problem ----

/// One MPC problem as the MPC saw it, for re-solving by COBYLA, and the
/// objective / constraints evaluated exactly as `mpc/mod.rs` defines them.
#[derive(Clone)]
struct Problem {
    zeta: Vec<Vector3<f64>>,
    basis: Vec<NormalFrame>,
    prev_dev: Vector3<f64>,
    current: Vector3<f64>,
    obstacles: PredictedObstacles,
    /// The SQP's warm start: the previous plan shifted, clamped.
    u_start: Vec<f64>,
    /// The SQP's result and its reported cost.
    u_sqp: Vec<f64>,
    sqp_cost: f64,
    sqp_ns: u64,
    sides: bool,
    /// Tracker + Kalman time of the same iteration, ns (0 in scaling).
    front_ns: u64,
    /// Timed step of the run.
    step: usize,
    /// Nominal index of the problem.
    index: usize,
}

/// Weights, terms and bounds of the MPC, read through its public API.
struct CostModel {
    wa: f64,
    ws: f64,
    terms: Vec<GaussianTerm>,
    amax: Vector3<f64>,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    dmax: f64,
    margin: f64,
}

impl CostModel {
    fn new(cfg: &MpcConfig, classes: &[ObstacleClass]) -> Result<Self, String> {
        let terms = classes
            .iter()
            .map(GaussianTerm::new)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())?;
        Ok(Self {
            wa: cfg.attraction_per_m2,
            ws: cfg.smoothness_per_m2,
            terms,
            amax: cfg.max_action_m,
            lo: cfg.workspace_min_m,
            hi: cfg.workspace_max_m,
            dmax: cfg.max_deviation_m,
            margin: cfg.constraint_margin_m,
        })
    }

    /// Captures the problem of the coming `Mpc::step` (nominal window,
    /// frames, `x_{-1}`), the same way `Mpc::prepare` does.
    fn capture(
        mpc: &Mpc,
        index: usize,
        current: Vector3<f64>,
        obstacles: &PredictedObstacles,
        u_start: &[f64],
    ) -> Problem {
        let h = mpc.config().horizon_steps + 1;
        let nom = mpc.nominal();
        let last = nom.len() - 1;
        let zeta = (0..h).map(|t| nom[(index + t).min(last)]).collect();
        let basis = (0..h).map(|t| *mpc.frame(index + t)).collect();
        let prev = if index == 0 { 0 } else { (index - 1).min(last) };
        Problem {
            zeta,
            basis,
            prev_dev: current - nom[prev],
            current,
            obstacles: obstacles.clone(),
            u_start: u_start.to_vec(),
            u_sqp: Vec::new(),
            sqp_cost: f64::NAN,
            sqp_ns: 0,
            sides: false,
            front_ns: 0,
            step: 0,
            index,
        }
    }

    fn point(p: &Problem, u: &[f64], t: usize) -> Vector3<f64> {
        p.zeta[t] + p.basis[t].offset(u[2 * t], u[2 * t + 1])
    }

    /// `Mpc::cost`, term for term and in the same order.
    fn cost(&self, p: &Problem, u: &[f64]) -> f64 {
        let obs = &p.obstacles;
        let mut f = 0.0;
        let mut prev = p.prev_dev;
        for t in 0..p.zeta.len() {
            let dev = p.basis[t].offset(u[2 * t], u[2 * t + 1]);
            f += self.wa * dev.norm_squared() + self.ws * (dev - prev).norm_squared();
            prev = dev;
            let x = p.zeta[t] + dev;
            let mut g = 0.0;
            for j in 0..obs.len() {
                let term = &self.terms[obs.class(j)];
                if t == 0 {
                    g += term.value(&x, obs.filtered(j));
                } else {
                    let s = obs.samples(j, t);
                    let mut acc = 0.0;
                    for y in s {
                        acc += term.value(&x, y);
                    }
                    g += acc / s.len() as f64;
                }
            }
            f += g;
        }
        f
    }

    /// Largest violation of the untightened constraints (action, workspace,
    /// deviation), m; 0 when feasible.
    fn violation(&self, p: &Problem, u: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        let mut prev = p.current;
        for t in 0..p.zeta.len() {
            let x = Self::point(p, u, t);
            let a = x - prev;
            prev = x;
            for i in 0..3 {
                worst = worst
                    .max(a[i].abs() - self.amax[i])
                    .max(x[i] - self.hi[i])
                    .max(self.lo[i] - x[i]);
            }
            for c in 0..2 {
                worst = worst.max(u[2 * t + c].abs() - self.dmax);
            }
        }
        worst.max(0.0)
    }
}

/// The SQP's warm start for the coming step, as `Mpc::step` builds it: the
/// previous solution shifted by the index advance (cold zeros when the last
/// step failed or the index jumped), clamped to the deviation box.
fn warm_start(mpc: &Mpc, last_ok: Option<usize>, index: usize, out: &mut [f64]) {
    let n = out.len();
    let h = n / 2;
    let warm = match last_ok {
        Some(last) if index >= last && index - last <= h => index - last,
        _ => h,
    };
    let u = mpc.deviations();
    let dmax = mpc.config().max_deviation_m;
    for (i, v) in out.iter_mut().enumerate() {
        let src = i + 2 * warm;
        *v = if warm == h {
            0.0
        } else if src < n {
            u[src]
        } else {
            u[n - 2 + (i % 2)]
        };
        *v = v.clamp(-dmax, dmax);
    }
}

// --------------------------------------------------------------- COBYLA ----

struct CobylaSettings {
    rhobeg_m: f64,
    xtol_m: f64,
    maxeval: usize,
}

struct CobylaResult {
    ns: u64,
    /// Time inside the objective, ns.
    objective_ns: u64,
    cost: f64,
    evals: usize,
    violation_m: f64,
    failed: bool,
}

type Constraint<'a> = Box<dyn Fn(&[f64], &mut ()) -> f64 + 'a>;

/// COBYLA on `p` from `p.u_start`. Constraints in the crate's convention
/// `c(u) >= 0` (its docs say "negative", its example and its behaviour say
/// non-negative; checked by [`check_cobyla_convention`]); the deviation box
/// is the variable bounds. Only the `minimize` call is timed.
fn solve_cobyla(model: &CostModel, p: &Problem, s: &CobylaSettings) -> CobylaResult {
    let h = p.zeta.len();
    let n = 2 * h;
    let mg = model.margin;
    let mut cons: Vec<Constraint<'_>> = Vec::with_capacity(12 * h);
    for t in 0..h {
        for i in 0..3 {
            let amax = model.amax[i] - mg;
            let action = move |u: &[f64]| {
                let prev = if t == 0 {
                    p.current
                } else {
                    CostModel::point(p, u, t - 1)
                };
                CostModel::point(p, u, t)[i] - prev[i]
            };
            cons.push(Box::new(move |u: &[f64], _: &mut ()| amax - action(u)));
            cons.push(Box::new(move |u: &[f64], _: &mut ()| amax + action(u)));
            let (lo, hi) = (model.lo[i] + mg, model.hi[i] - mg);
            cons.push(Box::new(move |u: &[f64], _: &mut ()| {
                hi - CostModel::point(p, u, t)[i]
            }));
            cons.push(Box::new(move |u: &[f64], _: &mut ()| {
                CostModel::point(p, u, t)[i] - lo
            }));
        }
    }
    let evals = Cell::new(0usize);
    let objective_ns = Cell::new(0u64);
    let objective = |u: &[f64], _: &mut ()| {
        evals.set(evals.get() + 1);
        let t0 = Instant::now();
        let f = model.cost(p, u);
        objective_ns.set(objective_ns.get() + t0.elapsed().as_nanos() as u64);
        f
    };
    let bounds = vec![(-model.dmax, model.dmax); n];
    let tols = cobyla::StopTols {
        xtol_abs: vec![s.xtol_m; n],
        ..cobyla::StopTols::default()
    };
    let t0 = Instant::now();
    let result = cobyla::minimize(
        objective,
        &p.u_start,
        &bounds,
        &cons,
        (),
        s.maxeval,
        cobyla::RhoBeg::All(s.rhobeg_m),
        Some(tols),
    );
    let ns = t0.elapsed().as_nanos() as u64;
    let (x, failed) = match result {
        Ok((_, x, _)) => (x, false),
        Err((_, x, _)) => (x, true),
    };
    CobylaResult {
        ns,
        objective_ns: objective_ns.get(),
        cost: model.cost(p, &x),
        evals: evals.get(),
        violation_m: model.violation(p, &x),
        failed,
    }
}

/// min x^2 s.t. x - 1 >= 0 must end at x = 1: fails loudly if the crate's
/// constraint sign convention is not `c(x) >= 0`.
fn check_cobyla_convention() -> Result<(), String> {
    let cons: Vec<Constraint<'_>> = vec![Box::new(|x: &[f64], _: &mut ()| x[0] - 1.0)];
    let r = cobyla::minimize(
        |x: &[f64], _: &mut ()| x[0] * x[0],
        &[3.0],
        &[(-10.0, 10.0)],
        &cons,
        (),
        1000,
        cobyla::RhoBeg::All(0.5),
        Some(cobyla::StopTols {
            xtol_abs: vec![1e-8],
            ..cobyla::StopTols::default()
        }),
    );
    let x = match r {
        Ok((_, x, _)) | Err((_, x, _)) => x[0],
    };
    if (x - 1.0).abs() > 1e-4 {
        return Err(format!(
            "cobyla constraint convention check: min x^2 s.t. x - 1 >= 0 gave x = {x} (expected 1)"
        ));
    }
    Ok(())
}

#[derive(Default)]
struct Comparison {
    instances: usize,
    sqp_ns: Vec<u64>,
    cobyla_ns: Vec<u64>,
    /// Tracker + Kalman + COBYLA, ns: the paper's TGP with COBYLA.
    total_cobyla_ns: Vec<u64>,
    /// The SQP's costs (real-time iteration, as in the loop).
    sqp: CostTally,
    cobyla_cost_sum: f64,
    with_sides: usize,
    cobyla_evals_sum: usize,
    cobyla_objective_ns: u64,
    cobyla_failed: usize,
    cobyla_max_violation_m: f64,
    cobyla_infeasible: usize,
    sqp_max_violation_m: f64,
    /// Timed step and COBYLA's cost per instance.
    cobyla_costs: Vec<(usize, f64)>,
    /// The same SQP run to convergence (`converged_config`) from the same
    /// start: times, costs, instances no worse than COBYLA.
    conv_ns: Vec<u64>,
    conv: CostTally,
    conv_failed: usize,
}

/// Costs of one solver against COBYLA's on the same instances.
#[derive(Default)]
struct CostTally {
    count: usize,
    cost_sum: f64,
    no_worse: usize,
    worse_max_rel: f64,
}

impl CostTally {
    fn add(&mut self, cost: f64, cobyla_cost: f64) {
        self.count += 1;
        self.cost_sum += cost;
        if no_worse(cost, cobyla_cost) {
            self.no_worse += 1;
        } else {
            self.worse_max_rel = self
                .worse_max_rel
                .max((cost - cobyla_cost) / cobyla_cost.abs().max(1e-12));
        }
    }

    fn mean(&self) -> f64 {
        self.cost_sum / self.count.max(1) as f64
    }

    /// `{prefix}_cost_mean`, `_cost_le_cobyla_fraction` (of `instances`),
    /// `_cost_worse_max_rel`.
    fn put(&self, f: &mut Figures, prefix: &str, instances: usize) {
        f.set(&format!("{prefix}_cost_mean"), self.mean());
        f.set(
            &format!("{prefix}_cost_le_cobyla_fraction"),
            self.no_worse as f64 / instances.max(1) as f64,
        );
        f.set(&format!("{prefix}_cost_worse_max_rel"), self.worse_max_rel);
    }
}

/// The chosen MPC run to convergence: up to the most SQP iterations a
/// config may ask for (20), no real-time-iteration cut-off (it stops at
/// `step_tolerance_m`). It was 25 until `MpcConfig::validate` bounded the
/// count, which made this bench refuse its own config.
fn converged_config(cfg: &MpcConfig) -> MpcConfig {
    MpcConfig {
        sqp_iterations: apprentice_daemon::tgp::mpc::MAX_SQP_ITERATIONS,
        sqp_continue_step_m: 0.0,
        ..cfg.clone()
    }
}

/// `a` no worse than `b` (relative tolerance `COST_REL_TOL`).
fn no_worse(a: f64, b: f64) -> bool {
    a <= b + COST_REL_TOL * b.abs().max(1e-12)
}

/// COBYLA, and the converged SQP `conv` (built with `converged_config`
/// and the run's nominal), on each problem from its warm start.
fn compare(
    model: &CostModel,
    problems: &[Problem],
    s: &CobylaSettings,
    conv: &mut Mpc,
    out: &Out,
    label: &str,
) -> Comparison {
    let mut c = Comparison::default();
    for (i, p) in problems.iter().enumerate() {
        let r = solve_cobyla(model, p, s);
        let t0 = Instant::now();
        let o = conv.step_from(
            &MpcInput {
                index: p.index,
                current_m: p.current,
                obstacles: &p.obstacles,
            },
            &p.u_start,
        );
        c.conv_ns.push(t0.elapsed().as_nanos() as u64);
        match o {
            Some(o) if o.status.is_ok() => c.conv.add(o.cost, r.cost),
            _ => c.conv_failed += 1,
        }
        c.instances += 1;
        c.sqp_ns.push(p.sqp_ns);
        c.cobyla_ns.push(r.ns);
        c.total_cobyla_ns.push(p.front_ns + r.ns);
        c.sqp.add(p.sqp_cost, r.cost);
        c.cobyla_cost_sum += r.cost;
        c.cobyla_costs.push((p.step, r.cost));
        c.with_sides += usize::from(p.sides);
        c.cobyla_evals_sum += r.evals;
        c.cobyla_objective_ns += r.objective_ns;
        c.cobyla_failed += usize::from(r.failed);
        c.cobyla_max_violation_m = c.cobyla_max_violation_m.max(r.violation_m);
        c.cobyla_infeasible += usize::from(r.violation_m > 1e-6);
        c.sqp_max_violation_m = c.sqp_max_violation_m.max(model.violation(p, &p.u_sqp));
        if (i + 1) % 100 == 0 {
            out.say(format!(
                "  {label}: {} / {} COBYLA solves",
                i + 1,
                problems.len()
            ));
        }
    }
    c
}

fn put_comparison(f: &mut Figures, prefix: &str, c: &Comparison) {
    let sqp = SampleStats::of(&c.sqp_ns);
    let cob = SampleStats::of(&c.cobyla_ns);
    f.set(&format!("{prefix}instances"), c.instances);
    f.stats(&format!("{prefix}sqp"), &sqp);
    f.stats(&format!("{prefix}cobyla"), &cob);
    let n = c.instances.max(1) as f64;
    f.set(
        &format!("{prefix}ratio_cobyla_to_sqp_mean"),
        ratio(cob.mean_ns.round() as u64, sqp.mean_ns.round() as u64),
    );
    f.set(
        &format!("{prefix}ratio_cobyla_to_sqp_p99"),
        ratio(cob.p99_ns, sqp.p99_ns),
    );
    c.sqp.put(f, &format!("{prefix}sqp"), c.instances);
    f.set(&format!("{prefix}cobyla_cost_mean"), c.cobyla_cost_sum / n);
    f.set(&format!("{prefix}instances_with_sides"), c.with_sides);
    let conv = SampleStats::of(&c.conv_ns);
    f.stats(&format!("{prefix}sqp_converged"), &conv);
    f.set(
        &format!("{prefix}ratio_cobyla_to_sqp_converged_mean"),
        ratio(cob.mean_ns.round() as u64, conv.mean_ns.round() as u64),
    );
    c.conv
        .put(f, &format!("{prefix}sqp_converged"), c.instances);
    f.set(&format!("{prefix}sqp_converged_failed"), c.conv_failed);
    f.set(
        &format!("{prefix}cobyla_evals_mean"),
        c.cobyla_evals_sum as f64 / n,
    );
    f.set(
        &format!("{prefix}cobyla_objective_time_fraction"),
        ratio(c.cobyla_objective_ns, c.cobyla_ns.iter().sum()),
    );
    f.set(&format!("{prefix}cobyla_failed"), c.cobyla_failed);
    f.set(
        &format!("{prefix}cobyla_max_violation_m"),
        c.cobyla_max_violation_m,
    );
    f.set(
        &format!("{prefix}cobyla_infeasible_instances"),
        c.cobyla_infeasible,
    );
    f.set(
        &format!("{prefix}sqp_max_violation_m"),
        c.sqp_max_violation_m,
    );
}

fn say_comparison(out: &Out, label: &str, c: &Comparison) {
    let n = c.instances.max(1) as f64;
    out.say(SampleStats::of(&c.sqp_ns).line(&format!("{label} SQP")));
    out.say(SampleStats::of(&c.cobyla_ns).line(&format!("{label} COBYLA")));
    out.say(format!(
        "  {label}: cost mean SQP {:.6} COBYLA {:.6}; SQP <= COBYLA (rel {COST_REL_TOL:e}) in {}/{} (worst SQP excess {:.3e} rel); {} with sides; COBYLA {:.0} evals mean ({:.1} % of its time in the objective), {} failed, {} infeasible (max violation {:.2e} m)",
        c.sqp.mean(),
        c.cobyla_cost_sum / n,
        c.sqp.no_worse,
        c.instances,
        c.sqp.worse_max_rel,
        c.with_sides,
        c.cobyla_evals_sum as f64 / n,
        100.0 * c.cobyla_objective_ns as f64 / c.cobyla_ns.iter().sum::<u64>().max(1) as f64,
        c.cobyla_failed,
        c.cobyla_infeasible,
        c.cobyla_max_violation_m
    ));
    out.say(SampleStats::of(&c.conv_ns).line(&format!("{label} SQP converged")));
    out.say(format!(
        "  {label}: SQP run to convergence from the same start: cost mean {:.6}, <= COBYLA in {}/{} (worst excess {:.3e} rel), {} failed",
        c.conv.mean(),
        c.conv.no_worse,
        c.instances,
        c.conv.worse_max_rel,
        c.conv_failed
    ));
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

// ------------------------------------------------------------ ablation ----

/// One iteration's MPC input, for replays.
struct RecordedStep {
    index: usize,
    current: Vector3<f64>,
    /// First obstacle in `Recording::obstacles` and their count.
    first: usize,
    count: usize,
}

/// The MPC inputs of every iteration of the run (warm-up included).
struct Recording {
    samples_per_step: usize,
    steps: Vec<RecordedStep>,
    /// Class id and filtered position per obstacle.
    obstacles: Vec<(usize, Vector3<f64>)>,
    /// Per obstacle its `t_p n_s` predicted samples, step-major.
    samples: Vec<Vector3<f64>>,
}

impl Recording {
    fn with_capacity(steps: usize, samples_per_step: usize) -> Self {
        Self {
            samples_per_step,
            steps: Vec::with_capacity(steps),
            obstacles: Vec::with_capacity(2 * steps),
            samples: Vec::new(),
        }
    }

    fn len(&self) -> usize {
        self.steps.len()
    }

    fn push(&mut self, index: usize, current: Vector3<f64>, obs: &PredictedObstacles) {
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
    fn load(&self, s: usize, obs: &mut PredictedObstacles) -> (usize, Vector3<f64>) {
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
struct ReplayResult {
    stats: SampleStats,
    /// Times of the cycles with and without the two-sided evaluation.
    two_sided: SampleStats,
    one_sided: SampleStats,
    /// Mean cost over the timed steps that produced a plan.
    cost_mean: f64,
    /// Cost per timed step (NaN when the step failed).
    costs: Vec<f64>,
    qp_solves_mean: f64,
    reduced_qp_solves_mean: f64,
    newton_steps_mean: f64,
    active_set_solves_mean: f64,
    active_set_iterations_mean: f64,
    active_set_fallbacks: u64,
    qp_iterations_mean: f64,
    sides: u64,
    failed: u64,
    /// Allocations of the timed steps that reached the system heap, and
    /// those the task pool served (the steps run counted, on the pool's
    /// owner thread).
    heap_allocations: u64,
    pool_allocations: u64,
}

/// The MPC alone with `cfg` on the recorded inputs (closed loop as
/// recorded: the current position is the run's, the warm start its own).
fn replay(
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
    for s in 0..rec.len() {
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
fn replay_all(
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
fn fraction_le_cobyla(costs: &[f64], cobyla: &[(usize, f64)]) -> f64 {
    let n = cobyla.len().max(1) as f64;
    let le = cobyla
        .iter()
        .filter(|&&(i, c)| costs.get(i).is_some_and(|&s| no_worse(s, c)))
        .count();
    le as f64 / n
}

/// The solver choices measured one by one.
#[derive(Clone, Copy)]
enum Choice {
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
    /// The unconstrained Newton step when it satisfies every row.
    NewtonShortcut,
    /// The dual active-set QP method before clarabel.
    ActiveSet,
}

const CHOICES: [(&str, Choice); 7] = [
    ("active_set", Choice::ActiveSet),
    ("qp_tolerances", Choice::QpTolerances),
    ("refinement", Choice::Refinement),
    ("reduced_rows", Choice::ReducedRows),
    ("rti", Choice::Rti),
    ("side_threat", Choice::SideThreat),
    ("newton_shortcut", Choice::NewtonShortcut),
];

/// `cfg` with `choice` taken from `from`.
fn with_choice(cfg: &MpcConfig, choice: Choice, from: &MpcConfig) -> MpcConfig {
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
        Choice::NewtonShortcut => c.newton_shortcut = from.newton_shortcut,
        Choice::ActiveSet => c.active_set_qp = from.active_set_qp,
    }
    c
}

/// The replayed variants: untuned, chosen, each choice left out of the
/// chosen solver and added alone to the untuned one, then sweeps around
/// the chosen values.
fn ablation_variants(chosen: &MpcConfig) -> Vec<(String, MpcConfig)> {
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
    let world_cfg = scene(args.seed)?;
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
    let mcfg = mpc_config(horizon, nom.len());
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
    for k in 0..steps_total {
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
    for k in 0..args.scaling_iterations {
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
