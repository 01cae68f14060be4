//! `apprentice teach ...` and `apprentice learn TASK`: the demonstration
//! store and the learner process.
//!
//! The store defaults to `$APPRENTICE_DEMO_STORE`, else
//! `$XDG_DATA_HOME/apprentice/demos`, else `~/.local/share/apprentice/demos`.
//! `apprentice learn` runs `apprentice-learner` (its own process, nice 10
//! and SCHED_BATCH) and relays its report.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use apprentice_learner::demo::{DemoObstacle, Demonstration, Store};
use serde_json::json;

use crate::AnyError;
use crate::supervise::sibling_binary;

/// The store directory: `--store`, or the environment, or the XDG default.
pub fn store_dir(explicit: Option<&Path>) -> Result<PathBuf, AnyError> {
    if let Some(p) = explicit {
        return Ok(p.to_owned());
    }
    if let Some(p) = std::env::var_os("APPRENTICE_DEMO_STORE") {
        return Ok(PathBuf::from(p));
    }
    if let Some(p) = std::env::var_os("XDG_DATA_HOME") {
        return Ok(PathBuf::from(p).join("apprentice/demos"));
    }
    match std::env::var_os("HOME") {
        Some(h) => Ok(PathBuf::from(h).join(".local/share/apprentice/demos")),
        None => Err("no demonstration store: give --store or set APPRENTICE_DEMO_STORE".into()),
    }
}

/// `--obstacle class:x,y,z`.
pub fn parse_obstacle(s: &str) -> Result<DemoObstacle, String> {
    let (class, xyz) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: expected CLASS:x,y,z (e.g. red:0.45,0.0,0.0)"))?;
    let v: Vec<f64> = xyz
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) && !class.is_empty() => Ok(DemoObstacle {
            class: class.to_owned(),
            base_p_m: [x, y, z],
        }),
        _ => Err(format!(
            "{s:?}: expected CLASS:x,y,z with three finite numbers"
        )),
    }
}

fn now_unix_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// `apprentice teach import FILE --task T [--name N] [--obstacle C:x,y,z]...`
pub fn import(
    store: Option<&Path>,
    file: &Path,
    task: &str,
    name: Option<&str>,
    obstacles: Vec<DemoObstacle>,
    json: bool,
) -> Result<ExitCode, AnyError> {
    let demo = Demonstration::from_csv_file(file)?;
    let dir = store_dir(store)?;
    let name = match name {
        Some(n) => n.to_owned(),
        None => file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .ok_or_else(|| format!("{}: give --name", file.display()))?,
    };
    let source = format!(
        "import:{}",
        std::fs::canonicalize(file)
            .unwrap_or(file.to_owned())
            .display()
    );
    let entry = Store::new(&dir).add(task, &name, &demo, &source, obstacles, now_unix_s())?;
    let s = demo.sampling();
    if json {
        println!(
            "{}",
            json!({"task": task, "name": entry.name, "store": dir.display().to_string(),
                   "samples": s.samples, "duration_s": s.duration_s, "median_dt_s": s.median_dt_s,
                   "jitter_std_s": s.jitter_std_s, "gaps": s.gaps, "obstacles": entry.obstacles})
        );
    } else {
        println!(
            "stored {task}/{} in {}: {} samples over {:.2} s, median dt {:.2} ms, jitter {:.2} ms",
            entry.name,
            dir.display(),
            s.samples,
            s.duration_s,
            s.median_dt_s * 1e3,
            s.jitter_std_s * 1e3
        );
        for g in &s.gaps {
            println!(
                "  gap of {:.1} ms before sample {} (t = {:.3} s)",
                g.dt_s * 1e3,
                g.index,
                g.t_s
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `apprentice teach list [--task T]`
pub fn list(store: Option<&Path>, task: Option<&str>, json: bool) -> Result<ExitCode, AnyError> {
    let dir = store_dir(store)?;
    let store = Store::new(&dir);
    let tasks = match task {
        Some(t) => vec![t.to_owned()],
        None => store.tasks()?,
    };
    let mut out = Vec::new();
    for t in &tasks {
        let m = store.manifest(t)?;
        if !json {
            println!("{t} ({} demonstrations)", m.demonstrations.len());
            for d in &m.demonstrations {
                let obs: Vec<String> = d
                    .obstacles
                    .iter()
                    .map(|o| {
                        format!(
                            "{} at ({:.3}, {:.3}, {:.3})",
                            o.class, o.base_p_m[0], o.base_p_m[1], o.base_p_m[2]
                        )
                    })
                    .collect();
                println!(
                    "  {:<16} {:>6} samples {:>7.2} s  {:<28} {}",
                    d.name,
                    d.samples,
                    d.duration_s,
                    d.source,
                    if obs.is_empty() {
                        "no obstacle".into()
                    } else {
                        obs.join(", ")
                    }
                );
            }
        }
        out.push(json!({"task": t, "demonstrations": m.demonstrations.iter().map(|d| json!({
            "name": d.name, "samples": d.samples, "duration_s": d.duration_s, "source": d.source,
            "stored_unix_s": d.stored_unix_s,
            "obstacles": d.obstacles.iter().map(|o| json!({"class": o.class, "base_p_m": o.base_p_m})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>()}));
    }
    if json {
        println!(
            "{}",
            json!({"store": dir.display().to_string(), "tasks": out})
        );
    } else if tasks.is_empty() {
        println!("no tasks in {}", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `apprentice-learner` with `args` and relays its exit status.
fn learner(args: &[String]) -> Result<ExitCode, AnyError> {
    let bin = sibling_binary("apprentice-learner")?;
    let status = Command::new(&bin)
        .args(args)
        .status()
        .map_err(|e| format!("{}: {e}", bin.display()))?;
    Ok(if status.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `apprentice teach teacher --task T`: demonstrations by the simulated teacher.
pub fn teacher(
    store: Option<&Path>,
    task: &str,
    demos: usize,
    obstacle_demos: usize,
    seed: u64,
) -> Result<ExitCode, AnyError> {
    let dir = store_dir(store)?;
    learner(&[
        "teach".into(),
        "--store".into(),
        dir.display().to_string(),
        "--task".into(),
        task.into(),
        "--demos".into(),
        demos.to_string(),
        "--obstacle-demos".into(),
        obstacle_demos.to_string(),
        "--seed".into(),
        seed.to_string(),
    ])
}

/// `apprentice learn TASK`.
pub fn learn(
    store: Option<&Path>,
    task: &str,
    goal: Option<[f64; 3]>,
    model_out: Option<&Path>,
    plot: Option<&Path>,
    json: bool,
) -> Result<ExitCode, AnyError> {
    let dir = store_dir(store)?;
    let mut args: Vec<String> = vec![
        "learn".into(),
        "--store".into(),
        dir.display().to_string(),
        "--task".into(),
        task.into(),
    ];
    if let Some(g) = goal {
        args.push("--goal".into());
        args.push(format!("{},{},{}", g[0], g[1], g[2]));
    }
    if let Some(m) = model_out {
        args.push("--model-out".into());
        args.push(m.display().to_string());
    }
    if let Some(p) = plot {
        args.push("--plot".into());
        args.push(p.display().to_string());
    }
    if json {
        args.push("--json".into());
    }
    learner(&args)
}
