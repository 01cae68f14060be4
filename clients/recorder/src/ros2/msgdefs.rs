//! The `ros2msg` schemas: the ROS 2 message definitions of the types the
//! recorder writes and their dependencies, and the full text of a schema
//! as rosbag2's MCAP storage plugin builds it.
//!
//! The definitions are the fields and constants of the ROS 2 interface
//! files (`common_interfaces`, `geometry2`, `rcl_interfaces`; the same in
//! Humble, Jazzy and Rolling for these types), without their comments. A
//! schema's data is the root type's definition, then each dependency once,
//! depth first, in sorted order of the names as the definitions spell them
//! (a bare `Vector3` inside `geometry_msgs` is `geometry_msgs/Vector3`),
//! each introduced by a line of 80 `=` and `MSG: pkg/Type`:
//!
//! ```text
//! std_msgs/Header header
//! ...
//!
//! ================================================================================
//! MSG: std_msgs/Header
//! builtin_interfaces/Time stamp
//! string frame_id
//!
//! ================================================================================
//! MSG: builtin_interfaces/Time
//! ...
//! ```

use std::collections::BTreeSet;

/// The separator line before each dependency's definition.
pub const SEPARATOR: &str =
    "================================================================================";

/// Every definition, by `pkg/Type` (as dependencies name them).
const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    (
        "sensor_msgs/JointState",
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    ),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ),
    (
        "geometry_msgs/Transform",
        "Vector3 translation\nQuaternion rotation\n",
    ),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    ),
    (
        "geometry_msgs/Pose",
        "Point position\nQuaternion orientation\n",
    ),
    (
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\nPose pose\n",
    ),
    (
        "tf2_msgs/TFMessage",
        "geometry_msgs/TransformStamped[] transforms\n",
    ),
    ("diagnostic_msgs/KeyValue", "string key\nstring value\n"),
    (
        "diagnostic_msgs/DiagnosticStatus",
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\nbyte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values\n",
    ),
    (
        "diagnostic_msgs/DiagnosticArray",
        "std_msgs/Header header\nDiagnosticStatus[] status\n",
    ),
];

const PRIMITIVES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// `pkg/Type` of `pkg/msg/Type` (or of `pkg/Type`).
fn short_name(type_name: &str) -> String {
    match type_name.split('/').collect::<Vec<_>>()[..] {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => type_name.to_owned(),
    }
}

/// The definition of `pkg/Type` or `pkg/msg/Type`, if the recorder has it.
pub fn definition(type_name: &str) -> Option<&'static str> {
    let short = short_name(type_name);
    DEFINITIONS
        .iter()
        .find(|(n, _)| *n == short)
        .map(|(_, d)| *d)
}

/// The non-primitive field types of a definition, qualified with the
/// package of `owner` where they are bare, in sorted order.
fn dependencies(owner: &str, text: &str) -> BTreeSet<String> {
    let package = owner.split('/').next().unwrap_or("");
    text.lines()
        .map(str::trim_start)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split_whitespace().next())
        .map(|ty| ty.split(['[', '<']).next().unwrap_or(ty))
        .filter(|ty| !PRIMITIVES.contains(ty))
        .map(|ty| {
            if ty.contains('/') {
                ty.to_owned()
            } else {
                format!("{package}/{ty}")
            }
        })
        .collect()
}

/// The schema data of `type_name` (`sensor_msgs/msg/JointState`): its
/// definition and every dependency's, as rosbag2 writes them; `None` for
/// a type (or a dependency) the recorder has no definition of.
pub fn full_text(type_name: &str) -> Option<String> {
    fn append(name: &str, out: &mut String, seen: &mut BTreeSet<String>, depth: u32) -> Option<()> {
        if depth == 0 {
            return None;
        }
        let text = definition(name)?;
        out.push_str(text);
        for dep in dependencies(name, text) {
            if seen.insert(dep.clone()) {
                out.push('\n');
                out.push_str(SEPARATOR);
                out.push_str("\nMSG: ");
                out.push_str(&dep);
                out.push('\n');
                append(&dep, out, seen, depth - 1)?;
            }
        }
        Some(())
    }
    let mut out = String::new();
    let mut seen = BTreeSet::new();
    append(&short_name(type_name), &mut out, &mut seen, 16)?;
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dependencies_are_qualified_and_sorted() {
        let d = dependencies(
            "geometry_msgs/TransformStamped",
            definition("geometry_msgs/msg/TransformStamped").unwrap(),
        );
        assert_eq!(
            d.into_iter().collect::<Vec<_>>(),
            ["geometry_msgs/Transform", "std_msgs/Header"]
        );
        let d = dependencies(
            "diagnostic_msgs/DiagnosticStatus",
            definition("diagnostic_msgs/DiagnosticStatus").unwrap(),
        );
        assert_eq!(
            d.into_iter().collect::<Vec<_>>(),
            ["diagnostic_msgs/KeyValue"]
        );
    }

    #[test]
    fn full_text_lists_each_dependency_once_depth_first() {
        let t = full_text("tf2_msgs/msg/TFMessage").unwrap();
        let sections: Vec<&str> = t
            .split(&format!("\n{SEPARATOR}\n"))
            .map(|s| s.lines().next().unwrap())
            .collect();
        assert_eq!(
            sections,
            [
                "geometry_msgs/TransformStamped[] transforms",
                "MSG: geometry_msgs/TransformStamped",
                "MSG: geometry_msgs/Transform",
                "MSG: geometry_msgs/Quaternion",
                "MSG: geometry_msgs/Vector3",
                "MSG: std_msgs/Header",
                "MSG: builtin_interfaces/Time",
            ]
        );
        let j = full_text("sensor_msgs/msg/JointState").unwrap();
        assert!(j.starts_with("std_msgs/Header header\n"));
        assert!(j.ends_with("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
        assert_eq!(full_text("sensor_msgs/msg/Image"), None);
    }

    #[test]
    fn every_definition_resolves() {
        for (name, _) in DEFINITIONS {
            assert!(full_text(name).is_some(), "{name}");
        }
    }
}
