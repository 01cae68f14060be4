//! The daemon in one thread: both loops ([`TaskLoop`], [`IkLoop`]) and
//! the request checks ([`command_check`]) stepped in lockstep on simulated
//! time against a joint servo model, with no bus.
//!
//! For experiments that must judge what the arm does, not what it was
//! asked to do, thousands of times faster than real time (the learner's
//! headless grasp experiment), and for tests. Each [`Lockstep::step`] is one
//! IK period: the servo's joint state, every `task_every`-th period a task
//! cycle, the IK cycle on that state and the newest setpoint, and the
//! servo advanced by one period under the new command. The live daemon
//! runs the same steps on two threads against the clock; here the order
//! within a period is fixed, so a run is deterministic.

use shm_schemas::{
    CameraFrameHeader, CommandKind, CommandRequest, DaemonMode, DaemonStatus, ErrorCode,
    JointCommand, JointState, MAX_JOINTS, MotionState, PosePath, TaskModel, TaskSetpoint,
};

use crate::command_check;
use crate::config::DaemonConfig;
use crate::ik_loop::{IkLoop, IkLoopConfig};
use crate::robot::{JointVector, RobotModel};
use crate::safety::{ModeRequest, Rejection};
use crate::task_loop::{TaskIo, TaskLoop};
use crate::threads::{ModelReport, MotionBoard, MotionGoal, MotionRequest};

/// The joints the daemon drives.
pub trait JointServo {
    /// The joint state the servo publishes at `now_ns` (`seq` is filled in
    /// by the caller).
    fn joint_state(&self, now_ns: u64) -> JointState;
    /// A command from the IK loop, arriving at `now_ns`.
    fn command(&mut self, command: &JointCommand, now_ns: u64);
    /// Advances the servo from `now_ns` by `dt_ns`.
    fn advance(&mut self, now_ns: u64, dt_ns: u64);
}

/// A servo that is where it was commanded, at once.
#[derive(Debug, Clone, Copy)]
pub struct ExactServo {
    q_rad: [f64; MAX_JOINTS],
    joint_count: usize,
}

impl ExactServo {
    /// At `q_rad` (one value per joint).
    pub fn new(q_rad: &[f64]) -> Self {
        let n = q_rad.len().min(MAX_JOINTS);
        let mut q = [0.0; MAX_JOINTS];
        q[..n].copy_from_slice(&q_rad[..n]);
        Self {
            q_rad: q,
            joint_count: n,
        }
    }
}

impl JointServo for ExactServo {
    fn joint_state(&self, now_ns: u64) -> JointState {
        JointState {
            stamp_ns: now_ns,
            q_rad: self.q_rad,
            joint_count: self.joint_count as u32,
            ..JointState::default()
        }
    }

    fn command(&mut self, command: &JointCommand, _now_ns: u64) {
        self.q_rad = command.q_rad;
    }

    fn advance(&mut self, _now_ns: u64, _dt_ns: u64) {}
}

/// How a motion ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionEnd {
    /// The task thread reported it arrived.
    Arrived,
    /// The task thread stopped it (the code says why).
    Failed(ErrorCode),
    /// It had not ended within the time given.
    TimedOut,
}

/// Both daemon loops and a servo, in lockstep.
pub struct Lockstep<S> {
    model: RobotModel,
    config: DaemonConfig,
    task: TaskLoop,
    ik: IkLoop,
    servo: S,
    board: MotionBoard,
    now_ns: u64,
    ik_period_ns: u64,
    task_every: u64,
    cycle: u64,
    /// The IK thread's fault word (`count << 8 | ErrorCode`).
    fault_word: u64,
    faults: u64,
    operator_hold: bool,
    /// The newest joint state (for requests).
    q_measured: Option<JointVector>,
    /// The newest setpoint the task loop sent, until the IK loop reads it.
    setpoint: Option<TaskSetpoint>,
    /// A request accepted but not yet seen by the task loop.
    motion: Option<MotionRequest>,
    /// The newest path "received" ([`Self::set_path`]).
    latest_path: Box<PosePath>,
    /// The path handed to the task loop with a FollowPath.
    queued_path: Option<Box<PosePath>>,
    next_motion_id: u64,
}

impl<S: JointServo> Lockstep<S> {
    /// The daemon of `config` on `model` driving `servo`, at time
    /// `start_ns`. The loops start as the daemon's do (`Starting` until the
    /// first joint state): call [`Self::step`] a few times before a request.
    pub fn new(model: &RobotModel, config: &DaemonConfig, servo: S, start_ns: u64) -> Self {
        let ik_config = IkLoopConfig::from_daemon_config(config);
        let ik_period_ns = (ik_config.dt_s * 1e9).round() as u64;
        let task_period_ns = (1e9 / config.task_loop.rate_hz).round() as u64;
        Self {
            model: model.clone(),
            config: config.clone(),
            task: TaskLoop::new(model, config),
            ik: IkLoop::new(model, &ik_config),
            servo,
            board: MotionBoard::default(),
            now_ns: start_ns,
            ik_period_ns,
            task_every: (task_period_ns / ik_period_ns.max(1)).max(1),
            cycle: 0,
            fault_word: 0,
            faults: 0,
            operator_hold: false,
            q_measured: None,
            setpoint: None,
            motion: None,
            latest_path: Box::default(),
            queued_path: None,
            next_motion_id: 1,
        }
    }

    /// The servo.
    pub fn servo(&self) -> &S {
        &self.servo
    }

    /// The IK loop's mode.
    pub fn mode(&self) -> DaemonMode {
        self.ik.mode()
    }

    /// The newest measured joints.
    pub fn q_measured(&self) -> Option<&JointVector> {
        self.q_measured.as_ref()
    }

    /// The robot.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// `path` as the newest path on the bus (a `FollowPath` names it).
    pub fn set_path(&mut self, path: &PosePath) {
        *self.latest_path = *path;
    }

    /// The current motion's id, state and error, as the status reports it.
    pub fn motion(&self) -> (u64, Option<MotionState>, ErrorCode) {
        let mut status = DaemonStatus::default();
        self.board.read(&mut status);
        (
            status.motion_id,
            MotionState::from_u32(status.motion_state),
            ErrorCode::from_u32(status.motion_error).unwrap_or(ErrorCode::Internal),
        )
    }

    /// A motion request, checked as the daemon's request handler checks it
    /// (`RunTask` and the mode commands are not offered here). Returns the
    /// motion's id.
    ///
    /// # Errors
    /// The rejection the daemon would answer.
    pub fn request(&mut self, req: &CommandRequest) -> Result<u64, Rejection> {
        let reject = |code| Rejection {
            code,
            index: -1,
            value: 0.0,
        };
        match CommandKind::from_u32(req.kind) {
            Some(
                CommandKind::MoveCartesian | CommandKind::MoveJoints | CommandKind::FollowPath,
            ) => {}
            _ => return Err(reject(ErrorCode::UnknownCommand)),
        }
        command_check::mode_allows_motion(self.ik.mode()).map_err(reject)?;
        let Some(q_now) = self.q_measured else {
            return Err(reject(ErrorCode::NotReady));
        };
        let goal =
            command_check::motion_goal(&self.model, &self.config, req, &q_now, &self.latest_path)?;
        if matches!(goal, MotionGoal::Path { .. }) {
            self.queued_path = Some(self.latest_path.clone());
        }
        // As the daemon: a hold it went into by itself is left by a new
        // move; an operator's hold is not.
        if self.ik.mode() == DaemonMode::Hold {
            if self.operator_hold {
                return Err(reject(ErrorCode::OnHold));
            }
            self.ik.request(ModeRequest::Resume).map_err(reject)?;
        }
        let id = self.next_motion_id;
        self.next_motion_id += 1;
        let speed = (req.target.max_speed_m_s > 0.0).then_some(req.target.max_speed_m_s);
        self.motion = Some(MotionRequest {
            id,
            goal,
            speed_m_s: speed,
        });
        Ok(id)
    }

    /// One IK period.
    pub fn step(&mut self) {
        let now = self.now_ns;
        let mut state = self.servo.joint_state(now);
        state.seq = self.cycle + 1;
        let n = self.model.joint_count();
        if state.joint_count as usize == n && state.q_rad[..n].iter().all(|v| v.is_finite()) {
            let mut q = JointVector::zeros();
            q.as_mut_slice()[..n].copy_from_slice(&state.q_rad[..n]);
            self.q_measured = Some(q);
        }
        if self.cycle.is_multiple_of(self.task_every) {
            let mut io = LockstepIo {
                state: Some(state),
                mode: self.ik.mode(),
                fault_word: self.fault_word,
                motion: &mut self.motion,
                path: &mut self.queued_path,
                setpoint: &mut self.setpoint,
                board: &self.board,
            };
            self.task.step(now, &mut io);
        }
        let setpoint = self.setpoint.take();
        let (command, report) = self.ik.step(now, Some(&state), setpoint.as_ref());
        if let Some(c) = command {
            self.servo.command(c, now);
        }
        if let Some(code) = report.fault {
            self.faults += 1;
            self.fault_word = (self.faults << 8) | code as u64;
        }
        self.operator_hold = report.operator_hold;
        self.servo.advance(now, self.ik_period_ns);
        self.now_ns += self.ik_period_ns;
        self.cycle += 1;
    }

    /// Steps until motion `id` ends or `timeout_ns` of simulated time have
    /// passed, calling `each` after every step.
    pub fn run_motion(
        &mut self,
        id: u64,
        timeout_ns: u64,
        mut each: impl FnMut(&Self),
    ) -> MotionEnd {
        let end_ns = self.now_ns.saturating_add(timeout_ns);
        while self.now_ns < end_ns {
            self.step();
            each(self);
            match self.motion() {
                (m, Some(MotionState::Arrived), _) if m == id => return MotionEnd::Arrived,
                (m, Some(MotionState::Failed), code) if m == id => return MotionEnd::Failed(code),
                _ => {}
            }
        }
        MotionEnd::TimedOut
    }
}

/// The task loop's view of the lockstep daemon for one cycle.
struct LockstepIo<'a> {
    state: Option<JointState>,
    mode: DaemonMode,
    fault_word: u64,
    motion: &'a mut Option<MotionRequest>,
    path: &'a mut Option<Box<PosePath>>,
    setpoint: &'a mut Option<TaskSetpoint>,
    board: &'a MotionBoard,
}

impl TaskIo for LockstepIo<'_> {
    fn for_each_camera_frame(&mut self, _f: impl FnMut(&CameraFrameHeader, &[u8])) {}

    fn newest_joint_state(&mut self) -> Option<JointState> {
        self.state.take()
    }

    fn with_newest_model(&mut self, _f: impl FnOnce(&TaskModel)) {}

    fn mode(&mut self) -> DaemonMode {
        self.mode
    }

    fn fault_word(&mut self) -> u64 {
        self.fault_word
    }

    fn pop_motion(&mut self) -> Option<MotionRequest> {
        self.motion.take()
    }

    fn take_path(&mut self, active: &mut Box<PosePath>, path_id: u64) -> bool {
        match self.path.take() {
            Some(p) if p.path_id == path_id => {
                *active = p;
                true
            }
            _ => false,
        }
    }

    fn send_setpoint(&mut self, sp: &TaskSetpoint) -> bool {
        *self.setpoint = Some(*sp);
        true
    }

    fn board(&self) -> &MotionBoard {
        self.board
    }

    fn publish_models(&mut self, _report: &ModelReport) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::PANDA_READY_RAD;
    use shm_schemas::{CartesianTarget, PathPose, target_flags};

    fn stack() -> Lockstep<ExactServo> {
        let config = DaemonConfig::embedded();
        let model = RobotModel::load(&config.robot).unwrap();
        let mut s = Lockstep::new(
            &model,
            &config,
            ExactServo::new(&PANDA_READY_RAD),
            1_000_000_000,
        );
        for _ in 0..5 {
            s.step();
        }
        s
    }

    fn flange(s: &Lockstep<ExactServo>) -> nalgebra::Vector3<f64> {
        s.model().fk(s.q_measured().unwrap()).translation.vector
    }

    #[test]
    fn a_cartesian_move_arrives_and_an_unreachable_one_is_refused() {
        let mut s = stack();
        assert_eq!(s.mode(), DaemonMode::Idle);
        let start = flange(&s);
        let goal = start + nalgebra::Vector3::new(0.0, 0.1, -0.05);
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
        assert!(
            (flange(&s) - goal).norm() < 1e-3,
            "{}",
            (flange(&s) - goal).norm()
        );
        let mut far = req;
        far.target.base_p_target_m = [0.6, 0.0, 1.4];
        far.target.flags = target_flags::HAS_ORIENTATION;
        far.target.base_quat_target_xyzw = [1.0, 0.0, 0.0, 0.0];
        let code = s.request(&far).map(|_| ()).unwrap_err().code;
        assert!(
            matches!(code, ErrorCode::Unreachable | ErrorCode::OutsideWorkspace),
            "{code:?}"
        );
    }

    #[test]
    fn a_path_is_played_to_its_end_and_an_unknown_one_is_refused() {
        let mut s = stack();
        let start = flange(&s);
        let rot = s.model().fk(s.q_measured().unwrap()).rotation;
        let q = rot.coords;
        let mut path = Box::<PosePath>::default();
        path.path_id = 7;
        path.dt_ns = 10_000_000;
        path.pose_count = 101;
        for i in 0..101 {
            let p = start + nalgebra::Vector3::new(0.0, 0.1 * i as f64 / 100.0, 0.0);
            path.poses[i] = PathPose {
                base_p_ee_m: p.into(),
                base_quat_ee_xyzw: [q[0], q[1], q[2], q[3]],
                hand_opening: 1.0,
            };
        }
        s.set_path(&path);
        let mut req = CommandRequest {
            kind: CommandKind::FollowPath as u32,
            path_id: 8,
            ..CommandRequest::default()
        };
        assert_eq!(s.request(&req).unwrap_err().code, ErrorCode::UnknownPath);
        req.path_id = 7;
        let id = s.request(&req).unwrap();
        let mut max_y = f64::MIN;
        let end = s.run_motion(id, 10_000_000_000, |s| max_y = max_y.max(flange(s).y));
        assert_eq!(end, MotionEnd::Arrived);
        let last = nalgebra::Vector3::from(path.poses[100].base_p_ee_m);
        assert!((flange(&s) - last).norm() < 1e-3);
        assert!(max_y < last.y + 2e-3, "overshoot to {max_y}");
    }
}
