//! The request policy: what the daemon does with a client's
//! `CommandRequest`, and every check it makes before anything moves (mode,
//! limits, workspace, speed, reachability by IK).
//!
//! Pure: the daemon's request handler and the in-process
//! [`crate::lockstep`] stack both call [`decide`], so both accept and
//! refuse the same requests with the same codes.

use nalgebra::{Isometry3, Vector3};
use shm_schemas::{CommandKind, CommandRequest, DaemonMode, ErrorCode, PosePath, target_flags};

use crate::config::DaemonConfig;
use crate::handoff::MotionGoal;
use crate::ik::{self, SolveOptions};
use crate::robot::{JointVector, RobotModel, pose_to_arrays};
use crate::safety::ModeRequest;
use crate::safety::{self, Rejection, Workspace};

/// What the daemon does with an accepted request.
#[derive(Debug, Clone, Copy)]
pub enum Decision {
    /// A mode change, for the IK loop to apply at its next cycle boundary
    /// (where [`crate::safety::Supervisor::request`] may still refuse it).
    Mode(ModeRequest),
    /// A motion for the task loop (a `FollowPath` takes the newest path
    /// with it).
    Motion {
        /// Where it goes.
        goal: MotionGoal,
        /// Peak speed, m/s (`None`: the default).
        speed_m_s: Option<f64>,
    },
}

/// What a decision depends on besides the request itself.
#[derive(Debug, Clone, Copy)]
pub struct RequestContext<'a> {
    /// The robot.
    pub model: &'a RobotModel,
    /// The daemon's limits.
    pub config: &'a DaemonConfig,
    /// The IK loop's mode.
    pub mode: DaemonMode,
    /// The newest measured joints (`None`: no joint state yet).
    pub q_measured: Option<&'a JointVector>,
    /// The task loop has a task-generation pipeline (`RunTask` possible).
    pub task_available: bool,
    /// The newest path the daemon received (a `FollowPath` must name it).
    pub latest_path: &'a PosePath,
}

/// The request policy: a mode request passes to the IK loop; a motion is
/// checked against the mode and its own limits and becomes a goal.
///
/// # Errors
/// The rejection the client receives.
pub fn decide(ctx: &RequestContext<'_>, req: &CommandRequest) -> Result<Decision, Rejection> {
    let reject = |code| Rejection {
        code,
        index: -1,
        value: 0.0,
    };
    let Some(kind) = CommandKind::from_u32(req.kind) else {
        return Err(Rejection {
            code: ErrorCode::UnknownCommand,
            index: -1,
            value: req.kind as f64,
        });
    };
    let mode_request = match kind {
        CommandKind::Hold => ModeRequest::Hold,
        CommandKind::Resume => ModeRequest::Resume,
        CommandKind::EStop => ModeRequest::EStop,
        CommandKind::Reset => ModeRequest::Reset,
        CommandKind::MoveCartesian
        | CommandKind::MoveJoints
        | CommandKind::RunTask
        | CommandKind::FollowPath => {
            mode_allows_motion(ctx.mode).map_err(reject)?;
            let Some(q_now) = ctx.q_measured else {
                return Err(reject(ErrorCode::NotReady));
            };
            let goal = if kind == CommandKind::RunTask {
                if !ctx.task_available {
                    return Err(reject(ErrorCode::NotReady));
                }
                MotionGoal::Task
            } else {
                motion_goal(ctx.model, ctx.config, req, q_now, ctx.latest_path)?
            };
            let speed_m_s = (req.target.max_speed_m_s > 0.0).then_some(req.target.max_speed_m_s);
            return Ok(Decision::Motion { goal, speed_m_s });
        }
    };
    Ok(Decision::Mode(mode_request))
}

/// Whether the IK loop's `mode` lets a motion start. Only `Idle` and
/// `Tracking` do: a hold of any kind (an operator's, or one the daemon
/// went into by itself) is left by an explicit `resume` only.
///
/// # Errors
/// `EStopLatched`, `OnHold`, or `NotReady` (starting up, or in a fault
/// hold).
pub fn mode_allows_motion(mode: DaemonMode) -> Result<(), ErrorCode> {
    match mode {
        DaemonMode::EStop => Err(ErrorCode::EStopLatched),
        DaemonMode::Starting | DaemonMode::FaultHold => Err(ErrorCode::NotReady),
        DaemonMode::Hold => Err(ErrorCode::OnHold),
        DaemonMode::Idle | DaemonMode::Tracking => Ok(()),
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
