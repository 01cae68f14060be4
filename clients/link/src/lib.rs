//! The link to another host: chosen bus services cross over a Zenoh
//! session, carried by iceoryx2's link tunnel (`iceoryx2-link-tunnel` over
//! `iceoryx2-integrations-zenoh-link-carrier`, the bus's own release).
//!
//! ## Why staging services
//!
//! The tunnel relays a service in both directions: it opens a publisher
//! and a subscriber on every service it bridges, and a sample written on
//! either side reaches the other. Two of the bus's rules forbid bridging
//! the real services so:
//!
//! - a joint-rate topic has exactly one publisher (a second servo or
//!   daemon is refused at port creation), so the tunnel's publisher cannot
//!   even be created there;
//! - a service that goes out (the joint states) must never come in: a
//!   remote writer would feed the daemon a joint state.
//!
//! So the tunnel only sees staging services, `apprentice/link/<service>`,
//! and this process copies between them and the real ones, one direction
//! per service: an outgoing service is read from the real one and written
//! to its stage; an incoming one is read from its stage and written to the
//! real one (this process is then its one local writer, and it notifies
//! the paired event where the service has one). What arrives on an
//! outgoing stage is never copied anywhere.
//!
//! The remote side's samples are trusted as far as their shape (the
//! tunnel checks the type description); their content goes through the
//! daemon's checks like any local peer's. Their stamps are translated
//! into this host's clock ([`clock`]), and the command service, which the
//! tunnel does not carry, is bridged as Zenoh queries ([`command`]).

pub mod clock;
pub mod command;
pub mod ros2;

use std::path::Path;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::Deserialize;
use shm_schemas::services::{self, OpenError};

use crate::clock::{Offset, translate};

/// The bus.
pub type Bus = ipc::Service;

/// The link's configuration for a robot host (the daemon runs here).
pub const ROBOT_TOML: &str = include_str!("../../../config/link_robot.toml");
/// The link's configuration for a remote host (monitor, learner, teacher).
pub const REMOTE_TOML: &str = include_str!("../../../config/link_remote.toml");

/// Prefix of the staging services the tunnel carries.
pub const STAGE_PREFIX: &str = services::LINK_STAGE_PREFIX;

/// Which way a service crosses, seen from this host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From this host's bus to the other's.
    Out,
    /// From the other host's bus into this one's.
    In,
}

/// `[zenoh]`: the session.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSection {
    /// "peer" or "client".
    pub mode: String,
    /// Endpoints to listen on (`tcp/<address>:<port>`).
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    #[serde(default)]
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration loaded first (TLS, access control);
    /// empty: none.
    #[serde(default)]
    pub config_file: String,
}

/// `[services]`: what crosses.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServicesSection {
    /// Relayed from this bus to the other host's.
    #[serde(default)]
    pub out: Vec<String>,
    /// Relayed from the other host's bus into this one.
    #[serde(default, rename = "in")]
    pub inbound: Vec<String>,
}

/// `[peer]`: the heartbeats, and when the other side counts as lost.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PeerSection {
    /// Period of this link's heartbeat, ms.
    pub heartbeat_ms: u64,
    /// A peer silent this long is lost, ms: its samples stop being
    /// forwarded, and a motion it commanded is held.
    pub timeout_ms: u64,
    /// A command that has no answer after this long fails with
    /// `LinkDown`, ms.
    pub request_timeout_ms: u64,
    /// A heartbeat round trip longer than this gives no clock bound, ms:
    /// the bound's slack (what a translated stamp may look older than it
    /// is) is at most one round trip, and the daemon's request age bound
    /// is 500 ms.
    pub max_round_trip_ms: u64,
}

impl Default for PeerSection {
    fn default() -> Self {
        Self {
            heartbeat_ms: 50,
            timeout_ms: 500,
            request_timeout_ms: 1000,
            max_round_trip_ms: 100,
        }
    }
}

/// A link configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// The session.
    pub zenoh: ZenohSection,
    /// What crosses.
    pub services: ServicesSection,
    /// Heartbeats and timeouts.
    #[serde(default)]
    pub peer: PeerSection,
    /// The ROS 2 peer (rmw_zenoh conventions; off by default).
    #[serde(default)]
    pub ros2: ros2::Ros2Section,
}

/// A configuration or set-up error, naming what and where.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The file is not valid TOML for a link configuration.
    #[error("{origin}: {message}")]
    Parse {
        /// File (or embedded default) it came from.
        origin: String,
        /// The parser's message (line and column included).
        message: String,
    },
    /// A value is out of range.
    #[error("{origin}: {key} = {value}: {reason}")]
    Bad {
        /// File it came from.
        origin: String,
        /// Key.
        key: &'static str,
        /// The value as written.
        value: String,
        /// What is allowed.
        reason: String,
    },
    /// The Zenoh configuration could not be built.
    #[error("zenoh configuration: {0}")]
    Zenoh(String),
    /// A bus service could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The ROS 2 peer's key, publisher or liveliness token was refused.
    #[error("ros2: {0}")]
    Ros2(String),
    /// A port could not be created (a second writer on a one-writer service).
    #[error("{service}: {reason}")]
    Port {
        /// Service.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// Every service a link can carry, with its type.
pub const KNOWN_SERVICES: [&str; 12] = [
    services::COMMAND,
    services::CAMERA_TOP,
    services::JOINT_STATE,
    services::STATUS,
    services::LIMITS,
    services::OBSTACLE_TRACKS,
    services::MPC_PLAN,
    services::TRACE_IK,
    services::TRACE_TASK,
    services::POSE_PATH,
    services::TASK_MODEL,
    services::GRASP_DEMONSTRATION,
];

impl LinkConfig {
    /// Parses and checks `text` (from `origin`, named in every error).
    ///
    /// # Errors
    /// [`LinkError::Parse`] or [`LinkError::Bad`], naming the key.
    pub fn parse(text: &str, origin: &str) -> Result<Self, LinkError> {
        let cfg: Self = toml::from_str(text).map_err(|e| LinkError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        cfg.check(origin)?;
        Ok(cfg)
    }

    /// Reads and checks the file at `path`.
    ///
    /// # Errors
    /// As [`parse`](Self::parse), or the read error as [`LinkError::Parse`].
    pub fn from_file(path: &Path) -> Result<Self, LinkError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| LinkError::Parse {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &origin)
    }

    /// Checks every value (after a change, e.g. endpoints from flags);
    /// `origin` is named in the error.
    ///
    /// # Errors
    /// [`LinkError::Bad`] naming the key.
    pub fn check(&self, origin: &str) -> Result<(), LinkError> {
        let bad = |key: &'static str, value: &str, reason: &str| LinkError::Bad {
            origin: origin.to_string(),
            key,
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if !matches!(self.zenoh.mode.as_str(), "peer" | "client") {
            return Err(bad(
                "zenoh.mode",
                &self.zenoh.mode,
                "\"peer\" or \"client\"",
            ));
        }
        for (key, list) in [
            ("zenoh.listen", &self.zenoh.listen),
            ("zenoh.connect", &self.zenoh.connect),
        ] {
            for e in list {
                if e.parse::<zenoh::config::EndPoint>().is_err() {
                    return Err(bad(key, e, "a Zenoh endpoint such as tcp/127.0.0.1:7447"));
                }
            }
        }
        for (key, list) in [
            ("services.out", &self.services.out),
            ("services.in", &self.services.inbound),
        ] {
            for s in list {
                if !KNOWN_SERVICES.contains(&s.as_str()) {
                    return Err(bad(
                        key,
                        s,
                        &format!(
                            "not a service the link carries ({})",
                            KNOWN_SERVICES.join(", ")
                        ),
                    ));
                }
            }
        }
        let p = &self.peer;
        for (key, value, range) in [
            ("peer.heartbeat_ms", p.heartbeat_ms, 1..=1_000),
            ("peer.timeout_ms", p.timeout_ms, 10..=60_000),
            ("peer.request_timeout_ms", p.request_timeout_ms, 10..=60_000),
            ("peer.max_round_trip_ms", p.max_round_trip_ms, 1..=400),
        ] {
            if !range.contains(&value) {
                return Err(bad(
                    key,
                    &value.to_string(),
                    &format!("{}..={}", range.start(), range.end()),
                ));
            }
        }
        if p.timeout_ms < 2 * p.heartbeat_ms {
            return Err(bad(
                "peer.timeout_ms",
                &p.timeout_ms.to_string(),
                "at least twice peer.heartbeat_ms (one late heartbeat must not lose the peer)",
            ));
        }
        if let Some(s) = self
            .services
            .out
            .iter()
            .find(|s| self.services.inbound.contains(s))
        {
            return Err(bad(
                "services.in",
                s,
                "also in services.out: one direction per service",
            ));
        }
        self.ros2.check(origin)?;
        Ok(())
    }

    /// The Zenoh session's configuration: `config_file` first, then mode
    /// and endpoints; multicast scouting always off (no traffic to any
    /// address but the endpoints).
    ///
    /// # Errors
    /// [`LinkError::Zenoh`] naming the key.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, LinkError> {
        let z = &self.zenoh;
        let mut c = if z.config_file.is_empty() {
            zenoh::Config::default()
        } else {
            zenoh::Config::from_file(&z.config_file)
                .map_err(|e| LinkError::Zenoh(format!("{}: {e}", z.config_file)))?
        };
        let json = |v: &[String]| {
            let quoted: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
            format!("[{}]", quoted.join(","))
        };
        for (key, value) in [
            ("mode", format!("{:?}", z.mode)),
            ("listen/endpoints", json(&z.listen)),
            ("connect/endpoints", json(&z.connect)),
            ("scouting/multicast/enabled", "false".to_string()),
        ] {
            c.insert_json5(key, &value)
                .map_err(|e| LinkError::Zenoh(format!("{key} = {value}: {e}")))?;
        }
        Ok(c)
    }

    /// The command service's direction: `In` on the robot's host (remote
    /// requests are served by its daemon), `Out` on a remote one (local
    /// requests go to the robot), `None` when it does not cross.
    pub fn command(&self) -> Option<Direction> {
        let c = services::COMMAND.to_string();
        if self.services.inbound.contains(&c) {
            Some(Direction::In)
        } else if self.services.out.contains(&c) {
            Some(Direction::Out)
        } else {
            None
        }
    }

    /// The published services and their directions (the command service
    /// is [`command`](Self::command)'s).
    pub fn routes(&self) -> Vec<(String, Direction)> {
        let out = self
            .services
            .out
            .iter()
            .map(|s| (s.clone(), Direction::Out));
        let inbound = self
            .services
            .inbound
            .iter()
            .map(|s| (s.clone(), Direction::In));
        out.chain(inbound)
            .filter(|(s, _)| s != services::COMMAND)
            .collect()
    }
}

/// Samples moved by one [`Route::pump`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Moved {
    /// Copied.
    pub samples: u64,
    /// Lost: receive or send failed.
    pub failed: u64,
    /// Dropped on the way in: no clock estimate of the peer (none heard,
    /// or lost), so its stamps cannot be translated.
    pub unsynced: u64,
}

impl Moved {
    /// Adds `other`'s counts.
    pub fn add(&mut self, other: Moved) {
        self.samples += other.samples;
        self.failed += other.failed;
        self.unsynced += other.unsynced;
    }
}

/// One service's copy between the real service and its stage.
pub trait Route {
    /// Its direction.
    fn direction(&self) -> Direction;
    /// Copies what is pending; never blocks. An incoming sample's stamps
    /// are translated by `offset` (the peer's clock into ours); with none,
    /// incoming samples are dropped.
    fn pump(&mut self, offset: Option<Offset>) -> Moved;
}

/// A sample whose CLOCK_MONOTONIC stamps are translated when it crosses.
pub trait Restamp {
    /// Translates its stamps by `offset`.
    fn restamp(&mut self, offset: Offset);
}

macro_rules! restamp_stamp_ns {
    ($($t:ty),*) => {$(
        impl Restamp for $t {
            fn restamp(&mut self, offset: Offset) {
                self.stamp_ns = translate(self.stamp_ns, offset);
            }
        }
    )*};
}

// The top-level stamp of each carried type; the other time fields of the
// traces and the status are durations or the sender's clock (docs/MULTIHOST.md).
restamp_stamp_ns!(
    shm_schemas::JointState,
    shm_schemas::DaemonStatus,
    shm_schemas::DaemonLimits,
    shm_schemas::MpcPlan,
    shm_schemas::IkCycleTrace,
    shm_schemas::TaskCycleTrace,
    shm_schemas::PosePath,
    shm_schemas::TaskModel,
    shm_schemas::GraspDemonstration
);

impl Restamp for shm_schemas::ObstacleTracks {
    fn restamp(&mut self, offset: Offset) {
        self.stamp_ns = translate(self.stamp_ns, offset);
        self.source_frame_stamp_ns = translate(self.source_frame_stamp_ns, offset);
        for t in &mut self.tracks {
            t.measured_stamp_ns = translate(t.measured_stamp_ns, offset);
        }
    }
}

/// Most samples one route copies per pump (a subscriber buffer holds 64).
const MAX_PER_PUMP: usize = 256;

/// A typed copy from `from` to `to`, notifying `event` after each sample.
struct Copier<T: std::fmt::Debug + ZeroCopySend + Copy + Restamp + 'static> {
    direction: Direction,
    from: Subscriber<Bus, T, ()>,
    to: Publisher<Bus, T, ()>,
    event: Option<Notifier<Bus>>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + Restamp + 'static> Route for Copier<T> {
    fn direction(&self) -> Direction {
        self.direction
    }

    fn pump(&mut self, offset: Option<Offset>) -> Moved {
        let mut m = Moved::default();
        // Bounded: a writer faster than the link cannot hold the loop here.
        for _ in 0..MAX_PER_PUMP {
            match self.from.receive() {
                Ok(Some(sample)) => {
                    let mut value = *sample;
                    if self.direction == Direction::In {
                        match offset {
                            Some(o) => value.restamp(o),
                            None => {
                                m.unsynced += 1;
                                continue;
                            }
                        }
                    }
                    if self.to.send_copy(value).is_ok() {
                        m.samples += 1;
                        if let Some(n) = &self.event {
                            let _ = n.notify();
                        }
                    } else {
                        m.failed += 1;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    m.failed += 1;
                    break;
                }
            }
        }
        m
    }
}

/// Most camera frames one pump copies (its subscriber buffer holds 2).
const MAX_FRAMES_PER_PUMP: usize = 4;

/// The camera's copy: a `[u8]` image and its header, the slice sized per
/// frame (a publisher grows its slices by powers of two).
struct FrameCopier {
    direction: Direction,
    from: Subscriber<Bus, [u8], shm_schemas::CameraFrameHeader>,
    to: Publisher<Bus, [u8], shm_schemas::CameraFrameHeader>,
    event: Option<Notifier<Bus>>,
}

impl Route for FrameCopier {
    fn direction(&self) -> Direction {
        self.direction
    }

    fn pump(&mut self, offset: Option<Offset>) -> Moved {
        let mut m = Moved::default();
        for _ in 0..MAX_FRAMES_PER_PUMP {
            let sample = match self.from.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(_) => {
                    m.failed += 1;
                    break;
                }
            };
            let mut header = *sample.user_header();
            if self.direction == Direction::In {
                match offset {
                    Some(o) => {
                        header.stamp_ns = translate(header.stamp_ns, o);
                        header.render_start_ns = translate(header.render_start_ns, o);
                        header.publish_ns = translate(header.publish_ns, o);
                    }
                    None => {
                        m.unsynced += 1;
                        continue;
                    }
                }
            }
            let pixels = sample.payload();
            let sent = match self.to.loan_slice_uninit(pixels.len()) {
                Ok(mut out) => {
                    *out.user_header_mut() = header;
                    out.write_from_slice(pixels).send().is_ok()
                }
                Err(_) => false,
            };
            if sent {
                m.samples += 1;
                if let Some(n) = &self.event {
                    let _ = n.notify();
                }
            } else {
                m.failed += 1;
            }
        }
        m
    }
}

/// The camera's route: the real topic and its stage, and the camera event
/// on the incoming side.
fn frame_copier(node: &Node<Bus>, direction: Direction) -> Result<Box<dyn Route>, LinkError> {
    use iceoryx2::prelude::AllocationStrategy;
    let service = services::CAMERA_TOP;
    let real = services::camera_top(node)?;
    let staged = services::link_stage_camera(node)?;
    // The first frame sets the size; a larger one grows the slice.
    let frame_bytes = 320 * 240 * 3;
    let (from, to) = match direction {
        Direction::Out => (
            real.subscriber_builder()
                .create()
                .map_err(|e| port_err(service, e))?,
            staged
                .publisher_builder()
                .initial_max_slice_len(frame_bytes)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .create()
                .map_err(|e| port_err(service, e))?,
        ),
        Direction::In => (
            staged
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(service, e))?,
            real.publisher_builder()
                .initial_max_slice_len(frame_bytes)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .create()
                .map_err(|e| writer_err(service, e))?,
        ),
    };
    let event = match direction {
        Direction::In => Some(
            services::camera_top_event(node)?
                .notifier_builder()
                .create()
                .map_err(|e| port_err(services::CAMERA_TOP_EVENT, e))?,
        ),
        Direction::Out => None,
    };
    Ok(Box::new(FrameCopier {
        direction,
        from,
        to,
        event,
    }))
}

/// The staging service of `service` for `T` (the tunnel carries it; its
/// QoS is `shm_schemas::services::link_stage`'s).
///
/// # Errors
/// [`LinkError::Open`] naming the service and its stage.
pub fn stage<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Bus>,
    service: &'static str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Bus, T, ()>, LinkError>
{
    Ok(services::link_stage(node, service)?)
}

fn port_err(service: &str, e: impl std::fmt::Debug) -> LinkError {
    LinkError::Port {
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

/// The writer of an incoming service: the link is its one local writer.
fn writer_err(service: &str, e: impl std::fmt::Debug) -> LinkError {
    LinkError::Port {
        service: service.to_string(),
        reason: format!(
            "{e:?} (the link is the one local writer of an incoming service: is another \
             writer, a local learner or tool, already running on this host?)"
        ),
    }
}

fn copier<T: std::fmt::Debug + ZeroCopySend + Copy + Restamp + 'static>(
    node: &Node<Bus>,
    service: &'static str,
    direction: Direction,
    real: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Bus, T, ()>,
    event: Option<&'static str>,
) -> Result<Box<dyn Route>, LinkError> {
    let staged = stage::<T>(node, service)?;
    let (from, to) = match direction {
        Direction::Out => (
            real.subscriber_builder()
                .create()
                .map_err(|e| port_err(service, e))?,
            staged
                .publisher_builder()
                .create()
                .map_err(|e| port_err(service, e))?,
        ),
        Direction::In => (
            staged
                .subscriber_builder()
                .create()
                .map_err(|e| port_err(service, e))?,
            real.publisher_builder()
                .create()
                .map_err(|e| writer_err(service, e))?,
        ),
    };
    // Local readers of an incoming joint state may sleep on its event.
    let event = match (direction, event) {
        (Direction::In, Some(ev)) => {
            let factory = services::joint_state_event(node)?;
            Some(
                factory
                    .notifier_builder()
                    .create()
                    .map_err(|e| port_err(ev, e))?,
            )
        }
        _ => None,
    };
    Ok(Box::new(Copier {
        direction,
        from,
        to,
        event,
    }))
}

/// Opens the real service `service` and its stage, and the copy in
/// `direction`.
///
/// # Errors
/// [`LinkError::Open`] or [`LinkError::Port`] naming the service.
pub fn open_route(
    node: &Node<Bus>,
    service: &str,
    direction: Direction,
) -> Result<Box<dyn Route>, LinkError> {
    use services as s;
    let d = direction;
    match service {
        s::JOINT_STATE => copier(
            node,
            s::JOINT_STATE,
            d,
            s::joint_state(node)?,
            Some(s::JOINT_STATE_EVENT),
        ),
        s::CAMERA_TOP => frame_copier(node, d),
        s::STATUS => copier(node, s::STATUS, d, s::status(node)?, None),
        s::LIMITS => copier(node, s::LIMITS, d, s::limits(node)?, None),
        s::OBSTACLE_TRACKS => copier(node, s::OBSTACLE_TRACKS, d, s::obstacle_tracks(node)?, None),
        s::MPC_PLAN => copier(node, s::MPC_PLAN, d, s::mpc_plan(node)?, None),
        s::TRACE_IK => copier(node, s::TRACE_IK, d, s::trace_ik(node)?, None),
        s::TRACE_TASK => copier(node, s::TRACE_TASK, d, s::trace_task(node)?, None),
        s::POSE_PATH => copier(node, s::POSE_PATH, d, s::pose_path(node)?, None),
        s::TASK_MODEL => copier(node, s::TASK_MODEL, d, s::task_model(node)?, None),
        s::GRASP_DEMONSTRATION => copier(
            node,
            s::GRASP_DEMONSTRATION,
            d,
            s::grasp_demonstration(node)?,
            None,
        ),
        other => Err(LinkError::Port {
            service: other.to_string(),
            reason: "not a service the link carries".to_string(),
        }),
    }
}

/// The tunnel admits the staging services only.
pub fn admits(name: &ServiceName) -> bool {
    name.as_str().starts_with(STAGE_PREFIX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_configurations_parse_and_mirror_each_other() {
        let robot = LinkConfig::parse(ROBOT_TOML, "robot").unwrap();
        let remote = LinkConfig::parse(REMOTE_TOML, "remote").unwrap();
        assert_eq!(robot.services.out, remote.services.inbound);
        assert_eq!(robot.services.inbound, remote.services.out);
        assert!(
            robot
                .services
                .out
                .contains(&services::JOINT_STATE.to_string())
        );
        assert!(
            !robot
                .services
                .inbound
                .contains(&services::JOINT_STATE.to_string())
        );
        for cfg in [&robot, &remote] {
            let z = cfg.zenoh_config().unwrap();
            assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
            assert_eq!(z.get_json("mode").unwrap(), "\"peer\"");
        }
        // Loopback only by default.
        assert_eq!(robot.zenoh.listen, ["tcp/127.0.0.1:7447"]);
        assert_eq!(remote.zenoh.connect, ["tcp/127.0.0.1:7447"]);
    }

    #[test]
    fn bad_values_are_named_with_their_key_and_file() {
        let cases = [
            ("mode = \"router\"", "zenoh.mode"),
            ("mode = \"peer\"\nlisten = [\"nonsense\"]", "zenoh.listen"),
        ];
        for (zenoh, key) in cases {
            let text = format!("[zenoh]\n{zenoh}\n[services]\nout = []\n");
            let e = LinkConfig::parse(&text, "f.toml").unwrap_err().to_string();
            assert!(e.starts_with("f.toml: ") && e.contains(key), "{e}");
        }
        let text = "[zenoh]\nmode = \"peer\"\n[services]\nout = [\"apprentice/joint_command\"]\n";
        let e = LinkConfig::parse(text, "f.toml").unwrap_err().to_string();
        assert!(
            e.contains("services.out") && e.contains("joint_command"),
            "{e}"
        );
        let text = "[zenoh]\nmode = \"peer\"\n[services]\nout = [\"apprentice/status\"]\nin = [\"apprentice/status\"]\n";
        let e = LinkConfig::parse(text, "f.toml").unwrap_err().to_string();
        assert!(e.contains("one direction per service"), "{e}");
        let e = LinkConfig::parse("[zenoh]\nmode = 1\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml: "), "{e}");
    }
}
