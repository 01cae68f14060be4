//! `apprentice monitor --once` over the real daemon and sim-servo: the
//! snapshot shows the live loop, and without a daemon (none started, or
//! one that has stopped) the command says so and fails. Timeouts only
//! guard against hangs.

use std::time::Duration;

use apprentice_rt_tests::*;
use shm_schemas::DaemonMode;

/// Tolerant of scheduling stalls on shared VMs (as in `end_to_end.rs`).
const RELAXED_STALE_CYCLES: u32 = 50;
/// The daemon's IK rate, Hz (`config/daemon.toml`: 4 ms period).
const IK_RATE_HZ: f64 = 250.0;

#[test]
fn monitor_once_shows_the_live_loop_and_a_stopped_daemon_is_reported() {
    let prefix = unique_prefix("monitor");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    // The rate is measured over a window: wait until one has passed.
    probe.wait_status("a measured IK rate", Duration::from_secs(20), |s| {
        s.ik_rate_hz > 0.0 && s.ik_cycles > 500
    });

    let (code, v) = cli_json(&prefix, &["monitor", "--once"]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["bus_prefix"], prefix.as_str(), "{v}");
    assert_eq!(v["live"], true, "{v}");
    let d = &v["daemon"];
    let rate = d["ik_rate_hz"].as_f64().unwrap();
    assert!(
        (0.8 * IK_RATE_HZ..=1.2 * IK_RATE_HZ).contains(&rate),
        "IK rate {rate} Hz is not near {IK_RATE_HZ} Hz: {v}"
    );
    assert_eq!(d["ik_period_ns"], 4_000_000, "{v}");
    assert!(d["ik_cycles"].as_u64().unwrap() > 500, "{v}");
    assert_eq!(d["ik_step_allocations"], 0, "{v}");
    for key in [
        "lateness_p50_us",
        "lateness_p99_us",
        "lateness_p999_us",
        "compute_p99_us",
        "task_compute_p99_us",
    ] {
        assert!(d[key].as_f64().is_some_and(|x| x >= 0.0), "{key}: {v}");
    }
    // Nothing was asked of the daemon: it holds the measured pose, and the
    // snapshot's mode is the one on the bus.
    probe.poll();
    let mode = probe.last_status.map(|s| s.mode).unwrap();
    assert_eq!(d["mode"], DaemonMode::from_u32(mode).unwrap().name(), "{v}");
    assert_eq!(d["mode"], "idle", "{v}");
    assert!(
        d["safety_flags"].is_array() && d["ik_flags"].is_array(),
        "{v}"
    );
    assert_eq!(d["model_id"], 0, "{v}");
    // No grasp learner on this bus.
    assert_eq!(v["grasp"]["requests_seen"], 0, "{v}");
    assert_eq!(v["grasp"]["decisions"], serde_json::json!([]), "{v}");

    // The text form carries the same panels.
    let out = cli(&prefix, &["monitor", "--once"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    for want in [
        "IK loop",
        " Hz (period 4000 us)",
        "lateness",
        "mode        idle",
        "Grasp learner",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }

    // A stopped daemon's last status is not taken for a live one.
    drop(servo);
    assert!(
        daemon
            .terminate(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    );
    let (code, v) = cli_json(&prefix, &["monitor", "--once"]);
    assert_eq!(code, Some(1), "{v}");
    assert_eq!(v["error"], "not_running", "{v}");
}

#[test]
fn monitor_without_a_daemon_says_so_and_fails() {
    let prefix = unique_prefix("monitornone");
    let (code, v) = cli_json(&prefix, &["monitor", "--once"]);
    assert_eq!(code, Some(1), "{v}");
    assert_eq!(v["error"], "not_running", "{v}");
    let msg = v["message"].as_str().unwrap();
    assert!(
        msg.contains(&prefix) && msg.contains("apprentice up"),
        "{msg}"
    );

    // The text form and the TUI (not started: the daemon check comes first)
    // say it on stderr.
    for args in [&["monitor", "--once"][..], &["monitor"][..]] {
        let out = cli(&prefix, args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(
            stderr.contains("no daemon is running on bus prefix"),
            "{args:?}: {stderr}"
        );
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}
