//! Deterministic re-execution: runs the daemon's task and IK steps again on
//! a recording's inputs and compares their outputs with the recorded ones,
//! byte for byte.
//!
//! The daemon's loops are pure steps ([`apprentice_daemon::task_loop::TaskLoop`],
//! [`apprentice_daemon::ik_loop::IkLoop`]); each cycle publishes a trace
//! (`shm_schemas::trace`) naming the bus samples it consumed by `seq` and
//! carrying the inputs that never cross the bus (motion and mode requests,
//! the IK thread's mode and fault word). Here each traced cycle is fed the
//! same inputs, taken from the recording's exact channels:
//!
//! - the task step: camera frames, joint state, task models, client paths
//!   and the traced requests; its setpoint must equal the recorded
//!   `TaskSetpoint` of that cycle;
//! - the IK step: the traced mode requests, the joint state, the
//!   *recorded* setpoint and the *recorded* obstacle tracks (for its
//!   separation monitor) it took; its command must equal the recorded
//!   `JointCommand`.
//!
//! The configuration, the task file and the robot come from the
//! recording's metadata (`apprentice.config`, the robot attachment; a
//! recording without a task file ran the embedded one). A recording must hold each
//! loop's traces from its first cycle (the recorder started before the
//! daemon, `--create-services`), without gaps; a sample a trace names must
//! be in the file. At the end of a file, where the recorder stopped between
//! a trace and the samples it names, the comparison stops at the first
//! cycle whose samples were not recorded yet.

use std::collections::{BTreeMap, HashMap};

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::handoff::{ModelReport, MotionBoard, MotionRequest};
use apprentice_daemon::ik_cycle::{IkIo, IkPhase, run_cycle};
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::RobotModel;
use apprentice_daemon::rt::stats::LatencyHistogram;
use apprentice_daemon::safety::ModeRequest;
use apprentice_daemon::task_loop::{TaskIo, TaskLoop, motion_from_trace};
use apprentice_daemon::tgp::pipeline::TaskConfig;
use mcap::records::Record;
use serde::Serialize;
use shm_schemas::{
    CameraFrameHeader, DaemonMode, IkCycleTrace, JointCommand, JointState, ObstacleTracks,
    PosePath, TaskCycleTrace, TaskModel, TaskSetpoint, trace_flags,
};

use crate::catalog::Service;
use crate::layout::{self, Layout, ReprC};
use crate::replay::{ReplayError, read_exact};
use crate::walk::FileEnd;

/// The services re-execution reads.
pub const INPUTS: [Service; 9] = [
    Service::JointState,
    Service::JointCommand,
    Service::TaskSetpoint,
    Service::ObstacleTracks,
    Service::CameraTop,
    Service::TaskModel,
    Service::PosePath,
    Service::TraceIk,
    Service::TraceTask,
];

/// Re-execution could not be done (a difference is not an error: it is in
/// the report).
#[derive(Debug, thiserror::Error)]
pub enum ReexecError {
    /// The file could not be read.
    #[error(transparent)]
    Read(#[from] ReplayError),
    /// The metadata lacks what re-execution needs, or it is invalid.
    #[error("the recording's {what}: {reason}")]
    Metadata {
        /// Which record or field.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// A loop's traces are not in the file.
    #[error(
        "the recording has no {service} messages: record with a daemon that publishes cycle traces, all services selected"
    )]
    NoTraces {
        /// The trace service.
        service: Service,
    },
    /// A loop's traces do not start at its first cycle.
    #[error(
        "{service} starts at cycle {first}: re-execution needs the loop from its first cycle; start the recorder before the daemon (apprentice-recorder --create-services, as `apprentice demo pick-place --record` does)"
    )]
    NotFromStart {
        /// The trace service.
        service: Service,
        /// The first recorded cycle.
        first: u64,
    },
    /// Traces are missing in the middle (the recorder dropped some).
    #[error("{service}: cycles {after} to {next} are missing (the recorder dropped traces)")]
    TraceGap {
        /// The trace service.
        service: Service,
        /// The last cycle before the gap.
        after: u64,
        /// The first after it.
        next: u64,
    },
    /// A cycle the daemon marked as not re-executable.
    #[error(
        "{service} cycle {cycle} is marked incomplete by the daemon (more mode requests than a trace holds, or camera frames lost before the daemon)"
    )]
    Incomplete {
        /// The trace service.
        service: Service,
        /// The cycle.
        cycle: u64,
    },
    /// A sample a trace names is not in the file (and is not at its end).
    #[error(
        "{service} cycle {cycle} consumed {what} seq {seq}, which is not in the recording (the recorder dropped it)"
    )]
    Missing {
        /// The trace service.
        service: Service,
        /// The cycle.
        cycle: u64,
        /// Which input.
        what: &'static str,
        /// Its seq (or path id).
        seq: u64,
    },
    /// The same seq holds different samples (a publisher restarted).
    #[error(
        "{service} seq {seq} appears twice with different contents (did its publisher restart?)"
    )]
    Ambiguous {
        /// The service.
        service: Service,
        /// The seq.
        seq: u64,
    },
    /// A traced value this build does not know.
    #[error("{service} cycle {cycle}: {reason}")]
    BadTrace {
        /// The trace service.
        service: Service,
        /// The cycle.
        cycle: u64,
        /// What is wrong.
        reason: String,
    },
}

/// The first output that differs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Difference {
    /// The loop cycle.
    pub cycle: u64,
    /// The output's seq.
    pub output_seq: u64,
    /// The first differing field (`missing` / `extra` when one side has
    /// no output).
    pub field: String,
    /// The recorded value.
    pub recorded: String,
    /// The re-executed value.
    pub reexecuted: String,
}

/// The comparison of one loop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopReport {
    /// The trace service.
    pub trace: String,
    /// Cycles re-executed.
    pub cycles: u64,
    /// Cycles in the file after the last re-executed one (the recording's
    /// end: their samples were not recorded).
    pub tail_cycles: u64,
    /// Outputs in the file (a few at its end may have no trace yet: the
    /// recorder stopped between an output and its cycle's trace).
    pub recorded_outputs: u64,
    /// Outputs compared.
    pub outputs: u64,
    /// Of them, byte-identical.
    pub identical: u64,
    /// The first difference.
    pub first_difference: Option<Difference>,
}

/// The task step's time: live (each cycle's trace carries it) against
/// this re-execution of the same steps on the same inputs in this process,
/// µs. Their ratio is what the live thread's surroundings add to the same
/// work: the wake-up, caches gone cold in the 20 ms sleep, the IK thread
/// and the other processes on the CPUs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepTime {
    /// Re-executed cycles with a live time (a trace older than
    /// `TaskCycleTrace/3`, or a cycle the daemon did not time, has none).
    pub cycles: u64,
    /// Sleep between two re-executed steps, ms (0: back to back).
    pub pace_ms: f64,
    /// Live, µs.
    pub live_p50_us: f64,
    /// Live, µs.
    pub live_p99_us: f64,
    /// Live, µs.
    pub live_p999_us: f64,
    /// Live, µs.
    pub live_max_us: f64,
    /// Re-executed, µs.
    pub replay_p50_us: f64,
    /// Re-executed, µs.
    pub replay_p99_us: f64,
    /// Re-executed, µs.
    pub replay_p999_us: f64,
    /// Re-executed, µs.
    pub replay_max_us: f64,
    /// Live p50 / re-executed p50 (None without cycles).
    pub live_over_replay_p50: Option<f64>,
    /// Issue 20's goal for the live step, judged against this
    /// re-execution of the same steps: live p50 at most 1.3x the
    /// re-executed p50 ("pass" / "fail"; None without cycles). Meaningful
    /// with `--task-pace-ms 20`, the live thread's sleep.
    pub goal_live_p50_le_1_3x_replay: Option<&'static str>,
    /// Issue 20's goal: live p99.9 at most 1 ms on a quiet host.
    pub goal_live_p999_le_1ms: Option<&'static str>,
}

impl StepTime {
    fn of(live_ns: &[u64], replay_ns: &[u64], pace: std::time::Duration) -> Self {
        let hist = |v: &[u64]| {
            let mut h = LatencyHistogram::new();
            for &ns in v {
                h.record(ns);
            }
            h.summary()
        };
        let (l, r) = (hist(live_ns), hist(replay_ns));
        let us = |ns: u64| ns as f64 * 1e-3;
        Self {
            cycles: live_ns.len() as u64,
            pace_ms: pace.as_secs_f64() * 1e3,
            live_p50_us: us(l.p50_ns),
            live_p99_us: us(l.p99_ns),
            live_p999_us: us(l.p999_ns),
            live_max_us: us(l.max_ns),
            replay_p50_us: us(r.p50_ns),
            replay_p99_us: us(r.p99_ns),
            replay_p999_us: us(r.p999_ns),
            replay_max_us: us(r.max_ns),
            live_over_replay_p50: (!live_ns.is_empty() && r.p50_ns > 0)
                .then(|| l.p50_ns as f64 / r.p50_ns as f64),
            goal_live_p50_le_1_3x_replay: (!live_ns.is_empty() && r.p50_ns > 0)
                .then(|| pass(l.p50_ns as f64 <= 1.3 * r.p50_ns as f64)),
            goal_live_p999_le_1ms: (!live_ns.is_empty()).then(|| pass(l.p999_ns <= 1_000_000)),
        }
    }
}

fn pass(met: bool) -> &'static str {
    if met { "pass" } else { "fail" }
}

/// What a re-execution found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReexecReport {
    /// The file.
    pub file: String,
    /// Where the daemon's configuration came from (as recorded).
    pub daemon_config_origin: String,
    /// Where the daemon's task file came from (as recorded).
    pub task_config_origin: String,
    /// The robot (as recorded).
    pub robot: String,
    /// The task loop.
    pub task: LoopReport,
    /// The IK loop.
    pub ik: LoopReport,
    /// The task step's time, live against this re-execution.
    pub task_step_time: StepTime,
    /// Every compared output was identical (and there was at least one).
    pub identical: bool,
    /// How the file ended: a damaged or truncated file is re-executed up
    /// to the damage, and this says where it is.
    pub file_end: FileEnd,
}

/// A recording's samples, by what traces name them by.
#[derive(Default)]
struct Inputs {
    joint_states: BTreeMap<u64, JointState>,
    commands: BTreeMap<u64, JointCommand>,
    setpoints: BTreeMap<u64, TaskSetpoint>,
    /// seq -> tracks (3 KiB each: boxed).
    tracks: BTreeMap<u64, Box<ObstacleTracks>>,
    /// seq -> (header, pixels).
    frames: BTreeMap<u64, (CameraFrameHeader, Vec<u8>)>,
    /// (seq, stamp) -> model.
    models: HashMap<(u64, u64), Box<TaskModel>>,
    /// path id -> the newest path published with it.
    paths: HashMap<u64, Box<PosePath>>,
    ik: Vec<IkCycleTrace>,
    task: Vec<TaskCycleTrace>,
    file_end: Option<FileEnd>,
}

fn insert<T: PartialEq>(
    map: &mut BTreeMap<u64, T>,
    service: Service,
    seq: u64,
    v: T,
) -> Result<(), ReexecError> {
    match map.get(&seq) {
        Some(old) if *old != v => Err(ReexecError::Ambiguous { service, seq }),
        _ => {
            map.insert(seq, v);
            Ok(())
        }
    }
}

fn typed<T: ReprC>(m: &crate::replay::ExactMessage) -> T {
    // `read_exact` checked every message's length against its layout.
    layout::from_bytes(m.data).unwrap_or_else(|| {
        unreachable!("read_exact checks lengths");
    })
}

impl Inputs {
    fn read(buf: &[u8]) -> Result<Self, ReexecError> {
        let mut x = Self::default();
        let mut problem: Option<ReexecError> = None;
        let report = read_exact(buf, &INPUTS, |m| {
            if problem.is_some() {
                return Ok(());
            }
            let r = match m.service {
                Service::JointState => {
                    let v: JointState = typed(m);
                    insert(&mut x.joint_states, m.service, v.seq, v)
                }
                Service::JointCommand => {
                    let v: JointCommand = typed(m);
                    insert(&mut x.commands, m.service, v.seq, v)
                }
                Service::TaskSetpoint => {
                    let v: TaskSetpoint = typed(m);
                    insert(&mut x.setpoints, m.service, v.seq, v)
                }
                Service::ObstacleTracks => {
                    let v: Box<ObstacleTracks> = Box::new(typed(m));
                    insert(&mut x.tracks, m.service, v.seq, v)
                }
                Service::CameraTop => {
                    let h = core::mem::size_of::<CameraFrameHeader>();
                    match m
                        .data
                        .get(..h)
                        .and_then(layout::from_bytes::<CameraFrameHeader>)
                    {
                        Some(header) => insert(
                            &mut x.frames,
                            m.service,
                            header.seq,
                            (header, m.data[h..].to_vec()),
                        ),
                        None => Ok(()),
                    }
                }
                Service::TaskModel => {
                    let v: Box<TaskModel> = Box::new(typed(m));
                    x.models.insert((v.seq, v.stamp_ns), v);
                    Ok(())
                }
                Service::PosePath => {
                    let v: Box<PosePath> = Box::new(typed(m));
                    x.paths.insert(v.path_id, v);
                    Ok(())
                }
                Service::TraceIk => {
                    x.ik.push(typed(m));
                    Ok(())
                }
                Service::TraceTask => {
                    x.task.push(typed(m));
                    Ok(())
                }
                _ => Ok(()),
            };
            if let Err(e) = r {
                problem = Some(e);
            }
            Ok(())
        })?;
        if let Some(e) = problem {
            return Err(e);
        }
        x.file_end = Some(report.file_end);
        x.ik.sort_by_key(|t| t.seq);
        x.task.sort_by_key(|t| t.seq);
        check_cycles(Service::TraceIk, x.ik.iter().map(|t| t.seq))?;
        check_cycles(Service::TraceTask, x.task.iter().map(|t| t.seq))?;
        Ok(x)
    }
}

/// Traces from cycle 1, without gaps.
fn check_cycles(service: Service, seqs: impl Iterator<Item = u64>) -> Result<(), ReexecError> {
    let mut last = None;
    for s in seqs {
        match last {
            None if s != 1 => return Err(ReexecError::NotFromStart { service, first: s }),
            Some(l) if s == l => {} // the same trace twice: harmless
            Some(l) if s != l + 1 => {
                return Err(ReexecError::TraceGap {
                    service,
                    after: l,
                    next: s,
                });
            }
            _ => {}
        }
        last = Some(s);
    }
    if last.is_none() {
        return Err(ReexecError::NoTraces { service });
    }
    Ok(())
}

/// A sample named by a trace: `Ok(None)` when it is past the end of the
/// recording (stop there), an error when it is missing in the middle.
fn lookup<'a, T>(
    map: &'a BTreeMap<u64, T>,
    seq: u64,
    service: Service,
    cycle: u64,
    what: &'static str,
) -> Result<Option<&'a T>, ReexecError> {
    if let Some(v) = map.get(&seq) {
        return Ok(Some(v));
    }
    match map.last_key_value() {
        Some((&newest, _)) if newest > seq => Err(ReexecError::Missing {
            service,
            cycle,
            what,
            seq,
        }),
        _ => Ok(None),
    }
}

/// The first field where `a` and `b` differ, with both values.
fn first_difference<T: ReprC>(a: &T, b: &T) -> Option<(String, String, String)> {
    let (ab, bb) = (layout::bytes_of(a), layout::bytes_of(b));
    if ab == bb {
        return None;
    }
    let l: Layout = T::layout();
    for f in &l.fields {
        let size = f.elem.size_bytes() * f.count;
        let r = f.offset_bytes..f.offset_bytes + size;
        if ab[r.clone()] != bb[r.clone()] {
            let show = |bytes: &[u8]| match f.elem {
                layout::ElemType::Prim("f64", _) => bytes
                    .chunks_exact(8)
                    .map(|c| {
                        let v = f64::from_le_bytes(c.try_into().unwrap_or([0; 8]));
                        format!("{v:e}")
                    })
                    .collect::<Vec<_>>()
                    .join(", "),
                layout::ElemType::Prim("u64", _) => bytes
                    .chunks_exact(8)
                    .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])).to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                _ => format!("{bytes:02x?}"),
            };
            return Some((f.name.to_owned(), show(&ab[r.clone()]), show(&bb[r])));
        }
    }
    Some(("<padding>".into(), String::new(), String::new()))
}

struct Tally {
    report: LoopReport,
}

impl Tally {
    fn new(trace: Service, recorded_outputs: usize) -> Self {
        Self {
            report: LoopReport {
                trace: trace.service_name().to_owned(),
                recorded_outputs: recorded_outputs as u64,
                cycles: 0,
                tail_cycles: 0,
                outputs: 0,
                identical: 0,
                first_difference: None,
            },
        }
    }

    fn compare<T: ReprC>(&mut self, cycle: u64, recorded: Option<&T>, produced: Option<&T>) {
        let seq_of = |v: &T| {
            // Every output's seq is its second u64.
            let b = layout::bytes_of(v);
            u64::from_le_bytes(b[8..16].try_into().unwrap_or([0; 8]))
        };
        let diff = match (recorded, produced) {
            (None, None) => return,
            (Some(r), Some(p)) => {
                self.report.outputs += 1;
                match first_difference(r, p) {
                    None => {
                        self.report.identical += 1;
                        return;
                    }
                    Some((field, rec, re)) => Difference {
                        cycle,
                        output_seq: seq_of(r),
                        field,
                        recorded: rec,
                        reexecuted: re,
                    },
                }
            }
            (Some(r), None) => {
                self.report.outputs += 1;
                Difference {
                    cycle,
                    output_seq: seq_of(r),
                    field: "missing".into(),
                    recorded: "an output".into(),
                    reexecuted: "none".into(),
                }
            }
            (None, Some(p)) => {
                self.report.outputs += 1;
                Difference {
                    cycle,
                    output_seq: seq_of(p),
                    field: "extra".into(),
                    recorded: "none".into(),
                    reexecuted: "an output".into(),
                }
            }
        };
        if self.report.first_difference.is_none() {
            self.report.first_difference = Some(diff);
        }
    }
}

/// The task step's [`TaskIo`] for one traced cycle.
struct ReplayTaskIo<'a> {
    trace: &'a TaskCycleTrace,
    frames: Vec<(&'a CameraFrameHeader, &'a [u8])>,
    joint_state: Option<JointState>,
    model: Option<&'a TaskModel>,
    motion: Option<MotionRequest>,
    path: Option<&'a PosePath>,
    board: &'a MotionBoard,
    produced: Option<TaskSetpoint>,
}

impl TaskIo for ReplayTaskIo<'_> {
    fn for_each_camera_frame(&mut self, mut f: impl FnMut(&CameraFrameHeader, &[u8])) {
        for (h, p) in &self.frames {
            f(h, p);
        }
    }

    fn newest_joint_state(&mut self) -> Option<JointState> {
        self.joint_state.take()
    }

    fn with_newest_model(&mut self, f: impl FnOnce(&TaskModel)) {
        if let Some(m) = self.model.take() {
            f(m);
        }
    }

    fn mode(&mut self) -> DaemonMode {
        DaemonMode::from_u32(self.trace.mode).unwrap_or(DaemonMode::Starting)
    }

    fn fault_word(&mut self) -> u64 {
        self.trace.fault_word
    }

    fn speed_scale(&mut self) -> f64 {
        self.trace.speed_scale
    }

    fn pop_motion(&mut self) -> Option<MotionRequest> {
        self.motion.take()
    }

    fn take_path(&mut self, active: &mut Box<PosePath>, _path_id: u64) -> bool {
        match self.path {
            Some(p) => {
                **active = *p;
                true
            }
            None => false,
        }
    }

    // The tracks are an output the IK trace names by seq; the IK
    // re-execution reads the recorded ones.
    fn send_tracks(&mut self, _tracks: &ObstacleTracks) {}

    fn send_setpoint(&mut self, sp: &TaskSetpoint) -> bool {
        self.produced = Some(*sp);
        // As live: `last_setpoint` follows a successful send only.
        self.trace.flags & trace_flags::HAS_OUTPUT != 0
    }

    fn board(&self) -> &MotionBoard {
        self.board
    }

    fn publish_models(&mut self, _report: &ModelReport) {}
}

fn reexec_task(
    x: &Inputs,
    model: &RobotModel,
    config: &DaemonConfig,
    task_config: &TaskConfig,
    pace: std::time::Duration,
) -> Result<(LoopReport, StepTime), ReexecError> {
    let s = Service::TraceTask;
    let mut task = TaskLoop::new(model, config, task_config);
    let board = MotionBoard::default();
    let mut tally = Tally::new(s, x.setpoints.len());
    // Step times of the cycles the live daemon timed (step_us > 0).
    let (mut live_ns, mut replay_ns) = (
        Vec::with_capacity(x.task.len()),
        Vec::with_capacity(x.task.len()),
    );
    for (i, t) in x.task.iter().enumerate() {
        let cycle = t.seq;
        if t.flags & trace_flags::INCOMPLETE != 0 {
            return Err(ReexecError::Incomplete { service: s, cycle });
        }
        // A cycle takes the few frames that arrived since the last one (a
        // damaged trace's count must not make this allocate or loop long:
        // it stops at the first frame the file does not have).
        let mut frames = Vec::with_capacity((t.frame_count as usize).min(64));
        let mut at_end = false;
        let last = t.first_frame_seq.saturating_add(u64::from(t.frame_count));
        for seq in t.first_frame_seq..last {
            match lookup(&x.frames, seq, s, cycle, "camera frame")? {
                Some((h, p)) => frames.push((h, p.as_slice())),
                None => {
                    at_end = true;
                    break;
                }
            }
        }
        let joint_state = if t.flags & trace_flags::HAS_JOINT_STATE != 0 {
            match lookup(&x.joint_states, t.joint_state_seq, s, cycle, "joint state")? {
                Some(v) => Some(*v),
                None => {
                    at_end = true;
                    None
                }
            }
        } else {
            None
        };
        let recorded = if t.flags & trace_flags::HAS_OUTPUT != 0 {
            let r = lookup(&x.setpoints, t.output_seq, s, cycle, "setpoint (output)")?;
            at_end |= r.is_none();
            r
        } else {
            None
        };
        if at_end {
            tally.report.tail_cycles = (x.task.len() - i) as u64;
            break;
        }
        let model_sample = if t.flags & trace_flags::HAS_MODEL != 0 {
            Some(
                x.models
                    .get(&(t.model_seq, t.model_stamp_ns))
                    .map(|b| &**b)
                    .ok_or(ReexecError::Missing {
                        service: s,
                        cycle,
                        what: "task model",
                        seq: t.model_seq,
                    })?,
            )
        } else {
            None
        };
        let motion = motion_from_trace(t);
        if t.flags & trace_flags::HAS_MOTION != 0 && motion.is_none() {
            return Err(ReexecError::BadTrace {
                service: s,
                cycle,
                reason: format!(
                    "motion request {} of unknown kind {} or with a non-finite value",
                    t.motion_id, t.motion_kind
                ),
            });
        }
        let path = if t.flags & trace_flags::PATH_FOUND != 0 {
            Some(
                x.paths
                    .get(&t.motion_path_id)
                    .map(|b| &**b)
                    .ok_or(ReexecError::Missing {
                        service: s,
                        cycle,
                        what: "pose path (path id)",
                        seq: t.motion_path_id,
                    })?,
            )
        } else {
            None
        };
        let mut io = ReplayTaskIo {
            trace: t,
            frames,
            joint_state,
            model: model_sample,
            motion,
            path,
            board: &board,
            produced: None,
        };
        if !pace.is_zero() {
            std::thread::sleep(pace);
        }
        let t0 = std::time::Instant::now();
        task.step(t.stamp_ns, &mut io);
        let step_ns = t0.elapsed().as_nanos() as u64;
        if t.step_us > 0 {
            live_ns.push(u64::from(t.step_us) * 1000);
            replay_ns.push(step_ns);
        }
        tally.report.cycles += 1;
        tally.compare(cycle, recorded, io.produced.as_ref());
    }
    Ok((tally.report, StepTime::of(&live_ns, &replay_ns, pace)))
}

fn reexec_ik(
    x: &Inputs,
    model: &RobotModel,
    config: &DaemonConfig,
) -> Result<LoopReport, ReexecError> {
    let s = Service::TraceIk;
    let mut ik = IkLoop::new(model, &IkLoopConfig::from_daemon_config(config)).map_err(|e| {
        ReexecError::Metadata {
            what: "daemon config [ssm]",
            reason: e.to_string(),
        }
    })?;
    let mut tally = Tally::new(s, x.commands.len());
    for (i, t) in x.ik.iter().enumerate() {
        let cycle = t.seq;
        if t.flags & trace_flags::INCOMPLETE != 0 {
            return Err(ReexecError::Incomplete { service: s, cycle });
        }
        let mut at_end = false;
        let state = if t.flags & trace_flags::HAS_JOINT_STATE != 0 {
            let v = lookup(&x.joint_states, t.joint_state_seq, s, cycle, "joint state")?;
            at_end |= v.is_none();
            v
        } else {
            None
        };
        let setpoint = if t.flags & trace_flags::HAS_SETPOINT != 0 {
            let v = lookup(&x.setpoints, t.setpoint_seq, s, cycle, "setpoint")?;
            at_end |= v.is_none();
            v
        } else {
            None
        };
        let tracks = if t.flags & trace_flags::HAS_TRACKS != 0 {
            let v = lookup(&x.tracks, t.tracks_seq, s, cycle, "obstacle tracks")?;
            at_end |= v.is_none();
            v.map(|b| &**b)
        } else {
            None
        };
        let recorded = if t.flags & trace_flags::HAS_OUTPUT != 0 {
            let v = lookup(
                &x.commands,
                t.output_seq,
                s,
                cycle,
                "joint command (output)",
            )?;
            at_end |= v.is_none();
            v
        } else {
            None
        };
        if at_end {
            tally.report.tail_cycles = (x.ik.len() - i) as u64;
            break;
        }
        let n = (t.mode_request_count as usize).min(t.mode_requests.len());
        let mut requests = [ModeRequest::Hold; shm_schemas::MAX_TRACED_MODE_REQUESTS];
        for (r, &code) in requests[..n].iter_mut().zip(&t.mode_requests[..n]) {
            *r = ModeRequest::from_trace_code(code).ok_or_else(|| ReexecError::BadTrace {
                service: s,
                cycle,
                reason: format!("unknown mode request code {code}"),
            })?;
        }
        let mut io = ReplayIkIo {
            requests: &requests[..n],
            state: state.copied(),
            setpoint: setpoint.copied(),
            tracks,
            produced: None,
        };
        run_cycle(&mut ik, &mut io, t.stamp_ns, cycle);
        tally.report.cycles += 1;
        tally.compare(cycle, recorded, io.produced.as_ref());
    }
    Ok(tally.report)
}

/// One traced IK cycle's inputs, served to the daemon's cycle
/// ([`run_cycle`]); the command it sends is kept for the comparison.
struct ReplayIkIo<'a> {
    requests: &'a [ModeRequest],
    state: Option<JointState>,
    setpoint: Option<TaskSetpoint>,
    tracks: Option<&'a ObstacleTracks>,
    produced: Option<JointCommand>,
}

impl IkIo for ReplayIkIo<'_> {
    fn enter(&mut self, _phase: IkPhase) {}

    fn serve_mode_requests(
        &mut self,
        mut apply: impl FnMut(ModeRequest) -> Result<(), shm_schemas::ErrorCode>,
    ) {
        for &r in self.requests {
            // The answer went to the client, not into the recording.
            let _ = apply(r);
        }
    }

    fn newest_joint_state(&mut self) -> Option<JointState> {
        self.state.take()
    }

    fn newest_setpoint(&mut self) -> Option<TaskSetpoint> {
        self.setpoint.take()
    }

    fn with_newest_tracks(&mut self, f: impl FnOnce(&ObstacleTracks)) {
        if let Some(t) = self.tracks.take() {
            f(t);
        }
    }

    fn send_command(&mut self, command: &JointCommand) {
        self.produced = Some(*command);
    }

    fn send_trace(&mut self, _trace: &IkCycleTrace) {}
}

/// What a recording says about the run it recorded.
struct RunMetadata {
    /// The daemon configuration: where it came from, its TOML text.
    daemon_config: (String, String),
    /// The daemon's task file (recordings made before 2026-12-24 have
    /// none: their daemons ran the embedded one).
    task_config: Option<(String, String)>,
    /// The robot spec as the recorder wrote it, "spec (model name)".
    robot: String,
    /// The attached URDF.
    urdf: Option<String>,
}

/// The daemon configuration, task file, robot spec and URDF of a recording.
fn metadata(buf: &[u8]) -> Result<RunMetadata, ReexecError> {
    let mut config: Option<(String, String)> = None;
    let mut task_config: Option<(String, String)> = None;
    let mut robot: Option<String> = None;
    let mut urdf: Option<String> = None;
    // Damage is reported by the message read (`Inputs::read`); here the
    // records before it are what there is, and missing metadata says where
    // the file stopped.
    let end = crate::walk::walk(buf, |record, _| {
        match record {
            Record::Metadata(m) if m.name == "apprentice.config" => {
                let pair = |origin: &str, toml: &str| {
                    m.metadata
                        .get(origin)
                        .zip(m.metadata.get(toml))
                        .map(|(o, t)| (o.clone(), t.clone()))
                };
                config = pair("daemon_config_origin", "daemon_config_toml");
                task_config = pair("task_config_origin", "task_config_toml");
            }
            Record::Metadata(m) if m.name == "apprentice.recorder" => {
                robot = m.metadata.get("robot").cloned();
            }
            Record::Attachment { header, data, .. }
                if header.media_type == "application/xml" && urdf.is_none() =>
            {
                urdf = String::from_utf8(data.into_owned()).ok();
            }
            _ => {}
        }
        Ok::<(), ()>(())
    });
    let damage = match end {
        Ok(FileEnd::Damaged { at, reason }) => format!("; the file is damaged {at}: {reason}"),
        _ => String::new(),
    };
    let daemon_config = config.ok_or_else(|| ReexecError::Metadata {
        what: "apprentice.config metadata",
        reason: format!("missing (daemon_config_origin, daemon_config_toml){damage}"),
    })?;
    let robot = robot.ok_or_else(|| ReexecError::Metadata {
        what: "apprentice.recorder metadata",
        reason: format!("no robot{damage}"),
    })?;
    Ok(RunMetadata {
        daemon_config,
        task_config,
        robot,
        urdf,
    })
}

/// Re-executes the recording `buf` (the file `name`) with its recorded
/// daemon configuration, or with `config` (origin, TOML text) instead: a
/// what-if run, whose report shows where the outputs first differ.
///
/// # Errors
/// [`ReexecError`]: an unreadable file, missing metadata or traces, inputs
/// the recorder dropped, an invalid `config`.
pub fn reexecute(
    name: &str,
    buf: &[u8],
    config: Option<(String, String)>,
) -> Result<ReexecReport, ReexecError> {
    reexecute_paced(name, buf, config, std::time::Duration::ZERO)
}

/// [`reexecute`], sleeping `task_pace` before each task step (as the live
/// thread sleeps between cycles), so that [`StepTime`] can tell the cost of
/// caches gone cold from the rest of the live surroundings.
///
/// # Errors
/// As [`reexecute`].
pub fn reexecute_paced(
    name: &str,
    buf: &[u8],
    config: Option<(String, String)>,
    task_pace: std::time::Duration,
) -> Result<ReexecReport, ReexecError> {
    let RunMetadata {
        daemon_config,
        task_config,
        robot,
        urdf,
    } = metadata(buf)?;
    let given = config.is_some();
    let (origin, text) = config.unwrap_or(daemon_config);
    let config = DaemonConfig::from_toml(&text, &origin).map_err(|e| ReexecError::Metadata {
        what: "daemon configuration",
        reason: e.to_string(),
    })?;
    // The robot the recorder was told (the daemon's --robot overrides the
    // configuration's): a built-in by name, else the attached URDF.
    // The recorder writes "spec (model name)".
    let spec = robot
        .rsplit_once(" (")
        .map_or(robot.as_str(), |(spec, _)| spec);
    // The recorded robot is re-executed; a given configuration naming
    // another one would be silently ignored.
    if given && config.robot != spec {
        return Err(ReexecError::Metadata {
            what: "daemon configuration",
            reason: format!(
                "config {origin}: `robot` = \"{}\", but the recording's robot is {robot} (re-execution runs the recorded robot; name it, or leave the key to the recording)",
                config.robot
            ),
        });
    }
    let model = match spec {
        "panda" | "ur5" => RobotModel::builtin(spec),
        _ => match &urdf {
            Some(xml) => RobotModel::from_urdf_str(xml, None),
            None => RobotModel::load(spec),
        },
    }
    .map_err(|e| ReexecError::Metadata {
        what: "robot",
        reason: format!("{robot}: {e}"),
    })?;
    let (task_origin, task_config) = match task_config {
        Some((origin, text)) => {
            let parsed = TaskConfig::parse(&text, &origin).map_err(|e| ReexecError::Metadata {
                what: "task file",
                reason: e.to_string(),
            })?;
            (origin, parsed)
        }
        None => (
            "<embedded config/task.toml> (the recording names none)".to_owned(),
            TaskConfig::embedded().map_err(|e| ReexecError::Metadata {
                what: "task file",
                reason: e.to_string(),
            })?,
        ),
    };
    let mut x = Inputs::read(buf)?;
    let file_end = x.file_end.take().unwrap_or(FileEnd::Complete);
    let (task, task_step_time) = reexec_task(&x, &model, &config, &task_config, task_pace)?;
    let ik = reexec_ik(&x, &model, &config)?;
    let identical = task.first_difference.is_none()
        && ik.first_difference.is_none()
        && task.outputs > 0
        && ik.outputs > 0;
    Ok(ReexecReport {
        file: name.to_owned(),
        daemon_config_origin: origin,
        task_config_origin: task_origin,
        robot,
        task,
        ik,
        task_step_time,
        identical,
        file_end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycles_must_start_at_one_without_gaps() {
        assert!(check_cycles(Service::TraceIk, [1, 2, 3].into_iter()).is_ok());
        assert!(check_cycles(Service::TraceIk, [1, 1, 2].into_iter()).is_ok());
        assert!(matches!(
            check_cycles(Service::TraceIk, [2, 3].into_iter()),
            Err(ReexecError::NotFromStart { first: 2, .. })
        ));
        assert!(matches!(
            check_cycles(Service::TraceTask, [1, 2, 5].into_iter()),
            Err(ReexecError::TraceGap {
                after: 2,
                next: 5,
                ..
            })
        ));
        assert!(matches!(
            check_cycles(Service::TraceTask, [].into_iter()),
            Err(ReexecError::NoTraces { .. })
        ));
    }

    #[test]
    fn a_missing_sample_is_an_error_inside_the_file_and_the_end_at_its_end() {
        let m: BTreeMap<u64, u32> = [(1, 10), (2, 20), (4, 40)].into_iter().collect();
        let s = Service::TraceIk;
        assert_eq!(lookup(&m, 2, s, 7, "x").unwrap(), Some(&20));
        assert!(matches!(
            lookup(&m, 3, s, 7, "x"),
            Err(ReexecError::Missing {
                seq: 3,
                cycle: 7,
                ..
            })
        ));
        assert_eq!(lookup(&m, 5, s, 7, "x").unwrap(), None);
    }

    #[test]
    fn step_times_are_summarised_side_by_side_with_their_ratio() {
        let live: Vec<u64> = (1..=100).map(|i| i * 2_000).collect();
        let replay: Vec<u64> = (1..=100).map(|i| i * 1_000).collect();
        let t = StepTime::of(&live, &replay, std::time::Duration::from_millis(20));
        assert_eq!(t.cycles, 100);
        assert_eq!(t.pace_ms, 20.0);
        // hdrhistogram at 3 significant figures.
        assert!((t.live_p50_us - 100.0).abs() < 0.1, "{t:?}");
        assert!((t.replay_p50_us - 50.0).abs() < 0.1, "{t:?}");
        assert!((t.live_max_us - 200.0).abs() < 0.2, "{t:?}");
        assert!(
            (t.live_over_replay_p50.unwrap() - 2.0).abs() < 1e-2,
            "{t:?}"
        );
        // 2x fails the 1.3x goal; a 200 us maximum meets the 1 ms one.
        assert_eq!(t.goal_live_p50_le_1_3x_replay, Some("fail"));
        assert_eq!(t.goal_live_p999_le_1ms, Some("pass"));
        let near: Vec<u64> = (1..=100).map(|i| i * 1_250).collect();
        let slow: Vec<u64> = (1..=1000).map(|i| i * 1_500).collect();
        let t = StepTime::of(&near, &replay, std::time::Duration::ZERO);
        assert_eq!(t.goal_live_p50_le_1_3x_replay, Some("pass"));
        let t = StepTime::of(&slow, &replay, std::time::Duration::ZERO);
        assert_eq!(t.goal_live_p999_le_1ms, Some("fail"));
        let none = StepTime::of(&[], &[], std::time::Duration::ZERO);
        assert_eq!((none.cycles, none.live_over_replay_p50), (0, None));
        assert_eq!(none.goal_live_p999_le_1ms, None);
    }

    #[test]
    fn the_first_differing_field_is_named() {
        let a = JointCommand::default();
        let mut b = a;
        assert!(first_difference(&a, &b).is_none());
        b.q_rad[2] = 0.5;
        b.mode = 0;
        let (field, rec, re) = first_difference(&a, &b).unwrap();
        assert_eq!(field, "q_rad");
        assert!(rec.starts_with("0e0"), "{rec}");
        assert!(re.contains("5e-1"), "{re}");
    }
}
