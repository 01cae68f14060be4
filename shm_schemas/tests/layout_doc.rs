//! Keeps `docs/SCHEMAS.md` in step with the Rust definitions.
//!
//! Parses the doc's layout tables (`### Name (S bytes, align A)`, a
//! `Type name: ` line, rows `| offset | size | type | field | meaning |`), its
//! enum tables (`### enum Name`, rows `| value | name | meaning |`), its value
//! tables (`### values module`, rows `| value | NAME | meaning |`), its flag
//! tables (`### flags module`, rows `| 1 << bit | NAME | meaning |`) and its
//! service table, and checks every number against `offset_of!`, `size_of`,
//! `align_of`, the `#[type_name]` strings and the constants. Non-Rust clients
//! (Python ctypes, C++) are written from the doc, so a drift here would make
//! them misread bytes.

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use shm_schemas::{
    CameraFrameHeader, CartesianTarget, ClassDims, CommandKind, CommandRequest, CommandResponse,
    DaemonLimits, DaemonMode, DaemonStatus, DemoRequest, DemoSample, DmpModel, ENCODING_RGB8,
    ErrorCode, GraspDemonstration, GraspOutcome, GraspResult, GraspSceneSpec, GraspTrial,
    IkCycleTrace, JointCommand, JointCommandMode, JointState, LatencySummary, MAX_DEMO_SAMPLES,
    MAX_DMP_WEIGHTS_PER_DIM, MAX_JOINTS, MAX_MODEL_CLASSES, MAX_MODEL_POINTS, MAX_OBSTACLES,
    MAX_PATH_POSES, MAX_TRACED_MODE_REQUESTS, MAX_TRACKED_OBSTACLES, ModelRejection, MotionState,
    MpcPlan, ObstacleClassModel, ObstacleTracks, ObstacleTruth, PathPose, PosePath, TaskCycleTrace,
    TaskModel, TaskSetpoint, TaskStage, TrackedObstacle, WorldTruth, demo_status, grasp_phase,
    ik_flags, joint_state_flags, model_point_flags, plan_flags, safety_flags, services,
    setpoint_flags, target_flags, trace_flags, traced_mode_request, traced_motion, world_flags,
};

const DOC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/SCHEMAS.md");

fn doc() -> String {
    std::fs::read_to_string(DOC_PATH)
        .unwrap_or_else(|e| panic!("cannot read {DOC_PATH}: {e} (the bus contract must exist)"))
}

/// One field as the compiler lays it out.
struct Field {
    name: &'static str,
    offset: usize,
    size: usize,
    /// `core::any::type_name` of the field type, e.g. `[f64; 8]`.
    rust_type: &'static str,
}

/// One struct as the compiler lays it out.
struct Layout {
    name: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

fn field_info<T, F>(_: fn(&T) -> &F) -> (usize, &'static str) {
    (size_of::<F>(), std::any::type_name::<F>())
}

macro_rules! layout {
    ($t:ident { $($f:ident),* $(,)? }) => {{
        Layout {
            name: stringify!($t),
            // SAFETY: `type_name` only returns the `#[type_name]` string.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$({
                let (size, rust_type) = field_info(|s: &$t| &s.$f);
                Field { name: stringify!($f), offset: offset_of!($t, $f), size, rust_type }
            }),*],
        }
    }};
}

/// Every payload with every field. A field missing here but present in the
/// struct is caught by the gap-free coverage check against the struct size.
fn layouts() -> Vec<Layout> {
    vec![
        layout!(JointState {
            stamp_ns,
            seq,
            q_rad,
            qd_rad_s,
            tau_nm,
            joint_count,
            status_flags,
            last_command_seq,
        }),
        layout!(JointCommand {
            stamp_ns,
            seq,
            q_rad,
            qd_ff_rad_s,
            joint_count,
            mode,
            source_frame_stamp_ns,
            source_state_stamp_ns,
        }),
        layout!(CartesianTarget {
            stamp_ns,
            seq,
            base_p_target_m,
            base_quat_target_xyzw,
            max_speed_m_s,
            flags,
            reserved,
        }),
        layout!(TaskSetpoint {
            stamp_ns,
            seq,
            motion_id,
            valid_for_ns,
            base_p_ee_m,
            base_quat_ee_xyzw,
            base_v_ee_m_s,
            base_w_ee_rad_s,
            q_posture_rad,
            joint_count,
            flags,
            source_frame_stamp_ns,
        }),
        layout!(TrackedObstacle {
            base_p_m,
            base_v_m_s,
            position_sigma_m,
            velocity_sigma_m_s,
            radius_m,
            height_m,
            measured_stamp_ns,
            id,
            class_id,
        }),
        layout!(ObstacleTracks {
            stamp_ns,
            seq,
            source_frame_stamp_ns,
            tracks,
            count,
            reserved,
        }),
        layout!(MpcPlan {
            stamp_ns,
            seq,
            motion_id,
            step_ns,
            base_p_m,
            point_count,
            flags,
        }),
        layout!(LatencySummary {
            p50_ns,
            p99_ns,
            p999_ns,
            max_ns,
        }),
        layout!(DaemonStatus {
            stamp_ns,
            seq,
            ik_cycles,
            ik_overruns,
            ik_skipped_cycles,
            stale_events,
            rejected_commands,
            motion_id,
            ik_step_allocations,
            ik_period_ns,
            ik_rate_hz,
            ik_lateness,
            ik_compute,
            q_measured_rad,
            q_command_rad,
            base_p_ee_m,
            base_quat_ee_xyzw,
            base_p_goal_m,
            goal_position_error_m,
            goal_orientation_error_rad,
            mode,
            safety_flags,
            ik_flags,
            motion_state,
            motion_error,
            joint_count,
            task_cycles,
            task_overruns,
            task_compute,
            model_id,
            model_pending_id,
            models_adopted,
            models_rejected,
            model_rejected_id,
            model_rejection_value,
            model_rejection_limit,
            model_rejection,
            model_rejection_index,
            model_rejection_axis,
            reserved,
            ssm_separation_m,
            ssm_protective_distance_m,
            ssm_speed_scale,
            ssm_min_separation_m,
            ssm_stops,
            ssm_stop_cycles,
            ssm_scaled_cycles,
            perception_frame_age_ns,
            perception_frames_missed,
            perception_frames_late,
            task_worst_cycle,
            task_worst_compute_ns,
            task_worst_stage_ns,
            task_worst_frames,
            task_worst_stage,
        }),
        layout!(CommandRequest {
            stamp_ns,
            seq,
            target,
            q_target_rad,
            joint_count,
            kind,
            path_id,
        }),
        layout!(CommandResponse {
            stamp_ns,
            request_seq,
            motion_id,
            detail_value,
            detail_index,
            error,
        }),
        layout!(DaemonLimits {
            stamp_ns,
            seq,
            workspace_min_m,
            workspace_max_m,
            joint_lower_rad,
            joint_upper_rad,
            joint_velocity_rad_s,
            joint_limit_margin_rad,
            joint_accel_limit_rad_s2,
            setpoint_max_speed_m_s,
            setpoint_max_angular_speed_rad_s,
            following_error_limit_rad,
            request_max_age_ns,
            request_max_lead_ns,
            joint_state_max_age_ns,
            perception_max_age_ns,
            ik_period_ns,
            task_period_ns,
            tracker_class_count,
            joint_count,
        }),
        layout!(CameraFrameHeader {
            stamp_ns,
            seq,
            width_px,
            height_px,
            stride_bytes,
            encoding,
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            base_p_camera_m,
            base_quat_camera_xyzw,
            render_start_ns,
            publish_ns,
        }),
        layout!(ObstacleTruth {
            base_p_m,
            base_v_m_s,
            radius_m,
            height_m,
            class_id,
            active,
        }),
        layout!(WorldTruth {
            stamp_ns,
            seq,
            obstacles,
            object_base_p_m,
            goal_base_p_m,
            ee_base_p_m,
            min_separation_m,
            obstacle_count,
            collisions,
            flags,
            contacts_while_moving,
            min_separation_while_moving_m,
        }),
        layout!(ObstacleClassModel {
            theta_m2,
            weight,
            dims,
            reserved,
            top_m,
        }),
        layout!(TaskModel {
            stamp_ns,
            seq,
            model_id,
            period_ns,
            base_p_nominal_m,
            point_flags,
            classes,
            point_count,
            class_count,
            dmp,
        }),
        layout!(DmpModel {
            execution_time_s,
            alpha_y,
            beta_y,
            base_p_start_m,
            base_p_goal_m,
            weights,
            weights_per_dim,
            reserved,
        }),
        layout!(PathPose {
            base_p_ee_m,
            base_quat_ee_xyzw,
            hand_opening,
        }),
        layout!(PosePath {
            stamp_ns,
            seq,
            path_id,
            dt_ns,
            pose_count,
            reserved,
            poses,
        }),
        layout!(GraspSceneSpec {
            object_base_p_m,
            object_radius_m,
            object_height_m,
            table_z_m,
            hand_offset_m,
            table_clearance_m,
            capture_radius_m,
            workspace_min_m,
            workspace_max_m,
        }),
        layout!(GraspTrial {
            stamp_ns,
            seq,
            trial_id,
            phase,
            reserved,
            scene,
        }),
        layout!(GraspOutcome {
            stamp_ns,
            seq,
            trial_id,
            reward,
            value_m,
            grasp_base_p_m,
            samples,
            result,
            sample_index,
        }),
        layout!(DemoRequest {
            stamp_ns,
            seq,
            request_id,
            object_base_p_m,
            trial,
            degraded_value,
            teacher_seed,
        }),
        layout!(DemoSample {
            t_s,
            base_p_m,
            opening,
        }),
        layout!(GraspDemonstration {
            stamp_ns,
            seq,
            request_id,
            sample_count,
            status,
            samples,
        }),
        layout!(IkCycleTrace {
            stamp_ns,
            seq,
            joint_state_seq,
            setpoint_seq,
            output_seq,
            mode_requests,
            mode_request_count,
            flags,
            tracks_seq,
        }),
        layout!(TaskCycleTrace {
            stamp_ns,
            seq,
            joint_state_seq,
            first_frame_seq,
            last_frame_seq,
            frame_count,
            mode,
            fault_word,
            model_seq,
            model_stamp_ns,
            output_seq,
            motion_requests,
            motion_kind,
            motion_id,
            motion_path_id,
            motion_speed_m_s,
            motion_position_m,
            motion_quat_xyzw,
            motion_q_rad,
            flags,
            step_us,
            speed_scale,
        }),
    ]
}

/// A documented row: offset, size, type, field.
#[derive(Debug)]
struct DocRow {
    offset: usize,
    size: usize,
    ty: String,
    field: String,
    line: usize,
}

#[derive(Debug, Default)]
struct DocLayout {
    size: usize,
    align: usize,
    type_name: Option<String>,
    rows: Vec<DocRow>,
    line: usize,
}

/// Table cells of a markdown row, trimmed; `None` for a non-row or a separator.
fn cells(line: &str) -> Option<Vec<String>> {
    let t = line.trim();
    if !t.starts_with('|') || !t.ends_with('|') || t.len() < 2 {
        return None;
    }
    let cells: Vec<String> = t[1..t.len() - 1]
        .split('|')
        .map(|c| c.trim().trim_matches('`').to_owned())
        .collect();
    if cells
        .iter()
        .all(|c| !c.is_empty() && c.chars().all(|ch| matches!(ch, '-' | ':')))
    {
        return None;
    }
    Some(cells)
}

/// Parses `Name (S bytes, align A)` from a `### ` heading.
fn parse_layout_heading(h: &str) -> Option<(String, usize, usize)> {
    let (name, rest) = h.split_once(" (")?;
    let rest = rest.strip_suffix(')')?;
    let (size, align) = rest.split_once(" bytes, align ")?;
    Some((
        name.trim().to_owned(),
        size.parse().ok()?,
        align.parse().ok()?,
    ))
}

#[derive(Default)]
struct Doc {
    layouts: BTreeMap<String, DocLayout>,
    enums: BTreeMap<String, Vec<(u32, String, usize)>>,
    values: BTreeMap<String, Vec<(u32, String, usize)>>,
    flags: BTreeMap<String, Vec<(u32, String, usize)>>,
}

enum Section {
    None,
    Layout(String),
    Enum(String),
    Values(String),
    Flags(String),
}

fn parse(text: &str) -> Doc {
    let mut doc = Doc::default();
    let mut section = Section::None;
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        if let Some(h) = line.strip_prefix("### ") {
            section = if let Some(name) = h.strip_prefix("enum ") {
                doc.enums.entry(name.trim().to_owned()).or_default();
                Section::Enum(name.trim().to_owned())
            } else if let Some(name) = h.strip_prefix("values ") {
                doc.values.entry(name.trim().to_owned()).or_default();
                Section::Values(name.trim().to_owned())
            } else if let Some(name) = h.strip_prefix("flags ") {
                doc.flags.entry(name.trim().to_owned()).or_default();
                Section::Flags(name.trim().to_owned())
            } else if let Some((name, size, align)) = parse_layout_heading(h) {
                let old = doc.layouts.insert(
                    name.clone(),
                    DocLayout {
                        size,
                        align,
                        line: n,
                        ..DocLayout::default()
                    },
                );
                assert!(old.is_none(), "line {n}: layout {name} documented twice");
                Section::Layout(name)
            } else {
                Section::None
            };
            continue;
        }
        if line.starts_with("## ") {
            section = Section::None;
            continue;
        }
        match &section {
            Section::None => {}
            Section::Layout(name) => {
                let l = doc.layouts.get_mut(name).expect("inserted at the heading");
                if let Some(rest) = line.strip_prefix("Type name: `") {
                    let tn = rest.split('`').next().unwrap_or_default();
                    l.type_name = Some(tn.to_owned());
                } else if let Some(c) = cells(line) {
                    if c[0] == "offset" {
                        assert_eq!(
                            c[..4],
                            ["offset", "size", "type", "field"],
                            "line {n}: layout table header"
                        );
                        continue;
                    }
                    assert!(c.len() >= 4, "line {n}: a layout row needs 4+ cells");
                    let num = |s: &str, what: &str| -> usize {
                        s.parse()
                            .unwrap_or_else(|_| panic!("line {n}: {what} '{s}' is not a number"))
                    };
                    l.rows.push(DocRow {
                        offset: num(&c[0], "offset"),
                        size: num(&c[1], "size"),
                        ty: c[2].clone(),
                        field: c[3].clone(),
                        line: n,
                    });
                }
            }
            Section::Enum(name) | Section::Values(name) => {
                if let Some(c) = cells(line) {
                    if c[0] == "value" {
                        continue;
                    }
                    let v = c[0]
                        .parse()
                        .unwrap_or_else(|_| panic!("line {n}: enum value '{}'", c[0]));
                    let table = if matches!(section, Section::Enum(_)) {
                        &mut doc.enums
                    } else {
                        &mut doc.values
                    };
                    table
                        .get_mut(name)
                        .expect("inserted")
                        .push((v, c[1].clone(), n));
                }
            }
            Section::Flags(name) => {
                if let Some(c) = cells(line) {
                    if c[0] == "bit" {
                        continue;
                    }
                    let bit: u32 = c[0]
                        .strip_prefix("1 << ")
                        .and_then(|b| b.parse().ok())
                        .unwrap_or_else(|| panic!("line {n}: flag bit '{}' is not `1 << N`", c[0]));
                    doc.flags
                        .get_mut(name)
                        .expect("inserted")
                        .push((1u32 << bit, c[1].clone(), n));
                }
            }
        }
    }
    doc
}

/// `f64[8]` -> `[f64; 8]`, `ObstacleTruth[10]` -> `[ObstacleTruth; 10]`; a
/// struct name or a primitive as is.
fn rust_type_of_doc_type(ty: &str) -> String {
    if let Some((elem, rest)) = ty.split_once('[') {
        let count = rest.trim_end_matches(']');
        format!("[{elem}; {count}]")
    } else {
        ty.to_owned()
    }
}

/// `core::any::type_name` without module paths:
/// `[shm_schemas::world::ObstacleTruth; 10]` -> `[ObstacleTruth; 10]`.
fn without_paths(rust_type: &str) -> String {
    let mut out = String::new();
    let mut word = String::new();
    for ch in rust_type.chars().chain(core::iter::once(' ')) {
        if ch.is_alphanumeric() || ch == '_' || ch == ':' {
            word.push(ch);
        } else {
            out.push_str(word.rsplit("::").next().unwrap_or_default());
            word.clear();
            out.push(ch);
        }
    }
    out.pop();
    out
}

#[test]
fn documented_layouts_match_the_rust_structs() {
    let doc = parse(&doc());
    let layouts = layouts();
    let mut problems = Vec::new();
    for l in &layouts {
        let Some(d) = doc.layouts.get(l.name) else {
            problems.push(format!(
                "{} has no `### {} (...)` layout table",
                l.name, l.name
            ));
            continue;
        };
        if d.size != l.size || d.align != l.align {
            problems.push(format!(
                "line {}: {} documented as {} bytes, align {}; Rust says {} bytes, align {}",
                d.line, l.name, d.size, d.align, l.size, l.align
            ));
        }
        if d.type_name.as_deref() != Some(l.type_name) {
            problems.push(format!(
                "line {}: {} type name documented as {:?}; Rust says {:?}",
                d.line, l.name, d.type_name, l.type_name
            ));
        }
        for f in &l.fields {
            match d.rows.iter().find(|r| r.field == f.name) {
                None => problems.push(format!("{}.{} is not documented", l.name, f.name)),
                Some(r) => {
                    if (r.offset, r.size) != (f.offset, f.size) {
                        problems.push(format!(
                            "line {}: {}.{} documented at offset {} size {}; Rust says offset {} size {}",
                            r.line, l.name, f.name, r.offset, r.size, f.offset, f.size
                        ));
                    }
                    let want = rust_type_of_doc_type(&r.ty);
                    if want != without_paths(f.rust_type) {
                        problems.push(format!(
                            "line {}: {}.{} documented as type `{}` ({want}); Rust says `{}`",
                            r.line, l.name, f.name, r.ty, f.rust_type
                        ));
                    }
                }
            }
        }
        for r in &d.rows {
            if !l.fields.iter().any(|f| f.name == r.field) {
                problems.push(format!(
                    "line {}: {}.{} is documented but not a field (or missing from this test's list)",
                    r.line, l.name, r.field
                ));
            }
        }
        // Rows in offset order, gap-free, ending at the struct size: a field
        // added in Rust but not here would leave a hole or change the size.
        let mut end = 0;
        for r in &d.rows {
            if r.offset != end {
                problems.push(format!(
                    "line {}: {}.{} starts at {} but the previous row ends at {end} (gap, overlap or order)",
                    r.line, l.name, r.field, r.offset
                ));
            }
            end = r.offset + r.size;
        }
        if end != l.size {
            problems.push(format!(
                "{}: documented rows end at {end}, the struct is {} bytes",
                l.name, l.size
            ));
        }
    }
    for name in doc.layouts.keys() {
        if !layouts.iter().any(|l| l.name == name) {
            problems.push(format!(
                "layout {name} is documented but unknown to this test"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/SCHEMAS.md disagrees with shm_schemas:\n  {}",
        problems.join("\n  ")
    );
}

/// Checks a documented enum table against a decoder, both ways.
fn check_enum(
    doc: &Doc,
    name: &str,
    decode: impl Fn(u32) -> Option<String>,
    problems: &mut Vec<String>,
) {
    let Some(rows) = doc.enums.get(name) else {
        problems.push(format!("no `### enum {name}` table"));
        return;
    };
    for (v, n, line) in rows {
        match decode(*v) {
            Some(actual) if actual == *n => {}
            other => problems.push(format!(
                "line {line}: {name} value {v} documented as {n}; Rust decodes {other:?}"
            )),
        }
    }
    for v in 0..256 {
        if let Some(actual) = decode(v)
            && !rows.iter().any(|(dv, _, _)| *dv == v)
        {
            problems.push(format!("{name}::{actual} = {v} is not documented"));
        }
    }
}

#[test]
fn documented_enum_values_match_the_rust_enums() {
    let doc = parse(&doc());
    let mut problems = Vec::new();
    macro_rules! check {
        ($t:ident) => {
            check_enum(
                &doc,
                stringify!($t),
                |v| $t::from_u32(v).map(|k| format!("{k:?}")),
                &mut problems,
            )
        };
    }
    check!(JointCommandMode);
    check!(DaemonMode);
    check!(MotionState);
    check!(CommandKind);
    check!(ErrorCode);
    check!(ModelRejection);
    check!(ClassDims);
    check!(GraspResult);
    check!(TaskStage);
    for name in doc.enums.keys() {
        if ![
            "JointCommandMode",
            "DaemonMode",
            "MotionState",
            "CommandKind",
            "ErrorCode",
            "ModelRejection",
            "ClassDims",
            "GraspResult",
            "TaskStage",
        ]
        .contains(&name.as_str())
        {
            problems.push(format!("enum {name} documented but unknown to this test"));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/SCHEMAS.md enums disagree with shm_schemas:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn documented_value_constants_match_the_rust_constants() {
    let known: &[(&str, &[(&str, u32)])] = &[
        (
            "grasp_phase",
            &[
                ("BEGIN", grasp_phase::BEGIN),
                ("CLOSE", grasp_phase::CLOSE),
                ("ABORT", grasp_phase::ABORT),
            ],
        ),
        (
            "demo_status",
            &[("OK", demo_status::OK), ("DECLINED", demo_status::DECLINED)],
        ),
        (
            "traced_mode_request",
            &[
                ("HOLD", traced_mode_request::HOLD),
                ("RESUME", traced_mode_request::RESUME),
                ("ESTOP", traced_mode_request::ESTOP),
                ("RESET", traced_mode_request::RESET),
            ],
        ),
        (
            "traced_motion",
            &[
                ("CARTESIAN", traced_motion::CARTESIAN),
                ("JOINT", traced_motion::JOINT),
                ("TASK", traced_motion::TASK),
                ("PATH", traced_motion::PATH),
            ],
        ),
    ];
    let doc = parse(&doc());
    let mut problems = Vec::new();
    for (module, consts) in known {
        let Some(rows) = doc.values.get(*module) else {
            problems.push(format!("no `### values {module}` table"));
            continue;
        };
        for (name, value) in *consts {
            match rows.iter().find(|(_, n, _)| n == name) {
                None => problems.push(format!("{module}::{name} is not documented")),
                Some((v, _, line)) if v != value => problems.push(format!(
                    "line {line}: {module}::{name} documented as {v}; Rust says {value}"
                )),
                Some(_) => {}
            }
        }
        for (_, name, line) in rows {
            if !consts.iter().any(|(n, _)| n == name) {
                problems.push(format!(
                    "line {line}: {module}::{name} is documented but not a constant"
                ));
            }
        }
    }
    for module in doc.values.keys() {
        if !known.iter().any(|(m, _)| m == module) {
            problems.push(format!(
                "values {module} documented but unknown to this test"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/SCHEMAS.md value constants disagree with shm_schemas:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn documented_flag_bits_match_the_rust_constants() {
    use joint_state_flags as js;
    use safety_flags as sf;
    let known: &[(&str, &[(&str, u32)])] = &[
        (
            "joint_state_flags",
            &[
                ("WATCHDOG_HOLD", js::WATCHDOG_HOLD),
                ("FAULT_INJECTION_ACTIVE", js::FAULT_INJECTION_ACTIVE),
                ("SATURATED", js::SATURATED),
                ("NO_COMMAND_YET", js::NO_COMMAND_YET),
            ],
        ),
        (
            "target_flags",
            &[("HAS_ORIENTATION", target_flags::HAS_ORIENTATION)],
        ),
        (
            "setpoint_flags",
            &[
                ("POSTURE_VALID", setpoint_flags::POSTURE_VALID),
                ("FINAL", setpoint_flags::FINAL),
                ("PERCEPTION_STALE", setpoint_flags::PERCEPTION_STALE),
            ],
        ),
        (
            "safety_flags",
            &[
                ("JOINT_STATE_STALE", sf::JOINT_STATE_STALE),
                ("SETPOINT_STALE", sf::SETPOINT_STALE),
                ("COMMAND_REJECTED", sf::COMMAND_REJECTED),
                ("ESTOP_LATCHED", sf::ESTOP_LATCHED),
                ("NO_RT_PRIORITY", sf::NO_RT_PRIORITY),
                ("BAD_PEER_SAMPLE", sf::BAD_PEER_SAMPLE),
                ("FOLLOWING_ERROR", sf::FOLLOWING_ERROR),
                ("PERCEPTION_STALE", sf::PERCEPTION_STALE),
                ("SEPARATION_STOP", sf::SEPARATION_STOP),
                ("SPEED_SCALED", sf::SPEED_SCALED),
                ("SIMULATION_RELAXED", sf::SIMULATION_RELAXED),
            ],
        ),
        (
            "ik_flags",
            &[
                ("NEAR_SINGULAR", ik_flags::NEAR_SINGULAR),
                ("JOINT_LIMIT_ACTIVE", ik_flags::JOINT_LIMIT_ACTIVE),
                ("VELOCITY_LIMITED", ik_flags::VELOCITY_LIMITED),
                ("TARGET_NOT_REACHED", ik_flags::TARGET_NOT_REACHED),
            ],
        ),
        ("model_point_flags", &[("WAIT", model_point_flags::WAIT)]),
        (
            "world_flags",
            &[
                ("GRASPED", world_flags::GRASPED),
                ("PLACED", world_flags::PLACED),
                ("DROPPED", world_flags::DROPPED),
                ("IN_COLLISION", world_flags::IN_COLLISION),
                ("MOVING", world_flags::MOVING),
            ],
        ),
        ("plan_flags", &[("SOLVED", plan_flags::SOLVED)]),
        (
            "trace_flags",
            &[
                ("HAS_JOINT_STATE", trace_flags::HAS_JOINT_STATE),
                ("HAS_SETPOINT", trace_flags::HAS_SETPOINT),
                ("HAS_OUTPUT", trace_flags::HAS_OUTPUT),
                ("INCOMPLETE", trace_flags::INCOMPLETE),
                ("HAS_MODEL", trace_flags::HAS_MODEL),
                ("HAS_MOTION", trace_flags::HAS_MOTION),
                (
                    "MOTION_HAS_ORIENTATION",
                    trace_flags::MOTION_HAS_ORIENTATION,
                ),
                ("MOTION_HAS_SPEED", trace_flags::MOTION_HAS_SPEED),
                ("PATH_FOUND", trace_flags::PATH_FOUND),
                ("HAS_TRACKS", trace_flags::HAS_TRACKS),
            ],
        ),
    ];
    let doc = parse(&doc());
    let mut problems = Vec::new();
    for (module, consts) in known {
        let Some(rows) = doc.flags.get(*module) else {
            problems.push(format!("no `### flags {module}` table"));
            continue;
        };
        for (name, value) in *consts {
            match rows.iter().find(|(_, n, _)| n == name) {
                None => problems.push(format!("{module}::{name} is not documented")),
                Some((v, _, line)) if v != value => problems.push(format!(
                    "line {line}: {module}::{name} documented as {v:#x}; Rust says {value:#x}"
                )),
                Some(_) => {}
            }
        }
        for (_, name, line) in rows {
            if !consts.iter().any(|(n, _)| n == name) {
                problems.push(format!(
                    "line {line}: {module}::{name} is documented but not a constant"
                ));
            }
        }
    }
    for module in doc.flags.keys() {
        if !known.iter().any(|(m, _)| m == module) {
            problems.push(format!(
                "flags {module} documented but unknown to this test"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/SCHEMAS.md flags disagree with shm_schemas:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn documented_services_and_constants_match_shm_schemas() {
    let text = doc();
    let service_rows: Vec<Vec<String>> = text
        .lines()
        .filter_map(cells)
        .filter(|c| c[0].starts_with("apprentice/"))
        .collect();
    for service in [
        services::JOINT_STATE,
        services::JOINT_STATE_EVENT,
        services::JOINT_COMMAND,
        services::JOINT_COMMAND_EVENT,
        services::TASK_SETPOINT,
        services::STATUS,
        services::COMMAND,
        services::LIMITS,
        services::CAMERA_TOP,
        services::CAMERA_TOP_EVENT,
        services::WORLD_TRUTH,
        services::TASK_MODEL,
        services::POSE_PATH,
        services::GRASP_TRIAL,
        services::GRASP_OUTCOME,
        services::DEMO_REQUEST,
        services::GRASP_DEMONSTRATION,
        services::TRACE_IK,
        services::TRACE_TASK,
    ] {
        assert!(
            service_rows.iter().any(|c| c[0] == service),
            "service {service} is missing from the services table"
        );
    }
    // The payload type name column of the fixed-size services.
    // SAFETY (all): `type_name` only returns the `#[type_name]` string.
    let payloads: &[(&str, &[&str])] = unsafe {
        &[
            (services::JOINT_STATE, &[JointState::type_name()]),
            (services::JOINT_COMMAND, &[JointCommand::type_name()]),
            (services::TASK_SETPOINT, &[TaskSetpoint::type_name()]),
            (services::OBSTACLE_TRACKS, &[ObstacleTracks::type_name()]),
            (services::MPC_PLAN, &[MpcPlan::type_name()]),
            (services::STATUS, &[DaemonStatus::type_name()]),
            (
                services::COMMAND,
                &[CommandRequest::type_name(), CommandResponse::type_name()],
            ),
            (services::LIMITS, &[DaemonLimits::type_name()]),
            (services::WORLD_TRUTH, &[WorldTruth::type_name()]),
            (services::TASK_MODEL, &[TaskModel::type_name()]),
            (services::POSE_PATH, &[PosePath::type_name()]),
            (services::GRASP_TRIAL, &[GraspTrial::type_name()]),
            (services::GRASP_OUTCOME, &[GraspOutcome::type_name()]),
            (services::DEMO_REQUEST, &[DemoRequest::type_name()]),
            (
                services::GRASP_DEMONSTRATION,
                &[GraspDemonstration::type_name()],
            ),
            (services::TRACE_IK, &[IkCycleTrace::type_name()]),
            (services::TRACE_TASK, &[TaskCycleTrace::type_name()]),
        ]
    };
    for (service, type_names) in payloads {
        let row = service_rows
            .iter()
            .find(|c| c[0] == *service)
            .expect("checked above");
        let documented: Vec<&str> = row
            .get(2)
            .map(|c| c.split(" / ").map(|n| n.trim().trim_matches('`')).collect())
            .unwrap_or_default();
        for tn in *type_names {
            assert!(
                documented.contains(tn),
                "the services table must name {tn} for {service}, it says {:?}",
                row.get(2)
            );
        }
    }
    assert!(
        text.contains(&format!("`{}`", services::PREFIX_ENV)),
        "the doc must name the prefix variable {}",
        services::PREFIX_ENV
    );
    assert!(
        text.contains(&format!("MAX_JOINTS = {MAX_JOINTS}")),
        "the doc must state MAX_JOINTS = {MAX_JOINTS}"
    );
    assert!(
        text.contains(&format!("MAX_OBSTACLES = {MAX_OBSTACLES}")),
        "the doc must state MAX_OBSTACLES = {MAX_OBSTACLES}"
    );
    assert!(
        text.contains(&format!("ObstacleTruth[{MAX_OBSTACLES}]")),
        "WorldTruth.obstacles must be documented as ObstacleTruth[{MAX_OBSTACLES}]"
    );
    for (name, value) in [
        ("MAX_MODEL_POINTS", MAX_MODEL_POINTS),
        ("MAX_MODEL_CLASSES", MAX_MODEL_CLASSES),
        ("MAX_DMP_WEIGHTS_PER_DIM", MAX_DMP_WEIGHTS_PER_DIM),
        ("MAX_PATH_POSES", MAX_PATH_POSES),
        ("MAX_DEMO_SAMPLES", MAX_DEMO_SAMPLES),
        ("MAX_TRACED_MODE_REQUESTS", MAX_TRACED_MODE_REQUESTS),
        ("MAX_TRACKED_OBSTACLES", MAX_TRACKED_OBSTACLES),
    ] {
        assert!(
            text.contains(&format!("{name} = {value}")),
            "the doc must state {name} = {value}"
        );
    }
    assert!(
        text.contains(&format!("ObstacleClassModel[{MAX_MODEL_CLASSES}]")),
        "TaskModel.classes must be documented as ObstacleClassModel[{MAX_MODEL_CLASSES}]"
    );
    for (doc_type, what) in [
        (format!("PathPose[{MAX_PATH_POSES}]"), "PosePath.poses"),
        (
            format!("DemoSample[{MAX_DEMO_SAMPLES}]"),
            "GraspDemonstration.samples",
        ),
    ] {
        assert!(
            text.contains(&doc_type),
            "{what} must be documented as {doc_type}"
        );
    }
    assert!(
        text.contains(&format!("ENCODING_RGB8 = {ENCODING_RGB8}")),
        "the doc must state ENCODING_RGB8 = {ENCODING_RGB8}"
    );
}

#[test]
fn path_free_type_names_compare_nested_structs() {
    assert_eq!(
        without_paths("[shm_schemas::world::ObstacleTruth; 10]"),
        "[ObstacleTruth; 10]"
    );
    assert_eq!(
        without_paths("shm_schemas::LatencySummary"),
        "LatencySummary"
    );
    assert_eq!(without_paths("[f64; 8]"), "[f64; 8]");
    assert_eq!(
        rust_type_of_doc_type("ObstacleTruth[10]"),
        "[ObstacleTruth; 10]"
    );
}
