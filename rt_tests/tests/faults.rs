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
    CommandKind, CommandRequest, DaemonMode, ErrorCode, JointCommandMode, MotionState,
};

/// As the other rt tests: a 50-cycle joint-state staleness, so host stalls
/// do not trip it (the perception bound under test is the shipped one).
const RELAXED_STALE_CYCLES: u32 = 50;

fn run_task(probe: &mut Probe) -> u64 {
    let r = probe.request(CommandRequest {
        kind: CommandKind::RunTask as u32,
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
    r.motion_id
}

/// After a stop: the command stream kept the limits, ends at rest, and
/// nothing moves for `watch` while nobody resumes.
fn assert_stopped_and_still(probe: &mut Probe, watch: Duration) {
    let limits = RobotModel::builtin("panda").unwrap().limits;
    let velocity = &limits.velocity_rad_s.as_slice()[..7];
    check_command_steps(&probe.commands, velocity, 8.0, 0.004).unwrap();
    probe.commands.clear();
    probe.watch(watch);
    let first = *probe.commands.first().expect("commands while holding");
    for c in &probe.commands {
        assert_eq!(c.mode, JointCommandMode::Hold as u32);
        assert_eq!(c.q_rad, first.q_rad, "the arm moved without a resume");
    }
}

#[test]
fn a_frozen_world_stops_the_task_with_a_typed_reason_and_only_resume_moves_again() {
    let prefix = unique_prefix("frozen_world");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let _servo = start_servo(&prefix, &[]);
    let world = start_world(&prefix, &["--obstacle", "line", "--speed", "0.2"]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    // Let the tracker see the scene before the task starts.
    probe.watch(Duration::from_millis(500));
    let id = run_task(&mut probe);
    probe.wait_status("task under way", Duration::from_secs(20), |s| {
        s.motion_id == id
            && s.motion_state == MotionState::Moving as u32
            && s.mode == DaemonMode::Tracking as u32
    });
    probe.watch(Duration::from_millis(300));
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

#[test]
fn a_task_with_no_world_is_refused_blind_by_the_daemon_itself() {
    let prefix = unique_prefix("no_world");
    let cfg = config_file(&prefix, RELAXED_STALE_CYCLES);
    let _daemon = start_daemon(&prefix, &["--config", cfg.to_str().unwrap()]);
    let _servo = start_servo(&prefix, &[]);
    let mut probe = Probe::new(&prefix);
    probe.wait_ready();
    let id = run_task(&mut probe);
    let s = probe.wait_status("the task's end", Duration::from_secs(10), |s| {
        s.motion_id == id && s.motion_state == MotionState::Failed as u32
    });
    assert_eq!(s.motion_error, ErrorCode::PerceptionStale as u32, "{s:?}");
    probe.wait_status("hold", Duration::from_secs(5), |s| {
        s.mode == DaemonMode::Hold as u32
    });
    assert_stopped_and_still(&mut probe, Duration::from_millis(300));
}
