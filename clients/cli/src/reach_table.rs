//! `apprentice demo reach-table`: paper 003's first phase on the simulated
//! robot. Synthetic demonstrations of a person's wrist reaching the table's
//! grasp point (`apprentice_learner::lift::reach`) are generalised by
//! GMM/GMR in the table frame, mapped through the frame chain (eq. 10-12)
//! and the calibration to the robot's base frame for a new table pose
//! (mirrored for the other arm if asked), and played by the daemon as a
//! timed `PosePath` (docs/SCHEMAS.md, "Path protocol") through its IK. The
//! report gives the GMR figures and the final flange error to the grasp
//! target.

use std::process::ExitCode;
use std::time::Duration;

use apprentice_daemon::rt::monotonic_ns;
use apprentice_learner::lift::gmm::GmmConfig;
use apprentice_learner::lift::reach::{
    ReachScene, plan_reach, synthetic_demonstrations, true_grasp_target_m,
};
use iceoryx2::prelude::*;
use serde_json::json;
use shm_schemas::{
    CommandKind, CommandRequest, ErrorCode, MAX_PATH_POSES, PathPose, PosePath, services,
};

use crate::AnyError;
use crate::client::{ClientError, DaemonClient};
use crate::supervise::{Stack, UpOptions};

/// Options of `apprentice demo reach-table`.
pub struct ReachTableOptions {
    /// The table's pose in the robot's base frame: x, y (m), yaw (deg).
    pub table_pose: [f64; 3],
    /// Mirror for the other arm.
    pub mirror: bool,
    /// Synthetic demonstrations.
    pub demos: usize,
    /// Their seed.
    pub seed: u64,
    /// One JSON object.
    pub json: bool,
}

/// `--table-pose x,y,yaw_deg`.
pub fn parse_table_pose(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{t:?} is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    <[f64; 3]>::try_from(v.as_slice()).map_err(|_| {
        format!(
            "{s:?}: expected x_m,y_m,yaw_deg (3 numbers), got {}",
            v.len()
        )
    })
}

/// `apprentice demo reach-table`.
pub fn run(up: &UpOptions, o: &ReachTableOptions) -> Result<ExitCode, AnyError> {
    if !(3..=50).contains(&o.demos) {
        return Err(format!("--demos {}: must be 3..=50", o.demos).into());
    }
    let scene = ReachScene::default();
    let pose = [
        o.table_pose[0],
        o.table_pose[1],
        o.table_pose[2].to_radians(),
    ];
    let demos = synthetic_demonstrations(&scene, o.demos, o.seed);
    // The simulated motion capture's torso body is where the scene says;
    // the calibration is that map (a real set-up reads config/calibration.toml).
    let reproduction = scene.reproduction(pose, scene.internal_from_external());
    let plan = plan_reach(
        &demos,
        &scene,
        &reproduction,
        &GmmConfig::default(),
        o.mirror,
    )?;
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
            m.insert("seed".into(), json!(o.seed));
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
        println!(
            "reach for the table at x {:.3} m, y {:.3} m, yaw {:.1} deg{}: {} synthetic demonstrations (seed {}), GMM K = {} ({} EM iterations, log-likelihood {:.3})",
            o.table_pose[0],
            o.table_pose[1],
            o.table_pose[2],
            if o.mirror {
                ", mirrored for the other arm"
            } else {
                ""
            },
            plan.demonstrations,
            o.seed,
            plan.components,
            plan.em_iterations,
            plan.log_likelihood
        );
        println!(
            "  GMR spread {:.1} mm at the start, {:.1} mm at the grasp; GMR end {:.2} mm from the grasp point",
            plan.start_spread_m * 1e3,
            plan.grasp_spread_m * 1e3,
            plan.generalised_grasp_error_m * 1e3
        );
        println!(
            "  frame chain (motion capture -> table -> torso -> base) agrees with the true geometry to {:.1e} m",
            chain_error_m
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
    /// Synthetic demonstrations.
    #[arg(long, default_value_t = 8)]
    pub demos: usize,
    /// Their seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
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
            json: self.json,
        }
    }
}
