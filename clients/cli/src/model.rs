//! `apprentice model push FILE`: hand a task model (nominal trajectory and
//! obstacle terms) to the daemon and report whether it was adopted.
//!
//! # Model file (TOML)
//!
//! ```toml
//! model_id = 7                       # > 0, reported back in the status
//!
//! # The nominal trajectory, one of:
//! # (a) a minimum-jerk path through waypoints, sampled at the daemon's task
//! #     period exactly as config/task.toml's [task] (same keys and rules):
//! [path]
//! cruise_speed_m_s = 0.2             # peak speed of each segment, m/s
//! min_segment_s = 0.3                # shortest segment, s
//! [[path.waypoints]]
//! name = "ready"
//! p_m = [0.307, 0.0, 0.59]           # base frame, m
//! dwell_s = 0.0                      # held this long, s (0..=10)
//! wait = false                       # hold the nominal here until arrival
//! # ... more waypoints
//!
//! # (b) or explicit points, one per task period (20 ms), base frame, m:
//! # [nominal]
//! # points_m = [[0.307, 0.0, 0.59], [0.307, 0.0, 0.589], ...]
//! # wait = [120]                     # indices of `wait` points (optional)
//!
//! # One obstacle term per tracker class, in class order (red, blue):
//! [[obstacle_term]]
//! class = "red"                      # optional; checked against the tracker's class names
//! theta_m2 = [[0.0025, 0.0, 0.0], [0.0, 0.0025, 0.0], [0.0, 0.0, 0.0025]]  # covariance, m^2
//! # sigma_m = 0.05                   # instead of theta_m2: theta = sigma^2 I
//! weight = 15.0                      # peak value, >= 0
//! dims = "planar"                    # or "spatial" (default planar: x, y only)
//!
//! # Optional: the DMP the nominal was rolled out from (the learner writes
//! # it; the daemon validates it and passes it on, it runs the points):
//! # [dmp]
//! # execution_time_s = 2.0            # tau, s
//! # alpha_y = 25.0
//! # beta_y = 6.25
//! # start_m = [0.3, 0.0, 0.5]         # trained start and goal, base frame, m
//! # goal_m = [0.4, -0.2, 0.2]
//! # weights = [[...], [...], [...]]   # x, y, z rows, 2..=64 weights each
//! ```
//!
//! `clients/cli/models/pick_place.toml` is a complete example: the
//! pick-and-place path of `config/task.toml` with hand-set obstacle terms. The file is checked for syntax, types, unknown
//! keys and what a [`TaskModel`] can hold; the daemon validates the content
//! (finite, inside the MPC workspace, per-step bound, theta positive
//! definite, ...) and its verdict, with the reason, is what this command
//! prints.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use apprentice_daemon::tgp::MIN_JERK_PEAK_RATE;
use apprentice_daemon::tgp::mpc::{ObstacleClass, ObstacleDims};
use apprentice_daemon::tgp::pipeline::{TaskConfig, Waypoint, task_model_from_parts};
use apprentice_learner::bus::handoff::{Handoff, Verdict};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use serde_json::json;
use shm_schemas::{
    DmpModel, MAX_DMP_WEIGHTS_PER_DIM, MAX_MODEL_CLASSES, MAX_MODEL_POINTS, TaskModel,
};

use crate::AnyError;
use crate::client::ClientError;

/// The model file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    model_id: u64,
    path: Option<PathSection>,
    nominal: Option<NominalSection>,
    #[serde(default)]
    obstacle_term: Vec<TermSection>,
    dmp: Option<DmpSection>,
}

/// The DMP behind the nominal (`apprentice-learner` writes it).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DmpSection {
    execution_time_s: f64,
    alpha_y: f64,
    beta_y: f64,
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    start_m: [f64; 3],
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    goal_m: [f64; 3],
    /// One row per axis (x, y, z), the same length each.
    weights: Vec<Vec<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PathSection {
    cruise_speed_m_s: f64,
    min_segment_s: f64,
    waypoints: Vec<Waypoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NominalSection {
    #[serde(deserialize_with = "apprentice_daemon::exact::vec_of_arrays")]
    points_m: Vec<[f64; 3]>,
    #[serde(default)]
    wait: Vec<usize>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TermSection {
    class: Option<String>,
    #[serde(default, deserialize_with = "apprentice_daemon::exact::option_matrix")]
    theta_m2: Option<[[f64; 3]; 3]>,
    sigma_m: Option<f64>,
    weight: f64,
    dims: Option<String>,
    top_m: Option<f64>,
}

/// A model file that cannot become a [`TaskModel`].
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// File.
        file: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, a missing or unknown key, a wrong type.
    #[error("{file}: {source}")]
    Parse {
        /// File.
        file: String,
        /// Cause (with line and key).
        #[source]
        source: toml::de::Error,
    },
    /// A value does not fit or contradicts another.
    #[error("{file}: `{key}`: {problem}")]
    Invalid {
        /// File.
        file: String,
        /// Key, dotted.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// The daemon's embedded task config (the period and tracker classes)
    /// could not be loaded: a build defect.
    #[error("the embedded task config: {0}")]
    Config(String),
}

/// Reads `path` into a task model (see the module docs for the format).
pub fn load(path: &Path) -> Result<Box<TaskModel>, ModelFileError> {
    let file = path.display().to_string();
    let text = apprentice_daemon::files::read_to_string_limited(
        path,
        apprentice_daemon::files::MAX_MODEL_FILE_BYTES,
    )
    .map_err(|source| ModelFileError::Io {
        file: file.clone(),
        source,
    })?;
    parse(&text, &file)
}

/// Parses model-file text; `file` names it in errors.
pub fn parse(text: &str, file: &str) -> Result<Box<TaskModel>, ModelFileError> {
    let f: ModelFile = toml::from_str(text).map_err(|source| ModelFileError::Parse {
        file: file.to_owned(),
        source,
    })?;
    let bad = |key: &str, problem: String| ModelFileError::Invalid {
        file: file.to_owned(),
        key: key.to_owned(),
        problem,
    };
    let mut cfg = TaskConfig::embedded().map_err(|e| ModelFileError::Config(e.to_string()))?;
    if f.model_id == 0 {
        return Err(bad(
            "model_id",
            "0 is reserved for the daemon's built-in model; use an id > 0".into(),
        ));
    }
    let (points, gates) = match (f.path, f.nominal) {
        (Some(p), None) => path_nominal(&mut cfg, p, &bad)?,
        (None, Some(n)) => {
            if n.points_m.len() > MAX_MODEL_POINTS {
                return Err(bad(
                    "nominal.points_m",
                    format!(
                        "{} points; at most {MAX_MODEL_POINTS} fit ({:.1} s at the task period)",
                        n.points_m.len(),
                        MAX_MODEL_POINTS as f64 * cfg.period_s
                    ),
                ));
            }
            let mut gates = vec![None; n.points_m.len()];
            for (k, &i) in n.wait.iter().enumerate() {
                let g = gates.get_mut(i).ok_or_else(|| {
                    bad(
                        &format!("nominal.wait[{k}]"),
                        format!("point {i} does not exist ({} points)", n.points_m.len()),
                    )
                })?;
                *g = Some(i);
            }
            (n.points_m.into_iter().map(Vector3::from).collect(), gates)
        }
        (Some(_), Some(_)) => {
            return Err(bad(
                "path / nominal",
                "give either [path] (waypoints) or [nominal] (points), not both".into(),
            ));
        }
        (None, None) => {
            return Err(bad(
                "path / nominal",
                "the nominal trajectory is missing: add [path] (waypoints) or [nominal] (points)"
                    .into(),
            ));
        }
    };
    if f.obstacle_term.len() > MAX_MODEL_CLASSES {
        return Err(bad(
            "obstacle_term",
            format!(
                "{} terms; at most {MAX_MODEL_CLASSES} fit",
                f.obstacle_term.len()
            ),
        ));
    }
    let mut classes = Vec::with_capacity(f.obstacle_term.len());
    for (i, t) in f.obstacle_term.iter().enumerate() {
        let key = |k: &str| format!("obstacle_term[{i}].{k}");
        if let (Some(name), Some(tracker)) = (&t.class, cfg.tracker.classes.get(i))
            && *name != tracker.name
        {
            return Err(bad(
                &key("class"),
                format!(
                    "{name:?}, but the daemon's tracker class {i} is {:?} (terms go in class order: {})",
                    tracker.name,
                    cfg.tracker
                        .classes
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        let theta_m2 = match (t.theta_m2, t.sigma_m) {
            (Some(rows), None) => Matrix3::from_fn(|r, c| rows[r][c]),
            // A standard deviation: a negative one is a typo, not its square.
            (None, Some(s)) if s.is_finite() && s > 0.0 => Matrix3::identity() * (s * s),
            (None, Some(s)) => {
                return Err(bad(
                    &key("sigma_m"),
                    format!("{s}: must be finite and > 0 (a standard deviation, m)"),
                ));
            }
            _ => {
                return Err(bad(
                    &key("theta_m2"),
                    "give either theta_m2 (3x3, m^2) or sigma_m (theta = sigma^2 I), not both or neither".into(),
                ));
            }
        };
        let dims = match t.dims.as_deref() {
            None | Some("planar") => ObstacleDims::Planar,
            Some("spatial") => ObstacleDims::Spatial,
            Some(other) => {
                return Err(bad(
                    &key("dims"),
                    format!("{other:?}: expected \"planar\" or \"spatial\""),
                ));
            }
        };
        let top_m = t.top_m.unwrap_or(0.0);
        if !(top_m.is_finite() && top_m >= 0.0) {
            return Err(bad(
                &key("top_m"),
                format!("{top_m}: must be finite and >= 0"),
            ));
        }
        classes.push(ObstacleClass {
            dims,
            theta_m2,
            weight: t.weight,
            top_m,
        });
    }
    let mut model =
        task_model_from_parts(&cfg, f.model_id, &points, &gates, &classes).ok_or_else(|| {
            bad(
                "nominal",
                format!("{} points do not fit in {MAX_MODEL_POINTS}", points.len()),
            )
        })?;
    if let Some(d) = f.dmp {
        model.dmp = dmp_model(d, &bad)?;
    }
    Ok(model)
}

/// The `[dmp]` section on the wire (the daemon checks the values).
fn dmp_model(
    d: DmpSection,
    bad: &dyn Fn(&str, String) -> ModelFileError,
) -> Result<DmpModel, ModelFileError> {
    if d.weights.len() != 3 {
        return Err(bad(
            "dmp.weights",
            format!("{} rows; one per axis (x, y, z) expected", d.weights.len()),
        ));
    }
    let n = d.weights[0].len();
    if !(2..=MAX_DMP_WEIGHTS_PER_DIM).contains(&n) {
        return Err(bad(
            "dmp.weights[0]",
            format!("{n} weights; 2..={MAX_DMP_WEIGHTS_PER_DIM} fit"),
        ));
    }
    let mut m = DmpModel {
        execution_time_s: d.execution_time_s,
        alpha_y: d.alpha_y,
        beta_y: d.beta_y,
        base_p_start_m: d.start_m,
        base_p_goal_m: d.goal_m,
        weights_per_dim: n as u32,
        ..DmpModel::default()
    };
    for (dim, row) in d.weights.iter().enumerate() {
        if row.len() != n {
            return Err(bad(
                &format!("dmp.weights[{dim}]"),
                format!("{} weights, but row 0 has {n}", row.len()),
            ));
        }
        m.weights[dim * MAX_DMP_WEIGHTS_PER_DIM..dim * MAX_DMP_WEIGHTS_PER_DIM + n]
            .copy_from_slice(row);
    }
    Ok(m)
}

type Nominal = (Vec<Vector3<f64>>, Vec<Option<usize>>);

/// The minimum-jerk nominal of a `[path]`, with the task config's own
/// sampler ([`TaskConfig::nominal`]), after checking it fits.
fn path_nominal(
    cfg: &mut TaskConfig,
    p: PathSection,
    bad: &dyn Fn(&str, String) -> ModelFileError,
) -> Result<Nominal, ModelFileError> {
    let pos = |v: f64| v.is_finite() && v > 0.0;
    if !pos(p.cruise_speed_m_s) {
        return Err(bad(
            "path.cruise_speed_m_s",
            format!("{} must be finite and > 0", p.cruise_speed_m_s),
        ));
    }
    if !pos(p.min_segment_s) {
        return Err(bad(
            "path.min_segment_s",
            format!("{} must be finite and > 0", p.min_segment_s),
        ));
    }
    if p.waypoints.len() < 2 {
        return Err(bad(
            "path.waypoints",
            format!("{} waypoint(s); a path needs at least 2", p.waypoints.len()),
        ));
    }
    for (i, w) in p.waypoints.iter().enumerate() {
        if !w.p_m.iter().all(|v| v.is_finite()) {
            return Err(bad(
                &format!("path.waypoints[{i}].p_m"),
                format!("{:?} is not finite", w.p_m),
            ));
        }
        if !(w.dwell_s.is_finite() && (0.0..=10.0).contains(&w.dwell_s)) {
            return Err(bad(
                &format!("path.waypoints[{i}].dwell_s"),
                format!("{} must be in 0..=10", w.dwell_s),
            ));
        }
    }
    // The sample count, as `TaskConfig::nominal` will produce it, before
    // producing it (a slow path would otherwise make millions of points).
    let period = cfg.period_s;
    let dwell = |w: &Waypoint| (w.dwell_s / period).round();
    let mut count = 1.0 + dwell(&p.waypoints[0]);
    for pair in p.waypoints.windows(2) {
        let d = (Vector3::from(pair[1].p_m) - Vector3::from(pair[0].p_m)).norm();
        let dur = (MIN_JERK_PEAK_RATE * d / p.cruise_speed_m_s).max(p.min_segment_s);
        count += (dur / period).ceil().max(1.0) + dwell(&pair[1]);
    }
    if count > MAX_MODEL_POINTS as f64 {
        return Err(bad(
            "path",
            format!(
                "the path takes {count} points at the {} ms task period; at most {MAX_MODEL_POINTS} fit ({:.1} s): fewer or closer waypoints, or a higher cruise_speed_m_s",
                period * 1e3,
                MAX_MODEL_POINTS as f64 * period
            ),
        ));
    }
    cfg.task.cruise_speed_m_s = p.cruise_speed_m_s;
    cfg.task.min_segment_s = p.min_segment_s;
    cfg.task.waypoints = p.waypoints;
    Ok(cfg.nominal())
}

/// `apprentice model push FILE`.
/// `model push --id`: the id to publish the file's model under.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdChoice {
    /// This id (> 0).
    Id(u64),
    /// One above every id the daemon holds (active, pending, rejected), so
    /// that the same file can be published again.
    Next,
}

/// Parses `--id`: `next` or an integer > 0.
pub fn parse_id_choice(s: &str) -> Result<IdChoice, String> {
    if s == "next" {
        return Ok(IdChoice::Next);
    }
    match s.parse::<u64>() {
        Ok(0) => {
            Err("0 is reserved for the daemon's built-in model; use an id > 0 or `next`".into())
        }
        Ok(id) => Ok(IdChoice::Id(id)),
        Err(_) => Err(format!("`{s}`: expected `next` or an integer > 0")),
    }
}

pub fn push(
    prefix: Option<&str>,
    file: &Path,
    id: Option<IdChoice>,
    timeout_s: f64,
    json_out: bool,
) -> Result<ExitCode, AnyError> {
    push_with(prefix, file, id, timeout_s, json_out, false)
}

/// [`push`] without printing on stdout (a rejection still goes to stderr):
/// for commands that push a model as one of their steps. Exit code 0
/// adopted, 3 rejected.
pub fn push_quietly(
    prefix: Option<&str>,
    file: &Path,
    timeout_s: f64,
) -> Result<ExitCode, AnyError> {
    push_with(prefix, file, None, timeout_s, false, true)
}

fn push_with(
    prefix: Option<&str>,
    file: &Path,
    id_choice: Option<IdChoice>,
    timeout_s: f64,
    json_out: bool,
    quiet: bool,
) -> Result<ExitCode, AnyError> {
    if !(timeout_s.is_finite() && timeout_s > 0.0) {
        return Err(format!("--timeout {timeout_s}: must be a positive number of seconds").into());
    }
    let mut model = match load(file) {
        Ok(m) => m,
        Err(e) => {
            // A JSON reader gets the refusal on stdout too (exit 2).
            if json_out {
                println!(
                    "{}",
                    json!({"error": "bad_input", "message": e.to_string()})
                );
            }
            return Err(e.into());
        }
    };
    let (points, classes) = (model.point_count, model.class_count);
    let period_s = model.period_ns as f64 * 1e-9;
    let mut handoff = Handoff::connect(prefix, "cli")?;
    match id_choice {
        Some(IdChoice::Id(id)) => model.model_id = id,
        Some(IdChoice::Next) => model.model_id = handoff.next_model_id()?,
        None => {}
    }
    let id = model.model_id;
    let say = |s: &str| {
        if !json_out && !quiet {
            println!("{s}");
        }
    };
    say(&format!(
        "model {id} published ({points} points, {:.1} s; {classes} obstacle classes); waiting for the daemon",
        points as f64 * period_s
    ));
    let verdict =
        handoff.publish_and_wait(&mut model, Duration::from_secs_f64(timeout_s), || {
            say("valid; a task is running: the daemon adopts the model when it ends")
        })?;
    drop(model);
    match verdict {
        Verdict::Adopted { waited_for_task } => {
            if json_out {
                println!(
                    "{}",
                    json!({"model_id": id, "adopted": true, "outcome": "adopted",
                        "points": points, "duration_s": points as f64 * period_s,
                        "classes": classes, "waited_for_task": waited_for_task})
                );
            } else {
                say(&format!("model {id} adopted by the daemon"));
            }
            Ok(ExitCode::SUCCESS)
        }
        Verdict::Rejected {
            rejection: w,
            message,
        } => {
            if json_out {
                println!(
                    "{}",
                    json!({"model_id": id, "adopted": false, "outcome": "rejected",
                        "error": w.code.name(), "message": message,
                        "index": w.index, "axis": w.axis, "value": finite_or_null(w.value),
                        "limit": finite_or_null(w.limit)})
                );
            }
            eprintln!("apprentice: model {id} rejected by the daemon: {message}");
            Ok(ExitCode::from(3))
        }
        Verdict::NoVerdict { pending } => {
            let why = if pending {
                "it is still pending: the running task has not ended"
            } else {
                "the daemon neither adopted nor rejected it"
            };
            let e = ClientError::Bus(format!(
                "model {id}: no verdict within {timeout_s} s ({why})"
            ));
            if json_out {
                println!(
                    "{}",
                    json!({"model_id": id, "adopted": false, "outcome": if pending { "pending" } else { "timeout" },
                        "message": e.to_string()})
                );
            }
            Err(e.into())
        }
    }
}

/// JSON has no NaN or infinity: those become null.
fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() { json!(v) } else { json!(null) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_is_next_or_a_positive_integer_and_anything_else_says_what_it_expects() {
        assert_eq!(parse_id_choice("next"), Ok(IdChoice::Next));
        assert_eq!(parse_id_choice("42"), Ok(IdChoice::Id(42)));
        assert!(parse_id_choice("0").unwrap_err().contains("reserved"));
        for bad in ["", "-1", "Next", "1.5", "18446744073709551616"] {
            let e = parse_id_choice(bad).unwrap_err();
            assert!(
                e.contains("expected `next` or an integer > 0"),
                "{bad}: {e}"
            );
        }
    }

    const EXAMPLE: &str = include_str!("../models/pick_place.toml");

    #[test]
    fn the_example_file_parses_into_a_model_the_daemon_accepts() {
        let m = parse(EXAMPLE, "pick_place.toml").unwrap();
        let cfg = TaskConfig::embedded().unwrap();
        let g = apprentice_daemon::tgp::pipeline::TaskGenerator::new(&cfg).unwrap();
        g.validate_model(&m).unwrap();
        // The path is sampled exactly as the task config's sampler does it.
        let path = toml::from_str::<ModelFile>(EXAMPLE).unwrap().path.unwrap();
        let mut path_cfg = cfg.clone();
        path_cfg.task.cruise_speed_m_s = path.cruise_speed_m_s;
        path_cfg.task.min_segment_s = path.min_segment_s;
        path_cfg.task.waypoints = path.waypoints;
        let (points, gates) = path_cfg.nominal();
        assert_eq!(m.point_count as usize, points.len());
        for (i, (p, gate)) in points.iter().zip(&gates).enumerate() {
            assert_eq!(m.point(i), [p.x, p.y, p.z], "point {i}");
            assert_eq!(m.point_flags[i] != 0, gate.is_some(), "point {i}");
        }
        assert!(
            gates.iter().any(Option::is_some),
            "the example has wait points"
        );
    }

    #[test]
    fn explicit_points_with_nan_parse_and_bad_files_say_what_and_where() {
        let text = "model_id = 4\n[nominal]\npoints_m = [[0.3, 0.0, 0.5], [0.3, nan, 0.5]]\nwait = [1]\n\
                    [[obstacle_term]]\nsigma_m = 0.05\nweight = 1.0\n";
        let m = parse(text, "t.toml").unwrap();
        assert_eq!(m.point_count, 2);
        assert!(m.point(1)[1].is_nan());
        assert_eq!(m.point_flags[1], shm_schemas::model_point_flags::WAIT);

        let err = |text: &str| parse(text, "t.toml").unwrap_err().to_string();
        let e = err("model_id = 4\n[nominal]\npoints_m = [[0.3, 0.0, 0.5]]\nwait = [3]\n");
        assert!(
            e.contains("`nominal.wait[0]`: point 3 does not exist"),
            "{e}"
        );
        let e = err("model_id = 4\n");
        assert!(e.contains("the nominal trajectory is missing"), "{e}");
        let e = err(
            "model_id = 4\n[nominal]\npoints_m = []\n[[obstacle_term]]\nclass = \"green\"\nsigma_m = 0.05\nweight = 1.0\n",
        );
        assert!(e.contains("`obstacle_term[0].class`: \"green\""), "{e}");
        let e = err("model_id = 4\n[nominal]\npoints_m = []\n[[obstacle_term]]\nweight = 1.0\n");
        assert!(e.contains("`obstacle_term[0].theta_m2`"), "{e}");
        let e = err(
            "model_id = 4\n[nominal]\npoints_m = []\n[[obstacle_term]]\nsigma_m = -0.05\nweight = 1.0\n",
        );
        assert!(
            e.contains("`obstacle_term[0].sigma_m`: -0.05: must be finite and > 0"),
            "{e}"
        );
        let e = err("model_id = 4\n[nominal]\npoints_m = [[0.3, 0.0, 0.5, 1.0]]\n");
        assert!(
            e.contains("invalid length 4") && e.contains("points_m"),
            "{e}"
        );
        let e = err("model_id = 4\nbogus = 1\n");
        assert!(e.contains("unknown field `bogus`"), "{e}");
        let e = err(
            "model_id = 4\n[path]\ncruise_speed_m_s = 0.001\nmin_segment_s = 0.3\n\
             [[path.waypoints]]\nname = \"a\"\np_m = [0.3, 0.0, 0.5]\ndwell_s = 0.0\nwait = false\n\
             [[path.waypoints]]\nname = \"b\"\np_m = [0.3, 0.3, 0.5]\ndwell_s = 0.0\nwait = false\n",
        );
        assert!(e.contains("at most 2048 fit"), "{e}");
        let e = err("model_id = 0\n");
        assert!(e.contains("`model_id`: 0 is reserved"), "{e}");
    }

    #[test]
    fn a_dmp_section_lands_in_the_model_and_ragged_weights_are_refused() {
        let base = "model_id = 4\n[nominal]\npoints_m = [[0.3, 0.0, 0.5], [0.3, 0.001, 0.5]]\n\
                    [dmp]\nexecution_time_s = 2.0\nalpha_y = 25.0\nbeta_y = 6.25\n\
                    start_m = [0.3, 0.0, 0.5]\ngoal_m = [0.3, 0.001, 0.5]\n";
        let m = parse(
            &format!("{base}weights = [[1.0, 2.0], [3.0, 4.0], [5.0, -6.5]]\n"),
            "t.toml",
        )
        .unwrap();
        assert_eq!(m.dmp.weights_per_dim, 2);
        assert_eq!(m.dmp.execution_time_s, 2.0);
        assert_eq!(m.dmp.weights[2 * MAX_DMP_WEIGHTS_PER_DIM + 1], -6.5);
        assert_eq!(m.dmp.weights[2], 0.0, "slots past the weights stay zero");
        let e = parse(
            &format!("{base}weights = [[1.0, 2.0], [3.0], [5.0, 6.0]]\n"),
            "t.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("`dmp.weights[1]`: 1 weights, but row 0 has 2"),
            "{e}"
        );
        let e = parse(&format!("{base}weights = [[1.0, 2.0]]\n"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`dmp.weights`: 1 rows"), "{e}");
    }

    // A fuzz target (docs/LIMITS.md): the shipped file mutated must parse
    // or be refused, never panic or hang (rt_tests/tests/fuzz_inputs.rs
    // has the other readers' targets and the allocation cap).
    proptest::proptest! {
        #![proptest_config(apprentice_rt_tests::fuzz::config())]
        #[test]
        fn fuzz_model_file(b in apprentice_rt_tests::fuzz::mutated(include_bytes!("../models/pick_place.toml").to_vec())) {
            let _case = apprentice_rt_tests::fuzz::Case::start("model_file");
            let _ = parse(&String::from_utf8_lossy(&b), "fuzz.toml");
        }
    }
}
