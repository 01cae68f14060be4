//! Playback of a client's timed pose path ([`PosePath`]): the pose, linear
//! and angular velocity at a time after the start, for the first-order hold.
//!
//! Between two poses the position is interpolated linearly and the
//! orientation along the shortest rotation between them, so the setpoint's
//! velocity is the path's own finite difference and the IK loop's hold
//! extrapolates exactly along the segment.
//!
//! Pure: no IPC, no OS, no allocation.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use shm_schemas::{PathPose, PosePath};

/// The reference at one instant of a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    /// Flange pose, base frame.
    pub base_t_ee: Isometry3<f64>,
    /// Flange linear velocity, base frame, m/s.
    pub base_v_ee_m_s: Vector3<f64>,
    /// Flange angular velocity, base frame, rad/s.
    pub base_w_ee_rad_s: Vector3<f64>,
    /// Index of the segment's first pose.
    pub pose_index: usize,
    /// At or after the last pose.
    pub finished: bool,
}

/// A wire pose as an isometry (the quaternion normalised: validation
/// accepted norms within 1e-3 of one).
pub fn pose_isometry(p: &PathPose) -> Isometry3<f64> {
    let q = p.base_quat_ee_xyzw;
    let rotation = UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2]));
    Isometry3::from_parts(Translation3::from(Vector3::from(p.base_p_ee_m)), rotation)
}

/// Duration of a path, s.
pub fn path_duration_s(path: &PosePath) -> f64 {
    let n = path.poses_in_use().len();
    n.saturating_sub(1) as f64 * path.dt_ns as f64 * 1e-9
}

/// The reference `t_s` after the start of playback. Before 0 it is the
/// first pose (at rest); from the end on, the last pose (at rest).
///
/// An empty path (refused by validation before playback) yields the
/// identity at rest, finished.
pub fn sample_path(path: &PosePath, t_s: f64) -> PathSample {
    let poses = path.poses_in_use();
    let at_rest = |i: usize, finished: bool| PathSample {
        base_t_ee: poses.get(i).map_or_else(Isometry3::identity, pose_isometry),
        base_v_ee_m_s: Vector3::zeros(),
        base_w_ee_rad_s: Vector3::zeros(),
        pose_index: i,
        finished,
    };
    let dt_s = path.dt_ns as f64 * 1e-9;
    if poses.len() < 2 || dt_s <= 0.0 {
        return at_rest(poses.len().saturating_sub(1), true);
    }
    let last = poses.len() - 1;
    if t_s.is_nan() || t_s <= 0.0 {
        return at_rest(0, false);
    }
    let s = t_s / dt_s;
    if s >= last as f64 {
        return at_rest(last, true);
    }
    let i = (s.floor() as usize).min(last - 1);
    let frac = s - i as f64;
    let a = pose_isometry(&poses[i]);
    let b = pose_isometry(&poses[i + 1]);
    let dp = b.translation.vector - a.translation.vector;
    // The shortest rotation from a to b (scaled_axis has angle <= pi).
    let turn = (b.rotation * a.rotation.inverse()).scaled_axis();
    let rotation = UnitQuaternion::from_scaled_axis(turn * frac) * a.rotation;
    PathSample {
        base_t_ee: Isometry3::from_parts(
            Translation3::from(a.translation.vector + dp * frac),
            rotation,
        ),
        base_v_ee_m_s: dp / dt_s,
        base_w_ee_rad_s: turn / dt_s,
        pose_index: i,
        finished: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path(points: &[([f64; 3], f64)], dt_ns: u64) -> Box<PosePath> {
        let mut p = Box::<PosePath>::default();
        p.dt_ns = dt_ns;
        p.pose_count = points.len() as u32;
        for (slot, (xyz, yaw)) in p.poses.iter_mut().zip(points) {
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), *yaw);
            slot.base_p_ee_m = *xyz;
            slot.base_quat_ee_xyzw = [q.i, q.j, q.k, q.w];
        }
        p
    }

    #[test]
    fn interpolates_position_and_orientation_with_the_segment_velocity() {
        let p = path(
            &[
                ([0.0, 0.0, 0.5], 0.0),
                ([0.1, 0.0, 0.5], 0.2),
                ([0.1, 0.1, 0.5], 0.2),
            ],
            20_000_000,
        );
        assert!((path_duration_s(&p) - 0.04).abs() < 1e-15);
        let s = sample_path(&p, 0.005);
        assert_eq!(s.pose_index, 0);
        assert!((s.base_t_ee.translation.vector - Vector3::new(0.025, 0.0, 0.5)).norm() < 1e-12);
        assert!((s.base_v_ee_m_s - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-9);
        assert!((s.base_w_ee_rad_s - Vector3::new(0.0, 0.0, 10.0)).norm() < 1e-9);
        let yaw = s.base_t_ee.rotation.scaled_axis().z;
        assert!((yaw - 0.05).abs() < 1e-12, "{yaw}");
        let s = sample_path(&p, 0.03);
        assert_eq!(s.pose_index, 1);
        assert!((s.base_t_ee.translation.vector - Vector3::new(0.1, 0.05, 0.5)).norm() < 1e-12);
        assert!(s.base_w_ee_rad_s.norm() < 1e-12);
        assert!(!s.finished);
    }

    #[test]
    fn holds_the_ends_at_rest() {
        let p = path(
            &[([0.0, 0.0, 0.5], 0.0), ([0.1, 0.0, 0.5], 0.0)],
            10_000_000,
        );
        let before = sample_path(&p, -1.0);
        assert_eq!(
            before.base_t_ee.translation.vector,
            Vector3::new(0.0, 0.0, 0.5)
        );
        assert_eq!(before.base_v_ee_m_s, Vector3::zeros());
        assert!(!before.finished);
        let after = sample_path(&p, 0.01);
        assert!(after.finished);
        assert_eq!(
            after.base_t_ee.translation.vector,
            Vector3::new(0.1, 0.0, 0.5)
        );
        assert_eq!(after.base_v_ee_m_s, Vector3::zeros());
        let nan = sample_path(&p, f64::NAN);
        assert_eq!(nan.pose_index, 0);
    }

    #[test]
    fn turns_the_short_way_across_the_quaternion_sign() {
        let mut p = path(&[([0.0; 3], 3.0), ([0.0; 3], -3.0)], 10_000_000);
        // The same rotation as yaw -3 with the opposite sign.
        let q = p.poses[1].base_quat_ee_xyzw;
        p.poses[1].base_quat_ee_xyzw = [-q[0], -q[1], -q[2], -q[3]];
        let s = sample_path(&p, 0.005);
        // 3 -> -3 the short way is +0.283 rad through pi, not -6 rad.
        let w = s.base_w_ee_rad_s.z * 0.01;
        assert!((w - (2.0 * std::f64::consts::PI - 6.0)).abs() < 1e-9, "{w}");
    }

    #[test]
    fn degenerate_paths_are_finished_at_rest() {
        let p = path(&[([0.2, 0.0, 0.5], 0.0)], 10_000_000);
        assert!(sample_path(&p, 0.0).finished);
        let mut p = path(&[([0.2, 0.0, 0.5], 0.0), ([0.3, 0.0, 0.5], 0.0)], 0);
        assert!(sample_path(&p, 0.1).finished);
        p.pose_count = 9999;
        let _ = sample_path(&p, 0.1);
    }
}
