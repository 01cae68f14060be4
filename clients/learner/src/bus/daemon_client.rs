//! A bus client of the daemon: status reader and command requester (the
//! CLI's and the grasp learner's), and readers of the ground truth and the
//! joint state.

use std::time::{Duration, Instant};

use iceoryx2::port::client::Client as RrClient;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schemas::services;
use shm_schemas::{
    CommandKind, CommandRequest, CommandResponse, DaemonStatus, ErrorCode, MotionState,
};

use apprentice_daemon::rt::monotonic_ns;

type Svc = ipc::Service;

/// What went wrong talking to the daemon.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The bus could not be opened.
    #[error("{0}")]
    Bus(String),
    /// No daemon answers on this bus prefix.
    #[error(
        "no daemon is running on bus prefix '{prefix}' (no {what} within {waited_ms} ms); start one with `apprentice up`"
    )]
    NotRunning {
        /// The prefix.
        prefix: String,
        /// What was awaited.
        what: &'static str,
        /// How long.
        waited_ms: u64,
    },
    /// The daemon refused the command.
    #[error("daemon refused the command: {}{}", .code.name(), detail(.index, .value, *.code))]
    Refused {
        /// Typed reason.
        code: ErrorCode,
        /// Joint / axis index, -1 if none.
        index: i32,
        /// Offending value.
        value: f64,
    },
    /// The motion stopped before arriving.
    #[error("motion {motion_id} failed: {}", .code.name())]
    MotionFailed {
        /// Motion id.
        motion_id: u64,
        /// Why.
        code: ErrorCode,
        /// The last status.
        status: Box<DaemonStatus>,
    },
    /// The motion did not finish in time.
    #[error("motion {motion_id} did not finish within {timeout_s} s")]
    Timeout {
        /// Motion id.
        motion_id: u64,
        /// The timeout.
        timeout_s: f64,
    },
}

fn detail(index: &i32, value: &f64, code: ErrorCode) -> String {
    match code {
        ErrorCode::OutsideWorkspace => {
            format!(
                " (axis {} = {} m is outside the workspace box)",
                ["x", "y", "z"].get(*index as usize).unwrap_or(&"?"),
                value
            )
        }
        ErrorCode::OutsideJointLimits => format!(" (joint {} = {} rad)", index + 1, value),
        ErrorCode::NonFinite => format!(" (value {index} is {value})"),
        ErrorCode::Unreachable => format!(" (best position error {:.4} m)", value),
        ErrorCode::InvalidQuaternion => format!(" (norm {value})"),
        ErrorCode::WrongJointCount => format!(" (the robot has {value} joints)"),
        ErrorCode::UnknownCommand => format!(" (kind {value})"),
        ErrorCode::UnknownPath => format!(" (the newest path the daemon has is {value})"),
        ErrorCode::BadPath if *index == 0 => format!(" ({value} poses)"),
        ErrorCode::BadPath => format!(" (interval {value} s)"),
        ErrorCode::PathTooFast => format!(" (pose {index}: {value} m/s or rad/s)"),
        ErrorCode::ReplayedRequest => format!(" (seq not above {value}, the last accepted)"),
        ErrorCode::StaleRequest => format!(" (stamped {value} s before the daemon's clock)"),
        ErrorCode::LinkDown if *value < 0.0 => {
            " (apprentice link: no heartbeat from the robot's link yet)".to_string()
        }
        ErrorCode::LinkDown => format!(
            " (apprentice link: the robot's link last heard {value:.2} s ago, or no answer in time)"
        ),
        _ => String::new(),
    }
}

/// Status samples older than this (by their stamp, or since they were
/// received) are not a running daemon's current status, ns.
pub const STATUS_FRESH_NS: u64 = 1_000_000_000;

/// Where the status a reader holds comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StatusSource {
    /// A running daemon: the newest status is stamped within
    /// [`STATUS_FRESH_NS`] of now.
    Live,
    /// A replay (`apprentice replay`): statuses keep arriving (two or more
    /// since the reader attached, the newest received within
    /// [`STATUS_FRESH_NS`]) but carry their recorded stamps.
    Replayed,
    /// Neither: no status, or only an old one (the history sample a
    /// stopped daemon left, a replay that ended).
    #[default]
    Stale,
}

/// What the newest status (`stamp_ns`, received at `received_ns`, the
/// `count`-th distinct one since attaching) says at `now_ns`. One sample
/// alone is never a replay: a late reader gets the last status of a
/// stopped daemon as the service's history.
pub fn status_source(stamp_ns: u64, received_ns: u64, count: u64, now_ns: u64) -> StatusSource {
    // A daemon on this host stamps with this clock: never ahead of it (a
    // recording from another boot can be).
    if stamp_ns <= now_ns && now_ns - stamp_ns < STATUS_FRESH_NS {
        StatusSource::Live
    } else if count >= 2 && now_ns.saturating_sub(received_ns) < STATUS_FRESH_NS {
        StatusSource::Replayed
    } else {
        StatusSource::Stale
    }
}

/// Calls `attempt` every 5 ms until it gives a value; after `timeout`,
/// [`ClientError::NotRunning`] for the status on `prefix`.
///
/// # Errors
/// `attempt`'s error, or `NotRunning` at the timeout.
pub fn wait_for_status<T>(
    prefix: &str,
    timeout: Duration,
    mut attempt: impl FnMut() -> Result<Option<T>, ClientError>,
) -> Result<T, ClientError> {
    let start = Instant::now();
    loop {
        if let Some(v) = attempt()? {
            return Ok(v);
        }
        if start.elapsed() >= timeout {
            return Err(ClientError::NotRunning {
                prefix: prefix.to_owned(),
                what: "status",
                waited_ms: timeout.as_millis() as u64,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A connection to the daemon's status and command services.
pub struct DaemonClient {
    _node: Node<Svc>,
    prefix: String,
    status: Subscriber<Svc, DaemonStatus, ()>,
    client: RrClient<Svc, CommandRequest, (), CommandResponse, ()>,
    seq: u64,
    latest: Option<DaemonStatus>,
    /// When `latest` was received, and how many distinct statuses were.
    received_ns: u64,
    received: u64,
}

fn bus_err(e: impl std::fmt::Display) -> ClientError {
    ClientError::Bus(e.to_string())
}

pub use crate::bus::handoff::effective_prefix;

impl DaemonClient {
    /// Attaches to the bus (does not yet check that a daemon is there).
    pub fn connect(prefix: Option<&str>) -> Result<Self, ClientError> {
        let prefix = effective_prefix(prefix);
        let config = services::bus_config(Some(&prefix)).map_err(bus_err)?;
        let name = format!("apprentice-cli-{}", std::process::id());
        let node = services::node::<Svc>(&name, &config).map_err(bus_err)?;
        let status = services::status(&node)
            .map_err(bus_err)?
            .subscriber_builder()
            .create()
            .map_err(|e| ClientError::Bus(format!("status subscriber: {e:?}")))?;
        let client = services::command(&node)
            .map_err(bus_err)?
            .client_builder()
            .create()
            .map_err(|e| ClientError::Bus(format!("command client: {e:?}")))?;
        Ok(Self {
            _node: node,
            prefix,
            status,
            client,
            seq: 0,
            latest: None,
            received_ns: 0,
            received: 0,
        })
    }

    /// The bus prefix in use.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn poll_status(&mut self) -> Result<Option<DaemonStatus>, ClientError> {
        let mut fresh = None;
        loop {
            match self.status.receive() {
                Ok(Some(s)) => fresh = Some(*s),
                Ok(None) => break,
                Err(e) => return Err(ClientError::Bus(format!("status receive: {e:?}"))),
            }
        }
        if let Some(s) = fresh {
            if self
                .latest
                .is_none_or(|l| l.seq != s.seq || l.stamp_ns != s.stamp_ns)
            {
                self.received += 1;
            }
            self.received_ns = monotonic_ns();
            self.latest = Some(s);
        }
        Ok(fresh)
    }

    /// Waits for a status sample newer than `after_stamp_ns`.
    pub fn status_after(
        &mut self,
        after_stamp_ns: u64,
        timeout: Duration,
    ) -> Result<DaemonStatus, ClientError> {
        let prefix = self.prefix.clone();
        wait_for_status(&prefix, timeout, || {
            self.poll_status()?;
            Ok(self.latest.filter(|s| s.stamp_ns > after_stamp_ns))
        })
    }

    /// A current status: newer than one second ago.
    pub fn status(&mut self, timeout: Duration) -> Result<DaemonStatus, ClientError> {
        let recent = monotonic_ns().saturating_sub(STATUS_FRESH_NS);
        self.status_after(recent, timeout)
    }

    /// A running daemon's current status, or the status a replay
    /// republishes ([`status_source`]), whichever comes within `timeout`.
    ///
    /// # Errors
    /// [`ClientError::NotRunning`] when neither does.
    pub fn status_live_or_replayed(
        &mut self,
        timeout: Duration,
    ) -> Result<(DaemonStatus, StatusSource), ClientError> {
        let prefix = self.prefix.clone();
        wait_for_status(&prefix, timeout, || {
            self.poll_status()?;
            Ok(self.latest.and_then(|s| {
                let source =
                    status_source(s.stamp_ns, self.received_ns, self.received, monotonic_ns());
                (source != StatusSource::Stale).then_some((s, source))
            }))
        })
    }

    /// Sends a request and waits for the daemon's answer.
    pub fn request(
        &mut self,
        mut req: CommandRequest,
        timeout: Duration,
    ) -> Result<CommandResponse, ClientError> {
        self.seq += 1;
        req.seq = self.seq;
        req.stamp_ns = monotonic_ns();
        let not_running = |prefix: &str| ClientError::NotRunning {
            prefix: prefix.to_owned(),
            what: "answer to the command",
            waited_ms: timeout.as_millis() as u64,
        };
        let pending = self
            .client
            .send_copy(req)
            .map_err(|e| ClientError::Bus(format!("sending the command: {e:?}")))?;
        let start = Instant::now();
        loop {
            match pending.receive() {
                Ok(Some(r)) => {
                    let r = *r;
                    let code = ErrorCode::from_u32(r.error).unwrap_or(ErrorCode::Internal);
                    if code != ErrorCode::Ok {
                        return Err(ClientError::Refused {
                            code,
                            index: r.detail_index,
                            value: r.detail_value,
                        });
                    }
                    return Ok(r);
                }
                Ok(None) => {}
                Err(e) => return Err(ClientError::Bus(format!("receiving the answer: {e:?}"))),
            }
            if start.elapsed() >= timeout
                || (start.elapsed() > Duration::from_millis(200)
                    && pending.number_of_server_connections() == 0)
            {
                return Err(not_running(&self.prefix));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// A simple command (hold, resume, estop, reset).
    pub fn simple(&mut self, kind: CommandKind) -> Result<CommandResponse, ClientError> {
        let req = CommandRequest {
            kind: kind as u32,
            ..CommandRequest::default()
        };
        self.request(req, Duration::from_secs(2))
    }

    /// After the daemon stopped the arm by itself (a fault hold, a refused
    /// IK output): waits until it has recovered into `Hold` and sends the
    /// explicit `resume` that only a supervising client may give. For
    /// tools that run unattended in simulation (demos, experiments), which
    /// count and report each such resume. Returns whether it resumed
    /// (false: the daemon was not holding).
    ///
    /// # Errors
    /// `Refused` with `EStopLatched` in an e-stop and `OnHold` in a hold
    /// the last motion did not end in with a fault (an operator's: neither
    /// is resumed from here), `NotReady` if it has not recovered within
    /// `timeout`.
    pub fn resume_after_fault(&mut self, timeout: Duration) -> Result<bool, ClientError> {
        use shm_schemas::DaemonMode as M;
        let start = Instant::now();
        let mut after = monotonic_ns();
        loop {
            let s = self.status_after(after, Duration::from_secs(2))?;
            after = s.stamp_ns;
            let refused = |code| ClientError::Refused {
                code,
                index: -1,
                value: 0.0,
            };
            match M::from_u32(s.mode) {
                // Only a hold the daemon entered after a fault: an
                // operator's hold (the motion then ended `Cancelled`) is
                // the operator's to leave, never a tool's.
                Some(M::Hold) if !stopped_by_a_fault(s.motion_error) => {
                    return Err(refused(ErrorCode::OnHold));
                }
                Some(M::Hold) => return self.simple(CommandKind::Resume).map(|_| true),
                Some(M::Idle | M::Tracking) => return Ok(false),
                Some(M::EStop) => return Err(refused(ErrorCode::EStopLatched)),
                Some(M::FaultHold | M::Starting) | None => {}
            }
            if start.elapsed() >= timeout {
                return Err(refused(ErrorCode::NotReady));
            }
        }
    }

    /// Waits until motion `motion_id` arrives or fails.
    pub fn wait_motion(
        &mut self,
        motion_id: u64,
        timeout: Duration,
    ) -> Result<DaemonStatus, ClientError> {
        let start = Instant::now();
        let mut last_stamp = 0;
        loop {
            let s = self.status_after(last_stamp, Duration::from_secs(2))?;
            last_stamp = s.stamp_ns;
            if s.motion_id == motion_id {
                match MotionState::from_u32(s.motion_state) {
                    Some(MotionState::Arrived) => return Ok(s),
                    Some(MotionState::Failed) => {
                        return Err(ClientError::MotionFailed {
                            motion_id,
                            code: ErrorCode::from_u32(s.motion_error)
                                .unwrap_or(ErrorCode::Internal),
                            status: Box::new(s),
                        });
                    }
                    _ => {}
                }
            } else if s.motion_id > motion_id {
                return Err(ClientError::MotionFailed {
                    motion_id,
                    code: ErrorCode::Cancelled,
                    status: Box::new(s),
                });
            }
            if start.elapsed() >= timeout {
                return Err(ClientError::Timeout {
                    motion_id,
                    timeout_s: timeout.as_secs_f64(),
                });
            }
        }
    }
}

/// Whether a motion that ended with `motion_error` was stopped by the
/// daemon itself after a fault (not by an operator's hold or e-stop).
fn stopped_by_a_fault(motion_error: u32) -> bool {
    use ErrorCode as E;
    matches!(
        ErrorCode::from_u32(motion_error),
        Some(E::JointStateStale | E::FollowingError | E::CommandRejected | E::PerceptionStale)
    )
}

/// Reads the simulator's ground truth (evaluation only: demos and tests).
pub struct TruthReader {
    _node: Node<Svc>,
    sub: Subscriber<Svc, shm_schemas::WorldTruth, ()>,
    /// The newest sample.
    pub latest: Option<shm_schemas::WorldTruth>,
}

impl TruthReader {
    /// Attaches to `apprentice/world/truth` on `prefix`.
    pub fn connect(prefix: &str) -> Result<Self, ClientError> {
        let config = services::bus_config(Some(prefix)).map_err(bus_err)?;
        let name = format!("apprentice-cli-truth-{}", std::process::id());
        let node = services::node::<Svc>(&name, &config).map_err(bus_err)?;
        let sub = services::world_truth(&node)
            .map_err(bus_err)?
            .subscriber_builder()
            .create()
            .map_err(|e| ClientError::Bus(format!("truth subscriber: {e:?}")))?;
        Ok(Self {
            _node: node,
            sub,
            latest: None,
        })
    }

    /// Takes every pending sample; returns the newest.
    pub fn poll(&mut self) -> Option<shm_schemas::WorldTruth> {
        while let Ok(Some(s)) = self.sub.receive() {
            self.latest = Some(*s);
        }
        self.latest
    }
}

/// Reads every joint-state sample (recording a demonstration).
pub struct JointStateReader {
    _node: Node<Svc>,
    sub: Subscriber<Svc, shm_schemas::JointState, ()>,
}

impl JointStateReader {
    /// Attaches to `apprentice/joint_state` on `prefix`.
    pub fn connect(prefix: &str) -> Result<Self, ClientError> {
        let config = services::bus_config(Some(prefix)).map_err(bus_err)?;
        let name = format!("apprentice-cli-record-{}", std::process::id());
        let node = services::node::<Svc>(&name, &config).map_err(bus_err)?;
        let sub = services::joint_state(&node)
            .map_err(bus_err)?
            .subscriber_builder()
            .create()
            .map_err(|e| ClientError::Bus(format!("joint state subscriber: {e:?}")))?;
        Ok(Self { _node: node, sub })
    }

    /// Hands every pending sample to `f`, oldest first.
    pub fn drain(&mut self, mut f: impl FnMut(&shm_schemas::JointState)) {
        while let Ok(Some(s)) = self.sub.receive() {
            f(&s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn a_status_is_live_replayed_or_stale_by_its_stamp_and_its_arrivals() {
        let now = 100 * S;
        // Stamped just now: a running daemon, even as the first sample.
        assert_eq!(status_source(now - S / 10, now, 1, now), StatusSource::Live);
        // Stamped long ago but arriving: a replay, once two have come.
        assert_eq!(
            status_source(5 * S, now - S / 10, 2, now),
            StatusSource::Replayed
        );
        // One old sample only: a stopped daemon's history, not a replay.
        assert_eq!(
            status_source(5 * S, now - S / 10, 1, now),
            StatusSource::Stale
        );
        // A replay that stopped a while ago.
        assert_eq!(
            status_source(5 * S, now - 2 * S, 30, now),
            StatusSource::Stale
        );
        // A stamp from another boot, ahead of this clock: not live.
        assert_eq!(
            status_source(now + 50 * S, now, 3, now),
            StatusSource::Replayed
        );
        assert_eq!(
            status_source(now + 50 * S, now, 1, now),
            StatusSource::Stale
        );
    }
}
