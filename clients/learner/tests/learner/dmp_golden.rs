//! DMP against `movement_primitives` 0.9.1 (`movement_primitives.dmp.DMP`,
//! default step function `rk4-cython`), goldens from
//! `scripts/goldens/dmp_goldens.py`.
//!
//! Tolerances: the only differences left are rounding (nalgebra's SVD
//! against LAPACK's, BLAS summation order, libm against numpy's `exp`),
//! amplified by the conditioning of the regression (`cond(X X^T)` is about
//! 5e6 for 20 weights on this demonstration). Measured figures are printed
//! (`--nocapture`); the asserted bounds sit about two orders of magnitude
//! above them (room for another platform's libm), far below any formulation
//! difference (e.g. evaluating the forcing phase at the step start instead of
//! the reference's step end moves the rollout by millimetres).

use apprentice_learner::lfd::dmp::{self, Dmp, DmpConfig, DmpError, Rollout};
use serde::Deserialize;

const GOLDEN: &str = include_str!("../data/dmp_golden.json");

/// Weights: |w - w_ref| <= TOL * max |w_ref| of the case (measured 6.8e-13).
const WEIGHT_REL_TOL: f64 = 1e-10;
/// Rollout positions, m (measured 8.9e-14).
const POSITION_TOL_M: f64 = 1e-11;
/// Rollout velocities, m/s (measured 4.5e-13).
const VELOCITY_TOL_M_S: f64 = 1e-10;
/// Rollout accelerations, m/s^2 (measured 7.4e-12).
const ACCELERATION_TOL_M_S2: f64 = 1e-9;

#[derive(Deserialize)]
struct ExactVec {
    values: Vec<f64>,
    bits: Vec<u64>,
}

impl ExactVec {
    /// The bit patterns (exact), checked against the decimals.
    fn exact(&self) -> Vec<f64> {
        assert_eq!(self.values.len(), self.bits.len());
        self.bits
            .iter()
            .zip(&self.values)
            .map(|(&b, &v)| {
                let x = f64::from_bits(b);
                assert!((x - v).abs() <= 2.0 * f64::EPSILON * x.abs(), "{x} vs {v}");
                x
            })
            .collect()
    }
}

#[derive(Deserialize)]
struct ExactScalar {
    value: f64,
    bits: u64,
}

impl ExactScalar {
    fn exact(&self) -> f64 {
        let x = f64::from_bits(self.bits);
        assert!((x - self.value).abs() <= 2.0 * f64::EPSILON * x.abs());
        x
    }
}

#[derive(Deserialize)]
struct Golden {
    versions: Versions,
    defaults: Defaults,
    demo: Demo,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Versions {
    numpy: String,
    movement_primitives: String,
}

#[derive(Deserialize)]
struct Defaults {
    n_weights_per_dim: usize,
    alpha_y: f64,
    beta_y: f64,
    dt_s: f64,
    regularization: f64,
    allow_final_velocity: bool,
    overlap: f64,
    alpha_z: ExactScalar,
    step_function: String,
}

#[derive(Deserialize)]
struct Demo {
    times_s: ExactVec,
    positions_m: Vec<ExactVec>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    config: DmpConfig,
    weights: Vec<Vec<f64>>,
    start: ExactVec,
    goal: ExactVec,
    execution_time_s: f64,
    rollouts: Vec<GoldenRollout>,
    reproduction: Option<Reproduction>,
}

#[derive(Deserialize)]
struct GoldenRollout {
    name: String,
    start: ExactVec,
    goal: ExactVec,
    execution_time_s: ExactScalar,
    dt_s: ExactScalar,
    times_s: ExactVec,
    positions: Vec<Vec<f64>>,
    velocities: Vec<Vec<f64>>,
    accelerations: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
struct Reproduction {
    dt_s: ExactScalar,
    max_error_m: f64,
    final_position: Vec<f64>,
}

fn golden() -> Golden {
    serde_json::from_str(GOLDEN).expect("golden JSON parses")
}

fn demo(g: &Golden) -> (Vec<f64>, Vec<Vec<f64>>) {
    let t = g.demo.times_s.exact();
    let y: Vec<Vec<f64>> = g.demo.positions_m.iter().map(ExactVec::exact).collect();
    (t, y)
}

fn case<'a>(g: &'a Golden, name: &str) -> &'a Case {
    g.cases
        .iter()
        .find(|c| c.name == name)
        .expect("case exists")
}

fn learn(g: &Golden, c: &Case) -> Dmp {
    let (t, y) = demo(g);
    Dmp::imitate(&t, &y, c.config).expect("imitation succeeds")
}

/// Largest absolute difference between two row sets of equal shape.
fn max_abs_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    assert_eq!(a.len(), b.len(), "row count");
    a.iter()
        .zip(b)
        .flat_map(|(ra, rb)| {
            assert_eq!(ra.len(), rb.len(), "row length");
            ra.iter().zip(rb).map(|(x, y)| (x - y).abs())
        })
        .fold(0.0, f64::max)
}

fn norm_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

fn norm(a: &[f64]) -> f64 {
    a.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn last(r: &Rollout) -> (&[f64], &[f64]) {
    (
        r.positions.last().expect("samples"),
        r.velocities.last().expect("samples"),
    )
}

#[test]
fn defaults_match_reference() {
    let g = golden();
    let d = &g.defaults;
    println!(
        "reference: movement_primitives {} (numpy {}), step function {}",
        g.versions.movement_primitives, g.versions.numpy, d.step_function
    );
    let c = DmpConfig::default();
    assert_eq!(c.n_weights_per_dim, d.n_weights_per_dim);
    assert_eq!(c.alpha_y, d.alpha_y);
    assert_eq!(c.beta_y, d.beta_y);
    assert_eq!(c.regularization, d.regularization);
    assert_eq!(c.allow_final_velocity, d.allow_final_velocity);
    assert_eq!(dmp::REFERENCE_DT_S, d.dt_s);
    assert_eq!(dmp::RBF_OVERLAP, d.overlap);
    // Same alpha_z to the bit: ln here and numpy's log agree.
    assert_eq!(dmp::alpha_z().to_bits(), d.alpha_z.exact().to_bits());
    assert!(d.step_function.starts_with("rk4"));
}

#[test]
fn weights_match_reference() {
    let g = golden();
    for c in &g.cases {
        let m = learn(&g, c);
        assert_eq!(m.n_dims(), c.weights.len());
        assert_eq!(m.start(), c.start.exact().as_slice(), "{}: start", c.name);
        assert_eq!(m.goal(), c.goal.exact().as_slice(), "{}: goal", c.name);
        assert_eq!(m.execution_time_s(), c.execution_time_s);
        let scale = c
            .weights
            .iter()
            .flatten()
            .fold(0.0_f64, |a, w| a.max(w.abs()));
        let mut worst = 0.0_f64;
        for (d, w_ref) in c.weights.iter().enumerate() {
            let w = m.weights_of_dim(d).expect("dimension exists");
            assert_eq!(w.len(), w_ref.len());
            for (a, b) in w.iter().zip(w_ref) {
                worst = worst.max((a - b).abs() / scale);
            }
        }
        println!(
            "{}: {} weights/dim, max |w| = {scale:.4e}, max |dw| / max |w| = {worst:.3e}",
            c.name, c.config.n_weights_per_dim
        );
        assert!(
            worst <= WEIGHT_REL_TOL,
            "{}: weights off by {worst:e}",
            c.name
        );
    }
}

#[test]
fn rollouts_match_reference() {
    // Covers the original start/goal, a new goal, a new start, both, and a
    // 1.5x execution time (the reference's `execution_time_` setter), at the
    // reference's dt and at a finer one.
    let g = golden();
    for c in &g.cases {
        let m = learn(&g, c);
        for r in &c.rollouts {
            let out = m
                .rollout(
                    &r.start.exact(),
                    &r.goal.exact(),
                    r.execution_time_s.exact(),
                    r.dt_s.exact(),
                )
                .expect("rollout succeeds");
            let times_ref = r.times_s.exact();
            assert_eq!(
                out.times_s.len(),
                times_ref.len(),
                "{}/{}: samples",
                c.name,
                r.name
            );
            for (a, b) in out.times_s.iter().zip(&times_ref) {
                assert_eq!(a.to_bits(), b.to_bits(), "{}/{}: times", c.name, r.name);
            }
            let dp = max_abs_diff(&out.positions, &r.positions);
            let dv = max_abs_diff(&out.velocities, &r.velocities);
            let da = max_abs_diff(&out.accelerations, &r.accelerations);
            println!(
                "{}/{}: {} samples, max |dy| = {dp:.3e} m, |dyd| = {dv:.3e} m/s, |dydd| = {da:.3e} m/s^2",
                c.name,
                r.name,
                out.times_s.len()
            );
            assert!(
                dp <= POSITION_TOL_M,
                "{}/{}: positions off by {dp:e}",
                c.name,
                r.name
            );
            assert!(
                dv <= VELOCITY_TOL_M_S,
                "{}/{}: velocities off by {dv:e}",
                c.name,
                r.name
            );
            assert!(
                da <= ACCELERATION_TOL_M_S2,
                "{}/{}: accelerations off by {da:e}",
                c.name,
                r.name
            );
        }
    }
}

#[test]
fn reproduces_demonstration_within_1mm() {
    let g = golden();
    let c = case(&g, "main");
    let rep = c.reproduction.as_ref().expect("reproduction figure");
    let (t, y) = demo(&g);
    let m = learn(&g, c);
    let dt_s = rep.dt_s.exact();
    let out = m.reproduce(dt_s).expect("rollout succeeds");
    // Demonstration samples lie every `stride` rollout samples.
    let stride = ((t[1] - t[0]) / dt_s).round() as usize;
    let mut worst_m = 0.0_f64;
    for (k, (tk, yk)) in t.iter().zip(&y).enumerate() {
        let i = k * stride;
        assert!((out.times_s[i] - tk).abs() < 1e-12);
        worst_m = worst_m.max(norm_diff(&out.positions[i], yk));
    }
    let (end, _) = last(&out);
    let d_end = norm_diff(end, &rep.final_position);
    println!(
        "reproduction at dt = {dt_s} s: max |y - y_demo| = {worst_m:.4e} m (reference {:.4e} m), \
         final sample vs reference {d_end:.3e} m",
        rep.max_error_m
    );
    assert!(worst_m < 1e-3, "reproduction error {worst_m} m");
    assert!((worst_m - rep.max_error_m).abs() <= POSITION_TOL_M);
    assert!(d_end <= POSITION_TOL_M);
}

#[test]
fn new_goal_ends_at_goal_at_rest() {
    let g = golden();
    let c = case(&g, "main");
    let m = learn(&g, c);
    let new_goal = [0.50, 0.32, 0.20];
    let new_start = [0.40, -0.25, 0.15];
    for (label, start) in [
        ("demo start", m.start().to_vec()),
        ("new start", new_start.to_vec()),
    ] {
        let out = m
            .rollout(&start, &new_goal, m.execution_time_s(), dmp::REFERENCE_DT_S)
            .expect("rollout succeeds");
        let (end, vel) = last(&out);
        let e = norm_diff(end, &new_goal);
        let v = norm(vel);
        println!(
            "new goal, {label}: t_end = {:.3} s, |y - g| = {e:.3e} m, |yd| = {v:.3e} m/s",
            out.times_s.last().copied().unwrap_or(f64::NAN),
        );
        assert_eq!(
            out.positions.first().map(Vec::as_slice),
            Some(start.as_slice())
        );
        // Measured 5e-5 m and 9e-4 m/s: at t = tau the phase is still 0.01,
        // so a little forcing is left and the system is still settling.
        assert!(e < 2e-4, "{label}: ends {e} m from the goal");
        assert!(v < 2e-3, "{label}: final speed {v} m/s");
    }
}

#[test]
fn slower_execution_ends_at_goal() {
    // The 1.5x rollouts are compared with the reference in
    // `rollouts_match_reference`; here the end state.
    let g = golden();
    let c = case(&g, "main");
    let m = learn(&g, c);
    let tau_s = 1.5 * m.execution_time_s();
    for goal in [m.goal().to_vec(), vec![0.50, 0.32, 0.20]] {
        let out = m
            .rollout(m.start(), &goal, tau_s, dmp::REFERENCE_DT_S)
            .expect("rollout succeeds");
        let (end, vel) = last(&out);
        let e = norm_diff(end, &goal);
        let v = norm(vel);
        let t_end = out.times_s.last().copied().unwrap_or(f64::NAN);
        println!(
            "tau = {tau_s} s to {goal:?}: t_end = {t_end:.3} s, |y - g| = {e:.3e} m, |yd| = {v:.3e} m/s"
        );
        assert!((t_end - tau_s).abs() < 1e-9);
        assert!(e < 2e-4, "ends {e} m from the goal");
        assert!(v < 2e-3, "final speed {v} m/s");
    }
}

#[test]
fn time_offset_does_not_change_the_fit() {
    // Deliberate difference from the reference (module doc): times are
    // taken relative to the first sample.
    let g = golden();
    let c = case(&g, "main");
    let (t, y) = demo(&g);
    let m = learn(&g, c);
    let shifted: Vec<f64> = t.iter().map(|ti| ti + 5.0).collect();
    let ms = Dmp::imitate(&shifted, &y, c.config).expect("imitation succeeds");
    let scale = m.weights().iter().fold(0.0_f64, |a, w| a.max(w.abs()));
    let worst = m
        .weights()
        .iter()
        .zip(ms.weights())
        .map(|(a, b)| (a - b).abs() / scale)
        .fold(0.0, f64::max);
    println!(
        "times + 5 s: max |dw| / max |w| = {worst:.3e}, tau = {} s",
        ms.execution_time_s()
    );
    assert!(worst < 1e-6);
    assert!((ms.execution_time_s() - m.execution_time_s()).abs() < 1e-12);
}

#[test]
fn from_weights_round_trips() {
    let g = golden();
    let c = case(&g, "main");
    let m = learn(&g, c);
    let rebuilt = Dmp::from_weights(
        *m.config(),
        m.weights().to_vec(),
        m.start().to_vec(),
        m.goal().to_vec(),
        m.execution_time_s(),
    )
    .expect("valid parts");
    assert_eq!(rebuilt, m);
    assert_eq!(m.weights().len(), m.n_dims() * c.config.n_weights_per_dim);
    assert!(m.weights_of_dim(m.n_dims()).is_none());
    assert!(m.weights_of_dim(usize::MAX).is_none());
}

#[test]
fn bad_inputs_return_errors() {
    let g = golden();
    let (t, y) = demo(&g);
    let cfg = DmpConfig::default();
    let imitate = |t: &[f64], y: &[Vec<f64>], cfg: DmpConfig| Dmp::imitate(t, y, cfg).unwrap_err();

    let e = imitate(&t[..2], &y[..2], cfg);
    println!("{e}");
    assert!(matches!(e, DmpError::TooFewSamples { samples: 2, min: 3 }));
    assert!(matches!(
        imitate(&[], &[], cfg),
        DmpError::TooFewSamples { samples: 0, .. }
    ));

    let e = imitate(&t, &y[..10], cfg);
    println!("{e}");
    assert!(matches!(
        e,
        DmpError::LengthMismatch {
            times: 201,
            positions: 10
        }
    ));

    let mut t_bad = t.clone();
    t_bad[50] = t_bad[49];
    let e = imitate(&t_bad, &y, cfg);
    println!("{e}");
    assert!(matches!(e, DmpError::NonMonotonicTimes { index: 50, .. }));
    t_bad[50] = t[30];
    assert!(matches!(
        imitate(&t_bad, &y, cfg),
        DmpError::NonMonotonicTimes { index: 50, .. }
    ));

    t_bad[50] = f64::NAN;
    let e = imitate(&t_bad, &y, cfg);
    println!("{e}");
    assert!(matches!(e, DmpError::NonFinite { ref what } if what == "times_s[50]"));

    let mut y_bad = y.clone();
    y_bad[7][2] = f64::INFINITY;
    let e = imitate(&t, &y_bad, cfg);
    println!("{e}");
    assert!(matches!(e, DmpError::NonFinite { ref what } if what == "positions[7][2]"));

    let mut y_bad = y.clone();
    y_bad[9].pop();
    let e = imitate(&t, &y_bad, cfg);
    println!("{e}");
    assert!(matches!(
        e,
        DmpError::DimensionMismatch {
            expected: 3,
            found: 2,
            ..
        }
    ));

    let empty: Vec<Vec<f64>> = vec![Vec::new(); t.len()];
    assert!(matches!(imitate(&t, &empty, cfg), DmpError::NoDimensions));

    // Huge but finite positions overflow the forces: an error, not NaN weights.
    let y_huge: Vec<Vec<f64>> = y
        .iter()
        .map(|p| p.iter().map(|v| v * 1e306).collect())
        .collect();
    let e = imitate(&t, &y_huge, cfg);
    println!("{e}");
    assert!(matches!(e, DmpError::Regression(_)));

    for (bad, name) in [
        (
            DmpConfig {
                n_weights_per_dim: 1,
                ..cfg
            },
            "n_weights_per_dim",
        ),
        (
            DmpConfig {
                n_weights_per_dim: usize::MAX,
                ..cfg
            },
            "n_weights_per_dim",
        ),
        (
            DmpConfig {
                alpha_y: 0.0,
                ..cfg
            },
            "alpha_y",
        ),
        (
            DmpConfig {
                beta_y: f64::NAN,
                ..cfg
            },
            "beta_y",
        ),
        (
            DmpConfig {
                regularization: -1e-3,
                ..cfg
            },
            "regularization",
        ),
    ] {
        let e = imitate(&t, &y, bad);
        println!("{e}");
        assert!(matches!(e, DmpError::InvalidConfig { name: n, .. } if n == name));
    }

    let m = Dmp::imitate(&t, &y, cfg).expect("imitation succeeds");
    let (s, goal) = (m.start().to_vec(), m.goal().to_vec());
    let e = m.rollout(&s[..2], &goal, 2.0, 0.01).unwrap_err();
    println!("{e}");
    assert!(matches!(
        e,
        DmpError::DimensionMismatch {
            expected: 3,
            found: 2,
            ..
        }
    ));
    assert!(matches!(
        m.rollout(&s, &[0.0; 4], 2.0, 0.01),
        Err(DmpError::DimensionMismatch { found: 4, .. })
    ));
    assert!(matches!(
        m.rollout(&s, &[0.0, f64::NAN, 0.0], 2.0, 0.01),
        Err(DmpError::NonFinite { .. })
    ));
    for (tau, dt) in [
        (0.0, 0.01),
        (-1.0, 0.01),
        (f64::INFINITY, 0.01),
        (2.0, 0.0),
        (2.0, -0.01),
        (2.0, f64::NAN),
    ] {
        let e = m.rollout(&s, &goal, tau, dt).unwrap_err();
        println!("{e}");
        assert!(matches!(e, DmpError::NonPositiveDuration { .. }));
    }
    let e = m.rollout(&s, &goal, 0.5, 1.0).unwrap_err();
    println!("{e}");
    assert!(matches!(e, DmpError::StepLongerThanDuration { .. }));
    let e = m.rollout(&s, &goal, 1e6, 1e-6).unwrap_err();
    println!("{e}");
    assert!(matches!(e, DmpError::TooManySamples { .. }));
    // A step far too large for the stiffness: explicit RK4 blows up.
    let stiff = Dmp::imitate(
        &t,
        &y,
        DmpConfig {
            alpha_y: 1e4,
            beta_y: 2.5e3,
            ..cfg
        },
    )
    .expect("imitation succeeds");
    let e = stiff.rollout(&s, &goal, 100.0, 1.0).unwrap_err();
    println!("{e}");
    assert!(matches!(e, DmpError::Diverged { .. }));

    let w = m.weights().to_vec();
    assert!(matches!(
        Dmp::from_weights(cfg, w[1..].to_vec(), s.clone(), goal.clone(), 2.0),
        Err(DmpError::WeightCount {
            expected: 30,
            found: 29
        })
    ));
    assert!(matches!(
        Dmp::from_weights(cfg, w.clone(), s.clone(), goal[..1].to_vec(), 2.0),
        Err(DmpError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        Dmp::from_weights(cfg, w.clone(), Vec::new(), Vec::new(), 2.0),
        Err(DmpError::NoDimensions)
    ));
    assert!(matches!(
        Dmp::from_weights(cfg, w, s, goal, -2.0),
        Err(DmpError::NonPositiveDuration { .. })
    ));
}

#[test]
fn the_wire_form_in_a_task_model_rolls_out_bit_for_bit_like_the_learned_dmp() {
    let g = golden();
    for c in &g.cases {
        let m = learn(&g, c);
        let wire = m.to_wire().expect("3-D, at most 64 weights per dimension");
        assert_eq!(wire.weights_per_dim as usize, c.config.n_weights_per_dim);
        let back = Dmp::from_wire(&wire)
            .expect("a DMP is carried")
            .expect("the wire form is valid");
        let goal = [0.55, -0.1, 0.2];
        let a = m.rollout(m.start(), &goal, 1.7, 0.01).unwrap();
        let b = back.rollout(back.start(), &goal, 1.7, 0.01).unwrap();
        assert_eq!(a.positions, b.positions, "{}", c.name);
        assert_eq!(a.velocities, b.velocities, "{}", c.name);
    }
    // A model without a DMP carries none.
    assert!(Dmp::from_wire(&shm_schemas::DmpModel::default()).is_none());
}
