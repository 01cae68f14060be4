//! How slowly a primitive must be played for the daemon's IK to follow it.
//!
//! The headless mode judges a primitive's poses; the full system judges the
//! measured flange. The two agree only where the arm follows the path. A
//! fast primitive on the right of the table turns the Panda's wrist and
//! base joints faster than the IK loop's joint velocity and acceleration
//! limits allow: the flange falls 20-35 cm behind the reference mid-path
//! (measured with an exact servo), cuts corners and does not arrive. So,
//! before a trial is sent, its path is played through the daemon's own IK
//! cycle (`IkLoop`, the embedded configuration, a servo that follows the
//! command exactly, 50 Hz setpoints through the first-order hold as the
//! task thread sends them) at increasing stretches, and the first stretch
//! whose flange stays within a tolerance of the path is used: the same
//! poses, slower (eq. 10 does not depend on the timing).
//!
//! The deviation that counts is in space (the flange's distance to the
//! nearest point of the path), not in time: eq. 10 judges where the hand
//! went, and a flange that lags behind but stays on the path grasps the
//! same way. Measured on the first 60 workspace trials of seed 0, the
//! spatial deviation has a floor: 4.5 mm median over the best stretch,
//! 6.7 mm at stretch 6, where joint limits, not speed, keep the IK off the
//! path. So when no stretch is within the tolerance, the first one within
//! [`NEAR_BEST`] of the best is used, not the slowest.
//!
//! Pure: no IPC.

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::body::{BodyError, BodyModel};
use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
use apprentice_daemon::tgp::path::sample_path;
use nalgebra::Vector3;
use shm_schemas::{JointState, PosePath, TaskSetpoint, setpoint_flags};

/// Stretches tried, in order (the last one is used if none is enough).
pub const STRETCHES: [f64; 12] = [1.0, 1.15, 1.3, 1.5, 1.75, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0];

/// The daemon's IK cycle with an exact servo.
#[derive(Clone)]
pub struct TrackingModel {
    model: RobotModel,
    config: IkLoopConfig,
    task_period_ns: u64,
}

/// How a path was followed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracking {
    /// Largest distance of the flange from the path's reference at the
    /// same instant, m (during playback and 1 s after).
    pub max_error_m: f64,
    /// Distance from the path's last pose at the end, m.
    pub final_error_m: f64,
    /// Largest distance of the flange from the path's polyline (the
    /// nearest point anywhere on it, whenever it is passed), m: how far the
    /// hand leaves the path in space, whatever its lag in time.
    pub max_path_error_m: f64,
}

impl Tracking {
    /// What the stretch is chosen by: the larger of the spatial deviation
    /// and the distance from the last pose 1 s after it was due (a flange
    /// that lags along a straight path leaves it by nothing, but must
    /// still arrive), m.
    pub fn deviation_m(&self) -> f64 {
        self.max_path_error_m.max(self.final_error_m)
    }
}

/// Distance from `p` to the polyline through `points`, m.
fn polyline_distance_m(points: &[Vector3<f64>], p: &Vector3<f64>) -> f64 {
    if points.len() < 2 {
        return points.first().map_or(f64::INFINITY, |a| (p - a).norm());
    }
    points
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let ab = b - a;
            let len2 = ab.norm_squared();
            let t = if len2 > 0.0 {
                ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p - (a + ab * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

impl TrackingModel {
    /// The daemon's embedded configuration and its robot.
    ///
    /// # Errors
    /// The embedded robot does not load (a build defect).
    pub fn embedded() -> Result<Self, String> {
        let c = DaemonConfig::embedded();
        let model = RobotModel::load(&c.robot).map_err(|e| e.to_string())?;
        Self::new(&model, &c).map_err(|e| e.to_string())
    }

    /// The IK cycle of `config` on `model`.
    ///
    /// # Errors
    /// The robot's body for `[ssm]` does not build.
    pub fn new(model: &RobotModel, config: &DaemonConfig) -> Result<Self, BodyError> {
        // Checked once here: `follow` builds its IK loop from the same parts.
        BodyModel::new(model, config.ssm.robot_radius_m, config.ssm.link_radius_m)?;
        Ok(Self {
            model: model.clone(),
            config: IkLoopConfig::from_daemon_config(config),
            task_period_ns: (1e9 / config.task_loop.rate_hz).round() as u64,
        })
    }

    /// Plays `path` from the joint position `q_start_rad` (the arm at the
    /// path's first pose) with `q_start_rad` as the posture, as the daemon
    /// does after its approach.
    pub fn follow(&self, path: &PosePath, q_start_rad: &[f64]) -> Tracking {
        let n = self.model.joint_count();
        let ik_period_ns = (self.config.dt_s * 1e9).round() as u64;
        let per_task = (self.task_period_ns / ik_period_ns).max(1);
        let duration_ns =
            (path.pose_count.saturating_sub(1) as u64).saturating_mul(path.dt_ns) + 1_000_000_000;
        let Ok(mut ik) = IkLoop::new(&self.model, &self.config) else {
            unreachable!("the body was built in TrackingModel::new");
        };
        let mut state = JointState {
            joint_count: n as u32,
            ..JointState::default()
        };
        let m = n.min(q_start_rad.len());
        state.q_rad[..m].copy_from_slice(&q_start_rad[..m]);
        let mut posture = [0.0; shm_schemas::MAX_JOINTS];
        posture[..m].copy_from_slice(&q_start_rad[..m]);
        let t0_ns = 1_000_000_000u64;
        let mut out = Tracking {
            max_error_m: 0.0,
            final_error_m: 0.0,
            max_path_error_m: 0.0,
        };
        let points: Vec<Vector3<f64>> = path
            .poses_in_use()
            .iter()
            .map(|p| Vector3::from(p.base_p_ee_m))
            .collect();
        let mut k = 0u64;
        while k * ik_period_ns <= duration_ns {
            let now = t0_ns + k * ik_period_ns;
            let t_s = (k * ik_period_ns) as f64 * 1e-9;
            let sp = k.is_multiple_of(per_task).then(|| {
                let s = sample_path(path, t_s);
                let (p, q) = pose_to_arrays(&s.base_t_ee);
                TaskSetpoint {
                    stamp_ns: now,
                    seq: k / per_task + 1,
                    motion_id: 1,
                    valid_for_ns: self.task_period_ns * 5 / 2,
                    base_p_ee_m: p,
                    base_quat_ee_xyzw: q,
                    base_v_ee_m_s: s.base_v_ee_m_s.into(),
                    base_w_ee_rad_s: s.base_w_ee_rad_s.into(),
                    q_posture_rad: posture,
                    joint_count: n as u32,
                    flags: setpoint_flags::POSTURE_VALID,
                    ..TaskSetpoint::default()
                }
            });
            state.seq = k + 1;
            state.stamp_ns = now;
            let (cmd, _) = ik.step(now, Some(&state), sp.as_ref());
            if let Some(c) = cmd {
                state.q_rad = c.q_rad;
            }
            let flange = self
                .model
                .fk(&JointVector::from_column_slice(&state.q_rad))
                .translation
                .vector;
            let reference = sample_path(path, t_s).base_t_ee.translation.vector;
            out.max_error_m = out.max_error_m.max((flange - reference).norm());
            out.max_path_error_m = out
                .max_path_error_m
                .max(polyline_distance_m(&points, &flange));
            out.final_error_m = (flange - reference).norm();
            k += 1;
        }
        out
    }

    /// The stretch of [`STRETCHES`] to play `path` at (its `dt_ns`
    /// multiplied), and how it was followed there: the first whose
    /// [`Tracking::deviation_m`] is within `tolerance_m`; if none is, the
    /// first within [`NEAR_BEST`] of the smallest deviation any stretch
    /// reaches.
    pub fn stretch(
        &self,
        path: &PosePath,
        q_start_rad: &[f64],
        tolerance_m: f64,
    ) -> (f64, Tracking) {
        let mut p = Box::new(*path);
        let mut tried = Vec::with_capacity(STRETCHES.len());
        for s in STRETCHES {
            p.dt_ns = (path.dt_ns as f64 * s).round() as u64;
            let t = self.follow(&p, q_start_rad);
            if t.deviation_m() <= tolerance_m {
                return (s, t);
            }
            tried.push((s, t));
        }
        let best = tried
            .iter()
            .map(|(_, t)| t.deviation_m())
            .fold(f64::INFINITY, f64::min);
        tried
            .into_iter()
            .find(|(_, t)| t.deviation_m() <= best * NEAR_BEST)
            .unwrap_or((
                1.0,
                Tracking {
                    max_error_m: f64::INFINITY,
                    final_error_m: f64::INFINITY,
                    max_path_error_m: f64::INFINITY,
                },
            ))
    }
}

/// A stretch this close to the best deviation is as good (the deviation
/// is not monotonic in the stretch: slower is not always closer).
pub const NEAR_BEST: f64 = 1.25;

#[cfg(test)]
mod tests {
    use super::*;
    use apprentice_daemon::ik::{self, SolveOptions};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use shm_schemas::PathPose;

    /// A straight line from `a` to `b` in `steps` poses `dt_s` apart, with
    /// the orientation turning by `turn_rad` about z.
    fn line(a: [f64; 3], b: [f64; 3], steps: usize, dt_s: f64, turn_rad: f64) -> Box<PosePath> {
        let model = RobotModel::builtin("panda").unwrap();
        let mut ready = JointVector::zeros();
        ready.as_mut_slice()[..7].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
        let r0 = model.fk(&ready).rotation;
        let mut p = Box::<PosePath>::default();
        p.dt_ns = (dt_s * 1e9) as u64;
        p.pose_count = steps as u32;
        for i in 0..steps {
            let s = i as f64 / (steps - 1) as f64;
            // Minimum-jerk timing along the line.
            let h = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let pos = Vector3::from(a) + (Vector3::from(b) - Vector3::from(a)) * h;
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn_rad * h) * r0;
            let (pa, qa) = pose_to_arrays(&Isometry3::from_parts(Translation3::from(pos), r));
            p.poses[i] = PathPose {
                base_p_ee_m: pa,
                base_quat_ee_xyzw: qa,
                hand_opening: 1.0,
            };
        }
        p
    }

    fn start_q(path: &PosePath) -> Vec<f64> {
        let model = RobotModel::builtin("panda").unwrap();
        let mut ready = JointVector::zeros();
        ready.as_mut_slice()[..7].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
        let first = apprentice_daemon::tgp::path::pose_isometry(&path.poses[0]);
        let q = ik::solve(&model, &first, &ready, &SolveOptions::default()).unwrap();
        q.as_slice()[..7].to_vec()
    }

    #[test]
    fn a_slow_path_needs_no_stretch_and_a_fast_turning_one_does() {
        let t = TrackingModel::embedded().unwrap();
        // 20 cm in 2 s: well inside every limit.
        let slow = line([0.45, 0.0, 0.3], [0.45, 0.2, 0.3], 201, 0.01, 0.0);
        let q = start_q(&slow);
        let (s, tr) = t.stretch(&slow, &q, 0.003);
        assert_eq!(s, 1.0, "{tr:?}");
        assert!(
            tr.deviation_m() < 0.003 && tr.final_error_m < 1e-3,
            "{tr:?}"
        );
        // 40 cm and a 120 degree wrist turn in 0.5 s: the joints cannot.
        let fast = line([0.45, 0.2, 0.3], [0.45, -0.2, 0.3], 51, 0.01, 2.1);
        let q = start_q(&fast);
        let at_once = t.follow(&fast, &q);
        let (s, tr) = t.stretch(&fast, &q, 0.003);
        println!("fast path: {at_once:?} unstretched; stretch {s}: {tr:?}");
        // It lags 35 cm behind on the line and has not arrived 1 s after
        // its end.
        assert!(at_once.deviation_m() > 0.02, "{at_once:?}");
        assert!(s > 1.0 && tr.deviation_m() <= 0.003, "{s} {tr:?}");
        // The stretch is the first that is enough: one step less is not.
        let i = STRETCHES.iter().position(|&x| x == s).unwrap();
        let mut less = fast.clone();
        less.dt_ns = (fast.dt_ns as f64 * STRETCHES[i - 1]).round() as u64;
        assert!(t.follow(&less, &q).deviation_m() > 0.003);
    }
}
