//! `apprentice`: start the controller, command the arm, inspect the loops.
//!
//! Every command that reports figures takes `--json` and then prints exactly
//! one JSON object on stdout; errors go to stderr with a non-zero exit.

use apprentice_learner::bus::daemon_client as client;
mod bus;
mod calibrate;
mod demo;
mod grasp;
mod lift;
mod model;
mod monitor;
mod pick_place;
mod plot_mcap;
mod reach_table;
mod record;
mod run_task;
mod supervise;
mod teach;

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use apprentice_daemon::ik::{self, SolveOptions};
use apprentice_daemon::robot::{JointVector, RobotModel, pose_from_arrays, pose_to_arrays};
use apprentice_daemon::rt;
use clap::{Args, Parser, Subcommand};
use serde_json::json;
use shm_schemas::{
    CartesianTarget, CommandKind, CommandRequest, DaemonMode, DaemonStatus, ErrorCode, MAX_JOINTS,
    ModelRejection, MotionState, target_flags,
};

use client::{ClientError, DaemonClient};
use supervise::{Stack, UpOptions};

/// Apprentice: a real-time robot controller that learns from demonstrations.
#[derive(Debug, Parser)]
#[command(name = "apprentice", version, propagate_version = true)]
struct Cli {
    /// Bus prefix (default: $APPRENTICE_BUS_PREFIX or "apprentice_").
    #[arg(long, global = true)]
    bus_prefix: Option<String>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Start the daemon and the sim-servo; Ctrl-C stops both.
    Up(UpArgs),
    /// Show loop rate, lateness percentiles, overruns and safety state.
    Status {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Move the flange to a Cartesian target (or the joints to a joint target).
    Move(MoveArgs),
    /// Stop (within the acceleration limit) and hold; only `resume` continues.
    Hold,
    /// Leave a hold: the operator's, or one the daemon entered by itself
    /// (after a fault, an e-stop reset or a refused command).
    Resume,
    /// Emergency stop: hold and latch until `reset`.
    Estop,
    /// Clear the e-stop latch (the arm stays in hold until `resume`).
    Reset,
    /// Kinematics of a robot model (no daemon needed).
    #[command(subcommand)]
    Kin(KinCmd),
    /// Scripted demonstrations.
    #[command(subcommand)]
    Demo(DemoCmd),
    /// Task models (nominal trajectory and obstacle terms) for the daemon.
    #[command(subcommand)]
    Model(ModelCmd),
    /// Demonstrations: import, list, the simulated teacher.
    #[command(subcommand)]
    Teach(TeachCmd),
    /// The motion-capture to robot-base transform from paired points
    /// (paper 003, eq. 1): prints it with its residuals and which estimate
    /// to prefer, and writes it to config/calibration.toml (or --out).
    Calibrate(calibrate::CalibrateArgs),
    /// Learn a task to a new goal and run it on the simulated robot around a
    /// static obstacle (daemon, sim-servo and sim-world are started).
    Run(RunArgs),
    /// Learn: a task from its demonstrations (paper 002), the grasp by
    /// asking or practising (papers 000/001), or the lift (paper 003).
    #[command(subcommand)]
    Learn(LearnCmd),
    /// Live terminal view of the loops, safety state, motion, task models
    /// and the grasp learner (`--once [--json]`: one snapshot, no TUI).
    Monitor(monitor::MonitorArgs),
    /// Plot a recording of `apprentice-recorder` (MCAP) to SVG: latency,
    /// trajectory or reward.
    Plot(plot_mcap::PlotArgs),
    /// Record the bus to MCAP (exact channels for replay, Foxglove views)
    /// until Ctrl-C or --duration; prints what was written.
    Record(record::RecordArgs),
    /// Bus introspection: `list` the services, `echo` one, measure its
    /// rate (`hz`); on a live or a replayed bus.
    #[command(subcommand)]
    Bus(bus::BusCmd),
    /// Republish a recording's samples on the bus with their original
    /// timing (onto a bus where their producers do not run).
    Replay(record::ReplayArgs),
    /// Serve the bus live to Foxglove (WebSocket, ws://127.0.0.1:8765:
    /// "Open connection"): the recording's views, live; a low-priority
    /// process of its own.
    View(record::ViewArgs),
    /// Join this bus to another host's over Zenoh (iceoryx2's link
    /// tunnel): state, status and traces out, commands, paths, task models
    /// and demonstrations in (`--role robot`; `remote` is the mirror image).
    Link(record::LinkArgs),
}

#[derive(Debug, Subcommand)]
enum LearnCmd {
    /// Learn a task from its demonstrations (paper 002; runs
    /// apprentice-learner at low priority), write its model and print the
    /// report.
    Demos(Box<LearnDemosArgs>),
    /// Paper 000's grasp experiment (paper 001's workspace experiment with
    /// --experiment workspace): the learner asks for a demonstration or
    /// practises, through the daemon, sim-servo, sim-world and a teacher on
    /// the bus, or --headless in one process.
    Grasp(Box<LearnGraspArgs>),
    /// Paper 003's collaborative lift: reach for the table as demonstrated,
    /// then learn by Q-learning to keep it level.
    Lift(LearnLiftCmdArgs),
    /// `learn TASK ...`, the spelling before `learn demos TASK`: still
    /// accepted for this release, with a note.
    #[command(external_subcommand)]
    Legacy(Vec<String>),
}

#[derive(Debug, Args)]
struct LearnDemosArgs {
    /// Task name.
    task: String,
    /// Demonstration store (default: $APPRENTICE_DEMO_STORE or
    /// ~/.local/share/apprentice/demos).
    #[arg(long)]
    store: Option<std::path::PathBuf>,
    /// The nominal trajectory's new start, goal and duration.
    #[command(flatten)]
    to: apprentice_learner::lfd::pipeline::Generalise,
    /// Write the model here (default: <store>/<task>/model.toml).
    #[arg(long)]
    model_out: Option<std::path::PathBuf>,
    /// Draw demonstrations, nominal with its band and the obstacle
    /// response to this SVG file.
    #[arg(long)]
    plot: Option<std::path::PathBuf>,
    /// Hand the model to the running daemon and wait for its verdict
    /// (exit code 3 if refused).
    #[arg(long)]
    publish: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// `apprentice learn TASK ...` (the old spelling), parsed as `learn demos`.
#[derive(Debug, Parser)]
#[command(name = "apprentice learn", allow_negative_numbers = true)]
struct LegacyLearn {
    #[command(flatten)]
    args: LearnDemosArgs,
}

#[derive(Debug, Args)]
struct LearnGraspArgs {
    /// Run the experiment in one process (learner, simulated teacher and
    /// task model) instead of through the daemon, sim-servo, sim-world and
    /// a teacher on the bus.
    #[arg(long)]
    headless: bool,
    /// With --headless: the arm in the loop (the daemon's loops and the
    /// sim-servo's dynamics stepped in the learner's process; the scene
    /// judges the measured flange, as on the bus).
    #[arg(long, requires = "headless")]
    arm: bool,
    /// Trials (fixed-object: after the demonstration).
    #[arg(long, value_parser = apprentice_daemon::numeric::count)]
    trials: Option<usize>,
    /// On the bus: who answers the demonstration requests (person: you,
    /// with `apprentice teach grasp` in another terminal).
    #[arg(long, value_parser = ["simulated", "person"], default_value = "simulated")]
    teacher: String,
    /// On the bus: the processes started.
    #[command(flatten)]
    up: UpArgs,
    /// The first seed.
    #[arg(long)]
    seed: Option<u64>,
    /// How many seeds.
    #[arg(long, value_parser = apprentice_daemon::numeric::count_u64)]
    seeds: Option<u64>,
    /// fixed-object (paper 000, Fig. 5/6) or workspace (paper 001, 6.5).
    #[arg(long)]
    experiment: Option<String>,
    /// Every trial of the first seed (decision, indicator, action, outcome)
    /// to this file as JSON lines.
    #[arg(long)]
    trials_out: Option<std::path::PathBuf>,
    /// With --headless: the experiment's curves to this SVG file.
    #[arg(long)]
    plot: Option<std::path::PathBuf>,
    /// On the bus: record the run (every bus service) to this MCAP file
    /// with apprentice-recorder.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<std::path::PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct LearnLiftCmdArgs {
    /// Q-learning iterations per seed.
    #[arg(long, value_parser = apprentice_daemon::numeric::count)]
    trials: Option<usize>,
    /// The first seed.
    #[arg(long)]
    seed: Option<u64>,
    /// How many seeds.
    #[arg(long, value_parser = apprentice_daemon::numeric::count_u64)]
    seeds: Option<u64>,
    /// Fig. 8 and the closed-loop curves to this SVG file (default fig8.svg
    /// beside the report).
    #[arg(long)]
    plot: Option<std::path::PathBuf>,
    #[command(flatten)]
    lift: lift::LearnLiftArgs,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct RunArgs {
    #[command(flatten)]
    up: UpArgs,
    /// Task name.
    task: String,
    /// The new goal, base frame, m: x,y,z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    goal: [f64; 3],
    /// A static obstacle on the table, CLASS:x,y (the simulated scene's red column).
    #[arg(long, value_parser = run_task::parse_table_obstacle, allow_hyphen_values = true)]
    obstacle: Option<(String, [f64; 2])>,
    /// Demonstration store.
    #[arg(long)]
    store: Option<std::path::PathBuf>,
    /// Give up the task after this long, s.
    #[arg(long, default_value_t = 60.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    timeout: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Subcommand)]
enum TeachCmd {
    /// Import a demonstration CSV (t_s,x_m,y_m,z_m[,qx,qy,qz,qw][,gripper]).
    Import {
        /// The CSV file.
        file: std::path::PathBuf,
        /// Task name.
        #[arg(long)]
        task: String,
        /// Demonstration name (default: the file name).
        #[arg(long)]
        name: Option<String>,
        /// A static obstacle present during it, CLASS:x,y,z (repeatable).
        #[arg(long, value_parser = teach::parse_obstacle, allow_hyphen_values = true)]
        obstacle: Vec<apprentice_learner::lfd::demo::DemoObstacle>,
        /// Demonstration store.
        #[arg(long)]
        store: Option<std::path::PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Record the flange path from the bus while the arm is moved (by
    /// `apprentice move`, a task, a teacher), with the samples' own stamps.
    Record {
        /// Task name.
        #[arg(long)]
        task: String,
        /// Demonstration name.
        #[arg(long)]
        name: String,
        /// Stop after this long, s (default: at Ctrl-C).
        #[arg(long, value_parser = apprentice_daemon::numeric::timeout_s)]
        duration: Option<f64>,
        /// Robot (built-in name or URDF path): the FK of the recording.
        #[arg(long, default_value = "panda")]
        robot: String,
        /// A static obstacle present during it, CLASS:x,y,z (repeatable).
        #[arg(long, value_parser = teach::parse_obstacle, allow_hyphen_values = true)]
        obstacle: Vec<apprentice_learner::lfd::demo::DemoObstacle>,
        /// Demonstration store.
        #[arg(long)]
        store: Option<std::path::PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// List the tasks and their demonstrations.
    List {
        /// Only this task.
        #[arg(long)]
        task: Option<String>,
        /// Demonstration store.
        #[arg(long)]
        store: Option<std::path::PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Answer the grasp learner's demonstration requests (`apprentice learn
    /// grasp`): the simulated teacher, or you with recorded CSV files.
    Grasp {
        /// The simulated teacher answers every request.
        #[arg(long)]
        simulated: bool,
        /// The simulated teacher's object stands this far (std) from the
        /// robot's, m.
        #[arg(long, default_value_t = 0.0, value_parser = apprentice_daemon::numeric::finite)]
        placement_m: f64,
        /// Stop after this many answers (default: at Ctrl-C).
        #[arg(long, value_parser = apprentice_daemon::numeric::count)]
        count: Option<usize>,
        /// One JSON object per answer.
        #[arg(long)]
        json: bool,
    },
    /// Store demonstrations by the simulated teacher (a human-like transfer
    /// across the table, some with a red obstacle beside the path).
    Teacher {
        /// Task name.
        #[arg(long)]
        task: String,
        /// Demonstrations without an obstacle.
        #[arg(long, default_value_t = 4, value_parser = apprentice_daemon::numeric::count)]
        demos: usize,
        /// Demonstrations with an obstacle.
        #[arg(long, default_value_t = 3, value_parser = apprentice_daemon::numeric::count)]
        obstacle_demos: usize,
        /// Seed of the first demonstration.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Demonstration store.
        #[arg(long)]
        store: Option<std::path::PathBuf>,
    },
}

#[derive(Debug, Subcommand)]
enum ModelCmd {
    /// Publish a model file (TOML, see clients/cli/models/pick_place.toml)
    /// and wait for the daemon to adopt or reject it. Exit 0 adopted,
    /// 3 rejected (the reason on stderr), 1 other errors.
    Push {
        /// The model file.
        file: std::path::PathBuf,
        /// Publish under this model id instead of the file's `model_id`:
        /// an integer > 0, or `next` (one above every id the daemon
        /// holds), so that a bundled file can be published again: the
        /// daemon only takes ids newer than the one in use.
        #[arg(long, value_parser = model::parse_id_choice)]
        id: Option<model::IdChoice>,
        /// Give up waiting for the verdict after this long, s (a model
        /// that arrives while a task runs waits for the task to end).
        #[arg(long, default_value_t = 60.0, value_parser = apprentice_daemon::numeric::timeout_s)]
        timeout: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Args, Clone)]
struct UpArgs {
    /// Robot (built-in name or URDF path).
    #[arg(long)]
    robot: Option<String>,
    /// Daemon configuration file.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Daemon task file (the pick-and-place scene's waypoints, the
    /// tracker's classes, the MPC's terms; default: the embedded
    /// config/task.toml).
    #[arg(long)]
    task_config: Option<std::path::PathBuf>,
    /// Run the daemon without SCHED_FIFO / mlockall.
    #[arg(long)]
    no_rt: bool,
    /// Make missing RT privileges fatal.
    #[arg(long, conflicts_with = "no_rt")]
    require_rt: bool,
}

#[derive(Debug, Args)]
struct MoveArgs {
    /// Target flange position in the base frame, m: x,y,z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, conflicts_with = "joints")]
    xyz: Option<[f64; 3]>,
    /// Target orientation, unit quaternion x,y,z,w (default: keep the current one).
    #[arg(long, value_parser = apprentice_daemon::numeric::unit_quaternion_xyzw, allow_hyphen_values = true, requires = "xyz")]
    quat: Option<[f64; 4]>,
    /// Joint target, rad: q1,...,qn.
    #[arg(long, value_parser = parse_list, allow_hyphen_values = true)]
    joints: Option<Floats>,
    /// Peak speed, m/s (default: the daemon's).
    #[arg(long, value_parser = apprentice_daemon::numeric::speed_m_s)]
    speed: Option<f64>,
    /// Give up waiting for arrival after this long, s.
    #[arg(long, default_value_t = 30.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    timeout: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Subcommand)]
enum KinCmd {
    /// Forward kinematics: flange pose in the base frame.
    Fk {
        /// Robot (built-in name or URDF path).
        #[arg(long, default_value = "panda")]
        robot: String,
        /// Joint positions, rad: q1,...,qn.
        #[arg(long, value_parser = parse_list, allow_hyphen_values = true)]
        q: Floats,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: a joint solution within limits, or "unreachable".
    Ik {
        /// Robot (built-in name or URDF path).
        #[arg(long, default_value = "panda")]
        robot: String,
        /// Flange position in the base frame, m: x,y,z.
        #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
        xyz: [f64; 3],
        /// Flange orientation, unit quaternion x,y,z,w (default: position only).
        #[arg(long, value_parser = apprentice_daemon::numeric::unit_quaternion_xyzw, allow_hyphen_values = true)]
        quat: Option<[f64; 4]>,
        /// Seed configuration, rad (default: the robot's home pose).
        #[arg(long, value_parser = parse_list, allow_hyphen_values = true)]
        seed: Option<Floats>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
enum DemoCmd {
    /// Pick the object and place it in the goal box while a person moves an obstacle.
    PickPlace {
        #[command(flatten)]
        up: UpArgs,
        /// Obstacle motion: line, sine, walk or adversarial (walks at the
        /// flange; with --keep-clear 0 it parks beside the grasp, and the
        /// separation monitor keeps the arm stopped while it stays, so the
        /// task does not finish).
        #[arg(long, default_value = "line")]
        obstacle: String,
        /// Obstacle speed, m/s (0.1..=2.0; ISO 13855: 1.6 walking, 2.0 hand-arm).
        #[arg(long, default_value_t = 0.45, value_parser = apprentice_daemon::numeric::speed_m_s)]
        speed: f64,
        /// Scene seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Give up after this long, s.
        #[arg(long, default_value_t = 60.0, value_parser = apprentice_daemon::numeric::timeout_s)]
        timeout: f64,
        /// Write a CSV trace (the world's ground truth and the daemon's
        /// measured flange, one row per daemon status) to FILE.
        #[arg(long, value_name = "FILE")]
        trace: Option<std::path::PathBuf>,
        /// Record the run (every bus service) to this MCAP file with
        /// apprentice-recorder.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<std::path::PathBuf>,
        /// How far the person keeps the obstacle from the pick spot and the
        /// goal box, m (0..=0.5; default: the scene's 0.10). With 0 an
        /// adversary reaches the arm where it comes down.
        #[arg(long, value_name = "M", value_parser = apprentice_daemon::numeric::finite)]
        keep_clear: Option<f64>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Start everything, visit a few targets (one unreachable), print a summary, stop.
    Reach {
        #[command(flatten)]
        up: UpArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Keep a shared table level with the learned Q policy (paper 003)
    /// while a scripted person lifts and lowers their end: daemon and
    /// sim-servo, the measured flange height.
    Lift(lift::DemoLiftArgs),
    /// Reach for a table at a new pose by GMM/GMR of demonstrations and
    /// the frame chain (paper 003, eq. 10-12), played through the daemon.
    ReachTable(reach_table::ReachTableArgs),
}

/// A comma-separated list of numbers (one clap value).
#[derive(Debug, Clone)]
pub struct Floats(pub Vec<f64>);

fn parse_list(s: &str) -> Result<Floats, String> {
    let values: Result<Vec<f64>, String> = s
        .split(',')
        .map(apprentice_daemon::numeric::finite)
        .collect();
    let values = values?;
    if values.len() > MAX_JOINTS {
        return Err(format!("{} values; at most {MAX_JOINTS}", values.len()));
    }
    Ok(Floats(values))
}

fn parse_fixed<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let v = parse_list(s)?.0;
    v.as_slice()
        .try_into()
        .map_err(|_| format!("expected {N} comma-separated numbers, got {}", v.len()))
}

fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    parse_fixed::<3>(s)
}

type AnyError = Box<dyn std::error::Error>;

fn main() -> ExitCode {
    let cli: Cli = apprentice_daemon::numeric::parse_args();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("apprentice: error: {e}");
            ExitCode::from(exit_code_of(e.as_ref()))
        }
    }
}

/// 2 for unusable input (a file, a config, an argument), 1 for a refusal
/// or a failure (docs/LIMITS.md).
fn exit_code_of(e: &(dyn std::error::Error + 'static)) -> u8 {
    let input = apprentice_learner::is_bad_input(e) || e.is::<model::ModelFileError>();
    if input { 2 } else { 1 }
}

fn run(cli: Cli) -> Result<ExitCode, AnyError> {
    let prefix = cli.bus_prefix.as_deref();
    if let Cmd::Learn(LearnCmd::Grasp(a)) = &cli.command
        && let Some(r) = &a.record
    {
        if a.headless {
            return Err(
                "--record: only `learn grasp` on the bus (not --headless) runs the system to record"
                    .into(),
            );
        }
        record::check_writable(r)?;
    }
    match cli.command {
        Cmd::Up(args) => up(prefix, &args),
        Cmd::Monitor(args) => monitor::run(prefix, &args),
        Cmd::Bus(cmd) => bus::run(prefix, &cmd),
        Cmd::Plot(args) => plot_mcap::run(&args),
        Cmd::Status { json } => status(prefix, json),
        Cmd::Move(args) => move_cmd(prefix, &args),
        Cmd::Hold => simple(prefix, CommandKind::Hold, "holding"),
        Cmd::Resume => simple(prefix, CommandKind::Resume, "resumed"),
        Cmd::Estop => simple(
            prefix,
            CommandKind::EStop,
            "E-STOP latched; `apprentice reset` clears it",
        ),
        Cmd::Reset => simple(
            prefix,
            CommandKind::Reset,
            "e-stop cleared; holding (use `apprentice resume`)",
        ),
        Cmd::Kin(KinCmd::Fk { robot, q, json }) => kin_fk(&robot, &q.0, json),
        Cmd::Kin(KinCmd::Ik {
            robot,
            xyz,
            quat,
            seed,
            json,
        }) => kin_ik(&robot, xyz, quat, seed.map(|s| s.0), json),
        Cmd::Demo(DemoCmd::PickPlace {
            up,
            obstacle,
            speed,
            seed,
            timeout,
            trace,
            record,
            keep_clear,
            json,
        }) => pick_place::run(
            prefix,
            &up_options(prefix, &up, true),
            &pick_place::PickPlaceOptions {
                obstacle,
                speed_m_s: speed,
                seed,
                timeout_s: timeout,
                trace,
                record,
                keep_clear_m: keep_clear,
            },
            json,
        ),
        Cmd::Demo(DemoCmd::Reach { up, json }) => {
            demo::reach(prefix, &up_options(prefix, &up, true), json)
        }
        Cmd::Model(ModelCmd::Push {
            file,
            id,
            timeout,
            json,
        }) => model::push(prefix, &file, id, timeout, json),
        Cmd::Teach(TeachCmd::Import {
            file,
            task,
            name,
            obstacle,
            store,
            json,
        }) => teach::import(
            store.as_deref(),
            &file,
            &task,
            name.as_deref(),
            obstacle,
            json,
        ),
        Cmd::Teach(TeachCmd::Record {
            task,
            name,
            duration,
            robot,
            obstacle,
            store,
            json,
        }) => teach::record(
            prefix,
            store.as_deref(),
            &task,
            &name,
            &robot,
            duration,
            obstacle,
            json,
        ),
        Cmd::Teach(TeachCmd::List { task, store, json }) => {
            teach::list(store.as_deref(), task.as_deref(), json)
        }
        Cmd::Teach(TeachCmd::Grasp {
            simulated,
            placement_m,
            count,
            json,
        }) => grasp::teach(
            prefix,
            &grasp::TeachGraspOptions {
                simulated,
                placement_m,
                count,
                json,
            },
        ),
        Cmd::Teach(TeachCmd::Teacher {
            task,
            demos,
            obstacle_demos,
            seed,
            store,
        }) => teach::teacher(store.as_deref(), &task, demos, obstacle_demos, seed),
        Cmd::Run(a) => run_task::run(
            prefix,
            &up_options(prefix, &a.up, true),
            &run_task::RunOptions {
                task: a.task,
                store: a.store,
                goal: a.goal,
                obstacle: a.obstacle,
                timeout_s: a.timeout,
            },
            a.json,
        ),
        Cmd::Calibrate(a) => calibrate::run(&a.options()),
        Cmd::Demo(DemoCmd::Lift(a)) => lift::demo(&up_options(prefix, &a.up, true), &a.options()),
        Cmd::Demo(DemoCmd::ReachTable(a)) => {
            reach_table::run(&up_options(prefix, &a.up, true), &a.options())
        }
        Cmd::Record(a) => record::record(prefix, &a),
        Cmd::View(a) => record::view(prefix, &a),
        Cmd::Link(a) => record::link(prefix, &a),
        Cmd::Replay(a) => record::replay(prefix, &a),
        Cmd::Learn(LearnCmd::Lift(a)) => lift::learn(&lift::LearnLiftOptions {
            exploration: a.lift.exploration.as_deref(),
            seed: a.seed,
            seeds: a.seeds,
            iterations: a.trials,
            report: a.lift.report.as_deref(),
            plot: a.plot.as_deref(),
            config: a.lift.lift_config.as_deref(),
            json: a.json,
        }),
        Cmd::Learn(LearnCmd::Grasp(a)) => teach::learn_grasp(teach::GraspOptions {
            headless: a.headless,
            arm: a.arm,
            up: up_options(prefix, &a.up, true),
            trials: a.trials,
            simulated_teacher: a.teacher == "simulated",
            seed: a.seed,
            seeds: a.seeds,
            experiment: a.experiment.as_deref(),
            trials_out: a.trials_out.as_deref(),
            plot: a.plot.as_deref(),
            record: a.record.as_deref(),
            json: a.json,
        }),
        Cmd::Learn(LearnCmd::Demos(a)) => learn_demos(prefix, *a),
        Cmd::Learn(LearnCmd::Legacy(words)) => {
            // `learn TASK ...`: words[0] is the task.
            let a = LegacyLearn::try_parse_from(
                std::iter::once("apprentice learn".to_string()).chain(words),
            )
            .unwrap_or_else(|e| e.exit());
            eprintln!(
                "apprentice: note: `apprentice learn {0}` is now `apprentice learn demos {0}`; the old spelling goes in the next release",
                a.args.task
            );
            learn_demos(prefix, a.args)
        }
    }
}

/// `apprentice learn demos TASK`.
fn learn_demos(prefix: Option<&str>, a: LearnDemosArgs) -> Result<ExitCode, AnyError> {
    teach::learn(
        a.store.as_deref(),
        &a.task,
        teach::LearnOptions {
            to: a.to,
            model_out: a.model_out.as_deref(),
            plot: a.plot.as_deref(),
            publish_on: a.publish.then_some(prefix),
            json: a.json,
        },
    )
}

fn up_options(prefix: Option<&str>, args: &UpArgs, quiet: bool) -> UpOptions {
    UpOptions {
        prefix: prefix.map(str::to_owned),
        robot: args.robot.clone(),
        config: args.config.clone(),
        task_config: args.task_config.clone(),
        no_rt: args.no_rt,
        require_rt: args.require_rt,
        servo_args: Vec::new(),
        world_args: None,
        quiet,
    }
}

fn up(prefix: Option<&str>, args: &UpArgs) -> Result<ExitCode, AnyError> {
    let stop = rt::install_stop_signals()?;
    let mut stack = Stack::start(&up_options(prefix, args, false))?;
    eprintln!(
        "apprentice: daemon and sim-servo are up on bus prefix '{}'; Ctrl-C stops both",
        stack.prefix
    );
    let mut code = ExitCode::SUCCESS;
    while !stop.load(Ordering::Relaxed) {
        if let Some((name, status)) = stack.exited_child() {
            eprintln!(
                "apprentice: {name} exited unexpectedly ({status}){}; stopping the rest",
                stack.said(name)
            );
            code = ExitCode::from(1);
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    for (name, status) in stack.stop() {
        match status {
            Some(s) if s.success() => {}
            Some(s) => eprintln!("apprentice: {name} ended with {s}"),
            None => eprintln!("apprentice: {name}: could not collect its exit status"),
        }
    }
    Ok(code)
}

fn mode_name(s: &DaemonStatus) -> &'static str {
    DaemonMode::from_u32(s.mode).map_or("unknown", DaemonMode::name)
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// The status as one JSON object (units in key names).
pub fn status_json(s: &DaemonStatus) -> serde_json::Value {
    let n = (s.joint_count as usize).min(MAX_JOINTS);
    let mut v = json!({
        "mode": mode_name(s),
        "safety_flags": monitor::safety_names(s.safety_flags),
        "ik_rate_hz": s.ik_rate_hz,
        "ik_period_ns": s.ik_period_ns,
        "ik_cycles": s.ik_cycles,
        "ik_overruns": s.ik_overruns,
        "ik_skipped_cycles": s.ik_skipped_cycles,
        "ik_step_allocations": s.ik_step_allocations,
        "lateness_p50_us": us(s.ik_lateness.p50_ns),
        "lateness_p99_us": us(s.ik_lateness.p99_ns),
        "lateness_p999_us": us(s.ik_lateness.p999_ns),
        "lateness_max_us": us(s.ik_lateness.max_ns),
        "compute_p50_us": us(s.ik_compute.p50_ns),
        "compute_p99_us": us(s.ik_compute.p99_ns),
        "compute_p999_us": us(s.ik_compute.p999_ns),
        "compute_max_us": us(s.ik_compute.max_ns),
        "task_cycles": s.task_cycles,
        "task_overruns": s.task_overruns,
        "task_compute_p50_us": us(s.task_compute.p50_ns),
        "task_compute_p99_us": us(s.task_compute.p99_ns),
        "task_compute_p999_us": us(s.task_compute.p999_ns),
        "task_compute_max_us": us(s.task_compute.max_ns),
        "stale_events": s.stale_events,
        "rejected_commands": s.rejected_commands,
        "q_measured_rad": &s.q_measured_rad[..n],
        "q_command_rad": &s.q_command_rad[..n],
        "position_m": s.base_p_ee_m,
        "orientation_xyzw": s.base_quat_ee_xyzw,
        "motion_id": s.motion_id,
        "motion_state": MotionState::from_u32(s.motion_state).map_or("unknown", MotionState::name),
        "motion_error": ErrorCode::from_u32(s.motion_error).map_or("unknown", ErrorCode::name),
        "goal_position_m": s.base_p_goal_m,
        "goal_position_error_m": s.goal_position_error_m,
        "goal_orientation_error_rad": s.goal_orientation_error_rad,
        "model_id": s.model_id,
        "model_pending_id": s.model_pending_id,
        "models_adopted": s.models_adopted,
        "models_rejected": s.models_rejected,
        "model_rejected_id": s.model_rejected_id,
        "model_rejection": ModelRejection::from_u32(s.model_rejection).map_or("unknown", ModelRejection::name),
    });
    // Separation monitoring and perception; one `json!` of every key passes
    // the macro's recursion limit.
    let safety = json!({
        // Non-finite values (nothing tracked) are null.
        "ssm_separation_m": finite_or_null(s.ssm_separation_m),
        "ssm_protective_distance_m": finite_or_null(s.ssm_protective_distance_m),
        "ssm_speed_scale": s.ssm_speed_scale,
        "ssm_min_separation_m": finite_or_null(s.ssm_min_separation_m),
        "ssm_stops": s.ssm_stops,
        "ssm_stop_s": s.ssm_stop_cycles as f64 * s.ik_period_ns as f64 * 1e-9,
        "ssm_scaled_s": s.ssm_scaled_cycles as f64 * s.ik_period_ns as f64 * 1e-9,
        "perception_frame_age_ms": (s.perception_frame_age_ns != u64::MAX)
            .then_some(s.perception_frame_age_ns as f64 * 1e-6),
        "perception_frames_missed": s.perception_frames_missed,
        "perception_frames_late": s.perception_frames_late,
    });
    // The slowest task cycle and where its time went.
    let worst = json!({
        "task_worst_cycle": s.task_worst_cycle,
        "task_worst_compute_us": us(s.task_worst_compute_ns),
        "task_worst_stage": worst_stage_name(s),
        "task_worst_ingest_us": us(s.task_worst_stage_ns[0]),
        "task_worst_plan_us": us(s.task_worst_stage_ns[1]),
        "task_worst_publish_us": us(s.task_worst_stage_ns[2]),
        "task_worst_frames": s.task_worst_frames,
    });
    for part in [safety, worst] {
        if let (Some(all), serde_json::Value::Object(extra)) = (v.as_object_mut(), part) {
            all.extend(extra);
        }
    }
    v
}

fn finite_or_null(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn status(prefix: Option<&str>, json: bool) -> Result<ExitCode, AnyError> {
    let mut c = DaemonClient::connect(prefix)?;
    // A replay's statuses count too (stamped when they were recorded).
    let (s, source) = c.status_live_or_replayed(Duration::from_secs(1))?;
    let replayed = source == client::StatusSource::Replayed;
    if json {
        let mut v = status_json(&s);
        v["replayed"] = json!(replayed);
        println!("{v}");
        return Ok(ExitCode::SUCCESS);
    }
    let flags = monitor::safety_names(s.safety_flags);
    if replayed {
        println!(
            "replayed status on bus prefix '{}' (a recording, not a running daemon: stamped {:.1} s from now)",
            c.prefix(),
            rt::monotonic_ns().abs_diff(s.stamp_ns) as f64 * 1e-9
        );
    } else {
        println!("daemon on bus prefix '{}'", c.prefix());
    }
    println!("  mode            {}", mode_name(&s));
    println!(
        "  safety          {}",
        if flags.is_empty() {
            "ok".to_string()
        } else {
            flags.join(", ")
        }
    );
    println!(
        "  IK loop         {:.1} Hz (period {} us), {} cycles, {} overruns, {} skipped",
        s.ik_rate_hz,
        s.ik_period_ns / 1000,
        s.ik_cycles,
        s.ik_overruns,
        s.ik_skipped_cycles
    );
    println!(
        "  wake lateness   p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        us(s.ik_lateness.p50_ns),
        us(s.ik_lateness.p99_ns),
        us(s.ik_lateness.p999_ns),
        us(s.ik_lateness.max_ns)
    );
    println!(
        "  compute         p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        us(s.ik_compute.p50_ns),
        us(s.ik_compute.p99_ns),
        us(s.ik_compute.p999_ns),
        us(s.ik_compute.max_ns)
    );
    println!(
        "  task loop       {} cycles, {} overruns; compute p50 {:.1} us  p99 {:.1} us  max {:.1} us",
        s.task_cycles,
        s.task_overruns,
        us(s.task_compute.p50_ns),
        us(s.task_compute.p99_ns),
        us(s.task_compute.max_ns)
    );
    if s.task_worst_cycle > 0 {
        println!(
            "  slowest task    cycle {}: {:.1} us, most in {} (ingest {:.1} / plan {:.1} / publish {:.1} us, {} frames)",
            s.task_worst_cycle,
            us(s.task_worst_compute_ns),
            worst_stage_name(&s),
            us(s.task_worst_stage_ns[0]),
            us(s.task_worst_stage_ns[1]),
            us(s.task_worst_stage_ns[2]),
            s.task_worst_frames
        );
    }
    println!("  step allocs     {}", s.ik_step_allocations);
    let mm = |v: f64| {
        if v.is_finite() {
            format!("{:.0} mm", v * 1e3)
        } else {
            "-".to_string()
        }
    };
    println!(
        "  separation      S {} (S_p {}), speed scale {:.2}; min while moving {}; {} stop(s), {:.1} s stopped",
        mm(s.ssm_separation_m),
        mm(s.ssm_protective_distance_m),
        s.ssm_speed_scale,
        mm(s.ssm_min_separation_m),
        s.ssm_stops,
        s.ssm_stop_cycles as f64 * s.ik_period_ns as f64 * 1e-9
    );
    println!(
        "  perception      {}; {} frame(s) missed, {} late",
        if s.perception_frame_age_ns == u64::MAX {
            "no camera frame yet".to_string()
        } else {
            format!(
                "newest frame {:.0} ms old",
                s.perception_frame_age_ns as f64 * 1e-6
            )
        },
        s.perception_frames_missed,
        s.perception_frames_late
    );
    println!(
        "  flange          [{:.4}, {:.4}, {:.4}] m",
        s.base_p_ee_m[0], s.base_p_ee_m[1], s.base_p_ee_m[2]
    );
    println!(
        "  motion          #{} {} (error to goal {:.2} mm)",
        s.motion_id,
        MotionState::from_u32(s.motion_state).map_or("unknown", MotionState::name),
        s.goal_position_error_m * 1e3
    );
    println!(
        "  task model      {}{}; {} adopted, {} rejected{}",
        if s.model_id == 0 {
            "built-in (0)".to_string()
        } else {
            format!("#{}", s.model_id)
        },
        if s.model_pending_id != 0 {
            format!(", #{} pending until the task ends", s.model_pending_id)
        } else {
            String::new()
        },
        s.models_adopted,
        s.models_rejected,
        if s.models_rejected > 0 {
            let w = apprentice_daemon::tgp::pipeline::WireRejection {
                code: ModelRejection::from_u32(s.model_rejection).unwrap_or(ModelRejection::None),
                index: s.model_rejection_index,
                axis: s.model_rejection_axis,
                value: s.model_rejection_value,
                limit: s.model_rejection_limit,
            };
            let why = apprentice_daemon::tgp::pipeline::ModelError::from_wire(&w)
                .map_or_else(|| w.code.name().to_string(), |e| e.to_string());
            format!(" (last: #{}: {why})", s.model_rejected_id)
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// Builds the request for a Cartesian move.
pub fn cartesian_request(
    xyz: [f64; 3],
    quat: Option<[f64; 4]>,
    speed: Option<f64>,
) -> CommandRequest {
    CommandRequest {
        kind: CommandKind::MoveCartesian as u32,
        target: CartesianTarget {
            base_p_target_m: xyz,
            base_quat_target_xyzw: quat.unwrap_or([0.0, 0.0, 0.0, 1.0]),
            flags: if quat.is_some() {
                target_flags::HAS_ORIENTATION
            } else {
                0
            },
            max_speed_m_s: speed.unwrap_or(0.0),
            ..CartesianTarget::default()
        },
        ..CommandRequest::default()
    }
}

fn move_cmd(prefix: Option<&str>, args: &MoveArgs) -> Result<ExitCode, AnyError> {
    let req = match (&args.xyz, &args.joints) {
        (Some(xyz), _) => cartesian_request(*xyz, args.quat, args.speed),
        (None, Some(Floats(q))) => {
            let mut req = CommandRequest {
                kind: CommandKind::MoveJoints as u32,
                joint_count: q.len() as u32,
                ..CommandRequest::default()
            };
            req.q_target_rad[..q.len()].copy_from_slice(q);
            req
        }
        (None, None) => {
            return Err("give --xyz x,y,z (with optional --quat) or --joints q1,...".into());
        }
    };
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return Err(format!(
            "--timeout {}: must be a positive number of seconds",
            args.timeout
        )
        .into());
    }
    let mut c = DaemonClient::connect(prefix)?;
    let started = std::time::Instant::now();
    let result = c.request(req, Duration::from_secs(5)).and_then(|r| {
        c.wait_motion(r.motion_id, Duration::from_secs_f64(args.timeout))
            .map(|s| (r, s))
    });
    match result {
        Ok((r, s)) => {
            let elapsed = started.elapsed().as_secs_f64();
            if args.json {
                println!(
                    "{}",
                    json!({
                        "arrived": true,
                        "motion_id": r.motion_id,
                        "duration_s": elapsed,
                        "position_m": s.base_p_ee_m,
                        "orientation_xyzw": s.base_quat_ee_xyzw,
                        "position_error_m": s.goal_position_error_m,
                        "orientation_error_rad": s.goal_orientation_error_rad,
                    })
                );
            } else {
                println!(
                    "arrived (motion #{}) in {:.2} s: flange [{:.4}, {:.4}, {:.4}] m, error {:.3} mm / {:.3} deg",
                    r.motion_id,
                    elapsed,
                    s.base_p_ee_m[0],
                    s.base_p_ee_m[1],
                    s.base_p_ee_m[2],
                    s.goal_position_error_m * 1e3,
                    s.goal_orientation_error_rad.to_degrees()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            if args.json {
                println!("{}", error_json(&e));
            }
            Err(e.into())
        }
    }
}

/// A client error as one JSON object.
pub fn error_json(e: &ClientError) -> serde_json::Value {
    let code = match e {
        ClientError::Refused { code, .. } | ClientError::MotionFailed { code, .. } => code.name(),
        ClientError::NotRunning { .. } => "not_running",
        ClientError::Timeout { .. } => "timeout",
        ClientError::Bus(_) => "bus",
    };
    json!({"arrived": false, "error": code, "message": e.to_string()})
}

fn simple(prefix: Option<&str>, kind: CommandKind, done: &str) -> Result<ExitCode, AnyError> {
    let mut c = DaemonClient::connect(prefix)?;
    c.simple(kind)?;
    println!("{done}");
    Ok(ExitCode::SUCCESS)
}

/// `q` (the argument `flag`) as a joint vector of `model`.
fn joints_for(model: &RobotModel, q: &[f64], flag: &str) -> Result<JointVector, AnyError> {
    let n = model.joint_count();
    if q.len() != n {
        return Err(apprentice_daemon::files::BadInput(format!(
            "{flag} has {} values; robot '{}' has {n} joints",
            q.len(),
            model.name
        ))
        .into());
    }
    let mut v = JointVector::zeros();
    v.as_mut_slice()[..n].copy_from_slice(q);
    Ok(v)
}

fn kin_fk(robot: &str, q: &[f64], json: bool) -> Result<ExitCode, AnyError> {
    let model = RobotModel::load(robot)?;
    let q = joints_for(&model, q, "--q")?;
    let (p, quat) = pose_to_arrays(&model.fk(&q));
    if json {
        println!("{}", json!({"position_m": p, "orientation_xyzw": quat}));
    } else {
        println!(
            "{} flange ({}) in {}:",
            model.name, model.flange_link, model.base_link
        );
        println!("  position_m       [{:.9}, {:.9}, {:.9}]", p[0], p[1], p[2]);
        println!(
            "  orientation_xyzw [{:.9}, {:.9}, {:.9}, {:.9}]",
            quat[0], quat[1], quat[2], quat[3]
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn kin_ik(
    robot: &str,
    xyz: [f64; 3],
    quat: Option<[f64; 4]>,
    seed: Option<Vec<f64>>,
    json: bool,
) -> Result<ExitCode, AnyError> {
    let model = RobotModel::load(robot)?;
    let n = model.joint_count();
    let q_seed = match seed {
        Some(s) => joints_for(&model, &s, "--seed")?,
        None => model.home(),
    };
    let orientation = quat.unwrap_or([0.0, 0.0, 0.0, 1.0]);
    let target = pose_from_arrays(&xyz, &orientation).ok_or("--xyz/--quat are not a valid pose")?;
    let opts = SolveOptions {
        ignore_orientation: quat.is_none(),
        ..SolveOptions::default()
    };
    match ik::solve(&model, &target, &q_seed, &opts) {
        Ok(q) => {
            let pose = model.fk(&q);
            let (p, o) = pose_to_arrays(&pose);
            let pos_err = (pose.translation.vector - target.translation.vector).norm();
            let ori_err = pose.rotation.angle_to(&target.rotation);
            if json {
                println!(
                    "{}",
                    json!({
                        "q_rad": &q.as_slice()[..n],
                        "position_m": p,
                        "orientation_xyzw": o,
                        "position_error_m": pos_err,
                        "orientation_error_rad": if quat.is_some() { ori_err } else { 0.0 },
                    })
                );
            } else {
                let qs: Vec<String> = q.as_slice()[..n]
                    .iter()
                    .map(|v| format!("{v:.6}"))
                    .collect();
                println!("q_rad {}", qs.join(","));
                println!("  position error {:.3e} m", pos_err);
                if quat.is_some() {
                    println!("  orientation error {:.3e} rad", ori_err);
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            if json {
                println!(
                    "{}",
                    json!({"error": "unreachable", "message": e.to_string()})
                );
            }
            eprintln!("apprentice: unreachable: {e}");
            Ok(ExitCode::from(3))
        }
    }
}

/// `task_worst_stage` by name (`unknown(N)` for a value this CLI does not know).
fn worst_stage_name(s: &DaemonStatus) -> String {
    shm_schemas::TaskStage::from_u32(s.task_worst_stage).map_or_else(
        || format!("unknown({})", s.task_worst_stage),
        |t| t.name().to_owned(),
    )
}
