//! `apprentice-daemon`: the controller process. See the crate docs of
//! `apprentice_daemon` for the threads it runs.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::robot::RobotModel;
use apprentice_daemon::rt::alloc_counter::CountingAllocator;
use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_daemon::{bus, rt, threads};
use clap::Parser;

// Counts allocations made inside IK steps; the figure is in the status.
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Apprentice controller daemon: 250 Hz IK loop, 50 Hz task loop, safety layer.
#[derive(Debug, Parser)]
#[command(name = "apprentice-daemon", version, allow_negative_numbers = true)]
struct Args {
    /// Configuration file (TOML); default: the embedded config/daemon.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Task file (TOML: the pick-and-place scene's waypoints, the tracker's
    /// classes, the MPC's terms); default: the embedded config/task.toml.
    #[arg(long)]
    task_config: Option<PathBuf>,
    /// Robot (built-in name or URDF path); overrides the config.
    #[arg(long)]
    robot: Option<String>,
    /// IK loop rate, Hz; overrides the config (50..=1000).
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    ik_rate_hz: Option<f64>,
    /// Bus prefix (default: $APPRENTICE_BUS_PREFIX or "apprentice_").
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Fail instead of warning when SCHED_FIFO / mlockall / affinity are refused.
    #[arg(long)]
    require_rt: bool,
    /// Do not ask for SCHED_FIFO, affinity or mlockall (e.g. many daemons in tests).
    #[arg(long, conflicts_with = "require_rt")]
    no_rt: bool,
}

fn main() -> ExitCode {
    let args: Args = apprentice_daemon::numeric::parse_args();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("APPRENTICE_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("apprentice-daemon: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut config = match &args.config {
        Some(path) => DaemonConfig::from_file(path)?,
        None => DaemonConfig::embedded(),
    };
    if let Some(robot) = &args.robot {
        config.robot = robot.clone();
    }
    if let Some(rate) = args.ik_rate_hz {
        if !(50.0..=1000.0).contains(&rate) {
            return Err(format!("--ik-rate-hz {rate}: must be 50..=1000").into());
        }
        config.ik_loop.rate_hz = rate;
    }
    if args.no_rt {
        config.ik_loop.lock_memory = false;
        config.ik_loop.cpu_affinity.clear();
    }
    // The overrides are checked as the file was (stale_cycles is bounded
    // in time, so the rate matters).
    config.validate(&args.config.as_ref().map_or_else(
        || "<embedded> with the command-line overrides".to_owned(),
        |p| format!("{} with the command-line overrides", p.display()),
    ))?;
    for r in config.relaxations() {
        tracing::warn!("[simulation] relaxed: {r}; not for a robot beside people");
    }
    let model = RobotModel::load(&config.robot).map_err(|e| {
        let from = if args.robot.is_some() {
            "--robot".to_owned()
        } else {
            format!(
                "config {}: `robot`",
                args.config
                    .as_ref()
                    .map_or_else(|| "<embedded>".to_owned(), |p| p.display().to_string())
            )
        };
        format!("{from} = {:?}: {e}", config.robot)
    })?;
    let task = match &args.task_config {
        Some(path) => TaskConfig::from_file(path).map_err(|e| format!("--task-config: {e}"))?,
        None => TaskConfig::embedded()?,
    };
    // The separation monitor's body: refused here, before any thread.
    let body = apprentice_daemon::robot::body::BodyModel::new(
        &model,
        config.ssm.robot_radius_m,
        config.ssm.link_radius_m,
    )
    .map_err(|e| format!("robot {:?} with [ssm]: {e}", config.robot))?;
    tracing::info!(
        "separation monitor: the flange and {} link spheres of {} m",
        body.len() - 1,
        config.ssm.link_radius_m
    );
    let bus_config = bus::config(args.bus_prefix.as_deref())?;
    let stop_signal = rt::install_stop_signals()?;
    let shared = threads::Shared::new();
    {
        let shared = shared.clone();
        std::thread::Builder::new()
            .name("apprentice-signals".into())
            .spawn(move || {
                while !stop_signal.load(Ordering::Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                // SYNC: Relaxed: a stop flag polled by every loop.
                shared.stop.store(true, Ordering::Relaxed);
            })?;
    }
    threads::run_daemon(
        model,
        config,
        task,
        bus_config,
        args.require_rt,
        args.no_rt,
        shared,
    )?;
    tracing::info!("apprentice-daemon: stopped");
    Ok(())
}
