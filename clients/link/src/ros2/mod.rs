//! ROS 2 peers: the robot's state as ROS 2 topics on the link's Zenoh
//! session, in rmw_zenoh's conventions, so that a ROS 2 host running
//! `rmw_zenoh_cpp` (Jazzy, 0.2.4 or newer) sees a node with three
//! publishers (`ros2 topic echo /joint_states` works there).
//!
//! Enabled by `[ros2] enabled = true` in the link's configuration
//! ([`Ros2Section`]). The link reads `apprentice/joint_state` and
//! `apprentice/status` from its own bus (a subscriber like any client's;
//! the link is a process of its own at nice +10, never in the loops' path)
//! and publishes:
//!
//! | topic | type | from | QoS |
//! | --- | --- | --- | --- |
//! | `/joint_states` | `sensor_msgs/msg/JointState` | every joint state (250 Hz): the robot model's joint names, position, velocity, effort | reliable, volatile, keep last 10 |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | every `tf_decimation`-th joint state (default 5: 50 Hz): one transform base -> flange by forward kinematics | reliable, volatile, keep last 100 |
//! | `/apprentice/status` | `diagnostic_msgs/msg/DiagnosticArray` | every status (10 Hz): one `DiagnosticStatus` | reliable, volatile, keep last 10 |
//!
//! The topic names and types are those of the recorder's ROS 2 format
//! (`apprentice-recorder --format ros2`); `joint_states` and
//! `apprentice/status` are relative (under `namespace`), `/tf` absolute.
//! `header.stamp` is the sample's `stamp_ns`: the robot host's
//! CLOCK_MONOTONIC (seconds since boot) with `stamps = "monotonic"`, or
//! moved to the wall clock by the offset measured when the link starts
//! (`stamps = "wall"`, what RViz and tf2 on a host with a wall-clock ROS
//! time expect).
//!
//! ## The wire format (rmw_zenoh_cpp, jazzy 0.2.x = rolling; docs/design.md)
//!
//! - **Data key** of a topic: `<domain_id>/<fully qualified name without
//!   its leading slash>/<DDS type name>/<type hash>` ("Topic and Service
//!   name mapping to Zenoh key expressions"; `TopicInfo` in
//!   `liveliness_utils.cpp`), e.g.
//!   `0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e...260e`.
//!   The DDS type name of `pkg/msg/Type` is `pkg::msg::dds_::Type_`; the
//!   type hash is the RIHS01 hash of REP 2011 ([`Ros2Type`], checked
//!   against rosbags' in `golden.json`).
//! - **Liveliness tokens** ("Graph Cache"; `Entity` in
//!   `liveliness_utils.cpp`): the node
//!   `@ros2_lv/<domain_id>/<session id>/<node id>/<node id>/NN/<enclave>/<namespace>/<node name>`,
//!   each publisher
//!   `@ros2_lv/<domain_id>/<session id>/<node id>/<entity id>/MP/<enclave>/<namespace>/<node name>/<topic>/<DDS type name>/<type hash>/<qos>`,
//!   where every name is mangled (`/` -> `%`; the empty enclave and the
//!   root namespace `/` are `%`), the session id is the Zenoh session's id
//!   as Zenoh prints it (lowercase hex), the ids are decimal and unique
//!   in the session, and `<qos>` is `qos_to_keyexpr`'s ([`qos_keyexpr`]).
//! - **Payload**: the CDR bytes with their 4-byte encapsulation header
//!   ([`cdr`]), no Zenoh encoding set (rmw_zenoh sets none).
//! - **Attachment** of every sample (`AttachmentData::serialize_to_zbytes`,
//!   the Zenoh serializer; "Publishers" in design.md): the sequence
//!   number (`int64`, little-endian, 1 for the first sample of each
//!   publisher), the source timestamp (`int64` ns since the Unix epoch,
//!   the publishing host's wall clock), the GID's length as a LEB128 byte
//!   (16) and the 16 GID bytes: 33 bytes ([`attachment`]). The GID is
//!   rmw_zenoh's: XXH3-128 of the publisher's liveliness key, low 64 bits
//!   then high 64 bits, each little-endian ([`gid`]). rmw_zenoh before
//!   0.2.4 (Jazzy until April 2025) wrote a labelled attachment instead
//!   and cannot read this one.
//! - Puts use congestion control `Drop` (rmw_zenoh's for keep-last
//!   publishers) and the session's default reliability (reliable).

pub mod cdr;

use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::Deserialize;
use shm_schemas::{DaemonMode, DaemonStatus, JointState, MAX_JOINTS, MotionState, services};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;

use crate::{Bus, LinkError};
use cdr::{DiagnosticStatus, Time, Transform};

/// A ROS 2 message type: its name and its RIHS01 type hash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ros2Type {
    /// `pkg/msg/Type`.
    pub name: &'static str,
    /// `RIHS01_<64 hex digits>` (REP 2011), as rosidl (and rosbags'
    /// `hash_rihs01` for the Jazzy definitions) computes it.
    pub hash: &'static str,
}

impl Ros2Type {
    /// The DDS type name rmw_zenoh puts in its keys:
    /// `sensor_msgs/msg/JointState` -> `sensor_msgs::msg::dds_::JointState_`.
    pub fn dds_name(&self) -> String {
        match self.name.rsplit_once('/') {
            Some((scope, ty)) => format!("{}::dds_::{ty}_", scope.replace('/', "::")),
            None => format!("{}_", self.name),
        }
    }
}

/// `sensor_msgs/msg/JointState`.
pub const JOINT_STATE: Ros2Type = Ros2Type {
    name: "sensor_msgs/msg/JointState",
    hash: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
};
/// `tf2_msgs/msg/TFMessage`.
pub const TF_MESSAGE: Ros2Type = Ros2Type {
    name: "tf2_msgs/msg/TFMessage",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};
/// `diagnostic_msgs/msg/DiagnosticArray`.
pub const DIAGNOSTIC_ARRAY: Ros2Type = Ros2Type {
    name: "diagnostic_msgs/msg/DiagnosticArray",
    hash: "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
};

/// The QoS of a publisher, as far as the liveliness token tells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// RELIABLE (else BEST_EFFORT).
    pub reliable: bool,
    /// TRANSIENT_LOCAL (else VOLATILE).
    pub transient_local: bool,
    /// KEEP_LAST depth (KEEP_ALL is not used here).
    pub depth: u32,
}

/// The QoS chunk of a liveliness token (`qos_to_keyexpr`): six fields
/// separated by `:` (reliability, durability, `history,depth`,
/// `deadline sec,nsec`, `lifespan sec,nsec`, `liveliness,lease sec,nsec`),
/// each value written only where it differs from rmw_zenoh's default
/// (reliable, volatile, keep last 42, infinite deadline, lifespan and
/// lease, automatic liveliness), as the rmw enums' integers (reliable 1,
/// best effort 2; transient local 1, volatile 2). Deadline, lifespan and
/// liveliness are the defaults here: `::,10:,:,:,,` for a reliable,
/// volatile publisher keeping 10.
pub fn qos_keyexpr(q: &Qos) -> String {
    const DEFAULT_DEPTH: u32 = 42;
    let reliability = if q.reliable { "" } else { "2" };
    let durability = if q.transient_local { "1" } else { "" };
    let depth = if q.depth == DEFAULT_DEPTH {
        String::new()
    } else {
        q.depth.to_string()
    };
    format!("{reliability}:{durability}:,{depth}:,:,:,,")
}

/// One of the link's ROS 2 topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSpec {
    /// The name as given: relative (resolved in the node's namespace) or
    /// absolute.
    pub name: &'static str,
    /// Its type.
    pub ty: Ros2Type,
    /// Its QoS.
    pub qos: Qos,
}

const fn volatile(depth: u32) -> Qos {
    Qos {
        reliable: true,
        transient_local: false,
        depth,
    }
}

/// `joint_states`.
pub const JOINT_STATES_TOPIC: TopicSpec = TopicSpec {
    name: "joint_states",
    ty: JOINT_STATE,
    qos: volatile(10),
};
/// `/tf` (absolute, as tf2 listens; depth 100 as tf2_ros's broadcaster).
pub const TF_TOPIC: TopicSpec = TopicSpec {
    name: "/tf",
    ty: TF_MESSAGE,
    qos: volatile(100),
};
/// `apprentice/status`.
pub const STATUS_TOPIC: TopicSpec = TopicSpec {
    name: "apprentice/status",
    ty: DIAGNOSTIC_ARRAY,
    qos: volatile(10),
};

/// `DiagnosticStatus.name` of the daemon's status (as the recorder's).
pub const STATUS_NAME: &str = "apprentice_daemon";

/// The fully qualified name of `name` in `namespace` (`/` or `/a/b`).
pub fn qualify(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_string()
    } else if namespace == "/" {
        format!("/{name}")
    } else {
        format!("{namespace}/{name}")
    }
}

/// rmw_zenoh's mangling of a name inside a liveliness key: `/` -> `%`.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The data key of topic `fq_name` (fully qualified) of type `ty`.
pub fn topic_key(domain_id: u32, fq_name: &str, ty: &Ros2Type) -> String {
    format!(
        "{domain_id}/{}/{}/{}",
        fq_name.trim_matches('/'),
        ty.dds_name(),
        ty.hash
    )
}

/// Who owns the tokens: the node, in its session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeIdentity {
    /// ROS domain id.
    pub domain_id: u32,
    /// The Zenoh session id, as Zenoh prints it.
    pub session_id: String,
    /// The node's id in the session.
    pub node_id: u32,
    /// Namespace (`/` or `/a/b`).
    pub namespace: String,
    /// Node name.
    pub node_name: String,
}

/// The SROS enclave: none (rcl's default `/`), mangled `%`.
const ENCLAVE: &str = "%";

impl NodeIdentity {
    fn prefix(&self, entity_id: u32, kind: &str) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{entity_id}/{kind}/{ENCLAVE}/{}/{}",
            self.domain_id,
            self.session_id,
            self.node_id,
            mangle(&self.namespace),
            mangle(&self.node_name)
        )
    }

    /// The node's liveliness key (entity id = node id, kind `NN`).
    pub fn node_token(&self) -> String {
        self.prefix(self.node_id, "NN")
    }

    /// A publisher's liveliness key (kind `MP`).
    pub fn publisher_token(&self, entity_id: u32, topic: &TopicSpec) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity_id, "MP"),
            mangle(&qualify(&self.namespace, topic.name)),
            topic.ty.dds_name(),
            topic.ty.hash,
            qos_keyexpr(&topic.qos)
        )
    }
}

/// rmw_zenoh's GID of an entity: XXH3-128 of its liveliness key, the low
/// 64 bits then the high 64 bits, little-endian (`Entity::Entity`).
pub fn gid(liveliness_key: &str) -> [u8; 16] {
    twox_hash::XxHash3_128::oneshot(liveliness_key.as_bytes()).to_le_bytes()
}

/// Size of a sample's attachment.
pub const ATTACHMENT_BYTES: usize = 33;

/// A sample's attachment as the Zenoh serializer writes rmw_zenoh's
/// `(int64 sequence_number, int64 source_timestamp, uint8[16] gid)`: two
/// little-endian `i64`, then the array as a sequence (its length 16 as a
/// one-byte LEB128, then the bytes).
pub fn attachment(seq: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> [u8; ATTACHMENT_BYTES] {
    let mut a = [0u8; ATTACHMENT_BYTES];
    a[0..8].copy_from_slice(&seq.to_le_bytes());
    a[8..16].copy_from_slice(&source_timestamp_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

/// The wall clock, ns since the Unix epoch (0 if the clock is before it).
pub fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// `[ros2]`: the ROS 2 peer (off by default).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Section {
    /// Publish the topics and declare the node.
    pub enabled: bool,
    /// ROS domain id (`ROS_DOMAIN_ID` of the ROS 2 hosts), 0..=232.
    pub domain_id: u32,
    /// The node's name.
    pub node_name: String,
    /// The node's namespace: `/` or `/a/b`.
    pub namespace: String,
    /// The robot model (a built-in name or a URDF path, as the daemon's
    /// `robot`): joint names and forward kinematics.
    pub robot: String,
    /// `/tf` on every n-th joint state, 1..=250.
    pub tf_decimation: u32,
    /// Child frame of the `/tf` transform; empty: the model's flange link.
    pub flange_frame: String,
    /// `header.stamp`: "monotonic" (the robot host's CLOCK_MONOTONIC, as
    /// on the bus) or "wall" (moved to the wall clock).
    pub stamps: String,
}

impl Default for Ros2Section {
    fn default() -> Self {
        Self {
            enabled: false,
            domain_id: 0,
            node_name: "apprentice".to_string(),
            namespace: "/".to_string(),
            robot: "panda".to_string(),
            tf_decimation: 5,
            flange_frame: String::new(),
            stamps: "monotonic".to_string(),
        }
    }
}

/// Whether `s` is a ROS name token: ASCII letters, digits and `_`, not
/// starting with a digit, at most 255 bytes.
fn is_token(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 255
        && !s.starts_with(|c: char| c.is_ascii_digit())
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Whether `s` is a ROS namespace: `/`, or `/` followed by tokens
/// separated by `/` (no trailing slash).
fn is_namespace(s: &str) -> bool {
    s == "/" || (s.starts_with('/') && s.len() <= 255 && s[1..].split('/').all(is_token))
}

/// Whether `s` is a frame id tf2 takes: tokens separated by `/`, no
/// leading slash.
fn is_frame(s: &str) -> bool {
    s.len() <= 255
        && s.split('/')
            .all(|t| !t.is_empty() && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
}

impl Ros2Section {
    /// Checks every value; `origin` is named in the error. When enabled,
    /// the robot model is loaded too.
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
        if self.domain_id > 232 {
            return Err(bad(
                "ros2.domain_id",
                &self.domain_id.to_string(),
                "0..=232 (ROS_DOMAIN_ID)",
            ));
        }
        if !is_token(&self.node_name) {
            return Err(bad(
                "ros2.node_name",
                &self.node_name,
                "a ROS node name: letters, digits and _, not starting with a digit",
            ));
        }
        if !is_namespace(&self.namespace) {
            return Err(bad(
                "ros2.namespace",
                &self.namespace,
                "\"/\" or \"/name\" or \"/a/b\" (letters, digits and _, no trailing slash)",
            ));
        }
        if !(1..=250).contains(&self.tf_decimation) {
            return Err(bad(
                "ros2.tf_decimation",
                &self.tf_decimation.to_string(),
                "1..=250 (/tf on every n-th joint state)",
            ));
        }
        if !self.flange_frame.is_empty() && !is_frame(&self.flange_frame) {
            return Err(bad(
                "ros2.flange_frame",
                &self.flange_frame,
                "empty (the robot model's flange link) or a frame id such as tool0",
            ));
        }
        if !matches!(self.stamps.as_str(), "monotonic" | "wall") {
            return Err(bad(
                "ros2.stamps",
                &self.stamps,
                "\"monotonic\" or \"wall\"",
            ));
        }
        if self.enabled {
            let model = RobotModel::load(&self.robot)
                .map_err(|e| bad("ros2.robot", &self.robot, &e.to_string()))?;
            for frame in [&model.base_link, &model.flange_link] {
                if !is_frame(frame) {
                    return Err(bad(
                        "ros2.robot",
                        &self.robot,
                        &format!("its link name {frame:?} is not a frame id tf2 takes"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// What the peer published and dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ros2Counts {
    /// `/joint_states` samples put.
    pub joint_states: u64,
    /// `/tf` samples put.
    pub tf: u64,
    /// Status samples put.
    pub status: u64,
    /// Bus samples not published: a joint count out of range, a stamp
    /// beyond a ROS time, non-finite positions for `/tf`, or a joint count
    /// other than the model's for `/tf`.
    pub skipped: u64,
    /// Receives or puts that failed.
    pub failed: u64,
}

/// One ROS 2 publisher: the Zenoh publisher on the data key, its
/// liveliness token and its attachment's state.
struct RosPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: LivelinessToken,
    gid: [u8; 16],
    seq: i64,
}

impl RosPublisher {
    fn open(
        session: &zenoh::Session,
        key: String,
        token_key: String,
    ) -> Result<RosPublisher, LinkError> {
        let ros2 = |what: &str, key: &str, e: &dyn std::fmt::Display| {
            LinkError::Ros2(format!("{what} {key}: {e}"))
        };
        let gid = gid(&token_key);
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| ros2("publisher", &key, &e))?;
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(|e| ros2("liveliness token", &token_key, &e))?;
        Ok(RosPublisher {
            publisher,
            _token: token,
            gid,
            seq: 1,
        })
    }

    /// Puts `payload` with the next attachment; whether Zenoh took it.
    fn put(&mut self, payload: &[u8]) -> bool {
        let a = attachment(self.seq, wall_ns(), &self.gid);
        self.seq = self.seq.saturating_add(1);
        self.publisher
            .put(payload.to_vec())
            .attachment(a.to_vec())
            .wait()
            .is_ok()
    }
}

/// Most bus samples one pump reads per service (a subscriber holds 64).
const MAX_PER_PUMP: usize = 256;

/// The ROS 2 peer: reads the bus, publishes the topics.
pub struct Ros2Peer {
    joint_state: Subscriber<Bus, JointState, ()>,
    status: Subscriber<Bus, DaemonStatus, ()>,
    _node_token: LivelinessToken,
    joint_states: RosPublisher,
    tf: RosPublisher,
    status_out: RosPublisher,
    model: RobotModel,
    /// `joint1`..`joint8`, for a sample whose joint count is not the model's.
    generic_names: Vec<String>,
    flange_frame: String,
    tf_decimation: u64,
    joint_states_seen: u64,
    /// Added to each stamp (0 for monotonic stamps).
    stamp_offset_ns: i64,
    buf: Vec<u8>,
    /// The topics' data keys, in the order joint states, tf, status.
    pub keys: [String; 3],
    /// What was published.
    pub counts: Ros2Counts,
}

impl Ros2Peer {
    /// Subscribes to the bus services and declares the node, its
    /// publishers and their liveliness tokens on `session`.
    ///
    /// # Errors
    /// [`LinkError::Open`] / [`LinkError::Port`] for the bus,
    /// [`LinkError::Bad`] for the robot model, [`LinkError::Ros2`] for a
    /// key, publisher or token Zenoh refused.
    pub fn open(
        node: &Node<Bus>,
        session: &zenoh::Session,
        cfg: &Ros2Section,
    ) -> Result<Self, LinkError> {
        let model = RobotModel::load(&cfg.robot).map_err(|e| LinkError::Bad {
            origin: "[ros2]".to_string(),
            key: "ros2.robot",
            value: cfg.robot.clone(),
            reason: e.to_string(),
        })?;
        let port = |service: &str, e: &dyn std::fmt::Debug| LinkError::Port {
            service: service.to_string(),
            reason: format!("{e:?}"),
        };
        let joint_state = services::joint_state(node)?
            .subscriber_builder()
            .create()
            .map_err(|e| port(services::JOINT_STATE, &e))?;
        let status = services::status(node)?
            .subscriber_builder()
            .create()
            .map_err(|e| port(services::STATUS, &e))?;
        let id = NodeIdentity {
            domain_id: cfg.domain_id,
            session_id: session.zid().to_string(),
            node_id: 0,
            namespace: cfg.namespace.clone(),
            node_name: cfg.node_name.clone(),
        };
        let node_key = id.node_token();
        let node_token = session
            .liveliness()
            .declare_token(node_key.clone())
            .wait()
            .map_err(|e| LinkError::Ros2(format!("liveliness token {node_key}: {e}")))?;
        let key = |t: &TopicSpec| topic_key(cfg.domain_id, &qualify(&cfg.namespace, t.name), &t.ty);
        let keys = [key(&JOINT_STATES_TOPIC), key(&TF_TOPIC), key(&STATUS_TOPIC)];
        let joint_states = RosPublisher::open(
            session,
            keys[0].clone(),
            id.publisher_token(1, &JOINT_STATES_TOPIC),
        )?;
        let tf = RosPublisher::open(session, keys[1].clone(), id.publisher_token(2, &TF_TOPIC))?;
        let status_out = RosPublisher::open(
            session,
            keys[2].clone(),
            id.publisher_token(3, &STATUS_TOPIC),
        )?;
        let stamp_offset_ns = if cfg.stamps == "wall" {
            let mono = i64::try_from(apprentice_daemon::rt::monotonic_ns()).unwrap_or(i64::MAX);
            wall_ns().saturating_sub(mono)
        } else {
            0
        };
        let flange_frame = if cfg.flange_frame.is_empty() {
            model.flange_link.clone()
        } else {
            cfg.flange_frame.clone()
        };
        Ok(Self {
            joint_state,
            status,
            _node_token: node_token,
            joint_states,
            tf,
            status_out,
            generic_names: (1..=MAX_JOINTS).map(|i| format!("joint{i}")).collect(),
            model,
            flange_frame,
            tf_decimation: u64::from(cfg.tf_decimation.max(1)),
            joint_states_seen: 0,
            stamp_offset_ns,
            buf: Vec::with_capacity(1024),
            keys,
            counts: Ros2Counts::default(),
        })
    }

    /// Publishes what is pending on the bus; never blocks.
    pub fn pump(&mut self) {
        for _ in 0..MAX_PER_PUMP {
            match self.joint_state.receive() {
                Ok(Some(s)) => {
                    let s = *s;
                    self.on_joint_state(&s);
                }
                Ok(None) => break,
                Err(_) => {
                    self.counts.failed += 1;
                    break;
                }
            }
        }
        for _ in 0..MAX_PER_PUMP {
            match self.status.receive() {
                Ok(Some(s)) => {
                    let s = *s;
                    self.on_status(&s);
                }
                Ok(None) => break,
                Err(_) => {
                    self.counts.failed += 1;
                    break;
                }
            }
        }
    }

    fn stamp(&self, stamp_ns: u64) -> Option<Time> {
        Time::from_ns(stamp_ns.checked_add_signed(self.stamp_offset_ns)?)
    }

    fn on_joint_state(&mut self, s: &JointState) {
        let n = s.joint_count as usize;
        let Some(stamp) = self
            .stamp(s.stamp_ns)
            .filter(|_| (1..=MAX_JOINTS).contains(&n))
        else {
            self.counts.skipped += 1;
            return;
        };
        let model_n = self.model.joint_count();
        let names = if n == model_n {
            &self.model.joint_names[..]
        } else {
            &self.generic_names[..n]
        };
        self.buf.clear();
        cdr::joint_state(
            &mut self.buf,
            stamp,
            "",
            names,
            &s.q_rad[..n],
            &s.qd_rad_s[..n],
            &s.tau_nm[..n],
        );
        if self.joint_states.put(&self.buf) {
            self.counts.joint_states += 1;
        } else {
            self.counts.failed += 1;
        }
        let due = self.joint_states_seen.is_multiple_of(self.tf_decimation);
        self.joint_states_seen += 1;
        if !due {
            return;
        }
        if n != model_n || !s.q_rad[..n].iter().all(|v| v.is_finite()) {
            self.counts.skipped += 1;
            return;
        }
        let mut q = JointVector::zeros();
        for i in 0..n {
            q[i] = s.q_rad[i];
        }
        let (translation, rotation) = pose_to_arrays(&self.model.fk(&q));
        if !translation
            .iter()
            .chain(rotation.iter())
            .all(|v| v.is_finite())
        {
            self.counts.skipped += 1;
            return;
        }
        self.buf.clear();
        cdr::tf_message(
            &mut self.buf,
            &[Transform {
                stamp,
                frame_id: &self.model.base_link,
                child_frame_id: &self.flange_frame,
                translation,
                rotation,
            }],
        );
        if self.tf.put(&self.buf) {
            self.counts.tf += 1;
        } else {
            self.counts.failed += 1;
        }
    }

    fn on_status(&mut self, s: &DaemonStatus) {
        let Some(stamp) = self.stamp(s.stamp_ns) else {
            self.counts.skipped += 1;
            return;
        };
        let d = diagnostic_status(s, &self.model.name);
        self.buf.clear();
        cdr::diagnostic_array(&mut self.buf, stamp, "", std::slice::from_ref(&d));
        if self.status_out.put(&self.buf) {
            self.counts.status += 1;
        } else {
            self.counts.failed += 1;
        }
    }
}

/// The status as one `DiagnosticStatus` (the recorder's rules): named
/// [`STATUS_NAME`], `hardware_id` the robot model's name; level `ERROR` in
/// e-stop or fault hold, an unknown mode, or with `estop_latched` /
/// `following_error`; `WARN` while starting or holding, or with another
/// flag but `speed_scaled` and `simulation_relaxed`; else `OK`. The
/// message names the mode and the set flags; the values are the main
/// fields by their `shm_schemas` names (arrays as JSON lists), then
/// `mode_name`, `motion_state_name` and `safety_flag_names`.
pub fn diagnostic_status(s: &DaemonStatus, hardware_id: &str) -> DiagnosticStatus {
    use shm_schemas::safety_flags as f;
    let mode = DaemonMode::from_u32(s.mode);
    let mode_name = mode.map_or_else(|| format!("unknown({})", s.mode), |m| m.name().to_string());
    let flags: Vec<&str> = shm_schemas::safety_flags::NAMES
        .iter()
        .filter(|(bit, _)| s.safety_flags & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    let error_flags = f::ESTOP_LATCHED | f::FOLLOWING_ERROR;
    let quiet_flags = f::SPEED_SCALED | f::SIMULATION_RELAXED;
    let level = match mode {
        None | Some(DaemonMode::EStop | DaemonMode::FaultHold) => DiagnosticStatus::ERROR,
        _ if s.safety_flags & error_flags != 0 => DiagnosticStatus::ERROR,
        Some(DaemonMode::Starting | DaemonMode::Hold) => DiagnosticStatus::WARN,
        _ if s.safety_flags & !quiet_flags != 0 => DiagnosticStatus::WARN,
        _ => DiagnosticStatus::OK,
    };
    let mut message = format!("mode {mode_name}");
    if !flags.is_empty() {
        message.push_str("; ");
        message.push_str(&flags.join(", "));
    }
    let n = (s.joint_count as usize).min(MAX_JOINTS);
    let list = |v: &[f64]| {
        let items: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
        format!("[{}]", items.join(","))
    };
    let kv = |k: &str, v: String| (k.to_string(), v);
    let values = vec![
        kv("stamp_ns", s.stamp_ns.to_string()),
        kv("seq", s.seq.to_string()),
        kv("mode", s.mode.to_string()),
        kv("safety_flags", s.safety_flags.to_string()),
        kv("motion_id", s.motion_id.to_string()),
        kv("motion_state", s.motion_state.to_string()),
        kv("motion_error", s.motion_error.to_string()),
        kv("joint_count", s.joint_count.to_string()),
        kv("q_measured_rad", list(&s.q_measured_rad[..n])),
        kv("q_command_rad", list(&s.q_command_rad[..n])),
        kv("base_p_ee_m", list(&s.base_p_ee_m)),
        kv("base_quat_ee_xyzw", list(&s.base_quat_ee_xyzw)),
        kv(
            "goal_position_error_m",
            format!("{}", s.goal_position_error_m),
        ),
        kv("ik_cycles", s.ik_cycles.to_string()),
        kv("ik_overruns", s.ik_overruns.to_string()),
        kv("ik_rate_hz", format!("{}", s.ik_rate_hz)),
        kv("ik_step_allocations", s.ik_step_allocations.to_string()),
        kv("stale_events", s.stale_events.to_string()),
        kv("rejected_commands", s.rejected_commands.to_string()),
        kv("task_cycles", s.task_cycles.to_string()),
        kv("task_overruns", s.task_overruns.to_string()),
        kv("model_id", s.model_id.to_string()),
        kv("mode_name", mode_name),
        kv(
            "motion_state_name",
            MotionState::from_u32(s.motion_state).map_or_else(
                || format!("unknown({})", s.motion_state),
                |m| m.name().into(),
            ),
        ),
        kv("safety_flag_names", flags.join(",")),
    ];
    DiagnosticStatus {
        level,
        name: STATUS_NAME.to_string(),
        message,
        hardware_id: hardware_id.to_string(),
        values,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    const GOLDEN: &str = include_str!("golden.json");

    #[test]
    fn type_hashes_match_rosbags_jazzy() {
        let golden: Value = serde_json::from_str(GOLDEN).unwrap();
        let hashes = &golden["type_hashes"];
        for ty in [JOINT_STATE, TF_MESSAGE, DIAGNOSTIC_ARRAY] {
            assert_eq!(hashes[ty.name].as_str(), Some(ty.hash), "{}", ty.name);
        }
        // rmw_zenoh's docs/design.md spells std_msgs/msg/String's hash in
        // its examples: rosbags computes the same.
        assert_eq!(
            hashes["std_msgs/msg/String"].as_str(),
            Some("RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
        );
        assert!(golden["generator"].as_str().unwrap().contains("ROS2_JAZZY"));
    }

    #[test]
    fn keys_follow_rmw_zenohs_design_examples() {
        // docs/design.md: `0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...`.
        let string = Ros2Type {
            name: "std_msgs/msg/String",
            hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        };
        assert_eq!(
            topic_key(0, "/chatter", &string),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            topic_key(0, &qualify("/robot1", "chatter"), &string),
            "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        // The talker's publisher: `@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_.../::,7:,:,:,,`.
        let talker = NodeIdentity {
            domain_id: 2,
            session_id: "8b20917502ee955ac4476e0266340d5c".into(),
            node_id: 0,
            namespace: "/".into(),
            node_name: "talker".into(),
        };
        let chatter = TopicSpec {
            name: "chatter",
            ty: string,
            qos: volatile(7),
        };
        assert_eq!(
            talker.publisher_token(10, &chatter),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        let listener = NodeIdentity {
            session_id: "aac3178e146ba6f1fc6e6a4085e77f21".into(),
            node_name: "listener".into(),
            ..talker
        };
        assert_eq!(
            listener.node_token(),
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
        );
        assert_eq!(qos_keyexpr(&volatile(42)), "::,:,:,:,,");
        assert_eq!(
            qos_keyexpr(&Qos {
                reliable: false,
                transient_local: true,
                depth: 1
            }),
            "2:1:,1:,:,:,,"
        );
    }

    #[test]
    fn the_links_topics_and_tokens() {
        assert_eq!(
            JOINT_STATE.dds_name(),
            "sensor_msgs::msg::dds_::JointState_"
        );
        assert_eq!(TF_MESSAGE.dds_name(), "tf2_msgs::msg::dds_::TFMessage_");
        assert_eq!(
            topic_key(0, &qualify("/", STATUS_TOPIC.name), &STATUS_TOPIC.ty),
            format!(
                "0/apprentice/status/diagnostic_msgs::msg::dds_::DiagnosticArray_/{}",
                DIAGNOSTIC_ARRAY.hash
            )
        );
        let id = NodeIdentity {
            domain_id: 7,
            session_id: "1f".into(),
            node_id: 0,
            namespace: "/arm/left".into(),
            node_name: "apprentice".into(),
        };
        assert_eq!(
            id.node_token(),
            "@ros2_lv/7/1f/0/0/NN/%/%arm%left/apprentice"
        );
        assert_eq!(
            id.publisher_token(1, &JOINT_STATES_TOPIC),
            format!(
                "@ros2_lv/7/1f/0/1/MP/%/%arm%left/apprentice/%arm%left%joint_states/sensor_msgs::msg::dds_::JointState_/{}/::,10:,:,:,,",
                JOINT_STATE.hash
            )
        );
        // /tf stays absolute in a namespace.
        assert!(
            id.publisher_token(2, &TF_TOPIC)
                .contains("/apprentice/%tf/tf2_msgs::msg::dds_::TFMessage_/")
        );
        assert!(id.publisher_token(2, &TF_TOPIC).ends_with("/::,100:,:,:,,"));
        assert_eq!(
            topic_key(7, &qualify("/arm/left", "joint_states"), &JOINT_STATE),
            format!(
                "7/arm/left/joint_states/sensor_msgs::msg::dds_::JointState_/{}",
                JOINT_STATE.hash
            )
        );
        for k in [id.node_token(), id.publisher_token(3, &STATUS_TOPIC)] {
            assert!(zenoh::key_expr::KeyExpr::try_from(k.clone()).is_ok(), "{k}");
        }
    }

    #[test]
    fn gids_are_xxh3_128_of_the_token_little_endian() {
        // Values of the reference implementation (Python `xxhash`,
        // xxh3_128_intdigest, the C library rmw_zenoh's
        // simplified_xxhash3 is cut from), as (high << 64) | low.
        let cases: [(&[u8], u128); 5] = [
            (b"", 0x99aa06d3014798d86001c324468d497f),
            (b"a", 0xa96faf705af16834e6c632b61e964e1f),
            (
                b"@ros2_lv/0/abc/0/0/NN/%/%/apprentice",
                0x7ee7cdab5ce4ab47a1bb958df9352143,
            ),
            (&[b'z'; 241], 0xbf2133f5b80f3682c9b6e99de4449036),
            (&[b'q'; 1500], 0x2d8e6a72a0176d3a52fe1f855e6f03fa),
        ];
        for (input, want) in cases {
            let got = twox_hash::XxHash3_128::oneshot(input);
            assert_eq!(got, want, "{} bytes", input.len());
        }
        let g = gid("@ros2_lv/0/abc/0/0/NN/%/%/apprentice");
        // low64 = 0xa1bb958df9352143 first, little-endian.
        assert_eq!(&g[..8], &0xa1bb958df9352143u64.to_le_bytes());
        assert_eq!(&g[8..], &0x7ee7cdab5ce4ab47u64.to_le_bytes());
    }

    #[test]
    fn the_attachment_is_rmw_zenohs_33_bytes() {
        let gid: [u8; 16] = core::array::from_fn(|i| i as u8);
        let a = attachment(5, -2, &gid);
        // zenoh.ext.z_serialize((Int64(5), Int64(-2), [UInt8(i) for i in range(16)])).
        let want = "0500000000000000feffffffffffffff10000102030405060708090a0b0c0d0e0f";
        let got: String = a.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn section_values_are_checked_with_their_key() {
        let ok = Ros2Section {
            enabled: true,
            ..Ros2Section::default()
        };
        ok.check("f.toml").unwrap();
        let cases: [(Ros2Section, &str); 9] = [
            (
                Ros2Section {
                    domain_id: 233,
                    ..ok.clone()
                },
                "ros2.domain_id",
            ),
            (
                Ros2Section {
                    node_name: "9lives".into(),
                    ..ok.clone()
                },
                "ros2.node_name",
            ),
            (
                Ros2Section {
                    node_name: "a/b".into(),
                    ..ok.clone()
                },
                "ros2.node_name",
            ),
            (
                Ros2Section {
                    namespace: "robot".into(),
                    ..ok.clone()
                },
                "ros2.namespace",
            ),
            (
                Ros2Section {
                    namespace: "/robot/".into(),
                    ..ok.clone()
                },
                "ros2.namespace",
            ),
            (
                Ros2Section {
                    tf_decimation: 0,
                    ..ok.clone()
                },
                "ros2.tf_decimation",
            ),
            (
                Ros2Section {
                    flange_frame: "/tool0".into(),
                    ..ok.clone()
                },
                "ros2.flange_frame",
            ),
            (
                Ros2Section {
                    stamps: "ros".into(),
                    ..ok.clone()
                },
                "ros2.stamps",
            ),
            (
                Ros2Section {
                    robot: "/nonexistent/robot.urdf".into(),
                    ..ok.clone()
                },
                "ros2.robot",
            ),
        ];
        for (section, key) in cases {
            let e = section.check("f.toml").unwrap_err().to_string();
            assert!(e.starts_with("f.toml: ") && e.contains(key), "{e}");
        }
        // Disabled: the robot is not loaded.
        Ros2Section {
            robot: "/nonexistent/robot.urdf".into(),
            ..Ros2Section::default()
        }
        .check("f.toml")
        .unwrap();
        assert!(is_namespace("/a_1/b2"));
        assert!(is_frame("panda_link0") && is_frame("arm/tool0") && !is_frame("a b"));
    }

    #[test]
    fn the_embedded_robot_config_has_the_section_off_with_the_defaults() {
        use crate::{LinkConfig, REMOTE_TOML, ROBOT_TOML};
        let robot = LinkConfig::parse(ROBOT_TOML, "robot").unwrap();
        assert_eq!(robot.ros2, Ros2Section::default());
        assert!(
            !LinkConfig::parse(REMOTE_TOML, "remote")
                .unwrap()
                .ros2
                .enabled
        );
        let base = "[zenoh]\nmode = \"peer\"\n[services]\n[ros2]\nenabled = true\n";
        let e = LinkConfig::parse(&format!("{base}node_name = \"x-y\"\n"), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml: ros2.node_name = x-y"), "{e}");
        let e = LinkConfig::parse(&format!("{base}domainid = 1\n"), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml: ") && e.contains("domainid"), "{e}");
        let cfg = LinkConfig::parse(&format!("{base}domain_id = 5\n"), "f.toml").unwrap();
        assert_eq!((cfg.ros2.domain_id, cfg.ros2.tf_decimation), (5, 5));
    }

    #[test]
    fn the_status_levels_follow_the_mode_and_the_flags() {
        use shm_schemas::safety_flags as f;
        let mut s = DaemonStatus {
            mode: DaemonMode::Tracking as u32,
            joint_count: 7,
            ik_cycles: 42,
            ..Default::default()
        };
        let d = diagnostic_status(&s, "panda");
        assert_eq!(d.level, DiagnosticStatus::OK);
        assert_eq!(d.message, "mode tracking");
        assert_eq!(
            (d.name.as_str(), d.hardware_id.as_str()),
            (STATUS_NAME, "panda")
        );
        assert!(d.values.contains(&("ik_cycles".into(), "42".into())));
        assert!(d.values.contains(&("mode_name".into(), "tracking".into())));
        let q = d
            .values
            .iter()
            .find(|(k, _)| k == "q_measured_rad")
            .unwrap();
        assert_eq!(q.1, "[0,0,0,0,0,0,0]");
        s.safety_flags = f::SPEED_SCALED;
        assert_eq!(diagnostic_status(&s, "p").level, DiagnosticStatus::OK);
        s.safety_flags |= f::SEPARATION_STOP;
        let d = diagnostic_status(&s, "p");
        assert_eq!(d.level, DiagnosticStatus::WARN);
        assert_eq!(d.message, "mode tracking; separation_stop, speed_scaled");
        s.safety_flags = f::ESTOP_LATCHED;
        assert_eq!(diagnostic_status(&s, "p").level, DiagnosticStatus::ERROR);
        s.safety_flags = 0;
        s.mode = DaemonMode::Hold as u32;
        assert_eq!(diagnostic_status(&s, "p").level, DiagnosticStatus::WARN);
        s.mode = 99;
        s.joint_count = 1000;
        let d = diagnostic_status(&s, "p");
        assert_eq!(d.level, DiagnosticStatus::ERROR);
        assert!(d.message.starts_with("mode unknown(99)"));
    }
}
