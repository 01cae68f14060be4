//! `apprentice-learner lift`: paper 003's Fig. 8, guided against random
//! exploration over seeded experiments.

use std::path::PathBuf;

use apprentice_daemon::files::BadInput;

use crate::{AnyError, progress};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum LiftExploration {
    /// Algorithm 1 only.
    Guided,
    /// Random exploration only.
    Random,
    /// Both (Fig. 8's comparison).
    Both,
}

#[derive(Debug, clap::Args)]
pub(crate) struct LiftArgs {
    /// Which exploration(s) to report (both are computed: milliseconds).
    #[arg(long, value_enum, default_value = "both")]
    pub(crate) exploration: LiftExploration,
    /// First seed.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Number of seeds (the paper: 100 experiments).
    #[arg(long, default_value_t = 100, value_parser = apprentice_daemon::numeric::count_u64)]
    pub(crate) seeds: u64,
    /// Iterations per experiment (the paper: 100; default from the config).
    #[arg(long, value_parser = apprentice_daemon::numeric::count)]
    pub(crate) iterations: Option<usize>,
    /// Lift configuration (TOML: [sim], [learning], [experiment]; default
    /// the built-in one).
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Write the whole report (every seed, every iteration) as JSON here.
    #[arg(long)]
    pub(crate) report: Option<PathBuf>,
    /// Draw Fig. 8 (SVG).
    #[arg(long)]
    pub(crate) plot: Option<PathBuf>,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub(crate) json: bool,
}

/// Reads a lift configuration file (TOML), naming the file in errors.
pub(crate) fn lift_config(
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
pub(crate) fn lift(args: &LiftArgs) -> Result<(), AnyError> {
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
