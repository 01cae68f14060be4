//! The daemon's iceoryx2 ports: the only daemon module that imports iceoryx2.
//!
//! Each thread opens its own ports (`ipc::Service` ports are not `Send`), with
//! the service settings from [`shm_schemas::services`].

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use shm_schemas::services::{self, OpenError};
use shm_schemas::{
    CommandRequest, CommandResponse, DaemonLimits, DaemonStatus, IkCycleTrace, JointCommand,
    JointState, ObstacleTracks, PosePath, TaskCycleTrace, TaskModel, TaskSetpoint,
};

pub use iceoryx2::config::Config as BusConfig;

type Svc = ipc::Service;

/// A bus operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// Opening a service or creating a port failed.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A port could not be created.
    #[error("cannot create a port on '{service}': {reason}")]
    Port {
        /// Service name.
        service: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// A real-time send or receive failed; small and `Copy` so the RT loop can
/// count it without formatting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IoFault {
    /// Receiving a sample failed.
    Receive,
    /// Loaning or sending a sample failed.
    Send,
    /// Connecting to a new peer failed (iceoryx2 logged why).
    Connect,
}

fn port_err(service: &'static str, e: impl core::fmt::Debug) -> BusError {
    BusError::Port {
        service,
        reason: format!("{e:?}"),
    }
}

/// Builds the iceoryx2 configuration for a bus prefix.
pub fn config(prefix: Option<&str>) -> Result<BusConfig, BusError> {
    Ok(services::bus_config(prefix)?)
}

/// Drains a subscriber and returns a copy of the newest sample.
///
/// # Real-time
/// No allocation, no lock (iceoryx2 receive is lock-free).
fn newest<T: Copy + core::fmt::Debug + ZeroCopySend>(
    sub: &Subscriber<Svc, T, ()>,
) -> Result<Option<T>, IoFault> {
    let mut newest = None;
    loop {
        match sub.receive() {
            Ok(Some(sample)) => newest = Some(*sample),
            Ok(None) => return Ok(newest),
            Err(_) => return Err(IoFault::Receive),
        }
    }
}

/// Copies `value` into a loaned sample and sends it.
///
/// # Real-time
/// No allocation, no lock.
fn publish<T: Copy + core::fmt::Debug + ZeroCopySend>(
    publisher: &Publisher<Svc, T, ()>,
    value: &T,
) -> Result<(), IoFault> {
    let sample = publisher.loan_uninit().map_err(|_| IoFault::Send)?;
    sample
        .write_payload(*value)
        .send()
        .map(|_| ())
        .map_err(|_| IoFault::Send)
}

/// Ports of the hard-RT IK thread.
pub struct IkPorts {
    _node: Node<Svc>,
    joint_state: Subscriber<Svc, JointState, ()>,
    setpoint: Subscriber<Svc, TaskSetpoint, ()>,
    tracks: Subscriber<Svc, ObstacleTracks, ()>,
    command: Publisher<Svc, JointCommand, ()>,
    command_event: Notifier<Svc>,
    trace: Publisher<Svc, IkCycleTrace, ()>,
}

impl IkPorts {
    /// Opens the services and creates the ports (allocates; before the loop).
    pub fn open(config: &BusConfig) -> Result<Self, BusError> {
        let node = services::node::<Svc>("apprentice-daemon-ik", config)?;
        let joint_state = services::joint_state(&node)?
            .subscriber_builder()
            .buffer_size(services::LOOP_BUFFER_SIZE)
            .create()
            .map_err(|e| port_err(services::JOINT_STATE, e))?;
        let setpoint = services::task_setpoint(&node)?
            .subscriber_builder()
            .buffer_size(services::LOOP_BUFFER_SIZE)
            .create()
            .map_err(|e| port_err(services::TASK_SETPOINT, e))?;
        let tracks = services::obstacle_tracks(&node)?
            .subscriber_builder()
            .buffer_size(services::LOOP_BUFFER_SIZE)
            .create()
            .map_err(|e| port_err(services::OBSTACLE_TRACKS, e))?;
        let command = services::joint_command(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::JOINT_COMMAND, e))?;
        let event = services::joint_command_event(&node)?;
        let command_event = services::notifier(&event, services::JOINT_COMMAND_EVENT)?;
        let trace = services::trace_ik(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::TRACE_IK, e))?;
        Ok(Self {
            _node: node,
            joint_state,
            setpoint,
            tracks,
            command,
            command_event,
            trace,
        })
    }

    /// Connects to peers that joined and drops those that left, for every
    /// port of this thread. Call it at the cycle boundary, outside the
    /// counted step: iceoryx2 would otherwise do this inside the first
    /// receive or send after a change.
    ///
    /// # Real-time
    /// With no peer change: no allocation, no syscall (a few atomic loads
    /// per port). On a change it maps or unmaps shared memory and allocates,
    /// and a failed connection makes iceoryx2 log a warning (formatted).
    pub fn maintain_connections(&self) -> Result<(), IoFault> {
        let a = self.joint_state.update_connections();
        let b = self.setpoint.update_connections();
        let c = self.command.update_connections();
        let d = self.command_event.update_connections();
        let e = self.trace.update_connections();
        let f = self.tracks.update_connections();
        if a.is_ok() && b.is_ok() && c.is_ok() && d.is_ok() && e.is_ok() && f.is_ok() {
            Ok(())
        } else {
            Err(IoFault::Connect)
        }
    }

    /// The newest joint state received since the last call.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn newest_joint_state(&self) -> Result<Option<JointState>, IoFault> {
        newest(&self.joint_state)
    }

    /// The newest setpoint received since the last call.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn newest_setpoint(&self) -> Result<Option<TaskSetpoint>, IoFault> {
        newest(&self.setpoint)
    }

    /// Hands the newest obstacle tracks received since the last call to
    /// `f`, in place in shared memory (older ones are released unread).
    ///
    /// # Real-time
    /// No allocation, no lock; at most two samples borrowed.
    pub fn with_newest_tracks(&self, f: impl FnOnce(&ObstacleTracks)) -> Result<(), IoFault> {
        let mut newest = None;
        loop {
            match self.tracks.receive() {
                Ok(Some(sample)) => newest = Some(sample),
                Ok(None) => break,
                Err(_) => return Err(IoFault::Receive),
            }
        }
        if let Some(sample) = newest {
            f(sample.payload());
        }
        Ok(())
    }

    /// Sends a joint command (follow with [`Self::notify_command`]).
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn send_command(&self, command: &JointCommand) -> Result<(), IoFault> {
        publish(&self.command, command)
    }

    /// Wakes the joint-command listeners (the servo sleeps on this event).
    ///
    /// # Real-time
    /// No allocation, no lock; one datagram per listener.
    pub fn notify_command(&self) -> Result<(), IoFault> {
        self.command_event
            .notify()
            .map(|_| ())
            .map_err(|_| IoFault::Send)
    }

    /// Sends the cycle's trace.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn send_trace(&self, trace: &IkCycleTrace) -> Result<(), IoFault> {
        publish(&self.trace, trace)
    }
}

/// Ports of the soft-RT task thread.
pub struct TaskPorts {
    _node: Node<Svc>,
    joint_state: Subscriber<Svc, JointState, ()>,
    setpoint: Publisher<Svc, TaskSetpoint, ()>,
    tracks: Publisher<Svc, ObstacleTracks, ()>,
    plan: Publisher<Svc, shm_schemas::MpcPlan, ()>,
    camera: Subscriber<Svc, [u8], shm_schemas::CameraFrameHeader>,
    model: Subscriber<Svc, TaskModel, ()>,
    trace: Publisher<Svc, TaskCycleTrace, ()>,
}

impl TaskPorts {
    /// Opens the services and creates the ports.
    pub fn open(config: &BusConfig) -> Result<Self, BusError> {
        let node = services::node::<Svc>("apprentice-daemon-task", config)?;
        let joint_state = services::joint_state(&node)?
            .subscriber_builder()
            .buffer_size(services::LOOP_BUFFER_SIZE)
            .create()
            .map_err(|e| port_err(services::JOINT_STATE, e))?;
        let setpoint = services::task_setpoint(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::TASK_SETPOINT, e))?;
        let tracks = services::obstacle_tracks(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::OBSTACLE_TRACKS, e))?;
        let plan = services::mpc_plan(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::MPC_PLAN, e))?;
        let camera = services::camera_top(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(services::CAMERA_TOP, e))?;
        let model = services::task_model(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(services::TASK_MODEL, e))?;
        let trace = services::trace_task(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::TRACE_TASK, e))?;
        Ok(Self {
            _node: node,
            joint_state,
            setpoint,
            tracks,
            plan,
            camera,
            model,
            trace,
        })
    }

    /// Connects to peers that joined and drops those that left, for every
    /// port of this thread: at the cycle boundary, outside the timed step,
    /// as [`IkPorts::maintain_connections`] does. Without it the first
    /// receive or send after a camera, learner or recorder joins maps the
    /// peer's data segment inside the step.
    ///
    /// # Real-time
    /// With no peer change: no allocation, no syscall. On a change it maps
    /// or unmaps shared memory and allocates.
    pub fn maintain_connections(&self) -> Result<(), IoFault> {
        let a = self.joint_state.update_connections();
        let b = self.setpoint.update_connections();
        let c = self.tracks.update_connections();
        let d = self.camera.update_connections();
        let e = self.model.update_connections();
        let f = self.trace.update_connections();
        let g = self.plan.update_connections();
        if [a, b, c, d, e, f, g].iter().all(Result::is_ok) {
            Ok(())
        } else {
            Err(IoFault::Connect)
        }
    }

    /// The newest joint state received since the last call.
    pub fn newest_joint_state(&self) -> Result<Option<JointState>, IoFault> {
        newest(&self.joint_state)
    }

    /// Sends a setpoint.
    pub fn send_setpoint(&self, sp: &TaskSetpoint) -> Result<(), IoFault> {
        publish(&self.setpoint, sp)
    }

    /// Sends the obstacle tracks.
    pub fn send_tracks(&self, tracks: &ObstacleTracks) -> Result<(), IoFault> {
        publish(&self.tracks, tracks)
    }

    /// Sends the MPC's plan.
    pub fn send_plan(&self, plan: &shm_schemas::MpcPlan) -> Result<(), IoFault> {
        publish(&self.plan, plan)
    }

    /// Sends the cycle's trace.
    pub fn send_trace(&self, trace: &TaskCycleTrace) -> Result<(), IoFault> {
        publish(&self.trace, trace)
    }

    /// Hands the newest task model received since the last call (older ones
    /// are dropped unread) to `f`, in place in shared memory (a model is
    /// ~57 KiB: it is never copied here). `Ok(None)` when none arrived.
    ///
    /// # Real-time
    /// No allocation besides what `f` does; at most two samples borrowed.
    pub fn with_newest_model<R>(
        &self,
        f: impl FnOnce(&TaskModel) -> R,
    ) -> Result<Option<R>, IoFault> {
        let mut newest = None;
        loop {
            match self.model.receive() {
                // The previous one is released when replaced.
                Ok(Some(sample)) => newest = Some(sample),
                Ok(None) => break,
                Err(_) => return Err(IoFault::Receive),
            }
        }
        Ok(newest.map(|s| f(s.payload())))
    }

    /// Hands every camera frame received since the last call, oldest first,
    /// to `f` (zero-copy: the pixels are the shared-memory sample).
    ///
    /// # Real-time
    /// No allocation besides what `f` does.
    pub fn for_each_camera_frame(
        &self,
        mut f: impl FnMut(&shm_schemas::CameraFrameHeader, &[u8]),
    ) -> Result<usize, IoFault> {
        let mut n = 0;
        loop {
            match self.camera.receive() {
                Ok(Some(sample)) => {
                    f(sample.user_header(), sample.payload());
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(_) => return Err(IoFault::Receive),
            }
        }
    }
}

/// Ports of the non-RT thread: status out, commands and paths in.
pub struct ServicePorts {
    node: Node<Svc>,
    status: Publisher<Svc, DaemonStatus, ()>,
    limits: Publisher<Svc, DaemonLimits, ()>,
    server: Server<Svc, CommandRequest, (), CommandResponse, ()>,
    paths: Subscriber<Svc, PosePath, ()>,
}

impl ServicePorts {
    /// Opens the services and creates the ports.
    pub fn open(config: &BusConfig) -> Result<Self, BusError> {
        let node = services::node::<Svc>("apprentice-daemon", config)?;
        let status = services::status(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::STATUS, e))?;
        let limits = services::limits(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| port_err(services::LIMITS, e))?;
        let server = services::command(&node)?
            .server_builder()
            .create()
            .map_err(|e| port_err(services::COMMAND, e))?;
        let paths = services::pose_path(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(services::POSE_PATH, e))?;
        Ok(Self {
            node,
            status,
            limits,
            server,
            paths,
        })
    }

    /// Hands every path received since the last call, oldest first, to `f`
    /// (in place in shared memory). Returns how many arrived.
    pub fn for_each_path(&self, mut f: impl FnMut(&PosePath)) -> Result<usize, IoFault> {
        let mut n = 0;
        loop {
            match self.paths.receive() {
                Ok(Some(sample)) => {
                    f(sample.payload());
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(_) => return Err(IoFault::Receive),
            }
        }
    }

    /// Publishes a status sample.
    pub fn send_status(&self, status: &DaemonStatus) -> Result<(), IoFault> {
        publish(&self.status, status)
    }

    /// Publishes the limits (once, at start).
    pub fn send_limits(&self, limits: &DaemonLimits) -> Result<(), IoFault> {
        publish(&self.limits, limits)
    }

    /// Delivers the limits' history to clients that subscribed since the
    /// last call (iceoryx2 connects a new subscriber, and hands it the
    /// history, only when the publisher sends or updates its connections).
    pub fn maintain_limits(&self) -> Result<(), IoFault> {
        self.limits
            .update_connections()
            .map_err(|_| IoFault::Connect)
    }

    /// Answers every pending request with `handle`.
    pub fn serve(
        &self,
        mut handle: impl FnMut(u128, &CommandRequest) -> CommandResponse,
    ) -> Result<usize, IoFault> {
        let mut served = 0;
        loop {
            match self.server.receive() {
                Ok(Some(active)) => {
                    // The client's unique id: the command contract is kept
                    // per client (`command_check::RequestGuard`).
                    let response = handle(active.origin().value(), active.payload());
                    // A client that went away is not our fault; drop the answer.
                    let _ = active.send_copy(response);
                    served += 1;
                }
                Ok(None) => return Ok(served),
                Err(_) => return Err(IoFault::Receive),
            }
        }
    }

    /// Removes the resources of dead nodes on this bus (crashed peers).
    pub fn cleanup_dead_nodes(&self) -> u64 {
        let state = self.node.try_cleanup_dead_nodes();
        state.cleanups
    }
}
