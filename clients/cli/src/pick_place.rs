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
    say("starting apprentice-daemon, apprentice-sim-servo and apprentice-sim-world ...");
    let mut stack = Stack::start(&up)?;
    let mut client = DaemonClient::connect(Some(&stack.prefix))?;
    let mut truth = TruthReader::connect(&stack.prefix)?;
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
    let end = client.status(Duration::from_secs(2)).ok();
    let w = truth.poll();
    drop(truth);
    drop(client);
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
                "status": end.as_ref().map(status_json),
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
