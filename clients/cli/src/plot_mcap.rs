//! `apprentice plot FILE.mcap --what latency|trajectory|reward`: SVG plots
//! of a recording made by `apprentice-recorder`.
//!
//! Only the recorder's **exact** channels are read: topic `/` + the
//! service name (`/apprentice/status`, ...), message encoding
//! [`MESSAGE_ENCODING`], schema name the payload's iceoryx2 type name
//! (`apprentice::DaemonStatus/3`), each message the sample's `#[repr(C)]`
//! bytes. A channel whose schema names another version of a type is refused
//! rather than misread. Times on the plots are the samples' own `stamp_ns`
//! (the MCAP publish time), in seconds from the first one plotted.
//!
//! Three layers: [`read_recording`] decodes the file (pure, bytes in);
//! [`latency_series`], [`trajectory_series`] and [`reward_series`] extract
//! what a plot shows (pure); the `draw_*` functions turn that into SVG.
//!
//! A file that is not MCAP, lacks the channel a plot needs, or holds an
//! unknown layout is an error naming what was found. A file cut short (a
//! recorder killed mid-write) is plotted up to where it can be read, with a
//! warning; with nothing readable it is an error.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use apprentice_daemon::robot::{JointVector, RobotModel};
use apprentice_learner::plot::{tick_label, whole_label};
use apprentice_recorder::layout::schema_layout;
use apprentice_recorder::walk::{FileEnd, walk};
use iceoryx2::prelude::ZeroCopySend;
use mcap::records::Record;
use plotters::prelude::*;
use shm_schemas::{
    DaemonStatus, GraspOutcome, GraspResult, IkCycleTrace, JointState, MAX_JOINTS, MAX_OBSTACLES,
    TaskCycleTrace, TaskSetpoint, WorldTruth, services,
};

type AnyError = Box<dyn std::error::Error>;

/// Message encoding of the recorder's exact channels (its
/// `layout::MESSAGE_ENCODING`).
pub const MESSAGE_ENCODING: &str = "apprentice-repr-c";
/// The first bytes of every MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// What to plot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// The daemon's IK wake-up lateness and compute percentiles, the task
    /// loop's compute percentiles and the IK rate over time.
    Latency,
    /// The measured flange path (FK of the joint state) against the task
    /// setpoints: seen from above and per axis over time.
    Trajectory,
    /// The grasp outcomes' reward per trial.
    Reward,
}

impl What {
    fn name(self) -> &'static str {
        match self {
            Self::Latency => "latency",
            Self::Trajectory => "trajectory",
            Self::Reward => "reward",
        }
    }
}

/// `apprentice plot` options.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The recording (MCAP written by `apprentice-recorder` or `apprentice record`).
    pub file: PathBuf,
    /// What to plot.
    #[arg(long, value_enum)]
    pub what: What,
    /// The SVG to write (default: FILE with `_<what>.svg` instead of `.mcap`).
    #[arg(short = 'o', long = "out", value_name = "OUT.svg")]
    pub out: Option<PathBuf>,
    /// Robot for the trajectory's forward kinematics, built-in name or URDF
    /// path (default: the recording's: its `robot` metadata when built in,
    /// else its URDF attachment).
    #[arg(long)]
    pub robot: Option<String>,
}

/// What is wrong with a recording (or with drawing it).
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Not an MCAP file at all.
    #[error("not an MCAP file ({reason})")]
    NotMcap {
        /// Why.
        reason: String,
    },
    /// The file is damaged before any message could be read.
    #[error("truncated or damaged: no message could be read ({reason})")]
    Unreadable {
        /// The reader's error.
        reason: String,
    },
    /// A channel holds another layout than this build reads.
    #[error(
        "{topic} holds {found:?} ({encoding}); this build reads {expected:?} ({MESSAGE_ENCODING}): recorded by another version?"
    )]
    WrongSchema {
        /// The topic.
        topic: String,
        /// The schema name in the file.
        found: String,
        /// Its message encoding.
        encoding: String,
        /// The type name expected.
        expected: &'static str,
    },
    /// A message has the wrong size for its type.
    #[error("{topic}: message {index} is {len} bytes; {type_name} is {expected}")]
    WrongSize {
        /// The topic.
        topic: String,
        /// 0-based index of the message on the topic.
        index: usize,
        /// Its size, bytes.
        len: usize,
        /// The type.
        type_name: &'static str,
        /// The type's size, bytes.
        expected: usize,
    },
    /// The plot needs a topic the recording has no messages on.
    #[error(
        "no messages on {topic} ({MESSAGE_ENCODING}), which the {what} plot needs{hint}; topics with messages: {present}"
    )]
    Missing {
        /// The topic.
        topic: String,
        /// The plot.
        what: &'static str,
        /// How to get it.
        hint: &'static str,
        /// Topics that do have messages.
        present: String,
    },
    /// No robot model for the trajectory.
    #[error("{0}")]
    Robot(String),
    /// The joint state does not fit the robot model.
    #[error(
        "joint_state has {found} joints, robot '{robot}' has {expected}: give the recorded robot with --robot"
    )]
    JointCount {
        /// Joints in the samples.
        found: usize,
        /// The model's name.
        robot: String,
        /// The model's joint count.
        expected: usize,
    },
    /// Drawing failed.
    #[error("drawing the plot failed: {0}")]
    Draw(String),
}

// ---------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------

/// A bus payload that may be copied out of a recorded message.
///
/// # Safety
/// Implement only for `#[repr(C)]` types made of integers and floats (every
/// bit pattern is a valid value), so reading one from any byte buffer of
/// its size is sound.
unsafe trait Wire: Copy + ZeroCopySend {}
// SAFETY: `#[repr(C)]` structs of u64 / f64 / u32 / i32 fields only
// (shm_schemas asserts their layouts).
unsafe impl Wire for DaemonStatus {}
// SAFETY: as above.
unsafe impl Wire for JointState {}
// SAFETY: as above.
unsafe impl Wire for TaskSetpoint {}
// SAFETY: as above.
unsafe impl Wire for GraspOutcome {}
// SAFETY: as above.
unsafe impl Wire for IkCycleTrace {}
// SAFETY: as above.
unsafe impl Wire for TaskCycleTrace {}
// SAFETY: as above (the obstacles are an array of such structs).
unsafe impl Wire for WorldTruth {}

fn type_name<T: Wire>() -> &'static str {
    // SAFETY: `type_name` only returns the name the derive stored.
    unsafe { <T as ZeroCopySend>::type_name() }
}

fn decode<T: Wire>(topic: &str, index: usize, data: &[u8]) -> Result<T, PlotError> {
    if data.len() != core::mem::size_of::<T>() {
        return Err(PlotError::WrongSize {
            topic: topic.to_owned(),
            index,
            len: data.len(),
            type_name: type_name::<T>(),
            expected: core::mem::size_of::<T>(),
        });
    }
    // SAFETY: `T: Wire` (every bit pattern valid) and `data` holds exactly
    // `size_of::<T>()` bytes; `read_unaligned` needs no alignment.
    Ok(unsafe { core::ptr::read_unaligned(data.as_ptr().cast::<T>()) })
}

/// The decoded contents of a recording, each series in file order.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// `apprentice/status`.
    pub status: Vec<DaemonStatus>,
    /// `apprentice/joint_state`.
    pub joint_state: Vec<JointState>,
    /// `apprentice/task_setpoint`.
    pub setpoints: Vec<TaskSetpoint>,
    /// `apprentice/grasp/outcome`.
    pub outcomes: Vec<GraspOutcome>,
    /// `apprentice/trace/ik`.
    pub trace_ik: Vec<IkCycleTrace>,
    /// `apprentice/trace/task`.
    pub trace_task: Vec<TaskCycleTrace>,
    /// `apprentice/world/truth` (the simulator's ground truth).
    pub world: Vec<WorldTruth>,
    /// Every topic with at least one message.
    pub topics: BTreeSet<String>,
    /// Messages read (all topics).
    pub messages: usize,
    /// The `robot` entry of the `apprentice.recorder` metadata.
    pub robot: Option<String>,
    /// The first `application/xml` attachment ending in `.urdf`.
    pub urdf: Option<String>,
    /// Why reading stopped before the file's end (None: read to the end).
    pub truncated: Option<String>,
}

fn topic_of(service: &str) -> String {
    format!("/{service}")
}

/// A schema's name and what its layout document says (type name, size).
type SchemaInfo = (String, Result<(String, usize), String>);

/// A channel as its records describe it.
struct ChannelInfo {
    topic: String,
    message_encoding: String,
    /// The schema's name and what its layout document says.
    schema: Option<SchemaInfo>,
}

fn take<T: Wire>(
    out: &mut Vec<T>,
    ch: &ChannelInfo,
    data: &[u8],
    checked: &mut BTreeSet<String>,
) -> Result<(), PlotError> {
    let topic = &ch.topic;
    if !checked.contains(topic) {
        let found = ch.schema.as_ref().map_or("", |(name, _)| name.as_str());
        let size = core::mem::size_of::<T>();
        let layout_ok = matches!(
            ch.schema.as_ref().map(|(_, l)| l),
            Some(Ok((name, bytes))) if name == type_name::<T>() && *bytes == size
        );
        if found != type_name::<T>() || ch.message_encoding != MESSAGE_ENCODING || !layout_ok {
            return Err(PlotError::WrongSchema {
                topic: topic.clone(),
                found: match ch.schema.as_ref().map(|(_, l)| l) {
                    Some(Ok((name, bytes))) => format!("{found}: layout {name} of {bytes} bytes"),
                    Some(Err(e)) => format!("{found}: {e}"),
                    None => "no schema".to_owned(),
                },
                encoding: ch.message_encoding.clone(),
                expected: type_name::<T>(),
            });
        }
        checked.insert(topic.clone());
    }
    out.push(decode::<T>(topic, out.len(), data)?);
    Ok(())
}

/// Decodes the exact channels the plots use, the robot metadata and the
/// URDF attachment, through the bounded walk of `apprentice_recorder`
/// (every length checked before it is used; damage ends the read with its
/// byte offset in [`Recording::truncated`]).
///
/// # Errors
/// [`PlotError::NotMcap`], [`PlotError::Unreadable`] (nothing readable),
/// [`PlotError::WrongSchema`] (another type name, encoding or layout
/// size), [`PlotError::WrongSize`].
pub fn read_recording(bytes: &[u8]) -> Result<Recording, PlotError> {
    if !bytes.starts_with(MCAP_MAGIC) {
        return Err(PlotError::NotMcap {
            reason: if bytes.is_empty() {
                "the file is empty".to_owned()
            } else {
                "its first bytes are not the MCAP magic".to_owned()
            },
        });
    }
    let mut rec = Recording::default();
    let (status, joints, setpoints, outcomes) = (
        topic_of(services::STATUS),
        topic_of(services::JOINT_STATE),
        topic_of(services::TASK_SETPOINT),
        topic_of(services::GRASP_OUTCOME),
    );
    let (trace_ik, trace_task, world) = (
        topic_of(services::TRACE_IK),
        topic_of(services::TRACE_TASK),
        topic_of(services::WORLD_TRUTH),
    );
    let mut checked = BTreeSet::new();
    let mut schemas: BTreeMap<u16, SchemaInfo> = BTreeMap::new();
    let mut channels: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
    let end = walk(bytes, |r, _at| {
        match r {
            Record::Schema { header, data } => {
                let layout = schema_layout(&header.name, &header.encoding, &data);
                schemas.insert(header.id, (header.name, layout));
            }
            Record::Channel(c) => {
                channels.insert(
                    c.id,
                    ChannelInfo {
                        schema: schemas.get(&c.schema_id).cloned(),
                        topic: c.topic,
                        message_encoding: c.message_encoding,
                    },
                );
            }
            Record::Message { header, data } => {
                // A message of an undefined channel is skipped (the
                // replay names it; a plot only needs its own channels).
                let Some(ch) = channels.get(&header.channel_id) else {
                    return Ok(());
                };
                rec.messages += 1;
                let topic = ch.topic.as_str();
                if !rec.topics.contains(topic) {
                    rec.topics.insert(topic.to_owned());
                }
                if topic == status {
                    take(&mut rec.status, ch, &data, &mut checked)?;
                } else if topic == joints {
                    take(&mut rec.joint_state, ch, &data, &mut checked)?;
                } else if topic == setpoints {
                    take(&mut rec.setpoints, ch, &data, &mut checked)?;
                } else if topic == outcomes {
                    take(&mut rec.outcomes, ch, &data, &mut checked)?;
                } else if topic == trace_ik {
                    take(&mut rec.trace_ik, ch, &data, &mut checked)?;
                } else if topic == trace_task {
                    take(&mut rec.trace_task, ch, &data, &mut checked)?;
                } else if topic == world {
                    take(&mut rec.world, ch, &data, &mut checked)?;
                }
            }
            Record::Metadata(md) if md.name == "apprentice.recorder" => {
                rec.robot = md.metadata.get("robot").cloned();
            }
            Record::Attachment { header, data, .. }
                if rec.urdf.is_none()
                    && header.media_type == "application/xml"
                    && header.name.ends_with(".urdf") =>
            {
                rec.urdf = String::from_utf8(data.into_owned()).ok();
            }
            _ => {}
        }
        Ok(())
    })?;
    if let FileEnd::Damaged { at, reason } = end {
        rec.truncated = Some(format!("{at}: {reason}"));
    }
    if rec.messages == 0
        && let Some(reason) = &rec.truncated
    {
        return Err(PlotError::Unreadable {
            reason: reason.clone(),
        });
    }
    Ok(rec)
}

fn missing(rec: &Recording, service: &str, what: What, hint: &'static str) -> PlotError {
    PlotError::Missing {
        topic: topic_of(service),
        what: what.name(),
        hint,
        present: if rec.topics.is_empty() {
            "none".to_owned()
        } else {
            rec.topics.iter().cloned().collect::<Vec<_>>().join(", ")
        },
    }
}

// ---------------------------------------------------------------------------
// Series
// ---------------------------------------------------------------------------

/// p50, p99 and p99.9 of one figure over time, us.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Percentiles {
    /// Median, us.
    pub p50_us: Vec<f64>,
    /// 99th percentile, us.
    pub p99_us: Vec<f64>,
    /// 99.9th percentile, us.
    pub p999_us: Vec<f64>,
}

impl Percentiles {
    fn push(&mut self, l: &shm_schemas::LatencySummary) {
        self.p50_us.push(l.p50_ns as f64 / 1e3);
        self.p99_us.push(l.p99_ns as f64 / 1e3);
        self.p999_us.push(l.p999_ns as f64 / 1e3);
    }

    fn all(&self) -> impl Iterator<Item = f64> + '_ {
        self.p50_us
            .iter()
            .chain(&self.p99_us)
            .chain(&self.p999_us)
            .copied()
    }
}

/// Percentiles of one figure per interval (not since start), us.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IntervalPercentiles {
    /// Middle of each interval from the first status, s.
    pub t_s: Vec<f64>,
    /// Median, us.
    pub p50_us: Vec<f64>,
    /// 99th percentile, us.
    pub p99_us: Vec<f64>,
    /// Maximum, us.
    pub max_us: Vec<f64>,
    /// The deadline the figure is held against, us.
    pub deadline_us: f64,
}

impl IntervalPercentiles {
    /// Bins `(t_s, value_us)` into intervals of `interval_s` from 0 and
    /// takes each one's nearest-rank percentiles.
    fn of(mut values: Vec<(f64, f64)>, interval_s: f64, deadline_us: f64) -> Self {
        values.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out = Self {
            deadline_us,
            ..Self::default()
        };
        let mut bin: Vec<f64> = Vec::new();
        let mut k = 0i64;
        let flush = |out: &mut Self, bin: &mut Vec<f64>, k: i64| {
            if bin.is_empty() {
                return;
            }
            bin.sort_by(f64::total_cmp);
            let at = |q: f64| bin[((q * bin.len() as f64).ceil() as usize).clamp(1, bin.len()) - 1];
            out.t_s.push((k as f64 + 0.5) * interval_s);
            out.p50_us.push(at(0.5));
            out.p99_us.push(at(0.99));
            out.max_us.push(bin[bin.len() - 1]);
            bin.clear();
        };
        for (t, v) in values {
            let kt = (t / interval_s).floor() as i64;
            if kt != k {
                flush(&mut out, &mut bin, k);
                k = kt;
            }
            bin.push(v);
        }
        flush(&mut out, &mut bin, k);
        out
    }
}

/// Length of the intervals of [`IntervalPercentiles`], s.
pub const LATENCY_INTERVAL_S: f64 = 1.0;

/// The daemon status' loop figures over time (the percentiles are since
/// the daemon's start, as the status carries them), and per interval from
/// the cycle traces when the recording has them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LatencySeries {
    /// IK wake lateness per interval (trace stamps on the IK grid);
    /// deadline: the IK period.
    pub ik_lateness_intervals: Option<IntervalPercentiles>,
    /// Task step time per interval (the trace's `step_us`); deadline: the
    /// task period.
    pub task_step_intervals: Option<IntervalPercentiles>,
    /// Time of each status from the first, s.
    pub t_s: Vec<f64>,
    /// IK wake-up lateness.
    pub ik_lateness: Percentiles,
    /// IK cycle compute time.
    pub ik_compute: Percentiles,
    /// Task-loop cycle compute time.
    pub task_compute: Percentiles,
    /// Measured IK rate, Hz.
    pub ik_rate_hz: Vec<f64>,
}

fn sorted_by_stamp<T: Copy>(v: &[T], stamp: impl Fn(&T) -> u64) -> Vec<T> {
    let mut out: Vec<T> = v.iter().copied().filter(|s| stamp(s) != 0).collect();
    out.sort_by_key(|s| stamp(s));
    out
}

/// The latency plot's data.
///
/// # Errors
/// [`PlotError::Missing`] without status messages.
pub fn latency_series(rec: &Recording) -> Result<LatencySeries, PlotError> {
    let status = sorted_by_stamp(&rec.status, |s| s.stamp_ns);
    let Some(t0) = status.first().map(|s| s.stamp_ns) else {
        return Err(missing(
            rec,
            services::STATUS,
            What::Latency,
            " (record with the daemon running)",
        ));
    };
    let mut out = LatencySeries::default();
    for s in &status {
        out.t_s.push((s.stamp_ns - t0) as f64 / 1e9);
        out.ik_lateness.push(&s.ik_lateness);
        out.ik_compute.push(&s.ik_compute);
        out.task_compute.push(&s.task_compute);
        out.ik_rate_hz.push(s.ik_rate_hz);
    }
    let since = |stamp: u64| (stamp as f64 - t0 as f64) / 1e9;
    let last = status.last();
    let ik_period_ns = last.map_or(0, |s| s.ik_period_ns);
    let ik_period_ns = if ik_period_ns > 0 {
        ik_period_ns
    } else {
        // A status without it: the median spacing of consecutive cycles.
        let mut t: Vec<&IkCycleTrace> = rec.trace_ik.iter().collect();
        t.sort_by_key(|x| x.stamp_ns);
        let mut d: Vec<u64> = t
            .windows(2)
            .filter(|w| w[1].seq == w[0].seq + 1)
            .map(|w| w[1].stamp_ns - w[0].stamp_ns)
            .collect();
        d.sort_unstable();
        d.get(d.len() / 2).copied().unwrap_or(0)
    };
    let mut ik: Vec<u64> = rec
        .trace_ik
        .iter()
        .map(|t| t.stamp_ns)
        .filter(|&s| s >= t0)
        .collect();
    ik.sort_unstable();
    if !ik.is_empty() && ik_period_ns > 0 {
        let lateness = apprentice_daemon::rt::grid_lateness_ns(&ik, ik_period_ns);
        out.ik_lateness_intervals = Some(IntervalPercentiles::of(
            ik.iter()
                .zip(&lateness)
                .map(|(&s, &l)| (since(s), l as f64 / 1e3))
                .collect(),
            LATENCY_INTERVAL_S,
            ik_period_ns as f64 / 1e3,
        ));
    }
    let mut traces: Vec<&TaskCycleTrace> =
        rec.trace_task.iter().filter(|t| t.stamp_ns >= t0).collect();
    traces.sort_by_key(|t| t.stamp_ns);
    let task: Vec<(f64, f64)> = traces
        .iter()
        .map(|t| (since(t.stamp_ns), f64::from(t.step_us)))
        .collect();
    // The task period is not in the status: the median spacing of
    // consecutive cycles (a skipped deadline does not count).
    let mut spacing: Vec<u64> = traces
        .windows(2)
        .filter(|w| w[1].seq == w[0].seq + 1)
        .map(|w| w[1].stamp_ns - w[0].stamp_ns)
        .collect();
    spacing.sort_unstable();
    let task_period_ns = spacing.get(spacing.len() / 2).copied().unwrap_or(0);
    if !task.is_empty() && task_period_ns > 0 {
        out.task_step_intervals = Some(IntervalPercentiles::of(
            task,
            LATENCY_INTERVAL_S,
            task_period_ns as f64 / 1e3,
        ));
    }
    Ok(out)
}

/// A flange position at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPoint {
    /// From the first sample plotted, s.
    pub t_s: f64,
    /// Base frame, m.
    pub base_p_m: [f64; 3],
}

/// The trajectory plot's data.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrajectorySeries {
    /// FK of each joint state.
    pub measured: Vec<TimedPoint>,
    /// Each task setpoint's position.
    pub setpoints: Vec<TimedPoint>,
    /// Samples left out (non-finite values).
    pub skipped: usize,
    /// Each obstacle slot's ground-truth path while active (sim-world's
    /// `apprentice/world/truth`; empty without it).
    pub obstacles: Vec<ObstaclePath>,
    /// The object where the run found it (the first ground truth): the
    /// pick point.
    pub pick_m: Option<[f64; 3]>,
    /// The goal box (the last ground truth): the place point.
    pub place_m: Option<[f64; 3]>,
}

/// One obstacle's ground-truth path.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObstaclePath {
    /// Its slot in `WorldTruth::obstacles`.
    pub slot: usize,
    /// Its class.
    pub class_id: u32,
    /// Cylinder radius, m.
    pub radius_m: f64,
    /// Where it was, base frame.
    pub points: Vec<TimedPoint>,
}

/// The robot model for the trajectory: `--robot`, else the recording's
/// built-in `robot` metadata, else its URDF attachment.
///
/// # Errors
/// [`PlotError::Robot`] when none loads.
pub fn robot_for(rec: &Recording, spec: Option<&str>) -> Result<RobotModel, PlotError> {
    if let Some(spec) = spec {
        return RobotModel::load(spec)
            .map_err(|e| PlotError::Robot(format!("--robot {spec}: {e}")));
    }
    if let Some(name) = rec.robot.as_deref()
        && matches!(name, "panda" | "ur5")
    {
        return RobotModel::builtin(name)
            .map_err(|e| PlotError::Robot(format!("the recorded robot '{name}': {e}")));
    }
    if let Some(xml) = &rec.urdf {
        return RobotModel::from_urdf_str(xml, None)
            .map_err(|e| PlotError::Robot(format!("the recording's URDF attachment: {e}")));
    }
    Err(PlotError::Robot(
        "the recording names no robot (no built-in `robot` metadata, no URDF attachment): give --robot NAME|FILE.urdf".to_owned(),
    ))
}

/// The trajectory plot's data: FK of the measured joints with `robot`,
/// and the setpoints, on one time axis.
///
/// # Errors
/// [`PlotError::Missing`] without joint states; [`PlotError::JointCount`]
/// when the samples do not fit `robot`.
pub fn trajectory_series(
    rec: &Recording,
    robot: &RobotModel,
) -> Result<TrajectorySeries, PlotError> {
    let joints = sorted_by_stamp(&rec.joint_state, |s| s.stamp_ns);
    let setpoints = sorted_by_stamp(&rec.setpoints, |s| s.stamp_ns);
    if joints.is_empty() {
        return Err(missing(
            rec,
            services::JOINT_STATE,
            What::Trajectory,
            " (record with the servo running)",
        ));
    }
    let n = robot.joint_count();
    let t0 = joints
        .first()
        .map(|s| s.stamp_ns)
        .into_iter()
        .chain(setpoints.first().map(|s| s.stamp_ns))
        .min()
        .unwrap_or(0);
    let t = |stamp_ns: u64| stamp_ns.saturating_sub(t0) as f64 / 1e9;
    let mut out = TrajectorySeries::default();
    for s in &joints {
        let count = s.joint_count as usize;
        if count != n {
            return Err(PlotError::JointCount {
                found: count.min(MAX_JOINTS),
                robot: robot.name.clone(),
                expected: n,
            });
        }
        let q = &s.q_rad[..n];
        if !q.iter().all(|v| v.is_finite()) {
            out.skipped += 1;
            continue;
        }
        let mut v = JointVector::zeros();
        v.as_mut_slice()[..n].copy_from_slice(q);
        let p = robot.fk(&v).translation.vector;
        out.measured.push(TimedPoint {
            t_s: t(s.stamp_ns),
            base_p_m: [p.x, p.y, p.z],
        });
    }
    for s in &setpoints {
        if s.base_p_ee_m.iter().all(|v| v.is_finite()) {
            out.setpoints.push(TimedPoint {
                t_s: t(s.stamp_ns),
                base_p_m: s.base_p_ee_m,
            });
        } else {
            out.skipped += 1;
        }
    }
    let world = sorted_by_stamp(&rec.world, |w| w.stamp_ns);
    let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    out.pick_m = world.iter().map(|w| w.object_base_p_m).find(|p| finite(p));
    out.place_m = world
        .iter()
        .rev()
        .map(|w| w.goal_base_p_m)
        .find(|p| finite(p));
    let mut paths: BTreeMap<usize, ObstaclePath> = BTreeMap::new();
    for w in world.iter().filter(|w| w.stamp_ns >= t0) {
        let n = (w.obstacle_count as usize).min(MAX_OBSTACLES);
        for (slot, o) in w.obstacles[..n].iter().enumerate() {
            if o.active == 0 || !finite(&o.base_p_m) || !o.radius_m.is_finite() {
                continue;
            }
            let path = paths.entry(slot).or_insert_with(|| ObstaclePath {
                slot,
                class_id: o.class_id,
                radius_m: o.radius_m,
                points: Vec::new(),
            });
            path.points.push(TimedPoint {
                t_s: t(w.stamp_ns),
                base_p_m: o.base_p_m,
            });
        }
    }
    out.obstacles = paths.into_values().collect();
    Ok(out)
}

/// One grasp outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardPoint {
    /// 1-based, in the order the outcomes were published.
    pub trial: usize,
    /// The learner's trial id.
    pub trial_id: u64,
    /// Eq. 10's reward.
    pub reward: f64,
    /// What happened (`grasped`, `missed`, ...).
    pub result: &'static str,
}

/// The reward plot's data (outcomes with a non-finite reward are left out).
///
/// # Errors
/// [`PlotError::Missing`] without grasp outcomes.
pub fn reward_series(rec: &Recording) -> Result<Vec<RewardPoint>, PlotError> {
    let outcomes = sorted_by_stamp(&rec.outcomes, |o| o.stamp_ns);
    if outcomes.is_empty() {
        return Err(missing(
            rec,
            services::GRASP_OUTCOME,
            What::Reward,
            " (record the grasp services while `apprentice learn grasp` runs)",
        ));
    }
    Ok(outcomes
        .iter()
        .filter(|o| o.reward.is_finite())
        .enumerate()
        .map(|(i, o)| RewardPoint {
            trial: i + 1,
            trial_id: o.trial_id,
            reward: o.reward,
            result: GraspResult::from_u32(o.result).map_or("unknown", GraspResult::name),
        })
        .collect())
}

// ---------------------------------------------------------------------------
// Drawing (SVG, the learner's house style)
// ---------------------------------------------------------------------------

fn range(values: impl Iterator<Item = f64>, pad_fraction: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * pad_fraction).max(1e-3);
    (lo - pad, hi + pad)
}

fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

const COLOURS: [RGBColor; 3] = [
    RGBColor(0, 90, 200),
    RGBColor(230, 120, 0),
    RGBColor(200, 0, 0),
];

/// Draws one figure's percentiles per interval on a log axis with its
/// deadline dashed.
fn draw_intervals(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    caption: &str,
    p: &IntervalPercentiles,
    t1: f64,
) -> Result<(), PlotError> {
    // Room above the deadline (or the largest value) for the legend.
    let top = p
        .max_us
        .iter()
        .copied()
        .fold(p.deadline_us, f64::max)
        .max(10.0)
        * 300.0;
    let mut c = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..t1, (1f64..top).log_scale())
        .map_err(draw_err)?;
    let ft = tick_label(0.0, t1);
    c.configure_mesh()
        .x_desc("t, s")
        .y_desc("us (log)")
        .x_label_formatter(&ft)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(draw_err)?;
    for ((name, v), colour) in [
        ("p50 per second", &p.p50_us),
        ("p99 per second", &p.p99_us),
        ("max per second", &p.max_us),
    ]
    .into_iter()
    .zip(COLOURS)
    {
        c.draw_series(LineSeries::new(
            p.t_s.iter().copied().zip(v.iter().map(|x| x.max(1.0))),
            colour.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    let deadline = BLACK.stroke_width(2);
    c.draw_series(DashedLineSeries::new(
        [(0.0, p.deadline_us), (t1, p.deadline_us)],
        8,
        5,
        deadline,
    ))
    .map_err(draw_err)?
    .label(format!("deadline: the period, {:.0} us", p.deadline_us))
    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], deadline));
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

/// The latency plot as SVG text: per second (from the cycle traces) the
/// IK wake lateness and the task step against their periods, the status'
/// IK compute since start, and the IK rate. Without traces in the file the
/// first two are the status' since-start figures, and say so.
///
/// # Errors
/// [`PlotError::Draw`].
pub fn draw_latency(s: &LatencySeries, title: &str) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1100, 1300)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
        let panels = root.split_evenly((4, 1));
        let t1 = s.t_s.last().copied().unwrap_or(1.0).max(1e-3);
        let ft = tick_label(0.0, t1);
        let cumulative = |area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
                          caption: &str,
                          p: &Percentiles|
         -> Result<(), PlotError> {
            let (_, y1) = range(p.all(), 0.05);
            let mut c = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(0f64..t1, 0f64..y1.max(1.0))
                .map_err(draw_err)?;
            let fy = tick_label(0.0, y1.max(1.0));
            c.configure_mesh()
                .x_desc("t, s")
                .y_desc("us")
                .x_label_formatter(&ft)
                .y_label_formatter(&fy)
                .draw()
                .map_err(draw_err)?;
            for ((name, v), colour) in [
                ("p50 since start", &p.p50_us),
                ("p99 since start", &p.p99_us),
                ("p99.9 since start", &p.p999_us),
            ]
            .into_iter()
            .zip(COLOURS)
            {
                c.draw_series(LineSeries::new(
                    s.t_s.iter().copied().zip(v.iter().copied()),
                    colour.stroke_width(2),
                ))
                .map_err(draw_err)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            }
            // Since-start figures settle: the upper right is the emptiest.
            c.configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(draw_err)
        };
        match &s.ik_lateness_intervals {
            Some(p) => draw_intervals(
                &panels[0],
                "IK wake-up lateness, per second (cycle traces)",
                p,
                t1,
            )?,
            None => cumulative(
                &panels[0],
                "IK wake-up lateness since start (the status; no IK traces in the file)",
                &s.ik_lateness,
            )?,
        }
        match &s.task_step_intervals {
            Some(p) => draw_intervals(
                &panels[1],
                "task-loop step, per second (cycle traces)",
                p,
                t1,
            )?,
            None => cumulative(
                &panels[1],
                "task-loop cycle compute since start (the status; no task traces in the file)",
                &s.task_compute,
            )?,
        }
        cumulative(
            &panels[2],
            "IK cycle compute since start (the status; the traces do not time it)",
            &s.ik_compute,
        )?;
        let (r0, r1) = range(s.ik_rate_hz.iter().copied(), 0.1);
        let mut c = ChartBuilder::on(&panels[3])
            .caption("IK loop rate", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..t1, r0..r1)
            .map_err(draw_err)?;
        let fr = tick_label(r0, r1);
        c.configure_mesh()
            .x_desc("t, s")
            .y_desc("Hz")
            .x_label_formatter(&ft)
            .y_label_formatter(&fr)
            .draw()
            .map_err(draw_err)?;
        c.draw_series(LineSeries::new(
            s.t_s.iter().copied().zip(s.ik_rate_hz.iter().copied()),
            BLUE.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label("measured rate (the status)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

/// The trajectory plot as SVG text: the top view (x up, y to the left, as
/// seen from above the base) and x, y, z over time.
///
/// # Errors
/// [`PlotError::Draw`].
pub fn draw_trajectory(s: &TrajectorySeries, title: &str) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1400, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
        let (left, right) = root.split_horizontally(620);
        let all = s.measured.iter().chain(&s.setpoints);
        // Obstacles with their footprints: the extent holds them whole.
        let marks: Vec<[f64; 3]> = s
            .obstacles
            .iter()
            .flat_map(|o| {
                o.points.iter().flat_map(move |p| {
                    let [x, y, z] = p.base_p_m;
                    let r = o.radius_m;
                    [[x - r, y - r, z], [x + r, y + r, z]]
                })
            })
            .chain(s.pick_m)
            .chain(s.place_m)
            .collect();
        let xs = all
            .clone()
            .map(|p| p.base_p_m[0])
            .chain(marks.iter().map(|p| p[0]));
        let ys = all
            .clone()
            .map(|p| p.base_p_m[1])
            .chain(marks.iter().map(|p| p[1]));
        let (x0, x1) = range(xs, 0.05);
        let (y0, y1) = range(ys, 0.05);
        let span = (x1 - x0).max(y1 - y0);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        // The upper quarter (larger x) stays free for the legend.
        let (v0, v1) = (cx - 0.5 * span, cx + 0.5 * span + 0.35 * span);
        let (h0, h1) = (cy + 0.5 * span, cy - 0.5 * span);
        let mut top = ChartBuilder::on(&left)
            .caption("flange seen from above (base frame)", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(55)
            .build_cartesian_2d(h0..h1, v0..v1)
            .map_err(draw_err)?;
        let (fh, fv) = (tick_label(h1, h0), tick_label(v0, v1));
        top.configure_mesh()
            .x_desc("y, m")
            .y_desc("x, m")
            .x_label_formatter(&fh)
            .y_label_formatter(&fv)
            .draw()
            .map_err(draw_err)?;
        let grey = RGBColor(120, 120, 120);
        for (i, o) in s.obstacles.iter().enumerate() {
            let path = top
                .draw_series(LineSeries::new(
                    o.points.iter().map(|p| (p.base_p_m[1], p.base_p_m[0])),
                    grey.stroke_width(1),
                ))
                .map_err(draw_err)?;
            if i == 0 {
                path.label("obstacle path (ground truth)")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], grey));
            }
            // Its footprint, to scale, where it started and where it ended.
            let ends = [o.points.first(), o.points.last()];
            let footprint = top
                .draw_series(ends.into_iter().flatten().map(|p| {
                    let c = p.base_p_m;
                    Polygon::new(
                        (0..24)
                            .map(|k| {
                                let a = k as f64 / 24.0 * std::f64::consts::TAU;
                                (c[1] + o.radius_m * a.sin(), c[0] + o.radius_m * a.cos())
                            })
                            .collect::<Vec<_>>(),
                        grey.mix(0.3).filled(),
                    )
                }))
                .map_err(draw_err)?;
            if i == 0 {
                footprint
                    .label("obstacle at the start and the end, to scale")
                    .legend(move |(x, y)| Circle::new((x + 9, y), 5, grey.mix(0.3).filled()));
            }
        }
        let green = RGBColor(0, 150, 60);
        if let Some(p) = s.pick_m {
            top.draw_series(std::iter::once(Cross::new(
                (p[1], p[0]),
                7,
                green.stroke_width(3),
            )))
            .map_err(draw_err)?
            .label("pick: the object where the run found it")
            .legend(move |(x, y)| Cross::new((x + 9, y), 6, green.stroke_width(3)));
        }
        if let Some(p) = s.place_m {
            top.draw_series(std::iter::once(TriangleMarker::new(
                (p[1], p[0]),
                8,
                green.filled(),
            )))
            .map_err(draw_err)?
            .label("place: the goal box")
            .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 6, green.filled()));
        }
        // Setpoints wide and pale under the measured path, so both show
        // where they coincide.
        let measured_style = BLUE.stroke_width(1);
        let setpoint_style = RED.mix(0.35).stroke_width(6);
        top.draw_series(LineSeries::new(
            s.setpoints.iter().map(|p| (p.base_p_m[1], p.base_p_m[0])),
            setpoint_style,
        ))
        .map_err(draw_err)?
        .label("setpoints")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], setpoint_style));
        top.draw_series(LineSeries::new(
            s.measured.iter().map(|p| (p.base_p_m[1], p.base_p_m[0])),
            measured_style,
        ))
        .map_err(draw_err)?
        .label("measured (FK of the joint state)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], measured_style));
        top.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
        let t1 = all.map(|p| p.t_s).fold(0.0f64, f64::max).max(1e-3);
        let ft = tick_label(0.0, t1);
        for (axis, area) in right.split_evenly((3, 1)).iter().enumerate() {
            let (v0, v1) = range(
                s.measured
                    .iter()
                    .chain(&s.setpoints)
                    .map(|p| p.base_p_m[axis]),
                0.05,
            );
            let mut c = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(0f64..t1, v0..v1)
                .map_err(draw_err)?;
            let fa = tick_label(v0, v1);
            c.configure_mesh()
                .x_desc("t, s")
                .y_desc(format!("{}, m", ["x", "y", "z"][axis]))
                .x_label_formatter(&ft)
                .y_label_formatter(&fa)
                .draw()
                .map_err(draw_err)?;
            c.draw_series(LineSeries::new(
                s.setpoints.iter().map(|p| (p.t_s, p.base_p_m[axis])),
                setpoint_style,
            ))
            .map_err(draw_err)?;
            c.draw_series(LineSeries::new(
                s.measured.iter().map(|p| (p.t_s, p.base_p_m[axis])),
                measured_style,
            ))
            .map_err(draw_err)?;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

fn result_colour(result: &str) -> RGBColor {
    match result {
        "grasped" => RGBColor(0, 150, 60),
        "missed" => RGBColor(230, 120, 0),
        _ => RGBColor(200, 0, 0),
    }
}

/// Trials in the running mean of the reward plot.
const MEAN_WINDOW: usize = 10;

/// The reward plot as SVG text: every outcome's reward (coloured by
/// result) and the mean over the last [`MEAN_WINDOW`] trials.
///
/// # Errors
/// [`PlotError::Draw`].
pub fn draw_reward(points: &[RewardPoint], title: &str) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1100, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let n = points.len().max(1) as f64;
        let (r0, r1) = range(points.iter().map(|p| p.reward).chain([-1.0, 1.0]), 0.05);
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.5f64..n + 0.5, r0..r1)
            .map_err(draw_err)?;
        let fy = tick_label(r0, r1);
        c.configure_mesh()
            .x_desc("trial (in the order of the outcomes)")
            .y_desc("reward (eq. 10)")
            .x_label_formatter(&whole_label)
            .y_label_formatter(&fy)
            .draw()
            .map_err(draw_err)?;
        let mean: Vec<(f64, f64)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let w = &points[i.saturating_sub(MEAN_WINDOW - 1)..=i];
                (
                    p.trial as f64,
                    w.iter().map(|q| q.reward).sum::<f64>() / w.len() as f64,
                )
            })
            .collect();
        c.draw_series(LineSeries::new(mean, BLUE.stroke_width(2)))
            .map_err(draw_err)?
            .label(format!("mean of the last {MEAN_WINDOW}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        for result in [
            "grasped",
            "missed",
            "collision",
            "workspace",
            "no_samples",
            "unknown",
        ] {
            let colour = result_colour(result);
            let these: Vec<&RewardPoint> = points.iter().filter(|p| p.result == result).collect();
            if these.is_empty() {
                continue;
            }
            c.draw_series(
                these
                    .iter()
                    .map(|p| Circle::new((p.trial as f64, p.reward), 4, colour.filled())),
            )
            .map_err(draw_err)?
            .label(result)
            .legend(move |(x, y)| Circle::new((x + 9, y), 4, colour.filled()));
        }
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

// ---------------------------------------------------------------------------
// The command
// ---------------------------------------------------------------------------

/// The default output: FILE with `_<what>.svg` instead of its extension.
pub fn default_out(file: &Path, what: What) -> PathBuf {
    let stem = file
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    file.with_file_name(format!("{stem}_{}.svg", what.name()))
}

/// `apprentice plot FILE.mcap --what ... [-o OUT.svg]`.
///
/// # Errors
/// The file cannot be read or is not a usable recording (the message
/// names the file); the SVG cannot be written.
pub fn run(args: &PlotArgs) -> Result<ExitCode, AnyError> {
    let file = args.file.display().to_string();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.file, args.what));
    if out
        .extension()
        .is_none_or(|e| !e.eq_ignore_ascii_case("svg"))
    {
        return Err(format!(
            "-o {}: only SVG is written; give a file ending in .svg",
            out.display()
        )
        .into());
    }
    let bytes = std::fs::read(&args.file).map_err(|e| format!("cannot read {file}: {e}"))?;
    let at = |e: PlotError| format!("{file}: {e}");
    let rec = read_recording(&bytes).map_err(at)?;
    if let Some(why) = &rec.truncated {
        eprintln!(
            "apprentice: warning: {file} is truncated or damaged ({why}); plotting the {} messages before that",
            rec.messages
        );
    }
    let name = args
        .file
        .file_name()
        .map_or_else(|| file.clone(), |n| n.to_string_lossy().into_owned());
    let (svg, summary) = match args.what {
        What::Latency => {
            let s = latency_series(&rec).map_err(at)?;
            let span = s.t_s.last().copied().unwrap_or(0.0);
            (
                draw_latency(&s, &format!("{name}: daemon loop timing")).map_err(at)?,
                format!("{} status samples over {span:.1} s", s.t_s.len()),
            )
        }
        What::Trajectory => {
            let robot = robot_for(&rec, args.robot.as_deref()).map_err(at)?;
            let s = trajectory_series(&rec, &robot).map_err(at)?;
            if s.skipped > 0 {
                eprintln!(
                    "apprentice: warning: {} samples with non-finite values left out",
                    s.skipped
                );
            }
            (
                draw_trajectory(&s, &format!("{name}: flange path ({})", robot.name))
                    .map_err(at)?,
                format!(
                    "{} joint states, {} setpoints",
                    s.measured.len(),
                    s.setpoints.len()
                ),
            )
        }
        What::Reward => {
            let p = reward_series(&rec).map_err(at)?;
            (
                draw_reward(&p, &format!("{name}: grasp reward per trial")).map_err(at)?,
                format!("{} grasp outcomes", p.len()),
            )
        }
    };
    std::fs::write(&out, svg).map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    println!("wrote {} ({}: {summary})", out.display(), args.what.name());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::io::Cursor;

    use apprentice_daemon::robot::PANDA_READY_RAD;

    fn bytes_of<T: Wire>(v: &T) -> &[u8] {
        // SAFETY: test helper for the padding-free wire types (their
        // layouts are asserted in shm_schemas and the recorder), so every
        // byte is initialised.
        unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
    }

    /// A small recording with the recorder's exact-channel conventions.
    struct Writer {
        w: mcap::Writer<Cursor<Vec<u8>>>,
        seq: BTreeMap<u16, u32>,
    }

    impl Writer {
        fn new() -> Self {
            let mut w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .chunk_size(Some(4096))
                .create(Cursor::new(Vec::new()))
                .unwrap();
            w.write_metadata(&mcap::records::Metadata {
                name: "apprentice.recorder".into(),
                metadata: BTreeMap::from([("robot".to_owned(), "panda".to_owned())]),
            })
            .unwrap();
            Self {
                w,
                seq: BTreeMap::new(),
            }
        }

        /// An exact channel whose layout document names `schema` and the
        /// size of the payload of that name (0 for an unknown name).
        fn channel(&mut self, service: &str, schema: &str) -> u16 {
            let size = [
                (type_name::<DaemonStatus>(), size_of::<DaemonStatus>()),
                (type_name::<JointState>(), size_of::<JointState>()),
                (type_name::<TaskSetpoint>(), size_of::<TaskSetpoint>()),
                (type_name::<GraspOutcome>(), size_of::<GraspOutcome>()),
                (type_name::<IkCycleTrace>(), size_of::<IkCycleTrace>()),
                (type_name::<TaskCycleTrace>(), size_of::<TaskCycleTrace>()),
                (type_name::<WorldTruth>(), size_of::<WorldTruth>()),
            ]
            .iter()
            .find(|(n, _)| *n == schema)
            .map_or(0, |(_, s)| *s);
            self.channel_with_layout(service, schema, schema, size)
        }

        fn channel_with_layout(
            &mut self,
            service: &str,
            schema: &str,
            layout_name: &str,
            size_bytes: usize,
        ) -> u16 {
            let doc = serde_json::json!({ "type_name": layout_name, "size_bytes": size_bytes });
            let sid = self
                .w
                .add_schema(
                    schema,
                    "apprentice-layout",
                    &serde_json::to_vec(&doc).unwrap(),
                )
                .unwrap();
            self.w
                .add_channel(
                    sid,
                    &format!("/{service}"),
                    MESSAGE_ENCODING,
                    &BTreeMap::new(),
                )
                .unwrap()
        }

        fn put(&mut self, channel: u16, stamp_ns: u64, data: &[u8]) {
            let seq = self.seq.entry(channel).or_default();
            *seq += 1;
            self.w
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: *seq,
                        log_time: stamp_ns + 1000,
                        publish_time: stamp_ns,
                    },
                    data,
                )
                .unwrap();
        }

        fn finish(mut self) -> Vec<u8> {
            self.w.finish().unwrap();
            self.w.into_inner().into_inner()
        }
    }

    const T0_NS: u64 = 5_000_000_000;

    fn recording() -> Vec<u8> {
        let mut w = Writer::new();
        let status = w.channel(services::STATUS, type_name::<DaemonStatus>());
        let joints = w.channel(services::JOINT_STATE, type_name::<JointState>());
        let setpoints = w.channel(services::TASK_SETPOINT, type_name::<TaskSetpoint>());
        let outcomes = w.channel(services::GRASP_OUTCOME, type_name::<GraspOutcome>());
        for i in 0..20u64 {
            let stamp_ns = T0_NS + i * 100_000_000;
            let mut s = DaemonStatus {
                stamp_ns,
                seq: i + 1,
                ik_rate_hz: 250.0,
                ..DaemonStatus::default()
            };
            s.ik_lateness.p99_ns = 10_000 + i * 1000;
            s.ik_compute.p50_ns = 3_000;
            s.task_compute.p999_ns = 2_000_000;
            w.put(status, stamp_ns, bytes_of(&s));
        }
        for i in 0..50u64 {
            let stamp_ns = T0_NS + 50_000_000 + i * 4_000_000;
            let mut q = JointState {
                stamp_ns,
                seq: i + 1,
                joint_count: 7,
                ..JointState::default()
            };
            q.q_rad[..7].copy_from_slice(&PANDA_READY_RAD);
            q.q_rad[0] = i as f64 * 0.01;
            w.put(joints, stamp_ns, bytes_of(&q));
            let sp = TaskSetpoint {
                stamp_ns: stamp_ns + 1_000_000,
                seq: i + 1,
                base_p_ee_m: [0.4, 0.01 * i as f64, 0.5],
                ..TaskSetpoint::default()
            };
            w.put(setpoints, sp.stamp_ns, bytes_of(&sp));
        }
        for (i, (reward, result)) in [
            (0.9, GraspResult::Grasped),
            (0.0, GraspResult::Missed),
            (-1.0, GraspResult::Collision),
        ]
        .into_iter()
        .enumerate()
        {
            let o = GraspOutcome {
                stamp_ns: T0_NS + i as u64,
                trial_id: 40 + i as u64,
                reward,
                result: result as u32,
                ..GraspOutcome::default()
            };
            w.put(outcomes, o.stamp_ns, bytes_of(&o));
        }
        // 2 s of IK traces on a 4 ms grid: every wake 10 us late, every
        // 100th 300 us late; task traces at 20 ms, step 100 us, every 50th
        // 1.5 ms.
        let ik = w.channel(services::TRACE_IK, type_name::<IkCycleTrace>());
        let task = w.channel(services::TRACE_TASK, type_name::<TaskCycleTrace>());
        for i in 0..500u64 {
            let late = if i % 100 == 7 { 300_000 } else { 10_000 };
            let t = IkCycleTrace {
                stamp_ns: T0_NS + 2_000_000 + i * 4_000_000 + late,
                seq: i + 1,
                ..IkCycleTrace::default()
            };
            w.put(ik, t.stamp_ns, bytes_of(&t));
        }
        for i in 0..100u64 {
            let t = TaskCycleTrace {
                stamp_ns: T0_NS + 1_000_000 + i * 20_000_000,
                seq: i + 1,
                step_us: if i % 50 == 3 { 1500 } else { 100 },
                ..TaskCycleTrace::default()
            };
            w.put(task, t.stamp_ns, bytes_of(&t));
        }
        // Ground truth: the object, the goal and one obstacle walking.
        let world = w.channel(services::WORLD_TRUTH, type_name::<WorldTruth>());
        for i in 0..10u64 {
            let mut t = WorldTruth {
                stamp_ns: T0_NS + 60_000_000 + i * 20_000_000,
                seq: i + 1,
                object_base_p_m: [0.5, -0.1, 0.02],
                goal_base_p_m: [0.4, 0.25, 0.02],
                obstacle_count: 1,
                ..WorldTruth::default()
            };
            t.obstacles[0].active = 1;
            t.obstacles[0].radius_m = 0.04;
            t.obstacles[0].base_p_m = [0.45, -0.2 + 0.04 * i as f64, 0.02];
            w.put(world, t.stamp_ns, bytes_of(&t));
        }
        w.finish()
    }

    /// Renders `svg` to PNG; the share of pixels drawn (not white).
    fn rendered_ink(svg: &str) -> f64 {
        let opts = resvg::usvg::Options::default();
        let tree = resvg::usvg::Tree::from_str(svg, &opts, &resvg::usvg::Resolvers::default())
            .expect("the SVG parses");
        let size = tree.size().to_int_size();
        let mut pix = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
        resvg::render(
            &tree,
            resvg::tiny_skia::Transform::default(),
            &mut pix.as_mut(),
        );
        let png = pix.encode_png().unwrap();
        assert!(png.len() > 1000);
        // APPRENTICE_PLOT_DIR=dir keeps the rendered plots, to look at.
        if let Some(dir) = std::env::var_os("APPRENTICE_PLOT_DIR") {
            let name = std::thread::current()
                .name()
                .unwrap_or("plot")
                .replace("::", "_");
            std::fs::write(Path::new(&dir).join(format!("{name}.png")), &png).unwrap();
        }
        let drawn = pix
            .pixels()
            .iter()
            .filter(|p| p.red() < 250 || p.blue() < 250);
        drawn.count() as f64 / pix.pixels().len() as f64
    }

    /// Each `<text>` element's text (plotters writes it on a line of its own).
    fn texts(svg: &str) -> Vec<String> {
        svg.split("<text")
            .skip(1)
            .filter_map(|t| Some(t.split_once('>')?.1.split_once("</text>")?.0.trim()))
            .map(|t| t.replace("&apos;", "'").replace("&amp;", "&"))
            .collect()
    }

    fn assert_legend(svg: &str, entries: &[&str]) {
        assert!(rendered_ink(svg) > 0.01, "a blank plot");
        let t = texts(svg);
        for e in entries {
            assert!(
                t.iter().any(|x| x.contains(e)),
                "no legend entry {e:?} in {t:?}"
            );
        }
        let negative_zero = |x: &&String| x.starts_with('-') && x.parse::<f64>() == Ok(0.0);
        assert!(!t.iter().any(|x| negative_zero(&x)), "a -0 label in {t:?}");
    }

    #[test]
    fn latency_intervals_come_from_the_traces_with_the_periods_as_deadlines() {
        let rec = read_recording(&recording()).unwrap();
        let s = latency_series(&rec).unwrap();
        let ik = s.ik_lateness_intervals.as_ref().unwrap();
        assert_eq!(ik.deadline_us, 4000.0);
        // 250 wakes per second; the grid is the earliest wake (10 us late),
        // so the lateness is 0 but for the 300 us ones (290 beyond).
        assert_eq!(ik.t_s, [0.5, 1.5]);
        assert_eq!(ik.p50_us[0], 0.0);
        assert_eq!(ik.max_us[0], 290.0);
        let task = s.task_step_intervals.as_ref().unwrap();
        assert_eq!(task.deadline_us, 20_000.0);
        assert_eq!(task.p50_us[0], 100.0);
        assert_eq!(task.max_us[0], 1500.0);
        assert_eq!(task.max_us[1], 1500.0);
        let svg = draw_latency(&s, "test").unwrap();
        assert_legend(
            &svg,
            &[
                "IK wake-up lateness, per second (cycle traces)",
                "task-loop step, per second (cycle traces)",
                "p50 per second",
                "p99 per second",
                "max per second",
                "deadline: the period, 4000 us",
                "deadline: the period, 20000 us",
                "p99.9 since start",
                "measured rate (the status)",
            ],
        );
        // Without traces: the status' figures, said to be since start.
        let mut bare = rec.clone();
        bare.trace_ik.clear();
        bare.trace_task.clear();
        let s = latency_series(&bare).unwrap();
        assert!(s.ik_lateness_intervals.is_none() && s.task_step_intervals.is_none());
        let svg = draw_latency(&s, "test").unwrap();
        assert!(
            svg.contains("IK wake-up lateness since start (the status; no IK traces in the file)")
        );
    }

    #[test]
    fn the_trajectory_shows_the_obstacles_and_the_pick_and_place_points() {
        let rec = read_recording(&recording()).unwrap();
        let robot = robot_for(&rec, None).unwrap();
        let s = trajectory_series(&rec, &robot).unwrap();
        assert_eq!(s.pick_m, Some([0.5, -0.1, 0.02]));
        assert_eq!(s.place_m, Some([0.4, 0.25, 0.02]));
        assert_eq!(s.obstacles.len(), 1);
        assert_eq!(s.obstacles[0].points.len(), 10);
        assert!((s.obstacles[0].points[9].base_p_m[1] - 0.16).abs() < 1e-12);
        let svg = draw_trajectory(&s, "test").unwrap();
        assert_legend(
            &svg,
            &[
                "setpoints",
                "measured (FK of the joint state)",
                "obstacle path (ground truth)",
                "obstacle at the start and the end, to scale",
                "pick: the object where the run found it",
                "place: the goal box",
            ],
        );
    }

    #[test]
    fn latency_series_follows_the_recorded_status() {
        let rec = read_recording(&recording()).unwrap();
        assert!(rec.truncated.is_none());
        assert_eq!(rec.robot.as_deref(), Some("panda"));
        let s = latency_series(&rec).unwrap();
        assert_eq!(s.t_s.len(), 20);
        assert_eq!(s.t_s[0], 0.0);
        assert!((s.t_s[19] - 1.9).abs() < 1e-9);
        assert_eq!(s.ik_lateness.p99_us[0], 10.0);
        assert_eq!(s.ik_lateness.p99_us[19], 29.0);
        assert_eq!(s.ik_compute.p50_us[5], 3.0);
        assert_eq!(s.task_compute.p999_us[3], 2000.0);
        assert!(s.ik_rate_hz.iter().all(|&r| r == 250.0));
        let svg = draw_latency(&s, "test").unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("IK loop rate"),
            "{svg:.200}"
        );
    }

    #[test]
    fn trajectory_is_the_fk_of_the_joints_against_the_setpoints() {
        let rec = read_recording(&recording()).unwrap();
        let robot = robot_for(&rec, None).unwrap();
        let s = trajectory_series(&rec, &robot).unwrap();
        assert_eq!(s.measured.len(), 50);
        assert_eq!(s.setpoints.len(), 50);
        // One time axis from the first joint state.
        assert_eq!(s.measured[0].t_s, 0.0);
        assert!((s.setpoints[0].t_s - 0.001).abs() < 1e-9);
        assert_eq!(s.setpoints[10].base_p_m, [0.4, 0.1, 0.5]);
        // The FK of the recorded joints, independently of the series code.
        let mut q = JointVector::zeros();
        q.as_mut_slice()[..7].copy_from_slice(&PANDA_READY_RAD);
        q[0] = 0.2;
        let p = robot.fk(&q).translation.vector;
        let m = s.measured[20].base_p_m;
        assert!(
            (m[0] - p.x).abs() < 1e-12 && (m[1] - p.y).abs() < 1e-12 && (m[2] - p.z).abs() < 1e-12
        );
        let svg = draw_trajectory(&s, "test").unwrap();
        assert!(svg.contains("measured (FK of the joint state)"));
    }

    #[test]
    fn reward_series_numbers_the_outcomes_in_order() {
        let rec = read_recording(&recording()).unwrap();
        let p = reward_series(&rec).unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!((p[0].trial, p[0].trial_id, p[0].reward), (1, 40, 0.9));
        assert_eq!(p[1].result, "missed");
        assert_eq!((p[2].trial, p[2].result), (3, "collision"));
        let svg = draw_reward(&p, "test").unwrap();
        assert_legend(
            &svg,
            &["mean of the last 10", "grasped", "missed", "collision"],
        );
        // Whole trial numbers: "2", not "2.0".
        let t = texts(&svg);
        assert!(
            t.iter().any(|x| x == "2") && !t.iter().any(|x| x == "2.0"),
            "{t:?}"
        );
    }

    #[test]
    fn foreign_and_empty_files_are_refused_clearly() {
        let e = read_recording(b"PK\x03\x04 a zip file").unwrap_err();
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
        let e = read_recording(b"").unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        // An MCAP file of another tool: the plot names what it lacks.
        let mut w = Writer::new();
        let sid = w.w.add_schema("foo.Bar", "jsonschema", b"{}").unwrap();
        let ch =
            w.w.add_channel(sid, "/camera", "json", &BTreeMap::new())
                .unwrap();
        w.put(ch, 1, b"{}");
        let rec = read_recording(&w.finish()).unwrap();
        let e = latency_series(&rec).unwrap_err().to_string();
        assert!(
            e.contains("/apprentice/status") && e.contains("/camera"),
            "{e}"
        );
        let e = reward_series(&rec).unwrap_err().to_string();
        assert!(e.contains("apprentice learn grasp"), "{e}");
    }

    #[test]
    fn another_layout_version_is_refused_not_misread() {
        let mut w = Writer::new();
        let ch = w.channel(services::STATUS, "apprentice::DaemonStatus/2");
        w.put(ch, 1, &[0u8; 16]);
        let e = read_recording(&w.finish()).unwrap_err().to_string();
        assert!(
            e.contains("apprentice::DaemonStatus/2") && e.contains(type_name::<DaemonStatus>()),
            "{e}"
        );
        let mut w = Writer::new();
        let ch = w.channel(services::STATUS, type_name::<DaemonStatus>());
        w.put(ch, 1, &[0u8; 16]);
        let e = read_recording(&w.finish()).unwrap_err().to_string();
        let size = std::mem::size_of::<DaemonStatus>().to_string();
        assert!(e.contains("16 bytes") && e.contains(&size), "{e}");
    }

    #[test]
    fn a_layout_document_of_another_size_or_name_is_refused() {
        let name = type_name::<JointState>();
        for (layout, size) in [
            (name, 999),
            ("apprentice::JointState/99", size_of::<JointState>()),
        ] {
            let mut w = Writer::new();
            let ch = w.channel_with_layout(services::JOINT_STATE, name, layout, size);
            w.put(ch, 1, &[0u8; size_of::<JointState>()]);
            let e = read_recording(&w.finish()).unwrap_err().to_string();
            assert!(
                e.contains(&format!("layout {layout} of {size} bytes")),
                "{e}"
            );
        }
    }

    #[test]
    fn a_flipped_byte_is_reported_with_its_offset_never_a_panic() {
        let full = recording();
        let mut damaged = 0;
        for i in (8..full.len()).step_by(7) {
            let mut b = full.clone();
            b[i] ^= 0x5a;
            match read_recording(&b) {
                Ok(rec) => {
                    if let Some(why) = rec.truncated {
                        assert!(why.contains("byte offset"), "{why}");
                        damaged += 1;
                    }
                }
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        assert!(damaged > 0);
    }

    #[test]
    fn a_truncated_file_plots_what_is_readable_or_fails_clearly() {
        let full = recording();
        // Cut in the middle: the chunks before the cut still read.
        let half = &full[..full.len() / 2];
        let rec = read_recording(half).unwrap();
        assert!(rec.truncated.is_some());
        assert!(rec.messages > 0);
        // Cut right after the magic: nothing to read.
        let e = read_recording(&full[..12]).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        // Every cut is an error or a partial read, never a panic.
        for cut in (0..full.len()).step_by(97) {
            let _ = read_recording(&full[..cut]);
        }
    }

    #[test]
    fn joint_state_of_another_robot_is_refused() {
        let rec = read_recording(&recording()).unwrap();
        let ur5 = RobotModel::builtin("ur5").unwrap();
        let e = trajectory_series(&rec, &ur5).unwrap_err().to_string();
        assert!(e.contains("7 joints") && e.contains("--robot"), "{e}");
        let none = Recording::default();
        assert!(
            robot_for(&none, None)
                .unwrap_err()
                .to_string()
                .contains("--robot")
        );
    }

    #[test]
    fn default_output_sits_beside_the_recording() {
        assert_eq!(
            default_out(Path::new("/tmp/run.mcap"), What::Latency),
            PathBuf::from("/tmp/run_latency.svg")
        );
    }
}
