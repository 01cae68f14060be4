//! Replay: republishes a recording's exact channels on the bus with their
//! original timing.
//!
//! Two parts:
//!
//! - **Reading** ([`read_exact`], pure: no iceoryx2, no OS calls but the
//!   caller's): walks the MCAP file record by record (top level and inside
//!   chunks), so every problem is told with what and where (the byte
//!   offset of the record or of the chunk holding it). Only the exact
//!   channels (`apprentice-repr-c`) of known services are taken; their
//!   schema must name this build's type name and size (a recording of
//!   another payload version is refused, not misread), and every message
//!   must be as long as its layout. A file that ends early (a killed
//!   recorder) or whose tail is damaged yields the messages before the
//!   damage and a [`FileEnd::Damaged`] saying where it stopped.
//! - **Publishing** ([`Publishers`], [`replay`]): one publisher per replayed
//!   service, opened through `shm_schemas::services` (the single place of
//!   the QoS), created before the first sample so a service whose only
//!   publisher slot is taken (`joint_state` while a sim-servo runs,
//!   `joint_command` while a daemon runs: the joint-rate topics allow one
//!   publisher) is refused up front with [`ReplayError::PublisherTaken`].
//!   Samples keep their recorded bytes (including `stamp_ns` and `seq`);
//!   message `i` is sent at `start + (log_time_i - log_time_0) / speed`, or
//!   back to back with [`Pace::AsFastAsPossible`] (the services use safe
//!   overflow: a reader that does not keep up loses the oldest samples, as
//!   it would live).
//!
//! ```
//! use apprentice_recorder::replay::Pace;
//! assert_eq!(Pace::Speed(2.0).deadline_offset_ns(1_000_000), Some(500_000));
//! assert_eq!(Pace::AsFastAsPossible.deadline_offset_ns(1_000_000), None);
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::time::{Duration, Instant};

use apprentice_daemon::rt::stats::LatencyHistogram;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::prelude::*;
use mcap::records::Record;
use serde::Serialize;
use shm_schemas::services::{self, OpenError};
use shm_schemas::{
    CameraFrameHeader, DaemonStatus, DemoRequest, GraspDemonstration, GraspOutcome, GraspTrial,
    IkCycleTrace, JointCommand, JointState, MpcPlan, ObstacleTracks, PosePath, TaskCycleTrace,
    TaskModel, TaskSetpoint, WorldTruth,
};

use crate::catalog::{SERVICE_COUNT, Service};
use crate::layout::{self, ReprC};

/// Node name of the replayer on the bus.
pub const NODE_NAME: &str = "apprentice-replay";

pub use crate::walk::{FileEnd, Where};

/// A replay could not be done.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Not an MCAP file.
    #[error("not an MCAP file: it does not start with the MCAP magic bytes ({len} bytes long)")]
    NotMcap {
        /// File length, bytes.
        len: usize,
    },
    /// The file is damaged before any replayable message.
    #[error("no message could be read: {reason} ({at})")]
    Unreadable {
        /// Where reading stopped.
        at: Where,
        /// Why.
        reason: String,
    },
    /// An exact channel of a replayed service describes another payload
    /// than this build's.
    #[error(
        "channel {topic} ({at}) holds {recorded}, this build's {service} payload is {ours}; leave it out with --services"
    )]
    SchemaMismatch {
        /// The topic.
        topic: String,
        /// The service.
        service: Service,
        /// Where the channel record is.
        at: Where,
        /// What the file's schema says (type name and size).
        recorded: String,
        /// What this build has.
        ours: String,
    },
    /// A message's length does not match its layout.
    #[error(
        "message {sequence} on {topic} ({at}, log_time {log_time_ns} ns) has {len} bytes, its layout {type_name} has {want}"
    )]
    BadLength {
        /// The topic.
        topic: &'static str,
        /// The message's sequence number in its channel.
        sequence: u32,
        /// Where.
        at: Where,
        /// Its log time, ns.
        log_time_ns: u64,
        /// Its length, bytes.
        len: usize,
        /// The layout's type name.
        type_name: &'static str,
        /// The expected length (the camera: at least), bytes.
        want: usize,
    },
    /// A message refers to a channel that was never defined.
    #[error(
        "message {sequence} ({at}) refers to channel {channel_id}, which the file never defines"
    )]
    UnknownChannel {
        /// The message's sequence number.
        sequence: u32,
        /// The channel id.
        channel_id: u16,
        /// Where.
        at: Where,
    },
    /// None of the selected services is in the file.
    #[error("the file has no exact channel of {wanted}; it has: {present}")]
    NothingToReplay {
        /// The selected services.
        wanted: String,
        /// The exact channels found.
        present: String,
    },
    /// The bus could not be opened.
    #[error(transparent)]
    Bus(#[from] OpenError),
    /// A service's publisher slots are taken.
    #[error(
        "cannot publish on {service}: it allows {max} publisher(s) and {running} already run on bus prefix '{prefix}' (for the joint-rate topics: a sim-servo, daemon or other replay); replay onto a bus where they do not run, or leave the service out with --services"
    )]
    PublisherTaken {
        /// The service.
        service: Service,
        /// Its publisher limit.
        max: usize,
        /// Publishers on it now.
        running: usize,
        /// The bus prefix.
        prefix: String,
    },
    /// Another publisher failure.
    #[error("cannot publish on {service}: {reason}")]
    Publish {
        /// The service.
        service: Service,
        /// What iceoryx2 reported.
        reason: String,
    },
}

/// One exact message.
#[derive(Debug, Clone, Copy)]
pub struct ExactMessage<'a> {
    /// Its service.
    pub service: Service,
    /// Sequence number in its channel.
    pub sequence: u32,
    /// Receive time in the recorder, CLOCK_MONOTONIC ns.
    pub log_time_ns: u64,
    /// The sample's `stamp_ns`.
    pub publish_time_ns: u64,
    /// The `#[repr(C)]` bytes (the camera: header, then pixels).
    pub data: &'a [u8],
    /// Where it is.
    pub at: Where,
}

/// Size and type name of a service's payload (the camera: its header).
pub fn payload_layout(s: Service) -> layout::Layout {
    match s {
        Service::JointState => JointState::layout(),
        Service::JointCommand => JointCommand::layout(),
        Service::TaskSetpoint => TaskSetpoint::layout(),
        Service::ObstacleTracks => ObstacleTracks::layout(),
        Service::Status => DaemonStatus::layout(),
        Service::CameraTop => CameraFrameHeader::layout(),
        Service::WorldTruth => WorldTruth::layout(),
        Service::TaskModel => TaskModel::layout(),
        Service::PosePath => PosePath::layout(),
        Service::GraspTrial => GraspTrial::layout(),
        Service::GraspOutcome => GraspOutcome::layout(),
        Service::DemoRequest => DemoRequest::layout(),
        Service::GraspDemonstration => GraspDemonstration::layout(),
        Service::TraceIk => IkCycleTrace::layout(),
        Service::TraceTask => TaskCycleTrace::layout(),
        Service::MpcPlan => MpcPlan::layout(),
    }
}

struct SchemaInfo {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

/// A known channel: replayed (`Some(service)`) or skipped (`None`).
type Channels = BTreeMap<u16, Option<(Service, &'static str, usize)>>;

/// What the recorded schema document of an exact channel says.
fn recorded_layout(schema: Option<&SchemaInfo>) -> Result<(String, usize), String> {
    let Some(s) = schema else {
        return Err("no schema".into());
    };
    layout::schema_layout(&s.name, &s.encoding, &s.data)
}

struct Walker<'s, F> {
    selected: [bool; SERVICE_COUNT],
    schemas: BTreeMap<u16, SchemaInfo>,
    channels: Channels,
    skipped: &'s mut BTreeMap<String, u64>,
    delivered: u64,
    visit: F,
}

impl<F: FnMut(&ExactMessage) -> Result<(), ReplayError>> Walker<'_, F> {
    fn record(&mut self, rec: Record<'_>, at: Where) -> Result<(), ReplayError> {
        match rec {
            Record::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    SchemaInfo {
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    },
                );
            }
            Record::Channel(c) => {
                let service = Service::from_exact_topic(&c.topic)
                    .filter(|s| self.selected[s.index()])
                    .filter(|_| c.message_encoding == layout::MESSAGE_ENCODING);
                let entry = match service {
                    None => None,
                    Some(service) => {
                        let ours = payload_layout(service);
                        let recorded = recorded_layout(self.schemas.get(&c.schema_id));
                        match recorded {
                            Ok((name, size))
                                if name == ours.type_name && size == ours.size_bytes =>
                            {
                                Some((service, ours.type_name, ours.size_bytes))
                            }
                            other => {
                                return Err(ReplayError::SchemaMismatch {
                                    topic: c.topic,
                                    service,
                                    at,
                                    recorded: match other {
                                        Ok((name, size)) => format!("{name} ({size} bytes)"),
                                        Err(e) => e,
                                    },
                                    ours: format!("{} ({} bytes)", ours.type_name, ours.size_bytes),
                                });
                            }
                        }
                    }
                };
                if entry.is_none() {
                    self.skipped.entry(c.topic.clone()).or_insert(0);
                }
                self.channels.insert(c.id, entry);
            }
            Record::Message { header, data } => {
                let Some(entry) = self.channels.get(&header.channel_id) else {
                    return Err(ReplayError::UnknownChannel {
                        sequence: header.sequence,
                        channel_id: header.channel_id,
                        at,
                    });
                };
                let Some((service, type_name, size)) = *entry else {
                    // Skipped channel: count it under its topic.
                    return Ok(());
                };
                let ok = if service == Service::CameraTop {
                    data.len() >= size
                } else {
                    data.len() == size
                };
                if !ok {
                    return Err(ReplayError::BadLength {
                        topic: service.exact_topic(),
                        sequence: header.sequence,
                        at,
                        log_time_ns: header.log_time,
                        len: data.len(),
                        type_name,
                        want: size,
                    });
                }
                self.delivered += 1;
                (self.visit)(&ExactMessage {
                    service,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: &data,
                    at,
                })?;
            }
            _ => {}
        }
        Ok(())
    }
}

/// What [`read_exact`] found besides the messages.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ReadReport {
    /// How the file ended.
    pub file_end: FileEnd,
    /// Exact messages delivered to the visitor.
    pub messages: u64,
    /// Channels not replayed (JSON views, statistics, services not
    /// selected or unknown to this build).
    pub skipped_channels: Vec<String>,
}

/// Walks `buf` (a whole MCAP file) and calls `visit` with every exact
/// message of the `selected` services, in file order. Stops at the first
/// error `visit` returns.
///
/// # Errors
/// [`ReplayError`]: not MCAP, a schema of another payload version, a
/// message of the wrong length, a file damaged before its first message,
/// or what `visit` returned.
pub fn read_exact(
    buf: &[u8],
    selected: &[Service],
    visit: impl FnMut(&ExactMessage) -> Result<(), ReplayError>,
) -> Result<ReadReport, ReplayError> {
    if buf.len() < mcap::MAGIC.len() || !buf.starts_with(mcap::MAGIC) {
        return Err(ReplayError::NotMcap { len: buf.len() });
    }
    let mut skipped = BTreeMap::new();
    let mut sel = [false; SERVICE_COUNT];
    for s in selected {
        sel[s.index()] = true;
    }
    let mut w = Walker {
        selected: sel,
        schemas: BTreeMap::new(),
        channels: BTreeMap::new(),
        skipped: &mut skipped,
        delivered: 0,
        visit,
    };
    let end = crate::walk::walk(buf, |rec, at| w.record(rec, at))?;
    let delivered = w.delivered;
    drop(w);
    if let FileEnd::Damaged { at, reason } = &end
        && delivered == 0
    {
        return Err(ReplayError::Unreadable {
            at: *at,
            reason: reason.clone(),
        });
    }
    Ok(ReadReport {
        file_end: end,
        messages: delivered,
        skipped_channels: skipped.into_keys().collect(),
    })
}

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// The recorded log-time deltas divided by this factor (> 0).
    Speed(f64),
    /// Back to back, no waiting.
    AsFastAsPossible,
}

impl Pace {
    /// When a message `since_first_ns` after the first (in log time) is
    /// due, relative to the replay's start, ns (`None`: at once).
    pub fn deadline_offset_ns(self, since_first_ns: u64) -> Option<u64> {
        match self {
            Self::Speed(f) => Some((since_first_ns as f64 / f) as u64),
            Self::AsFastAsPossible => None,
        }
    }
}

type Pub<P, H = ()> = Publisher<ipc::Service, P, H>;

enum Port {
    JointState(Pub<JointState>),
    JointCommand(Pub<JointCommand>),
    TaskSetpoint(Pub<TaskSetpoint>),
    ObstacleTracks(Pub<ObstacleTracks>),
    Status(Pub<DaemonStatus>),
    Camera(Pub<[u8], CameraFrameHeader>),
    WorldTruth(Pub<WorldTruth>),
    TaskModel(Pub<TaskModel>),
    PosePath(Pub<PosePath>),
    GraspTrial(Pub<GraspTrial>),
    GraspOutcome(Pub<GraspOutcome>),
    DemoRequest(Pub<DemoRequest>),
    GraspDemonstration(Pub<GraspDemonstration>),
    TraceIk(Pub<IkCycleTrace>),
    TraceTask(Pub<TaskCycleTrace>),
    MpcPlan(Pub<MpcPlan>),
}

/// Sends `data` (exactly `size_of::<T>()` bytes, checked by the reader) as
/// one `T` sample, copied byte for byte into the loaned sample.
fn send_bytes<T: ReprC + fmt::Debug + ZeroCopySend>(
    p: &Pub<T>,
    data: &[u8],
) -> Result<usize, String> {
    if data.len() != core::mem::size_of::<T>() {
        return Err(format!(
            "{} bytes for a {}-byte payload",
            data.len(),
            core::mem::size_of::<T>()
        ));
    }
    let mut s = p.loan_uninit().map_err(|e| format!("loan: {e:?}"))?;
    // SAFETY: `data` has exactly size_of::<T>() bytes (checked above) and
    // does not overlap the freshly loaned sample; `ReprC` types are
    // padding-free structs of integers and floats, so every bit pattern is
    // a valid `T` and the sample is initialised after the copy.
    let s = unsafe {
        core::ptr::copy_nonoverlapping(
            data.as_ptr(),
            s.payload_mut().as_mut_ptr().cast::<u8>(),
            data.len(),
        );
        s.assume_init()
    };
    s.send().map_err(|e| format!("send: {e:?}"))
}

impl Port {
    fn send(&self, data: &[u8]) -> Result<usize, String> {
        match self {
            Self::JointState(p) => send_bytes(p, data),
            Self::JointCommand(p) => send_bytes(p, data),
            Self::TaskSetpoint(p) => send_bytes(p, data),
            Self::ObstacleTracks(p) => send_bytes(p, data),
            Self::Status(p) => send_bytes(p, data),
            Self::WorldTruth(p) => send_bytes(p, data),
            Self::TaskModel(p) => send_bytes(p, data),
            Self::PosePath(p) => send_bytes(p, data),
            Self::GraspTrial(p) => send_bytes(p, data),
            Self::GraspOutcome(p) => send_bytes(p, data),
            Self::DemoRequest(p) => send_bytes(p, data),
            Self::GraspDemonstration(p) => send_bytes(p, data),
            Self::TraceIk(p) => send_bytes(p, data),
            Self::TraceTask(p) => send_bytes(p, data),
            Self::MpcPlan(p) => send_bytes(p, data),
            Self::Camera(p) => {
                let h = core::mem::size_of::<CameraFrameHeader>();
                let header: CameraFrameHeader = data
                    .get(..h)
                    .and_then(layout::from_bytes)
                    .ok_or_else(|| format!("{} bytes, shorter than the header", data.len()))?;
                let pixels = &data[h..];
                let mut s = p
                    .loan_slice_uninit(pixels.len())
                    .map_err(|e| format!("loan of {} bytes: {e:?}", pixels.len()))?;
                *s.user_header_mut() = header;
                s.write_from_slice(pixels)
                    .send()
                    .map_err(|e| format!("send: {e:?}"))
            }
        }
    }
}

/// The replay's publishers, one per service in the file.
pub struct Publishers {
    node: Node<ipc::Service>,
    ports: [Option<Port>; SERVICE_COUNT],
    subscribers: [usize; SERVICE_COUNT],
    prefix: String,
}

/// What the first pass over the file found for the publishers.
#[derive(Debug, Clone, Default)]
pub struct Scan {
    /// Messages per service.
    pub counts: [u64; SERVICE_COUNT],
    /// Largest camera pixel payload, bytes.
    pub max_camera_pixels: usize,
    /// First and last log time, ns.
    pub log_time_range_ns: Option<(u64, u64)>,
}

impl Scan {
    /// Takes one message.
    pub fn add(&mut self, m: &ExactMessage) {
        self.counts[m.service.index()] += 1;
        if m.service == Service::CameraTop {
            let h = core::mem::size_of::<CameraFrameHeader>();
            self.max_camera_pixels = self.max_camera_pixels.max(m.data.len().saturating_sub(h));
        }
        self.log_time_range_ns = Some(match self.log_time_range_ns {
            None => (m.log_time_ns, m.log_time_ns),
            Some((a, b)) => (a.min(m.log_time_ns), b.max(m.log_time_ns)),
        });
    }

    /// The services with at least one message.
    pub fn services(&self) -> Vec<Service> {
        Service::ALL
            .into_iter()
            .filter(|s| self.counts[s.index()] > 0)
            .collect()
    }
}

fn create_err(
    service: Service,
    factory_publishers: (usize, usize),
    prefix: &str,
) -> impl FnOnce(PublisherCreateError) -> ReplayError + '_ {
    move |e| match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => ReplayError::PublisherTaken {
            service,
            max: factory_publishers.0,
            running: factory_publishers.1,
            prefix: prefix.to_owned(),
        },
        other => ReplayError::Publish {
            service,
            reason: format!("{other:?}"),
        },
    }
}

macro_rules! typed_port {
    ($factory:expr, $variant:ident, $service:expr, $prefix:expr) => {{
        let f = $factory;
        let counts = (
            f.static_config().max_publishers(),
            f.dynamic_config().number_of_publishers(),
        );
        let p = f
            .publisher_builder()
            .create()
            .map_err(create_err($service, counts, $prefix))?;
        (
            Port::$variant(p),
            f.dynamic_config().number_of_subscribers(),
        )
    }};
}

impl Publishers {
    /// Opens a node on `config` and a publisher on every service of
    /// `services` (the camera's sized for `max_camera_pixels`).
    ///
    /// # Errors
    /// [`ReplayError::PublisherTaken`] if a service's publisher slots are
    /// taken, other bus failures.
    pub fn open(
        config: &iceoryx2::config::Config,
        services_: &[Service],
        max_camera_pixels: usize,
    ) -> Result<Self, ReplayError> {
        let prefix = config.global.prefix.to_string();
        let node = services::node::<ipc::Service>(NODE_NAME, config)?;
        let mut ports: [Option<Port>; SERVICE_COUNT] = Default::default();
        let mut subscribers = [0; SERVICE_COUNT];
        for &s in services_ {
            let (port, subs) = match s {
                Service::JointState => {
                    typed_port!(services::joint_state(&node)?, JointState, s, &prefix)
                }
                Service::JointCommand => {
                    typed_port!(services::joint_command(&node)?, JointCommand, s, &prefix)
                }
                Service::TaskSetpoint => {
                    typed_port!(services::task_setpoint(&node)?, TaskSetpoint, s, &prefix)
                }
                Service::ObstacleTracks => typed_port!(
                    services::obstacle_tracks(&node)?,
                    ObstacleTracks,
                    s,
                    &prefix
                ),
                Service::Status => typed_port!(services::status(&node)?, Status, s, &prefix),
                Service::WorldTruth => {
                    typed_port!(services::world_truth(&node)?, WorldTruth, s, &prefix)
                }
                Service::TaskModel => {
                    typed_port!(services::task_model(&node)?, TaskModel, s, &prefix)
                }
                Service::PosePath => typed_port!(services::pose_path(&node)?, PosePath, s, &prefix),
                Service::GraspTrial => {
                    typed_port!(services::grasp_trial(&node)?, GraspTrial, s, &prefix)
                }
                Service::GraspOutcome => {
                    typed_port!(services::grasp_outcome(&node)?, GraspOutcome, s, &prefix)
                }
                Service::DemoRequest => {
                    typed_port!(services::demo_request(&node)?, DemoRequest, s, &prefix)
                }
                Service::GraspDemonstration => typed_port!(
                    services::grasp_demonstration(&node)?,
                    GraspDemonstration,
                    s,
                    &prefix
                ),
                Service::TraceIk => typed_port!(services::trace_ik(&node)?, TraceIk, s, &prefix),
                Service::TraceTask => {
                    typed_port!(services::trace_task(&node)?, TraceTask, s, &prefix)
                }
                Service::MpcPlan => typed_port!(services::mpc_plan(&node)?, MpcPlan, s, &prefix),
                Service::CameraTop => {
                    let f = services::camera_top(&node)?;
                    let counts = (
                        f.static_config().max_publishers(),
                        f.dynamic_config().number_of_publishers(),
                    );
                    let p = f
                        .publisher_builder()
                        .initial_max_slice_len(max_camera_pixels.max(1))
                        .create()
                        .map_err(create_err(s, counts, &prefix))?;
                    (Port::Camera(p), f.dynamic_config().number_of_subscribers())
                }
            };
            ports[s.index()] = Some(port);
            subscribers[s.index()] = subs;
        }
        Ok(Self {
            node,
            ports,
            subscribers,
            prefix,
        })
    }

    /// The bus prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Subscribers of each opened service now (re-reads the bus).
    ///
    /// # Errors
    /// Bus failures.
    pub fn subscriber_counts(&mut self) -> Result<Vec<(Service, usize)>, ReplayError> {
        let mut out = Vec::new();
        for s in Service::ALL {
            if self.ports[s.index()].is_none() {
                continue;
            }
            let n = match s {
                Service::JointState => services::joint_state(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::JointCommand => services::joint_command(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::TaskSetpoint => services::task_setpoint(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::ObstacleTracks => services::obstacle_tracks(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::Status => services::status(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::CameraTop => services::camera_top(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::WorldTruth => services::world_truth(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::TaskModel => services::task_model(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::PosePath => services::pose_path(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::GraspTrial => services::grasp_trial(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::GraspOutcome => services::grasp_outcome(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::DemoRequest => services::demo_request(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::GraspDemonstration => services::grasp_demonstration(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::TraceIk => services::trace_ik(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::TraceTask => services::trace_task(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
                Service::MpcPlan => services::mpc_plan(&self.node)?
                    .dynamic_config()
                    .number_of_subscribers(),
            };
            self.subscribers[s.index()] = n;
            out.push((s, n));
        }
        Ok(out)
    }

    /// Publishes one recorded sample; returns the subscribers reached.
    ///
    /// # Errors
    /// [`ReplayError::Publish`].
    pub fn send(&self, m: &ExactMessage) -> Result<usize, ReplayError> {
        let Some(port) = &self.ports[m.service.index()] else {
            return Err(ReplayError::Publish {
                service: m.service,
                reason: "no publisher was opened for it".into(),
            });
        };
        port.send(m.data).map_err(|reason| ReplayError::Publish {
            service: m.service,
            reason,
        })
    }
}

/// How a replay runs.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The bus to publish on.
    pub config: iceoryx2::config::Config,
    /// Services to replay (those of them in the file).
    pub services: Vec<Service>,
    /// Timing.
    pub pace: Pace,
    /// Before the first sample, wait up to this long until every replayed
    /// service has a subscriber.
    pub wait_for_readers: Option<Duration>,
    /// After the last sample, keep the publishers this long: samples of a
    /// publisher that is gone cannot be received any more, so readers get
    /// this time to take the newest ones.
    pub linger: Duration,
}

/// Per-service counts of a replay.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceReplay {
    /// iceoryx2 service name.
    pub service: &'static str,
    /// Samples in the file.
    pub in_file: u64,
    /// Samples published.
    pub published: u64,
    /// Subscribers when the replay started.
    pub subscribers: usize,
}

/// What a replay did.
#[derive(Debug, Clone, Serialize)]
pub struct ReplaySummary {
    /// The file.
    pub file: String,
    /// Bus prefix.
    pub bus_prefix: String,
    /// `"as_fast_as_possible"` or the speed factor.
    pub pace: String,
    /// How the file ended (a damaged tail is replayed up to the damage).
    pub file_end: FileEnd,
    /// Samples published in all.
    pub published: u64,
    /// Whether SIGINT / SIGTERM ended it early.
    pub interrupted: bool,
    /// Span of the recording's log times, s.
    pub recorded_span_s: f64,
    /// Wall time from the first to the last sample sent, s (without the
    /// linger).
    pub duration_s: f64,
    /// How late samples were sent after their due time, ns (paced replays).
    pub lateness_ns: Option<LatencyReport>,
    /// Per service.
    pub services: Vec<ServiceReplay>,
    /// Channels of the file that were not replayed.
    pub skipped_channels: Vec<String>,
}

/// Percentiles, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LatencyReport {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Maximum.
    pub max: u64,
}

/// The report of `h` (the daemon's histogram: 3 significant figures, one
/// percentile implementation for every latency figure); `None` when empty.
fn percentiles(h: &LatencyHistogram) -> Option<LatencyReport> {
    if h.is_empty() {
        return None;
    }
    let s = h.summary();
    Some(LatencyReport {
        p50: s.p50_ns,
        p99: s.p99_ns,
        max: s.max_ns,
    })
}

/// Replays `buf` (the file `name`): a first pass checks the whole file
/// and counts what is in it, then the publishers are opened (refusing
/// taken services), then the second pass publishes with the pace.
/// `stop()` is polled between samples and while waiting (at least every
/// 50 ms); `say` gets progress lines for stderr.
///
/// # Errors
/// [`ReplayError`]: a bad file (nothing is published then), nothing to
/// replay, a taken or failing publisher.
pub fn replay(
    name: &str,
    buf: &[u8],
    options: &ReplayOptions,
    stop: impl Fn() -> bool,
    mut say: impl FnMut(&str),
) -> Result<ReplaySummary, ReplayError> {
    let mut scan = Scan::default();
    let first = read_exact(buf, &options.services, |m| {
        scan.add(m);
        Ok(())
    })?;
    let present = scan.services();
    if present.is_empty() {
        return Err(ReplayError::NothingToReplay {
            wanted: options
                .services
                .iter()
                .map(|s| s.service_name())
                .collect::<Vec<_>>()
                .join(", "),
            present: {
                let mut everything = Scan::default();
                let _ = read_exact(buf, &Service::ALL, |m| {
                    everything.add(m);
                    Ok(())
                });
                let v: Vec<&str> = everything
                    .services()
                    .iter()
                    .map(|s| s.service_name())
                    .collect();
                if v.is_empty() {
                    "none".into()
                } else {
                    v.join(", ")
                }
            },
        });
    }
    if let FileEnd::Damaged { at, reason } = &first.file_end {
        say(&format!(
            "{name}: reading stops {at}: {reason}; replaying the {} samples before it",
            first.messages
        ));
    }
    let mut pubs = Publishers::open(&options.config, &present, scan.max_camera_pixels)?;
    if let Some(limit) = options.wait_for_readers {
        let deadline = Instant::now() + limit;
        loop {
            let counts = pubs.subscriber_counts()?;
            let missing: Vec<&str> = counts
                .iter()
                .filter(|(_, n)| *n == 0)
                .map(|(s, _)| s.service_name())
                .collect();
            if missing.is_empty() || stop() {
                break;
            }
            if Instant::now() >= deadline {
                say(&format!(
                    "no reader after {:.1} s on: {}; replaying anyway",
                    limit.as_secs_f64(),
                    missing.join(", ")
                ));
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    } else {
        pubs.subscriber_counts()?;
    }
    let subscribers = pubs.subscribers;
    let (t0, t_last) = scan.log_time_range_ns.unwrap_or((0, 0));
    let mut published = [0u64; SERVICE_COUNT];
    let mut lateness = LatencyHistogram::new();
    let mut interrupted = false;
    let start_ns = apprentice_daemon::rt::monotonic_ns();
    let started = Instant::now();
    let mut last_due = 0u64;
    // Seconds of recorded time published so far.
    let progress = apprentice_daemon::progress::Progress::new(
        "replay (recorded s)",
        Some((t_last.saturating_sub(t0)).div_ceil(1_000_000_000)),
    );
    let second = read_exact(buf, &present, |m| {
        progress.set_position(m.log_time_ns.saturating_sub(t0) / 1_000_000_000);
        if stop() {
            interrupted = true;
            return Err(ReplayError::Publish {
                service: m.service,
                reason: "interrupted".into(),
            });
        }
        // Out-of-order log times (not written by the recorder) go at once.
        if let Some(off) = options
            .pace
            .deadline_offset_ns(m.log_time_ns.saturating_sub(t0))
        {
            let due = (start_ns + off).max(last_due);
            last_due = due;
            loop {
                let now = apprentice_daemon::rt::monotonic_ns();
                if now >= due {
                    break;
                }
                apprentice_daemon::rt::sleep_until_ns(due.min(now + 50_000_000));
                if stop() {
                    interrupted = true;
                    return Err(ReplayError::Publish {
                        service: m.service,
                        reason: "interrupted".into(),
                    });
                }
            }
            lateness.record(apprentice_daemon::rt::monotonic_ns().saturating_sub(due));
        }
        pubs.send(m)?;
        published[m.service.index()] += 1;
        Ok(())
    });
    progress.finish_and_clear();
    match second {
        Ok(_) => {}
        Err(_) if interrupted => {}
        Err(e) => return Err(e),
    }
    let linger_until = Instant::now() + options.linger;
    while !stop() && Instant::now() < linger_until {
        std::thread::sleep(Duration::from_millis(10).min(options.linger));
    }
    let duration_s = started.elapsed().as_secs_f64() - options.linger.as_secs_f64();
    Ok(ReplaySummary {
        file: name.to_owned(),
        bus_prefix: pubs.prefix().to_owned(),
        pace: match options.pace {
            Pace::Speed(f) => format!("{f}"),
            Pace::AsFastAsPossible => "as_fast_as_possible".into(),
        },
        file_end: first.file_end,
        published: published.iter().sum(),
        interrupted,
        recorded_span_s: (t_last - t0) as f64 * 1e-9,
        duration_s: duration_s.max(0.0),
        lateness_ns: percentiles(&lateness),
        services: present
            .iter()
            .map(|&s| ServiceReplay {
                service: s.service_name(),
                in_file: scan.counts[s.index()],
                published: published[s.index()],
                subscribers: subscribers[s.index()],
            })
            .collect(),
        skipped_channels: first.skipped_channels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_file(services: &[Service], n: u64) -> Vec<u8> {
        file_with(services, n, Some(mcap::Compression::Zstd))
    }

    fn file_with(services: &[Service], n: u64, compression: Option<mcap::Compression>) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            // Uncompressed files are written without CRCs, so that a test
            // can patch them (the walk checks CRCs that are there).
            let mut w = mcap::WriteOptions::new()
                .compression(compression)
                .calculate_chunk_crcs(compression.is_some())
                .calculate_data_section_crc(compression.is_some())
                .create(&mut out)
                .unwrap();
            for &s in services {
                let (name, doc) = crate::record::exact_schema(s);
                let schema = w
                    .add_schema(
                        &name,
                        layout::SCHEMA_ENCODING,
                        &serde_json::to_vec(&doc).unwrap(),
                    )
                    .unwrap();
                let ch = w
                    .add_channel(
                        schema,
                        s.exact_topic(),
                        layout::MESSAGE_ENCODING,
                        &BTreeMap::new(),
                    )
                    .unwrap();
                for i in 0..n {
                    let v = GraspOutcome {
                        stamp_ns: 100 + i,
                        seq: i + 1,
                        ..Default::default()
                    };
                    w.write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: ch,
                            sequence: i as u32,
                            log_time: 1000 + i,
                            publish_time: 100 + i,
                        },
                        layout::bytes_of(&v),
                    )
                    .unwrap();
                }
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    #[test]
    fn exact_messages_are_read_with_their_times() {
        let buf = small_file(&[Service::GraspOutcome], 5);
        let mut got = Vec::new();
        let r = read_exact(&buf, &Service::ALL, |m| {
            got.push((m.log_time_ns, m.publish_time_ns, m.data.to_vec()));
            Ok(())
        })
        .unwrap();
        assert_eq!(r.file_end, FileEnd::Complete);
        assert_eq!(r.messages, 5);
        assert_eq!(got.len(), 5);
        assert_eq!(got[2].0, 1002);
        let o: GraspOutcome = layout::from_bytes(&got[2].2).unwrap();
        assert_eq!(o.seq, 3);
    }

    #[test]
    fn truncated_and_foreign_files_say_what_and_where() {
        let buf = small_file(&[Service::GraspOutcome], 5);
        // Not MCAP.
        let e = read_exact(b"hello world", &Service::ALL, |_| Ok(())).unwrap_err();
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
        // Every cut is reported without a panic; a cut inside the only
        // chunk leaves nothing readable and names the offset.
        let mut unreadable = 0;
        for len in 0..buf.len() {
            match read_exact(&buf[..len], &Service::ALL, |_| Ok(())) {
                Err(ReplayError::Unreadable { at, reason }) => {
                    assert!(at.offset as usize <= len);
                    assert!(reason.contains("truncated"), "{reason}");
                    unreadable += 1;
                }
                Err(ReplayError::NotMcap { .. }) => assert!(len < mcap::MAGIC.len()),
                Err(e) => panic!("cut at {len}: {e}"),
                Ok(r) => assert_eq!(r.messages, 5, "cut at {len}"),
            }
        }
        assert!(unreadable > 0);
        // A selected service with another layout in the file is refused.
        let mut other = file_with(&[Service::GraspOutcome], 1, None);
        let needle = b"apprentice::GraspOutcome/1";
        // Uncompressed: patch the version wherever the name is written.
        while let Some(pos) = other.windows(needle.len()).position(|w| w == needle) {
            other[pos + needle.len() - 1] = b'9';
        }
        let e = read_exact(&other, &[Service::GraspOutcome], |_| Ok(())).unwrap_err();
        assert!(matches!(e, ReplayError::SchemaMismatch { .. }), "{e}");
        // Not selected: skipped, no error.
        let r = read_exact(&buf, &[Service::JointState], |_| Ok(())).unwrap();
        assert_eq!(r.messages, 0);
        assert_eq!(r.skipped_channels, ["/apprentice/grasp/outcome"]);
    }

    #[test]
    fn pace_scales_log_time_deltas() {
        assert_eq!(Pace::Speed(1.0).deadline_offset_ns(7), Some(7));
        assert_eq!(Pace::Speed(0.5).deadline_offset_ns(7), Some(14));
        assert_eq!(Pace::AsFastAsPossible.deadline_offset_ns(7), None);
        let mut h = LatencyHistogram::new();
        for ns in [5, 1, 3] {
            h.record(ns);
        }
        let p = percentiles(&h).unwrap();
        assert_eq!((p.p50, p.max), (3, 5));
        assert!(percentiles(&LatencyHistogram::new()).is_none());
    }
}
