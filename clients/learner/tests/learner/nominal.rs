//! The nominal trajectory from noisy demonstrations of different durations:
//! the GP mean recovers the path the demonstrations were drawn around, and
//! the fitted noise is the noise they were drawn with.

use apprentice_learner::lfd::demo::Demonstration;
use apprentice_learner::lfd::nominal::{NominalError, NominalOptions, nominal_trajectory};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn path(s: f64) -> [f64; 3] {
    let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    [
        0.30 + 0.20 * m,
        -0.20 + 0.40 * m,
        0.25 - 0.10 * m + 0.08 * (std::f64::consts::PI * s).sin().powi(2),
    ]
}

fn demos(noise_m: f64, seed: u64) -> Vec<Demonstration> {
    demos_warped(noise_m, seed, 0.0)
}

/// Demonstrations whose timing differs beyond the duration: the phase of
/// demo d runs ahead or behind by a smooth warp of amplitude `warp`.
fn demos_warped(noise_m: f64, seed: u64, warp: f64) -> Vec<Demonstration> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise_m).unwrap();
    (0..5)
        .map(|d| {
            let duration_s = 2.0 + 0.2 * d as f64;
            let n = 150 + 10 * d;
            let t_s: Vec<f64> = (0..n)
                .map(|i| 5.0 + i as f64 * duration_s / (n - 1) as f64)
                .collect();
            let base_p_m = t_s
                .iter()
                .map(|t| {
                    let s = (t - 5.0) / duration_s;
                    let w = warp * (d as f64 - 2.0) / 2.0;
                    let p = path(s + w * (std::f64::consts::PI * s).sin() / std::f64::consts::PI);
                    [
                        p[0] + normal.sample(&mut rng),
                        p[1] + normal.sample(&mut rng),
                        p[2] + normal.sample(&mut rng),
                    ]
                })
                .collect();
            Demonstration {
                t_s,
                base_p_m,
                base_quat_xyzw: None,
                gripper: None,
            }
        })
        .collect()
}

#[test]
fn the_gp_mean_recovers_the_demonstrated_path() {
    let noise_m = 0.003;
    let options = NominalOptions {
        max_points_per_demo: 30,
        ..NominalOptions::default()
    };
    let nominal = nominal_trajectory(&demos(noise_m, 1), &options).unwrap();
    let n = nominal.t_s.len();
    assert_eq!(n, 101);
    // Timed over the mean duration (2.4 s).
    assert!((nominal.t_s[n - 1] - 2.4).abs() < 1e-12 && nominal.t_s[0] == 0.0);
    let mut max_err = 0.0f64;
    let mut sq = 0.0;
    for i in 0..n {
        let truth = path(i as f64 / (n - 1) as f64);
        let e = (0..3)
            .map(|a| (nominal.base_p_m[i][a] - truth[a]).powi(2))
            .sum::<f64>()
            .sqrt();
        max_err = max_err.max(e);
        sq += e * e;
    }
    let rms = (sq / n as f64).sqrt();
    let band = nominal
        .variance_m2
        .iter()
        .map(|v| v[0].sqrt())
        .fold(0.0, f64::max);
    println!(
        "nominal vs truth: rms {:.2} mm, max {:.2} mm; noise found {:.2?} mm (drawn {:.1} mm); largest std of the mean {:.2} mm",
        rms * 1e3,
        max_err * 1e3,
        nominal.noise_std_m.map(|v| v * 1e3),
        noise_m * 1e3,
        band * 1e3
    );
    // 150 points of 3 mm noise: the mean is good to well under the noise.
    assert!(rms < 0.5 * noise_m, "rms {rms}");
    assert!(max_err < noise_m, "max {max_err}");
    for a in 0..3 {
        let r = nominal.noise_std_m[a] / noise_m;
        assert!((0.85..1.15).contains(&r), "axis {a}: noise ratio {r}");
    }
}

/// RMS distance of the nominal from the true path, m.
fn rms_to_truth(n: &apprentice_learner::lfd::nominal::Nominal) -> f64 {
    let k = n.t_s.len();
    let sq: f64 = (0..k)
        .map(|i| {
            let truth = path(i as f64 / (k - 1) as f64);
            (0..3)
                .map(|a| (n.base_p_m[i][a] - truth[a]).powi(2))
                .sum::<f64>()
        })
        .sum();
    (sq / k as f64).sqrt()
}

#[test]
fn aligning_the_demonstrations_in_time_keeps_the_path_sharp() {
    let noise_m = 0.002;
    let demos = demos_warped(noise_m, 3, 0.3);
    // 30 points per demonstration keep the debug-build test quick.
    let options = NominalOptions {
        max_points_per_demo: 30,
        ..NominalOptions::default()
    };
    let aligned = nominal_trajectory(&demos, &options).unwrap();
    let plain = nominal_trajectory(
        &demos,
        &NominalOptions {
            align_demos: false,
            ..options
        },
    )
    .unwrap();
    let (ra, rp) = (rms_to_truth(&aligned), rms_to_truth(&plain));
    let na = aligned.noise_std_m.iter().fold(0.0f64, |a, b| a.max(*b));
    let np = plain.noise_std_m.iter().fold(0.0f64, |a, b| a.max(*b));
    println!(
        "time-warped demonstrations: aligned rms {:.2} mm, noise {:.2} mm; by duration only rms {:.2} mm, noise {:.2} mm (drawn {:.1} mm)",
        ra * 1e3,
        na * 1e3,
        rp * 1e3,
        np * 1e3,
        noise_m * 1e3
    );
    assert!(na < 1.2 * noise_m, "aligned noise {na}");
    assert!(
        np > 2.0 * noise_m,
        "the warp was not strong enough to matter: {np}"
    );
    // The path is the true one up to the reference demonstration's own
    // warp (the middle demonstration has none).
    assert!(ra < 0.5 * rp, "aligned {ra} vs {rp}");
}

#[test]
fn degenerate_input_is_refused() {
    let o = NominalOptions::default();
    assert_eq!(
        nominal_trajectory(&[], &o),
        Err(NominalError::NoDemonstrations)
    );
    let mut d = demos(0.001, 2);
    d[1].t_s.truncate(1);
    d[1].base_p_m.truncate(1);
    assert!(matches!(
        nominal_trajectory(&d, &o),
        Err(NominalError::Degenerate { index: 1, .. })
    ));
    let o2 = NominalOptions { samples: 1, ..o };
    assert_eq!(
        nominal_trajectory(&demos(0.001, 2), &o2),
        Err(NominalError::TooFewSamples(1))
    );
}
