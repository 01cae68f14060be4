//! `apprentice-view`: serves the bus live over the Foxglove WebSocket
//! protocol; Foxglove's "Open connection" (`ws://127.0.0.1:8765`) shows it.
//!
//! A process of its own at low priority (nice +10 for every thread,
//! including the SDK's): a slow viewer or a slow client never slows a
//! loop. It only subscribes to the bus, like the recorder, and drops (and
//! counts) what it cannot keep up with. Threads:
//!
//! - **receive** (own node: iceoryx2 ports are not `Send`): the recorder's
//!   receive loop, opening the services as they appear and draining them
//!   every millisecond into a bounded queue (full: drop and count);
//! - **view**: takes samples off the queue, converts those a client
//!   watches into the recorder's Foxglove views and logs them to the SDK;
//! - the SDK's tokio runtime: the WebSocket server, one queue per client
//!   (a slow client loses its oldest messages, never blocks the others).
//!
//! The URDF is served as an asset at `package://apprentice/<robot>.urdf`
//! (Foxglove's 3D panel, custom layer "URDF"), nothing else.
//!
//! SIGINT / SIGTERM or `--duration` stop it. Exit code 0; bad arguments or
//! set-up failures 2.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use apprentice_daemon::rt;
use apprentice_recorder::bus::{self, BusError, BusOptions};
use apprentice_recorder::catalog::{self, NoMatch, Service};
use apprentice_recorder::foxglove::{LoadRobotError, SceneInfo, load_robot};
use apprentice_recorder::meta::ClockPair;
use apprentice_recorder::record::Received;
use apprentice_recorder::stats::Counters;
use apprentice_sim_world::config::{
    ConfigError as WorldConfigError, DEFAULT_WORLD_TOML, Overrides, WorldConfig,
};
use apprentice_viewer::{Logged, ViewChannels};
use clap::Parser;
use shm_schemas::services::OpenError;

/// Serves the Apprentice bus live over the Foxglove WebSocket protocol:
/// the recorder's Foxglove views (joints, /tf, camera, scene, setpoints,
/// paths) and the fields of status, obstacle tracks and traces.
#[derive(Debug, Parser)]
#[command(name = "apprentice-view", version, about)]
struct Args {
    /// Address to listen on. The default serves this host only; the
    /// protocol has no authentication, so listen elsewhere only on a
    /// trusted network.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// TCP port (0: any free port; see --ready-file).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Services to serve: full names, short names or topics, `*` as a
    /// wildcard (as `apprentice-recorder --services`). Default: all.
    #[arg(long, num_args = 1.., value_name = "PATTERN")]
    services: Vec<String>,
    /// Send every N-th camera image (`foxglove.RawImage`, base64 in JSON,
    /// about 7.5 MiB/s at every frame); 0: none.
    #[arg(long, default_value_t = 1, value_name = "N")]
    camera_every: u32,
    /// Robot of the joint samples (names, FK for the flange and /tf; its
    /// URDF is served): panda, ur5 or a URDF path.
    #[arg(long, default_value = "panda")]
    robot: String,
    /// The sim-world scene (sizes and colours of the scene view; default:
    /// the embedded config/world.toml).
    #[arg(long, value_name = "FILE")]
    world_config: Option<PathBuf>,
    /// iceoryx2 prefix of the bus (default: $APPRENTICE_BUS_PREFIX, else
    /// `apprentice_`).
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Samples the receive thread may queue for the view thread; beyond
    /// that a sample is dropped and counted.
    #[arg(long, default_value_t = 4096, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    queue_capacity: u32,
    /// Messages the server queues per client before it drops that
    /// client's oldest.
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(16..=1_000_000))]
    client_backlog: u32,
    /// Niceness of the whole process (0..=19).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
    nice: i32,
    /// Stop after this many seconds (default: until SIGINT / SIGTERM).
    #[arg(long, value_name = "S", value_parser = parse_duration)]
    duration: Option<Duration>,
    /// Once listening, write the port (one line) to FILE.
    #[arg(long, value_name = "FILE")]
    ready_file: Option<PathBuf>,
}

fn parse_duration(s: &str) -> Result<Duration, String> {
    let v: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(v.is_finite() && v > 0.0 && v <= 1e7) {
        return Err(format!("{s:?}: a duration in seconds, > 0 and <= 1e7"));
    }
    Ok(Duration::from_secs_f64(v))
}

#[derive(Debug, thiserror::Error)]
enum AppError {
    #[error(transparent)]
    Services(#[from] NoMatch),
    #[error("--robot {spec}: {source}")]
    Robot {
        spec: String,
        #[source]
        source: LoadRobotError,
    },
    #[error("--world-config {path}: {source}")]
    ReadWorld {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("--world-config: {0}")]
    WorldConfig(#[from] WorldConfigError),
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Channel(#[from] apprentice_viewer::ChannelError),
    #[error("cannot listen on {host}:{port}: {source}")]
    Listen {
        host: String,
        port: u16,
        #[source]
        source: foxglove::FoxgloveError,
    },
    #[error("--ready-file {path}: {source}")]
    ReadyFile {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot install the signal handlers ({step}): {reason}")]
    Signal { step: &'static str, reason: String },
    #[error("cannot start the {what} thread: {reason}")]
    Thread { what: &'static str, reason: String },
}

/// What the view thread did, for the exit line.
#[derive(Default)]
struct ViewCounts {
    samples: AtomicU64,
    unwatched: AtomicU64,
    messages: AtomicU64,
    invalid: AtomicU64,
}

fn view_loop(
    mut channels: ViewChannels,
    rx: crossbeam::channel::Receiver<Received>,
    counts: Arc<ViewCounts>,
) {
    // SYNC: Relaxed on every counter: statistics read once at the end,
    // after the thread is joined.
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(r) => {
                counts.samples.fetch_add(1, Ordering::Relaxed);
                match channels.log(&r) {
                    Logged::Unwatched => counts.unwatched.fetch_add(1, Ordering::Relaxed),
                    Logged::Sent(n) => counts.messages.fetch_add(n as u64, Ordering::Relaxed),
                    Logged::Invalid => counts.invalid.fetch_add(1, Ordering::Relaxed),
                };
            }
            Err(crossbeam::channel::RecvTimeoutError::Timeout) => {}
            Err(crossbeam::channel::RecvTimeoutError::Disconnected) => break,
        }
    }
}

fn run(args: Args) -> Result<(), AppError> {
    // Before any thread exists: every thread (the SDK's runtime too)
    // inherits it.
    if let Err(e) = rt::set_nice(args.nice) {
        tracing::warn!("keeping the default priority: {e}");
    }
    let services = catalog::select(&args.services)?;
    let robot = load_robot(&args.robot).map_err(|source| AppError::Robot {
        spec: args.robot.clone(),
        source,
    })?;
    let (world_origin, world_text) = match &args.world_config {
        None => (
            "<embedded config/world.toml>".to_owned(),
            DEFAULT_WORLD_TOML.to_owned(),
        ),
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| AppError::ReadWorld {
                path: p.display().to_string(),
                source,
            })?,
        ),
    };
    let world = WorldConfig::parse(&world_text, &world_origin, &Overrides::default())?;
    let config = shm_schemas::services::bus_config(args.bus_prefix.as_deref())?;
    let prefix = config.global.prefix.to_string();
    let stop = rt::install_stop_signals().map_err(|e| AppError::Signal {
        step: e.step,
        reason: e.reason,
    })?;

    let ctx = foxglove::Context::new();
    let clock = ClockPair::now();
    let channels = ViewChannels::new(
        &ctx,
        &services,
        robot.info,
        SceneInfo::from_world(&world),
        args.camera_every,
        i64::try_from(clock.offset_ns()).unwrap_or(0),
    )?;
    let topics = channels.topics();
    let asset_uri = format!("package://apprentice/{}", robot.urdf_name);
    let urdf = Arc::new(robot.urdf.into_bytes());
    let server = {
        let (asset_uri, urdf) = (asset_uri.clone(), urdf.clone());
        foxglove::WebSocketServer::new()
            .name(format!("apprentice ({prefix})"))
            .context(&ctx)
            .bind(args.host.clone(), args.port)
            .message_backlog_size(args.client_backlog as usize)
            .server_info(
                [
                    ("bus_prefix".to_owned(), prefix.clone()),
                    ("robot".to_owned(), args.robot.clone()),
                    ("urdf".to_owned(), asset_uri.clone()),
                ]
                .into(),
            )
            .fetch_asset_handler_blocking_fn(move |_client, uri: String| {
                if uri == asset_uri {
                    Ok(urdf.as_ref().clone())
                } else {
                    Err(format!("{uri}: not served (only {asset_uri})"))
                }
            })
            .start_blocking()
            .map_err(|source| AppError::Listen {
                host: args.host.clone(),
                port: args.port,
                source,
            })?
    };
    let port = server.port();

    let counters = Arc::new(Counters::default());
    let counts = Arc::new(ViewCounts::default());
    let (tx, rx) = crossbeam::channel::bounded::<Received>(args.queue_capacity as usize);
    let viewer = {
        let counts = counts.clone();
        std::thread::Builder::new()
            .name("view".into())
            .spawn(move || view_loop(channels, rx, counts))
            .map_err(|e| AppError::Thread {
                what: "view",
                reason: e.to_string(),
            })?
    };
    let bus_options = BusOptions {
        config,
        services: services.clone(),
        retry_period: Duration::from_millis(200),
        create: false,
        poll_period: Duration::from_millis(1),
    };
    let receiver = bus::spawn_receive_thread("view-receive", bus_options, tx, counters.clone());
    let stop_all = |server: foxglove::WebSocketServerHandle,
                    receiver: Option<std::thread::JoinHandle<()>>| {
        rt::request_stop();
        if let Some(r) = receiver {
            let _ = r.join();
        }
        let _ = viewer.join();
        server.stop().wait_blocking();
    };
    let receiver = match receiver {
        Ok((r, _)) => r,
        Err(e) => {
            stop_all(server, None);
            return Err(e.into());
        }
    };
    if let Some(path) = &args.ready_file
        && let Err(source) = std::fs::write(path, format!("{port}\n"))
    {
        stop_all(server, Some(receiver));
        return Err(AppError::ReadyFile {
            path: path.display().to_string(),
            source,
        });
    }
    eprintln!(
        "apprentice-view: bus prefix '{prefix}', {} topic(s) at ws://{}:{port} (Foxglove: Open connection); URDF at {asset_uri}",
        topics.len(),
        args.host,
    );
    let started = Instant::now();
    // SYNC: Relaxed: the stop flag carries no data.
    while !stop.load(Ordering::Relaxed) && !rt::stop_requested() {
        if args.duration.is_some_and(|d| started.elapsed() >= d) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    stop_all(server, Some(receiver));
    let dropped: u64 = services
        .iter()
        .map(|&s: &Service| counters.of(s).queue_drops.load(Ordering::Relaxed))
        .sum();
    eprintln!(
        "apprentice-view: stopping: {} samples ({} unwatched, {} not showable, {dropped} dropped behind), {} messages sent",
        counts.samples.load(Ordering::Relaxed),
        counts.unwatched.load(Ordering::Relaxed),
        counts.invalid.load(Ordering::Relaxed),
        counts.messages.load(Ordering::Relaxed),
    );
    Ok(())
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,foxglove=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("apprentice-view: {e}");
            ExitCode::from(2)
        }
    }
}
