//! The live model hand-off: publish a [`TaskModel`] on
//! `apprentice/task_model` and wait for the daemon's verdict in its status
//! (docs/SCHEMAS.md, "Model hand-off"). Used by the learner process
//! (`apprentice-learner learn --publish`) and by `apprentice model push`.
//!
//! The only module of this crate that touches the bus.

use std::time::{Duration, Instant};

use apprentice_daemon::rt::monotonic_ns;
use apprentice_daemon::tgp::pipeline::{ModelError, WireRejection};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shm_schemas::{DaemonStatus, ModelRejection, TaskModel, services};

type Svc = ipc::Service;

/// The bus could not be used, or no daemon answers.
#[derive(Debug, thiserror::Error)]
pub enum HandoffError {
    /// Opening the node, a service or a port failed.
    #[error("{0}")]
    Bus(String),
    /// No daemon status arrived in time.
    #[error(
        "no daemon is running on bus prefix '{prefix}' (no status within {waited_ms} ms); start one with `apprentice up`"
    )]
    NotRunning {
        /// The prefix.
        prefix: String,
        /// How long it waited.
        waited_ms: u64,
    },
}

/// What the daemon did with a published model.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// In use; `waited_for_task`: it was pending until a running task ended.
    Adopted {
        /// It was pending first.
        waited_for_task: bool,
    },
    /// Refused; the old model stays in use. `message` is the daemon's
    /// reason, rebuilt from the status.
    Rejected {
        /// The wire record.
        rejection: WireRejection,
        /// Human-readable reason.
        message: String,
    },
    /// No verdict within the timeout; `pending`: the daemon accepted it but
    /// a running task has not ended.
    NoVerdict {
        /// Valid and pending.
        pending: bool,
    },
}

/// A status reader plus the (single) model publisher of a bus prefix.
pub struct Handoff {
    _node: Node<Svc>,
    prefix: String,
    status: Subscriber<Svc, DaemonStatus, ()>,
    publisher: Publisher<Svc, TaskModel, ()>,
    latest: Option<DaemonStatus>,
    sent: u64,
}

/// The prefix used for `explicit`: it, else `APPRENTICE_BUS_PREFIX`, else
/// `apprentice_`.
pub fn effective_prefix(explicit: Option<&str>) -> String {
    explicit
        .map(str::to_owned)
        .or_else(|| std::env::var(services::PREFIX_ENV).ok())
        .unwrap_or_else(|| "apprentice_".to_owned())
}

impl Handoff {
    /// Attaches to `prefix`; `who` names the node (e.g. "learner").
    /// Refused while another model publisher (a learner, another `model
    /// push`) is active on the prefix.
    pub fn connect(prefix: Option<&str>, who: &str) -> Result<Self, HandoffError> {
        let bus = |e: &dyn std::fmt::Display| HandoffError::Bus(e.to_string());
        let prefix = effective_prefix(prefix);
        let config = services::bus_config(Some(&prefix)).map_err(|e| bus(&e))?;
        let name = format!("apprentice-{who}-model-{}", std::process::id());
        let node = services::node::<Svc>(&name, &config).map_err(|e| bus(&e))?;
        let status = services::status(&node)
            .map_err(|e| bus(&e))?
            .subscriber_builder()
            .create()
            .map_err(|e| HandoffError::Bus(format!("status subscriber: {e:?}")))?;
        let publisher = services::task_model(&node)
            .map_err(|e| bus(&e))?
            .publisher_builder()
            .create()
            .map_err(|e| {
                HandoffError::Bus(format!(
                    "cannot publish on {}: {e:?} (one model publisher at a time: is a learner or another `apprentice model push` running on bus prefix '{prefix}'?)",
                    services::TASK_MODEL
                ))
            })?;
        Ok(Self {
            _node: node,
            prefix,
            status,
            publisher,
            latest: None,
            sent: 0,
        })
    }

    /// The bus prefix in use.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Waits for a status sample newer than `after_stamp_ns`.
    pub fn status_after(
        &mut self,
        after_stamp_ns: u64,
        timeout: Duration,
    ) -> Result<DaemonStatus, HandoffError> {
        let start = Instant::now();
        loop {
            loop {
                match self.status.receive() {
                    Ok(Some(s)) => self.latest = Some(*s),
                    Ok(None) => break,
                    Err(e) => return Err(HandoffError::Bus(format!("status receive: {e:?}"))),
                }
            }
            if let Some(s) = self.latest
                && s.stamp_ns > after_stamp_ns
            {
                return Ok(s);
            }
            if start.elapsed() >= timeout {
                return Err(HandoffError::NotRunning {
                    prefix: self.prefix.clone(),
                    waited_ms: timeout.as_millis() as u64,
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// A current status (newer than one second ago).
    pub fn status(&mut self) -> Result<DaemonStatus, HandoffError> {
        let recent = monotonic_ns().saturating_sub(1_000_000_000);
        self.status_after(recent, Duration::from_secs(2))
    }

    /// An id the daemon will take as newer: one above the ids it holds.
    pub fn next_model_id(&mut self) -> Result<u64, HandoffError> {
        let s = self.status()?;
        // Saturating: at u64::MAX the daemon refuses the id as not newer.
        Ok(s.model_id
            .max(s.model_pending_id)
            .max(s.model_rejected_id)
            .saturating_add(1))
    }

    /// Stamps and publishes `model`, then waits up to `timeout` for the
    /// daemon to adopt or refuse it. `on_pending` runs once when the daemon
    /// reports it valid but waiting for a running task to end.
    pub fn publish_and_wait(
        &mut self,
        model: &mut TaskModel,
        timeout: Duration,
        mut on_pending: impl FnMut(),
    ) -> Result<Verdict, HandoffError> {
        let before = self.status()?;
        let id = model.model_id;
        model.stamp_ns = monotonic_ns();
        self.sent += 1;
        model.seq = self.sent;
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| HandoffError::Bus(format!("loaning a model sample: {e:?}")))?;
        sample
            .write_payload(*model)
            .send()
            .map_err(|e| HandoffError::Bus(format!("sending the model: {e:?}")))?;
        let start = Instant::now();
        let mut last = before.stamp_ns;
        let mut pending = false;
        loop {
            // Delivers the model (history) to a subscriber that connected late.
            let _ = self.publisher.update_connections();
            let s = self.status_after(last, Duration::from_secs(2))?;
            last = s.stamp_ns;
            if s.models_adopted > before.models_adopted && s.model_id == id {
                return Ok(Verdict::Adopted {
                    waited_for_task: pending,
                });
            }
            if s.models_rejected > before.models_rejected && s.model_rejected_id == id {
                let rejection = WireRejection {
                    code: ModelRejection::from_u32(s.model_rejection)
                        .unwrap_or(ModelRejection::SolverSetup),
                    index: s.model_rejection_index,
                    axis: s.model_rejection_axis,
                    value: s.model_rejection_value,
                    limit: s.model_rejection_limit,
                };
                let message = ModelError::from_wire(&rejection).map_or_else(
                    || format!("{} (no details)", rejection.code.name()),
                    |e| e.to_string(),
                );
                return Ok(Verdict::Rejected { rejection, message });
            }
            if s.model_pending_id == id && !pending {
                pending = true;
                on_pending();
            }
            if start.elapsed() >= timeout {
                return Ok(Verdict::NoVerdict { pending });
            }
        }
    }
}
