//! The ROS 2 format of a recording (`apprentice-recorder --format ros2`):
//! an MCAP file a ROS 2 tool reads as a rosbag2 (`ros2 bag info / play
//! FILE.mcap`, rosbags, Foxglove, PlotJuggler).
//!
//! The file is what rosbag2's MCAP storage plugin writes: header profile
//! `ros2`; every channel has message encoding `cdr` (little-endian plain
//! CDR, [`cdr`]) and a schema with encoding `ros2msg`, named by the ROS 2
//! type (`sensor_msgs/msg/JointState`), whose data is the full message
//! definition with its dependencies ([`msgdefs`]); each channel's metadata
//! holds `offered_qos_profiles` (the QoS a player offers: reliable,
//! volatile, keep last [`QOS_DEPTH`], in the integer form rosbag2 of Humble
//! writes and later distributions read) and `topic_type_hash` (the
//! type's RIHS01 hash, as Iron and later record it); a metadata record
//! `rosbag2` holds `ROS_DISTRO` ([`ROS_DISTRO`]: the distribution whose
//! interface definitions the schemas are). The file holds only such
//! channels (rosbag2 readers refuse other encodings), so it cannot be
//! replayed onto the Apprentice bus; record the default format for that
//! (two recorders may run side by side).
//!
//! Topics, from the services that have a ROS 2 message ([`ROS2_SERVICES`]):
//!
//! | topic | type | from |
//! | --- | --- | --- |
//! | `/joint_states` | `sensor_msgs/msg/JointState` | `apprentice/joint_state`: names from the robot model (`panda_joint1`..), position, velocity, effort |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | `apprentice/joint_state`: the links' transforms by FK, parent = previous link (the base `panda_link0` first) |
//! | `/apprentice/joint_command` | `sensor_msgs/msg/JointState` | `apprentice/joint_command`: position, feed-forward velocity, no effort |
//! | `/apprentice/task_setpoint` | `geometry_msgs/msg/PoseStamped` | `apprentice/task_setpoint`: the flange setpoint in the base frame |
//! | `/apprentice/status` | `diagnostic_msgs/msg/DiagnosticArray` | `apprentice/status`: one `DiagnosticStatus` (level from the mode and safety flags, every field as a key/value) |
//!
//! Times: `header.stamp` is the sample's `stamp_ns` as a ROS time, on
//! CLOCK_MONOTONIC of the robot host (the clock of every bus stamp: seconds
//! since boot, not since 1970) by default, or moved to the wall clock by
//! the offset measured at start (`--ros2-stamps wall`, so the stamps share
//! the clock of the log times a `ros2 bag play --clock` publishes on
//! `/clock`). An MCAP message's `log_time` is the receive time on the wall
//! clock (ns since the Unix epoch, as rosbag2 records the receive time),
//! and its `publish_time` the same value (as rosbag2 of Humble writes it).

pub mod cdr;
pub mod msgdefs;

use apprentice_daemon::robot::{JointVector, pose_to_arrays};
use shm_schemas::{DaemonMode, DaemonStatus, JointCommand, JointState, TaskSetpoint, safety_flags};

use crate::catalog::Service;
use crate::foxglove::{self, RobotInfo, ViewError};
use crate::layout::{self, ReprC, bytes_of};
use crate::record::Sample;

use cdr::{DiagnosticArray, DiagnosticStatus, Header, PoseStamped, Time, TransformStamped};

/// MCAP header profile of a rosbag2 file.
pub const PROFILE: &str = "ros2";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// Schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The `ROS_DISTRO` of the `rosbag2` metadata record: the distribution
/// whose interface definitions the schemas are (identical in Jazzy and
/// Rolling for these types).
pub const ROS_DISTRO: &str = "humble";
/// Name of the rosbag2 metadata record.
pub const METADATA_NAME: &str = "rosbag2";
/// History depth of the offered QoS.
pub const QOS_DEPTH: u32 = 10;
/// `DiagnosticStatus.name` of the daemon's status.
pub const STATUS_NAME: &str = "apprentice_daemon";

/// The services that have a ROS 2 message (the default selection of
/// `--format ros2`).
pub const ROS2_SERVICES: [Service; 4] = [
    Service::JointState,
    Service::JointCommand,
    Service::TaskSetpoint,
    Service::Status,
];

/// A ROS 2 channel of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// `/joint_states`.
    JointStates,
    /// `/tf`.
    Tf,
    /// `/apprentice/joint_command`.
    JointCommand,
    /// `/apprentice/task_setpoint`.
    TaskSetpoint,
    /// `/apprentice/status`.
    Status,
}

impl Topic {
    /// Every topic, in channel order.
    pub const ALL: [Topic; 5] = [
        Topic::JointStates,
        Topic::Tf,
        Topic::JointCommand,
        Topic::TaskSetpoint,
        Topic::Status,
    ];

    /// The ROS 2 topic name.
    pub fn name(self) -> &'static str {
        match self {
            Self::JointStates => "/joint_states",
            Self::Tf => "/tf",
            Self::JointCommand => "/apprentice/joint_command",
            Self::TaskSetpoint => "/apprentice/task_setpoint",
            Self::Status => "/apprentice/status",
        }
    }

    /// The ROS 2 type name (the schema name).
    pub fn type_name(self) -> &'static str {
        match self {
            Self::JointStates | Self::JointCommand => "sensor_msgs/msg/JointState",
            Self::Tf => "tf2_msgs/msg/TFMessage",
            Self::TaskSetpoint => "geometry_msgs/msg/PoseStamped",
            Self::Status => "diagnostic_msgs/msg/DiagnosticArray",
        }
    }

    /// The service its messages come from.
    pub fn service(self) -> Service {
        match self {
            Self::JointStates | Self::Tf => Service::JointState,
            Self::JointCommand => Service::JointCommand,
            Self::TaskSetpoint => Service::TaskSetpoint,
            Self::Status => Service::Status,
        }
    }

    /// The topics of a service (empty: it has no ROS 2 message).
    pub fn of(service: Service) -> &'static [Topic] {
        match service {
            Service::JointState => &[Topic::JointStates, Topic::Tf],
            Service::JointCommand => &[Topic::JointCommand],
            Service::TaskSetpoint => &[Topic::TaskSetpoint],
            Service::Status => &[Topic::Status],
            _ => &[],
        }
    }
}

/// The RIHS01 type hash of a ROS 2 type (`topic_type_hash`), as rosbags'
/// `Typestore.hash_rihs01` computes it (the golden file of the unit test
/// holds rosbags' values).
pub fn type_hash(type_name: &str) -> Option<&'static str> {
    Some(match type_name {
        "sensor_msgs/msg/JointState" => {
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
        }
        "tf2_msgs/msg/TFMessage" => {
            "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
        }
        "diagnostic_msgs/msg/DiagnosticArray" => {
            "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e"
        }
        "geometry_msgs/msg/PoseStamped" => {
            "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        }
        _ => return None,
    })
}

/// `offered_qos_profiles` of every channel: one reliable, volatile,
/// keep-last publisher with the default (unset) deadline, lifespan and
/// liveliness lease, in the YAML rosbag2 writes (integer enums: history 1
/// keep_last, reliability 1 reliable, durability 2 volatile, liveliness 1
/// automatic).
pub fn offered_qos_profiles() -> String {
    format!(
        "- history: 1\n  depth: {QOS_DEPTH}\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
    )
}

/// Rewrites the time keys of the `apprentice.recorder` metadata record for
/// a rosbag2 (and adds `format`): `publish_time` is the log time there,
/// the stamps are in the ROS 2 headers, on the wall clock when `wall`.
pub fn describe_times(map: &mut std::collections::BTreeMap<String, String>, wall: bool) {
    let stamps = if wall {
        "header.stamp: the sample's stamp_ns (CLOCK_MONOTONIC of the robot host) + wall_minus_monotonic_ns, a wall-clock ROS time"
    } else {
        "header.stamp: the sample's stamp_ns, a ROS time on CLOCK_MONOTONIC of the robot host (seconds since boot)"
    };
    for (k, v) in [
        (
            "format",
            "ros2 (rosbag2: cdr / ros2msg channels)".to_owned(),
        ),
        (
            "time_clock",
            format!(
                "log_time: wall clock, ns since the Unix epoch (CLOCK_MONOTONIC receive time + wall_minus_monotonic_ns); {stamps}"
            ),
        ),
        (
            "publish_time",
            "equal to log_time (as rosbag2 writes it)".to_owned(),
        ),
        ("header_stamp", stamps.to_owned()),
    ] {
        map.insert(k.to_owned(), v);
    }
}

/// The services `patterns` select (as `--services` does, all when empty)
/// that have a ROS 2 message.
///
/// # Errors
/// A pattern that matches no service, or only services without a ROS 2
/// message: the reason.
pub fn select(patterns: &[String]) -> Result<Vec<Service>, String> {
    if patterns.is_empty() {
        return Ok(ROS2_SERVICES.to_vec());
    }
    let names = || {
        ROS2_SERVICES
            .iter()
            .map(|s| s.service_name())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut out = Vec::new();
    for p in patterns {
        let hits = crate::catalog::select(std::slice::from_ref(p)).map_err(|e| e.to_string())?;
        let with: Vec<Service> = hits
            .into_iter()
            .filter(|s| !Topic::of(*s).is_empty())
            .collect();
        if with.is_empty() {
            return Err(format!(
                "--services {p:?} matches no service with a ROS 2 message (--format ros2 records {})",
                names()
            ));
        }
        out.extend(with);
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// A ROS time from a stamp (ns) moved by `offset_ns`.
///
/// # Errors
/// [`ViewError::StampRange`] when the moved stamp is negative or its
/// seconds do not fit a ROS time's `int32`.
pub fn ros_time(stamp_ns: u64, offset_ns: i64) -> Result<Time, ViewError> {
    let err = ViewError::StampRange {
        stamp_ns,
        offset_ns,
    };
    let t = stamp_ns.checked_add_signed(offset_ns).ok_or(err.clone())?;
    let sec = i32::try_from(t / 1_000_000_000).map_err(|_| err)?;
    Ok(Time {
        sec,
        nanosec: (t % 1_000_000_000) as u32,
    })
}

fn header(stamp_ns: u64, offset_ns: i64, frame_id: &str) -> Result<Header, ViewError> {
    Ok(Header {
        stamp: ros_time(stamp_ns, offset_ns)?,
        frame_id: frame_id.to_owned(),
    })
}

/// `sensor_msgs/msg/JointState` of a measured joint state (frame id empty,
/// as `joint_state_publisher` leaves it).
///
/// # Errors
/// A bad joint count or a stamp beyond a ROS time.
pub fn joint_states(
    s: &JointState,
    robot: &RobotInfo,
    offset_ns: i64,
) -> Result<cdr::JointState, ViewError> {
    let n = foxglove::joint_count(s.joint_count)?;
    Ok(cdr::JointState {
        header: header(s.stamp_ns, offset_ns, "")?,
        name: (0..n).map(|i| robot.joint_name(i, n)).collect(),
        position: s.q_rad[..n].to_vec(),
        velocity: s.qd_rad_s[..n].to_vec(),
        effort: s.tau_nm[..n].to_vec(),
    })
}

/// `sensor_msgs/msg/JointState` of a joint command: position and
/// feed-forward velocity, no effort.
///
/// # Errors
/// A bad joint count or a stamp beyond a ROS time.
pub fn joint_command(
    c: &JointCommand,
    robot: &RobotInfo,
    offset_ns: i64,
) -> Result<cdr::JointState, ViewError> {
    let n = foxglove::joint_count(c.joint_count)?;
    Ok(cdr::JointState {
        header: header(c.stamp_ns, offset_ns, "")?,
        name: (0..n).map(|i| robot.joint_name(i, n)).collect(),
        position: c.q_rad[..n].to_vec(),
        velocity: c.qd_ff_rad_s[..n].to_vec(),
        effort: Vec::new(),
    })
}

/// The links' transforms of a measured joint state (FK), parent to child.
///
/// # Errors
/// A joint count other than the robot's, non-finite positions (tf2 refuses
/// NaN transforms) or a stamp beyond a ROS time.
pub fn link_transforms(
    s: &JointState,
    robot: &RobotInfo,
    offset_ns: i64,
) -> Result<Vec<TransformStamped>, ViewError> {
    let n = foxglove::joint_count(s.joint_count)?;
    if n != robot.model.joint_count() {
        return Err(ViewError::JointCount {
            joint_count: s.joint_count,
        });
    }
    foxglove::finite("q_rad", &s.q_rad[..n])?;
    let stamp = ros_time(s.stamp_ns, offset_ns)?;
    let mut q = JointVector::zeros();
    for i in 0..n {
        q[i] = s.q_rad[i];
    }
    Ok(robot
        .link_transforms(&q)
        .iter()
        .map(|(parent, child, t)| {
            let (p, r) = pose_to_arrays(t);
            TransformStamped {
                header: Header {
                    stamp,
                    frame_id: parent.clone(),
                },
                child_frame_id: child.clone(),
                translation: p,
                rotation: r,
            }
        })
        .collect())
}

/// `geometry_msgs/msg/PoseStamped` of a task-space setpoint (base frame).
///
/// # Errors
/// Non-finite values, a zero quaternion or a stamp beyond a ROS time.
pub fn setpoint(
    s: &TaskSetpoint,
    robot: &RobotInfo,
    offset_ns: i64,
) -> Result<PoseStamped, ViewError> {
    foxglove::finite("base_p_ee_m", &s.base_p_ee_m)?;
    let q = foxglove::unit_quat("base_quat_ee_xyzw", s.base_quat_ee_xyzw)?;
    Ok(PoseStamped {
        header: header(s.stamp_ns, offset_ns, robot.base_frame())?,
        position: s.base_p_ee_m,
        orientation: q,
    })
}

/// Flags that make the status an `ERROR`.
const ERROR_FLAGS: u32 = safety_flags::ESTOP_LATCHED | safety_flags::FOLLOWING_ERROR;
/// Flags that make it a `WARN` (the rest, `speed_scaled` and
/// `simulation_relaxed`, are named in the message only).
const WARN_FLAGS: u32 = safety_flags::JOINT_STATE_STALE
    | safety_flags::SETPOINT_STALE
    | safety_flags::COMMAND_REJECTED
    | safety_flags::NO_RT_PRIORITY
    | safety_flags::BAD_PEER_SAMPLE
    | safety_flags::PERCEPTION_STALE
    | safety_flags::SEPARATION_STOP;

/// `diagnostic_msgs/msg/DiagnosticArray` of a daemon status: one
/// `DiagnosticStatus` named [`STATUS_NAME`], `hardware_id` the robot
/// model's name; level `ERROR` in e-stop or fault hold (or with
/// `estop_latched` / `following_error`), `WARN` while starting or holding
/// (or with a stale input, a refused command, no RT priority, a bad peer
/// sample, stale perception or a separation stop), else `OK`; the message
/// names the mode and the set flags; the values are every field of the
/// status by its `shm_schemas` name, in layout order (arrays and nested
/// summaries as JSON), then `mode_name` and `safety_flag_names`.
///
/// # Errors
/// A stamp beyond a ROS time.
pub fn status(
    s: &DaemonStatus,
    robot: &RobotInfo,
    offset_ns: i64,
) -> Result<DiagnosticArray, ViewError> {
    let mode = DaemonMode::from_u32(s.mode);
    let mode_name = mode.map_or_else(|| format!("unknown({})", s.mode), |m| m.name().to_owned());
    let flags: Vec<&str> = safety_flags::NAMES
        .iter()
        .filter(|(bit, _)| s.safety_flags & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    let level = match mode {
        None | Some(DaemonMode::EStop | DaemonMode::FaultHold) => DiagnosticStatus::ERROR,
        _ if s.safety_flags & ERROR_FLAGS != 0 => DiagnosticStatus::ERROR,
        Some(DaemonMode::Starting | DaemonMode::Hold) => DiagnosticStatus::WARN,
        _ if s.safety_flags & WARN_FLAGS != 0 => DiagnosticStatus::WARN,
        _ => DiagnosticStatus::OK,
    };
    let mut message = format!("mode {mode_name}");
    if !flags.is_empty() {
        message.push_str("; ");
        message.push_str(&flags.join(", "));
    }
    let lay = DaemonStatus::layout();
    let fields = layout::decode_json(&lay, bytes_of(s));
    let mut values: Vec<(String, String)> =
        lay.fields
            .iter()
            .map(|f| {
                let v = fields
                    .as_ref()
                    .and_then(|o| o.get(f.name))
                    .map_or_else(String::new, |v| match v {
                        serde_json::Value::String(s) => s.clone(),
                        other => other.to_string(),
                    });
                (f.name.to_owned(), v)
            })
            .collect();
    values.push(("mode_name".to_owned(), mode_name));
    values.push(("safety_flag_names".to_owned(), flags.join(",")));
    Ok(DiagnosticArray {
        header: header(s.stamp_ns, offset_ns, "")?,
        status: vec![DiagnosticStatus {
            level,
            name: STATUS_NAME.to_owned(),
            message,
            hardware_id: robot.model.name.clone(),
            values,
        }],
    })
}

/// The ROS 2 messages of one sample, CDR-encoded, appended to `buf`: the
/// topic and the byte range of each (none for a service without a ROS 2
/// message).
///
/// # Errors
/// [`ViewError`] for a sample that cannot be converted (every message of
/// the sample is converted before any is encoded: then nothing was
/// appended).
pub fn messages(
    s: &Sample,
    robot: &RobotInfo,
    offset_ns: i64,
    buf: &mut Vec<u8>,
) -> Result<Vec<(Topic, std::ops::Range<usize>)>, ViewError> {
    let mut out = Vec::new();
    let mut push = |topic: Topic, buf: &mut Vec<u8>, f: &dyn Fn(&mut Vec<u8>)| {
        let start = buf.len();
        f(buf);
        out.push((topic, start..buf.len()));
    };
    match s {
        Sample::JointState(v) => {
            let js = joint_states(v, robot, offset_ns)?;
            let tf = link_transforms(v, robot, offset_ns)?;
            push(Topic::JointStates, buf, &|b| cdr::joint_state(b, &js));
            push(Topic::Tf, buf, &|b| cdr::tf_message(b, &tf));
        }
        Sample::JointCommand(v) => {
            let js = joint_command(v, robot, offset_ns)?;
            push(Topic::JointCommand, buf, &|b| cdr::joint_state(b, &js));
        }
        Sample::TaskSetpoint(v) => {
            let p = setpoint(v, robot, offset_ns)?;
            push(Topic::TaskSetpoint, buf, &|b| cdr::pose_stamped(b, &p));
        }
        Sample::Status(v) => {
            let d = status(v, robot, offset_ns)?;
            push(Topic::Status, buf, &|b| cdr::diagnostic_array(b, &d));
        }
        _ => {}
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    const GOLDEN: &str = include_str!("../../tests/data/ros2_cdr_golden.json");

    fn panda() -> RobotInfo {
        foxglove::load_robot("panda").unwrap().info
    }

    #[test]
    fn type_hashes_and_definitions_match_the_golden_file() {
        let golden: Value = serde_json::from_str(GOLDEN).unwrap();
        for t in Topic::ALL {
            let ty = t.type_name();
            assert_eq!(
                Some(golden["type_hashes"][ty].as_str().unwrap()),
                type_hash(ty),
                "{ty}"
            );
            assert!(msgdefs::full_text(ty).is_some(), "{ty}");
        }
    }

    #[test]
    fn selection_keeps_the_services_with_a_ros2_message() {
        let sel = |v: &[&str]| select(&v.iter().map(|x| x.to_string()).collect::<Vec<_>>());
        assert_eq!(sel(&[]).unwrap(), ROS2_SERVICES);
        assert_eq!(sel(&["*"]).unwrap(), ROS2_SERVICES);
        assert_eq!(
            sel(&["joint_*"]).unwrap(),
            [Service::JointState, Service::JointCommand]
        );
        let e = sel(&["camera/top"]).unwrap_err();
        assert!(e.contains("no service with a ROS 2 message"), "{e}");
        assert!(sel(&["nothing"]).unwrap_err().contains("nothing"));
        for s in ROS2_SERVICES {
            assert!(!Topic::of(s).is_empty());
        }
        for t in Topic::ALL {
            assert!(Topic::of(t.service()).contains(&t));
        }
    }

    #[test]
    fn ros_times_split_the_stamp_and_refuse_what_int32_cannot_hold() {
        assert_eq!(
            ros_time(12_345_678_901, 0).unwrap(),
            Time {
                sec: 12,
                nanosec: 345_678_901
            }
        );
        assert_eq!(ros_time(1_500_000_000, -1_000_000_000).unwrap().sec, 0);
        assert!(ros_time(1, -2).is_err());
        assert!(ros_time(u64::MAX, 0).is_err());
        assert!(ros_time(u64::MAX, i64::MAX).is_err());
        assert!(ros_time((i32::MAX as u64 + 1) * 1_000_000_000, 0).is_err());
    }

    #[test]
    fn joint_states_name_the_panda_joints_and_tf_chains_the_links() {
        let robot = panda();
        let mut s = JointState {
            stamp_ns: 5_000_000_007,
            joint_count: 7,
            ..Default::default()
        };
        s.q_rad[..7].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD[..7]);
        let js = joint_states(&s, &robot, 0).unwrap();
        assert_eq!(js.name[0], "panda_joint1");
        assert_eq!(js.name[6], "panda_joint7");
        assert_eq!(js.header.stamp, Time { sec: 5, nanosec: 7 });
        let tf = link_transforms(&s, &robot, 0).unwrap();
        assert_eq!(tf[0].header.frame_id, "panda_link0");
        assert_eq!(tf[0].child_frame_id, "panda_link1");
        for w in tf.windows(2) {
            assert_eq!(w[1].header.frame_id, w[0].child_frame_id);
        }
        s.joint_count = 0;
        assert!(joint_states(&s, &robot, 0).is_err());
        s.joint_count = 7;
        s.q_rad[2] = f64::NAN;
        assert!(link_transforms(&s, &robot, 0).is_err());
        // NaN is a valid float64 on /joint_states.
        assert!(joint_states(&s, &robot, 0).is_ok());
    }

    #[test]
    fn status_levels_follow_the_mode_and_the_flags() {
        let robot = panda();
        let mut s = DaemonStatus {
            mode: DaemonMode::Tracking as u32,
            ik_cycles: 42,
            ..Default::default()
        };
        let d = status(&s, &robot, 0).unwrap();
        let st = &d.status[0];
        assert_eq!(st.level, DiagnosticStatus::OK);
        assert_eq!(st.message, "mode tracking");
        assert_eq!(st.hardware_id, robot.model.name);
        assert_eq!(st.values[0].0, "stamp_ns");
        assert!(st.values.contains(&("ik_cycles".into(), "42".into())));
        s.safety_flags = safety_flags::SPEED_SCALED;
        assert_eq!(status(&s, &robot, 0).unwrap().status[0].level, 0);
        s.safety_flags |= safety_flags::SEPARATION_STOP;
        let d = status(&s, &robot, 0).unwrap();
        assert_eq!(d.status[0].level, DiagnosticStatus::WARN);
        assert_eq!(
            d.status[0].message,
            "mode tracking; separation_stop, speed_scaled"
        );
        s.mode = DaemonMode::EStop as u32;
        assert_eq!(
            status(&s, &robot, 0).unwrap().status[0].level,
            DiagnosticStatus::ERROR
        );
        s.mode = 99;
        let d = status(&s, &robot, 0).unwrap();
        assert_eq!(d.status[0].level, DiagnosticStatus::ERROR);
        assert!(d.status[0].message.starts_with("mode unknown(99)"));
    }

    #[test]
    fn a_bad_sample_is_an_error_not_a_panic() {
        let robot = panda();
        let mut buf = Vec::new();
        let bad = Sample::JointState(JointState {
            joint_count: 99,
            ..Default::default()
        });
        assert!(messages(&bad, &robot, 0, &mut buf).is_err());
        let sp = Sample::TaskSetpoint(TaskSetpoint {
            base_quat_ee_xyzw: [0.0; 4],
            ..Default::default()
        });
        assert!(messages(&sp, &robot, 0, &mut buf).is_err());
        let late = Sample::Status(Box::new(DaemonStatus {
            stamp_ns: u64::MAX,
            ..Default::default()
        }));
        assert!(messages(&late, &robot, 0, &mut buf).is_err());
        assert!(buf.is_empty());
    }
}
