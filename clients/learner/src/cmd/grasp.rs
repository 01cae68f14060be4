//! `apprentice-learner grasp`: papers 000/001's grasp experiments (fixed
//! object, workspace), headless or through the real processes (`--bus`).

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;

use apprentice_learner::bus::grasp_world::Agreement;
use apprentice_learner::iedl::arm_world::ArmWorld;

use crate::{AnyError, progress};

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub(crate) enum GraspExperiment {
    /// Fig. 5 and 6: a fixed object, one demonstration, 60 trials of
    /// self-improvement of the two offsets, against random search.
    FixedObject,
    /// Paper 001, 6.5 (Fig. 7 and 8): objects anywhere in a 10 x 60 cm
    /// area, 600 trials, the robot asking for demonstrations itself.
    Workspace,
}

#[derive(Debug, clap::Args)]
pub(crate) struct GraspArgs {
    /// Which experiment.
    #[arg(long, value_enum, default_value = "fixed-object")]
    pub(crate) experiment: GraspExperiment,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Number of seeds (seed, seed + 1, ...; default 10, with --bus 1).
    #[arg(long, value_parser = apprentice_daemon::numeric::count_u64)]
    pub(crate) seeds: Option<u64>,
    /// Trials (fixed-object: after the demonstration; default 60, with
    /// --bus 35; the workspace: 600).
    #[arg(long, value_parser = apprentice_daemon::numeric::count)]
    pub(crate) trials: Option<usize>,
    /// Run through the real processes on the bus (the daemon executes each
    /// primitive on the servo, sim-world judges it, a teacher answers the
    /// demonstration requests); the headless run of the same seeds is
    /// reported beside it.
    #[arg(long)]
    pub(crate) bus: bool,
    /// Headless with the arm in the loop: every primitive runs through the
    /// daemon's loops and the sim-servo's dynamics in this process (in
    /// lockstep on simulated time), and the scene judges the measured
    /// flange, as on the bus.
    #[arg(long, conflicts_with = "bus")]
    pub(crate) arm: bool,
    /// Bus prefix with --bus (default: $APPRENTICE_BUS_PREFIX, else
    /// apprentice_).
    #[arg(long)]
    pub(crate) prefix: Option<String>,
    /// With --bus: seconds to wait for a demonstration (default: as long
    /// as it takes).
    #[arg(long, value_parser = apprentice_daemon::numeric::timeout_s)]
    pub(crate) demo_timeout: Option<f64>,
    /// Draw the reward curves and the offsets tried (SVG).
    #[arg(long)]
    pub(crate) plot: Option<PathBuf>,
    /// Write every trial of the first seed (the decision, its indicator,
    /// the action and the outcome) to this file, one JSON object per line.
    #[arg(long)]
    pub(crate) trials_out: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn grasp(args: &GraspArgs) -> Result<(), AnyError> {
    let seeds = args.seeds.unwrap_or(if args.bus { 1 } else { 10 });
    if seeds == 0 || seeds > 1000 {
        return Err(format!("--seeds {seeds}: must be 1..=1000").into());
    }
    if args.bus {
        return grasp_bus(args, seeds);
    }
    if args.prefix.is_some() || args.demo_timeout.is_some() {
        return Err("--prefix and --demo-timeout need --bus".into());
    }
    match args.experiment {
        GraspExperiment::FixedObject => grasp_fixed_object(args),
        GraspExperiment::Workspace => grasp_workspace(args),
    }
}

/// Writes `records` as JSON lines to `path`.
pub(crate) fn write_trials<T: serde::Serialize>(
    records: &[T],
    path: &std::path::Path,
) -> Result<(), AnyError> {
    use std::io::Write;
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    for r in records {
        serde_json::to_writer(&mut w, r)?;
        w.write_all(b"\n")
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    w.flush().map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

/// With --arm, on stderr: how the arm changed the poses' verdicts.
pub(crate) fn print_arm(arm: Option<&Agreement>) {
    if let Some(a) = arm {
        eprintln!(
            "arm in the loop, {} trials: {} outcome(s) differ from the poses' verdict, {} refused or stopped by the daemon; mean |reward - poses' reward| {:.5}, max {:.5}; {:.3} s per trial",
            a.trials,
            a.outcome_mismatches,
            a.daemon_refusals,
            a.mean_abs_reward_diff,
            a.max_abs_reward_diff,
            a.mean_trial_wall_s
        );
    }
}

/// An experiment report as one JSON object; the per-trial records of the
/// first seed are for the plot and left out.
pub(crate) fn print_experiment_json(
    report: &impl serde::Serialize,
    experiment: &str,
    run_s: f64,
    arm: Option<&Agreement>,
    args: &GraspArgs,
) -> Result<(), AnyError> {
    let mut v = serde_json::to_value(report)?;
    if let Some(o) = v.as_object_mut() {
        o.remove("first_seed_trials");
        o.insert(
            "mode".into(),
            serde_json::json!(if arm.is_some() {
                "headless_arm"
            } else {
                "headless"
            }),
        );
        // With --arm: the arm's reward against the poses' on every trial.
        if let Some(a) = arm {
            o.insert("arm_vs_poses".into(), serde_json::to_value(a)?);
        }
        o.insert("experiment".into(), serde_json::json!(experiment));
        o.insert("run_s".into(), serde_json::json!(run_s));
        o.insert(
            "plot_file".into(),
            serde_json::json!(args.plot.as_ref().map(|p| p.display().to_string())),
        );
    }
    println!("{v}");
    Ok(())
}

pub(crate) fn grasp_workspace(args: &GraspArgs) -> Result<(), AnyError> {
    use apprentice_learner::iedl::experiment::{Workspace, workspace_report, workspace_report_in};
    let trials = args.trials.unwrap_or(600);
    if !(50..=100_000).contains(&trials) {
        return Err(format!("--trials {trials}: must be 50..=100000").into());
    }
    let cfg = Workspace {
        trials,
        ..Workspace::default()
    };
    let seeds: Vec<u64> = (args.seed..args.seed + args.seeds.unwrap_or(10)).collect();
    let bar = progress((seeds.len() * trials) as u64, "workspace trials")?;
    let t0 = std::time::Instant::now();
    let arm_log = Rc::new(RefCell::new(Vec::new()));
    let report = if args.arm {
        let teacher = cfg.teacher;
        workspace_report_in(
            &cfg,
            &seeds,
            || ArmWorld::embedded(teacher, arm_log.clone()),
            || bar.inc(1),
        )?
    } else {
        workspace_report(&cfg, &seeds, || bar.inc(1))?
    };
    bar.finish_and_clear();
    let run_s = t0.elapsed().as_secs_f64();
    let arm = args.arm.then(|| Agreement::of(&arm_log.borrow()));
    print_arm(arm.as_ref());
    if let Some(p) = &args.plot {
        apprentice_learner::plot::plot_workspace(&report, cfg.area_min_m, cfg.area_max_m, p)?;
    }
    if let Some(p) = &args.trials_out {
        if args.arm {
            // The first seed's trials come first in the log.
            let log = with_log(report.first_seed_trials.iter(), &arm_log.borrow(), "arm")?;
            write_trials(&log, p)?;
        } else {
            write_trials(&report.first_seed_trials, p)?;
        }
    }
    if args.json {
        return print_experiment_json(&report, "workspace", run_s, arm.as_ref(), args);
    }
    println!(
        "workspace {:.0} x {:.0} cm, {} seeds from {}, {trials} trials each ({run_s:.1} s)",
        (cfg.area_max_m[0] - cfg.area_min_m[0]) * 100.0,
        (cfg.area_max_m[1] - cfg.area_min_m[1]) * 100.0,
        seeds.len(),
        args.seed
    );
    for (i, seed) in seeds.iter().enumerate() {
        println!(
            "  seed {seed:>3}: {:>2} demonstrations, the last at trial {:>3}; median reward of the last 100: {:.4}; failed trials {}",
            report.demonstrations[i],
            report.last_demonstration_trial[i].map_or("-".into(), |t| t.to_string()),
            report.median_reward_last_100[i],
            report.failed_trials[i]
        );
    }
    println!(
        "  median reward per 50 trials (median over seeds): {}",
        report
            .median_curve_50
            .iter()
            .map(|r| format!("{r:.3}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    if let Some(p) = &args.plot {
        println!("plot: {}", p.display());
    }
    Ok(())
}

pub(crate) fn grasp_fixed_object(args: &GraspArgs) -> Result<(), AnyError> {
    use apprentice_learner::iedl::experiment::{
        COMPARED, FixedObject, fixed_object_report, fixed_object_report_in,
    };
    let trials = args.trials.unwrap_or(60);
    if !(36..=10_000).contains(&trials) {
        return Err(format!(
            "--trials {trials}: must be 36..=10000 (the report averages trials 26-35)"
        )
        .into());
    }
    let cfg = FixedObject {
        trials,
        ..FixedObject::default()
    };
    let seeds: Vec<u64> = (args.seed..args.seed + args.seeds.unwrap_or(10)).collect();
    let bar = progress((seeds.len() * COMPARED.len()) as u64, "fixed-object runs")?;
    let t0 = std::time::Instant::now();
    let arm_log = Rc::new(RefCell::new(Vec::new()));
    let report = if args.arm {
        let teacher = cfg.teacher;
        fixed_object_report_in(
            &cfg,
            &seeds,
            || ArmWorld::embedded(teacher, arm_log.clone()),
            || bar.inc(1),
        )?
    } else {
        fixed_object_report(&cfg, &seeds, || bar.inc(1))?
    };
    bar.finish_and_clear();
    let run_s = t0.elapsed().as_secs_f64();
    let arm = args.arm.then(|| Agreement::of(&arm_log.borrow()));
    print_arm(arm.as_ref());
    if let Some(p) = &args.plot {
        apprentice_learner::plot::plot_fixed_object(&report, p)?;
    }
    if let Some(p) = &args.trials_out {
        // Ours, then each random search.
        let all: Vec<_> = report.first_seed_trials.iter().flatten().collect();
        if args.arm {
            // Ours on the first seed comes first in the log.
            let ours = report.first_seed_trials.first().map_or(0, Vec::len);
            let mut log = with_log(all[..ours].iter().copied(), &arm_log.borrow(), "arm")?;
            for r in &all[ours..] {
                log.push(serde_json::to_value(r)?);
            }
            write_trials(&log, p)?;
        } else {
            write_trials(&all, p)?;
        }
    }
    if args.json {
        return print_experiment_json(&report, "fixed_object", run_s, arm.as_ref(), args);
    }
    println!(
        "fixed object at ({:.2}, {:.2}) m, {} seeds from {}, {} trials after the demonstration ({run_s:.1} s)",
        cfg.scene.object_m[0],
        cfg.scene.object_m[1],
        seeds.len(),
        args.seed,
        cfg.trials
    );
    println!(
        "imitation (15 cm artificial offset): reward {:.4} mean (paper 0.92)",
        report.imitation_reward_mean
    );
    for s in &report.strategies {
        let never = s.trials_to_0995.iter().filter(|t| t.is_none()).count();
        println!(
            "  {:<38} trials to 0.995: median {:>5.1} ({never} of {} never)  mean reward 26-35: {:.4}  failed trials: {}",
            format!("{:?}", s.strategy),
            s.median_trials_to_0995,
            seeds.len(),
            s.mean_reward_26_35,
            s.failed_trials
        );
    }
    if let Some(p) = &args.plot {
        println!("plot: {}", p.display());
    }
    Ok(())
}

/// Every executed trial as one object: the experiment's record (the
/// decision, its indicator, the action) with the bus fields (both modes'
/// rewards, the daemon's refusal, retries) under `key`.
pub(crate) fn with_log<'a, T: serde::Serialize + 'a>(
    records: impl Iterator<Item = &'a T>,
    log: &[apprentice_learner::iedl::trial::BusTrial],
    key: &str,
) -> Result<Vec<serde_json::Value>, AnyError> {
    let mut out = Vec::new();
    for (r, b) in records.zip(log) {
        let mut v = serde_json::to_value(r)?;
        if let Some(o) = v.as_object_mut() {
            o.insert(key.into(), serde_json::to_value(b)?);
        }
        out.push(v);
    }
    Ok(out)
}

/// `grasp --bus`: the experiment through the real processes.
pub(crate) fn grasp_bus(args: &GraspArgs, seeds: u64) -> Result<(), AnyError> {
    use apprentice_learner::bus::grasp_world::{
        BusOptions, BusWorld, fixed_object_full_system, workspace_full_system,
    };
    use apprentice_learner::iedl::experiment::{FixedObject, Workspace};
    if args.plot.is_some() {
        return Err("--plot is for the headless reports; with --bus use --trials-out".into());
    }
    let demo_timeout = match args.demo_timeout {
        Some(s) if !(s.is_finite() && s > 0.0) => {
            return Err(format!("--demo-timeout {s}: must be a positive number of seconds").into());
        }
        s => s.map(std::time::Duration::from_secs_f64),
    };
    let mut world = BusWorld::connect(BusOptions {
        prefix: args.prefix.clone(),
        demo_timeout,
        ..BusOptions::default()
    })?;
    let seeds: Vec<u64> = (args.seed..args.seed + seeds).collect();
    let t0 = std::time::Instant::now();
    let (experiment, report, log) = match args.experiment {
        GraspExperiment::FixedObject => {
            let trials = args.trials.unwrap_or(35);
            if !(1..=10_000).contains(&trials) {
                return Err(format!("--trials {trials}: must be 1..=10000").into());
            }
            let cfg = FixedObject {
                trials,
                ..FixedObject::default()
            };
            let bar = progress((seeds.len() * (trials + 1)) as u64, "trials on the bus")?;
            let r = fixed_object_full_system(&cfg, &seeds, &mut world, |t| {
                bar.set_message(format!("trials on the bus (last reward {:.4})", t.reward));
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            for run in &r.runs {
                let level =
                    |m: usize| run.trials_to_0995[m].map_or("never".into(), |t| t.to_string());
                eprintln!(
                    "seed {} (full system / headless / headless with the arm): imitation {:.4} / {:.4} / {:.4}; trials to 0.995: {} / {} / {}; mean reward of the last 10: {:.4} / {:.4} / {:.4}; failed trials {} / {} / {}",
                    run.seed,
                    run.imitation_reward[0],
                    run.imitation_reward[1],
                    run.imitation_reward[2],
                    level(0),
                    level(1),
                    level(2),
                    run.mean_reward_last_10[0],
                    run.mean_reward_last_10[1],
                    run.mean_reward_last_10[2],
                    run.failed_trials[0],
                    run.failed_trials[1],
                    run.failed_trials[2],
                );
            }
            let log = with_log(r.runs.iter().flat_map(|x| &x.trials), &r.log, "bus")?;
            ("fixed_object", serde_json::to_value(&r)?, log)
        }
        GraspExperiment::Workspace => {
            let trials = args.trials.unwrap_or(600);
            if !(1..=100_000).contains(&trials) {
                return Err(format!("--trials {trials}: must be 1..=100000").into());
            }
            let cfg = Workspace {
                trials,
                ..Workspace::default()
            };
            let bar = progress((seeds.len() * trials) as u64, "trials on the bus")?;
            let r = workspace_full_system(&cfg, &seeds, &mut world, |t| {
                let what = if t.demonstrated {
                    "demonstrated"
                } else {
                    "practised"
                };
                bar.set_message(format!(
                    "trials on the bus (last: {what}, reward {:.4})",
                    t.reward
                ));
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            for run in &r.runs {
                let last = |m: usize| {
                    run.last_demonstration_trial[m].map_or("-".into(), |t| t.to_string())
                };
                eprintln!(
                    "seed {} (full system / headless / headless with the arm): {} / {} / {} demonstrations, the last at trial {} / {} / {}; median reward of the last 100: {:.4} / {:.4} / {:.4}; failed trials {} / {} / {}",
                    run.seed,
                    run.demonstrations[0],
                    run.demonstrations[1],
                    run.demonstrations[2],
                    last(0),
                    last(1),
                    last(2),
                    run.median_reward_last_100[0],
                    run.median_reward_last_100[1],
                    run.median_reward_last_100[2],
                    run.failed_trials[0],
                    run.failed_trials[1],
                    run.failed_trials[2],
                );
            }
            let log = with_log(r.runs.iter().flat_map(|x| &x.trials), &r.log, "bus")?;
            ("workspace", serde_json::to_value(&r)?, log)
        }
    };
    let run_s = t0.elapsed().as_secs_f64();
    if let Some(p) = &args.trials_out {
        write_trials(&log, p)?;
    }
    let a = &report["agreement"];
    eprintln!(
        "agreement over {} trials: mean |reward - headless reward| {:.5}, max {:.5}, {} outcome mismatch(es), {} refused by the daemon; {:.1} s per trial",
        a["trials"],
        a["mean_abs_reward_diff"].as_f64().unwrap_or(f64::NAN),
        a["max_abs_reward_diff"].as_f64().unwrap_or(f64::NAN),
        a["outcome_mismatches"],
        a["daemon_refusals"],
        a["mean_trial_wall_s"].as_f64().unwrap_or(f64::NAN)
    );
    let r = &report["arm_agreement"];
    eprintln!(
        "against the run with the arm in the loop: the first {} of {} trials had their objects at the same places; on those, {} outcome(s) differ, mean |reward difference| {:.5}, max {:.5}; {} with the same offsets (within 1 um), the largest offset difference {:.1} mm",
        r["aligned_trials"],
        r["trials"],
        r["outcome_mismatches"],
        r["mean_abs_reward_diff"].as_f64().unwrap_or(f64::NAN),
        r["max_abs_reward_diff"].as_f64().unwrap_or(f64::NAN),
        r["same_action"],
        r["max_action_diff_m"].as_f64().unwrap_or(f64::NAN) * 1e3
    );
    if args.json {
        let mut v = report;
        if let Some(o) = v.as_object_mut() {
            o.remove("log");
            o.insert("experiment".into(), serde_json::json!(experiment));
            o.insert("mode".into(), serde_json::json!("full_system"));
            o.insert("run_s".into(), serde_json::json!(run_s));
            if let Some(runs) = o.get_mut("runs").and_then(|r| r.as_array_mut()) {
                for r in runs {
                    if let Some(r) = r.as_object_mut() {
                        r.remove("trials");
                    }
                }
            }
        }
        println!("{v}");
    }
    Ok(())
}
