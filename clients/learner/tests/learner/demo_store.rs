//! Demonstration files and the store: every rule of the CSV format is
//! enforced with file, line and reason; stored demonstrations read back
//! bit for bit; the manifest keeps provenance and cannot point outside its
//! task directory.

use std::path::{Path, PathBuf};

use apprentice_learner::lfd::demo::{
    DemoError, DemoObstacle, Demonstration, MAX_DEMO_FILE_BYTES, Store,
};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("apprentice_demo_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn parse(text: &str) -> Result<Demonstration, DemoError> {
    Demonstration::from_csv_bytes(text.as_bytes(), Path::new("demo.csv"))
}

fn err(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn a_valid_file_with_every_column_parses() {
    let d = parse(
        "# taught 2026-12-13\n\
         t_s, x_m, y_m, z_m, qx, qy, qz, qw, gripper\n\
         0.0, 0.3, 0.0, 0.5, 1, 0, 0, 0, 1.0\n\
         0.01, 0.31, 0.0, 0.5, 1, 0, 0, 0, 0.5\n",
    )
    .unwrap();
    assert_eq!(d.len(), 2);
    assert_eq!(d.base_p_m[1], [0.31, 0.0, 0.5]);
    assert_eq!(d.base_quat_xyzw.as_ref().unwrap()[0], [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(d.gripper.as_ref().unwrap(), &vec![1.0, 0.5]);
    // Columns in any order; orientation and gripper optional.
    let d = parse("z_m,t_s,y_m,x_m\n1,0,2,3\n1,1,2,3\n").unwrap();
    assert_eq!(d.base_p_m[0], [3.0, 2.0, 1.0]);
    assert!(d.base_quat_xyzw.is_none() && d.gripper.is_none());
}

#[test]
fn bad_rows_name_the_line_and_the_reason() {
    let e = err("t_s,x_m,y_m,z_m\n0,0,0,0\n0.1,0,0,0\n0.1,0,0,0\n");
    assert!(
        e.contains("demo.csv:4") && e.contains("does not increase"),
        "{e}"
    );
    let e = err("t_s,x_m,y_m,z_m\n0,0,0,0\n0.1,nan,0,0\n");
    assert!(
        e.contains("demo.csv:3") && e.contains("x_m") && e.contains("not finite"),
        "{e}"
    );
    let e = err("t_s,x_m,y_m,z_m\n0,0,0,0\n0.1,abc,0,0\n");
    assert!(
        e.contains("demo.csv:3") && e.contains("\"abc\" is not a number"),
        "{e}"
    );
    let e = err("t_s,x_m,y_m,z_m\n0,0,0,0\n0.1,0,0\n");
    assert!(
        e.contains("demo.csv:3") && e.contains("3 field(s), the header has 4"),
        "{e}"
    );
    let e = err("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0.5,0,0,0.5\n");
    assert!(
        e.contains("demo.csv:2") && e.contains("quaternion norm"),
        "{e}"
    );
    // Mutation round 3: 1e308 reached the GMM ("covariance not positive
    // definite"), which named neither the file nor the line.
    let e = err("t_s,x_m,y_m,z_m\n0,0,0,0\n0.1,0,0,1e308\n");
    assert!(
        e.contains("demo.csv:3") && e.contains("z_m") && e.contains("100 m"),
        "{e}"
    );
    let e = err("t_s,x_m,y_m,z_m,gripper\n0,0,0,0,1.5\n");
    assert!(e.contains("demo.csv:2") && e.contains("gripper"), "{e}");
    let e = err("t_s,x_m,y_m,z_m\n0,0,0,0\n");
    assert!(e.contains("1 sample(s)"), "{e}");
}

#[test]
fn bad_headers_are_refused() {
    let e = err("t_s,x_m,y_m\n0,0,0\n");
    assert!(
        e.contains("demo.csv:1") && e.contains("missing column \"z_m\""),
        "{e}"
    );
    let e = err("t_s,x_m,y_m,z_m,speed\n0,0,0,0,1\n");
    assert!(e.contains("unknown column \"speed\""), "{e}");
    let e = err("t_s,x_m,y_m,z_m,x_m\n0,0,0,0,1\n");
    assert!(e.contains("appears twice"), "{e}");
    let e = err("t_s,x_m,y_m,z_m,qx,qy\n0,0,0,0,1,0\n");
    assert!(e.contains("all of qx, qy, qz, qw"), "{e}");
    let e = err("");
    assert!(e.contains("demo.csv"), "{e}");
}

#[test]
fn a_file_over_the_limit_is_refused_before_it_is_read() {
    let dir = scratch("large");
    let path = dir.join("huge.csv");
    let f = std::fs::File::create(&path).unwrap();
    f.set_len(MAX_DEMO_FILE_BYTES + 1).unwrap(); // sparse: nothing is written
    let e = Demonstration::from_csv_file(&path).unwrap_err();
    assert!(matches!(e, DemoError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("huge.csv"));
    let e = Demonstration::from_csv_file(&dir.join("missing.csv")).unwrap_err();
    assert!(matches!(e, DemoError::Io { .. }) && e.to_string().contains("missing.csv"));
}

#[test]
fn sampling_report_finds_jitter_and_gaps() {
    let mut text = String::from("t_s,x_m,y_m,z_m\n");
    let mut t = 0.0;
    for i in 0..100 {
        t += if i == 50 {
            0.05
        } else {
            0.01 + 1e-4 * ((i % 3) as f64 - 1.0)
        };
        text.push_str(&format!("{t},0,0,0\n"));
    }
    let r = parse(&text).unwrap().sampling();
    assert_eq!(r.samples, 100);
    assert!((r.median_dt_s - 0.01).abs() < 1e-9, "{r:?}");
    assert_eq!(r.gaps.len(), 1);
    assert_eq!(r.gaps[0].index, 50);
    assert!((r.gaps[0].dt_s - 0.05).abs() < 1e-12);
    assert!(r.jitter_std_s > 1e-4 && r.jitter_std_s < 1e-2, "{r:?}");
}

#[test]
fn the_store_keeps_demonstrations_exactly_with_provenance() {
    let root = scratch("store");
    let store = Store::new(&root);
    assert!(store.tasks().unwrap().is_empty());
    // Awkward values: exact round trip through the file.
    let d = Demonstration {
        t_s: vec![0.1, 0.1 + 1e-9, 1.0 / 3.0, 12345.678901234567],
        base_p_m: vec![
            [0.1, 0.2, 0.3],
            [1e-17, -0.0, 5e-324],
            [0.7, 0.8, 0.9],
            [1.0, 2.0, 3.0],
        ],
        base_quat_xyzw: None,
        gripper: Some(vec![0.0, 0.25, 1.0, 1.0 / 7.0]),
    };
    let obstacle = DemoObstacle {
        class: "red".into(),
        base_p_m: [0.4, 0.0, 0.1],
    };
    store
        .add(
            "pick_place",
            "with_red",
            &d,
            "import:/tmp/x.csv",
            vec![obstacle.clone()],
            1_800_000_000,
        )
        .unwrap();
    store
        .add(
            "pick_place",
            "plain",
            &d,
            "teacher:7",
            vec![],
            1_800_000_001,
        )
        .unwrap();
    let e = store
        .add("pick_place", "plain", &d, "teacher:7", vec![], 0)
        .unwrap_err();
    assert!(matches!(e, DemoError::Exists { .. }), "{e}");
    assert_eq!(store.tasks().unwrap(), vec!["pick_place".to_string()]);
    let loaded = store.load("pick_place").unwrap();
    assert_eq!(loaded.len(), 2);
    assert_eq!(loaded[0].0.name, "with_red");
    assert_eq!(loaded[0].0.obstacles, vec![obstacle]);
    assert_eq!(loaded[0].0.source, "import:/tmp/x.csv");
    assert_eq!(loaded[1].0.stored_unix_s, 1_800_000_001);
    for (_, back) in &loaded {
        assert_eq!(
            back.t_s.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            d.t_s.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(back, &d);
    }
    // No half-written files are left behind.
    let names: Vec<String> = std::fs::read_dir(root.join("pick_place"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
}

#[test]
fn names_and_manifests_cannot_escape_the_store() {
    let root = scratch("escape");
    let store = Store::new(&root);
    let d = parse("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0,0,0\n").unwrap();
    for bad in ["../x", "a/b", "", "a b", &"x".repeat(65)] {
        let e = store.add(bad, "ok", &d, "t", vec![], 0).unwrap_err();
        assert!(
            matches!(e, DemoError::BadName { what: "task", .. }),
            "{bad}: {e}"
        );
        let e = store.add("ok", bad, &d, "t", vec![], 0).unwrap_err();
        assert!(
            matches!(
                e,
                DemoError::BadName {
                    what: "demonstration",
                    ..
                }
            ),
            "{bad}: {e}"
        );
    }
    store.add("t", "a", &d, "t", vec![], 0).unwrap();
    let manifest = root.join("t/manifest.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(
        &manifest,
        text.replace("file = \"a.csv\"", "file = \"../../etc/passwd\""),
    )
    .unwrap();
    let e = store.load("t").unwrap_err().to_string();
    assert!(e.contains("manifest.toml") && e.contains("is not"), "{e}");
    std::fs::write(&manifest, "version = 9\n").unwrap();
    let e = store.load("t").unwrap_err().to_string();
    assert!(e.contains("version 9"), "{e}");
    std::fs::write(&manifest, "this is not toml =").unwrap();
    let e = store.load("t").unwrap_err().to_string();
    assert!(e.contains("manifest.toml"), "{e}");
}

#[test]
fn a_manifest_obstacle_at_nan_or_with_a_fourth_coordinate_is_refused_with_its_key() {
    let root = scratch("manifest_numbers");
    let store = Store::new(&root);
    let d = parse("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0,0,0\n").unwrap();
    let obstacle = apprentice_learner::lfd::demo::DemoObstacle {
        class: "red".into(),
        base_p_m: [0.53, 0.1, 0.0],
    };
    store.add("t", "a", &d, "t", vec![obstacle], 0).unwrap();
    let manifest = root.join("t/manifest.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    assert!(store.load("t").is_ok());
    for (to, says) in [
        (
            "[0.53, nan, 0.0]",
            "demonstrations[0].obstacles[0].base_p_m",
        ),
        (
            "[0.53, 1e300, 0.0]",
            "demonstrations[0].obstacles[0].base_p_m",
        ),
        ("[0.53, 0.1, 0.0, 7.0]", "invalid length 4"),
    ] {
        std::fs::write(&manifest, text.replace("[0.53, 0.1, 0.0]", to)).unwrap();
        let e = store.load("t").unwrap_err().to_string();
        assert!(e.contains("manifest.toml") && e.contains(says), "{to}: {e}");
    }
}
