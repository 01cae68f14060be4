//! The lift's GMM/GMR (paper 003, eq. 3-9) against scikit-learn's
//! GaussianMixture and a numpy GMR (goldens from
//! scripts/goldens/lift_gmm_goldens.py), and the paper's observation that
//! the generalised trajectory is loose at the start and tight at the grasp.

use apprentice_learner::lift::gmm::{
    Gmm, GmmConfig, GmmError, GmmInit, dataset, generalise, normalise,
};
use nalgebra::{Matrix4, Vector4};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    steps: usize,
    grasp_m: [f64; 3],
    demos: Vec<Demo>,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Demo {
    t_s: Vec<f64>,
    p_m: Vec<[f64; 3]>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    components: usize,
    reg_covar: f64,
    max_iter: usize,
    tol: f64,
    normalised: Vec<Vec<[f64; 3]>>,
    init_weights: Vec<f64>,
    init_means: Vec<[f64; 4]>,
    init_covariances: Vec<[[f64; 4]; 4]>,
    n_iter: usize,
    log_likelihood: f64,
    weights: Vec<f64>,
    means: Vec<[f64; 4]>,
    covariances: Vec<[[f64; 4]; 4]>,
    gmr_phase: Vec<f64>,
    gmr_beta: Vec<Vec<f64>>,
    gmr_mean_m: Vec<[f64; 3]>,
    gmr_cov_m2: Vec<[[f64; 3]; 3]>,
    gmr_mixture_cov_m2: Vec<[[f64; 3]; 3]>,
}

fn golden() -> Golden {
    serde_json::from_str(include_str!("../data/lift_gmm_golden.json")).unwrap()
}

fn mat4(m: &[[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| m[r][c])
}

fn rel(got: f64, want: f64, floor: f64) -> f64 {
    (got - want).abs() / want.abs().max(floor)
}

fn golden_gmm(c: &Case) -> Gmm {
    Gmm {
        weights: c.weights.clone(),
        means: c.means.iter().map(|m| Vector4::from(*m)).collect(),
        covariances: c.covariances.iter().map(mat4).collect(),
    }
}

fn data(g: &Golden, c: &Case) -> Vec<Vector4<f64>> {
    let normalised: Vec<Vec<[f64; 3]>> = g
        .demos
        .iter()
        .map(|d| normalise(&d.t_s, &d.p_m, g.steps).unwrap())
        .collect();
    // Resampling agrees with numpy's interp.
    for (n, want) in normalised.iter().zip(&c.normalised) {
        for (p, w) in n.iter().zip(want) {
            for a in 0..3 {
                assert!((p[a] - w[a]).abs() < 1e-12, "{}: resampling", c.name);
            }
        }
    }
    dataset(&normalised)
}

#[test]
fn resampling_and_time_split_initialisation_match_numpy() {
    let g = golden();
    for c in &g.cases {
        let x = data(&g, c);
        assert_eq!(x.len(), g.demos.len() * g.steps);
        let init = Gmm::time_split(&x, c.components, c.reg_covar).unwrap();
        for k in 0..c.components {
            assert!((init.weights[k] - c.init_weights[k]).abs() < 1e-15);
            let dm = (init.means[k] - Vector4::from(c.init_means[k])).abs().max();
            let dc = (init.covariances[k] - mat4(&c.init_covariances[k]))
                .abs()
                .max();
            assert!(
                dm < 1e-13 && dc < 1e-13,
                "{} component {k}: {dm} {dc}",
                c.name
            );
        }
    }
}

#[test]
fn em_log_likelihood_and_parameters_match_scikit_learn() {
    let g = golden();
    for c in &g.cases {
        let x = data(&g, c);
        let init = Gmm::time_split(&x, c.components, c.reg_covar).unwrap();
        let (gmm, trace) = init.fit_em(&x, c.reg_covar, c.max_iter, c.tol).unwrap();
        let ll = rel(trace.log_likelihood, c.log_likelihood, 1e-3);
        let (mut w, mut m, mut s) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..c.components {
            w = w.max(rel(gmm.weights[k], c.weights[k], 1e-3));
            for i in 0..4 {
                m = m.max(rel(gmm.means[k][i], c.means[k][i], 1e-3));
                for j in 0..4 {
                    // Relative to the component's covariance scale.
                    let scale =
                        c.covariances[k][i][i].abs().sqrt() * c.covariances[k][j][j].abs().sqrt();
                    s = s.max((gmm.covariances[k][(i, j)] - c.covariances[k][i][j]).abs() / scale);
                }
            }
        }
        println!(
            "{}: {} iterations (sklearn {}), log-likelihood {:.9} (sklearn {:.9}, rel {ll:.1e}), \
             weights {w:.1e}, means {m:.1e}, covariances {s:.1e}",
            c.name, trace.iterations, c.n_iter, trace.log_likelihood, c.log_likelihood
        );
        assert!(ll < 1e-6, "{}: log-likelihood rel {ll}", c.name);
        assert!(w < 1e-6 && m < 1e-6 && s < 1e-6, "{}: {w} {m} {s}", c.name);
        assert!(trace.converged);
        // EM improved on its start. (Not monotonically: reg_covar added
        // after each M-step makes it no longer the likelihood's maximiser,
        // and scikit-learn's trace dips the same way.)
        let first = trace.log_likelihood_per_iteration[0];
        assert!(
            trace.log_likelihood > first + 0.1,
            "{}: {first} -> {}",
            c.name,
            trace.log_likelihood
        );
    }
}

#[test]
fn gmr_matches_numpy_on_scikit_learns_parameters() {
    let g = golden();
    for c in &g.cases {
        let gmm = golden_gmm(c);
        let mut worst = [0.0f64; 4];
        for (j, &t) in c.gmr_phase.iter().enumerate() {
            let p = gmm.regress(t);
            for k in 0..c.components {
                worst[0] = worst[0].max((p.beta[k] - c.gmr_beta[j][k]).abs());
            }
            for a in 0..3 {
                worst[1] = worst[1].max(rel(p.mean_m[a], c.gmr_mean_m[j][a], 1e-3));
                for b in 0..3 {
                    let scale = c.gmr_cov_m2[j][a][a].sqrt() * c.gmr_cov_m2[j][b][b].sqrt();
                    worst[2] = worst[2]
                        .max((p.covariance_m2[(a, b)] - c.gmr_cov_m2[j][a][b]).abs() / scale);
                    let scale =
                        c.gmr_mixture_cov_m2[j][a][a].sqrt() * c.gmr_mixture_cov_m2[j][b][b].sqrt();
                    worst[3] = worst[3].max(
                        (p.mixture_covariance_m2[(a, b)] - c.gmr_mixture_cov_m2[j][a][b]).abs()
                            / scale,
                    );
                }
            }
        }
        println!(
            "{}: beta {:.1e}, mean {:.1e}, cov {:.1e}, mixture cov {:.1e}",
            c.name, worst[0], worst[1], worst[2], worst[3]
        );
        assert!(worst.iter().all(|w| *w < 1e-9), "{}: {worst:?}", c.name);
    }
}

#[test]
fn the_whole_pipeline_reproduces_the_golden_gmr_mean_to_1e_6() {
    let g = golden();
    for c in &g.cases {
        let demos: Vec<(Vec<f64>, Vec<[f64; 3]>)> = g
            .demos
            .iter()
            .map(|d| (d.t_s.clone(), d.p_m.clone()))
            .collect();
        let cfg = GmmConfig {
            components: c.components,
            steps: g.steps,
            reg_covar: c.reg_covar,
            max_iter: c.max_iter,
            tol: c.tol,
            init: GmmInit::TimeSplit,
        };
        let out = generalise(&demos, &cfg).unwrap();
        let mut worst = 0.0f64;
        for (p, w) in out.points.iter().zip(&c.gmr_mean_m) {
            for (a, want) in w.iter().enumerate() {
                worst = worst.max(rel(p.mean_m[a], *want, 1e-3));
            }
        }
        println!("{}: GMR mean rel {worst:.1e}", c.name);
        assert!(worst < 1e-6, "{}: {worst}", c.name);
    }
}

#[test]
fn the_generalised_trajectory_is_loose_at_the_start_and_tight_at_the_grasp() {
    let g = golden();
    let demos: Vec<(Vec<f64>, Vec<[f64; 3]>)> = g
        .demos
        .iter()
        .map(|d| (d.t_s.clone(), d.p_m.clone()))
        .collect();
    let out = generalise(&demos, &GmmConfig::default()).unwrap();
    let first = out.points.first().unwrap();
    let last = out.points.last().unwrap();
    let (start_tr, end_tr) = (first.covariance_m2.trace(), last.covariance_m2.trace());
    println!(
        "GMR std at the start {:.1} mm, at the grasp {:.2} mm",
        start_tr.sqrt() * 1e3,
        end_tr.sqrt() * 1e3
    );
    // The starts spread over +-12 cm, the grasps within a millimetre.
    assert!(start_tr.sqrt() > 0.02, "{start_tr}");
    assert!(end_tr.sqrt() < 0.003, "{end_tr}");
    assert!(start_tr > 100.0 * end_tr);
    // The grasp point itself is reproduced.
    // The grasp point itself is reproduced, within the GMR's own 2 sigma
    // (the last component's linear fit lags the converging approach).
    let err = (last.mean_m - nalgebra::Vector3::from(g.grasp_m)).norm();
    println!("grasp error {:.2} mm", err * 1e3);
    assert!(
        err < 0.005 && err < 2.0 * end_tr.sqrt(),
        "grasp error {err}"
    );
}

#[test]
fn kmeans_initialisation_fits_as_well_as_the_time_split() {
    let g = golden();
    let c = &g.cases[0];
    let x = data(&g, c);
    let cfg = |init| GmmConfig {
        init,
        ..GmmConfig::default()
    };
    let (_, split) = Gmm::fit(&x, &cfg(GmmInit::TimeSplit)).unwrap();
    let (km, kmt) = Gmm::fit(&x, &cfg(GmmInit::KMeans { seed: 3 })).unwrap();
    println!(
        "mean log-likelihood: time split {:.4}, k-means {:.4}",
        split.log_likelihood, kmt.log_likelihood
    );
    assert!(kmt.log_likelihood.is_finite());
    assert!((kmt.log_likelihood - split.log_likelihood).abs() < 0.5);
    assert!((km.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    // Deterministic for a seed.
    let (km2, _) = Gmm::fit(&x, &cfg(GmmInit::KMeans { seed: 3 })).unwrap();
    assert_eq!(km, km2);
}

#[test]
fn bad_input_is_a_clear_error() {
    let e = normalise(&[0.0, 1.0, 1.0], &[[0.0; 3]; 3], 100).unwrap_err();
    assert!(e.contains("t_s[2]"), "{e}");
    let e = normalise(&[0.0], &[[0.0; 3]], 100).unwrap_err();
    assert!(e.contains("at least 2"), "{e}");
    let e = normalise(&[0.0, 1.0], &[[0.0; 3]], 100).unwrap_err();
    assert!(e.contains("2 times but 1 positions"), "{e}");
    let e = normalise(&[0.0, 1.0], &[[0.0; 3], [f64::NAN, 0.0, 0.0]], 100).unwrap_err();
    assert!(e.contains("position 1"), "{e}");
    let e = generalise(&[], &GmmConfig::default()).unwrap_err();
    assert_eq!(e, GmmError::Empty);
    let e = generalise(
        &[
            (vec![0.0, 1.0], vec![[0.0; 3]; 2]),
            (vec![1.0, 0.0], vec![[0.0; 3]; 2]),
        ],
        &GmmConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(e, GmmError::Demo { demo: 1, .. }), "{e}");
    let e = GmmConfig {
        components: 0,
        ..GmmConfig::default()
    }
    .validate()
    .unwrap_err();
    assert!(e.to_string().contains("components"), "{e}");
    // Identical demonstrations without regularisation: a singular
    // covariance is reported, not a panic.
    let same = vec![(vec![0.0, 1.0], vec![[0.1, 0.2, 0.3]; 2]); 3];
    let e = generalise(
        &same,
        &GmmConfig {
            reg_covar: 0.0,
            ..GmmConfig::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, GmmError::Singular { .. }), "{e}");
}
