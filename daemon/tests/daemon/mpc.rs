//! Behaviour of the cotangent-space MPC (paper 002, eq. 5-7): exactness
//! without obstacles, clearance and return to the nominal, both-sides
//! choice, bounds under randomised scenarios, the exact QP paths (Newton
//! step, dual active set) against clarabel, warm start, allocations, and
//! printed timings (`--nocapture`; no timing asserts).

use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};

use apprentice_daemon::tgp::mpc::{
    Mpc, MpcConfig, MpcInput, MpcStatus, ObstacleClass, ObstacleDims, PredictedObstacles,
    QpTolerances, clearance_m,
};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

// The crate's counting allocator; each test thread reads its own count.

/// Runs `f`, counting its heap allocations on this thread when `on`.
fn counted<R>(on: bool, f: impl FnOnce() -> R) -> R {
    if on { count_allocations_in(f) } else { f() }
}

// ---- scenario helpers ----

const SIGMA_M: f64 = 0.04;
const ATTRACTION: f64 = 100.0;
/// Weight giving a 0.10 m clearance: w = 2 w_a sigma^2 exp(d^2 / (2 sigma^2)).
fn weight_for_clearance(d: f64) -> f64 {
    2.0 * ATTRACTION * SIGMA_M * SIGMA_M * (d * d / (2.0 * SIGMA_M * SIGMA_M)).exp()
}

fn planar_class() -> ObstacleClass {
    ObstacleClass::isotropic(ObstacleDims::Planar, SIGMA_M, weight_for_clearance(0.10))
}

fn config() -> MpcConfig {
    MpcConfig {
        attraction_per_m2: ATTRACTION,
        ..MpcConfig::default()
    }
}

/// `config()` with clarabel solving every QP that has a gradient.
fn clarabel_config() -> MpcConfig {
    MpcConfig {
        newton_shortcut: false,
        active_set_qp: false,
        ..config()
    }
}

/// Straight line along +x at y = 0, z = 0.2: 0.2 m/s at 20 ms (4 mm per
/// sample) from x = -0.4 to 0.4, with a 10-sample rest at both ends.
fn straight_nominal() -> Vec<Vector3<f64>> {
    let mut v = vec![Vector3::new(-0.4, 0.0, 0.2); 10];
    for i in 0..=200 {
        v.push(Vector3::new(-0.4 + 0.004 * i as f64, 0.0, 0.2));
    }
    v.extend(std::iter::repeat_n(Vector3::new(0.4, 0.0, 0.2), 10));
    v
}

struct Run {
    executed: Vec<Vector3<f64>>,
    statuses: Vec<MpcStatus>,
    sides: usize,
    sqp: u64,
    /// Most SQP iterations of one two-sided cycle.
    sqp_two_sided_max: u32,
    /// clarabel interior-point and dual active-set iterations.
    qp_iters: u64,
    active_set_iters: u64,
    cost: f64,
}

/// Closed loop: each cycle's first planned point becomes the next current
/// position. `obstacles(k, buf)` fills the buffer for cycle k.
fn run(
    mpc: &mut Mpc,
    cycles: usize,
    cold: bool,
    mut obstacles: impl FnMut(usize, &mut PredictedObstacles),
) -> Run {
    let mut buf = mpc.obstacle_buffer(10);
    let mut current = mpc.nominal()[0];
    let mut r = Run {
        executed: Vec::new(),
        statuses: Vec::new(),
        sides: 0,
        sqp: 0,
        sqp_two_sided_max: 0,
        qp_iters: 0,
        active_set_iters: 0,
        cost: 0.0,
    };
    for k in 0..cycles {
        obstacles(k, &mut buf);
        if cold {
            mpc.reset();
        }
        let out = mpc.step(&MpcInput {
            index: k,
            current_m: current,
            obstacles: &buf,
        });
        r.statuses.push(out.status);
        r.sides += out.sides_evaluated as usize;
        r.sqp += out.sqp_iterations as u64;
        if out.sides_evaluated {
            r.sqp_two_sided_max = r.sqp_two_sided_max.max(out.sqp_iterations);
        }
        r.qp_iters += out.qp_iterations as u64;
        r.active_set_iters += out.active_set_iterations as u64;
        if out.status.is_ok() {
            r.cost += out.cost;
        }
        current = mpc.plan()[0];
        r.executed.push(current);
    }
    r
}

fn static_obstacle(p: Vector3<f64>) -> impl FnMut(usize, &mut PredictedObstacles) {
    move |_, buf| {
        buf.clear();
        buf.push(0, p).unwrap();
    }
}

fn planar_dist(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.xy() - b.xy()).norm()
}

// ---- tests ----

#[test]
fn without_obstacles_the_plan_is_the_nominal_trajectory() {
    let mut mpc = Mpc::new(config(), &[planar_class()]).unwrap();
    let nominal = straight_nominal();
    mpc.set_nominal(&nominal).unwrap();
    let buf = mpc.obstacle_buffer(10);
    let mut current = nominal[0];
    for k in 0..nominal.len() + 5 {
        let out = mpc.step(&MpcInput {
            index: k,
            current_m: current,
            obstacles: &buf,
        });
        assert!(out.status.is_ok(), "{k}: {:?}", out.status);
        for (t, p) in mpc.plan().iter().enumerate() {
            let want = nominal[(k + t).min(nominal.len() - 1)];
            assert!((p - want).norm() <= 1e-9, "k {k} t {t}: {p} vs {want}");
        }
        current = mpc.plan()[0];
    }
}

#[test]
fn a_static_obstacle_near_the_path_causes_a_local_deviation_that_keeps_the_clearance() {
    let d_star = clearance_m(SIGMA_M, planar_class().weight, ATTRACTION).unwrap();
    assert!((d_star - 0.10).abs() < 1e-12);
    let mut mpc = Mpc::new(config(), &[planar_class()]).unwrap();
    let nominal = straight_nominal();
    mpc.set_nominal(&nominal).unwrap();
    let obstacle = Vector3::new(0.0, -0.02, 0.0);
    let r = run(
        &mut mpc,
        nominal.len() + 20,
        false,
        static_obstacle(obstacle),
    );
    assert!(r.statuses.iter().all(|s| s.is_ok()));
    let min_d = r
        .executed
        .iter()
        .map(|p| planar_dist(p, &obstacle))
        .fold(f64::INFINITY, f64::min);
    let max_dev = r.executed.iter().map(|p| p.y.abs()).fold(0.0, f64::max);
    println!(
        "static obstacle: clearance d* = {d_star:.4} m, min distance {min_d:.4} m, max deviation {max_dev:.4} m"
    );
    assert!(min_d >= 0.9 * d_star, "min distance {min_d}");
    assert!(max_dev <= 1.2 * d_star, "max deviation {max_dev}");
    // Deviates away from the obstacle (it is at y < 0).
    assert!(r.executed.iter().all(|p| p.y > -1e-6));
    // Local: on the nominal well before the obstacle, back on it well after.
    for (k, p) in r.executed.iter().enumerate() {
        let n = nominal[k.min(nominal.len() - 1)];
        let far = (n.x - obstacle.x).abs() > 0.3;
        if far {
            assert!((p - n).norm() < 1e-4, "k {k}: deviation {}", (p - n).norm());
        }
    }
}

/// The straight nominal past a static obstacle exactly on it (at the
/// origin), closed loop: the run, the nominal and the smallest planar
/// distance to the obstacle.
fn on_path_run(cfg: MpcConfig) -> (Run, Vec<Vector3<f64>>, f64) {
    let mut mpc = Mpc::new(cfg, &[planar_class()]).unwrap();
    let nominal = straight_nominal();
    mpc.set_nominal(&nominal).unwrap();
    let obstacle = Vector3::new(0.0, 0.0, 0.0);
    let r = run(
        &mut mpc,
        nominal.len() + 20,
        false,
        static_obstacle(obstacle),
    );
    let min_d = r
        .executed
        .iter()
        .map(|p| planar_dist(p, &obstacle))
        .fold(f64::INFINITY, f64::min);
    (r, nominal, min_d)
}

#[test]
fn an_obstacle_exactly_on_the_path_is_passed_on_one_side_without_stalling() {
    let d_star = 0.10;
    for both_sides in [true, false] {
        let (r, nominal, min_d) = on_path_run(MpcConfig {
            both_sides,
            ..config()
        });
        println!(
            "on-path obstacle, both_sides = {both_sides}: min distance {min_d:.4} m, two-sided evaluations {}",
            r.sides
        );
        if both_sides {
            assert!(r.statuses.iter().all(|s| s.is_ok()));
            assert!(r.sides >= 1);
            assert!(min_d >= 0.9 * d_star, "min distance {min_d}");
            // One side only: no flip-flopping once deviated.
            let side: Vec<f64> = r
                .executed
                .iter()
                .filter(|p| p.y.abs() > 1e-3)
                .map(|p| p.y.signum())
                .collect();
            assert!(!side.is_empty() && side.iter().all(|s| *s == side[0]));
            // Passed and back on the nominal at the end.
            let end = r.executed.last().unwrap();
            assert!((end - nominal.last().unwrap()).norm() < 1e-4);
        } else {
            // The saddle: the gradient in the normal plane vanishes, the
            // plan drives straight through the obstacle.
            assert!(min_d < 0.5 * d_star, "without both sides: {min_d}");
        }
    }
}

/// The two-sided evaluation probes each candidate with one SQP iteration and
/// gives only the winner the rest of the budget: in the on-path scene it
/// takes the same side, keeps the clearance and ends on the nominal, with at
/// most 4 + (budget - 1) iterations in a cycle, where giving every
/// candidate the whole budget takes more.
#[test]
fn probing_the_side_candidates_bounds_the_two_sided_cycle_and_keeps_the_choice() {
    let d_star = 0.10;
    let budget = 3;
    let mut runs = Vec::new();
    for probe in [0, 1] {
        let cfg = MpcConfig {
            sqp_iterations: budget,
            // Every candidate runs its budget unless it converges.
            sqp_continue_step_m: 0.0,
            side_probe_iterations: probe,
            ..config()
        };
        let (r, nominal, min_d) = on_path_run(cfg);
        assert!(r.statuses.iter().all(|s| s.is_ok()), "probe {probe}");
        assert!(r.sides >= 1, "probe {probe}");
        assert!(min_d >= 0.9 * d_star, "probe {probe}: min distance {min_d}");
        let end = r.executed.last().unwrap();
        assert!(
            (end - nominal.last().unwrap()).norm() < 1e-4,
            "probe {probe}"
        );
        let side = r
            .executed
            .iter()
            .find(|p| p.y.abs() > 1e-3)
            .map(|p| p.y.signum())
            .unwrap();
        println!(
            "probe {probe}: two-sided cycles {}, most SQP iterations in one {}, all cycles {}, min distance {min_d:.4} m, side {side}",
            r.sides, r.sqp_two_sided_max, r.sqp
        );
        runs.push((r, side));
    }
    let (whole, probed) = (&runs[0], &runs[1]);
    // At most four candidates of one iteration, then the winner's rest.
    let probe = 1;
    let bound = 4 * probe + (budget - probe);
    assert!(probed.0.sqp_two_sided_max as usize <= bound);
    assert!(whole.0.sqp_two_sided_max > probed.0.sqp_two_sided_max);
    assert_eq!(whole.1, probed.1, "the side taken");
}

/// A smooth random 3-D nominal and moving obstacles with noisy predictions.
struct RandomScenario {
    nominal: Vec<Vector3<f64>>,
    start: Vec<Vector3<f64>>,
    vel: Vec<Vector3<f64>>,
    rng: ChaCha8Rng,
}

impl RandomScenario {
    fn new(seed: u64, n_obstacles: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let a = Vector3::new(
            rng.random_range(-0.4..-0.2),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.1..0.3),
        );
        let b = Vector3::new(
            rng.random_range(0.2..0.4),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.1..0.3),
        );
        let bump = Vector3::new(
            0.0,
            rng.random_range(-0.1..0.1),
            rng.random_range(0.0..0.15),
        );
        let len = 150 + rng.random_range(0..100);
        let mut nominal = vec![a; 5];
        for i in 0..=len {
            let s = i as f64 / len as f64;
            let sm = s * s * (3.0 - 2.0 * s);
            nominal.push(a + (b - a) * sm + bump * (std::f64::consts::PI * s).sin());
        }
        nominal.extend(std::iter::repeat_n(b, 5));
        let mut start = Vec::new();
        let mut vel = Vec::new();
        for _ in 0..n_obstacles {
            let k = rng.random_range(0..nominal.len());
            let target = nominal[k];
            let from = target
                + Vector3::new(
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                    0.0,
                );
            let speed_m_step = rng.random_range(0.0..0.3) * 0.02;
            let dir = (target - from).xy();
            let v = if dir.norm() > 1e-9 {
                dir.normalize() * speed_m_step
            } else {
                nalgebra::Vector2::zeros()
            };
            start.push(Vector3::new(from.x, from.y, 0.0));
            vel.push(Vector3::new(v.x, v.y, 0.0));
        }
        Self {
            nominal,
            start,
            vel,
            rng,
        }
    }

    /// Constant-velocity prediction with samples N(y_hat_t, sigma_t),
    /// sigma_t = sigma_a t + sigma_b (paper 002, eq. 7).
    fn fill(&mut self, k: usize, buf: &mut PredictedObstacles) {
        buf.clear();
        let (sa, sb) = (0.002, 0.005);
        for j in 0..self.start.len() {
            let y0 = self.start[j] + self.vel[j] * k as f64;
            let idx = buf.push(0, y0).unwrap();
            for t in 1..=buf.horizon_steps() {
                let mean = y0 + self.vel[j] * t as f64;
                let noise = Normal::new(0.0, sa * t as f64 + sb).unwrap();
                for s in buf.samples_mut(idx, t) {
                    *s = mean
                        + Vector3::new(
                            noise.sample(&mut self.rng),
                            noise.sample(&mut self.rng),
                            0.0,
                        );
                }
            }
        }
    }
}

#[test]
fn step_from_the_shifted_previous_solution_reproduces_step() {
    // `step_from` (the bench's re-solve of a recorded problem) given the
    // warm start `step` builds itself: the same plan and cost, bit for bit.
    let nominal = straight_nominal();
    let mut a = Mpc::new(config(), &[planar_class()]).unwrap();
    let mut b = Mpc::new(config(), &[planar_class()]).unwrap();
    a.set_nominal(&nominal).unwrap();
    b.set_nominal(&nominal).unwrap();
    let mut buf = a.obstacle_buffer(10);
    let mut obstacle = static_obstacle(Vector3::new(0.0, 0.03, 0.0));
    let mut current = nominal[0];
    let mut deviated = false;
    for k in 0..150 {
        obstacle(k, &mut buf);
        let prev = a.deviations().to_vec();
        let n = prev.len();
        let warm: Vec<f64> = (0..n)
            .map(|i| match (k, i + 2 < n) {
                (0, _) => 0.0,
                (_, true) => prev[i + 2],
                (_, false) => prev[n - 2 + i % 2],
            })
            .collect();
        let input = MpcInput {
            index: k,
            current_m: current,
            obstacles: &buf,
        };
        let oa = a.step(&input);
        let ob = b.step_from(&input, &warm).unwrap();
        assert!(oa.status.is_ok(), "step {k}: {:?}", oa.status);
        assert_eq!(oa.cost.to_bits(), ob.cost.to_bits(), "step {k}");
        assert_eq!(a.plan(), b.plan(), "step {k}");
        deviated |= a.deviations().iter().any(|u| u.abs() > 0.01);
        current = a.plan()[0];
    }
    assert!(deviated, "the obstacle never bent the plan");
    let input = MpcInput {
        index: 0,
        current_m: current,
        obstacles: &buf,
    };
    assert!(b.step_from(&input, &[0.0; 3]).is_none());
}

#[test]
fn bounds_hold_in_randomised_scenarios() {
    let mut total = 0usize;
    let mut failed = 0usize;
    let mut worst_action: f64 = 0.0;
    for seed in 0..12u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
        let amax = Vector3::new(
            rng.random_range(0.006..0.012),
            rng.random_range(0.006..0.012),
            rng.random_range(0.006..0.012),
        );
        // Odd seeds: clarabel for every QP; even: the exact paths.
        let base = if seed % 2 == 1 {
            clarabel_config()
        } else {
            config()
        };
        let cfg = MpcConfig {
            max_action_m: amax,
            workspace_min_m: Vector3::new(-0.45, -0.38, 0.05),
            workspace_max_m: Vector3::new(0.45, 0.38, 0.42),
            sqp_iterations: 1 + (seed as usize / 2 % 2),
            ..base
        };
        let mut mpc = Mpc::new(cfg.clone(), &[planar_class()]).unwrap();
        let mut sc = RandomScenario::new(seed, 1 + seed as usize % 4);
        mpc.set_nominal(&sc.nominal).unwrap();
        let cycles = sc.nominal.len() + 10;
        let r = run(&mut mpc, cycles, false, |k, buf| sc.fill(k, buf));
        let mut prev = sc.nominal[0];
        for (k, (p, s)) in r.executed.iter().zip(&r.statuses).enumerate() {
            total += 1;
            failed += !s.is_ok() as usize;
            for i in 0..3 {
                assert!(
                    p[i] >= cfg.workspace_min_m[i] && p[i] <= cfg.workspace_max_m[i],
                    "seed {seed} k {k}: {p}"
                );
                let a = (p[i] - prev[i]).abs();
                worst_action = worst_action.max(a / amax[i]);
                assert!(
                    a <= amax[i],
                    "seed {seed} k {k} axis {i}: action {a} > {}",
                    amax[i]
                );
            }
            prev = *p;
        }
    }
    println!(
        "randomised: {total} cycles, {failed} failed (held last good plan), worst action / bound = {worst_action:.6}"
    );
    assert!(failed * 20 < total, "too many failures: {failed}/{total}");
}

#[test]
fn warm_start_needs_fewer_iterations_than_cold_start() {
    // Iterations, not time: speed is the bench's (`tgp`, ablation_rti_*).
    // Measured 2026-12-24: converged, warm 358 SQP / 0 active-set against
    // cold 849 / 2720; real-time, warm 257 / 0 against cold 425 / 1732.
    let nominal = straight_nominal();
    let obstacle = Vector3::new(0.0, -0.02, 0.0);
    for (label, iters, continue_m, cost_rel) in [
        ("converged (<= 10 SQP)", 10usize, 0.0, 1e-6),
        (
            "real-time (1 SQP, a 2nd after a step > 2 mm)",
            2,
            2e-3,
            1e-3,
        ),
    ] {
        let mut runs = Vec::new();
        for cold in [false, true] {
            let mut mpc = Mpc::new(
                MpcConfig {
                    sqp_iterations: iters,
                    sqp_continue_step_m: continue_m,
                    ..config()
                },
                &[planar_class()],
            )
            .unwrap();
            mpc.set_nominal(&nominal).unwrap();
            runs.push(run(
                &mut mpc,
                nominal.len(),
                cold,
                static_obstacle(obstacle),
            ));
        }
        let (warm, cold) = (&runs[0], &runs[1]);
        println!(
            "{label}: warm SQP {} active-set {}, cold SQP {} active-set {}, cost {:.5} / {:.5}",
            warm.sqp, warm.active_set_iters, cold.sqp, cold.active_set_iters, warm.cost, cold.cost
        );
        assert!(
            warm.sqp < cold.sqp,
            "{label}: SQP {} vs {}",
            warm.sqp,
            cold.sqp
        );
        assert!(
            warm.active_set_iters < cold.active_set_iters,
            "{label}: active set {} vs {}",
            warm.active_set_iters,
            cold.active_set_iters
        );
        // The same plans: warm starting changes the work, not the answer.
        assert!(
            (warm.cost - cold.cost).abs() <= cost_rel * cold.cost,
            "{label}: cost {} vs {}",
            warm.cost,
            cold.cost
        );
    }
}

/// Same problems (inputs of a closed loop run with the default solver) for
/// both solvers, each with its own warm start: the exact QP paths reach
/// clarabel's cost (clarabel stops at its tolerances).
#[test]
fn the_exact_qp_paths_reach_clarabels_cost_on_the_same_problems() {
    let (mut sum_exact, mut sum_clarabel, mut cycles, mut worse) = (0.0, 0.0, 0usize, 0usize);
    let (mut newton, mut active_set, mut fallbacks, mut solves) = (0u64, 0u64, 0u64, 0u64);
    for seed in 0..6u64 {
        let mut exact = Mpc::new(config(), &[planar_class()]).unwrap();
        let mut reference = Mpc::new(clarabel_config(), &[planar_class()]).unwrap();
        let mut sc = RandomScenario::new(300 + seed, 1 + seed as usize % 3);
        exact.set_nominal(&sc.nominal).unwrap();
        reference.set_nominal(&sc.nominal).unwrap();
        let mut buf = exact.obstacle_buffer(10);
        let mut current = sc.nominal[0];
        for k in 0..sc.nominal.len() {
            sc.fill(k, &mut buf);
            let input = MpcInput {
                index: k,
                current_m: current,
                obstacles: &buf,
            };
            let a = exact.step(&input);
            let b = reference.step(&input);
            assert!(a.status.is_ok() && b.status.is_ok(), "seed {seed} k {k}");
            newton += u64::from(a.newton_steps);
            active_set += u64::from(a.active_set_solves);
            fallbacks += u64::from(a.active_set_fallbacks);
            solves += u64::from(b.qp_solves);
            sum_exact += a.cost;
            sum_clarabel += b.cost;
            cycles += 1;
            worse += usize::from(a.cost > b.cost * (1.0 + 1e-6) + 1e-9);
            current = exact.plan()[0];
        }
    }
    println!(
        "exact paths vs clarabel over {cycles} cycles: summed cost {sum_exact:.6} vs {sum_clarabel:.6}, \
         worse in {worse}; {newton} Newton steps, {active_set} active-set solves, {fallbacks} \
         fallbacks; clarabel {solves} solves"
    );
    assert!(
        active_set > 100 && newton > 100,
        "the exact paths were not exercised"
    );
    assert!((sum_exact - sum_clarabel).abs() <= 1e-4 * sum_clarabel);
    // Different warm starts may pick different local minima now and then.
    assert!(
        worse * 50 <= cycles,
        "worse than clarabel in {worse} of {cycles} cycles"
    );
}

#[test]
fn steady_state_step_does_not_allocate() {
    for (label, cfg) in [("default", config()), ("clarabel", clarabel_config())] {
        let mut mpc = Mpc::new(cfg, &[planar_class()]).unwrap();
        let mut sc = RandomScenario::new(7, 3);
        mpc.set_nominal(&sc.nominal).unwrap();
        let mut buf = mpc.obstacle_buffer(10);
        let mut current = sc.nominal[0];
        let mut per_step = Vec::with_capacity(400);
        let cycles = sc.nominal.len().min(400);
        for k in 0..cycles {
            sc.fill(k, &mut buf);
            let a0 = thread_heap_allocations();
            let out = counted(true, || {
                mpc.step(&MpcInput {
                    index: k,
                    current_m: current,
                    obstacles: &buf,
                })
            });
            let n = thread_heap_allocations() - a0;
            per_step.push((n, out.qp_solves, out.active_set_solves));
            current = mpc.plan()[0];
        }
        let total: u64 = per_step.iter().map(|(n, _, _)| n).sum();
        let solves: u32 = per_step.iter().map(|(_, s, _)| s).sum();
        let active_set: u32 = per_step.iter().map(|(_, _, a)| a).sum();
        let no_solve: u64 = per_step
            .iter()
            .filter(|(_, s, _)| *s == 0)
            .map(|(n, _, _)| n)
            .sum();
        println!(
            "allocations, {label}: {total} over {cycles} steps with {solves} clarabel solves and \
             {active_set} active-set solves ({no_solve} in steps without a clarabel solve)"
        );
        // This crate's code allocates nothing, from the first step on
        // (clarabel's set-up solve in `Mpc::new` built its timer maps).
        // clarabel 0.11.1's `solve` makes exactly one allocation per call:
        // `Info::reset` -> `Timers::reset_timer("solve")` clears the "solve"
        // timer's children, dropping the nested "IP iteration" timer and
        // its HashMap, and the first `timeit!` inside the IP loop ("scale
        // cones") re-creates that map's table (src/timers/timers.rs,
        // `SubTimersMap::start_subtimer`). There is no setting or feature to
        // disable the timers; the task thread's pool serves it
        // (`rt::alloc_counter::claim_task_pool`, tests/task_step_alloc.rs).
        assert_eq!(no_solve, 0, "allocations outside the clarabel solves");
        assert_eq!(
            total, solves as u64,
            "more than clarabel's one allocation per solve"
        );
        if label == "clarabel" {
            assert!(solves > 100);
        } else {
            assert!(active_set > 10);
        }
    }
}

#[test]
fn random_scenarios_solve_without_failure_at_every_tolerance_and_the_tolerances_agree() {
    // Failures and costs, not time: speed is the bench's (`tgp`,
    // ablation_*).
    let cycles = 1000;
    for n_obs in [1usize, 2, 5, 10] {
        let mut mpc = Mpc::new(config(), &[planar_class()]).unwrap();
        let mut sc = RandomScenario::new(42 + n_obs as u64, n_obs);
        // Loop the nominal back and forth to get 1000 cycles.
        let mut nominal = sc.nominal.clone();
        let back: Vec<_> = nominal.iter().rev().copied().collect();
        while nominal.len() < cycles + 20 {
            nominal.extend_from_slice(&back);
            nominal.extend_from_slice(&sc.nominal);
        }
        mpc.set_nominal(&nominal).unwrap();
        let r = run(&mut mpc, cycles, false, |k, buf| {
            // Obstacles keep moving: restart their sweep every 200 cycles.
            sc.fill(k % 200, buf)
        });
        let fails = r.statuses.iter().filter(|s| !s.is_ok()).count();
        println!(
            "{n_obs:2} obstacles, t_p = 15, n_s = 10: two-sided cycles {}, failed {fails}",
            r.sides
        );
        assert_eq!(fails, 0, "{n_obs} obstacles");
    }
    // clarabel's tolerances (every QP by clarabel): same scenario, four
    // settings; the margin twice the feasibility tolerance. The bench `tgp`
    // measures every setting on the pipeline's problems (`ablation_*`).
    let mut costs = Vec::new();
    for (label, tol) in [
        (
            "clarabel defaults 1e-8",
            QpTolerances {
                gap_abs: 1e-8,
                gap_rel: 1e-8,
                feas: 1e-8,
                max_iter: 200,
                refinement_steps: 10,
                ..QpTolerances::default()
            },
        ),
        (
            "untuned 1e-7/1e-6/1e-7, refinement 10",
            QpTolerances::untuned(),
        ),
        (
            "chosen 1e-7/1e-6/1e-7, refinement off",
            QpTolerances::default(),
        ),
        (
            "loose 1e-5/1e-4/1e-5, refinement off",
            QpTolerances {
                gap_abs: 1e-5,
                gap_rel: 1e-4,
                feas: 1e-5,
                ..QpTolerances::default()
            },
        ),
    ] {
        let mut mpc = Mpc::new(
            MpcConfig {
                qp: tol,
                constraint_margin_m: (2.0 * tol.feas).max(1e-6),
                ..clarabel_config()
            },
            &[planar_class()],
        )
        .unwrap();
        let mut sc = RandomScenario::new(5, 5);
        mpc.set_nominal(&sc.nominal).unwrap();
        let n = sc.nominal.len();
        let r = run(&mut mpc, n, false, |k, buf| sc.fill(k, buf));
        let fails = r.statuses.iter().filter(|s| !s.is_ok()).count();
        println!(
            "tolerances {label}: QP iterations {}, summed cost {:.6}, failed {fails}",
            r.qp_iters, r.cost
        );
        assert_eq!(fails, 0, "{label}");
        costs.push((label, r.cost));
    }
    // Measured 2026-12-24: 3271.326105 (1e-8), .326019, .326026 (chosen),
    // .595488 (loose): the chosen setting is the 1e-8 answer to 1e-7, the
    // loose one to 1e-4.
    let reference = costs[0].1;
    for (label, cost, rel) in [
        (costs[1].0, costs[1].1, 1e-6),
        (costs[2].0, costs[2].1, 1e-6),
        (costs[3].0, costs[3].1, 1e-3),
    ] {
        assert!(
            (cost - reference).abs() <= rel * reference,
            "{label}: summed cost {cost} vs {reference} at 1e-8"
        );
    }
}
