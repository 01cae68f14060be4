//! `apprentice-learner`: learns task models from stored demonstrations, at
//! low priority (nice 10, SCHED_BATCH: never competing with the RT loops).
//!
//! ```text
//! apprentice-learner learn --store DIR --task T [--model-out FILE] [--goal x,y,z] [--start x,y,z] [--duration S]
//!                          [--publish [--prefix P] [--model-id N]] [--plot F.svg] [--json]
//! apprentice-learner teach --store DIR --task T [--demos N] [--obstacle-demos N] [--seed S]
//! apprentice-learner grasp [--experiment fixed-object|workspace] [--seed S] [--seeds N] [--trials T] [--plot F.svg] [--json]
//!                          [--bus [--prefix P] [--demo-timeout S]]
//! apprentice-learner lift [--exploration guided|random|both] [--seed S] [--seeds N] [--iterations N]
//!                         [--config F.toml] [--report F.json] [--plot F.svg] [--json]
//! ```
//!
//! `lift` runs paper 003's Fig. 8 (guided against random exploration over
//! seeded experiments, [`apprentice_learner::lift::experiment`]).
//!
//! `grasp --bus` runs the experiment through the real processes (a daemon,
//! sim-servo and sim-world on the prefix, a teacher answering requests):
//! [`apprentice_learner::bus::grasp_world`].
//!
//! `learn` writes the model in the file format of `apprentice model push`
//! (explicit nominal points at the daemon's task period, one obstacle term
//! per class, and the DMP) and prints the report; with `--publish` it also
//! hands the model to the daemon on the bus and waits for its verdict
//! ([`apprentice_learner::bus::handoff`]). `teach` stores demonstrations by the
//! simulated teacher ([`apprentice_learner::lfd::teacher`]).

use std::cell::RefCell;
use std::path::PathBuf;
use std::process::ExitCode;
use std::rc::Rc;

use apprentice_daemon::files::BadInput;
use apprentice_daemon::tgp::mpc::utility::ObstacleDims;
use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_learner::bus::grasp_world::Agreement;
use apprentice_learner::bus::handoff::{Handoff, Verdict};
use apprentice_learner::iedl::arm_world::ArmWorld;
use apprentice_learner::lfd::demo::{DemoObstacle, Store};
use apprentice_learner::lfd::pipeline::{
    Generalise, LearnedTask, PipelineConfig, TaskReport, learn_task,
};
use apprentice_learner::lfd::teacher::{Lesson, demonstrate};
use clap::{Parser, Subcommand};
use nalgebra::Vector3;

/// Apprentice learner.
#[derive(Debug, Parser)]
#[command(name = "apprentice-learner", version)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Learn a task from its demonstrations and write its model.
    Learn(LearnArgs),
    /// Run a grasp experiment of paper 000: headless (the learner, the
    /// simulated teacher and the task model in this process), or with
    /// --bus through the daemon, sim-servo, sim-world and a teacher.
    Grasp(GraspArgs),
    /// Paper 003's Fig. 8: guided (Algorithm 1) against random exploration
    /// over seeded experiments of the simulated lift, and the learned
    /// policy in closed loop.
    Lift(LiftArgs),
    /// Store demonstrations by the simulated teacher.
    Teach {
        /// Demonstration store.
        #[arg(long)]
        store: PathBuf,
        /// Task name.
        #[arg(long)]
        task: String,
        /// Demonstrations without an obstacle.
        #[arg(long, default_value_t = 4, value_parser = apprentice_daemon::numeric::count)]
        demos: usize,
        /// Demonstrations with a static red obstacle near the path.
        #[arg(long, default_value_t = 3, value_parser = apprentice_daemon::numeric::count)]
        obstacle_demos: usize,
        /// Seed of the first demonstration.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum GraspExperiment {
    /// Fig. 5 and 6: a fixed object, one demonstration, 60 trials of
    /// self-improvement of the two offsets, against random search.
    FixedObject,
    /// Paper 001, 6.5 (Fig. 7 and 8): objects anywhere in a 10 x 60 cm
    /// area, 600 trials, the robot asking for demonstrations itself.
    Workspace,
}

#[derive(Debug, clap::Args)]
struct GraspArgs {
    /// Which experiment.
    #[arg(long, value_enum, default_value = "fixed-object")]
    experiment: GraspExperiment,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of seeds (seed, seed + 1, ...; default 10, with --bus 1).
    #[arg(long, value_parser = apprentice_daemon::numeric::count_u64)]
    seeds: Option<u64>,
    /// Trials (fixed-object: after the demonstration; default 60, with
    /// --bus 35; the workspace: 600).
    #[arg(long, value_parser = apprentice_daemon::numeric::count)]
    trials: Option<usize>,
    /// Run through the real processes on the bus (the daemon executes each
    /// primitive on the servo, sim-world judges it, a teacher answers the
    /// demonstration requests); the headless run of the same seeds is
    /// reported beside it.
    #[arg(long)]
    bus: bool,
    /// Headless with the arm in the loop: every primitive runs through the
    /// daemon's loops and the sim-servo's dynamics in this process (in
    /// lockstep on simulated time), and the scene judges the measured
    /// flange, as on the bus.
    #[arg(long, conflicts_with = "bus")]
    arm: bool,
    /// Bus prefix with --bus (default: $APPRENTICE_BUS_PREFIX, else
    /// apprentice_).
    #[arg(long)]
    prefix: Option<String>,
    /// With --bus: seconds to wait for a demonstration (default: as long
    /// as it takes).
    #[arg(long, value_parser = apprentice_daemon::numeric::timeout_s)]
    demo_timeout: Option<f64>,
    /// Draw the reward curves and the offsets tried (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write every trial of the first seed (the decision, its indicator,
    /// the action and the outcome) to this file, one JSON object per line.
    #[arg(long)]
    trials_out: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LiftExploration {
    /// Algorithm 1 only.
    Guided,
    /// Random exploration only.
    Random,
    /// Both (Fig. 8's comparison).
    Both,
}

#[derive(Debug, clap::Args)]
struct LiftArgs {
    /// Which exploration(s) to report (both are computed: milliseconds).
    #[arg(long, value_enum, default_value = "both")]
    exploration: LiftExploration,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of seeds (the paper: 100 experiments).
    #[arg(long, default_value_t = 100, value_parser = apprentice_daemon::numeric::count_u64)]
    seeds: u64,
    /// Iterations per experiment (the paper: 100; default from the config).
    #[arg(long, value_parser = apprentice_daemon::numeric::count)]
    iterations: Option<usize>,
    /// Lift configuration (TOML: [sim], [learning], [experiment]; default
    /// the built-in one).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the whole report (every seed, every iteration) as JSON here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Draw Fig. 8 (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the figures as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct LearnArgs {
    /// Demonstration store (one directory per task).
    #[arg(long)]
    store: PathBuf,
    /// Task name.
    #[arg(long)]
    task: String,
    /// The daemon's task configuration (attraction, obstacle classes,
    /// period; default: the embedded config/task.toml).
    #[arg(long)]
    task_config: Option<PathBuf>,
    /// Write the model here (default: <store>/<task>/model.toml).
    #[arg(long)]
    model_out: Option<PathBuf>,
    /// Model id (> 0; default: with --publish one above the ids the daemon
    /// holds, else 1).
    #[arg(long)]
    model_id: Option<u64>,
    /// Publish the model to the daemon on the bus and wait for its verdict
    /// (exit code 3 if it refuses the model).
    #[arg(long)]
    publish: bool,
    /// Bus prefix (default: $APPRENTICE_BUS_PREFIX, else apprentice_).
    #[arg(long)]
    prefix: Option<String>,
    /// Seconds to wait for the daemon's verdict with --publish.
    #[arg(long, default_value_t = 30.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    timeout: f64,
    /// The DMP's new start, goal and duration.
    #[command(flatten)]
    to: Generalise,
    /// Also draw the demonstrations, the nominal trajectory with its
    /// band and the obstacle response to this SVG file.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    json: bool,
}

/// nice 10 and SCHED_BATCH: the learner yields to everything interactive
/// and never to the RT loops' detriment.
fn lower_priority() {
    // SAFETY: plain syscalls on this process with valid arguments.
    unsafe {
        let _ = libc::setpriority(libc::PRIO_PROCESS, 0, 10);
        let param = libc::sched_param { sched_priority: 0 };
        let _ = libc::sched_setscheduler(0, libc::SCHED_BATCH, &param);
    }
}

type AnyError = Box<dyn std::error::Error>;

fn main() -> ExitCode {
    lower_priority();
    let cli: Cli = apprentice_daemon::numeric::parse_args();
    let r = match cli.command {
        Cmd::Learn(args) => learn(&args).map(|adopted| {
            if adopted {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(3)
            }
        }),
        Cmd::Teach {
            store,
            task,
            demos,
            obstacle_demos,
            seed,
        } => teach(&store, &task, demos, obstacle_demos, seed).map(|()| ExitCode::SUCCESS),
        Cmd::Grasp(args) => grasp(&args).map(|()| ExitCode::SUCCESS),
        Cmd::Lift(args) => lift(&args).map(|()| ExitCode::SUCCESS),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("apprentice-learner: {e}");
            // 2: unusable input (a file, a config); 1: a failure
            // (docs/LIMITS.md).
            ExitCode::from(if apprentice_learner::is_bad_input(e.as_ref()) {
                2
            } else {
                1
            })
        }
    }
}

fn progress(len: u64, what: &str) -> Result<indicatif::ProgressBar, AnyError> {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len}, {elapsed} elapsed, eta {eta}",
        )
        .map_err(|e| e.to_string())?
        .progress_chars("=> "),
    );
    bar.set_message(what.to_owned());
    Ok(bar)
}

/// Reads a lift configuration file (TOML), naming the file in errors.
fn lift_config(
    path: Option<&std::path::Path>,
) -> Result<apprentice_learner::lift::qlearn::LiftConfig, AnyError> {
    let cfg: apprentice_learner::lift::qlearn::LiftConfig = match path {
        Some(p) => {
            let text = apprentice_daemon::files::read_to_string_limited(
                p,
                apprentice_daemon::files::MAX_CONFIG_FILE_BYTES,
            )
            .map_err(|e| BadInput(format!("{}: {e}", p.display())))?;
            toml::from_str(&text).map_err(|e| BadInput(format!("{}: {e}", p.display())))?
        }
        None => Default::default(),
    };
    cfg.validate().map_err(|e| {
        BadInput(match path {
            Some(p) => format!("{}: {e}", p.display()),
            None => e.to_string(),
        })
    })?;
    Ok(cfg)
}

/// `lift`: Fig. 8 over seeds.
fn lift(args: &LiftArgs) -> Result<(), AnyError> {
    use apprentice_learner::lift::experiment::{ExplorationReport, Learner, lift_report};
    use apprentice_learner::lift::qlearn::StateInput;
    if args.seeds == 0 || args.seeds > 10_000 {
        return Err(format!("--seeds {}: must be 1..=10000", args.seeds).into());
    }
    let mut cfg = lift_config(args.config.as_deref())?;
    if let Some(n) = args.iterations {
        if !(1..=100_000).contains(&n) {
            return Err(format!("--iterations {n}: must be 1..=100000").into());
        }
        cfg.experiment.iterations = n;
        if cfg.experiment.extended_iterations != 0 {
            cfg.experiment.extended_iterations = cfg.experiment.extended_iterations.max(n);
        }
    }
    let seeds: Vec<u64> = (args.seed..args.seed.saturating_add(args.seeds)).collect();
    let bar = progress(5 * seeds.len() as u64, "lift experiments")?;
    let t0 = std::time::Instant::now();
    let report = lift_report(&cfg, &seeds, || bar.inc(1))?;
    bar.finish_and_clear();
    let run_s = t0.elapsed().as_secs_f64();
    // The output directories are made once the run has succeeded.
    for p in [&args.plot, &args.report].into_iter().flatten() {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
    }
    if let Some(p) = &args.plot {
        apprentice_learner::lift::plot::plot_lift(&report, p)?;
    }
    if let Some(p) = &args.report {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    let shown: Vec<&ExplorationReport> = match args.exploration {
        LiftExploration::Guided => vec![&report.guided],
        LiftExploration::Random => vec![&report.random],
        LiftExploration::Both => vec![&report.guided, &report.random],
    };
    if args.json {
        // The figures; the per-iteration curves are left to --report.
        let mut v = serde_json::to_value(&report)?;
        let drop_curves = |e: &mut serde_json::Value| {
            if let Some(e) = e.as_object_mut() {
                for long in [
                    "mean_optimal_states",
                    "first_seed_optimal_states",
                    "reached_fraction",
                ] {
                    e.remove(long);
                }
            }
        };
        if let Some(o) = v.as_object_mut() {
            for key in ["guided", "random"] {
                let keep = shown.iter().any(|r| {
                    serde_json::to_value(r.exploration).ok() == Some(serde_json::json!(key))
                });
                let variant = o.get_mut("variant").and_then(|x| x.as_object_mut());
                if !keep {
                    variant.map(|x| x.remove(key));
                    o.remove(key);
                    continue;
                }
                if let Some(e) = variant.and_then(|x| x.get_mut(key)) {
                    drop_curves(e);
                }
                if let Some(e) = o.get_mut(key) {
                    drop_curves(e);
                }
            }
            o.insert("run_s".into(), serde_json::json!(run_s));
            o.insert(
                "plot_file".into(),
                serde_json::json!(args.plot.as_ref().map(|p| p.display().to_string())),
            );
            o.insert(
                "report_file".into(),
                serde_json::json!(args.report.as_ref().map(|p| p.display().to_string())),
            );
        }
        println!("{v}");
        return Ok(());
    }
    println!(
        "lift (paper 003, Fig. 8): {} seeds from {}, {} iterations each (and {} uncut), {} states x {} actions ({run_s:.2} s)",
        seeds.len(),
        args.seed,
        report.iterations,
        report.extended_iterations,
        report.states,
        report.hand_steps_m.len()
    );
    println!(
        "  optimal hand steps per state: {} mm",
        report
            .optimal_hand_steps_m
            .iter()
            .map(|v| format!("{:+.0}", v * 1e3))
            .collect::<Vec<_>>()
            .join(" ")
    );
    for e in &shown {
        println!(
            "  {:<7} reached the optimal policy within {} in {}/{} experiments; mean {:.1} (not reached = {}), median {:.1}; uncut mean {:.1}, median {:.1} ({} reached within {}); paper: {}",
            format!("{:?}", e.exploration).to_lowercase(),
            report.iterations,
            e.reached,
            seeds.len(),
            e.mean_iterations_censored,
            report.iterations + 1,
            e.median_iterations_censored,
            e.extended_mean_iterations,
            e.extended_median_iterations,
            e.extended_reached,
            report.extended_iterations,
            match e.exploration {
                apprentice_learner::lift::qlearn::Exploration::Guided => "within 40",
                apprentice_learner::lift::qlearn::Exploration::Random => "more than 100",
            }
        );
    }
    for c in &report.closed_loop {
        println!(
            "  closed loop, {:<30} mean |incl| {:.2} deg, p95 {:.2} deg, max {:.2} deg, within {:.2} deg {:.1} %, resets {}",
            c.controller,
            c.mean_abs_inclination_rad.to_degrees(),
            c.p95_abs_inclination_rad.to_degrees(),
            c.max_abs_inclination_rad.to_degrees(),
            c.bound_rad.to_degrees(),
            c.within_bound_fraction * 100.0,
            c.resets
        );
    }
    let v = &report.variant;
    println!(
        "  the same experiments with the {} state{}:",
        match v.state_input {
            StateInput::Measured => "measured",
            StateInput::Predicted => "predicted",
        },
        match v.state_input {
            StateInput::Predicted => format!(
                " (the person extrapolated one step at their velocity over {} steps)",
                v.prediction_window_steps
            ),
            StateInput::Measured => String::new(),
        }
    );
    let variant_shown = shown.iter().map(|e| match e.exploration {
        apprentice_learner::lift::qlearn::Exploration::Guided => &v.guided,
        apprentice_learner::lift::qlearn::Exploration::Random => &v.random,
    });
    for e in variant_shown {
        println!(
            "  {:<7} within {}: {}/{} experiments, mean {:.1}, median {:.1}; uncut mean {:.1}",
            format!("{:?}", e.exploration).to_lowercase(),
            report.iterations,
            e.reached,
            seeds.len(),
            e.mean_iterations_censored,
            e.median_iterations_censored,
            e.extended_mean_iterations,
        );
    }
    for c in report.closed_loop.iter().take(2).chain(&v.closed_loop) {
        println!(
            "  closed loop, {:<46} mean |incl| {:.3} deg, p95 {:.3} deg, max {:.3} deg",
            c.controller,
            c.mean_abs_inclination_rad.to_degrees(),
            c.p95_abs_inclination_rad.to_degrees(),
            c.max_abs_inclination_rad.to_degrees(),
        );
    }
    println!(
        "  closed loop of the policy after N iterations ({} seeds, each against its own person for {:.0} s): mean |incl| / p95, deg; RMS hand-step change, mm",
        seeds.len(),
        cfg.experiment.closed_loop_s
    );
    for c in &report.closed_loop_curves {
        let cells: Vec<String> = c
            .iterations
            .iter()
            .enumerate()
            .map(|(i, n)| {
                format!(
                    "N={n}: {:.3}/{:.3} {:.1}",
                    c.mean_abs_inclination_rad[i].to_degrees(),
                    c.p95_abs_inclination_rad[i].to_degrees(),
                    c.rms_hand_step_change_m[i] * 1e3
                )
            })
            .collect();
        println!(
            "    {:<37} {}",
            format!(
                "{}, {} state",
                match c.learner {
                    Learner::TabularGuided => "tabular (guided)",
                    Learner::ContinuousRandom => "continuous (random)",
                },
                match c.state_input {
                    StateInput::Measured => "measured",
                    StateInput::Predicted => "predicted",
                }
            ),
            cells.join("  ")
        );
    }
    if let Some(p) = &args.plot {
        println!("plot: {}", p.display());
    }
    if let Some(p) = &args.report {
        println!("report: {}", p.display());
    }
    Ok(())
}

fn grasp(args: &GraspArgs) -> Result<(), AnyError> {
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
fn write_trials<T: serde::Serialize>(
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
fn print_arm(arm: Option<&Agreement>) {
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
fn print_experiment_json(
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

fn grasp_workspace(args: &GraspArgs) -> Result<(), AnyError> {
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

fn grasp_fixed_object(args: &GraspArgs) -> Result<(), AnyError> {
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
fn with_log<'a, T: serde::Serialize + 'a>(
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
fn grasp_bus(args: &GraspArgs, seeds: u64) -> Result<(), AnyError> {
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

fn task_config(path: Option<PathBuf>) -> Result<TaskConfig, AnyError> {
    Ok(match path {
        Some(p) => TaskConfig::from_file(&p)?,
        None => TaskConfig::embedded()?,
    })
}

fn teach(
    store: &std::path::Path,
    task: &str,
    demos: usize,
    obstacle_demos: usize,
    seed: u64,
) -> Result<(), AnyError> {
    let config = task_config(None)?;
    let pipeline = PipelineConfig::from_task_config(&config);
    let store = Store::new(store);
    let lesson = Lesson::default();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // The teacher avoids red obstacles with its own, elongated covariance,
    // wide enough that the flange (4 cm) passes the column (5 cm) with room
    // to spare: about 15 cm between the centres across the short axis.
    let (red_name, red) = pipeline
        .classes
        .first()
        .cloned()
        .ok_or("the task config has no obstacle class")?;
    let mut teacher_red = red;
    let t = nalgebra::Matrix2::new(
        0.06f64.powi(2),
        0.3 * 0.06 * 0.045,
        0.3 * 0.06 * 0.045,
        0.045f64.powi(2),
    );
    teacher_red
        .theta_m2
        .fixed_view_mut::<2, 2>(0, 0)
        .copy_from(&t);
    for i in 0..demos {
        let s = seed + i as u64;
        let d = demonstrate(&lesson, s, None, pipeline.attraction_per_m2)?;
        let e = store.add(
            task,
            &format!("plain_{s}"),
            &d,
            &format!("teacher:{s}"),
            vec![],
            now,
        )?;
        println!(
            "stored {} ({} samples, {:.2} s)",
            e.name, e.samples, e.duration_s
        );
    }
    // Obstacles beside the path at a few places along it (phase, offset in
    // x, m): far enough out that the teacher's detour is continuous
    // (teacher::MAX_PATH_STEP_M; closer ones make it jump).
    let spots = [(0.45, 0.08), (0.55, -0.07), (0.5, 0.09), (0.6, -0.08)];
    for i in 0..obstacle_demos {
        let s = seed + 100 + i as u64;
        let (phase, offset) = spots[i % spots.len()];
        let p = lesson.path(phase);
        let y = Vector3::new(p.x + offset, p.y, 0.0);
        let d = demonstrate(
            &lesson,
            s,
            Some((&teacher_red, y)),
            pipeline.attraction_per_m2,
        )?;
        let obstacle = DemoObstacle {
            class: red_name.clone(),
            base_p_m: [y.x, y.y, y.z],
        };
        let e = store.add(
            task,
            &format!("{red_name}_{s}"),
            &d,
            &format!("teacher:{s}"),
            vec![obstacle],
            now,
        )?;
        println!(
            "stored {} ({} samples, {:.2} s, {red_name} obstacle at ({:.3}, {:.3}))",
            e.name, e.samples, e.duration_s, y.x, y.y
        );
    }
    Ok(())
}

/// `learn`; returns false when the daemon refused the published model.
fn learn(args: &LearnArgs) -> Result<bool, AnyError> {
    let LearnArgs {
        store: store_dir,
        task,
        task_config: task_config_path,
        model_out,
        model_id,
        publish,
        prefix,
        timeout,
        to,
        plot,
        json,
    } = args;
    let json = *json;
    if let Some(d) = to.duration_s
        && !(d.is_finite() && d > 0.0 && d <= 40.0)
    {
        return Err(format!("--duration {d}: must be a number of seconds in (0, 40]").into());
    }
    if *model_id == Some(0) {
        return Err("--model-id must be > 0".into());
    }
    if !(timeout.is_finite() && *timeout > 0.0) {
        return Err(format!("--timeout {timeout}: must be a positive number of seconds").into());
    }
    let config = task_config(task_config_path.clone())?;
    let pipeline = PipelineConfig::from_task_config(&config);
    let store = Store::new(store_dir);
    let demos = store.load(task)?;
    if demos.is_empty() {
        return Err(format!(
            "no demonstrations of task {task:?} in {} (apprentice teach list)",
            store_dir.display()
        )
        .into());
    }
    // Attach before the (long) learning, so a missing daemon or a busy
    // model publisher is reported at once.
    let mut handoff = match publish {
        true => {
            let mut h = Handoff::connect(prefix.as_deref(), "learner")?;
            h.status()?;
            Some(h)
        }
        false => None,
    };
    let t0 = std::time::Instant::now();
    let learned = learn_task(task, &demos, &pipeline)?;
    let learn_s = t0.elapsed().as_secs_f64();
    let points = learned.nominal_points(to, pipeline.period_s, pipeline.dmp_dt_s)?;
    let model_id = match (model_id, handoff.as_mut()) {
        (Some(id), _) => *id,
        (None, Some(h)) => h.next_model_id()?,
        (None, None) => 1,
    };
    let mut model = learned
        .task_model(&config, model_id, &points)
        .ok_or_else(|| {
            format!(
                "the learned task does not fit a task model ({} points, at most {}; {} DMP weights per axis, at most {})",
                points.len(),
                shm_schemas::MAX_MODEL_POINTS,
                pipeline.dmp.n_weights_per_dim,
                shm_schemas::MAX_DMP_WEIGHTS_PER_DIM
            )
        })?;
    let out = model_out
        .clone()
        .unwrap_or_else(|| store_dir.join(task).join("model.toml"));
    std::fs::write(&out, model_toml(&learned, &points, model_id))
        .map_err(|e| format!("{}: {e}", out.display()))?;
    if let Some(p) = &plot {
        apprentice_learner::plot::plot_task(&learned, &demos, p)?;
    }
    let verdict = match handoff.as_mut() {
        Some(h) => Some(h.publish_and_wait(
            &mut model,
            std::time::Duration::from_secs_f64(*timeout),
            || {
                if !json {
                    println!(
                        "model {model_id} is valid; the daemon adopts it when the running task ends"
                    );
                }
            },
        )?),
        None => None,
    };
    let adopted = !matches!(verdict, Some(Verdict::Rejected { .. }));
    if json {
        let mut v = serde_json::to_value(&learned.report)?;
        v["model_file"] = serde_json::json!(out.display().to_string());
        v["model_id"] = serde_json::json!(model_id);
        v["model_points"] = serde_json::json!(points.len());
        v["learn_s"] = serde_json::json!(learn_s);
        v["plot_file"] = serde_json::json!(plot.as_ref().map(|p| p.display().to_string()));
        v["handoff"] = verdict_json(verdict.as_ref());
        println!("{v}");
    } else {
        print_report(&learned.report);
        println!(
            "model {model_id}: {} ({} points at {:.0} ms), learned in {learn_s:.1} s",
            out.display(),
            points.len(),
            pipeline.period_s * 1e3
        );
    }
    match &verdict {
        Some(Verdict::Adopted { .. }) if !json => {
            println!("model {model_id} adopted by the daemon")
        }
        Some(Verdict::Rejected { message, .. }) => {
            eprintln!("apprentice-learner: model {model_id} rejected by the daemon: {message}")
        }
        Some(Verdict::NoVerdict { pending }) => {
            return Err(format!(
                "model {model_id}: no verdict within {timeout} s ({})",
                if *pending {
                    "it is still pending: the running task has not ended"
                } else {
                    "the daemon neither adopted nor rejected it"
                }
            )
            .into());
        }
        _ => {}
    }
    Ok(adopted)
}

/// The hand-off outcome for `--json` (null without `--publish`).
fn verdict_json(v: Option<&Verdict>) -> serde_json::Value {
    use serde_json::json;
    let finite = |x: f64| if x.is_finite() { json!(x) } else { json!(null) };
    match v {
        None => json!(null),
        Some(Verdict::Adopted { waited_for_task }) => {
            json!({"outcome": "adopted", "adopted": true, "waited_for_task": waited_for_task})
        }
        Some(Verdict::Rejected {
            rejection: w,
            message,
        }) => json!({
            "outcome": "rejected", "adopted": false, "error": w.code.name(), "message": message,
            "index": w.index, "axis": w.axis, "value": finite(w.value), "limit": finite(w.limit)
        }),
        Some(Verdict::NoVerdict { pending }) => json!({
            "outcome": if *pending { "pending" } else { "timeout" }, "adopted": false
        }),
    }
}

fn model_toml(learned: &LearnedTask, points: &[[f64; 3]], model_id: u64) -> String {
    let mut s = format!(
        "# Learned by apprentice-learner from task {:?}: the DMP rollout of the\n# GP nominal trajectory, and theta per class from eq. 4.\nmodel_id = {model_id}\n\n[nominal]\npoints_m = [\n",
        learned.report.task
    );
    for p in points {
        s.push_str(&format!("  [{}, {}, {}],\n", p[0], p[1], p[2]));
    }
    s.push_str("]\n");
    for (name, c) in &learned.classes {
        let t = c.theta_m2;
        s.push_str(&format!(
            "\n[[obstacle_term]]\nclass = {name:?}\ntheta_m2 = [[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]]\nweight = {}\ndims = {:?}\n",
            t[(0, 0)], t[(0, 1)], t[(0, 2)], t[(1, 0)], t[(1, 1)], t[(1, 2)], t[(2, 0)], t[(2, 1)], t[(2, 2)],
            c.weight,
            match c.dims {
                ObstacleDims::Planar => "planar",
                ObstacleDims::Spatial => "spatial",
            }
        ));
        if c.dims == ObstacleDims::Spatial {
            s.push_str(&format!("top_m = {}\n", c.top_m));
        }
    }
    let d = &learned.dmp;
    let cfg = d.config();
    let v3 = |v: &[f64]| format!("[{}, {}, {}]", v[0], v[1], v[2]);
    s.push_str(&format!(
        "\n# The DMP the points are rolled out from (trained start and goal).\n[dmp]\nexecution_time_s = {}\nalpha_y = {}\nbeta_y = {}\nstart_m = {}\ngoal_m = {}\nweights = [\n",
        d.execution_time_s(),
        cfg.alpha_y,
        cfg.beta_y,
        v3(d.start()),
        v3(d.goal())
    ));
    for dim in 0..d.n_dims() {
        let row: Vec<String> = d
            .weights_of_dim(dim)
            .unwrap_or_default()
            .iter()
            .map(|w| w.to_string())
            .collect();
        s.push_str(&format!("  [{}],\n", row.join(", ")));
    }
    s.push_str("]\n");
    s
}

fn print_report(r: &TaskReport) {
    println!("task {}: {} demonstrations", r.task, r.demonstrations.len());
    for d in &r.demonstrations {
        let s = &d.sampling;
        println!(
            "  {:<14} {:>5} samples {:>6.2} s  dt {:.1} ms (jitter {:.2} ms, {} gaps)  {}",
            d.name,
            s.samples,
            s.duration_s,
            s.median_dt_s * 1e3,
            s.jitter_std_s * 1e3,
            s.gaps.len(),
            if d.obstacles.is_empty() {
                "nominal".to_string()
            } else {
                format!("obstacles: {}", d.obstacles.join(", "))
            }
        );
    }
    let n = &r.nominal;
    println!(
        "mimicking: GP over {} demonstrations, {:.2} s; noise {:.2} / {:.2} / {:.2} mm; length scale {:.2} / {:.2} / {:.2} s; widest band {:.2} mm at {:.2} s",
        n.demonstrations,
        n.duration_s,
        n.noise_std_m[0] * 1e3,
        n.noise_std_m[1] * 1e3,
        n.noise_std_m[2] * 1e3,
        n.length_scale_s[0],
        n.length_scale_s[1],
        n.length_scale_s[2],
        n.max_std_m * 1e3,
        n.max_std_at_s
    );
    println!(
        "imitation: DMP with {} weights per axis reproduces the nominal within {:.3} mm (rms {:.3} mm)",
        r.dmp.weights_per_dim,
        r.dmp.reproduction_max_error_m * 1e3,
        r.dmp.reproduction_rms_error_m * 1e3
    );
    for c in &r.classes {
        if !c.learned {
            println!(
                "emulation: class {} from {} demonstrations: theta not learned, kept (sigma {:.1} x {:.1} cm): {}",
                c.class,
                c.demonstrations,
                c.sigma_principal_m[0] * 100.0,
                c.sigma_principal_m[1] * 100.0,
                c.not_learned.as_deref().unwrap_or("no reason given")
            );
            continue;
        }
        println!(
            "emulation: class {} from {} demonstrations: sigma {:.1} x {:.1} cm, major axis {:.0} deg; loss {:.2} -> {:.2} mm; MSE_R {:.2e} m^2, Pr {:.1} %",
            c.class,
            c.demonstrations,
            c.sigma_principal_m[0] * 100.0,
            c.sigma_principal_m[1] * 100.0,
            c.major_axis_deg,
            c.loss_start_m * 1e3,
            c.loss_m * 1e3,
            c.mse_r_m2,
            c.pr_percent
        );
        for d in &c.deviations {
            println!(
                "  {:<14} deviates up to {:.1} mm from the nominal (at {:.3}, {:.3}, {:.3}); reproduced within {:.1} mm (rms {:.2} mm)",
                d.demo,
                d.max_deviation_m * 1e3,
                d.at_m[0],
                d.at_m[1],
                d.at_m[2],
                d.max_reproduction_error_m * 1e3,
                d.mse_u_m2.sqrt() * 1e3
            );
        }
    }
}
