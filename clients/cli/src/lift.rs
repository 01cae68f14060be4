//! `apprentice learn lift` (paper 003's Fig. 8, run by `apprentice-learner
//! lift`) and `apprentice demo lift`: the learned lift policy live on the
//! simulated robot through the daemon.
//!
//! # `demo lift`
//!
//! The daemon and the sim-servo are started; the Q policy is learned here
//! (guided exploration, the paper's 100 iterations, pure and instant) and a
//! scripted person ([`ScriptedPerson`], the one the learning ran against)
//! lifts and lowers their end of the table in this process. Each decision
//! step, as in the learning iterations:
//!
//! 1. the inclination is computed from the person's end height `Z1` and
//!    the robot's end `Z2` = the **measured** flange height (the daemon
//!    status' `base_p_ee_m`) above the flange's start height (with
//!    `--predict`, `Z1` is the person's end one step ahead, extrapolated
//!    at their recent velocity: `PersonPredictor`);
//!    with `--continuous` the policy is the continuous learner's (any hand
//!    step, `lift::continuous`), learned in the same 100 iterations;
//! 2. the policy picks the hand step for that inclination's state and the
//!    daemon moves the flange by it (a `MoveCartesian` of the hand target;
//!    x, y and the orientation kept), and the step waits for the arrival;
//! 3. the person moves on by `step_s` of their profile (the person keeps
//!    step with the robot's decisions, as in Algorithm 1's iterations: the
//!    wall clock runs slower than the person's time, ~0.4 s per 0.1 s step,
//!    the daemon's shortest Cartesian motion being 0.3 s);
//! 4. the inclination after the step is logged; beyond the reset
//!    inclination the table is levelled (the hand moved to the person's
//!    height) and counted, as in the simulated lift.
//!
//! The report gives the live statistics beside the same policy on the
//! simulated lift (same person) and a robot that holds still (same person),
//! and the share of steps within the stated bound
//! (`experiment.inclination_bound_rad`, 1.5 cm over the 0.8 m table).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use apprentice_learner::lift::continuous::learn_continuous;
use apprentice_learner::lift::experiment::{ClosedLoopStats, InclinationLog, closed_loop};
use apprentice_learner::lift::qlearn::{
    Exploration, LiftConfig, PersonPredictor, ScriptedPerson, StateInput, inclination_rad,
    optimal_policy, policy_hand_step_m, state_inclination_rad,
};
use serde_json::json;
use shm_schemas::{CartesianTarget, CommandKind, CommandRequest, DaemonStatus, target_flags};

use crate::AnyError;
use crate::client::{ClientError, DaemonClient};
use crate::supervise::{Stack, UpOptions};

/// The flange's start position for the lift, base frame, m: in front of the
/// robot, low enough that the person's highest lift (about 0.25 m above
/// rest) stays well inside the Panda's reach.
pub const LIFT_START_M: [f64; 3] = [0.40, 0.0, 0.30];

/// The person's seed for a demo seed (the closed-loop seed of the learner's
/// report, so `apprentice learn lift --seed N` and `demo lift --seed N`
/// show the same person).
pub fn person_seed(seed: u64) -> u64 {
    seed.wrapping_add(0x00C1_05ED)
}

/// Options of `apprentice learn lift`.
pub struct LearnLiftOptions<'a> {
    /// guided, random or both.
    pub exploration: Option<&'a str>,
    /// First seed.
    pub seed: Option<u64>,
    /// Seeds.
    pub seeds: Option<u64>,
    /// Iterations per experiment.
    pub iterations: Option<usize>,
    /// The full report (JSON; default: in [`results_dir`]).
    pub report: Option<&'a std::path::Path>,
    /// Fig. 8 (SVG; default: in [`results_dir`]).
    pub plot: Option<&'a std::path::Path>,
    /// The lift configuration (TOML), default the built-in one.
    pub config: Option<&'a std::path::Path>,
    /// One JSON object.
    pub json: bool,
}

/// Where `learn lift` writes its report and figure unless told:
/// `$XDG_DATA_HOME/apprentice/results/lift`, else
/// `~/.local/share/apprentice/results/lift` (`None` without either). An
/// empty or relative `XDG_DATA_HOME` is ignored, as the XDG spec says.
pub fn results_dir() -> Option<std::path::PathBuf> {
    let xdg = std::env::var_os("XDG_DATA_HOME")
        .map(std::path::PathBuf::from)
        .filter(|p| p.is_absolute());
    let base = match xdg {
        Some(p) => p,
        None => std::path::PathBuf::from(std::env::var_os("HOME")?).join(".local/share"),
    };
    Some(base.join("apprentice/results/lift"))
}

/// `apprentice learn lift`: runs `apprentice-learner lift` (low priority)
/// and relays its output.
pub fn learn(o: &LearnLiftOptions) -> Result<ExitCode, AnyError> {
    let mut args = vec!["lift".to_string()];
    if let Some(e) = o.exploration {
        args.extend(["--exploration".into(), e.into()]);
    }
    if let Some(s) = o.seed {
        args.extend(["--seed".into(), s.to_string()]);
    }
    if let Some(n) = o.seeds {
        args.extend(["--seeds".into(), n.to_string()]);
    }
    if let Some(n) = o.iterations {
        args.extend(["--iterations".into(), n.to_string()]);
    }
    if let Some(p) = o.config {
        args.extend(["--config".into(), p.display().to_string()]);
    }
    // The one not given goes beside the one given, or both to the
    // results directory (the learner makes it once the run succeeded).
    let beside = o.report.or(o.plot).map(|p| match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => std::path::PathBuf::from("."),
    });
    let default_dir = beside.or_else(results_dir);
    for (flag, path, default_name) in [
        ("--report", o.report, "report.json"),
        ("--plot", o.plot, "fig8.svg"),
    ] {
        let path = path
            .map(|p| p.to_owned())
            .or_else(|| default_dir.as_ref().map(|d| d.join(default_name)));
        if let Some(p) = path {
            args.extend([flag.into(), p.display().to_string()]);
        }
    }
    if o.json {
        args.push("--json".into());
    }
    let bin = crate::supervise::sibling_binary("apprentice-learner")?;
    let status = std::process::Command::new(&bin)
        .args(&args)
        .status()
        .map_err(|e| format!("{}: {e}", bin.display()))?;
    Ok(ExitCode::from(
        status
            .code()
            .and_then(|c| u8::try_from(c).ok())
            .unwrap_or(1),
    ))
}

/// Options of `apprentice demo lift`.
pub struct DemoLiftOptions {
    /// The policy's learning seed (the person's is derived from it).
    pub seed: u64,
    /// The person's time to run, s.
    pub duration_s: f64,
    /// The state from the predicted inclination (beyond the paper).
    pub predict: bool,
    /// The continuous learner instead of the tabular one (beyond the
    /// paper).
    pub continuous: bool,
    /// One JSON object.
    pub json: bool,
}

/// Sends a Cartesian move and waits for it; a motion the daemon stopped
/// for a reason that says nothing about the target (a stale joint state on
/// a busy host) is retried twice.
fn move_to(
    c: &mut DaemonClient,
    p_m: [f64; 3],
    quat_xyzw: [f64; 4],
) -> Result<DaemonStatus, ClientError> {
    use shm_schemas::ErrorCode as E;
    let req = CommandRequest {
        kind: CommandKind::MoveCartesian as u32,
        target: CartesianTarget {
            base_p_target_m: p_m,
            base_quat_target_xyzw: quat_xyzw,
            flags: target_flags::HAS_ORIENTATION,
            ..CartesianTarget::default()
        },
        ..CommandRequest::default()
    };
    let mut tries = 0;
    loop {
        let r = c
            .request(req, Duration::from_secs(3))
            .and_then(|r| c.wait_motion(r.motion_id, Duration::from_secs(10)));
        match r {
            Err(ClientError::MotionFailed {
                code: E::JointStateStale | E::FollowingError | E::Cancelled | E::NotReady,
                ..
            }) if tries < 2 => {
                tries += 1;
                // The daemon stopped the arm by itself; this unattended
                // demo resumes it explicitly before trying again.
                c.resume_after_fault(Duration::from_secs(5))?;
            }
            other => return other,
        }
    }
}

fn stats_json(s: &ClosedLoopStats) -> serde_json::Value {
    serde_json::to_value(s).unwrap_or(serde_json::Value::Null)
}

/// `apprentice demo lift`.
pub fn demo(up: &UpOptions, o: &DemoLiftOptions) -> Result<ExitCode, AnyError> {
    if !(o.duration_s.is_finite() && o.duration_s > 0.0 && o.duration_s <= 600.0) {
        return Err(format!(
            "--duration {}: must be a number of seconds in (0, 600]",
            o.duration_s
        )
        .into());
    }
    let mut cfg = LiftConfig::default();
    if o.predict {
        cfg.learning.state_input = StateInput::Predicted;
    }
    cfg.validate()?;
    let l = &cfg.learning;
    // On stderr: the JSON summary on stdout stays one object.
    let progress = apprentice_daemon::progress::Progress::new("demo lift", None);
    progress.set_message("learning the policy");
    // Learn the policy: the paper's budget, guided exploration (or the
    // continuous learner's random exploration).
    let run = apprentice_learner::lift::qlearn::learn(
        &cfg,
        Exploration::Guided,
        cfg.experiment.iterations,
        o.seed,
    )?;
    let continuous = if o.continuous {
        Some(learn_continuous(&cfg, cfg.experiment.iterations, o.seed)?)
    } else {
        None
    };
    let length_m = cfg.sim.table_length_m;
    let policy = |inc: f64| match &continuous {
        Some(q) => Ok(q.hand_step_m(inc, length_m)),
        None => policy_hand_step_m(&run.q, inc, l),
    };
    let optimal = optimal_policy(&cfg);
    let policy_optimal = run.q.states_matching(&optimal) == l.states;
    // The hand step at each state's representative inclination.
    let policy_steps_m: Vec<f64> = (0..l.states)
        .map(|s| {
            let k = s as f64 - (l.states / 2) as f64;
            policy(k * l.inclination_bin_rad)
        })
        .collect::<Result<_, _>>()?;
    let n = (o.duration_s / cfg.sim.step_s).ceil().max(1.0) as usize;
    progress.set_message("the simulated runs");
    let pseed = person_seed(o.seed);
    let bound = cfg.experiment.inclination_bound_rad;
    // The same policy and person on the simulated lift, and holding still.
    let simulated = closed_loop(
        &cfg,
        "learned policy, simulated hand",
        pseed,
        o.duration_s,
        policy,
    )?;
    let still = closed_loop(&cfg, "robot holds still", pseed, o.duration_s, |_| Ok(0.0))?;

    if !o.json {
        eprintln!("apprentice: starting apprentice-daemon and apprentice-sim-servo ...");
    }
    progress.set_message("starting the daemon and the servo");
    let mut stack = Stack::start(up)?;
    let mut c = DaemonClient::connect(Some(&stack.prefix))?;
    let s0 = c.status(Duration::from_secs(2))?;
    let quat = s0.base_quat_ee_xyzw;
    let start = move_to(&mut c, LIFT_START_M, quat)?;
    let z0_m = start.base_p_ee_m[2];
    let [x0, y0, _] = LIFT_START_M;
    let mut person = ScriptedPerson::new(&cfg.sim, pseed);
    let mut predictor = PersonPredictor::new(person.z_m());
    let mut log = InclinationLog::new(&cfg, bound);
    // The hand target above the start height, m (the simulated lift's Z2).
    let mut target_dz_m = person.z_m();
    // The table starts level: the hand at the person's height.
    let mut status = move_to(&mut c, [x0, y0, z0_m + target_dz_m], quat)?;
    let t_person0 = person.t_s();
    let wall0 = Instant::now();
    let mut max_tracking_m = 0.0f64;
    for i in 0..n {
        progress.set_message(format!("decision step {} of {n} on the arm", i + 1));
        let measured_dz = status.base_p_ee_m[2] - z0_m;
        let inc = state_inclination_rad(l, &predictor, measured_dz, cfg.sim.table_length_m);
        let step = policy(inc)?;
        target_dz_m += step;
        status = move_to(&mut c, [x0, y0, z0_m + target_dz_m], quat)
            .map_err(|e| format!("decision step {i}: {e}"))?;
        let z1 = person.advance(cfg.sim.step_s);
        predictor.push(z1);
        let measured_dz = status.base_p_ee_m[2] - z0_m;
        max_tracking_m = max_tracking_m.max((measured_dz - target_dz_m).abs());
        let after = inclination_rad(z1, measured_dz, cfg.sim.table_length_m);
        let reset = after.abs() > cfg.sim.reset_inclination_rad;
        log.push(step, after, reset, z1);
        if reset {
            // The person stops and the table is levelled again.
            target_dz_m = z1;
            status = move_to(&mut c, [x0, y0, z0_m + target_dz_m], quat)
                .map_err(|e| format!("levelling after step {i}: {e}"))?;
        }
        if let Some((name, st)) = stack.exited_child() {
            return Err(format!("{name} exited during the lift ({st}){}", stack.said(name)).into());
        }
    }
    let wall_s = wall0.elapsed().as_secs_f64();
    progress.finish_and_clear();
    let final_status = c.status(Duration::from_secs(2))?;
    stack.stop();
    let live = log.stats(
        "learned policy, daemon (measured flange)",
        person.t_s() - t_person0,
    );
    let within_ok =
        live.resets == 0 && live.max_abs_inclination_rad <= cfg.sim.reset_inclination_rad;
    let beats = live.mean_abs_inclination_rad < still.mean_abs_inclination_rad
        && live.within_bound_fraction > still.within_bound_fraction;
    if o.json {
        println!(
            "{}",
            json!({
                "seed": o.seed,
                "person_seed": pseed,
                "duration_s": o.duration_s,
                "steps": n,
                "step_s": cfg.sim.step_s,
                "wall_s": wall_s,
                "learner": if o.continuous { "continuous_random" } else { "tabular_guided" },
                "continuous_q": continuous,
                "state_input": l.state_input,
                "prediction_window_steps": l.prediction_window_steps,
                // The tabular policy's; the continuous one has no discrete optimum.
                "policy_optimal": (!o.continuous).then_some(policy_optimal),
                "policy_iterations": cfg.experiment.iterations,
                "policy_hand_steps_m": policy_steps_m,
                "optimal_hand_steps_m": optimal.iter().map(|&a| l.hand_steps_m[a]).collect::<Vec<_>>(),
                "bound_rad": bound,
                "reset_inclination_rad": cfg.sim.reset_inclination_rad,
                "flange_start_m": start.base_p_ee_m,
                "max_tracking_error_m": max_tracking_m,
                "live": stats_json(&live),
                "simulated": stats_json(&simulated),
                "hold_still": stats_json(&still),
                "no_reset": within_ok,
                "beats_hold_still": beats,
                "daemon_ik_overruns": final_status.ik_overruns,
                "daemon_stale_events": final_status.stale_events,
            })
        );
    } else {
        println!(
            "lift through the daemon: policy learned {} on the {} state, seed {} ({} iterations; {}), person seed {pseed}",
            if o.continuous {
                "by the continuous learner (random exploration)"
            } else {
                "with guided exploration"
            },
            match l.state_input {
                StateInput::Measured => "measured",
                StateInput::Predicted => "predicted",
            },
            o.seed,
            cfg.experiment.iterations,
            match (o.continuous, policy_optimal) {
                (true, _) => "continuous steps",
                (false, true) => "the optimal policy",
                (false, false) => "not the optimal policy",
            }
        );
        println!(
            "  hand step per state: {} mm",
            policy_steps_m
                .iter()
                .map(|v| format!("{:+.0}", v * 1e3))
                .collect::<Vec<_>>()
                .join(" ")
        );
        println!(
            "  {n} decision steps of {:.1} s over {:.1} s of the person's time ({wall_s:.1} s wall); max |flange - hand target| {:.2} mm",
            cfg.sim.step_s,
            live.duration_s,
            max_tracking_m * 1e3
        );
        for s in [&live, &simulated, &still] {
            println!(
                "  {:<42} mean |incl| {:.2} deg, p95 {:.2} deg, max {:.2} deg, within {:.2} deg {:>5.1} %, resets {}",
                s.controller,
                s.mean_abs_inclination_rad.to_degrees(),
                s.p95_abs_inclination_rad.to_degrees(),
                s.max_abs_inclination_rad.to_degrees(),
                s.bound_rad.to_degrees(),
                s.within_bound_fraction * 100.0,
                s.resets
            );
        }
        println!(
            "  person lifted up to {:.0} mm; {}",
            live.person_max_height_m * 1e3,
            if beats {
                "the policy beats holding still"
            } else {
                "the policy does NOT beat holding still"
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `apprentice demo lift` arguments.
#[derive(Debug, clap::Args)]
pub struct DemoLiftArgs {
    /// The processes started.
    #[command(flatten)]
    pub up: crate::UpArgs,
    /// Seed of the policy's learning (the person's is derived from it).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The person's time to run, s (a lift and a lowering take about 18 s).
    #[arg(long, default_value_t = 20.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    pub duration: f64,
    /// Learn and act on the predicted inclination: the person's end one
    /// step ahead at their recent velocity (beyond the paper; the paper's
    /// robot follows the measured one).
    #[arg(long)]
    pub predict: bool,
    /// Learn and act with the continuous learner: any hand step, a
    /// quadratic Q (beyond the paper; its future work).
    #[arg(long)]
    pub continuous: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl DemoLiftArgs {
    /// The options of [`demo`].
    pub fn options(&self) -> DemoLiftOptions {
        DemoLiftOptions {
            seed: self.seed,
            duration_s: self.duration,
            predict: self.predict,
            continuous: self.continuous,
            json: self.json,
        }
    }
}

/// `apprentice learn lift`'s own options (flattened into `apprentice learn`).
#[derive(Debug, clap::Args)]
pub struct LearnLiftArgs {
    /// Which exploration to report: guided, random or both.
    #[arg(long, value_parser = ["guided", "random", "both"])]
    pub exploration: Option<String>,
    /// Write the whole report (every seed and iteration) as
    /// JSON here (default: report.json beside --plot, else in
    /// ~/.local/share/apprentice/results/lift or under $XDG_DATA_HOME;
    /// Fig. 8 goes beside the report as fig8.svg unless --plot says
    /// where).
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
    /// The lift configuration (TOML: [sim], [learning] with
    /// learning_rate, discount, state_input = "measured" | "predicted",
    /// ...; [experiment]); default the built-in one.
    #[arg(long)]
    pub lift_config: Option<std::path::PathBuf>,
}
