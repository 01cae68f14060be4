//! The JSON schemas (encoding `jsonschema`) of the Foxglove well-known
//! messages the recorder writes, field for field as Foxglove publishes
//! them, with the fields the recorder always writes under `required`.

use serde_json::{Value, json};
use shm_schemas::GraspResult;

use super::STATS_SCHEMA_NAME;
use crate::catalog::View;

pub(super) fn number(desc: &str) -> Value {
    json!({"type": "number", "description": desc})
}

pub(super) fn string(desc: &str) -> Value {
    json!({"type": "string", "description": desc})
}

pub(super) fn uint(desc: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": desc})
}

pub(super) fn boolean(desc: &str) -> Value {
    json!({"type": "boolean", "description": desc})
}

pub(super) fn array(items: Value, desc: &str) -> Value {
    json!({"type": "array", "items": items, "description": desc})
}

pub(super) fn time_schema(desc: &str) -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"],
        "description": desc
    })
}

pub(super) fn duration_schema(desc: &str) -> Value {
    json!({
        "type": "object",
        "title": "duration",
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"],
        "description": desc
    })
}

pub(super) fn object(title: &str, desc: &str, props: &[(&str, Value)]) -> Value {
    let mut properties = serde_json::Map::new();
    for (k, v) in props {
        properties.insert((*k).to_owned(), v.clone());
    }
    json!({
        "title": title,
        "description": desc,
        "type": "object",
        "properties": properties,
        "required": props.iter().map(|(k, _)| *k).collect::<Vec<_>>(),
    })
}

pub(super) fn vector3_schema(desc: &str) -> Value {
    object(
        "foxglove.Vector3",
        desc,
        &[
            ("x", number("x coordinate length")),
            ("y", number("y coordinate length")),
            ("z", number("z coordinate length")),
        ],
    )
}

pub(super) fn point3_schema(desc: &str) -> Value {
    object(
        "foxglove.Point3",
        desc,
        &[
            ("x", number("x coordinate position")),
            ("y", number("y coordinate position")),
            ("z", number("z coordinate position")),
        ],
    )
}

pub(super) fn quaternion_schema(desc: &str) -> Value {
    object(
        "foxglove.Quaternion",
        desc,
        &[
            ("x", number("x value")),
            ("y", number("y value")),
            ("z", number("z value")),
            ("w", number("w value")),
        ],
    )
}

pub(super) fn pose_schema(desc: &str) -> Value {
    object(
        "foxglove.Pose",
        desc,
        &[
            (
                "position",
                vector3_schema("Point denoting position in 3D space"),
            ),
            (
                "orientation",
                quaternion_schema("Quaternion denoting orientation in 3D space"),
            ),
        ],
    )
}

pub(super) fn color_schema(desc: &str) -> Value {
    object(
        "foxglove.Color",
        desc,
        &[
            ("r", number("Red value between 0 and 1")),
            ("g", number("Green value between 0 and 1")),
            ("b", number("Blue value between 0 and 1")),
            ("a", number("Alpha value between 0 and 1")),
        ],
    )
}

pub(super) fn with_comment(mut schema: Value) -> Value {
    if let Value::Object(m) = &mut schema {
        m.insert(
            "$comment".into(),
            json!("Foxglove well-known schema, written by apprentice-recorder after the published definition; `required` lists the fields it always writes"),
        );
    }
    schema
}

pub(super) fn joint_states_schema() -> Value {
    let joint = json!({
        "title": "foxglove.JointState",
        "description": "The state of a single joint (revolute or prismatic).",
        "type": "object",
        "properties": {
            "name": string("Name of the joint"),
            "position": number("Position (radians for revolute joints, meters for prismatic joints)"),
            "velocity": number("Velocity (radians per second for revolute joints, meters per second for prismatic joints)"),
            "acceleration": number("Acceleration (radians per second squared for revolute joints, meters per second squared for prismatic joints)"),
            "effort": number("Effort (Newton-meters for revolute joints, Newtons for prismatic joints)")
        },
        "required": ["name", "position"]
    });
    with_comment(object(
        "foxglove.JointStates",
        "The state of a set of joints at a given time.",
        &[
            ("timestamp", time_schema("Timestamp of the joint states")),
            ("joints", array(joint, "Joint states")),
        ],
    ))
}

pub(super) fn pose_in_frame_schema() -> Value {
    with_comment(object(
        "foxglove.PoseInFrame",
        "A timestamped pose for an object or reference frame in 3D space",
        &[
            ("timestamp", time_schema("Timestamp of pose")),
            (
                "frame_id",
                string("Frame of reference for pose position and orientation"),
            ),
            ("pose", pose_schema("Pose in 3D space")),
        ],
    ))
}

pub(super) fn frame_transform_schema() -> Value {
    object(
        "foxglove.FrameTransform",
        "A transform between two reference frames in 3D space",
        &[
            ("timestamp", time_schema("Timestamp of transform")),
            ("parent_frame_id", string("Name of the parent frame")),
            ("child_frame_id", string("Name of the child frame")),
            (
                "translation",
                vector3_schema("Translation component of the transform"),
            ),
            (
                "rotation",
                quaternion_schema("Rotation component of the transform"),
            ),
        ],
    )
}

pub(super) fn frame_transforms_schema() -> Value {
    with_comment(object(
        "foxglove.FrameTransforms",
        "An array of FrameTransform messages",
        &[(
            "transforms",
            array(frame_transform_schema(), "Array of transforms"),
        )],
    ))
}

pub(super) fn primitive(title: &str, desc: &str, extra: &[(&str, Value)]) -> Value {
    let mut props = vec![("pose", pose_schema("Position of the primitive"))];
    props.extend(extra.iter().map(|(k, v)| (*k, v.clone())));
    object(title, desc, &props)
}

pub(super) fn scene_update_schema() -> Value {
    let key_value = object(
        "foxglove.KeyValuePair",
        "A key with its associated value",
        &[("key", string("Key")), ("value", string("Value"))],
    );
    let cube = primitive(
        "foxglove.CubePrimitive",
        "A primitive representing a cube or rectangular prism",
        &[
            ("size", vector3_schema("Size of the cube along each axis")),
            ("color", color_schema("Color of the cube")),
        ],
    );
    let sphere = primitive(
        "foxglove.SpherePrimitive",
        "A primitive representing a sphere or ellipsoid",
        &[
            (
                "size",
                vector3_schema("Size (diameter) of the sphere along each axis"),
            ),
            ("color", color_schema("Color of the sphere")),
        ],
    );
    let cylinder = primitive(
        "foxglove.CylinderPrimitive",
        "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
        &[
            (
                "size",
                vector3_schema("Size of the cylinder's bounding box"),
            ),
            (
                "bottom_scale",
                number(
                    "0-1, ratio of the diameter of the cylinder's bottom face (min z) to the bottom of the bounding box",
                ),
            ),
            (
                "top_scale",
                number(
                    "0-1, ratio of the diameter of the cylinder's top face (max z) to the top of the bounding box",
                ),
            ),
            ("color", color_schema("Color of the cylinder")),
        ],
    );
    let mut line_type = uint("Drawing primitive to use for lines");
    if let Value::Object(m) = &mut line_type {
        m.insert("title".into(), json!("foxglove.LineType"));
        m.insert(
            "oneOf".into(),
            json!([
                {"title": "LINE_STRIP", "const": 0, "description": "Connected line segments: 0-1, 1-2, ..., (n-1)-n"},
                {"title": "LINE_LOOP", "const": 1, "description": "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0"},
                {"title": "LINE_LIST", "const": 2, "description": "Individual line segments: 0-1, 2-3, 4-5, ..."}
            ]),
        );
    }
    let line = primitive(
        "foxglove.LinePrimitive",
        "A primitive representing a series of points connected by lines",
        &[
            ("type", line_type),
            ("thickness", number("Line thickness")),
            (
                "scale_invariant",
                boolean(
                    "Indicates whether `thickness` is a fixed size in screen pixels (true), or specified in world coordinates and scales with distance from the camera (false)",
                ),
            ),
            (
                "points",
                array(
                    point3_schema("Points along the line"),
                    "Points along the line",
                ),
            ),
            (
                "color",
                color_schema(
                    "Solid color to use for the whole line. One of `color` or `colors` must be provided.",
                ),
            ),
            (
                "colors",
                array(
                    color_schema("Per-point colors"),
                    "Per-point colors (if specified, must have the same length as `points`). One of `color` or `colors` must be provided.",
                ),
            ),
            (
                "indices",
                array(
                    json!({"type": "integer", "minimum": 0}),
                    "Indices into the `points` and `colors` attribute arrays, which can be used to avoid duplicating attribute data.",
                ),
            ),
        ],
    );
    let empty = |title: &str| {
        array(
            json!({"title": title, "type": "object"}),
            "Not written by the recorder (always empty)",
        )
    };
    let entity = object(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene. An entity may be composed of multiple primitives which all share the same frame of reference.",
        &[
            ("timestamp", time_schema("Timestamp of the entity")),
            ("frame_id", string("Frame of reference")),
            (
                "id",
                string(
                    "Identifier for the entity. A entity will replace any prior entity on the same topic with the same `id`.",
                ),
            ),
            (
                "lifetime",
                duration_schema(
                    "Length of time (relative to `timestamp`) after which the entity should be automatically removed. Zero value indicates the entity should remain visible until it is replaced or deleted.",
                ),
            ),
            (
                "frame_locked",
                boolean(
                    "Whether the entity should keep its location in the fixed frame (false) or follow the frame specified in `frame_id` as it moves relative to the fixed frame (true)",
                ),
            ),
            (
                "metadata",
                array(
                    key_value,
                    "Additional user-provided metadata associated with the entity. Keys must be unique.",
                ),
            ),
            ("arrows", empty("foxglove.ArrowPrimitive")),
            ("cubes", array(cube, "Cube primitives")),
            ("spheres", array(sphere, "Sphere primitives")),
            ("cylinders", array(cylinder, "Cylinder primitives")),
            ("lines", array(line, "Line primitives")),
            ("triangles", empty("foxglove.TriangleListPrimitive")),
            ("texts", empty("foxglove.TextPrimitive")),
            ("models", empty("foxglove.ModelPrimitive")),
        ],
    );
    let mut deletion_type = uint("Type of deletion action to perform");
    if let Value::Object(m) = &mut deletion_type {
        m.insert("title".into(), json!("foxglove.SceneEntityDeletionType"));
        m.insert(
            "oneOf".into(),
            json!([
                {"title": "MATCHING_ID", "const": 0, "description": "Delete the existing entity on the same topic that has the provided `id`"},
                {"title": "ALL", "const": 1, "description": "Delete all existing entities on the same topic"}
            ]),
        );
    }
    let deletion = object(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        &[
            (
                "timestamp",
                time_schema(
                    "Timestamp of the deletion. Only matching entities earlier than this timestamp will be deleted.",
                ),
            ),
            ("type", deletion_type),
            (
                "id",
                string("Identifier which must match if `type` is `MATCHING_ID`."),
            ),
        ],
    );
    with_comment(object(
        "foxglove.SceneUpdate",
        "An update to the entities displayed in a 3D scene",
        &[
            ("deletions", array(deletion, "Scene entities to delete")),
            (
                "entities",
                array(entity, "Scene entities to add or replace"),
            ),
        ],
    ))
}

pub(super) fn raw_image_schema() -> Value {
    with_comment(object(
        "foxglove.RawImage",
        "A raw image",
        &[
            ("timestamp", time_schema("Timestamp of image")),
            (
                "frame_id",
                string(
                    "Frame of reference for the image. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image.",
                ),
            ),
            ("width", uint("Image width")),
            ("height", uint("Image height")),
            ("encoding", string("Encoding of the raw image data")),
            ("step", uint("Byte length of a single row")),
            (
                "data",
                json!({"type": "string", "contentEncoding": "base64", "description": "Raw image data"}),
            ),
        ],
    ))
}

pub(super) fn camera_calibration_schema() -> Value {
    let fixed = |n: usize, desc: &str| json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n, "description": desc});
    with_comment(object(
        "foxglove.CameraCalibration",
        "Camera calibration parameters",
        &[
            ("timestamp", time_schema("Timestamp of calibration data")),
            (
                "frame_id",
                string(
                    "Frame of reference for the camera. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image.",
                ),
            ),
            ("width", uint("Image width")),
            ("height", uint("Image height")),
            (
                "distortion_model",
                string("Name of distortion model: `plumb_bob` or `rational_polynomial`"),
            ),
            (
                "D",
                array(json!({"type": "number"}), "Distortion parameters"),
            ),
            (
                "K",
                fixed(
                    9,
                    "Intrinsic camera matrix (3x3 row-major matrix): fx 0 cx / 0 fy cy / 0 0 1",
                ),
            ),
            (
                "R",
                fixed(
                    9,
                    "Rectification matrix (stereo cameras only, 3x3 row-major matrix)",
                ),
            ),
            (
                "P",
                fixed(
                    12,
                    "Projection/camera matrix (3x4 row-major matrix): fx' 0 cx' Tx / 0 fy' cy' Ty / 0 0 1 0",
                ),
            ),
        ],
    ))
}

pub(super) fn poses_in_frame_schema() -> Value {
    with_comment(object(
        "foxglove.PosesInFrame",
        "An array of timestamped poses for an object or reference frame in 3D space",
        &[
            ("timestamp", time_schema("Timestamp of pose")),
            (
                "frame_id",
                string("Frame of reference for pose position and orientation"),
            ),
            (
                "poses",
                array(pose_schema("Pose in 3D space"), "Poses in 3D space"),
            ),
        ],
    ))
}

/// Schema name of the grasp-outcome view.
pub const GRASP_OUTCOME_SCHEMA_NAME: &str = "apprentice.GraspOutcome";

pub(super) fn grasp_outcome_schema() -> Value {
    let results = [
        GraspResult::Grasped,
        GraspResult::Missed,
        GraspResult::Collision,
        GraspResult::Workspace,
        GraspResult::NoSamples,
    ]
    .map(|r| json!({"const": r.name()}));
    let mut result =
        string("What the trial came to (`unknown` for a value this build does not know)");
    if let Value::Object(m) = &mut result {
        let mut options = results.to_vec();
        options.push(json!({"const": "unknown"}));
        m.insert("oneOf".into(), Value::Array(options));
    }
    object(
        GRASP_OUTCOME_SCHEMA_NAME,
        "The reward of one grasp trial (apprentice/grasp/outcome), for plots",
        &[
            ("timestamp", time_schema("The sample's stamp_ns")),
            ("trial_id", uint("The learner's trial id")),
            (
                "reward",
                number("Eq. 10: 1 - displacement, 0 missed, -1 collision or workspace"),
            ),
            (
                "value_m",
                number("Displacement (grasped) or distance (missed), m"),
            ),
            ("result", result),
            ("result_code", uint("GraspResult as on the wire")),
            ("samples", uint("Hand samples watched during the trial")),
            (
                "grasp_position",
                vector3_schema("Grasp centre when the hand closed, base frame, m"),
            ),
        ],
    )
}

/// The JSON schema of the recorder's statistics messages.
pub fn stats_schema() -> Value {
    let count = |d: &str| uint(d);
    let service = object(
        "apprentice.RecorderServiceStats",
        "Counts of one bus service since the recorder started",
        &[
            ("service", string("iceoryx2 service name")),
            ("open", boolean("Whether the recorder has subscribed to it")),
            ("received", count("Samples taken from the bus")),
            ("written", count("Samples written to the exact channel")),
            (
                "bus_gaps",
                count(
                    "Samples missed on the bus (sequence-number gaps: subscriber buffer overflow or publisher drops)",
                ),
            ),
            (
                "queue_drops",
                count("Samples dropped because the writer fell behind (full queue)"),
            ),
            (
                "invalid",
                count("Samples written exactly but left out of their Foxglove views (malformed)"),
            ),
            (
                "seq_restarts",
                count("Times the sequence number went backwards or repeated (publisher restart)"),
            ),
        ],
    );
    json!({
        "title": STATS_SCHEMA_NAME,
        "description": "Per-service counts of the recorder, written periodically and once at the end (the last message is the final count)",
        "type": "object",
        "properties": {
            "timestamp": time_schema("CLOCK_MONOTONIC time of the counts"),
            "final": boolean("Whether this is the last message of the recording"),
            "services": array(service, "One entry per recorded service"),
        },
        "required": ["timestamp", "final", "services"],
    })
}

/// The JSON schema text of a view's Foxglove message.
pub fn schema(view: View) -> Value {
    match view {
        View::MeasuredJoints | View::CommandedJoints => joint_states_schema(),
        View::FlangePose | View::SetpointPose => pose_in_frame_schema(),
        View::Transforms => frame_transforms_schema(),
        View::Image => raw_image_schema(),
        View::Calibration => camera_calibration_schema(),
        View::Scene
        | View::NominalPath
        | View::PathScene
        | View::DemonstrationScene
        | View::TrackScene
        | View::PlanScene => scene_update_schema(),
        View::PathPoses => poses_in_frame_schema(),
        View::GraspOutcome => grasp_outcome_schema(),
    }
}
