//! The lift's frame chain (paper 003, eq. 2 and 10-12): round trips exact
//! to 1e-12, the paper's formulas evaluated literally as the reference,
//! the hand offset and the mirroring.

use apprentice_learner::lift::frames::{
    Affine, HandOffset, Point, Reproduction, Rigid, RobotExternal, RobotInternal, Table, World,
};
use nalgebra::{Matrix4, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_rotation(rng: &mut ChaCha8Rng) -> Rotation3<f64> {
    Rotation3::from_scaled_axis(Vector3::new(
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
    ))
}

fn random_vec(rng: &mut ChaCha8Rng, half: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-half..half),
        rng.random_range(-half..half),
        rng.random_range(-half..half),
    )
}

#[test]
fn eq_2_maps_a_world_point_into_the_table_frame_as_written() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..100 {
        let tab_r_w = random_rotation(&mut rng);
        let tab_p_w = random_vec(&mut rng, 2.0);
        let hlw_p_w = random_vec(&mut rng, 2.0);
        let table_from_world = Rigid::<Table, World>::from_observation(tab_r_w, tab_p_w);
        let got = table_from_world.apply(Point::new(hlw_p_w)).p_m;
        let want = tab_r_w * (hlw_p_w - tab_p_w); // eq. 2
        assert!((got - want).norm() < 1e-12);
        // Eq. 11 is the inverse: R^-1 P_TAB + P_W.
        let back = table_from_world.inverse().apply(Point::new(want)).p_m;
        let eq11 = tab_r_w.matrix().try_inverse().unwrap() * want + tab_p_w;
        assert!((back - eq11).norm() < 1e-12 && (back - hlw_p_w).norm() < 1e-12);
    }
}

#[test]
fn a_body_pose_and_its_observation_form_agree() {
    // The table turned 90 degrees about z, its origin at (1, 0, 0): the
    // world point (1, 1, 0) lies on the table's +x axis.
    let axes = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
    let t = Rigid::<Table, World>::from_body_pose(axes, Vector3::new(1.0, 0.0, 0.0));
    let p = t.apply(Point::new(Vector3::new(1.0, 1.0, 0.0))).p_m;
    assert!((p - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-15, "{p}");
}

#[test]
fn round_trips_through_the_whole_frame_chain_are_exact_to_1e_12() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut worst = 0.0f64;
    for _ in 0..1000 {
        let table_from_world: Rigid<Table, World> =
            Rigid::from_observation(random_rotation(&mut rng), random_vec(&mut rng, 3.0));
        let external_from_world: Rigid<RobotExternal, World> =
            Rigid::from_observation(random_rotation(&mut rng), random_vec(&mut rng, 3.0));
        let internal_from_external: Rigid<RobotInternal, RobotExternal> =
            Rigid::new(random_rotation(&mut rng), random_vec(&mut rng, 0.5));
        let p_table: Point<Table> = Point::new(random_vec(&mut rng, 1.0));
        // Table -> world -> external -> internal, one transform.
        let internal_from_table = internal_from_external
            .compose(&external_from_world)
            .compose(&table_from_world.inverse());
        let p_internal = internal_from_table.apply(p_table);
        // Step by step gives the same point.
        let stepwise = internal_from_external
            .apply(external_from_world.apply(table_from_world.inverse().apply(p_table)));
        worst = worst.max((stepwise.p_m - p_internal.p_m).norm());
        // And back.
        let back = internal_from_table.inverse().apply(p_internal);
        worst = worst.max((back.p_m - p_table.p_m).norm());
        let back2 = table_from_world.apply(
            external_from_world
                .inverse()
                .apply(internal_from_external.inverse().apply(p_internal)),
        );
        worst = worst.max((back2.p_m - p_table.p_m).norm());
        // A transform after its inverse is the identity.
        let id = internal_from_table.compose(&internal_from_table.inverse());
        worst = worst.max((id.matrix() - Matrix4::identity()).abs().max());
        // The homogeneous matrices agree with the composition.
        let m = internal_from_external.matrix()
            * external_from_world.matrix()
            * table_from_world.matrix().try_inverse().unwrap();
        worst = worst.max((m - internal_from_table.matrix()).abs().max());
    }
    println!("worst round-trip error {worst:.2e}");
    assert!(worst < 1e-12, "{worst}");
}

#[test]
fn an_affine_calibration_inverts_and_composes_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let mut lin = *random_rotation(&mut rng).matrix() * 1.03;
        lin[(0, 1)] += 0.01; // a shear
        let cal: Affine<RobotInternal, RobotExternal> = Affine::new(lin, random_vec(&mut rng, 0.3));
        let ext_from_world: Rigid<RobotExternal, World> =
            Rigid::new(random_rotation(&mut rng), random_vec(&mut rng, 2.0));
        let p: Point<World> = Point::new(random_vec(&mut rng, 1.0));
        let chained = cal.after_rigid(&ext_from_world).apply(p);
        let stepwise = cal.apply(ext_from_world.apply(p));
        assert!((chained.p_m - stepwise.p_m).norm() < 1e-12);
        let back = cal.try_inverse().unwrap().apply(stepwise);
        assert!((back.p_m - ext_from_world.apply(p).p_m).norm() < 1e-12);
        let m = Affine::<RobotInternal, RobotExternal>::from_matrix(&cal.matrix());
        assert_eq!(m, cal);
    }
    let singular: Affine<RobotInternal, RobotExternal> =
        Affine::new(nalgebra::Matrix3::zeros(), Vector3::zeros());
    assert!(singular.try_inverse().is_none());
}

#[test]
fn reproduction_follows_eq_10_to_12_for_a_new_table_pose() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..100 {
        let tab_r_w = random_rotation(&mut rng);
        let tab_p_w = random_vec(&mut rng, 2.0);
        let re_r_w = random_rotation(&mut rng);
        let re_p_w = random_vec(&mut rng, 2.0);
        let cal_lin = *random_rotation(&mut rng).matrix() * 0.98;
        let cal_t = random_vec(&mut rng, 0.2);
        let offset = random_vec(&mut rng, 0.05);
        let hlw_p_tab = random_vec(&mut rng, 0.5);
        let rep = Reproduction {
            table_from_world: Rigid::from_observation(tab_r_w, tab_p_w),
            external_from_world: Rigid::from_observation(re_r_w, re_p_w),
            internal_from_external: Affine::new(cal_lin, cal_t),
            hand: HandOffset::measured(Point::new(Vector3::zeros()), Point::new(offset)),
        };
        // The paper's equations, literally.
        let rlw_p_tab = hlw_p_tab + offset;
        let rlw_p_w = tab_r_w.matrix().try_inverse().unwrap() * rlw_p_tab + tab_p_w; // eq. 11
        let rlw_p_re = re_r_w * (rlw_p_w - re_p_w); // eq. 12
        let want = cal_lin * rlw_p_re + cal_t;
        let got = rep.target(Point::new(hlw_p_tab)).p_m;
        assert!((got - want).norm() < 1e-12, "{got} vs {want}");
        let mirrored = rep.mirrored_target(Point::new(hlw_p_tab)).p_m;
        assert_eq!(mirrored, Vector3::new(got.x, -got.y, got.z));
    }
}

#[test]
fn the_hand_offset_is_the_difference_of_two_touches_of_the_same_point() {
    let human: Point<Table> = Point::new(Vector3::new(0.30, 0.10, 0.05));
    let robot: Point<Table> = Point::new(Vector3::new(0.27, 0.12, 0.02));
    let off = HandOffset::measured(human, robot);
    assert!((off.table_d.d_m - Vector3::new(-0.03, 0.02, -0.03)).norm() < 1e-15);
    let later: Point<Table> = Point::new(Vector3::new(0.5, -0.2, 0.1));
    let r = off.robot_from_human(later).p_m;
    assert!((r - Vector3::new(0.47, -0.18, 0.07)).norm() < 1e-15);
}

#[test]
fn mirroring_negates_y_only_and_is_its_own_inverse() {
    let p: Point<RobotInternal> = Point::new(Vector3::new(0.2, 0.15, -0.3));
    let m = p.mirrored();
    assert_eq!(m.p_m, Vector3::new(0.2, -0.15, -0.3));
    assert_eq!(m.mirrored(), p);
    // Mirroring commutes with a rotation about y (the robot's sagittal
    // plane x-z is kept): a check that it is a reflection through x-z.
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.4);
    let t: Rigid<RobotInternal, RobotExternal> = Rigid::new(r, Vector3::new(0.1, 0.0, 0.2));
    let q: Point<RobotExternal> = Point::new(Vector3::new(0.3, 0.2, 0.1));
    assert!((t.apply(q.mirrored()).p_m - t.apply(q).mirrored().p_m).norm() < 1e-15);
}
