//! The expected-deviation GP against scikit-learn (goldens from
//! scripts/goldens/iedl_gp_goldens.py), its incremental factor against a
//! batch Cholesky, its gradients against finite differences.

use apprentice_learner::iedl::gp::{ArdKernel, GpError, IncrementalGp};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    widths: Vec<f64>,
    signal_variance: f64,
    noise_variance: f64,
    prior_mean: f64,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    query: Vec<Vec<f64>>,
    mean: Vec<f64>,
    std: Vec<f64>,
}

fn golden() -> Golden {
    serde_json::from_str(include_str!("../data/iedl_gp_golden.json")).unwrap()
}

fn fitted(c: &Case) -> IncrementalGp {
    let mut gp = IncrementalGp::new(ArdKernel {
        signal_variance: c.signal_variance,
        widths: c.widths.clone(),
        noise_variance: c.noise_variance,
        prior_mean: c.prior_mean,
    })
    .unwrap();
    for (x, y) in c.x.iter().zip(&c.y) {
        gp.add(x, *y).unwrap();
    }
    gp
}

#[test]
fn mean_and_std_match_scikit_learn_when_built_one_example_at_a_time() {
    for c in golden().cases {
        let gp = fitted(&c);
        let (mut worst_mean, mut worst_std) = (0.0f64, 0.0f64);
        for (q, (m, s)) in c.query.iter().zip(c.mean.iter().zip(&c.std)) {
            let p = gp.predict(q).unwrap();
            worst_mean = worst_mean.max((p.mean - m).abs() / m.abs().max(1e-3));
            worst_std = worst_std.max((p.std() - s).abs() / s.abs().max(1e-3));
        }
        println!(
            "{}: mean rel {worst_mean:.1e}, std rel {worst_std:.1e}",
            c.name
        );
        assert!(worst_mean < 1e-6, "{}: mean {worst_mean}", c.name);
        assert!(worst_std < 1e-6, "{}: std {worst_std}", c.name);
    }
}

#[test]
fn the_extended_factor_equals_a_batch_cholesky() {
    let c = golden().cases.remove(0);
    let gp = fitted(&c);
    let n = c.x.len();
    let k = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        gp.kernel().eval(&c.x[i], &c.x[j]) + if i == j { c.noise_variance } else { 0.0 }
    });
    let batch = k.cholesky().unwrap().l();
    let diff = (gp.factor() - &batch).abs().max();
    assert!(diff < 1e-12, "{diff}");
}

#[test]
fn the_gradients_of_mean_and_std_match_finite_differences() {
    let c = golden().cases.remove(0);
    let gp = fitted(&c);
    let h = 1e-7;
    for q in c.query.iter().take(10) {
        let (mut dm, mut ds) = ([0.0; 4], [0.0; 4]);
        gp.predict_with_gradient(q, &mut dm, &mut ds).unwrap();
        for d in 0..4 {
            let (mut a, mut b) = (q.clone(), q.clone());
            a[d] += h;
            b[d] -= h;
            let (pa, pb) = (gp.predict(&a).unwrap(), gp.predict(&b).unwrap());
            let fm = (pa.mean - pb.mean) / (2.0 * h);
            let fs = (pa.std() - pb.std()) / (2.0 * h);
            assert!(
                (dm[d] - fm).abs() < 1e-5 * fm.abs().max(1.0),
                "d mean/d x{d}: {} vs {fm}",
                dm[d]
            );
            assert!(
                (ds[d] - fs).abs() < 1e-5 * fs.abs().max(1.0),
                "d std/d x{d}: {} vs {fs}",
                ds[d]
            );
        }
    }
}

#[test]
fn bad_kernels_inputs_and_repeated_noise_free_examples_are_refused() {
    let k = |widths: Vec<f64>, noise: f64| ArdKernel {
        signal_variance: 1.0,
        widths,
        noise_variance: noise,
        prior_mean: 0.0,
    };
    assert!(matches!(
        IncrementalGp::new(k(vec![0.2, 0.0], 0.0)),
        Err(GpError::BadKernel { name: "widths", .. })
    ));
    assert!(IncrementalGp::new(k(vec![], 0.0)).is_err());
    let mut gp = IncrementalGp::new(k(vec![0.2, 0.02], 0.0)).unwrap();
    // The prior far from data.
    let p = gp.predict(&[0.3, 0.1]).unwrap();
    assert_eq!((p.mean, p.variance), (0.0, 1.0));
    gp.add(&[0.3, 0.1], 0.9).unwrap();
    assert!(matches!(
        gp.add(&[0.3, 0.1], 0.8),
        Err(GpError::Singular { index: 1, .. })
    ));
    assert!(matches!(
        gp.add(&[0.3], 0.8),
        Err(GpError::Dimension { got: 1, want: 2 })
    ));
    assert!(matches!(
        gp.add(&[0.3, f64::NAN], 0.8),
        Err(GpError::NotFinite { what: "input", .. })
    ));
    assert!(matches!(
        gp.add(&[0.4, 0.1], f64::INFINITY),
        Err(GpError::NotFinite { what: "target", .. })
    ));
    // Nothing changed by the refusals.
    assert_eq!(gp.len(), 1);
    let p = gp.predict(&[0.3, 0.1]).unwrap();
    assert!((p.mean - 0.9).abs() < 1e-12 && p.variance < 1e-12, "{p:?}");
}
