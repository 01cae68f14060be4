//! `apprentice run TASK --goal x,y,z [--obstacle red:x,y]`: learn the task
//! (the learner process) to the new goal, start the daemon, the sim-servo
//! and the sim-world with one static obstacle, move to the learned start,
//! hand the model to the daemon and run it; print whether it arrived, the
//! collisions and the smallest separation.

use std::path::PathBuf;
use std::process::{Command, ExitCode};
use std::time::Duration;

use serde_json::json;
use shm_schemas::{CommandKind, CommandRequest};

use crate::AnyError;
use crate::client::{DaemonClient, TruthReader};
use crate::supervise::{Stack, UpOptions, sibling_binary};

/// Options of `apprentice run`.
pub struct RunOptions {
    /// The task.
    pub task: String,
    /// Demonstration store.
    pub store: Option<PathBuf>,
    /// The new goal, base frame, m.
    pub goal: [f64; 3],
    /// The static obstacle: class and table position (x, y), m.
    pub obstacle: Option<(String, [f64; 2])>,
    /// Give up after this long, s.
    pub timeout_s: f64,
}

/// `--obstacle CLASS:x,y`.
pub fn parse_table_obstacle(s: &str) -> Result<(String, [f64; 2]), String> {
    let (class, xy) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: expected CLASS:x,y (e.g. red:0.45,0.0)"))?;
    let v: Vec<f64> = xy
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}")))
        .collect::<Result<_, _>>()?;
    let max = apprentice_daemon::numeric::MAX_POSITION_M;
    match v[..] {
        [x, y] if v.iter().all(|c| c.is_finite() && c.abs() <= max) && !class.is_empty() => {
            Ok((class.to_owned(), [x, y]))
        }
        _ => Err(format!(
            "{s:?}: expected CLASS:x,y with two finite numbers within ±{max} m"
        )),
    }
}

/// `apprentice run`.
pub fn run(
    prefix: Option<&str>,
    up: &UpOptions,
    opts: &RunOptions,
    json_out: bool,
) -> Result<ExitCode, AnyError> {
    if !(opts.timeout_s.is_finite() && opts.timeout_s > 0.0) {
        return Err(format!(
            "--timeout {}: must be a positive number of seconds",
            opts.timeout_s
        )
        .into());
    }
    // The simulated scene's first obstacle is the red column; only it can
    // be placed (the others are removed).
    if let Some((class, _)) = &opts.obstacle
        && class != "red"
    {
        return Err(format!(
            "--obstacle {class}:...: the simulated scene places its first obstacle, class red"
        )
        .into());
    }
    let say = |s: &str| {
        if !json_out {
            println!("{s}");
        }
    };
    let store = crate::teach::store_dir(opts.store.as_deref())?;
    let model =
        std::env::temp_dir().join(format!("apprentice_run_{}_model.toml", std::process::id()));
    say(&format!(
        "learning {} to goal ({:.3}, {:.3}, {:.3}) ...",
        opts.task, opts.goal[0], opts.goal[1], opts.goal[2]
    ));
    let learner = sibling_binary("apprentice-learner")?;
    let out = Command::new(&learner)
        .args(["learn", "--store"])
        .arg(&store)
        .args(["--task", &opts.task, "--goal"])
        .arg(format!(
            "{},{},{}",
            opts.goal[0], opts.goal[1], opts.goal[2]
        ))
        .arg("--model-out")
        .arg(&model)
        .arg("--json")
        .output()
        .map_err(|e| format!("{}: {e}", learner.display()))?;
    if !out.status.success() {
        return Err(format!(
            "learning failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )
        .into());
    }
    let report: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    // The model file as the daemon will get it (parsed and checked like
    // `apprentice model push` does): its first nominal point is the start.
    let start = {
        let m = crate::model::load(&model)?;
        [
            m.base_p_nominal_m[0],
            m.base_p_nominal_m[1],
            m.base_p_nominal_m[2],
        ]
    };

    let mut up = up.clone();
    if prefix.is_none() && std::env::var(shm_schemas::services::PREFIX_ENV).is_err() {
        up.prefix = Some(format!("apprentice_run_{}_", std::process::id()));
    }
    let (ox, oy) = opts
        .obstacle
        .as_ref()
        .map_or((0.65, 0.25), |o| (o.1[0], o.1[1]));
    up.world_args = Some(vec![
        "--obstacle".into(),
        "static".into(),
        "--obstacle-at".into(),
        format!("{ox},{oy}"),
        "--single-obstacle".into(),
    ]);
    say("starting apprentice-daemon, apprentice-sim-servo and apprentice-sim-world ...");
    let mut stack = Stack::start(&up)?;
    let mut truth = TruthReader::connect(&stack.prefix)?;
    let result = (|| -> Result<(bool, String), AnyError> {
        let mut client = DaemonClient::connect(Some(&stack.prefix))?;
        say(&format!(
            "moving to the learned start ({:.3}, {:.3}, {:.3})",
            start[0], start[1], start[2]
        ));
        let r = client.request(
            crate::cartesian_request(start, None, None),
            Duration::from_secs(5),
        )?;
        client.wait_motion(r.motion_id, Duration::from_secs(30))?;
        let code = crate::model::push_quietly(Some(&stack.prefix), &model, 30.0)?;
        if code != ExitCode::SUCCESS {
            return Ok((false, "the daemon rejected the learned model".into()));
        }
        say(&format!(
            "running the learned task around the red obstacle at ({ox:.3}, {oy:.3})"
        ));
        let r = client.request(
            CommandRequest {
                kind: CommandKind::RunTask as u32,
                ..CommandRequest::default()
            },
            Duration::from_secs(5),
        )?;
        let outcome = client.wait_motion(r.motion_id, Duration::from_secs_f64(opts.timeout_s));
        match outcome {
            Ok(_) => Ok((true, String::new())),
            Err(e) => Ok((false, e.to_string())),
        }
    })();
    let w = truth.poll();
    drop(truth);
    let end = DaemonClient::connect(Some(&stack.prefix))
        .ok()
        .and_then(|mut c| c.status(Duration::from_secs(2)).ok());
    let ended = stack.stop();
    let clean = ended.iter().all(|(_, s)| s.is_some_and(|s| s.success()));
    let _ = std::fs::remove_file(&model);
    let (arrived, error) = result?;
    let collisions = w.map_or(0, |w| w.collisions);
    let min_sep = w.map_or(f64::NAN, |w| w.min_separation_m);
    let reached = end.as_ref().map(|s| s.base_p_ee_m);
    let miss = reached.map(|p| {
        ((p[0] - opts.goal[0]).powi(2)
            + (p[1] - opts.goal[1]).powi(2)
            + (p[2] - opts.goal[2]).powi(2))
        .sqrt()
    });
    let ok = arrived && collisions == 0 && clean;
    if json_out {
        println!(
            "{}",
            json!({"ok": ok, "arrived": arrived, "error": if error.is_empty() { None } else { Some(&error) },
                   "collisions": collisions, "min_separation_m": min_sep, "goal_m": opts.goal,
                   "reached_m": reached, "goal_error_m": miss, "obstacle_m": [ox, oy],
                   "clean_shutdown": clean, "learn": report})
        );
    } else {
        println!("summary:");
        println!(
            "  arrived: {}   goal error: {}   collisions: {collisions}   min separation flange-obstacle: {:.1} mm",
            if arrived { "yes" } else { "NO" },
            miss.map_or("-".into(), |m| format!("{:.2} mm", m * 1e3)),
            min_sep * 1e3
        );
        if !error.is_empty() {
            println!("  task: {error}");
        }
        println!("  shutdown {}", if clean { "clean" } else { "NOT clean" });
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::parse_table_obstacle;
    use crate::teach::parse_obstacle;

    #[test]
    fn obstacle_arguments_far_beyond_the_table_are_refused_with_the_range() {
        // 1e308 reached the sim-world, which exited 2 behind a quiet
        // supervisor: "apprentice-sim-world exited unexpectedly".
        let e = parse_table_obstacle("red:0.5,1e308").unwrap_err();
        assert!(e.contains("red:0.5,1e308") && e.contains("100 m"), "{e}");
        assert!(
            parse_obstacle("red:0.5,0,-101")
                .unwrap_err()
                .contains("100 m")
        );
        assert_eq!(
            parse_table_obstacle("red:0.45,-0.1"),
            Ok(("red".to_owned(), [0.45, -0.1]))
        );
        assert_eq!(
            parse_obstacle("blue:0.4,0.1,0").unwrap().base_p_m,
            [0.4, 0.1, 0.0]
        );
    }
}
