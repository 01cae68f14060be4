//! `apprentice demo reach`: start everything, visit a few targets (one of
//! them unreachable), print a summary, stop cleanly.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde_json::json;
use shm_schemas::ErrorCode;

use crate::client::{ClientError, DaemonClient};
use crate::supervise::{Stack, UpOptions};
use crate::{AnyError, cartesian_request, status_json};

struct Visit {
    name: &'static str,
    target_m: [f64; 3],
    expect_reachable: bool,
    outcome: Result<(f64, f64, f64), String>, // (duration s, position error m, orientation error rad)
    error_code: Option<&'static str>,
}

/// Runs the reach demo; `prefix` None uses a private prefix for this run.
pub fn reach(prefix: Option<&str>, up: &UpOptions, json_out: bool) -> Result<ExitCode, AnyError> {
    let mut up = up.clone();
    if prefix.is_none() && std::env::var(shm_schemas::services::PREFIX_ENV).is_err() {
        // A private bus so the demo never collides with a running daemon.
        up.prefix = Some(format!("apprentice_demo_{}_", std::process::id()));
    }
    let say = |s: &str| {
        if !json_out {
            println!("{s}");
        }
    };
    say("starting apprentice-daemon and apprentice-sim-servo ...");
    let mut stack = Stack::start(&up)?;
    let mut client = DaemonClient::connect(Some(&stack.prefix))?;
    let start = client.status(Duration::from_secs(2))?;
    let p0 = start.base_p_ee_m;
    say(&format!(
        "up: flange at [{:.3}, {:.3}, {:.3}] m",
        p0[0], p0[1], p0[2]
    ));
    let offsets: [(&str, [f64; 3]); 3] = [
        ("forward-left-down", [0.10, 0.10, -0.10]),
        ("right-up", [0.0, -0.15, 0.05]),
        ("forward-low", [0.15, 0.0, -0.15]),
    ];
    let mut visits: Vec<Visit> = offsets
        .iter()
        .map(|(name, d)| Visit {
            name,
            target_m: [p0[0] + d[0], p0[1] + d[1], p0[2] + d[2]],
            expect_reachable: true,
            outcome: Err(String::new()),
            error_code: None,
        })
        .collect();
    // Inside the workspace box, beyond the arm's reach.
    visits.insert(
        2,
        Visit {
            name: "beyond-reach",
            target_m: [0.85, 0.0, 1.1],
            expect_reachable: false,
            outcome: Err(String::new()),
            error_code: None,
        },
    );
    let mut stale_recoveries = 0u32;
    for v in &mut visits {
        let t0 = Instant::now();
        let mut attempts = 0;
        let result = loop {
            attempts += 1;
            let r = client
                .request(
                    cartesian_request(v.target_m, None, None),
                    Duration::from_secs(5),
                )
                .and_then(|r| client.wait_motion(r.motion_id, Duration::from_secs(30)));
            match r {
                // The safety layer stopped the arm because joint state was
                // late (a scheduling stall of this host); it recovers into
                // hold by itself and waits for an explicit resume, which
                // this unattended demo gives (and reports).
                Err(ClientError::MotionFailed {
                    code: ErrorCode::JointStateStale,
                    ..
                })
                | Err(ClientError::Refused {
                    code: ErrorCode::NotReady,
                    ..
                }) if attempts <= 5 => {
                    stale_recoveries += 1;
                    say(&format!(
                        "  {:<18} joint state went stale (safe hold); resuming explicitly and retrying from where the arm stopped",
                        v.name
                    ));
                    client.resume_after_fault(Duration::from_secs(5))?;
                }
                other => break other,
            }
        };
        match result {
            Ok(s) => {
                v.outcome = Ok((
                    t0.elapsed().as_secs_f64(),
                    s.goal_position_error_m,
                    s.goal_orientation_error_rad,
                ));
                say(&format!(
                    "  {:<18} [{:.3}, {:.3}, {:.3}] m: arrived in {:.2} s, error {:.3} mm",
                    v.name,
                    v.target_m[0],
                    v.target_m[1],
                    v.target_m[2],
                    t0.elapsed().as_secs_f64(),
                    s.goal_position_error_m * 1e3
                ));
            }
            Err(e) => {
                v.error_code = Some(match &e {
                    ClientError::Refused { code, .. } | ClientError::MotionFailed { code, .. } => {
                        code.name()
                    }
                    ClientError::Timeout { .. } => "timeout",
                    ClientError::NotRunning { .. } => "not_running",
                    ClientError::Bus(_) => "bus",
                });
                say(&format!(
                    "  {:<18} [{:.3}, {:.3}, {:.3}] m: {}",
                    v.name, v.target_m[0], v.target_m[1], v.target_m[2], e
                ));
                v.outcome = Err(e.to_string());
            }
        }
        if let Some((name, status)) = stack.exited_child() {
            return Err(format!(
                "{name} exited during the demo ({status}){}",
                stack.said(name)
            )
            .into());
        }
    }
    let end = client.status(Duration::from_secs(2))?;
    let ok = visits.iter().all(|v| {
        if v.expect_reachable {
            v.outcome.is_ok()
        } else {
            v.error_code == Some(ErrorCode::Unreachable.name())
        }
    });
    drop(client);
    let ended = stack.stop();
    let clean = ended.iter().all(|(_, s)| s.is_some_and(|s| s.success()));
    if json_out {
        let visits_json: Vec<_> = visits
            .iter()
            .map(|v| match &v.outcome {
                Ok((d, pe, oe)) => json!({"name": v.name, "target_m": v.target_m, "arrived": true,
                    "duration_s": d, "position_error_m": pe, "orientation_error_rad": oe}),
                Err(msg) => json!({"name": v.name, "target_m": v.target_m, "arrived": false,
                    "error": v.error_code, "message": msg}),
            })
            .collect();
        println!(
            "{}",
            json!({"ok": ok && clean, "clean_shutdown": clean, "stale_recoveries": stale_recoveries,
                "visits": visits_json, "status": status_json(&end)})
        );
    } else {
        println!("summary:");
        println!(
            "  IK loop {:.1} Hz, {} cycles, {} overruns, {} step allocations",
            end.ik_rate_hz, end.ik_cycles, end.ik_overruns, end.ik_step_allocations
        );
        println!(
            "  wake lateness p50 {:.1} us, p99 {:.1} us, max {:.1} us",
            end.ik_lateness.p50_ns as f64 / 1e3,
            end.ik_lateness.p99_ns as f64 / 1e3,
            end.ik_lateness.max_ns as f64 / 1e3
        );
        println!(
            "  IK compute    p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us",
            end.ik_compute.p50_ns as f64 / 1e3,
            end.ik_compute.p99_ns as f64 / 1e3,
            end.ik_compute.p999_ns as f64 / 1e3
        );
        println!(
            "  {} of {} reachable targets reached, unreachable target {}",
            visits
                .iter()
                .filter(|v| v.expect_reachable && v.outcome.is_ok())
                .count(),
            visits.iter().filter(|v| v.expect_reachable).count(),
            if visits
                .iter()
                .any(|v| !v.expect_reachable && v.error_code == Some("unreachable"))
            {
                "reported as unreachable"
            } else {
                "NOT reported correctly"
            }
        );
        println!("  shutdown {}", if clean { "clean" } else { "NOT clean" });
    }
    Ok(if ok && clean {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
