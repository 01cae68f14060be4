//! Pick-and-place through the real processes: `apprentice demo pick-place`
//! starts the daemon, the sim-servo and the sim-world on a private bus, runs
//! the task (tracker -> Kalman -> MPC in the daemon's 50 Hz loop) and reads
//! the sim-world's evaluation-only truth. The 200-run campaign is
//! `scripts/pick_place_campaign.py` (minutes per run set, not a unit test).

use apprentice_rt_tests::*;

fn demo(obstacle: &str, speed: &str, seed: &str) -> serde_json::Value {
    let prefix = unique_prefix(&format!("pick_{obstacle}"));
    // Relaxed staleness (50 cycles) as in the other rt tests: this shared
    // VM stalls for tens of ms now and then.
    let cfg = config_file(&prefix, 50);
    let (code, v) = cli_json(
        &prefix,
        &[
            "demo",
            "pick-place",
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
        ],
    );
    println!("pick-place {obstacle} at {speed} m/s, seed {seed}: exit {code:?} {v}");
    v
}

#[test]
fn pick_and_place_through_the_real_processes_places_the_object_around_a_moving_obstacle() {
    let v = demo("line", "0.45", "1000");
    assert_eq!(v["placed"], true, "{v}");
    assert_eq!(v["task_finished"], true, "{v}");
    assert_eq!(v["clean_shutdown"], true, "{v}");
    assert_eq!(v["status"]["ik_step_allocations"], 0, "{v}");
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
    assert!(err.contains("--speed 3"), "{err}");
}
