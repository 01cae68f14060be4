//! Behaviour of the differential IK step and the offline solver on the
//! built-in Panda and UR5 models: convergence to random reachable targets,
//! limits and finiteness on every step, unreachable and singular targets.
//!
//! Run with `--nocapture` to see the measured convergence figures.

use std::f64::consts::FRAC_PI_2;

use apprentice_daemon::ik::{self, DiffIk, IkConfig, IkOutput, IkTarget, SolveOptions};
use apprentice_daemon::robot::{JointVector, RobotModel};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shm_schemas::ik_flags;

const POSITION_TOL_M: f64 = 1e-4;
const ORIENTATION_TOL_DEG: f64 = 0.1;
const MAX_TICKS: usize = 5000;

fn model(name: &str) -> RobotModel {
    RobotModel::builtin(name).expect("built-in robot model")
}

fn joints(values: &[f64]) -> JointVector {
    let mut q = JointVector::zeros();
    q.rows_mut(0, values.len()).copy_from_slice(values);
    q
}

fn panda_home() -> JointVector {
    joints(&apprentice_daemon::robot::PANDA_READY_RAD)
}

fn ur5_home() -> JointVector {
    joints(&[0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0])
}

/// Uniform within the limits shrunk by `shrink` of the range at each end.
fn random_q(rng: &mut ChaCha8Rng, m: &RobotModel, shrink: f64) -> JointVector {
    let mut q = JointVector::zeros();
    for i in 0..m.joint_count() {
        let (lo, hi) = (m.limits.lower_rad[i], m.limits.upper_rad[i]);
        let d = shrink * (hi - lo);
        q[i] = rng.random_range(lo + d..hi - d);
    }
    q
}

/// Independent pose error: (distance m, rotation angle deg).
fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let p = (a.translation.vector - b.translation.vector).norm();
    let o = a.rotation.angle_to(&b.rotation).to_degrees();
    (p, o)
}

/// Every step: finite, inside the position limits, within the velocity
/// limits, `q_next = q + qd dt`, unused slots zero.
fn assert_step_valid(m: &RobotModel, cfg: &IkConfig, q: &JointVector, out: &IkOutput) {
    let n = m.joint_count();
    for i in 0..n {
        let (qn, qd) = (out.q_rad[i], out.qd_rad_s[i]);
        assert!(
            qn.is_finite() && qd.is_finite(),
            "non-finite output {out:?}"
        );
        assert!(
            qn >= m.limits.lower_rad[i] && qn <= m.limits.upper_rad[i],
            "joint {i} at {qn} outside [{}, {}]",
            m.limits.lower_rad[i],
            m.limits.upper_rad[i]
        );
        let vmax = m.limits.velocity_rad_s[i] * cfg.velocity_limit_scale;
        assert!(
            qd.abs() <= vmax * (1.0 + 1e-9),
            "joint {i} velocity {qd} > {vmax}"
        );
        assert!(
            (qn - (q[i] + qd * cfg.dt_s)).abs() <= 1e-9,
            "q_next != q + qd dt on joint {i}"
        );
    }
    for i in n..out.q_rad.len() {
        assert_eq!(out.q_rad[i], 0.0);
        assert_eq!(out.qd_rad_s[i], 0.0);
    }
}

/// Steps toward a fixed target until FK of the commanded q is within the
/// tolerances; returns the tick count, or None.
fn converge(
    m: &RobotModel,
    ik: &mut DiffIk,
    q0: &JointVector,
    goal: &Isometry3<f64>,
    posture: Option<JointVector>,
) -> Option<usize> {
    let cfg = *ik.config();
    let target = IkTarget {
        posture_rad: posture,
        ..IkTarget::pose(*goal)
    };
    let mut q = *q0;
    for tick in 0..MAX_TICKS {
        let (p, o) = pose_distance(&m.fk(&q), goal);
        if p < POSITION_TOL_M && o < ORIENTATION_TOL_DEG {
            return Some(tick);
        }
        let out = ik.step(&q, &target);
        assert_step_valid(m, &cfg, &q, &out);
        q = out.q_rad;
    }
    None
}

/// Posture reference of a trial.
#[derive(Clone, Copy, PartialEq)]
enum Posture {
    /// The IK's default (joint-range midpoint).
    Default,
    /// What the daemon does: the offline `solve` solution for the goal,
    /// seeded from the start configuration, as the null-space reference.
    FromSolve,
}

fn convergence_fraction(
    name: &str,
    home: &JointVector,
    trials: usize,
    seed: u64,
    posture: Posture,
) -> f64 {
    let m = model(name);
    let mut ik = DiffIk::new(&m, IkConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ticks = Vec::new();
    for _ in 0..trials {
        let goal = m.fk(&random_q(&mut rng, &m, 0.05));
        let reference = match posture {
            Posture::Default => None,
            Posture::FromSolve => Some(
                ik::solve(&m, &goal, home, &SolveOptions::default())
                    .expect("a reachable goal has a solution"),
            ),
        };
        if let Some(t) = converge(&m, &mut ik, home, &goal, reference) {
            ticks.push(t);
        }
    }
    // The one percentile implementation (its values are ticks here, not ns).
    let mut hist = apprentice_daemon::rt::stats::LatencyHistogram::new();
    for t in &ticks {
        hist.record(*t as u64);
    }
    let fraction = ticks.len() as f64 / trials as f64;
    println!(
        "{name} ({}): RT step converged {}/{trials} = {:.3} (< {POSITION_TOL_M} m, < {ORIENTATION_TOL_DEG} deg, \
         {MAX_TICKS} ticks max); ticks median {} p95 {} max {}",
        if posture == Posture::Default {
            "default posture"
        } else {
            "posture from solve"
        },
        ticks.len(),
        fraction,
        hist.quantile_ns(0.5),
        hist.quantile_ns(0.95),
        hist.summary().max_ns,
    );
    fraction
}

#[test]
fn panda_rt_step_converges_to_most_random_reachable_targets() {
    let fraction = convergence_fraction("panda", &panda_home(), 200, 1, Posture::Default);
    assert!(fraction >= 0.8, "converged fraction {fraction}");
}

#[test]
fn panda_rt_step_with_the_solved_posture_converges_at_least_as_often() {
    // The daemon checks reachability with `solve` and sends the solution as
    // the null-space posture. Measured: 0.85 against 0.83 with the default
    // posture; the remaining misses are wrist-limit minima that the 1-D
    // null space cannot leave.
    let default = convergence_fraction("panda", &panda_home(), 200, 1, Posture::Default);
    let solved = convergence_fraction("panda", &panda_home(), 200, 1, Posture::FromSolve);
    assert!(
        solved >= default,
        "solved posture {solved} < default {default}"
    );
    assert!(solved >= 0.8, "converged fraction {solved}");
}

#[test]
fn ur5_rt_step_converges_to_most_random_reachable_targets() {
    let fraction = convergence_fraction("ur5", &ur5_home(), 100, 2, Posture::Default);
    assert!(fraction >= 0.75, "converged fraction {fraction}");
}

fn unreachable_target_is_approached_safely(name: &str, home: &JointVector) {
    let m = model(name);
    let cfg = IkConfig::default();
    let mut ik = DiffIk::new(&m, cfg);
    let start = m.fk(home);
    let mut goal = start;
    goal.translation.vector += Vector3::new(2.0, 0.5, 0.3);
    let target = IkTarget::pose(goal);
    let d0 = (goal.translation.vector - start.translation.vector).norm();
    let mut q = *home;
    let mut flagged = false;
    for _ in 0..MAX_TICKS {
        let out = ik.step(&q, &target);
        assert_step_valid(&m, &cfg, &q, &out);
        flagged |= out.flags & ik_flags::TARGET_NOT_REACHED != 0;
        q = out.q_rad;
    }
    let d1 = (goal.translation.vector - m.fk(&q).translation.vector).norm();
    println!("{name}: unreachable target distance {d0:.3} m -> {d1:.3} m");
    assert!(flagged, "TARGET_NOT_REACHED never set");
    assert!(
        d1 < d0 - 0.1,
        "flange did not move toward the target: {d0} -> {d1}"
    );
    // Held at the end: the last step still says not reached.
    let out = ik.step(&q, &target);
    assert_ne!(out.flags & ik_flags::TARGET_NOT_REACHED, 0);
}

#[test]
fn panda_unreachable_target_is_approached_within_limits_and_flagged() {
    unreachable_target_is_approached_safely("panda", &panda_home());
}

#[test]
fn ur5_unreachable_target_is_approached_within_limits_and_flagged() {
    unreachable_target_is_approached_safely("ur5", &ur5_home());
}

/// Steps `ticks` times toward `goal`; asserts every step valid; returns the
/// final q and whether NEAR_SINGULAR was ever set.
fn run_flagging_singular(
    m: &RobotModel,
    q0: &JointVector,
    goal: &Isometry3<f64>,
    ticks: usize,
) -> (JointVector, bool) {
    let cfg = IkConfig::default();
    let mut ik = DiffIk::new(m, cfg);
    let target = IkTarget::pose(*goal);
    let mut q = *q0;
    let mut singular = false;
    for _ in 0..ticks {
        let out = ik.step(&q, &target);
        assert_step_valid(m, &cfg, &q, &out);
        singular |= out.flags & ik_flags::NEAR_SINGULAR != 0;
        q = out.q_rad;
    }
    (q, singular)
}

#[test]
fn singular_start_stays_finite_and_flags_near_singular() {
    // Panda stretched straight up (elbow at its upper limit, joints 1/3/5
    // nearly colinear), tracking a target a few cm away.
    let m = model("panda");
    let stretched = joints(&[0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0]);
    let start = m.fk(&stretched);
    let mut goal = start;
    goal.translation.vector += Vector3::new(0.03, 0.0, -0.05);
    let (q, singular) = run_flagging_singular(&m, &stretched, &goal, MAX_TICKS);
    let (p0, _) = pose_distance(&start, &goal);
    let (p, o) = pose_distance(&m.fk(&q), &goal);
    println!(
        "panda from stretched: error {:.1} mm -> {:.1} mm, {o:.2} deg",
        p0 * 1e3,
        p * 1e3
    );
    assert!(singular, "NEAR_SINGULAR never set");
    assert!(p <= p0, "error grew from {p0} to {p}");
}

#[test]
fn target_on_the_workspace_boundary_stays_finite_and_flags_near_singular() {
    // UR5 target with the elbow exactly straight (q3 = 0): on the boundary
    // of the workspace, where the Jacobian loses rank.
    let m = model("ur5");
    let goal = m.fk(&joints(&[0.3, -1.2, 0.0, -1.2, -FRAC_PI_2, 0.4]));
    let start = m.fk(&ur5_home());
    let (q, singular) = run_flagging_singular(&m, &ur5_home(), &goal, MAX_TICKS);
    let (p0, _) = pose_distance(&start, &goal);
    let (p, o) = pose_distance(&m.fk(&q), &goal);
    println!(
        "ur5 to boundary: error {:.1} mm -> {:.3} mm, {o:.3} deg, elbow {:.4} rad",
        p0 * 1e3,
        p * 1e3,
        q[2]
    );
    assert!(singular, "NEAR_SINGULAR never set");
    assert!(p < 0.01, "did not approach the boundary target: {p} m");
}

#[test]
fn non_finite_input_holds_with_zero_velocity() {
    let m = model("panda");
    let mut ik = DiffIk::new(&m, IkConfig::default());
    let home = panda_home();
    let mut goal = m.fk(&home);
    goal.translation.vector.x += 0.05;
    let out = ik.step(&home, &IkTarget::pose(goal));
    let mut bad = goal;
    bad.translation.vector.y = f64::NAN;
    let held = ik.step(&out.q_rad, &IkTarget::pose(bad));
    assert_eq!(held.q_rad, out.q_rad);
    assert_eq!(held.qd_rad_s, JointVector::zeros());
    assert_ne!(held.flags & ik_flags::TARGET_NOT_REACHED, 0);
    let mut q_nan = out.q_rad;
    q_nan[2] = f64::NAN;
    let held = ik.step(&q_nan, &IkTarget::pose(goal));
    assert!(held.q_rad.iter().all(|x| x.is_finite()));
    assert_eq!(held.q_rad, out.q_rad, "holds the last finite command");
    assert_eq!(held.qd_rad_s, JointVector::zeros());
}

fn solve_success(
    name: &str,
    home: &JointVector,
    trials: usize,
    seed: u64,
    ignore_orientation: bool,
) -> f64 {
    let m = model(name);
    let opts = SolveOptions {
        ignore_orientation,
        ..SolveOptions::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ok = 0;
    for _ in 0..trials {
        let goal = m.fk(&random_q(&mut rng, &m, 0.05));
        if let Ok(q) = ik::solve(&m, &goal, home, &opts) {
            for i in 0..m.joint_count() {
                assert!(q[i] > m.limits.lower_rad[i] && q[i] < m.limits.upper_rad[i]);
            }
            let (p, o) = pose_distance(&m.fk(&q), &goal);
            assert!(p <= opts.position_tolerance_m, "position error {p}");
            if !ignore_orientation {
                assert!(
                    o <= opts.orientation_tolerance_rad.to_degrees(),
                    "orientation error {o} deg"
                );
            }
            ok += 1;
        }
    }
    let rate = ok as f64 / trials as f64;
    println!(
        "{name}: solve (ignore_orientation={ignore_orientation}) succeeded {ok}/{trials} = {rate:.3}"
    );
    rate
}

#[test]
fn solve_finds_random_reachable_targets_within_limits_and_tolerances() {
    assert!(solve_success("panda", &panda_home(), 200, 3, false) >= 0.95);
    assert!(solve_success("ur5", &ur5_home(), 100, 4, false) >= 0.95);
    assert!(solve_success("panda", &panda_home(), 50, 5, true) >= 0.95);
}

#[test]
fn solve_reports_unreachable_for_target_two_metres_away() {
    for (name, home) in [("panda", panda_home()), ("ur5", ur5_home())] {
        let m = model(name);
        let mut goal = m.fk(&home);
        goal.translation.vector += Vector3::new(2.0, 0.0, 0.0);
        match ik::solve(&m, &goal, &home, &SolveOptions::default()) {
            Err(ik::IkError::Unreachable {
                best_position_error_m,
                best_orientation_error_rad,
            }) => {
                println!(
                    "{name}: unreachable, best {best_position_error_m:.3} m, {best_orientation_error_rad:.3} rad"
                );
                assert!(best_position_error_m > 0.5 && best_position_error_m.is_finite());
                assert!(best_orientation_error_rad.is_finite());
            }
            Ok(q) => panic!("{name}: solved an unreachable target with {q:?}"),
        }
    }
}
