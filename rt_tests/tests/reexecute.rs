//! Deterministic re-execution through the real processes: `apprentice demo
//! pick-place --record` records a whole pick-and-place run (the recorder
//! starts before the daemon and creates every service, so it has each
//! loop's cycle traces from the first), then `apprentice replay
//! --reexecute` runs the daemon's task and IK steps again on the recorded
//! inputs and must reproduce every recorded `TaskSetpoint` and
//! `JointCommand` byte for byte. A changed IK gain must make the commands
//! differ (and name where), and a recording that starts after the daemon
//! is refused with the reason.

use std::time::Duration;

use apprentice_rt_tests::*;

// The tests here each run a whole stack and a recorder: one at a time
// (`one_stack`), so on a 2-core host the recorder keeps up with the 250 Hz
// topics (its buffer spans 256 ms of them; a dropped sample makes
// re-execution refuse, as it should).

fn channel_messages(recording: &serde_json::Value, topic: &str) -> u64 {
    recording["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == topic)
        .unwrap_or_else(|| panic!("no channel {topic} in {recording}"))["messages"]
        .as_u64()
        .unwrap()
}

#[test]
fn a_recording_that_starts_after_the_daemon_is_refused_with_the_reason() {
    let _one = one_stack();
    let prefix = unique_prefix("reexec_late");
    let cfg = config_file(&prefix, 50);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    std::thread::sleep(Duration::from_millis(300));
    let mcap = std::env::temp_dir().join(format!("{prefix}late.mcap"));
    let (code, v) = cli_json(
        &prefix,
        &[
            "record",
            "-o",
            mcap.to_str().unwrap(),
            "--force",
            "--duration",
            "1",
        ],
    );
    assert_eq!(code, Some(0), "{v}");
    let out = cli(&prefix, &["replay", mcap.to_str().unwrap(), "--reexecute"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stderr}");
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("starts at cycle")
            && stderr.contains("start the recorder before the daemon"),
        "{stderr}"
    );
    drop(probe);
    servo.terminate(Duration::from_secs(5));
    daemon.terminate(Duration::from_secs(5));
    let _ = std::fs::remove_file(&mcap);
    let _ = std::fs::remove_file(&cfg);
}

/// A recorder started before the daemon on `prefix`, creating every
/// service, told the daemon's configuration file (its metadata is what a
/// re-execution runs with); returns once it has subscribed.
fn recorder_first(prefix: &str, mcap: &std::path::Path, config: &std::path::Path) -> Proc {
    let ready = std::env::temp_dir().join(format!("{prefix}ready"));
    let _ = std::fs::remove_file(&ready);
    let rec = Proc::start(
        "apprentice-recorder",
        &[
            "--bus-prefix".into(),
            prefix.into(),
            "-o".into(),
            mcap.display().to_string(),
            "--force".into(),
            "--create-services".into(),
            "--config".into(),
            config.display().to_string(),
            "--ready-file".into(),
            ready.display().to_string(),
        ],
    );
    let start = std::time::Instant::now();
    while !ready.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "recorder not ready"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = std::fs::remove_file(&ready);
    rec
}

fn reexecute(prefix: &str, mcap: &std::path::Path) -> serde_json::Value {
    let (code, r) = cli_json(prefix, &["replay", mcap.to_str().unwrap(), "--reexecute"]);
    println!("re-execution: exit {code:?} {r}");
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["identical"], true, "{r}");
    r
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_recorded_pick_and_place_re_executes_bit_for_bit_and_a_changed_gain_does_not() {
        let _one = one_stack();
        let prefix = unique_prefix("reexec");
        let cfg = config_file(&prefix, 50);
        let mcap = std::env::temp_dir().join(format!("{prefix}run.mcap"));
        let (code, v) = cli_json(
            &prefix,
            &[
                "demo",
                "pick-place",
                "--config",
                cfg.to_str().unwrap(),
                "--record",
                mcap.to_str().unwrap(),
                "--obstacle",
                "adversarial",
                "--speed",
                "0.45",
                "--seed",
                "1",
                "--timeout",
                "90",
            ],
        );
        println!("pick-place: exit {code:?} {v}");
        // The traces are published inside the counted IK step: still no heap.
        assert_eq!(v["status"]["ik_step_allocations"], 0, "{v}");
        let recording = &v["recording"];
        assert!(recording["error"].is_null(), "{recording}");
        let commands = channel_messages(recording, "/apprentice/joint_command");
        let setpoints = channel_messages(recording, "/apprentice/task_setpoint");
        assert!(commands > 2000 && setpoints > 400, "{recording}");

        let (code, r) = cli_json(&prefix, &["replay", mcap.to_str().unwrap(), "--reexecute"]);
        println!("re-execution: exit {code:?} {r}");
        assert_eq!(code, Some(0), "{r}");
        assert_eq!(r["identical"], true, "{r}");
        assert_eq!(r["file_end"]["end"], "complete", "{r}");
        // Every re-executed task cycle carries its live step time, and the
        // same steps were timed again here.
        let t = &r["task_step_time"];
        assert_eq!(t["cycles"], r["task"]["cycles"], "{t}");
        for k in [
            "live_p50_us",
            "replay_p50_us",
            "live_max_us",
            "replay_max_us",
        ] {
            assert!(t[k].as_f64().unwrap() > 0.0, "{k}: {t}");
        }
        assert_eq!(
            r["daemon_config_origin"],
            cfg.to_str().unwrap(),
            "the recorded configuration is the one the daemon ran with"
        );
        for (l, recorded) in [(&r["task"], setpoints), (&r["ik"], commands)] {
            let outputs = l["outputs"].as_u64().unwrap();
            let tail = l["tail_cycles"].as_u64().unwrap();
            assert_eq!(l["identical"], outputs, "{l}");
            assert!(l["first_difference"].is_null(), "{l}");
            // Every recorded output is compared, but at the file's end: the
            // few cycles whose samples the recorder had not taken yet, and an
            // output or two whose trace it had not (a loaded host can hold the
            // daemon between the two).
            assert_eq!(l["recorded_outputs"], recorded, "{l}");
            assert!(tail <= 5, "{l}");
            assert!(
                outputs <= recorded && outputs + tail + 2 >= recorded,
                "{outputs} outputs compared of {recorded} recorded: {l}"
            );
        }

        // Cut in half (copied off the robot before the recorder closed it):
        // the cycles before the cut are re-executed and the damage is stated
        // with its offset.
        let bytes = std::fs::read(&mcap).unwrap();
        let half = std::env::temp_dir().join(format!("{prefix}half.mcap"));
        std::fs::write(&half, &bytes[..bytes.len() / 2]).unwrap();
        let (code, h) = cli_json(&prefix, &["replay", half.to_str().unwrap(), "--reexecute"]);
        println!("half: exit {code:?} {h}");
        assert_eq!(code, Some(0), "{h}");
        assert_eq!(h["identical"], true, "{h}");
        assert_eq!(h["file_end"]["end"], "damaged", "{h}");
        assert!(h["file_end"]["at"]["offset"].as_u64().unwrap() <= bytes.len() as u64 / 2);
        assert!(h["ik"]["outputs"].as_u64().unwrap() < r["ik"]["outputs"].as_u64().unwrap());
        let out = cli(&prefix, &["replay", half.to_str().unwrap(), "--reexecute"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("THE FILE IS DAMAGED at byte offset"),
            "{stderr}"
        );
        let _ = std::fs::remove_file(&half);

        // What if the IK's position gain had been lower? Same inputs, other
        // commands: the first difference is named. The task loop's setpoints
        // do not depend on the gain (its joint state is the recorded one).
        let text = std::fs::read_to_string(&cfg).unwrap();
        assert!(text.contains("position_gain_1_s = 50.0"));
        let whatif = temp_file(
            &prefix,
            "whatif.toml",
            &text.replace("position_gain_1_s = 50.0", "position_gain_1_s = 20.0"),
        );
        let (code, w) = cli_json(
            &prefix,
            &[
                "replay",
                mcap.to_str().unwrap(),
                "--reexecute",
                "--daemon-config",
                whatif.to_str().unwrap(),
            ],
        );
        println!("what-if: exit {code:?} {w}");
        assert_eq!(code, Some(1), "{w}");
        assert_eq!(w["identical"], false, "{w}");
        assert!(w["task"]["first_difference"].is_null(), "{w}");
        assert_eq!(w["ik"]["first_difference"]["field"], "q_rad", "{w}");
        assert!(w["ik"]["identical"].as_u64().unwrap() < w["ik"]["outputs"].as_u64().unwrap() / 2);

        // A what-if configuration naming another robot is refused with the
        // key (it used to be ignored: the recorded robot ran).
        let other = temp_file(
            &prefix,
            "other_robot.toml",
            &text.replace("robot = \"panda\"", "robot = \"pandaa\""),
        );
        let out = cli(
            &prefix,
            &[
                "replay",
                mcap.to_str().unwrap(),
                "--reexecute",
                "--daemon-config",
                other.to_str().unwrap(),
            ],
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains("`robot` = \"pandaa\"") && err.contains("other_robot.toml"),
            "{err}"
        );

        let _ = std::fs::remove_file(&mcap);
        let _ = std::fs::remove_file(&cfg);
        let _ = std::fs::remove_file(&whatif);
        let _ = std::fs::remove_file(&other);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn moves_holds_joint_goals_and_a_client_path_re_execute_bit_for_bit() {
        let _one = one_stack();
        // Cartesian moves with and without an orientation, a joint goal, and
        // an operator's hold and resume: the motion requests and mode requests
        // the traces carry.
        let prefix = unique_prefix("reexec_moves");
        let cfg = config_file(&prefix, 50);
        let mcap = std::env::temp_dir().join(format!("{prefix}moves.mcap"));
        let rec = recorder_first(&prefix, &mcap, &cfg);
        let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
        let servo = start_servo(&prefix, &[]);
        let mut probe = Probe::new(&prefix);
        probe.wait_ready();
        for args in [
            &["move", "--xyz", "0.40,0.10,0.45"][..],
            &["move", "--xyz", "0.45,-0.10,0.40", "--quat", "1,0,0,0"],
            &["hold"],
            &["resume"],
            &["move", "--joints", "0,-0.6,0,-2.2,0,1.6,0.8"],
        ] {
            let out = cli(&prefix, args);
            assert!(
                out.status.success(),
                "{args:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        rec.terminate(Duration::from_secs(30));
        drop(probe);
        servo.terminate(Duration::from_secs(5));
        daemon.terminate(Duration::from_secs(5));
        let r = reexecute(&prefix, &mcap);
        assert_eq!(r["daemon_config_origin"], cfg.to_str().unwrap());
        assert!(r["ik"]["outputs"].as_u64().unwrap() > 500, "{r}");
        assert!(r["task"]["outputs"].as_u64().unwrap() > 100, "{r}");
        let _ = std::fs::remove_file(&mcap);

        // A client's pose path (FollowPath): `demo reach-table` publishes one.
        let prefix = unique_prefix("reexec_path");
        let mcap = std::env::temp_dir().join(format!("{prefix}path.mcap"));
        let rec = recorder_first(&prefix, &mcap, &cfg);
        let (code, v) = cli_json(
            &prefix,
            &["demo", "reach-table", "--config", cfg.to_str().unwrap()],
        );
        assert_eq!(code, Some(0), "{v}");
        rec.terminate(Duration::from_secs(30));
        let r = reexecute(&prefix, &mcap);
        assert!(r["task"]["outputs"].as_u64().unwrap() > 100, "{r}");
        let _ = std::fs::remove_file(&mcap);
        let _ = std::fs::remove_file(&cfg);
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_run_on_its_own_task_file_records_it_and_re_executes_with_it() {
        let _one = one_stack();
        // The transfer at 13 cm instead of 27 cm: a plan the embedded task
        // never makes, so a re-execution that fell back to the embedded file
        // would differ at the first setpoint of the transfer.
        let prefix = unique_prefix("reexec_task");
        let cfg = config_file(&prefix, 50);
        let base = apprentice_daemon::tgp::pipeline::EMBEDDED_TASK_TOML;
        assert_eq!(
            base.matches(", 0.27]").count(),
            3,
            "the three transfer waypoints"
        );
        let task = temp_file(&prefix, "task.toml", &base.replace(", 0.27]", ", 0.13]"));
        let mcap = std::env::temp_dir().join(format!("{prefix}run.mcap"));
        let (code, v) = cli_json(
            &prefix,
            &[
                "demo",
                "pick-place",
                "--config",
                cfg.to_str().unwrap(),
                "--task-config",
                task.to_str().unwrap(),
                "--record",
                mcap.to_str().unwrap(),
                "--timeout",
                "90",
            ],
        );
        println!("pick-place on its task file: exit {code:?} {v}");
        assert_eq!(v["placed"], true, "{v}");
        let r = reexecute(&prefix, &mcap);
        assert_eq!(r["task_config_origin"], task.to_str().unwrap(), "{r}");
        assert!(r["task"]["outputs"].as_u64().unwrap() > 400, "{r}");
        for f in [&mcap, &task, &cfg] {
            let _ = std::fs::remove_file(f);
        }
    }
}
