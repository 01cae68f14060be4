//! Byte layouts of the bus payloads, as the schema of the exact channels.
//!
//! An exact channel carries a sample's `#[repr(C)]` bytes unchanged
//! (little-endian, as on the bus), so a replay tool can republish them bit
//! for bit. Its MCAP schema (encoding [`SCHEMA_ENCODING`]) is a JSON
//! document naming the iceoryx2 type name, the size, the alignment and every
//! field with its offset, element type and count; nested structs are
//! described once under `structs`. The offsets come from `offset_of!` on
//! the real types, so the schema cannot drift from the code; a unit test
//! checks that each field list covers its type without gaps (no padding
//! bytes), which also makes [`bytes_of`] sound.
//!
//! ```
//! use apprentice_recorder::layout::{ReprC, bytes_of};
//! let s = shm_schemas::JointState { seq: 7, ..Default::default() };
//! let layout = shm_schemas::JointState::layout();
//! assert_eq!(layout.type_name, "apprentice::JointState/1");
//! assert_eq!(bytes_of(&s).len(), layout.size_bytes);
//! assert_eq!(bytes_of(&s)[8], 7); // `seq` at offset 8, little-endian
//! ```

use serde_json::{Value, json};
use shm_schemas::{
    CameraFrameHeader, DaemonStatus, DemoRequest, DemoSample, DmpModel, GraspDemonstration,
    GraspOutcome, GraspSceneSpec, GraspTrial, IkCycleTrace, JointCommand, JointState,
    LatencySummary, MpcPlan, ObstacleClassModel, ObstacleTracks, ObstacleTruth, PathPose, PosePath,
    TaskCycleTrace, TaskModel, TaskSetpoint, TrackedObstacle, WorldTruth,
};

/// MCAP message encoding of the exact channels: the `#[repr(C)]` bytes.
pub const MESSAGE_ENCODING: &str = "apprentice-repr-c";
/// MCAP schema encoding of the exact channels: a JSON layout document.
pub const SCHEMA_ENCODING: &str = "apprentice-layout";

/// What an exact channel's schema record says: the type name and size of
/// its layout document (`name`, `encoding` and `data` are the record's).
///
/// # Errors
/// Another schema encoding, a document that is not JSON or lacks
/// `type_name` / `size_bytes`: the reason, naming the schema.
pub fn schema_layout(name: &str, encoding: &str, data: &[u8]) -> Result<(String, usize), String> {
    if encoding != SCHEMA_ENCODING {
        return Err(format!(
            "schema {name} with encoding {encoding:?} (expected {SCHEMA_ENCODING:?})"
        ));
    }
    let doc: Value =
        serde_json::from_slice(data).map_err(|e| format!("schema {name} is not JSON: {e}"))?;
    let type_name = doc["type_name"]
        .as_str()
        .ok_or_else(|| format!("schema {name} has no type_name"))?;
    let size = doc["size_bytes"]
        .as_u64()
        .ok_or_else(|| format!("schema {name} has no size_bytes"))?;
    Ok((type_name.to_owned(), size as usize))
}

/// The fields of a `layout`-typed value in `bytes` as a JSON object, by
/// the layout's names (nested structs as objects, arrays as arrays;
/// integers exact, floats as JSON numbers, a non-finite float as a string
/// such as `"NaN"`). `None` when `bytes` is shorter than the layout.
pub fn decode_json(layout: &Layout, bytes: &[u8]) -> Option<Value> {
    if bytes.len() < layout.size_bytes {
        return None;
    }
    let mut obj = serde_json::Map::new();
    for f in &layout.fields {
        let elem_size = f.elem.size_bytes();
        let one = |i: usize| -> Option<Value> {
            let at = f.offset_bytes + i * elem_size;
            let b = bytes.get(at..at + elem_size)?;
            Some(match f.elem {
                ElemType::Struct(l) => decode_json(&l(), b)?,
                ElemType::Prim(name, _) => prim_json(name, b)?,
            })
        };
        let v = if f.count == 1 {
            one(0)?
        } else {
            Value::Array((0..f.count).map(one).collect::<Option<Vec<_>>>()?)
        };
        obj.insert(f.name.to_owned(), v);
    }
    Some(Value::Object(obj))
}

fn prim_json(name: &str, b: &[u8]) -> Option<Value> {
    let float = |v: f64| {
        if v.is_finite() {
            json!(v)
        } else {
            json!(v.to_string())
        }
    };
    Some(match name {
        // The primitives `prim!` below declares.
        "u8" => json!(b[0]),
        "u32" => json!(u32::from_le_bytes(b.try_into().ok()?)),
        "i32" => json!(i32::from_le_bytes(b.try_into().ok()?)),
        "u64" => json!(u64::from_le_bytes(b.try_into().ok()?)),
        "f64" => float(f64::from_le_bytes(b.try_into().ok()?)),
        _ => return None,
    })
}

/// Element type of a field.
#[derive(Debug, Clone, Copy)]
pub enum ElemType {
    /// A primitive: its name (`u64`, `f64`, ...) and size, bytes.
    Prim(&'static str, usize),
    /// A nested `#[repr(C)]` struct.
    Struct(fn() -> Layout),
}

impl ElemType {
    /// Size of one element, bytes.
    pub fn size_bytes(&self) -> usize {
        match self {
            Self::Prim(_, s) => *s,
            Self::Struct(l) => l().size_bytes,
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Self::Prim(n, _) => n,
            Self::Struct(l) => l().type_name,
        }
    }
}

/// One field of a [`Layout`].
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Field name as in `shm_schemas` (units and frames in the name).
    pub name: &'static str,
    /// Offset from the start of the struct, bytes.
    pub offset_bytes: usize,
    /// Element type.
    pub elem: ElemType,
    /// Number of elements (1 for a scalar, N for `[T; N]`).
    pub count: usize,
    /// Size of the field as the compiler laid it out, bytes (checked
    /// against `elem` x `count` in the tests).
    pub actual_size_bytes: usize,
}

/// Byte layout of one `#[repr(C)]` payload type.
#[derive(Debug, Clone)]
pub struct Layout {
    /// The iceoryx2 type name (`apprentice::JointState/1`).
    pub type_name: &'static str,
    /// `size_of`, bytes.
    pub size_bytes: usize,
    /// `align_of`, bytes.
    pub align_bytes: usize,
    /// Fields in declaration (= offset) order.
    pub fields: Vec<Field>,
}

impl Layout {
    /// The JSON description of this layout (without nested structs).
    fn fields_json(&self) -> Value {
        json!({
            "type_name": self.type_name,
            "size_bytes": self.size_bytes,
            "align_bytes": self.align_bytes,
            "fields": self.fields.iter().map(|f| json!({
                "name": f.name,
                "offset_bytes": f.offset_bytes,
                "type": f.elem.name(),
                "count": f.count,
            })).collect::<Vec<_>>(),
        })
    }

    fn collect_structs(&self, out: &mut serde_json::Map<String, Value>) {
        for f in &self.fields {
            if let ElemType::Struct(l) = f.elem {
                let l = l();
                if !out.contains_key(l.type_name) {
                    out.insert(l.type_name.to_owned(), l.fields_json());
                    l.collect_structs(out);
                }
            }
        }
    }

    /// The schema document of an exact channel carrying this type:
    /// `{type_name, size_bytes, align_bytes, byte_order, fields, structs}`,
    /// plus `trailing` (a description of bytes that follow the struct,
    /// e.g. camera pixels) when given.
    pub fn schema_json(&self, trailing: Option<&str>) -> Value {
        let mut doc = self.fields_json();
        let mut structs = serde_json::Map::new();
        self.collect_structs(&mut structs);
        if let Value::Object(m) = &mut doc {
            m.insert("byte_order".into(), json!("little_endian"));
            m.insert("structs".into(), Value::Object(structs));
            if let Some(t) = trailing {
                m.insert("trailing".into(), json!(t));
            }
        }
        doc
    }
}

/// A padding-free `#[repr(C)]` bus payload whose layout is described.
///
/// # Safety
/// Implement only for `#[repr(C)]` types made of integers and floats whose
/// [`layout`](Self::layout) fields cover every byte (no padding): then every
/// byte of a value is initialised and [`bytes_of`] is sound. The unit tests
/// check the coverage for every implementation in this crate.
pub unsafe trait ReprC: Copy + 'static {
    /// The type's layout.
    fn layout() -> Layout;
}

/// Something that can be a field element.
pub trait Elem {
    /// Its element type.
    fn elem() -> ElemType;
}

macro_rules! prim {
    ($($t:ty),*) => {$(
        impl Elem for $t {
            fn elem() -> ElemType {
                ElemType::Prim(stringify!($t), core::mem::size_of::<$t>())
            }
        }
    )*};
}
prim!(u8, u32, i32, u64, f64);

impl<T: ReprC> Elem for T {
    fn elem() -> ElemType {
        ElemType::Struct(T::layout)
    }
}

/// Size of the field `f` projects to, bytes.
fn field_size<T, F>(_f: fn(&T) -> &F) -> usize {
    core::mem::size_of::<F>()
}

macro_rules! elem_count {
    ([$e:ty; $n:expr]) => {
        (<$e as Elem>::elem(), $n)
    };
    ($e:ty) => {
        (<$e as Elem>::elem(), 1)
    };
}

macro_rules! repr_c {
    ($t:ty, { $($f:ident : $ft:tt),* $(,)? }) => {
        // SAFETY: a `#[repr(C)]` type of integers and floats from
        // shm_schemas; `fields_cover_every_byte` checks this field list
        // covers all of it.
        unsafe impl ReprC for $t {
            fn layout() -> Layout {
                Layout {
                    // SAFETY: `type_name` only reads the name the derive
                    // stored; the layout guarantee is shm_schemas' own.
                    type_name: unsafe { <$t as iceoryx2::prelude::ZeroCopySend>::type_name() },
                    size_bytes: core::mem::size_of::<$t>(),
                    align_bytes: core::mem::align_of::<$t>(),
                    fields: vec![$({
                        let (elem, count) = elem_count!($ft);
                        Field {
                            name: stringify!($f),
                            offset_bytes: core::mem::offset_of!($t, $f),
                            elem,
                            count,
                            actual_size_bytes: field_size(|s: &$t| &s.$f),
                        }
                    }),*],
                }
            }
        }
    };
}

const J: usize = shm_schemas::MAX_JOINTS;
const OBS: usize = shm_schemas::MAX_OBSTACLES;
const PTS: usize = shm_schemas::MAX_MODEL_POINTS;
const CLS: usize = shm_schemas::MAX_MODEL_CLASSES;
const DMPW: usize = 3 * shm_schemas::MAX_DMP_WEIGHTS_PER_DIM;
const POSES: usize = shm_schemas::MAX_PATH_POSES;
const DEMO: usize = shm_schemas::MAX_DEMO_SAMPLES;
const MODE_REQUESTS: usize = shm_schemas::MAX_TRACED_MODE_REQUESTS;
const TRACKS: usize = shm_schemas::MAX_TRACKED_OBSTACLES;
const PLAN_COORDS: usize = 3 * shm_schemas::MAX_PLAN_POINTS;

repr_c!(JointState, {
    stamp_ns: u64, seq: u64, q_rad: [f64; J], qd_rad_s: [f64; J], tau_nm: [f64; J],
    joint_count: u32, status_flags: u32, last_command_seq: u64,
});
repr_c!(JointCommand, {
    stamp_ns: u64, seq: u64, q_rad: [f64; J], qd_ff_rad_s: [f64; J], joint_count: u32,
    mode: u32, source_frame_stamp_ns: u64, source_state_stamp_ns: u64,
});
repr_c!(TaskSetpoint, {
    stamp_ns: u64, seq: u64, motion_id: u64, valid_for_ns: u64, base_p_ee_m: [f64; 3],
    base_quat_ee_xyzw: [f64; 4], base_v_ee_m_s: [f64; 3], base_w_ee_rad_s: [f64; 3],
    q_posture_rad: [f64; J], joint_count: u32, flags: u32, source_frame_stamp_ns: u64,
});
repr_c!(TrackedObstacle, {
    base_p_m: [f64; 3], base_v_m_s: [f64; 3], position_sigma_m: f64, velocity_sigma_m_s: f64,
    radius_m: f64, height_m: f64, measured_stamp_ns: u64, id: u32, class_id: u32,
});
repr_c!(ObstacleTracks, {
    stamp_ns: u64, seq: u64, source_frame_stamp_ns: u64, tracks: [TrackedObstacle; TRACKS],
    count: u32, reserved: u32,
});
repr_c!(LatencySummary, { p50_ns: u64, p99_ns: u64, p999_ns: u64, max_ns: u64 });
repr_c!(DaemonStatus, {
    stamp_ns: u64, seq: u64, ik_cycles: u64, ik_overruns: u64, ik_skipped_cycles: u64,
    stale_events: u64, rejected_commands: u64, motion_id: u64, ik_step_allocations: u64,
    ik_period_ns: u64, ik_rate_hz: f64, ik_lateness: LatencySummary,
    ik_compute: LatencySummary, q_measured_rad: [f64; J], q_command_rad: [f64; J],
    base_p_ee_m: [f64; 3], base_quat_ee_xyzw: [f64; 4], base_p_goal_m: [f64; 3],
    goal_position_error_m: f64, goal_orientation_error_rad: f64, mode: u32,
    safety_flags: u32, ik_flags: u32, motion_state: u32, motion_error: u32,
    joint_count: u32, task_cycles: u64, task_overruns: u64, task_compute: LatencySummary,
    model_id: u64, model_pending_id: u64, models_adopted: u64, models_rejected: u64,
    model_rejected_id: u64, model_rejection_value: f64, model_rejection_limit: f64,
    model_rejection: u32, model_rejection_index: i32, model_rejection_axis: i32,
    reserved: u32, ssm_separation_m: f64, ssm_protective_distance_m: f64,
    ssm_speed_scale: f64, ssm_min_separation_m: f64, ssm_stops: u64, ssm_stop_cycles: u64,
    ssm_scaled_cycles: u64, perception_frame_age_ns: u64, perception_frames_missed: u64,
    perception_frames_late: u64, task_worst_cycle: u64, task_worst_compute_ns: u64,
    task_worst_stage_ns: [u64; 3], task_worst_frames: u32, task_worst_stage: u32,
});
repr_c!(CameraFrameHeader, {
    stamp_ns: u64, seq: u64, width_px: u32, height_px: u32, stride_bytes: u32,
    encoding: u32, fx_px: f64, fy_px: f64, cx_px: f64, cy_px: f64,
    base_p_camera_m: [f64; 3], base_quat_camera_xyzw: [f64; 4], render_start_ns: u64,
    publish_ns: u64,
});
repr_c!(ObstacleTruth, {
    base_p_m: [f64; 3], base_v_m_s: [f64; 3], radius_m: f64, height_m: f64,
    class_id: u32, active: u32,
});
repr_c!(WorldTruth, {
    stamp_ns: u64, seq: u64, obstacles: [ObstacleTruth; OBS], object_base_p_m: [f64; 3],
    goal_base_p_m: [f64; 3], ee_base_p_m: [f64; 3], min_separation_m: f64,
    obstacle_count: u32, collisions: u32, flags: u32, contacts_while_moving: u32,
    min_separation_while_moving_m: f64,
});
repr_c!(ObstacleClassModel, {
    theta_m2: [f64; 9], weight: f64, dims: u32, reserved: u32, top_m: f64,
});
repr_c!(DmpModel, {
    execution_time_s: f64, alpha_y: f64, beta_y: f64, base_p_start_m: [f64; 3],
    base_p_goal_m: [f64; 3], weights: [f64; DMPW], weights_per_dim: u32, reserved: u32,
});
repr_c!(TaskModel, {
    stamp_ns: u64, seq: u64, model_id: u64, period_ns: u64,
    base_p_nominal_m: [f64; 3 * PTS], point_flags: [u32; PTS],
    classes: [ObstacleClassModel; CLS], point_count: u32, class_count: u32, dmp: DmpModel,
});

repr_c!(PathPose, { base_p_ee_m: [f64; 3], base_quat_ee_xyzw: [f64; 4], hand_opening: f64 });
repr_c!(PosePath, {
    stamp_ns: u64, seq: u64, path_id: u64, dt_ns: u64, pose_count: u32, reserved: u32,
    poses: [PathPose; POSES],
});
repr_c!(GraspSceneSpec, {
    object_base_p_m: [f64; 2], object_radius_m: f64, object_height_m: f64, table_z_m: f64,
    hand_offset_m: [f64; 3], table_clearance_m: f64, capture_radius_m: f64,
    workspace_min_m: [f64; 3], workspace_max_m: [f64; 3],
});
repr_c!(GraspTrial, {
    stamp_ns: u64, seq: u64, trial_id: u64, phase: u32, reserved: u32, scene: GraspSceneSpec,
});
repr_c!(GraspOutcome, {
    stamp_ns: u64, seq: u64, trial_id: u64, reward: f64, value_m: f64, grasp_base_p_m: [f64; 3],
    samples: u64, result: u32, sample_index: u32,
});
repr_c!(DemoRequest, {
    stamp_ns: u64, seq: u64, request_id: u64, object_base_p_m: [f64; 2], trial: u64,
    degraded_value: f64, teacher_seed: u64,
});
repr_c!(DemoSample, { t_s: f64, base_p_m: [f64; 3], opening: f64 });
repr_c!(IkCycleTrace, {
    stamp_ns: u64, seq: u64, joint_state_seq: u64, setpoint_seq: u64, output_seq: u64,
    mode_requests: [u32; MODE_REQUESTS], mode_request_count: u32, flags: u32, tracks_seq: u64,
});
repr_c!(TaskCycleTrace, {
    stamp_ns: u64, seq: u64, joint_state_seq: u64, first_frame_seq: u64, last_frame_seq: u64,
    frame_count: u32, mode: u32, fault_word: u64, model_seq: u64, model_stamp_ns: u64,
    output_seq: u64, motion_requests: u32, motion_kind: u32, motion_id: u64,
    motion_path_id: u64, motion_speed_m_s: f64, motion_position_m: [f64; 3],
    motion_quat_xyzw: [f64; 4], motion_q_rad: [f64; J], flags: u32, step_us: u32,
    speed_scale: f64,
});
repr_c!(MpcPlan, {
    stamp_ns: u64, seq: u64, motion_id: u64, step_ns: u64, base_p_m: [f64; PLAN_COORDS],
    point_count: u32, flags: u32,
});
repr_c!(GraspDemonstration, {
    stamp_ns: u64, seq: u64, request_id: u64, sample_count: u32, status: u32,
    samples: [DemoSample; DEMO],
});

/// The bytes of a value, exactly as on the bus.
pub fn bytes_of<T: ReprC>(value: &T) -> &[u8] {
    // SAFETY: `ReprC` guarantees a padding-free `#[repr(C)]` type, so all
    // `size_of::<T>()` bytes behind the reference are initialised; the
    // slice borrows `value` and lives no longer.
    unsafe {
        core::slice::from_raw_parts((value as *const T).cast::<u8>(), core::mem::size_of::<T>())
    }
}

/// A value from its bus bytes (`bytes.len()` must be its size; any
/// alignment), or `None` if the length differs.
pub fn from_bytes<T: ReprC>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != core::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length is checked; `ReprC` types are padding-free
    // `#[repr(C)]` structs of integers and floats, for which every bit
    // pattern is a valid value; `read_unaligned` copes with any alignment.
    Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_covers(l: &Layout) {
        let mut end = 0;
        for f in &l.fields {
            assert_eq!(
                f.offset_bytes, end,
                "{}: field {} at {} but the previous one ends at {end} (padding or a missing field)",
                l.type_name, f.name, f.offset_bytes
            );
            assert_eq!(
                f.elem.size_bytes() * f.count,
                f.actual_size_bytes,
                "{}: field {} declared as {} x {} bytes but is {} bytes",
                l.type_name,
                f.name,
                f.count,
                f.elem.size_bytes(),
                f.actual_size_bytes
            );
            end += f.actual_size_bytes;
            if let ElemType::Struct(inner) = f.elem {
                check_covers(&inner());
            }
        }
        assert_eq!(
            end, l.size_bytes,
            "{}: fields end before the size",
            l.type_name
        );
    }

    #[test]
    fn fields_cover_every_byte() {
        for l in [
            JointState::layout(),
            JointCommand::layout(),
            TaskSetpoint::layout(),
            ObstacleTracks::layout(),
            DaemonStatus::layout(),
            CameraFrameHeader::layout(),
            WorldTruth::layout(),
            TaskModel::layout(),
            PosePath::layout(),
            GraspTrial::layout(),
            GraspOutcome::layout(),
            DemoRequest::layout(),
            GraspDemonstration::layout(),
            IkCycleTrace::layout(),
            TaskCycleTrace::layout(),
            MpcPlan::layout(),
        ] {
            check_covers(&l);
        }
    }

    #[test]
    fn new_service_layouts_name_their_types_and_sizes() {
        let l = PosePath::layout();
        assert_eq!(l.type_name, "apprentice::PosePath/1");
        assert_eq!(l.size_bytes, 40 + 64 * shm_schemas::MAX_PATH_POSES);
        let doc = l.schema_json(None);
        assert!(
            doc["structs"]
                .as_object()
                .unwrap()
                .contains_key("apprentice::PathPose/1")
        );
        assert_eq!(GraspTrial::layout().size_bytes, 160);
        assert!(
            GraspTrial::layout().schema_json(None)["structs"]
                .as_object()
                .unwrap()
                .contains_key("apprentice::GraspSceneSpec/1")
        );
        assert_eq!(GraspOutcome::layout().size_bytes, 80);
        assert_eq!(DemoRequest::layout().size_bytes, 64);
        assert_eq!(
            GraspDemonstration::layout().type_name,
            "apprentice::GraspDemonstration/1"
        );
    }

    #[test]
    fn changed_bus_contract_layouts_name_their_versions_and_sizes() {
        let l = ObstacleTracks::layout();
        assert_eq!(l.type_name, "apprentice::ObstacleTracks/1");
        assert_eq!(l.size_bytes, 3104);
        let doc = l.schema_json(None);
        let tracked = &doc["structs"]["apprentice::TrackedObstacle/1"];
        assert_eq!(tracked["size_bytes"], 96);
        let count = doc["fields"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["name"] == "count")
            .unwrap();
        assert_eq!(
            count["offset_bytes"],
            24 + 96 * shm_schemas::MAX_TRACKED_OBSTACLES
        );
        let s = DaemonStatus::layout();
        assert_eq!(
            (s.type_name, s.size_bytes),
            ("apprentice::DaemonStatus/5", 648)
        );
        let ik = IkCycleTrace::layout();
        assert_eq!(
            (ik.type_name, ik.size_bytes),
            ("apprentice::IkCycleTrace/2", 72)
        );
        assert_eq!(ik.fields.last().map(|f| f.name), Some("tracks_seq"));
        let task = TaskCycleTrace::layout();
        assert_eq!(
            (task.type_name, task.size_bytes),
            ("apprentice::TaskCycleTrace/3", 248)
        );
        assert_eq!(task.fields.last().map(|f| f.name), Some("speed_scale"));
    }

    #[test]
    fn bytes_round_trip_and_wrong_lengths_are_refused() {
        let o = GraspOutcome {
            trial_id: 9,
            reward: 0.75,
            result: 1,
            ..Default::default()
        };
        let b = bytes_of(&o).to_vec();
        assert_eq!(from_bytes::<GraspOutcome>(&b), Some(o));
        assert_eq!(from_bytes::<GraspOutcome>(&b[1..]), None);
        // An odd start (unaligned) is fine.
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(&b);
        assert_eq!(from_bytes::<GraspOutcome>(&shifted[1..]), Some(o));
    }

    #[test]
    fn schema_names_nested_structs_once() {
        let doc = TaskModel::layout().schema_json(None);
        assert_eq!(doc["type_name"], "apprentice::TaskModel/3");
        assert_eq!(doc["size_bytes"], 59768);
        let structs = doc["structs"].as_object().unwrap();
        assert!(structs.contains_key("apprentice::ObstacleClassModel/2"));
        assert!(structs.contains_key("apprentice::DmpModel/1"));
        let dmp = doc["fields"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["name"] == "dmp")
            .unwrap();
        assert_eq!(dmp["offset_bytes"], 58152);
    }

    #[test]
    fn decode_json_reads_every_field_by_its_name() {
        let mut s = JointState {
            seq: 7,
            stamp_ns: 123_456_789_012,
            joint_count: 7,
            ..Default::default()
        };
        s.q_rad[2] = 0.5;
        s.q_rad[3] = f64::NAN;
        let v = decode_json(&JointState::layout(), bytes_of(&s)).unwrap();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["stamp_ns"], 123_456_789_012u64);
        assert_eq!(v["joint_count"], 7);
        assert_eq!(v["q_rad"][2], 0.5);
        assert_eq!(v["q_rad"][3], "NaN");
        assert_eq!(
            v.as_object().unwrap().len(),
            JointState::layout().fields.len()
        );
        // Nested structs, and a short buffer.
        let mut t = ObstacleTracks {
            count: 1,
            ..Default::default()
        };
        t.tracks[0].radius_m = 0.05;
        t.tracks[0].id = 9;
        let v = decode_json(&ObstacleTracks::layout(), bytes_of(&t)).unwrap();
        assert_eq!(v["tracks"][0]["radius_m"], 0.05);
        assert_eq!(v["tracks"][0]["id"], 9);
        assert_eq!(v["count"], 1);
        let b = bytes_of(&s);
        assert!(decode_json(&JointState::layout(), &b[..b.len() - 1]).is_none());
    }
}
