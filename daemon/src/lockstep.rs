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
    CameraFrameHeader, CommandRequest, DaemonMode, DaemonStatus, ErrorCode, IkCycleTrace,
    JointCommand, JointState, MAX_JOINTS, MotionState, ObstacleTracks, PosePath, TaskModel,
    TaskSetpoint,
};

use crate::command_check::{self, Decision, RequestContext};
use crate::config::DaemonConfig;
use crate::handoff::{ModelReport, MotionBoard, MotionGoal, MotionRequest};
use crate::ik_cycle::{FaultWord, IkIo, IkPhase, run_cycle};
use crate::ik_loop::{IkLoop, IkLoopConfig};
use crate::robot::body::BodyError;
use crate::robot::{JointVector, RobotModel};
use crate::safety::{ModeRequest, Rejection};
use crate::task_loop::{TaskIo, TaskLoop};
use crate::tgp::pipeline::TaskConfig;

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
    /// The IK loop's faults, as the task loop reads them.
    faults: FaultWord,
    /// A mode request for the next IK cycle, and its answer.
    mode_request: Option<(ModeRequest, Option<Result<(), ErrorCode>>)>,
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
    /// The daemon of `config` and the task file `task` on `model` driving
    /// `servo`, at time
    /// `start_ns`. The loops start as the daemon's do (`Starting` until the
    /// first joint state): call [`Self::step`] a few times before a request.
    ///
    /// # Errors
    /// The IK loop's (the robot's body for `[ssm]`).
    pub fn new(
        model: &RobotModel,
        config: &DaemonConfig,
        task: &TaskConfig,
        servo: S,
        start_ns: u64,
    ) -> Result<Self, BodyError> {
        let ik_config = IkLoopConfig::from_daemon_config(config);
        let ik_period_ns = (ik_config.dt_s * 1e9).round() as u64;
        let task_period_ns = (1e9 / config.task_loop.rate_hz).round() as u64;
        Ok(Self {
            model: model.clone(),
            config: config.clone(),
            task: TaskLoop::new(model, config, task),
            ik: IkLoop::new(model, &ik_config)?,
            servo,
            board: MotionBoard::default(),
            now_ns: start_ns,
            ik_period_ns,
            task_every: (task_period_ns / ik_period_ns.max(1)).max(1),
            cycle: 0,
            faults: FaultWord::default(),
            mode_request: None,
            q_measured: None,
            setpoint: None,
            motion: None,
            latest_path: Box::default(),
            queued_path: None,
            next_motion_id: 1,
        })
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

    /// A request, decided by the daemon's request policy
    /// ([`command_check::decide`]). A mode request is applied at the next
    /// IK cycle boundary, as the daemon does: one period is stepped.
    /// Returns the motion's id (0 for a mode request).
    ///
    /// # Errors
    /// The rejection the daemon would answer.
    pub fn request(&mut self, req: &CommandRequest) -> Result<u64, Rejection> {
        let ctx = RequestContext {
            model: &self.model,
            config: &self.config,
            mode: self.ik.mode(),
            q_measured: self.q_measured.as_ref(),
            task_available: self.task.pipeline_available(),
            latest_path: &self.latest_path,
        };
        match command_check::decide(&ctx, req)? {
            Decision::Mode(m) => self.mode_request(m).map(|()| 0).map_err(|code| Rejection {
                code,
                index: -1,
                value: 0.0,
            }),
            Decision::Motion { goal, speed_m_s } => {
                if matches!(goal, MotionGoal::Path { .. }) {
                    self.queued_path = Some(self.latest_path.clone());
                }
                let request = MotionRequest::new(&mut self.next_motion_id, goal, speed_m_s);
                self.motion = Some(request);
                Ok(request.id)
            }
        }
    }

    /// Hands `m` to the IK loop at the next cycle boundary (one period is
    /// stepped) and returns its answer.
    ///
    /// # Errors
    /// The code the IK loop refused it with.
    pub fn mode_request(&mut self, m: ModeRequest) -> Result<(), ErrorCode> {
        self.mode_request = Some((m, None));
        self.step();
        match self.mode_request.take() {
            Some((_, Some(result))) => result,
            _ => Err(ErrorCode::Internal),
        }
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
                fault_word: self.faults.word(),
                motion: &mut self.motion,
                path: &mut self.queued_path,
                setpoint: &mut self.setpoint,
                board: &self.board,
            };
            self.task.step(now, &mut io);
        }
        let mut io = LockstepIkIo {
            mode_request: &mut self.mode_request,
            state: Some(state),
            setpoint: self.setpoint.take(),
            servo: &mut self.servo,
            now_ns: now,
        };
        let report = run_cycle(&mut self.ik, &mut io, now, self.cycle + 1);
        self.faults.record(&report);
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

/// The IK loop's view of the lockstep daemon for one cycle: the servo's
/// state, the task loop's newest setpoint, the command to the servo.
struct LockstepIkIo<'a, S> {
    mode_request: &'a mut Option<(ModeRequest, Option<Result<(), ErrorCode>>)>,
    state: Option<JointState>,
    setpoint: Option<TaskSetpoint>,
    servo: &'a mut S,
    now_ns: u64,
}

impl<S: JointServo> IkIo for LockstepIkIo<'_, S> {
    fn enter(&mut self, _phase: IkPhase) {}

    fn serve_mode_requests(&mut self, mut apply: impl FnMut(ModeRequest) -> Result<(), ErrorCode>) {
        if let Some((m, result @ None)) = self.mode_request.as_mut() {
            *result = Some(apply(*m));
        }
    }

    fn newest_joint_state(&mut self) -> Option<JointState> {
        self.state.take()
    }

    fn newest_setpoint(&mut self) -> Option<TaskSetpoint> {
        self.setpoint.take()
    }

    // No camera here: nothing is tracked, the separation monitor is idle.
    fn with_newest_tracks(&mut self, _f: impl FnOnce(&ObstacleTracks)) {}

    fn send_command(&mut self, command: &JointCommand) {
        self.servo.command(command, self.now_ns);
    }

    fn send_trace(&mut self, _trace: &IkCycleTrace) {}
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

    fn send_tracks(&mut self, _tracks: &ObstacleTracks) {}

    fn speed_scale(&mut self) -> f64 {
        1.0
    }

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
    use shm_schemas::{CartesianTarget, CommandKind, PathPose, target_flags};

    fn stack() -> Lockstep<ExactServo> {
        let config = DaemonConfig::embedded();
        let model = RobotModel::load(&config.robot).unwrap();
        let mut s = Lockstep::new(
            &model,
            &config,
            &TaskConfig::embedded().unwrap(),
            ExactServo::new(&PANDA_READY_RAD),
            1_000_000_000,
        )
        .unwrap();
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
    fn a_task_without_camera_frames_is_a_protective_stop_left_by_resume_only() {
        let mut s = stack();
        let run = CommandRequest {
            kind: CommandKind::RunTask as u32,
            ..CommandRequest::default()
        };
        // No camera here: the task does not start blind.
        let id = s.request(&run).unwrap();
        assert_eq!(
            s.run_motion(id, 1_000_000_000, |_| {}),
            MotionEnd::Failed(ErrorCode::PerceptionStale)
        );
        for _ in 0..10 {
            s.step();
        }
        assert_eq!(s.mode(), DaemonMode::Hold);
        let start = flange(&s);
        let mut req = CommandRequest {
            kind: CommandKind::MoveCartesian as u32,
            target: CartesianTarget {
                base_p_target_m: (start + nalgebra::Vector3::new(0.0, 0.05, 0.0)).into(),
                ..CartesianTarget::default()
            },
            ..CommandRequest::default()
        };
        assert_eq!(s.request(&req).unwrap_err().code, ErrorCode::OnHold);
        let resume = CommandRequest {
            kind: CommandKind::Resume as u32,
            ..CommandRequest::default()
        };
        assert_eq!(s.request(&resume), Ok(0));
        assert_eq!(s.mode(), DaemonMode::Idle);
        req.seq = 1;
        let id = s.request(&req).unwrap();
        assert_eq!(s.run_motion(id, 10_000_000_000, |_| {}), MotionEnd::Arrived);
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
