//! `apprentice-sim-world`: the simulated scene process.
//!
//! Thin adapter: it parses the arguments, loads the scene and the robot
//! model, and runs two loops on absolute-deadline clocks:
//!
//! - the **world** loop (`physics.rate_hz`, 200 Hz by default, main thread):
//!   takes the newest joint state, computes the flange with the robot's FK
//!   (with the joint state's stamp, for the flange speed: moving or not),
//!   steps the [`World`] (person, contacts, grasp / place) and publishes the
//!   [`WorldTruth`](shm_schemas::WorldTruth) on `apprentice/world/truth`;
//! - the **camera** loop (`camera.rate_hz`, 25 Hz, own thread and node;
//!   with `camera.sync = "task_cycle"` it wakes `sync_lead_ms` before every
//!   other cycle of the daemon's task loop, learnt from the task trace:
//!   `trigger.rs`): renders the newest world snapshot straight into a loaned iceoryx2
//!   slice, fills the [`CameraFrameHeader`] (stamp = the snapshot's stamp,
//!   i.e. the instant the rendered scene held), sends it on
//!   `apprentice/camera/top` and notifies `apprentice/camera/top/event`.
//!
//! The world loop also judges the grasp task's trials (`apprentice/grasp/
//! trial` in, `apprentice/grasp/outcome` out): between a trial's BEGIN and
//! CLOSE every fresh flange position goes to a [`GraspWatch`], and CLOSE
//! answers with eq. 10's reward.
//!
//! The loops hand snapshots over through a one-slot lossy queue (newest
//! wins). Warnings go through a bounded lossy queue to a reporter thread that
//! throttles them. SIGINT / SIGTERM end the loops; the exit code is then 0.
//! Bad arguments, a bad scene file and bus failures exit with code 2.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use apprentice_daemon::robot::body::{BodyModel, BodySpheres};
use apprentice_daemon::robot::{JointVector, RobotError, RobotModel};
use apprentice_daemon::rt::events::EventQueue;
use apprentice_daemon::rt::{PeriodicClock, monotonic_ns};
use apprentice_daemon::tgp::camera::PinholeCamera;
use apprentice_sim_world::config::{
    CameraConfig, CameraSync, ConfigError, MotionKind, Overrides, WorldConfig,
};
use apprentice_sim_world::grasp::{GraspResult, GraspScene, GraspWatch};
use apprentice_sim_world::render::Renderer;
use apprentice_sim_world::trigger::{CycleLock, LockState};
use apprentice_sim_world::world::World;
use clap::Parser;
use crossbeam::queue::ArrayQueue;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use nalgebra::Vector3;
use shm_schemas::services::{self, OpenError};
use shm_schemas::{
    CameraFrameHeader, GraspOutcome, GraspTrial, MAX_JOINTS, WorldTruth, grasp_phase,
};

const NODE_NAME: &str = "apprentice-sim-world";
const CAMERA_NODE_NAME: &str = "apprentice-sim-world-camera";

/// World steps run at most per tick to make up for skipped deadlines.
const MAX_CATCH_UP_STEPS: u64 = 20;

/// Capacity of the loops -> reporter event queue.
const EVENT_QUEUE_CAPACITY: usize = 256;

/// Minimum time between two warnings of one kind.
const WARN_INTERVAL: Duration = Duration::from_secs(1);

/// Simulated scene: table, object, goal box, obstacles moved by a scripted
/// person, a synthetic top-down camera and the ground truth.
#[derive(Debug, Parser)]
#[command(
    name = "apprentice-sim-world",
    version,
    about,
    allow_negative_numbers = true
)]
struct Args {
    /// Scene file (TOML) replacing the embedded `config/world.toml`.
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    /// iceoryx2 prefix of the bus (default: $APPRENTICE_BUS_PREFIX, else
    /// `apprentice_`).
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Seed of the person's random walk and the camera noise (replaces the
    /// scene's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Motion of the first obstacle: line, sine, walk, adversarial or static.
    #[arg(long, value_parser = ["line", "sine", "walk", "adversarial", "static"])]
    obstacle: Option<String>,
    /// Start (for `static`: the place) of the first obstacle, m: x,y.
    #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
    obstacle_at: Option<[f64; 2]>,
    /// Keep only the first obstacle of the scene.
    #[arg(long)]
    single_obstacle: bool,
    /// Speed of the first obstacle, m/s (0.1..=2.0).
    #[arg(long, value_name = "M_S", value_parser = apprentice_daemon::numeric::speed_m_s)]
    speed: Option<f64>,
    /// How far the person keeps obstacles from the pick spot and the goal
    /// box, m (0..=0.5; replaces physics.keep_clear_m). 0 lets an
    /// adversary reach the arm where it comes down.
    #[arg(long, value_name = "M", value_parser = apprentice_daemon::numeric::finite)]
    keep_clear: Option<f64>,
    /// Camera frame rate, Hz.
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    camera_hz: Option<f64>,
    /// When the camera exposes: task-cycle (locked to the daemon's task
    /// cycles, camera.sync_lead_ms before every k-th) or free (its own
    /// clock). Replaces camera.sync.
    #[arg(long, value_parser = ["task-cycle", "free"])]
    camera_sync: Option<String>,
    /// Camera pixel noise (std), grey levels.
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    noise_std: Option<f64>,
    /// Robot model: a built-in name (panda, ur5) or a path to a URDF file.
    #[arg(long, default_value = "panda")]
    robot: String,
}

#[derive(Debug, thiserror::Error)]
enum AppError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("--config {path}: {source}")]
    ConfigFile {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("--robot {spec}: {source}")]
    Robot {
        spec: String,
        #[source]
        source: RobotError,
    },
    #[error("--robot {spec} with [arm] link_radius_m: {reason}")]
    Body { spec: String, reason: String },
    #[error(transparent)]
    Bus(#[from] OpenError),
    #[error("cannot create the {port} port: {reason}")]
    Port { port: &'static str, reason: String },
    #[error("cannot install the signal handler for {signal}: {reason}")]
    Signal {
        signal: &'static str,
        reason: String,
    },
    #[error("cannot start the {what} thread: {reason}")]
    Thread { what: &'static str, reason: String },
}

fn port_err<E: core::fmt::Debug>(port: &'static str) -> impl FnOnce(E) -> AppError {
    move |e| AppError::Port {
        port,
        reason: format!("{e:?}"),
    }
}

/// Something a loop wants logged; `Copy` so pushing it never allocates.
#[derive(Debug, Clone, Copy)]
enum LoopEvent {
    WorldOverrun {
        skipped: u64,
    },
    CameraOverrun {
        skipped: u64,
    },
    CameraSync {
        state: LockState,
    },
    BadJointState {
        joint_count: u32,
    },
    ReceiveFailed,
    TruthSendFailed,
    FrameLoanFailed,
    FrameSendFailed,
    NotifyFailed,
    BadGraspScene {
        trial_id: u64,
        field: &'static str,
        value: f64,
        why: &'static str,
    },
    BadGraspPhase {
        trial_id: u64,
        phase: u32,
    },
    GraspSendFailed,
}

impl apprentice_daemon::rt::events::LoopEvent for LoopEvent {
    const KINDS: usize = 12;
    fn kind(&self) -> usize {
        match self {
            Self::WorldOverrun { .. } => 0,
            Self::CameraOverrun { .. } => 1,
            Self::BadJointState { .. } => 2,
            Self::ReceiveFailed => 3,
            Self::TruthSendFailed => 4,
            Self::FrameLoanFailed => 5,
            Self::FrameSendFailed => 6,
            Self::NotifyFailed => 7,
            Self::BadGraspScene { .. } => 8,
            Self::BadGraspPhase { .. } => 9,
            Self::GraspSendFailed => 10,
            Self::CameraSync { .. } => 11,
        }
    }
}

type Events = EventQueue<LoopEvent>;

/// Logs loop events, at most one per kind and [`WARN_INTERVAL`], with the
/// number held back in between.
fn report(events: &Events, done: &AtomicBool) {
    events.report(done, WARN_INTERVAL, |ev, more| match ev {
        LoopEvent::WorldOverrun { skipped } => tracing::warn!(
            "world loop overrun: skipped {skipped} deadline(s) ({more} more overruns since)"
        ),
        LoopEvent::CameraOverrun { skipped } => tracing::warn!(
            "camera loop overrun: skipped {skipped} frame(s) ({more} more overruns since)"
        ),
        LoopEvent::CameraSync { state } => match state {
            LockState::Locked { task_period_ns, k } => tracing::info!(
                "camera locked to the daemon's task cycles: a frame every {k} cycle(s) of {:.3} ms",
                task_period_ns as f64 * 1e-6
            ),
            LockState::Learning => tracing::info!(
                "camera runs on its own clock: no task cycles heard (no daemon, or it stopped)"
            ),
            LockState::Incompatible { ratio } => tracing::warn!(
                "camera runs on its own clock: its period is {ratio:.2} task periods, not a whole number (camera.rate_hz must be the task rate / 1, 2, 3, ...)"
            ),
        },
        LoopEvent::BadJointState { joint_count } => tracing::warn!(
            "ignored a joint state with {joint_count} joints or non-finite values ({more} more)"
        ),
        LoopEvent::ReceiveFailed => {
            tracing::warn!("receiving the joint state failed ({more} more)")
        }
        LoopEvent::TruthSendFailed => {
            tracing::warn!("publishing the world truth failed ({more} more)")
        }
        LoopEvent::FrameLoanFailed => {
            tracing::warn!("loaning a camera frame failed ({more} more)")
        }
        LoopEvent::FrameSendFailed => {
            tracing::warn!("sending a camera frame failed ({more} more)")
        }
        LoopEvent::NotifyFailed => {
            tracing::warn!("notifying the camera event failed ({more} more)")
        }
        LoopEvent::BadGraspScene {
            trial_id,
            field,
            value,
            why,
        } => tracing::warn!(
            "refused grasp trial {trial_id}: scene field {field} = {value} {why}; it will be judged as having no samples ({more} more)"
        ),
        LoopEvent::BadGraspPhase { trial_id, phase } => tracing::warn!(
            "ignored grasp trial {trial_id} with unknown phase {phase} ({more} more)"
        ),
        LoopEvent::GraspSendFailed => {
            tracing::warn!("publishing a grasp outcome failed ({more} more)")
        }
    });
}

fn load_config(args: &Args) -> Result<WorldConfig, AppError> {
    let overrides = Overrides {
        seed: args.seed,
        motion: args.obstacle.as_deref().and_then(MotionKind::from_name),
        speed_m_s: args.speed,
        camera_hz: args.camera_hz,
        camera_sync: args.camera_sync.as_deref().map(|s| match s {
            "free" => CameraSync::Free,
            _ => CameraSync::TaskCycle,
        }),
        noise_std: args.noise_std,
        first_start_m: args.obstacle_at,
        single_obstacle: args.single_obstacle,
        keep_clear_m: args.keep_clear,
    };
    Ok(match &args.config {
        None => WorldConfig::default_with(&overrides)?,
        Some(path) => {
            let name = path.display().to_string();
            let text = apprentice_daemon::files::read_to_string_limited(
                path,
                apprentice_daemon::files::MAX_CONFIG_FILE_BYTES,
            )
            .map_err(|source| AppError::ConfigFile {
                path: name.clone(),
                source,
            })?;
            WorldConfig::parse(&text, &name, &overrides)?
        }
    })
}

/// The camera loop; runs on its own thread with its own node (iceoryx2 ports
/// of the `ipc` service are not `Send`). Reports its set-up result on
/// `ready` before looping.
///
/// With `camera.sync = "task_cycle"` it reads the daemon's task trace and
/// wakes `sync_lead_ms` before every k-th task cycle ([`CycleLock`]);
/// without a lock (no daemon yet, or rates that do not divide) it wakes
/// every camera period on its own clock, skipping (never catching up)
/// periods it overslept.
fn camera_loop(
    config: Config,
    mut renderer: Renderer,
    camera: CameraConfig,
    snapshots: Arc<ArrayQueue<WorldTruth>>,
    events: Events,
    ready: std::sync::mpsc::SyncSender<Result<(), AppError>>,
) {
    let period_ns = (1e9 / camera.rate_hz).round() as u64;
    let setup = || -> Result<_, AppError> {
        let node = services::node::<ipc::Service>(CAMERA_NODE_NAME, &config)?;
        let publisher = services::camera_top(&node)?
            .publisher_builder()
            .initial_max_slice_len(renderer.frame_len())
            .create()
            .map_err(port_err("camera publisher"))?;
        let event = services::camera_top_event(&node)?;
        let notifier = services::notifier(&event, services::CAMERA_TOP_EVENT)?;
        let cycles = match camera.sync {
            CameraSync::Free => None,
            CameraSync::TaskCycle => Some(
                services::trace_task(&node)?
                    .subscriber_builder()
                    .create()
                    .map_err(port_err("task trace subscriber"))?,
            ),
        };
        Ok((node, publisher, notifier, cycles))
    };
    let (_node, publisher, notifier, cycles) = match setup() {
        Ok(ports) => {
            let _ = ready.send(Ok(()));
            ports
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let len = renderer.frame_len();
    let cam = *renderer.camera();
    let mut latest: Option<WorldTruth> = None;
    let mut seq: u64 = 0;
    let lead_ns = (camera.sync_lead_ms * 1e6).round() as u64;
    let mut lock = CycleLock::new(period_ns, lead_ns);
    let mut lock_state = lock.state();
    let mut wake_ns = monotonic_ns() + period_ns;
    while !apprentice_daemon::rt::stop_requested() {
        apprentice_daemon::rt::sleep_until_ns(wake_ns);
        let woke_ns = monotonic_ns();
        if let Some(sub) = &cycles {
            while let Ok(Some(t)) = sub.receive() {
                lock.on_task_cycle(t.stamp_ns, t.seq, woke_ns);
            }
        }
        while let Some(s) = snapshots.pop() {
            latest = Some(s);
        }
        if let Some(snapshot) = latest.as_ref() {
            publish_frame(
                &publisher,
                &notifier,
                &mut renderer,
                &cam,
                len,
                snapshot,
                &mut seq,
                woke_ns,
                &events,
            );
        }
        let now = monotonic_ns();
        wake_ns = match lock.next_wake(now) {
            Some(w) => w,
            None => {
                // Free: the next period of the camera's own clock.
                let mut next = wake_ns + period_ns;
                let mut skipped = 0;
                while next <= now {
                    next += period_ns;
                    skipped += 1;
                }
                if skipped > 0 {
                    events.emit(LoopEvent::CameraOverrun { skipped });
                }
                next
            }
        };
        if lock.state() != lock_state {
            lock_state = lock.state();
            events.emit(LoopEvent::CameraSync { state: lock_state });
        }
    }
}

/// Renders `snapshot` into a loaned frame and sends it.
#[allow(clippy::too_many_arguments)]
fn publish_frame(
    publisher: &Publisher<ipc::Service, [u8], CameraFrameHeader>,
    notifier: &iceoryx2::port::notifier::Notifier<ipc::Service>,
    renderer: &mut Renderer,
    cam: &PinholeCamera,
    len: usize,
    snapshot: &WorldTruth,
    seq: &mut u64,
    woke_ns: u64,
    events: &Events,
) {
    let mut sample = match publisher.loan_slice_uninit(len) {
        Ok(s) => s,
        Err(_) => {
            events.emit(LoopEvent::FrameLoanFailed);
            return;
        }
    };
    *seq += 1;
    let header = sample.user_header_mut();
    *header = CameraFrameHeader {
        stamp_ns: snapshot.stamp_ns,
        seq: *seq,
        render_start_ns: woke_ns,
        ..CameraFrameHeader::default()
    };
    cam.fill_header(header);
    renderer.render(snapshot, sample.payload_mut());
    sample.user_header_mut().publish_ns = monotonic_ns();
    // SAFETY: `render` wrote every byte of the `len`-byte slice
    // (`len` = width * height * 3 = the rows it renders).
    let sample = unsafe { sample.assume_init() };
    if sample.send().is_err() {
        events.emit(LoopEvent::FrameSendFailed);
    } else if notifier.notify().is_err() {
        events.emit(LoopEvent::NotifyFailed);
    }
}

/// The grasp task's judge: the trial being watched and its ports.
struct GraspJudge {
    trials: Subscriber<ipc::Service, GraspTrial, ()>,
    outcomes: Publisher<ipc::Service, GraspOutcome, ()>,
    /// The trial being watched (`None` inside: its scene was refused).
    active: Option<(u64, Option<GraspWatch>)>,
    seq: u64,
}

impl GraspJudge {
    fn open(node: &Node<ipc::Service>) -> Result<Self, AppError> {
        Ok(Self {
            trials: services::grasp_trial(node)?
                .subscriber_builder()
                .create()
                .map_err(port_err("grasp trial subscriber"))?,
            outcomes: services::grasp_outcome(node)?
                .publisher_builder()
                .create()
                .map_err(port_err("grasp outcome publisher"))?,
            active: None,
            seq: 0,
        })
    }

    /// One world tick: the fresh flange position (if any) to the watch,
    /// then the trial messages (a CLOSE judges with the newest position).
    fn step(&mut self, flange_m: Option<Vector3<f64>>, events: &Events) {
        if let (Some((_, Some(w))), Some(p)) = (&mut self.active, flange_m) {
            w.observe(&p);
        }
        loop {
            let t = match self.trials.receive() {
                Ok(Some(t)) => *t,
                Ok(None) => break,
                Err(_) => {
                    events.emit(LoopEvent::ReceiveFailed);
                    break;
                }
            };
            match t.phase {
                grasp_phase::BEGIN => {
                    let watch = match GraspScene::from_spec(&t.scene) {
                        Ok(scene) => Some(GraspWatch::new(scene)),
                        Err(e) => {
                            events.emit(LoopEvent::BadGraspScene {
                                trial_id: t.trial_id,
                                field: e.field,
                                value: e.value,
                                why: e.why,
                            });
                            None
                        }
                    };
                    self.active = Some((t.trial_id, watch));
                }
                grasp_phase::CLOSE => self.close(t.trial_id, events),
                grasp_phase::ABORT => {
                    if self
                        .active
                        .as_ref()
                        .is_some_and(|(id, _)| *id == t.trial_id)
                    {
                        self.active = None;
                    }
                }
                phase => events.emit(LoopEvent::BadGraspPhase {
                    trial_id: t.trial_id,
                    phase,
                }),
            }
        }
    }

    fn close(&mut self, trial_id: u64, events: &Events) {
        use shm_schemas::GraspResult as W;
        let watch = match self.active.take() {
            Some((id, w)) if id == trial_id => w,
            other => {
                // A CLOSE for another trial leaves the watched one alone.
                self.active = other;
                None
            }
        };
        self.seq += 1;
        let mut o = GraspOutcome {
            stamp_ns: monotonic_ns(),
            seq: self.seq,
            trial_id,
            result: W::NoSamples as u32,
            ..GraspOutcome::default()
        };
        if let Some(w) = watch {
            o.samples = w.samples() as u64;
            if let Some(g) = w.grasp_centre_m() {
                o.grasp_base_p_m = g.into();
            }
            if let Some(r) = w.close() {
                o.reward = r.reward();
                (o.result, o.value_m, o.sample_index) = match r {
                    GraspResult::Grasped { displacement_m } => {
                        (W::Grasped as u32, displacement_m, 0)
                    }
                    GraspResult::Missed { distance_m } => (W::Missed as u32, distance_m, 0),
                    GraspResult::Collision { sample } => (W::Collision as u32, 0.0, sample as u32),
                    GraspResult::WorkspaceFailure { sample } => {
                        (W::Workspace as u32, 0.0, sample as u32)
                    }
                };
            }
        }
        if self.outcomes.send_copy(o).is_err() {
            events.emit(LoopEvent::GraspSendFailed);
        }
    }
}

fn run(args: Args) -> Result<(), AppError> {
    let cfg = load_config(&args)?;
    let model = RobotModel::load(&args.robot).map_err(|source| AppError::Robot {
        spec: args.robot.clone(),
        source,
    })?;
    let n_joints = model.joint_count();
    // The robot's spheres, with the world's own radii (contact is the
    // world's truth; the daemon's monitor has its [ssm] radii).
    let body =
        BodyModel::new(&model, cfg.arm.flange_radius_m, cfg.arm.link_radius_m).map_err(|e| {
            AppError::Body {
                spec: args.robot.clone(),
                reason: e.to_string(),
            }
        })?;
    let mut spheres = BodySpheres::default();
    let mut world = World::new(&cfg);
    let renderer = Renderer::new(&cfg, cfg.seed);
    let world_period_ns = (1e9 / cfg.physics.rate_hz).round() as u64;
    let camera_config = cfg.camera.clone();
    let dt_s = world_period_ns as f64 * 1e-9;

    let config = services::bus_config(args.bus_prefix.as_deref())?;
    let prefix = config.global.prefix.to_string();
    let node = services::node::<ipc::Service>(NODE_NAME, &config)?;
    let truth_pub = services::world_truth(&node)?
        .publisher_builder()
        .create()
        .map_err(port_err("world truth publisher"))?;
    let state_sub = services::joint_state(&node)?
        .subscriber_builder()
        .buffer_size(services::LOOP_BUFFER_SIZE)
        .create()
        .map_err(port_err("joint state subscriber"))?;
    let mut judge = GraspJudge::open(&node)?;

    apprentice_daemon::rt::install_stop_signals().map_err(|e| AppError::Signal {
        signal: e.step,
        reason: e.reason,
    })?;

    let events = Events::new(EVENT_QUEUE_CAPACITY);
    let done = Arc::new(AtomicBool::new(false));
    let reporter = {
        let (events, done) = (events.clone(), done.clone());
        std::thread::Builder::new()
            .name("world-report".into())
            .spawn(move || report(&events, &done))
            .map_err(|e| AppError::Thread {
                what: "reporter",
                reason: e.to_string(),
            })?
    };
    let snapshots = Arc::new(ArrayQueue::new(1));
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let camera = {
        let (snapshots, events) = (snapshots.clone(), events.clone());
        let config = config.clone();
        std::thread::Builder::new()
            .name("world-camera".into())
            .spawn(move || {
                camera_loop(config, renderer, camera_config, snapshots, events, ready_tx)
            })
            .map_err(|e| AppError::Thread {
                what: "camera",
                reason: e.to_string(),
            })?
    };
    let stop_threads = |done: &AtomicBool| {
        // See `report`.
        apprentice_daemon::rt::request_stop();
        done.store(true, Ordering::Relaxed);
    };
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            stop_threads(&done);
            let _ = reporter.join();
            let _ = camera.join();
            return Err(e);
        }
        Err(_) => {
            stop_threads(&done);
            let _ = reporter.join();
            return Err(AppError::Thread {
                what: "camera",
                reason: "it ended before reporting its set-up".into(),
            });
        }
    }

    let motions: Vec<String> = cfg
        .obstacle
        .iter()
        .map(|o| format!("{} {:?} {} m/s", o.class, o.motion, o.speed_m_s).to_lowercase())
        .collect();
    eprintln!(
        "apprentice-sim-world: robot {}, {} obstacle(s) [{}], world {} Hz, camera {}x{} at {} Hz (noise {}), seed {}, prefix '{prefix}'",
        model.name,
        cfg.obstacle.len(),
        motions.join(", "),
        cfg.physics.rate_hz,
        cfg.camera.width_px,
        cfg.camera.height_px,
        cfg.camera.rate_hz,
        cfg.camera.noise_std,
        cfg.seed,
    );

    let mut clock = PeriodicClock::new(world_period_ns);
    let mut seq: u64 = 0;
    while !apprentice_daemon::rt::stop_requested() {
        let tick = clock.wait();
        if tick.skipped > 0 {
            events.emit(LoopEvent::WorldOverrun {
                skipped: tick.skipped,
            });
        }
        let mut newest = None;
        loop {
            match state_sub.receive() {
                Ok(Some(sample)) => newest = Some(*sample.payload()),
                Ok(None) => break,
                Err(_) => {
                    events.emit(LoopEvent::ReceiveFailed);
                    break;
                }
            }
        }
        let mut fresh_flange_m = None;
        if let Some(state) = newest {
            let ok =
                state.joint_count as usize == n_joints && state.q_rad.iter().all(|q| q.is_finite());
            if ok {
                let mut q = JointVector::zeros();
                for j in 0..n_joints.min(MAX_JOINTS) {
                    q[j] = state.q_rad[j];
                }
                body.place(&model, &q, &mut spheres);
                let p = spheres.flange_m();
                // The speed (moving or not) comes from successive joint
                // states' stamps; a duplicate or reordered one is not fresh.
                if world.set_body(&spheres, state.stamp_ns) {
                    fresh_flange_m = Some(p);
                }
            } else {
                events.emit(LoopEvent::BadJointState {
                    joint_count: state.joint_count,
                });
            }
        }
        judge.step(fresh_flange_m, &events);
        for _ in 0..1 + tick.skipped.min(MAX_CATCH_UP_STEPS) {
            world.step(dt_s);
        }
        seq += 1;
        let truth = world.truth(monotonic_ns(), seq);
        if truth_pub.send_copy(truth).is_err() {
            events.emit(LoopEvent::TruthSendFailed);
        }
        // Newest wins: the camera renders the latest snapshot.
        snapshots.force_push(truth);
    }

    let _ = camera.join();
    stop_threads(&done);
    let _ = reporter.join();
    tracing::info!(
        "stopping: {} collision(s), {} while moving, min separation {:.3} m ({:.3} m while moving), object {:?}",
        world.collisions(),
        world.contacts_while_moving(),
        world.min_separation_m(),
        world.min_separation_while_moving_m(),
        world.object_state()
    );
    Ok(())
}

fn main() -> ExitCode {
    // Bad arguments: clap prints usage and exits with code 2.
    let args: Args = apprentice_daemon::numeric::parse_args();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("apprentice-sim-world: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [x, y] if x.is_finite() && y.is_finite() => Ok([x, y]),
        _ => Err(format!("expected two finite numbers x,y, got {s:?}")),
    }
}
