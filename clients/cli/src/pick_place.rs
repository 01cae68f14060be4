//! `apprentice demo pick-place`: daemon, sim-servo and sim-world; the task
//! loop picks the object and places it in the goal box while a scripted
//! person moves an obstacle through the workspace. The summary comes from the
//! simulator's ground truth (evaluation only) and the daemon's status.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde_json::json;
use shm_schemas::{CommandKind, CommandRequest, ErrorCode, MotionState, world_flags};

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
    if !(opts.speed_m_s.is_finite() && (0.1..=1.0).contains(&opts.speed_m_s)) {
        return Err(format!("--speed {}: must be within 0.1..=1.0 m/s", opts.speed_m_s).into());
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
                ],
            )?)
        }
        None => None,
    };
    say("starting apprentice-daemon, apprentice-sim-servo and apprentice-sim-world ...");
    let mut stack = Stack::start(&up)?;
    let mut client = DaemonClient::connect(Some(&stack.prefix))?;
    let mut truth = TruthReader::connect(&stack.prefix)?;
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
        .and_then(|r| wait_task(&mut client, &mut truth, &mut stack, r.motion_id, opts));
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
    let min_sep = w.map_or(f64::NAN, |w| w.min_separation_m);
    let (task_ok, error) = match &outcome {
        Ok(()) => (true, None),
        Err(e) => (false, Some(e.to_string())),
    };
    let success = placed && collisions == 0 && task_ok;
    if json_out {
        println!(
            "{}",
            json!({
                "ok": success && clean,
                "placed": placed,
                "collisions": collisions,
                "min_separation_m": min_sep,
                "task_finished": task_ok,
                "error": error,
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
            "  object placed: {}   collisions: {}   min separation flange-obstacle: {:.1} mm",
            if placed { "yes" } else { "NO" },
            collisions,
            min_sep * 1e3
        );
        if let Some(e) = &error {
            println!("  task: {e}");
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

fn wait_task(
    client: &mut DaemonClient,
    truth: &mut TruthReader,
    stack: &mut Stack,
    motion_id: u64,
    opts: &PickPlaceOptions,
) -> Result<(), ClientError> {
    let start = Instant::now();
    let mut last_stamp = 0;
    loop {
        truth.poll();
        if let Some((name, status)) = stack.exited_child() {
            return Err(ClientError::Bus(format!(
                "{name} exited during the task ({status})"
            )));
        }
        let s = client.status_after(last_stamp, Duration::from_secs(2))?;
        last_stamp = s.stamp_ns;
        if s.motion_id == motion_id {
            match MotionState::from_u32(s.motion_state) {
                Some(MotionState::Arrived) => return Ok(()),
                Some(MotionState::Failed) => {
                    return Err(ClientError::MotionFailed {
                        motion_id,
                        code: ErrorCode::from_u32(s.motion_error).unwrap_or(ErrorCode::Internal),
                        status: Box::new(s),
                    });
                }
                _ => {}
            }
        }
        if start.elapsed().as_secs_f64() > opts.timeout_s {
            return Err(ClientError::Timeout {
                motion_id,
                timeout_s: opts.timeout_s,
            });
        }
    }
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
         obstacle1_x_m,obstacle1_y_m,object_z_m,separation_min_m,collisions,world_flags,\
         status_stamp_ns,mode,ik_flags,safety_flags,max_joint_error_rad"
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
                "{},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{},{},{},{},{},{},{:.4}",
                sp.stamp_ns, p[0], p[1], p[2], v[0], v[1], v[2], w.stamp_ns, ee[0], ee[1], ee[2],
                o0.0, o0.1, o1.0, o1.1, w.object_base_p_m[2], w.min_separation_m, w.collisions,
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
