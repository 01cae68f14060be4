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

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

use cmd::demos::{LearnArgs, learn, teach};
use cmd::grasp::{GraspArgs, grasp};
use cmd::lift::{LiftArgs, lift};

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

/// A bar on a terminal, a line every few seconds on stderr otherwise.
fn progress(len: u64, what: &str) -> Result<apprentice_daemon::progress::Progress, AnyError> {
    Ok(apprentice_daemon::progress::Progress::new(what, Some(len)))
}
