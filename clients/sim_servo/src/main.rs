//! `apprentice-sim-servo`: the simulated joint servo process.
//!
//! Thin adapter: it parses the arguments, loads the robot model, opens the
//! bus, and runs [`apprentice_sim_servo::dynamics::Servo`] on a 1 kHz
//! absolute-deadline clock, publishing the state (through
//! [`apprentice_sim_servo::fault::FaultInjector`]) at 250 Hz. Warnings from
//! the loop go through a bounded lossy queue to a reporter thread that
//! throttles them. SIGINT / SIGTERM end the loop; the exit code is then 0.
//! Bad arguments and bus failures exit with code 2.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use apprentice_daemon::numeric::positive_up_to;
use apprentice_daemon::robot::{RobotError, RobotModel};
use apprentice_daemon::rt::events::EventQueue;
use apprentice_daemon::rt::{PeriodicClock, RtConfig, monotonic_ns};
use apprentice_sim_servo::dynamics::{CommandRejection, ConfigError, Servo, ServoParams};
use apprentice_sim_servo::fault::{Emission, FaultConfig, FaultConfigError, FaultInjector};
use apprentice_sim_servo::setup::{self, SetupError};
use clap::Parser;
use iceoryx2::prelude::*;
use shm_schemas::joint_state_flags;
use shm_schemas::services::{self, OpenError};

const NODE_NAME: &str = "apprentice-sim-servo";

/// Physics steps run at most per tick to make up for skipped deadlines (the
/// simulated time keeps pace with the clock after short overruns).
const MAX_CATCH_UP_STEPS: u64 = 20;

/// Capacity of the loop -> reporter event queue.
const EVENT_QUEUE_CAPACITY: usize = 256;

/// Minimum time between two warnings of one kind.
const WARN_INTERVAL: Duration = Duration::from_secs(1);

/// Simulated joint servo: second-order joint dynamics behind the Apprentice
/// joint state / joint command bus.
#[derive(Debug, Parser)]
#[command(
    name = "apprentice-sim-servo",
    version,
    about,
    allow_negative_numbers = true
)]
struct Args {
    /// Robot model: a built-in name (panda, ur5) or a path to a URDF file.
    #[arg(long, default_value = "panda")]
    robot: String,
    /// Initial joint positions, rad, comma-separated (one per joint).
    /// Default: the ready pose for the Panda, mid-range for other robots.
    #[arg(long, allow_hyphen_values = true, value_name = "Q1,...,QN")]
    q0: Option<String>,
    /// iceoryx2 prefix of the bus (default: $APPRENTICE_BUS_PREFIX, else
    /// `apprentice_`).
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Dynamics (integration) rate, Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = |s: &str| positive_up_to(s, 0.0, 100_000.0, "Hz"))]
    rate_hz: f64,
    /// Joint state publish rate, Hz; must divide the dynamics rate.
    #[arg(long, default_value_t = 250.0, value_parser = |s: &str| positive_up_to(s, 0.0, 100_000.0, "Hz"))]
    publish_hz: f64,
    /// Run the loop thread SCHED_FIFO at this priority (1..=99); a refusal
    /// (no privileges) is a warning.
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo_priority: Option<i32>,
    /// Pin the loop thread to these CPUs (comma-separated indices).
    #[arg(long, value_delimiter = ',', value_name = "CPU,...")]
    cpu_affinity: Vec<usize>,
    /// Servo natural frequency wn, rad/s.
    #[arg(long, default_value_t = 50.0, value_parser = |s: &str| positive_up_to(s, 0.0, 10_000.0, "rad/s"))]
    natural_frequency_rad_s: f64,
    /// Servo damping ratio zeta (1: critically damped).
    #[arg(long, default_value_t = 1.0, value_parser = |s: &str| positive_up_to(s, 0.0, 100.0, ""))]
    damping_ratio: f64,
    /// Acceleration limit, rad/s^2: one value for all joints or one per joint.
    #[arg(long, default_value = "10", value_name = "A or A1,...,AN")]
    accel_limit_rad_s2: String,
    /// Nominal inertia for the effort (tau = inertia * qdd), kg m^2: one
    /// value or one per joint.
    #[arg(long, default_value = "0.5", value_name = "I or I1,...,IN")]
    inertia_kgm2: String,
    /// Hold position when no command arrived for this long, ms.
    #[arg(long, default_value_t = 20.0, value_parser = |s: &str| positive_up_to(s, 0.0, 60_000.0, "ms"))]
    watchdog_ms: f64,
    /// Fault injection: publish the state this much later, us.
    #[arg(long, default_value_t = 0)]
    fault_latency_us: u64,
    /// Fault injection: Gaussian noise (std) on the published q, rad.
    #[arg(long, default_value_t = 0.0, value_parser = |s: &str| {
        let v = apprentice_daemon::numeric::finite(s)?;
        apprentice_daemon::numeric::check("noise std", v, 0.0..=1.0, "rad")
    })]
    fault_noise_rad: f64,
    /// Fault injection: drop every Nth state sample (0: off, N >= 2).
    #[arg(long, default_value_t = 0)]
    fault_drop_every: u32,
    /// Fault injection: seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    fault_seed: u64,
    /// Fault injection: stop publishing state this many seconds after start.
    #[arg(long, value_parser = apprentice_daemon::numeric::timeout_s)]
    fault_freeze_after_s: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
enum AppError {
    #[error("--robot {spec}: {source}")]
    Robot {
        spec: String,
        #[source]
        source: RobotError,
    },
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error("servo parameters: {0}")]
    Servo(#[from] ConfigError),
    #[error(transparent)]
    Fault(#[from] FaultConfigError),
    #[error("{flag}: {problem}")]
    Arg { flag: &'static str, problem: String },
    #[error(transparent)]
    Bus(#[from] OpenError),
    #[error("cannot create the {port} port: {reason}")]
    Port { port: &'static str, reason: String },
    #[error("cannot install the signal handler for {signal}: {reason}")]
    Signal {
        signal: &'static str,
        reason: String,
    },
}

fn port_err<E: core::fmt::Debug>(port: &'static str) -> impl FnOnce(E) -> AppError {
    move |e| AppError::Port {
        port,
        reason: format!("{e:?}"),
    }
}

/// Something the loop wants logged; `Copy` so pushing it never allocates.
#[derive(Debug, Clone, Copy)]
enum LoopEvent {
    Rejected(CommandRejection),
    Overrun { skipped: u64 },
    ReceiveFailed,
    SendFailed,
    NotifyFailed,
    WatchdogHold { last_command_seq: u64 },
    CommandsResumed,
}

impl apprentice_daemon::rt::events::LoopEvent for LoopEvent {
    const KINDS: usize = 7;
    fn kind(&self) -> usize {
        match self {
            Self::Rejected(_) => 0,
            Self::Overrun { .. } => 1,
            Self::ReceiveFailed => 2,
            Self::SendFailed => 3,
            Self::NotifyFailed => 4,
            Self::WatchdogHold { .. } => 5,
            Self::CommandsResumed => 6,
        }
    }
}

/// Logs loop events, at most one per kind and [`WARN_INTERVAL`], with the
/// number held back in between.
fn report(events: &EventQueue<LoopEvent>, done: &AtomicBool) {
    events.report(done, WARN_INTERVAL, |ev, more| match ev {
        LoopEvent::Rejected(e) => {
            tracing::warn!(
                "ignored a joint command: {e} ({more} more ignored since the last warning)"
            )
        }
        LoopEvent::Overrun { skipped } => {
            tracing::warn!(
                "loop overrun: skipped {skipped} deadline(s) ({more} more overruns since)"
            )
        }
        LoopEvent::ReceiveFailed => {
            tracing::warn!("receiving a joint command failed ({more} more)")
        }
        LoopEvent::SendFailed => {
            tracing::warn!("publishing the joint state failed ({more} more)")
        }
        LoopEvent::NotifyFailed => {
            tracing::warn!("notifying the joint state event failed ({more} more)")
        }
        LoopEvent::WatchdogHold { last_command_seq } => tracing::warn!(
            "no joint command for the watchdog time after seq {last_command_seq}: holding position"
        ),
        LoopEvent::CommandsResumed => tracing::info!("joint commands resumed"),
    });
}

struct Setup {
    robot_name: String,
    servo: Servo,
    injector: FaultInjector,
    period_ns: u64,
    publish_every: u64,
    rate_hz: f64,
    publish_hz: f64,
}

fn build(args: &Args) -> Result<Setup, AppError> {
    let model = RobotModel::load(&args.robot).map_err(|source| AppError::Robot {
        spec: args.robot.clone(),
        source,
    })?;
    let n = model.joint_count();
    let limits = apprentice_sim_servo::lockstep::model_limits(&model);
    let q0 = match &args.q0 {
        Some(text) => {
            let q0 = setup::parse_list("--q0", text)?;
            setup::validate_q0(&q0, &limits, n)?;
            q0
        }
        None => setup::default_home(&model.name, &limits, n),
    };

    if !(args.rate_hz.is_finite() && (10.0..=10_000.0).contains(&args.rate_hz)) {
        return Err(AppError::Arg {
            flag: "--rate-hz",
            problem: format!("{} Hz is outside 10..=10000 Hz", args.rate_hz),
        });
    }
    let ratio = args.rate_hz / args.publish_hz;
    let publish_every = ratio.round();
    if !(ratio.is_finite() && publish_every >= 1.0 && (ratio - publish_every).abs() < 1e-6) {
        return Err(AppError::Arg {
            flag: "--publish-hz",
            problem: format!(
                "{} Hz must divide the dynamics rate {} Hz (e.g. 250 for 1000)",
                args.publish_hz, args.rate_hz
            ),
        });
    }
    if !(args.watchdog_ms.is_finite() && args.watchdog_ms > 0.0) {
        return Err(AppError::Arg {
            flag: "--watchdog-ms",
            problem: format!("must be > 0 ms, got {}", args.watchdog_ms),
        });
    }
    for (flag, text) in [
        ("--accel-limit-rad-s2", &args.accel_limit_rad_s2),
        ("--inertia-kgm2", &args.inertia_kgm2),
    ] {
        if let Some(v) = setup::parse_list(flag, text)?.iter().find(|v| **v <= 0.0) {
            return Err(AppError::Arg {
                flag,
                problem: format!("every value must be > 0, got {v}"),
            });
        }
    }
    let period_ns = (1e9 / args.rate_hz).round() as u64;
    let params = ServoParams {
        period_ns,
        natural_frequency_rad_s: args.natural_frequency_rad_s,
        damping_ratio: args.damping_ratio,
        accel_limit_rad_s2: setup::per_joint(
            "--accel-limit-rad-s2",
            &setup::parse_list("--accel-limit-rad-s2", &args.accel_limit_rad_s2)?,
            n,
        )?,
        inertia_kgm2: setup::per_joint(
            "--inertia-kgm2",
            &setup::parse_list("--inertia-kgm2", &args.inertia_kgm2)?,
            n,
        )?,
        watchdog_ns: (args.watchdog_ms * 1e6).round() as u64,
    };
    let servo = Servo::new(params, limits, n, &q0)?;

    let freeze_after_ns = match args.fault_freeze_after_s {
        None => None,
        Some(s) if s.is_finite() && s >= 0.0 => Some((s * 1e9).round() as u64),
        Some(s) => {
            return Err(AppError::Arg {
                flag: "--fault-freeze-after-s",
                problem: format!("must be >= 0 s, got {s}"),
            });
        }
    };
    let faults = FaultConfig {
        latency_ns: args.fault_latency_us.saturating_mul(1000),
        noise_std_rad: args.fault_noise_rad,
        drop_every: args.fault_drop_every,
        seed: args.fault_seed,
        freeze_after_ns,
    };
    let injector = FaultInjector::new(faults, period_ns)?;
    Ok(Setup {
        robot_name: model.name.clone(),
        servo,
        injector,
        period_ns,
        publish_every: publish_every as u64,
        rate_hz: args.rate_hz,
        publish_hz: args.publish_hz,
    })
}

fn run(args: Args) -> Result<(), AppError> {
    let Setup {
        robot_name,
        mut servo,
        mut injector,
        period_ns,
        publish_every,
        rate_hz,
        publish_hz,
    } = build(&args)?;

    let config = services::bus_config(args.bus_prefix.as_deref())?;
    let prefix = config.global.prefix.to_string();
    let node = services::node::<ipc::Service>(NODE_NAME, &config)?;
    let state_pub = services::joint_state(&node)?
        .publisher_builder()
        .create()
        .map_err(port_err("joint state publisher"))?;
    let state_event = services::joint_state_event(&node)?;
    let notifier = services::notifier(&state_event, services::JOINT_STATE_EVENT)?;
    let command_sub = services::joint_command(&node)?
        .subscriber_builder()
        .buffer_size(services::LOOP_BUFFER_SIZE)
        .create()
        .map_err(port_err("joint command subscriber"))?;

    apprentice_daemon::rt::install_stop_signals().map_err(|e| AppError::Signal {
        signal: e.step,
        reason: e.reason,
    })?;

    let faults = injector.config();
    let fault_note = if faults.active() {
        let freeze = faults.freeze_after_ns.map_or_else(
            || "never".to_owned(),
            |ns| format!("{} s", ns as f64 * 1e-9),
        );
        format!(
            ", FAULT INJECTION (latency {} us, noise {} rad, drop every {}, freeze {freeze})",
            faults.latency_ns / 1000,
            faults.noise_std_rad,
            faults.drop_every,
        )
    } else {
        String::new()
    };
    eprintln!(
        "apprentice-sim-servo: {robot_name}, {} joints, {rate_hz} Hz dynamics, state at {publish_hz} Hz, prefix '{prefix}'{fault_note}",
        servo.joint_count()
    );

    let events = EventQueue::new(EVENT_QUEUE_CAPACITY);
    let done = Arc::new(AtomicBool::new(false));
    let reporter = {
        let (events, done) = (events.clone(), done.clone());
        std::thread::Builder::new()
            .name("servo-report".into())
            .spawn(move || report(&events, &done))
            .map_err(|e| AppError::Arg {
                flag: "<thread>",
                problem: format!("cannot start the reporter thread: {e}"),
            })?
    };
    // After spawning the reporter: threads inherit the scheduling policy.
    let rt = RtConfig {
        fifo_priority: args.fifo_priority,
        cpu_affinity: args.cpu_affinity.clone(),
        ..RtConfig::none()
    };
    let (_report, rt_errors) = rt.apply();
    for e in &rt_errors {
        tracing::warn!("{e}: running without real-time priority");
    }

    let mut first_state_ns: Option<u64> = None;
    let mut predating_commands = 0u64;
    let emit = |ev: LoopEvent| events.emit(ev);

    let mut clock = PeriodicClock::new(period_ns);
    let mut steps: u64 = 0;
    while !apprentice_daemon::rt::stop_requested() {
        let tick = clock.wait();
        if tick.skipped > 0 {
            emit(LoopEvent::Overrun {
                skipped: tick.skipped,
            });
        }
        let now_ns = monotonic_ns();
        let was_holding = servo.status_flags() & joint_state_flags::WATCHDOG_HOLD != 0;
        loop {
            match command_sub.receive() {
                Ok(Some(sample)) => {
                    // A command computed from a state this servo did not
                    // publish (a controller's history sample, commands in
                    // flight for a previous servo, or a daemon still holding
                    // the previous servo's position until it sees ours):
                    // following it could jump the arm.
                    if first_state_ns.is_none_or(|t| sample.source_state_stamp_ns < t) {
                        predating_commands += 1;
                        continue;
                    }
                    if let Err(e) = servo.apply_command(&sample, now_ns) {
                        emit(LoopEvent::Rejected(e));
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    emit(LoopEvent::ReceiveFailed);
                    break;
                }
            }
        }
        let n_steps = 1 + tick.skipped.min(MAX_CATCH_UP_STEPS);
        let mut publish_due = false;
        for i in 0..n_steps {
            let t_ns = now_ns - (n_steps - 1 - i) * period_ns;
            servo.step(t_ns);
            injector.push(servo.joint_state(t_ns));
            steps += 1;
            publish_due |= steps.is_multiple_of(publish_every);
        }
        let holding = servo.status_flags() & joint_state_flags::WATCHDOG_HOLD != 0;
        if holding && !was_holding {
            emit(LoopEvent::WatchdogHold {
                last_command_seq: servo.last_command_seq(),
            });
        } else if was_holding && !holding {
            emit(LoopEvent::CommandsResumed);
        }
        if publish_due && let Emission::Publish(state) = injector.emit(now_ns) {
            match state_pub.loan_uninit() {
                Ok(sample) => {
                    let stamp_ns = state.stamp_ns;
                    if sample.write_payload(state).send().is_err() {
                        emit(LoopEvent::SendFailed);
                    } else {
                        first_state_ns.get_or_insert(stamp_ns);
                        if notifier.notify().is_err() {
                            emit(LoopEvent::NotifyFailed);
                        }
                    }
                }
                Err(_) => emit(LoopEvent::SendFailed),
            }
        }
    }

    // SYNC: Relaxed, see `report`.
    done.store(true, Ordering::Relaxed);
    let _ = reporter.join();
    let c = servo.counters();
    tracing::info!(
        "stopping: {} commands applied, {} ignored, {} computed from states before our first, {} watchdog holds",
        c.accepted,
        c.rejected(),
        predating_commands,
        c.watchdog_trips
    );
    Ok(())
}

fn main() -> ExitCode {
    // Bad arguments: clap prints usage and exits with code 2.
    let args: Args = apprentice_daemon::numeric::parse_args();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("apprentice-sim-servo: error: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-process servo (`lockstep::default_servo`) is this process's
    /// servo with its default arguments.
    #[test]
    fn default_arguments_build_the_default_servo() {
        let setup = build(&Args::parse_from(["apprentice-sim-servo"])).unwrap();
        // The slots past the robot's joints are never read.
        let (p, d) = (setup.servo.params(), ServoParams::default());
        assert_eq!(
            (
                p.period_ns,
                p.natural_frequency_rad_s,
                p.damping_ratio,
                p.watchdog_ns
            ),
            (
                d.period_ns,
                d.natural_frequency_rad_s,
                d.damping_ratio,
                d.watchdog_ns
            )
        );
        assert_eq!(p.accel_limit_rad_s2[..7], d.accel_limit_rad_s2[..7]);
        assert_eq!(p.inertia_kgm2[..7], d.inertia_kgm2[..7]);
        let model = RobotModel::load("panda").unwrap();
        let q0 = setup.servo.q()[..7].to_vec();
        let lib = apprentice_sim_servo::lockstep::default_servo(&model, &q0).unwrap();
        assert_eq!(lib.limits(), setup.servo.limits());
    }
}
