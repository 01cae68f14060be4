//! `apprentice-link`: joins this host's bus to another host's over Zenoh,
//! through iceoryx2's link tunnel; the chosen services cross, one
//! direction each (see the library's docs for the staging services).
//!
//! A process of its own at low priority (nice +10): the loops never wait
//! on it or on the network. One thread: discovery, propagation through the
//! tunnel and the copies between the real services and their stages,
//! every millisecond. SIGINT / SIGTERM or `--duration` stop it. Exit code
//! 0; bad arguments or set-up failures 2.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use apprentice_daemon::rt;
use apprentice_link::clock::{Clocks, HEARTBEAT_KEY, Heartbeat};
use apprentice_link::command::{CommandCounts, CommandIn, CommandOut};
use apprentice_link::ros2::Ros2Peer;
use apprentice_link::{
    Direction, LinkConfig, LinkError, Moved, REMOTE_TOML, ROBOT_TOML, Route, admits, open_route,
};
use clap::{Parser, ValueEnum};
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use shm_schemas::services;
use zenoh::Wait;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    /// The daemon's host: state out; commands, paths and models in.
    Robot,
    /// A remote host: the mirror image.
    Remote,
}

/// Relays chosen bus services to another host over Zenoh (iceoryx2's link
/// tunnel), one direction per service.
#[derive(Debug, Parser)]
#[command(name = "apprentice-link", version, about)]
struct Args {
    /// Which embedded configuration to start from.
    #[arg(long, value_enum, default_value = "robot")]
    role: Role,
    /// A link configuration file instead of the role's embedded one
    /// (config/link_robot.toml, config/link_remote.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Zenoh endpoints to listen on, replacing the file's (tcp/<addr>:<port>).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoints to connect to, replacing the file's.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// iceoryx2 prefix of the bus (default: $APPRENTICE_BUS_PREFIX, else
    /// `apprentice_`).
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Niceness of the process (0..=19).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
    nice: i32,
    /// Stop after this many seconds (default: until SIGINT / SIGTERM).
    #[arg(long, value_name = "S", value_parser = apprentice_daemon::numeric::timeout_s)]
    duration: Option<f64>,
    /// Once the session is open and the routes exist, write "ready" to FILE.
    #[arg(long, value_name = "FILE")]
    ready_file: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
enum AppError {
    #[error(transparent)]
    Config(#[from] LinkError),
    #[error(transparent)]
    Open(#[from] services::OpenError),
    #[error("cannot open the Zenoh session: {0}")]
    Session(String),
    #[error("cannot install the signal handlers: {0}")]
    Signal(String),
    #[error("--ready-file {path}: {source}")]
    ReadyFile {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("apprentice-link: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(args: &Args) -> Result<(), AppError> {
    let mut cfg = match &args.config {
        Some(path) => LinkConfig::from_file(path)?,
        None => match args.role {
            Role::Robot => LinkConfig::parse(ROBOT_TOML, "<embedded config/link_robot.toml>")?,
            Role::Remote => LinkConfig::parse(REMOTE_TOML, "<embedded config/link_remote.toml>")?,
        },
    };
    if !args.listen.is_empty() {
        cfg.zenoh.listen = args.listen.clone();
    }
    if !args.connect.is_empty() {
        cfg.zenoh.connect = args.connect.clone();
    }
    // The flags' endpoints pass the file's checks too.
    cfg.check("--listen/--connect")?;
    if let Err(e) = rt::set_nice(args.nice) {
        eprintln!(
            "apprentice-link: nice {}: {e} (running at the default)",
            args.nice
        );
    }
    let stop = rt::install_stop_signals().map_err(|e| AppError::Signal(e.to_string()))?;

    let bus = services::bus_config(args.bus_prefix.as_deref())?;
    let node = services::node::<apprentice_link::Bus>("apprentice-link", &bus)?;
    let mut routes: Vec<Box<dyn Route>> = Vec::new();
    for (service, direction) in cfg.routes() {
        routes.push(open_route(&node, &service, direction)?);
    }
    // The session opened here (not by the carrier) so that its error says
    // why (an address in use, an unreachable endpoint, a TLS file).
    let session = zenoh::open(cfg.zenoh_config()?).wait().map_err(|e| {
        AppError::Session(format!(
            "listen {:?} connect {:?}: {e}",
            cfg.zenoh.listen, cfg.zenoh.connect
        ))
    })?;
    let own_id = u128::from_le_bytes(session.zid().to_le_bytes());
    let peer = cfg.peer.clone();
    let ms = 1_000_000u64;
    let mut clocks = Clocks::new(own_id, peer.timeout_ms * ms, peer.max_round_trip_ms * ms);
    let heartbeat_out = session
        .declare_publisher(HEARTBEAT_KEY)
        .wait()
        .map_err(|e| AppError::Session(format!("heartbeat publisher: {e}")))?;
    let heartbeat_in = session
        .declare_subscriber(HEARTBEAT_KEY)
        .allowed_origin(zenoh::sample::Locality::Remote)
        .wait()
        .map_err(|e| AppError::Session(format!("heartbeat subscriber: {e}")))?;
    let (mut command_in, mut command_out) = match cfg.command() {
        Some(Direction::In) => (
            Some(CommandIn::open(
                &node,
                &session,
                peer.request_timeout_ms * ms,
            )?),
            None,
        ),
        Some(Direction::Out) => (
            None,
            Some(CommandOut::open(
                &node,
                session.clone(),
                own_id,
                peer.request_timeout_ms * ms,
            )?),
        ),
        None => (None, None),
    };
    // The ROS 2 peer shares the session (declared before the carrier takes it).
    let mut ros2 = if cfg.ros2.enabled {
        let r = Ros2Peer::open(&node, &session, &cfg.ros2)?;
        eprintln!(
            "apprentice-link: ros2: node {} in {} on domain {}; publishing {} (every joint \
             state), {} (one in {} joint states), {}; stamps {}",
            cfg.ros2.node_name,
            cfg.ros2.namespace,
            cfg.ros2.domain_id,
            r.keys[0],
            r.keys[1],
            cfg.ros2.tf_decimation,
            r.keys[2],
            cfg.ros2.stamps
        );
        Some(r)
    } else {
        None
    };
    let carrier = ZenohCarrier::open(session).map_err(|e| AppError::Session(format!("{e:?}")))?;
    let tunnel_node = services::node::<apprentice_link::Bus>("apprentice-link-tunnel", &bus)?;
    let tunnel = Tunnel::new(carrier, &bus);
    let mut link = Link::new(tunnel_node, tunnel).with_filter(admits);
    let (outs, ins) = routes.iter().fold((0, 0), |(o, i), r| match r.direction() {
        Direction::Out => (o + 1, i),
        Direction::In => (o, i + 1),
    });
    eprintln!(
        "apprentice-link: {outs} services out, {ins} in, commands {}; zenoh {} listen {:?} \
         connect {:?}",
        match cfg.command() {
            Some(Direction::In) => "in",
            Some(Direction::Out) => "out",
            None => "not crossing",
        },
        cfg.zenoh.mode,
        cfg.zenoh.listen,
        cfg.zenoh.connect
    );
    if let Some(path) = &args.ready_file {
        std::fs::write(path, "ready\n").map_err(|source| AppError::ReadyFile {
            path: path.display().to_string(),
            source,
        })?;
    }

    let start = Instant::now();
    let mut last_discovery = None::<Instant>;
    let mut last_error = None::<String>;
    let (mut total_out, mut total_in) = (Moved::default(), Moved::default());
    let mut last_heartbeat = None::<Instant>;
    let mut bad_heartbeats = 0u64;
    let mut was_alive = false;
    while !stop.load(std::sync::atomic::Ordering::Relaxed)
        && args
            .duration
            .is_none_or(|d| start.elapsed().as_secs_f64() < d)
    {
        // Discovery lists both buses: every 100 ms is enough to see a
        // service appear; propagation and the copies every millisecond.
        if last_discovery.is_none_or(|t| t.elapsed() >= Duration::from_millis(100)) {
            if let Err(e) = link.discover() {
                report(&mut last_error, format!("discovery: {e:?}"));
            }
            last_discovery = Some(Instant::now());
        }
        let now_ns = rt::monotonic_ns();
        while let Ok(Some(sample)) = heartbeat_in.try_recv() {
            match Heartbeat::decode(&sample.payload().to_bytes()) {
                Ok(hb) => {
                    clocks.heard(&hb, now_ns);
                }
                Err(e) => {
                    bad_heartbeats += 1;
                    report(&mut last_error, format!("heartbeat ignored: {e}"));
                }
            }
        }
        if last_heartbeat.is_none_or(|t| t.elapsed() >= Duration::from_millis(peer.heartbeat_ms)) {
            // Best effort: a heartbeat that cannot be sent is a silence
            // the peer notices.
            let _ = heartbeat_out.put(clocks.heartbeat(now_ns).encode()).wait();
            last_heartbeat = Some(Instant::now());
        }
        let alive = clocks.any_alive(now_ns);
        if alive != was_alive {
            eprintln!(
                "apprentice-link: peer {}",
                if alive {
                    "heard"
                } else {
                    "lost (no heartbeat)"
                }
            );
            was_alive = alive;
        }
        if let Some(c) = &mut command_in {
            c.pump(&clocks, now_ns);
        }
        if let Some(c) = &mut command_out {
            c.pump(&clocks, now_ns);
        }
        for r in routes
            .iter_mut()
            .filter(|r| r.direction() == Direction::Out)
        {
            total_out.add(r.pump(None));
        }
        if let Some(r) = &mut ros2 {
            r.pump();
        }
        if let Err(e) = link.propagate() {
            report(&mut last_error, format!("propagation: {e:?}"));
        }
        let offset = clocks.sole_offset(rt::monotonic_ns());
        for r in routes.iter_mut().filter(|r| r.direction() == Direction::In) {
            total_in.add(r.pump(offset));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    eprintln!(
        "apprentice-link: copied {} samples out, {} in; {} lost ({} out, {} in); {} in dropped \
         without a clock estimate of the peer; {bad_heartbeats} bad heartbeats",
        total_out.samples,
        total_in.samples,
        total_out.failed + total_in.failed,
        total_out.failed,
        total_in.failed,
        total_in.unsynced
    );
    if let Some(r) = &ros2 {
        let c = r.counts;
        eprintln!(
            "apprentice-link: ros2: published {} joint states, {} tf, {} statuses; {} bus samples \
             skipped (joint count, stamp or non-finite positions); {} failed",
            c.joint_states, c.tf, c.status, c.skipped, c.failed
        );
    }
    let counts = command_in
        .as_ref()
        .map(|c| c.counts)
        .or(command_out.as_ref().map(|c| c.counts));
    if let Some(CommandCounts {
        answered,
        refused,
        holds_for_lost_peers,
    }) = counts
    {
        eprintln!(
            "apprentice-link: commands: {answered} answered, {refused} refused (LinkDown or \
             malformed), {holds_for_lost_peers} holds sent for lost peers"
        );
    }
    Ok(())
}

/// Prints an error once until a different one happens.
fn report(last: &mut Option<String>, e: String) {
    if last.as_deref() != Some(e.as_str()) {
        eprintln!("apprentice-link: {e}");
        *last = Some(e);
    }
}
