//! Every service on the Apprentice bus, with its name and its QoS, in one place.
//!
//! Peers open services through these functions only, so creator and opener
//! always ask for the same settings (iceoryx2 refuses an opener that asks for
//! more than the creator set up).
//!
//! | service | pattern | payload | writer -> readers |
//! | --- | --- | --- | --- |
//! | `apprentice/joint_state` | pub/sub + event | [`JointState`] | servo -> daemon, tools |
//! | `apprentice/joint_command` | pub/sub + event | [`JointCommand`] | daemon IK thread -> servo |
//! | `apprentice/task_setpoint` | pub/sub | [`TaskSetpoint`] | daemon soft-RT -> daemon IK |
//! | `apprentice/obstacle_tracks` | pub/sub | [`ObstacleTracks`] | daemon soft-RT -> daemon IK (separation monitor), recorder |
//! | `apprentice/status` | pub/sub | [`DaemonStatus`] | daemon -> CLI, tools |
//! | `apprentice/command` | request/response | [`CommandRequest`] / [`CommandResponse`] | clients -> daemon |
//! | `apprentice/camera/top` | pub/sub (`[u8]` + header) + event | [`CameraFrameHeader`](crate::CameraFrameHeader) | sim-world -> daemon task loop |
//! | `apprentice/world/truth` | pub/sub | [`WorldTruth`](crate::WorldTruth) | sim-world -> tests, demo (never the controller) |
//! | `apprentice/task_model` | pub/sub | [`TaskModel`](crate::TaskModel) | learner or `apprentice model push` -> daemon task loop |
//! | `apprentice/motion/path` | pub/sub | [`PosePath`](crate::PosePath) | clients (the grasp learner) -> daemon (then `FollowPath`) |
//! | `apprentice/grasp/trial` | pub/sub | [`GraspTrial`](crate::GraspTrial) | grasp learner -> sim-world |
//! | `apprentice/grasp/outcome` | pub/sub | [`GraspOutcome`](crate::GraspOutcome) | sim-world -> grasp learner |
//! | `apprentice/grasp/demo_request` | pub/sub | [`DemoRequest`](crate::DemoRequest) | grasp learner -> teachers |
//! | `apprentice/grasp/demonstration` | pub/sub | [`GraspDemonstration`](crate::GraspDemonstration) | a teacher -> grasp learner |
//!
//! The event services (`.../event` suffix) are notified after each sample is
//! sent, so a reader can sleep in a WaitSet or `timed_wait` instead of
//! spinning.

use core::fmt;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};

use crate::{
    CommandRequest, CommandResponse, DaemonStatus, JointCommand, JointState, ObstacleTracks,
    TaskModel, TaskSetpoint,
};

/// Service name of [`JointState`].
pub const JOINT_STATE: &str = "apprentice/joint_state";
/// Event service paired with [`JOINT_STATE`].
pub const JOINT_STATE_EVENT: &str = "apprentice/joint_state/event";
/// Service name of [`JointCommand`].
pub const JOINT_COMMAND: &str = "apprentice/joint_command";
/// Event service paired with [`JOINT_COMMAND`].
pub const JOINT_COMMAND_EVENT: &str = "apprentice/joint_command/event";
/// Service name of [`TaskSetpoint`].
pub const TASK_SETPOINT: &str = "apprentice/task_setpoint";
/// Service name of [`ObstacleTracks`].
pub const OBSTACLE_TRACKS: &str = "apprentice/obstacle_tracks";
/// Service name of the MPC's plan ([`crate::MpcPlan`], while a task runs).
pub const MPC_PLAN: &str = "apprentice/mpc_plan";
/// Service name of [`DaemonStatus`].
pub const STATUS: &str = "apprentice/status";
/// Request/response service of [`CommandRequest`] / [`CommandResponse`].
pub const COMMAND: &str = "apprentice/command";
/// Service name of the limits the daemon enforces ([`crate::DaemonLimits`]).
pub const LIMITS: &str = "apprentice/limits";

/// Service name of the top-down camera: `[u8]` pixels with a
/// [`CameraFrameHeader`](crate::CameraFrameHeader) user header.
pub const CAMERA_TOP: &str = "apprentice/camera/top";
/// Event service paired with [`CAMERA_TOP`].
pub const CAMERA_TOP_EVENT: &str = "apprentice/camera/top/event";
/// Service name of the simulator's ground truth (evaluation only).
pub const WORLD_TRUTH: &str = "apprentice/world/truth";
/// Service name of [`TaskModel`]: models for the daemon's task loop.
pub const TASK_MODEL: &str = "apprentice/task_model";

/// Service name of [`PosePath`](crate::PosePath).
pub const POSE_PATH: &str = "apprentice/motion/path";
/// Service name of [`GraspTrial`](crate::GraspTrial).
pub const GRASP_TRIAL: &str = "apprentice/grasp/trial";
/// Service name of [`GraspOutcome`](crate::GraspOutcome).
pub const GRASP_OUTCOME: &str = "apprentice/grasp/outcome";
/// Service name of [`DemoRequest`](crate::DemoRequest).
pub const DEMO_REQUEST: &str = "apprentice/grasp/demo_request";
/// Service name of [`GraspDemonstration`](crate::GraspDemonstration).
pub const GRASP_DEMONSTRATION: &str = "apprentice/grasp/demonstration";

/// Daemon IK thread cycle traces ([`crate::IkCycleTrace`], 250 Hz).
pub const TRACE_IK: &str = "apprentice/trace/ik";
/// Daemon task thread cycle traces ([`crate::TaskCycleTrace`], 50 Hz).
pub const TRACE_TASK: &str = "apprentice/trace/task";

/// Environment variable that selects the bus prefix (tests use one each).
pub const PREFIX_ENV: &str = "APPRENTICE_BUS_PREFIX";

/// Upper bound of nodes on one service: the daemon's three threads, the servo
/// (plus a crashed one not yet cleaned up), CLI calls, recorders, tests.
const MAX_NODES: usize = 32;

/// A service could not be opened or created.
#[derive(Debug, Clone)]
pub struct OpenError {
    /// The service name.
    pub service: &'static str,
    /// What iceoryx2 reported.
    pub reason: String,
}

impl fmt::Display for OpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cannot open bus service '{}': {}",
            self.service, self.reason
        )
    }
}

impl std::error::Error for OpenError {}

fn err(service: &'static str, e: impl fmt::Debug) -> OpenError {
    OpenError {
        service,
        reason: format!("{e:?}"),
    }
}

fn name(service: &'static str) -> Result<ServiceName, OpenError> {
    ServiceName::new(service).map_err(|e| err(service, e))
}

/// iceoryx2 configuration for the given bus prefix (`None`: the value of
/// [`PREFIX_ENV`], or the default `apprentice_`).
///
/// Processes with different prefixes never see each other's services, which
/// lets tests run side by side.
pub fn bus_config(prefix: Option<&str>) -> Result<Config, OpenError> {
    let from_env = std::env::var(PREFIX_ENV).ok();
    let prefix = prefix
        .map(str::to_owned)
        .or(from_env)
        .unwrap_or_else(|| "apprentice_".to_owned());
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| OpenError {
        service: "<config>",
        reason: format!("bus prefix '{prefix}' is not a valid file name prefix: {e:?}"),
    })?;
    Ok(config)
}

/// Creates a node on the bus. Signal handling is off: each process decides
/// itself who owns SIGINT/SIGTERM.
pub fn node<S: Service>(node_name: &str, config: &Config) -> Result<Node<S>, OpenError> {
    let n = NodeName::new(node_name).map_err(|e| err("<node>", e))?;
    NodeBuilder::new()
        .name(&n)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| err("<node>", e))
}

/// Buffer of a loop's subscriber on a joint-rate topic: a loop reads the
/// newest sample each cycle, so a few suffice.
pub const LOOP_BUFFER_SIZE: usize = 4;

/// Deepest subscriber buffer of a joint-rate topic (the default of a
/// subscriber that asks for none: the recorder's): 256 ms at 250 Hz, so a
/// reader stalled by the host for up to that long loses nothing.
pub const JOINT_RATE_MAX_BUFFER_SIZE: usize = 64;

/// Pub/sub factory of a joint-rate topic: a reader keeps up to
/// [`JOINT_RATE_MAX_BUFFER_SIZE`] samples (loops ask for
/// [`LOOP_BUFFER_SIZE`]) and never blocks the writer (safe overflow drops
/// the oldest).
/// One publisher only: a second writer (a rogue tool, a second daemon or
/// servo) is refused at port creation instead of fighting over the arm. A
/// crashed writer's port is freed by the dead-node cleanup every node runs
/// when it is created.
fn joint_rate_topic<S: Service, T: core::fmt::Debug + ZeroCopySend>(
    node: &Node<S>,
    service: &'static str,
) -> Result<publish_subscribe::PortFactory<S, T, ()>, OpenError> {
    node.service_builder(&name(service)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(JOINT_RATE_MAX_BUFFER_SIZE)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(1)
        .max_subscribers(16)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(service, e))
}

fn event_service<S: Service>(
    node: &Node<S>,
    service: &'static str,
) -> Result<event::PortFactory<S>, OpenError> {
    node.service_builder(&name(service)?)
        .event()
        .max_notifiers(4)
        .max_listeners(16)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(service, e))
}

/// [`JOINT_STATE`]: history 1, buffer up to 64, 1 publisher, 16 subscribers.
pub fn joint_state<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, JointState, ()>, OpenError> {
    joint_rate_topic(node, JOINT_STATE)
}

/// [`JOINT_COMMAND`]: history 1, buffer up to 64, 1 publisher, 16 subscribers.
pub fn joint_command<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, JointCommand, ()>, OpenError> {
    joint_rate_topic(node, JOINT_COMMAND)
}

/// [`TASK_SETPOINT`]: history 1, buffer up to 64, 1 publisher, 16 subscribers.
pub fn task_setpoint<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, TaskSetpoint, ()>, OpenError> {
    joint_rate_topic(node, TASK_SETPOINT)
}

/// [`OBSTACLE_TRACKS`]: history 1, buffer up to 64, 1 publisher, 16
/// subscribers (50 Hz; a recorder stalled for a second loses nothing).
pub fn obstacle_tracks<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, ObstacleTracks, ()>, OpenError> {
    joint_rate_topic(node, OBSTACLE_TRACKS)
}

/// [`MPC_PLAN`]: as [`OBSTACLE_TRACKS`] (50 Hz while a task runs; only
/// recorders and viewers read it).
pub fn mpc_plan<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::MpcPlan, ()>, OpenError> {
    joint_rate_topic(node, MPC_PLAN)
}

/// [`STATUS`]: history 1 so a late reader sees the newest status at once.
pub fn status<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, DaemonStatus, ()>, OpenError> {
    joint_rate_topic(node, STATUS)
}

/// [`JOINT_STATE_EVENT`].
pub fn joint_state_event<S: Service>(node: &Node<S>) -> Result<event::PortFactory<S>, OpenError> {
    event_service(node, JOINT_STATE_EVENT)
}

/// [`JOINT_COMMAND_EVENT`].
pub fn joint_command_event<S: Service>(node: &Node<S>) -> Result<event::PortFactory<S>, OpenError> {
    event_service(node, JOINT_COMMAND_EVENT)
}

/// [`COMMAND`]: one server (the daemon; a second daemon is refused), up to
/// 16 clients, 4 requests in flight each, 4 buffered responses per request.
pub fn command<S: Service>(
    node: &Node<S>,
) -> Result<request_response::PortFactory<S, CommandRequest, (), CommandResponse, ()>, OpenError> {
    node.service_builder(&name(COMMAND)?)
        .request_response::<CommandRequest, CommandResponse>()
        .enable_safe_overflow_for_requests(true)
        .enable_safe_overflow_for_responses(true)
        .max_active_requests_per_client(4)
        .max_response_buffer_size(4)
        .max_servers(1)
        .max_clients(16)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(COMMAND, e))
}

/// [`CAMERA_TOP`]: history 1, buffer 2 frames, 1 publisher, 8 subscribers.
/// The publisher sets the slice length (`initial_max_slice_len`) to its
/// image size; readers take whatever arrives and check the header.
pub fn camera_top<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, [u8], crate::CameraFrameHeader>, OpenError> {
    node.service_builder(&name(CAMERA_TOP)?)
        .publish_subscribe::<[u8]>()
        .user_header::<crate::CameraFrameHeader>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(2)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(1)
        .max_subscribers(8)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(CAMERA_TOP, e))
}

/// [`CAMERA_TOP_EVENT`].
pub fn camera_top_event<S: Service>(node: &Node<S>) -> Result<event::PortFactory<S>, OpenError> {
    event_service(node, CAMERA_TOP_EVENT)
}

/// [`WORLD_TRUTH`]: like the joint-rate topics (history 1, buffer up to 64).
pub fn world_truth<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::WorldTruth, ()>, OpenError> {
    joint_rate_topic(node, WORLD_TRUTH)
}

/// [`TASK_MODEL`]: one publisher (the learner, or `apprentice model push`;
/// a second one is refused), history 1 so a daemon that subscribes after
/// the publish still gets the newest model (delivered when the publisher
/// next sends or updates its connections), buffer 2, 8 subscribers. A
/// model is ~57 KiB; readers take it in place and keep only the newest.
pub fn task_model<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, TaskModel, ()>, OpenError> {
    node.service_builder(&name(TASK_MODEL)?)
        .publish_subscribe::<TaskModel>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(2)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(1)
        .max_subscribers(8)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(TASK_MODEL, e))
}

/// [`LIMITS`]: one publisher (the daemon, once at start), history 1 so a
/// client that subscribes later still gets them (delivered when the
/// daemon next updates its connections), buffer 1, 16 subscribers.
pub fn limits<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::DaemonLimits, ()>, OpenError> {
    node.service_builder(&name(LIMITS)?)
        .publish_subscribe::<crate::DaemonLimits>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .max_publishers(1)
        .max_subscribers(16)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(LIMITS, e))
}

/// Pub/sub factory of a message topic between non-RT peers: a few
/// publishers, history `history`, a reader buffer of 4 (safe overflow drops
/// the oldest; the peers repeat or time out), 8 subscribers.
fn message_topic<S: Service, T: core::fmt::Debug + ZeroCopySend>(
    node: &Node<S>,
    service: &'static str,
    history: usize,
) -> Result<publish_subscribe::PortFactory<S, T, ()>, OpenError> {
    node.service_builder(&name(service)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(history)
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(4)
        .max_subscribers(8)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(service, e))
}

/// [`POSE_PATH`]: history 0 (a path is followed only by the `FollowPath`
/// that names it, right after the publish), buffer 4, 4 publishers. A path
/// is ~32 KiB; the daemon copies the newest one out.
pub fn pose_path<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::PosePath, ()>, OpenError> {
    message_topic(node, POSE_PATH, 0)
}

/// [`GRASP_TRIAL`]: history 0 (a late scene must not act on an old trial).
pub fn grasp_trial<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::GraspTrial, ()>, OpenError> {
    message_topic(node, GRASP_TRIAL, 0)
}

/// [`GRASP_OUTCOME`]: history 0.
pub fn grasp_outcome<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::GraspOutcome, ()>, OpenError> {
    message_topic(node, GRASP_OUTCOME, 0)
}

/// [`DEMO_REQUEST`]: history 1, so a teacher that attaches while the
/// learner waits sees the open request (teachers answer each id once).
pub fn demo_request<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::DemoRequest, ()>, OpenError> {
    message_topic(node, DEMO_REQUEST, 1)
}

/// [`GRASP_DEMONSTRATION`]: history 0. ~40 KiB per sample.
pub fn grasp_demonstration<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::GraspDemonstration, ()>, OpenError> {
    message_topic(node, GRASP_DEMONSTRATION, 0)
}

/// Pub/sub factory of a cycle trace: one publisher (the daemon thread),
/// history 0, a reader buffer of 256 (a second of IK cycles: a recorder
/// that stalls while compressing still gets every trace; safe overflow
/// drops the oldest, which a re-execution then reports).
fn trace_topic<S: Service, T: core::fmt::Debug + ZeroCopySend>(
    node: &Node<S>,
    service: &'static str,
) -> Result<publish_subscribe::PortFactory<S, T, ()>, OpenError> {
    node.service_builder(&name(service)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(256)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(1)
        .max_subscribers(8)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| err(service, e))
}

/// [`TRACE_IK`]: history 0, buffer 256, 1 publisher, 8 subscribers.
pub fn trace_ik<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::IkCycleTrace, ()>, OpenError> {
    trace_topic(node, TRACE_IK)
}

/// [`TRACE_TASK`]: history 0, buffer 256, 1 publisher, 8 subscribers.
pub fn trace_task<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, crate::TaskCycleTrace, ()>, OpenError> {
    trace_topic(node, TRACE_TASK)
}

/// Prefix of the link's staging services (`apprentice-link`, clients/link):
/// the only services the tunnel to another host carries. The link copies
/// one way between a real service and its stage, so the real services
/// keep their one writer and an outgoing service never takes input.
pub const LINK_STAGE_PREFIX: &str = "apprentice/link/";

/// The link's staging service of `service` (`apprentice/link/<service>`,
/// the same payload type): history 1 (a late reader gets the newest status
/// or limits), a buffer of 64, two publishers (the link's copy and the
/// tunnel), four subscribers.
pub fn link_stage<S: Service, T: core::fmt::Debug + ZeroCopySend>(
    node: &Node<S>,
    service: &'static str,
) -> Result<publish_subscribe::PortFactory<S, T, ()>, OpenError> {
    let (n, stage_err) = stage_name(service)?;
    node.service_builder(&n)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(64)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(2)
        .max_subscribers(4)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| stage_err(&e))
}

/// The name of `service`'s link stage, and the error naming both.
fn stage_name(
    service: &'static str,
) -> Result<(ServiceName, impl Fn(&dyn fmt::Debug) -> OpenError), OpenError> {
    let stage = format!("{LINK_STAGE_PREFIX}{service}");
    let n = ServiceName::new(&stage).map_err(|e| OpenError {
        service,
        reason: format!("its link stage {stage}: {e:?}"),
    })?;
    let stage_err = move |e: &dyn fmt::Debug| OpenError {
        service,
        reason: format!("its link stage {stage}: {e:?}"),
    };
    Ok((n, stage_err))
}

/// The link stage of the camera topic [`CAMERA_TOP`] (a `[u8]` image with
/// its [`crate::CameraFrameHeader`]): history 1, buffer 2 frames, 2
/// publishers (the link's copy and the tunnel's), 4 subscribers. Its
/// writers size their slices themselves (power-of-two growth).
pub fn link_stage_camera<S: Service>(
    node: &Node<S>,
) -> Result<publish_subscribe::PortFactory<S, [u8], crate::CameraFrameHeader>, OpenError> {
    let (n, stage_err) = stage_name(CAMERA_TOP)?;
    node.service_builder(&n)
        .publish_subscribe::<[u8]>()
        .user_header::<crate::CameraFrameHeader>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(2)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(2)
        .max_subscribers(4)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| stage_err(&e))
}

/// A notifier on an event service, for the writer side of a topic pair.
pub fn notifier<S: Service>(
    factory: &event::PortFactory<S>,
    service: &'static str,
) -> Result<Notifier<S>, OpenError> {
    factory
        .notifier_builder()
        .create()
        .map_err(|e| err(service, e))
}

/// A listener on an event service, for a reader that sleeps.
pub fn listener<S: Service>(
    factory: &event::PortFactory<S>,
    service: &'static str,
) -> Result<Listener<S>, OpenError> {
    factory
        .listener_builder()
        .create()
        .map_err(|e| err(service, e))
}
