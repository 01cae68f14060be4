//! The hard-RT IK cycle, as a pure step: peer-sample checks -> first-order
//! hold of the 50 Hz setpoints -> differential IK -> safety -> joint command.
//!
//! The thread in [`crate::threads`] only moves samples between the bus and
//! [`IkLoop::step`]; everything that decides what the arm does is here, so it
//! is tested and allocation-checked without processes.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use shm_schemas::{
    DaemonMode, JointCommand, JointCommandMode, JointState, MAX_JOINTS, TaskSetpoint, safety_flags,
    setpoint_flags,
};

use crate::ik::{DiffIk, IkConfig, IkTarget};
use crate::robot::body::{BodyError, BodyModel, BodySpheres, MAX_BODY_SPHERES};
use crate::robot::{JointVector, RobotModel};
use crate::safety::ssm::{SeparationMonitor, SsmConfig, SsmVerdict};
use crate::safety::{self, Action, ModeRequest, Supervisor, Workspace};

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// First-order hold of the setpoint stream: the newest sample extrapolated
/// with its own velocity for at most its validity, then held still.
#[derive(Debug, Clone, Copy, Default)]
pub struct SetpointHold {
    latest: Option<TaskSetpoint>,
}

/// The reference the IK tracks this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Flange pose, base frame.
    pub base_t_ee: Isometry3<f64>,
    /// Feed-forward linear velocity, m/s.
    pub base_v_ee_m_s: Vector3<f64>,
    /// Feed-forward angular velocity, rad/s.
    pub base_w_ee_rad_s: Vector3<f64>,
    /// Null-space posture, when the stream carries one.
    pub posture_rad: Option<JointVector>,
    /// The newest sample is older than its validity.
    pub stale: bool,
    /// `source_frame_stamp_ns` of the sample the reference comes from (the
    /// hold extrapolates from one sample, the newest: the newer end of the
    /// hold), 0 when it reflects no camera frame.
    pub source_frame_stamp_ns: u64,
}

impl SetpointHold {
    /// Replaces the held sample.
    pub fn push(&mut self, sp: &TaskSetpoint) {
        self.latest = Some(*sp);
    }

    /// Forgets the stream (after a hold, the next motion starts afresh).
    pub fn clear(&mut self) {
        self.latest = None;
    }

    /// Motion id of the held sample (0 when none).
    pub fn motion_id(&self) -> u64 {
        self.latest.map_or(0, |s| s.motion_id)
    }

    /// The reference at `now_ns`.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn reference(&self, now_ns: u64) -> Option<Reference> {
        let sp = self.latest.as_ref()?;
        let age_ns = now_ns.saturating_sub(sp.stamp_ns);
        let stale = age_ns > sp.valid_for_ns;
        let dt_s = age_ns.min(sp.valid_for_ns) as f64 * 1e-9;
        let v = Vector3::from(sp.base_v_ee_m_s);
        let w = Vector3::from(sp.base_w_ee_rad_s);
        let p = Vector3::from(sp.base_p_ee_m) + v * dt_s;
        let q = sp.base_quat_ee_xyzw;
        let r0 = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
        let r = UnitQuaternion::from_scaled_axis(w * dt_s) * r0;
        let posture_rad = (sp.flags & setpoint_flags::POSTURE_VALID != 0)
            .then(|| JointVector::from_column_slice(&sp.q_posture_rad));
        let (v, w) = if stale {
            (Vector3::zeros(), Vector3::zeros())
        } else {
            (v, w)
        };
        Some(Reference {
            base_t_ee: Isometry3::from_parts(Translation3::from(p), r),
            base_v_ee_m_s: v,
            base_w_ee_rad_s: w,
            posture_rad,
            stale,
            source_frame_stamp_ns: sp.source_frame_stamp_ns,
        })
    }
}

/// What one cycle did, for status and statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleReport {
    /// Mode after the cycle.
    pub mode: DaemonMode,
    /// [`safety_flags`] raised this cycle.
    pub safety_flags: u32,
    /// [`shm_schemas::ik_flags`] of this cycle's IK step (0 when holding).
    pub ik_flags: u32,
    /// Newest measured joint positions, rad.
    pub q_measured_rad: [f64; MAX_JOINTS],
    /// Commanded joint positions, rad.
    pub q_command_rad: [f64; MAX_JOINTS],
    /// A fault that began this cycle (stale state, following error, refused
    /// command): motions in progress fail with it.
    pub fault: Option<shm_schemas::ErrorCode>,
    /// Stale-state events so far.
    pub stale_events: u64,
    /// Commands or samples refused so far.
    pub rejected: u64,
    /// The separation monitor's verdict this cycle ([`SsmVerdict::FREE`]
    /// when the arm was not tracking).
    pub ssm: SsmVerdict,
    /// Separation stops, stop cycles and scaled cycles so far.
    pub ssm_counts: [u64; 3],
    /// Smallest separation while the arm was commanded to move, m.
    pub ssm_min_separation_m: f64,
}

/// Configuration of the IK cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkLoopConfig {
    /// IK period, s.
    pub dt_s: f64,
    /// Cycles without fresh joint state before a safe hold.
    pub stale_cycles: u32,
    /// IK gains and damping.
    pub ik: IkConfig,
    /// Setpoints must stay inside this box.
    pub workspace: Workspace,
    /// Largest setpoint linear speed accepted, m/s.
    pub max_setpoint_speed_m_s: f64,
    /// Largest setpoint angular speed accepted, rad/s.
    pub max_setpoint_angular_speed_rad_s: f64,
    /// Largest `valid_for_ns` accepted (a sample may not be extrapolated
    /// further), ns.
    pub max_setpoint_validity_ns: u64,
    /// Commanded minus measured joint position beyond which the servo is
    /// taken as not following (fault hold), rad.
    pub following_error_limit_rad: f64,
    /// Largest change of commanded joint velocity per second, rad/s^2
    /// (drives have acceleration limits: a velocity step makes them lag).
    pub joint_accel_limit_rad_s2: f64,
    /// Speed and separation monitoring.
    pub ssm: SsmConfig,
}

impl IkLoopConfig {
    /// The IK cycle as the daemon configures it.
    pub fn from_daemon_config(config: &crate::config::DaemonConfig) -> Self {
        let k = &config.ik_loop;
        let s = &config.safety;
        let period_ns = (1e9 / k.rate_hz).round() as u64;
        let task_period_ns = (1e9 / config.task_loop.rate_hz).round() as u64;
        Self {
            dt_s: period_ns as f64 * 1e-9,
            stale_cycles: k.stale_cycles,
            ik: IkConfig {
                position_gain_1_s: k.position_gain_1_s,
                orientation_gain_1_s: k.orientation_gain_1_s,
                posture_gain_1_s: k.posture_gain_1_s,
                position_brake_accel_m_s2: k.position_brake_accel_m_s2,
                orientation_brake_accel_rad_s2: k.orientation_brake_accel_rad_s2,
                ..IkConfig::default()
            },
            workspace: Workspace {
                min_m: s.workspace_min_m,
                max_m: s.workspace_max_m,
            },
            max_setpoint_speed_m_s: s.setpoint_max_speed_m_s,
            max_setpoint_angular_speed_rad_s: s.setpoint_max_angular_speed_rad_s,
            // Five task periods: a missed task cycle or two is bridged.
            max_setpoint_validity_ns: 5 * task_period_ns,
            following_error_limit_rad: s.following_error_limit_rad,
            joint_accel_limit_rad_s2: k.joint_accel_limit_rad_s2,
            ssm: config
                .ssm
                .monitor_config(period_ns as f64 * 1e-9, k.joint_accel_limit_rad_s2),
        }
    }

    /// Bounds for a loop at `dt_s` with the given staleness and IK gains,
    /// and permissive defaults for the rest (tests, tools).
    pub fn with_defaults(dt_s: f64, stale_cycles: u32, ik: IkConfig) -> Self {
        Self {
            dt_s,
            stale_cycles,
            ik,
            workspace: Workspace {
                min_m: [-2.0, -2.0, -1.0],
                max_m: [2.0, 2.0, 2.5],
            },
            max_setpoint_speed_m_s: 2.0,
            max_setpoint_angular_speed_rad_s: 6.0,
            max_setpoint_validity_ns: 100_000_000,
            following_error_limit_rad: 0.25,
            joint_accel_limit_rad_s2: 8.0,
            ssm: crate::config::DaemonConfig::embedded()
                .ssm
                .monitor_config(dt_s, 8.0),
        }
    }
}

/// The hard-RT cycle: owns the commanded position and the safety state.
pub struct IkLoop {
    model: RobotModel,
    joint_count: usize,
    dt_s: f64,
    config: IkLoopConfig,
    ik: DiffIk,
    supervisor: Supervisor,
    hold: SetpointHold,
    q_command_rad: JointVector,
    qd_command_rad_s: JointVector,
    q_measured_rad: JointVector,
    last_state_seq: Option<u64>,
    /// `stamp_ns` of the newest fresh joint state (0: none yet); each
    /// command carries it, so a servo can tell commands computed from its
    /// own states from those computed from a previous servo's.
    last_state_stamp_ns: u64,
    last_setpoint_seq: Option<u64>,
    command_seq: u64,
    rejected: u64,
    command: JointCommand,
    ssm: SeparationMonitor,
    bad_tracks: bool,
    /// The robot's spheres, for the monitor; placed at the last command
    /// and at the candidate each cycle (buffers kept here: 2 KiB each).
    body: BodyModel,
    body_now: Box<BodySpheres>,
    body_next: Box<BodySpheres>,
    body_velocity_m_s: Box<[Vector3<f64>; MAX_BODY_SPHERES]>,
}

impl IkLoop {
    /// Builds the cycle for `model` (allocates; call before the loop).
    ///
    /// # Errors
    /// The robot's body for the separation monitor cannot be built from
    /// `[ssm]`'s radii (more spheres than [`MAX_BODY_SPHERES`]).
    pub fn new(model: &RobotModel, config: &IkLoopConfig) -> Result<Self, BodyError> {
        let mut ik_config = config.ik;
        ik_config.dt_s = config.dt_s;
        let body = BodyModel::new(
            model,
            config.ssm.section.robot_radius_m,
            config.ssm.section.link_radius_m,
        )?;
        Ok(Self {
            model: model.clone(),
            joint_count: model.joint_count(),
            dt_s: config.dt_s,
            config: *config,
            ik: DiffIk::new(model, ik_config),
            supervisor: Supervisor::new(config.stale_cycles),
            hold: SetpointHold::default(),
            q_command_rad: JointVector::zeros(),
            qd_command_rad_s: JointVector::zeros(),
            q_measured_rad: JointVector::zeros(),
            last_state_seq: None,
            last_state_stamp_ns: 0,
            last_setpoint_seq: None,
            command_seq: 0,
            rejected: 0,
            command: JointCommand::default(),
            ssm: SeparationMonitor::new(config.ssm),
            bad_tracks: false,
            body,
            body_now: Box::default(),
            body_next: Box::default(),
            body_velocity_m_s: Box::new([Vector3::zeros(); MAX_BODY_SPHERES]),
        })
    }

    /// Hands the newest obstacle tracks (from the task loop) to the
    /// separation monitor; false if refused or not newer.
    ///
    /// # Real-time
    /// No allocation.
    pub fn on_tracks(&mut self, tracks: &shm_schemas::ObstacleTracks, now_ns: u64) -> bool {
        let refused_before = self.ssm.rejected;
        let taken = self.ssm.on_tracks(tracks, now_ns);
        // A refused sample is flagged with the other bad peer samples; the
        // monitor keeps the previous tracks, which age towards a stop.
        self.bad_tracks |= self.ssm.rejected > refused_before;
        taken
    }

    /// The separation monitor.
    pub fn separation_monitor(&self) -> &SeparationMonitor {
        &self.ssm
    }

    /// Current mode.
    pub fn mode(&self) -> DaemonMode {
        self.supervisor.mode()
    }

    /// Applies a mode request at the cycle boundary.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn request(&mut self, request: ModeRequest) -> Result<(), shm_schemas::ErrorCode> {
        let mode_before = self.supervisor.mode();
        let r = self.supervisor.request(request);
        if r.is_ok() && matches!(request, ModeRequest::Hold | ModeRequest::EStop) {
            self.hold.clear();
        }
        // Leaving a hold, the operator vouches for the scene: obstacles held
        // as hidden under the arm are let go.
        if r.is_ok() && request == ModeRequest::Resume && mode_before == DaemonMode::Hold {
            self.ssm.clear_hidden();
        }
        r
    }

    /// Only the first `n` slots of a peer's joint array are read; the rest
    /// stay zero whatever the peer wrote there.
    fn joints(&self, values: &[f64; MAX_JOINTS]) -> JointVector {
        let mut q = JointVector::zeros();
        q.as_mut_slice()[..self.joint_count].copy_from_slice(&values[..self.joint_count]);
        q
    }

    fn accept_state(
        &mut self,
        s: &JointState,
        now_ns: u64,
        flags: &mut u32,
    ) -> Option<JointVector> {
        if s.joint_count as usize != self.joint_count
            || s.q_rad[..self.joint_count].iter().any(|v| !v.is_finite())
        {
            *flags |= safety_flags::BAD_PEER_SAMPLE;
            self.rejected += 1;
            return None;
        }
        if self.last_state_seq.is_some_and(|last| s.seq == last) {
            return None; // duplicate: not fresh
        }
        self.last_state_seq = Some(s.seq);
        // A sample measured longer ago than the staleness window is not
        // fresh, however late it arrived (a delayed driver).
        let max_age_ns = (self.config.stale_cycles as f64 * self.dt_s * 1e9) as u64;
        if now_ns.saturating_sub(s.stamp_ns) > max_age_ns {
            return None;
        }
        self.last_state_stamp_ns = s.stamp_ns;
        Some(self.joints(&s.q_rad))
    }

    fn accept_setpoint(&mut self, sp: &TaskSetpoint, now_ns: u64, flags: &mut u32) -> bool {
        let n = self.joint_count;
        let has_posture = sp.flags & setpoint_flags::POSTURE_VALID != 0;
        let finite = sp.base_p_ee_m.iter().all(|v| v.is_finite())
            && sp.base_quat_ee_xyzw.iter().all(|v| v.is_finite())
            && sp.base_v_ee_m_s.iter().all(|v| v.is_finite())
            && sp.base_w_ee_rad_s.iter().all(|v| v.is_finite());
        let quat_norm = norm(&sp.base_quat_ee_xyzw);
        let posture_ok = !has_posture
            || (sp.joint_count as usize == n
                && sp.q_posture_rad[..n].iter().all(|v| v.is_finite()));
        let c = &self.config;
        // Bounded extrapolation: speed, validity and stamp are limited, so a
        // sample can never carry the reference far from where it says.
        let bounded = norm(&sp.base_v_ee_m_s) <= c.max_setpoint_speed_m_s
            && norm(&sp.base_w_ee_rad_s) <= c.max_setpoint_angular_speed_rad_s
            && sp.valid_for_ns <= c.max_setpoint_validity_ns
            && sp.stamp_ns <= now_ns.saturating_add(c.max_setpoint_validity_ns);
        if !finite
            || (quat_norm - 1.0).abs() > 1e-3
            || !posture_ok
            || !bounded
            || c.workspace.check(&sp.base_p_ee_m).is_err()
        {
            *flags |= safety_flags::BAD_PEER_SAMPLE;
            self.rejected += 1;
            return false;
        }
        if self.last_setpoint_seq.is_some_and(|last| sp.seq <= last) {
            return false; // old or duplicate
        }
        self.last_setpoint_seq = Some(sp.seq);
        true
    }

    /// Limits the change of commanded joint velocity to the acceleration
    /// limit, keeping the position inside the joint limits.
    ///
    /// # Real-time
    /// No allocation.
    fn limit_acceleration(&self, q_rad: &mut JointVector, qd_rad_s: &mut JointVector) {
        let dv = self.config.joint_accel_limit_rad_s2 * self.dt_s;
        let l = &self.model.limits;
        // One scale for every joint's velocity change: clamping each joint on
        // its own would turn the flange's motion away from the IK's
        // direction (and send it past a turning reference).
        let mut scale = 1.0f64;
        for i in 0..self.joint_count {
            let change = (qd_rad_s[i] - self.qd_command_rad_s[i]).abs();
            if change * scale > dv {
                scale = dv / change;
            }
        }
        for i in 0..self.joint_count {
            let prev = self.qd_command_rad_s[i];
            let vmax = l.velocity_rad_s[i];
            let v = (prev + scale * (qd_rad_s[i] - prev))
                .clamp(prev - dv, prev + dv)
                .clamp(-vmax, vmax);
            let q = (self.q_command_rad[i] + v * self.dt_s).clamp(l.lower_rad[i], l.upper_rad[i]);
            qd_rad_s[i] = (q - self.q_command_rad[i]) / self.dt_s;
            q_rad[i] = q;
        }
    }

    /// Applies the separation monitor to the candidate `(q_rad, qd_rad_s)`
    /// (already within the acceleration limit): the body's spheres at the
    /// last command, their candidate velocities and the stopping time go
    /// to [`SeparationMonitor::evaluate`]; a scale below 1 replaces the
    /// candidate by the scaled velocity, reached within the acceleration
    /// limit (one scale for all joints, as in a controlled stop).
    ///
    /// # Real-time
    /// No allocation: two walks of the chain.
    fn separate(
        &mut self,
        now_ns: u64,
        q_rad: &mut JointVector,
        qd_rad_s: &mut JointVector,
    ) -> SsmVerdict {
        if !self.ssm.watching() {
            return SsmVerdict::FREE;
        }
        self.body
            .place(&self.model, &self.q_command_rad, &mut self.body_now);
        self.body.place(&self.model, q_rad, &mut self.body_next);
        for k in 0..self.body_now.count {
            self.body_velocity_m_s[k] =
                (self.body_next.centre_m[k] - self.body_now.centre_m[k]) / self.dt_s;
        }
        let stop_time_s = qd_rad_s.amax() / self.config.joint_accel_limit_rad_s2;
        let verdict =
            self.ssm
                .evaluate(now_ns, &self.body_now, &self.body_velocity_m_s, stop_time_s);
        if verdict.scale < 1.0 {
            let mut qd = *qd_rad_s * verdict.scale;
            let mut q = self.q_command_rad + qd * self.dt_s;
            self.limit_acceleration(&mut q, &mut qd);
            *q_rad = q;
            *qd_rad_s = qd;
        }
        verdict
    }

    /// One cycle of a controlled stop: the commanded velocity falls towards
    /// zero at the joint acceleration limit (one scale for all joints, so
    /// the joint-space path stays straight), integrated from the last
    /// command, never from a measurement. Returns the new velocity and the
    /// command's mode: `Position` while braking (the servo follows the
    /// ramp), `Hold` at rest.
    ///
    /// # Real-time
    /// No allocation.
    fn stop_step(&mut self) -> (JointVector, JointCommandMode) {
        let dv = self.config.joint_accel_limit_rad_s2 * self.dt_s;
        let fastest = self.qd_command_rad_s.amax();
        let scale = if fastest <= dv {
            0.0
        } else {
            1.0 - dv / fastest
        };
        let l = &self.model.limits;
        let mut qd = JointVector::zeros();
        for i in 0..self.joint_count {
            let v = self.qd_command_rad_s[i] * scale;
            let q = (self.q_command_rad[i] + v * self.dt_s).clamp(l.lower_rad[i], l.upper_rad[i]);
            qd[i] = (q - self.q_command_rad[i]) / self.dt_s;
            self.q_command_rad[i] = q;
        }
        let mode = if qd.amax() > 0.0 {
            JointCommandMode::Position
        } else {
            JointCommandMode::Hold
        };
        (qd, mode)
    }

    /// One IK cycle. `state` and `setpoint` are the newest samples received
    /// this cycle, if any. Returns the command to publish: `None` while
    /// `Starting` (no joint state yet), since there is no position to hold
    /// and any command would move the arm somewhere it never was.
    ///
    /// # Real-time
    /// No allocation, no lock, no I/O, no formatting (checked by the counting
    /// allocator test and in the daemon's status).
    pub fn step(
        &mut self,
        now_ns: u64,
        state: Option<&JointState>,
        setpoint: Option<&TaskSetpoint>,
    ) -> (Option<&JointCommand>, CycleReport) {
        let mut s_flags = 0u32;
        if std::mem::take(&mut self.bad_tracks) {
            s_flags |= safety_flags::BAD_PEER_SAMPLE;
        }
        let mut i_flags = 0u32;
        let fresh = state.and_then(|s| self.accept_state(s, now_ns, &mut s_flags));
        if let Some(q) = fresh {
            self.q_measured_rad = q;
        }
        let mut protective_stop = false;
        if let Some(sp) = setpoint
            && sp.flags & setpoint_flags::PERCEPTION_STALE != 0
        {
            // The task loop can no longer see the obstacles it plans
            // around: stop, and hold until an explicit resume. A stop is
            // always safe to take, so it is honoured before the sample's
            // own checks (its pose is not tracked).
            s_flags |= safety_flags::PERCEPTION_STALE;
            protective_stop = self.supervisor.on_protective_stop();
        } else if let Some(sp) = setpoint
            && self.accept_setpoint(sp, now_ns, &mut s_flags)
        {
            let mut sp = *sp;
            let posture = self.joints(&sp.q_posture_rad);
            sp.q_posture_rad = posture.into();
            self.hold.push(&sp);
            if sp.motion_id != 0 {
                self.supervisor.on_motion();
            }
        }
        // The servo must follow: a large gap between command and measurement
        // (a drive in its own watchdog hold, refusing commands, or blocked)
        // is a fault: a controlled stop from the last command.
        if let Some(q) = fresh
            && self.supervisor.mode() == DaemonMode::Tracking
            && (self.q_command_rad - q).amax() > self.config.following_error_limit_rad
        {
            s_flags |= safety_flags::FOLLOWING_ERROR;
            self.supervisor.on_following_error();
        }
        let stale_events_before = self.supervisor.stale_events();
        let action = self.supervisor.on_cycle(fresh.as_ref());
        let mut fault = if s_flags & safety_flags::FOLLOWING_ERROR != 0 {
            Some(shm_schemas::ErrorCode::FollowingError)
        } else if protective_stop {
            Some(shm_schemas::ErrorCode::PerceptionStale)
        } else if self.supervisor.stale_events() > stale_events_before {
            Some(shm_schemas::ErrorCode::JointStateStale)
        } else {
            None
        };
        if self.supervisor.mode() != DaemonMode::Tracking {
            // Outside tracking the stream is ignored; on resume only samples
            // that arrive after it count, so the arm never heads back to an
            // old reference.
            self.hold.clear();
            self.ssm.reset_stop();
        }
        if self.supervisor.joint_state_stale() {
            s_flags |= safety_flags::JOINT_STATE_STALE;
        }
        let mut mode = JointCommandMode::Hold;
        let mut qd = JointVector::zeros();
        let mut ssm = SsmVerdict::FREE;
        // Only a command computed from a setpoint reflects its camera frame.
        let mut source_frame_stamp_ns = 0;
        match (action, self.hold.reference(now_ns)) {
            (Action::Track, Some(reference)) => {
                if reference.stale {
                    s_flags |= safety_flags::SETPOINT_STALE;
                }
                let target = IkTarget {
                    base_t_target: reference.base_t_ee,
                    base_v_target_m_s: reference.base_v_ee_m_s,
                    base_w_target_rad_s: reference.base_w_ee_rad_s,
                    posture_rad: reference.posture_rad,
                };
                let mut out = self.ik.step(&self.q_command_rad, &target);
                i_flags = out.flags;
                self.limit_acceleration(&mut out.q_rad, &mut out.qd_rad_s);
                // Speed and separation monitoring on the candidate: scale
                // its velocity (a stop at 0), then brake towards that
                // within the acceleration limit.
                ssm = self.separate(now_ns, &mut out.q_rad, &mut out.qd_rad_s);
                if ssm.stopped {
                    s_flags |= safety_flags::SEPARATION_STOP;
                } else if ssm.scale < 1.0 {
                    s_flags |= safety_flags::SPEED_SCALED;
                }
                match safety::check_command(
                    &out.q_rad,
                    &self.q_command_rad,
                    self.joint_count,
                    &self.model.limits,
                    self.dt_s,
                ) {
                    Ok(()) => {
                        self.q_command_rad = out.q_rad;
                        qd = out.qd_rad_s;
                        mode = JointCommandMode::Position;
                        source_frame_stamp_ns = reference.source_frame_stamp_ns;
                    }
                    Err(_) => {
                        s_flags |= safety_flags::COMMAND_REJECTED;
                        self.rejected += 1;
                        self.supervisor.on_rejected_command();
                        fault = Some(shm_schemas::ErrorCode::CommandRejected);
                        (qd, mode) = self.stop_step();
                    }
                }
            }
            (Action::Track, None) => {
                // Tracking without any setpoint: stop where commanded.
                s_flags |= safety_flags::SETPOINT_STALE;
                (qd, mode) = self.stop_step();
            }
            (Action::Stop, _) => (qd, mode) = self.stop_step(),
            (Action::Adopt { q_rad }, _) => self.q_command_rad = q_rad,
        }
        if self.supervisor.mode() == DaemonMode::EStop {
            s_flags |= safety_flags::ESTOP_LATCHED;
        }
        for i in self.joint_count..MAX_JOINTS {
            self.q_command_rad[i] = 0.0;
            qd[i] = 0.0;
        }
        // A hold commands zero velocity once stopped: tracking restarts
        // from rest (or from the braking ramp, if resumed during it).
        self.qd_command_rad_s = qd;
        let report = CycleReport {
            mode: self.supervisor.mode(),
            safety_flags: s_flags,
            ik_flags: i_flags,
            q_measured_rad: self.q_measured_rad.into(),
            q_command_rad: self.q_command_rad.into(),
            fault,
            stale_events: self.supervisor.stale_events(),
            rejected: self.rejected + self.ssm.rejected,
            ssm,
            ssm_counts: [self.ssm.stops, self.ssm.stop_cycles, self.ssm.scaled_cycles],
            ssm_min_separation_m: self.ssm.min_separation_m,
        };
        if report.mode == DaemonMode::Starting {
            return (None, report);
        }
        self.command_seq += 1;
        self.command = JointCommand {
            stamp_ns: now_ns,
            seq: self.command_seq,
            q_rad: self.q_command_rad.into(),
            qd_ff_rad_s: qd.into(),
            joint_count: self.joint_count as u32,
            mode: mode as u32,
            source_frame_stamp_ns,
            source_state_stamp_ns: self.last_state_stamp_ns,
        };
        (Some(&self.command), report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{PANDA_READY_RAD, pose_to_arrays};
    use shm_schemas::ErrorCode;

    const PERIOD_NS: u64 = 4_000_000;

    fn setpoint(stamp_ns: u64, seq: u64, p: [f64; 3], v: [f64; 3]) -> TaskSetpoint {
        TaskSetpoint {
            stamp_ns,
            seq,
            motion_id: 1,
            valid_for_ns: 50_000_000,
            base_p_ee_m: p,
            base_v_ee_m_s: v,
            joint_count: 7,
            ..TaskSetpoint::default()
        }
    }

    #[test]
    fn first_order_hold_extrapolates_then_holds_still() {
        let mut hold = SetpointHold::default();
        assert!(hold.reference(0).is_none());
        let mut sp = setpoint(1_000_000_000, 1, [0.4, 0.0, 0.5], [0.1, -0.2, 0.0]);
        sp.base_w_ee_rad_s = [0.0, 0.0, 0.5];
        hold.push(&sp);
        let r = hold.reference(1_000_000_000 + 10_000_000).unwrap();
        let p = r.base_t_ee.translation.vector;
        assert!((p - Vector3::new(0.401, -0.002, 0.5)).norm() < 1e-12);
        assert!((r.base_t_ee.rotation.angle() - 0.005).abs() < 1e-12);
        assert!(!r.stale);
        assert_eq!(r.base_v_ee_m_s, Vector3::new(0.1, -0.2, 0.0));
        // Past its validity the reference stops where the extrapolation
        // ended, with zero feed-forward: continuous, and never runs away.
        let late = hold.reference(1_000_000_000 + 200_000_000).unwrap();
        assert!(late.stale);
        let end = late.base_t_ee.translation.vector;
        assert!((end - Vector3::new(0.405, -0.01, 0.5)).norm() < 1e-12);
        assert_eq!(late.base_v_ee_m_s, Vector3::zeros());
        assert_eq!(late.base_w_ee_rad_s, Vector3::zeros());
        // A sample stamped in the future is used as is (no negative time).
        let early = hold.reference(999_000_000).unwrap();
        assert!((early.base_t_ee.translation.vector - Vector3::new(0.4, 0.0, 0.5)).norm() < 1e-15);
    }

    fn panda_loop() -> (RobotModel, IkLoop, JointState) {
        let model = RobotModel::builtin("panda").unwrap();
        let ik = IkLoop::new(
            &model,
            &IkLoopConfig::with_defaults(PERIOD_NS as f64 * 1e-9, 3, IkConfig::default()),
        )
        .unwrap();
        let mut state = JointState {
            seq: 0,
            joint_count: 7,
            ..JointState::default()
        };
        state.q_rad[..7].copy_from_slice(&PANDA_READY_RAD);
        (model, ik, state)
    }

    #[test]
    fn nothing_is_commanded_before_the_first_joint_state() {
        // A command sent while starting would hold a position the loop has
        // never measured (zeros): a servo would drive the arm there.
        let (_, mut ik, mut state) = panda_loop();
        for k in 1..=5 {
            let (cmd, report) = ik.step(k * PERIOD_NS, None, None);
            assert!(cmd.is_none(), "cycle {k}: {cmd:?}");
            assert_eq!(report.mode, DaemonMode::Starting);
        }
        state.seq = 1;
        state.stamp_ns = 6 * PERIOD_NS;
        let (cmd, report) = ik.step(6 * PERIOD_NS, Some(&state), None);
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_eq!(report.mode, DaemonMode::Idle);
        assert_eq!(cmd.seq, 1, "the servo's first command is seq 1");
        assert_eq!(cmd.q_rad, state.q_rad);
    }

    #[test]
    fn the_first_command_equals_the_measurement_and_tracking_moves_within_limits() {
        let (model, mut ik, mut state) = panda_loop();
        state.seq = 1;
        state.stamp_ns = PERIOD_NS;
        let (cmd, report) = ik.step(PERIOD_NS, Some(&state), None);
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_eq!(cmd.q_rad, state.q_rad);
        assert_eq!(cmd.mode, JointCommandMode::Hold as u32);
        assert_eq!(report.mode, DaemonMode::Idle);
        // A setpoint 5 cm away: tracking starts, the command moves toward
        // it but never faster than the velocity limits.
        let home = model.fk(&JointVector::from_column_slice(&state.q_rad));
        let mut goal = home;
        goal.translation.vector.y += 0.05;
        let (p, q) = pose_to_arrays(&goal);
        let mut prev = JointVector::from_column_slice(&state.q_rad);
        for k in 2..400u64 {
            let now = k * PERIOD_NS;
            let mut sp = setpoint(now, k, p, [0.0; 3]);
            sp.base_quat_ee_xyzw = q;
            state.seq = k;
            state.stamp_ns = now;
            let (cmd, report) = ik.step(now, Some(&state), Some(&sp));
            let cmd = cmd.expect("a command once the joint state arrived");
            let q_cmd = JointVector::from_column_slice(&cmd.q_rad);
            for i in 0..7 {
                assert!(
                    (q_cmd[i] - prev[i]).abs() <= model.limits.velocity_rad_s[i] * 0.004 + 1e-12
                );
            }
            prev = q_cmd;
            state.q_rad = cmd.q_rad; // a perfect servo
            if k > 2 {
                assert_eq!(report.mode, DaemonMode::Tracking);
                assert_eq!(cmd.mode, JointCommandMode::Position as u32);
            }
        }
        let reached = model.fk(&prev);
        assert!((reached.translation.vector - goal.translation.vector).norm() < 1e-4);
    }

    #[test]
    fn commands_carry_the_camera_stamp_of_the_setpoint_they_track_and_holds_carry_none() {
        let (model, mut ik, mut state) = panda_loop();
        state.seq = 1;
        state.stamp_ns = PERIOD_NS;
        let (cmd, _) = ik.step(PERIOD_NS, Some(&state), None);
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_eq!(cmd.source_frame_stamp_ns, 0);
        let home = model.fk(&JointVector::from_column_slice(&state.q_rad));
        let (p, q) = pose_to_arrays(&home);
        let mut last_sent = 0;
        for k in 2..20u64 {
            let now = k * PERIOD_NS;
            state.seq = k;
            state.stamp_ns = now;
            // A new setpoint every other cycle: in between, the hold
            // extrapolates the newest one and keeps its stamp.
            let sp = (k % 2 == 0).then(|| {
                let mut sp = setpoint(now, k, p, [0.0; 3]);
                sp.base_quat_ee_xyzw = q;
                sp.source_frame_stamp_ns = 1_000 + k;
                sp
            });
            if let Some(sp) = &sp {
                last_sent = sp.source_frame_stamp_ns;
            }
            let (cmd, report) = ik.step(now, Some(&state), sp.as_ref());
            let cmd = cmd.expect("a command once the joint state arrived");
            state.q_rad = cmd.q_rad;
            if k > 2 {
                assert_eq!(report.mode, DaemonMode::Tracking);
                assert_eq!(cmd.source_frame_stamp_ns, last_sent, "cycle {k}");
            }
        }
        ik.request(ModeRequest::Hold).unwrap();
        state.seq = 20;
        state.stamp_ns = 20 * PERIOD_NS;
        let (cmd, report) = ik.step(20 * PERIOD_NS, Some(&state), None);
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_eq!(report.mode, DaemonMode::Hold);
        assert_eq!(cmd.source_frame_stamp_ns, 0);
    }

    #[test]
    fn a_nan_setpoint_or_state_is_refused_and_flagged() {
        let (_, mut ik, mut state) = panda_loop();
        state.seq = 1;
        ik.step(PERIOD_NS, Some(&state), None);
        let mut bad = setpoint(2 * PERIOD_NS, 1, [0.4, f64::NAN, 0.5], [0.0; 3]);
        state.seq = 2;
        let (cmd, report) = ik.step(2 * PERIOD_NS, Some(&state), Some(&bad));
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_ne!(report.safety_flags & safety_flags::BAD_PEER_SAMPLE, 0);
        assert_eq!(report.mode, DaemonMode::Idle);
        assert!(cmd.q_rad.iter().all(|v| v.is_finite()));
        bad.base_p_ee_m[1] = 0.0;
        bad.base_quat_ee_xyzw = [0.0, 0.0, 0.0, 3.0];
        bad.seq = 2;
        let (_, report) = ik.step(3 * PERIOD_NS, None, Some(&bad));
        assert_ne!(report.safety_flags & safety_flags::BAD_PEER_SAMPLE, 0);
        state.seq = 3;
        state.q_rad[0] = f64::INFINITY;
        let (cmd, report) = ik.step(4 * PERIOD_NS, Some(&state), None);
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_ne!(report.safety_flags & safety_flags::BAD_PEER_SAMPLE, 0);
        assert!(cmd.q_rad.iter().all(|v| v.is_finite()));
        assert_eq!(report.rejected, 3);
    }

    /// How a hold is entered in [`every_way_into_a_hold_is_a_controlled_stop`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Entry {
        Operator,
        EStop,
        StaleState,
        FrozenState,
        FollowingError,
        PerceptionStale,
    }

    #[test]
    fn every_way_into_a_hold_is_a_controlled_stop() {
        let dt = PERIOD_NS as f64 * 1e-9;
        let accel =
            IkLoopConfig::with_defaults(dt, 3, IkConfig::default()).joint_accel_limit_rad_s2;
        for entry in [
            Entry::Operator,
            Entry::EStop,
            Entry::StaleState,
            Entry::FrozenState,
            Entry::FollowingError,
            Entry::PerceptionStale,
        ] {
            let (model, mut ik, mut state) = panda_loop();
            let home = model.fk(&JointVector::from_column_slice(&state.q_rad));
            let (p0, quat) = pose_to_arrays(&home);
            let mut commands: Vec<JointCommand> = Vec::new();
            let mut entered_at = None;
            let mut reference_q = None;
            for k in 1..400u64 {
                let now = k * PERIOD_NS;
                // A setpoint moving at 0.5 m/s along y.
                let y = 0.5 * now as f64 * 1e-9;
                let mut sp = setpoint(now, k, [p0[0], p0[1] + y.min(0.3), p0[2]], [0.0, 0.5, 0.0]);
                sp.base_quat_ee_xyzw = quat;
                let triggered = k >= 150;
                if triggered && entered_at.is_none() {
                    entered_at = Some(commands.len());
                    match entry {
                        Entry::Operator => ik.request(ModeRequest::Hold).unwrap(),
                        Entry::EStop => ik.request(ModeRequest::EStop).unwrap(),
                        Entry::FrozenState => reference_q = Some(state),
                        Entry::StaleState | Entry::FollowingError | Entry::PerceptionStale => {}
                    }
                }
                state.seq = k;
                state.stamp_ns = now;
                let fed = match entry {
                    Entry::StaleState if triggered => None,
                    // The servo still follows, but its state is frozen
                    // (its `--fault-freeze-after-s`): same seq, old values.
                    Entry::FrozenState if triggered => reference_q.as_ref(),
                    Entry::FollowingError if triggered => {
                        // The arm stopped 0.3 rad short on joint 0.
                        let mut lagging = state;
                        lagging.q_rad[0] -= 0.3;
                        reference_q = Some(lagging);
                        reference_q.as_ref()
                    }
                    _ => Some(&state),
                };
                let sp = match entry {
                    // The task loop's protective stop, once.
                    Entry::PerceptionStale if k == 150 => {
                        sp.flags = setpoint_flags::PERCEPTION_STALE;
                        Some(sp)
                    }
                    _ => (!triggered).then_some(sp),
                };
                let (cmd, report) = ik.step(now, fed, sp.as_ref());
                if entry == Entry::PerceptionStale && k == 150 {
                    assert_eq!(report.mode, DaemonMode::Hold);
                    assert_ne!(report.safety_flags & safety_flags::PERCEPTION_STALE, 0);
                    assert_eq!(report.fault, Some(ErrorCode::PerceptionStale));
                }
                let cmd = *cmd.expect("a command once the joint state arrived");
                if entry != Entry::FrozenState || !triggered {
                    state.q_rad = cmd.q_rad; // a perfect servo
                }
                // Staleness is declared after 3 cycles without fresh state.
                if k >= 153 {
                    assert_ne!(report.mode, DaemonMode::Tracking, "{entry:?} cycle {k}");
                }
                commands.push(cmd);
            }
            let at = entered_at.unwrap();
            let before = &commands[at - 1];
            let moving = before
                .qd_ff_rad_s
                .iter()
                .map(|v| v.abs())
                .fold(0.0, f64::max);
            assert!(
                moving > 0.3,
                "{entry:?}: the arm was moving ({moving} rad/s)"
            );
            for (k, w) in commands.windows(3).enumerate() {
                for i in 0..7 {
                    let dd = (w[2].q_rad[i] - w[1].q_rad[i]) - (w[1].q_rad[i] - w[0].q_rad[i]);
                    assert!(
                        dd.abs() <= accel * dt * dt * (1.0 + 1e-9),
                        "{entry:?}: commands {k}..{} change joint {i}'s velocity at {} rad/s^2",
                        k + 2,
                        dd / (dt * dt)
                    );
                }
            }
            // No reversal: each joint keeps its direction until it stops.
            for w in commands[at - 1..].windows(2) {
                for i in 0..7 {
                    let step = w[1].q_rad[i] - w[0].q_rad[i];
                    assert!(
                        step * before.qd_ff_rad_s[i] >= -1e-15,
                        "{entry:?}: joint {i} reversed"
                    );
                }
            }
            // At rest well before the end, holding with zero velocity.
            let last = commands.last().unwrap();
            assert_eq!(last.mode, JointCommandMode::Hold as u32, "{entry:?}");
            assert_eq!(last.qd_ff_rad_s, [0.0; MAX_JOINTS], "{entry:?}");
            assert_eq!(commands[commands.len() - 50].q_rad, last.q_rad, "{entry:?}");
        }
    }

    #[test]
    fn stale_state_holds_the_last_measurement_and_estop_refuses_resume() {
        let (_, mut ik, mut state) = panda_loop();
        state.seq = 1;
        ik.step(PERIOD_NS, Some(&state), None);
        for k in 2..=4 {
            let (cmd, _) = ik.step(k * PERIOD_NS, None, None);
            let cmd = cmd.expect("a command once the joint state arrived");
            assert_eq!(cmd.mode, JointCommandMode::Hold as u32);
        }
        let (cmd, report) = ik.step(5 * PERIOD_NS, None, None);
        let cmd = cmd.expect("a command once the joint state arrived");
        assert_eq!(report.mode, DaemonMode::FaultHold);
        assert_ne!(report.safety_flags & safety_flags::JOINT_STATE_STALE, 0);
        assert_eq!(cmd.q_rad, state.q_rad);
        assert_eq!(cmd.qd_ff_rad_s, [0.0; MAX_JOINTS]);
        ik.request(ModeRequest::EStop).unwrap();
        assert_eq!(
            ik.request(ModeRequest::Resume),
            Err(ErrorCode::EStopLatched)
        );
    }
}
