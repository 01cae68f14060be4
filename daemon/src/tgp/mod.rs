//! Task generation: what the soft-RT 50 Hz loop computes.
//!
//! For now a minimum-jerk point-to-point generator toward the client's target
//! (Cartesian, or joint-space with the posture carried along); the tracker,
//! Kalman prediction and MPC of the task-generation issue replace it.
//!
//! Pure: no IPC, no OS.

pub mod camera;
pub mod estimator;
pub mod kalman;
pub mod mpc;
pub mod path;
pub mod pipeline;
pub mod tracker;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::robot::{Jacobian, JointVector, RobotModel};

/// Minimum-jerk time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its
/// derivative ds/dtau, for tau in [0, 1] (clamped outside).
pub fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    let t3 = t2 * t;
    let s = t3 * (10.0 - 15.0 * t + 6.0 * t2);
    let ds = 30.0 * t2 * (1.0 - 2.0 * t + t2);
    (s, ds)
}

/// Peak of ds/dtau for the minimum-jerk profile (at tau = 1/2).
pub const MIN_JERK_PEAK_RATE: f64 = 1.875;

/// Speed limits of generated motions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    /// Peak flange speed, m/s.
    pub max_speed_m_s: f64,
    /// Peak flange angular speed, rad/s.
    pub max_angular_speed_rad_s: f64,
    /// Peak joint speed as a fraction of each joint's limit.
    pub joint_speed_fraction: f64,
    /// Shortest motion, s.
    pub min_duration_s: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        Self {
            max_speed_m_s: 0.25,
            max_angular_speed_rad_s: 1.0,
            joint_speed_fraction: 0.5,
            min_duration_s: 0.3,
        }
    }
}

/// One sample of a generated motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSample {
    /// Flange pose, base frame.
    pub base_t_ee: Isometry3<f64>,
    /// Flange linear velocity, base frame, m/s.
    pub base_v_ee_m_s: Vector3<f64>,
    /// Flange angular velocity, base frame, rad/s.
    pub base_w_ee_rad_s: Vector3<f64>,
    /// Posture reference for the null space, when the motion has one.
    pub posture_rad: Option<JointVector>,
    /// True at and after the end of the motion.
    pub finished: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Path {
    Cartesian {
        p0_m: Vector3<f64>,
        p1_m: Vector3<f64>,
        r0: UnitQuaternion<f64>,
        r1: UnitQuaternion<f64>,
        posture_rad: Option<JointVector>,
    },
    Joint {
        q0_rad: JointVector,
        q1_rad: JointVector,
    },
}

/// A point-to-point minimum-jerk motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinJerkMotion {
    path: Path,
    start_ns: u64,
    duration_s: f64,
}

impl MinJerkMotion {
    /// A straight-line Cartesian motion with slerped orientation, timed so the
    /// peak speeds stay within `limits`.
    pub fn cartesian(
        start: &Isometry3<f64>,
        goal: &Isometry3<f64>,
        start_ns: u64,
        limits: &MotionLimits,
        speed_m_s: Option<f64>,
        posture_rad: Option<JointVector>,
    ) -> Self {
        let p0 = start.translation.vector;
        let p1 = goal.translation.vector;
        let v = speed_m_s
            .filter(|v| v.is_finite() && *v > 0.0)
            .unwrap_or(limits.max_speed_m_s)
            .min(limits.max_speed_m_s);
        let t_pos = MIN_JERK_PEAK_RATE * (p1 - p0).norm() / v;
        let t_rot = MIN_JERK_PEAK_RATE * start.rotation.angle_to(&goal.rotation)
            / limits.max_angular_speed_rad_s;
        Self {
            path: Path::Cartesian {
                p0_m: p0,
                p1_m: p1,
                r0: start.rotation,
                r1: goal.rotation,
                posture_rad,
            },
            start_ns,
            duration_s: t_pos.max(t_rot).max(limits.min_duration_s),
        }
    }

    /// A joint-space motion; the flange follows FK of the interpolated joints
    /// and the posture reference is the interpolated joint vector itself.
    pub fn joint(
        model: &RobotModel,
        q0_rad: &JointVector,
        q1_rad: &JointVector,
        start_ns: u64,
        limits: &MotionLimits,
    ) -> Self {
        let mut duration_s: f64 = limits.min_duration_s;
        for i in 0..model.joint_count() {
            let vmax = model.limits.velocity_rad_s[i] * limits.joint_speed_fraction;
            duration_s = duration_s.max(MIN_JERK_PEAK_RATE * (q1_rad[i] - q0_rad[i]).abs() / vmax);
        }
        Self {
            path: Path::Joint {
                q0_rad: *q0_rad,
                q1_rad: *q1_rad,
            },
            start_ns,
            duration_s,
        }
    }

    /// Start time, CLOCK_MONOTONIC ns.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Shifts the motion later by `lag_ns` (a slowed arm: the reference
    /// waits for it).
    pub fn delay(&mut self, lag_ns: u64) {
        self.start_ns = self.start_ns.saturating_add(lag_ns);
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The sample at `now_ns`.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn sample(&self, model: &RobotModel, now_ns: u64) -> MotionSample {
        let t = now_ns.saturating_sub(self.start_ns) as f64 * 1e-9;
        let tau = t / self.duration_s;
        let (s, ds_dtau) = min_jerk(tau);
        let ds = ds_dtau / self.duration_s;
        let finished = tau >= 1.0;
        match self.path {
            Path::Cartesian {
                p0_m,
                p1_m,
                r0,
                r1,
                posture_rad,
            } => {
                let p = p0_m + (p1_m - p0_m) * s;
                let r = r0.slerp(&r1, s);
                // Angular velocity of a slerp: the relative rotation's axis-angle
                // (in the base frame) times ds/dt.
                let rel = r1 * r0.inverse();
                let w = rel.scaled_axis() * ds;
                MotionSample {
                    base_t_ee: Isometry3::from_parts(Translation3::from(p), r),
                    base_v_ee_m_s: (p1_m - p0_m) * ds,
                    base_w_ee_rad_s: w,
                    posture_rad,
                    finished,
                }
            }
            Path::Joint { q0_rad, q1_rad } => {
                let q = q0_rad + (q1_rad - q0_rad) * s;
                let qd = (q1_rad - q0_rad) * ds;
                let mut jac = Jacobian::zeros();
                let pose = model.fk_jacobian(&q, &mut jac);
                let twist = jac * qd;
                MotionSample {
                    base_t_ee: pose,
                    base_v_ee_m_s: Vector3::new(twist[0], twist[1], twist[2]),
                    base_w_ee_rad_s: Vector3::new(twist[3], twist[4], twist[5]),
                    posture_rad: Some(q),
                    finished,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_starts_and_ends_at_rest() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        let (s, ds) = min_jerk(1.0);
        assert!((s - 1.0).abs() < 1e-15 && ds.abs() < 1e-12);
        let (s, ds) = min_jerk(0.5);
        assert!((s - 0.5).abs() < 1e-15);
        assert!((ds - MIN_JERK_PEAK_RATE).abs() < 1e-12);
        // Derivative matches a finite difference.
        let h = 1e-6;
        for &t in &[0.1, 0.3, 0.7, 0.9] {
            let fd = (min_jerk(t + h).0 - min_jerk(t - h).0) / (2.0 * h);
            assert!((fd - min_jerk(t).1).abs() < 1e-6);
        }
    }

    #[test]
    fn cartesian_motion_respects_the_speed_limit_and_reaches_the_goal() {
        let model = RobotModel::builtin("panda").unwrap();
        let limits = MotionLimits::default();
        let a = Isometry3::translation(0.3, 0.0, 0.5);
        let b = Isometry3::from_parts(
            Translation3::new(0.5, 0.2, 0.4),
            UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0),
        );
        let m = MinJerkMotion::cartesian(&a, &b, 1_000, &limits, None, None);
        let mut peak: f64 = 0.0;
        let mut peak_w: f64 = 0.0;
        let steps = 1000;
        for k in 0..=steps {
            let t = 1_000 + (m.duration_s() * 1e9 * k as f64 / steps as f64) as u64;
            let smp = m.sample(&model, t);
            peak = peak.max(smp.base_v_ee_m_s.norm());
            peak_w = peak_w.max(smp.base_w_ee_rad_s.norm());
        }
        assert!(peak <= limits.max_speed_m_s + 1e-9, "{peak}");
        assert!(peak_w <= limits.max_angular_speed_rad_s + 1e-9, "{peak_w}");
        let end = m.sample(&model, 1_000 + (m.duration_s() * 1e9) as u64 + 10);
        assert!(end.finished);
        assert!((end.base_t_ee.translation.vector - b.translation.vector).norm() < 1e-12);
        assert!(end.base_t_ee.rotation.angle_to(&b.rotation) < 1e-9);
        assert!(end.base_v_ee_m_s.norm() < 1e-12);
    }

    #[test]
    fn cartesian_velocity_is_the_derivative_of_the_pose() {
        let model = RobotModel::builtin("panda").unwrap();
        let a = Isometry3::translation(0.3, 0.0, 0.5);
        let b = Isometry3::from_parts(
            Translation3::new(0.5, 0.2, 0.4),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 0.5),
        );
        let m = MinJerkMotion::cartesian(&a, &b, 0, &MotionLimits::default(), None, None);
        let t = (m.duration_s() * 0.4e9) as u64;
        let h = 100_000u64; // 0.1 ms
        let s0 = m.sample(&model, t - h);
        let s1 = m.sample(&model, t + h);
        let s = m.sample(&model, t);
        let v_fd = (s1.base_t_ee.translation.vector - s0.base_t_ee.translation.vector)
            / (2.0 * h as f64 * 1e-9);
        assert!((v_fd - s.base_v_ee_m_s).norm() < 1e-6);
        let w_fd = (s1.base_t_ee.rotation * s0.base_t_ee.rotation.inverse()).scaled_axis()
            / (2.0 * h as f64 * 1e-9);
        assert!(
            (w_fd - s.base_w_ee_rad_s).norm() < 1e-5,
            "{w_fd} vs {}",
            s.base_w_ee_rad_s
        );
    }
}
