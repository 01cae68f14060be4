//! The daemon's three threads and the lock-free handoffs between them.
//!
//! ```text
//!  non-RT (main)  --ModeRequest-->  IK (hard RT, 250 Hz)  --CycleSample-->  non-RT
//!  non-RT         --MotionRequest-> task (soft RT, 50 Hz) --MotionBoard-->  non-RT
//!  task  --TaskSetpoint (iceoryx2)--> IK --JointCommand (iceoryx2)--> servo
//!  learner / CLI --TaskModel (iceoryx2)--> task --ModelBoard (seqlock)--> non-RT
//! ```
//!
//! Handoffs are bounded crossbeam `ArrayQueue`s (never grow; a full queue
//! drops and counts) and atomics; nothing here blocks the IK thread.
//!
//! Camera stamps ride along the data: the task thread puts the generator's
//! `fused_frame_stamp_ns` into each pipeline setpoint
//! (`TaskSetpoint::source_frame_stamp_ns`), the IK loop copies it into the
//! command it computes from that setpoint (the `e2e` bench measures it).
//!
//! Task models are checked by the task thread at the start of a cycle
//! (non-blocking, the newest one only), validated at once, adopted at that
//! boundary when no task runs and otherwise kept pending until the task
//! ends (`handle_models`); the outcome reaches the status through
//! [`ModelBoard`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use crossbeam::queue::ArrayQueue;
use shm_schemas::{
    CameraFrameHeader, CommandRequest, CommandResponse, DaemonMode, DaemonStatus, ErrorCode,
    IkCycleTrace, JointCommand, JointState, ObstacleTracks, PosePath, TaskCycleTrace, TaskModel,
    TaskSetpoint, safety_flags, trace_flags,
};

use crate::bus::{self, BusConfig, IkPorts, ServicePorts, TaskPorts};
use crate::command_check::{self, Decision, RequestContext};
use crate::config::DaemonConfig;
use crate::handoff::{
    CycleSample, ModelBoard, ModelReport, MotionBoard, MotionGoal, MotionRequest, TaskCycleSample,
};
use crate::ik_cycle::{FaultWord, IkIo, IkPhase, run_cycle};
use crate::ik_loop::{IkLoop, IkLoopConfig};
use crate::robot::{JointVector, RobotModel, pose_to_arrays};
use crate::rt::alloc_counter::{
    claim_rt_pool, claim_task_pool, count_allocations_in, last_step_heap_allocation,
    set_step_phase, step_heap_allocations,
};
use crate::rt::stats::LatencyHistogram;
use crate::rt::{PeriodicClock, RtConfig, monotonic_ns};
use crate::safety::{self, ModeRequest};
use crate::task_loop::{TaskIo, TaskLoop, trace_motion};
use crate::tgp::pipeline::TaskConfig;

/// Everything the threads share.
pub struct Shared {
    /// Set by the signal handler or a fatal error: all threads stop.
    pub stop: AtomicBool,
    /// The IK thread's mode, for the other threads.
    pub ik_mode: AtomicU32,
    /// The IK thread runs under SCHED_FIFO.
    pub ik_rt_ok: AtomicBool,
    /// Faults so far, `count << 8 | ErrorCode` of the newest (IK thread ->
    /// task thread): a motion that saw one fails with that code even if the
    /// hold it caused was too brief for the task loop to observe.
    pub faults: AtomicU64,
    /// The task thread has a task-generation pipeline (RunTask possible).
    pub task_available: AtomicBool,
    /// The separation monitor's newest speed scale (f64 bits; IK thread ->
    /// task thread, which slows its references to match).
    pub speed_scale_bits: AtomicU64,
    mode_requests: ArrayQueue<(u64, ModeRequest)>,
    mode_replies: ArrayQueue<(u64, Result<(), ErrorCode>)>,
    cycles: ArrayQueue<CycleSample>,
    task_cycles: ArrayQueue<TaskCycleSample>,
    dropped_cycle_samples: AtomicU64,
    motions: ArrayQueue<MotionRequest>,
    /// Validated paths (non-RT -> task thread), pushed before their
    /// `MotionRequest`.
    paths: ArrayQueue<Box<PosePath>>,
    /// Path buffers the task thread is done with (task -> non-RT thread,
    /// which reuses or drops them: the task thread never frees memory).
    free_paths: ArrayQueue<Box<PosePath>>,
    board: MotionBoard,
    /// Task-model outcomes (task thread -> status).
    pub models: ModelBoard,
}

impl Shared {
    /// Preallocated queues (allocates; before the threads start).
    pub fn new() -> Arc<Self> {
        Arc::new(Self {
            stop: AtomicBool::new(false),
            ik_mode: AtomicU32::new(DaemonMode::Starting as u32),
            ik_rt_ok: AtomicBool::new(false),
            faults: AtomicU64::new(0),
            task_available: AtomicBool::new(false),
            speed_scale_bits: AtomicU64::new(1.0f64.to_bits()),
            mode_requests: ArrayQueue::new(16),
            mode_replies: ArrayQueue::new(16),
            cycles: ArrayQueue::new(4096),
            task_cycles: ArrayQueue::new(1024),
            dropped_cycle_samples: AtomicU64::new(0),
            motions: ArrayQueue::new(16),
            // At most 1 active + 2 queued + 1 in hand exist (the non-RT
            // thread allocates one only when none is free), so `free_paths`
            // never fills.
            paths: ArrayQueue::new(2),
            free_paths: ArrayQueue::new(8),
            board: MotionBoard::default(),
            models: ModelBoard::default(),
        })
    }

    /// Queues a mode request for the IK thread's next cycle (the service
    /// thread's path; a bench stands in for it). False when the queue is
    /// full.
    pub fn push_mode_request(&self, id: u64, request: ModeRequest) -> bool {
        self.mode_requests.push((id, request)).is_ok()
    }

    /// The IK thread's next answer to a queued mode request.
    pub fn pop_mode_reply(&self) -> Option<(u64, Result<(), ErrorCode>)> {
        self.mode_replies.pop()
    }

    /// The IK thread's mode.
    pub fn mode(&self) -> DaemonMode {
        // SYNC: Acquire pairs with the IK thread's Release store of its mode.
        DaemonMode::from_u32(self.ik_mode.load(Ordering::Acquire)).unwrap_or(DaemonMode::Starting)
    }

    fn stopping(&self) -> bool {
        // SYNC: Relaxed: a flag polled every cycle; no data is published with it.
        self.stop.load(Ordering::Relaxed)
    }
}

/// A fatal start-up failure of a thread.
#[derive(Debug, thiserror::Error)]
pub enum ThreadError {
    /// Bus ports could not be opened.
    #[error("{thread} thread: {source}")]
    Bus {
        /// Which thread.
        thread: &'static str,
        /// The bus error.
        source: bus::BusError,
    },
    /// A thread could not be started.
    #[error("cannot start the {thread} thread: {reason}")]
    Spawn {
        /// Which thread.
        thread: &'static str,
        /// The OS error.
        reason: String,
    },
    /// A thread panicked (a defect: please report it with the log).
    #[error("the {thread} thread panicked; the daemon stopped")]
    Panicked {
        /// Which thread.
        thread: &'static str,
    },
    /// The robot's body for the separation monitor cannot be built.
    #[error("ik thread: the robot's body for [ssm]: {reason}")]
    Body {
        /// Why.
        reason: String,
    },
    /// RT set-up was refused and `--require-rt` was given.
    #[error(
        "{thread} thread: real-time set-up refused ({reasons}); run as root or with CAP_SYS_NICE + RLIMIT_MEMLOCK, or drop --require-rt"
    )]
    Rt {
        /// Which thread.
        thread: &'static str,
        /// The refused steps.
        reasons: String,
    },
}

fn apply_rt(thread: &'static str, config: &RtConfig) -> Result<bool, ThreadError> {
    let (report, errors) = config.apply();
    if errors.is_empty() {
        return Ok(report.fifo);
    }
    let reasons = errors
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ");
    if config.require_rt {
        return Err(ThreadError::Rt { thread, reasons });
    }
    tracing::warn!(
        "!!! {thread} thread runs WITHOUT full real-time set-up: {reasons}. Timing will suffer; --require-rt makes this fatal."
    );
    Ok(report.fifo)
}

/// The IK cycle's [`IkIo`] on the bus: joint state and setpoints from
/// [`IkPorts`], mode requests from the service thread through [`Shared`].
/// The daemon's IK thread, the `ik-loop` bench and the allocation tests all
/// run [`run_cycle`] through it.
pub struct BusIkIo<'a> {
    ports: &'a IkPorts,
    shared: &'a Shared,
    /// Bus operations that failed so far.
    pub io_faults: u64,
    /// When each phase of the last cycle began (`monotonic_ns`), indexed by
    /// [`IkPhase`]; `None`: not timed (the daemon's default).
    pub phase_start_ns: Option<[u64; IkPhase::COUNT]>,
}

impl<'a> BusIkIo<'a> {
    /// The adapter over `ports` and `shared` (phases not timed).
    pub fn new(ports: &'a IkPorts, shared: &'a Shared) -> Self {
        Self {
            ports,
            shared,
            io_faults: 0,
            phase_start_ns: None,
        }
    }
}

impl IkIo for BusIkIo<'_> {
    fn enter(&mut self, phase: IkPhase) {
        set_step_phase(phase as u8);
        if let Some(t) = &mut self.phase_start_ns {
            t[phase as usize] = monotonic_ns();
        }
    }

    fn serve_mode_requests(&mut self, mut apply: impl FnMut(ModeRequest) -> Result<(), ErrorCode>) {
        while let Some((id, request)) = self.shared.mode_requests.pop() {
            // A full reply queue means nobody waits for these answers.
            let _ = self.shared.mode_replies.push((id, apply(request)));
        }
    }

    fn newest_joint_state(&mut self) -> Option<JointState> {
        self.ports.newest_joint_state().unwrap_or_else(|_| {
            self.io_faults += 1;
            None
        })
    }

    fn newest_setpoint(&mut self) -> Option<TaskSetpoint> {
        self.ports.newest_setpoint().unwrap_or_else(|_| {
            self.io_faults += 1;
            None
        })
    }

    fn with_newest_tracks(&mut self, f: impl FnOnce(&ObstacleTracks)) {
        if self.ports.with_newest_tracks(f).is_err() {
            self.io_faults += 1;
        }
    }

    fn send_command(&mut self, command: &JointCommand) {
        if self.ports.send_command(command).is_err() {
            self.io_faults += 1;
        }
        self.enter(IkPhase::NotifyCommand);
        if self.ports.notify_command().is_err() {
            self.io_faults += 1;
        }
    }

    fn send_trace(&mut self, trace: &IkCycleTrace) {
        if self.ports.send_trace(trace).is_err() {
            self.io_faults += 1;
        }
    }
}

/// Runs the IK thread until `shared.stop`.
pub fn run_ik_thread(
    model: &RobotModel,
    config: &DaemonConfig,
    bus_config: &BusConfig,
    rt_config: &RtConfig,
    shared: &Shared,
) -> Result<(), ThreadError> {
    let fifo = apply_rt("ik", rt_config)?;
    if !claim_rt_pool() {
        tracing::warn!(
            "the RT allocation pool is already claimed; IK-step allocations will reach the heap"
        );
    }
    // SYNC: Relaxed: informational flag for the status.
    shared.ik_rt_ok.store(fifo, Ordering::Relaxed);
    let ports = IkPorts::open(bus_config).map_err(|source| ThreadError::Bus {
        thread: "ik",
        source,
    })?;
    let period_ns = (1e9 / config.ik_loop.rate_hz).round() as u64;
    let loop_config = IkLoopConfig::from_daemon_config(config);
    let mut ik_loop = IkLoop::new(model, &loop_config).map_err(|e| ThreadError::Body {
        reason: e.to_string(),
    })?;
    let mut faults = FaultWord::default();
    let mut clock = PeriodicClock::new(period_ns);
    let mut io = BusIkIo::new(&ports, shared);
    let mut cycle = 0u64;
    while !shared.stopping() {
        let tick = clock.wait();
        let t0 = monotonic_ns();
        cycle += 1;
        // Peers joining or leaving are handled here, before the step: it
        // maps shared memory and allocates (only when a peer changed).
        if ports.maintain_connections().is_err() {
            io.io_faults += 1;
        }
        count_allocations_in(|| {
            let report = run_cycle(&mut ik_loop, &mut io, tick.woke_ns, cycle);
            io.enter(IkPhase::Report);
            if let Some(word) = faults.record(&report) {
                // SYNC: Relaxed: a counter compared by the task thread; no
                // data is published through it.
                shared.faults.store(word, Ordering::Relaxed);
            }
            // SYNC: Release pairs with `Shared::mode`.
            shared.ik_mode.store(report.mode as u32, Ordering::Release);
            // SYNC: Relaxed: a value on its own, no data published with it.
            shared
                .speed_scale_bits
                .store(report.ssm.scale.to_bits(), Ordering::Relaxed);
            let t1 = monotonic_ns();
            let sample = CycleSample {
                lateness_ns: tick.lateness_ns(),
                compute_ns: t1 - t0,
                skipped: tick.skipped,
                overrun: t1 > tick.deadline_ns + period_ns,
                report,
                io_faults: io.io_faults,
            };
            if shared.cycles.push(sample).is_err() {
                // SYNC: Relaxed: a statistic.
                shared.dropped_cycle_samples.fetch_add(1, Ordering::Relaxed);
            }
            io.enter(IkPhase::Other);
        });
    }
    Ok(())
}

/// The task thread's [`TaskIo`]: the bus and the daemon's queues, each
/// input written into the cycle's trace as it is served.
struct LiveTaskIo<'a> {
    ports: &'a TaskPorts,
    shared: &'a Shared,
    trace: TaskCycleTrace,
}

impl TaskIo for LiveTaskIo<'_> {
    fn for_each_camera_frame(&mut self, mut f: impl FnMut(&CameraFrameHeader, &[u8])) {
        let trace = &mut self.trace;
        let _ = self.ports.for_each_camera_frame(|header, pixels| {
            if trace.frame_count == 0 {
                trace.first_frame_seq = header.seq;
            } else if header.seq != trace.last_frame_seq.wrapping_add(1) {
                // A frame lost between two the daemon saw.
                trace.flags |= trace_flags::INCOMPLETE;
            }
            trace.last_frame_seq = header.seq;
            trace.frame_count += 1;
            f(header, pixels);
        });
    }

    fn newest_joint_state(&mut self) -> Option<JointState> {
        let s = self.ports.newest_joint_state().ok().flatten();
        if let Some(s) = &s {
            self.trace.joint_state_seq = s.seq;
            self.trace.flags |= trace_flags::HAS_JOINT_STATE;
        }
        s
    }

    fn with_newest_model(&mut self, f: impl FnOnce(&TaskModel)) {
        let trace = &mut self.trace;
        let _ = self.ports.with_newest_model(|m| {
            trace.model_seq = m.seq;
            trace.model_stamp_ns = m.stamp_ns;
            trace.flags |= trace_flags::HAS_MODEL;
            f(m);
        });
    }

    fn mode(&mut self) -> DaemonMode {
        let mode = self.shared.mode();
        self.trace.mode = mode as u32;
        mode
    }

    fn speed_scale(&mut self) -> f64 {
        // SYNC: Relaxed, see `Shared::speed_scale_bits`.
        let s = f64::from_bits(self.shared.speed_scale_bits.load(Ordering::Relaxed));
        self.trace.speed_scale = s;
        s
    }

    fn fault_word(&mut self) -> u64 {
        // SYNC: Relaxed, see `Shared::faults`.
        let w = self.shared.faults.load(Ordering::Relaxed);
        self.trace.fault_word = w;
        w
    }

    fn pop_motion(&mut self) -> Option<MotionRequest> {
        let r = self.shared.motions.pop()?;
        trace_motion(&mut self.trace, &r);
        Some(r)
    }

    fn take_path(&mut self, active: &mut Box<PosePath>, path_id: u64) -> bool {
        let found = take_path(self.shared, active, path_id);
        if found {
            self.trace.flags |= trace_flags::PATH_FOUND;
        }
        found
    }

    fn send_setpoint(&mut self, sp: &TaskSetpoint) -> bool {
        let ok = self.ports.send_setpoint(sp).is_ok();
        if ok {
            self.trace.output_seq = sp.seq;
            self.trace.flags |= trace_flags::HAS_OUTPUT;
        }
        ok
    }

    fn send_tracks(&mut self, tracks: &ObstacleTracks) {
        // A lost sample ages the IK loop's copy: its monitor stops the arm
        // if they stay lost.
        let _ = self.ports.send_tracks(tracks);
    }

    fn send_plan(&mut self, plan: &shm_schemas::MpcPlan) {
        // For viewers and recorders only: a lost one is a gap in a picture.
        let _ = self.ports.send_plan(plan);
    }

    fn board(&self) -> &MotionBoard {
        &self.shared.board
    }

    fn publish_models(&mut self, report: &ModelReport) {
        self.shared.models.publish(report);
    }
}

/// Takes the path `path_id` out of `shared.paths` into `active` (older
/// queued ones are recycled). Returns false if it is not there.
///
/// # Real-time
/// Soft-RT: moves boxes between lock-free queues; never frees memory.
fn take_path(shared: &Shared, active: &mut Box<PosePath>, path_id: u64) -> bool {
    while let Some(mut b) = shared.paths.pop() {
        let found = b.path_id == path_id;
        if found {
            std::mem::swap(active, &mut b);
        }
        // Cannot fail: see `Shared::free_paths`.
        let _ = shared.free_paths.push(b);
        if found {
            return true;
        }
    }
    false
}

/// Runs the soft-RT task thread until `shared.stop`.
pub fn run_task_thread(
    model: &RobotModel,
    config: &DaemonConfig,
    task_config: &TaskConfig,
    bus_config: &BusConfig,
    rt_config: &RtConfig,
    shared: &Shared,
) -> Result<(), ThreadError> {
    apply_rt("task", rt_config)?;
    // clarabel's per-solve timer map (the MPC's fallback solver) is served
    // by this pool; the task step's heap allocations are counted apart from
    // the IK thread's.
    if !claim_task_pool() {
        tracing::warn!(
            "the task allocation pool is already claimed; task-step allocations will reach the heap"
        );
    }
    let ports = TaskPorts::open(bus_config).map_err(|source| ThreadError::Bus {
        thread: "task",
        source,
    })?;
    let mut task = TaskLoop::new(model, config, task_config);
    if task.pipeline_available() {
        // SYNC: Relaxed: read by the request handler, no data with it.
        shared.task_available.store(true, Ordering::Relaxed);
    }
    shared.models.publish(task.models());
    let period_ns = task.period_ns();
    let mut clock = PeriodicClock::new(period_ns);
    let mut cycle = 0u64;
    while !shared.stopping() {
        let tick = clock.wait();
        let now = tick.woke_ns;
        // Peers that joined or left (during the sleep, too) are connected
        // here, after the wake and outside the timed step: connecting maps
        // shared memory. A failed connection is retried by iceoryx2 in the
        // next receive or send, as without this call.
        let _ = ports.maintain_connections();
        let t0 = monotonic_ns();
        cycle += 1;
        let mut io = LiveTaskIo {
            ports: &ports,
            shared,
            trace: TaskCycleTrace {
                stamp_ns: now,
                seq: cycle,
                ..TaskCycleTrace::default()
            },
        };
        task.step(now, &mut io);
        // From t0, as the status's compute time: a peer's connection
        // above is not the step's.
        io.trace.step_us =
            u32::try_from(monotonic_ns().saturating_sub(t0) / 1000).unwrap_or(u32::MAX);
        let _ = ports.send_trace(&io.trace);
        let t1 = monotonic_ns();
        let perception = task.perception();
        let profile = task.last_profile();
        let sample = TaskCycleSample {
            compute_ns: t1 - t0,
            overrun: t1 > tick.deadline_ns + period_ns,
            frame_age_ns: perception.age_ns(now).unwrap_or(u64::MAX),
            frames_missed: perception.frames_missed,
            frames_late: perception.frames_late,
            stage_ns: [profile.ingest_ns, profile.plan_ns, profile.publish_ns],
            frames: profile.frames,
        };
        if shared.task_cycles.push(sample).is_err() {
            // SYNC: Relaxed: a statistic.
            shared.dropped_cycle_samples.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok(())
}

/// Non-RT side: request handling and status.
pub struct Service<'a> {
    model: &'a RobotModel,
    config: &'a DaemonConfig,
    shared: &'a Shared,
    ports: ServicePorts,
    lateness: LatencyHistogram,
    compute: LatencyHistogram,
    task_compute: LatencyHistogram,
    status: DaemonStatus,
    cycles: u64,
    overruns: u64,
    skipped: u64,
    window_start_ns: u64,
    window_cycles: u64,
    sticky_safety_flags: u32,
    requests: RequestHandler<'a>,
    warned_overruns: u64,
    warned_skipped: u64,
    next_overrun_warning_ns: u64,
    warned_step_allocations: u64,
}

/// Validates requests and hands them to the loops.
struct RequestHandler<'a> {
    model: &'a RobotModel,
    config: &'a DaemonConfig,
    shared: &'a Shared,
    /// Each client's `seq` and the requests' stamps.
    guard: command_check::RequestGuard,
    next_motion_id: u64,
    next_mode_request_id: u64,
    rejected_requests: u64,
    latest_q: Option<JointVector>,
    /// The newest path received (copied out of shared memory; id 0: none).
    latest_path: Box<PosePath>,
}

impl<'a> Service<'a> {
    /// Opens the non-RT ports.
    pub fn new(
        model: &'a RobotModel,
        config: &'a DaemonConfig,
        tracker_classes: u32,
        bus_config: &BusConfig,
        shared: &'a Shared,
    ) -> Result<Self, ThreadError> {
        let ports = ServicePorts::open(bus_config).map_err(|source| ThreadError::Bus {
            thread: "service",
            source,
        })?;
        // What a client needs to check a request before it sends it.
        let mut limits = command_check::published_limits(model, config, tracker_classes);
        limits.stamp_ns = monotonic_ns();
        if ports.send_limits(&limits).is_err() {
            tracing::warn!("could not publish the daemon's limits on apprentice/limits");
        }
        let cleaned = ports.cleanup_dead_nodes();
        if cleaned > 0 {
            tracing::info!("removed the resources of {cleaned} dead bus node(s)");
        }
        let mut status = DaemonStatus {
            joint_count: model.joint_count() as u32,
            ik_period_ns: (1e9 / config.ik_loop.rate_hz).round() as u64,
            ..DaemonStatus::default()
        };
        status.base_quat_ee_xyzw = [0.0, 0.0, 0.0, 1.0];
        Ok(Self {
            model,
            config,
            shared,
            ports,
            lateness: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
            task_compute: LatencyHistogram::new(),
            status,
            cycles: 0,
            overruns: 0,
            skipped: 0,
            window_start_ns: monotonic_ns(),
            window_cycles: 0,
            sticky_safety_flags: 0,
            warned_overruns: 0,
            warned_skipped: 0,
            next_overrun_warning_ns: 0,
            warned_step_allocations: 0,
            requests: RequestHandler {
                model,
                config,
                shared,
                guard: command_check::RequestGuard::default(),
                next_motion_id: 1,
                next_mode_request_id: 1,
                rejected_requests: 0,
                latest_q: None,
                latest_path: Box::default(),
            },
        })
    }

    /// Runs until `shared.stop`: serves requests every 2 ms, publishes the
    /// status at the configured rate.
    pub fn run(&mut self) {
        let status_period_ns = (1e9 / self.config.status_rate_hz) as u64;
        let mut next_status_ns = monotonic_ns();
        while !self.shared.stopping() {
            self.drain_cycles();
            let latest_path = &mut self.requests.latest_path;
            let _ = self.ports.for_each_path(|p| **latest_path = *p);
            let _ = self
                .ports
                .serve(|client, req| self.requests.handle(client, req));
            let now = monotonic_ns();
            if now >= next_status_ns {
                // Late subscribers get the limits (history 1) from here.
                let _ = self.ports.maintain_limits();
                self.publish_status(now);
                next_status_ns = now + status_period_ns;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // A last status so readers see the daemon stopping in a known state.
        self.drain_cycles();
        self.publish_status(monotonic_ns());
    }

    fn drain_cycles(&mut self) {
        while let Some(c) = self.shared.task_cycles.pop() {
            self.status.task_cycles += 1;
            self.task_compute.record(c.compute_ns);
            if c.compute_ns > self.status.task_worst_compute_ns {
                self.status.task_worst_cycle = self.status.task_cycles;
                self.status.task_worst_compute_ns = c.compute_ns;
                self.status.task_worst_stage_ns = c.stage_ns;
                self.status.task_worst_frames = c.frames;
                self.status.task_worst_stage = c.longest_stage() as u32;
            }
            if c.overrun {
                self.status.task_overruns += 1;
            }
            self.status.perception_frame_age_ns = c.frame_age_ns;
            self.status.perception_frames_missed = c.frames_missed;
            self.status.perception_frames_late = c.frames_late;
        }
        while let Some(c) = self.shared.cycles.pop() {
            self.cycles += 1;
            self.window_cycles += 1;
            self.lateness.record(c.lateness_ns);
            self.compute.record(c.compute_ns);
            self.skipped += c.skipped;
            if c.overrun {
                self.overruns += 1;
            }
            self.sticky_safety_flags |= c.report.safety_flags;
            if c.report.ssm.stop_began {
                tracing::info!(
                    "separation stop: an obstacle is {:.3} m from the flange, inside its protective separation distance {:.3} m; the arm goes on once it is clear",
                    c.report.ssm.separation_m,
                    c.report.ssm.protective_distance_m
                );
            }
            if c.report.mode as u32 != self.status.mode {
                let from = DaemonMode::from_u32(self.status.mode).map_or("?", DaemonMode::name);
                let why = if c.report.safety_flags & safety_flags::JOINT_STATE_STALE != 0 {
                    " (joint state stale)"
                } else {
                    ""
                };
                tracing::info!("mode {from} -> {}{why}", c.report.mode.name());
            }
            let s = &mut self.status;
            s.mode = c.report.mode as u32;
            s.ik_flags = c.report.ik_flags;
            s.q_measured_rad = c.report.q_measured_rad;
            s.q_command_rad = c.report.q_command_rad;
            s.stale_events = c.report.stale_events;
            s.ssm_separation_m = c.report.ssm.separation_m;
            s.ssm_protective_distance_m = c.report.ssm.protective_distance_m;
            s.ssm_speed_scale = c.report.ssm.scale;
            s.ssm_min_separation_m = c.report.ssm_min_separation_m;
            [s.ssm_stops, s.ssm_stop_cycles, s.ssm_scaled_cycles] = c.report.ssm_counts;
            s.rejected_commands = c.report.rejected + self.requests.rejected_requests;
            if c.report.mode != DaemonMode::Starting {
                self.requests.latest_q =
                    Some(JointVector::from_column_slice(&c.report.q_measured_rad));
            }
        }
    }

    /// At most one overrun warning every 5 s, from this non-RT thread (the
    /// IK thread only counts).
    fn warn_overruns(&mut self, now: u64) {
        if now < self.next_overrun_warning_ns || self.overruns == self.warned_overruns {
            return;
        }
        tracing::warn!(
            "IK loop: {} overrun(s), {} skipped cycle(s) since the last report (wake lateness p99.9 {} us so far)",
            self.overruns - self.warned_overruns,
            self.skipped - self.warned_skipped,
            self.lateness.quantile_ns(0.999) / 1000
        );
        self.warned_overruns = self.overruns;
        self.warned_skipped = self.skipped;
        self.next_overrun_warning_ns = now + 5_000_000_000;
    }

    /// Names the phase of the newest IK-step heap allocation, once per new
    /// count (the count itself is in the status and must stay 0).
    fn warn_step_allocations(&mut self) {
        let n = step_heap_allocations();
        if n == self.warned_step_allocations {
            return;
        }
        let (phase, bytes) = last_step_heap_allocation().unwrap_or((0, 0));
        tracing::error!(
            "IK steps reached the heap: {} allocation(s) so far, the newest {bytes} bytes in phase '{}'",
            n,
            IkPhase::name_of(phase)
        );
        self.warned_step_allocations = n;
    }

    fn publish_status(&mut self, now: u64) {
        self.warn_overruns(now);
        self.warn_step_allocations();
        let window_s = (now - self.window_start_ns) as f64 * 1e-9;
        if window_s > 0.5 {
            self.status.ik_rate_hz = self.window_cycles as f64 / window_s;
            self.window_start_ns = now;
            self.window_cycles = 0;
        }
        let s = &mut self.status;
        s.stamp_ns = now;
        s.seq += 1;
        s.ik_cycles = self.cycles;
        s.ik_overruns = self.overruns;
        s.ik_skipped_cycles = self.skipped;
        s.ik_lateness = self.lateness.summary();
        s.ik_compute = self.compute.summary();
        s.task_compute = self.task_compute.summary();
        s.ik_step_allocations = step_heap_allocations();
        let mut flags = self.sticky_safety_flags;
        // SYNC: Relaxed: informational.
        if !self.shared.ik_rt_ok.load(Ordering::Relaxed) {
            flags |= safety_flags::NO_RT_PRIORITY;
        }
        if self.shared.mode() == DaemonMode::EStop {
            flags |= safety_flags::ESTOP_LATCHED;
        }
        if self.requests.config.simulation.relaxed {
            flags |= safety_flags::SIMULATION_RELAXED;
        }
        s.safety_flags = flags;
        self.sticky_safety_flags = 0;
        if let Some(q) = &self.requests.latest_q {
            let (p, quat) = pose_to_arrays(&self.model.fk(q));
            s.base_p_ee_m = p;
            s.base_quat_ee_xyzw = quat;
        }
        self.shared.board.read(s);
        self.shared.models.read().fill(s);
        let _ = self.ports.send_status(s);
    }
}

impl RequestHandler<'_> {
    fn handle(&mut self, client: u128, req: &CommandRequest) -> CommandResponse {
        let now = monotonic_ns();
        let mut resp = CommandResponse {
            stamp_ns: now,
            request_seq: req.seq,
            ..CommandResponse::default()
        };
        let result = self
            .guard
            .check(client, req, now)
            .and_then(|()| self.decide(req));
        match result {
            Ok(motion_id) => resp.motion_id = motion_id,
            Err(r) => {
                self.rejected_requests += 1;
                resp.error = r.code as u32;
                resp.detail_index = r.index;
                resp.detail_value = r.value;
                tracing::info!(
                    "refused request seq {} kind {}: {} (index {}, value {})",
                    req.seq,
                    req.kind,
                    r.code.name(),
                    r.index,
                    r.value
                );
            }
        }
        resp
    }

    fn decide(&mut self, req: &CommandRequest) -> Result<u64, safety::Rejection> {
        let reject = |code| safety::Rejection {
            code,
            index: -1,
            value: 0.0,
        };
        let ctx = RequestContext {
            model: self.model,
            config: self.config,
            mode: self.shared.mode(),
            q_measured: self.latest_q.as_ref(),
            // SYNC: Relaxed, see `Shared::task_available`.
            task_available: self.shared.task_available.load(Ordering::Relaxed),
            latest_path: &self.latest_path,
        };
        match command_check::decide(&ctx, req)? {
            Decision::Mode(m) => self.mode_request(m).map(|()| 0).map_err(reject),
            Decision::Motion { goal, speed_m_s } => {
                if matches!(goal, MotionGoal::Path { .. }) {
                    self.queue_path()?;
                }
                let request = MotionRequest::new(&mut self.next_motion_id, goal, speed_m_s);
                self.shared
                    .motions
                    .push(request)
                    .map_err(|_| reject(ErrorCode::Internal))?;
                Ok(request.id)
            }
        }
    }

    /// Hands the newest path (checked by [`command_check::motion_goal`])
    /// to the task thread.
    fn queue_path(&mut self) -> Result<(), safety::Rejection> {
        let mut buffer = self.shared.free_paths.pop().unwrap_or_default();
        *buffer = *self.latest_path;
        if let Err(buffer) = self.shared.paths.push(buffer) {
            // The task thread has not taken the last two yet.
            let _ = self.shared.free_paths.push(buffer);
            return Err(safety::Rejection {
                code: ErrorCode::Internal,
                index: -1,
                value: 0.0,
            });
        }
        Ok(())
    }

    fn mode_request(&mut self, m: ModeRequest) -> Result<(), ErrorCode> {
        let id = self.next_mode_request_id;
        self.next_mode_request_id += 1;
        if !self.shared.push_mode_request(id, m) {
            return Err(ErrorCode::Internal);
        }
        // The IK thread answers at its next cycle boundary (<= one period
        // plus wake-up latency); give it generous slack.
        let deadline = monotonic_ns() + 500_000_000;
        while monotonic_ns() < deadline {
            while let Some((rid, result)) = self.shared.pop_mode_reply() {
                if rid == id {
                    return result;
                }
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        Err(ErrorCode::Internal)
    }
}

/// Runs the daemon until SIGINT/SIGTERM (`shared.stop`).
pub fn run_daemon(
    model: RobotModel,
    config: DaemonConfig,
    task_config: TaskConfig,
    bus_config: BusConfig,
    require_rt: bool,
    no_rt: bool,
    shared: Arc<Shared>,
) -> Result<(), ThreadError> {
    let ik_rt = RtConfig {
        fifo_priority: (!no_rt).then_some(config.ik_loop.fifo_priority),
        cpu_affinity: config.ik_loop.cpu_affinity.clone(),
        lock_memory: config.ik_loop.lock_memory,
        require_rt,
    };
    let task_rt = RtConfig {
        fifo_priority: (!no_rt && config.task_loop.fifo_priority > 0)
            .then_some(config.task_loop.fifo_priority),
        cpu_affinity: Vec::new(),
        lock_memory: false,
        require_rt,
    };
    let model = Arc::new(model);
    let config = Arc::new(config);
    let classes = task_config.tracker.classes.len() as u32;
    let task_config = Arc::new(task_config);
    let spawn = |name: &'static str,
                 body: ThreadBody|
     -> Result<std::thread::JoinHandle<Result<(), ThreadError>>, ThreadError> {
        let shared = shared.clone();
        std::thread::Builder::new()
            .name(format!("apprentice-{name}"))
            .spawn(move || {
                // Any way out of the thread (error or panic) stops the daemon:
                // a dead loop must never look alive in the status.
                let _guard = StopOnExit(&shared);
                body(&shared)
            })
            .map_err(|e| ThreadError::Spawn {
                thread: name,
                reason: e.to_string(),
            })
    };
    let ik = {
        let (model, config, bus) = (model.clone(), config.clone(), bus_config.clone());
        spawn(
            "ik",
            Box::new(move |shared| run_ik_thread(&model, &config, &bus, &ik_rt, shared)),
        )?
    };
    let task = {
        let (model, config, bus) = (model.clone(), config.clone(), bus_config.clone());
        let task_config = task_config.clone();
        spawn(
            "task",
            Box::new(move |shared| {
                run_task_thread(&model, &config, &task_config, &bus, &task_rt, shared)
            }),
        )?
    };
    let service_result =
        Service::new(&model, &config, classes, &bus_config, &shared).map(|mut s| {
            tracing::info!(
                "apprentice-daemon: {} ({} joints), IK at {} Hz, task loop at {} Hz",
                model.name,
                model.joint_count(),
                config.ik_loop.rate_hz,
                config.task_loop.rate_hz
            );
            s.run()
        });
    if service_result.is_err() {
        shared.stop.store(true, Ordering::Relaxed);
    }
    let joined = |name, h: std::thread::JoinHandle<Result<(), ThreadError>>| {
        h.join()
            .unwrap_or(Err(ThreadError::Panicked { thread: name }))
    };
    let ik_result = joined("ik", ik);
    let task_result = joined("task", task);
    service_result.and(ik_result).and(task_result)
}

/// What a daemon thread runs.
type ThreadBody = Box<dyn FnOnce(&Shared) -> Result<(), ThreadError> + Send>;

/// Sets `stop` when dropped: on a thread's normal exit, error or panic.
struct StopOnExit<'a>(&'a Shared);

impl Drop for StopOnExit<'_> {
    fn drop(&mut self) {
        // SYNC: Relaxed: a stop flag polled by every loop.
        self.0.stop.store(true, Ordering::Relaxed);
    }
}
