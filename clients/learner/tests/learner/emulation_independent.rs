//! Emulation on demonstrations we did not make: `scripts/goldens/eq3_demos.py`
//! (numpy/scipy/dtaidistance, written from paper 002's eq. 3 and footnote
//! 2, calling none of our code) generated avoiding demonstrations from
//! known thetas (isotropic 4 cm; 5 x 3 cm at 30 deg; 10 x 2.5 cm at 100 deg;
//! two noise seeds each, 0.5 mm noise, 100 Hz, obstacles 2 to 3 sigma from
//! a bent path) and stored them as a demonstration store. The whole
//! pipeline learns from those files, as `apprentice learn demos` does.
//!
//! Measured (release build, 2026-12-24): every sigma within 0.4 % and every
//! axis within 0.2 deg, MSE_R 1.3e-6 to 1.5e-6 m^2, Pr 99.6 to 99.9 %.

use std::path::PathBuf;

use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_learner::lfd::demo::Store;
use apprentice_learner::lfd::emulation::{
    ObstacleDemo, StaticObstacle, Utility, demo_figures, mse_r, pr_percent, with_planar_theta,
};
use apprentice_learner::lfd::pipeline::{ClassReport, PipelineConfig, learn_task};
use nalgebra::{Matrix2, Vector3};
use serde_json::Value;

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/eq3")
}

fn cases() -> Value {
    let text = std::fs::read_to_string(data().join("cases.json")).expect("cases.json");
    serde_json::from_str(&text).expect("cases.json parses")
}

fn case(name: &str) -> Value {
    cases()["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .find(|c| c["case"] == name)
        .unwrap_or_else(|| panic!("no case {name}"))
        .clone()
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

/// Learns the case's store and returns the report of class red.
fn learn(name: &str) -> ClassReport {
    let store = Store::new(data().join(name));
    let demos = store.load("eq3").expect("the generated store loads");
    let config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
    let learned = learn_task("eq3", &demos, &config).expect("learns");
    learned
        .report
        .classes
        .into_iter()
        .find(|c| c.class == "red")
        .expect("class red")
}

/// Difference of two axis angles modulo 180 deg.
fn axis_error_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(180.0);
    d.min(180.0 - d)
}

fn assert_recovered(name: &str, sigma_tol: f64, axis_tol_deg: f64) {
    let truth = case(name);
    let r = learn(name);
    assert!(r.learned, "{name}: {:?}", r.not_learned);
    let (major, minor) = (f(&truth["sigma_major_m"]), f(&truth["sigma_minor_m"]));
    let [lmajor, lminor] = r.sigma_principal_m;
    assert!(
        (lmajor / major - 1.0).abs() <= sigma_tol && (lminor / minor - 1.0).abs() <= sigma_tol,
        "{name}: learned {lmajor} x {lminor} m, true {major} x {minor} m"
    );
    // The axis of an isotropic theta is not defined.
    if major / minor > 1.05 {
        let e = axis_error_deg(r.major_axis_deg, f(&truth["major_axis_deg"]));
        assert!(
            e <= axis_tol_deg,
            "{name}: axis {} deg, off {e}",
            r.major_axis_deg
        );
    }
    // The paper's figures (section 6: MSE_R 5.7e-5 m^2, Pr 76.96 %).
    assert!(r.mse_r_m2 <= 5.7e-5, "{name}: MSE_R {}", r.mse_r_m2);
    assert!(r.pr_percent >= 77.0, "{name}: Pr {}", r.pr_percent);
    // One report, one alignment: MSE_R is the mean of the per-demonstration
    // MSE_U, and no demonstration's RMS exceeds its worst sample.
    let mean = r.deviations.iter().map(|d| d.mse_u_m2).sum::<f64>() / r.deviations.len() as f64;
    assert!(
        (mean - r.mse_r_m2).abs() <= 1e-12 * r.mse_r_m2.max(1e-30),
        "{name}"
    );
    for d in &r.deviations {
        assert!(
            d.mse_u_m2.sqrt() <= d.max_reproduction_error_m,
            "{name} {}: rms {} > max {}",
            d.demo,
            d.mse_u_m2.sqrt(),
            d.max_reproduction_error_m
        );
        // At 0.5 mm noise per axis the reproduction is within a few noise
        // widths everywhere (before the fix of the seed of the guided
        // solution it was up to 204 mm off at some samples).
        assert!(
            d.max_reproduction_error_m <= 0.006,
            "{name} {}: {}",
            d.demo,
            d.max_reproduction_error_m
        );
    }
}

// Tolerances: the issue asks for 5 % and 3 deg; measured 0.4 % and 0.2 deg.

/// The nominal the generator used, base frame, m.
fn true_nominal() -> Vec<Vector3<f64>> {
    std::fs::read_to_string(data().join("nominal.csv"))
        .expect("nominal.csv")
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().expect("a number")).collect();
            Vector3::new(v[0], v[1], v[2])
        })
        .collect()
}

#[test]
fn footnote_2s_figures_agree_with_the_independent_computation_at_the_true_theta() {
    let config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
    let utility = Utility::new(&true_nominal(), config.attraction_per_m2).unwrap();
    let all = cases();
    for c in all["cases"].as_array().unwrap() {
        let name = c["case"].as_str().unwrap();
        let t = &c["theta_m2"];
        let theta = Matrix2::new(f(&t[0][0]), f(&t[0][1]), f(&t[1][0]), f(&t[1][1]));
        let mut classes: Vec<_> = config.classes.iter().map(|c| c.1).collect();
        classes[0] = with_planar_theta(&classes[0], &theta);
        let store = Store::new(data().join(name));
        let mut figures = Vec::new();
        let golden = c["at_true_theta"]["demos"].as_array().unwrap();
        for g in golden {
            let demo_name = g["demo"].as_str().unwrap();
            let (_, d) = store
                .load("eq3")
                .unwrap()
                .into_iter()
                .find(|(e, _)| e.name == demo_name)
                .unwrap();
            let o = &g["obstacle_m"];
            let demo = ObstacleDemo {
                base_p_m: d
                    .base_p_m
                    .iter()
                    .map(|p| Vector3::new(p[0], p[1], p[2]))
                    .collect(),
                obstacles: vec![StaticObstacle {
                    class: 0,
                    base_p_m: Vector3::new(f(&o[0]), f(&o[1]), f(&o[2])),
                }],
            };
            let (_, fig) = demo_figures(&utility, &classes, &demo).unwrap();
            // MSE_d compares the same two series through the same DTW: to
            // rounding. MSE_U compares our zeta_U with scipy's: both
            // minimise eq. 3 in the same planes (measured: within 0.26 %; the
            // worst sample within 4 %).
            let (d_ours, d_ref) = (fig.to_nominal.mse_m2, f(&g["mse_d_m2"]));
            assert!(
                (d_ours / d_ref - 1.0).abs() < 1e-9,
                "{name} {demo_name}: MSE_d {d_ours} vs {d_ref}"
            );
            let (u_ours, u_ref) = (fig.to_reproduction.mse_m2, f(&g["mse_u_m2"]));
            assert!(
                (u_ours / u_ref - 1.0).abs() < 0.005,
                "{name} {demo_name}: MSE_U {u_ours} vs {u_ref}"
            );
            let (m_ours, m_ref) = (fig.to_reproduction.max_m, f(&g["max_error_m"]));
            assert!(
                (m_ours / m_ref - 1.0).abs() < 0.05,
                "{name} {demo_name}: max {m_ours} vs {m_ref}"
            );
            figures.push(fig);
        }
        let (r_ours, r_ref) = (mse_r(&figures), f(&c["at_true_theta"]["mse_r_m2"]));
        assert!(
            (r_ours / r_ref - 1.0).abs() < 0.005,
            "{name}: MSE_R {r_ours} vs {r_ref}"
        );
        let (p_ours, p_ref) = (pr_percent(&figures), f(&c["at_true_theta"]["pr_percent"]));
        assert!(
            (p_ours - p_ref).abs() < 0.01,
            "{name}: Pr {p_ours} vs {p_ref}"
        );
    }
}

/// The choices of eq. 4's search, each switched off in turn on the six
/// cases (docs/RESULTS.md, "Emulation on independent data"). Run with
/// `cargo test --release -p apprentice-learner --test learner
/// emulation_independent::ablation_of_the_search_choices -- --ignored --nocapture`;
/// prints one JSON line per variant.
#[test]
#[ignore = "a measurement (about a minute in release), not a check"]
fn ablation_of_the_search_choices() {
    use apprentice_learner::lfd::emulation::{AlignBy, LearnOptions};
    let base = LearnOptions::default();
    let variants = [
        ("default", base),
        (
            "euclidean_dtw_path",
            LearnOptions {
                align: AlignBy::Euclidean,
                ..base
            },
        ),
        (
            "no_grid_start",
            LearnOptions {
                grid_start: false,
                ..base
            },
        ),
        (
            "no_simplex_polish",
            LearnOptions {
                simplex_polish: false,
                ..base
            },
        ),
        (
            "lbfgs_only_from_config_theta",
            LearnOptions {
                grid_start: false,
                simplex_polish: false,
                ..base
            },
        ),
    ];
    let names = [
        "iso4_s0",
        "iso4_s1",
        "aniso5x3_30_s0",
        "aniso5x3_30_s1",
        "long10x2p5_100_s0",
        "long10x2p5_100_s1",
    ];
    for (variant, options) in variants {
        let (mut worst_sigma, mut worst_axis, mut worst_mse, mut worst_pr) =
            (0.0f64, 0.0f64, 0.0f64, 100.0f64);
        let mut recovered = 0;
        let t0 = std::time::Instant::now();
        for name in names {
            let truth = case(name);
            let store = Store::new(data().join(name));
            let demos = store.load("eq3").unwrap();
            let mut config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
            config.learn = options;
            let r = learn_task("eq3", &demos, &config)
                .unwrap()
                .report
                .classes
                .into_iter()
                .find(|c| c.class == "red")
                .unwrap();
            let (major, minor) = (f(&truth["sigma_major_m"]), f(&truth["sigma_minor_m"]));
            let e = (r.sigma_principal_m[0] / major - 1.0)
                .abs()
                .max((r.sigma_principal_m[1] / minor - 1.0).abs());
            let a = if major / minor > 1.05 {
                axis_error_deg(r.major_axis_deg, f(&truth["major_axis_deg"]))
            } else {
                0.0
            };
            worst_sigma = worst_sigma.max(e);
            worst_axis = worst_axis.max(a);
            worst_mse = worst_mse.max(r.mse_r_m2);
            worst_pr = worst_pr.min(r.pr_percent);
            if r.learned && e <= 0.05 && a <= 3.0 {
                recovered += 1;
            }
        }
        println!(
            "{{\"variant\":\"{variant}\",\"recovered_of_6\":{recovered},\"worst_sigma_error\":{worst_sigma:.4},\"worst_axis_error_deg\":{worst_axis:.2},\"worst_mse_r_m2\":{worst_mse:.3e},\"worst_pr_percent\":{worst_pr:.2},\"wall_s\":{:.1}}}",
            t0.elapsed().as_secs_f64()
        );
    }
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn an_isotropic_theta_is_recovered_from_independent_demonstrations() {
        assert_recovered("iso4_s0", 0.02, 1.0);
        assert_recovered("iso4_s1", 0.02, 1.0);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn an_anisotropic_rotated_theta_is_recovered_from_independent_demonstrations() {
        assert_recovered("aniso5x3_30_s0", 0.02, 1.0);
        assert_recovered("aniso5x3_30_s1", 0.02, 1.0);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_strongly_elongated_theta_is_recovered_from_independent_demonstrations() {
        assert_recovered("long10x2p5_100_s0", 0.02, 1.0);
        assert_recovered("long10x2p5_100_s1", 0.02, 1.0);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn one_avoiding_demonstration_is_enough_when_it_bends_as_the_papers_yumi_task() {
        // The paper learns its YuMi task from one demonstration with the
        // obstacle; a count of demonstrations is not what decides.
        assert_recovered("single_aniso5x3_30_s0", 0.02, 1.0);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn weakly_bent_demonstrations_still_determine_theta() {
        // Obstacles 4.5 to 5.5 sigma from the path: the paths bend 3 to 6 mm.
        let r = learn("weak_iso4_s0");
        assert!(r.learned, "{:?}", r.not_learned);
        let s = r.sensitivity.expect("searched");
        assert!(s[0].min(s[1]) < 0.05, "weak: {s:?}");
        for v in r.sigma_principal_m {
            assert!((v / 0.04 - 1.0).abs() <= 0.03, "{:?}", r.sigma_principal_m);
        }
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn demonstrations_that_do_not_bend_give_a_reason_instead_of_a_theta() {
        // Obstacles 7 to 8 sigma from the path: nothing bends, and the search
        // found 5.3 x 3.9 cm at -40 deg for a true 4 x 4 cm.
        let r = learn("far_iso4_s0");
        assert!(!r.learned);
        let why = r.not_learned.as_deref().expect("a reason");
        assert!(
            why.contains("do not determine theta") && why.contains("too far from the paths"),
            "{why}"
        );
        let config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
        let kept = config.classes[0].1.theta_m2;
        assert_eq!(r.theta_xy_m2[0][0], kept[(0, 0)]);
        assert_eq!(r.theta_xy_m2[1][1], kept[(1, 1)]);
        assert_eq!(r.theta_xy_m2[0][1], kept[(0, 1)]);
        let s = r.sensitivity.expect("searched");
        assert!(s[0].min(s[1]) < 0.001, "{s:?}");
    }
}
