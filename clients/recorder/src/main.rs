//! `apprentice-recorder`: records the bus to an MCAP file.
//!
//! Thin adapter: it parses the arguments, loads the robot model and the
//! scene dimensions (for the Foxglove views), writes the file's metadata,
//! and runs two threads:
//!
//! - **receive** (own node: iceoryx2 ports are not `Send`): opens the
//!   selected services as they appear, drains them every millisecond and
//!   pushes copies into a bounded queue (full: drop and count);
//! - **writer** (nice +5): takes samples off the queue and writes MCAP,
//!   closing a zstd chunk at least every `--chunk-period-ms`.
//!
//! SIGINT / SIGTERM or `--duration` end the recording: the receive thread
//! stops, the writer drains the queue, writes the final statistics and the
//! summary, and the process prints what it wrote (per service and channel;
//! `--json`: one JSON object on stdout). Exit code 0; bad arguments or set-up
//! failures 2; a write failure during the recording 1 (the file then holds
//! every chunk closed before it).

use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use apprentice_daemon::config::{ConfigError as DaemonConfigError, DEFAULT_TOML, DaemonConfig};
use apprentice_daemon::tgp::pipeline::{EMBEDDED_TASK_TOML, TaskConfig, TaskConfigError};
use apprentice_recorder::bus::{self, BusError, BusOptions};
use apprentice_recorder::catalog::{self, NoMatch, Service};
use apprentice_recorder::foxglove::{LoadRobotError, RobotInfo, SceneInfo, load_robot};
use apprentice_recorder::meta::{self, ClockPair, MetaInputs};
use apprentice_recorder::record::{
    AttachmentSpec, ChannelCount, Format, Received, RecordError, Recording, RecordingOptions,
};
use apprentice_recorder::ros2;
use apprentice_recorder::stats::{Counters, ServiceStats};
use apprentice_sim_world::config::{
    ConfigError as WorldConfigError, DEFAULT_WORLD_TOML, Overrides, WorldConfig,
};
use clap::Parser;
use serde::Serialize;
use shm_schemas::services::OpenError;

/// Records the Apprentice bus (every pub/sub service, or the chosen ones)
/// to an MCAP file with zstd chunks: exact `#[repr(C)]` channels for replay
/// and Foxglove JSON views.
/// A whole recording with the camera and its Foxglove image view, MiB/s
/// (the default scene: 25 Hz, 320 x 240, zstd level 1; docs/BENCHMARKS.md).
const CAMERA_MIB_S_WITH_VIEW: f64 = 9.5;
/// The same with `--camera-view-every 0`, MiB/s.
const CAMERA_MIB_S_NO_VIEW: f64 = 4.4;

#[derive(Debug, Parser)]
#[command(
    name = "apprentice-recorder",
    version,
    about,
    allow_negative_numbers = true
)]
struct Args {
    /// Output file (default: apprentice-YYYYMMDD-HHMMSS.mcap, UTC).
    #[arg(short = 'o', long = "output", value_name = "FILE.mcap")]
    output: Option<PathBuf>,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Services to record: full names (apprentice/camera/top), short names
    /// (camera/top) or topics, `*` as a wildcard (joint_*). Default: all
    /// (with --format ros2: all that have a ROS 2 message).
    #[arg(long, num_args = 1.., value_name = "PATTERN")]
    services: Vec<String>,
    /// The file's format. `apprentice`: exact channels for replay and
    /// re-execution, Foxglove JSON views. `ros2`: a rosbag2 that ROS 2
    /// tools read (`ros2 bag info/play FILE.mcap`, rosbags): CDR messages
    /// with ros2msg schemas on /joint_states, /tf (FK of the links),
    /// /apprentice/joint_command, /apprentice/task_setpoint and
    /// /apprentice/status (diagnostic_msgs/DiagnosticArray); it cannot be
    /// replayed onto the bus.
    #[arg(long, value_enum, default_value_t = FormatArg::Apprentice)]
    format: FormatArg,
    /// With --format ros2: the clock of the header stamps. `monotonic`
    /// (default): the bus stamps as they are, CLOCK_MONOTONIC of the robot
    /// host; `wall`: moved to the wall clock by the offset measured at
    /// start, the clock of the log times (what `ros2 bag play --clock`
    /// and use_sim_time need).
    #[arg(long, value_enum, value_name = "CLOCK")]
    ros2_stamps: Option<Ros2Stamps>,
    /// Stop after this many seconds (default: until SIGINT / SIGTERM).
    #[arg(long, value_name = "S", value_parser = parse_duration)]
    duration: Option<Duration>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// iceoryx2 prefix of the bus (default: $APPRENTICE_BUS_PREFIX, else
    /// `apprentice_`).
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Robot model of the joint samples (names, FK for the flange pose and
    /// the link frames; its URDF is attached): panda, ur5 or a URDF path.
    #[arg(long, default_value = "panda")]
    robot: String,
    /// The daemon configuration of the run, stored in the metadata
    /// (default: the embedded config/daemon.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The daemon's task file of the run (its `--task-config`), stored in
    /// the metadata for re-execution (default: the embedded
    /// config/task.toml).
    #[arg(long, value_name = "FILE")]
    task_config: Option<PathBuf>,
    /// The sim-world scene of the run: table, object and obstacle sizes and
    /// colours for the scene view, stored in the metadata (default: the
    /// embedded config/world.toml).
    #[arg(long, value_name = "FILE")]
    world_config: Option<PathBuf>,
    /// An RNG seed of the run for the metadata, as key=value (repeatable):
    /// --seed-info world=3 --seed-info learner=7.
    #[arg(long, value_name = "KEY=VALUE", value_parser = parse_seed)]
    seed_info: Vec<(String, String)>,
    /// Samples the receive thread may queue for the writer; beyond that a
    /// sample is dropped and counted.
    #[arg(long, default_value_t = 4096, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    queue_capacity: u32,
    /// Close and flush an MCAP chunk at least this often, ms (what a killed
    /// recorder loses at most).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    chunk_period_ms: u64,
    /// zstd level of the chunks. 1 costs the writer about half the CPU of
    /// zstd's default 3 for a file about 6 % larger (docs/BENCHMARKS.md,
    /// "Recorder"); higher levels trade more CPU for less disk.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=19))]
    zstd_level: u32,
    /// Write the camera's Foxglove image view (`foxglove.RawImage`, the
    /// pixels again, base64 in JSON) for every N-th frame only; 0: never.
    /// The exact channel keeps every frame (re-execution needs them), so
    /// this only thins what Foxglove shows; docs/BENCHMARKS.md has the
    /// MiB/s of each choice.
    #[arg(long, default_value_t = 1, value_name = "N")]
    camera_view_every: u32,
    /// How often to look for services that are not on the bus yet, ms.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    retry_ms: u64,
    /// Create every selected service at once instead of waiting for its
    /// publisher: started before the daemon, the recorder records every
    /// sample from the first (what `apprentice replay --reexecute` needs).
    #[arg(long)]
    create_services: bool,
    /// Once subscribed to every selected service already on the bus, write
    /// their names (one a line) to FILE: a supervisor waits for it before it
    /// starts the run to record.
    #[arg(long, value_name = "FILE")]
    ready_file: Option<PathBuf>,
}

/// `--format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum FormatArg {
    /// Exact channels and Foxglove views.
    Apprentice,
    /// A rosbag2 (CDR, ros2msg).
    Ros2,
}

/// `--ros2-stamps`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Ros2Stamps {
    /// CLOCK_MONOTONIC of the robot host, as on the bus.
    Monotonic,
    /// The wall clock (the log times' clock).
    Wall,
}

#[derive(Debug, thiserror::Error)]
enum AppError {
    #[error(transparent)]
    Services(#[from] NoMatch),
    #[error("{0}")]
    Usage(String),
    #[error("--robot {spec}: {source}")]
    Robot {
        spec: String,
        #[source]
        source: LoadRobotError,
    },
    #[error("{flag} {path}: {source}")]
    Read {
        flag: &'static str,
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("--config: {0}")]
    DaemonConfig(#[from] DaemonConfigError),
    #[error("--world-config: {0}")]
    WorldConfig(#[from] WorldConfigError),
    #[error("--task-config: {0}")]
    TaskConfig(#[from] TaskConfigError),
    #[error("output {path}: {source}")]
    Output {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("output {path}: {source}")]
    Record {
        path: String,
        #[source]
        source: RecordError,
    },
    #[error(transparent)]
    Bus(#[from] OpenError),
    #[error("cannot install the signal handler for {signal}: {reason}")]
    Signal {
        signal: &'static str,
        reason: String,
    },
    #[error("cannot start the {what} thread: {reason}")]
    Thread { what: &'static str, reason: String },
}

impl From<BusError> for AppError {
    fn from(e: BusError) -> Self {
        match e {
            BusError::Open(o) => AppError::Bus(o),
            BusError::Thread(reason) => AppError::Thread {
                what: "receive",
                reason,
            },
        }
    }
}

/// What the recorder wrote: the exit summary.
#[derive(Debug, Serialize)]
struct Summary {
    file: String,
    bytes: u64,
    duration_s: f64,
    messages: u64,
    complete: bool,
    error: Option<String>,
    services: Vec<ServiceStats>,
    channels: Vec<ChannelCount>,
    /// CPU time the writer thread used (compression and I/O), s.
    writer_cpu_s: f64,
    /// The most samples the writer's queue held at once (of `--queue-capacity`).
    queue_peak: u64,
}

fn read(flag: &'static str, path: &std::path::Path) -> Result<String, AppError> {
    std::fs::read_to_string(path).map_err(|source| AppError::Read {
        flag,
        path: path.display().to_string(),
        source,
    })
}

fn default_output() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    PathBuf::from(format!(
        "apprentice-{y:04}{m:02}{d:02}-{:02}{:02}{:02}.mcap",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    ))
}

fn robot(spec: &str) -> Result<(RobotInfo, AttachmentSpec), AppError> {
    let files = load_robot(spec).map_err(|source| AppError::Robot {
        spec: spec.to_owned(),
        source,
    })?;
    Ok((
        files.info,
        AttachmentSpec {
            name: files.urdf_name,
            media_type: "application/xml".to_owned(),
            data: files.urdf.into_bytes(),
        },
    ))
}

type Writer = BufWriter<std::fs::File>;

/// The writer thread: writes until the queue is closed and drained.
fn write_loop(
    recording: Recording<Writer>,
    rx: crossbeam::channel::Receiver<Received>,
    poll: Duration,
) -> (Vec<ChannelCount>, Option<RecordError>, f64) {
    let (counts, err) = write_all(recording, rx, poll);
    let cpu_s = apprentice_daemon::rt::thread_cpu_ns() as f64 * 1e-9;
    (counts, err, cpu_s)
}

fn write_all(
    mut recording: Recording<Writer>,
    rx: crossbeam::channel::Receiver<Received>,
    poll: Duration,
) -> (Vec<ChannelCount>, Option<RecordError>) {
    if let Err(e) = apprentice_daemon::rt::set_nice(5) {
        tracing::warn!("writer thread keeps its priority: {e}");
    }
    loop {
        let step = match rx.recv_timeout(poll) {
            Ok(r) => recording.write(&r),
            Err(crossbeam::channel::RecvTimeoutError::Timeout) => Ok(()),
            Err(crossbeam::channel::RecvTimeoutError::Disconnected) => break,
        };
        let step = step.and_then(|()| recording.maybe_flush(apprentice_daemon::rt::monotonic_ns()));
        if let Err(e) = step {
            tracing::error!("{e}; stopping the recording");
            apprentice_daemon::rt::request_stop();
            let counts = recording.channel_counts();
            // The writer is dropped without a summary: the file keeps the
            // chunks closed so far.
            drop(rx);
            return (counts, Some(e));
        }
    }
    match recording.finish(apprentice_daemon::rt::monotonic_ns()) {
        Ok((counts, file)) => {
            let err = file.into_inner().err().map(|e| RecordError::Mcap {
                what: "flushing the file",
                source: mcap::McapError::Io(e.into_error()),
            });
            (counts, err)
        }
        Err(e) => (Vec::new(), Some(e)),
    }
}

fn run(args: Args) -> Result<(Summary, bool), AppError> {
    let format = match args.format {
        FormatArg::Apprentice => Format::Apprentice,
        FormatArg::Ros2 => Format::Ros2,
    };
    let services = match format {
        Format::Apprentice => {
            if args.ros2_stamps.is_some() {
                return Err(AppError::Usage(
                    "--ros2-stamps needs --format ros2".to_owned(),
                ));
            }
            catalog::select(&args.services)?
        }
        Format::Ros2 => ros2::select(&args.services).map_err(AppError::Usage)?,
    };
    let (robot, urdf) = robot(&args.robot)?;
    let daemon_config = match &args.config {
        None => (
            "<embedded config/daemon.toml>".to_owned(),
            DEFAULT_TOML.to_owned(),
        ),
        Some(p) => {
            DaemonConfig::from_file(p)?;
            (p.display().to_string(), read("--config", p)?)
        }
    };
    let task_config = match &args.task_config {
        None => (
            "<embedded config/task.toml>".to_owned(),
            EMBEDDED_TASK_TOML.to_owned(),
        ),
        Some(p) => {
            TaskConfig::from_file(p)?;
            (p.display().to_string(), read("--task-config", p)?)
        }
    };
    let (world_origin, world_text) = match &args.world_config {
        None => (
            "<embedded config/world.toml>".to_owned(),
            DEFAULT_WORLD_TOML.to_owned(),
        ),
        Some(p) => (p.display().to_string(), read("--world-config", p)?),
    };
    let world = WorldConfig::parse(&world_text, &world_origin, &Overrides::default())?;
    let scene = SceneInfo::from_world(&world);

    let config = shm_schemas::services::bus_config(args.bus_prefix.as_deref())?;
    let prefix = config.global.prefix.to_string();
    let path = args.output.clone().unwrap_or_else(default_output);
    let path_s = path.display().to_string();
    let file = if args.force {
        std::fs::File::create(&path)
    } else {
        std::fs::File::create_new(&path)
    }
    .map_err(|source| AppError::Output {
        path: path_s.clone(),
        source,
    })?;

    let clock = ClockPair::now();
    let inputs = MetaInputs {
        bus_prefix: prefix.clone(),
        services: services
            .iter()
            .map(|s| s.service_name().to_owned())
            .collect(),
        command_line: std::env::args().collect(),
        robot: format!("{} ({})", args.robot, robot.model.name),
        daemon_config,
        task_config,
        world_config: (world_origin, world_text),
        seeds: args.seed_info.clone(),
    };
    let counters = Arc::new(Counters::default());
    let wall_minus_monotonic_ns = i64::try_from(clock.offset_ns()).unwrap_or(0);
    let options = RecordingOptions {
        format,
        ros2_stamp_offset_ns: match args.ros2_stamps {
            Some(Ros2Stamps::Wall) => wall_minus_monotonic_ns,
            Some(Ros2Stamps::Monotonic) | None => 0,
        },
        services: services.clone(),
        chunk_period_ns: args.chunk_period_ms * 1_000_000,
        zstd_level: args.zstd_level,
        camera_view_every: args.camera_view_every,
        start_ns: clock.monotonic_ns,
        wall_minus_monotonic_ns,
        metadata: meta::records(&inputs, &clock),
        attachments: vec![urdf],
    };
    let recording = Recording::new(
        BufWriter::with_capacity(1 << 20, file),
        &options,
        robot,
        scene,
        counters.clone(),
    )
    .map_err(|source| AppError::Record {
        path: path_s.clone(),
        source,
    })?;

    apprentice_daemon::rt::install_stop_signals().map_err(|e| AppError::Signal {
        signal: e.step,
        reason: e.reason,
    })?;

    let (tx, rx) = crossbeam::channel::bounded::<Received>(args.queue_capacity as usize);
    let poll = Duration::from_millis(50);
    let writer = std::thread::Builder::new()
        .name("recorder-write".into())
        .spawn(move || write_loop(recording, rx, poll))
        .map_err(|e| AppError::Thread {
            what: "writer",
            reason: e.to_string(),
        })?;
    let bus_options = BusOptions {
        config,
        services: services.clone(),
        retry_period: Duration::from_millis(args.retry_ms),
        create: args.create_services,
        poll_period: Duration::from_millis(1),
    };
    let (receiver, opened) =
        match bus::spawn_receive_thread("recorder-receive", bus_options, tx, counters.clone()) {
            Ok(r) => r,
            Err(e) => {
                apprentice_daemon::rt::request_stop();
                let _ = writer.join();
                let _ = std::fs::remove_file(&path);
                return Err(e.into());
            }
        };
    if let Some(ready) = &args.ready_file {
        // Written after the first pass over the bus: whoever waits for this
        // file knows every service that existed is recorded from now on.
        let text: String = opened
            .iter()
            .map(|s| format!("{}\n", s.service_name()))
            .collect();
        if let Err(source) = std::fs::write(ready, text) {
            apprentice_daemon::rt::request_stop();
            let _ = receiver.join();
            let _ = writer.join();
            let _ = std::fs::remove_file(&path);
            return Err(AppError::Output {
                path: ready.display().to_string(),
                source,
            });
        }
    }
    let started = Instant::now();
    eprintln!(
        "apprentice-recorder: recording {} service(s) on prefix '{prefix}' to {path_s}{}",
        services.len(),
        match args.duration {
            Some(d) => format!(" for {:.1} s", d.as_secs_f64()),
            None => " until SIGINT / SIGTERM".to_owned(),
        }
    );
    if services.contains(&Service::CameraTop) {
        // Measured on the default scene (25 Hz, 320 x 240, docs/BENCHMARKS.md
        // "Recorder"): say what an hour costs before it is spent.
        let mib_s = match args.camera_view_every {
            0 => CAMERA_MIB_S_NO_VIEW,
            1 => CAMERA_MIB_S_WITH_VIEW,
            n => {
                CAMERA_MIB_S_NO_VIEW
                    + (CAMERA_MIB_S_WITH_VIEW - CAMERA_MIB_S_NO_VIEW) / f64::from(n)
            }
        };
        eprintln!(
            "apprentice-recorder: the camera costs about {mib_s:.1} MiB/s ({:.0} GiB an hour) at the default scene's rate{}",
            mib_s * 3600.0 / 1024.0,
            if args.camera_view_every == 1 {
                "; --camera-view-every 0 drops the Foxglove image view (half), --services without camera/top leaves about 0.1 MiB/s (no re-execution)"
            } else {
                ""
            }
        );
    }
    while !apprentice_daemon::rt::stop_requested() {
        if args.duration.is_some_and(|d| started.elapsed() >= d) {
            apprentice_daemon::rt::request_stop();
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = receiver.join();
    let (channels, error, writer_cpu_s) = writer.join().unwrap_or_else(|_| {
        (
            Vec::new(),
            Some(RecordError::Mcap {
                what: "writing (the writer thread panicked)",
                source: mcap::McapError::AttemptedWriteAfterFailure,
            }),
            0.0,
        )
    });
    let services = counters.snapshot(&services);
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let failed = error.is_some();
    Ok((
        Summary {
            file: path_s,
            bytes,
            duration_s: started.elapsed().as_secs_f64(),
            messages: channels.iter().map(|c| c.messages).sum(),
            complete: !failed,
            error: error.map(|e| e.to_string()),
            services,
            channels,
            writer_cpu_s,
            queue_peak: counters.queue_peak(),
        },
        failed,
    ))
}

fn print_summary(s: &Summary) {
    eprintln!(
        "apprentice-recorder: wrote {} messages, {:.1} MiB in {:.1} s to {}{}",
        s.messages,
        s.bytes as f64 / (1024.0 * 1024.0),
        s.duration_s,
        s.file,
        if s.complete { "" } else { " (incomplete)" }
    );
    eprintln!(
        "  writer: {:.1} s CPU ({:.0} % of the recording); queue peak {} samples",
        s.writer_cpu_s,
        100.0 * s.writer_cpu_s / s.duration_s.max(1e-9),
        s.queue_peak
    );
    eprintln!(
        "  {:<32} {:>9} {:>9} {:>9} {:>11} {:>8}",
        "service", "received", "written", "bus gaps", "queue drops", "invalid"
    );
    for v in &s.services {
        eprintln!(
            "  {:<32} {:>9} {:>9} {:>9} {:>11} {:>8}{}",
            v.service,
            v.received,
            v.written,
            v.bus_gaps,
            v.queue_drops,
            v.invalid,
            if v.open { "" } else { "  (never appeared)" }
        );
    }
    eprintln!("  {:<40} {:<36} {:>9}", "channel", "schema", "messages");
    for c in &s.channels {
        eprintln!("  {:<40} {:<36} {:>9}", c.topic, c.schema, c.messages);
    }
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
    let json = args.json;
    match run(args) {
        Ok((summary, failed)) => {
            if json {
                match serde_json::to_string(&summary) {
                    Ok(s) => println!("{s}"),
                    Err(e) => eprintln!("apprentice-recorder: error: summary: {e}"),
                }
            } else {
                print_summary(&summary);
            }
            if failed {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("apprentice-recorder: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn parse_duration(s: &str) -> Result<Duration, String> {
    apprentice_daemon::numeric::timeout(s)
}

fn parse_seed(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => Ok((k.trim().to_owned(), v.trim().to_owned())),
        _ => Err(format!("{s:?}: expected key=value, e.g. world=3")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_and_duration_arguments_are_checked() {
        assert_eq!(parse_seed("world=3").unwrap(), ("world".into(), "3".into()));
        assert!(parse_seed("=3").is_err());
        assert!(parse_seed("world").is_err());
        assert_eq!(parse_duration("1.5").unwrap(), Duration::from_millis(1500));
        assert!(parse_duration("-1").is_err());
        assert!(parse_duration("nan").is_err());
    }

    #[test]
    fn default_output_names_the_utc_time() {
        let p = default_output().display().to_string();
        assert!(
            p.starts_with("apprentice-20") && p.ends_with(".mcap"),
            "{p}"
        );
        assert_eq!(p.len(), "apprentice-YYYYMMDD-HHMMSS.mcap".len());
    }
}
