//! A task learned from the bundled demonstrations (clients/learner/samples:
//! the simulated teacher, with and without a red obstacle) is handed to the
//! real daemon and executed on the sim-servo to a new goal:
//! `apprentice learn demos --publish` (the learner process hands the model over
//! the bus) -> RunTask. Checks the report's figures, the adoption, the
//! version rule (the same id again is refused) and the arrival at the new
//! goal. (`apprentice run` adds an obstacle during execution.)

use std::time::Duration;

use apprentice_rt_tests::*;
use nalgebra::Vector3;
use shm_schemas::{CommandKind, CommandRequest, ErrorCode, MotionState};

#[test]
fn learn_has_one_subcommand_per_paper_each_with_only_its_flags_and_the_old_spelling_still_works() {
    let prefix = unique_prefix("learn_cmds");
    let help = |args: &[&str]| {
        let out = cli(&prefix, args);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let grasp = help(&["learn", "grasp", "--help"]);
    assert!(
        grasp.contains("--headless") && grasp.contains("--teacher"),
        "{grasp}"
    );
    for other in [
        "--goal",
        "--store",
        "--exploration",
        "--lift-config",
        "--publish",
    ] {
        assert!(
            !grasp.contains(other),
            "learn grasp lists {other}:\n{grasp}"
        );
    }
    let lift = help(&["learn", "lift", "--help"]);
    assert!(
        lift.contains("--exploration") && lift.contains("--lift-config"),
        "{lift}"
    );
    for other in ["--goal", "--store", "--headless", "--teacher", "`learn"] {
        assert!(!lift.contains(other), "learn lift lists {other}:\n{lift}");
    }
    let demos = help(&["learn", "demos", "--help"]);
    assert!(
        demos.contains("--goal") && demos.contains("--store"),
        "{demos}"
    );
    for other in ["--headless", "--exploration", "--teacher"] {
        assert!(
            !demos.contains(other),
            "learn demos lists {other}:\n{demos}"
        );
    }
    // `learn TASK` (before `learn demos TASK`) still learns, with a note.
    let store = copy_transfer_samples(&prefix);
    let model = store.join("model.toml");
    let out = cli(
        &prefix,
        &[
            "learn",
            "transfer",
            "--store",
            store.to_str().unwrap(),
            "--goal",
            "0.40,-0.20,0.15",
            "--model-out",
            model.to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("is now `apprentice learn demos transfer`"),
        "{err}"
    );
    assert!(model.is_file());
    // A bad flag in the old spelling is a usage error (2), named.
    let out = cli(&prefix, &["learn", "transfer", "--gaol", "1,2,3"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--gaol"));
    let _ = std::fs::remove_dir_all(&store);
}

fn apprentice_learner_demo(
    store: &std::path::Path,
) -> apprentice_learner::lfd::demo::Demonstration {
    let loaded = apprentice_learner::lfd::demo::Store::new(store)
        .load("jog")
        .unwrap();
    assert_eq!(loaded.len(), 1);
    assert!(loaded[0].0.source.starts_with("record:"));
    loaded.into_iter().next().unwrap().1
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_task_learned_from_the_bundled_demonstrations_runs_to_a_new_goal_through_the_daemon() {
        let _one = one_stack();
        let prefix = unique_prefix("learned");
        let store = copy_transfer_samples(&prefix);
        let model = store.join("model.toml");
        let goal = [0.40, -0.20, 0.15];
        let cfg = config_file(&prefix, 50);
        let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
        let servo = start_servo(&prefix, &[]);
        let _world = start_quiet_world(&prefix);
        let mut probe = Probe::new(&prefix);
        probe.wait_ready();
        let _ = std::fs::remove_file(cfg);
        let (code, report) = cli_json(
            &prefix,
            &[
                "learn",
                "demos",
                "transfer",
                "--store",
                store.to_str().unwrap(),
                "--goal",
                "0.40,-0.20,0.15",
                "--model-out",
                model.to_str().unwrap(),
                "--publish",
            ],
        );
        assert_eq!(code, Some(0), "{report}");
        eprintln!("learn report: {report}");
        assert_eq!(report["handoff"]["outcome"], "adopted", "{report}");
        // The daemon held the built-in model (id 0): the learner took id 1.
        assert_eq!(report["model_id"], 1, "{report}");
        let s = probe.wait_status("model 1 in use", Duration::from_secs(5), |s| {
            s.model_id == 1
        });
        assert_eq!(s.models_adopted, 1);
        let red = &report["classes"][0];
        assert_eq!(red["class"], "red");
        assert_eq!(red["learned"], true);
        // The paper's figures (section 6): Pr >= 77 %, MSE_R <= 5.7e-5.
        assert!(red["pr_percent"].as_f64().unwrap() >= 77.0, "{red}");
        assert!(red["mse_r_m2"].as_f64().unwrap() <= 5.7e-5, "{red}");
        assert!(report["dmp"]["reproduction_max_error_m"].as_f64().unwrap() < 1e-3);
        let start = {
            let text = std::fs::read_to_string(&model).unwrap();
            let v: toml::Value = toml::from_str(&text).unwrap();
            let p = v["nominal"]["points_m"][0].as_array().unwrap().clone();
            [
                p[0].as_float().unwrap(),
                p[1].as_float().unwrap(),
                p[2].as_float().unwrap(),
            ]
        };

        // The file the learner wrote (with its DMP) parses; the same id again
        // is refused by the version rule and model 1 stays in use.
        let (code, v) = cli_json(&prefix, &["model", "push", model.to_str().unwrap()]);
        assert_eq!(code, Some(3), "{v}");
        assert_eq!(v["error"], "not_newer", "{v}");
        let message = v["message"].as_str().unwrap();
        assert!(
            message.contains("model id 1 is not newer than model 1"),
            "{message}"
        );
        let s = probe.wait_status("the rejection", Duration::from_secs(5), |s| {
            s.models_rejected == 1
        });
        assert_eq!(s.model_id, 1);
        // To the learned task's start, then run it.
        let xyz = format!("{},{},{}", start[0], start[1], start[2]);
        let (code, v) = cli_json(&prefix, &["move", "--xyz", &xyz]);
        assert_eq!(code, Some(0), "{v}");
        let r = probe.request(CommandRequest {
            kind: CommandKind::RunTask as u32,
            ..CommandRequest::default()
        });
        assert_eq!(r.error, ErrorCode::Ok as u32, "RunTask refused: {r:?}");
        let s = probe.wait_status("task end", Duration::from_secs(60), |s| {
            s.motion_id == r.motion_id
                && matches!(
                    MotionState::from_u32(s.motion_state),
                    Some(MotionState::Arrived | MotionState::Failed)
                )
        });
        assert_eq!(
            s.motion_state,
            MotionState::Arrived as u32,
            "{:?}",
            ErrorCode::from_u32(s.motion_error)
        );
        let reached = Vector3::from(s.base_p_ee_m);
        let miss = (reached - Vector3::from(goal)).norm();
        eprintln!("learned task ended {:.2} mm from the new goal", miss * 1e3);
        assert!(miss < 0.005, "ended at {reached:?}, goal {goal:?}");
        drop(servo);
        assert!(
            daemon
                .terminate(Duration::from_secs(5))
                .is_some_and(|s| s.success())
        );
        let _ = std::fs::remove_dir_all(&store);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_demonstration_recorded_from_the_bus_keeps_every_sample_and_its_stamp() {
        let prefix = unique_prefix("record");
        let store = std::env::temp_dir().join(format!("{prefix}store"));
        let _ = std::fs::remove_dir_all(&store);
        let cfg = config_file(&prefix, 50);
        let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
        let servo = start_servo(&prefix, &[]);
        let mut probe = Probe::new(&prefix);
        probe.wait_ready();
        let _ = std::fs::remove_file(cfg);
        let recorder = std::process::Command::new(binary("apprentice"))
            .args([
                "--bus-prefix",
                &prefix,
                "teach",
                "record",
                "--task",
                "jog",
                "--name",
                "m1",
            ])
            .args([
                "--duration",
                "4",
                "--json",
                "--store",
                store.to_str().unwrap(),
            ])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(500));
        let target = [0.40, 0.10, 0.45];
        let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.40,0.10,0.45"]);
        assert_eq!(code, Some(0), "{v}");
        let out = recorder.wait_with_output().unwrap();
        assert!(out.status.success());
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        eprintln!("record: {v}");
        // 4 s at 250 Hz; a sample the recorder could not take (a host stall
        // longer than the subscriber's buffer) is counted, never lost silently:
        // stored + missed = the publisher's sequence span.
        let samples = v["samples"].as_u64().unwrap();
        assert!(samples >= 800, "{v}");
        let span = v["last_seq"].as_u64().unwrap() - v["first_seq"].as_u64().unwrap() + 1;
        assert_eq!(samples + v["missed_samples"].as_u64().unwrap(), span, "{v}");
        assert_eq!(v["refused_samples"], 0, "{v}");
        assert!(
            (v["median_dt_s"].as_f64().unwrap() - 0.004).abs() < 2e-4,
            "{v}"
        );
        // The stored file: exact stamps (ns resolution survives the round trip),
        // and the path ends at the target.
        let demo = apprentice_learner_demo(&store);
        assert_eq!(demo.len() as u64, samples);
        for w in demo.t_s.windows(2) {
            assert!(w[1] > w[0]);
            let ns = (w[1] * 1e9).round() - (w[0] * 1e9).round();
            assert!(ns >= 1.0, "{w:?}");
        }
        let end = demo.base_p_m.last().unwrap();
        let miss = ((end[0] - target[0]).powi(2)
            + (end[1] - target[1]).powi(2)
            + (end[2] - target[2]).powi(2))
        .sqrt();
        assert!(miss < 2e-3, "ended at {end:?}");
        drop(servo);
        assert!(
            daemon
                .terminate(Duration::from_secs(5))
                .is_some_and(|s| s.success())
        );
        let _ = std::fs::remove_dir_all(&store);
    }

    /// The demonstrations pass the red column about 36 mm clear, inside the
    /// separation monitor's protective distance at standstill (about 4 cm): the
    /// daemon raises the learned term's weight to [ssm]'s standstill clearance
    /// on adoption, so the path it plans neither stops beside the column nor
    /// stays stopped there.
    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn apprentice_run_executes_the_learned_task_to_a_new_goal_around_an_obstacle_placed_elsewhere()
    {
        let _one = one_stack();
        let prefix = unique_prefix("run");
        let store = copy_transfer_samples(&prefix);
        let cfg = config_file(&prefix, 50);
        // The demonstrations had the red column at (0.47, 0.13), (0.43, -0.07)
        // and (0.47, -0.18); here it stands beside the path at (0.47, 0.03),
        // and the goal is one no demonstration reached.
        let (code, v) = cli_json(
            &prefix,
            &[
                "run",
                "transfer",
                "--store",
                store.to_str().unwrap(),
                "--goal",
                "0.40,-0.20,0.15",
                "--obstacle",
                "red:0.47,0.03",
                "--config",
                cfg.to_str().unwrap(),
            ],
        );
        eprintln!(
            "run: {}",
            serde_json::to_string(&{
                let mut v = v.clone();
                v["learn"] = serde_json::json!("...");
                v
            })
            .unwrap()
        );
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["arrived"], true, "{v}");
        assert_eq!(v["collisions"], 0, "{v}");
        assert!(v["goal_error_m"].as_f64().unwrap() < 0.005, "{v}");
        // 36 mm before the floor (and a stop beside the column); C + Z_d + Z_r
        // is 20 mm.
        assert!(v["min_separation_m"].as_f64().unwrap() > 0.03, "{v}");
        assert_eq!(v["clean_shutdown"], true, "{v}");
        let _ = std::fs::remove_file(cfg);
        let _ = std::fs::remove_dir_all(&store);
    }
}
