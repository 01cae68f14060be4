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

/// How old a request may be when the daemon serves it, ns. The service
/// thread serves requests every 2 ms, one at a time; a reachability check
/// takes up to ~50 ms and a mode request up to one IK period plus wake-up
/// latency, so a request queued behind a few of those is still well under
/// this.
pub const REQUEST_MAX_AGE_NS: u64 = 500_000_000;

/// How far ahead of the daemon's CLOCK_MONOTONIC a request may be stamped,
/// ns. On one host both read the same clock; a client on another host must
/// be restamped in the daemon's clock by the link that carries it.
pub const REQUEST_MAX_LEAD_NS: u64 = 5_000_000;

/// The limits the daemon enforces, as published on `apprentice/limits`
/// for clients to check before they send (`tracker_class_count`: the task
/// pipeline's obstacle classes, 0 without one).
pub fn published_limits(
    model: &RobotModel,
    config: &DaemonConfig,
    tracker_class_count: u32,
) -> shm_schemas::DaemonLimits {
    let ik_period_ns = (1e9 / config.ik_loop.rate_hz).round() as u64;
    let n = model.joint_count().min(shm_schemas::MAX_JOINTS);
    let mut l = shm_schemas::DaemonLimits {
        seq: 1,
        workspace_min_m: config.safety.workspace_min_m,
        workspace_max_m: config.safety.workspace_max_m,
        joint_limit_margin_rad: config.safety.joint_limit_margin_rad,
        joint_accel_limit_rad_s2: config.ik_loop.joint_accel_limit_rad_s2,
        setpoint_max_speed_m_s: config.safety.setpoint_max_speed_m_s,
        setpoint_max_angular_speed_rad_s: config.safety.setpoint_max_angular_speed_rad_s,
        following_error_limit_rad: config.safety.following_error_limit_rad,
        request_max_age_ns: REQUEST_MAX_AGE_NS,
        request_max_lead_ns: REQUEST_MAX_LEAD_NS,
        joint_state_max_age_ns: u64::from(config.ik_loop.stale_cycles) * ik_period_ns,
        perception_max_age_ns: (config.task_loop.perception_max_age_s * 1e9).round() as u64,
        ik_period_ns,
        task_period_ns: (1e9 / config.task_loop.rate_hz).round() as u64,
        tracker_class_count,
        joint_count: n as u32,
        ..shm_schemas::DaemonLimits::default()
    };
    let lim = &model.limits;
    for i in 0..n {
        l.joint_lower_rad[i] = lim.lower_rad[i];
        l.joint_upper_rad[i] = lim.upper_rad[i];
        l.joint_velocity_rad_s[i] = lim.velocity_rad_s[i];
    }
    l
}

/// Clients the guard remembers: the command service's `max_clients`.
const GUARDED_CLIENTS: usize = 16;

/// The command contract per client (docs/SCHEMAS.md, Conventions): each
/// client's `seq` must increase, and a request must be fresh on the
/// daemon's clock ([`REQUEST_MAX_AGE_NS`], [`REQUEST_MAX_LEAD_NS`]).
///
/// `Hold` and `EStop` pass whatever their `seq` or stamp: a late or
/// repeated request to stop still stops. Everything that can move the arm
/// (motions, `Resume`, `Reset`) is checked.
///
/// The table holds the last accepted `seq` of as many clients as the
/// service admits; when a client that is not in it arrives and it is full,
/// the one heard from longest ago (a client that left) is forgotten.
#[derive(Debug, Clone)]
pub struct RequestGuard {
    /// (client id, last accepted seq, when last heard from: a counter).
    clients: [(u128, u64, u64); GUARDED_CLIENTS],
    used: usize,
    heard: u64,
}

impl Default for RequestGuard {
    fn default() -> Self {
        Self {
            clients: [(0, 0, 0); GUARDED_CLIENTS],
            used: 0,
            heard: 0,
        }
    }
}

impl RequestGuard {
    /// Checks `req` from `client` at `now_ns` and, if it passes, records
    /// its `seq`.
    ///
    /// # Errors
    /// `ReplayedRequest` (value: the last accepted seq) or `StaleRequest`
    /// (value: the age, s).
    pub fn check(
        &mut self,
        client: u128,
        req: &CommandRequest,
        now_ns: u64,
    ) -> Result<(), Rejection> {
        let stops = matches!(
            CommandKind::from_u32(req.kind),
            Some(CommandKind::Hold | CommandKind::EStop)
        );
        self.heard += 1;
        let slot = self.slot(client);
        let entry = &mut self.clients[slot];
        entry.2 = self.heard;
        if !stops {
            if req.seq <= entry.1 {
                return Err(Rejection {
                    code: ErrorCode::ReplayedRequest,
                    index: -1,
                    value: entry.1 as f64,
                });
            }
            let age_ns = i128::from(now_ns) - i128::from(req.stamp_ns);
            if age_ns > i128::from(REQUEST_MAX_AGE_NS) || age_ns < -i128::from(REQUEST_MAX_LEAD_NS)
            {
                return Err(Rejection {
                    code: ErrorCode::StaleRequest,
                    index: -1,
                    value: age_ns as f64 * 1e-9,
                });
            }
        }
        entry.1 = entry.1.max(req.seq);
        Ok(())
    }

    /// The slot of `client`, taken (with no seq yet) if it is new.
    fn slot(&mut self, client: u128) -> usize {
        if let Some(i) = self.clients[..self.used].iter().position(|c| c.0 == client) {
            return i;
        }
        let i = if self.used < GUARDED_CLIENTS {
            self.used += 1;
            self.used - 1
        } else {
            (0..GUARDED_CLIENTS)
                .min_by_key(|&i| self.clients[i].2)
                .unwrap_or(0)
        };
        self.clients[i] = (client, 0, 0);
        i
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_published_limits_are_the_enforced_ones() {
        let config = DaemonConfig::embedded();
        let model = RobotModel::load(&config.robot).unwrap();
        let l = published_limits(&model, &config, 2);
        assert_eq!(l.workspace_min_m, [-0.9, -0.9, 0.02]);
        assert_eq!(l.workspace_max_m, [0.9, 0.9, 1.2]);
        assert_eq!(l.joint_count, 7);
        assert_eq!(l.joint_upper_rad[0], model.limits.upper_rad[0]);
        assert_eq!(l.joint_velocity_rad_s[6], model.limits.velocity_rad_s[6]);
        assert_eq!(l.joint_lower_rad[7], 0.0);
        // 3 cycles at 250 Hz; the shipped perception bound; 50 Hz tasks.
        assert_eq!(l.joint_state_max_age_ns, 12_000_000);
        assert_eq!(l.perception_max_age_ns, 120_000_000);
        assert_eq!((l.ik_period_ns, l.task_period_ns), (4_000_000, 20_000_000));
        assert_eq!(l.request_max_age_ns, REQUEST_MAX_AGE_NS);
        assert_eq!(l.tracker_class_count, 2);
        // A MoveJoints target at the published margin is refused, just
        // inside it accepted: the same numbers as the check.
        let lim = &model.limits;
        let mut q = [0.0; 7];
        q.copy_from_slice(&crate::robot::PANDA_READY_RAD);
        q[0] = l.joint_upper_rad[0] - l.joint_limit_margin_rad + 1e-6;
        assert!(safety::validate_joints(&q, 7, lim, l.joint_limit_margin_rad).is_err());
        q[0] = l.joint_upper_rad[0] - l.joint_limit_margin_rad - 1e-6;
        assert!(safety::validate_joints(&q, 7, lim, l.joint_limit_margin_rad).is_ok());
    }

    const NOW: u64 = 100_000_000_000;

    fn req(kind: CommandKind, seq: u64, stamp_ns: u64) -> CommandRequest {
        CommandRequest {
            kind: kind as u32,
            seq,
            stamp_ns,
            ..CommandRequest::default()
        }
    }

    fn code(r: Result<(), Rejection>) -> Option<(ErrorCode, f64)> {
        r.err().map(|e| (e.code, e.value))
    }

    #[test]
    fn each_clients_seq_must_increase() {
        let mut g = RequestGuard::default();
        let m = CommandKind::MoveCartesian;
        assert_eq!(
            code(g.check(7, &req(m, 0, NOW), NOW)),
            Some((ErrorCode::ReplayedRequest, 0.0))
        );
        assert_eq!(g.check(7, &req(m, 1, NOW), NOW), Ok(()));
        assert_eq!(g.check(7, &req(m, 5, NOW), NOW), Ok(()));
        // Duplicated and decreasing: refused, naming the last accepted one.
        assert_eq!(
            code(g.check(7, &req(m, 5, NOW), NOW)),
            Some((ErrorCode::ReplayedRequest, 5.0))
        );
        assert_eq!(
            code(g.check(7, &req(m, 3, NOW), NOW)),
            Some((ErrorCode::ReplayedRequest, 5.0))
        );
        assert_eq!(
            code(g.check(7, &req(CommandKind::Resume, 4, NOW), NOW)),
            Some((ErrorCode::ReplayedRequest, 5.0))
        );
        // Another client counts on its own.
        assert_eq!(g.check(8, &req(m, 1, NOW), NOW), Ok(()));
        assert_eq!(g.check(7, &req(m, 6, NOW), NOW), Ok(()));
    }

    #[test]
    fn old_and_future_stamps_are_refused_with_their_age() {
        let mut g = RequestGuard::default();
        let m = CommandKind::MoveJoints;
        let e = g
            .check(1, &req(m, 1, NOW - 10_000_000_000), NOW)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::StaleRequest);
        assert!((e.value - 10.0).abs() < 1e-9);
        let e = g
            .check(1, &req(m, 2, NOW + 3_600_000_000_000), NOW)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::StaleRequest);
        assert!((e.value + 3600.0).abs() < 1e-6);
        // A refused request does not use up its seq; within the bounds is fine.
        assert_eq!(
            g.check(1, &req(m, 1, NOW - REQUEST_MAX_AGE_NS), NOW),
            Ok(())
        );
        assert_eq!(
            g.check(1, &req(m, 2, NOW + REQUEST_MAX_LEAD_NS), NOW),
            Ok(())
        );
        assert_eq!(
            code(g.check(1, &req(m, 3, 0), NOW)).map(|c| c.0),
            Some(ErrorCode::StaleRequest)
        );
    }

    #[test]
    fn a_late_or_repeated_stop_still_stops() {
        let mut g = RequestGuard::default();
        assert_eq!(
            g.check(1, &req(CommandKind::MoveCartesian, 9, NOW), NOW),
            Ok(())
        );
        for kind in [CommandKind::Hold, CommandKind::EStop] {
            assert_eq!(g.check(1, &req(kind, 2, 0), NOW), Ok(()));
            assert_eq!(
                g.check(1, &req(kind, 9, NOW + 3_600_000_000_000), NOW),
                Ok(())
            );
        }
        // ... and does not lower the client's seq.
        assert_eq!(
            code(g.check(1, &req(CommandKind::Reset, 9, NOW), NOW)).map(|c| c.0),
            Some(ErrorCode::ReplayedRequest)
        );
    }

    #[test]
    fn a_full_table_forgets_the_client_heard_from_longest_ago() {
        let mut g = RequestGuard::default();
        let m = CommandKind::MoveCartesian;
        for c in 0..GUARDED_CLIENTS as u128 {
            g.check(c, &req(m, 10, NOW), NOW).unwrap();
        }
        // Client 0 is heard from again: client 1 is now the oldest.
        g.check(0, &req(m, 11, NOW), NOW).unwrap();
        g.check(99, &req(m, 1, NOW), NOW).unwrap();
        assert_eq!(
            code(g.check(0, &req(m, 11, NOW), NOW)).map(|c| c.0),
            Some(ErrorCode::ReplayedRequest)
        );
        assert_eq!(
            g.check(1, &req(m, 1, NOW), NOW),
            Ok(()),
            "client 1 was forgotten"
        );
    }
}
