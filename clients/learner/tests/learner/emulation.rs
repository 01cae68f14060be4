//! Emulation (eq. 3-4): demonstrations made with a known theta plus noise,
//! time-warped and resampled (so DTW must align them); learning from a
//! wrong isotropic start recovers theta and reaches the paper's figures.

use apprentice_daemon::tgp::mpc::utility::{ObstacleClass, ObstacleDims};
use apprentice_learner::lfd::emulation::{
    AlignBy, EmulationError, LearnOptions, ObstacleDemo, StaticObstacle, Utility, learn_theta,
    with_planar_theta,
};
use nalgebra::{Matrix2, Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const ATTRACTION_PER_M2: f64 = 100.0;
const WEIGHT: f64 = 2.0;

/// A sweep across the table at 15 cm, 120 samples (minimum-jerk timing).
fn nominal() -> Vec<Vector3<f64>> {
    (0..120)
        .map(|i| {
            let s = i as f64 / 119.0;
            let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            Vector3::new(0.30 + 0.25 * m, -0.25 + 0.50 * m, 0.15)
        })
        .collect()
}

fn true_theta() -> Matrix2<f64> {
    // sigma 4.5 cm and 3 cm, correlated: an elongated obstacle at an angle.
    Matrix2::new(
        0.045f64.powi(2),
        0.4 * 0.045 * 0.03,
        0.4 * 0.045 * 0.03,
        0.03f64.powi(2),
    )
}

fn class(theta: &Matrix2<f64>) -> ObstacleClass {
    let base = ObstacleClass {
        dims: ObstacleDims::Planar,
        theta_m2: Matrix3::identity(),
        weight: WEIGHT,
        top_m: 0.0,
    };
    with_planar_theta(&base, theta)
}

/// Resamples `path` at `n` phases warped by `warp` (a demonstration is
/// faster in some parts and slower in others), plus noise.
fn resample(
    path: &[Vector3<f64>],
    n: usize,
    warp: f64,
    noise: &Normal<f64>,
    rng: &mut ChaCha8Rng,
) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            let w = (s + warp * (std::f64::consts::PI * s).sin() / std::f64::consts::PI)
                .clamp(0.0, 1.0);
            let x = w * (path.len() - 1) as f64;
            let k = (x.floor() as usize).min(path.len() - 2);
            let f = x - k as f64;
            let p = path[k] * (1.0 - f) + path[k + 1] * f;
            p + Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng))
        })
        .collect()
}

fn demos(utility: &Utility, noise_m: f64) -> Vec<ObstacleDemo> {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let noise = Normal::new(0.0, noise_m).unwrap();
    let truth = [class(&true_theta())];
    // Obstacles on, beside and across the path, in different places.
    let spots = [
        (Vector3::new(0.42, -0.02, 0.0), 140, 0.3),
        (Vector3::new(0.38, -0.12, 0.0), 110, -0.2),
        (Vector3::new(0.49, 0.13, 0.0), 125, 0.1),
    ];
    spots
        .iter()
        .map(|&(y, n, warp)| {
            let obstacles = vec![StaticObstacle {
                class: 0,
                base_p_m: y,
            }];
            let z = utility.solve(&truth, &obstacles).unwrap();
            ObstacleDemo {
                base_p_m: resample(&z, n, warp, &noise, &mut rng),
                obstacles,
            }
        })
        .collect()
}

#[test]
fn theta_is_recovered_from_noisy_demonstrations() {
    let utility = Utility::new(&nominal(), ATTRACTION_PER_M2).unwrap();
    let noise_m = 0.001;
    let demos = demos(&utility, noise_m);
    // The demonstrations deviate by centimetres.
    let start = [class(&(Matrix2::identity() * 0.06f64.powi(2)))];
    let t0 = std::time::Instant::now();
    let learned = learn_theta(&utility, &start, 0, &demos, &LearnOptions::default()).unwrap();
    let truth = true_theta();
    let rel = (learned.theta_xy_m2 - truth).norm() / truth.norm();
    let sx = learned.theta_xy_m2[(0, 0)].sqrt();
    let sy = learned.theta_xy_m2[(1, 1)].sqrt();
    let rho = learned.theta_xy_m2[(0, 1)] / (sx * sy);
    println!(
        "learned sigma {:.2} x {:.2} cm rho {rho:.3} (true 4.50 x 3.00 cm rho 0.400); |theta - theta*| / |theta*| = {:.1} %",
        sx * 100.0,
        sy * 100.0,
        rel * 100.0
    );
    println!(
        "loss {:.4} -> {:.4} in {} iterations, {} evaluations, {:.1} s; MSE_R {:.2e} m^2, Pr {:.1} %, MSE_d {:?}",
        learned.loss_start,
        learned.loss,
        learned.iterations,
        learned.evaluations,
        t0.elapsed().as_secs_f64(),
        learned.mse_r(),
        learned.pr_percent(),
        learned
            .figures
            .iter()
            .map(|m| format!("{:.2e}", m.to_nominal.mse_m2))
            .collect::<Vec<_>>()
    );
    assert!(rel < 0.10, "theta {} vs {truth}", learned.theta_xy_m2);
    assert!(learned.pr_percent() >= 77.0, "Pr {}", learned.pr_percent());
    assert!(learned.mse_r() <= 5.7e-5, "MSE_R {}", learned.mse_r());

    // The paper's alignment (Euclidean DTW, then eq. 4 over that path) and
    // the paper's start (the given theta, no grid), for the record.
    for (name, options) in [
        (
            "Euclidean DTW",
            LearnOptions {
                align: AlignBy::Euclidean,
                ..LearnOptions::default()
            },
        ),
        (
            "no grid start",
            LearnOptions {
                grid_start: false,
                ..LearnOptions::default()
            },
        ),
        (
            "L-BFGS only",
            LearnOptions {
                simplex_polish: false,
                ..LearnOptions::default()
            },
        ),
    ] {
        let l = learn_theta(&utility, &start, 0, &demos, &options).unwrap();
        let r = (l.theta_xy_m2 - truth).norm() / truth.norm();
        println!(
            "{name}: |theta - theta*| / |theta*| = {:.1} %, Pr {:.1} %, MSE_R {:.2e} m^2, {} evaluations",
            r * 100.0,
            l.pr_percent(),
            l.mse_r(),
            l.evaluations
        );
        assert!(
            rel <= r + 1e-3,
            "{name} recovers theta better ({r} vs {rel})"
        );
    }
}

#[test]
fn each_class_gets_its_own_theta() {
    let utility = Utility::new(&nominal(), ATTRACTION_PER_M2).unwrap();
    let wide = Matrix2::new(0.05f64.powi(2), 0.0, 0.0, 0.05f64.powi(2));
    let narrow = true_theta();
    let truth = [class(&wide), class(&narrow)];
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let noise = Normal::new(0.0, 0.001).unwrap();
    let mut demos = Vec::new();
    for (c, y, n, warp) in [
        (0, Vector3::new(0.40, -0.07, 0.0), 130, 0.2),
        (0, Vector3::new(0.47, 0.09, 0.0), 115, -0.1),
        (0, Vector3::new(0.36, -0.10, 0.0), 120, 0.0),
        (1, Vector3::new(0.43, 0.01, 0.0), 125, 0.1),
        (1, Vector3::new(0.37, -0.14, 0.0), 140, -0.3),
        (1, Vector3::new(0.50, 0.10, 0.0), 110, 0.2),
    ] {
        let obstacles = vec![StaticObstacle {
            class: c,
            base_p_m: y,
        }];
        let z = utility.solve(&truth, &obstacles).unwrap();
        demos.push(ObstacleDemo {
            base_p_m: resample(&z, n, warp, &noise, &mut rng),
            obstacles,
        });
    }
    let start = [
        class(&(Matrix2::identity() * 1e-3)),
        class(&(Matrix2::identity() * 1e-3)),
    ];
    for (c, t) in [(0, wide), (1, narrow)] {
        let l = learn_theta(&utility, &start, c, &demos, &LearnOptions::default()).unwrap();
        let r = (l.theta_xy_m2 - t).norm() / t.norm();
        println!(
            "class {c}: |theta - theta*| / |theta*| = {:.1} %, Pr {:.1} %, from {} demonstrations",
            r * 100.0,
            l.pr_percent(),
            l.figures.len()
        );
        assert_eq!(
            l.figures.len(),
            3,
            "only the demonstrations that show class {c}"
        );
        assert!(r < 0.10, "class {c}: {} vs {t}", l.theta_xy_m2);
    }
}

#[test]
fn the_solution_trajectory_keeps_the_clearance_and_returns_to_the_nominal() {
    let nominal = nominal();
    let utility = Utility::new(&nominal, ATTRACTION_PER_M2).unwrap();
    let sigma = 0.03;
    let classes = [class(&(Matrix2::identity() * sigma * sigma))];
    // An obstacle right on the path: a saddle, one side must be chosen.
    let y = nominal[60];
    let z = utility
        .solve(
            &classes,
            &[StaticObstacle {
                class: 0,
                base_p_m: y,
            }],
        )
        .unwrap();
    let closest = z
        .iter()
        .map(|p| (p - y).xy().norm())
        .fold(f64::INFINITY, f64::min);
    let expected =
        apprentice_daemon::tgp::mpc::utility::clearance_m(sigma, WEIGHT, ATTRACTION_PER_M2)
            .unwrap();
    println!(
        "clearance {:.1} mm (static balance {:.1} mm)",
        closest * 1e3,
        expected * 1e3
    );
    assert!(
        (closest - expected).abs() < 0.02 * expected,
        "{closest} vs {expected}"
    );
    // Far from the obstacle the solution is the nominal trajectory.
    assert!((z[0] - nominal[0]).norm() < 1e-6 && (z[119] - nominal[119]).norm() < 1e-6);
    // One side throughout: the deviation never changes sign.
    let side: Vec<f64> = z
        .iter()
        .zip(&nominal)
        .map(|(a, b)| (a - b).dot(&Vector3::new(1.0, -0.5, 0.0)))
        .filter(|d| d.abs() > 1e-4)
        .collect();
    assert!(
        side.iter().all(|d| d.signum() == side[0].signum()),
        "the path jumps sides"
    );
}

#[test]
fn bad_input_is_refused() {
    let utility = Utility::new(&nominal(), ATTRACTION_PER_M2).unwrap();
    let classes = [class(&true_theta())];
    let o = LearnOptions::default();
    assert!(matches!(
        Utility::new(&[Vector3::zeros()], 1.0),
        Err(EmulationError::BadNominal(1))
    ));
    let far = StaticObstacle {
        class: 3,
        base_p_m: Vector3::zeros(),
    };
    assert!(matches!(
        utility.solve(&classes, &[far]),
        Err(EmulationError::UnknownClass { class: 3, .. })
    ));
    assert!(matches!(
        learn_theta(&utility, &classes, 0, &[], &o),
        Err(EmulationError::NoDemonstrations(0))
    ));
    let bad = ObstacleDemo {
        base_p_m: vec![Vector3::new(f64::NAN, 0.0, 0.0)],
        obstacles: vec![StaticObstacle {
            class: 0,
            base_p_m: Vector3::zeros(),
        }],
    };
    assert!(matches!(
        learn_theta(&utility, &classes, 0, &[bad], &o),
        Err(EmulationError::BadDemonstration(0))
    ));
}
