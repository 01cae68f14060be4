//! The servo in the daemon's in-process stack
//! ([`apprentice_daemon::lockstep`]): the same dynamics the process runs,
//! stepped on simulated time.

use apprentice_daemon::lockstep::JointServo;
use apprentice_daemon::robot::RobotModel;
use shm_schemas::{JointCommand, JointState, MAX_JOINTS};

use crate::dynamics::{ConfigError, Servo, ServoLimits, ServoParams};

/// The servo the process builds for `model` with its default arguments
/// (the model's joint limits, [`ServoParams::default`]), at rest at `q0`.
///
/// # Errors
/// `q0` does not fit the model's joints or limits.
pub fn default_servo(model: &RobotModel, q0: &[f64]) -> Result<Servo, ConfigError> {
    Servo::new(
        ServoParams::default(),
        model_limits(model),
        model.joint_count(),
        q0,
    )
}

/// The servo limits of `model`'s joints.
pub fn model_limits(model: &RobotModel) -> ServoLimits {
    let mut limits = ServoLimits::uniform(0, 0.0, 0.0, 0.0, 0.0);
    for j in 0..model.joint_count().min(MAX_JOINTS) {
        limits.lower_rad[j] = model.limits.lower_rad[j];
        limits.upper_rad[j] = model.limits.upper_rad[j];
        limits.velocity_rad_s[j] = model.limits.velocity_rad_s[j];
        limits.effort_nm[j] = model.limits.effort_nm[j];
    }
    limits
}

impl JointServo for Servo {
    fn joint_state(&self, now_ns: u64) -> JointState {
        Servo::joint_state(self, now_ns)
    }

    fn command(&mut self, command: &JointCommand, now_ns: u64) {
        // A refused command leaves the servo on its last one, as the
        // process does (it counts the refusal).
        let _ = self.apply_command(command, now_ns);
    }

    fn advance(&mut self, now_ns: u64, dt_ns: u64) {
        let period = self.params().period_ns.max(1);
        let mut t = now_ns;
        while t + period <= now_ns + dt_ns {
            t += period;
            self.step(t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apprentice_daemon::config::DaemonConfig;
    use apprentice_daemon::lockstep::{Lockstep, MotionEnd};
    use apprentice_daemon::robot::PANDA_READY_RAD;
    use shm_schemas::{CartesianTarget, CommandKind, CommandRequest};

    #[test]
    fn the_daemon_moves_the_servo_to_a_cartesian_goal() {
        let config = DaemonConfig::embedded();
        let model = RobotModel::load(&config.robot).unwrap();
        let servo = default_servo(&model, &PANDA_READY_RAD).unwrap();
        let task = apprentice_daemon::tgp::pipeline::TaskConfig::embedded().unwrap();
        let mut s = Lockstep::new(&model, &config, &task, servo, 1_000_000_000).unwrap();
        for _ in 0..5 {
            s.step();
        }
        let start = model.fk(s.q_measured().unwrap()).translation.vector;
        let mut goal = start;
        goal.x += 0.05;
        goal.y -= 0.1;
        let req = CommandRequest {
            kind: CommandKind::MoveCartesian as u32,
            target: CartesianTarget {
                base_p_target_m: goal.into(),
                ..CartesianTarget::default()
            },
            ..CommandRequest::default()
        };
        let id = s.request(&req).unwrap();
        assert_eq!(s.run_motion(id, 10_000_000_000, |_| {}), MotionEnd::Arrived);
        let q: Vec<f64> = s.servo().q()[..7].to_vec();
        let mut qv = apprentice_daemon::robot::JointVector::zeros();
        qv.as_mut_slice()[..7].copy_from_slice(&q);
        let reached = model.fk(&qv).translation.vector;
        assert!(
            (reached - goal).norm() < 1e-3,
            "{}",
            (reached - goal).norm()
        );
        // The servo lags the command: it moved, with a velocity on the way.
        assert!(s.servo().counters().accepted > 100);
    }
}
