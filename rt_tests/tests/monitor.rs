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
        "Joints",
        "j7 ",
        "Topics",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }
    // No grasp learner on this bus: no panel for it.
    assert!(!text.contains("Grasp learner"), "{text}");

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

/// Whether `capture` shows `text` within 10 s (the monitor redraws every
/// 100 ms; a loaded host may take longer).
fn shows(capture: &impl Fn() -> String, text: &str) -> bool {
    for _ in 0..100 {
        if capture().contains(text) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

/// Runs `tmux` with `args`; its stdout.
fn tmux(args: &[&str]) -> String {
    let out = std::process::Command::new("tmux")
        .args(args)
        .output()
        .expect("run tmux");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The live monitor in a real terminal (tmux) at 160x50 and at 80x24: its
/// panels and key line are drawn, and its keys command the daemon: h holds,
/// r then y resumes, e e-stops, q quits. Skips when tmux is missing.
#[test]
fn the_live_monitor_draws_and_commands_in_tmux_at_160x50_and_80x24() {
    if std::process::Command::new("tmux")
        .arg("-V")
        .output()
        .is_err()
    {
        println!("skipped: tmux is not installed");
        return;
    }
    let prefix = unique_prefix("monitor_tmux");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let bin = binary("apprentice");
    let wait_mode = |probe: &mut Probe, mode: DaemonMode| {
        probe.wait_status(mode.name(), Duration::from_secs(10), |s| {
            s.mode == mode as u32
        });
    };
    for (w, h) in [(160, 50), (80, 24)] {
        let session = format!("{prefix}{w}x{h}");
        let cmd = format!("{} --bus-prefix {prefix} monitor", bin.display());
        tmux(&[
            "new-session",
            "-d",
            "-s",
            &session,
            "-x",
            &w.to_string(),
            "-y",
            &h.to_string(),
            &cmd,
        ]);
        let capture = || tmux(&["capture-pane", "-p", "-t", &session]);
        let mut screen = String::new();
        for _ in 0..50 {
            screen = capture();
            if screen.contains("IK loop") {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        println!("{w}x{h}:\n{screen}");
        assert!(screen.contains("apprentice monitor"), "{screen}");
        assert!(screen.contains("IK loop"), "{screen}");
        assert!(screen.contains("Joints"), "{screen}");
        assert!(screen.contains("j1 "), "{screen}");
        assert!(
            screen.contains("E-STOP"),
            "the key line at {w}x{h}: {screen}"
        );
        assert!(
            !screen.contains("Grasp learner"),
            "no learner, no panel: {screen}"
        );
        if (w, h) == (160, 50) {
            assert!(screen.contains("j7 "), "{screen}");
            assert!(screen.contains("Safety"), "{screen}");
            // The rates come after a full second of counting.
            for _ in 0..100 {
                if !capture().contains("trace/ik -") {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            let screen = capture();
            assert!(screen.contains("Topics"), "{screen}");
            let rate = screen
                .split("trace/ik ")
                .nth(1)
                .and_then(|r| r.split_whitespace().next())
                .and_then(|r| r.parse::<f64>().ok());
            // The IK loop traces every 4 ms cycle: a rate, not a speed bound.
            assert!(
                rate.is_some_and(|r| (100.0..=400.0).contains(&r)),
                "trace/ik rate {rate:?}: {screen}"
            );
            // h holds; r then y resumes.
            tmux(&["send-keys", "-t", &session, "h"]);
            wait_mode(&mut probe, DaemonMode::Hold);
            tmux(&["send-keys", "-t", &session, "r"]);
            assert!(shows(&capture, "press y"), "{}", capture());
            tmux(&["send-keys", "-t", &session, "y"]);
            probe.wait_status("out of the hold", Duration::from_secs(10), |s| {
                s.mode != DaemonMode::Hold as u32
            });
        } else {
            // One key e-stops.
            tmux(&["send-keys", "-t", &session, "e"]);
            wait_mode(&mut probe, DaemonMode::EStop);
            assert!(shows(&capture, "e-stop: accepted"), "{}", capture());
        }
        tmux(&["send-keys", "-t", &session, "q"]);
        let mut gone = false;
        for _ in 0..50 {
            if !tmux(&["list-sessions"]).contains(&session) {
                gone = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        if !gone {
            tmux(&["kill-session", "-t", &session]);
        }
        assert!(gone, "q did not end the monitor at {w}x{h}");
    }
    let _ = servo.terminate(Duration::from_secs(3));
    let _ = daemon.terminate(Duration::from_secs(3));
}
