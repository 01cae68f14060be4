//! Fault injection against the real processes, each fault on its own bus
//! prefix: what the daemon does when a peer dies, freezes or never comes.
//! Every fault must end in a controlled stop within the limits, and only an
//! explicit `resume` moves the arm again (docs/SAFETY.md).
//!
//! Times are printed, not asserted (this VM stalls for tens of ms); the
//! assertions are the contract: the typed reason, the mode, the command
//! stream's limits, and no motion without a resume.

use std::time::{Duration, Instant};

use apprentice_daemon::robot::RobotModel;
use apprentice_rt_tests::*;
use shm_schemas::{
    CartesianTarget, CommandKind, CommandRequest, DaemonMode, DaemonStatus, ErrorCode,
    JointCommandMode, MotionState, joint_state_flags,
};

/// As the other rt tests: a 50-cycle joint-state staleness, so host stalls
/// do not trip it (the perception bound under test is the shipped one).
const RELAXED_STALE_CYCLES: u32 = 50;

/// A slow Cartesian move that takes several seconds: a fault lands mid-motion.
fn slow_move(probe: &mut Probe, xyz: [f64; 3]) -> u64 {
    let r = probe.request(slow_move_request(xyz));
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    r.motion_id
}

/// Waits until motion `id` has ended and asserts it arrived.
fn assert_arrives(probe: &mut Probe, id: u64) {
    let s = probe.wait_status("arrival", Duration::from_secs(30), |s| {
        s.motion_id == id && s.motion_state != MotionState::Moving as u32
    });
    assert_eq!(s.motion_state, MotionState::Arrived as u32, "{s:?}");
}

/// Daemon (relaxed staleness, `servo_args` for the servo) and sim-servo on
/// `prefix`, and a probe that has seen the daemon ready. The daemon's
/// config file is returned for a restart.
fn stack(prefix: &str, servo_args: &[&str]) -> (Proc, Proc, Probe, std::path::PathBuf) {
    let cfg = config_file(prefix, RELAXED_STALE_CYCLES);
    let daemon = start_daemon(prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(prefix, servo_args);
    let mut probe = Probe::new(prefix);
    probe.wait_ready();
    (daemon, servo, probe, cfg)
}

fn wait_moving(probe: &mut Probe, id: u64) {
    probe.wait_status("motion under way", Duration::from_secs(20), |s| {
        s.motion_id == id
            && s.motion_state == MotionState::Moving as u32
            && s.mode == DaemonMode::Tracking as u32
    });
}

fn request_kind(probe: &mut Probe, kind: CommandKind) -> ErrorCode {
    let r = probe.request(CommandRequest {
        kind: kind as u32,
        ..CommandRequest::default()
    });
    ErrorCode::from_u32(r.error).unwrap_or(ErrorCode::Internal)
}

fn velocity_limits() -> Vec<f64> {
    RobotModel::builtin("panda")
        .unwrap()
        .limits
        .velocity_rad_s
        .as_slice()[..7]
        .to_vec()
}

fn run_task(probe: &mut Probe) -> u64 {
    for _ in 0..3 {
        let r = probe.request(CommandRequest {
            kind: CommandKind::RunTask as u32,
            ..CommandRequest::default()
        });
        if r.error == ErrorCode::Ok as u32 {
            return r.motion_id;
        }
        // A host stall beyond the relaxed staleness (this VM has stalled
        // for a second under a parallel test run) puts the daemon in a
        // fault hold before the task: NotReady. It recovers into a hold by
        // itself; resume and try again. Any other refusal is a failure.
        probe.poll();
        let stalled = probe.last_status.is_some_and(|s| s.stale_events > 0);
        assert!(
            r.error == ErrorCode::NotReady as u32 && stalled,
            "{r:?} {:?}",
            probe.last_status
        );
        eprintln!("RunTask refused after a host stall (joint state stale); resuming");
        probe.wait_status("recovery", Duration::from_secs(10), |s| {
            s.mode == DaemonMode::Hold as u32
        });
        assert_eq!(request_kind(probe, CommandKind::Resume), ErrorCode::Ok);
    }
    panic!("RunTask refused three times after host stalls");
}

/// The panda's velocity limits and the shipped 8 rad/s^2 at 250 Hz held
/// by every step of `commands`.
fn assert_commands_within_limits(commands: &[shm_schemas::JointCommand]) {
    let limits = RobotModel::builtin("panda").unwrap().limits;
    let velocity = &limits.velocity_rad_s.as_slice()[..7];
    check_command_steps(commands, velocity, 8.0, 0.004).unwrap();
}

/// After a stop: the command stream kept the limits, ends at rest, and
/// nothing moves for `watch` while nobody resumes.
fn assert_stopped_and_still(probe: &mut Probe, watch: Duration) {
    assert_commands_within_limits(&probe.commands);
    probe.commands.clear();
    probe.watch(watch);
    let first = *probe.commands.first().expect("commands while holding");
    for c in &probe.commands {
        assert_eq!(c.mode, JointCommandMode::Hold as u32);
        assert_eq!(c.q_rad, first.q_rad, "the arm moved without a resume");
    }
}

/// Task `id` fails `PerceptionStale`, the daemon holds, and nothing moves
/// for 300 ms.
fn assert_perception_stop(probe: &mut Probe, id: u64) {
    let s = probe.wait_status("protective stop", Duration::from_secs(10), |s| {
        s.motion_id == id && s.motion_state == MotionState::Failed as u32
    });
    assert_eq!(s.motion_error, ErrorCode::PerceptionStale as u32, "{s:?}");
    probe.wait_status("hold", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    assert_stopped_and_still(probe, Duration::from_millis(300));
}

/// Daemon (relaxed staleness), servo and a world with one obstacle
/// crossing at 0.2 m/s on a fresh prefix, and a task under way for 0.3 s
/// (the tracker saw the scene before it started): the daemon and servo,
/// the world, the probe and the task's motion id.
fn task_under_way(name: &str) -> ([Proc; 2], Proc, Probe, u64, String) {
    let prefix = unique_prefix(name);
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = start_servo(&prefix, &[]);
    let world = start_world(&prefix, &["--obstacle", "line", "--speed", "0.2"]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    wait_world_running(&prefix);
    probe.watch(Duration::from_millis(200));
    let id = start_task(&mut probe);
    probe.watch(Duration::from_millis(300));
    ([daemon, servo], world, probe, id, prefix)
}

/// Starts a task and waits until it moves: its motion id.
fn start_task(probe: &mut Probe) -> u64 {
    for _ in 0..3 {
        let id = run_task(probe);
        let s = probe.wait_status("task under way", Duration::from_secs(20), |s| {
            s.motion_id == id
                && (s.motion_state == MotionState::Failed as u32
                    || (s.motion_state == MotionState::Moving as u32
                        && s.mode == DaemonMode::Tracking as u32))
        });
        if s.motion_state == MotionState::Moving as u32 {
            return id;
        }
        // A host stall that delayed the world or the task loop beyond the
        // shipped perception bound (0.12 s) before any fault was injected:
        // a correct protective stop, but not this test's. Resume, retry.
        assert_eq!(s.motion_error, ErrorCode::PerceptionStale as u32, "{s:?}");
        eprintln!(
            "task {id} stopped for stale perception before the fault (host stall: IK lateness max {} us); resuming",
            s.ik_lateness.max_ns / 1000
        );
        probe.wait_status("hold", Duration::from_secs(5), |s| {
            s.mode == DaemonMode::Hold as u32
        });
        assert_eq!(request_kind(probe, CommandKind::Resume), ErrorCode::Ok);
        probe.wait_status("idle after resume", Duration::from_secs(5), |s| {
            s.mode == DaemonMode::Idle as u32
        });
    }
    panic!("the task stopped for stale perception three times before any fault");
}

#[test]
fn a_frozen_world_stops_the_task_with_a_typed_reason_and_only_resume_moves_again() {
    let (_stack, world, mut probe, id, _) = task_under_way("frozen_world");
    world.signal(libc::SIGSTOP);
    let frozen_at = Instant::now();
    let s = probe.wait_status("protective stop", Duration::from_secs(10), |s| {
        s.motion_id == id && s.motion_state == MotionState::Failed as u32
    });
    println!(
        "frozen world: task failed {} ms after SIGSTOP (bound: perception_max_age_s 0.12 s + a task period + the status period)",
        frozen_at.elapsed().as_millis()
    );
    assert_eq!(s.motion_error, ErrorCode::PerceptionStale as u32, "{s:?}");
    probe.wait_status("hold", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    assert_stopped_and_still(&mut probe, Duration::from_millis(500));

    // Frames come back: the daemon stays in hold (a sensor fault is not
    // cleared by the sensor), and a move is refused until resume.
    world.signal(libc::SIGCONT);
    probe.watch(Duration::from_millis(500));
    assert_eq!(
        probe.last_status.map(|s| s.mode),
        Some(DaemonMode::Hold as u32)
    );
    let r = probe.request(CommandRequest {
        kind: CommandKind::RunTask as u32,
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::OnHold as u32, "{r:?}");
    let r = probe.request(CommandRequest {
        kind: CommandKind::Resume as u32,
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    probe.wait_status("idle after resume", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Idle as u32
    });
    // Resumed, but no motion was asked for: still nothing moves.
    probe.commands.clear();
    probe.watch(Duration::from_millis(300));
    let first = *probe.commands.first().expect("commands after resume");
    assert!(probe.commands.iter().all(|c| c.q_rad == first.q_rad));
}

/// The world frozen with SIGSTOP for `freeze` during a task, then let go.
/// Returns the daemon's status once the freeze is over plus 0.5 s, and
/// whether the task failed in a protective stop (checked to be typed,
/// held and within the limits).
fn freeze_world_during_task(name: &str, freeze: Duration) -> (DaemonStatus, bool) {
    let (_stack, world, mut probe, id, _) = task_under_way(name);
    world.signal(libc::SIGSTOP);
    probe.watch(freeze);
    world.signal(libc::SIGCONT);
    probe.watch(Duration::from_millis(500));
    let s = probe.last_status.expect("status");
    let stopped = s.motion_id == id && s.motion_state == MotionState::Failed as u32;
    if stopped {
        assert_eq!(s.motion_error, ErrorCode::PerceptionStale as u32, "{s:?}");
        probe.wait_status("hold", Duration::from_secs(5), |s| {
            s.mode == DaemonMode::Hold as u32
        });
        assert_stopped_and_still(&mut probe, Duration::from_millis(300));
    } else {
        // Going on: the task never saw frames older than the bound.
        assert_eq!(
            s.safety_flags & shm_schemas::safety_flags::PERCEPTION_STALE,
            0
        );
        assert_eq!(s.mode, DaemonMode::Tracking as u32, "{s:?}");
    }
    (s, stopped)
}

#[test]
fn a_world_killed_during_a_task_stops_it_and_its_replacement_moves_nothing_before_resume() {
    let (_stack, world, mut probe, id, prefix) = task_under_way("world_kill");
    world.kill9();
    assert_perception_stop(&mut probe, id);
    // A new world on the same prefix: frames flow again, the arm stays put.
    let _world = start_world(&prefix, &["--obstacle", "line", "--speed", "0.2"]);
    wait_world_running(&prefix);
    assert_stopped_and_still(&mut probe, Duration::from_millis(500));
    assert_eq!(
        probe.last_status.map(|s| s.mode),
        Some(DaemonMode::Hold as u32)
    );
    // Resume, and a new task runs on the new world's frames.
    assert_eq!(request_kind(&mut probe, CommandKind::Resume), ErrorCode::Ok);
    probe.wait_status("idle after resume", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Idle as u32
    });
    let next = start_task(&mut probe);
    assert!(next > id);
    probe.watch(Duration::from_millis(300));
    assert_commands_within_limits(&probe.commands);
}

#[test]
fn a_world_frozen_for_1_or_3_s_stops_the_task_and_one_frozen_for_100_ms_may_go_on() {
    // 1 and 3 s are far beyond perception_max_age_s (0.12 s): always a stop.
    for (name, freeze_s) in [("freeze_1s", 1), ("freeze_3s", 3)] {
        let (_, stopped) = freeze_world_during_task(name, Duration::from_secs(freeze_s));
        assert!(stopped, "a {freeze_s} s camera freeze must stop the task");
    }
    // 100 ms plus the age of the last frame (up to a 30 Hz period) is on
    // either side of the bound: a stop (typed, held) or the task going on
    // with fresh frames; both are checked, which happened is printed.
    let (s, stopped) = freeze_world_during_task("freeze_100ms", Duration::from_millis(100));
    println!(
        "world frozen 100 ms: {}; frames late {}, missed {}",
        if stopped {
            "protective stop"
        } else {
            "task went on"
        },
        s.perception_frames_late,
        s.perception_frames_missed
    );
}

#[test]
fn a_task_with_no_world_is_refused_blind_by_the_daemon_itself() {
    let prefix = unique_prefix("no_world");
    let (_daemon, _servo, mut probe, _) = stack(&prefix, &[]);
    let id = run_task(&mut probe);
    assert_perception_stop(&mut probe, id);
}

#[test]
fn a_frozen_joint_state_stops_from_the_last_command_within_the_limits() {
    let prefix = unique_prefix("freeze");
    // Relaxed staleness as elsewhere: with the shipped 3 cycles a host
    // stall under a parallel test run trips the watchdog before the
    // freeze, and the servo's return after that gap is adopted (the one
    // designed step), which is not what this test is about.
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    // The servo keeps following commands but stops publishing its state.
    let _servo = start_servo(&prefix, &["--fault-freeze-after-s", "4"]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let id = slow_move(&mut probe, [0.45, -0.25, 0.35]);
    let s = probe.wait_status("fault hold", Duration::from_secs(20), |s| {
        s.mode == DaemonMode::FaultHold as u32
    });
    assert!(s.stale_events >= 1);
    probe.wait_status("the motion's end", Duration::from_secs(5), |s| {
        s.motion_id == id && s.motion_state == MotionState::Failed as u32
    });
    let s = probe.last_status.unwrap();
    assert_eq!(s.motion_error, ErrorCode::JointStateStale as u32, "{s:?}");
    probe.watch(Duration::from_millis(300));
    // The whole stream, the stop included: no reversal towards the frozen
    // measurement (that would break the acceleration bound), then at rest.
    check_command_steps(&probe.commands, &velocity_limits(), 8.0, 0.004).unwrap();
    let last = *probe.commands.last().unwrap();
    assert_eq!(last.mode, JointCommandMode::Hold as u32);
    assert!(
        probe
            .commands
            .iter()
            .rev()
            .take(25)
            .all(|c| c.q_rad == last.q_rad)
    );
    // Without fresh state there is no way out, not even by resume.
    assert_eq!(
        request_kind(&mut probe, CommandKind::Resume),
        ErrorCode::NotReady
    );
}

/// The newest command holds the newest measured position (a servo's
/// return adopted): that command.
fn assert_held_at_measurement(probe: &mut Probe) -> shm_schemas::JointCommand {
    let state = probe.last_state.expect("joint state after the return");
    let held = *probe.commands.last().expect("commands after the return");
    for i in 0..7 {
        assert!(
            (held.q_rad[i] - state.q_rad[i]).abs() < 0.01,
            "joint {i}: held {} measured {}",
            held.q_rad[i],
            state.q_rad[i]
        );
    }
    held
}

/// In hold: a move is refused `OnHold`; after `resume` one arrives.
fn assert_moves_only_after_resume(probe: &mut Probe) {
    let r = probe.request(CommandRequest {
        kind: CommandKind::MoveCartesian as u32,
        target: CartesianTarget {
            base_p_target_m: [0.45, 0.0, 0.4],
            ..CartesianTarget::default()
        },
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::OnHold as u32, "{r:?}");
    assert_eq!(request_kind(probe, CommandKind::Resume), ErrorCode::Ok);
    let id = slow_move(probe, [0.45, 0.0, 0.4]);
    assert_arrives(probe, id);
}

#[test]
fn a_stopped_servo_is_a_fault_hold_its_return_is_adopted_and_held_until_resume() {
    let prefix = unique_prefix("servo_stop");
    let (_daemon, servo, mut probe, _) = stack(&prefix, &[]);
    let id = slow_move(&mut probe, [0.45, 0.25, 0.35]);
    wait_moving(&mut probe, id);
    probe.watch(Duration::from_millis(300));
    servo.signal(libc::SIGSTOP);
    probe.wait_status("fault hold", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::FaultHold as u32
    });
    probe.watch(Duration::from_millis(300));
    check_command_steps(&probe.commands, &velocity_limits(), 8.0, 0.004).unwrap();
    let stopped = *probe.commands.last().unwrap();
    assert_eq!(stopped.mode, JointCommandMode::Hold as u32);
    probe.commands.clear();
    servo.signal(libc::SIGCONT);
    probe.wait_status("recovery into hold", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    probe.watch(Duration::from_millis(200));
    // The servo came back where it was: the command is its measurement.
    let held = assert_held_at_measurement(&mut probe);
    assert!(
        probe
            .commands
            .iter()
            .rev()
            .take(25)
            .all(|c| c.q_rad == held.q_rad)
    );
    // Recovered, but only an explicit resume moves the arm again.
    assert_moves_only_after_resume(&mut probe);
}

#[test]
fn a_killed_servo_is_a_fault_hold_and_its_replacement_is_held_until_resume() {
    let prefix = unique_prefix("servo_kill");
    let (_daemon, servo, mut probe, _) = stack(&prefix, &[]);
    let id = slow_move(&mut probe, [0.45, 0.25, 0.35]);
    wait_moving(&mut probe, id);
    probe.watch(Duration::from_millis(300));
    servo.kill9();
    probe.wait_status("fault hold", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::FaultHold as u32
    });
    probe.watch(Duration::from_millis(300));
    check_command_steps(&probe.commands, &velocity_limits(), 8.0, 0.004).unwrap();
    assert_eq!(
        probe.commands.last().unwrap().mode,
        JointCommandMode::Hold as u32
    );
    // A new servo (it starts at its own initial pose, as a restarted drive
    // reports wherever the arm is): adopted as the measurement, held. The
    // command steps once to the measurement (a re-synchronisation, not a
    // motion: the drive is already there); the limits hold from then on.
    let _servo = start_servo(&prefix, &[]);
    probe.wait_status("recovery into hold", Duration::from_secs(10), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    probe.commands.clear();
    probe.watch(Duration::from_millis(200));
    assert_held_at_measurement(&mut probe);
    assert_stopped_and_still(&mut probe, Duration::from_millis(300));
    assert_moves_only_after_resume(&mut probe);
}

/// `apprentice-learner learn transfer --publish` on `prefix` from `store`.
fn start_learner(prefix: &str, store: &std::path::Path, model: &std::path::Path) -> Proc {
    let args: Vec<String> = [
        "learn",
        "--store",
        store.to_str().unwrap(),
        "--task",
        "transfer",
        "--goal",
        "0.40,-0.20,0.15",
        "--model-out",
        model.to_str().unwrap(),
        "--publish",
        "--prefix",
        prefix,
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    Proc::start("apprentice-learner", &args)
}

#[test]
fn a_learner_killed_or_stopped_while_it_learns_leaves_the_daemon_serving_and_the_prefix_open() {
    let prefix = unique_prefix("learner");
    let (_daemon, _servo, mut probe, _) = stack(&prefix, &[]);
    let store = copy_transfer_samples(&prefix);
    let model = store.join("model.toml");
    // Killed while it learns, with its hand-off ports open (it connects
    // first, so that a missing daemon is reported at once).
    let learner = start_learner(&prefix, &store, &model);
    probe.watch(Duration::from_secs(2));
    learner.kill9();
    let id = slow_move(&mut probe, [0.45, 0.1, 0.4]);
    assert_arrives(&mut probe, id);
    let s = probe.last_status.unwrap();
    assert_eq!((s.model_id, s.models_adopted), (0, 0), "{s:?}");
    assert_commands_within_limits(&probe.commands);
    // Stopped for 1 s while it learns, then continued: the daemon served on
    // (its status kept coming), and the learner's model is adopted.
    let mut learner = start_learner(&prefix, &store, &model);
    probe.watch(Duration::from_secs(1));
    learner.signal(libc::SIGSTOP);
    let before = probe.last_status.unwrap().seq;
    probe.watch(Duration::from_secs(1));
    assert!(
        probe.last_status.unwrap().seq > before,
        "no status while the learner was stopped"
    );
    learner.signal(libc::SIGCONT);
    let exit = learner
        .wait_exit(Duration::from_secs(180))
        .expect("the learner finishes");
    assert!(exit.success(), "{exit:?}");
    let s = probe.wait_status("model 1 in use", Duration::from_secs(5), |s| {
        s.model_id == 1
    });
    assert_eq!(s.models_adopted, 1, "{s:?}");
    let _ = std::fs::remove_dir_all(&store);
}

/// `apprentice move` (it sends the request, then waits for arrival on the
/// status) with its motion under way: the client and the motion id.
fn client_move_under_way(prefix: &str, probe: &mut Probe) -> (Proc, u64) {
    let client = Proc::start(
        "apprentice",
        &[
            "--bus-prefix".into(),
            prefix.to_string(),
            "move".into(),
            "--xyz".into(),
            "0.45,0.2,0.4".into(),
            "--speed".into(),
            "0.08".into(),
        ],
    );
    let s = probe.wait_status(
        "the client's motion under way",
        Duration::from_secs(20),
        |s| s.motion_id > 0 && s.motion_state == MotionState::Moving as u32,
    );
    (client, s.motion_id)
}

#[test]
fn a_client_stopped_while_it_waits_holds_nothing_up_and_finishes_when_continued() {
    let prefix = unique_prefix("client_stop");
    let (_daemon, _servo, mut probe, _) = stack(&prefix, &[]);
    let (mut client, id) = client_move_under_way(&prefix, &mut probe);
    client.signal(libc::SIGSTOP);
    // The motion does not wait for its client: it keeps the limits and
    // arrives, and the daemon serves on.
    assert_arrives(&mut probe, id);
    assert_commands_within_limits(&probe.commands);
    let (code, v) = cli_json(&prefix, &["status"]);
    assert_eq!(code, Some(0), "{v}");
    client.signal(libc::SIGCONT);
    let exit = client
        .wait_exit(Duration::from_secs(10))
        .expect("the continued client sees its arrival and exits");
    assert!(exit.success(), "{exit:?}");
}

#[test]
fn a_client_killed_while_it_waits_leaves_its_motion_bounded_and_the_daemon_serving() {
    let prefix = unique_prefix("client_kill");
    let (_daemon, _servo, mut probe, _) = stack(&prefix, &[]);
    // Killed while it waits, with its request-response port open.
    let (client, id) = client_move_under_way(&prefix, &mut probe);
    probe.watch(Duration::from_millis(300));
    client.kill9();
    // The daemon does not depend on the client: the motion keeps the limits
    // and arrives, and the daemon takes the next client's requests.
    assert_arrives(&mut probe, id);
    assert_commands_within_limits(&probe.commands);
    let next = slow_move(&mut probe, [0.45, 0.0, 0.4]);
    assert!(next > id);
    assert_arrives(&mut probe, next);
    // And the dead client's prefix serves a new CLI.
    let (code, v) = cli_json(&prefix, &["status"]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["mode"], "tracking", "{v}");
    assert_eq!(v["motion_state"], "arrived", "{v}");
}

#[test]
fn a_daemon_killed_under_a_running_servo_is_replaced_cleanly_on_the_same_prefix() {
    let prefix = unique_prefix("daemon_kill");
    let (daemon, _servo, mut probe, cfg) = stack(&prefix, &[]);
    let id = slow_move(&mut probe, [0.45, -0.2, 0.4]);
    wait_moving(&mut probe, id);
    probe.watch(Duration::from_millis(300));
    daemon.kill9();
    // The servo's own watchdog brakes and holds.
    let t0 = Instant::now();
    loop {
        probe.poll();
        if probe
            .last_state
            .is_some_and(|s| s.status_flags & joint_state_flags::WATCHDOG_HOLD != 0)
        {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "no watchdog hold");
        std::thread::sleep(Duration::from_millis(2));
    }
    probe.watch(Duration::from_millis(300));
    let resting = probe.last_state.unwrap();
    probe.commands.clear();
    // A new daemon on the same prefix: its first command is the
    // measurement, and it takes moves again.
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    probe.wait_status("the new daemon ready", Duration::from_secs(20), |s| {
        s.mode == DaemonMode::Idle as u32 && s.motion_id == 0
    });
    let first = *probe.commands.first().expect("commands of the new daemon");
    assert_eq!(first.seq, 1, "{first:?}");
    for i in 0..7 {
        assert!(
            (first.q_rad[i] - resting.q_rad[i]).abs() < 1e-3,
            "joint {i}"
        );
    }
    let id = slow_move(&mut probe, [0.45, 0.0, 0.4]);
    assert_arrives(&mut probe, id);
}

#[test]
fn the_daemon_survives_a_stopped_and_a_killed_recorder_and_the_prefix_records_again() {
    let prefix = unique_prefix("recorder_kill");
    let (_daemon, _servo, mut probe, _) = stack(&prefix, &[]);
    let out = std::env::temp_dir().join(format!("{prefix}a.mcap"));
    let recorder = Proc::start(
        "apprentice-recorder",
        &[
            "--bus-prefix".into(),
            prefix.clone(),
            "-o".into(),
            out.to_string_lossy().into_owned(),
        ],
    );
    probe.watch(Duration::from_millis(500));
    recorder.signal(libc::SIGSTOP);
    let id = slow_move(&mut probe, [0.45, 0.1, 0.42]);
    probe.watch(Duration::from_millis(500));
    recorder.kill9();
    assert_arrives(&mut probe, id);
    // Another recorder on the same prefix records what the bus carries.
    let again = std::env::temp_dir().join(format!("{prefix}b.mcap"));
    let out = cli(
        &prefix,
        &[
            "record",
            "-o",
            again.to_str().unwrap(),
            "--duration",
            "1",
            "--json",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let written = |service: &str| {
        v["services"]
            .as_array()
            .and_then(|a| a.iter().find(|s| s["service"] == service))
            .and_then(|s| s["written"].as_u64())
            .unwrap_or(0)
    };
    assert!(written("apprentice/joint_state") > 100, "{v}");
    assert!(written("apprentice/status") > 0, "{v}");
    let _ = std::fs::remove_file(std::env::temp_dir().join(format!("{prefix}a.mcap")));
    let _ = std::fs::remove_file(again);
    assert!(
        probe
            .last_status
            .is_some_and(|s| s.mode == DaemonMode::Tracking as u32),
        "{:?}",
        probe.last_status
    );
}

#[test]
fn a_recorder_stalled_for_150_ms_loses_no_joint_rate_sample() {
    let prefix = unique_prefix("recorder_stall");
    let (_daemon, _servo, _probe, _) = stack(&prefix, &[]);
    let out = std::env::temp_dir().join(format!("{prefix}stall.mcap"));
    // Subscribers before the recorder: it reads all three services once
    // each has one more.
    use iceoryx2::service::port_factory::PortFactory;
    let config = shm_schemas::services::bus_config(Some(&prefix)).unwrap();
    let node = shm_schemas::services::node::<iceoryx2::prelude::ipc::Service>("rt-count", &config)
        .unwrap();
    let subscribers = || {
        [
            shm_schemas::services::joint_state(&node)
                .unwrap()
                .dynamic_config()
                .number_of_subscribers(),
            shm_schemas::services::joint_command(&node)
                .unwrap()
                .dynamic_config()
                .number_of_subscribers(),
            shm_schemas::services::trace_ik(&node)
                .unwrap()
                .dynamic_config()
                .number_of_subscribers(),
        ]
    };
    let before = subscribers();
    let recorder = std::process::Command::new(binary("apprentice-recorder"))
        .args(["--bus-prefix", &prefix, "-o"])
        .arg(&out)
        .args([
            "--duration",
            "2",
            "--json",
            "--services",
            "joint_*",
            "trace/ik",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap();
    let recorder_start = Instant::now();
    while subscribers()
        .iter()
        .zip(&before)
        .any(|(now, was)| now <= was)
    {
        assert!(
            recorder_start.elapsed() < Duration::from_secs(20),
            "the recorder does not subscribe"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // A host stall of the recorder, as the VM gives one now and then: the
    // joint-rate topics' subscriber buffer (64 samples, 256 ms) spans it.
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(recorder.id() as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(150));
    unsafe { libc::kill(recorder.id() as i32, libc::SIGCONT) };
    let output = recorder.wait_with_output().unwrap();
    let _ = std::fs::remove_file(&out);
    assert!(output.status.success());
    let v: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let services = v["services"].as_array().unwrap();
    for name in [
        "apprentice/joint_state",
        "apprentice/joint_command",
        "apprentice/trace/ik",
    ] {
        let s = services
            .iter()
            .find(|s| s["service"] == name)
            .unwrap_or_else(|| panic!("{name} not recorded: {v}"));
        println!("{name}: {s}");
        assert!(s["written"].as_u64().unwrap() > 300, "{s}");
        assert_eq!(s["bus_gaps"], 0, "{name} lost samples in the stall: {s}");
    }
}
