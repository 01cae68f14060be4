//! `tgp::kalman` against filterpy (golden file from
//! `scripts/goldens/kalman_goldens.py`), and the real-time claim: zero heap
//! allocations across 10,000 predict / update / predict_horizon cycles.

use apprentice_daemon::tgp::kalman::{
    CvModel, KalmanConfig, KalmanTrack, MAX_HORIZON, MAX_SAMPLES, Prediction, State, StateCov,
    UncertaintySampler,
};
use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2};
use serde::Deserialize;

use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};

// ---------------------------------------------------------------------------
// Golden file.

#[derive(Deserialize)]
struct Golden {
    filterpy_version: String,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct GoldenConfig {
    dt_s: f64,
    process_accel_std_m_s2: f64,
    measurement_std_m: f64,
    initial_velocity_std_m_s: f64,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct Case {
    name: String,
    config: GoldenConfig,
    F: Vec<Vec<f64>>,
    H: Vec<Vec<f64>>,
    Q: Vec<Vec<f64>>,
    R: Vec<Vec<f64>>,
    z0: Vec<f64>,
    x0: Vec<f64>,
    P0: Vec<Vec<f64>>,
    steps: Vec<Step>,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct Step {
    z: Option<Vec<f64>>,
    mahalanobis2: Option<f64>,
    x_prior: Vec<f64>,
    P_prior: Vec<Vec<f64>>,
    x_post: Vec<f64>,
    P_post: Vec<Vec<f64>>,
}

const GOLDEN: &str = include_str!("../data/kalman_cv.json");

/// Relative 1e-9 with an absolute floor of 1e-12 (covariance entries are
/// ~1e-5 m^2, so a pure 1e-9 absolute tolerance would be loose).
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 + 1e-9 * b.abs()
}

/// Largest |a - b| / (1e-12 + 1e-9 |b|) over the entries; <= 1 passes.
fn worst<'a>(pairs: impl Iterator<Item = (&'a f64, f64)>) -> f64 {
    pairs
        .map(|(&b, a)| (a - b).abs() / (1e-12 + 1e-9 * b.abs()))
        .fold(0.0, f64::max)
}

fn rows_flat(m: &[Vec<f64>]) -> impl Iterator<Item = &f64> {
    m.iter().flatten()
}

fn assert_mat4(what: &str, got: &Matrix4<f64>, want: &[Vec<f64>]) {
    assert_eq!(want.len(), 4);
    for (i, row) in want.iter().enumerate() {
        for (j, &w) in row.iter().enumerate() {
            assert!(
                close(got[(i, j)], w),
                "{what}[{i}][{j}]: {} vs filterpy {w}",
                got[(i, j)]
            );
        }
    }
}

fn assert_vec4(what: &str, got: &State, want: &[f64]) {
    assert_eq!(want.len(), 4);
    for (i, &w) in want.iter().enumerate() {
        assert!(close(got[i], w), "{what}[{i}]: {} vs filterpy {w}", got[i]);
    }
}

fn config_of(c: &GoldenConfig) -> KalmanConfig {
    KalmanConfig {
        dt_s: c.dt_s,
        process_accel_std_m_s2: c.process_accel_std_m_s2,
        measurement_std_m: c.measurement_std_m,
        initial_velocity_std_m_s: c.initial_velocity_std_m_s,
        ..KalmanConfig::default()
    }
}

fn golden() -> Golden {
    serde_json::from_str(GOLDEN).expect("tests/data/kalman_cv.json parses")
}

#[test]
fn model_matrices_match_filterpy_q_discrete_white_noise() {
    let g = golden();
    assert!(!g.cases.is_empty());
    for case in &g.cases {
        let m = CvModel::new(&config_of(&case.config)).unwrap();
        assert_mat4(&format!("{} F", case.name), m.f(), &case.F);
        assert_mat4(&format!("{} Q", case.name), m.q(), &case.Q);
        assert_mat4(
            &format!("{} P0", case.name),
            &m.initial_covariance(),
            &case.P0,
        );
        let h: &Matrix2x4<f64> = m.h();
        let r: &Matrix2<f64> = m.r();
        for i in 0..2 {
            for j in 0..4 {
                assert_eq!(h[(i, j)], case.H[i][j], "{} H", case.name);
            }
            for j in 0..2 {
                assert!(close(r[(i, j)], case.R[i][j]), "{} R", case.name);
            }
        }
    }
}

#[test]
fn filter_matches_filterpy_after_every_predict_and_update() {
    let g = golden();
    let mut steps = 0;
    let mut missing = 0;
    let mut worst_err: f64 = 0.0;
    for case in &g.cases {
        let m = CvModel::new(&config_of(&case.config)).unwrap();
        let z0 = Vector2::new(case.z0[0], case.z0[1]);
        let mut track = KalmanTrack::from_measurement(&m, &z0);
        assert_vec4(&format!("{} x0", case.name), track.state(), &case.x0);
        assert_mat4(&format!("{} P0", case.name), track.covariance(), &case.P0);
        for (k, step) in case.steps.iter().enumerate() {
            let at = format!("{} step {}", case.name, k + 1);
            track.predict();
            assert_vec4(&format!("{at} x_prior"), track.state(), &step.x_prior);
            assert_mat4(&format!("{at} P_prior"), track.covariance(), &step.P_prior);
            worst_err = worst_err
                .max(worst(
                    step.x_prior.iter().zip(track.state().iter().copied()),
                ))
                .max(worst(
                    rows_flat(&step.P_prior).zip(row_major(track.covariance())),
                ));
            match (&step.z, step.mahalanobis2) {
                (Some(z), Some(d2)) => {
                    let z = Vector2::new(z[0], z[1]);
                    let got = track.innovation_mahalanobis2(&z);
                    assert!(close(got, d2), "{at} mahalanobis2: {got} vs filterpy {d2}");
                    track.update(&z).unwrap();
                }
                (None, None) => missing += 1,
                _ => panic!("{at}: z and mahalanobis2 must both be present or absent"),
            }
            assert_vec4(&format!("{at} x_post"), track.state(), &step.x_post);
            assert_mat4(&format!("{at} P_post"), track.covariance(), &step.P_post);
            worst_err = worst_err
                .max(worst(step.x_post.iter().zip(track.state().iter().copied())))
                .max(worst(
                    rows_flat(&step.P_post).zip(row_major(track.covariance())),
                ));
            steps += 1;
        }
    }
    // A golden file that checks nothing must fail.
    assert!(steps >= 300, "only {steps} golden steps");
    assert!(missing >= 6, "only {missing} missing-measurement steps");
    eprintln!(
        "kalman golden (filterpy {}): {steps} steps, {missing} without measurement, \
         worst error {worst_err:.3e} of tolerance",
        g.filterpy_version
    );
}

fn row_major(m: &Matrix4<f64>) -> impl Iterator<Item = f64> + '_ {
    (0..4).flat_map(move |i| (0..4).map(move |j| m[(i, j)]))
}

#[test]
fn predict_update_and_sampling_do_not_allocate() {
    let config = KalmanConfig {
        horizon_steps: MAX_HORIZON,
        samples_per_step: MAX_SAMPLES,
        ..KalmanConfig::default()
    };
    let model = CvModel::new(&config).unwrap();
    let mut sampler = UncertaintySampler::new(&config).unwrap();
    let mut out = Box::new(Prediction::<MAX_HORIZON, MAX_SAMPLES>::new());
    let mut track = KalmanTrack::from_state(
        &model,
        &State::new(0.3, 0.0, 0.1, 0.0),
        &(StateCov::identity() * 1e-4),
    );
    let mut checksum = 0.0;

    let before = thread_heap_allocations();
    count_allocations_in(|| {
        for k in 0..10_000u32 {
            let t = f64::from(k) * config.dt_s;
            track.predict();
            if k % 17 != 0 {
                let z = Vector2::new(0.3 + 0.1 * t.sin(), 0.05 * t.cos());
                checksum += track.innovation_mahalanobis2(&z);
                let _ = track.update(&z);
            }
            track.predict_horizon(&mut *out);
            sampler.sample(&mut *out);
            checksum += out.samples_m(MAX_HORIZON)[MAX_SAMPLES - 1].x;
        }
    });
    let n = thread_heap_allocations() - before;
    assert!(checksum.is_finite());
    assert_eq!(out.steps(), MAX_HORIZON);
    assert_eq!(n, 0, "{n} heap allocations in 10,000 filter cycles");
}
