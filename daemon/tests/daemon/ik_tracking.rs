//! The IK cycle as configured (config/daemon.toml) follows a 50 Hz setpoint
//! stream that stops or reverses abruptly, as the MPC's plans do, through the
//! first-order hold and the joint acceleration limit, with a servo that
//! follows the command exactly.
//!
//! Found through the real processes: the position gain of 50/s ran the arm
//! at the joint velocity limit until the error was a few mm and then could
//! not brake under the acceleration limit; a turning reference was overshot
//! by 10-15 cm, into an obstacle the plan went around. The feedback now plans
//! its stop (`position_brake_accel_m_s2`) and the acceleration limit scales
//! all joints alike (the flange keeps the IK's direction).
//!
//! Run with `--nocapture` to see the figures.

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::{JointVector, RobotModel};
use nalgebra::Vector3;
use shm_schemas::JointState;

const IK_PERIOD_NS: u64 = 4_000_000;
use crate::TASK_PERIOD_NS;

/// The reference moves at `speed` along `dir` for `move_s`, then stops and
/// holds (or, with `back`, returns at the same speed to the start and holds
/// there). Returns the largest distance the flange travels past the turning
/// point along `dir`, m, and the error to the final reference at the end, m.
fn overshoot(
    config: &IkLoopConfig,
    dir: Vector3<f64>,
    speed: f64,
    move_s: f64,
    back: bool,
) -> (f64, f64) {
    let model = RobotModel::builtin("panda").unwrap();
    let n = model.joint_count();
    let start = Vector3::new(0.45, 0.05, 0.25);
    let (_, rotation, q0) = crate::panda_at(&model, start);
    let mut ik_loop = IkLoop::new(&model, config).unwrap();
    let mut state = JointState {
        joint_count: n as u32,
        ..JointState::default()
    };
    state.q_rad[..n].copy_from_slice(&q0.as_slice()[..n]);
    let dir = dir.normalize();
    let stop = start + dir * speed * move_s;
    let per_task = TASK_PERIOD_NS / IK_PERIOD_NS;
    let (mut past, mut last_error) = (0.0f64, 0.0);
    for k in 0..(3.0 * 250.0) as u64 {
        let now = 1_000_000_000 + k * IK_PERIOD_NS;
        let sp = (k % per_task == 0).then(|| {
            let t = (k * IK_PERIOD_NS) as f64 * 1e-9;
            let path = |t: f64| {
                if t < move_s {
                    start + dir * speed * t
                } else if back && t < 2.0 * move_s {
                    stop - dir * speed * (t - move_s)
                } else if back {
                    start
                } else {
                    stop
                }
            };
            let p = path(t);
            // Each sample's velocity lands on the next sample (as the MPC's do).
            let v = (path(t + TASK_PERIOD_NS as f64 * 1e-9) - p) / (TASK_PERIOD_NS as f64 * 1e-9);
            crate::flange_setpoint(now, k + 1, p, v, rotation, n)
        });
        state.seq = k + 1;
        state.stamp_ns = now;
        let (cmd, _) = ik_loop.step(now, Some(&state), sp.as_ref());
        let cmd = cmd.expect("a command once the joint state arrived");
        state.q_rad = cmd.q_rad;
        let flange = model
            .fk(&JointVector::from_column_slice(&cmd.q_rad))
            .translation
            .vector;
        past = past.max((flange - stop).dot(&dir));
        last_error = (flange - if back { start } else { stop }).norm();
    }
    (past, last_error)
}

#[test]
fn a_reference_that_stops_or_reverses_is_not_overshot() {
    let config = IkLoopConfig::from_daemon_config(&DaemonConfig::embedded());
    assert!(config.ik.position_brake_accel_m_s2.is_finite());
    let mut plain = config;
    plain.ik.position_brake_accel_m_s2 = f64::INFINITY;
    for (name, dir) in [
        ("down", Vector3::new(0.0, 0.0, -1.0)),
        ("sideways", Vector3::new(0.0, 1.0, 0.0)),
        ("out", Vector3::new(1.0, 0.0, 0.0)),
        ("diagonal", Vector3::new(-1.0, 1.0, -1.0)),
    ] {
        for back in [false, true] {
            for speed in [0.25, 0.55] {
                let (o, e) = overshoot(&config, dir, speed, 0.2, back);
                let (o_plain, _) = overshoot(&plain, dir, speed, 0.2, back);
                let what = if back { "reverses" } else { "stops" };
                println!(
                    "{name}, {what} at {speed} m/s: past the turn {:.1} mm (plain P law {:.1} mm), final error {:.3} mm",
                    o * 1e3,
                    o_plain * 1e3,
                    e * 1e3
                );
                // Stopping from the speed the flange has when the reference
                // turns costs v^2 / 2a under the acceleration limit (1-2 cm
                // at 0.25 m/s); the planned stop adds little to that, while
                // the plain P law, saturated, runs on for several cm. At
                // 0.55 m/s the flange lags and turns before the turn.
                assert!(o <= 0.025, "{name} {what} {speed}: {o} m past the turn");
                assert!(
                    o < o_plain,
                    "{name} {what} {speed}: {o} m, plain {o_plain} m"
                );
                if speed > 0.5 {
                    assert!(
                        o <= 0.3 * o_plain,
                        "{name} {what} {speed}: {o} m, plain {o_plain} m"
                    );
                }
                assert!(e < 1e-4, "{name} {what} {speed}: settles {e} m off");
            }
        }
    }
}
