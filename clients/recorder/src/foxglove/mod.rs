//! The Foxglove views: JSON schemas (schema encoding `jsonschema`) of the
//! Foxglove well-known messages the recorder writes (`schemas.rs`), and the
//! pure conversions from bus payloads to them (here).
//!
//! The schemas follow Foxglove's published definitions field for field
//! (`foxglove.JointStates`, `foxglove.PoseInFrame`,
//! `foxglove.FrameTransforms`, `foxglove.SceneUpdate`, `foxglove.RawImage`,
//! `foxglove.CameraCalibration`): times are `{sec, nsec}`, bytes are base64
//! strings, enums are integers. Beyond Foxglove's own files they list the
//! fields the recorder always writes under `required`, so a reader can check
//! every message against its schema ([`crate::check`]).
//!
//! Times: every `timestamp` is the sample's own `stamp_ns`
//! (CLOCK_MONOTONIC), the same value as the MCAP publish time.
//!
//! Frames: `frame_id` is the robot's base link (the URDF root,
//! `panda_link0`); link frames are named after the URDF links; the camera's
//! optical frame is [`CAMERA_FRAME`] (OpenCV convention, as Foxglove
//! expects).

use apprentice_daemon::robot::{
    JointKind, JointVector, PANDA_URDF, RobotError, RobotModel, UR5_URDF, pose_to_arrays,
};
use apprentice_sim_world::config::{ObjectShape, WorldConfig};
use base64::Engine;
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion};
use serde_json::{Value, json};
use shm_schemas::{
    CameraFrameHeader, ENCODING_RGB8, GraspDemonstration, GraspOutcome, GraspResult, JointCommand,
    JointState, MAX_DEMO_SAMPLES, MAX_JOINTS, MAX_MODEL_POINTS, MAX_OBSTACLES, MAX_PATH_POSES,
    MAX_PLAN_POINTS, MAX_TRACKED_OBSTACLES, MpcPlan, ObstacleTracks, PosePath, TaskModel,
    TaskSetpoint, WorldTruth,
};

mod schemas;

pub use schemas::{GRASP_OUTCOME_SCHEMA_NAME, schema, stats_schema};

/// MCAP message encoding of the Foxglove views.
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP schema encoding of the Foxglove views.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Frame id of the top camera's optical frame.
pub const CAMERA_FRAME: &str = "camera_top";
/// Schema name of the recorder's own statistics channel.
pub const STATS_SCHEMA_NAME: &str = "apprentice.RecorderStats";
/// Topic of the recorder's own statistics channel.
pub const STATS_TOPIC: &str = "/recorder/stats";

/// A sample that cannot be shown in a Foxglove view (its exact channel
/// still records it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ViewError {
    /// `joint_count` is 0 or above [`MAX_JOINTS`].
    #[error("joint_count {joint_count} is not 1..={MAX_JOINTS}")]
    JointCount {
        /// The value in the sample.
        joint_count: u32,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A quaternion of (near) zero length.
    #[error("{field} is not a rotation (norm {norm})")]
    BadQuaternion {
        /// The field.
        field: &'static str,
        /// Its norm.
        norm: f64,
    },
    /// A camera encoding other than RGB8.
    #[error("camera encoding {encoding} is not RGB8 ({ENCODING_RGB8})")]
    CameraEncoding {
        /// The header's encoding.
        encoding: u32,
    },
    /// The camera header and the pixel payload disagree.
    #[error(
        "camera header says {width_px}x{height_px} px with {stride_bytes} bytes per row, but the payload has {payload_bytes} bytes"
    )]
    CameraSize {
        /// Header width, px.
        width_px: u32,
        /// Header height, px.
        height_px: u32,
        /// Header stride, bytes.
        stride_bytes: u32,
        /// Pixel payload size, bytes.
        payload_bytes: usize,
    },
    /// `point_count` of a task model outside 0..=[`MAX_MODEL_POINTS`].
    #[error("point_count {point_count} exceeds {MAX_MODEL_POINTS}")]
    PointCount {
        /// The value in the sample.
        point_count: u32,
    },
    /// `obstacle_count` of a world truth above [`MAX_OBSTACLES`].
    #[error("obstacle_count {obstacle_count} exceeds {MAX_OBSTACLES}")]
    ObstacleCount {
        /// The value in the sample.
        obstacle_count: u32,
    },
    /// `pose_count` of a pose path above [`MAX_PATH_POSES`].
    #[error("pose_count {pose_count} exceeds {MAX_PATH_POSES}")]
    PoseCount {
        /// The value in the sample.
        pose_count: u32,
    },
    /// `point_count` of an MPC plan above [`MAX_PLAN_POINTS`].
    #[error("point_count {point_count} exceeds {MAX_PLAN_POINTS}")]
    PlanPointCount {
        /// The value in the sample.
        point_count: u32,
    },
    /// `count` of obstacle tracks above [`MAX_TRACKED_OBSTACLES`].
    #[error("count {count} exceeds {MAX_TRACKED_OBSTACLES} tracks")]
    TrackCount {
        /// The value in the sample.
        count: u32,
    },
    /// A stamp (moved by an offset) outside a ROS 2 time (`int32`
    /// seconds since the clock's origin).
    #[error(
        "stamp {stamp_ns} ns (moved by {offset_ns} ns) is outside a ROS 2 time (int32 seconds)"
    )]
    StampRange {
        /// The sample's stamp, ns.
        stamp_ns: u64,
        /// The offset added, ns.
        offset_ns: i64,
    },
    /// `sample_count` of a demonstration above [`MAX_DEMO_SAMPLES`].
    #[error("sample_count {sample_count} exceeds {MAX_DEMO_SAMPLES}")]
    SampleCount {
        /// The value in the sample.
        sample_count: u32,
    },
}

// ---------------------------------------------------------------------------
// Conversions
// ---------------------------------------------------------------------------

/// `{sec, nsec}` of a CLOCK_MONOTONIC time, ns.
pub fn time(stamp_ns: u64) -> Value {
    json!({"sec": stamp_ns / 1_000_000_000, "nsec": stamp_ns % 1_000_000_000})
}

pub(crate) fn finite(field: &'static str, values: &[f64]) -> Result<(), ViewError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ViewError::NonFinite { field })
    }
}

fn vec3(v: [f64; 3]) -> Value {
    json!({"x": v[0], "y": v[1], "z": v[2]})
}

fn quat(q: [f64; 4]) -> Value {
    json!({"x": q[0], "y": q[1], "z": q[2], "w": q[3]})
}

fn pose(p: [f64; 3], q: [f64; 4]) -> Value {
    json!({"position": vec3(p), "orientation": quat(q)})
}

fn identity_pose() -> Value {
    pose([0.0; 3], [0.0, 0.0, 0.0, 1.0])
}

fn color(rgb: [u8; 3], a: f64) -> Value {
    json!({"r": rgb[0] as f64 / 255.0, "g": rgb[1] as f64 / 255.0, "b": rgb[2] as f64 / 255.0, "a": a})
}

/// A normalised quaternion, or an error naming the field.
pub(crate) fn unit_quat(field: &'static str, q: [f64; 4]) -> Result<[f64; 4], ViewError> {
    finite(field, &q)?;
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm < 1e-9 {
        return Err(ViewError::BadQuaternion { field, norm });
    }
    Ok(q.map(|v| v / norm))
}

pub(crate) fn joint_count(n: u32) -> Result<usize, ViewError> {
    let k = n as usize;
    if (1..=MAX_JOINTS).contains(&k) {
        Ok(k)
    } else {
        Err(ViewError::JointCount { joint_count: n })
    }
}

/// The robot the joint samples belong to: its model and the URDF link
/// names of the chain.
#[derive(Debug, Clone)]
pub struct RobotInfo {
    /// The kinematic model (FK).
    pub model: RobotModel,
    /// Child link of each movable joint, base to tip.
    pub link_names: Vec<String>,
}

/// A URDF whose joints could not be matched to link names.
#[derive(Debug, thiserror::Error)]
pub enum RobotInfoError {
    /// The URDF does not parse.
    #[error("the robot URDF does not parse: {0}")]
    Urdf(String),
    /// A movable joint of the model is missing in the URDF.
    #[error("joint {joint} of the robot model is not in the URDF")]
    MissingJoint {
        /// The joint name.
        joint: String,
    },
}

impl RobotInfo {
    /// The model and, from the URDF text it was built from, the link names.
    ///
    /// # Errors
    /// [`RobotInfoError`] when the URDF does not parse or lacks a joint.
    pub fn new(model: RobotModel, urdf: &str) -> Result<Self, RobotInfoError> {
        let robot =
            urdf_rs::read_from_string(urdf).map_err(|e| RobotInfoError::Urdf(e.to_string()))?;
        let link_names = model
            .joint_names
            .iter()
            .map(|j| {
                robot
                    .joints
                    .iter()
                    .find(|u| &u.name == j)
                    .map(|u| u.child.link.clone())
                    .ok_or_else(|| RobotInfoError::MissingJoint { joint: j.clone() })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { model, link_names })
    }

    /// The base frame id.
    pub fn base_frame(&self) -> &str {
        &self.model.base_link
    }

    /// The name of joint `i` of a sample with `n` joints: the model's when
    /// `n` is its joint count, else `joint1`, `joint2`, ...
    pub fn joint_name(&self, i: usize, n: usize) -> String {
        if n == self.model.joint_count() {
            self.model.joint_names[i].clone()
        } else {
            format!("joint{}", i + 1)
        }
    }

    /// Parent -> child transforms of the chain at `q`: one per movable joint
    /// (parent = the previous joint's child link, or the base) and, when
    /// the flange is a link of its own, the flange.
    pub fn link_transforms(&self, q: &JointVector) -> Vec<(String, String, Isometry3<f64>)> {
        let m = &self.model;
        let mut out = Vec::with_capacity(m.joint_count() + 1);
        let mut parent = m.base_link.clone();
        for i in 0..m.joint_count() {
            let (Some(origin), Some(axis)) = (m.joint_origin(i), m.joint_axis(i)) else {
                break;
            };
            let motion = match m.joint_kinds()[i] {
                JointKind::Revolute => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis), q[i]),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(axis * q[i]),
                    UnitQuaternion::identity(),
                ),
            };
            let child = self.link_names[i].clone();
            out.push((parent, child.clone(), origin * motion));
            parent = child;
        }
        if parent != m.flange_link {
            out.push((parent, m.flange_link.clone(), *m.tip_offset()));
        }
        out
    }
}

/// A robot model with the URDF text it came from.
#[derive(Debug)]
pub struct RobotFiles {
    /// The model and its link names.
    pub info: RobotInfo,
    /// A file name for the URDF (`panda.urdf`, or the given file's name).
    pub urdf_name: String,
    /// The URDF text.
    pub urdf: String,
}

/// Why [`load_robot`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadRobotError {
    /// The model does not load.
    #[error(transparent)]
    Model(#[from] RobotError),
    /// The URDF file cannot be read.
    #[error("cannot read the URDF {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The URDF's links do not match the model.
    #[error(transparent)]
    Links(#[from] RobotInfoError),
}

/// The robot of a `--robot` argument: `panda`, `ur5` (the embedded URDFs)
/// or a URDF path.
///
/// # Errors
/// [`LoadRobotError`] naming what failed.
pub fn load_robot(spec: &str) -> Result<RobotFiles, LoadRobotError> {
    let model = RobotModel::load(spec)?;
    let (urdf_name, urdf) = match spec {
        "panda" => ("panda.urdf".to_owned(), PANDA_URDF.to_owned()),
        "ur5" => ("ur5.urdf".to_owned(), UR5_URDF.to_owned()),
        path => {
            let p = std::path::Path::new(path);
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "robot.urdf".to_owned());
            let text = std::fs::read_to_string(p).map_err(|source| LoadRobotError::Read {
                path: path.to_owned(),
                source,
            })?;
            (name, text)
        }
    };
    let info = RobotInfo::new(model, &urdf)?;
    Ok(RobotFiles {
        info,
        urdf_name,
        urdf,
    })
}

fn transform_json(stamp_ns: u64, parent: &str, child: &str, t: &Isometry3<f64>) -> Value {
    let (p, q) = pose_to_arrays(t);
    json!({
        "timestamp": time(stamp_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vec3(p),
        "rotation": quat(q),
    })
}

/// `foxglove.JointStates` of a measured joint state (names from the robot
/// model when the joint count matches, else `joint1`..).
///
/// # Errors
/// A bad joint count or non-finite values.
pub fn measured_joints(s: &JointState, robot: &RobotInfo) -> Result<Value, ViewError> {
    let n = joint_count(s.joint_count)?;
    finite("q_rad", &s.q_rad[..n])?;
    finite("qd_rad_s", &s.qd_rad_s[..n])?;
    finite("tau_nm", &s.tau_nm[..n])?;
    let joints: Vec<Value> = (0..n)
        .map(|i| {
            json!({
                "name": robot.joint_name(i, n),
                "position": s.q_rad[i],
                "velocity": s.qd_rad_s[i],
                "effort": s.tau_nm[i],
            })
        })
        .collect();
    Ok(json!({"timestamp": time(s.stamp_ns), "joints": joints}))
}

/// `foxglove.JointStates` of a joint command (positions and feed-forward
/// velocities).
///
/// # Errors
/// A bad joint count or non-finite values.
pub fn commanded_joints(c: &JointCommand, robot: &RobotInfo) -> Result<Value, ViewError> {
    let n = joint_count(c.joint_count)?;
    finite("q_rad", &c.q_rad[..n])?;
    finite("qd_ff_rad_s", &c.qd_ff_rad_s[..n])?;
    let joints: Vec<Value> = (0..n)
        .map(|i| {
            json!({
                "name": robot.joint_name(i, n),
                "position": c.q_rad[i],
                "velocity": c.qd_ff_rad_s[i],
            })
        })
        .collect();
    Ok(json!({"timestamp": time(c.stamp_ns), "joints": joints}))
}

/// The FK views of a measured joint state: the flange
/// `foxglove.PoseInFrame` and the links' `foxglove.FrameTransforms`.
///
/// # Errors
/// A joint count other than the robot's, or non-finite positions.
pub fn fk_views(s: &JointState, robot: &RobotInfo) -> Result<(Value, Value), ViewError> {
    let n = joint_count(s.joint_count)?;
    if n != robot.model.joint_count() {
        return Err(ViewError::JointCount {
            joint_count: s.joint_count,
        });
    }
    finite("q_rad", &s.q_rad[..n])?;
    let mut q = JointVector::zeros();
    for i in 0..n {
        q[i] = s.q_rad[i];
    }
    let (p, o) = pose_to_arrays(&robot.model.fk(&q));
    let flange = json!({
        "timestamp": time(s.stamp_ns),
        "frame_id": robot.base_frame(),
        "pose": pose(p, o),
    });
    let transforms: Vec<Value> = robot
        .link_transforms(&q)
        .iter()
        .map(|(parent, child, t)| transform_json(s.stamp_ns, parent, child, t))
        .collect();
    Ok((flange, json!({"transforms": transforms})))
}

/// `foxglove.PoseInFrame` of a task-space setpoint.
///
/// # Errors
/// Non-finite values or a zero quaternion.
pub fn setpoint_pose(s: &TaskSetpoint, robot: &RobotInfo) -> Result<Value, ViewError> {
    finite("base_p_ee_m", &s.base_p_ee_m)?;
    let q = unit_quat("base_quat_ee_xyzw", s.base_quat_ee_xyzw)?;
    Ok(json!({
        "timestamp": time(s.stamp_ns),
        "frame_id": robot.base_frame(),
        "pose": pose(s.base_p_ee_m, q),
    }))
}

/// The camera views of one frame: `foxglove.RawImage`,
/// `foxglove.CameraCalibration` and the base -> camera
/// `foxglove.FrameTransforms`.
///
/// # Errors
/// A non-RGB8 encoding, a header whose size disagrees with the payload, or
/// a non-finite calibration or pose.
pub fn camera_views(
    h: &CameraFrameHeader,
    pixels: &[u8],
    robot: &RobotInfo,
) -> Result<(Value, Value, Value), ViewError> {
    if h.encoding != ENCODING_RGB8 {
        return Err(ViewError::CameraEncoding {
            encoding: h.encoding,
        });
    }
    let size_err = ViewError::CameraSize {
        width_px: h.width_px,
        height_px: h.height_px,
        stride_bytes: h.stride_bytes,
        payload_bytes: pixels.len(),
    };
    if h.width_px == 0
        || h.height_px == 0
        || (h.stride_bytes as u64) < 3 * h.width_px as u64
        || h.height_px as u64 * h.stride_bytes as u64 != pixels.len() as u64
    {
        return Err(size_err);
    }
    finite(
        "fx_px, fy_px, cx_px, cy_px",
        &[h.fx_px, h.fy_px, h.cx_px, h.cy_px],
    )?;
    finite("base_p_camera_m", &h.base_p_camera_m)?;
    let q = unit_quat("base_quat_camera_xyzw", h.base_quat_camera_xyzw)?;
    let t = time(h.stamp_ns);
    let image = json!({
        "timestamp": t,
        "frame_id": CAMERA_FRAME,
        "width": h.width_px,
        "height": h.height_px,
        "encoding": "rgb8",
        "step": h.stride_bytes,
        "data": base64::engine::general_purpose::STANDARD.encode(pixels),
    });
    let (fx, fy, cx, cy) = (h.fx_px, h.fy_px, h.cx_px, h.cy_px);
    let calibration = json!({
        "timestamp": t,
        "frame_id": CAMERA_FRAME,
        "width": h.width_px,
        "height": h.height_px,
        "distortion_model": "plumb_bob",
        "D": [0.0, 0.0, 0.0, 0.0, 0.0],
        "K": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    });
    let tf = json!({"transforms": [{
        "timestamp": t,
        "parent_frame_id": robot.base_frame(),
        "child_frame_id": CAMERA_FRAME,
        "translation": vec3(h.base_p_camera_m),
        "rotation": quat(q),
    }]});
    Ok((image, calibration, tf))
}

/// Dimensions and colours of the static scene, from the sim-world
/// configuration (the ground truth carries only positions).
#[derive(Debug, Clone)]
pub struct SceneInfo {
    /// Table extent: x min, x max, y min, y max, m; top at `table_z_m`.
    pub table_xy_m: [f64; 4],
    /// Table top height, m.
    pub table_z_m: f64,
    /// Table colour.
    pub table_rgb: [u8; 3],
    /// Object footprint (edge or diameter), m.
    pub object_size_m: f64,
    /// Object height, m.
    pub object_height_m: f64,
    /// Whether the object is a cylinder (else a box).
    pub object_cylinder: bool,
    /// Object colour.
    pub object_rgb: [u8; 3],
    /// Goal box outer size in x and y, m.
    pub goal_size_m: [f64; 2],
    /// Goal box wall height, m.
    pub goal_height_m: f64,
    /// Goal box colour.
    pub goal_rgb: [u8; 3],
    /// Flange contact sphere radius, m.
    pub flange_radius_m: f64,
    /// Name and colour per obstacle class id.
    pub classes: Vec<(String, [u8; 3])>,
}

impl SceneInfo {
    /// From a sim-world configuration.
    pub fn from_world(cfg: &WorldConfig) -> Self {
        Self {
            table_xy_m: [
                cfg.table.x_min_m,
                cfg.table.x_max_m,
                cfg.table.y_min_m,
                cfg.table.y_max_m,
            ],
            table_z_m: cfg.table.z_m,
            table_rgb: cfg.table.colour_rgb,
            object_size_m: cfg.object.size_m,
            object_height_m: cfg.object.height_m,
            object_cylinder: matches!(cfg.object.shape, ObjectShape::Cylinder),
            object_rgb: cfg.object.colour_rgb,
            goal_size_m: cfg.goal.size_m,
            goal_height_m: cfg.goal.height_m,
            goal_rgb: cfg.goal.colour_rgb,
            flange_radius_m: cfg.arm.flange_radius_m,
            classes: cfg
                .obstacle_class
                .iter()
                .map(|c| (c.name.clone(), c.colour_rgb))
                .collect(),
        }
    }
}

/// Table thickness drawn below the table top, m.
const TABLE_THICKNESS_M: f64 = 0.02;

fn entity(
    stamp_ns: u64,
    frame: &str,
    id: &str,
    metadata: Vec<Value>,
) -> serde_json::Map<String, Value> {
    let v = json!({
        "timestamp": time(stamp_ns),
        "frame_id": frame,
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false,
        "metadata": metadata,
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": [],
    });
    match v {
        Value::Object(m) => m,
        _ => serde_json::Map::new(),
    }
}

fn shape(center: [f64; 3], size: [f64; 3], rgb: [u8; 3], alpha: f64) -> Value {
    json!({
        "pose": pose(center, [0.0, 0.0, 0.0, 1.0]),
        "size": vec3(size),
        "color": color(rgb, alpha),
    })
}

fn cylinder(center: [f64; 3], size: [f64; 3], rgb: [u8; 3], alpha: f64) -> Value {
    let mut v = shape(center, size, rgb, alpha);
    if let Value::Object(m) = &mut v {
        m.insert("bottom_scale".into(), json!(1.0));
        m.insert("top_scale".into(), json!(1.0));
    }
    v
}

/// `foxglove.SceneUpdate` of the ground truth: the table, the object, the
/// goal box, the flange contact sphere and one cylinder per active
/// obstacle (inactive slots are deleted).
///
/// # Errors
/// Too many obstacles or non-finite positions.
pub fn scene(t: &WorldTruth, info: &SceneInfo, robot: &RobotInfo) -> Result<Value, ViewError> {
    if t.obstacle_count as usize > MAX_OBSTACLES {
        return Err(ViewError::ObstacleCount {
            obstacle_count: t.obstacle_count,
        });
    }
    finite("object_base_p_m", &t.object_base_p_m)?;
    finite("goal_base_p_m", &t.goal_base_p_m)?;
    finite("ee_base_p_m", &t.ee_base_p_m)?;
    let frame = robot.base_frame();
    let s = t.stamp_ns;
    let mut entities = Vec::new();
    let [x0, x1, y0, y1] = info.table_xy_m;
    let mut table = entity(s, frame, "table", vec![]);
    table.insert(
        "cubes".into(),
        json!([shape(
            [
                0.5 * (x0 + x1),
                0.5 * (y0 + y1),
                info.table_z_m - 0.5 * TABLE_THICKNESS_M
            ],
            [x1 - x0, y1 - y0, TABLE_THICKNESS_M],
            info.table_rgb,
            1.0
        )]),
    );
    entities.push(Value::Object(table));
    let o = t.object_base_p_m;
    let (d, h) = (info.object_size_m, info.object_height_m);
    let mut object = entity(s, frame, "object", vec![]);
    let centre = [o[0], o[1], o[2] + 0.5 * h];
    if info.object_cylinder {
        object.insert(
            "cylinders".into(),
            json!([cylinder(centre, [d, d, h], info.object_rgb, 1.0)]),
        );
    } else {
        object.insert(
            "cubes".into(),
            json!([shape(centre, [d, d, h], info.object_rgb, 1.0)]),
        );
    }
    entities.push(Value::Object(object));
    let g = t.goal_base_p_m;
    let mut goal = entity(s, frame, "goal", vec![]);
    goal.insert(
        "cubes".into(),
        json!([shape(
            [g[0], g[1], g[2] + 0.5 * info.goal_height_m],
            [info.goal_size_m[0], info.goal_size_m[1], info.goal_height_m],
            info.goal_rgb,
            0.4
        )]),
    );
    entities.push(Value::Object(goal));
    let mut flange = entity(s, frame, "flange_contact", vec![]);
    let r2 = 2.0 * info.flange_radius_m;
    flange.insert(
        "spheres".into(),
        json!([shape(t.ee_base_p_m, [r2, r2, r2], [128, 128, 128], 0.5)]),
    );
    entities.push(Value::Object(flange));
    let mut deletions = Vec::new();
    for (i, ob) in t.obstacles.iter().enumerate() {
        let id = format!("obstacle/{i}");
        let active = i < t.obstacle_count as usize && ob.active != 0;
        if !active {
            deletions.push(json!({"timestamp": time(s), "type": 0, "id": id}));
            continue;
        }
        finite("obstacles.base_p_m", &ob.base_p_m)?;
        finite("obstacles.radius_m, height_m", &[ob.radius_m, ob.height_m])?;
        let (name, rgb) = info
            .classes
            .get(ob.class_id as usize)
            .cloned()
            .unwrap_or_else(|| (format!("class {}", ob.class_id), [200, 200, 200]));
        let mut e = entity(s, frame, &id, vec![json!({"key": "class", "value": name})]);
        let dm = 2.0 * ob.radius_m;
        e.insert(
            "cylinders".into(),
            json!([cylinder(
                [
                    ob.base_p_m[0],
                    ob.base_p_m[1],
                    ob.base_p_m[2] + 0.5 * ob.height_m
                ],
                [dm, dm, ob.height_m],
                rgb,
                1.0
            )]),
        );
        entities.push(Value::Object(e));
    }
    Ok(json!({"deletions": deletions, "entities": entities}))
}

/// Look-ahead of the prediction line drawn from each track, s.
pub const TRACK_PREDICTION_S: f64 = 1.0;

/// `foxglove.SceneUpdate` of the task loop's obstacle estimates: per
/// track, its class's cylinder at the estimate (half transparent), a wider
/// one of radius + 2 sigma of the position (the uncertainty), and a line
/// to where the estimated velocity takes it in [`TRACK_PREDICTION_S`].
/// Slots beyond `count` are deleted.
///
/// # Errors
/// A count above the slots or non-finite estimates.
pub fn track_scene(
    t: &ObstacleTracks,
    info: &SceneInfo,
    robot: &RobotInfo,
) -> Result<Value, ViewError> {
    let n = t.count as usize;
    if n > MAX_TRACKED_OBSTACLES {
        return Err(ViewError::TrackCount { count: t.count });
    }
    let frame = robot.base_frame();
    let s = t.stamp_ns;
    let mut entities = Vec::new();
    let mut deletions = Vec::new();
    for (i, tr) in t.tracks.iter().enumerate() {
        let id = format!("track/{i}");
        if i >= n {
            deletions.push(json!({"timestamp": time(s), "type": 0, "id": id}));
            continue;
        }
        finite("tracks.base_p_m", &tr.base_p_m)?;
        finite("tracks.base_v_m_s", &tr.base_v_m_s)?;
        finite(
            "tracks.radius_m, height_m, position_sigma_m",
            &[tr.radius_m, tr.height_m, tr.position_sigma_m],
        )?;
        let (name, rgb) = info
            .classes
            .get(tr.class_id as usize)
            .cloned()
            .unwrap_or_else(|| (format!("class {}", tr.class_id), [200, 200, 200]));
        let mut e = entity(
            s,
            frame,
            &id,
            vec![
                json!({"key": "class", "value": name}),
                json!({"key": "track_id", "value": tr.id.to_string()}),
                json!({"key": "position_sigma_m", "value": format!("{:.4}", tr.position_sigma_m)}),
            ],
        );
        let p = tr.base_p_m;
        let h = tr.height_m;
        let centre = [p[0], p[1], p[2] + 0.5 * h];
        let d = 2.0 * tr.radius_m;
        let du = 2.0 * (tr.radius_m + 2.0 * tr.position_sigma_m.max(0.0));
        e.insert(
            "cylinders".into(),
            json!([
                cylinder(centre, [d, d, h], rgb, 0.5),
                cylinder(centre, [du, du, h], rgb, 0.15)
            ]),
        );
        let v = tr.base_v_m_s;
        let top = p[2] + h;
        let ahead = [
            p[0] + v[0] * TRACK_PREDICTION_S,
            p[1] + v[1] * TRACK_PREDICTION_S,
            top,
        ];
        e.insert(
            "lines".into(),
            line_strip(vec![vec3([p[0], p[1], top]), vec3(ahead)], rgb),
        );
        entities.push(Value::Object(e));
    }
    Ok(json!({"deletions": deletions, "entities": entities}))
}

/// `foxglove.SceneUpdate` of the MPC's plan: a line strip through its
/// points (green when the MPC solved this cycle, orange for the last good
/// plan shifted), empty when it has none.
///
/// # Errors
/// A point count above the slots or non-finite points.
pub fn plan_scene(p: &MpcPlan, robot: &RobotInfo) -> Result<Value, ViewError> {
    let n = p.point_count as usize;
    if n > MAX_PLAN_POINTS {
        return Err(ViewError::PlanPointCount {
            point_count: p.point_count,
        });
    }
    finite("base_p_m", &p.base_p_m[..3 * n])?;
    let points: Vec<Value> = (0..n).filter_map(|i| p.point(i)).map(vec3).collect();
    let solved = p.flags & shm_schemas::plan_flags::SOLVED != 0;
    let rgb = if solved { [0, 170, 80] } else { [240, 140, 0] };
    let mut e = entity(
        p.stamp_ns,
        robot.base_frame(),
        "mpc_plan",
        vec![
            json!({"key": "motion_id", "value": p.motion_id.to_string()}),
            json!({"key": "solved", "value": solved.to_string()}),
        ],
    );
    e.insert("lines".into(), line_strip(points, rgb));
    Ok(json!({"deletions": [], "entities": [Value::Object(e)]}))
}

/// `foxglove.SceneUpdate` of a task model's nominal path (a line strip).
///
/// # Errors
/// Too many points or non-finite coordinates.
pub fn nominal_path(m: &TaskModel, robot: &RobotInfo) -> Result<Value, ViewError> {
    let n = m.point_count as usize;
    if n > MAX_MODEL_POINTS {
        return Err(ViewError::PointCount {
            point_count: m.point_count,
        });
    }
    finite("base_p_nominal_m", &m.base_p_nominal_m[..3 * n])?;
    let points: Vec<Value> = (0..n).map(|i| vec3(m.point(i))).collect();
    let mut e = entity(
        m.stamp_ns,
        robot.base_frame(),
        "nominal_path",
        vec![json!({"key": "model_id", "value": m.model_id.to_string()})],
    );
    e.insert(
        "lines".into(),
        json!([{
            "type": 0,
            "pose": identity_pose(),
            "thickness": 0.005,
            "scale_invariant": false,
            "points": points,
            "color": color([255, 200, 0], 1.0),
            "colors": [],
            "indices": [],
        }]),
    );
    Ok(json!({"deletions": [], "entities": [Value::Object(e)]}))
}

fn line_strip(points: Vec<Value>, rgb: [u8; 3]) -> Value {
    json!([{
        "type": 0,
        "pose": identity_pose(),
        "thickness": 0.005,
        "scale_invariant": false,
        "points": points,
        "color": color(rgb, 1.0),
        "colors": [],
        "indices": [],
    }])
}

/// `foxglove.PosesInFrame` (every pose, with its orientation) and
/// `foxglove.SceneUpdate` (a line strip of the positions) of a client's
/// pose path.
///
/// # Errors
/// Too many poses, non-finite values or zero quaternions.
pub fn pose_path(p: &PosePath, robot: &RobotInfo) -> Result<(Value, Value), ViewError> {
    let n = p.pose_count as usize;
    if n > MAX_PATH_POSES {
        return Err(ViewError::PoseCount {
            pose_count: p.pose_count,
        });
    }
    let mut poses = Vec::with_capacity(n);
    let mut points = Vec::with_capacity(n);
    for q in &p.poses[..n] {
        finite("poses.base_p_ee_m", &q.base_p_ee_m)?;
        let quat = unit_quat("poses.base_quat_ee_xyzw", q.base_quat_ee_xyzw)?;
        poses.push(pose(q.base_p_ee_m, quat));
        points.push(vec3(q.base_p_ee_m));
    }
    let frame = robot.base_frame();
    let in_frame = json!({"timestamp": time(p.stamp_ns), "frame_id": frame, "poses": poses});
    let mut e = entity(
        p.stamp_ns,
        frame,
        "pose_path",
        vec![
            json!({"key": "path_id", "value": p.path_id.to_string()}),
            json!({"key": "dt_ns", "value": p.dt_ns.to_string()}),
        ],
    );
    e.insert("lines".into(), line_strip(points, [0, 160, 255]));
    Ok((
        in_frame,
        json!({"deletions": [], "entities": [Value::Object(e)]}),
    ))
}

/// The `apprentice.GraspOutcome` view of a trial's outcome.
///
/// # Errors
/// NaN or infinite numbers (JSON cannot carry them; the exact channel
/// keeps them).
pub fn grasp_outcome(o: &GraspOutcome) -> Result<Value, ViewError> {
    finite("reward, value_m", &[o.reward, o.value_m])?;
    finite("grasp_base_p_m", &o.grasp_base_p_m)?;
    Ok(json!({
        "timestamp": time(o.stamp_ns),
        "trial_id": o.trial_id,
        "reward": o.reward,
        "value_m": o.value_m,
        "result": GraspResult::from_u32(o.result).map_or("unknown", GraspResult::name),
        "result_code": o.result,
        "samples": o.samples,
        "grasp_position": vec3(o.grasp_base_p_m),
    }))
}

/// `foxglove.SceneUpdate` of a demonstrated grasp: the hand's trajectory
/// as a line strip (a declined request has no points).
///
/// # Errors
/// Too many samples or non-finite positions.
pub fn demonstration_scene(d: &GraspDemonstration, robot: &RobotInfo) -> Result<Value, ViewError> {
    let n = d.sample_count as usize;
    if n > MAX_DEMO_SAMPLES {
        return Err(ViewError::SampleCount {
            sample_count: d.sample_count,
        });
    }
    let mut points = Vec::with_capacity(n);
    for s in &d.samples[..n] {
        finite("samples.base_p_m", &s.base_p_m)?;
        points.push(vec3(s.base_p_m));
    }
    let mut e = entity(
        d.stamp_ns,
        robot.base_frame(),
        "demonstration",
        vec![
            json!({"key": "request_id", "value": d.request_id.to_string()}),
            json!({"key": "status", "value": d.status.to_string()}),
        ],
    );
    e.insert("lines".into(), line_strip(points, [0, 200, 80]));
    Ok(json!({"deletions": [], "entities": [Value::Object(e)]}))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog::View;
    use crate::check::check;

    fn panda() -> RobotInfo {
        RobotInfo::new(
            RobotModel::builtin("panda").unwrap(),
            apprentice_daemon::robot::PANDA_URDF,
        )
        .unwrap()
    }

    fn ready_state() -> JointState {
        let mut s = JointState {
            stamp_ns: 3_000_000_123,
            seq: 1,
            joint_count: 7,
            ..Default::default()
        };
        s.q_rad[..7].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
        s
    }

    #[test]
    fn link_transforms_compose_to_the_flange_pose() {
        let r = panda();
        let q = JointVector::from_column_slice(&[0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.5, 0.0]);
        let chain = r.link_transforms(&q);
        assert_eq!(chain.first().unwrap().0, "panda_link0");
        assert_eq!(chain.last().unwrap().1, "panda_link8");
        let composed = chain
            .iter()
            .fold(Isometry3::identity(), |acc, (_, _, t)| acc * t);
        let fk = r.model.fk(&q);
        assert!((composed.translation.vector - fk.translation.vector).norm() < 1e-12);
        assert!(composed.rotation.angle_to(&fk.rotation) < 1e-12);
        for w in chain.windows(2) {
            assert_eq!(w[0].1, w[1].0, "the chain is connected");
        }
    }

    #[test]
    fn joint_state_views_match_their_schemas() {
        let r = panda();
        let s = ready_state();
        let j = measured_joints(&s, &r).unwrap();
        check(&schema(View::MeasuredJoints), &j).unwrap();
        assert_eq!(j["joints"][0]["name"], "panda_joint1");
        assert_eq!(j["timestamp"]["sec"], 3);
        assert_eq!(j["timestamp"]["nsec"], 123);
        let (pose, tf) = fk_views(&s, &r).unwrap();
        check(&schema(View::FlangePose), &pose).unwrap();
        check(&schema(View::Transforms), &tf).unwrap();
        assert_eq!(tf["transforms"].as_array().unwrap().len(), 8);
    }

    #[test]
    fn bad_joint_samples_are_refused_not_panicked_on() {
        let r = panda();
        let mut s = ready_state();
        s.joint_count = 99;
        assert_eq!(
            measured_joints(&s, &r),
            Err(ViewError::JointCount { joint_count: 99 })
        );
        let mut s = ready_state();
        s.q_rad[2] = f64::NAN;
        assert!(matches!(fk_views(&s, &r), Err(ViewError::NonFinite { .. })));
    }

    #[test]
    fn camera_frame_with_a_wrong_size_is_refused() {
        let r = panda();
        let h = CameraFrameHeader {
            stamp_ns: 5,
            width_px: 4,
            height_px: 2,
            stride_bytes: 12,
            fx_px: 10.0,
            fy_px: 10.0,
            cx_px: 2.0,
            cy_px: 1.0,
            ..Default::default()
        };
        let ok = camera_views(&h, &[7u8; 24], &r).unwrap();
        check(&schema(View::Image), &ok.0).unwrap();
        check(&schema(View::Calibration), &ok.1).unwrap();
        check(&schema(View::Transforms), &ok.2).unwrap();
        assert_eq!(ok.0["data"], "BwcHBwcHBwcHBwcHBwcHBwcHBwcHBwcH");
        let e = camera_views(&h, &[7u8; 23], &r).unwrap_err();
        assert!(e.to_string().contains("23 bytes"), "{e}");
    }

    #[test]
    fn scene_and_path_match_their_schemas() {
        let r = panda();
        let cfg = WorldConfig::default_with(&Default::default()).unwrap();
        let info = SceneInfo::from_world(&cfg);
        let mut t = WorldTruth {
            obstacle_count: 1,
            ..Default::default()
        };
        t.obstacles[0].active = 1;
        t.obstacles[0].radius_m = 0.05;
        t.obstacles[0].height_m = 0.15;
        let v = scene(&t, &info, &r).unwrap();
        check(&schema(View::Scene), &v).unwrap();
        assert_eq!(v["entities"].as_array().unwrap().len(), 5);
        assert_eq!(v["deletions"].as_array().unwrap().len(), MAX_OBSTACLES - 1);
        let mut m = TaskModel {
            point_count: 3,
            ..Default::default()
        };
        m.set_point(1, [0.4, 0.0, 0.3]);
        let p = nominal_path(&m, &r).unwrap();
        check(&schema(View::NominalPath), &p).unwrap();
        m.point_count = 5000;
        assert!(nominal_path(&m, &r).is_err());
    }

    #[test]
    fn track_scene_draws_each_estimate_its_uncertainty_and_its_prediction() {
        let r = panda();
        let cfg = WorldConfig::default_with(&Default::default()).unwrap();
        let info = SceneInfo::from_world(&cfg);
        let mut t = ObstacleTracks {
            stamp_ns: 5,
            count: 2,
            ..Default::default()
        };
        t.tracks[1] = shm_schemas::TrackedObstacle {
            base_p_m: [0.5, -0.1, 0.02],
            base_v_m_s: [0.2, 0.3, 0.0],
            position_sigma_m: 0.01,
            radius_m: 0.04,
            height_m: 0.3,
            id: 9,
            class_id: 1,
            ..Default::default()
        };
        let v = track_scene(&t, &info, &r).unwrap();
        check(&schema(View::TrackScene), &v).unwrap();
        assert_eq!(v["entities"].as_array().unwrap().len(), 2);
        assert_eq!(
            v["deletions"].as_array().unwrap().len(),
            MAX_TRACKED_OBSTACLES - 2
        );
        let e = &v["entities"][1];
        assert_eq!(e["id"], "track/1");
        // The estimate (diameter 2 r) and the uncertainty (2 (r + 2 sigma)).
        assert_eq!(e["cylinders"][0]["size"]["x"], 0.08);
        assert!((e["cylinders"][1]["size"]["x"].as_f64().unwrap() - 0.12).abs() < 1e-12);
        assert!(
            (e["cylinders"][0]["pose"]["position"]["z"].as_f64().unwrap() - 0.17).abs() < 1e-12
        );
        // The prediction: 1 s at the estimated velocity, at the top face.
        let end = &e["lines"][0]["points"][1];
        assert!((end["x"].as_f64().unwrap() - 0.7).abs() < 1e-12, "{end}");
        assert!((end["y"].as_f64().unwrap() - 0.2).abs() < 1e-12, "{end}");
        assert!((end["z"].as_f64().unwrap() - 0.32).abs() < 1e-12, "{end}");
        t.tracks[0].base_v_m_s[1] = f64::NAN;
        assert!(matches!(
            track_scene(&t, &info, &r),
            Err(ViewError::NonFinite { .. })
        ));
        t.count = 33;
        assert!(matches!(
            track_scene(&t, &info, &r),
            Err(ViewError::TrackCount { count: 33 })
        ));
    }

    #[test]
    fn plan_scene_is_a_line_through_the_plans_points() {
        let r = panda();
        let mut p = MpcPlan {
            stamp_ns: 9,
            motion_id: 4,
            point_count: 3,
            ..Default::default()
        };
        p.base_p_m[..9].copy_from_slice(&[0.4, 0.0, 0.3, 0.41, 0.01, 0.3, 0.42, 0.02, 0.31]);
        let v = plan_scene(&p, &r).unwrap();
        check(&schema(View::PlanScene), &v).unwrap();
        let line = &v["entities"][0]["lines"][0];
        assert_eq!(line["points"].as_array().unwrap().len(), 3);
        assert_eq!(line["points"][2]["z"], 0.31);
        // Not solved this cycle: the shifted last good plan, orange.
        assert_eq!(line["color"]["g"].as_f64().unwrap(), 140.0 / 255.0);
        p.base_p_m[4] = f64::NAN;
        assert!(matches!(
            plan_scene(&p, &r),
            Err(ViewError::NonFinite { .. })
        ));
        p.point_count = 34;
        assert!(matches!(
            plan_scene(&p, &r),
            Err(ViewError::PlanPointCount { point_count: 34 })
        ));
    }

    #[test]
    fn path_outcome_and_demonstration_views_match_their_schemas() {
        let r = panda();
        let mut p = PosePath {
            stamp_ns: 7,
            path_id: 3,
            dt_ns: 20_000_000,
            pose_count: 3,
            ..Default::default()
        };
        for (i, q) in p.poses[..3].iter_mut().enumerate() {
            q.base_p_ee_m = [0.4, 0.01 * i as f64, 0.3];
        }
        let (poses, scene) = pose_path(&p, &r).unwrap();
        check(&schema(View::PathPoses), &poses).unwrap();
        check(&schema(View::PathScene), &scene).unwrap();
        assert_eq!(poses["poses"].as_array().unwrap().len(), 3);
        assert_eq!(
            scene["entities"][0]["lines"][0]["points"]
                .as_array()
                .unwrap()
                .len(),
            3
        );
        p.poses[1].base_quat_ee_xyzw = [0.0; 4];
        assert!(matches!(
            pose_path(&p, &r),
            Err(ViewError::BadQuaternion { .. })
        ));
        p.pose_count = 9999;
        assert!(matches!(
            pose_path(&p, &r),
            Err(ViewError::PoseCount { .. })
        ));

        let o = GraspOutcome {
            trial_id: 4,
            reward: 0.9,
            result: GraspResult::Grasped as u32,
            ..Default::default()
        };
        let v = grasp_outcome(&o).unwrap();
        check(&schema(View::GraspOutcome), &v).unwrap();
        assert_eq!(v["result"], "grasped");
        let odd = grasp_outcome(&GraspOutcome { result: 77, ..o }).unwrap();
        assert!(
            grasp_outcome(&GraspOutcome {
                reward: f64::NAN,
                ..o
            })
            .is_err()
        );
        assert_eq!(odd["result"], "unknown");
        check(&schema(View::GraspOutcome), &odd).unwrap();

        let mut d = GraspDemonstration {
            sample_count: 2,
            ..Default::default()
        };
        d.samples[1].base_p_m = [0.5, 0.1, 0.2];
        let sc = demonstration_scene(&d, &r).unwrap();
        check(&schema(View::DemonstrationScene), &sc).unwrap();
        d.sample_count = 5000;
        assert!(demonstration_scene(&d, &r).is_err());
    }
}
