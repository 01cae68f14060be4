//! `view-load`: the IK loop's wake-up lateness with and without live
//! Foxglove viewers attached, against a bare `clock_nanosleep` thread in the
//! same phases.
//!
//! The bench starts the release `apprentice-daemon`, `apprentice-sim-servo`
//! and `apprentice-sim-world` on a private bus prefix (the daemon idle, the
//! world moving its obstacles and rendering its camera at 25 Hz), then runs
//! three phases of `--phase-s` each:
//!
//! 1. `off`: no viewer;
//! 2. `on`: `apprentice-view` with `--clients` WebSocket clients of the
//!    bench's own (tungstenite, one thread each) subscribed to every
//!    channel, the camera images included, as Foxglove would be;
//! 3. `off_again`: the viewer stopped.
//!
//! Lateness of the IK thread: from its cycle traces (`apprentice/trace/ik`,
//! whose stamp is the wake instant) on its fixed 4 ms grid; the grid's
//! phase is the earliest wake seen (a wake is never before its deadline),
//! so the figures are lateness beyond the run's earliest wake: low by that
//! wake's own lateness, a few us, the same in every phase.
//! Baseline: a bench thread at SCHED_FIFO 60 sleeping to absolute 4 ms
//! deadlines, timed in every phase. The `on`/`off` ratios of both say
//! whether the viewer moves the IK loop's tail beyond what it does to any
//! thread on the host; `off_again` against `off` is the run's own noise:
//! `ik_p99_on_within_noise` is true when the `on`/`off` ratio of the IK
//! p99 is at most that noise ratio (the larger of `off_again`/`off` and its
//! inverse) plus 0.1.

use std::io::ErrorKind;
use std::net::TcpStream;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use apprentice_bench::{
    BenchError, Figures, LatencyRecorder, Out, fail, procs, ratio, setup_rt_thread,
};
use apprentice_daemon::rt;
use clap::Parser;
use iceoryx2::prelude::*;
use serde_json::{Value, json};
use shm_schemas::services;

const DAEMON: &str = "apprentice-daemon";
const SERVO: &str = "apprentice-sim-servo";
const WORLD: &str = "apprentice-sim-world";
const VIEWER: &str = "apprentice-view";
const BUILD_HINT: &str = "cargo build --release -p apprentice-daemon -p apprentice-sim-servo -p apprentice-sim-world -p apprentice-viewer -p apprentice-bench";
const PHASES: [&str; 3] = ["off", "on", "off_again"];

/// IK lateness with and without live viewers, against a bare sleeper.
#[derive(Debug, Parser)]
#[command(name = "view-load")]
struct Args {
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
    /// Length of each phase, s.
    #[arg(long, default_value_t = 20.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    phase_s: f64,
    /// WebSocket clients attached to the viewer in the `on` phase.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=16))]
    clients: u32,
    /// The daemon's `ik_loop.stale_cycles` (relaxed as in `e2e`).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..))]
    stale_cycles: u32,
    /// Directory of the release binaries (default: this executable's).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("view-load: {e}");
        std::process::exit(1);
    }
}

/// The phase now (an index into [`PHASES`]), shared with the threads.
struct Shared {
    phase: AtomicUsize,
    stop: AtomicBool,
    /// Stops the WebSocket clients (before the viewer goes).
    clients_stop: AtomicBool,
    /// Messages and bytes the clients received in the `on` phase.
    messages: AtomicU64,
    bytes: AtomicU64,
    /// Clients that subscribed.
    subscribed: AtomicUsize,
}

/// A bare sleeper at 250 Hz: its lateness per phase.
fn baseline_thread(shared: &Shared) -> (Vec<LatencyRecorder>, bool) {
    let rt_ok = setup_rt_thread(Some(60), None).fifo;
    let mut rec: Vec<LatencyRecorder> = PHASES.iter().map(|_| LatencyRecorder::new()).collect();
    let mut clock = rt::PeriodicClock::new(4_000_000);
    // SYNC: Relaxed on the phase and stop flags: no data is published with
    // them.
    while !shared.stop.load(Ordering::Relaxed) {
        let tick = clock.wait();
        let phase = shared.phase.load(Ordering::Relaxed);
        if let Some(r) = rec.get_mut(phase) {
            r.record_ns(tick.lateness_ns());
        }
    }
    (rec, rt_ok)
}

/// The IK cycle traces' wake stamps, tagged with the phase they fell in.
fn trace_thread(prefix: &str, shared: &Shared) -> Result<Vec<(u64, usize)>, BenchError> {
    let config = services::bus_config(Some(prefix))?;
    let node = services::node::<ipc::Service>("bench-view-load-traces", &config)?;
    let sub = services::trace_ik(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| fail("trace subscriber", e))?;
    let mut out = Vec::with_capacity(1 << 16);
    // SYNC: Relaxed, see `baseline_thread`.
    while !shared.stop.load(Ordering::Relaxed) {
        let phase = shared.phase.load(Ordering::Relaxed);
        while let Ok(Some(t)) = sub.receive() {
            out.push((t.stamp_ns, phase));
        }
        // The trace buffer holds 256 cycles (1 s): 10 ms is far inside.
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(out)
}

/// One WebSocket client: subscribes to every advertised channel and
/// counts what arrives until the stop flag.
fn client_thread(port: u16, shared: &Shared) -> Result<(), BenchError> {
    use tungstenite::client::IntoClientRequest;
    use tungstenite::{Message, http::HeaderValue};
    let stream = TcpStream::connect(("127.0.0.1", port)).map_err(|e| fail("connecting", e))?;
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .map_err(|e| fail("request", e))?;
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut ws, _) = tungstenite::client(request, stream).map_err(|e| fail("handshake", e))?;
    ws.get_ref()
        .set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(|e| fail("read timeout", e))?;
    let mut next_sub = 1u32;
    // SYNC: Relaxed, see `baseline_thread`.
    while !shared.clients_stop.load(Ordering::Relaxed) {
        let msg = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
            {
                continue;
            }
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => break,
            Err(e) => return Err(fail("reading", e)),
        };
        match msg {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap_or(Value::Null);
                if v["op"] == "advertise" {
                    let subs: Vec<Value> = v["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|c| {
                            next_sub += 1;
                            json!({"id": next_sub, "channelId": c["id"]})
                        })
                        .collect();
                    ws.send(Message::text(
                        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
                    ))
                    .map_err(|e| fail("subscribing", e))?;
                    shared.subscribed.fetch_add(1, Ordering::Relaxed);
                }
            }
            Message::Binary(b) if shared.phase.load(Ordering::Relaxed) == 1 => {
                shared.messages.fetch_add(1, Ordering::Relaxed);
                shared.bytes.fetch_add(b.len() as u64, Ordering::Relaxed);
            }
            _ => {}
        }
    }
    let _ = ws.close(None);
    Ok(())
}

fn summary_json(r: &LatencyRecorder) -> Value {
    let s = r.summary();
    json!({
        "count": s.count,
        "p50_us": s.p50_ns as f64 / 1e3,
        "p99_us": s.p99_ns as f64 / 1e3,
        "p999_us": s.p999_ns as f64 / 1e3,
        "max_us": s.max_ns as f64 / 1e3,
    })
}

/// CPU time of a process so far (user + system), s.
fn process_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command's closing parenthesis: utime is the 14th
    // field of the line, stime the 15th.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz.max(1.0))
}

fn run(args: &Args) -> Result<(), BenchError> {
    let out = Out {
        json_only: args.json,
    };
    let paths = procs::find_binaries(
        args.bin_dir.as_deref(),
        &[DAEMON, SERVO, WORLD, VIEWER],
        BUILD_HINT,
    )?;
    let stop_signal = rt::install_stop_signals().map_err(|e| fail("signal handlers", e))?;
    let prefix = format!("bench_view_{}_", std::process::id());
    let config_file = procs::relaxed_daemon_config(&prefix, args.stale_cycles)?;
    let p = |s: &str| s.to_owned();
    let bus = [p("--bus-prefix"), prefix.clone()];
    let mut children = procs::Children::new("view-load", &prefix);
    let mut daemon_args = bus.to_vec();
    daemon_args.extend([p("--config"), config_file.0.display().to_string()]);
    let mut servo_args = bus.to_vec();
    servo_args.extend([p("--fifo-priority"), p("70"), p("--cpu-affinity"), p("1")]);
    children.spawn(DAEMON, &paths[0], &daemon_args)?;
    children.spawn(SERVO, &paths[1], &servo_args)?;
    children.spawn(WORLD, &paths[2], &bus)?;
    out.say(format!(
        "view-load: {DAEMON}, {SERVO}, {WORLD} on bus prefix '{prefix}'; phases of {} s: {}",
        args.phase_s,
        PHASES.join(", ")
    ));
    // Up: IK traces arriving.
    {
        let config = services::bus_config(Some(&prefix))?;
        let node = services::node::<ipc::Service>("bench-view-load-probe", &config)?;
        let t0 = Instant::now();
        let seen = loop {
            children.check_alive().map_err(|e| {
                match procs::staleness_note(&paths, BUILD_HINT) {
                    Some(n) => BenchError(format!("{e}\nnote: {n}")),
                    None => e,
                }
            })?;
            if let Ok(f) = services::trace_ik(&node)
                && let Ok(sub) = f.subscriber_builder().create()
            {
                std::thread::sleep(Duration::from_millis(50));
                if let Ok(Some(_)) = sub.receive() {
                    break true;
                }
            }
            if t0.elapsed() > Duration::from_secs(20) {
                break false;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        if !seen {
            return Err(BenchError(
                "no IK cycle trace within 20 s of starting the daemon".into(),
            ));
        }
    }
    let shared = Arc::new(Shared {
        phase: AtomicUsize::new(0),
        stop: AtomicBool::new(false),
        clients_stop: AtomicBool::new(false),
        messages: AtomicU64::new(0),
        bytes: AtomicU64::new(0),
        subscribed: AtomicUsize::new(0),
    });
    let baseline = {
        let s = shared.clone();
        std::thread::spawn(move || baseline_thread(&s))
    };
    let traces = {
        let (s, prefix) = (shared.clone(), prefix.clone());
        std::thread::spawn(move || trace_thread(&prefix, &s))
    };
    let phase = Duration::from_secs_f64(args.phase_s);
    let interrupted = || stop_signal.load(Ordering::Relaxed);
    let wait = |d: Duration| {
        let end = Instant::now() + d;
        while Instant::now() < end && !interrupted() {
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let result = (|| -> Result<(f64, usize), BenchError> {
        wait(phase);
        // The viewer and its clients come up before the `on` phase starts.
        let ready = std::env::temp_dir().join(format!("{prefix}view-port"));
        let _ready_guard = procs::RemoveOnDrop(ready.clone());
        let mut viewer_args = bus.to_vec();
        viewer_args.extend([
            p("--port"),
            p("0"),
            p("--ready-file"),
            ready.display().to_string(),
        ]);
        let mut viewer = procs::Children::new("view-load", &format!("{prefix}v_"));
        viewer.spawn(VIEWER, &paths[3], &viewer_args)?;
        let t0 = Instant::now();
        let port: u16 = loop {
            viewer.check_alive()?;
            if let Some(port) = std::fs::read_to_string(&ready)
                .ok()
                .and_then(|t| t.trim().parse().ok())
            {
                break port;
            }
            if t0.elapsed() > Duration::from_secs(20) {
                return Err(BenchError(
                    "apprentice-view did not listen within 20 s".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let clients: Vec<_> = (0..args.clients)
            .map(|_| {
                let s = shared.clone();
                std::thread::spawn(move || client_thread(port, &s))
            })
            .collect();
        let t0 = Instant::now();
        while shared.subscribed.load(Ordering::Relaxed) < args.clients as usize {
            if t0.elapsed() > Duration::from_secs(10) {
                return Err(BenchError(format!(
                    "{} of {} clients subscribed within 10 s",
                    shared.subscribed.load(Ordering::Relaxed),
                    args.clients
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Let every channel's first messages arrive before timing.
        std::thread::sleep(Duration::from_millis(500));
        let viewer_pid = viewer.pids().first().copied();
        let cpu0 = viewer_pid.and_then(process_cpu_s);
        shared.phase.store(1, Ordering::Relaxed);
        let on_start = Instant::now();
        wait(phase);
        let on_s = on_start.elapsed().as_secs_f64();
        let cpu1 = viewer_pid.and_then(process_cpu_s);
        shared.phase.store(2, Ordering::Relaxed);
        shared.clients_stop.store(true, Ordering::Relaxed);
        for c in clients {
            if let Ok(Err(e)) = c.join() {
                out.say(format!("view-load: a client ended with {e}"));
            }
        }
        viewer.stop();
        wait(phase);
        let cpu = match (cpu0, cpu1) {
            (Some(a), Some(b)) => (b - a) / on_s.max(1e-9),
            _ => f64::NAN,
        };
        Ok((cpu, args.clients as usize))
    })();
    shared.stop.store(true, Ordering::Relaxed);
    let (base, base_rt) = baseline
        .join()
        .map_err(|_| BenchError("baseline thread panicked".into()))?;
    let stamps = traces
        .join()
        .map_err(|_| BenchError("trace thread panicked".into()))??;
    children.stop();
    drop(config_file);
    let (viewer_cpu, clients) = result?;

    let wakes: Vec<u64> = stamps.iter().map(|&(s, _)| s).collect();
    let lateness = rt::grid_lateness_ns(&wakes, 4_000_000);
    let mut ik: Vec<LatencyRecorder> = PHASES.iter().map(|_| LatencyRecorder::new()).collect();
    for (&l, &(_, phase)) in lateness.iter().zip(&stamps) {
        ik[phase.min(2)].record_ns(l);
    }
    let on_s = args.phase_s;
    let messages = shared.messages.load(Ordering::Relaxed);
    let bytes = shared.bytes.load(Ordering::Relaxed);
    let mut f = Figures::new("view-load");
    f.host();
    f.set("phase_s", args.phase_s);
    f.set("clients", clients as u64);
    f.set("baseline_fifo", base_rt);
    let mut ratios = serde_json::Map::new();
    for (i, name) in PHASES.iter().enumerate() {
        f.set(&format!("ik_lateness_{name}"), summary_json(&ik[i]));
        f.set(&format!("baseline_lateness_{name}"), summary_json(&base[i]));
        out.say(format!(
            "{}\n{}",
            ik[i].summary().line(&format!("{name}: IK lateness")),
            base[i].summary().line(&format!("{name}: bare sleeper"))
        ));
    }
    for (key, pick) in [
        (
            "p50",
            (|s: &apprentice_bench::Summary| s.p50_ns) as fn(&_) -> u64,
        ),
        ("p99", |s| s.p99_ns),
        ("p999", |s| s.p999_ns),
    ] {
        let (off, on, again) = (
            pick(&ik[0].summary()),
            pick(&ik[1].summary()),
            pick(&ik[2].summary()),
        );
        ratios.insert(format!("ik_{key}_on_over_off"), json!(ratio(on, off)));
        ratios.insert(
            format!("ik_{key}_off_again_over_off"),
            json!(ratio(again, off)),
        );
        ratios.insert(
            format!("baseline_{key}_on_over_off"),
            json!(ratio(pick(&base[1].summary()), pick(&base[0].summary()))),
        );
    }
    // The run's own noise: how far the two phases without a viewer differ.
    let p99 = |i: usize| ik[i].summary().p99_ns;
    let noise = ratio(p99(2), p99(0))
        .zip(ratio(p99(0), p99(2)))
        .map(|(a, b)| a.max(b));
    let within = ratio(p99(1), p99(0))
        .zip(noise)
        .map(|(on, noise)| on <= noise + 0.1);
    ratios.insert("ik_p99_noise_ratio".into(), json!(noise));
    ratios.insert("ik_p99_on_within_noise".into(), json!(within));
    for (k, v) in ratios {
        f.set(&k, v);
    }
    f.set("viewer_cpu_fraction", viewer_cpu);
    f.set("clients_messages_per_s", messages as f64 / on_s);
    f.set("clients_mib_per_s", bytes as f64 / on_s / (1024.0 * 1024.0));
    out.say(format!(
        "viewer: {:.1} % of a core; its {clients} clients got {:.0} messages/s, {:.2} MiB/s in all",
        viewer_cpu * 100.0,
        messages as f64 / on_s,
        bytes as f64 / on_s / (1024.0 * 1024.0)
    ));
    out.finish(&f);
    Ok(())
}
