//! Reach demonstrations from files (paper 003, III.A; `lift::reach`,
//! "Demonstration files"): the bundled samples in
//! `clients/learner/samples/reach` are what the generator here writes,
//! they map back (eq. 10) to the synthetic reaches they were made from,
//! GMM/GMR over them reproduces the reach for a new table pose to the
//! grasp target, with the scene's calibration and with one fitted to the
//! bundled pairs, and files in the wrong frame or malformed are refused
//! with the file (and line) named.
//!
//! The samples are written by the ignored test `write_the_sample_files`;
//! `scripts/reach_samples.sh` runs it and `apprentice calibrate` on the
//! pairs it writes.

use std::path::{Path, PathBuf};

use apprentice_learner::lfd::demo::{DemoError, Demonstration};
use apprentice_learner::lift::calibration::{
    CalibrationConfig, PointPair, calibrate, read_pairs_csv_file,
};
use apprentice_learner::lift::frames::{Point, Rigid, RobotInternal, Table, World};
use apprentice_learner::lift::gmm::GmmConfig;
use apprentice_learner::lift::reach::{
    Demo, ReachFileError, ReachPlan, ReachScene, plan_reach, reach_demo_files_in,
    read_reach_demo_file, read_reach_demos, synthetic_demonstrations, true_grasp_target_m,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The bundled reach demonstrations.
const SAMPLES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/reach");
/// The synthetic reaches they are made from: `synthetic_demonstrations(
/// &ReachScene::default(), SAMPLE_COUNT, SAMPLE_SEED)` (the CLI's default).
const SAMPLE_COUNT: usize = 8;
const SAMPLE_SEED: u64 = 1;
/// The calibration pairs: count, seed, the motion capture's noise (uniform
/// +- per axis, m; the paper's Vicon tracks to 0.7 mm).
const PAIRS: usize = 20;
const PAIRS_SEED: u64 = 3;
const PAIRS_NOISE_M: f64 = 0.5e-3;
/// The new table pose of the rt test and docs/RESULTS.md: x, y (m), yaw (rad).
fn new_pose() -> [f64; 3] {
    [0.55, 0.05, (-20f64).to_radians()]
}

/// One sample: the file name, the table's pose while it was recorded (base
/// frame x, y m, yaw rad) and the map table -> world, the demonstration in
/// the table frame.
struct Sample {
    name: String,
    table_pose: [f64; 3],
    world_from_table: Rigid<World, Table>,
    demo: Demo,
}

fn samples(scene: &ReachScene) -> Vec<Sample> {
    let demos = synthetic_demonstrations(scene, SAMPLE_COUNT, SAMPLE_SEED);
    // Each demonstration with the table somewhere else in the capture
    // volume, so the table pose of each file matters.
    let mut rng = ChaCha8Rng::seed_from_u64(SAMPLE_SEED + 100);
    demos
        .into_iter()
        .enumerate()
        .map(|(i, demo)| {
            let table_pose = [
                rng.random_range(0.45..0.75),
                rng.random_range(-0.30..0.15),
                rng.random_range(-40.0f64..40.0).to_radians(),
            ];
            let world_from_table = scene
                .world_from_internal()
                .compose(&scene.internal_from_table(table_pose));
            Sample {
                name: format!("reach_{:02}.csv", i + 1),
                table_pose,
                world_from_table,
                demo,
            }
        })
        .collect()
}

/// The file as the motion capture would have recorded it.
fn sample_csv(s: &Sample) -> String {
    let (t_s, table_p) = &s.demo;
    let world = Demonstration {
        t_s: t_s.clone(),
        base_p_m: table_p
            .iter()
            .map(|p| {
                let w = s
                    .world_from_table
                    .apply(Point::<Table>::new(Vector3::from(*p)));
                [w.p_m.x, w.p_m.y, w.p_m.z]
            })
            .collect(),
        base_quat_xyzw: None,
        gripper: None,
    };
    let q = UnitQuaternion::from_rotation_matrix(&s.world_from_table.rotation);
    let o = s.world_from_table.translation_m;
    format!(
        "# A person's left wrist reaching the table's grasp point, as the simulated motion\n\
         # capture records it (synthetic reach {} of seed {SAMPLE_SEED}, lift::reach, the table\n\
         # at x {:.3} m, y {:.3} m, yaw {:.1} deg in the robot base frame).\n\
         # Written by clients/learner/tests/learner/lift_reach_files.rs (write_the_sample_files).\n\
         # frame: world\n\
         # table_in_world: {}, {}, {}, {}, {}, {}, {}\n{}",
        s.name.trim_start_matches("reach_").trim_end_matches(".csv"),
        s.table_pose[0],
        s.table_pose[1],
        s.table_pose[2].to_degrees(),
        o.x,
        o.y,
        o.z,
        q.i,
        q.j,
        q.k,
        q.w,
        world.to_csv()
    )
}

/// Calibration pairs as paper 003 collects them: the hand at points over
/// the arm's workspace, by forward kinematics in the base frame (exact) and
/// by the motion capture in the torso body's frame (noisy).
fn calibration_pairs(scene: &ReachScene) -> Vec<PointPair> {
    let mut rng = ChaCha8Rng::seed_from_u64(PAIRS_SEED);
    let external_from_internal = scene.internal_from_external().inverse();
    (0..PAIRS)
        .map(|_| {
            let base = Vector3::new(
                rng.random_range(0.25..0.70),
                rng.random_range(-0.35..0.35),
                rng.random_range(0.05..0.65),
            );
            let mut ext = external_from_internal
                .apply(Point::<RobotInternal>::new(base))
                .p_m;
            for a in 0..3 {
                ext[a] += rng.random_range(-PAIRS_NOISE_M..=PAIRS_NOISE_M);
            }
            PointPair::new([ext.x, ext.y, ext.z], [base.x, base.y, base.z])
        })
        .collect()
}

fn pairs_csv(pairs: &[PointPair]) -> String {
    let mut text = format!(
        "# Calibration pairs of the simulated scene (lift::reach): the hand by the motion\n\
         # capture in the torso body's frame (+-{} mm per axis) and by forward kinematics.\n\
         # Written by clients/learner/tests/learner/lift_reach_files.rs (write_the_sample_files).\n\
         ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m\n",
        PAIRS_NOISE_M * 1e3
    );
    for p in pairs {
        let (e, b) = (p.external.p_m, p.internal.p_m);
        text += &format!("{},{},{},{},{},{}\n", e.x, e.y, e.z, b.x, b.y, b.z);
    }
    text
}

fn pairs_file() -> PathBuf {
    Path::new(SAMPLES).join("calibration/pairs.csv")
}

/// Writes the samples (`scripts/reach_samples.sh` then fits the calibration).
#[test]
#[ignore = "writes clients/learner/samples/reach; run by scripts/reach_samples.sh"]
fn write_the_sample_files() {
    let scene = ReachScene::default();
    let dir = Path::new(SAMPLES);
    std::fs::create_dir_all(dir.join("calibration")).unwrap();
    for old in reach_demo_files_in(dir).unwrap_or_default() {
        std::fs::remove_file(old).unwrap();
    }
    for s in samples(&scene) {
        std::fs::write(dir.join(&s.name), sample_csv(&s)).unwrap();
    }
    std::fs::write(pairs_file(), pairs_csv(&calibration_pairs(&scene))).unwrap();
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (Vector3::from(*a) - Vector3::from(*b)).norm()
}

#[test]
fn the_sample_files_are_what_the_generator_writes() {
    let scene = ReachScene::default();
    let want = samples(&scene);
    let files = reach_demo_files_in(Path::new(SAMPLES)).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let want_names: Vec<String> = want.iter().map(|s| s.name.clone()).collect();
    assert_eq!(names, want_names, "run scripts/reach_samples.sh");
    for (file, s) in files.iter().zip(&want) {
        // Compared as values (the platform's libm may round the last bit
        // of a sine differently).
        let (on_disk, directives) = Demonstration::from_csv_file_with_directives(file).unwrap();
        let text = sample_csv(s);
        let generated = directives_and_demo(&text);
        assert_eq!(on_disk.t_s, generated.1.t_s, "{}", file.display());
        for (a, b) in on_disk.base_p_m.iter().zip(&generated.1.base_p_m) {
            assert!(close(a, b, 1e-12), "{}: {a:?} vs {b:?}", file.display());
        }
        assert_eq!(directives.len(), generated.0.len());
        for (a, b) in directives.iter().zip(&generated.0) {
            assert_eq!((a.line, &a.key), (b.line, &b.key));
            let nums = |v: &str| -> Vec<f64> {
                v.split(',').filter_map(|t| t.trim().parse().ok()).collect()
            };
            assert!(
                a.value == b.value || close(&nums(&a.value), &nums(&b.value), 1e-12),
                "{}: {a:?} vs {b:?}",
                file.display()
            );
        }
    }
    let on_disk = read_pairs_csv_file(&pairs_file()).unwrap();
    let generated = calibration_pairs(&scene);
    assert_eq!(on_disk.len(), generated.len());
    for (a, b) in on_disk.iter().zip(&generated) {
        assert!((a.external.p_m - b.external.p_m).norm() < 1e-12);
        assert!((a.internal.p_m - b.internal.p_m).norm() < 1e-12);
    }
    let toml = std::fs::read_to_string(Path::new(SAMPLES).join("calibration/calibration.toml"))
        .expect("calibration.toml: run scripts/reach_samples.sh");
    assert!(
        toml.contains("method = \"rigid\"") && toml.contains(&format!("pairs = {PAIRS}\n")),
        "{toml}"
    );
}

/// The directives and the rows of a CSV text in any frame.
fn directives_and_demo(
    text: &str,
) -> (Vec<apprentice_learner::lfd::demo::Directive>, Demonstration) {
    let path = scratch("generated.csv", text);
    let r = Demonstration::from_csv_file_with_directives(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    (r.1, r.0)
}

fn scratch(name: &str, text: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!(
        "apprentice-reach-files-{}-{name}",
        std::process::id()
    ));
    std::fs::write(&path, text).unwrap();
    path
}

fn sample_demos() -> (Vec<PathBuf>, Vec<Demo>) {
    let files = reach_demo_files_in(Path::new(SAMPLES)).unwrap();
    let demos = read_reach_demos(&files).unwrap();
    (files, demos)
}

#[test]
fn the_samples_map_back_to_the_synthetic_reaches_in_the_table_frame() {
    let scene = ReachScene::default();
    let (files, demos) = sample_demos();
    let synthetic = synthetic_demonstrations(&scene, SAMPLE_COUNT, SAMPLE_SEED);
    assert_eq!(demos.len(), synthetic.len());
    let mut world_ends = Vec::new();
    for ((file, (t, p)), (ts, ps)) in files.iter().zip(&demos).zip(&synthetic) {
        assert_eq!(t, ts, "{}", file.display());
        let worst = p
            .iter()
            .zip(ps)
            .map(|(a, b)| dist(a, b))
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "{}: {worst:e} m", file.display());
        // Every reach ends at the grasp point of the table (tremor 0.3 mm)...
        assert!(
            dist(&p[p.len() - 1], &scene.grasp_m) < 2e-3,
            "{}",
            file.display()
        );
        let (raw, _) = Demonstration::from_csv_file_with_directives(file).unwrap();
        world_ends.push(raw.base_p_m[raw.len() - 1]);
    }
    // ... which was somewhere else in the capture volume each time: the
    // table pose of each file is what makes them agree.
    let spread = world_ends
        .iter()
        .flat_map(|a| world_ends.iter().map(move |b| dist(a, b)))
        .fold(0.0, f64::max);
    assert!(spread > 0.15, "{spread} m");
}

fn plan(
    demos: &[Demo],
    calibration: Rigid<RobotInternal, apprentice_learner::lift::frames::RobotExternal>,
    mirror: bool,
) -> ReachPlan {
    let scene = ReachScene::default();
    let reproduction = scene.reproduction(new_pose(), calibration);
    plan_reach(demos, &scene, &reproduction, &GmmConfig::default(), mirror).unwrap()
}

#[test]
fn gmr_over_the_sample_files_reaches_the_grasp_target_of_a_new_table_pose() {
    let scene = ReachScene::default();
    let (_, demos) = sample_demos();
    let synthetic = synthetic_demonstrations(&scene, SAMPLE_COUNT, SAMPLE_SEED);
    // The rigid calibration fitted to the bundled pairs (what
    // samples/reach/calibration/calibration.toml holds).
    let fitted = calibrate(
        &read_pairs_csv_file(&pairs_file()).unwrap(),
        &CalibrationConfig::default(),
    )
    .unwrap();
    let fitted = fitted.rigid().unwrap();
    for mirror in [false, true] {
        let truth = true_grasp_target_m(&scene, new_pose(), mirror);
        let p = plan(&demos, scene.internal_from_external(), mirror);
        println!(
            "mirror {mirror}: K {} EM {} spread start {:.2} mm grasp {:.2} mm, GMR end {:.3} mm from the grasp point",
            p.components,
            p.em_iterations,
            p.start_spread_m * 1e3,
            p.grasp_spread_m * 1e3,
            p.generalised_grasp_error_m * 1e3
        );
        assert_eq!(p.demonstrations, SAMPLE_COUNT);
        assert!(dist(&p.base_p_grasp_target_m, &truth) < 1e-12);
        // The path's end: the GMR end mapped, within its own offset from
        // the grasp point (5 components over 100 steps).
        let end = p.base_p_targets_m[p.base_p_targets_m.len() - 1];
        let end_error = dist(&end, &truth);
        println!(
            "  path end {:.3} mm from the true grasp target",
            end_error * 1e3
        );
        assert!(end_error < 5e-3, "{end_error}");
        assert!(
            (end_error - p.generalised_grasp_error_m).abs() < 1e-9,
            "a rigid chain keeps the distance"
        );
        assert!(p.start_spread_m > 5.0 * p.grasp_spread_m);
        assert_eq!(end[1] < 0.0, mirror, "{end:?}");
        // The same plan as from the synthetic reaches in memory.
        let q = plan(&synthetic, scene.internal_from_external(), mirror);
        assert_eq!(
            (p.components, p.em_iterations),
            (q.components, q.em_iterations)
        );
        for (a, b) in p.base_p_targets_m.iter().zip(&q.base_p_targets_m) {
            assert!(dist(a, b) < 1e-9, "{a:?} {b:?}");
        }
        // With the fitted calibration: that calibration's error at the
        // grasp, under a millimetre with 0.5 mm of capture noise.
        let f = plan(&demos, fitted, mirror);
        let chain = dist(&f.base_p_grasp_target_m, &truth);
        let end = f.base_p_targets_m[f.base_p_targets_m.len() - 1];
        println!(
            "  fitted calibration: grasp target {:.3} mm off, path end {:.3} mm",
            chain * 1e3,
            dist(&end, &truth) * 1e3
        );
        assert!(chain < 1e-3, "{chain}");
        assert!(dist(&end, &truth) < end_error + chain + 1e-9);
    }
}

#[test]
fn a_table_frame_file_reads_as_the_world_one_mapped() {
    let files = reach_demo_files_in(Path::new(SAMPLES)).unwrap();
    let world = read_reach_demo_file(&files[0]).unwrap();
    let mut text = String::from("# frame: table\nt_s,x_m,y_m,z_m\n");
    for (t, p) in world.0.iter().zip(&world.1) {
        text += &format!("{t},{},{},{}\n", p[0], p[1], p[2]);
    }
    let path = scratch("table.csv", &text);
    let table = read_reach_demo_file(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(table, world);
}

/// `text` in a scratch file, read as a reach demonstration: the error.
fn refused(name: &str, text: &str) -> (String, ReachFileError) {
    let path = scratch(name, text);
    let e = read_reach_demo_file(&path).unwrap_err();
    let _ = std::fs::remove_file(&path);
    (path.display().to_string(), e)
}

#[test]
fn wrong_frame_and_bad_files_are_refused_with_the_file_named() {
    // A flange path in the base frame (the transfer samples): no frame line.
    let transfer = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/transfer/plain_1.csv");
    let e = read_reach_demo_file(&transfer).unwrap_err();
    let m = e.to_string();
    assert!(matches!(e, ReachFileError::NoFrame { .. }), "{m}");
    assert!(
        m.starts_with(&transfer.display().to_string()) && m.contains("# frame: world"),
        "{m}"
    );

    let body = "t_s,x_m,y_m,z_m\n0,0.1,0.2,0.3\n0.1,0.1,0.2,0.31\n";
    let (path, e) = refused("base.csv", &format!("# frame: base\n{body}"));
    assert!(
        matches!(e, ReachFileError::WrongFrame { line: 1, .. }),
        "{e}"
    );
    assert!(
        e.to_string()
            .starts_with(&format!("{path}:1: `# frame: base`")),
        "{e}"
    );

    let (path, e) = refused("nopose.csv", &format!("# frame: world\n{body}"));
    assert!(matches!(e, ReachFileError::NoTablePose { .. }), "{e}");
    assert!(e.to_string().starts_with(&format!("{path}: ")), "{e}");

    let (path, e) = refused(
        "badquat.csv",
        &format!("# frame: world\n# table_in_world: 1, 2, 0.4, 0, 0, 0.5, 0.5\n{body}"),
    );
    assert!(
        e.to_string().starts_with(&format!("{path}:2: ")) && e.to_string().contains("norm"),
        "{e}"
    );
    let (_, e) = refused(
        "short.csv",
        &format!("# frame: world\n# table_in_world: 1, 2, 0.4\n{body}"),
    );
    assert!(e.to_string().contains("3 value(s)"), "{e}");
    let (_, e) = refused(
        "twice.csv",
        &format!("# frame: table\n# frame: world\n{body}"),
    );
    assert!(
        e.to_string()
            .contains(":2: `# frame:` is given twice (first on line 1)"),
        "{e}"
    );
    let (_, e) = refused(
        "tablepose.csv",
        &format!("# frame: table\n# table_in_world: 1, 2, 0.4, 0, 0, 0, 1\n{body}"),
    );
    assert!(
        e.to_string()
            .contains(":2: `# table_in_world:` only goes with"),
        "{e}"
    );

    // The demonstration format's own rules, with file and line.
    let sample =
        std::fs::read_to_string(reach_demo_files_in(Path::new(SAMPLES)).unwrap()[0].clone())
            .unwrap();
    let mut lines: Vec<String> = sample.lines().map(String::from).collect();
    let row = lines.iter().position(|l| l.starts_with("t_s")).unwrap() + 5;
    // One field too many.
    lines[row] = lines[row].replacen(',', ",abc,", 1);
    let (path, e) = refused("badrow.csv", &(lines.join("\n") + "\n"));
    assert!(
        matches!(e, ReachFileError::Demo(DemoError::Row { .. })),
        "{e}"
    );
    assert!(
        e.to_string().starts_with(&format!("{path}:{}: ", row + 1)),
        "{e}"
    );
    let (path, e) = refused(
        "column.csv",
        "# frame: table\nt_s,x_m,y_m,z_m,wrist_roll\n0,0,0,0,0\n1,0,0,0,0\n",
    );
    assert!(
        e.to_string()
            .starts_with(&format!("{path}:2: unknown column \"wrist_roll\"")),
        "{e}"
    );

    // A bad row after a comment line: its own line, not the comment's.
    let (path, e) = refused(
        "aftercomment.csv",
        "# frame: table\nt_s,x_m,y_m,z_m\n0,0,0,0\n# the wrist slipped\n1,0,0,abc\n",
    );
    assert!(
        e.to_string()
            .starts_with(&format!("{path}:5: column z_m: \"abc\" is not a number")),
        "{e}"
    );

    // The base-frame readers (teach import, the store) refuse a wrist file.
    let first = reach_demo_files_in(Path::new(SAMPLES)).unwrap()[0].clone();
    let e = Demonstration::from_csv_file(&first).unwrap_err();
    assert!(matches!(e, DemoError::Frame { line: 5, .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with(&format!("{}:5:", first.display())),
        "{e}"
    );

    // Fewer than three, and one twice.
    let files = reach_demo_files_in(Path::new(SAMPLES)).unwrap();
    let e = read_reach_demos(&files[..2]).unwrap_err();
    assert!(
        matches!(
            e,
            ReachFileError::TooFew {
                count: 2,
                min: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("reach_02.csv"), "{e}");
    let twice = vec![files[0].clone(), files[1].clone(), files[0].clone()];
    assert!(matches!(
        read_reach_demos(&twice).unwrap_err(),
        ReachFileError::Duplicate { .. }
    ));
    // A directory without CSV files.
    let empty = std::env::temp_dir().join(format!(
        "apprentice-reach-files-{}-empty",
        std::process::id()
    ));
    std::fs::create_dir_all(&empty).unwrap();
    let e = reach_demo_files_in(&empty).unwrap_err();
    let _ = std::fs::remove_dir(&empty);
    assert!(matches!(e, ReachFileError::NoFiles { .. }), "{e}");
}
