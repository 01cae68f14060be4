//! Pick-and-place through the real processes: `apprentice demo pick-place`
//! starts the daemon, the sim-servo and the sim-world on a private bus, runs
//! the task (tracker -> Kalman -> MPC in the daemon's 50 Hz loop) and reads
//! the sim-world's evaluation-only truth. The 200-run campaign is
//! `scripts/pick_place_campaign.py` (minutes per run set, not a unit test).

use apprentice_rt_tests::*;

fn demo(obstacle: &str, speed: &str, seed: &str, trace: &std::path::Path) -> serde_json::Value {
    let prefix = unique_prefix(&format!("pick_{obstacle}"));
    // Relaxed staleness (50 cycles) as in the other rt tests: this shared
    // VM stalls for tens of ms now and then.
    let cfg = config_file(&prefix, 50);
    let out = cli(
        &prefix,
        &[
            "demo",
            "pick-place",
            "--trace",
            trace.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--obstacle",
            obstacle,
            "--speed",
            speed,
            "--seed",
            seed,
            "--timeout",
            "90",
            "--json",
        ],
    );
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("not one JSON object ({e}): {stdout:?}, stderr {stderr:?}"));
    let code = out.status.code();
    println!("pick-place {obstacle} at {speed} m/s, seed {seed}: exit {code:?} {v}");
    // Never silent for long: with stderr not a terminal, a progress line
    // at the start and then at most every 3 s while the task runs.
    let lines = stderr
        .lines()
        .filter(|l| l.starts_with("pick-and-place: "))
        .count();
    if let Some(t) = v["task_time_s"].as_f64() {
        assert!(
            lines as f64 >= (t / 3.0).floor(),
            "{lines} progress lines in a {t:.1} s task: {stderr}"
        );
    }
    v
}

/// The run ended in a perception stop while the daemon's IK loop saw a
/// host stall (a wake-up more than 20 ms late; its p99.9 is ~1.7 ms here).
fn stopped_by_a_host_stall(v: &serde_json::Value) -> bool {
    v["error_code"] == "perception_stale"
        && v["status"]["lateness_max_us"]
            .as_f64()
            .is_some_and(|us| us > 20_000.0)
}

#[test]
fn pick_place_refuses_a_bad_obstacle_mode_and_speed() {
    let prefix = unique_prefix("pick_bad");
    let out = cli(&prefix, &["demo", "pick-place", "--obstacle", "teleport"]);
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--obstacle teleport"), "{err}");
    let out = cli(&prefix, &["demo", "pick-place", "--speed", "3"]);
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--speed") && err.contains("'3'"), "{err}");
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn pick_and_place_through_the_real_processes_places_the_object_across_a_moving_obstacle() {
        // The README's run command (an obstacle crossing under the path at 0.45
        // m/s), traced.
        let trace =
            std::env::temp_dir().join(format!("apprentice_pick_trace_{}.csv", std::process::id()));
        let mut v = demo("line", "0.45", "1", &trace);
        if stopped_by_a_host_stall(&v) {
            // A correct protective stop (the shipped 0.12 s perception bound
            // after a VM stall of tens of ms), but not this test's subject:
            // faults.rs tests that stop. Once more.
            eprintln!("perception stop after a host stall; running the demo once more");
            v = demo("line", "0.45", "1", &trace);
        }
        assert_eq!(v["contacts_while_moving"], 0, "{v}");
        assert_eq!(v["placed"], true, "{v}");
        assert_eq!(v["task_finished"], true, "{v}");
        assert_eq!(v["clean_shutdown"], true, "{v}");
        assert_eq!(v["status"]["ik_step_allocations"], 0, "{v}");
        // Collisions are printed (above), not asserted: a host stall of tens of
        // ms freezes the arm while the obstacle moves on (the zero-collision
        // figures are the closed-loop test's and the campaign's).
        // The trace: a header and one row per task setpoint (50 Hz over ~13 s).
        let text = std::fs::read_to_string(&trace).unwrap();
        let _ = std::fs::remove_file(&trace);
        let mut lines = text.lines();
        assert!(
            lines
                .next()
                .unwrap()
                .starts_with("setpoint_stamp_ns,setpoint_x_m")
        );
        let rows: Vec<&str> = lines.collect();
        assert!(rows.len() > 300, "{} trace rows", rows.len());
        assert_eq!(v["trace_rows"], rows.len(), "{v}");
        assert!(
            rows.iter().all(|r| r.split(',').count() == 26),
            "{}",
            rows[0]
        );
    }

    /// The adversary walks at the flange and parks beside the grasp: the separation
    /// monitor stops the arm before it and keeps it stopped, so the task times
    /// out, untouched while it moved, and the run says why. `--keep-clear 0`:
    /// the transfer passes over the columns' tops, so only where the arm comes
    /// down (the pick spot) can the adversary reach it.
    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn an_adversary_at_the_arm_stops_it_without_a_contact_while_it_moves() {
        let prefix = unique_prefix("pick_adv");
        let cfg = config_file(&prefix, 50);
        let (_, v) = cli_json(
            &prefix,
            &[
                "demo",
                "pick-place",
                "--config",
                cfg.to_str().unwrap(),
                "--obstacle",
                "adversarial",
                "--keep-clear",
                "0",
                "--seed",
                "1",
                "--timeout",
                "15",
            ],
        );
        println!("pick-place adversarial at 0.45 m/s, seed 1: {v}");
        assert_eq!(v["started"], true, "{v}");
        assert_eq!(v["contacts_while_moving"], 0, "{v}");
        assert_eq!(v["clean_shutdown"], true, "{v}");
        assert!(v["ssm_protective_stops"].as_u64().unwrap() >= 1, "{v}");
        if v["placed"] != true {
            let reason = v["reason"].as_str().unwrap_or_default();
            assert!(reason.contains("separation_stop"), "{v}");
        }
    }
}
