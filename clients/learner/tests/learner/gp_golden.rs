//! GP regression against scikit-learn's GaussianProcessRegressor
//! (scripts/goldens/gp_goldens.py): the algebra at a fixed kernel, the
//! marginal-likelihood optimum, and the predictions there.

use apprentice_learner::lfd::gp::{FitOptions, Gp, GpError, Kernel};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    init: Init,
    x: Vec<f64>,
    x_test: Vec<f64>,
    axes: Vec<Axis>,
}

#[derive(Deserialize)]
struct Init {
    signal_variance: f64,
    length_scale: f64,
    noise_variance: f64,
}

#[derive(Deserialize)]
struct Axis {
    y: Vec<f64>,
    fixed_lml: f64,
    fixed_mean: Vec<f64>,
    fixed_std: Vec<f64>,
    theta: Vec<f64>,
    lml: f64,
    mean: Vec<f64>,
    std: Vec<f64>,
}

fn golden() -> Golden {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/gp_golden.json"
    ))
    .expect("golden file");
    serde_json::from_str(&text).expect("golden JSON")
}

fn init(g: &Golden) -> Kernel {
    Kernel {
        signal_variance: g.init.signal_variance,
        length_scale: g.init.length_scale,
        noise_variance: g.init.noise_variance,
    }
}

/// Largest |a - b| / max(|b|, floor).
fn max_rel(a: &[f64], b: &[f64], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(floor))
        .fold(0.0, f64::max)
}

#[test]
fn fixed_kernel_matches_scikit_learn() {
    let g = golden();
    let options = FitOptions {
        optimise: false,
        ..FitOptions::default()
    };
    for (a, axis) in g.axes.iter().enumerate() {
        let gp = Gp::fit(&g.x, &axis.y, init(&g), &options).unwrap();
        let (mean, var) = gp.predict(&g.x_test);
        let std: Vec<f64> = var.iter().map(|v| v.sqrt()).collect();
        let rm = max_rel(&mean, &axis.fixed_mean, 1e-3);
        let rs = max_rel(&std, &axis.fixed_std, 1e-6);
        let rl = ((gp.log_marginal_likelihood() - axis.fixed_lml) / axis.fixed_lml).abs();
        println!("axis {a} fixed: mean rel {rm:.2e}, std rel {rs:.2e}, lml rel {rl:.2e}");
        assert!(
            rm < 1e-9 && rs < 1e-9 && rl < 1e-12,
            "axis {a}: {rm} {rs} {rl}"
        );
    }
}

#[test]
fn marginal_likelihood_optimum_and_predictions_match_scikit_learn() {
    let g = golden();
    for (a, axis) in g.axes.iter().enumerate() {
        let gp = Gp::fit(&g.x, &axis.y, init(&g), &FitOptions::default()).unwrap();
        let theta = gp.kernel().theta();
        let dtheta = theta
            .iter()
            .zip(&axis.theta)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        let rl = ((gp.log_marginal_likelihood() - axis.lml) / axis.lml).abs();
        let (mean, var) = gp.predict(&g.x_test);
        let std: Vec<f64> = var.iter().map(|v| v.sqrt()).collect();
        // Relative to the value, with a floor at the scale of the data (m)
        // for the mean and of the noise for the std.
        let rm = max_rel(&mean, &axis.mean, 1e-3);
        let rs = max_rel(&std, &axis.std, 1e-6);
        println!(
            "axis {a} fitted: theta {theta:.6?} (max |d theta| {dtheta:.1e}), lml rel {rl:.1e}, mean rel {rm:.1e}, std rel {rs:.1e}"
        );
        assert!(
            dtheta < 1e-5,
            "axis {a}: theta {theta:?} vs {:?}",
            axis.theta
        );
        assert!(
            rl < 1e-9,
            "axis {a}: lml {} vs {}",
            gp.log_marginal_likelihood(),
            axis.lml
        );
        assert!(rm < 1e-6 && rs < 1e-6, "axis {a}: mean {rm}, std {rs}");
        // Our optimum is at least as likely as the reference's.
        assert!(gp.log_marginal_likelihood() >= axis.lml - 1e-9 * axis.lml.abs());
    }
}

#[test]
fn latent_variance_is_the_predictive_variance_without_the_noise() {
    let g = golden();
    let gp = Gp::fit(&g.x, &g.axes[0].y, init(&g), &FitOptions::default()).unwrap();
    let (_, var) = gp.predict(&g.x_test);
    let (_, latent) = gp.predict_latent(&g.x_test);
    let (_, y_std) = gp.normalisation();
    let noise = gp.kernel().noise_variance * y_std * y_std;
    for (v, l) in var.iter().zip(&latent) {
        assert!((v - l - noise).abs() < 1e-15 + 1e-12 * v, "{v} {l} {noise}");
    }
    // Inside the data the mean function is known to a fraction of the noise.
    let inside = g.x_test.iter().position(|&x| x > 0.5).unwrap();
    assert!(
        latent[inside] < 0.25 * noise,
        "{} vs noise {noise}",
        latent[inside]
    );
}

#[test]
fn bad_input_is_refused() {
    let k = Kernel {
        signal_variance: 1.0,
        length_scale: 0.1,
        noise_variance: 1e-2,
    };
    let o = FitOptions::default();
    assert!(matches!(
        Gp::fit(&[], &[], k, &o),
        Err(GpError::Shape { .. })
    ));
    assert!(matches!(
        Gp::fit(&[0.0, 1.0], &[1.0], k, &o),
        Err(GpError::Shape { .. })
    ));
    assert!(matches!(
        Gp::fit(&[0.0, f64::NAN], &[1.0, 2.0], k, &o),
        Err(GpError::NotFinite {
            what: "input",
            index: 1
        })
    ));
    assert!(matches!(
        Gp::fit(&[0.0, 1.0], &[1.0, f64::INFINITY], k, &o),
        Err(GpError::NotFinite {
            what: "target",
            index: 1
        })
    ));
    let bad = Kernel {
        length_scale: -1.0,
        ..k
    };
    assert!(matches!(
        Gp::fit(&[0.0, 1.0], &[1.0, 2.0], bad, &o),
        Err(GpError::BadKernel { .. })
    ));
    // A constant target: scale 1, mean exact.
    let gp = Gp::fit(&[0.0, 0.5, 1.0], &[2.0, 2.0, 2.0], k, &o).unwrap();
    let (m, _) = gp.predict(&[0.25]);
    assert!((m[0] - 2.0).abs() < 1e-12);
}

#[test]
fn pure_noise_is_read_as_noise() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let normal = Normal::new(0.0, 0.0015).unwrap();
    let x: Vec<f64> = (0..200).map(|i| (i % 50) as f64 / 49.0).collect();
    let y: Vec<f64> = x.iter().map(|_| 0.45 + normal.sample(&mut rng)).collect();
    let k = Kernel {
        signal_variance: 1.0,
        length_scale: 0.2,
        noise_variance: 1e-2,
    };
    let options = FitOptions {
        length_scale_bounds: (0.05, 10.0),
        ..FitOptions::default()
    };
    let gp = Gp::fit(&x, &y, k, &options).unwrap();
    let (_, y_std) = gp.normalisation();
    let noise = gp.kernel().noise_variance.sqrt() * y_std;
    println!(
        "pure noise: kernel {:?}, noise {:.3} mm (drawn 1.5 mm)",
        gp.kernel(),
        noise * 1e3
    );
    assert!((noise / 0.0015 - 1.0).abs() < 0.15, "{noise}");
}
