//! `apprentice demo reach-table`: paper 003's first phase on the simulated
//! robot. Demonstrations of a person's wrist reaching the table's grasp
//! point are generalised by GMM/GMR in the table frame, mapped through the
//! frame chain (eq. 10-12) and the calibration to the robot's base frame
//! for a new table pose (mirrored for the other arm if asked), and played
//! by the daemon as a timed `PosePath` (docs/SCHEMAS.md, "Path protocol")
//! through its IK. The report gives the GMR figures and the final flange
//! error to the grasp target.
//!
//! # Demonstrations
//!
//! Synthetic by default (`apprentice_learner::lift::reach`, `--demos`,
//! `--seed`). `--demo FILE` (repeatable) and `--demos-dir DIR` (its
//! `*.csv` files) read recorded ones instead, with the parser and
//! validation of every demonstration (`apprentice_learner::lfd::demo`). A reach
//! file states its frame in a `# frame:` comment line: `world`, the
//! motion-capture frame a recording is in, with the table's pose during it
//! (`# table_in_world: x_m, y_m, z_m, qx, qy, qz, qw`), mapped into the
//! table frame by eq. 10 before the GMM as in the paper; or `table`, mapped
//! already. A file without a frame line is by the format a flange path in
//! the robot base frame and is refused. A comment keeps every existing file
//! valid and puts the frame with the data it describes (a CLI option would
//! be one claim for many files, and lost when a file is copied). At least 3
//! are needed. `clients/learner/samples/reach` holds eight.
//!
//! # Calibration
//!
//! `--calibration FILE` reads the transform `apprentice calibrate` writes
//! (`config/calibration.toml`; parsed by [`crate::calibrate::CalibrationFile`],
//! which must be rigid). Without it the simulated scene's exact map is
//! used (the simulated motion capture's torso body is where the scene
//! says). The simulated motion capture reports the new table's and the
//! torso's poses either way; `frame_chain_error_m` compares the result
//! with the true geometry, so with a calibration file it is that file's
//! error at the grasp.
//!
//! Bad input (a demonstration or calibration file, too few files) is
//! reported before anything starts: exit code 2, and with `--json` an
//! `{"error": "bad_input", "message"}` object.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use apprentice_daemon::rt::monotonic_ns;
use apprentice_learner::lift::gmm::{GmmConfig, GmmError};
use apprentice_learner::lift::reach::{
    ReachScene, plan_reach, reach_demo_files_in, read_reach_demos, synthetic_demonstrations,
    true_grasp_target_m,
};
use iceoryx2::prelude::*;
use serde_json::json;
use shm_schemas::{
    CommandKind, CommandRequest, ErrorCode, MAX_PATH_POSES, PathPose, PosePath, services,
};

use crate::AnyError;
use crate::calibrate::CalibrationFile;
use crate::client::{ClientError, DaemonClient};
use crate::supervise::{Stack, UpOptions};

/// Exit code for bad input (a demonstration or calibration file).
const EXIT_BAD_INPUT: u8 = 2;

/// Options of `apprentice demo reach-table`.
pub struct ReachTableOptions {
    /// The table's pose in the robot's base frame: x, y (m), yaw (deg).
    pub table_pose: [f64; 3],
    /// Mirror for the other arm.
    pub mirror: bool,
    /// Synthetic demonstrations (when no file is given).
    pub demos: usize,
    /// Their seed.
    pub seed: u64,
    /// Demonstration files (`--demo`).
    pub demo_files: Vec<PathBuf>,
    /// A directory of them (`--demos-dir`).
    pub demos_dir: Option<PathBuf>,
    /// The calibration file; `None`: the simulated scene's map.
    pub calibration: Option<PathBuf>,
    /// One JSON object.
    pub json: bool,
}

fn bad_input(message: &str, json: bool) -> ExitCode {
    if json {
        println!("{}", json!({"error": "bad_input", "message": message}));
    }
    eprintln!("apprentice: demo reach-table: {message}");
    ExitCode::from(EXIT_BAD_INPUT)
}

/// `--table-pose x,y,yaw_deg`.
pub fn parse_table_pose(s: &str) -> Result<[f64; 3], String> {
    let v = apprentice_learner::lift::reach::finite_list(s)?;
    <[f64; 3]>::try_from(v.as_slice()).map_err(|_| {
        format!(
            "{s:?}: expected x_m,y_m,yaw_deg (3 numbers), got {}",
            v.len()
        )
    })
}

/// The demonstration files given: `--demos-dir`'s, then each `--demo`.
fn demo_files(o: &ReachTableOptions) -> Result<Vec<PathBuf>, String> {
    let mut files = match &o.demos_dir {
        Some(dir) => reach_demo_files_in(dir).map_err(|e| e.to_string())?,
        None => Vec::new(),
    };
    files.extend(o.demo_files.iter().cloned());
    Ok(files)
}

/// `apprentice demo reach-table`.
pub fn run(up: &UpOptions, o: &ReachTableOptions) -> Result<ExitCode, AnyError> {
    let scene = ReachScene::default();
    let pose = [
        o.table_pose[0],
        o.table_pose[1],
        o.table_pose[2].to_radians(),
    ];
    let from_files = o.demos_dir.is_some() || !o.demo_files.is_empty();
    let (demos, files) = if from_files {
        let files = match demo_files(o) {
            Ok(f) => f,
            Err(e) => return Ok(bad_input(&e, o.json)),
        };
        match read_reach_demos(&files) {
            Ok(d) => (d, files),
            Err(e) => return Ok(bad_input(&e.to_string(), o.json)),
        }
    } else {
        if !(3..=50).contains(&o.demos) {
            return Err(format!("--demos {}: must be 3..=50", o.demos).into());
        }
        (
            synthetic_demonstrations(&scene, o.demos, o.seed),
            Vec::new(),
        )
    };
    // The simulated motion capture's torso body is where the scene says;
    // the calibration is that map unless a file says otherwise.
    let (calibration, calibration_file) = match &o.calibration {
        None => (scene.internal_from_external(), None),
        Some(path) => match CalibrationFile::read(path).and_then(|f| {
            let r = f.rigid(path)?;
            Ok((r, f))
        }) {
            Ok((r, f)) => (r, Some(f)),
            Err(e) => return Ok(bad_input(&e.to_string(), o.json)),
        },
    };
    let reproduction = scene.reproduction(pose, calibration);
    let plan = match plan_reach(
        &demos,
        &scene,
        &reproduction,
        &GmmConfig::default(),
        o.mirror,
    ) {
        Ok(p) => p,
        // A file the GMM cannot use is bad input too: name it.
        Err(e @ GmmError::Demo { demo, .. }) if from_files => {
            let file = files
                .get(demo)
                .map_or(String::new(), |f| f.display().to_string());
            return Ok(bad_input(&format!("{file}: {e}"), o.json));
        }
        Err(e) => return Err(e.into()),
    };
    let truth = true_grasp_target_m(&scene, pose, o.mirror);
    let chain_error_m = plan
        .base_p_grasp_target_m
        .iter()
        .zip(&truth)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let steps = plan.base_p_targets_m.len();
    if !(2..=MAX_PATH_POSES).contains(&steps) {
        return Err(format!("{steps} path poses; the daemon takes 2..={MAX_PATH_POSES}").into());
    }
    // The path's end: the GMR's end mapped, off the grasp target by the
    // GMR's own offset (and nothing else through a rigid chain).
    let path_end = plan.base_p_targets_m[steps - 1];
    let path_end_error_m = path_end
        .iter()
        .zip(&plan.base_p_grasp_target_m)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let dt_s = (plan.duration_s / (steps - 1) as f64).clamp(0.004, 1.0);

    if !o.json {
        eprintln!("apprentice: starting apprentice-daemon and apprentice-sim-servo ...");
    }
    let mut stack = Stack::start(up)?;
    let prefix = stack.prefix.clone();
    let config = services::bus_config(Some(&prefix))?;
    let node = services::node::<ipc::Service>(
        &format!("apprentice-reach-table-{}", std::process::id()),
        &config,
    )?;
    let publisher = services::pose_path(&node)?
        .publisher_builder()
        .create()
        .map_err(|e| format!("path publisher: {e:?}"))?;
    let mut c = DaemonClient::connect(Some(&prefix))?;
    let s0 = c.status(Duration::from_secs(2))?;
    let mut path = Box::<PosePath>::default();
    path.stamp_ns = monotonic_ns();
    path.seq = 1;
    path.path_id = (u64::from(std::process::id()) << 20) | (monotonic_ns() & 0xfffff) | 1;
    path.dt_ns = (dt_s * 1e9).round() as u64;
    path.pose_count = steps as u32;
    for (slot, p) in path.poses.iter_mut().zip(&plan.base_p_targets_m) {
        *slot = PathPose {
            base_p_ee_m: *p,
            base_quat_ee_xyzw: s0.base_quat_ee_xyzw,
            hand_opening: 1.0,
        };
    }
    let follow = CommandRequest {
        kind: CommandKind::FollowPath as u32,
        path_id: path.path_id,
        ..CommandRequest::default()
    };
    // The daemon's subscriber may not have seen the path yet: publish and
    // retry a few times on UnknownPath.
    let mut answer = None;
    for _ in 0..20 {
        publisher
            .send_copy(*path)
            .map_err(|e| format!("sending the path: {e:?}"))?;
        match c.request(follow, Duration::from_secs(3)) {
            Err(ClientError::Refused {
                code: ErrorCode::UnknownPath,
                ..
            }) => std::thread::sleep(Duration::from_millis(50)),
            other => {
                answer = Some(other);
                break;
            }
        }
    }
    let r = answer.ok_or("the daemon never received the path (UnknownPath 20 times)")??;
    let playback_s = dt_s * (steps - 1) as f64;
    let first = plan.base_p_targets_m[0];
    let end = c
        .wait_motion(r.motion_id, Duration::from_secs_f64(playback_s + 20.0))
        .map_err(|e| {
            format!(
                "{e} (path of {steps} poses from [{:.3}, {:.3}, {:.3}] m to [{:.3}, {:.3}, {:.3}] m)",
                first[0],
                first[1],
                first[2],
                plan.base_p_grasp_target_m[0],
                plan.base_p_grasp_target_m[1],
                plan.base_p_grasp_target_m[2]
            )
        })?;
    stack.stop();
    let p = end.base_p_ee_m;
    let err = |t: &[f64; 3]| {
        ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
    };
    let final_error_m = err(&plan.base_p_grasp_target_m);
    if o.json {
        let mut v = serde_json::to_value(&plan)?;
        if let Some(m) = v.as_object_mut() {
            m.remove("base_p_targets_m");
            m.insert(
                "table_pose".into(),
                json!({"x_m": o.table_pose[0], "y_m": o.table_pose[1], "yaw_deg": o.table_pose[2]}),
            );
            let path_str = |p: &Path| p.display().to_string();
            if from_files {
                let names: Vec<String> = files.iter().map(|f| path_str(f)).collect();
                m.insert("demonstrations".into(), json!(names));
            } else {
                m.insert(
                    "demonstrations".into(),
                    json!(format!("synthetic (seed {})", o.seed)),
                );
                m.insert("seed".into(), json!(o.seed));
            }
            m.insert("demonstration_count".into(), json!(plan.demonstrations));
            match (&o.calibration, &calibration_file) {
                (Some(path), Some(f)) => {
                    m.insert("calibration".into(), json!(path_str(path)));
                    m.insert("calibration_method".into(), json!(f.method));
                    if let Some(r) = &f.residuals {
                        m.insert("calibration_rms_m".into(), json!(r.rms_m));
                        m.insert(
                            "calibration_leave_one_out_rms_m".into(),
                            json!(r.leave_one_out_rms_m),
                        );
                    }
                }
                _ => {
                    m.insert("calibration".into(), json!("simulated scene"));
                }
            }
            m.insert("path_end_m".into(), json!(path_end));
            m.insert("path_end_error_m".into(), json!(path_end_error_m));
            m.insert("path_poses".into(), json!(steps));
            m.insert("path_dt_s".into(), json!(dt_s));
            m.insert("frame_chain_error_m".into(), json!(chain_error_m));
            m.insert("final_flange_m".into(), json!(p));
            m.insert("final_flange_error_m".into(), json!(final_error_m));
            m.insert(
                "final_goal_error_m".into(),
                json!(end.goal_position_error_m),
            );
        }
        println!("{v}");
    } else {
        let source = if from_files {
            format!(
                "demonstration files{}",
                o.demos_dir
                    .as_ref()
                    .map_or(String::new(), |d| format!(" (in {})", d.display()))
            )
        } else {
            format!("synthetic demonstrations (seed {})", o.seed)
        };
        println!(
            "reach for the table at x {:.3} m, y {:.3} m, yaw {:.1} deg{}: {} {source}, GMM K = {} ({} EM iterations, log-likelihood {:.3})",
            o.table_pose[0],
            o.table_pose[1],
            o.table_pose[2],
            if o.mirror {
                ", mirrored for the other arm"
            } else {
                ""
            },
            plan.demonstrations,
            plan.components,
            plan.em_iterations,
            plan.log_likelihood
        );
        match (&o.calibration, &calibration_file) {
            (Some(path), Some(f)) => println!(
                "  calibration {} ({}{})",
                path.display(),
                f.method,
                f.residuals.as_ref().map_or(String::new(), |r| format!(
                    ", {:.2} mm RMS on its pairs, {:.2} mm left out",
                    r.rms_m * 1e3,
                    r.leave_one_out_rms_m * 1e3
                ))
            ),
            _ => println!("  calibration: the simulated scene's exact map"),
        }
        println!(
            "  GMR spread {:.1} mm at the start, {:.1} mm at the grasp; GMR end {:.2} mm from the grasp point",
            plan.start_spread_m * 1e3,
            plan.grasp_spread_m * 1e3,
            plan.generalised_grasp_error_m * 1e3
        );
        println!(
            "  frame chain (motion capture -> table -> torso -> base) agrees with the true geometry to {:.1e} m; the path ends {:.2} mm from the grasp target",
            chain_error_m,
            path_end_error_m * 1e3
        );
        println!(
            "  played {steps} poses at {:.1} ms ({playback_s:.2} s) through the daemon; final flange [{:.4}, {:.4}, {:.4}] m, {:.2} mm from the grasp target [{:.4}, {:.4}, {:.4}]",
            dt_s * 1e3,
            p[0],
            p[1],
            p[2],
            final_error_m * 1e3,
            plan.base_p_grasp_target_m[0],
            plan.base_p_grasp_target_m[1],
            plan.base_p_grasp_target_m[2]
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `apprentice demo reach-table` arguments.
#[derive(Debug, clap::Args)]
pub struct ReachTableArgs {
    /// The processes started.
    #[command(flatten)]
    pub up: crate::UpArgs,
    /// The table's pose in the robot's base frame: x_m,y_m,yaw_deg.
    #[arg(long, value_parser = parse_table_pose, allow_hyphen_values = true, default_value = "0.60,-0.20,15")]
    pub table_pose: [f64; 3],
    /// Mirror the generalised trajectory for the other arm (y negated in
    /// the robot frame).
    #[arg(long)]
    pub mirror: bool,
    /// Synthetic demonstrations (used when no --demo or --demos-dir is given).
    #[arg(long, default_value_t = 8, value_parser = apprentice_daemon::numeric::count)]
    pub demos: usize,
    /// Their seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A reach demonstration file (repeatable; at least 3 in all): the
    /// demonstration CSV format (t_s,x_m,y_m,z_m, ...) of the person's
    /// wrist, with a `# frame: world` line (as the motion capture recorded
    /// it) and `# table_in_world: x_m,y_m,z_m,qx,qy,qz,qw` (the table
    /// body's pose then), or `# frame: table` (in the table frame already).
    /// A file without a frame line is a base-frame flange path and is
    /// refused. See clients/learner/samples/reach.
    #[arg(long = "demo", value_name = "FILE", conflicts_with_all = ["demos", "seed"])]
    pub demo: Vec<PathBuf>,
    /// Every *.csv file in DIR as a reach demonstration (as --demo; both may
    /// be given).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["demos", "seed"])]
    pub demos_dir: Option<PathBuf>,
    /// The calibration `apprentice calibrate` wrote (e.g.
    /// config/calibration.toml; rigid). Default: the simulated scene's
    /// exact map.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl ReachTableArgs {
    /// The options of [`run`].
    pub fn options(&self) -> ReachTableOptions {
        ReachTableOptions {
            table_pose: self.table_pose,
            mirror: self.mirror,
            demos: self.demos,
            seed: self.seed,
            demo_files: self.demo.clone(),
            demos_dir: self.demos_dir.clone(),
            calibration: self.calibration.clone(),
            json: self.json,
        }
    }
}
