//! Per-joint second-order position servo.
//!
//! Each joint follows
//!
//! ```text
//! qdd = wn^2 (q_cmd - q) + 2 zeta wn (qd_ff - qd)
//! ```
//!
//! integrated with semi-implicit (symplectic) Euler at the step period
//! (1 ms by default): `qd += qdd dt; q += qd dt`.
//!
//! The law is evaluated in its equivalent cascade form
//! `qdd = 2 zeta wn (v_ref - qd)` with `v_ref = qd_ff + wn / (2 zeta) (q_cmd - q)`,
//! which is the same expression, but lets the limits act where a real drive
//! applies them:
//!
//! 1. the position-error part of `v_ref` is capped by the braking envelope
//!    `sqrt(2 a_b |q_cmd - q|)` (`a_b` = [`BRAKE_FRACTION`] of the
//!    acceleration limit), so a joint that is acceleration-limited on a large
//!    step still stops at the target instead of overshooting it; for errors
//!    below `8 zeta^2 a_b / wn^2` (16 mrad with the defaults) the cap is not
//!    active and the law above holds exactly;
//! 2. `v_ref` is clamped to the velocity limit and to the braking envelopes
//!    of both position limits (so joints decelerate into a limit);
//! 3. `qdd` is clamped to `min(accel limit, effort limit / inertia)`;
//! 4. `qd` is clamped to the velocity limit, `q` to the position limits (a
//!    joint that reaches a limit stops there with zero velocity).
//!
//! The effort is `tau = inertia * qdd` with a nominal per-joint inertia.
//! [`joint_state_flags::SATURATED`] is set for a step in which any of these
//! limits (or the clamping of an out-of-range commanded position) was active.
//!
//! ## Defaults and why
//!
//! - `wn` = 50 rad/s (8 Hz): the daemon streams setpoints at 250 Hz (4 ms
//!   zero-order hold). At 50 rad/s the 250 Hz staircase is attenuated by about
//!   `(wn / (2 pi 250 Hz))^2 ~ 1e-3`, so the joint moves smoothly, while the
//!   tracking lag of a ramp without feed-forward is only `2 zeta / wn` = 40 ms
//!   (zero with correct `qd_ff`) and a small step settles (2 %) in about
//!   `5.8 / wn` ~ 120 ms. `wn dt` = 0.05 keeps the Euler integration accurate.
//! - `zeta` = 1: critically damped, no overshoot.
//! - acceleration limit 10 rad/s^2, nominal inertia 0.5 kg m^2 (5 N m at the
//!   acceleration limit: inside the Panda's smallest effort limit, 12 N m).
//! - watchdog 20 ms = 5 command periods at 250 Hz.
//!
//! ## Commands and the watchdog
//!
//! [`Servo::apply_command`] validates a command (joint count, mode, finite
//! values, sequence number, age) and returns a [`CommandRejection`] for one
//! it ignores; rejections are counted in [`CommandCounters`]. Before the first
//! command the servo holds its initial position
//! ([`joint_state_flags::NO_COMMAND_YET`]). When no command has been accepted
//! for the watchdog time it stops each joint at the acceleration limit and
//! holds where it stopped, with zero velocity
//! ([`joint_state_flags::WATCHDOG_HOLD`]), until commands resume. A joint cannot
//! stop within zero time, so "hold the current position" means: brake along
//! the envelope to the nearest point it can stop at, then hold it.
//!
//! While the watchdog holds, a command with any sequence number is accepted
//! (a restarted daemon starts counting from the beginning again); otherwise a
//! command whose `seq` is not newer than the last one applied is ignored.

use shm_schemas::{JointCommand, JointCommandMode, JointState, MAX_JOINTS, joint_state_flags};

/// One value per joint slot; slots past the joint count are zero.
pub type Joints = [f64; MAX_JOINTS];

/// Fraction of the acceleration limit used for the braking envelopes, so the
/// inner velocity loop has headroom to follow them (it needs
/// `a_b / (2 zeta wn)` of velocity error to decelerate at `a_b`).
pub const BRAKE_FRACTION: f64 = 0.5;

/// Joint limits in the robot's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoLimits {
    /// Lower position limit, rad (may be `-inf` for continuous joints).
    pub lower_rad: Joints,
    /// Upper position limit, rad (may be `+inf`).
    pub upper_rad: Joints,
    /// Symmetric velocity limit, rad/s (> 0).
    pub velocity_rad_s: Joints,
    /// Symmetric effort limit, N m (> 0, may be `+inf`).
    pub effort_nm: Joints,
}

impl ServoLimits {
    /// The same limits on the first `joint_count` joints (tests, examples).
    pub fn uniform(
        joint_count: usize,
        lower_rad: f64,
        upper_rad: f64,
        velocity_rad_s: f64,
        effort_nm: f64,
    ) -> Self {
        let mut l = Self {
            lower_rad: [0.0; MAX_JOINTS],
            upper_rad: [0.0; MAX_JOINTS],
            velocity_rad_s: [0.0; MAX_JOINTS],
            effort_nm: [0.0; MAX_JOINTS],
        };
        for i in 0..joint_count.min(MAX_JOINTS) {
            l.lower_rad[i] = lower_rad;
            l.upper_rad[i] = upper_rad;
            l.velocity_rad_s[i] = velocity_rad_s;
            l.effort_nm[i] = effort_nm;
        }
        l
    }
}

/// Servo dynamics and watchdog parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Integration step, ns (1 ms at 1 kHz).
    pub period_ns: u64,
    /// Natural frequency `wn`, rad/s.
    pub natural_frequency_rad_s: f64,
    /// Damping ratio `zeta` (1: critically damped).
    pub damping_ratio: f64,
    /// Acceleration limit per joint, rad/s^2.
    pub accel_limit_rad_s2: Joints,
    /// Nominal inertia per joint, kg m^2 (effort = inertia * qdd).
    pub inertia_kgm2: Joints,
    /// Hold when no command was accepted for this long, ns.
    pub watchdog_ns: u64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            period_ns: 1_000_000,
            natural_frequency_rad_s: 50.0,
            damping_ratio: 1.0,
            accel_limit_rad_s2: [10.0; MAX_JOINTS],
            inertia_kgm2: [0.5; MAX_JOINTS],
            watchdog_ns: 20_000_000,
        }
    }
}

/// A parameter or limit [`Servo::new`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// `joint_count` is 0 or more than [`MAX_JOINTS`].
    #[error("joint count {0} is outside 1..={MAX_JOINTS}")]
    JointCount(usize),
    /// A scalar parameter is not finite and positive.
    #[error("{field} must be finite and > 0, got {value}")]
    NotPositive {
        /// Parameter name.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// A per-joint parameter or limit is out of its range.
    #[error("{field} of joint {joint} must be > 0 (and not NaN), got {value}")]
    JointNotPositive {
        /// Parameter name.
        field: &'static str,
        /// Joint index, from 0.
        joint: usize,
        /// The value given.
        value: f64,
    },
    /// Lower position limit above the upper one, or NaN.
    #[error("joint {joint}: position limits [{lower}, {upper}] rad are not an interval")]
    BadPositionLimits {
        /// Joint index, from 0.
        joint: usize,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
    /// The initial position is not finite or outside the position limits.
    #[error("initial position of joint {joint} is {value} rad, outside [{lower}, {upper}] rad")]
    InitialOutsideLimits {
        /// Joint index, from 0.
        joint: usize,
        /// The value given, rad.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
}

/// Why [`Servo::apply_command`] ignored a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandRejection {
    /// `joint_count` differs from the robot's.
    #[error("joint_count {got}, the robot has {expected}")]
    WrongJointCount {
        /// The command's joint count.
        got: u32,
        /// The robot's joint count.
        expected: u32,
    },
    /// `mode` is not a [`JointCommandMode`].
    #[error("unknown mode {0}")]
    UnknownMode(u32),
    /// A used `q_rad` (or, in position mode, `qd_ff_rad_s`) slot is NaN or infinite.
    #[error("non-finite value for joint {joint}")]
    NonFinite {
        /// Joint index, from 0.
        joint: u32,
    },
    /// `seq` is not newer than the last applied command (duplicate or reordered).
    #[error("seq {seq} is not newer than the last applied seq {last}")]
    StaleSeq {
        /// The command's seq.
        seq: u64,
        /// The last applied seq.
        last: u64,
    },
    /// `stamp_ns` is older than the watchdog time.
    #[error("command is {age_ns} ns old, older than the watchdog time")]
    Expired {
        /// Age at arrival, ns.
        age_ns: u64,
    },
}

/// Counts of accepted and ignored commands since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CommandCounters {
    /// Commands applied.
    pub accepted: u64,
    /// [`CommandRejection::WrongJointCount`].
    pub wrong_joint_count: u64,
    /// [`CommandRejection::UnknownMode`].
    pub unknown_mode: u64,
    /// [`CommandRejection::NonFinite`].
    pub non_finite: u64,
    /// [`CommandRejection::StaleSeq`].
    pub stale_seq: u64,
    /// [`CommandRejection::Expired`].
    pub expired: u64,
    /// Times the watchdog fired.
    pub watchdog_trips: u64,
}

impl CommandCounters {
    /// All ignored commands.
    pub fn rejected(&self) -> u64 {
        self.wrong_joint_count + self.unknown_mode + self.non_finite + self.stale_seq + self.expired
    }
}

/// Where the servo's reference comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    /// Holding the initial position.
    NoCommandYet,
    /// Tracking the last accepted command.
    Command,
    /// The watchdog fired: holding the stop point.
    WatchdogHold,
}

/// The simulated servo of one robot. Lifecycle: [`Servo::new`] (all checks),
/// then [`Servo::apply_command`] / [`Servo::step`] from the loop.
#[derive(Debug, Clone)]
pub struct Servo {
    params: ServoParams,
    limits: ServoLimits,
    joint_count: usize,
    dt_s: f64,
    /// min(accel limit, effort limit / inertia), rad/s^2.
    accel_max: Joints,
    q: Joints,
    qd: Joints,
    tau: Joints,
    q_ref: Joints,
    qd_ff: Joints,
    /// The accepted command's position was clamped into the limits.
    ref_clamped: bool,
    saturated: bool,
    source: Source,
    last_command_seq: u64,
    last_command_ns: u64,
    counters: CommandCounters,
}

fn positive(field: &'static str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::NotPositive { field, value })
    }
}

impl Servo {
    /// A servo at rest at `q0` (one value per joint), holding it until the
    /// first command.
    pub fn new(
        params: ServoParams,
        limits: ServoLimits,
        joint_count: usize,
        q0: &[f64],
    ) -> Result<Self, ConfigError> {
        if joint_count == 0 || joint_count > MAX_JOINTS {
            return Err(ConfigError::JointCount(joint_count));
        }
        if q0.len() != joint_count {
            return Err(ConfigError::JointCount(q0.len()));
        }
        positive("period_ns", params.period_ns as f64)?;
        positive("natural frequency (rad/s)", params.natural_frequency_rad_s)?;
        positive("damping ratio", params.damping_ratio)?;
        positive("watchdog time (ns)", params.watchdog_ns as f64)?;
        let mut accel_max = [0.0; MAX_JOINTS];
        let mut q = [0.0; MAX_JOINTS];
        for j in 0..joint_count {
            let per_joint = [
                ("acceleration limit (rad/s^2)", params.accel_limit_rad_s2[j]),
                ("inertia (kg m^2)", params.inertia_kgm2[j]),
                ("velocity limit (rad/s)", limits.velocity_rad_s[j]),
                ("effort limit (N m)", limits.effort_nm[j]),
            ];
            for (field, value) in per_joint {
                // Infinite limits are allowed (the limit is then inactive).
                if value.is_nan() || value <= 0.0 {
                    return Err(ConfigError::JointNotPositive {
                        field,
                        joint: j,
                        value,
                    });
                }
            }
            let (lower, upper) = (limits.lower_rad[j], limits.upper_rad[j]);
            if lower.is_nan() || upper.is_nan() || lower > upper {
                return Err(ConfigError::BadPositionLimits {
                    joint: j,
                    lower,
                    upper,
                });
            }
            if !q0[j].is_finite() || q0[j] < lower || q0[j] > upper {
                return Err(ConfigError::InitialOutsideLimits {
                    joint: j,
                    value: q0[j],
                    lower,
                    upper,
                });
            }
            accel_max[j] =
                params.accel_limit_rad_s2[j].min(limits.effort_nm[j] / params.inertia_kgm2[j]);
            if !accel_max[j].is_finite() {
                return Err(ConfigError::JointNotPositive {
                    field: "acceleration limit (rad/s^2)",
                    joint: j,
                    value: accel_max[j],
                });
            }
            q[j] = q0[j];
        }
        Ok(Self {
            params,
            limits,
            joint_count,
            dt_s: params.period_ns as f64 * 1e-9,
            accel_max,
            q,
            qd: [0.0; MAX_JOINTS],
            tau: [0.0; MAX_JOINTS],
            q_ref: q,
            qd_ff: [0.0; MAX_JOINTS],
            ref_clamped: false,
            saturated: false,
            source: Source::NoCommandYet,
            last_command_seq: 0,
            last_command_ns: 0,
            counters: CommandCounters::default(),
        })
    }

    /// Validates `cmd` and, if it passes, makes it the servo's reference.
    /// `now_ns` is the CLOCK_MONOTONIC arrival time (it starts the watchdog
    /// and is compared with `cmd.stamp_ns`).
    ///
    /// # Real-time
    /// No allocation, no lock, no system call.
    pub fn apply_command(
        &mut self,
        cmd: &JointCommand,
        now_ns: u64,
    ) -> Result<(), CommandRejection> {
        let r = self.check(cmd, now_ns);
        let c = &mut self.counters;
        match r {
            Ok(mode) => {
                c.accepted += 1;
                let n = self.joint_count;
                self.ref_clamped = false;
                for j in 0..n {
                    let (lo, hi) = (self.limits.lower_rad[j], self.limits.upper_rad[j]);
                    let q = cmd.q_rad[j];
                    self.q_ref[j] = q.clamp(lo, hi);
                    self.ref_clamped |= self.q_ref[j] != q;
                    self.qd_ff[j] = match mode {
                        JointCommandMode::Position => cmd.qd_ff_rad_s[j],
                        JointCommandMode::Hold => 0.0,
                    };
                }
                self.source = Source::Command;
                self.last_command_seq = cmd.seq;
                self.last_command_ns = now_ns;
                Ok(())
            }
            Err(e) => {
                match e {
                    CommandRejection::WrongJointCount { .. } => c.wrong_joint_count += 1,
                    CommandRejection::UnknownMode(_) => c.unknown_mode += 1,
                    CommandRejection::NonFinite { .. } => c.non_finite += 1,
                    CommandRejection::StaleSeq { .. } => c.stale_seq += 1,
                    CommandRejection::Expired { .. } => c.expired += 1,
                }
                Err(e)
            }
        }
    }

    fn check(&self, cmd: &JointCommand, now_ns: u64) -> Result<JointCommandMode, CommandRejection> {
        if cmd.joint_count as usize != self.joint_count {
            return Err(CommandRejection::WrongJointCount {
                got: cmd.joint_count,
                expected: self.joint_count as u32,
            });
        }
        let mode =
            JointCommandMode::from_u32(cmd.mode).ok_or(CommandRejection::UnknownMode(cmd.mode))?;
        for j in 0..self.joint_count {
            let ff_ok = mode == JointCommandMode::Hold || cmd.qd_ff_rad_s[j].is_finite();
            if !cmd.q_rad[j].is_finite() || !ff_ok {
                return Err(CommandRejection::NonFinite { joint: j as u32 });
            }
        }
        if self.source == Source::Command && cmd.seq <= self.last_command_seq {
            return Err(CommandRejection::StaleSeq {
                seq: cmd.seq,
                last: self.last_command_seq,
            });
        }
        let age_ns = now_ns.saturating_sub(cmd.stamp_ns);
        if age_ns > self.params.watchdog_ns {
            return Err(CommandRejection::Expired { age_ns });
        }
        Ok(mode)
    }

    /// Advances the dynamics by one period; `now_ns` (CLOCK_MONOTONIC) drives
    /// the watchdog.
    ///
    /// # Real-time
    /// No allocation, no lock, no system call.
    pub fn step(&mut self, now_ns: u64) {
        if self.source == Source::Command
            && now_ns.saturating_sub(self.last_command_ns) > self.params.watchdog_ns
        {
            self.trip_watchdog();
        }
        let wn = self.params.natural_frequency_rad_s;
        let zeta = self.params.damping_ratio;
        let gain_v = 2.0 * zeta * wn;
        let gain_p = wn / (2.0 * zeta);
        let dt = self.dt_s;
        let mut saturated = self.ref_clamped && self.source == Source::Command;
        for j in 0..self.joint_count {
            let (lo, hi) = (self.limits.lower_rad[j], self.limits.upper_rad[j]);
            let v_max = self.limits.velocity_rad_s[j];
            let a_max = self.accel_max[j];
            let a_brake = BRAKE_FRACTION * a_max;
            let (q, qd) = (self.q[j], self.qd[j]);

            // Position-error part of the velocity reference, capped by the
            // braking envelope toward the target.
            let e = self.q_ref[j] - q;
            let mut v_corr = gain_p * e;
            let envelope = (2.0 * a_brake * e.abs()).sqrt();
            if v_corr.abs() > envelope {
                v_corr = envelope.copysign(e);
                saturated = true;
            }
            let mut v_ref = self.qd_ff[j] + v_corr;
            // Velocity limit, then braking envelopes of the position limits.
            let v_hi = v_max.min((2.0 * a_brake * (hi - q).max(0.0)).sqrt());
            let v_lo = (-v_max).max(-(2.0 * a_brake * (q - lo).max(0.0)).sqrt());
            if v_ref > v_hi {
                v_ref = v_hi;
                saturated = true;
            } else if v_ref < v_lo {
                v_ref = v_lo;
                saturated = true;
            }

            let mut qdd = gain_v * (v_ref - qd);
            if qdd.abs() > a_max {
                qdd = a_max.copysign(qdd);
                saturated = true;
            }
            let mut qd_new = qd + qdd * dt;
            if qd_new.abs() > v_max {
                qd_new = v_max.copysign(qd_new);
                saturated = true;
            }
            let mut q_new = q + qd_new * dt;
            // q is always inside [lo, hi], so crossing a limit means moving
            // toward it: stop there.
            if q_new > hi {
                q_new = hi;
                qd_new = 0.0;
                saturated = true;
            } else if q_new < lo {
                q_new = lo;
                qd_new = 0.0;
                saturated = true;
            }
            let effort_max = self.limits.effort_nm[j];
            let mut tau = self.params.inertia_kgm2[j] * qdd;
            if tau.abs() > effort_max {
                tau = effort_max.copysign(tau);
                saturated = true;
            }
            self.q[j] = q_new;
            self.qd[j] = qd_new;
            self.tau[j] = tau;
        }
        self.saturated = saturated;
    }

    /// Switches to the watchdog hold: each joint brakes (at the envelope
    /// deceleration) to where it can stop, and holds there.
    fn trip_watchdog(&mut self) {
        self.source = Source::WatchdogHold;
        self.counters.watchdog_trips += 1;
        self.ref_clamped = false;
        for j in 0..self.joint_count {
            let qd = self.qd[j];
            let stop = self.q[j] + qd * qd.abs() / (2.0 * BRAKE_FRACTION * self.accel_max[j]);
            self.q_ref[j] = stop.clamp(self.limits.lower_rad[j], self.limits.upper_rad[j]);
            self.qd_ff[j] = 0.0;
        }
    }

    /// [`joint_state_flags`] bits of the current state (without
    /// `FAULT_INJECTION_ACTIVE`, which [`crate::fault`] adds).
    pub fn status_flags(&self) -> u32 {
        let mut f = 0;
        match self.source {
            Source::NoCommandYet => f |= joint_state_flags::NO_COMMAND_YET,
            Source::WatchdogHold => f |= joint_state_flags::WATCHDOG_HOLD,
            Source::Command => {}
        }
        if self.saturated {
            f |= joint_state_flags::SATURATED;
        }
        f
    }

    /// The current state as a bus sample with `stamp_ns`; `seq` is left 0
    /// for the publishing side to fill in.
    ///
    /// # Real-time
    /// No allocation, no lock, no system call.
    pub fn joint_state(&self, stamp_ns: u64) -> JointState {
        JointState {
            stamp_ns,
            seq: 0,
            q_rad: self.q,
            qd_rad_s: self.qd,
            tau_nm: self.tau,
            joint_count: self.joint_count as u32,
            status_flags: self.status_flags(),
            last_command_seq: self.last_command_seq,
        }
    }

    /// Joint positions, rad.
    pub fn q(&self) -> &Joints {
        &self.q
    }

    /// Joint velocities, rad/s.
    pub fn qd(&self) -> &Joints {
        &self.qd
    }

    /// Joint efforts, N m.
    pub fn tau(&self) -> &Joints {
        &self.tau
    }

    /// Number of joints.
    pub fn joint_count(&self) -> usize {
        self.joint_count
    }

    /// Effective acceleration limit per joint (accel limit and effort limit /
    /// inertia), rad/s^2.
    pub fn accel_max(&self) -> &Joints {
        &self.accel_max
    }

    /// Command statistics.
    pub fn counters(&self) -> &CommandCounters {
        &self.counters
    }

    /// The parameters.
    pub fn params(&self) -> &ServoParams {
        &self.params
    }

    /// The limits.
    pub fn limits(&self) -> &ServoLimits {
        &self.limits
    }

    /// Sequence number of the last applied command (0 before the first).
    pub fn last_command_seq(&self) -> u64 {
        self.last_command_seq
    }
}

#[cfg(test)]
// Joint-indexed checks read several arrays with the same index.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const MS: u64 = 1_000_000;

    fn limits() -> ServoLimits {
        ServoLimits::uniform(3, -2.0, 2.0, 2.0, 50.0)
    }

    fn servo(q0: &[f64]) -> Servo {
        Servo::new(ServoParams::default(), limits(), q0.len(), q0).unwrap()
    }

    fn command(seq: u64, stamp_ns: u64, q: &[f64], qd_ff: &[f64]) -> JointCommand {
        let mut c = JointCommand {
            seq,
            stamp_ns,
            joint_count: q.len() as u32,
            mode: JointCommandMode::Position as u32,
            ..JointCommand::default()
        };
        c.q_rad[..q.len()].copy_from_slice(q);
        c.qd_ff_rad_s[..qd_ff.len()].copy_from_slice(qd_ff);
        c
    }

    /// Steps the servo for `steps` ms, re-sending `target` every 4 ms (as the
    /// daemon does), and calls `check` after each step.
    fn track(
        s: &mut Servo,
        now_ns: &mut u64,
        seq: &mut u64,
        target: &[f64],
        steps: usize,
        mut check: impl FnMut(&Servo),
    ) {
        for k in 0..steps {
            if k % 4 == 0 {
                *seq += 1;
                s.apply_command(&command(*seq, *now_ns, target, &[]), *now_ns)
                    .unwrap();
            }
            *now_ns += MS;
            s.step(*now_ns);
            check(s);
        }
    }

    #[test]
    fn small_step_follows_the_critically_damped_response_without_overshoot() {
        let mut s = servo(&[0.0]);
        let (mut now, mut seq) = (0, 0);
        // Small enough that wn^2 e0 stays below the acceleration limit.
        let e0 = 0.003;
        let wn = s.params().natural_frequency_rad_s;
        let mut t = 0.0;
        let mut worst: f64 = 0.0;
        track(&mut s, &mut now, &mut seq, &[e0], 1000, |s| {
            t += 1e-3;
            let q = s.q()[0];
            assert!(q <= e0, "overshoot: q = {q} at t = {t}");
            // Analytic continuous response: e(t) = e0 (1 + wn t) exp(-wn t).
            let q_exact = e0 - e0 * (1.0 + wn * t) * (-wn * t).exp();
            worst = worst.max((q - q_exact).abs());
            assert_eq!(s.status_flags() & joint_state_flags::SATURATED, 0);
        });
        // Semi-implicit Euler at wn dt = 0.05: within 3 % of the step.
        assert!(worst < 0.03 * e0, "max deviation from analytic {worst}");
        assert!((s.q()[0] - e0).abs() < 1e-9, "q = {}", s.q()[0]);
        assert!(s.qd()[0].abs() < 1e-9);
    }

    #[test]
    fn large_step_is_acceleration_limited_and_stops_at_the_target() {
        let mut s = servo(&[-1.5, 1.5]);
        let (mut now, mut seq) = (0, 0);
        let target = [1.5, -1.0];
        let mut prev_qd = *s.qd();
        let mut saw_saturation = false;
        track(&mut s, &mut now, &mut seq, &target, 4000, |s| {
            for j in 0..2 {
                let acc = (s.qd()[j] - prev_qd[j]) / 1e-3;
                assert!(acc.abs() <= 10.0 + 1e-9, "joint {j}: accel {acc}");
                assert!(s.qd()[j].abs() <= 2.0);
                let past = (s.q()[j] - target[j]) * (target[j] - [-1.5, 1.5][j]).signum();
                assert!(past < 1e-4, "joint {j} overshoots by {past}");
            }
            saw_saturation |= s.status_flags() & joint_state_flags::SATURATED != 0;
            prev_qd = *s.qd();
        });
        assert!(saw_saturation);
        for j in 0..2 {
            assert!(
                (s.q()[j] - target[j]).abs() < 1e-6,
                "joint {j}: {}",
                s.q()[j]
            );
        }
        assert_eq!(s.status_flags() & joint_state_flags::SATURATED, 0);
    }

    #[test]
    fn random_commands_never_exceed_the_velocity_acceleration_position_or_effort_limits() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut l = limits();
        l.velocity_rad_s[..3].copy_from_slice(&[2.0, 1.0, 0.5]);
        l.effort_nm[2] = 2.0; // effort-limited: 2 N m / 0.5 kg m^2 = 4 rad/s^2
        let mut s = Servo::new(ServoParams::default(), l, 3, &[0.0, 1.9, -1.9]).unwrap();
        assert_eq!(s.accel_max()[2], 4.0);
        let mut now = 0;
        let mut prev_qd = *s.qd();
        for k in 0..60_000u64 {
            if k % 4 == 0 && rng.random_bool(0.9) {
                let mut c = command(k + 1, now, &[0.0; 3], &[0.0; 3]);
                for j in 0..3 {
                    c.q_rad[j] = rng.random_range(-2.5..2.5);
                    c.qd_ff_rad_s[j] = rng.random_range(-3.0..3.0);
                }
                c.mode = rng.random_range(0..2);
                s.apply_command(&c, now).unwrap();
            }
            // Hold a random target for a while now and then.
            if k % 1000 == 0 {
                now += rng.random_range(0..40) * MS;
            }
            now += MS;
            s.step(now);
            for j in 0..3 {
                let acc = (s.qd()[j] - prev_qd[j]) / 1e-3;
                assert!(
                    acc.abs() <= s.accel_max()[j] * (1.0 + 1e-9),
                    "step {k} joint {j}: accel {acc}"
                );
                assert!(s.qd()[j].abs() <= l.velocity_rad_s[j], "step {k} joint {j}");
                assert!(
                    s.q()[j] >= l.lower_rad[j] && s.q()[j] <= l.upper_rad[j],
                    "step {k} joint {j}"
                );
                assert!(s.tau()[j].abs() <= l.effort_nm[j]);
            }
            prev_qd = *s.qd();
        }
    }

    #[test]
    fn a_target_beyond_a_position_limit_stops_at_the_limit_with_zero_velocity() {
        let mut s = servo(&[1.0]);
        let (mut now, mut seq) = (0, 0);
        track(&mut s, &mut now, &mut seq, &[5.0], 3000, |s| {
            assert!(s.q()[0] <= 2.0)
        });
        assert!(2.0 - s.q()[0] < 1e-9, "q = {}", s.q()[0]);
        assert!(s.qd()[0].abs() < 1e-9);
        assert_ne!(s.status_flags() & joint_state_flags::SATURATED, 0);
    }

    #[test]
    fn before_the_first_command_the_servo_holds_its_initial_position() {
        let mut s = servo(&[0.3, -0.2]);
        for k in 1..=500 {
            s.step(k * MS);
            assert_eq!(s.status_flags(), joint_state_flags::NO_COMMAND_YET);
        }
        assert_eq!(&s.q()[..2], &[0.3, -0.2]);
        assert_eq!(s.qd()[..2], [0.0, 0.0]);
        let st = s.joint_state(123);
        assert_eq!(
            (st.stamp_ns, st.joint_count, st.last_command_seq),
            (123, 2, 0)
        );
    }

    #[test]
    fn watchdog_brakes_and_holds_position_when_commands_stop() {
        let mut s = servo(&[0.0]);
        let mut now = 0;
        // Follow a 0.5 rad/s ramp with feed-forward for 1 s.
        for k in 0..1000u64 {
            if k % 4 == 0 {
                let t = now as f64 * 1e-9;
                let c = command(k + 1, now, &[0.5 * t], &[0.5]);
                s.apply_command(&c, now).unwrap();
            }
            now += MS;
            s.step(now);
        }
        assert!((s.qd()[0] - 0.5).abs() < 0.01, "qd = {}", s.qd()[0]);
        let last_seq = s.last_command_seq();
        // Commands stop (the last came at 996 ms, the loop is at 1000 ms):
        // more than 20 ms after it, the watchdog holds.
        let mut tripped_at = None;
        let mut prev_qd = s.qd()[0];
        for k in 0..2000u64 {
            now += MS;
            s.step(now);
            let acc = (s.qd()[0] - prev_qd) / 1e-3;
            assert!(acc.abs() <= 10.0 + 1e-9, "accel {acc}");
            prev_qd = s.qd()[0];
            if tripped_at.is_none() && s.status_flags() & joint_state_flags::WATCHDOG_HOLD != 0 {
                tripped_at = Some(k);
            }
        }
        let tripped_at = tripped_at.expect("watchdog never fired");
        assert_eq!(
            tripped_at, 16,
            "fired {tripped_at} ms after the loop stopped"
        );
        assert_eq!(s.counters().watchdog_trips, 1);
        assert!(s.qd()[0].abs() < 1e-9, "qd = {}", s.qd()[0]);
        let held = s.q()[0];
        for _ in 0..100 {
            now += MS;
            s.step(now);
        }
        assert!((s.q()[0] - held).abs() < 1e-12);
        assert_eq!(s.last_command_seq(), last_seq);
        // Commands resume: the hold ends.
        s.apply_command(&command(last_seq + 1, now, &[0.2], &[]), now)
            .unwrap();
        s.step(now + MS);
        assert_eq!(s.status_flags() & joint_state_flags::WATCHDOG_HOLD, 0);
    }

    #[test]
    fn after_a_watchdog_hold_a_restarted_publisher_counting_from_one_is_accepted() {
        let mut s = servo(&[0.0]);
        s.apply_command(&command(1000, 0, &[0.1], &[]), 0).unwrap();
        assert!(matches!(
            s.apply_command(&command(1, 0, &[0.1], &[]), 0),
            Err(CommandRejection::StaleSeq { seq: 1, last: 1000 })
        ));
        s.step(30 * MS);
        assert_ne!(s.status_flags() & joint_state_flags::WATCHDOG_HOLD, 0);
        s.apply_command(&command(1, 30 * MS, &[0.1], &[]), 30 * MS)
            .unwrap();
        assert_eq!(s.last_command_seq(), 1);
    }

    #[test]
    fn bad_commands_are_ignored_and_counted() {
        let mut s = servo(&[0.0, 0.0]);
        let now = 50 * MS;
        s.apply_command(&command(10, now, &[0.1, 0.1], &[]), now)
            .unwrap();
        let wrong_count = command(11, now, &[0.5, 0.5, 0.5], &[]);
        let mut unknown_mode = command(12, now, &[0.5, 0.5], &[]);
        unknown_mode.mode = 7;
        let nan = command(13, now, &[0.5, f64::NAN], &[]);
        let inf_ff = command(14, now, &[0.5, 0.5], &[f64::INFINITY, 0.0]);
        let duplicate = command(10, now, &[0.5, 0.5], &[]);
        let older = command(9, now, &[0.5, 0.5], &[]);
        let expired = command(15, now - 21 * MS, &[0.5, 0.5], &[]);
        let results = [
            s.apply_command(&wrong_count, now),
            s.apply_command(&unknown_mode, now),
            s.apply_command(&nan, now),
            s.apply_command(&inf_ff, now),
            s.apply_command(&duplicate, now),
            s.apply_command(&older, now),
            s.apply_command(&expired, now),
        ];
        assert_eq!(
            results,
            [
                Err(CommandRejection::WrongJointCount {
                    got: 3,
                    expected: 2
                }),
                Err(CommandRejection::UnknownMode(7)),
                Err(CommandRejection::NonFinite { joint: 1 }),
                Err(CommandRejection::NonFinite { joint: 0 }),
                Err(CommandRejection::StaleSeq { seq: 10, last: 10 }),
                Err(CommandRejection::StaleSeq { seq: 9, last: 10 }),
                Err(CommandRejection::Expired { age_ns: 21 * MS }),
            ]
        );
        let c = s.counters();
        assert_eq!((c.accepted, c.rejected()), (1, 7));
        assert_eq!(
            (
                c.wrong_joint_count,
                c.unknown_mode,
                c.non_finite,
                c.stale_seq,
                c.expired
            ),
            (1, 1, 2, 2, 1)
        );
        assert_eq!(s.last_command_seq(), 10);
        // The servo still tracks the last good command.
        let mut now = now;
        let mut seq = 20;
        track(&mut s, &mut now, &mut seq, &[0.1, 0.1], 1000, |_| {});
        assert!((s.q()[0] - 0.1).abs() < 1e-6 && (s.q()[1] - 0.1).abs() < 1e-6);
    }

    #[test]
    fn hold_mode_tracks_the_position_with_zero_feed_forward() {
        let mut s = servo(&[0.0]);
        let mut now = 0;
        for k in 0..1000u64 {
            if k % 4 == 0 {
                // Feed-forward is ignored in hold mode, even if not finite.
                let mut c = command(k + 1, now, &[0.05], &[f64::NAN]);
                c.mode = JointCommandMode::Hold as u32;
                s.apply_command(&c, now).unwrap();
            }
            now += MS;
            s.step(now);
        }
        assert!((s.q()[0] - 0.05).abs() < 1e-9);
        assert!(s.qd()[0].abs() < 1e-9);
        assert_eq!(s.status_flags(), 0);
    }

    #[test]
    fn feed_forward_removes_the_ramp_tracking_lag() {
        let run = |with_ff: bool| {
            let mut s = servo(&[0.0]);
            let mut now = 0;
            let mut err = 0.0;
            for k in 0..1000u64 {
                if k % 4 == 0 {
                    let t = now as f64 * 1e-9;
                    let ff = if with_ff { 0.2 } else { 0.0 };
                    s.apply_command(&command(k + 1, now, &[0.2 * t], &[ff]), now)
                        .unwrap();
                    err = 0.2 * t - s.q()[0];
                }
                now += MS;
                s.step(now);
            }
            err
        };
        // Without feed-forward the lag is 2 zeta / wn * v = 40 ms * 0.2 rad/s.
        assert!((run(false) - 0.008).abs() < 0.001, "{}", run(false));
        assert!(run(true).abs() < 0.001, "{}", run(true));
    }

    #[test]
    fn bad_parameters_and_initial_positions_are_refused() {
        let l = limits();
        let p = ServoParams::default();
        assert!(matches!(
            Servo::new(p, l, 0, &[]),
            Err(ConfigError::JointCount(0))
        ));
        assert!(matches!(
            Servo::new(p, l, 1, &[2.5]),
            Err(ConfigError::InitialOutsideLimits { joint: 0, .. })
        ));
        let mut bad = p;
        bad.damping_ratio = 0.0;
        assert!(Servo::new(bad, l, 1, &[0.0]).is_err());
        let mut bad = p;
        bad.accel_limit_rad_s2[0] = f64::NAN;
        assert!(Servo::new(bad, l, 1, &[0.0]).is_err());
        let mut bad_l = l;
        bad_l.lower_rad[0] = 3.0;
        assert!(matches!(
            Servo::new(p, bad_l, 1, &[0.0]),
            Err(ConfigError::BadPositionLimits { .. })
        ));
    }
}
