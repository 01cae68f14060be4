//! Safety layer: validation of everything that can reach the servo, the
//! joint-state staleness watchdog, and the hold / fault-hold / e-stop state
//! machine.
//!
//! Pure: no IPC, no OS. [`Supervisor::on_cycle`] runs inside the IK step.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use shm_schemas::{DaemonMode, ErrorCode};

use crate::robot::{JointLimits, JointVector};

pub mod ssm;

/// A refused request or command: the typed code plus where it went wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejection {
    /// What was wrong.
    pub code: ErrorCode,
    /// Joint or axis index, -1 when none.
    pub index: i32,
    /// The offending value (or the expected one, see [`ErrorCode`]).
    pub value: f64,
}

impl Rejection {
    fn new(code: ErrorCode, index: i32, value: f64) -> Self {
        Self { code, index, value }
    }
}

/// The Cartesian box the flange must stay in, base frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    /// Lower corner, m.
    pub min_m: [f64; 3],
    /// Upper corner, m.
    pub max_m: [f64; 3],
}

impl Workspace {
    /// Checks a position against the box.
    pub fn check(&self, p_m: &[f64; 3]) -> Result<(), Rejection> {
        for (axis, &v) in p_m.iter().enumerate() {
            if !v.is_finite() {
                return Err(Rejection::new(ErrorCode::NonFinite, axis as i32, v));
            }
            if v < self.min_m[axis] || v > self.max_m[axis] {
                return Err(Rejection::new(ErrorCode::OutsideWorkspace, axis as i32, v));
            }
        }
        Ok(())
    }
}

/// Validates a Cartesian target: finite, inside the workspace, unit quaternion
/// (norm within 1e-3 of one; it is then normalised).
pub fn validate_cartesian_target(
    position_m: &[f64; 3],
    quat_xyzw: Option<&[f64; 4]>,
    workspace: &Workspace,
) -> Result<Option<UnitQuaternion<f64>>, Rejection> {
    workspace.check(position_m)?;
    let Some(q) = quat_xyzw else {
        return Ok(None);
    };
    for (i, v) in q.iter().enumerate() {
        if !v.is_finite() {
            return Err(Rejection::new(ErrorCode::NonFinite, 3 + i as i32, *v));
        }
    }
    let norm = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if (norm - 1.0).abs() > crate::numeric::QUAT_NORM_TOLERANCE {
        return Err(Rejection::new(ErrorCode::InvalidQuaternion, -1, norm));
    }
    Ok(Some(UnitQuaternion::from_quaternion(Quaternion::new(
        q[3], q[0], q[1], q[2],
    ))))
}

/// Limits a timed pose path must keep ([`validate_path`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLimits {
    /// The flange's box.
    pub workspace: Workspace,
    /// Fastest flange speed between two poses, m/s.
    pub max_speed_m_s: f64,
    /// Fastest flange rotation between two poses, rad/s.
    pub max_angular_speed_rad_s: f64,
}

/// Shortest and longest interval between path poses, ns: one IK period
/// (4 ms at 250 Hz) to 1 s.
pub const PATH_DT_RANGE_NS: (u64, u64) = (4_000_000, 1_000_000_000);

/// Validates a pose path: 2 ..= `MAX_PATH_POSES` poses, an interval in
/// [`PATH_DT_RANGE_NS`], every pose finite, inside the workspace, with a
/// unit quaternion (norm within 1e-3), and no step faster than the limits.
/// `Rejection::index` is the pose (or 0: the count, 1: the interval, for
/// `BadPath`).
pub fn validate_path(path: &shm_schemas::PosePath, limits: &PathLimits) -> Result<(), Rejection> {
    let n = path.pose_count as usize;
    if !(2..=shm_schemas::MAX_PATH_POSES).contains(&n) {
        return Err(Rejection::new(ErrorCode::BadPath, 0, n as f64));
    }
    let dt_s = path.dt_ns as f64 * 1e-9;
    if !(PATH_DT_RANGE_NS.0..=PATH_DT_RANGE_NS.1).contains(&path.dt_ns) {
        return Err(Rejection::new(ErrorCode::BadPath, 1, dt_s));
    }
    let mut previous: Option<(Vector3<f64>, UnitQuaternion<f64>)> = None;
    for (i, pose) in path.poses[..n].iter().enumerate() {
        let at = |r: Rejection| Rejection::new(r.code, i as i32, r.value);
        let rotation = validate_cartesian_target(
            &pose.base_p_ee_m,
            Some(&pose.base_quat_ee_xyzw),
            &limits.workspace,
        )
        .map_err(at)?
        .unwrap_or_else(UnitQuaternion::identity);
        if !pose.hand_opening.is_finite() {
            return Err(Rejection::new(
                ErrorCode::NonFinite,
                i as i32,
                pose.hand_opening,
            ));
        }
        let p = Vector3::from(pose.base_p_ee_m);
        if let Some((p0, r0)) = previous {
            let v = (p - p0).norm() / dt_s;
            if v > limits.max_speed_m_s {
                return Err(Rejection::new(ErrorCode::PathTooFast, i as i32, v));
            }
            let w = orientation_error_rad(&r0, &rotation) / dt_s;
            if w > limits.max_angular_speed_rad_s {
                return Err(Rejection::new(ErrorCode::PathTooFast, i as i32, w));
            }
        }
        previous = Some((p, rotation));
    }
    Ok(())
}

/// Validates a joint vector: right count, finite, inside the limits shrunk by
/// `margin_rad`.
pub fn validate_joints(
    q_rad: &[f64],
    joint_count: usize,
    limits: &JointLimits,
    margin_rad: f64,
) -> Result<(), Rejection> {
    if q_rad.len() != joint_count {
        return Err(Rejection::new(
            ErrorCode::WrongJointCount,
            -1,
            joint_count as f64,
        ));
    }
    for (i, &v) in q_rad.iter().enumerate() {
        if !v.is_finite() {
            return Err(Rejection::new(ErrorCode::NonFinite, i as i32, v));
        }
        if v < limits.lower_rad[i] + margin_rad || v > limits.upper_rad[i] - margin_rad {
            return Err(Rejection::new(ErrorCode::OutsideJointLimits, i as i32, v));
        }
    }
    Ok(())
}

/// Checks a joint command just before it goes to the servo: finite, inside
/// the limits, and no faster than the velocity limits allow from the previous
/// command (with 1 % slack for rounding).
///
/// # Real-time
/// No allocation, no lock.
pub fn check_command(
    q_rad: &JointVector,
    q_prev_rad: &JointVector,
    joint_count: usize,
    limits: &JointLimits,
    dt_s: f64,
) -> Result<(), Rejection> {
    for i in 0..joint_count {
        let v = q_rad[i];
        if !v.is_finite() {
            return Err(Rejection::new(ErrorCode::NonFinite, i as i32, v));
        }
        if v < limits.lower_rad[i] || v > limits.upper_rad[i] {
            return Err(Rejection::new(ErrorCode::OutsideJointLimits, i as i32, v));
        }
        let step = (v - q_prev_rad[i]).abs();
        if step > limits.velocity_rad_s[i] * dt_s * 1.01 + 1e-12 {
            return Err(Rejection::new(
                ErrorCode::OutsideJointLimits,
                i as i32,
                step / dt_s,
            ));
        }
    }
    Ok(())
}

/// Mode changes asked for by a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeRequest {
    /// Stop and hold.
    Hold,
    /// Continue tracking.
    Resume,
    /// Emergency stop (latches).
    EStop,
    /// Clear the e-stop latch.
    Reset,
}

impl ModeRequest {
    /// Its code in a cycle trace (`shm_schemas::traced_mode_request`).
    pub fn trace_code(self) -> u32 {
        use shm_schemas::traced_mode_request as c;
        match self {
            Self::Hold => c::HOLD,
            Self::Resume => c::RESUME,
            Self::EStop => c::ESTOP,
            Self::Reset => c::RESET,
        }
    }

    /// Decodes a cycle trace's code; `None` for an unknown one.
    pub fn from_trace_code(code: u32) -> Option<Self> {
        use shm_schemas::traced_mode_request as c;
        match code {
            c::HOLD => Some(Self::Hold),
            c::RESUME => Some(Self::Resume),
            c::ESTOP => Some(Self::EStop),
            c::RESET => Some(Self::Reset),
            _ => None,
        }
    }
}

/// What the IK step must do this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Come to rest from the last command, decelerating within the joint
    /// acceleration limit, then hold where it stopped (a controlled stop:
    /// every way into a hold, and the hold itself).
    Stop,
    /// The servo is back after a gap in its joint state (or reports for the
    /// first time): the command becomes its measurement, at rest, because
    /// a servo that was not commanded holds where it is.
    Adopt {
        /// The fresh measurement, rad.
        q_rad: JointVector,
    },
    /// Follow the setpoint stream from the commanded position.
    Track,
}

/// The daemon's safety state machine (drawn in docs/SAFETY.md).
///
/// - `Starting` until the first joint state, then `Idle` at the measured
///   position (the first command equals the measurement).
/// - A joint state older than `stale_cycles` IK cycles, or a following
///   error, puts any mode but `EStop` into `FaultHold`: a controlled stop
///   from the last command (never towards the old measurement).
/// - The first fresh sample after a stale gap is adopted as the command
///   (in `FaultHold` and `EStop`): a restarted servo's first command is its
///   own measurement.
/// - `FaultHold` clears into `Hold` once `stale_cycles` fresh samples have
///   arrived without another stale gap.
/// - `EStop` stops like a hold (IEC 60204-1 stop category 1) and latches
///   until `Reset`, which goes to `Hold`.
/// - Every `Hold` (the operator's, after a fault, after a reset, after a
///   refused IK output) is left by an explicit `Resume` only, into `Idle`;
///   a motion setpoint then starts `Tracking`.
#[derive(Debug, Clone)]
pub struct Supervisor {
    mode: DaemonMode,
    stale_cycles: u32,
    cycles_since_state: u32,
    fresh_since_stale: u32,
    have_state: bool,
    stale_events: u64,
}

impl Supervisor {
    /// A supervisor that declares the joint state stale after
    /// `stale_cycles` cycles without a fresh sample.
    pub fn new(stale_cycles: u32) -> Self {
        Self {
            mode: DaemonMode::Starting,
            stale_cycles: stale_cycles.max(1),
            cycles_since_state: 0,
            fresh_since_stale: 0,
            have_state: false,
            stale_events: 0,
        }
    }

    /// Current mode.
    pub fn mode(&self) -> DaemonMode {
        self.mode
    }

    /// Times the joint state went stale (or the servo did not follow).
    pub fn stale_events(&self) -> u64 {
        self.stale_events
    }

    /// Applies a mode request; `Err` when it is not allowed now.
    pub fn request(&mut self, request: ModeRequest) -> Result<(), ErrorCode> {
        use DaemonMode as M;
        match (request, self.mode) {
            (ModeRequest::EStop, _) => {
                self.mode = M::EStop;
                Ok(())
            }
            (ModeRequest::Reset, M::EStop) => {
                self.mode = M::Hold;
                Ok(())
            }
            (ModeRequest::Reset, _) => Ok(()),
            (_, M::EStop) => Err(ErrorCode::EStopLatched),
            (_, M::Starting) | (_, M::FaultHold) => Err(ErrorCode::NotReady),
            (ModeRequest::Hold, M::Hold) => Ok(()),
            (ModeRequest::Hold, _) => {
                self.mode = M::Hold;
                Ok(())
            }
            (ModeRequest::Resume, M::Hold) => {
                self.mode = M::Idle;
                Ok(())
            }
            (ModeRequest::Resume, _) => Ok(()),
        }
    }

    /// A motion setpoint arrived: `Idle` starts tracking.
    pub fn on_motion(&mut self) {
        if self.mode == DaemonMode::Idle {
            self.mode = DaemonMode::Tracking;
        }
    }

    /// Runs once per IK cycle with the newest measurement (`Some` only when a
    /// new sample arrived this cycle) and returns what to command.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn on_cycle(&mut self, fresh_q_rad: Option<&JointVector>) -> Action {
        use DaemonMode as M;
        let mut adopt = None;
        match fresh_q_rad {
            Some(q) => {
                // A servo that comes back (restart, reconnect) must first be
                // told to stay where it is, not to return to the old hold.
                let after_gap = !self.have_state || self.cycles_since_state >= self.stale_cycles;
                if after_gap && matches!(self.mode, M::Starting | M::FaultHold | M::EStop) {
                    adopt = Some(*q);
                }
                self.cycles_since_state = 0;
                self.fresh_since_stale = self.fresh_since_stale.saturating_add(1);
                self.have_state = true;
                if self.mode == M::Starting {
                    self.mode = M::Idle;
                }
            }
            None => {
                self.cycles_since_state = self.cycles_since_state.saturating_add(1);
            }
        }
        let stale = self.joint_state_stale();
        if stale {
            self.fresh_since_stale = 0;
        }
        if stale && !matches!(self.mode, M::FaultHold | M::EStop | M::Starting) {
            self.enter_fault_hold();
        }
        // Recovery needs `stale_cycles` fresh samples without a new stale gap
        // (not in consecutive cycles: servo and IK clocks drift in phase, so
        // some cycles see two samples and the next none).
        if self.mode == M::FaultHold && self.fresh_since_stale >= self.stale_cycles {
            self.mode = M::Hold;
        }
        match (adopt, self.mode) {
            (Some(q_rad), _) => Action::Adopt { q_rad },
            (None, M::Tracking) => Action::Track,
            (None, _) => Action::Stop,
        }
    }

    /// Whether the joint state is currently stale.
    pub fn joint_state_stale(&self) -> bool {
        self.have_state && self.cycles_since_state >= self.stale_cycles
    }

    /// After the IK output was refused: stop and hold.
    pub fn on_rejected_command(&mut self) {
        if self.mode == DaemonMode::Tracking {
            self.mode = DaemonMode::Hold;
        }
    }

    /// A protective stop (the task loop's obstacle knowledge is stale):
    /// stop and hold until `resume`. Returns whether it stopped a motion
    /// (from `Idle` or `Tracking`).
    pub fn on_protective_stop(&mut self) -> bool {
        let moving = matches!(self.mode, DaemonMode::Tracking | DaemonMode::Idle);
        if moving {
            self.mode = DaemonMode::Hold;
        }
        moving
    }

    /// After a following error (the servo does not follow the commands):
    /// fault hold.
    pub fn on_following_error(&mut self) {
        if matches!(
            self.mode,
            DaemonMode::Tracking | DaemonMode::Hold | DaemonMode::Idle
        ) {
            self.enter_fault_hold();
        }
    }

    fn enter_fault_hold(&mut self) {
        self.mode = DaemonMode::FaultHold;
        self.stale_events += 1;
        self.fresh_since_stale = 0;
    }
}

/// Rotation angle between two orientations, rad.
pub fn orientation_error_rad(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// Euclidean distance, m.
pub fn position_error_m(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a - b).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> JointLimits {
        let mut l = JointLimits {
            lower_rad: JointVector::repeat(-1.0),
            upper_rad: JointVector::repeat(1.0),
            velocity_rad_s: JointVector::repeat(2.0),
            effort_nm: JointVector::repeat(10.0),
        };
        l.lower_rad[7] = 0.0;
        l.upper_rad[7] = 0.0;
        l
    }

    const BOX: Workspace = Workspace {
        min_m: [-1.0, -1.0, 0.0],
        max_m: [1.0, 1.0, 1.5],
    };

    #[test]
    fn nan_and_out_of_box_targets_are_rejected_with_the_axis() {
        let e = validate_cartesian_target(&[0.1, f64::NAN, 0.3], None, &BOX).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::NonFinite, 1));
        let e = validate_cartesian_target(&[0.1, 0.2, -0.3], None, &BOX).unwrap_err();
        assert_eq!(
            (e.code, e.index, e.value),
            (ErrorCode::OutsideWorkspace, 2, -0.3)
        );
        let e = validate_cartesian_target(&[0.1, 0.2, 0.3], Some(&[0.0, 0.0, 0.0, 2.0]), &BOX)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::InvalidQuaternion);
        assert_eq!(e.value, 2.0);
        let q = validate_cartesian_target(&[0.1, 0.2, 0.3], Some(&[1.0, 0.0, 0.0, 0.0]), &BOX)
            .unwrap()
            .unwrap();
        assert!((q.angle() - core::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn joint_targets_outside_limits_name_the_joint() {
        let l = limits();
        let e = validate_joints(&[0.0, 0.5, 1.2], 3, &l, 0.0).unwrap_err();
        assert_eq!(
            (e.code, e.index, e.value),
            (ErrorCode::OutsideJointLimits, 2, 1.2)
        );
        let e = validate_joints(&[0.0, 0.5], 3, &l, 0.0).unwrap_err();
        assert_eq!(e.code, ErrorCode::WrongJointCount);
        let e = validate_joints(&[0.0, 0.99, 0.0], 3, &l, 0.02).unwrap_err();
        assert_eq!(e.index, 1);
        assert!(validate_joints(&[0.0, 0.5, -0.5], 3, &l, 0.02).is_ok());
    }

    #[test]
    fn commands_faster_than_the_velocity_limit_are_refused() {
        let l = limits();
        let prev = JointVector::zeros();
        let mut q = JointVector::zeros();
        q[0] = 2.0 * 0.004; // exactly the limit
        assert!(check_command(&q, &prev, 7, &l, 0.004).is_ok());
        q[0] = 2.1 * 0.004;
        assert_eq!(check_command(&q, &prev, 7, &l, 0.004).unwrap_err().index, 0);
        q[0] = f64::INFINITY;
        assert_eq!(
            check_command(&q, &prev, 7, &l, 0.004).unwrap_err().code,
            ErrorCode::NonFinite
        );
    }

    #[test]
    fn first_command_equals_the_measurement() {
        let mut s = Supervisor::new(3);
        let q = JointVector::repeat(0.3);
        assert_eq!(s.mode(), DaemonMode::Starting);
        assert_eq!(s.on_cycle(None), Action::Stop);
        assert_eq!(s.mode(), DaemonMode::Starting);
        assert_eq!(s.on_cycle(Some(&q)), Action::Adopt { q_rad: q });
        assert_eq!(s.mode(), DaemonMode::Idle);
        // Adopted once: after that the command is held, not the samples.
        assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
        s.on_motion();
        assert_eq!(s.on_cycle(Some(&q)), Action::Track);
    }

    #[test]
    fn stale_state_stops_from_the_command_and_the_servo_coming_back_is_adopted() {
        let mut s = Supervisor::new(3);
        let q = JointVector::repeat(0.3);
        s.on_cycle(Some(&q));
        s.on_motion();
        assert_eq!(s.on_cycle(None), Action::Track);
        assert_eq!(s.on_cycle(None), Action::Track);
        // Never back towards the old measurement: a stop from the command.
        assert_eq!(s.on_cycle(None), Action::Stop);
        assert_eq!(s.mode(), DaemonMode::FaultHold);
        assert_eq!(s.stale_events(), 1);
        assert_eq!(s.request(ModeRequest::Resume), Err(ErrorCode::NotReady));
        let q2 = JointVector::repeat(0.25);
        // The first command after the servo is back is its own measurement.
        assert_eq!(s.on_cycle(Some(&q2)), Action::Adopt { q_rad: q2 });
        assert_eq!(s.on_cycle(Some(&q2)), Action::Stop);
        assert_eq!(s.mode(), DaemonMode::FaultHold);
        assert_eq!(s.on_cycle(Some(&q2)), Action::Stop);
        assert_eq!(s.mode(), DaemonMode::Hold);
        // Recovered, but only an explicit resume moves the arm again.
        for _ in 0..10 {
            assert_eq!(s.on_cycle(Some(&q2)), Action::Stop);
        }
        s.on_motion();
        assert_eq!(s.mode(), DaemonMode::Hold);
        s.request(ModeRequest::Resume).unwrap();
        assert_eq!(s.mode(), DaemonMode::Idle);
        s.on_motion();
        assert_eq!(s.on_cycle(Some(&q2)), Action::Track);
    }

    #[test]
    fn a_following_error_stops_without_adopting_and_needs_resume() {
        let mut s = Supervisor::new(3);
        let q = JointVector::repeat(0.3);
        s.on_cycle(Some(&q));
        s.on_motion();
        s.on_following_error();
        assert_eq!(s.mode(), DaemonMode::FaultHold);
        // Fresh samples all along (no gap): nothing is adopted.
        for _ in 0..3 {
            assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
        }
        assert_eq!(s.mode(), DaemonMode::Hold);
        s.on_motion();
        assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
        s.request(ModeRequest::Resume).unwrap();
        s.on_motion();
        assert_eq!(s.on_cycle(Some(&q)), Action::Track);
    }

    #[test]
    fn recovery_tolerates_cycles_without_a_new_sample() {
        let mut s = Supervisor::new(3);
        let q = JointVector::repeat(0.3);
        s.on_cycle(Some(&q));
        for _ in 0..3 {
            s.on_cycle(None);
        }
        assert_eq!(s.mode(), DaemonMode::FaultHold);
        // Samples arrive at the IK rate but out of phase: fresh, none, fresh, ...
        for _ in 0..2 {
            s.on_cycle(Some(&q));
            s.on_cycle(None);
        }
        assert_eq!(s.mode(), DaemonMode::FaultHold);
        s.on_cycle(Some(&q));
        assert_eq!(s.mode(), DaemonMode::Hold);
    }

    #[test]
    fn estop_stops_latches_until_reset_and_then_holds_until_resume() {
        let mut s = Supervisor::new(3);
        let q = JointVector::repeat(0.1);
        s.on_cycle(Some(&q));
        s.on_motion();
        s.request(ModeRequest::EStop).unwrap();
        assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
        assert_eq!(s.request(ModeRequest::Resume), Err(ErrorCode::EStopLatched));
        assert_eq!(s.request(ModeRequest::Hold), Err(ErrorCode::EStopLatched));
        // Staleness does not clear or change the latch; the servo coming
        // back is adopted.
        for _ in 0..5 {
            s.on_cycle(None);
        }
        assert_eq!(s.mode(), DaemonMode::EStop);
        assert_eq!(s.on_cycle(Some(&q)), Action::Adopt { q_rad: q });
        s.request(ModeRequest::Reset).unwrap();
        assert_eq!(s.mode(), DaemonMode::Hold);
        s.on_motion();
        assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
        s.request(ModeRequest::Resume).unwrap();
        assert_eq!(s.mode(), DaemonMode::Idle);
    }

    #[test]
    fn every_hold_is_left_by_resume_only_into_idle() {
        let q = JointVector::repeat(0.1);
        // An operator's hold, and the hold after a refused IK output.
        for enter in [
            |s: &mut Supervisor| s.request(ModeRequest::Hold).unwrap(),
            |s: &mut Supervisor| s.on_rejected_command(),
        ] {
            let mut s = Supervisor::new(3);
            s.on_cycle(Some(&q));
            s.on_motion();
            enter(&mut s);
            assert_eq!(s.mode(), DaemonMode::Hold);
            assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
            s.on_motion();
            assert_eq!(s.mode(), DaemonMode::Hold, "a setpoint does not resume");
            assert_eq!(s.request(ModeRequest::Reset), Ok(()));
            assert_eq!(s.mode(), DaemonMode::Hold, "a reset does not resume");
            s.request(ModeRequest::Resume).unwrap();
            assert_eq!(s.mode(), DaemonMode::Idle);
            assert_eq!(s.on_cycle(Some(&q)), Action::Stop);
        }
    }

    fn line_path(n: usize, step_m: f64, dt_ns: u64) -> Box<shm_schemas::PosePath> {
        let mut p = Box::<shm_schemas::PosePath>::default();
        p.pose_count = n as u32;
        p.dt_ns = dt_ns;
        for (i, pose) in p.poses[..n].iter_mut().enumerate() {
            pose.base_p_ee_m = [0.3 + step_m * i as f64, 0.0, 0.4];
        }
        p
    }

    const PATH_LIMITS: PathLimits = PathLimits {
        workspace: BOX,
        max_speed_m_s: 1.0,
        max_angular_speed_rad_s: 3.0,
    };

    #[test]
    fn a_path_is_checked_pose_by_pose_and_the_rejection_names_the_pose() {
        assert_eq!(
            validate_path(&line_path(100, 0.005, 10_000_000), &PATH_LIMITS),
            Ok(())
        );
        let e = validate_path(&line_path(1, 0.0, 10_000_000), &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index, e.value), (ErrorCode::BadPath, 0, 1.0));
        let e = validate_path(&line_path(3, 0.0, 1_000), &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::BadPath, 1));
        let mut p = line_path(100, 0.005, 10_000_000);
        p.pose_count = 100_000;
        assert_eq!(
            validate_path(&p, &PATH_LIMITS).unwrap_err().code,
            ErrorCode::BadPath
        );
        // 1.5 cm in 10 ms is 1.5 m/s.
        let mut p = line_path(10, 0.005, 10_000_000);
        p.poses[7].base_p_ee_m[0] += 0.01;
        let e = validate_path(&p, &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::PathTooFast, 7));
        assert!((e.value - 1.5).abs() < 1e-9, "{}", e.value);
        let mut p = line_path(10, 0.005, 10_000_000);
        p.poses[4].base_p_ee_m[2] = f64::NAN;
        let e = validate_path(&p, &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::NonFinite, 4));
        let mut p = line_path(10, 0.005, 10_000_000);
        p.poses[9].base_p_ee_m[2] = -0.1;
        let e = validate_path(&p, &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::OutsideWorkspace, 9));
        let mut p = line_path(10, 0.005, 10_000_000);
        p.poses[2].base_quat_ee_xyzw = [0.0, 0.0, 0.0, 2.0];
        let e = validate_path(&p, &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::InvalidQuaternion, 2));
        let mut p = line_path(10, 0.005, 10_000_000);
        p.poses[3].hand_opening = f64::INFINITY;
        assert_eq!(validate_path(&p, &PATH_LIMITS).unwrap_err().index, 3);
        // A quarter turn in 0.1 s is 15.7 rad/s.
        let mut p = line_path(10, 0.005, 100_000_000);
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        for pose in &mut p.poses[5..10] {
            pose.base_quat_ee_xyzw = [q.i, q.j, q.k, q.w];
        }
        let e = validate_path(&p, &PATH_LIMITS).unwrap_err();
        assert_eq!((e.code, e.index), (ErrorCode::PathTooFast, 5));
        assert!((e.value - 15.707963).abs() < 1e-5, "{}", e.value);
    }
}
