//! The lift's calibration (paper 003, eq. 1): known transforms recovered
//! from noisy pairs by both estimates, eq. 1's normal equations as the
//! independent reference for the affine fit, degenerate input refused,
//! and the pairs CSV's errors.

use std::path::Path;

use apprentice_learner::lift::calibration::{
    CalibrationConfig, CalibrationError, CalibrationMethod, PointPair, calibrate, read_pairs_csv,
};
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn truth() -> (Rotation3<f64>, Vector3<f64>) {
    (
        Rotation3::from_scaled_axis(Vector3::new(0.3, -0.2, 0.9)),
        Vector3::new(0.12, -0.4, 0.8),
    )
}

/// `n` pairs: external points spread over a 0.4 m cube, internal ones the
/// true map (times `scale`) plus N(0, noise^2) per axis.
fn pairs(n: usize, scale: f64, noise_m: f64, seed: u64) -> Vec<PointPair> {
    let (r, t) = truth();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_m).unwrap();
    (0..n)
        .map(|_| {
            let e = Vector3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(0.0..0.4),
            );
            let mut i = r * e * scale + t;
            for v in i.iter_mut() {
                *v += noise.sample(&mut rng);
            }
            PointPair::new(e.into(), i.into())
        })
        .collect()
}

fn cfg(method: CalibrationMethod) -> CalibrationConfig {
    CalibrationConfig {
        method,
        ..CalibrationConfig::default()
    }
}

/// Largest error of the fitted map against the truth at fresh points, m.
fn held_out_error_m(c: &apprentice_learner::lift::calibration::Calibration, scale: f64) -> f64 {
    let (r, t) = truth();
    pairs(200, 1.0, 0.0, 999)
        .iter()
        .map(|p| {
            let want = r * p.external.p_m * scale + t;
            (c.transform.apply(p.external).p_m - want).norm()
        })
        .fold(0.0, f64::max)
}

#[test]
fn noise_free_pairs_give_the_true_transform_exactly_with_every_method() {
    let (r, t) = truth();
    for method in [
        CalibrationMethod::Rigid,
        CalibrationMethod::RigidScaled,
        CalibrationMethod::Affine,
    ] {
        let c = calibrate(&pairs(12, 1.0, 0.0, 1), &cfg(method)).unwrap();
        let m = c.transform.matrix();
        let lin_err = (m.fixed_view::<3, 3>(0, 0) - r.matrix()).abs().max();
        let t_err = (m.fixed_view::<3, 1>(0, 3) - t).abs().max();
        assert!(
            lin_err < 1e-12 && t_err < 1e-12,
            "{method:?}: {lin_err} {t_err}"
        );
        assert!(c.residuals.max_m < 1e-12, "{method:?}");
        assert!((c.scale - 1.0).abs() < 1e-12);
        assert_eq!(
            m.row(3).iter().copied().collect::<Vec<_>>(),
            [0.0, 0.0, 0.0, 1.0]
        );
    }
}

#[test]
fn both_estimates_recover_a_known_transform_from_noisy_pairs() {
    // 1 mm noise per axis on 40 pairs over a 0.4 m cube.
    let noisy = pairs(40, 1.0, 0.001, 7);
    for method in [CalibrationMethod::Rigid, CalibrationMethod::Affine] {
        let c = calibrate(&noisy, &cfg(method)).unwrap();
        let err = held_out_error_m(&c, 1.0);
        println!(
            "{method:?}: rms {:.3} mm, max {:.3} mm, held-out max error {:.3} mm",
            c.residuals.rms_m * 1e3,
            c.residuals.max_m * 1e3,
            err * 1e3
        );
        assert!(err < 1.5e-3, "{method:?}: held-out error {err}");
        // The residual of 3-D noise of 1 mm per axis: about sqrt(3) mm,
        // less the fitted parameters' share.
        let expected = 3f64.sqrt() * 1e-3;
        assert!(
            c.residuals.rms_m > 0.7 * expected && c.residuals.rms_m < 1.2 * expected,
            "{method:?}: rms {}",
            c.residuals.rms_m
        );
        assert_eq!(c.residuals.per_pair_m.len(), 40);
        assert!((c.residuals.max_m - c.residuals.per_pair_m[c.residuals.max_index]).abs() < 1e-15);
    }
    let rigid = calibrate(&noisy, &cfg(CalibrationMethod::Rigid)).unwrap();
    assert!(rigid.orthonormality_error < 1e-12);
    assert!(rigid.rigid().is_some());
    let affine = calibrate(&noisy, &cfg(CalibrationMethod::Affine)).unwrap();
    assert!(
        affine.orthonormality_error > 1e-6,
        "noise bends the affine fit"
    );
    assert!(affine.rigid().is_none());
}

#[test]
fn the_affine_fit_is_eq_1s_normal_equations_solution() {
    let p = pairs(25, 1.03, 0.002, 3);
    let c = calibrate(&p, &cfg(CalibrationMethod::Affine)).unwrap();
    // Eq. 1 literally: H = (A^T A)^-1 A^T B, rows [x y z 1], H is 4x3.
    let a = DMatrix::from_fn(
        p.len(),
        4,
        |r, k| {
            if k < 3 { p[r].external.p_m[k] } else { 1.0 }
        },
    );
    let b = DMatrix::from_fn(p.len(), 3, |r, k| p[r].internal.p_m[k]);
    let h = (a.transpose() * &a).try_inverse().unwrap() * a.transpose() * b;
    let m = c.transform.matrix();
    for r in 0..3 {
        for k in 0..4 {
            assert!((m[(r, k)] - h[(k, r)]).abs() < 1e-10, "({r},{k})");
        }
    }
}

#[test]
fn a_uniform_scale_error_is_recovered_by_the_scaled_and_affine_fits_not_the_rigid() {
    let p = pairs(40, 1.02, 0.0005, 11);
    let scaled = calibrate(&p, &cfg(CalibrationMethod::RigidScaled)).unwrap();
    let rigid = calibrate(&p, &cfg(CalibrationMethod::Rigid)).unwrap();
    let affine = calibrate(&p, &cfg(CalibrationMethod::Affine)).unwrap();
    assert!((scaled.scale - 1.02).abs() < 1e-3, "{}", scaled.scale);
    assert!((affine.scale - 1.02).abs() < 2e-3, "{}", affine.scale);
    assert!(held_out_error_m(&scaled, 1.02) < 1e-3);
    assert!(held_out_error_m(&affine, 1.02) < 1.5e-3);
    assert!(
        rigid.residuals.rms_m > 3.0 * scaled.residuals.rms_m,
        "rigid {} vs scaled {}",
        rigid.residuals.rms_m,
        scaled.residuals.rms_m
    );
}

#[test]
fn with_few_pairs_the_affine_fit_overfits_the_noise() {
    // 6 pairs, 2 mm noise: over 200 draws the affine map's residual on its
    // own pairs is smaller than the rigid one's, but its error at new
    // points larger (the module docs' advice).
    let (mut fit_rigid, mut fit_affine, mut new_rigid, mut new_affine) = (0.0, 0.0, 0.0, 0.0);
    for seed in 0..200 {
        let p = pairs(6, 1.0, 0.002, 1000 + seed);
        let r = calibrate(&p, &cfg(CalibrationMethod::Rigid)).unwrap();
        let a = calibrate(&p, &cfg(CalibrationMethod::Affine)).unwrap();
        fit_rigid += r.residuals.rms_m;
        fit_affine += a.residuals.rms_m;
        new_rigid += held_out_error_m(&r, 1.0);
        new_affine += held_out_error_m(&a, 1.0);
    }
    println!(
        "mean fit rms rigid {:.2} mm affine {:.2} mm; held-out max rigid {:.2} mm affine {:.2} mm",
        fit_rigid / 0.2,
        fit_affine / 0.2,
        new_rigid / 0.2,
        new_affine / 0.2
    );
    assert!(fit_affine < 0.8 * fit_rigid);
    assert!(new_affine > 1.5 * new_rigid);
}

#[test]
fn degenerate_pairs_are_refused_with_a_clear_error() {
    // Fewer than 4.
    let e = calibrate(&pairs(3, 1.0, 0.0, 1), &cfg(CalibrationMethod::Rigid)).unwrap_err();
    assert!(
        matches!(e, CalibrationError::TooFewPairs { got: 3, min: 4 }),
        "{e}"
    );
    // Collinear: every method.
    let line: Vec<PointPair> = (0..10)
        .map(|i| {
            let s = i as f64 * 0.05;
            PointPair::new([s, 2.0 * s, -s], [0.1 + s, 0.2, 0.3 - s])
        })
        .collect();
    for method in [CalibrationMethod::Rigid, CalibrationMethod::Affine] {
        let e = calibrate(&line, &cfg(method)).unwrap_err();
        assert!(
            matches!(
                e,
                CalibrationError::Degenerate {
                    shape: "collinear",
                    ..
                }
            ),
            "{method:?}: {e}"
        );
        assert!(e.to_string().contains("collinear"), "{e}");
    }
    // Coplanar: enough for the rigid fit, not for the 12 affine entries.
    let (r, t) = truth();
    let plane: Vec<PointPair> = (0..16)
        .map(|i| {
            let e = Vector3::new((i % 4) as f64 * 0.1, (i / 4) as f64 * 0.1, 0.3);
            PointPair::new(e.into(), (r * e + t).into())
        })
        .collect();
    let rigid = calibrate(&plane, &cfg(CalibrationMethod::Rigid)).unwrap();
    assert!((rigid.transform.linear - r.matrix()).abs().max() < 1e-12);
    let e = calibrate(&plane, &cfg(CalibrationMethod::Affine)).unwrap_err();
    assert!(
        matches!(
            e,
            CalibrationError::Degenerate {
                shape: "coplanar",
                side: "external",
                ..
            }
        ),
        "{e}"
    );
    // Not finite.
    let mut bad = pairs(8, 1.0, 0.0, 2);
    bad[5].internal.p_m.y = f64::NAN;
    let e = calibrate(&bad, &cfg(CalibrationMethod::Rigid)).unwrap_err();
    assert!(matches!(e, CalibrationError::NotFinite { index: 5 }), "{e}");
    // A bad setting.
    let e = calibrate(
        &pairs(8, 1.0, 0.0, 2),
        &CalibrationConfig {
            min_pairs: 2,
            ..CalibrationConfig::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("min_pairs"), "{e}");
}

#[test]
fn a_reflection_is_never_returned_as_the_rigid_rotation() {
    // Internal points mirrored (y negated): the best proper rotation, not
    // the reflection that would fit exactly.
    let p: Vec<PointPair> = pairs(20, 1.0, 0.0, 5)
        .into_iter()
        .map(|q| {
            let e = q.external.p_m;
            PointPair::new(e.into(), [e.x, -e.y, e.z])
        })
        .collect();
    let c = calibrate(&p, &cfg(CalibrationMethod::Rigid)).unwrap();
    let det = c.transform.linear.determinant();
    assert!((det - 1.0).abs() < 1e-12, "det {det}");
    assert!(c.residuals.rms_m > 1e-3);
    let l: Matrix3<f64> = c.transform.linear;
    assert!((l.transpose() * l - Matrix3::identity()).abs().max() < 1e-12);
}

#[test]
fn the_pairs_csv_reads_in_any_column_order_with_or_without_units() {
    let text = "# calibration run 3\nbase_x_m, base_y_m, base_z_m, ext_x, ext_y, ext_z\n\
                0.5,0.1,0.2, 1,2,3\n\
                # a comment\n\
                0.6,0.1,0.2, 1.5,2,3\n";
    let p = read_pairs_csv(text.as_bytes(), Path::new("pairs.csv")).unwrap();
    assert_eq!(p.len(), 2);
    assert_eq!(p[1].external.p_m, Vector3::new(1.5, 2.0, 3.0));
    assert_eq!(p[1].internal.p_m, Vector3::new(0.6, 0.1, 0.2));
}

#[test]
fn bad_pairs_files_name_the_file_line_and_column() {
    let check = |text: &str, want: &[&str]| {
        let e = read_pairs_csv(text.as_bytes(), Path::new("pairs.csv")).unwrap_err();
        let msg = e.to_string();
        for w in want {
            assert!(msg.contains(w), "{msg:?} lacks {w:?}");
        }
    };
    let header = "ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m\n";
    check(
        &format!("{header}1,2,3,4,5,6\n1,2,x3,4,5,6\n"),
        &["pairs.csv:3:", "ext_z_m", "\"x3\"", "not a number"],
    );
    check(
        &format!("{header}1,2,3,4,5\n"),
        &["pairs.csv:2:", "5 field(s)"],
    );
    check(
        &format!("{header}1,2,3,4,5,inf\n"),
        &["pairs.csv:2:", "not finite"],
    );
    check(
        &format!("{header}1,2,3,4,5,6\n1,2,3,1e308,5,6\n"),
        &["pairs.csv:3:", "base_x_m", "beyond 1000 m"],
    );
    check(
        "ext_x_m,ext_y_m,base_x_m,base_y_m,base_z_m\n1,2,3,4,5\n",
        &["pairs.csv:1:", "missing column ext_z_m"],
    );
    check(
        "ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m,ext_x\n",
        &["pairs.csv:1:", "ext_x_m appears twice"],
    );
    check(
        "ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_zz\n",
        &["pairs.csv:1:", "unknown column \"base_zz\""],
    );
    // Comment and empty lines count: the line named is the file's.
    check(
        "# run 3\n# robot left arm\next_x_m,ext_y_m,ext_q_m,base_x_m,base_y_m,base_z_m\n",
        &["pairs.csv:3:", "unknown column \"ext_q_m\""],
    );
    check(
        &format!("{header}# a\n\n# b\n1,2,3,4,5\n"),
        &["pairs.csv:5:", "5 field(s)"],
    );
    check(
        &format!("# c\n{header}# a\n1,2,x,4,5,6\n"),
        &["pairs.csv:4:", "\"x\" is not a number"],
    );
    check("", &["pairs.csv", "missing column"]);
    check(&format!("{header}1,2,3,4,5,\u{fffd}\n"), &["pairs.csv:2:"]);
}

#[test]
fn a_pairs_file_beyond_the_pair_limit_is_refused_at_its_line() {
    use apprentice_learner::lift::calibration::MAX_PAIRS;
    let mut text = String::from("ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m\n");
    for i in 0..=MAX_PAIRS {
        let x = i as f64 * 1e-3;
        text.push_str(&format!("{x},0,0,{x},0,0\n"));
    }
    let e = read_pairs_csv(text.as_bytes(), Path::new("big.csv")).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("big.csv")
            && m.contains("100000 pairs")
            && m.contains(&format!("{}", MAX_PAIRS + 2)),
        "{m}"
    );
}
