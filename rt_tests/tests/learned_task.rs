//! A task learned from the bundled demonstrations (clients/learner/samples:
//! the simulated teacher, with and without a red obstacle) is handed to the
//! real daemon and executed on the sim-servo to a new goal:
//! `apprentice learn` (the learner process) -> `apprentice model push` ->
//! RunTask. Checks the report's figures, the adoption, and the arrival at
//! the new goal. (The obstacle during execution comes with `apprentice run`,
//! not yet here.)

use std::time::Duration;

use apprentice_rt_tests::*;
use nalgebra::Vector3;
use shm_schemas::{CommandKind, CommandRequest, ErrorCode, MotionState};

#[test]
fn a_task_learned_from_the_bundled_demonstrations_runs_to_a_new_goal_through_the_daemon() {
    let prefix = unique_prefix("learned");
    let samples = concat!(env!("CARGO_MANIFEST_DIR"), "/../clients/learner/samples");
    // Learn into a scratch copy: the repository's samples stay untouched.
    let store = std::env::temp_dir().join(format!("{prefix}store"));
    let _ = std::fs::remove_dir_all(&store);
    std::fs::create_dir_all(store.join("transfer")).unwrap();
    for e in std::fs::read_dir(format!("{samples}/transfer")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), store.join("transfer").join(e.file_name())).unwrap();
    }
    let model = store.join("model.toml");
    let goal = [0.40, -0.20, 0.15];
    let (code, report) = cli_json(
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
    assert_eq!(code, Some(0), "{report}");
    eprintln!("learn report: {report}");
    let red = &report["classes"][0];
    assert_eq!(red["class"], "red");
    assert_eq!(red["learned"], true);
    assert!(red["pr_percent"].as_f64().unwrap() >= 77.0, "{red}");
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

    let cfg = config_file(&prefix, 50);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let _ = std::fs::remove_file(cfg);
    // To the learned task's start, then hand the model over.
    let xyz = format!("{},{},{}", start[0], start[1], start[2]);
    let (code, v) = cli_json(&prefix, &["move", "--xyz", &xyz]);
    assert_eq!(code, Some(0), "{v}");
    let (code, v) = cli_json(&prefix, &["model", "push", model.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["outcome"], "adopted", "{v}");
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
