//! End-to-end tests over the real processes: daemon, sim-servo and CLI, each
//! test on its own bus prefix. No wall-clock latency bounds here (those are
//! benchmarks); timeouts only guard against hangs.

use std::time::Duration;

use apprentice_daemon::robot::{JointVector, RobotModel};
use apprentice_rt_tests::*;
use shm_schemas::{
    CartesianTarget, CommandKind, CommandRequest, DaemonMode, ErrorCode, JointCommandMode,
    MotionState, safety_flags, target_flags,
};

/// Tolerant of scheduling stalls on shared VMs (the 3-cycle default is
/// unit-tested in `apprentice_daemon::safety`).
const RELAXED_STALE_CYCLES: u32 = 50;

fn relaxed_stack(prefix: &str) -> (Proc, Proc) {
    let cfg = config_file(prefix, RELAXED_STALE_CYCLES);
    let daemon = start_daemon(prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(prefix, &[]);
    (daemon, servo)
}

#[test]
fn daemon_and_servo_move_the_arm_to_commanded_poses() {
    let prefix = unique_prefix("move");
    let (daemon, servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();

    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.45,0.1,0.45"]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["arrived"], true, "{v}");
    let p: Vec<f64> = serde_json::from_value(v["position_m"].clone()).unwrap();
    let target = [0.45, 0.1, 0.45];
    let err = p
        .iter()
        .zip(target)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 1e-3, "arrived {err} m from the target: {v}");

    // With an orientation: flange pointing down, rotated 90 deg about z.
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let quat = format!("{s},{s},0,0");
    let (code, v) = cli_json(
        &prefix,
        &["move", "--xyz", "0.35,-0.15,0.5", "--quat", &quat],
    );
    assert_eq!(code, Some(0), "{v}");
    assert!(v["orientation_error_rad"].as_f64().unwrap() < 0.0087, "{v}");
    assert!(v["position_error_m"].as_f64().unwrap() < 1e-3, "{v}");

    // A joint-space move ends at the joint target.
    let q = "0.3,-0.5,0.2,-2.0,0.1,1.6,0.5";
    let (code, v) = cli_json(&prefix, &["move", "--joints", q]);
    assert_eq!(code, Some(0), "{v}");
    let (code, st) = cli_json(&prefix, &["status"]);
    assert_eq!(code, Some(0));
    let qm: Vec<f64> = serde_json::from_value(st["q_measured_rad"].clone()).unwrap();
    for (a, b) in qm.iter().zip([0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.5]) {
        assert!((a - b).abs() < 5e-3, "joint at {a}, target {b}: {st}");
    }
    assert_eq!(st["mode"], "tracking");
    assert_eq!(st["ik_step_allocations"], 0);
    drop(servo);
    assert!(
        daemon
            .terminate(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    );
}

#[test]
fn servo_crash_puts_daemon_in_safe_hold_and_a_restarted_servo_resumes_without_a_jump() {
    let prefix = unique_prefix("crash");
    // 25 cycles (100 ms) instead of the default 3: this shared VM stalls a
    // vCPU for 10-80 ms now and then, which would trip the 3-cycle rule
    // before the kill. The 3-cycle rule itself is unit-tested in safety/.
    let cfg = config_file(&prefix, 25);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let model = RobotModel::builtin("panda").unwrap();
    let limits = model.limits;

    // A slow move so the crash happens mid-motion.
    let mover = std::thread::spawn({
        let prefix = prefix.clone();
        move || {
            cli_json(
                &prefix,
                &["move", "--xyz", "0.5,0.2,0.35", "--speed", "0.05"],
            )
        }
    });
    probe.wait_status("motion under way", Duration::from_secs(20), |s| {
        s.motion_state == MotionState::Moving as u32 && s.mode == DaemonMode::Tracking as u32
    });
    probe.watch(Duration::from_millis(600));
    servo.kill9();
    let held = probe.wait_status("fault hold", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::FaultHold as u32
    });
    assert!(held.stale_events >= 1);
    // The motion is reported as failed because of the stale joint state.
    let (code, v) = mover.join().unwrap();
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "joint_state_stale", "{v}");

    // While the servo is gone the daemon stops from its last command (never
    // back towards the stale measurement), within the acceleration limit,
    // and then holds there with zero velocity.
    probe.commands.clear();
    probe.watch(Duration::from_millis(300));
    let last_state = probe.last_state.expect("joint state seen before the crash");
    assert!(!probe.commands.is_empty());
    check_command_steps(
        &probe.commands,
        &limits.velocity_rad_s.as_slice()[..7],
        8.0,
        0.004,
    )
    .unwrap();
    let held = *probe.commands.last().unwrap();
    assert_eq!(held.mode, JointCommandMode::Hold as u32);
    assert_eq!(held.qd_ff_rad_s, [0.0; shm_schemas::MAX_JOINTS]);
    for c in probe.commands.iter().rev().take(10) {
        assert_eq!(c.q_rad, held.q_rad);
    }
    // The stop point is the command's, a tracking lag away from the last
    // measurement (0.05 m/s: well under 10 mrad), not the measurement.
    for i in 0..7 {
        assert!((held.q_rad[i] - last_state.q_rad[i]).abs() < 0.01);
    }

    // The arm did not move while its drive was off (brakes): restart the
    // servo where it stopped, slightly displaced as a real arm settles.
    let mut q0 = last_state.q_rad;
    q0[0] += 0.002;
    let q0_arg: Vec<String> = q0[..7].iter().map(|v| format!("{v}")).collect();
    let q0_arg = q0_arg.join(",");
    let _servo = start_servo(&prefix, &["--q0", &q0_arg]);
    probe.commands.clear();
    probe.wait_status("recovery into hold", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    probe.watch(Duration::from_millis(100));
    // After recovery the command equals the new measurement: nothing jumps
    // back to the pre-crash position.
    let after: Vec<_> = probe
        .commands
        .iter()
        .filter(|c| (c.q_rad[0] - q0[0]).abs() < 1e-9)
        .collect();
    assert!(
        !after.is_empty(),
        "no command at the restarted servo's position {q0:?}; state {:?}; commands {:?}",
        probe.last_state.map(|s| s.q_rad),
        probe.commands.iter().rev().take(3).collect::<Vec<_>>()
    );
    let first_at_new = after[0];
    for (c, q) in first_at_new.q_rad.iter().zip(&q0).take(7) {
        assert!((c - q).abs() < 1e-9);
    }

    // Recovered, the daemon holds until an explicit resume: a move is
    // refused until then.
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.45,0.0,0.4"]);
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "on_hold", "{v}");

    // Resume, then a new move: it arrives, and no command ever steps faster
    // than each joint's velocity limit allows. Watch while it runs.
    probe.commands.clear();
    let mut arrived = false;
    for _attempt in 0..3 {
        assert!(cli(&prefix, &["resume"]).status.success());
        let mover = std::thread::spawn({
            let prefix = prefix.clone();
            move || cli_json(&prefix, &["move", "--xyz", "0.45,0.0,0.4"])
        });
        while !mover.is_finished() {
            probe.watch(Duration::from_millis(20));
        }
        let (code, v) = mover.join().unwrap();
        if code == Some(0) {
            arrived = true;
            break;
        }
        // A scheduling stall on this host may trip the staleness again; the
        // daemon recovers into a hold by itself and is resumed again.
        assert_eq!(v["error"], "joint_state_stale", "{v}");
        probe.wait_status("recovery", Duration::from_secs(10), |s| {
            s.mode == DaemonMode::Hold as u32
        });
    }
    assert!(arrived);
    probe.poll();
    let moving = probe
        .commands
        .iter()
        .filter(|c| c.mode == JointCommandMode::Position as u32)
        .count();
    assert!(moving > 100, "saw only {moving} position commands");
    for w in probe.commands.windows(2) {
        // Consecutive in seq only (the probe's buffer may drop under load).
        if w[1].seq != w[0].seq + 1 {
            continue;
        }
        for i in 0..7 {
            let step = (w[1].q_rad[i] - w[0].q_rad[i]).abs();
            let limit = limits.velocity_rad_s[i] * 0.004 * 1.01;
            assert!(
                step <= limit,
                "joint {i} stepped {step} rad in one cycle (limit {limit})"
            );
        }
    }
    assert!(
        daemon
            .terminate(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    );
}

#[test]
fn a_daemon_without_joint_state_commands_nothing_and_then_holds_where_the_servo_is() {
    // A command sent before the first joint state would hold a position the
    // daemon never measured; a servo that comes up later would drive there.
    let prefix = unique_prefix("start");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let mut probe = Probe::new(&prefix);
    probe.wait_status("daemon starting", Duration::from_secs(20), |s| {
        s.mode == DaemonMode::Starting as u32
    });
    probe.watch(Duration::from_millis(400));
    assert!(probe.commands.is_empty(), "{:?}", probe.commands.first());

    // Off the daemon's home pose, so a hold anywhere else shows.
    let q0 = [0.1, -0.5, 0.05, -2.0, 0.0, 1.6, 0.7];
    let q0_arg = q0.map(|v| v.to_string()).join(",");
    let _servo = start_servo(&prefix, &["--q0", &q0_arg]);
    let ready = probe.wait_ready();
    assert_eq!(ready.mode, DaemonMode::Idle as u32);
    probe.watch(Duration::from_millis(300));
    let first = probe
        .commands
        .first()
        .expect("commands once the servo is up");
    assert_eq!(first.seq, 1, "{first:?}");
    for c in &probe.commands {
        assert_eq!(c.mode, JointCommandMode::Hold as u32, "{c:?}");
        for (j, (q, h)) in c.q_rad.iter().zip(&q0).enumerate() {
            assert!((q - h).abs() < 1e-12, "joint {j}: {c:?}");
        }
    }
    let state = probe.last_state.expect("joint state");
    for (j, (q, h)) in state.q_rad.iter().zip(&q0).enumerate() {
        assert!((q - h).abs() < 1e-12, "the arm moved: joint {j}: {state:?}");
    }
}

#[test]
fn bad_commands_are_refused_with_typed_errors_and_never_reach_the_servo() {
    let prefix = unique_prefix("bad");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    let ready = probe.wait_ready();
    assert_eq!(ready.mode, DaemonMode::Idle as u32);

    let cart = |p: [f64; 3], q: Option<[f64; 4]>| CommandRequest {
        kind: CommandKind::MoveCartesian as u32,
        target: CartesianTarget {
            base_p_target_m: p,
            base_quat_target_xyzw: q.unwrap_or([0.0, 0.0, 0.0, 1.0]),
            flags: if q.is_some() {
                target_flags::HAS_ORIENTATION
            } else {
                0
            },
            ..CartesianTarget::default()
        },
        ..CommandRequest::default()
    };
    let joints = |q: &[f64]| {
        let mut r = CommandRequest {
            kind: CommandKind::MoveJoints as u32,
            joint_count: q.len() as u32,
            ..CommandRequest::default()
        };
        r.q_target_rad[..q.len()].copy_from_slice(q);
        r
    };
    let cases: Vec<(&str, CommandRequest, ErrorCode, i32)> = vec![
        (
            "NaN position",
            cart([0.4, f64::NAN, 0.4], None),
            ErrorCode::NonFinite,
            1,
        ),
        (
            "infinite quaternion",
            cart([0.4, 0.0, 0.4], Some([f64::INFINITY, 0.0, 0.0, 1.0])),
            ErrorCode::NonFinite,
            3,
        ),
        (
            "below the table",
            cart([0.4, 0.0, -0.3], None),
            ErrorCode::OutsideWorkspace,
            2,
        ),
        (
            "outside the box",
            cart([2.0, 0.0, 0.4], None),
            ErrorCode::OutsideWorkspace,
            0,
        ),
        (
            "non-unit quaternion",
            cart([0.4, 0.0, 0.4], Some([0.0, 0.0, 0.0, 2.0])),
            ErrorCode::InvalidQuaternion,
            -1,
        ),
        (
            "beyond reach",
            cart([0.85, 0.0, 1.1], None),
            ErrorCode::Unreachable,
            -1,
        ),
        (
            "joint 4 beyond its limit",
            joints(&[0.0, 0.0, 0.0, 0.5, 0.0, 1.5, 0.0]),
            ErrorCode::OutsideJointLimits,
            3,
        ),
        (
            "NaN joint",
            joints(&[0.0, f64::NAN, 0.0, -2.0, 0.0, 1.5, 0.0]),
            ErrorCode::NonFinite,
            1,
        ),
        (
            "wrong joint count",
            joints(&[0.0, 0.0, 0.0]),
            ErrorCode::WrongJointCount,
            -1,
        ),
        (
            "unknown kind",
            CommandRequest {
                kind: 77,
                ..CommandRequest::default()
            },
            ErrorCode::UnknownCommand,
            -1,
        ),
    ];
    probe.commands.clear();
    for (what, req, code, index) in cases {
        let r = probe.request(req);
        assert_eq!(ErrorCode::from_u32(r.error), Some(code), "{what}: {r:?}");
        assert_eq!(r.detail_index, index, "{what}: {r:?}");
        assert_eq!(r.motion_id, 0, "{what}");
    }
    probe.watch(Duration::from_millis(300));
    // Nothing moved: every command is a hold at the start position.
    let home = ready.q_measured_rad;
    assert!(!probe.commands.is_empty());
    for c in &probe.commands {
        assert_eq!(c.mode, JointCommandMode::Hold as u32, "{c:?}");
        for (q, h) in c.q_rad.iter().zip(&home).take(7) {
            assert!(q.is_finite());
            assert!((q - h).abs() < 1e-9, "{c:?}");
        }
    }
    let s = probe.wait_status("rejections counted", Duration::from_secs(5), |s| {
        s.rejected_commands >= 10
    });
    assert_eq!(s.mode, DaemonMode::Idle as u32);

    // The CLI reports them as typed errors too.
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.4,0.0,-0.3"]);
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "outside_workspace", "{v}");
    let out = cli(&prefix, &["move", "--joints", "0,0,0,0.5,0,1.5,0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("outside_joint_limits") && err.contains("joint 4"),
        "{err}"
    );
}

#[test]
fn estop_latches_until_reset() {
    let prefix = unique_prefix("estop");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    assert!(cli(&prefix, &["estop"]).status.success());
    let s = probe.wait_status("estop", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::EStop as u32
    });
    assert_ne!(s.safety_flags & safety_flags::ESTOP_LATCHED, 0);
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.4,0.0,0.45"]);
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "estop_latched", "{v}");
    let out = cli(&prefix, &["resume"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("estop_latched"));
    assert!(cli(&prefix, &["reset"]).status.success());
    probe.wait_status("hold after reset", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    // A reset clears the latch; only an explicit resume moves the arm.
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.4,0.0,0.45"]);
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "on_hold", "{v}");
    assert!(cli(&prefix, &["resume"]).status.success());
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.4,0.0,0.45"]);
    assert_eq!(code, Some(0), "{v}");
}

#[test]
fn hold_stops_the_arm_and_resume_finishes_the_motion() {
    let prefix = unique_prefix("hold");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let mover = std::thread::spawn({
        let prefix = prefix.clone();
        move || {
            cli_json(
                &prefix,
                &["move", "--xyz", "0.45,-0.2,0.4", "--speed", "0.05"],
            )
        }
    });
    probe.wait_status("moving", Duration::from_secs(20), |s| {
        s.motion_state == MotionState::Moving as u32 && s.mode == DaemonMode::Tracking as u32
    });
    probe.watch(Duration::from_millis(500));
    assert!(cli(&prefix, &["hold"]).status.success());
    probe.wait_status("hold", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    probe.watch(Duration::from_millis(400));
    // The arm came to rest within the acceleration limit (a controlled
    // stop), then held still.
    let model = RobotModel::builtin("panda").unwrap();
    check_command_steps(
        &probe.commands,
        &model.limits.velocity_rad_s.as_slice()[..7],
        8.0,
        0.004,
    )
    .unwrap();
    let held = *probe.commands.last().expect("commands during hold");
    assert_eq!(held.mode, JointCommandMode::Hold as u32);
    for c in probe.commands.iter().rev().take(50) {
        assert_eq!(c.q_rad, held.q_rad);
    }
    assert!(cli(&prefix, &["resume"]).status.success());
    let (code, v) = mover.join().unwrap();
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["arrived"], true);
}

#[test]
fn an_operator_hold_refuses_moves_until_resume() {
    let prefix = unique_prefix("ophold");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    assert!(cli(&prefix, &["hold"]).status.success());
    probe.wait_status("hold", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.4,0.05,0.45"]);
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "on_hold", "{v}");
    assert!(cli(&prefix, &["resume"]).status.success());
    let (code, v) = cli_json(&prefix, &["move", "--xyz", "0.4,0.05,0.45"]);
    assert_eq!(code, Some(0), "{v}");
    // A speed below 1 mm/s would never arrive: refused up front.
    let (code, v) = cli_json(
        &prefix,
        &["move", "--xyz", "0.4,0.0,0.45", "--speed", "1e-9"],
    );
    assert_ne!(code, Some(0));
    assert_eq!(v["error"], "invalid_speed", "{v}");
}

#[test]
fn the_real_daemon_loop_allocates_nothing_over_ten_thousand_cycles() {
    // A 1 kHz stack with 50 ms staleness: not beside another whole stack
    // of this file on a 2-core host (a stall made its move stale).
    let _one = one_stack();
    let prefix = unique_prefix("alloc");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let _daemon = start_daemon(
        &prefix,
        &["--config", cfg.to_str().unwrap(), "--ik-rate-hz", "1000"],
    );
    let _servo = start_servo(&prefix, &["--publish-hz", "1000"]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    // Keep the arm moving so every stage of the cycle runs.
    let targets = ["0.45,0.1,0.45", "0.35,-0.15,0.5", "0.4,0.0,0.35"];
    let mut k = 0;
    loop {
        let (code, v) = cli_json(&prefix, &["move", "--xyz", targets[k % 3]]);
        assert_eq!(code, Some(0), "{v}");
        k += 1;
        probe.poll();
        if probe.last_status.is_some_and(|s| s.ik_cycles >= 10_000) {
            break;
        }
        assert!(k < 100, "fewer than 10,000 cycles after {k} moves");
    }
    let s = probe.wait_status("status", Duration::from_secs(5), |s| s.ik_cycles >= 10_000);
    assert_eq!(
        s.ik_step_allocations, 0,
        "heap allocations inside IK steps: {s:?}"
    );
    assert_eq!(s.ik_period_ns, 1_000_000);
}

#[test]
fn a_peer_publishing_nan_joint_state_is_flagged_and_never_forwarded() {
    use iceoryx2::prelude::*;
    let prefix = unique_prefix("nanpeer");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let config = shm_schemas::services::bus_config(Some(&prefix)).unwrap();
    let node = shm_schemas::services::node::<ipc::Service>("rogue", &config).unwrap();
    let publisher = shm_schemas::services::joint_state(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let mut probe = Probe::new(&prefix);
    let mut state = shm_schemas::JointState {
        joint_count: 7,
        ..Default::default()
    };
    state.q_rad[..7].copy_from_slice(&PANDA_HOME_RAD);
    for seq in 1..=200u64 {
        state.seq = seq;
        state.stamp_ns = apprentice_daemon::rt::monotonic_ns();
        // Every other sample is poisoned.
        state.q_rad[2] = if seq % 2 == 0 { f64::NAN } else { 0.0 };
        publisher.send_copy(state).unwrap();
        std::thread::sleep(Duration::from_millis(4));
        probe.poll();
    }
    let s = probe.wait_status("status", Duration::from_secs(5), |s| {
        s.mode != DaemonMode::Starting as u32
    });
    assert!(s.q_measured_rad.iter().all(|v| v.is_finite()));
    assert!(s.rejected_commands >= 50, "{s:?}");
    assert!(
        !probe.commands.is_empty(),
        "the daemon published no command"
    );
    for c in &probe.commands {
        assert!(c.q_rad.iter().all(|v| v.is_finite()), "{c:?}");
    }
    let mut seen_flag = false;
    for _ in 0..5 {
        state.seq += 1;
        state.q_rad[2] = f64::NAN;
        publisher.send_copy(state).unwrap();
        let s = probe.wait_status("a fresh status", Duration::from_secs(5), |x| x.seq > s.seq);
        seen_flag |= s.safety_flags & safety_flags::BAD_PEER_SAMPLE != 0;
    }
    assert!(seen_flag, "BAD_PEER_SAMPLE never reported");
}

#[test]
fn cli_reports_a_missing_daemon_clearly() {
    let prefix = unique_prefix("nodaemon");
    for args in [&["status"][..], &["move", "--xyz", "0.4,0,0.4"], &["hold"]] {
        let out = cli(&prefix, args);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("no daemon is running") && err.contains(&prefix),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn demo_reach_runs_end_to_end_and_reports_the_unreachable_target() {
    let prefix = unique_prefix("demo");
    // The demo's own run uses the 3-cycle default; here other tests load
    // the same two CPUs, so give the safety layer the relaxed staleness.
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let (code, v) = cli_json(
        &prefix,
        &["demo", "reach", "--config", cfg.to_str().unwrap()],
    );
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["clean_shutdown"], true);
    let visits = v["visits"].as_array().unwrap();
    assert_eq!(visits.len(), 4);
    let unreachable: Vec<_> = visits.iter().filter(|x| x["arrived"] == false).collect();
    assert_eq!(unreachable.len(), 1);
    assert_eq!(unreachable[0]["error"], "unreachable");
    // Nothing is left running on the demo's bus.
    let out = cli(&prefix, &["status"]);
    assert!(!out.status.success());
}

#[test]
fn kin_fk_prints_the_published_panda_flange_pose() {
    // q = 0: flange at x = 0.088, z = 0.333 + 0.316 + 0.384 - 0.107 = 0.926 m,
    // pointing down (Franka's documented zero pose).
    let out = cli(
        "rt_kin_",
        &[
            "kin",
            "fk",
            "--robot",
            "panda",
            "--q",
            "0,0,0,0,0,0,0",
            "--json",
        ],
    );
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p: Vec<f64> = serde_json::from_value(v["position_m"].clone()).unwrap();
    assert!(
        (p[0] - 0.088).abs() < 1e-9 && p[1].abs() < 1e-9 && (p[2] - 0.926).abs() < 1e-9,
        "{v}"
    );
    let out = cli("rt_kin_", &["kin", "ik", "--xyz", "2,0,0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unreachable"));
    let out = cli("rt_kin_", &["kin", "ik", "--xyz", "0.4,0.1,0.4", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let q: Vec<f64> = serde_json::from_value(v["q_rad"].clone()).unwrap();
    let model = RobotModel::builtin("panda").unwrap();
    let mut qv = JointVector::zeros();
    qv.as_mut_slice()[..7].copy_from_slice(&q);
    assert!(model.within_limits(&qv));
    let pose = model.fk(&qv);
    assert!((pose.translation.vector - nalgebra::Vector3::new(0.4, 0.1, 0.4)).norm() < 1e-4);
}

#[test]
fn peers_joining_and_leaving_put_no_allocation_in_an_ik_step() {
    let prefix = unique_prefix("churn");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    // Each probe subscribes to the joint commands the IK thread publishes;
    // the IK thread's ports see a new and then a departed subscriber.
    for _ in 0..20 {
        let mut peer = Probe::new(&prefix);
        peer.watch(Duration::from_millis(30));
        drop(peer);
        std::thread::sleep(Duration::from_millis(20));
    }
    // A servo restart: a new publisher of joint state, a new command listener.
    drop(_servo);
    std::thread::sleep(Duration::from_millis(200));
    let _servo = start_servo(&prefix, &[]);
    let before = probe.wait_status("status", Duration::from_secs(5), |_| true);
    let s = probe.wait_status("cycles after the churn", Duration::from_secs(20), |s| {
        s.ik_cycles > before.ik_cycles + 500
    });
    assert_eq!(
        s.ik_step_allocations, 0,
        "heap allocations inside IK steps: {s:?}"
    );
}

#[test]
fn replayed_or_stale_commands_are_refused_and_a_late_stop_still_stops() {
    let prefix = unique_prefix("contract");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let joints = |seq: u64, stamp_ns: u64| {
        let mut req = CommandRequest {
            kind: CommandKind::MoveJoints as u32,
            seq,
            stamp_ns,
            joint_count: 7,
            ..CommandRequest::default()
        };
        req.q_target_rad[..7].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
        req
    };
    let now = apprentice_daemon::rt::monotonic_ns;
    let r = probe.request_as_is(joints(5, now()));
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    // The same seq again, and a lower one: replays.
    for seq in [5, 4] {
        let r = probe.request_as_is(joints(seq, now()));
        assert_eq!(r.error, ErrorCode::ReplayedRequest as u32, "{r:?}");
        assert_eq!(r.detail_value, 5.0);
    }
    // Stamped 10 s in the past and 1 h in the future.
    let r = probe.request_as_is(joints(6, now() - 10_000_000_000));
    assert_eq!(r.error, ErrorCode::StaleRequest as u32, "{r:?}");
    assert!(r.detail_value > 9.9, "{r:?}");
    let r = probe.request_as_is(joints(7, now() + 3_600_000_000_000));
    assert_eq!(r.error, ErrorCode::StaleRequest as u32, "{r:?}");
    assert!(r.detail_value < -3599.0, "{r:?}");
    // A stale, replayed hold is still a hold.
    let r = probe.request_as_is(CommandRequest {
        kind: CommandKind::Hold as u32,
        seq: 1,
        stamp_ns: 1,
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    probe.wait_status("hold", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    // A replayed resume is not.
    let r = probe.request_as_is(CommandRequest {
        kind: CommandKind::Resume as u32,
        seq: 5,
        stamp_ns: now(),
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::ReplayedRequest as u32, "{r:?}");
}

#[test]
fn a_client_that_attaches_late_receives_the_limits_the_daemon_enforces() {
    use iceoryx2::prelude::*;
    let prefix = unique_prefix("limits");
    let (_daemon, _servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    // Attach after the daemon published them (history 1).
    let config = shm_schemas::services::bus_config(Some(&prefix)).unwrap();
    let node = shm_schemas::services::node::<ipc::Service>("late-client", &config).unwrap();
    let sub = shm_schemas::services::limits(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let t0 = std::time::Instant::now();
    let limits = loop {
        if let Ok(Some(s)) = sub.receive() {
            break *s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no limits");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert_eq!(limits.seq, 1);
    assert_eq!(limits.joint_count, 7);
    assert_eq!(limits.workspace_min_m, [-0.9, -0.9, 0.02]);
    // The relaxed config's staleness: 50 cycles of 4 ms.
    assert_eq!(limits.joint_state_max_age_ns, 200_000_000);
    assert_eq!(limits.tracker_class_count, 2);
    // A target just outside the published box is refused with the axis.
    let r = probe.request(CommandRequest {
        kind: CommandKind::MoveCartesian as u32,
        target: CartesianTarget {
            base_p_target_m: [0.4, 0.0, limits.workspace_min_m[2] - 1e-3],
            ..CartesianTarget::default()
        },
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::OutsideWorkspace as u32, "{r:?}");
    assert_eq!(r.detail_index, 2);
}

/// How the camera's frames sit on the task grid, from a test subscriber.
struct CameraPhase {
    /// Frames a task cycle took.
    matched: usize,
    /// Of those, frames the cycle took at most 2.5 ms after their send.
    just_in_time: usize,
    /// Mean resultant length of the phases below: 1 when every frame sits
    /// at the same place on the 20 ms grid, near 0 when spread evenly.
    phase_concentration: f64,
    /// Circular mean of (taking cycle's wake - camera's wake) mod the task
    /// period, ms.
    mean_phase_ms: f64,
}

/// Frames seen by a test subscriber and the task cycles that took them.
fn camera_phase(prefix: &str, world_args: &[&str]) -> CameraPhase {
    use iceoryx2::prelude::*;
    use shm_schemas::services;
    let _one = one_stack();
    let (daemon, servo) = relaxed_stack(prefix);
    let mut probe = Probe::new(prefix);
    probe.wait_ready();
    let config = services::bus_config(Some(prefix)).unwrap();
    let node =
        services::node::<ipc::Service>(&format!("rt-camera-phase-{}", std::process::id()), &config)
            .unwrap();
    let frames = services::camera_top(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let cycles = services::trace_task(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let world = start_world(prefix, world_args);
    wait_world_running(prefix);
    // The lock learns the grid from 15 task cycles (0.3 s): skip 1 s.
    std::thread::sleep(Duration::from_secs(1));
    while let Ok(Some(_)) = frames.receive() {}
    while let Ok(Some(_)) = cycles.receive() {}
    // (seq, camera's wake, sent)
    let (mut published, mut taken) = (Vec::new(), Vec::new());
    let t0 = std::time::Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        while let Ok(Some(f)) = frames.receive() {
            let h = f.user_header();
            published.push((h.seq, h.render_start_ns, h.publish_ns));
        }
        while let Ok(Some(c)) = cycles.receive() {
            if c.frame_count > 0 {
                taken.push((c.first_frame_seq, c.last_frame_seq, c.stamp_ns));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = world.terminate(Duration::from_secs(3));
    let _ = servo.terminate(Duration::from_secs(3));
    let _ = daemon.terminate(Duration::from_secs(3));
    const TASK_PERIOD_NS: f64 = 20e6;
    let (mut matched, mut just_in_time) = (0, 0);
    let (mut sum_cos, mut sum_sin) = (0.0, 0.0);
    for (seq, woke_camera, sent) in &published {
        if let Some((_, _, woke)) = taken.iter().find(|(a, b, _)| a <= seq && seq <= b) {
            matched += 1;
            if *woke >= *sent && woke - sent <= 2_500_000 {
                just_in_time += 1;
            }
            // Where the camera woke on the task grid. A render that ends
            // after its cycle's wake lands a period later, at the same
            // phase: the lock, not the render's speed, sets this.
            let offset_ns = *woke as f64 - *woke_camera as f64;
            let angle = std::f64::consts::TAU * offset_ns / TASK_PERIOD_NS;
            sum_cos += angle.cos();
            sum_sin += angle.sin();
        }
    }
    let n = matched.max(1) as f64;
    let phase = CameraPhase {
        matched,
        just_in_time,
        phase_concentration: (sum_cos * sum_cos + sum_sin * sum_sin).sqrt() / n,
        mean_phase_ms: sum_sin.atan2(sum_cos).rem_euclid(std::f64::consts::TAU)
            / std::f64::consts::TAU
            * TASK_PERIOD_NS
            / 1e6,
    };
    println!(
        "{world_args:?}: {} frames, {matched} taken by a task cycle, {just_in_time} of them within 2.5 ms of their send; phase concentration {:.2} at {:.2} ms before the cycle",
        published.len(),
        phase.phase_concentration,
        phase.mean_phase_ms,
    );
    assert!(published.len() >= 30, "{} frames in 2 s", published.len());
    assert!(matched >= 30, "{matched} frames taken in 2 s");
    phase
}

/// `camera.sync = "task_cycle"` (the scene's default): the camera wakes
/// 2 ms before every other task cycle, so its frames sit at one place on
/// the task grid; a free-running 30 Hz camera's frames fall on three
/// places spread evenly over the 20 ms period (33.3 ms mod 20 ms).
///
/// The assertion is on the phase (where the camera wakes), not on the
/// latency: a loaded host delays the camera's render (normal priority)
/// past its 2 ms lead now and then, which moves a frame to the next
/// cycle but not off its phase. The share of frames just in time is
/// printed, and measured in `bench e2e`.
#[test]
fn the_locked_camera_wakes_at_one_place_on_the_task_grid_just_before_a_cycle() {
    let locked = camera_phase(&unique_prefix("cam_lock"), &[]);
    // Idle host: 1.00 at 1.8 ms; a loaded CI host (other tests' FIFO
    // threads delay the task thread's wakes): 0.77 at 5.2 ms. Free-running
    // stays near 0 however loaded.
    assert!(
        locked.phase_concentration >= 0.5,
        "locked: phase concentration {:.2}",
        locked.phase_concentration
    );
    // The lead is 2 ms; the camera's late wakes make it less, the task
    // thread's late wakes more: in the half period before the cycle.
    assert!(
        locked.mean_phase_ms > 0.0 && locked.mean_phase_ms <= 10.0,
        "locked: the camera wakes {:.2} ms before the cycle, not in the half period before it",
        locked.mean_phase_ms
    );
    let free = camera_phase(
        &unique_prefix("cam_free"),
        &["--camera-sync", "free", "--camera-hz", "30"],
    );
    assert!(
        free.phase_concentration < 0.3,
        "free-running: phase concentration {:.2} (the lock is not what places the frames)",
        free.phase_concentration
    );
    // For the log; `bench e2e` measures what the lock saves.
    println!(
        "just in time: locked {} of {}, free {} of {}",
        locked.just_in_time, locked.matched, free.just_in_time, free.matched
    );
}

/// `apprentice bus list|echo|hz` on a live bus, then on a replay of a
/// recording of it onto another prefix (no daemon there).
#[test]
fn bus_list_echo_and_hz_see_a_live_bus_and_a_replayed_one() {
    let _one = one_stack();
    let prefix = unique_prefix("bus_cli");
    let (daemon, servo) = relaxed_stack(&prefix);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();

    let (code, v) = cli_json(&prefix, &["bus", "list", "--window-s", "2"]);
    assert_eq!(code, Some(0), "{v}");
    let services = v["services"].as_array().unwrap();
    let find = |name: &str| {
        services
            .iter()
            .find(|s| s["service"] == name)
            .unwrap_or_else(|| panic!("{name} not listed: {v}"))
    };
    let js = find("apprentice/joint_state");
    assert_eq!(js["pattern"], "publish-subscribe");
    assert_eq!(js["type"], "apprentice::JointState/1");
    assert_eq!(js["publishers"], 1, "{js}");
    // The servo publishes at 250 Hz: a rate, not a speed bound.
    let rate = js["rate_hz"].as_f64().unwrap();
    assert!((100.0..=400.0).contains(&rate), "joint_state at {rate} Hz");
    assert_eq!(find("apprentice/command")["pattern"], "request-response");
    assert_eq!(find("apprentice/joint_command/event")["pattern"], "event");

    let out = cli(
        &prefix,
        &["bus", "echo", "joint_state", "--json", "--count", "3"],
    );
    assert!(out.status.success(), "{out:?}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for l in &lines {
        assert_eq!(l["service"], "apprentice/joint_state");
        assert_eq!(l["sample"]["joint_count"], 7);
        assert_eq!(l["sample"]["q_rad"].as_array().unwrap().len(), 8);
    }
    let seqs: Vec<u64> = lines
        .iter()
        .map(|l| l["sample"]["seq"].as_u64().unwrap())
        .collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");

    let (code, hz) = cli_json(&prefix, &["bus", "hz", "joint_state", "--duration-s", "2"]);
    assert_eq!(code, Some(0), "{hz}");
    let rate = hz["rate_hz"].as_f64().unwrap();
    assert!((100.0..=400.0).contains(&rate), "{hz}");
    let period = hz["period_mean_ms"].as_f64().unwrap();
    assert!((2.5..=10.0).contains(&period), "{hz}");

    // A bad name says what is known.
    let out = cli(&prefix, &["bus", "echo", "nope"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("joint_state"),
        "{out:?}"
    );

    // Record 2 s of joint states and statuses, then replay them onto an
    // empty prefix, one service at a time (a replay waits for a reader on
    // each service it replays).
    let file = std::env::temp_dir().join(format!("{prefix}bus.mcap"));
    let out = cli(
        &prefix,
        &[
            "record",
            "-o",
            file.to_str().unwrap(),
            "--force",
            "--services",
            "joint_state",
            "status",
            "--duration",
            "2",
        ],
    );
    assert!(out.status.success(), "{out:?}");
    let _ = servo.terminate(Duration::from_secs(3));
    let _ = daemon.terminate(Duration::from_secs(3));
    let replay = |replayed: &str, service: &str| {
        std::process::Command::new(binary("apprentice"))
            .args(["--bus-prefix", replayed, "replay", file.to_str().unwrap()])
            .args(["--services", service, "--wait-for-readers", "10"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let replayed = unique_prefix("bus_replay");
    let mut r = replay(&replayed, "joint_state");
    let out = cli(
        &replayed,
        &[
            "bus",
            "echo",
            "joint_state",
            "--json",
            "--count",
            "5",
            "--wait-s",
            "10",
        ],
    );
    let _ = r.wait();
    assert!(out.status.success(), "{out:?}");
    let n = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains("\"joint_count\":7"))
        .count();
    assert_eq!(n, 5, "{out:?}");

    // `status` and `monitor` see a replayed status, and say it is one.
    for (i, what) in ["status", "monitor"].into_iter().enumerate() {
        let replayed = unique_prefix(&format!("status_replay{i}"));
        let mut r = replay(&replayed, "status");
        // The replay starts once this reader is there; the command waits
        // for two statuses.
        let args: &[&str] = if what == "status" {
            &["status"]
        } else {
            &["monitor", "--once"]
        };
        let mut got = None;
        for _ in 0..20 {
            let (code, v) = cli_json(&replayed, args);
            if code == Some(0) {
                got = Some(v);
                break;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        let _ = r.wait();
        let v = got.unwrap_or_else(|| panic!("{what} saw no replayed status"));
        assert_eq!(v["replayed"], true, "{what}: {v}");
    }
    let _ = std::fs::remove_file(&file);
}

/// A killed peer leaves its iceoryx2 files behind; `remove_bus_files`
/// (run when each test process exits) removes every file of its prefix,
/// in /dev/shm and under /tmp/iceoryx2, and none of another prefix's.
#[test]
fn a_killed_peers_bus_files_are_removed_for_its_prefix_and_no_other() {
    let prefix = unique_prefix("files");
    let other = unique_prefix("filesother");
    let servo = start_servo(&prefix, &[]);
    let other_servo = start_servo(&other, &[]);
    let with = |p: &str| {
        let p = p.to_string();
        move |name: &str| name.starts_with(&p)
    };
    let all_of = |p: &str| {
        let mut v = files_in(std::path::Path::new(SHM_DIR), &with(p));
        v.extend(files_in(
            std::path::Path::new(ICEORYX2_SERVICES_DIR),
            &with(p),
        ));
        v
    };
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while all_of(&prefix).is_empty() || all_of(&other).is_empty() {
        assert!(
            std::time::Instant::now() < deadline,
            "the servos made no bus files"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    servo.kill9();
    let left = all_of(&prefix);
    assert!(!left.is_empty(), "a SIGKILLed servo left nothing behind");
    // The other servo may still be creating files: none of those there
    // now may go.
    let other_before = all_of(&other);

    let removed = remove_bus_files(std::slice::from_ref(&prefix));
    assert!(removed >= left.len(), "removed {removed} of {}", left.len());
    assert_eq!(all_of(&prefix), Vec::<std::path::PathBuf>::new());
    let nodes = std::fs::read_dir(ICEORYX2_NODES_DIR).unwrap();
    for node in nodes.flatten() {
        assert!(files_in(&node.path(), &with(&prefix)).is_empty());
    }
    for f in &other_before {
        assert!(f.exists(), "another prefix's file went: {}", f.display());
    }
    drop(other_servo);
}
