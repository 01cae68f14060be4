//! A client's motion request turned into the task thread's goal: every
//! check the non-RT thread makes before anything moves (limits, workspace,
//! speed, reachability by IK).
//!
//! Pure: the daemon's request handler and the in-process
//! [`crate::lockstep`] stack both call [`motion_goal`], so both refuse the
//! same requests with the same codes.

use nalgebra::{Isometry3, Vector3};
use shm_schemas::{CommandKind, CommandRequest, DaemonMode, ErrorCode, PosePath, target_flags};

use crate::config::DaemonConfig;
use crate::ik::{self, SolveOptions};
use crate::robot::{JointVector, RobotModel, pose_to_arrays};
use crate::safety::{self, Rejection, Workspace};
use crate::threads::MotionGoal;

/// Whether the IK loop's `mode` lets a motion start: not latched in an
/// e-stop, not starting up or holding after a fault.
///
/// # Errors
/// `EStopLatched` or `NotReady`.
pub fn mode_allows_motion(mode: DaemonMode) -> Result<(), ErrorCode> {
    match mode {
        DaemonMode::EStop => Err(ErrorCode::EStopLatched),
        DaemonMode::Starting | DaemonMode::FaultHold => Err(ErrorCode::NotReady),
        _ => Ok(()),
    }
}

/// The goal of a `MoveCartesian`, `MoveJoints` or `FollowPath` request
/// from the measured joints `q_now`; `latest_path` is the newest path the
/// daemon received (a `FollowPath` must name it).
///
/// # Errors
/// The rejection the client receives: what is wrong and, where there is
/// one, the index and value that are.
pub fn motion_goal(
    model: &RobotModel,
    config: &DaemonConfig,
    req: &CommandRequest,
    q_now: &JointVector,
    latest_path: &PosePath,
) -> Result<MotionGoal, Rejection> {
    let workspace = Workspace {
        min_m: config.safety.workspace_min_m,
        max_m: config.safety.workspace_max_m,
    };
    let n = model.joint_count();
    match CommandKind::from_u32(req.kind) {
        Some(CommandKind::FollowPath) => path_goal(model, config, req, q_now, latest_path),
        Some(CommandKind::MoveJoints) => {
            if req.joint_count as usize != n {
                return Err(Rejection {
                    code: ErrorCode::WrongJointCount,
                    index: -1,
                    value: n as f64,
                });
            }
            let q = &req.q_target_rad[..n];
            safety::validate_joints(q, n, &model.limits, config.safety.joint_limit_margin_rad)?;
            let mut q = JointVector::zeros();
            q.as_mut_slice()[..n].copy_from_slice(&req.q_target_rad[..n]);
            let (p, _) = pose_to_arrays(&model.fk(&q));
            workspace.check(&p)?;
            Ok(MotionGoal::Joint { q_rad: q })
        }
        Some(CommandKind::MoveCartesian) => {
            let t = &req.target;
            let has_orientation = t.flags & target_flags::HAS_ORIENTATION != 0;
            let orientation = safety::validate_cartesian_target(
                &t.base_p_target_m,
                has_orientation.then_some(&t.base_quat_target_xyzw),
                &workspace,
            )?;
            // 0 selects the default; anything else must be a real speed (a
            // tiny one would make a motion that never ends).
            let speed = t.max_speed_m_s;
            if !speed.is_finite() || speed < 0.0 || (speed > 0.0 && speed < 1e-3) {
                return Err(Rejection {
                    code: ErrorCode::InvalidSpeed,
                    index: -1,
                    value: speed,
                });
            }
            let position = Vector3::from(t.base_p_target_m);
            let current = model.fk(q_now);
            let goal =
                Isometry3::from_parts(position.into(), orientation.unwrap_or(current.rotation));
            let posture = solve(model, &goal, q_now, req.seq, -1)?;
            Ok(MotionGoal::Cartesian {
                position_m: position,
                orientation,
                posture_rad: posture,
            })
        }
        _ => Err(Rejection {
            code: ErrorCode::UnknownCommand,
            index: -1,
            value: req.kind as f64,
        }),
    }
}

/// Checks the path `req` names: the safety limits on every pose, and the
/// first and the last pose reachable by IK.
fn path_goal(
    model: &RobotModel,
    config: &DaemonConfig,
    req: &CommandRequest,
    q_now: &JointVector,
    path: &PosePath,
) -> Result<MotionGoal, Rejection> {
    if req.path_id == 0 || path.path_id != req.path_id {
        return Err(Rejection {
            code: ErrorCode::UnknownPath,
            index: -1,
            value: path.path_id as f64,
        });
    }
    let s = &config.safety;
    safety::validate_path(
        path,
        &safety::PathLimits {
            workspace: Workspace {
                min_m: s.workspace_min_m,
                max_m: s.workspace_max_m,
            },
            max_speed_m_s: s.setpoint_max_speed_m_s,
            max_angular_speed_rad_s: s.setpoint_max_angular_speed_rad_s,
        },
    )?;
    // The first pose gives the approach's posture; the last must be
    // reachable too (the poses between are checked by the IK loop as it
    // goes: limits, speed, following error).
    let poses = path.poses_in_use();
    let last = poses.len() - 1;
    let first = solve(
        model,
        &crate::tgp::path::pose_isometry(&poses[0]),
        q_now,
        req.seq,
        0,
    )?;
    solve(
        model,
        &crate::tgp::path::pose_isometry(&poses[last]),
        &first,
        req.seq,
        last as i32,
    )?;
    Ok(MotionGoal::Path {
        path_id: req.path_id,
        posture_rad: first,
    })
}

/// A joint solution for `goal` near `seed_q`, or `Unreachable` naming
/// `index` (-1: no pose index) and the best position error.
fn solve(
    model: &RobotModel,
    goal: &Isometry3<f64>,
    seed_q: &JointVector,
    request_seq: u64,
    index: i32,
) -> Result<JointVector, Rejection> {
    // Fewer restarts than the CLI's offline solve: this runs in the
    // request path, ahead of any e-stop queued behind it (~50 ms worst
    // case for an unreachable target).
    let opts = SolveOptions {
        seed: request_seq,
        restarts: 8,
        ..SolveOptions::default()
    };
    ik::solve(model, goal, seed_q, &opts).map_err(|e| match e {
        ik::IkError::Unreachable {
            best_position_error_m,
            ..
        } => Rejection {
            code: ErrorCode::Unreachable,
            index,
            value: best_position_error_m,
        },
    })
}
