//! `apprentice teach ...` and `apprentice learn demos TASK`: the demonstration
//! store and the learner process.
//!
//! The store defaults to `$APPRENTICE_DEMO_STORE`, else
//! `$XDG_DATA_HOME/apprentice/demos`, else `~/.local/share/apprentice/demos`.
//! `apprentice learn` runs `apprentice-learner` (its own process, nice 10
//! and SCHED_BATCH) and relays its report.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use apprentice_learner::lfd::demo::{DemoObstacle, Demonstration, Store};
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
    let max = apprentice_daemon::numeric::MAX_POSITION_M;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite() && c.abs() <= max) && !class.is_empty() => {
            Ok(DemoObstacle {
                class: class.to_owned(),
                base_p_m: [x, y, z],
            })
        }
        _ => Err(format!(
            "{s:?}: expected CLASS:x,y,z with three finite numbers within ±{max} m"
        )),
    }
}

fn now_unix_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// The sampling figures of a stored demonstration as JSON.
fn stored_json(
    task: &str,
    name: &str,
    dir: &Path,
    s: &apprentice_learner::lfd::demo::SamplingReport,
) -> serde_json::Value {
    json!({"task": task, "name": name, "store": dir.display().to_string(),
           "samples": s.samples, "duration_s": s.duration_s, "median_dt_s": s.median_dt_s,
           "jitter_std_s": s.jitter_std_s, "gaps": s.gaps})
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
        let mut v = stored_json(task, &entry.name, &dir, &s);
        v["obstacles"] = json!(entry.obstacles);
        println!("{v}");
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
    // Its code passes through (3: the daemon refused the model); killed
    // by a signal: 1.
    Ok(ExitCode::from(
        status
            .code()
            .and_then(|c| u8::try_from(c).ok())
            .unwrap_or(1),
    ))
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

/// Options of `apprentice learn grasp`.
pub struct GraspOptions<'a> {
    /// In one process.
    pub headless: bool,
    /// In one process, with the arm in the loop.
    pub arm: bool,
    /// The processes of the full system.
    pub up: crate::supervise::UpOptions,
    /// Trials.
    pub trials: Option<usize>,
    /// Full system: the simulated teacher answers.
    pub simulated_teacher: bool,
    /// Full system: record the run to this MCAP file.
    pub record: Option<&'a Path>,
    /// First seed.
    pub seed: Option<u64>,
    /// Number of seeds.
    pub seeds: Option<u64>,
    /// Which experiment (the learner checks the name).
    pub experiment: Option<&'a str>,
    /// Every trial as JSON lines.
    pub trials_out: Option<&'a Path>,
    /// SVG plot.
    pub plot: Option<&'a Path>,
    /// One JSON object.
    pub json: bool,
}

/// `apprentice learn grasp [--headless]`: paper 000's grasp experiment.
pub fn learn_grasp(o: GraspOptions) -> Result<ExitCode, AnyError> {
    let mut args: Vec<String> = Vec::new();
    if let Some(e) = o.experiment {
        args.extend(["--experiment".into(), e.into()]);
    }
    if let Some(s) = o.seed {
        args.extend(["--seed".into(), s.to_string()]);
    }
    if let Some(n) = o.seeds {
        args.extend(["--seeds".into(), n.to_string()]);
    }
    if let Some(n) = o.trials {
        args.extend(["--trials".into(), n.to_string()]);
    }
    for (flag, path) in [("--plot", o.plot), ("--trials-out", o.trials_out)] {
        if let Some(p) = path {
            args.extend([flag.into(), p.display().to_string()]);
        }
    }
    if o.json {
        args.push("--json".into());
    }
    if o.arm {
        args.push("--arm".into());
    }
    if !o.headless {
        return crate::grasp::learn_full_system(
            &o.up,
            crate::grasp::FullSystemOptions {
                learner_args: args,
                simulated_teacher: o.simulated_teacher,
                experiment: o.experiment,
                record: o.record,
            },
        );
    }
    args.insert(0, "grasp".into());
    learner(&args)
}

/// Options of `apprentice learn demos TASK`.
pub struct LearnOptions<'a> {
    /// The DMP's new start, goal and duration.
    pub to: apprentice_learner::lfd::pipeline::Generalise,
    /// Model file.
    pub model_out: Option<&'a Path>,
    /// SVG plot.
    pub plot: Option<&'a Path>,
    /// Publish to the daemon on this bus prefix (`Some(None)`: the default
    /// prefix).
    pub publish_on: Option<Option<&'a str>>,
    /// One JSON object.
    pub json: bool,
}

/// `apprentice learn demos TASK`.
pub fn learn(store: Option<&Path>, task: &str, o: LearnOptions) -> Result<ExitCode, AnyError> {
    let LearnOptions {
        to,
        model_out,
        plot,
        publish_on,
        json,
    } = o;
    let dir = store_dir(store)?;
    let mut args: Vec<String> = vec![
        "learn".into(),
        "--store".into(),
        dir.display().to_string(),
        "--task".into(),
        task.into(),
    ];
    args.extend(to.to_args());
    if let Some(m) = model_out {
        args.push("--model-out".into());
        args.push(m.display().to_string());
    }
    if let Some(p) = plot {
        args.push("--plot".into());
        args.push(p.display().to_string());
    }
    if let Some(prefix) = publish_on {
        args.push("--publish".into());
        if let Some(p) = prefix {
            args.push("--prefix".into());
            args.push(p.into());
        }
    }
    if json {
        args.push("--json".into());
    }
    learner(&args)
}

/// `apprentice teach record --task T --name N [--duration S]`: the flange
/// path (FK of every joint-state sample, with the sample's own stamp) while
/// the arm is moved, until the duration ends or Ctrl-C.
#[allow(clippy::too_many_arguments)]
pub fn record(
    prefix: Option<&str>,
    store: Option<&Path>,
    task: &str,
    name: &str,
    robot: &str,
    duration_s: Option<f64>,
    obstacles: Vec<DemoObstacle>,
    json: bool,
) -> Result<ExitCode, AnyError> {
    use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
    if let Some(d) = duration_s
        && !(d.is_finite() && d > 0.0)
    {
        return Err(format!("--duration {d}: must be a positive number of seconds").into());
    }
    let dir = store_dir(store)?;
    let store = Store::new(&dir);
    // Refuse a taken name before recording, not after.
    if store
        .manifest(task)?
        .demonstrations
        .iter()
        .any(|d| d.name == name)
    {
        return Err(format!("task {task:?} already has a demonstration named {name:?}").into());
    }
    let model = RobotModel::load(robot)?;
    let n = model.joint_count();
    let prefix = crate::client::effective_prefix(prefix);
    let mut reader = crate::client::JointStateReader::connect(&prefix)?;
    let stop = apprentice_daemon::rt::install_stop_signals()?;
    if !json {
        match duration_s {
            Some(d) => println!("recording {task}/{name} for {d} s on bus prefix '{prefix}'"),
            None => println!("recording {task}/{name} on bus prefix '{prefix}'; Ctrl-C ends it"),
        }
    }
    let started = std::time::Instant::now();
    let mut demo = Demonstration {
        t_s: Vec::new(),
        base_p_m: Vec::new(),
        base_quat_xyzw: Some(Vec::new()),
        gripper: None,
    };
    let (mut last_seq, mut missed, mut refused) = (None::<u64>, 0u64, 0u64);
    let mut first_seq = None::<u64>;
    loop {
        reader.drain(|s| {
            if s.joint_count as usize != n || s.q_rad[..n].iter().any(|v| !v.is_finite()) {
                refused += 1;
                return;
            }
            if let Some(l) = last_seq {
                if s.seq <= l {
                    return;
                }
                missed += s.seq - l - 1;
            }
            let t = s.stamp_ns as f64 * 1e-9;
            if demo.t_s.last().is_some_and(|&p| t <= p) {
                refused += 1;
                return;
            }
            last_seq = Some(s.seq);
            first_seq.get_or_insert(s.seq);
            let mut q = JointVector::zeros();
            q.as_mut_slice()[..n].copy_from_slice(&s.q_rad[..n]);
            let (p, quat) = pose_to_arrays(&model.fk(&q));
            demo.t_s.push(t);
            demo.base_p_m.push(p);
            if let Some(qs) = demo.base_quat_xyzw.as_mut() {
                qs.push(quat);
            }
        });
        if stop.load(std::sync::atomic::Ordering::Relaxed)
            || duration_s.is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        // The joint state arrives at 250 Hz into a 4-sample buffer.
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    if demo.len() < 2 {
        return Err(format!(
            "recorded {} joint-state sample(s) on bus prefix '{prefix}': is the daemon's servo running?",
            demo.len()
        )
        .into());
    }
    let entry = store.add(
        task,
        name,
        &demo,
        &format!("record:{prefix}"),
        obstacles,
        now_unix_s(),
    )?;
    let s = demo.sampling();
    if json {
        let mut v = stored_json(task, &entry.name, &dir, &s);
        v["missed_samples"] = json!(missed);
        v["refused_samples"] = json!(refused);
        v["first_seq"] = json!(first_seq);
        v["last_seq"] = json!(last_seq);
        println!("{v}");
    } else {
        println!(
            "stored {task}/{} in {}: {} samples over {:.2} s, median dt {:.2} ms, jitter {:.3} ms, {} gaps, {missed} missed, {refused} refused",
            entry.name,
            dir.display(),
            s.samples,
            s.duration_s,
            s.median_dt_s * 1e3,
            s.jitter_std_s * 1e3,
            s.gaps.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
