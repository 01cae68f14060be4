//! Robot model against independent references: FK against goldens from
//! roboticstoolbox-python (scripts/goldens/fk_goldens.py), the Jacobian
//! against central finite differences of FK, and URDF error handling.

use apprentice_daemon::robot::{
    Jacobian, JointVector, MAX_JOINTS, RobotError, RobotModel, pose_to_arrays,
};
use nalgebra::{Isometry3, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    source: String,
    robot: String,
    flange_link: String,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    q: Vec<f64>,
    position_m: [f64; 3],
    orientation_xyzw: [f64; 4],
}

fn golden(file: &str) -> Golden {
    let path = format!("{}/tests/data/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn joint_vector(q: &[f64]) -> JointVector {
    let mut v = JointVector::zeros();
    v.as_mut_slice()[..q.len()].copy_from_slice(q);
    v
}

fn check_against_goldens(file: &str) {
    let g = golden(file);
    let model = RobotModel::builtin(&g.robot).unwrap();
    assert_eq!(model.flange_link, g.flange_link, "{}", g.source);
    assert!(g.cases.len() >= 50, "{file}: only {} cases", g.cases.len());
    for (k, c) in g.cases.iter().enumerate() {
        assert_eq!(c.q.len(), model.joint_count(), "{file} case {k}");
        let (p, q) = pose_to_arrays(&model.fk(&joint_vector(&c.q)));
        let dp = (0..3)
            .map(|i| (p[i] - c.position_m[i]).abs())
            .fold(0.0, f64::max);
        // q and -q are the same rotation.
        let dq_plus = (0..4)
            .map(|i| (q[i] - c.orientation_xyzw[i]).abs())
            .fold(0.0, f64::max);
        let dq_minus = (0..4)
            .map(|i| (q[i] + c.orientation_xyzw[i]).abs())
            .fold(0.0, f64::max);
        let dq = dq_plus.min(dq_minus);
        assert!(
            dp < 1e-9,
            "{file} case {k} q={:?}: position off by {dp} m",
            c.q
        );
        assert!(
            dq < 1e-9,
            "{file} case {k} q={:?}: quaternion off by {dq}",
            c.q
        );
    }
}

#[test]
fn panda_fk_matches_roboticstoolbox_goldens() {
    check_against_goldens("fk_panda.json");
}

#[test]
fn ur5_fk_matches_roboticstoolbox_goldens() {
    check_against_goldens("fk_ur5.json");
}

/// Rotation vector (axis * angle) of a rotation matrix with angle < pi/2,
/// from its skew part: accurate for the tiny angles of finite differences,
/// where acos-based logs lose half the digits.
fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) / 2.0;
    let s = v.norm(); // sin(angle)
    if s < 1e-300 { v } else { v * (s.asin() / s) }
}

fn random_q(model: &RobotModel, rng: &mut ChaCha8Rng) -> JointVector {
    let mut q = JointVector::zeros();
    for i in 0..model.joint_count() {
        q[i] = rng.random_range(model.limits.lower_rad[i]..=model.limits.upper_rad[i]);
    }
    q
}

fn check_jacobian(model: &RobotModel, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let h = 1e-6;
    for _ in 0..30 {
        let q = random_q(model, &mut rng);
        let mut jac = Jacobian::from_element(f64::NAN);
        let pose = model.fk_jacobian(&q, &mut jac);
        assert_eq!(pose, model.fk(&q));
        for i in 0..MAX_JOINTS {
            let col = jac.column(i);
            if i >= model.joint_count() {
                assert!(col.iter().all(|v| *v == 0.0), "unused column {i} not zero");
                continue;
            }
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (tp, tm): (Isometry3<f64>, Isometry3<f64>) = (model.fk(&qp), model.fk(&qm));
            let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let rp = tp.rotation.to_rotation_matrix().into_inner();
            let rm = tm.rotation.to_rotation_matrix().into_inner();
            let ang = log_so3(&(rp * rm.transpose())) / (2.0 * h);
            let err_lin = (col.fixed_rows::<3>(0) - lin).amax();
            let err_ang = (col.fixed_rows::<3>(3) - ang).amax();
            assert!(
                err_lin < 1e-6,
                "{} joint {i} q={q:?}: linear column off by {err_lin}",
                model.name
            );
            assert!(
                err_ang < 1e-6,
                "{} joint {i} q={q:?}: angular column off by {err_ang}",
                model.name
            );
        }
    }
}

#[test]
fn panda_jacobian_matches_finite_differences_of_fk() {
    check_jacobian(&RobotModel::builtin("panda").unwrap(), 1);
}

#[test]
fn ur5_jacobian_matches_finite_differences_of_fk() {
    check_jacobian(&RobotModel::builtin("ur5").unwrap(), 2);
}

const PRISMATIC_ROBOT: &str = r#"<robot name="gantry">
  <link name="ground"/><link name="carriage"/><link name="arm"/><link name="tip"/>
  <joint name="rail" type="prismatic"><parent link="ground"/><child link="carriage"/>
    <origin xyz="0.2 0 0.1" rpy="0 0.3 0"/><axis xyz="2 0 0"/>
    <limit lower="-0.5" upper="0.5" velocity="1" effort="50"/></joint>
  <joint name="turn" type="continuous"><parent link="carriage"/><child link="arm"/>
    <origin xyz="0 0.1 0.3" rpy="0.2 0 0"/><axis xyz="0 1 1"/>
    <limit velocity="2" effort="5"/></joint>
  <joint name="tool" type="fixed"><parent link="arm"/><child link="tip"/>
    <origin xyz="0.3 0 0" rpy="0 0 0.5"/></joint>
</robot>"#;

#[test]
fn prismatic_and_continuous_jacobian_matches_finite_differences_of_fk() {
    let model = RobotModel::from_urdf_str(PRISMATIC_ROBOT, None).unwrap();
    assert_eq!(model.flange_link, "tip");
    assert_eq!(model.joint_names, ["rail", "turn"]);
    check_jacobian(&model, 3);
}

#[test]
fn urdf_files_load_by_path_and_builtin_name() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/");
    for name in ["panda", "ur5"] {
        let by_path = RobotModel::load(&format!("{dir}{name}.urdf")).unwrap();
        let builtin = RobotModel::load(name).unwrap();
        assert_eq!(by_path.flange_link, builtin.flange_link);
        assert_eq!(by_path.limits, builtin.limits);
    }
    let e = RobotModel::load("no_such_robot").unwrap_err();
    assert!(matches!(e, RobotError::UnknownRobot { .. }), "{e}");
    let e = RobotModel::load("/nonexistent/dir/arm.urdf").unwrap_err();
    assert!(
        matches!(e, RobotError::Io { .. }) && e.to_string().contains("/nonexistent/dir/arm.urdf"),
        "{e}"
    );
}

/// A chain of `n` revolute joints j1..jn through links l0..ln.
fn chain_urdf(n: usize, joint: impl Fn(usize) -> String) -> String {
    let mut s = String::from(r#"<robot name="test"><link name="l0"/>"#);
    for i in 1..=n {
        s += &format!(r#"<link name="l{i}"/>"#);
        s += &joint(i);
    }
    s + "</robot>"
}

fn revolute(i: usize) -> String {
    format!(
        r#"<joint name="j{i}" type="revolute"><parent link="l{}"/><child link="l{i}"/>
        <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>"#,
        i - 1
    )
}

fn load_err(xml: &str, flange: Option<&str>) -> RobotError {
    match RobotModel::from_urdf_str(xml, flange) {
        Ok(m) => panic!(
            "expected an error, got a model with {} joints",
            m.joint_count()
        ),
        Err(e) => e,
    }
}

#[test]
fn malformed_xml_is_a_parse_error() {
    for xml in [
        "",
        "<robot",
        "<robot name='x'><link name='a'></robot>",
        "not xml at all",
        "<robot><joint/></robot>",
    ] {
        let e = load_err(xml, None);
        assert!(
            matches!(e, RobotError::Parse { .. } | RobotError::Xml { .. }),
            "{xml:?}: {e}"
        );
    }
}

#[test]
fn malformed_file_error_names_the_path() {
    let path =
        std::env::temp_dir().join(format!("apprentice_robot_fk_{}.urdf", std::process::id()));
    std::fs::write(&path, "<robot name='x'><link name='a'>").unwrap();
    let e = RobotModel::from_urdf_file(&path, None).unwrap_err();
    std::fs::remove_file(&path).ok();
    assert!(matches!(e.innermost(), RobotError::Parse { .. }), "{e}");
    assert!(e.to_string().contains(&*path.to_string_lossy()), "{e}");
}

#[test]
fn floating_joint_is_refused_by_name() {
    let xml = chain_urdf(3, |i| {
        if i == 2 {
            r#"<joint name="free_j2" type="floating"><parent link="l1"/><child link="l2"/></joint>"#
                .to_owned()
        } else {
            revolute(i)
        }
    });
    let e = load_err(&xml, None);
    assert!(
        matches!(
            e,
            RobotError::UnsupportedJoint {
                kind: "floating",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("free_j2"), "{e}");
}

#[test]
fn revolute_joint_without_limit_is_refused_by_name() {
    let xml = chain_urdf(2, |i| {
        if i == 2 {
            r#"<joint name="bare_j2" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 1 0"/></joint>"#
                .to_owned()
        } else {
            revolute(i)
        }
    });
    let e = load_err(&xml, None);
    assert!(matches!(e, RobotError::MissingLimit { .. }), "{e}");
    assert!(e.to_string().contains("bare_j2"), "{e}");
}

#[test]
fn unknown_flange_link_is_refused_by_name() {
    let e = load_err(&chain_urdf(2, revolute), Some("gripper_tcp"));
    assert!(matches!(e, RobotError::UnknownFlange { .. }), "{e}");
    assert!(e.to_string().contains("gripper_tcp"), "{e}");
}

#[test]
fn more_than_max_joints_is_refused() {
    assert_eq!(
        RobotModel::from_urdf_str(&chain_urdf(MAX_JOINTS, revolute), None)
            .unwrap()
            .joint_count(),
        MAX_JOINTS
    );
    let e = load_err(&chain_urdf(MAX_JOINTS + 1, revolute), None);
    assert!(
        matches!(e, RobotError::TooManyJoints { count, .. } if count == MAX_JOINTS + 1),
        "{e}"
    );
    assert!(
        e.to_string().contains(&format!("l{}", MAX_JOINTS + 1)),
        "{e}"
    );
}

type ErrorCheck = fn(&RobotError) -> bool;

#[test]
fn bad_axes_and_limits_are_refused_by_name() {
    let with_j2 = |j2: &str| {
        let j2 = j2.to_owned();
        chain_urdf(2, move |i| if i == 2 { j2.clone() } else { revolute(i) })
    };
    let cases: [(&str, ErrorCheck); 5] = [
        (
            r#"<joint name="bad" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 0 0"/><limit lower="-1" upper="1" velocity="1"/></joint>"#,
            |e| matches!(e, RobotError::BadAxis { .. }),
        ),
        (
            r#"<joint name="bad" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 nan 1"/><limit lower="-1" upper="1" velocity="1"/></joint>"#,
            |e| matches!(e, RobotError::BadAxis { .. }),
        ),
        (
            r#"<joint name="bad" type="revolute"><parent link="l1"/><child link="l2"/><limit lower="1" upper="-1" velocity="1"/></joint>"#,
            |e| matches!(e, RobotError::BadLimit { .. }),
        ),
        (
            r#"<joint name="bad" type="prismatic"><parent link="l1"/><child link="l2"/><limit lower="-1" upper="1" velocity="0"/></joint>"#,
            |e| matches!(e, RobotError::BadLimit { .. }),
        ),
        (
            r#"<joint name="bad" type="revolute"><parent link="l1"/><child link="l9"/><limit lower="-1" upper="1" velocity="1"/></joint>"#,
            |e| matches!(e, RobotError::UnknownLink { .. }),
        ),
    ];
    for (joint, expected) in cases {
        let e = load_err(&with_j2(joint), Some("l2"));
        assert!(expected(&e), "{joint}: {e}");
        assert!(e.to_string().contains("bad"), "{e}");
    }
}

#[test]
fn non_unit_axes_are_normalised() {
    let xml = chain_urdf(1, |_| {
        r#"<joint name="j1" type="revolute"><parent link="l0"/><child link="l1"/><axis xyz="0 0 5"/><limit lower="-1" upper="1" velocity="1"/></joint>"#
            .to_owned()
    });
    let m = RobotModel::from_urdf_str(&xml, None).unwrap();
    assert_eq!(*m.joint_axis(0).unwrap(), Vector3::z());
}

#[test]
fn cycles_and_disconnected_links_are_refused() {
    let cycle = r#"<robot name="c"><link name="a"/><link name="b"/><link name="c"/>
      <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
      <joint name="cb" type="fixed"><parent link="c"/><child link="c"/></joint></robot>"#;
    assert!(matches!(
        load_err(cycle, Some("b")),
        RobotError::NotATree { .. }
    ));
    let two_roots = r#"<robot name="c"><link name="a"/><link name="b"/></robot>"#;
    assert!(matches!(
        load_err(two_roots, None),
        RobotError::NotATree { .. }
    ));
}

mod allocations {
    use super::*;
    use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};

    #[test]
    fn fk_and_jacobian_do_not_allocate() {
        for name in ["panda", "ur5"] {
            let model = RobotModel::builtin(name).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            let qs: Vec<JointVector> = (0..1000).map(|_| random_q(&model, &mut rng)).collect();
            let mut jac = Jacobian::zeros();
            let mut sink = 0.0;
            let before = thread_heap_allocations();
            count_allocations_in(|| {
                for q in &qs {
                    sink += model.fk(q).translation.x;
                    sink += model.fk_jacobian(q, &mut jac).translation.y + jac[(0, 0)];
                    sink += pose_to_arrays(&model.fk(q)).1[3];
                }
            });
            let after = thread_heap_allocations();
            assert!(sink.is_finite());
            assert_eq!(after - before, 0, "{name}: FK/Jacobian allocated");
        }
    }
}

#[test]
fn truncated_and_mangled_urdfs_give_errors_not_panics() {
    let xml = apprentice_daemon::robot::PANDA_URDF;
    for cut in (0..xml.len()).step_by(7) {
        if xml.is_char_boundary(cut) {
            let _ = RobotModel::from_urdf_str(&xml[..cut], None);
        }
    }
    for (from, to) in [
        ("0.333", "inf"),
        ("rpy=\"-1.5707963267948966", "rpy=\"NaN"),
        ("revolute", "spherical"),
        ("panda_link3\"/>", "panda_link5\"/>"),
        ("velocity=\"2.1750\"", ""),
        ("0 0 1", "1e400 0 0"),
    ] {
        let e = RobotModel::from_urdf_str(&xml.replacen(from, to, 1), None);
        assert!(e.is_err(), "{from} -> {to} was accepted");
    }
}
