//! The receive side: iceoryx2 subscribers on every selected service (with
//! [`crate::replay`]'s publishers, the only iceoryx2 code of the recorder).
//!
//! [`receive_loop`] runs on its own thread (iceoryx2 ports are not `Send`):
//! it opens each service once it exists on the bus (checking again every
//! [`BusOptions::retry_period`], so publishers may start after the
//! recorder), always through `shm_schemas::services` (the single place of
//! the QoS) and only as a subscriber. Every poll period it drains each
//! subscriber, copies each sample out (releasing the bus sample at once),
//! checks its `seq` for gaps and hands it to the writer through a bounded
//! queue; when the queue is full the sample is dropped and counted. It
//! never blocks a publisher: the services use safe overflow, so a slow
//! reader loses its oldest samples (seen here as sequence gaps) instead.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam::channel::{Sender, TrySendError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::Service as _;
use shm_schemas::services::{self, OpenError};
use shm_schemas::{
    CameraFrameHeader, DaemonStatus, DemoRequest, GraspDemonstration, GraspOutcome, GraspTrial,
    IkCycleTrace, JointCommand, JointState, MpcPlan, ObstacleTracks, PosePath, TaskCycleTrace,
    TaskModel, TaskSetpoint, WorldTruth,
};

use crate::catalog::Service;
use crate::record::{Received, Sample};
use crate::stats::{Counters, SeqEvent, SeqTracker};

/// Node name of the recorder on the bus.
pub const NODE_NAME: &str = "apprentice-recorder";

/// How the receive loop runs.
#[derive(Debug, Clone)]
pub struct BusOptions {
    /// The bus (prefix) to record.
    pub config: iceoryx2::config::Config,
    /// Services to record.
    pub services: Vec<Service>,
    /// How often to look for services not open yet.
    pub retry_period: Duration,
    /// Create the selected services at once (with the QoS of
    /// `shm_schemas::services`) instead of waiting for them to appear: a
    /// recorder started before the daemon then gets every sample from the
    /// first, which re-execution needs.
    pub create: bool,
    /// How long to sleep between two drains of all subscribers. The
    /// joint-rate services buffer 4 samples per reader (16 ms at 250 Hz),
    /// the camera 2 frames (66 ms at 30 Hz): 1 ms keeps well inside both.
    pub poll_period: Duration,
}

/// The receive loop could not start.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The node could not be created.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The receive thread could not start, or ended before it reported.
    #[error("the receive thread: {0}")]
    Thread(String),
}

type Sub<P, H = ()> = Subscriber<ipc::Service, P, H>;

enum Port {
    JointState(Sub<JointState>),
    JointCommand(Sub<JointCommand>),
    TaskSetpoint(Sub<TaskSetpoint>),
    ObstacleTracks(Sub<ObstacleTracks>),
    Status(Sub<DaemonStatus>),
    Camera(Sub<[u8], CameraFrameHeader>),
    WorldTruth(Sub<WorldTruth>),
    TaskModel(Sub<TaskModel>),
    PosePath(Sub<PosePath>),
    GraspTrial(Sub<GraspTrial>),
    GraspOutcome(Sub<GraspOutcome>),
    DemoRequest(Sub<DemoRequest>),
    GraspDemonstration(Sub<GraspDemonstration>),
    TraceIk(Sub<IkCycleTrace>),
    TraceTask(Sub<TaskCycleTrace>),
    MpcPlan(Sub<MpcPlan>),
}

fn port_err(
    service: Service,
) -> impl FnOnce(iceoryx2::port::subscriber::SubscriberCreateError) -> OpenError {
    move |e| OpenError {
        service: service.service_name(),
        reason: format!("subscriber: {e:?}"),
    }
}

/// Whether a pub/sub service of this name exists on the bus.
pub fn exists(service: Service, config: &iceoryx2::config::Config) -> bool {
    let Ok(name) = ServiceName::new(service.service_name()) else {
        return false;
    };
    ipc::Service::does_exist(&name, config, MessagingPattern::PublishSubscribe).unwrap_or(false)
}

/// Opens `service` through `shm_schemas::services` and subscribes.
fn open(service: Service, node: &Node<ipc::Service>) -> Result<Port, OpenError> {
    let e = port_err(service);
    Ok(match service {
        Service::JointState => Port::JointState(
            services::joint_state(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::JointCommand => Port::JointCommand(
            services::joint_command(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::TaskSetpoint => Port::TaskSetpoint(
            services::task_setpoint(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::ObstacleTracks => Port::ObstacleTracks(
            services::obstacle_tracks(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::Status => Port::Status(
            services::status(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::CameraTop => Port::Camera(
            services::camera_top(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::WorldTruth => Port::WorldTruth(
            services::world_truth(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::TaskModel => Port::TaskModel(
            services::task_model(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::PosePath => Port::PosePath(
            services::pose_path(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::GraspTrial => Port::GraspTrial(
            services::grasp_trial(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::GraspOutcome => Port::GraspOutcome(
            services::grasp_outcome(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::DemoRequest => Port::DemoRequest(
            services::demo_request(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::GraspDemonstration => Port::GraspDemonstration(
            services::grasp_demonstration(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::TraceIk => Port::TraceIk(
            services::trace_ik(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::TraceTask => Port::TraceTask(
            services::trace_task(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
        Service::MpcPlan => Port::MpcPlan(
            services::mpc_plan(node)?
                .subscriber_builder()
                .create()
                .map_err(e)?,
        ),
    })
}

/// Drains one typed subscriber.
fn drain_typed<P: core::fmt::Debug + ZeroCopySend + Copy>(
    sub: &Sub<P>,
    wrap: impl Fn(&P) -> Sample,
    mut take: impl FnMut(Sample),
) -> Result<(), iceoryx2::port::ReceiveError> {
    while let Some(s) = sub.receive()? {
        let sample = wrap(s.payload());
        drop(s);
        take(sample);
    }
    Ok(())
}

impl Port {
    fn drain(&self, take: impl FnMut(Sample)) -> Result<(), iceoryx2::port::ReceiveError> {
        match self {
            Self::JointState(s) => drain_typed(s, |p| Sample::JointState(*p), take),
            Self::JointCommand(s) => drain_typed(s, |p| Sample::JointCommand(*p), take),
            Self::TaskSetpoint(s) => drain_typed(s, |p| Sample::TaskSetpoint(*p), take),
            Self::ObstacleTracks(s) => {
                drain_typed(s, |p| Sample::ObstacleTracks(Box::new(*p)), take)
            }
            Self::Status(s) => drain_typed(s, |p| Sample::Status(Box::new(*p)), take),
            Self::WorldTruth(s) => drain_typed(s, |p| Sample::WorldTruth(Box::new(*p)), take),
            Self::TaskModel(s) => drain_typed(s, |p| Sample::TaskModel(Box::new(*p)), take),
            Self::PosePath(s) => drain_typed(s, |p| Sample::PosePath(Box::new(*p)), take),
            Self::GraspTrial(s) => drain_typed(s, |p| Sample::GraspTrial(*p), take),
            Self::GraspOutcome(s) => drain_typed(s, |p| Sample::GraspOutcome(*p), take),
            Self::DemoRequest(s) => drain_typed(s, |p| Sample::DemoRequest(*p), take),
            Self::GraspDemonstration(s) => {
                drain_typed(s, |p| Sample::GraspDemonstration(Box::new(*p)), take)
            }
            Self::TraceIk(s) => drain_typed(s, |p| Sample::TraceIk(*p), take),
            Self::TraceTask(s) => drain_typed(s, |p| Sample::TraceTask(*p), take),
            Self::MpcPlan(s) => drain_typed(s, |p| Sample::MpcPlan(Box::new(*p)), take),
            Self::Camera(sub) => {
                let mut take = take;
                while let Some(s) = sub.receive()? {
                    let sample = Sample::Camera {
                        header: *s.user_header(),
                        pixels: s.payload().to_vec(),
                    };
                    drop(s);
                    take(sample);
                }
                Ok(())
            }
        }
    }
}

/// A subscription to one service, for tools that read the bus (`apprentice
/// bus echo|hz|list`): opened through `shm_schemas::services` as the
/// recorder's own ports are, only once the service exists (opening never
/// creates a service that is not there).
pub struct Subscription(Port);

impl Subscription {
    /// Subscribes to `service` if it exists on the bus of `node`; `None`
    /// when it does not.
    ///
    /// # Errors
    /// [`OpenError`] naming the service when it exists but cannot be
    /// opened (another type or QoS, no free subscriber slot).
    pub fn open(
        service: Service,
        node: &Node<ipc::Service>,
        config: &iceoryx2::config::Config,
    ) -> Result<Option<Self>, OpenError> {
        if !exists(service, config) {
            return Ok(None);
        }
        open(service, node).map(|p| Some(Self(p)))
    }

    /// Copies out every sample waiting, oldest first.
    ///
    /// # Errors
    /// The receive error of iceoryx2.
    pub fn drain(&self, take: impl FnMut(Sample)) -> Result<(), iceoryx2::port::ReceiveError> {
        self.0.drain(take)
    }
}

/// Publishers and subscribers of an existing `service` now, and the number
/// of nodes attached to it.
///
/// # Errors
/// [`OpenError`] when the service cannot be opened.
pub fn census(service: Service, node: &Node<ipc::Service>) -> Result<(usize, usize), OpenError> {
    use iceoryx2::service::port_factory::PortFactory as _;
    macro_rules! count {
        ($factory:expr) => {{
            let f = $factory?;
            let d = f.dynamic_config();
            (d.number_of_publishers(), d.number_of_subscribers())
        }};
    }
    Ok(match service {
        Service::JointState => count!(services::joint_state(node)),
        Service::JointCommand => count!(services::joint_command(node)),
        Service::TaskSetpoint => count!(services::task_setpoint(node)),
        Service::ObstacleTracks => count!(services::obstacle_tracks(node)),
        Service::Status => count!(services::status(node)),
        Service::CameraTop => count!(services::camera_top(node)),
        Service::WorldTruth => count!(services::world_truth(node)),
        Service::TaskModel => count!(services::task_model(node)),
        Service::PosePath => count!(services::pose_path(node)),
        Service::GraspTrial => count!(services::grasp_trial(node)),
        Service::GraspOutcome => count!(services::grasp_outcome(node)),
        Service::DemoRequest => count!(services::demo_request(node)),
        Service::GraspDemonstration => count!(services::grasp_demonstration(node)),
        Service::TraceIk => count!(services::trace_ik(node)),
        Service::TraceTask => count!(services::trace_task(node)),
        Service::MpcPlan => count!(services::mpc_plan(node)),
    })
}

struct Slot {
    service: Service,
    port: Option<Port>,
    seq: SeqTracker,
    last_error: Option<String>,
    receive_warned: Option<Instant>,
}

/// Runs until `stop()` returns true: opens the selected services as they
/// appear, drains them and sends every sample to `tx` (dropping and
/// counting when `tx` is full). Reports its set-up on `ready` first: an
/// error if the node could not be created, else `Ok` with the services
/// opened by the first pass (every selected service on the bus at start),
/// so a caller that waits for it knows the recorder catches what follows.
pub fn receive_loop(
    options: BusOptions,
    tx: Sender<Received>,
    counters: Arc<Counters>,
    stop: impl Fn() -> bool,
    ready: std::sync::mpsc::SyncSender<Result<Vec<Service>, BusError>>,
) {
    let mut ready = Some(ready);
    let node = match services::node::<ipc::Service>(NODE_NAME, &options.config) {
        Ok(n) => n,
        Err(e) => {
            if let Some(r) = ready.take() {
                let _ = r.send(Err(e.into()));
            }
            return;
        }
    };
    let mut slots: Vec<Slot> = options
        .services
        .iter()
        .map(|&service| Slot {
            service,
            port: None,
            seq: SeqTracker::default(),
            last_error: None,
            receive_warned: None,
        })
        .collect();
    let mut next_retry = Instant::now();
    while !stop() {
        if Instant::now() >= next_retry {
            for slot in slots.iter_mut().filter(|s| s.port.is_none()) {
                if !options.create && !exists(slot.service, &options.config) {
                    continue;
                }
                match open(slot.service, &node) {
                    Ok(p) => {
                        tracing::info!("subscribed to {}", slot.service);
                        // SYNC: Relaxed: a status flag for the statistics, see
                        // `Counters::bump`.
                        counters
                            .of(slot.service)
                            .open
                            .store(true, std::sync::atomic::Ordering::Relaxed);
                        slot.port = Some(p);
                    }
                    Err(e) => {
                        let msg = e.to_string();
                        if slot.last_error.as_deref() != Some(msg.as_str()) {
                            tracing::warn!("{msg}; retrying every {:?}", options.retry_period);
                            slot.last_error = Some(msg);
                        }
                    }
                }
            }
            next_retry = Instant::now() + options.retry_period;
            if let Some(r) = ready.take() {
                let open = slots
                    .iter()
                    .filter(|s| s.port.is_some())
                    .map(|s| s.service)
                    .collect();
                let _ = r.send(Ok(open));
            }
        }
        for slot in slots.iter_mut() {
            let Some(port) = &slot.port else { continue };
            let c = counters.of(slot.service);
            let seq = &mut slot.seq;
            let result = port.drain(|sample| {
                let log_time_ns = apprentice_daemon::rt::monotonic_ns();
                Counters::bump(&c.received, 1);
                match seq.observe(sample.seq()) {
                    SeqEvent::Gap { missed } => Counters::bump(&c.bus_gaps, missed),
                    SeqEvent::Restart => Counters::bump(&c.seq_restarts, 1),
                    SeqEvent::First | SeqEvent::Next => {}
                }
                match tx.try_send(Received {
                    log_time_ns,
                    sample,
                }) {
                    Ok(()) => counters.note_queue_len(tx.len()),
                    Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                        Counters::bump(&c.queue_drops, 1)
                    }
                }
            });
            if let Err(e) = result {
                let now = Instant::now();
                if slot
                    .receive_warned
                    .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
                {
                    tracing::warn!("receiving from {} failed: {e:?}", slot.service);
                    slot.receive_warned = Some(now);
                }
            }
        }
        std::thread::sleep(options.poll_period);
    }
}

/// Starts [`receive_loop`] on a thread of its own named `name`, stopped by
/// `apprentice_daemon::rt::stop_requested`, and waits for its set-up:
/// the thread and the services its first pass opened.
///
/// # Errors
/// [`BusError`] when the thread cannot start or its set-up failed (the
/// thread has then ended).
pub fn spawn_receive_thread(
    name: &str,
    options: BusOptions,
    tx: Sender<Received>,
    counters: Arc<Counters>,
) -> Result<(std::thread::JoinHandle<()>, Vec<Service>), BusError> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let handle = std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || {
            receive_loop(
                options,
                tx,
                counters,
                apprentice_daemon::rt::stop_requested,
                ready_tx,
            )
        })
        .map_err(|e| BusError::Thread(e.to_string()))?;
    match ready_rx.recv() {
        Ok(Ok(opened)) => Ok((handle, opened)),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => {
            let _ = handle.join();
            Err(BusError::Thread(
                "it ended before reporting its set-up".into(),
            ))
        }
    }
}
