//! The real-time differential IK step.
//!
//! qd = J# (v_ff + K e) + N qd_posture, with J# a damped least-squares
//! pseudo-inverse (adaptive damping near singularities) and N the matching
//! null-space projector. Joint position limits are enforced by saturating the
//! joints that would cross their margin-shrunk limit and re-solving the task
//! with the remaining joints (iterative clamping, at most joint-count + 1
//! solves); joint velocity limits by scaling the whole joint velocity
//! uniformly, which keeps the task direction.

// Joint loops index several same-length vectors at once; iterators would hide that.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Cholesky, Isometry3, Matrix6, Vector3, Vector6};
use shm_schemas::ik_flags;

use super::IkConfig;
use crate::robot::{Jacobian, JointVector, MAX_JOINTS, RobotModel};

/// Always added to λ² so the Cholesky factorisation cannot fail on a
/// rank-deficient task Jacobian, whatever the configured damping.
const MIN_DAMPING_SQ: f64 = 1e-12;

/// Regularisation of the null-space projector `I - J^T (J J^T + δ I)^-1 J`.
/// Kept tiny (not the task damping) so the posture motion does not leak into
/// the task near singularities; the projector's eigenvalues stay in [0, 1]
/// for any δ > 0, so it is bounded even at an exact singularity.
const PROJECTOR_REG_SQ: f64 = 1e-10;

/// Below this fraction of the nominal error decrease (after velocity
/// scaling) the step counts as blocked and `TARGET_NOT_REACHED` is set.
const MIN_PROGRESS_RATIO: f64 = 0.1;

/// What [`DiffIk::step`] tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkTarget {
    /// Target flange pose in the base frame.
    pub base_t_target: Isometry3<f64>,
    /// Linear velocity feed-forward of the target, base frame, m/s.
    pub base_v_target_m_s: Vector3<f64>,
    /// Angular velocity feed-forward of the target, base frame, rad/s.
    pub base_w_target_rad_s: Vector3<f64>,
    /// Null-space posture, rad; `None`: the middle of each joint's range.
    pub posture_rad: Option<JointVector>,
}

impl IkTarget {
    /// A target pose held still (zero feed-forward, default posture).
    pub fn pose(base_t_target: Isometry3<f64>) -> Self {
        Self {
            base_t_target,
            base_v_target_m_s: Vector3::zeros(),
            base_w_target_rad_s: Vector3::zeros(),
            posture_rad: None,
        }
    }
}

/// Result of one [`DiffIk::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOutput {
    /// Next commanded joint position, rad (`q + qd * dt`).
    pub q_rad: JointVector,
    /// Commanded joint velocity, rad/s.
    pub qd_rad_s: JointVector,
    /// [`shm_schemas::ik_flags`] bits.
    pub flags: u32,
    /// Position error of the *input* `q` to the target, m
    /// (`f64::INFINITY` if it could not be computed).
    pub position_error_m: f64,
    /// Orientation error (rotation angle) of the input `q`, rad
    /// (`f64::INFINITY` if it could not be computed).
    pub orientation_error_rad: f64,
}

/// Pose error from `base_t_flange` to `base_t_target` in the base frame:
/// (position error m, rotation vector of `R_target R_flange^T` rad).
///
/// # Real-time
///
/// Allocation-free, no locks, no syscalls.
pub fn pose_error(
    base_t_flange: &Isometry3<f64>,
    base_t_target: &Isometry3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let e_p = base_t_target.translation.vector - base_t_flange.translation.vector;
    let e_o = (base_t_target.rotation * base_t_flange.rotation.inverse()).scaled_axis();
    (e_p, e_o)
}

/// Differential IK for one robot. Build with [`DiffIk::new`] (allocates), then
/// call [`DiffIk::step`] once per IK cycle (does not allocate).
#[derive(Debug, Clone)]
pub struct DiffIk {
    model: RobotModel,
    config: IkConfig,
    joint_count: usize,
    lower_rad: JointVector,
    upper_rad: JointVector,
    /// Limits shrunk by the margin (the commanded range).
    inner_lower_rad: JointVector,
    inner_upper_rad: JointVector,
    /// Model limit times `velocity_limit_scale`.
    velocity_limit_rad_s: JointVector,
    /// Default posture: middle of each joint's range.
    mid_rad: JointVector,
    /// Last finite commanded position, returned when the input is not finite.
    last_good_q_rad: JointVector,
}

impl DiffIk {
    /// Copies what the step needs from `model`. Not real-time (clones the model).
    pub fn new(model: &RobotModel, config: IkConfig) -> Self {
        let joint_count = model.joint_count().min(MAX_JOINTS);
        let limits = &model.limits;
        let mut inner_lower_rad = JointVector::zeros();
        let mut inner_upper_rad = JointVector::zeros();
        let mut velocity_limit_rad_s = JointVector::zeros();
        let mut mid_rad = JointVector::zeros();
        let margin = config.joint_limit_margin_rad.max(0.0);
        for i in 0..joint_count {
            let (lo, hi) = (limits.lower_rad[i], limits.upper_rad[i]);
            let mid = 0.5 * (lo + hi);
            mid_rad[i] = mid;
            inner_lower_rad[i] = (lo + margin).min(mid);
            inner_upper_rad[i] = (hi - margin).max(mid);
            let v = limits.velocity_rad_s[i] * config.velocity_limit_scale;
            // A missing (non-positive or NaN) limit holds the joint still.
            velocity_limit_rad_s[i] = if v > 0.0 { v } else { 0.0 };
        }
        Self {
            model: model.clone(),
            config,
            joint_count,
            lower_rad: limits.lower_rad,
            upper_rad: limits.upper_rad,
            inner_lower_rad,
            inner_upper_rad,
            velocity_limit_rad_s,
            mid_rad,
            last_good_q_rad: mid_rad,
        }
    }

    /// The tuning in use.
    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    /// Number of joints of the robot.
    pub fn joint_count(&self) -> usize {
        self.joint_count
    }

    /// Commanded range (limits shrunk by the margin), rad: `(lower, upper)`.
    pub fn commanded_range_rad(&self) -> (&JointVector, &JointVector) {
        (&self.inner_lower_rad, &self.inner_upper_rad)
    }

    /// One IK step from the commanded position `q_rad` toward `target`.
    ///
    /// Guarantees: the output is finite; `|qd| <=` the (scaled) velocity limit;
    /// every joint that starts inside its position limits ends inside them
    /// (inside the margin-shrunk range if it started there), and a joint that
    /// starts outside never moves further out. If any input or intermediate
    /// value is not finite, the step holds: `q` unchanged (the last finite
    /// commanded position if `q` itself is not finite), `qd = 0`, flag
    /// `TARGET_NOT_REACHED`.
    ///
    /// # Real-time
    ///
    /// Allocation-free, no locks, no syscalls, no formatting; bounded work
    /// (at most joint-count + 1 6x6 eigenvalue and Cholesky solves).
    pub fn step(&mut self, q_rad: &JointVector, target: &IkTarget) -> IkOutput {
        match self.try_step(q_rad, target) {
            Some(out) => {
                self.last_good_q_rad = out.q_rad;
                out
            }
            None => self.hold(q_rad),
        }
    }

    /// # Real-time
    ///
    /// Allocation-free.
    fn hold(&self, q_rad: &JointVector) -> IkOutput {
        let q_ok = q_rad.iter().all(|x| x.is_finite());
        IkOutput {
            q_rad: if q_ok { *q_rad } else { self.last_good_q_rad },
            qd_rad_s: JointVector::zeros(),
            flags: ik_flags::TARGET_NOT_REACHED,
            position_error_m: f64::INFINITY,
            orientation_error_rad: f64::INFINITY,
        }
    }

    /// # Real-time
    ///
    /// Allocation-free; `None` when something is not finite.
    fn try_step(&self, q_rad: &JointVector, target: &IkTarget) -> Option<IkOutput> {
        let n = self.joint_count;
        let cfg = &self.config;
        let dt = cfg.dt_s;
        if dt <= 0.0 || !dt.is_finite() || !all_finite(q_rad) || !target_finite(target) {
            return None;
        }
        let mut jac = Jacobian::zeros();
        let base_t_flange = self.model.fk_jacobian(q_rad, &mut jac);
        let (e_p, e_o) = pose_error(&base_t_flange, &target.base_t_target);
        let position_error_m = e_p.norm();
        let orientation_error_rad = e_o.norm();
        if !(position_error_m.is_finite() && orientation_error_rad.is_finite()) {
            return None;
        }
        let ignore_o = cfg.ignore_orientation;
        let task_rows = if ignore_o { 3 } else { 6 };

        // Feed-forward and feedback parts of the task velocity.
        let mut ff = Vector6::zeros();
        let mut fb = Vector6::zeros();
        ff.fixed_rows_mut::<3>(0)
            .copy_from(&target.base_v_target_m_s);
        fb.fixed_rows_mut::<3>(0).copy_from(
            &(e_p
                * braked_gain(
                    cfg.position_gain_1_s,
                    cfg.position_brake_accel_m_s2,
                    position_error_m,
                )),
        );
        let mut jt = jac;
        if ignore_o {
            jt.fixed_rows_mut::<3>(3).fill(0.0);
        } else {
            ff.fixed_rows_mut::<3>(3)
                .copy_from(&target.base_w_target_rad_s);
            fb.fixed_rows_mut::<3>(3).copy_from(
                &(e_o
                    * braked_gain(
                        cfg.orientation_gain_1_s,
                        cfg.orientation_brake_accel_rad_s2,
                        orientation_error_rad,
                    )),
            );
        }
        let xdot = ff + fb;

        // Null-space posture velocity (only with spare joints).
        let posture = target.posture_rad.unwrap_or(self.mid_rad);
        let mut qd_posture = JointVector::zeros();
        let use_posture = n > task_rows && cfg.posture_gain_1_s > 0.0;
        if use_posture {
            for i in 0..n {
                qd_posture[i] = cfg.posture_gain_1_s * (posture[i] - q_rad[i]);
            }
        }

        // Velocity interval that keeps each joint in its commanded range (or
        // not moving further out); it always contains 0.
        let mut pos_lo = JointVector::zeros();
        let mut pos_hi = JointVector::zeros();
        for i in 0..n {
            pos_lo[i] = ((self.inner_lower_rad[i] - q_rad[i]) / dt).min(0.0);
            pos_hi[i] = ((self.inner_upper_rad[i] - q_rad[i]) / dt).max(0.0);
        }
        let vmax = &self.velocity_limit_rad_s;

        let mut free = [false; MAX_JOINTS];
        free[..n].fill(true);
        let mut qd_clamped = JointVector::zeros();
        let mut any_clamped = false;
        let mut near_singular = false;
        let mut qd = JointVector::zeros();
        let mut scale = 1.0;
        // Each pass either accepts the solution or saturates one more joint;
        // after n saturations nothing is free, so n + 1 passes always suffice.
        for pass in 0..=n {
            let (sol, damped) = self.solve_task(
                &jt,
                &xdot,
                use_posture.then_some(&qd_posture),
                &free,
                &qd_clamped,
            )?;
            if pass == 0 {
                near_singular = damped;
            }
            qd = sol;
            scale = 1.0;
            for i in 0..n {
                let a = qd[i].abs();
                if a * scale > vmax[i] {
                    scale = vmax[i] / a;
                }
            }
            let mut worst: Option<usize> = None;
            let mut worst_excess = 0.0;
            for i in 0..n {
                if !free[i] {
                    continue;
                }
                let v = scale * qd[i];
                let excess = (v - pos_hi[i]).max(pos_lo[i] - v);
                if excess > worst_excess {
                    worst_excess = excess;
                    worst = Some(i);
                }
            }
            match worst {
                None => break,
                Some(i) => {
                    free[i] = false;
                    any_clamped = true;
                    qd_clamped[i] = if qd[i] > 0.0 {
                        pos_hi[i].min(vmax[i])
                    } else {
                        pos_lo[i].max(-vmax[i])
                    };
                }
            }
        }

        // Apply the uniform scale; the final clip only guards rounding.
        let mut qd_out = JointVector::zeros();
        let mut q_next = JointVector::zeros();
        for i in 0..n {
            let lo = pos_lo[i].max(-vmax[i]);
            let hi = pos_hi[i].min(vmax[i]);
            qd_out[i] = (scale * qd[i]).clamp(lo, hi);
            let mut qn = q_rad[i] + qd_out[i] * dt;
            if q_rad[i] >= self.lower_rad[i] && q_rad[i] <= self.upper_rad[i] {
                qn = qn.clamp(self.lower_rad[i], self.upper_rad[i]);
            }
            q_next[i] = qn;
        }
        if !all_finite(&qd_out) || !all_finite(&q_next) {
            return None;
        }

        let mut flags = 0;
        if near_singular {
            flags |= ik_flags::NEAR_SINGULAR;
        }
        if any_clamped {
            flags |= ik_flags::JOINT_LIMIT_ACTIVE;
        }
        if scale < 1.0 {
            flags |= ik_flags::VELOCITY_LIMITED;
        }
        let reached = position_error_m <= cfg.position_tolerance_m
            && (ignore_o || orientation_error_rad <= cfg.orientation_tolerance_rad);
        if !reached {
            // Predicted decrease of the (gain-weighted) error: e_fb . (J qd - v_ff),
            // against what an unconstrained step would give, |e_fb|^2, scaled
            // like the step (so velocity scaling alone is not "blocked").
            let progress = fb.dot(&(jt * qd_out - ff));
            let nominal = fb.norm_squared();
            // Both sides are finite here (checked above).
            if progress <= MIN_PROGRESS_RATIO * scale * nominal {
                flags |= ik_flags::TARGET_NOT_REACHED;
            }
        }
        Some(IkOutput {
            q_rad: q_next,
            qd_rad_s: qd_out,
            flags,
            position_error_m,
            orientation_error_rad,
        })
    }

    /// Damped least-squares solve of the task with the joints not in `free`
    /// held at `qd_clamped`, plus the posture velocity projected into the
    /// (damped) null space of the free joints. Returns the joint velocity and
    /// whether damping was raised.
    ///
    /// # Real-time
    ///
    /// Allocation-free (static 6x6 matrices).
    fn solve_task(
        &self,
        jt: &Jacobian,
        xdot: &Vector6<f64>,
        qd_posture: Option<&JointVector>,
        free: &[bool; MAX_JOINTS],
        qd_clamped: &JointVector,
    ) -> Option<(JointVector, bool)> {
        let cfg = &self.config;
        let mut ja = *jt;
        for (i, f) in free.iter().enumerate() {
            if !f {
                ja.column_mut(i).fill(0.0);
            }
        }
        let residual = xdot - jt * qd_clamped;
        let jjt: Matrix6<f64> = ja * ja.transpose();
        let sigma_min_sq = if cfg.ignore_orientation {
            jjt.fixed_view::<3, 3>(0, 0)
                .into_owned()
                .symmetric_eigenvalues()
                .min()
        } else {
            jjt.symmetric_eigenvalues().min()
        };
        let sigma_min = sigma_min_sq.max(0.0).sqrt();
        let eps = cfg.singular_value_threshold;
        let lambda_sq = if sigma_min < eps {
            let r = sigma_min / eps;
            (1.0 - r * r) * cfg.damping_max * cfg.damping_max
        } else {
            0.0
        };
        let damped = lambda_sq > 0.0;
        let mut a = jjt;
        for r in 0..6 {
            a[(r, r)] += lambda_sq + MIN_DAMPING_SQ;
        }
        if cfg.ignore_orientation {
            // The angular rows of `ja` are zero: keep that block regular.
            for r in 3..6 {
                a[(r, r)] += 1.0;
            }
        }
        let chol = Cholesky::new(a)?;
        let mut qd = qd_clamped + ja.transpose() * chol.solve(&residual);
        if let Some(p) = qd_posture {
            let mut p_free = *p;
            for (i, f) in free.iter().enumerate() {
                if !f {
                    p_free[i] = 0.0;
                }
            }
            let mut b = jjt;
            for r in 0..6 {
                b[(r, r)] += PROJECTOR_REG_SQ;
            }
            if cfg.ignore_orientation {
                for r in 3..6 {
                    b[(r, r)] += 1.0;
                }
            }
            let chol_p = Cholesky::new(b)?;
            qd += p_free - ja.transpose() * chol_p.solve(&(ja * p_free));
        }
        all_finite(&qd).then_some((qd, damped))
    }
}

/// The feedback gain for an error of size `error`: `gain`, lowered where
/// `gain * error` exceeds sqrt(2 accel error), the speed from which a stop
/// at `accel` takes exactly `error` (a time-optimal approach).
fn braked_gain(gain: f64, accel: f64, error: f64) -> f64 {
    let speed = gain * error;
    let brake = (2.0 * accel * error).sqrt();
    if speed > brake && error > 0.0 {
        brake / error
    } else {
        gain
    }
}

fn all_finite(v: &JointVector) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn target_finite(t: &IkTarget) -> bool {
    t.base_t_target
        .translation
        .vector
        .iter()
        .all(|x| x.is_finite())
        && t.base_t_target
            .rotation
            .coords
            .iter()
            .all(|x| x.is_finite())
        && t.base_v_target_m_s.iter().all(|x| x.is_finite())
        && t.base_w_target_rad_s.iter().all(|x| x.is_finite())
        && t.posture_rad.as_ref().is_none_or(all_finite)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn pose_error_is_translation_difference_and_rotation_vector() {
        let a = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        let rot = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.25));
        let b = Isometry3::from_parts(Translation3::new(0.4, 0.2, 0.0), rot * a.rotation);
        let (e_p, e_o) = pose_error(&a, &b);
        assert!((e_p - Vector3::new(0.3, 0.0, -0.3)).norm() < 1e-12);
        assert!((e_o - Vector3::new(0.0, 0.0, 0.25)).norm() < 1e-12);
    }

    #[test]
    fn braked_gain_caps_the_speed_at_the_stopping_speed() {
        // 50/s on 1 mm asks 0.05 m/s, above the stopping speed
        // sqrt(2 * 1 * 0.001) = 0.045 m/s: capped.
        let g = braked_gain(50.0, 1.0, 0.001);
        assert!((g * 0.001 - (2.0f64 * 0.001).sqrt()).abs() < 1e-12);
        // 0.1 mm: 5 mm/s is below the stopping speed 14 mm/s: the plain gain.
        assert_eq!(braked_gain(50.0, 1.0, 1e-4), 50.0);
        // 10 cm: sqrt(0.2) m/s.
        assert!((braked_gain(50.0, 1.0, 0.1) * 0.1 - 0.2f64.sqrt()).abs() < 1e-12);
        // No brake, zero error: the plain gain.
        assert_eq!(braked_gain(50.0, f64::INFINITY, 0.1), 50.0);
        assert_eq!(braked_gain(50.0, 1.0, 0.0), 50.0);
    }
}
