//! The soft-RT task cycle, as a pure step: camera frames -> task models ->
//! motion requests -> min-jerk approach / path playback / task-generation
//! pipeline -> one task-space setpoint.
//!
//! Everything the step consumes comes through [`TaskIo`]: the task thread
//! ([`crate::threads::run_task_thread`]) serves it from the bus and the
//! daemon's queues and records what it served in a `TaskCycleTrace`; a
//! re-execution serves the same inputs from a recording. So the step is
//! deterministic: the same inputs give the same setpoints, bit for bit.

use nalgebra::{Isometry3, Vector3};
use shm_schemas::{
    CameraFrameHeader, DaemonMode, ErrorCode, JointState, MAX_JOINTS, MotionState, ObstacleTracks,
    PosePath, TaskCycleTrace, TaskModel, TaskSetpoint, setpoint_flags, trace_flags, traced_motion,
};

use crate::config::DaemonConfig;
use crate::handoff::{ModelReport, MotionBoard, MotionGoal, MotionRequest};
use crate::robot::{JointVector, RobotModel, pose_to_arrays};
use crate::rt::alloc_counter::{
    count_allocations_in, last_task_step_heap_allocation, task_step_heap_allocations,
};
use crate::rt::monotonic_ns;
use crate::safety;
use crate::tgp::pipeline::{ModelError, ModelScratch, TaskConfig, TaskGenerator, TaskStatus};
use crate::tgp::{MinJerkMotion, MotionLimits, MotionSample};

/// The inputs and effects of one task cycle.
pub trait TaskIo {
    /// Hands the camera frames that arrived since the last cycle to `f`,
    /// oldest first.
    fn for_each_camera_frame(&mut self, f: impl FnMut(&CameraFrameHeader, &[u8]));
    /// The newest joint state that arrived since the last cycle.
    fn newest_joint_state(&mut self) -> Option<JointState>;
    /// Hands the newest task model that arrived since the last cycle to `f`.
    fn with_newest_model(&mut self, f: impl FnOnce(&TaskModel));
    /// The IK thread's mode.
    fn mode(&mut self) -> DaemonMode;
    /// The IK thread's fault word (`count << 8 | ErrorCode`).
    fn fault_word(&mut self) -> u64;
    /// The IK loop's separation-monitor speed scale (`[0, 1]`, 1: free).
    fn speed_scale(&mut self) -> f64;
    /// The next motion request, oldest first.
    fn pop_motion(&mut self) -> Option<MotionRequest>;
    /// Moves the validated path `path_id` into `active`; false if it is not
    /// there.
    fn take_path(&mut self, active: &mut Box<PosePath>, path_id: u64) -> bool;
    /// Publishes a setpoint; false if it could not be sent.
    fn send_setpoint(&mut self, sp: &TaskSetpoint) -> bool;
    /// Publishes the obstacle tracks (for the IK loop's separation monitor).
    fn send_tracks(&mut self, tracks: &ObstacleTracks);
    /// Publishes the MPC's plan while a task runs (for viewers and
    /// recorders; nothing in the control path reads it). Without a bus
    /// (re-execution, the lockstep stack) there is nowhere to send it.
    fn send_plan(&mut self, _plan: &shm_schemas::MpcPlan) {}
    /// Where motion progress goes.
    fn board(&self) -> &MotionBoard;
    /// The model outcomes changed.
    fn publish_models(&mut self, report: &ModelReport);
}

/// The motion the task thread drives.
struct ActiveMotion {
    id: u64,
    request: MotionRequest,
    motion: MinJerkMotion,
    goal: Isometry3<f64>,
    state: MotionState,
    need_replan: bool,
    faults_at_start: u64,
    /// For a task: the pipeline drives the setpoints (after the approach).
    task_running: bool,
    /// For a path: when its playback started (after the approach).
    path_start_ns: Option<u64>,
    /// For a path: when its playback ends (its last pose is due).
    path_end_ns: Option<u64>,
}

/// A path starts playing once the approach has brought the flange this
/// close to its first pose (the IK's tracking lag after a min-jerk motion
/// is well below this).
const PATH_START_TOLERANCE_M: f64 = 0.002;
/// The same for the orientation, rad.
const PATH_START_TOLERANCE_RAD: f64 = 0.02;

/// Where one task step's time went, ns (CLOCK_MONOTONIC read at its phase
/// boundaries: four vDSO calls a step).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepProfile {
    /// `ingest`: camera frames through the tracker, the joint state, models.
    pub ingest_ns: u64,
    /// `start_newest_motion` and `advance`: for a task, the Kalman
    /// prediction and the MPC; otherwise the motion's next sample.
    pub plan_ns: u64,
    /// `emit` and `publish_tracks`: the setpoint and the tracks sent.
    pub publish_ns: u64,
    /// Camera frames the step fused.
    pub frames: u32,
}

/// The task cycle's state (allocates once in [`TaskLoop::new`]).
pub struct TaskLoop {
    model: RobotModel,
    config: crate::config::TaskLoopSection,
    limits: MotionLimits,
    period_ns: u64,
    measured: Option<JointVector>,
    active: Option<ActiveMotion>,
    last_setpoint: Option<(u64, Isometry3<f64>)>,
    seq: u64,
    /// The task-generation pipeline (tracker -> Kalman -> MPC).
    generator: Option<Pipeline>,
    frame_errors: u64,
    /// How fresh the obstacle knowledge is (camera frames).
    perception: PerceptionWatch,
    warned_task_heap: u64,
    /// A validated model that arrives while a task runs waits here (copied
    /// out of shared memory).
    pending_model: Box<TaskModel>,
    /// The path being played (swapped with the queued one, never copied).
    active_path: Box<PosePath>,
    models: ModelReport,
    /// The tracks sample, refilled each cycle.
    tracks: Box<ObstacleTracks>,
    /// The MPC plan sample, refilled each task cycle.
    plan: Box<shm_schemas::MpcPlan>,
    /// The last step's phases.
    profile: StepProfile,
}

impl TaskLoop {
    /// Builds the cycle and its pipeline for the task file `task`
    /// (allocates; before the loop). A pipeline that cannot be built is
    /// logged: RunTask is then refused.
    pub fn new(model: &RobotModel, config: &DaemonConfig, task: &TaskConfig) -> Self {
        let t = &config.task_loop;
        let mut c = task.clone();
        // The planner keeps the separation monitor's distance: a path
        // inside it would stop beside a static obstacle.
        let floor_m = config.ssm.standstill_clearance_m();
        if c.task.min_clearance_margin_m < floor_m {
            c.task.min_clearance_margin_m = floor_m;
        }
        let generator = match TaskGenerator::new(&c)
            .map(|g| (g, c.task.start_tolerance_m, ModelScratch::new(&c)))
            .map_err(|e| e.to_string())
        {
            Ok(g) => Some(g),
            Err(e) => {
                tracing::warn!(
                    "task pipeline unavailable (RunTask will be refused): {e} (task.min_clearance_margin_m is raised to [ssm]'s standstill clearance, {:.3} m)",
                    config.ssm.standstill_clearance_m()
                );
                None
            }
        };
        Self {
            model: model.clone(),
            config: t.clone(),
            limits: MotionLimits {
                max_speed_m_s: t.max_speed_m_s,
                max_angular_speed_rad_s: t.max_angular_speed_rad_s,
                ..MotionLimits::default()
            },
            period_ns: (1e9 / t.rate_hz).round() as u64,
            measured: None,
            active: None,
            last_setpoint: None,
            seq: 0,
            generator,
            frame_errors: 0,
            perception: PerceptionWatch::new((t.perception_max_age_s * 1e9) as u64),
            warned_task_heap: 0,
            pending_model: Box::default(),
            active_path: Box::default(),
            models: ModelReport::default(),
            tracks: Box::default(),
            plan: Box::default(),
            profile: StepProfile::default(),
        }
    }

    /// Where the last step's time went.
    pub fn last_profile(&self) -> StepProfile {
        self.profile
    }

    /// The task-generation pipeline could be built (RunTask possible).
    pub fn pipeline_available(&self) -> bool {
        self.generator.is_some()
    }

    /// The model outcomes so far.
    pub fn models(&self) -> &ModelReport {
        &self.models
    }

    /// Camera frames the pipeline refused so far.
    pub fn frame_errors(&self) -> u64 {
        self.frame_errors
    }

    /// How fresh the obstacle knowledge is.
    pub fn perception(&self) -> &PerceptionWatch {
        &self.perception
    }

    /// The cycle's period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// One task cycle at `now` (ns), in its phases: `ingest` (frames,
    /// joint state, models), `start_newest_motion`, `advance` (the active
    /// motion's sample), `emit` (its setpoint and arrival),
    /// `publish_tracks`.
    ///
    /// # Real-time
    /// Soft-RT: the pipeline's step and the path playback are counted by
    /// the allocation counter (tests/task_step_alloc.rs,
    /// tests/daemon/path_playback_alloc.rs); models and motion starts are handled
    /// at the cycle boundary as before.
    pub fn step(&mut self, now: u64, io: &mut impl TaskIo) {
        let mode = io.mode();
        let fault_word = io.fault_word();
        // The IK loop slows the arm near obstacles (separation monitor):
        // the references slow down with it, so the arm is not left behind
        // (a task would skip its grasp; a motion would time out).
        let speed_scale = io.speed_scale().clamp(0.0, 1.0);
        let t0 = monotonic_ns();
        let frames_before = self.perception.frames_fused;
        let measured_pose = self.ingest(now, io);
        let t1 = monotonic_ns();
        self.start_newest_motion(now, io, mode, fault_word, measured_pose);
        let planned = self.advance(now, io, mode, fault_word, speed_scale, measured_pose);
        let t2 = monotonic_ns();
        if let Some((sample, source_frame_stamp_ns)) = planned {
            self.emit(now, io, &sample, source_frame_stamp_ns, measured_pose);
            self.publish_plan(now, io);
        }
        self.publish_tracks(now, io);
        let t3 = monotonic_ns();
        self.profile = StepProfile {
            ingest_ns: t1.saturating_sub(t0),
            plan_ns: t2.saturating_sub(t1),
            publish_ns: t3.saturating_sub(t2),
            frames: u32::try_from(self.perception.frames_fused.saturating_sub(frames_before))
                .unwrap_or(u32::MAX),
        };
    }

    /// Ingest: camera frames into the pipeline (the perception watch
    /// notes their age), the newest joint state, task models at the cycle
    /// boundary. Returns the measured flange pose.
    fn ingest(&mut self, now: u64, io: &mut impl TaskIo) -> Option<Isometry3<f64>> {
        let Self {
            model,
            measured,
            active,
            generator,
            frame_errors,
            perception,
            pending_model,
            models,
            ..
        } = self;
        let model = &*model;
        let n = model.joint_count();
        if let Some((g, _, _)) = generator.as_mut() {
            // Frames keep the tracks current even between tasks.
            io.for_each_camera_frame(|header, pixels| {
                if !perception.arrived(header, now) {
                    // Too old to fuse: the filter would take an old
                    // measurement for a new one.
                    return;
                }
                if count_allocations_in(|| g.on_frame(header, pixels)).is_err() {
                    *frame_errors += 1;
                } else {
                    perception.fused(header, now);
                }
            });
        }
        if let Some(js) = io.newest_joint_state()
            && js.joint_count as usize == n
            && js.q_rad[..n].iter().all(|v| v.is_finite())
        {
            let mut q = JointVector::zeros();
            q.as_mut_slice()[..n].copy_from_slice(&js.q_rad[..n]);
            *measured = Some(q);
        }
        // Task models, at the cycle boundary (before this cycle's motion
        // requests: a task started now runs on the newest model).
        let task_busy = active.as_ref().is_some_and(|a| {
            matches!(a.request.goal, MotionGoal::Task) && a.state == MotionState::Moving
        });
        if handle_models(io, generator, pending_model, models, task_busy) {
            io.publish_models(models);
        }
        measured.map(|q| model.fk(&q))
    }

    /// Start: the newest motion request replaces the active motion (an
    /// unfinished one is cancelled) and is planned from where the
    /// reference is.
    fn start_newest_motion(
        &mut self,
        now: u64,
        io: &mut impl TaskIo,
        mode: DaemonMode,
        fault_word: u64,
        measured_pose: Option<Isometry3<f64>>,
    ) {
        let Self {
            model,
            limits,
            period_ns,
            measured,
            active,
            last_setpoint,
            generator,
            active_path,
            ..
        } = self;
        let model = &*model;
        let limits = &*limits;
        let period_ns = *period_ns;
        // Newest motion request wins; an unfinished older one is cancelled.
        let mut newest = None;
        while let Some(r) = io.pop_motion() {
            if let Some(old) = newest.replace(r) {
                io.board()
                    .set(old.id, MotionState::Failed, ErrorCode::Cancelled);
            }
        }
        if let Some(request) = newest {
            if let Some(a) = &active
                && a.state == MotionState::Moving
            {
                io.board()
                    .set(a.id, MotionState::Failed, ErrorCode::Cancelled);
            }
            // Start where the reference is, so the stream stays continuous.
            let start = match (*last_setpoint, measured_pose) {
                (Some((stamp, pose)), _)
                    if mode == DaemonMode::Tracking
                        && now.saturating_sub(stamp) < 3 * period_ns =>
                {
                    Some(pose)
                }
                (_, Some(pose)) => Some(pose),
                _ => None,
            };
            let task_start = generator.as_ref().map(|(g, _, _)| g.nominal()[0]);
            let path_ok = match request.goal {
                MotionGoal::Path { path_id, .. } => io.take_path(active_path, path_id),
                _ => true,
            };
            match (start, *measured) {
                _ if !path_ok => {
                    io.board()
                        .set(request.id, MotionState::Failed, ErrorCode::Internal);
                    *active = None;
                }
                (Some(start), Some(q_now)) => {
                    let first = first_pose(active_path);
                    let (motion, mut goal) = plan(
                        model, &request, &start, &q_now, now, limits, task_start, &first,
                    );
                    if matches!(request.goal, MotionGoal::Path { .. }) {
                        // Arrival is at the path's end.
                        goal = last_pose(active_path);
                    }
                    io.board().set_goal(&goal.translation.vector);
                    io.board()
                        .set(request.id, MotionState::Moving, ErrorCode::Ok);
                    *active = Some(ActiveMotion {
                        id: request.id,
                        request,
                        motion,
                        goal,
                        state: MotionState::Moving,
                        need_replan: false,
                        // SYNC: Relaxed, see `Shared::faults`.
                        faults_at_start: fault_word >> 8,
                        task_running: false,
                        path_start_ns: None,
                        path_end_ns: None,
                    });
                }
                _ => io
                    .board()
                    .set(request.id, MotionState::Failed, ErrorCode::NotReady),
            }
        }
    }

    /// Advance: the active motion through the IK loop's mode and faults,
    /// the perception watchdog, a re-plan, the speed scale, then its
    /// sample for `now` (the task pipeline's step, a path's playback).
    /// Returns the sample to send and the camera frame it reflects, or
    /// `None` when no setpoint goes out this cycle.
    fn advance(
        &mut self,
        now: u64,
        io: &mut impl TaskIo,
        mode: DaemonMode,
        fault_word: u64,
        speed_scale: f64,
        measured_pose: Option<Isometry3<f64>>,
    ) -> Option<(MotionSample, u64)> {
        let Self {
            model,
            config: t,
            limits,
            period_ns,
            measured,
            active,
            last_setpoint,
            seq,
            generator,
            perception,
            warned_task_heap,
            active_path,
            ..
        } = self;
        let model = &*model;
        let limits = &*limits;
        let period_ns = *period_ns;
        let n = model.joint_count();
        let a = active.as_mut()?;
        let fault =
            (a.state == MotionState::Moving && fault_word >> 8 > a.faults_at_start).then(|| {
                ErrorCode::from_u32((fault_word & 0xff) as u32).unwrap_or(ErrorCode::Internal)
            });
        let mode = if fault.is_some() {
            DaemonMode::FaultHold
        } else {
            mode
        };
        match mode {
            DaemonMode::EStop | DaemonMode::FaultHold => {
                if a.state == MotionState::Moving {
                    let why = match (mode, fault) {
                        (DaemonMode::EStop, _) => ErrorCode::Cancelled,
                        (_, Some(code)) => code,
                        _ => ErrorCode::JointStateStale,
                    };
                    io.board().set(a.id, MotionState::Failed, why);
                }
                *active = None;
                *last_setpoint = None;
                return None;
            }
            DaemonMode::Hold | DaemonMode::Starting => {
                if (a.task_running || a.path_start_ns.is_some()) && a.state == MotionState::Moving {
                    // The pipeline follows time along its nominal; it is
                    // not paused: a held task ends here.
                    io.board()
                        .set(a.id, MotionState::Failed, ErrorCode::Cancelled);
                    *active = None;
                    return None;
                }
                a.need_replan = true;
                return None;
            }
            DaemonMode::Idle | DaemonMode::Tracking => {}
        }
        // A task plans around obstacles it sees: once the newest frame
        // is older than the bound (or none came), it does not go on
        // blind. A protective stop: the IK loop stops and holds until
        // an explicit resume.
        if matches!(a.request.goal, MotionGoal::Task)
            && a.state == MotionState::Moving
            && !perception.fresh(now)
        {
            io.board()
                .set(a.id, MotionState::Failed, ErrorCode::PerceptionStale);
            // The IK loop takes the stop whatever the pose; it carries
            // the last one for readers of the stream.
            let pose = last_setpoint
                .map(|(_, p)| p)
                .or(measured_pose)
                .unwrap_or_else(Isometry3::identity);
            let (p, quat) = pose_to_arrays(&pose);
            *seq += 1;
            let stop = TaskSetpoint {
                stamp_ns: now,
                seq: *seq,
                motion_id: a.id,
                valid_for_ns: period_ns,
                base_p_ee_m: p,
                base_quat_ee_xyzw: quat,
                joint_count: n as u32,
                flags: setpoint_flags::PERCEPTION_STALE,
                ..TaskSetpoint::default()
            };
            io.send_setpoint(&stop);
            *active = None;
            *last_setpoint = None;
            return None;
        }
        if a.need_replan {
            if let (Some(start), Some(q_now)) = (measured_pose, *measured) {
                let task_start = generator.as_ref().map(|(g, _, _)| g.nominal()[0]);
                let first = first_pose(active_path);
                let (motion, _) = plan(
                    model, &a.request, &start, &q_now, now, limits, task_start, &first,
                );
                a.motion = motion;
                a.need_replan = false;
            } else {
                return None;
            }
        }
        if speed_scale < 1.0 && a.state == MotionState::Moving {
            let lag_ns = ((1.0 - speed_scale) * period_ns as f64) as u64;
            a.motion.delay(lag_ns);
            if let Some(t0) = a.path_start_ns.as_mut() {
                *t0 = t0.saturating_add(lag_ns);
            }
            if let Some(t1) = a.path_end_ns.as_mut() {
                *t1 = t1.saturating_add(lag_ns);
            }
        }
        if let Some((g, _, _)) = generator.as_mut() {
            g.set_progress_scale(speed_scale);
        }
        let mut sample = a.motion.sample(model, now);
        if matches!(a.request.goal, MotionGoal::Path { .. }) {
            match a.path_start_ns {
                None => {
                    let first = first_pose(active_path);
                    let there = measured_pose.is_some_and(|p| {
                        safety::position_error_m(&p.translation.vector, &first.translation.vector)
                            <= PATH_START_TOLERANCE_M
                            && safety::orientation_error_rad(&p.rotation, &first.rotation)
                                <= PATH_START_TOLERANCE_RAD
                    });
                    if sample.finished && there {
                        a.path_start_ns = Some(now);
                        let duration_s = crate::tgp::path::path_duration_s(active_path);
                        a.path_end_ns = Some(now.saturating_add((duration_s * 1e9) as u64));
                    } else if sample.finished
                        && a.state == MotionState::Moving
                        && now
                            > a.motion_end_ns()
                                .saturating_add((t.arrival_timeout_s * 1e9) as u64)
                    {
                        a.state = MotionState::Failed;
                        io.board()
                            .set(a.id, MotionState::Failed, ErrorCode::Unreachable);
                    }
                    // Approaching: the path's end is not reached yet.
                    sample.finished = false;
                }
                Some(t0) => {
                    // Counted like the pipeline's step
                    // (tests/daemon/path_playback_alloc.rs: never the heap).
                    let ps = count_allocations_in(|| {
                        crate::tgp::path::sample_path(
                            active_path,
                            now.saturating_sub(t0) as f64 * 1e-9,
                        )
                    });
                    sample.base_t_ee = ps.base_t_ee;
                    sample.base_v_ee_m_s = ps.base_v_ee_m_s;
                    sample.base_w_ee_rad_s = ps.base_w_ee_rad_s;
                    sample.finished = ps.finished;
                }
            }
        }
        // The camera frame the setpoint reflects (task pipeline only).
        let mut source_frame_stamp_ns = 0;
        if matches!(a.request.goal, MotionGoal::Task)
            && let Some((g, start_tol, _)) = generator.as_mut()
        {
            if !a.task_running
                && sample.finished
                && let Some(pose) = measured_pose
                && (pose.translation.vector - g.nominal()[0]).norm() <= *start_tol
                && g.start(now, pose.translation.vector).is_ok()
            {
                a.task_running = true;
            }
            if a.task_running {
                let out = count_allocations_in(|| g.step(now));
                let heap = task_step_heap_allocations();
                if heap != *warned_task_heap {
                    // Rare by construction (tests/task_step_alloc.rs);
                    // logged once per new count, outside the step.
                    let bytes = last_task_step_heap_allocation().map_or(0, |(_, b)| b);
                    tracing::error!(
                        "task steps reached the heap: {heap} allocation(s) so far, the newest {bytes} bytes"
                    );
                    *warned_task_heap = heap;
                }
                source_frame_stamp_ns = g.fused_frame_stamp_ns();
                sample.base_t_ee = Isometry3::from_parts(out.base_p_ee_m.into(), a.goal.rotation);
                sample.base_v_ee_m_s = out.base_v_ee_m_s;
                sample.base_w_ee_rad_s = Vector3::zeros();
                // Keep the posture the approach ended with.
                sample.posture_rad = a.motion.sample(model, now).posture_rad;
                let end = *g.nominal().last().unwrap_or(&out.base_p_ee_m);
                sample.finished = out.status == TaskStatus::Finished;
                // Arrival at the end of the task: the goal is the last
                // nominal point.
                a.goal = Isometry3::from_parts(end.into(), a.goal.rotation);
                if sample.finished {
                    io.board().set_goal(&end);
                }
            }
        }
        Some((sample, source_frame_stamp_ns))
    }

    /// Emit: the setpoint of `sample`, then the motion's arrival (or its
    /// timeout) against the measured pose.
    fn emit(
        &mut self,
        now: u64,
        io: &mut impl TaskIo,
        sample: &MotionSample,
        source_frame_stamp_ns: u64,
        measured_pose: Option<Isometry3<f64>>,
    ) {
        let Self {
            model,
            config: t,
            period_ns,
            measured,
            active,
            last_setpoint,
            seq,
            ..
        } = self;
        let model = &*model;
        let period_ns = *period_ns;
        let n = model.joint_count();
        let Some(a) = active.as_mut() else {
            return;
        };
        let (p, quat) = pose_to_arrays(&sample.base_t_ee);
        *seq += 1;
        let mut sp = TaskSetpoint {
            stamp_ns: now,
            seq: *seq,
            motion_id: a.id,
            // One missed task cycle is bridged by extrapolation, then the
            // IK holds the last pose.
            valid_for_ns: period_ns * 5 / 2,
            base_p_ee_m: p,
            base_quat_ee_xyzw: quat,
            base_v_ee_m_s: sample.base_v_ee_m_s.into(),
            base_w_ee_rad_s: sample.base_w_ee_rad_s.into(),
            q_posture_rad: [0.0; MAX_JOINTS],
            joint_count: n as u32,
            flags: if sample.finished {
                setpoint_flags::FINAL
            } else {
                0
            },
            source_frame_stamp_ns,
        };
        if let Some(q) = sample.posture_rad {
            sp.q_posture_rad.copy_from_slice(q.as_slice());
            sp.flags |= setpoint_flags::POSTURE_VALID;
        }
        if io.send_setpoint(&sp) {
            *last_setpoint = Some((now, sample.base_t_ee));
        }
        if let Some(pose) = measured_pose {
            let pe = safety::position_error_m(&pose.translation.vector, &a.goal.translation.vector);
            let oe = safety::orientation_error_rad(&pose.rotation, &a.goal.rotation);
            io.board().set_errors(pe, oe);
            // A joint goal also needs the posture (the null space) to arrive.
            let joints_there = match (a.request.goal, *measured) {
                (MotionGoal::Joint { q_rad }, Some(q)) => {
                    (q - q_rad).amax() <= t.arrival_joint_tolerance_rad
                }
                _ => true,
            };
            if a.state == MotionState::Moving && sample.finished {
                if pe <= t.arrival_position_tolerance_m
                    && oe <= t.arrival_orientation_tolerance_rad
                    && joints_there
                {
                    a.state = MotionState::Arrived;
                    io.board().set(a.id, MotionState::Arrived, ErrorCode::Ok);
                } else if now
                    > a.motion_end_ns()
                        .saturating_add((t.arrival_timeout_s * 1e9) as u64)
                {
                    a.state = MotionState::Failed;
                    io.board()
                        .set(a.id, MotionState::Failed, ErrorCode::Unreachable);
                }
            }
        }
    }

    /// The MPC's plan of this cycle while a task runs (viewers, recorders).
    fn publish_plan(&mut self, now: u64, io: &mut impl TaskIo) {
        let Self {
            generator,
            active,
            plan,
            period_ns,
            ..
        } = self;
        let (Some(a), Some((g, _, _))) = (active.as_ref(), generator.as_ref()) else {
            return;
        };
        if !a.task_running {
            return;
        }
        let (points, solved) = g.plan();
        let n = points.len().min(shm_schemas::MAX_PLAN_POINTS);
        if n == 0 {
            return;
        }
        for (i, p) in points[..n].iter().enumerate() {
            plan.base_p_m[3 * i..3 * i + 3].copy_from_slice(p.as_slice());
        }
        plan.stamp_ns = now;
        plan.seq += 1;
        plan.motion_id = a.id;
        plan.step_ns = *period_ns;
        plan.point_count = n as u32;
        plan.flags = if solved {
            shm_schemas::plan_flags::SOLVED
        } else {
            0
        };
        io.send_plan(plan);
    }

    /// The tracks, every cycle, for the IK loop's separation monitor
    /// (between tasks too: a person may come near any motion).
    fn publish_tracks(&mut self, now: u64, io: &mut impl TaskIo) {
        let Self {
            generator, tracks, ..
        } = self;
        if let Some((g, _, _)) = generator.as_mut() {
            g.track(now);
            g.fill_tracks(tracks);
            tracks.seq += 1;
            io.send_tracks(tracks);
        }
    }
}

/// How fresh the task loop's obstacle knowledge is: the newest camera
/// frame fused, frames lost between those seen, frames too old on arrival.
///
/// Pure; every method is real-time (no allocation).
#[derive(Debug, Clone, Copy)]
pub struct PerceptionWatch {
    max_age_ns: u64,
    newest_stamp_ns: Option<u64>,
    last_seq: Option<u64>,
    /// Frames missing between those that arrived (a `seq` gap).
    pub frames_missed: u64,
    /// Frames older than the bound on arrival (not fused).
    pub frames_late: u64,
    /// Frames the pipeline took.
    pub frames_fused: u64,
}

impl PerceptionWatch {
    /// A watch that calls frames older than `max_age_ns` stale.
    pub fn new(max_age_ns: u64) -> Self {
        Self {
            max_age_ns,
            newest_stamp_ns: None,
            last_seq: None,
            frames_missed: 0,
            frames_late: 0,
            frames_fused: 0,
        }
    }

    /// A frame arrived at `now_ns`; false if it is already too old to use.
    pub fn arrived(&mut self, header: &CameraFrameHeader, now_ns: u64) -> bool {
        // The seq is the camera's: saturating, a peer's value never panics.
        if let Some(last) = self.last_seq
            && header.seq > last
        {
            self.frames_missed = self.frames_missed.saturating_add(header.seq - last - 1);
        }
        self.last_seq = Some(self.last_seq.map_or(header.seq, |l| l.max(header.seq)));
        // Too old, or stamped so far ahead that the camera's clock cannot
        // be trusted (a frame from the future would look fresh forever).
        if now_ns.saturating_sub(header.stamp_ns) > self.max_age_ns
            || header.stamp_ns > now_ns.saturating_add(self.max_age_ns)
        {
            self.frames_late = self.frames_late.saturating_add(1);
            return false;
        }
        true
    }

    /// The pipeline took the frame at `now_ns` (the tracker refuses one
    /// that is not newer than the last). Its age counts from its stamp, but
    /// never from later than its arrival.
    pub fn fused(&mut self, header: &CameraFrameHeader, now_ns: u64) {
        let stamp = header.stamp_ns.min(now_ns);
        self.newest_stamp_ns = Some(self.newest_stamp_ns.unwrap_or(0).max(stamp));
        self.frames_fused = self.frames_fused.saturating_add(1);
    }

    /// Age of the newest fused frame at `now_ns` (`None`: none yet).
    pub fn age_ns(&self, now_ns: u64) -> Option<u64> {
        self.newest_stamp_ns.map(|t| now_ns.saturating_sub(t))
    }

    /// Whether a task may plan on what it knows at `now_ns`.
    pub fn fresh(&self, now_ns: u64) -> bool {
        self.age_ns(now_ns).is_some_and(|a| a <= self.max_age_ns)
    }
}

/// The task pipeline of the task thread: generator, start tolerance (m) and
/// the model-swap scratch.
type Pipeline = (TaskGenerator, f64, ModelScratch);

/// The model hand-off at a task-cycle boundary. Takes the newest model that
/// arrived since the last cycle (an older unread one is dropped): refused at
/// once if invalid; if valid, adopted now when no task runs, else kept
/// pending (a newer valid one replaces it). A pending model is adopted at
/// the first boundary with no task running. Returns whether `report`
/// changed.
///
/// # Real-time
/// Soft-RT (task thread): no allocation on the common paths (a model
/// copied into `pending`, a nominal swapped). Allocates when new obstacle
/// terms rebuild the MPC (between tasks only) and formats one log line per
/// outcome (rare).
fn handle_models(
    io: &mut impl TaskIo,
    pipeline: &mut Option<Pipeline>,
    pending: &mut TaskModel,
    report: &mut ModelReport,
    task_busy: bool,
) -> bool {
    let mut changed = false;
    io.with_newest_model(|m| {
        changed = true;
        let Some((g, _, scratch)) = pipeline.as_mut() else {
            report.reject(m.model_id, &ModelError::NoPipeline);
            tracing::warn!(
                "task model {} rejected: {}",
                m.model_id,
                ModelError::NoPipeline
            );
            return;
        };
        // Versions only move forward: a learner that restarts, or a stale
        // sample, cannot take an older model back into use.
        let newest = report.active_id.max(report.pending_id);
        let checked = if m.model_id != 0 && m.model_id <= newest {
            Err(ModelError::NotNewer {
                id: m.model_id,
                newest,
            })
        } else {
            g.validate_model(m)
        };
        if let Err(e) = checked {
            report.reject(m.model_id, &e);
            tracing::warn!(
                "task model {} rejected: {e}; model {} stays in use",
                m.model_id,
                report.active_id
            );
            return;
        }
        if report.pending_id != 0 {
            tracing::info!(
                "task model {} supersedes pending model {}",
                m.model_id,
                report.pending_id
            );
            report.pending_id = 0;
        }
        if task_busy {
            *pending = *m;
            report.pending_id = m.model_id;
            tracing::info!(
                "task model {} is valid; adopted when the running task ends",
                m.model_id
            );
        } else {
            adopt_model(g, scratch, m, report);
        }
    });
    if report.pending_id != 0
        && !task_busy
        && let Some((g, _, scratch)) = pipeline.as_mut()
    {
        report.pending_id = 0;
        adopt_model(g, scratch, pending, report);
        changed = true;
    }
    changed
}

fn adopt_model(
    g: &mut TaskGenerator,
    scratch: &mut ModelScratch,
    m: &TaskModel,
    report: &mut ModelReport,
) {
    let t0 = monotonic_ns();
    match g.try_replace_model(m, scratch) {
        Ok(()) => {
            report.active_id = m.model_id;
            report.adopted += 1;
            for (k, w0) in scratch.raised_weights().iter().enumerate() {
                if let Some(w0) = w0 {
                    tracing::info!(
                        "task model {}: class {k}'s weight raised from {w0:.2} to {:.2} to keep the required clearance (task.min_clearance_margin_m, [ssm])",
                        m.model_id,
                        scratch.classes()[k].weight
                    );
                }
            }
            tracing::info!(
                "task model {} adopted: {} points ({:.1} s), {} obstacle classes{}, in {} us",
                m.model_id,
                m.point_count,
                m.point_count as f64 * m.period_ns as f64 * 1e-9,
                m.class_count,
                if scratch.mpc_rebuilt() {
                    " (new terms: MPC rebuilt)"
                } else {
                    ""
                },
                (monotonic_ns() - t0) / 1000
            );
        }
        Err(e) => {
            report.reject(m.model_id, &e);
            tracing::warn!(
                "task model {} rejected: {e}; model {} stays in use",
                m.model_id,
                report.active_id
            );
        }
    }
}

impl ActiveMotion {
    /// When the motion's reference ends: a path's last pose once it
    /// plays, else the min-jerk motion's end (the arrival timeout counts
    /// from here).
    fn motion_end_ns(&self) -> u64 {
        self.path_end_ns
            .unwrap_or_else(|| self.motion.start_ns() + (self.motion.duration_s() * 1e9) as u64)
    }
}

fn first_pose(path: &PosePath) -> Isometry3<f64> {
    crate::tgp::path::pose_isometry(&path.poses[0])
}

fn last_pose(path: &PosePath) -> Isometry3<f64> {
    let poses = path.poses_in_use();
    poses
        .last()
        .map_or_else(|| first_pose(path), crate::tgp::path::pose_isometry)
}

/// The min-jerk motion to the goal (for a task or a path: to its start)
/// and the goal.
#[allow(clippy::too_many_arguments)]
fn plan(
    model: &RobotModel,
    request: &MotionRequest,
    start: &Isometry3<f64>,
    q_now: &JointVector,
    now_ns: u64,
    limits: &MotionLimits,
    task_start_m: Option<Vector3<f64>>,
    path_start: &Isometry3<f64>,
) -> (MinJerkMotion, Isometry3<f64>) {
    match request.goal {
        MotionGoal::Path { posture_rad, .. } => {
            let m = MinJerkMotion::cartesian(
                start,
                path_start,
                now_ns,
                limits,
                request.speed_m_s,
                Some(posture_rad),
            );
            (m, *path_start)
        }
        MotionGoal::Task => {
            // Approach the task's start keeping the current orientation.
            let p = task_start_m.unwrap_or(start.translation.vector);
            let goal = Isometry3::from_parts(p.into(), start.rotation);
            // The null space keeps the arm's current posture: a jump of the
            // posture reference would be a jump of joint velocity.
            let m = MinJerkMotion::cartesian(
                start,
                &goal,
                now_ns,
                limits,
                request.speed_m_s,
                Some(*q_now),
            );
            (m, goal)
        }
        MotionGoal::Cartesian {
            position_m,
            orientation,
            posture_rad,
        } => {
            let goal =
                Isometry3::from_parts(position_m.into(), orientation.unwrap_or(start.rotation));
            let m = MinJerkMotion::cartesian(
                start,
                &goal,
                now_ns,
                limits,
                request.speed_m_s,
                Some(posture_rad),
            );
            (m, goal)
        }
        MotionGoal::Joint { q_rad } => {
            let m = MinJerkMotion::joint(model, q_now, &q_rad, now_ns, limits);
            (m, model.fk(&q_rad))
        }
    }
}

/// Writes a motion request into a cycle trace (the newest of a cycle
/// overwrites older ones: those were cancelled unseen).
///
/// # Real-time
/// No allocation.
pub fn trace_motion(trace: &mut TaskCycleTrace, r: &MotionRequest) {
    trace.motion_requests += 1;
    trace.flags |= trace_flags::HAS_MOTION;
    trace.flags &= !(trace_flags::MOTION_HAS_ORIENTATION | trace_flags::MOTION_HAS_SPEED);
    trace.motion_id = r.id;
    trace.motion_speed_m_s = r.speed_m_s.unwrap_or(0.0);
    if r.speed_m_s.is_some() {
        trace.flags |= trace_flags::MOTION_HAS_SPEED;
    }
    trace.motion_path_id = 0;
    trace.motion_position_m = [0.0; 3];
    trace.motion_quat_xyzw = [0.0, 0.0, 0.0, 1.0];
    trace.motion_q_rad = [0.0; MAX_JOINTS];
    match r.goal {
        MotionGoal::Cartesian {
            position_m,
            orientation,
            posture_rad,
        } => {
            trace.motion_kind = traced_motion::CARTESIAN;
            trace.motion_position_m = position_m.into();
            if let Some(o) = orientation {
                trace.motion_quat_xyzw = [o.i, o.j, o.k, o.w];
                trace.flags |= trace_flags::MOTION_HAS_ORIENTATION;
            }
            trace.motion_q_rad = posture_rad.into();
        }
        MotionGoal::Joint { q_rad } => {
            trace.motion_kind = traced_motion::JOINT;
            trace.motion_q_rad = q_rad.into();
        }
        MotionGoal::Task => trace.motion_kind = traced_motion::TASK,
        MotionGoal::Path {
            path_id,
            posture_rad,
        } => {
            trace.motion_kind = traced_motion::PATH;
            trace.motion_path_id = path_id;
            trace.motion_q_rad = posture_rad.into();
        }
    }
}

/// The motion request a cycle trace carries (`None`: none, an unknown kind,
/// or a non-finite value: the daemon only ever traces validated requests).
pub fn motion_from_trace(trace: &TaskCycleTrace) -> Option<MotionRequest> {
    if trace.flags & trace_flags::HAS_MOTION == 0 {
        return None;
    }
    let finite = trace.motion_speed_m_s.is_finite()
        && trace.motion_position_m.iter().all(|v| v.is_finite())
        && trace.motion_quat_xyzw.iter().all(|v| v.is_finite())
        && trace.motion_q_rad.iter().all(|v| v.is_finite());
    if !finite {
        return None;
    }
    let q = JointVector::from(trace.motion_q_rad);
    let goal = match trace.motion_kind {
        traced_motion::CARTESIAN => MotionGoal::Cartesian {
            position_m: Vector3::from(trace.motion_position_m),
            orientation: (trace.flags & trace_flags::MOTION_HAS_ORIENTATION != 0).then(|| {
                let [x, y, z, w] = trace.motion_quat_xyzw;
                // The exact quaternion the daemon held (already unit).
                nalgebra::Unit::new_unchecked(nalgebra::Quaternion::new(w, x, y, z))
            }),
            posture_rad: q,
        },
        traced_motion::JOINT => MotionGoal::Joint { q_rad: q },
        traced_motion::TASK => MotionGoal::Task,
        traced_motion::PATH => MotionGoal::Path {
            path_id: trace.motion_path_id,
            posture_rad: q,
        },
        _ => return None,
    };
    Some(MotionRequest {
        id: trace.motion_id,
        goal,
        speed_m_s: (trace.flags & trace_flags::MOTION_HAS_SPEED != 0)
            .then_some(trace.motion_speed_m_s),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn frame(seq: u64, stamp_ns: u64) -> CameraFrameHeader {
        CameraFrameHeader {
            seq,
            stamp_ns,
            ..CameraFrameHeader::default()
        }
    }

    #[test]
    fn perception_is_fresh_only_on_frames_no_older_than_the_bound_and_never_from_the_future() {
        const MS: u64 = 1_000_000;
        let mut w = PerceptionWatch::new(120 * MS);
        assert!(!w.fresh(1_000 * MS), "no frame yet");
        let f = frame(1, 990 * MS);
        assert!(w.arrived(&f, 1_000 * MS));
        w.fused(&f, 1_000 * MS);
        assert!(w.fresh(1_100 * MS));
        assert!(!w.fresh(1_111 * MS), "121 ms old");
        // Lost frames are counted; a frame already too old is not used.
        assert!(!w.arrived(&frame(5, 800 * MS), 1_000 * MS));
        assert_eq!((w.frames_missed, w.frames_late), (3, 1));
        // A camera clock 1 s ahead: refused, so frames that stop cannot
        // look fresh forever; one slightly ahead counts from its arrival.
        assert!(!w.arrived(&frame(6, 2_000 * MS), 1_000 * MS));
        let ahead = frame(7, 1_010 * MS);
        assert!(w.arrived(&ahead, 1_000 * MS));
        w.fused(&ahead, 1_000 * MS);
        assert_eq!(w.age_ns(1_000 * MS), Some(0));
        assert!(!w.fresh(1_121 * MS));
        // A peer's extreme seq values never panic.
        assert!(w.arrived(&frame(u64::MAX, 1_000 * MS), 1_000 * MS));
        assert!(w.arrived(&frame(0, 1_000 * MS), 1_000 * MS));
    }

    fn q(v: f64) -> JointVector {
        JointVector::from_fn(|i, _| v + i as f64 * 0.1)
    }

    fn same(a: &MotionRequest, b: &MotionRequest) -> bool {
        // MotionGoal has no PartialEq (nalgebra types inside): compare the
        // debug forms, which print every field exactly.
        format!("{a:?}") == format!("{b:?}")
    }

    #[test]
    fn every_motion_request_survives_its_trace_exactly() {
        let turn = UnitQuaternion::from_euler_angles(0.3, -1.2, 2.9);
        let requests = [
            MotionRequest {
                id: 7,
                goal: MotionGoal::Cartesian {
                    position_m: Vector3::new(0.4, -0.1, 0.45),
                    orientation: Some(turn),
                    posture_rad: q(0.25),
                },
                speed_m_s: Some(0.3),
            },
            MotionRequest {
                id: 8,
                goal: MotionGoal::Cartesian {
                    position_m: Vector3::new(0.5, 0.2, 0.3),
                    orientation: None,
                    posture_rad: q(-0.5),
                },
                speed_m_s: None,
            },
            MotionRequest {
                id: 9,
                goal: MotionGoal::Joint { q_rad: q(0.1) },
                speed_m_s: None,
            },
            MotionRequest {
                id: 10,
                goal: MotionGoal::Task,
                speed_m_s: Some(0.2),
            },
            MotionRequest {
                id: 11,
                goal: MotionGoal::Path {
                    path_id: 0xdead_beef,
                    posture_rad: q(1.0),
                },
                speed_m_s: None,
            },
        ];
        let mut trace = TaskCycleTrace::default();
        assert!(motion_from_trace(&trace).is_none());
        for (k, r) in requests.iter().enumerate() {
            trace_motion(&mut trace, r);
            assert_eq!(trace.motion_requests, k as u32 + 1);
            let back = motion_from_trace(&trace).unwrap();
            assert!(same(r, &back), "{r:?} came back as {back:?}");
        }
        trace.motion_q_rad[3] = f64::NAN;
        assert!(motion_from_trace(&trace).is_none(), "a non-finite value");
        trace.motion_q_rad[3] = 0.0;
        assert!(motion_from_trace(&trace).is_some());
        trace.motion_kind = 99;
        assert!(motion_from_trace(&trace).is_none(), "an unknown kind");
    }
}
