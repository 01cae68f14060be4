//! Paper 003 (human-robot collaborative lifting) through the CLI and the
//! real processes: `apprentice learn lift` (the learner process),
//! `apprentice calibrate` on a generated pairs file and a bad one,
//! `apprentice demo lift` (the learned policy keeping the table level on
//! the daemon and sim-servo, the measured flange) and `apprentice demo
//! reach-table` (GMR reproduced for a new table pose, played as a path),
//! from synthetic demonstrations and from the bundled demonstration and
//! calibration files (`clients/learner/samples/reach`), and refusing bad
//! files. Fig. 8's figures over 100 seeds are checked in
//! clients/learner/tests/lift_qlearn.rs.

use apprentice_rt_tests::*;

#[test]
fn learn_lift_runs_fig_8_through_the_learner_process_and_reports_json() {
    let prefix = unique_prefix("learnlift");
    let plot = std::env::temp_dir().join(format!("{prefix}fig8.svg"));
    let report = std::env::temp_dir().join(format!("{prefix}report.json"));
    let (code, v) = cli_json(
        &prefix,
        &[
            "learn",
            "lift",
            "--seed",
            "0",
            "--seeds",
            "10",
            "--plot",
            plot.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["seeds"].as_array().unwrap().len(), 10);
    assert_eq!(v["iterations"], 100);
    let (g, r) = (&v["guided"], &v["random"]);
    assert_eq!(g["iterations_to_optimal"].as_array().unwrap().len(), 10);
    let gm = g["extended_mean_iterations"].as_f64().unwrap();
    let rm = r["extended_mean_iterations"].as_f64().unwrap();
    assert!(gm < rm, "guided {gm} random {rm}");
    assert!(v["closed_loop"].as_array().unwrap().len() == 3, "{v}");
    // Beyond the paper: the same seeds with the predicted state.
    let pv = &v["variant"];
    assert_eq!(pv["state_input"], "predicted", "{v}");
    assert_eq!(pv["closed_loop"].as_array().unwrap().len(), 2, "{v}");
    assert!(
        pv["guided"]["extended_mean_iterations"].as_f64().unwrap()
            < pv["random"]["extended_mean_iterations"].as_f64().unwrap(),
        "{pv}"
    );
    assert!(pv["guided"].get("reached_fraction").is_none(), "{pv}");
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("guided exploration"));
    let _ = std::fs::remove_file(&plot);
    // Only one exploration when asked; the plot goes beside the report.
    let (code, v) = cli_json(
        &prefix,
        &[
            "learn",
            "lift",
            "--seeds",
            "3",
            "--exploration",
            "random",
            "--report",
            report.to_str().unwrap(),
        ],
    );
    let beside = report.parent().unwrap().join("fig8.svg");
    assert_eq!(v["plot_file"].as_str(), beside.to_str(), "{v}");
    let _ = std::fs::remove_file(&beside);
    let _ = std::fs::remove_file(&report);
    assert_eq!(code, Some(0), "{v}");
    assert!(
        v.get("guided").is_none() && v.get("random").is_some(),
        "{v}"
    );
    // Without --report and --plot both go to the results directory.
    let data = std::env::temp_dir().join(format!("{prefix}data"));
    let out = std::process::Command::new(binary("apprentice"))
        .args([
            "--bus-prefix",
            &prefix,
            "learn",
            "lift",
            "--seeds",
            "2",
            "--json",
        ])
        .env("XDG_DATA_HOME", &data)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let dir = data.join("apprentice/results/lift");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["report_file"].as_str(),
        dir.join("report.json").to_str(),
        "{v}"
    );
    assert!(
        std::fs::read_to_string(dir.join("fig8.svg"))
            .unwrap()
            .starts_with("<svg")
    );
    let full: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(full["seeds"].as_array().unwrap().len(), 2);
    let _ = std::fs::remove_dir_all(&data);
    // The lift configuration through the CLI: the predicted state as the
    // main one (the variant is then the paper's), and a bad value refused
    // with its file and key.
    let cfg = std::env::temp_dir().join(format!("{prefix}lift.toml"));
    std::fs::write(&cfg, "[learning]\nstate_input = \"predicted\"\n").unwrap();
    let plot = std::env::temp_dir().join(format!("{prefix}p.svg"));
    let report = std::env::temp_dir().join(format!("{prefix}r.json"));
    let (code, v) = cli_json(
        &prefix,
        &[
            "learn",
            "lift",
            "--seeds",
            "2",
            "--lift-config",
            cfg.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["variant"]["state_input"], "measured", "{v}");
    std::fs::write(&cfg, "[learning]\ndiscount = 1.5\n").unwrap();
    let out = cli(
        &prefix,
        &["learn", "lift", "--lift-config", cfg.to_str().unwrap()],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains(cfg.to_str().unwrap()) && err.contains("learning.discount"),
        "{err}"
    );
    for f in [cfg, plot, report] {
        let _ = std::fs::remove_file(f);
    }
}

/// Pairs of a known rotation (30 deg about z, then 10 about x) and
/// translation with +-1 mm of deterministic noise.
fn pairs_csv() -> (String, [[f64; 4]; 3]) {
    let (a, b) = (30f64.to_radians(), 10f64.to_radians());
    let rz = [
        [a.cos(), -a.sin(), 0.0],
        [a.sin(), a.cos(), 0.0],
        [0.0, 0.0, 1.0],
    ];
    let rx = [
        [1.0, 0.0, 0.0],
        [0.0, b.cos(), -b.sin()],
        [0.0, b.sin(), b.cos()],
    ];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| rx[i][k] * rz[k][j]).sum();
        }
    }
    let t = [0.12, -0.31, 0.42];
    let mut state = 12345u64;
    let mut unit = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut text = String::from(
        "# generated by rt_tests/tests/lift.rs\next_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m\n",
    );
    for _ in 0..24 {
        let e = [0.4 * unit(), 0.4 * unit(), 0.4 * unit()];
        let mut p = [0.0; 3];
        for i in 0..3 {
            p[i] = (0..3).map(|k| r[i][k] * e[k]).sum::<f64>() + t[i] + 0.001 * unit();
        }
        text += &format!("{},{},{},{},{},{}\n", e[0], e[1], e[2], p[0], p[1], p[2]);
    }
    let m = [
        [r[0][0], r[0][1], r[0][2], t[0]],
        [r[1][0], r[1][1], r[1][2], t[1]],
        [r[2][0], r[2][1], r[2][2], t[2]],
    ];
    (text, m)
}

#[test]
fn calibrate_recovers_a_known_transform_writes_it_and_refuses_a_bad_file_with_its_line() {
    let prefix = unique_prefix("calibrate");
    let (text, truth) = pairs_csv();
    let pairs = temp_file(&prefix, "pairs.csv", &text);
    let out = std::env::temp_dir().join(format!("{prefix}calibration.toml"));
    let (code, v) = cli_json(
        &prefix,
        &[
            "calibrate",
            pairs.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["method"], "rigid");
    assert_eq!(v["recommended"], "rigid", "{v}");
    let m = &v["matrix_row_major"];
    for (i, row) in truth.iter().enumerate() {
        for (j, want) in row.iter().enumerate() {
            let got = m[i][j].as_f64().unwrap();
            assert!((got - want).abs() < 3e-3, "M[{i}][{j}] {got} vs {want}");
        }
    }
    // About the noise (uniform +-1 mm per axis: 1 mm RMS in 3-D).
    let rms = v["rms_m"].as_f64().unwrap();
    assert!(rms > 3e-4 && rms < 2e-3, "{rms}");
    assert_eq!(v["fits"].as_array().unwrap().len(), 3);
    let written: toml::Value = toml::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(written["method"].as_str(), Some("rigid"));
    assert_eq!(written["pairs"].as_integer(), Some(24));
    let row0 = written["internal_from_external"][0].as_array().unwrap();
    assert!((row0[3].as_float().unwrap() - truth[0][3]).abs() < 3e-3);
    let _ = std::fs::remove_file(&out);

    // A bad value on line 4: exit 2, the file, the line and the column named.
    let bad = temp_file(
        &prefix,
        "bad.csv",
        "ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m\n0,0,0,1,1,1\n0.1,0,0,1.1,1,1\n0.1,0.2,abc,1,1,1\n",
    );
    let o = cli(
        &prefix,
        &[
            "calibrate",
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad.csv:4") && stderr.contains("ext_z_m"),
        "{stderr}"
    );
    assert!(!out.exists());
    // A missing column: the header line.
    let bad = temp_file(
        &prefix,
        "bad2.csv",
        "ext_x_m,ext_y_m,base_x_m,base_y_m,base_z_m\n0,0,1,1,1\n",
    );
    let o = cli(
        &prefix,
        &[
            "calibrate",
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    for f in [&pairs, &bad] {
        let _ = std::fs::remove_file(f);
    }
    let _ = std::fs::remove_file(std::env::temp_dir().join(format!("{prefix}bad.csv")));
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad2.csv:1") && stderr.contains("missing column ext_z_m"),
        "{stderr}"
    );
}

#[test]
fn the_learned_policy_keeps_the_table_within_the_bound_through_the_daemon_and_beats_holding_still()
{
    let prefix = unique_prefix("demolift");
    let config = config_file(&prefix, 50);
    let run = |beyond: bool| {
        let mut args = vec![
            "demo",
            "lift",
            "--duration",
            "8",
            "--config",
            config.to_str().unwrap(),
            "--no-rt",
        ];
        if beyond {
            args.extend(["--predict", "--continuous"]);
        }
        cli_json(&prefix, &args)
    };
    // Beyond the paper: the continuous learner's policy on the predicted
    // state, live.
    let (code, v) = run(true);
    assert_eq!(code, Some(0), "{v}");
    println!("{v}");
    assert_eq!(v["state_input"], "predicted", "{v}");
    assert_eq!(v["learner"], "continuous_random", "{v}");
    assert!(v["policy_optimal"].is_null(), "{v}");
    let live = &v["live"];
    // The daemon executes the simulated hand's steps: the same figures.
    let (m_live, m_sim) = (
        live["mean_abs_inclination_rad"].as_f64().unwrap(),
        v["simulated"]["mean_abs_inclination_rad"].as_f64().unwrap(),
    );
    assert!((m_live - m_sim).abs() < 0.1 * m_sim, "{v}");
    assert_eq!(live["resets"], 0, "{live}");
    assert!(
        live["within_bound_fraction"].as_f64().unwrap() >= 0.95,
        "{live}"
    );
    assert_eq!(v["beats_hold_still"], true, "{v}");

    let (code, v) = run(false);
    let _ = std::fs::remove_file(&config);
    assert_eq!(code, Some(0), "{v}");
    println!("{v}");
    assert_eq!(v["state_input"], "measured", "{v}");
    assert_eq!(v["learner"], "tabular_guided", "{v}");
    assert_eq!(v["steps"], 80);
    let live = &v["live"];
    let still = &v["hold_still"];
    let bound = v["bound_rad"].as_f64().unwrap();
    // The stated bound: 1.5 cm of height difference over the 0.8 m table
    // in at least 95 % of the steps, never a levelling reset.
    assert!((bound - (0.015f64 / 0.8).atan()).abs() < 1e-12);
    assert!(
        live["within_bound_fraction"].as_f64().unwrap() >= 0.95,
        "{live}"
    );
    assert_eq!(live["resets"], 0, "{live}");
    assert!(
        live["max_abs_inclination_rad"].as_f64().unwrap()
            <= v["reset_inclination_rad"].as_f64().unwrap()
    );
    // Against the robot that holds still while the same person lifts.
    assert_eq!(v["beats_hold_still"], true, "{v}");
    assert!(
        live["mean_abs_inclination_rad"].as_f64().unwrap()
            < 0.5 * still["mean_abs_inclination_rad"].as_f64().unwrap(),
        "{v}"
    );
    // The person really lifted during the run.
    assert!(
        live["person_max_height_m"].as_f64().unwrap() > 0.02,
        "{live}"
    );
    // The measured flange followed the hand targets.
    assert!(v["max_tracking_error_m"].as_f64().unwrap() < 2e-3, "{v}");
}

#[test]
fn the_generalised_reach_to_a_new_table_pose_ends_at_the_grasp_point_through_the_daemon() {
    let prefix = unique_prefix("reachtable");
    let config = config_file(&prefix, 50);
    for mirror in [false, true] {
        let mut args = vec![
            "demo",
            "reach-table",
            "--table-pose",
            "0.55,0.05,-20",
            "--config",
            config.to_str().unwrap(),
            "--no-rt",
        ];
        if mirror {
            args.push("--mirror");
        }
        let (code, v) = cli_json(&prefix, &args);
        assert_eq!(code, Some(0), "{v}");
        println!("{v}");
        assert!(v["frame_chain_error_m"].as_f64().unwrap() < 1e-12, "{v}");
        // GMR: loose at the start, tight at the grasp (paper Fig. 6).
        let (s, g) = (
            v["start_spread_m"].as_f64().unwrap(),
            v["grasp_spread_m"].as_f64().unwrap(),
        );
        assert!(s > 5.0 * g, "{s} {g}");
        assert!(v["final_flange_error_m"].as_f64().unwrap() < 0.01, "{v}");
        let y = v["base_p_grasp_target_m"][1].as_f64().unwrap();
        assert_eq!(y < 0.0, mirror, "{v}");
    }
    let _ = std::fs::remove_file(&config);
}

/// The bundled reach demonstrations and calibration.
const REACH_SAMPLES: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../clients/learner/samples/reach"
);

#[test]
fn the_reach_from_demonstration_files_and_a_calibration_file_ends_at_the_grasp_point() {
    let prefix = unique_prefix("reachfiles");
    let config = config_file(&prefix, 50);
    let calibration = format!("{REACH_SAMPLES}/calibration/calibration.toml");
    let (code, v) = cli_json(
        &prefix,
        &[
            "demo",
            "reach-table",
            "--table-pose",
            "0.55,0.05,-20",
            "--demos-dir",
            REACH_SAMPLES,
            "--calibration",
            &calibration,
            "--config",
            config.to_str().unwrap(),
            "--no-rt",
        ],
    );
    let _ = std::fs::remove_file(&config);
    assert_eq!(code, Some(0), "{v}");
    println!("{v}");
    assert_eq!(v["calibration"], calibration.as_str(), "{v}");
    assert_eq!(v["calibration_method"], "rigid", "{v}");
    let files = v["demonstrations"].as_array().expect("a file list");
    assert_eq!(files.len(), 8, "{v}");
    assert!(files[0].as_str().unwrap().ends_with("reach_01.csv"), "{v}");
    assert_eq!(v["demonstration_count"], 8);
    assert!(v.get("seed").is_none(), "{v}");
    // The fitted calibration (0.5 mm of capture noise) is off the true
    // torso placement by a fraction of a millimetre at the grasp.
    let chain = v["frame_chain_error_m"].as_f64().unwrap();
    assert!(chain > 0.0 && chain < 1e-3, "{v}");
    let (s, g) = (
        v["start_spread_m"].as_f64().unwrap(),
        v["grasp_spread_m"].as_f64().unwrap(),
    );
    assert!(s > 5.0 * g, "{s} {g}");
    // The daemon plays the path to its end (the GMR end, 4.5 mm from the
    // grasp point with K = 5) and the flange stops there.
    let end = &v["path_end_m"];
    let flange = &v["final_flange_m"];
    let to_end = (0..3)
        .map(|i| (flange[i].as_f64().unwrap() - end[i].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(to_end < 1e-3, "{to_end} {v}");
    let path_end = v["path_end_error_m"].as_f64().unwrap();
    assert!(path_end < 5e-3, "{v}");
    let flange_error = v["final_flange_error_m"].as_f64().unwrap();
    assert!(flange_error < 6e-3, "{v}");
}

#[test]
fn reach_table_refuses_a_base_frame_file_and_a_bad_row_before_starting_anything() {
    let prefix = unique_prefix("reachbad");
    // A flange path in the robot base frame (no `# frame:` line) among
    // good reach files: refused, the file named, exit 2, nothing started.
    let transfer = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../clients/learner/samples/transfer/plain_1.csv"
    );
    let good = |i: usize| format!("{REACH_SAMPLES}/reach_0{i}.csv");
    let (g1, g2) = (good(1), good(2));
    let (code, v) = cli_json(
        &prefix,
        &[
            "demo",
            "reach-table",
            "--demo",
            &g1,
            "--demo",
            &g2,
            "--demo",
            transfer,
            "--no-rt",
        ],
    );
    assert_eq!(code, Some(2), "{v}");
    assert_eq!(v["error"], "bad_input", "{v}");
    let m = v["message"].as_str().unwrap();
    assert!(
        m.contains("plain_1.csv: no `# frame:` line") && m.contains("# frame: world"),
        "{m}"
    );

    // A reach file with a bad value: the file and its line on stderr.
    let text = std::fs::read_to_string(good(3)).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let header = lines.iter().position(|l| l.starts_with("t_s")).unwrap();
    let mut row: Vec<&str> = lines[header + 3].split(',').collect();
    row[1] = "1e999";
    lines[header + 3] = row.join(",");
    let bad = temp_file(&prefix, "reach_bad.csv", &(lines.join("\n") + "\n"));
    let o = cli(
        &prefix,
        &[
            "demo",
            "reach-table",
            "--demo",
            &g1,
            "--demo",
            &g2,
            "--demo",
            bad.to_str().unwrap(),
            "--no-rt",
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    let _ = std::fs::remove_file(&bad);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    let want = format!("{}:{}: column x_m", bad.display(), header + 4);
    assert!(
        stderr.contains(&want) && stderr.contains("not finite"),
        "{want}: {stderr}"
    );
    assert!(!stderr.contains("starting apprentice-daemon"), "{stderr}");

    // Two files are too few; a calibration that is not rigid is refused.
    let o = cli(
        &prefix,
        &["demo", "reach-table", "--demo", &g1, "--demo", &g2],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("2 reach demonstration file(s)") && stderr.contains("at least 3"),
        "{stderr}"
    );
    let affine = temp_file(
        &prefix,
        "affine.toml",
        "method = \"affine\"\ninternal_from_external = [[1.01, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n",
    );
    let o = cli(
        &prefix,
        &[
            "demo",
            "reach-table",
            "--calibration",
            affine.to_str().unwrap(),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    let _ = std::fs::remove_file(&affine);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("affine.toml: method \"affine\": a rigid calibration"),
        "{stderr}"
    );
}
