//! The MCAP writer: exact channels, Foxglove views, metadata, statistics.
//!
//! [`Recording`] takes [`Received`] samples (from the receive thread, via a
//! bounded queue) and writes, per sample, one message on its service's
//! exact channel and one on each Foxglove view the sample converts to.
//! Every message has `publish_time` = the sample's own `stamp_ns`
//! (CLOCK_MONOTONIC ns, as every stamp in every payload) and `log_time` =
//! the instant the recorder took it from the bus on the wall clock (ns
//! since the Unix epoch: the monotonic receive time plus
//! [`RecordingOptions::wall_minus_monotonic_ns`], measured once at start,
//! so the log times keep the monotonic clock's spacing and a viewer places
//! the recording at its date). The metadata record `apprentice.recorder`
//! holds the offset.
//!
//! Chunks are zstd-compressed and closed at least every
//! [`RecordingOptions::chunk_period_ns`] (and at 1 MiB), then flushed to
//! the file, so a recorder killed mid-write loses at most the open chunk:
//! every closed chunk stays readable by a linear reader. A
//! `/recorder/stats` message with the counts is written before each chunk
//! is closed; the last one (`"final": true`) and the metadata record
//! `apprentice.recorder.stats` are written on [`Recording::finish`].
//!
//! [`Format::Ros2`] writes a rosbag2 instead ([`crate::ros2`]): profile
//! `ros2`, only CDR channels of the services that have a ROS 2 message, no
//! `/recorder/stats` channel (the final statistics stay a metadata record).

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::Arc;

use mcap::records::{MessageHeader, Metadata};
use serde::Serialize;
use serde_json::{Value, json};
use shm_schemas::{
    CameraFrameHeader, DaemonStatus, DemoRequest, GraspDemonstration, GraspOutcome, GraspTrial,
    IkCycleTrace, JointCommand, JointState, MpcPlan, ObstacleTracks, PosePath, TaskCycleTrace,
    TaskModel, TaskSetpoint, WorldTruth,
};

use crate::catalog::{Service, View};
use crate::foxglove::{self, RobotInfo, SceneInfo, ViewError};
use crate::layout::{self, ReprC, bytes_of};
use crate::ros2;
use crate::stats::Counters;

/// One sample taken from the bus (a copy; the bus sample was released).
#[derive(Debug, Clone)]
pub enum Sample {
    /// From `apprentice/joint_state`.
    JointState(JointState),
    /// From `apprentice/joint_command`.
    JointCommand(JointCommand),
    /// From `apprentice/task_setpoint`.
    TaskSetpoint(TaskSetpoint),
    /// From `apprentice/obstacle_tracks` (3 KiB: boxed).
    ObstacleTracks(Box<ObstacleTracks>),
    /// From `apprentice/status`.
    Status(Box<DaemonStatus>),
    /// From `apprentice/camera/top`.
    Camera {
        /// The user header.
        header: CameraFrameHeader,
        /// The `[u8]` payload.
        pixels: Vec<u8>,
    },
    /// From `apprentice/world/truth`.
    WorldTruth(Box<WorldTruth>),
    /// From `apprentice/task_model`.
    TaskModel(Box<TaskModel>),
    /// From `apprentice/motion/path`.
    PosePath(Box<PosePath>),
    /// From `apprentice/grasp/trial`.
    GraspTrial(GraspTrial),
    /// From `apprentice/grasp/outcome`.
    GraspOutcome(GraspOutcome),
    /// From `apprentice/grasp/demo_request`.
    DemoRequest(DemoRequest),
    /// From `apprentice/grasp/demonstration`.
    GraspDemonstration(Box<GraspDemonstration>),
    /// From `apprentice/trace/ik`.
    TraceIk(IkCycleTrace),
    /// From `apprentice/trace/task`.
    TraceTask(TaskCycleTrace),
    /// From `apprentice/mpc_plan` (832 bytes: boxed).
    MpcPlan(Box<MpcPlan>),
}

impl Sample {
    /// The service it came from.
    pub fn service(&self) -> Service {
        match self {
            Self::JointState(_) => Service::JointState,
            Self::JointCommand(_) => Service::JointCommand,
            Self::TaskSetpoint(_) => Service::TaskSetpoint,
            Self::ObstacleTracks(_) => Service::ObstacleTracks,
            Self::Status(_) => Service::Status,
            Self::Camera { .. } => Service::CameraTop,
            Self::WorldTruth(_) => Service::WorldTruth,
            Self::TaskModel(_) => Service::TaskModel,
            Self::PosePath(_) => Service::PosePath,
            Self::GraspTrial(_) => Service::GraspTrial,
            Self::GraspOutcome(_) => Service::GraspOutcome,
            Self::DemoRequest(_) => Service::DemoRequest,
            Self::GraspDemonstration(_) => Service::GraspDemonstration,
            Self::TraceIk(_) => Service::TraceIk,
            Self::TraceTask(_) => Service::TraceTask,
            Self::MpcPlan(_) => Service::MpcPlan,
        }
    }

    /// Every field as JSON, by the `shm_schemas` names (the layout the
    /// exact channel's schema names); a camera frame is its header and
    /// `pixel_bytes`, without the pixels.
    pub fn to_json(&self) -> Value {
        fn j<T: ReprC>(v: &T) -> Value {
            layout::decode_json(&T::layout(), bytes_of(v)).unwrap_or(Value::Null)
        }
        match self {
            Self::JointState(v) => j(v),
            Self::JointCommand(v) => j(v),
            Self::TaskSetpoint(v) => j(v),
            Self::ObstacleTracks(v) => j(&**v),
            Self::Status(v) => j(&**v),
            Self::Camera { header, pixels } => {
                json!({"header": j(header), "pixel_bytes": pixels.len()})
            }
            Self::WorldTruth(v) => j(&**v),
            Self::TaskModel(v) => j(&**v),
            Self::PosePath(v) => j(&**v),
            Self::GraspTrial(v) => j(v),
            Self::GraspOutcome(v) => j(v),
            Self::DemoRequest(v) => j(v),
            Self::GraspDemonstration(v) => j(&**v),
            Self::TraceIk(v) => j(v),
            Self::TraceTask(v) => j(v),
            Self::MpcPlan(v) => j(&**v),
        }
    }

    /// Its `stamp_ns` (CLOCK_MONOTONIC, ns).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::JointState(s) => s.stamp_ns,
            Self::JointCommand(s) => s.stamp_ns,
            Self::TaskSetpoint(s) => s.stamp_ns,
            Self::ObstacleTracks(s) => s.stamp_ns,
            Self::Status(s) => s.stamp_ns,
            Self::Camera { header, .. } => header.stamp_ns,
            Self::WorldTruth(s) => s.stamp_ns,
            Self::TaskModel(s) => s.stamp_ns,
            Self::PosePath(s) => s.stamp_ns,
            Self::GraspTrial(s) => s.stamp_ns,
            Self::GraspOutcome(s) => s.stamp_ns,
            Self::DemoRequest(s) => s.stamp_ns,
            Self::GraspDemonstration(s) => s.stamp_ns,
            Self::TraceIk(s) => s.stamp_ns,
            Self::TraceTask(s) => s.stamp_ns,
            Self::MpcPlan(s) => s.stamp_ns,
        }
    }

    /// Its `seq`.
    pub fn seq(&self) -> u64 {
        match self {
            Self::JointState(s) => s.seq,
            Self::JointCommand(s) => s.seq,
            Self::TaskSetpoint(s) => s.seq,
            Self::ObstacleTracks(s) => s.seq,
            Self::Status(s) => s.seq,
            Self::Camera { header, .. } => header.seq,
            Self::WorldTruth(s) => s.seq,
            Self::TaskModel(s) => s.seq,
            Self::PosePath(s) => s.seq,
            Self::GraspTrial(s) => s.seq,
            Self::GraspOutcome(s) => s.seq,
            Self::DemoRequest(s) => s.seq,
            Self::GraspDemonstration(s) => s.seq,
            Self::TraceIk(s) => s.seq,
            Self::TraceTask(s) => s.seq,
            Self::MpcPlan(s) => s.seq,
        }
    }
}

/// The Foxglove views of one sample (the recorder's and the live viewer's
/// one conversion): none for the services that have only an exact channel;
/// a camera frame's image view only when `camera_image`.
///
/// # Errors
/// [`ViewError`] for a sample that cannot be shown.
pub fn views_of(
    s: &Sample,
    robot: &RobotInfo,
    scene: &SceneInfo,
    camera_image: bool,
) -> Result<Vec<(View, Value)>, ViewError> {
    match s {
        Sample::JointState(v) => {
            let joints = foxglove::measured_joints(v, robot)?;
            let (pose, tf) = foxglove::fk_views(v, robot)?;
            Ok(vec![
                (View::MeasuredJoints, joints),
                (View::FlangePose, pose),
                (View::Transforms, tf),
            ])
        }
        Sample::JointCommand(v) => {
            foxglove::commanded_joints(v, robot).map(|j| vec![(View::CommandedJoints, j)])
        }
        Sample::TaskSetpoint(v) => {
            foxglove::setpoint_pose(v, robot).map(|p| vec![(View::SetpointPose, p)])
        }
        Sample::ObstacleTracks(v) => {
            foxglove::track_scene(v, scene, robot).map(|sc| vec![(View::TrackScene, sc)])
        }
        Sample::Status(_) => Ok(vec![]),
        Sample::Camera { header, pixels } => {
            foxglove::camera_views(header, pixels, robot).map(|(image, calibration, tf)| {
                let mut v = vec![(View::Calibration, calibration), (View::Transforms, tf)];
                if camera_image {
                    v.insert(0, (View::Image, image));
                }
                v
            })
        }
        Sample::WorldTruth(v) => foxglove::scene(v, scene, robot).map(|sc| vec![(View::Scene, sc)]),
        Sample::TaskModel(v) => {
            foxglove::nominal_path(v, robot).map(|p| vec![(View::NominalPath, p)])
        }
        Sample::PosePath(v) => foxglove::pose_path(v, robot)
            .map(|(poses, scene)| vec![(View::PathPoses, poses), (View::PathScene, scene)]),
        Sample::GraspTrial(_)
        | Sample::DemoRequest(_)
        | Sample::TraceIk(_)
        | Sample::TraceTask(_) => Ok(vec![]),
        Sample::GraspOutcome(v) => {
            foxglove::grasp_outcome(v).map(|o| vec![(View::GraspOutcome, o)])
        }
        Sample::GraspDemonstration(v) => {
            foxglove::demonstration_scene(v, robot).map(|sc| vec![(View::DemonstrationScene, sc)])
        }
        Sample::MpcPlan(v) => foxglove::plan_scene(v, robot).map(|sc| vec![(View::PlanScene, sc)]),
    }
}

/// A sample and when the recorder received it.
#[derive(Debug, Clone)]
pub struct Received {
    /// CLOCK_MONOTONIC time the recorder took the sample from the bus, ns.
    pub log_time_ns: u64,
    /// The sample.
    pub sample: Sample,
}

/// The exact-channel schema name and document of a service.
pub fn exact_schema(s: Service) -> (String, Value) {
    let (layout, trailing, payload, header) = match s {
        Service::JointState => (JointState::layout(), None, None, None),
        Service::JointCommand => (JointCommand::layout(), None, None, None),
        Service::TaskSetpoint => (TaskSetpoint::layout(), None, None, None),
        Service::ObstacleTracks => (ObstacleTracks::layout(), None, None, None),
        Service::Status => (DaemonStatus::layout(), None, None, None),
        Service::WorldTruth => (WorldTruth::layout(), None, None, None),
        Service::TaskModel => (TaskModel::layout(), None, None, None),
        Service::PosePath => (PosePath::layout(), None, None, None),
        Service::GraspTrial => (GraspTrial::layout(), None, None, None),
        Service::GraspOutcome => (GraspOutcome::layout(), None, None, None),
        Service::DemoRequest => (DemoRequest::layout(), None, None, None),
        Service::GraspDemonstration => (GraspDemonstration::layout(), None, None, None),
        Service::TraceIk => (IkCycleTrace::layout(), None, None, None),
        Service::TraceTask => (TaskCycleTrace::layout(), None, None, None),
        Service::MpcPlan => (MpcPlan::layout(), None, None, None),
        Service::CameraTop => (
            CameraFrameHeader::layout(),
            Some(
                "pixels: the sample's [u8] payload, height_px * stride_bytes bytes (RGB8, row-major), right after the header",
            ),
            Some("[u8]"),
            Some(CameraFrameHeader::layout().type_name),
        ),
    };
    let name = match s {
        Service::CameraTop => format!("{}+[u8]", layout.type_name),
        _ => layout.type_name.to_owned(),
    };
    let mut doc = layout.schema_json(trailing);
    if let Value::Object(m) = &mut doc {
        m.insert("service".into(), json!(s.service_name()));
        m.insert(
            "iceoryx2_payload".into(),
            json!(payload.unwrap_or(layout.type_name)),
        );
        m.insert("iceoryx2_user_header".into(), json!(header.unwrap_or("()")));
    }
    (name, doc)
}

/// An MCAP write failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The MCAP writer reported an error (I/O: disk full, file removed).
    #[error("writing the MCAP file failed while {what}: {source}")]
    Mcap {
        /// What the writer was doing.
        what: &'static str,
        /// The error.
        #[source]
        source: mcap::McapError,
    },
    /// A JSON view could not be serialised (a bug).
    #[error("serialising the {topic} message failed: {source}")]
    Json {
        /// The topic.
        topic: &'static str,
        /// The error.
        #[source]
        source: serde_json::Error,
    },
}

fn mcap_err(what: &'static str) -> impl FnOnce(mcap::McapError) -> RecordError {
    move |source| RecordError::Mcap { what, source }
}

/// An attachment for the file (the robot URDF).
#[derive(Debug, Clone)]
pub struct AttachmentSpec {
    /// File name (`panda.urdf`).
    pub name: String,
    /// Media type (`application/xml`).
    pub media_type: String,
    /// Contents.
    pub data: Vec<u8>,
}

/// What kind of file a recording is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// Exact `#[repr(C)]` channels (replay, re-execution) and Foxglove
    /// JSON views.
    #[default]
    Apprentice,
    /// A rosbag2 ([`crate::ros2`]): `cdr` / `ros2msg` channels only.
    Ros2,
}

/// How to write the recording.
#[derive(Debug, Clone)]
pub struct RecordingOptions {
    /// The kind of file.
    pub format: Format,
    /// With [`Format::Ros2`]: added to every sample stamp for its ROS 2
    /// header stamp, ns (0: CLOCK_MONOTONIC as on the bus;
    /// [`RecordingOptions::wall_minus_monotonic_ns`]: the wall clock).
    pub ros2_stamp_offset_ns: i64,
    /// Services to create channels for (with [`Format::Ros2`], those
    /// without a ROS 2 message get none).
    pub services: Vec<Service>,
    /// Close (and flush) a chunk at least this often, ns.
    pub chunk_period_ns: u64,
    /// zstd level (0: the library default).
    pub zstd_level: u32,
    /// The camera's image view for every N-th frame only (0: never); the
    /// exact channel, its calibration and transform views keep every frame.
    pub camera_view_every: u32,
    /// CLOCK_MONOTONIC time the recording starts, ns (attachment times,
    /// moved to the wall clock as the log times are).
    pub start_ns: u64,
    /// Wall clock minus CLOCK_MONOTONIC at start, ns: added to every
    /// monotonic receive time to make its `log_time` (0 keeps them
    /// monotonic).
    pub wall_minus_monotonic_ns: i64,
    /// Metadata records: name -> key/value map.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Attachments.
    pub attachments: Vec<AttachmentSpec>,
}

/// Messages written to one channel.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelCount {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Messages.
    pub messages: u64,
}

#[derive(Debug)]
struct Channel {
    id: u16,
    topic: &'static str,
    schema: String,
    messages: u64,
}

/// Minimum time between two "bad sample" warnings of one service, ns.
const WARN_INTERVAL_NS: u64 = 1_000_000_000;

/// An MCAP recording being written.
pub struct Recording<W: Write + Seek> {
    writer: mcap::Writer<W>,
    exact: [Option<usize>; crate::catalog::SERVICE_COUNT],
    views: BTreeMap<View, usize>,
    /// The ROS 2 channels ([`Format::Ros2`]).
    ros2: BTreeMap<ros2::Topic, usize>,
    /// The `/recorder/stats` channel (none in a rosbag2).
    stats: Option<usize>,
    format: Format,
    ros2_offset_ns: i64,
    channels: Vec<Channel>,
    services: Vec<Service>,
    robot: RobotInfo,
    scene: SceneInfo,
    counters: Arc<Counters>,
    chunk_period_ns: u64,
    last_flush_ns: u64,
    /// See [`RecordingOptions::wall_minus_monotonic_ns`].
    log_offset_ns: i64,
    /// See [`RecordingOptions::camera_view_every`].
    camera_view_every: u32,
    /// Camera frames written so far.
    camera_frames: u64,
    scratch: Vec<u8>,
    /// Per service: last warning time, warnings held back since.
    warned: [(u64, u64); crate::catalog::SERVICE_COUNT],
}

impl<W: Write + Seek> Recording<W> {
    /// Starts the file: header, metadata, attachments, and the schema and
    /// channel records of every selected service and view.
    ///
    /// # Errors
    /// [`RecordError`] if writing fails.
    pub fn new(
        out: W,
        options: &RecordingOptions,
        robot: RobotInfo,
        scene: SceneInfo,
        counters: Arc<Counters>,
    ) -> Result<Self, RecordError> {
        let write_options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            // Compress on the writer thread only: the host's cores belong to
            // the RT loops.
            .compression_threads(0)
            .chunk_size(Some(mcap::WriteOptions::DEFAULT_CHUNK_SIZE))
            .library(concat!("apprentice-recorder/", env!("CARGO_PKG_VERSION")));
        let ros2_file = options.format == Format::Ros2;
        let write_options = if ros2_file {
            write_options.profile(ros2::PROFILE)
        } else {
            write_options
        };
        let mut writer = write_options
            .create(out)
            .map_err(mcap_err("starting the file"))?;
        let mut metadata = options.metadata.clone();
        if ros2_file {
            for (name, map) in &mut metadata {
                if name == crate::meta::RECORDER_RECORD {
                    ros2::describe_times(map, options.ros2_stamp_offset_ns != 0);
                }
            }
            metadata.push((
                ros2::METADATA_NAME.to_owned(),
                BTreeMap::from([("ROS_DISTRO".to_owned(), ros2::ROS_DISTRO.to_owned())]),
            ));
        }
        for (name, map) in metadata {
            writer
                .write_metadata(&Metadata {
                    name,
                    metadata: map,
                })
                .map_err(mcap_err("writing the metadata"))?;
        }
        for a in &options.attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: options
                        .start_ns
                        .saturating_add_signed(options.wall_minus_monotonic_ns),
                    create_time: options
                        .start_ns
                        .saturating_add_signed(options.wall_minus_monotonic_ns),
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    data: std::borrow::Cow::Borrowed(&a.data),
                })
                .map_err(mcap_err("writing an attachment"))?;
        }
        let mut channels = Vec::new();
        let mut ros2_channels = BTreeMap::new();
        if ros2_file {
            let qos = ros2::offered_qos_profiles();
            for &s in &options.services {
                for &t in ros2::Topic::of(s) {
                    let data = ros2::msgdefs::full_text(t.type_name()).unwrap_or_default();
                    let schema_id = writer
                        .add_schema(t.type_name(), ros2::SCHEMA_ENCODING, data.as_bytes())
                        .map_err(mcap_err("adding a schema"))?;
                    let meta = BTreeMap::from([
                        ("offered_qos_profiles".to_owned(), qos.clone()),
                        (
                            "topic_type_hash".to_owned(),
                            ros2::type_hash(t.type_name()).unwrap_or("").to_owned(),
                        ),
                        ("service".to_owned(), s.service_name().to_owned()),
                    ]);
                    let id = writer
                        .add_channel(schema_id, t.name(), ros2::MESSAGE_ENCODING, &meta)
                        .map_err(mcap_err("adding a channel"))?;
                    channels.push(Channel {
                        id,
                        topic: t.name(),
                        schema: t.type_name().to_owned(),
                        messages: 0,
                    });
                    ros2_channels.insert(t, channels.len() - 1);
                }
            }
        }
        let mut add = |writer: &mut mcap::Writer<W>,
                       topic: &'static str,
                       schema_name: String,
                       schema_encoding: &str,
                       schema: &Value,
                       message_encoding: &str,
                       meta: BTreeMap<String, String>|
         -> Result<usize, RecordError> {
            let data = serde_json::to_vec_pretty(schema)
                .map_err(|source| RecordError::Json { topic, source })?;
            let schema_id = writer
                .add_schema(&schema_name, schema_encoding, &data)
                .map_err(mcap_err("adding a schema"))?;
            let id = writer
                .add_channel(schema_id, topic, message_encoding, &meta)
                .map_err(mcap_err("adding a channel"))?;
            channels.push(Channel {
                id,
                topic,
                schema: schema_name,
                messages: 0,
            });
            Ok(channels.len() - 1)
        };
        let time_meta = |service: &str| {
            BTreeMap::from([
                ("service".to_owned(), service.to_owned()),
                (
                    "publish_time".to_owned(),
                    "the sample's stamp_ns, CLOCK_MONOTONIC ns".to_owned(),
                ),
                (
                    "log_time".to_owned(),
                    "receive time in the recorder, CLOCK_MONOTONIC ns".to_owned(),
                ),
            ])
        };
        let mut exact = [None; crate::catalog::SERVICE_COUNT];
        let mut views = BTreeMap::new();
        let exact_services: &[Service] = if ros2_file { &[] } else { &options.services };
        for &s in exact_services {
            let (name, doc) = exact_schema(s);
            exact[s.index()] = Some(add(
                &mut writer,
                s.exact_topic(),
                name,
                layout::SCHEMA_ENCODING,
                &doc,
                layout::MESSAGE_ENCODING,
                time_meta(s.service_name()),
            )?);
            let mut vs: Vec<View> = s.views().to_vec();
            if s == Service::CameraTop {
                vs.push(View::Transforms);
            }
            for v in vs {
                if views.contains_key(&v) {
                    continue;
                }
                let idx = add(
                    &mut writer,
                    v.topic(),
                    v.schema_name().to_owned(),
                    foxglove::SCHEMA_ENCODING,
                    &foxglove::schema(v),
                    foxglove::MESSAGE_ENCODING,
                    time_meta(s.service_name()),
                )?;
                views.insert(v, idx);
            }
        }
        let stats = if ros2_file {
            None
        } else {
            Some(add(
                &mut writer,
                foxglove::STATS_TOPIC,
                foxglove::STATS_SCHEMA_NAME.to_owned(),
                foxglove::SCHEMA_ENCODING,
                &foxglove::stats_schema(),
                foxglove::MESSAGE_ENCODING,
                BTreeMap::from([(
                    "publish_time".to_owned(),
                    "CLOCK_MONOTONIC ns of the counts".to_owned(),
                )]),
            )?)
        };
        // Everything so far is on disk before the first sample.
        writer
            .flush()
            .map_err(mcap_err("flushing the file start"))?;
        Ok(Self {
            writer,
            exact,
            views,
            ros2: ros2_channels,
            stats,
            format: options.format,
            ros2_offset_ns: options.ros2_stamp_offset_ns,
            channels,
            services: options.services.clone(),
            robot,
            scene,
            counters,
            chunk_period_ns: options.chunk_period_ns.max(1),
            last_flush_ns: options.start_ns,
            log_offset_ns: options.wall_minus_monotonic_ns,
            camera_view_every: options.camera_view_every,
            camera_frames: 0,
            scratch: Vec::new(),
            warned: [(0, 0); crate::catalog::SERVICE_COUNT],
        })
    }

    fn put(
        &mut self,
        channel: usize,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let c = &mut self.channels[channel];
        let header = MessageHeader {
            channel_id: c.id,
            sequence: c.messages as u32,
            log_time: log_time_ns.saturating_add_signed(self.log_offset_ns),
            publish_time: publish_time_ns,
        };
        c.messages += 1;
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(mcap_err("writing a message"))
    }

    fn put_json(
        &mut self,
        view: View,
        log_time_ns: u64,
        publish_time_ns: u64,
        value: &Value,
    ) -> Result<(), RecordError> {
        let Some(&channel) = self.views.get(&view) else {
            return Ok(());
        };
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        let r = serde_json::to_writer(&mut buf, value).map_err(|source| RecordError::Json {
            topic: view.topic(),
            source,
        });
        let r = r.and_then(|()| self.put(channel, log_time_ns, publish_time_ns, &buf));
        self.scratch = buf;
        r
    }

    fn invalid(&mut self, service: Service, stamp_ns: u64, seq: u64, e: &ViewError) {
        Counters::bump(&self.counters.of(service).invalid, 1);
        let (last, held) = &mut self.warned[service.index()];
        let now = apprentice_daemon::rt::monotonic_ns();
        if *last == 0 || now.saturating_sub(*last) >= WARN_INTERVAL_NS {
            let kept = match self.format {
                Format::Apprentice => "recorded on its exact channel only",
                Format::Ros2 => "left out of the rosbag2",
            };
            tracing::warn!(
                "{service} sample seq {seq} (stamp {stamp_ns} ns): {e}; {kept} ({held} more such samples since the last warning)"
            );
            *last = now;
            *held = 0;
        } else {
            *held += 1;
        }
    }

    /// Writes one sample: its exact message and its Foxglove views (a
    /// malformed sample is counted as invalid and left out of the views).
    ///
    /// # Errors
    /// [`RecordError`] if writing fails.
    pub fn write(&mut self, r: &Received) -> Result<(), RecordError> {
        if self.format == Format::Ros2 {
            return self.write_ros2(r);
        }
        let s = &r.sample;
        let service = s.service();
        let Some(exact) = self.exact[service.index()] else {
            return Ok(());
        };
        let (log, stamp) = (r.log_time_ns, s.stamp_ns());
        match s {
            Sample::JointState(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::JointCommand(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::TaskSetpoint(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::ObstacleTracks(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::Status(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::WorldTruth(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::TaskModel(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::PosePath(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::GraspTrial(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::GraspOutcome(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::DemoRequest(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::GraspDemonstration(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::TraceIk(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::TraceTask(v) => self.put(exact, log, stamp, bytes_of(v))?,
            Sample::MpcPlan(v) => self.put(exact, log, stamp, bytes_of(&**v))?,
            Sample::Camera { header, pixels } => {
                let mut buf = std::mem::take(&mut self.scratch);
                buf.clear();
                buf.extend_from_slice(bytes_of(header));
                buf.extend_from_slice(pixels);
                let res = self.put(exact, log, stamp, &buf);
                self.scratch = buf;
                res?
            }
        }
        Counters::bump(&self.counters.of(service).written, 1);
        let every = u64::from(self.camera_view_every);
        let image_too = matches!(s, Sample::Camera { .. })
            && every > 0
            && self.camera_frames.is_multiple_of(every);
        if matches!(s, Sample::Camera { .. }) {
            self.camera_frames += 1;
        }
        let views = views_of(s, &self.robot, &self.scene, image_too);
        match views {
            Ok(vs) => {
                for (view, value) in &vs {
                    self.put_json(*view, log, stamp, value)?;
                }
            }
            Err(e) => self.invalid(service, stamp, s.seq(), &e),
        }
        Ok(())
    }

    /// [`Format::Ros2`]: the sample's ROS 2 messages, `publish_time` =
    /// `log_time` (the wall-clock receive time, as rosbag2 writes them).
    fn write_ros2(&mut self, r: &Received) -> Result<(), RecordError> {
        let s = &r.sample;
        let service = s.service();
        if !self.services.contains(&service) || ros2::Topic::of(service).is_empty() {
            return Ok(());
        }
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        let converted = ros2::messages(s, &self.robot, self.ros2_offset_ns, &mut buf);
        let res = match converted {
            Ok(list) => {
                let log = r.log_time_ns;
                let publish = log.saturating_add_signed(self.log_offset_ns);
                let mut res = Ok(());
                for (topic, range) in list {
                    let Some(&channel) = self.ros2.get(&topic) else {
                        continue;
                    };
                    res = self.put(channel, log, publish, &buf[range]);
                    if res.is_err() {
                        break;
                    }
                }
                if res.is_ok() {
                    Counters::bump(&self.counters.of(service).written, 1);
                }
                res
            }
            Err(e) => {
                self.invalid(service, s.stamp_ns(), s.seq(), &e);
                Ok(())
            }
        };
        self.scratch = buf;
        res
    }

    fn write_stats(&mut self, now_ns: u64, last: bool) -> Result<(), RecordError> {
        let Some(stats) = self.stats else {
            return Ok(());
        };
        let services = self.counters.snapshot(&self.services);
        let v = json!({
            "timestamp": foxglove::time(now_ns),
            "final": last,
            "services": services,
        });
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        let r = serde_json::to_writer(&mut buf, &v).map_err(|source| RecordError::Json {
            topic: foxglove::STATS_TOPIC,
            source,
        });
        let r = r.and_then(|()| self.put(stats, now_ns, now_ns, &buf));
        self.scratch = buf;
        r
    }

    /// Closes the open chunk (after a `/recorder/stats` message) and
    /// flushes the file when [`RecordingOptions::chunk_period_ns`] passed
    /// since the last flush. Call it after each sample and when idle.
    ///
    /// # Errors
    /// [`RecordError`] if writing fails.
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<(), RecordError> {
        if now_ns.saturating_sub(self.last_flush_ns) < self.chunk_period_ns {
            return Ok(());
        }
        self.write_stats(now_ns, false)?;
        self.writer.flush().map_err(mcap_err("flushing a chunk"))?;
        self.last_flush_ns = now_ns;
        Ok(())
    }

    /// Messages written so far, per channel.
    pub fn channel_counts(&self) -> Vec<ChannelCount> {
        self.channels
            .iter()
            .map(|c| ChannelCount {
                topic: c.topic.to_owned(),
                schema: c.schema.clone(),
                messages: c.messages,
            })
            .collect()
    }

    /// Writes the final statistics (message and metadata record) and the
    /// summary section, and returns the per-channel counts and the writer.
    ///
    /// # Errors
    /// [`RecordError`] if writing fails.
    pub fn finish(mut self, now_ns: u64) -> Result<(Vec<ChannelCount>, W), RecordError> {
        self.write_stats(now_ns, true)?;
        let mut meta = BTreeMap::new();
        meta.insert("end_monotonic_ns".to_owned(), now_ns.to_string());
        for s in self.counters.snapshot(&self.services) {
            let name = s.service;
            for (k, v) in [
                ("received", s.received),
                ("written", s.written),
                ("bus_gaps", s.bus_gaps),
                ("queue_drops", s.queue_drops),
                ("invalid", s.invalid),
                ("seq_restarts", s.seq_restarts),
            ] {
                meta.insert(format!("{name}.{k}"), v.to_string());
            }
        }
        for c in &self.channels {
            meta.insert(format!("messages {}", c.topic), c.messages.to_string());
        }
        self.writer
            .write_metadata(&Metadata {
                name: "apprentice.recorder.stats".to_owned(),
                metadata: meta,
            })
            .map_err(mcap_err("writing the final statistics"))?;
        self.writer
            .finish()
            .map_err(mcap_err("writing the summary"))?;
        let counts = self.channel_counts();
        Ok((counts, self.writer.into_inner()))
    }
}
