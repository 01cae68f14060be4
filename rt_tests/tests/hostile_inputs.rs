//! Hostile inputs to the real binaries: arguments and configs a user gets
//! wrong. Each is refused before anything starts, with exit code 2 and a
//! message naming the argument or key and its range (no panic, no hang).

use std::process::{Command, Output};
use std::time::{Duration, Instant};

use apprentice_rt_tests::*;

/// Runs `name` with `args` on a fresh prefix and waits (a refusal is
/// immediate: 20 s is a hang).
fn run(name: &str, args: &[&str]) -> Output {
    let start = Instant::now();
    let out = Command::new(binary(name))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(
        start.elapsed() < Duration::from_secs(20),
        "{name} {args:?} took {:?}",
        start.elapsed()
    );
    out
}

fn refused(name: &str, args: &[&str], needles: &[&str]) {
    let out = run(name, args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name} {args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{name} {args:?}: no {n:?} in {stderr}");
    }
}

#[test]
fn nan_and_huge_numeric_arguments_are_refused_with_their_range() {
    let prefix = unique_prefix("hostile_args");
    let p = ["--bus-prefix", prefix.as_str()];
    for (args, needles) in [
        (
            vec!["move", "--xyz", "0.4,0,0.4", "--timeout", "1e308"],
            vec!["--timeout", "(0, 86400] s"],
        ),
        (
            vec!["move", "--xyz", "0.4,0,0.4", "--speed", "1e308"],
            vec!["--speed", "(0, 2] m/s"],
        ),
        (
            vec!["demo", "pick-place", "--timeout", "NaN"],
            vec!["--timeout", "not finite"],
        ),
        (
            vec!["move", "--xyz", "0.4,nan,0.4"],
            vec!["--xyz", "not finite"],
        ),
        // clap took `-inf` for the short flags -i -n -f: "unexpected
        // argument '-i'", the flag unnamed (mutation round, seed 2).
        (
            vec!["move", "--xyz", "0.4,0,0.4", "--speed", "-inf"],
            vec!["--speed", "not finite"],
        ),
        (
            vec!["run", "transfer", "--obstacle", "red:0.5,1e308"],
            vec!["--obstacle", "100 m"],
        ),
    ] {
        let all: Vec<&str> = p.iter().copied().chain(args).collect();
        refused("apprentice", &all, &needles);
    }
    refused(
        "apprentice-sim-world",
        &["--bus-prefix", &prefix, "--speed", "inf"],
        &["--speed", "not finite"],
    );
    for (name, flag) in [
        ("apprentice-sim-servo", "--fault-noise-rad"),
        ("apprentice-daemon", "--ik-rate-hz"),
    ] {
        refused(
            name,
            &["--bus-prefix", &prefix, flag, "-inf"],
            &[flag, "not finite"],
        );
    }
    refused(
        "apprentice-sim-servo",
        &["--bus-prefix", &prefix, "--fault-noise-rad", "-1"],
        &["--fault-noise-rad", "[0, 1] rad"],
    );
}

#[test]
fn a_daemon_config_that_switches_a_safety_check_off_is_refused_with_key_and_range() {
    let prefix = unique_prefix("hostile_cfg");
    let base = apprentice_daemon::config::DEFAULT_TOML;
    for (from, to, needles) in [
        (
            "stale_cycles = 3",
            "stale_cycles = 4294967295",
            vec![
                "ik_loop.stale_cycles",
                "1 ..= 5 cycles at 250 Hz",
                "[simulation]",
            ],
        ),
        (
            "following_error_limit_rad = 0.25",
            "following_error_limit_rad = 1e300",
            vec!["safety.following_error_limit_rad", "(0, 0.5] rad"],
        ),
        (
            "workspace_max_m = [0.9, 0.9, 1.2]",
            "workspace_max_m = [1e300, 1e300, 1e300]",
            vec!["safety.workspace_max_m", "[-2, 2] m"],
        ),
        (
            "enabled = true",
            "enabled = false",
            vec!["ssm.enabled", "[simulation] relaxed = true"],
        ),
        (
            "robot = \"panda\"",
            "robot = \"pandaa\"",
            vec!["`robot` = \"pandaa\"", "unknown robot"],
        ),
        (
            "workspace_max_m = [0.9, 0.9, 1.2]",
            "workspace_max_m = [0.9, 0.9, 1.2, 1.0]",
            vec!["workspace_max_m", "invalid length 4"],
        ),
    ] {
        assert!(base.contains(from), "{from}");
        let cfg = temp_file(&prefix, "daemon.toml", &base.replacen(from, to, 1));
        let path = cfg.to_str().unwrap();
        let mut needles = needles;
        needles.push(path);
        refused(
            "apprentice-daemon",
            &["--bus-prefix", &prefix, "--config", path],
            &needles,
        );
        let _ = std::fs::remove_file(&cfg);
    }
}

#[test]
fn a_bad_task_file_is_refused_by_the_daemon_and_the_recorder_with_file_and_key() {
    let prefix = unique_prefix("hostile_task");
    let base = apprentice_daemon::tgp::pipeline::EMBEDDED_TASK_TOML;
    let from = "gate_m = 0.06";
    assert!(base.contains(from));
    let bad = temp_file(
        &prefix,
        "task.toml",
        &base.replacen(from, "gate_m = -1.0", 1),
    );
    let path = bad.to_str().unwrap();
    for name in ["apprentice-daemon", "apprentice-recorder"] {
        refused(
            name,
            &["--bus-prefix", &prefix, "--task-config", path],
            &["--task-config", path, "gate_m"],
        );
    }
    // A file that is not there.
    let missing = format!("{path}.missing");
    refused(
        "apprentice-daemon",
        &["--bus-prefix", &prefix, "--task-config", &missing],
        &["--task-config", &missing],
    );
    let _ = std::fs::remove_file(&bad);
}

#[test]
fn a_calibration_that_cannot_be_fitted_names_its_pairs_file() {
    let prefix = unique_prefix("hostile_calib");
    let header = "ext_x_m,ext_y_m,ext_z_m,base_x_m,base_y_m,base_z_m\n";
    for (rows, needles) in [
        ("0,0,0,0,0,0\n1,0,0,1,0,0\n", vec!["point pair(s)"]),
        (
            "0,0,0,0,0,0\n1,0,0,1,0,0\n2,0,0,2,0,0\n3,0,0,3,0,0\n4,0,0,4,0,0\n",
            vec!["degenerate (collinear)"],
        ),
        (
            "0,0,0,0,0,0\n1,0,0,1e308,0,0\n",
            vec![":3:", "beyond 1000 m"],
        ),
    ] {
        let pairs = temp_file(&prefix, "pairs.csv", &format!("{header}{rows}"));
        let path = pairs.to_str().unwrap();
        let mut needles = needles;
        needles.push(path);
        refused("apprentice", &["calibrate", path], &needles);
        let _ = std::fs::remove_file(&pairs);
    }
}

#[test]
fn a_demo_whose_daemon_refuses_the_urdf_says_why() {
    let prefix = unique_prefix("hostile_demo_urdf");
    let urdf = temp_file(&prefix, "robot.urdf", "<robto></robto>\n");
    let path = urdf.to_str().unwrap();
    let out = run(
        "apprentice",
        &[
            "--bus-prefix",
            &prefix,
            "demo",
            "reach",
            "--no-rt",
            "--robot",
            path,
            "--json",
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("apprentice-daemon exited unexpectedly")
            && stderr.contains(path)
            && stderr.contains("the root element is <robto>"),
        "{stderr}"
    );
    let _ = std::fs::remove_file(&urdf);
}
