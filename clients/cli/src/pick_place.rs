//! `apprentice demo pick-place`: daemon, sim-servo and sim-world; the task
//! loop picks the object and places it in the goal box while a scripted
//! person moves an obstacle through the workspace. The summary comes from the
//! simulator's ground truth (evaluation only) and the daemon's status.
//!
//! The task starts once the sim-world publishes (its camera frames are what
//! the task plans on). A run succeeds when the object is placed, the task
//! arrived and no contact happened while the robot moved
//! (`contacts_while_moving`, the sim-world's count); contacts at standstill
//! (`collisions - contacts_while_moving`: an obstacle pushed into the
//! standing robot) are allowed under speed-and-separation monitoring and
//! reported apart. A run that is not a success says why (`reason`: the
//! process that exited, the daemon's motion error, the timeout, the object
//! not placed, the contacts while moving, an unclean shutdown); one that
//! could not start prints `started: false` with its reason in `--json`.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde_json::json;
use shm_schemas::{CommandKind, CommandRequest, DaemonMode, ErrorCode, MotionState, world_flags};

use crate::client::{ClientError, DaemonClient, TruthReader};
use crate::supervise::{Stack, UpOptions};
use crate::{AnyError, status_json};

/// What to run.
#[derive(Debug, Clone)]
pub struct PickPlaceOptions {
    /// Obstacle motion: line, sine, walk, adversarial.
    pub obstacle: String,
    /// Obstacle speed, m/s.
    pub speed_m_s: f64,
    /// Scene seed.
    pub seed: u64,
    /// Give up after this long, s.
    pub timeout_s: f64,
    /// CSV trace file (`--trace`).
    pub trace: Option<std::path::PathBuf>,
    /// MCAP recording of the run (`--record`).
    pub record: Option<std::path::PathBuf>,
    /// The sim-world's `--keep-clear`, m (None: the scene's).
    pub keep_clear_m: Option<f64>,
}

/// Runs the demo; `prefix` None uses a private prefix for this run.
pub fn run(
    prefix: Option<&str>,
    up: &UpOptions,
    opts: &PickPlaceOptions,
    json_out: bool,
) -> Result<ExitCode, AnyError> {
    if !["line", "sine", "walk", "adversarial"].contains(&opts.obstacle.as_str()) {
        return Err(format!(
            "--obstacle {}: expected one of line, sine, walk, adversarial",
            opts.obstacle
        )
        .into());
    }
    if !(opts.speed_m_s.is_finite() && (0.1..=2.0).contains(&opts.speed_m_s)) {
        return Err(format!("--speed {}: must be within 0.1..=2.0 m/s", opts.speed_m_s).into());
    }
    if let Some(m) = opts.keep_clear_m
        && !(m.is_finite() && (0.0..=0.5).contains(&m))
    {
        return Err(format!("--keep-clear {m}: must be within 0..=0.5 m").into());
    }
    // Created before anything starts, so a bad path costs nothing.
    let mut trace = match &opts.trace {
        Some(path) => Some(Trace::create(path)?),
        None => None,
    };
    if let Some(path) = &opts.record {
        crate::record::check_writable(path)?;
    }
    let mut up = up.clone();
    if prefix.is_none() && std::env::var(shm_schemas::services::PREFIX_ENV).is_err() {
        up.prefix = Some(format!("apprentice_pick_{}_", std::process::id()));
    }
    up.world_args = Some(vec![
        "--obstacle".into(),
        opts.obstacle.clone(),
        "--speed".into(),
        opts.speed_m_s.to_string(),
        "--seed".into(),
        opts.seed.to_string(),
    ]);
    if let (Some(m), Some(args)) = (opts.keep_clear_m, up.world_args.as_mut()) {
        args.extend(["--keep-clear".into(), m.to_string()]);
    }
    let say = |s: &str| {
        if !json_out {
            println!("{s}");
        }
    };
    // Started before the stack, creating every service, so it records
    // every sample from the daemon's first cycle (what `apprentice replay
    // --reexecute` needs).
    let recording = match &opts.record {
        Some(path) => {
            let prefix = crate::client::effective_prefix(up.prefix.as_deref());
            Some(crate::record::RunRecording::start_first(
                &prefix,
                path,
                &up,
                &[
                    ("scene", opts.seed.to_string()),
                    ("obstacle", opts.obstacle.clone()),
                    ("obstacle_speed_m_s", opts.speed_m_s.to_string()),
                    (
                        "keep_clear_m",
                        opts.keep_clear_m
                            .map_or_else(|| "scene".into(), |m| m.to_string()),
                    ),
                ],
            )?)
        }
        None => None,
    };
    say("starting apprentice-daemon, apprentice-sim-servo and apprentice-sim-world ...");
    let t_start = Instant::now();
    let (mut stack, mut client, mut truth) = match start_stack(&up) {
        Ok(s) => s,
        Err(reason) => {
            if let Some(t) = trace.as_mut() {
                let _ = t.finish();
            }
            let _ = recording.map(crate::record::RunRecording::stop);
            return not_started(opts, &reason, t_start, json_out);
        }
    };
    if let Some(t) = trace.as_mut() {
        t.start(&stack.prefix);
    }
    say(&format!(
        "running pick-and-place, obstacle '{}' at {} m/s (seed {})",
        opts.obstacle, opts.speed_m_s, opts.seed
    ));
    let started = Instant::now();
    let req = CommandRequest {
        kind: CommandKind::RunTask as u32,
        ..CommandRequest::default()
    };
    let outcome = client
        .request(req, Duration::from_secs(5))
        .map_err(TaskError::Client)
        .and_then(|r| wait_task(&mut client, &mut truth, &mut stack, r.motion_id, opts));
    let task_s = started.elapsed().as_secs_f64();
    // A child that died is the reason whatever the client saw (a daemon
    // gone is "no status" to it).
    let exited = stack.exited_child();
    let traced = match trace.as_mut() {
        Some(t) => Some(t.finish()?),
        None => None,
    };
    let end = client.status(Duration::from_secs(2)).ok();
    let w = truth.poll();
    drop(truth);
    drop(client);
    let recorded = recording.map(crate::record::RunRecording::stop);
    let ended = stack.stop();
    let clean = ended.iter().all(|(_, s)| s.is_some_and(|s| s.success()));
    let placed = w.is_some_and(|w| w.flags & world_flags::PLACED != 0);
    let collisions = w.map_or(0, |w| w.collisions);
    let moving_contacts = w.map_or(0, |w| w.contacts_while_moving);
    let standstill_contacts = collisions.saturating_sub(moving_contacts);
    let min_sep = w.map_or(f64::NAN, |w| w.min_separation_m);
    let min_sep_moving = w.map_or(f64::NAN, |w| w.min_separation_while_moving_m);
    let (task_ok, error, error_code) = match &outcome {
        Ok(()) => (true, None, None),
        Err(e) => (false, Some(e.to_string()), e.code_name()),
    };
    // Under speed-and-separation monitoring a contact at standstill (the
    // obstacle pushed into the standing robot) is allowed; one while the
    // robot moves is not.
    let success = placed && moving_contacts == 0 && task_ok;
    let reason = failure_reason(&FailureFacts {
        outcome: &outcome,
        exited,
        task_s,
        opts,
        end: end.as_ref(),
        truth: w.is_some(),
        object_flags: w.map_or(0, |w| w.flags),
        placed,
        moving_contacts,
        ended: &ended,
        clean,
    });
    if json_out {
        // The daemon's separation stops over the whole run (its counters
        // start with the daemon).
        let ssm_stops = end.as_ref().map(|s| s.ssm_stops);
        let ssm_stop_s = end
            .as_ref()
            .map(|s| s.ssm_stop_cycles as f64 * s.ik_period_ns as f64 * 1e-9);
        println!(
            "{}",
            json!({
                "ok": success && clean,
                "started": true,
                "placed": placed,
                "reason": reason,
                "collisions": collisions,
                "contacts_while_moving": moving_contacts,
                "contacts_at_standstill": standstill_contacts,
                // Infinite (never moved) and NaN (no truth) are null.
                "min_separation_m": min_sep,
                "min_separation_while_moving_m": min_sep_moving,
                "task_finished": task_ok,
                // From the move request to arrival or failure.
                "task_time_s": task_s,
                "ssm_protective_stops": ssm_stops,
                "ssm_protective_stop_s": ssm_stop_s,
                "error": error,
                "error_code": error_code,
                "exited": exited.map(|(name, _)| name),
                "duration_s": started.elapsed().as_secs_f64(),
                "obstacle": opts.obstacle,
                "speed_m_s": opts.speed_m_s,
                "seed": opts.seed,
                "clean_shutdown": clean,
                "trace_rows": traced,
                "status": end.as_ref().map(status_json),
                "recording": recorded,
            })
        );
    } else {
        println!("summary:");
        println!(
            "  object placed: {}   contacts while moving: {}   contacts at standstill: {} (collisions {})",
            if placed { "yes" } else { "NO" },
            moving_contacts,
            standstill_contacts,
            collisions
        );
        println!(
            "  min separation flange-obstacle: {} overall, {} while moving",
            mm(min_sep),
            mm(min_sep_moving)
        );
        if let Some(e) = &error {
            println!("  task: {e}");
        }
        if let Some(r) = &reason {
            println!("  reason: {r}");
        }
        if let Some(s) = &end {
            println!(
                "  IK loop   {:.1} Hz, compute p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us, {} overruns",
                s.ik_rate_hz,
                s.ik_compute.p50_ns as f64 / 1e3,
                s.ik_compute.p99_ns as f64 / 1e3,
                s.ik_compute.p999_ns as f64 / 1e3,
                s.ik_overruns
            );
            println!(
                "  task loop {} cycles, compute p50 {:.1} us  p99 {:.1} us  max {:.1} us, {} overruns",
                s.task_cycles,
                s.task_compute.p50_ns as f64 / 1e3,
                s.task_compute.p99_ns as f64 / 1e3,
                s.task_compute.max_ns as f64 / 1e3,
                s.task_overruns
            );
            println!(
                "  separation monitor: {} stops ({:.1} s stopped), {:.1} s slowed; task {:.1} s",
                s.ssm_stops,
                s.ssm_stop_cycles as f64 * s.ik_period_ns as f64 * 1e-9,
                s.ssm_scaled_cycles as f64 * s.ik_period_ns as f64 * 1e-9,
                task_s
            );
        }
        if let (Some(n), Some(t)) = (traced, &opts.trace) {
            println!("  trace: {n} rows in {}", t.display());
        }
        if let Some(r) = &recorded {
            println!("  {}", crate::record::summary_line(r));
        }
        println!("  shutdown {}", if clean { "clean" } else { "NOT clean" });
    }
    Ok(if success && clean {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// A separation for the text summary: mm, or why there is none.
fn mm(m: f64) -> String {
    if m.is_nan() {
        "- (no ground truth)".into()
    } else if m == f64::INFINITY {
        "- (never moved)".into()
    } else {
        format!("{:.1} mm", m * 1e3)
    }
}

/// Ground-truth samples the sim-world must have published before the task
/// starts (0.1 s at its 200 Hz), as the rt tests wait: a task plans only on
/// fresh camera frames, so one started before the world renders stops at
/// once with `perception_stale`.
const WORLD_SAMPLES_BEFORE_TASK: u64 = 20;

/// How long the sim-world may take to publish them.
const WORLD_START_TIMEOUT: Duration = Duration::from_secs(10);

/// Starts the stack, connects, and waits for the sim-world to publish; the
/// error is the reason the run could not start.
fn start_stack(up: &UpOptions) -> Result<(Stack, DaemonClient, TruthReader), String> {
    let mut stack = Stack::start(up).map_err(|e| format!("the stack did not start: {e}"))?;
    let client = DaemonClient::connect(Some(&stack.prefix))
        .map_err(|e| format!("cannot reach the daemon: {e}"))?;
    let mut truth = TruthReader::connect(&stack.prefix)
        .map_err(|e| format!("cannot read the sim-world's ground truth: {e}"))?;
    let t0 = Instant::now();
    loop {
        if let Some((name, status)) = stack.exited_child() {
            return Err(format!(
                "{name} exited before the task started ({status}){}",
                stack.said(name)
            ));
        }
        if truth
            .poll()
            .is_some_and(|w| w.seq >= WORLD_SAMPLES_BEFORE_TASK)
        {
            return Ok((stack, client, truth));
        }
        if t0.elapsed() > WORLD_START_TIMEOUT {
            return Err(format!(
                "apprentice-sim-world published no ground truth within {} s",
                WORLD_START_TIMEOUT.as_secs()
            ));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The run could not start: the same keys as a run's (`started` false,
/// `reason` why); the exit code is 1.
fn not_started(
    opts: &PickPlaceOptions,
    reason: &str,
    t_start: Instant,
    json_out: bool,
) -> Result<ExitCode, AnyError> {
    if json_out {
        println!(
            "{}",
            json!({
                "ok": false,
                "started": false,
                "placed": false,
                "reason": reason,
                "collisions": null,
                "contacts_while_moving": null,
                "contacts_at_standstill": null,
                "min_separation_m": null,
                "min_separation_while_moving_m": null,
                "task_finished": false,
                "task_time_s": null,
                "ssm_protective_stops": null,
                "ssm_protective_stop_s": null,
                "error": reason,
                "error_code": null,
                "exited": null,
                "duration_s": t_start.elapsed().as_secs_f64(),
                "obstacle": opts.obstacle,
                "speed_m_s": opts.speed_m_s,
                "seed": opts.seed,
                "clean_shutdown": null,
                "trace_rows": null,
                "status": null,
                "recording": null,
            })
        );
        eprintln!("apprentice: error: {reason}");
        Ok(ExitCode::from(1))
    } else {
        Err(reason.into())
    }
}

/// How the task ended, if not by arriving.
#[derive(Debug)]
enum TaskError {
    /// The daemon refused it, stopped it, went silent, or it timed out.
    Client(ClientError),
    /// A process of the stack exited during the task.
    Exited {
        name: &'static str,
        status: std::process::ExitStatus,
    },
}

impl std::fmt::Display for TaskError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Client(e) => e.fmt(f),
            Self::Exited { name, status } => write!(f, "{name} exited during the task ({status})"),
        }
    }
}

impl TaskError {
    /// The daemon's error code name, if it gave one.
    fn code_name(&self) -> Option<&'static str> {
        match self {
            Self::Client(ClientError::MotionFailed { code, .. })
            | Self::Client(ClientError::Refused { code, .. }) => Some(code.name()),
            _ => None,
        }
    }
}

/// What explains a run's outcome.
struct FailureFacts<'a> {
    outcome: &'a Result<(), TaskError>,
    /// A child found exited when the task ended.
    exited: Option<(&'static str, std::process::ExitStatus)>,
    /// From the task request to its end, s.
    task_s: f64,
    opts: &'a PickPlaceOptions,
    /// The daemon's status after the task.
    end: Option<&'a shm_schemas::DaemonStatus>,
    truth: bool,
    object_flags: u32,
    placed: bool,
    moving_contacts: u32,
    ended: &'a [(&'static str, Option<std::process::ExitStatus>)],
    clean: bool,
}

/// Why a run is not a success (`None` when it is): the first of the task's
/// end (a process exited, the daemon's motion error, a refusal, the
/// timeout), the object not placed, contacts while moving, an unclean
/// shutdown.
fn failure_reason(f: &FailureFacts) -> Option<String> {
    let after = format!("after {:.1} s", f.task_s);
    if let Some((name, status)) = f.exited {
        return Some(format!("{name} exited during the task {after} ({status})"));
    }
    match f.outcome {
        Err(TaskError::Exited { name, status }) => {
            return Some(format!("{name} exited during the task {after} ({status})"));
        }
        Err(TaskError::Client(ClientError::MotionFailed { code, status, .. })) => {
            return Some(format!(
                "the daemon stopped the task {after}: {}{}{}",
                code.name(),
                motion_error_hint(*code),
                daemon_state(Some(status))
            ));
        }
        Err(TaskError::Client(e @ ClientError::Refused { .. })) => {
            return Some(format!("{e}{}", daemon_state(f.end)));
        }
        Err(TaskError::Client(ClientError::Timeout { .. })) => {
            return Some(format!(
                "the task did not finish within the {} s timeout (--timeout){}",
                f.opts.timeout_s,
                daemon_state(f.end)
            ));
        }
        Err(TaskError::Client(e)) => {
            return Some(format!("the daemon stopped answering {after}: {e}"));
        }
        Ok(()) => {}
    }
    if !f.truth {
        return Some("no ground truth from apprentice-sim-world".into());
    }
    if !f.placed {
        let state = if f.object_flags & world_flags::GRASPED != 0 {
            "still in the gripper"
        } else if f.object_flags & world_flags::DROPPED != 0 {
            "dropped"
        } else {
            "never grasped"
        };
        return Some(format!(
            "the task finished {after} without placing the object ({state}){}",
            daemon_state(f.end)
        ));
    }
    if f.moving_contacts > 0 {
        return Some(format!(
            "{} contact(s) while the robot moved",
            f.moving_contacts
        ));
    }
    if !f.clean {
        let how: Vec<String> = f
            .ended
            .iter()
            .filter(|(_, s)| !s.is_some_and(|s| s.success()))
            .map(|(name, s)| match s {
                Some(s) => format!("{name} {s}"),
                None => format!("{name} not reaped"),
            })
            .collect();
        return Some(format!("unclean shutdown: {}", how.join(", ")));
    }
    None
}

/// The daemon's mode and safety flags, for a reason: `; the daemon: mode
/// hold, safety flags [..]`, or nothing without a status.
fn daemon_state(s: Option<&shm_schemas::DaemonStatus>) -> String {
    s.map_or(String::new(), |s| {
        // A stale joint state leaves a fault hold for a hold, which refuses
        // motions until `resume`: say so, or "on_hold" has no cause.
        let stale = if s.stale_events > 0 {
            format!(
                ", joint state stale {} times (a host stall? see `--config` with a larger stale_cycles and [simulation] relaxed = true in the README)",
                s.stale_events
            )
        } else {
            String::new()
        };
        format!(
            "; the daemon: mode {}, safety flags [{}]{stale}",
            DaemonMode::from_u32(s.mode).map_or("unknown", DaemonMode::name),
            crate::monitor::safety_names(s.safety_flags).join(", ")
        )
    })
}

/// What a motion error means for this demo, after its name.
fn motion_error_hint(code: ErrorCode) -> &'static str {
    match code {
        ErrorCode::PerceptionStale => {
            ", no fresh camera frame from apprentice-sim-world reached the task loop"
        }
        ErrorCode::JointStateStale => {
            ", the servo's joint state arrived late (a host stall? see `--config` with a larger stale_cycles and [simulation] relaxed = true in the README)"
        }
        ErrorCode::FollowingError => ", the servo did not follow the commands",
        ErrorCode::CommandRejected => ", an IK output failed validation",
        ErrorCode::Cancelled => ", cancelled by a hold, an e-stop or a newer motion",
        _ => "",
    }
}

fn wait_task(
    client: &mut DaemonClient,
    truth: &mut TruthReader,
    stack: &mut Stack,
    motion_id: u64,
    opts: &PickPlaceOptions,
) -> Result<(), TaskError> {
    let start = Instant::now();
    let mut last_stamp = 0;
    // stderr: the JSON summary on stdout stays one object.
    let progress = apprentice_daemon::progress::Progress::new("pick-and-place", None);
    loop {
        truth.poll();
        if let Some((name, status)) = stack.exited_child() {
            return Err(TaskError::Exited { name, status });
        }
        let s = client
            .status_after(last_stamp, Duration::from_secs(2))
            .map_err(TaskError::Client)?;
        last_stamp = s.stamp_ns;
        progress.set_message(task_progress_text(&s, motion_id));
        if s.motion_id == motion_id {
            match MotionState::from_u32(s.motion_state) {
                Some(MotionState::Arrived) => return Ok(()),
                Some(MotionState::Failed) => {
                    return Err(TaskError::Client(ClientError::MotionFailed {
                        motion_id,
                        code: ErrorCode::from_u32(s.motion_error).unwrap_or(ErrorCode::Internal),
                        status: Box::new(s),
                    }));
                }
                _ => {}
            }
        }
        if start.elapsed().as_secs_f64() > opts.timeout_s {
            return Err(TaskError::Client(ClientError::Timeout {
                motion_id,
                timeout_s: opts.timeout_s,
            }));
        }
    }
}

/// What the progress line says of the task: its state and the separation
/// monitor's view.
fn task_progress_text(s: &shm_schemas::DaemonStatus, motion_id: u64) -> String {
    let state = if s.motion_id == motion_id {
        match MotionState::from_u32(s.motion_state) {
            Some(MotionState::Moving) => "moving",
            Some(MotionState::Arrived) => "arrived",
            Some(MotionState::Failed) => "failed",
            _ => "planning",
        }
    } else {
        "starting"
    };
    let sep = if s.ssm_separation_m.is_finite() {
        format!(
            ", separation {:.0} mm, speed x{:.2}",
            s.ssm_separation_m * 1e3,
            s.ssm_speed_scale
        )
    } else {
        String::new()
    };
    format!("{state}{sep}")
}

/// `--trace FILE`: a thread with its own subscribers writes one CSV row per
/// task setpoint (50 Hz, what the IK is asked to track) with the newest
/// ground truth (the flange by FK of the measured joints, the obstacles, the
/// object). Errors are reported once, at the end.
struct Trace {
    path: std::path::PathBuf,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<u64, String>>>,
}

impl Trace {
    /// Checks that `path` can be written (the writer re-creates it).
    fn create(path: &std::path::Path) -> Result<Self, AnyError> {
        std::fs::File::create(path).map_err(|e| format!("--trace {}: {e}", path.display()))?;
        Ok(Self {
            path: path.to_owned(),
            stop: Default::default(),
            thread: None,
        })
    }

    /// Starts the writer on bus `prefix`.
    fn start(&mut self, prefix: &str) {
        let (path, prefix, stop) = (self.path.clone(), prefix.to_owned(), self.stop.clone());
        self.thread = Some(std::thread::spawn(move || {
            write_trace(&path, &prefix, &stop)
        }));
    }

    /// Stops the writer; the rows written, or what went wrong.
    fn finish(&mut self) -> Result<u64, AnyError> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let r = match self.thread.take() {
            Some(h) => h.join().unwrap_or_else(|_| Err("writer panicked".into())),
            None => Ok(0),
        };
        r.map_err(|e| format!("--trace {}: {e}", self.path.display()).into())
    }
}

fn write_trace(
    path: &std::path::Path,
    prefix: &str,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<u64, String> {
    use iceoryx2::prelude::*;
    use shm_schemas::services;
    use std::io::Write;
    type Svc = ipc::Service;
    fn e(what: &str, err: impl std::fmt::Debug) -> String {
        format!("{what}: {err:?}")
    }
    let config = services::bus_config(Some(prefix)).map_err(|x| e("bus", x))?;
    let node = services::node::<Svc>(
        &format!("apprentice-cli-trace-{}", std::process::id()),
        &config,
    )
    .map_err(|x| e("node", x))?;
    let setpoints = services::task_setpoint(&node)
        .map_err(|x| e("task setpoint service", x))?
        .subscriber_builder()
        .create()
        .map_err(|x| e("task setpoint subscriber", x))?;
    let truth = services::world_truth(&node)
        .map_err(|x| e("truth service", x))?
        .subscriber_builder()
        .create()
        .map_err(|x| e("truth subscriber", x))?;
    let status = services::status(&node)
        .map_err(|x| e("status service", x))?
        .subscriber_builder()
        .create()
        .map_err(|x| e("status subscriber", x))?;
    let file = std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(path)
        .map_err(|x| x.to_string())?;
    let mut out = std::io::BufWriter::new(file);
    writeln!(
        out,
        "setpoint_stamp_ns,setpoint_x_m,setpoint_y_m,setpoint_z_m,setpoint_vx_m_s,setpoint_vy_m_s,\
         setpoint_vz_m_s,world_stamp_ns,ee_x_m,ee_y_m,ee_z_m,obstacle0_x_m,obstacle0_y_m,\
         obstacle1_x_m,obstacle1_y_m,object_z_m,separation_min_m,separation_min_moving_m,\
         collisions,contacts_while_moving,world_flags,status_stamp_ns,mode,ik_flags,safety_flags,\
         max_joint_error_rad"
    )
    .map_err(|x| x.to_string())?;
    let mut w: Option<shm_schemas::WorldTruth> = None;
    let mut st: Option<shm_schemas::DaemonStatus> = None;
    let mut rows = 0;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        while let Ok(Some(t)) = truth.receive() {
            w = Some(*t);
        }
        while let Ok(Some(t)) = status.receive() {
            st = Some(*t);
        }
        while let Ok(Some(sp)) = setpoints.receive() {
            let (Some(w), Some(st)) = (w.as_ref(), st.as_ref()) else {
                continue;
            };
            let n = (st.joint_count as usize).min(st.q_measured_rad.len());
            let joint_err = (0..n)
                .map(|j| (st.q_command_rad[j] - st.q_measured_rad[j]).abs())
                .fold(0.0, f64::max);
            let o = |i: usize| {
                let ob = &w.obstacles[i];
                if (i as u32) < w.obstacle_count && ob.active != 0 {
                    (ob.base_p_m[0], ob.base_p_m[1])
                } else {
                    (f64::NAN, f64::NAN)
                }
            };
            let (o0, o1, p, v, ee) = (o(0), o(1), sp.base_p_ee_m, sp.base_v_ee_m_s, w.ee_base_p_m);
            writeln!(
                out,
                "{},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{},{},{},{},{},{},{},{:.4}",
                sp.stamp_ns, p[0], p[1], p[2], v[0], v[1], v[2], w.stamp_ns, ee[0], ee[1], ee[2],
                o0.0, o0.1, o1.0, o1.1, w.object_base_p_m[2], w.min_separation_m,
                w.min_separation_while_moving_m, w.collisions, w.contacts_while_moving,
                w.flags,
                st.stamp_ns,
                st.mode,
                st.ik_flags,
                st.safety_flags,
                joint_err
            )
            .map_err(|x| x.to_string())?;
            rows += 1;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    out.flush().map_err(|x| x.to_string())?;
    Ok(rows)
}
