//! `e2e`: latency from a camera frame's stamp to the first joint command that
//! reflects it, against the camera transport alone, in the same run.
//!
//! The bench starts the real release binaries, `apprentice-daemon`,
//! `apprentice-sim-servo` and `apprentice-sim-world`, on a private bus prefix
//! (`bench_e2e_<pid>_`), runs the pick-and-place task (`CommandKind::RunTask`,
//! what `apprentice demo pick-place` does) again and again until enough
//! samples are in, and measures with two receiver threads of its own (each
//! with its own iceoryx2 node, sleeping on the paired event service and
//! draining its subscriber when woken):
//!
//! - `e2e`: subscribes to `apprentice/joint_command`; for every new
//!   `JointCommand::source_frame_stamp_ns` (the stamp of the newest camera
//!   frame whose measurement reached the plan the command comes from) it
//!   records `monotonic now at receipt of the first command carrying it -
//!   stamp`. The path: sim-world camera -> daemon task thread (tracker,
//!   Kalman, MPC; frames are taken at the start of each 20 ms cycle; the
//!   scene's camera exposes `sync_lead_ms` before every other one) ->
//!   `TaskSetpoint` -> IK thread (next 4 ms cycle) -> `JointCommand`.
//! - `camera` (**baseline**): subscribes to `apprentice/camera/top` and
//!   records `now at receipt - CameraFrameHeader::stamp_ns` for every frame:
//!   the camera transport alone (render, publish, wake-up), the first leg of
//!   the e2e path; split by the header's stamps (`CameraFrameHeader/2`)
//!   into `camera_scene_age` (the world snapshot's age when the camera
//!   woke: the world runs at 200 Hz, so up to 5 ms),
//!   `camera_render` (wake-up to send) and `camera_delivery` (send, notify
//!   and this receiver's wake-up, to the frame in hand).
//!
//! Frames whose measurement never reached a command (superseded within one
//! task cycle, or no obstacle tracked) have no e2e sample.
//!
//! The children are started and reaped by [`apprentice_bench::procs`].

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use apprentice_bench::{
    BenchError, Figures, Out, SampleStats, fail, goal, procs, ratio, setup_rt_thread,
};
use apprentice_daemon::rt::{self, monotonic_ns};
use clap::Parser;
use iceoryx2::port::client::Client;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde_json::json;
use shm_schemas::services;
use shm_schemas::{
    CameraFrameHeader, CommandKind, CommandRequest, CommandResponse, DaemonMode, DaemonStatus,
    ErrorCode, JointCommand, MotionState,
};

type Svc = ipc::Service;

const DAEMON: &str = "apprentice-daemon";
const SERVO: &str = "apprentice-sim-servo";
const WORLD: &str = "apprentice-sim-world";
const BUILD_HINT: &str = "cargo build --release -p apprentice-daemon -p apprentice-sim-servo -p apprentice-sim-world -p apprentice-bench";

/// Camera frame stamp -> first joint command reflecting it, with the camera
/// transport alone as the baseline.
#[derive(Debug, Parser)]
#[command(name = "e2e")]
struct Args {
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
    /// Stop once this many e2e samples are in (the task is run again until then).
    #[arg(long, default_value_t = 500)]
    samples: usize,
    /// Give up collecting after this long, s (the figures so far are reported).
    #[arg(long, default_value_t = 240.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    timeout_s: f64,
    /// Obstacle motion of sim-world: line, sine, walk or adversarial.
    #[arg(long, default_value = "adversarial", value_parser = ["line", "sine", "walk", "adversarial"])]
    obstacle: String,
    /// Obstacle speed, m/s (0.1..=1.0).
    #[arg(long, default_value_t = 0.45, value_parser = apprentice_daemon::numeric::speed_m_s)]
    speed: f64,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// No SCHED_FIFO anywhere: daemon `--no-rt`, servo without priority,
    /// the bench's receivers SCHED_OTHER.
    #[arg(long)]
    no_rt: bool,
    /// SCHED_FIFO priority of the bench's two receiver threads (below the
    /// servo's 70 and the IK thread's 80).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo_priority: i32,
    /// The daemon's `ik_loop.stale_cycles` for the run (its default is 3):
    /// relaxed like CI and the rt tests, so the host's scheduling stalls do
    /// not keep cancelling the task (this bench is about latency, the
    /// safety layer is tested elsewhere).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..))]
    stale_cycles: u32,
    /// Directory of the release binaries (default: this executable's).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// The camera's trigger, passed to sim-world: task-cycle (the scene's
    /// default: locked to the task cycles) or free (its own clock, as
    /// before 2026-12-25).
    #[arg(long, value_parser = ["task-cycle", "free"])]
    camera_sync: Option<String>,
    /// The camera's rate, Hz, passed to sim-world (default: the scene's, 25).
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    camera_hz: Option<f64>,
}

fn main() {
    let args = Args::parse();
    if !(args.speed.is_finite() && (0.1..=1.0).contains(&args.speed)) {
        eprintln!("e2e: --speed {}: must be within 0.1..=1.0 m/s", args.speed);
        std::process::exit(2);
    }
    if args.samples == 0 {
        eprintln!("e2e: --samples must be at least 1");
        std::process::exit(2);
    }
    if let Err(e) = run(&args) {
        eprintln!("e2e: {e}");
        std::process::exit(1);
    }
}

// ---------------------------------------------------------------------------
// Child processes
// ---------------------------------------------------------------------------

/// Finds the three binaries; one error naming every missing one.
fn binaries(args: &Args) -> Result<[PathBuf; 3], BenchError> {
    let found = procs::find_binaries(args.bin_dir.as_deref(), &[DAEMON, SERVO, WORLD], BUILD_HINT)?;
    Ok([found[0].clone(), found[1].clone(), found[2].clone()])
}

// ---------------------------------------------------------------------------
// The bench's view of the daemon
// ---------------------------------------------------------------------------

struct DaemonView {
    _node: Node<Svc>,
    status: Subscriber<Svc, DaemonStatus, ()>,
    client: Client<Svc, CommandRequest, (), CommandResponse, ()>,
    latest: Option<DaemonStatus>,
    seq: u64,
}

impl DaemonView {
    fn open(config: &iceoryx2::config::Config) -> Result<Self, BenchError> {
        let node = services::node::<Svc>("bench-e2e-main", config)?;
        let status = services::status(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("status subscriber", e))?;
        let client = services::command(&node)?
            .client_builder()
            .create()
            .map_err(|e| fail("command client", e))?;
        Ok(Self {
            _node: node,
            status,
            client,
            latest: None,
            seq: 0,
        })
    }

    /// The newest status received so far.
    fn poll(&mut self) -> Option<DaemonStatus> {
        while let Ok(Some(s)) = self.status.receive() {
            self.latest = Some(*s);
        }
        self.latest
    }

    /// A status newer than `after_ns`, within `timeout`.
    fn status_after(&mut self, after_ns: u64, timeout: Duration) -> Option<DaemonStatus> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Some(s) = self.poll()
                && s.stamp_ns > after_ns
            {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    /// Sends `kind` and waits for the answer.
    fn request(&mut self, kind: CommandKind) -> Result<CommandResponse, BenchError> {
        self.seq += 1;
        let req = CommandRequest {
            stamp_ns: monotonic_ns(),
            seq: self.seq,
            kind: kind as u32,
            ..CommandRequest::default()
        };
        let pending = self
            .client
            .send_copy(req)
            .map_err(|e| fail("sending RunTask", e))?;
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            match pending.receive() {
                Ok(Some(r)) => return Ok(*r),
                Ok(None) => std::thread::sleep(Duration::from_millis(1)),
                Err(e) => return Err(fail("receiving the answer", e)),
            }
        }
        Err(BenchError(
            "the daemon did not answer RunTask within 5 s".into(),
        ))
    }
}

// ---------------------------------------------------------------------------
// Receivers
// ---------------------------------------------------------------------------

/// What a receiver thread collected.
#[derive(Debug, Default)]
struct Received {
    latencies_ns: Vec<u64>,
    /// Camera frames only, split by the header's stamps: the scene's age
    /// when the camera woke to render it, the rendering (wake to send), the
    /// delivery (send to this receiver awake and holding it), ns.
    stages_ns: [Vec<u64>; 3],
    /// Samples received (commands or frames).
    samples: u64,
    /// Gaps in the publisher's `seq` (samples lost to buffer overflow).
    seq_gaps: u64,
    fifo: bool,
    refused: Vec<String>,
}

/// Shared between the main thread and the receivers.
struct Flags {
    stop: AtomicBool,
    e2e_count: AtomicU64,
    frames: AtomicU64,
}

fn count_gap(last_seq: &mut Option<u64>, seq: u64, gaps: &mut u64) {
    if let Some(last) = *last_seq
        && seq > last + 1
    {
        *gaps += seq - last - 1;
    }
    *last_seq = Some(seq);
}

/// Joint commands: one sample per new `source_frame_stamp_ns`.
fn command_receiver(
    config: &iceoryx2::config::Config,
    flags: &Flags,
    rt: (bool, Vec<String>),
    capacity: usize,
) -> Result<Received, BenchError> {
    let node = services::node::<Svc>("bench-e2e-commands", config)?;
    let sub = services::joint_command(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| fail("joint_command subscriber", e))?;
    let listener = services::listener(
        &services::joint_command_event(&node)?,
        services::JOINT_COMMAND_EVENT,
    )?;
    let mut out = Received {
        latencies_ns: Vec::with_capacity(capacity),
        fifo: rt.0,
        refused: rt.1,
        ..Received::default()
    };
    let mut last_stamp = 0u64;
    let mut last_seq = None;
    // SYNC: Relaxed: a stop flag; the results travel through the join.
    while !flags.stop.load(Ordering::Relaxed) {
        listener
            .timed_wait(|_| {}, Duration::from_millis(100))
            .map_err(|e| fail("joint_command listener", e))?;
        loop {
            let cmd: JointCommand = match sub.receive() {
                Ok(Some(s)) => *s,
                Ok(None) => break,
                Err(e) => return Err(fail("joint_command receive", e)),
            };
            let now = monotonic_ns();
            out.samples += 1;
            count_gap(&mut last_seq, cmd.seq, &mut out.seq_gaps);
            let stamp = cmd.source_frame_stamp_ns;
            if stamp > last_stamp {
                last_stamp = stamp;
                out.latencies_ns.push(now.saturating_sub(stamp));
                // SYNC: Relaxed: a progress counter for the main thread.
                flags.e2e_count.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    Ok(out)
}

/// Camera frames: one sample per frame (the baseline).
fn camera_receiver(
    config: &iceoryx2::config::Config,
    flags: &Flags,
    rt: (bool, Vec<String>),
    capacity: usize,
) -> Result<Received, BenchError> {
    let node = services::node::<Svc>("bench-e2e-camera", config)?;
    let sub = services::camera_top(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| fail("camera subscriber", e))?;
    let listener = services::listener(
        &services::camera_top_event(&node)?,
        services::CAMERA_TOP_EVENT,
    )?;
    let mut out = Received {
        latencies_ns: Vec::with_capacity(capacity),
        fifo: rt.0,
        refused: rt.1,
        ..Received::default()
    };
    let mut last_seq = None;
    // SYNC: Relaxed, see `command_receiver`.
    while !flags.stop.load(Ordering::Relaxed) {
        listener
            .timed_wait(|_| {}, Duration::from_millis(100))
            .map_err(|e| fail("camera listener", e))?;
        loop {
            let header: CameraFrameHeader = match sub.receive() {
                Ok(Some(s)) => *s.user_header(),
                Ok(None) => break,
                Err(e) => return Err(fail("camera receive", e)),
            };
            let now = monotonic_ns();
            out.samples += 1;
            count_gap(&mut last_seq, header.seq, &mut out.seq_gaps);
            out.latencies_ns.push(now.saturating_sub(header.stamp_ns));
            let (start, sent) = (header.render_start_ns, header.publish_ns);
            if start >= header.stamp_ns && sent >= start && now >= sent {
                out.stages_ns[0].push(start - header.stamp_ns);
                out.stages_ns[1].push(sent - start);
                out.stages_ns[2].push(now - sent);
            }
            // SYNC: Relaxed: a progress counter for the main thread.
            flags.frames.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok(out)
}

type ReceiverFn = fn(
    &iceoryx2::config::Config,
    &Flags,
    (bool, Vec<String>),
    usize,
) -> Result<Received, BenchError>;

fn spawn_receiver(
    name: &'static str,
    f: ReceiverFn,
    args: &Args,
    prefix: &str,
    flags: &Arc<Flags>,
    capacity: usize,
) -> Result<std::thread::JoinHandle<Result<Received, BenchError>>, BenchError> {
    let (no_rt, priority) = (args.no_rt, args.fifo_priority);
    let (prefix, flags) = (prefix.to_owned(), flags.clone());
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            // Ports are not Send: everything is created on this thread.
            let rt = if no_rt {
                (false, Vec::new())
            } else {
                let r = setup_rt_thread(Some(priority), None);
                (r.fifo, r.refused)
            };
            let config = services::bus_config(Some(&prefix))?;
            let result = f(&config, &flags, rt, capacity);
            if result.is_err() {
                // SYNC: Relaxed, see `command_receiver`.
                flags.stop.store(true, Ordering::Relaxed);
            }
            result
        })
        .map_err(|e| fail(&format!("starting the {name} thread"), e))
}

// ---------------------------------------------------------------------------
// The run
// ---------------------------------------------------------------------------

#[derive(Debug, Default)]
struct TaskTally {
    started: u64,
    arrived: u64,
    failed: u64,
    refused: u64,
}

/// Runs tasks until `target` e2e samples, the timeout or a stop signal.
fn drive_tasks(
    args: &Args,
    view: &mut DaemonView,
    children: &mut procs::Children,
    flags: &Flags,
    stop_signal: &AtomicBool,
    out: &Out,
) -> Result<TaskTally, BenchError> {
    let mut tally = TaskTally::default();
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(args.timeout_s);
    let done = |flags: &Flags| {
        // SYNC: Relaxed: progress counters and flags, polled.
        flags.e2e_count.load(Ordering::Relaxed) as usize >= args.samples
            || flags.stop.load(Ordering::Relaxed)
            || stop_signal.load(Ordering::Relaxed)
    };
    while !done(flags) && start.elapsed() < timeout {
        children.check_alive()?;
        let r = view.request(CommandKind::RunTask)?;
        let code = ErrorCode::from_u32(r.error).unwrap_or(ErrorCode::Internal);
        if code != ErrorCode::Ok {
            // E.g. a fault hold after a scheduling stall: it clears by itself.
            tally.refused += 1;
            if tally.refused > 20 {
                return Err(BenchError(format!(
                    "the daemon refused RunTask 20 times (last: {})",
                    code.name()
                )));
            }
            std::thread::sleep(Duration::from_millis(500));
            continue;
        }
        tally.started += 1;
        out.say(format!(
            "  task {} (motion {}) started; {} e2e samples so far",
            tally.started,
            r.motion_id,
            // SYNC: Relaxed: a progress counter.
            flags.e2e_count.load(Ordering::Relaxed)
        ));
        let mut last = 0;
        loop {
            // Done first: after Ctrl-C the children (same process group)
            // stop too, which is not an error.
            if done(flags) || start.elapsed() >= timeout {
                return Ok(tally);
            }
            children.check_alive()?;
            let Some(s) = view.status_after(last, Duration::from_secs(3)) else {
                return Err(BenchError(
                    "no daemon status for 3 s while the task ran".into(),
                ));
            };
            last = s.stamp_ns;
            if s.motion_id != r.motion_id {
                continue;
            }
            match MotionState::from_u32(s.motion_state) {
                Some(MotionState::Arrived) => {
                    tally.arrived += 1;
                    break;
                }
                Some(MotionState::Failed) => {
                    tally.failed += 1;
                    out.say(format!(
                        "  task {} failed ({}); starting another",
                        tally.started,
                        ErrorCode::from_u32(s.motion_error).map_or("unknown", ErrorCode::name)
                    ));
                    std::thread::sleep(Duration::from_millis(300));
                    break;
                }
                _ => {}
            }
        }
    }
    Ok(tally)
}

fn run(args: &Args) -> Result<(), BenchError> {
    let out = Out {
        json_only: args.json,
    };
    let paths = binaries(args)?;
    let stop_signal = rt::install_stop_signals().map_err(|e| fail("signal handlers", e))?;
    let prefix = format!("bench_e2e_{}_", std::process::id());
    let config = services::bus_config(Some(&prefix))?;
    let mut view = DaemonView::open(&config)?;
    let flags = Arc::new(Flags {
        stop: AtomicBool::new(false),
        e2e_count: AtomicU64::new(0),
        frames: AtomicU64::new(0),
    });
    // Capacity: generous for the timeout (one frame per 33 ms).
    let capacity = ((args.timeout_s + 60.0) * 40.0) as usize;
    let commands = spawn_receiver(
        "bench-e2e-commands",
        command_receiver,
        args,
        &prefix,
        &flags,
        capacity,
    )?;
    let camera = spawn_receiver(
        "bench-e2e-camera",
        camera_receiver,
        args,
        &prefix,
        &flags,
        capacity,
    )?;
    let stop_receivers = |flags: &Flags| {
        // SYNC: Relaxed, see `command_receiver`.
        flags.stop.store(true, Ordering::Relaxed);
    };

    let mut children = procs::Children::new("e2e", &prefix);
    let p = |s: &str| s.to_owned();
    let config_file = procs::relaxed_daemon_config(&prefix, args.stale_cycles)?;
    let daemon_config = config_file.0.clone();
    let mut servo_args = vec![p("--bus-prefix"), prefix.clone()];
    let mut daemon_args = servo_args.clone();
    daemon_args.extend([p("--config"), daemon_config.display().to_string()]);
    if args.no_rt {
        daemon_args.push(p("--no-rt"));
    } else {
        // As `apprentice up`: the servo between the IK thread (80) and the
        // task thread (40), on the IK thread's CPU.
        servo_args.extend([p("--fifo-priority"), p("70"), p("--cpu-affinity"), p("1")]);
    }
    let mut world_args = vec![
        p("--bus-prefix"),
        prefix.clone(),
        p("--obstacle"),
        args.obstacle.clone(),
        p("--speed"),
        args.speed.to_string(),
        p("--seed"),
        args.seed.to_string(),
    ];
    if let Some(sync) = &args.camera_sync {
        world_args.extend([p("--camera-sync"), sync.clone()]);
    }
    if let Some(hz) = args.camera_hz {
        world_args.extend([p("--camera-hz"), hz.to_string()]);
    }
    out.say(format!(
        "e2e: starting {DAEMON}, {SERVO} and {WORLD} from {} on bus prefix '{prefix}'",
        paths[0]
            .parent()
            .map_or(String::new(), |d| d.display().to_string())
    ));
    let result = (|| -> Result<(TaskTally, Option<DaemonStatus>, f64), BenchError> {
        children.spawn(DAEMON, &paths[0], &daemon_args)?;
        children.spawn(SERVO, &paths[1], &servo_args)?;
        children.spawn(WORLD, &paths[2], &world_args)?;
        // Ready: a status past Starting, and camera frames arriving.
        let t0 = Instant::now();
        loop {
            children.check_alive().map_err(|e| {
                match procs::staleness_note(&paths, BUILD_HINT) {
                    Some(note) => BenchError(format!("{e}\nnote: {note}")),
                    None => e,
                }
            })?;
            let ready = view.poll().is_some_and(|s| {
                DaemonMode::from_u32(s.mode).is_some_and(|m| m != DaemonMode::Starting)
            });
            // SYNC: Relaxed: a progress counter.
            if ready && flags.frames.load(Ordering::Relaxed) > 0 {
                break;
            }
            if t0.elapsed() > Duration::from_secs(20) {
                return Err(BenchError(format!(
                    "the stack did not come up within 20 s (daemon status: {}, camera frames: {}){}",
                    if ready { "ready" } else { "none or starting" },
                    flags.frames.load(Ordering::Relaxed),
                    procs::staleness_note(&paths, BUILD_HINT)
                        .map_or(String::new(), |n| format!("; {n}"))
                )));
            }
            // SYNC: Relaxed, see `command_receiver`.
            if flags.stop.load(Ordering::Relaxed) {
                return Err(BenchError("a receiver thread failed".into()));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        out.say(format!(
            "up in {:.1} s; running pick-and-place (obstacle '{}' at {} m/s, seed {}) until {} e2e samples",
            t0.elapsed().as_secs_f64(),
            args.obstacle,
            args.speed,
            args.seed,
            args.samples
        ));
        let t_run = Instant::now();
        let tally = drive_tasks(args, &mut view, &mut children, &flags, stop_signal, &out)?;
        let end = view.status_after(0, Duration::from_secs(1));
        Ok((tally, end, t_run.elapsed().as_secs_f64()))
    })();
    stop_receivers(&flags);
    let joined = |name: &str, h: std::thread::JoinHandle<Result<Received, BenchError>>| {
        h.join()
            .map_err(|_| BenchError(format!("the {name} thread panicked")))?
    };
    let commands = joined("command receiver", commands);
    let camera = joined("camera receiver", camera);
    drop(view);
    let ended = children.stop();
    let clean = ended.iter().all(|(_, s)| s.is_some_and(|s| s.success()));
    let (tally, end, run_s) = result?;
    let (commands, camera) = (commands?, camera?);
    if commands.latencies_ns.is_empty() {
        return Err(BenchError(format!(
            "no joint command carried a camera stamp ({} commands, {} frames, {} task(s) started): is a task pipeline running and an obstacle in view?",
            commands.samples, camera.samples, tally.started
        )));
    }

    let e2e = SampleStats::of(&commands.latencies_ns);
    let cam = SampleStats::of(&camera.latencies_ns);
    out.say(format!(
        "{} tasks started ({} arrived, {} failed, {} RunTask refused), {:.1} s; {} joint commands, {} camera frames",
        tally.started,
        tally.arrived,
        tally.failed,
        tally.refused,
        run_s,
        commands.samples,
        camera.samples
    ));
    out.say(e2e.line("e2e (frame -> command)"));
    out.say(cam.line("camera (baseline)"));
    let stages: Vec<(&str, SampleStats)> = ["scene_age", "render", "delivery"]
        .into_iter()
        .zip(camera.stages_ns.iter().map(|v| SampleStats::of(v)))
        .collect();
    for (name, st) in &stages {
        out.say(st.line(&format!("  camera {name}")));
    }
    out.say(format!(
        "ratio e2e / camera: p50 {:?}  p99 {:?}  max {:?}  mean {:?}",
        ratio(e2e.p50_ns, cam.p50_ns),
        ratio(e2e.p99_ns, cam.p99_ns),
        ratio(e2e.max_ns, cam.max_ns),
        ratio(e2e.mean_ns as u64, cam.mean_ns as u64)
    ));
    if !commands.refused.is_empty() {
        out.say(format!(
            "receiver RT set-up refused: {}",
            commands.refused.join("; ")
        ));
    }

    let mut f = Figures::new("e2e");
    f.stats("e2e", &e2e);
    f.stats("camera", &cam);
    for (name, st) in &stages {
        f.stats(&format!("camera_{name}"), st);
    }
    f.set("ratio_e2e_to_camera_p50", ratio(e2e.p50_ns, cam.p50_ns));
    f.set("ratio_e2e_to_camera_p99", ratio(e2e.p99_ns, cam.p99_ns));
    f.set("ratio_e2e_to_camera_max", ratio(e2e.max_ns, cam.max_ns));
    f.set(
        "ratio_e2e_to_camera_mean",
        ratio(e2e.mean_ns as u64, cam.mean_ns as u64),
    );
    // The goals of docs/BENCHMARKS.md (issue 20), quiet host.
    f.set("goal_e2e_p50_le_12ms", goal(e2e.p50_ns <= 12_000_000));
    f.set("goal_e2e_p99_le_26ms", goal(e2e.p99_ns <= 26_000_000));
    // The transport is the shared-memory hop (send, notify, wake-up); the
    // rest of the camera leg is the simulated sensor (scene age, render).
    let delivery = stages
        .iter()
        .find(|(name, _)| *name == "delivery")
        .map_or(u64::MAX, |(_, st)| st.p50_ns);
    f.set(
        "goal_camera_transport_p50_le_1ms",
        goal(delivery <= 1_000_000),
    );
    f.set(
        "camera_sync",
        args.camera_sync
            .clone()
            .unwrap_or_else(|| "scene default".into()),
    );
    f.set("camera_hz", args.camera_hz);
    f.set("target_samples", args.samples as u64);
    f.set("joint_commands", commands.samples);
    f.set("joint_command_seq_gaps", commands.seq_gaps);
    f.set("camera_frames", camera.samples);
    f.set("camera_seq_gaps", camera.seq_gaps);
    f.set("tasks_started", tally.started);
    f.set("tasks_arrived", tally.arrived);
    f.set("tasks_failed", tally.failed);
    f.set("run_task_refused", tally.refused);
    f.set("run_s", (run_s * 1e3).round() / 1e3);
    f.set("obstacle", args.obstacle.clone());
    f.set("speed_m_s", args.speed);
    f.set("seed", args.seed);
    f.set("rt", !args.no_rt);
    f.set("stale_cycles", args.stale_cycles);
    f.set("receiver_fifo", commands.fifo && camera.fifo);
    f.set("receiver_fifo_priority", args.fifo_priority);
    if let Some(s) = &end {
        f.set(
            "daemon",
            json!({
                "ik_cycles": s.ik_cycles,
                "ik_overruns": s.ik_overruns,
                "ik_rt": s.safety_flags & shm_schemas::safety_flags::NO_RT_PRIORITY == 0,
                "task_cycles": s.task_cycles,
                "task_overruns": s.task_overruns,
                "task_compute_p50_us": s.task_compute.p50_ns as f64 / 1e3,
                "task_compute_p99_us": s.task_compute.p99_ns as f64 / 1e3,
                "task_compute_max_us": s.task_compute.max_ns as f64 / 1e3,
                "ik_step_allocations": s.ik_step_allocations,
            }),
        );
    }
    f.set("clean_shutdown", clean);
    f.host();
    out.finish(&f);
    if !clean {
        return Err(BenchError(
            "a child process did not shut down cleanly (see above)".into(),
        ));
    }
    Ok(())
}
