//! Tuning of the differential IK step.

/// Tuning of [`DiffIk`](super::DiffIk). Plain data; the daemon fills it from
/// its configuration file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkConfig {
    /// Step period, s (the IK loop period).
    pub dt_s: f64,
    /// Proportional gain on the position error, 1/s.
    pub position_gain_1_s: f64,
    /// Proportional gain on the orientation error (rotation vector), 1/s.
    pub orientation_gain_1_s: f64,
    /// Largest damping factor λ of the damped least-squares pseudo-inverse,
    /// used when the smallest singular value of the task Jacobian is zero.
    /// In Jacobian units (m/rad for the linear rows, 1 for the angular rows).
    pub damping_max: f64,
    /// Singular-value threshold ε of the adaptive damping: below it the
    /// damping rises as λ² = λ_max² (1 − (σ_min/ε)²) (Chiaverini), above it
    /// the pseudo-inverse is undamped. Same units as `damping_max`.
    pub singular_value_threshold: f64,
    /// Deceleration the position feedback plans for, m/s²: the feedback
    /// speed is capped at sqrt(2 a |e|), the speed from which the flange can
    /// still stop within the error |e| (`f64::INFINITY`: a plain P law).
    /// Without it a high gain runs at the velocity limit until the error is
    /// tiny and then cannot brake under the joint acceleration limit.
    pub position_brake_accel_m_s2: f64,
    /// The same for the orientation feedback, rad/s².
    pub orientation_brake_accel_rad_s2: f64,
    /// Gain of the null-space posture task, 1/s (only used when the robot has
    /// more joints than task rows).
    pub posture_gain_1_s: f64,
    /// The commanded position keeps this distance from each joint position
    /// limit, rad.
    pub joint_limit_margin_rad: f64,
    /// Fraction of the model's joint velocity limits the step may use (1.0:
    /// the full limit; `f64::INFINITY`: no velocity limit).
    pub velocity_limit_scale: f64,
    /// Position error below which the target counts as reached (for the
    /// `TARGET_NOT_REACHED` flag), m.
    pub position_tolerance_m: f64,
    /// Orientation error below which the target counts as reached, rad.
    pub orientation_tolerance_rad: f64,
    /// Track only the position (a 3-row task on the linear rows of the
    /// Jacobian); the orientation error is still reported.
    pub ignore_orientation: bool,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            dt_s: 0.004,
            position_gain_1_s: 10.0,
            orientation_gain_1_s: 10.0,
            position_brake_accel_m_s2: f64::INFINITY,
            orientation_brake_accel_rad_s2: f64::INFINITY,
            damping_max: 0.05,
            singular_value_threshold: 0.05,
            posture_gain_1_s: 1.0,
            joint_limit_margin_rad: 0.01,
            velocity_limit_scale: 1.0,
            position_tolerance_m: 1e-4,
            orientation_tolerance_rad: 0.1_f64.to_radians(),
            ignore_orientation: false,
        }
    }
}
