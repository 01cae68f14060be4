//! `link-load`: the IK loop's wake-up lateness with and without a busy
//! `apprentice-link`, phases alternating in one run, against a bare
//! `clock_nanosleep` thread in the same phases.
//!
//! The bench starts the release `apprentice-daemon` and
//! `apprentice-sim-servo` on a private bus prefix A (the robot's host; the
//! daemon idle, with the relaxed staleness of `view-load` and `e2e`), then
//! runs `--phases` phases of `--phase-s` each, alternating (A/B/A/B, so
//! drift shows):
//!
//! - `idle`: no link process at all;
//! - `busy`: `apprentice-link --role robot` on A (listening on a free port
//!   of 127.0.0.1) and `apprentice-link --role remote` on a second private
//!   prefix B (connecting to it), each with its embedded configuration
//!   (everything config/link_robot.toml and config/link_remote.toml
//!   carry: state, status, limits, tracks, plan and both traces out of A,
//!   paths, models and demonstrations into A, commands as queries). The
//!   link is made busy by a flood publisher on B (a bench thread at nice
//!   +10) writing 32,808-byte `PosePath`s on B's `apprentice/motion/path`,
//!   `--flood-burst` every `--flood-period-us` (default 4 a millisecond:
//!   the remote link's path subscriber holds 4 and its loop takes them
//!   every millisecond, so this is as fast as the link takes them), from
//!   the phase's start to its end; the robot's link writes each that
//!   arrives on A's motion/path, where the daemon reads it (a path is only
//!   followed on a `FollowPath` command: none is sent). A reader on B
//!   (nice +10, a remote monitor's part) counts what comes out of A. The
//!   links are started before the phase (and their clock estimates
//!   awaited: B's joint states flowing, then 0.5 s) and stopped after it;
//!   those transitions belong to no phase.
//!
//! Lateness of the IK thread: from its cycle traces (`apprentice/trace/ik`,
//! stamped at the wake, told to a phase by their stamp) on its 4 ms grid,
//! whose phase is the run's earliest wake, found from the traces' cycle
//! counters (`apprentice_bench::cycle_lateness_ns`: a wake up to a period
//! late is read as late; `view-load`'s reading takes one more than 2 ms
//! late for the grid, which this host produces under load). Baseline: a
//! bench thread at SCHED_FIFO 60 sleeping to absolute 4 ms deadlines, in
//! every phase.
//! Ratios busy/idle are of the phases of each kind taken together; the
//! spread between the phases of one kind is the run's own noise.
//!
//! Throughput during the busy phases: samples the robot's link wrote into
//! A (its exit count: the flood's paths, the only inbound traffic), over
//! the phase time, times 32,808 bytes; samples that reached B's reader
//! during the phase, by service, times their sizes. The links' exit lines
//! (lost samples, samples dropped before a clock estimate) and the
//! carrier's "inbox is full" warnings in their logs are reported as they
//! are. Loopback only; multicast never (the link never scouts by
//! multicast).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use apprentice_bench::links::{self, LINK, LinkSummary};
use apprentice_bench::{
    BenchError, Figures, LatencyRecorder, Out, Summary, fail, procs, ratio, setup_rt_thread,
};
use apprentice_daemon::rt;
use clap::Parser;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde_json::{Map, Value, json};
use shm_schemas::{DaemonStatus, PosePath, services};

type Svc = ipc::Service;

const DAEMON: &str = "apprentice-daemon";
const SERVO: &str = "apprentice-sim-servo";
const BUILD_HINT: &str = "cargo build --release -p apprentice-daemon -p apprentice-sim-servo -p apprentice-link -p apprentice-bench";
/// The phase tag of the time between phases (links starting or stopping).
const TRANSITION: usize = usize::MAX;
const PERIOD_NS: u64 = 4_000_000;
const PATH_BYTES: usize = core::mem::size_of::<PosePath>();
/// What comes out of A (the embedded robot configuration's `out`), with
/// the size of a sample.
const OUT_SERVICES: [(&str, usize); 7] = [
    (
        services::JOINT_STATE,
        core::mem::size_of::<shm_schemas::JointState>(),
    ),
    (services::STATUS, core::mem::size_of::<DaemonStatus>()),
    (
        services::LIMITS,
        core::mem::size_of::<shm_schemas::DaemonLimits>(),
    ),
    (
        services::OBSTACLE_TRACKS,
        core::mem::size_of::<shm_schemas::ObstacleTracks>(),
    ),
    (
        services::MPC_PLAN,
        core::mem::size_of::<shm_schemas::MpcPlan>(),
    ),
    (
        services::TRACE_IK,
        core::mem::size_of::<shm_schemas::IkCycleTrace>(),
    ),
    (
        services::TRACE_TASK,
        core::mem::size_of::<shm_schemas::TaskCycleTrace>(),
    ),
];

/// IK lateness with and without a busy link, phases alternating.
#[derive(Debug, Parser)]
#[command(name = "link-load")]
struct Args {
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
    /// Length of each phase, s.
    #[arg(long, default_value_t = 15.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    phase_s: f64,
    /// Number of phases, alternating idle / busy from idle.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(2..=20))]
    phases: u32,
    /// Paths the flood publishes every --flood-period-us (0: no flood, the
    /// links carry only the daemon's own traffic).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(0..=64))]
    flood_burst: u32,
    /// Period of the flood's bursts, us.
    #[arg(long, default_value_t = 1_000, value_parser = clap::value_parser!(u64).range(100..=1_000_000))]
    flood_period_us: u64,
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
        eprintln!("link-load: {e}");
        std::process::exit(1);
    }
}

fn phase_name(i: usize) -> &'static str {
    if i.is_multiple_of(2) { "idle" } else { "busy" }
}

/// The phase now (an index, or [`TRANSITION`]), shared with the threads.
struct Shared {
    phase: AtomicUsize,
    stop: AtomicBool,
    /// The trace reader's subscriber exists (traces before it are not
    /// kept: history 0).
    tracing: AtomicBool,
}

/// A bare sleeper at 250 Hz: its lateness per phase, and per kind (idle,
/// busy).
fn baseline_thread(
    shared: &Shared,
    phases: usize,
) -> (Vec<LatencyRecorder>, [LatencyRecorder; 2], bool) {
    let rt_ok = setup_rt_thread(Some(60), None).fifo;
    let mut rec: Vec<LatencyRecorder> = (0..phases).map(|_| LatencyRecorder::new()).collect();
    let mut kind = [LatencyRecorder::new(), LatencyRecorder::new()];
    let mut clock = rt::PeriodicClock::new(PERIOD_NS);
    // SYNC: Relaxed on the phase and stop flags: no data is published with
    // them.
    while !shared.stop.load(Ordering::Relaxed) {
        let tick = clock.wait();
        let phase = shared.phase.load(Ordering::Relaxed);
        if let Some(r) = rec.get_mut(phase) {
            r.record_ns(tick.lateness_ns());
            kind[phase % 2].record_ns(tick.lateness_ns());
        }
    }
    (rec, kind, rt_ok)
}

/// One IK cycle trace: its wake stamp and its cycle counter.
type TraceStamp = (u64, u64);

/// The IK cycle traces' wake stamps (the phases are told by their
/// windows afterwards).
fn trace_thread(prefix: &str, shared: &Shared) -> Result<Vec<TraceStamp>, BenchError> {
    let config = services::bus_config(Some(prefix))?;
    let node = services::node::<Svc>("bench-link-load-traces", &config)?;
    let sub = services::trace_ik(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| fail("trace subscriber", e))?;
    let mut out = Vec::with_capacity(1 << 17);
    shared.tracing.store(true, Ordering::Relaxed);
    // SYNC: Relaxed, see `baseline_thread`.
    while !shared.stop.load(Ordering::Relaxed) {
        while let Ok(Some(t)) = sub.receive() {
            out.push((t.stamp_ns, t.seq));
        }
        // The trace buffer holds 256 cycles (1 s): 10 ms is far inside.
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(out)
}

/// The flood's and B's reader's counters, and their stop flag.
#[derive(Default)]
struct Busy {
    stop: AtomicBool,
    /// Paths published on B.
    sent: AtomicU64,
    /// Paths whose loan or send failed.
    send_failed: AtomicU64,
    /// Samples B's reader got, per [`OUT_SERVICES`] entry.
    out: [AtomicU64; OUT_SERVICES.len()],
}

/// The flood publisher on B: `burst` paths every `period`, at nice +10.
fn flood_thread(prefix: &str, burst: u32, period: Duration, busy: &Busy) -> Result<(), BenchError> {
    links::nice_this_thread(10);
    links::tight_timer_slack();
    let config = services::bus_config(Some(prefix))?;
    let node = services::node::<Svc>("bench-link-load-flood", &config)?;
    let publisher = services::pose_path(&node)?
        .publisher_builder()
        .create()
        .map_err(|e| fail("motion/path publisher on B", e))?;
    let mut path = Box::new(PosePath {
        dt_ns: 10_000_000,
        pose_count: 2,
        ..PosePath::default()
    });
    let mut seq = 0u64;
    let mut next = Instant::now();
    // SYNC: Relaxed: counters and a stop flag, no data published with them.
    while !busy.stop.load(Ordering::Relaxed) {
        for _ in 0..burst {
            seq += 1;
            path.seq = seq;
            path.path_id = seq;
            path.stamp_ns = rt::monotonic_ns();
            let sent = publisher
                .loan_uninit()
                .map_err(|_| ())
                .and_then(|s| s.write_payload(*path).send().map_err(|_| ()));
            match sent {
                Ok(_) => busy.sent.fetch_add(1, Ordering::Relaxed),
                Err(()) => busy.send_failed.fetch_add(1, Ordering::Relaxed),
            };
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    Ok(())
}

fn drain<T: core::fmt::Debug + ZeroCopySend + 'static>(sub: &Subscriber<Svc, T, ()>) -> u64 {
    let mut n = 0;
    while let Ok(Some(_)) = sub.receive() {
        n += 1;
    }
    n
}

/// B's reader: counts what arrives of each outgoing service, at nice +10.
fn out_reader_thread(prefix: &str, busy: &Busy) -> Result<(), BenchError> {
    links::nice_this_thread(10);
    let config = services::bus_config(Some(prefix))?;
    let node = services::node::<Svc>("bench-link-load-remote-reader", &config)?;
    macro_rules! sub {
        ($factory:path, $what:expr) => {
            $factory(&node)?
                .subscriber_builder()
                .create()
                .map_err(|e| fail(concat!($what, " subscriber on B"), e))?
        };
    }
    let js = sub!(services::joint_state, "joint_state");
    let st = sub!(services::status, "status");
    let li = sub!(services::limits, "limits");
    let ot = sub!(services::obstacle_tracks, "obstacle_tracks");
    let mp = sub!(services::mpc_plan, "mpc_plan");
    let ti = sub!(services::trace_ik, "trace/ik");
    let tt = sub!(services::trace_task, "trace/task");
    // SYNC: Relaxed, see `flood_thread`.
    while !busy.stop.load(Ordering::Relaxed) {
        let counts = [
            drain(&js),
            drain(&st),
            drain(&li),
            drain(&ot),
            drain(&mp),
            drain(&ti),
            drain(&tt),
        ];
        for (c, n) in busy.out.iter().zip(counts) {
            c.fetch_add(n, Ordering::Relaxed);
        }
        // The smallest buffer that matters here is the joint state's 64
        // (256 ms at 250 Hz): 5 ms is far inside.
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

fn summary_json(s: &Summary) -> Value {
    json!({
        "count": s.count,
        "p50_us": s.p50_ns as f64 / 1e3,
        "p99_us": s.p99_ns as f64 / 1e3,
        "p999_us": s.p999_ns as f64 / 1e3,
        "max_us": s.max_ns as f64 / 1e3,
    })
}

/// The newest status on A, draining the subscriber.
fn newest_status(sub: &Subscriber<Svc, DaemonStatus, ()>, last: &mut Option<DaemonStatus>) {
    while let Ok(Some(s)) = sub.receive() {
        *last = Some(*s);
    }
}

/// What one phase measured besides the lateness (filled in after it).
#[derive(Default)]
struct PhaseFacts {
    seconds: f64,
    /// CLOCK_MONOTONIC window of the phase, ns: the IK traces stamped in
    /// it are the phase's.
    window_ns: (u64, u64),
    daemon_cpu_fraction: Option<f64>,
    ik_overruns: Option<u64>,
    ik_skipped_cycles: Option<u64>,
    stale_events: Option<u64>,
    busy: Option<BusyFacts>,
}

/// A busy phase's link figures.
#[derive(Default)]
struct BusyFacts {
    flood_sent: u64,
    flood_send_failed: u64,
    out_counts: [u64; OUT_SERVICES.len()],
    robot: Option<LinkSummary>,
    remote: Option<LinkSummary>,
    robot_cpu_fraction: Option<f64>,
    remote_cpu_fraction: Option<f64>,
    /// From the links' start to the clock estimates (B's joint states), s.
    link_up_s: f64,
}

impl BusyFacts {
    fn in_samples(&self) -> Option<u64> {
        self.robot.map(|r| r.copied_in)
    }

    fn out_samples(&self) -> u64 {
        self.out_counts.iter().sum()
    }

    fn out_bytes(&self) -> u64 {
        self.out_counts
            .iter()
            .zip(OUT_SERVICES)
            .map(|(&n, (_, size))| n * size as u64)
            .sum()
    }
}

/// Daemon status counters `after - before`.
fn status_delta(
    before: &Option<DaemonStatus>,
    after: &Option<DaemonStatus>,
    pick: fn(&DaemonStatus) -> u64,
) -> Option<u64> {
    Some(pick(after.as_ref()?).saturating_sub(pick(before.as_ref()?)))
}

fn cpu_fraction(before: Option<u64>, after: Option<u64>, seconds: f64) -> Option<f64> {
    Some(after?.checked_sub(before?)? as f64 / 1e9 / seconds.max(1e-9))
}

/// Everything one busy phase needs beyond the shared state.
struct BusyPhase<'a> {
    args: &'a Args,
    link_bin: &'a std::path::Path,
    prefix_a: &'a str,
    prefix_b: &'a str,
    index: usize,
}

impl BusyPhase<'_> {
    /// Starts the links, waits for their estimates, floods for the phase
    /// (`measure` runs the phase's timing), stops everything.
    fn run(
        &self,
        out: &Out,
        measure: &mut dyn FnMut() -> Result<f64, BenchError>,
    ) -> Result<(f64, BusyFacts), BenchError> {
        let endpoint = links::loopback_endpoint(links::free_loopback_port()?);
        let tmp = std::env::temp_dir();
        let ready_robot =
            procs::RemoveOnDrop(tmp.join(format!("{}p{}_robot.ready", self.prefix_a, self.index)));
        let ready_remote =
            procs::RemoveOnDrop(tmp.join(format!("{}p{}_remote.ready", self.prefix_b, self.index)));
        let p = |s: &str| s.to_owned();
        let mut children =
            procs::Children::new("link-load", &format!("{}p{}_", self.prefix_a, self.index));
        let t0 = Instant::now();
        children.spawn(
            "link-robot",
            self.link_bin,
            &[
                p("--role"),
                p("robot"),
                p("--bus-prefix"),
                p(self.prefix_a),
                p("--listen"),
                endpoint.clone(),
                p("--ready-file"),
                ready_robot.0.display().to_string(),
            ],
        )?;
        children.spawn(
            "link-remote",
            self.link_bin,
            &[
                p("--role"),
                p("remote"),
                p("--bus-prefix"),
                p(self.prefix_b),
                p("--connect"),
                endpoint.clone(),
                p("--ready-file"),
                ready_remote.0.display().to_string(),
            ],
        )?;
        let busy = Arc::new(Busy::default());
        let mut reader = None;
        let mut flood = None;
        let result = (|| -> Result<(f64, BusyFacts), BenchError> {
            for (r, what) in [
                (&ready_robot, "the robot's link"),
                (&ready_remote, "the remote link"),
            ] {
                links::wait_for_file(&r.0, &mut children, Duration::from_secs(20), what)?;
            }
            reader = Some({
                let (b, prefix) = (busy.clone(), self.prefix_b.to_owned());
                std::thread::spawn(move || out_reader_thread(&prefix, &b))
            });
            // B's joint states flowing: B's link has its clock estimate;
            // A's link heard the same heartbeats, 0.5 s more for it.
            while busy.out[0].load(Ordering::Relaxed) == 0 {
                children.check_alive()?;
                if reader.as_ref().is_some_and(|r| r.is_finished()) {
                    return Err(BenchError("B's reader ended before any joint state".into()));
                }
                if t0.elapsed() > Duration::from_secs(30) {
                    return Err(BenchError(
                        "no joint state reached B within 30 s of starting the links".into(),
                    ));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let link_up_s = t0.elapsed().as_secs_f64();
            std::thread::sleep(Duration::from_millis(500));
            let pids = children.pids();
            let cpu0: Vec<Option<u64>> = pids.iter().map(|&p| links::process_cpu_ns(p)).collect();
            let out0: Vec<u64> = busy.out.iter().map(|c| c.load(Ordering::Relaxed)).collect();
            if self.args.flood_burst > 0 {
                let (b, prefix) = (busy.clone(), self.prefix_b.to_owned());
                let (burst, period) = (
                    self.args.flood_burst,
                    Duration::from_micros(self.args.flood_period_us),
                );
                flood = Some(std::thread::spawn(move || {
                    flood_thread(&prefix, burst, period, &b)
                }));
            }
            let seconds = measure()?;
            // The phase is over: the flood stops first, then the counts;
            // the links get 0.3 s to deliver what is on its way before
            // they are stopped (their exit counts are the deliveries).
            let cpu1: Vec<Option<u64>> = pids.iter().map(|&p| links::process_cpu_ns(p)).collect();
            busy.stop.store(true, Ordering::Relaxed);
            if let Some(f) = flood.take() {
                f.join()
                    .map_err(|_| BenchError("the flood thread panicked".into()))??;
            }
            std::thread::sleep(Duration::from_millis(300));
            let mut facts = BusyFacts {
                flood_sent: busy.sent.load(Ordering::Relaxed),
                flood_send_failed: busy.send_failed.load(Ordering::Relaxed),
                robot_cpu_fraction: cpu_fraction(cpu0[0], cpu1[0], seconds),
                remote_cpu_fraction: cpu_fraction(cpu0[1], cpu1[1], seconds),
                link_up_s,
                ..BusyFacts::default()
            };
            for (i, c) in busy.out.iter().enumerate() {
                facts.out_counts[i] = c.load(Ordering::Relaxed) - out0[i];
            }
            Ok((seconds, facts))
        })();
        busy.stop.store(true, Ordering::Relaxed);
        if let Some(f) = flood.take() {
            let _ = f.join();
        }
        if let Some(r) = reader.take() {
            match r.join() {
                Ok(Err(e)) => out.say(format!("link-load: B's reader: {e}")),
                Err(_) => out.say("link-load: B's reader panicked"),
                Ok(Ok(())) => {}
            }
        }
        let logs = children.stop_with_logs();
        let (mut seconds, mut facts) = result?;
        let summary = |name: &str| {
            logs.iter()
                .find(|(n, _, _)| *n == name)
                .and_then(|(_, _, log)| LinkSummary::parse(log))
        };
        facts.robot = summary("link-robot");
        facts.remote = summary("link-remote");
        seconds = seconds.max(1e-9);
        Ok((seconds, facts))
    }
}

fn run(args: &Args) -> Result<(), BenchError> {
    let out = Out {
        json_only: args.json,
    };
    let paths = procs::find_binaries(args.bin_dir.as_deref(), &[DAEMON, SERVO, LINK], BUILD_HINT)?;
    let stop_signal = rt::install_stop_signals().map_err(|e| fail("signal handlers", e))?;
    let pid = std::process::id();
    let (prefix_a, prefix_b) = (format!("bench_ll_{pid}_a_"), format!("bench_ll_{pid}_b_"));
    let config_file = procs::relaxed_daemon_config(&prefix_a, args.stale_cycles)?;
    let p = |s: &str| s.to_owned();
    let bus = [p("--bus-prefix"), prefix_a.clone()];
    let mut children = procs::Children::new("link-load", &prefix_a);
    let mut daemon_args = bus.to_vec();
    daemon_args.extend([p("--config"), config_file.0.display().to_string()]);
    let mut servo_args = bus.to_vec();
    servo_args.extend([p("--fifo-priority"), p("70"), p("--cpu-affinity"), p("1")]);
    let phases = args.phases as usize;
    out.say(format!(
        "link-load: {DAEMON}, {SERVO} on bus prefix '{prefix_a}' (the robot's host), the remote \
         link on '{prefix_b}'; {phases} phases of {} s, idle / busy alternating; flood: {} \
         PosePath ({PATH_BYTES} B) every {} us on B's {}",
        args.phase_s,
        args.flood_burst,
        args.flood_period_us,
        services::POSE_PATH
    ));
    let result = (|| -> Result<_, BenchError> {
        children.spawn(DAEMON, &paths[0], &daemon_args)?;
        children.spawn(SERVO, &paths[1], &servo_args)?;
        let config = services::bus_config(Some(&prefix_a))?;
        let node = services::node::<Svc>("bench-link-load-probe", &config)?;
        // Up: IK traces arriving.
        let t0 = Instant::now();
        loop {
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
                    break;
                }
            }
            if t0.elapsed() > Duration::from_secs(20) {
                return Err(BenchError(
                    "no IK cycle trace within 20 s of starting the daemon".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let status_sub = services::status(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("status subscriber on A", e))?;
        let daemon_pid = children.pids()[0];
        let shared = Arc::new(Shared {
            phase: AtomicUsize::new(TRANSITION),
            stop: AtomicBool::new(false),
            tracing: AtomicBool::new(false),
        });
        let baseline = {
            let s = shared.clone();
            std::thread::spawn(move || baseline_thread(&s, phases))
        };
        let traces = {
            let (s, prefix) = (shared.clone(), prefix_a.clone());
            std::thread::spawn(move || trace_thread(&prefix, &s))
        };
        let interrupted = || stop_signal.load(Ordering::Relaxed);
        let phase_len = Duration::from_secs_f64(args.phase_s);
        let mut facts: Vec<PhaseFacts> = Vec::new();
        let mut last_status = None;
        let phases_run = (|| -> Result<(), BenchError> {
            // The trace reader subscribed, a first status (10 Hz), and 1 s
            // for the daemon's start-up to settle.
            let t0 = Instant::now();
            while !(shared.tracing.load(Ordering::Relaxed) && last_status.is_some()) {
                newest_status(&status_sub, &mut last_status);
                if traces.is_finished() {
                    return Err(BenchError("the trace reader ended at its start".into()));
                }
                if t0.elapsed() > Duration::from_secs(10) {
                    return Err(BenchError(
                        "no daemon status or no trace reader within 10 s".into(),
                    ));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            std::thread::sleep(Duration::from_secs(1));
            for i in 0..phases {
                if interrupted() {
                    break;
                }
                // One phase's timing: tag it, wait, untag; the daemon's CPU
                // and status counters around it.
                let mut timed = |facts_out: &mut PhaseFacts| -> Result<f64, BenchError> {
                    newest_status(&status_sub, &mut last_status);
                    let (st0, cpu0) = (last_status, links::process_cpu_ns(daemon_pid));
                    shared.phase.store(i, Ordering::Relaxed);
                    let start = Instant::now();
                    let start_ns = rt::monotonic_ns();
                    while start.elapsed() < phase_len && !interrupted() {
                        std::thread::sleep(Duration::from_millis(50));
                    }
                    shared.phase.store(TRANSITION, Ordering::Relaxed);
                    facts_out.window_ns = (start_ns, rt::monotonic_ns());
                    let seconds = start.elapsed().as_secs_f64();
                    // The newest status (10 Hz) is at most 100 ms old.
                    newest_status(&status_sub, &mut last_status);
                    facts_out.seconds = seconds;
                    facts_out.daemon_cpu_fraction =
                        cpu_fraction(cpu0, links::process_cpu_ns(daemon_pid), seconds);
                    facts_out.ik_overruns = status_delta(&st0, &last_status, |s| s.ik_overruns);
                    facts_out.ik_skipped_cycles =
                        status_delta(&st0, &last_status, |s| s.ik_skipped_cycles);
                    facts_out.stale_events = status_delta(&st0, &last_status, |s| s.stale_events);
                    children.check_alive()?;
                    Ok(seconds)
                };
                let mut f = PhaseFacts::default();
                if i % 2 == 0 {
                    timed(&mut f)?;
                } else {
                    let phase = BusyPhase {
                        args,
                        link_bin: &paths[2],
                        prefix_a: &prefix_a,
                        prefix_b: &prefix_b,
                        index: i,
                    };
                    let mut f_inner = PhaseFacts::default();
                    let (_, busy) = phase.run(&out, &mut || timed(&mut f_inner))?;
                    f = f_inner;
                    f.busy = Some(busy);
                }
                out.say(format!(
                    "phase {i} ({}): {:.1} s done",
                    phase_name(i),
                    f.seconds
                ));
                facts.push(f);
            }
            Ok(())
        })();
        shared.stop.store(true, Ordering::Relaxed);
        let base = baseline
            .join()
            .map_err(|_| BenchError("baseline thread panicked".into()))?;
        let stamps = traces
            .join()
            .map_err(|_| BenchError("trace thread panicked".into()))??;
        phases_run?;
        Ok((base, stamps, facts, interrupted()))
    })();
    children.stop();
    drop(config_file);
    procs::remove_bus_files(&[&prefix_a, &prefix_b]);
    let ((base, base_kind, base_rt), stamps, facts, interrupted) = result?;
    report(
        &out,
        args,
        &base,
        &base_kind,
        base_rt,
        &stamps,
        &facts,
        interrupted,
    )
}

/// Merges and prints the figures; the JSON line last.
#[allow(clippy::too_many_arguments)]
fn report(
    out: &Out,
    args: &Args,
    base: &[LatencyRecorder],
    base_kind: &[LatencyRecorder; 2],
    base_rt: bool,
    stamps: &[TraceStamp],
    facts: &[PhaseFacts],
    interrupted: bool,
) -> Result<(), BenchError> {
    let phases = facts.len();
    if phases == 0 {
        return Err(BenchError(
            "interrupted before the first phase ended".into(),
        ));
    }
    let lateness = apprentice_bench::cycle_lateness_ns(stamps, PERIOD_NS);
    let mut ik: Vec<LatencyRecorder> = (0..phases).map(|_| LatencyRecorder::new()).collect();
    let mut ik_kind = [LatencyRecorder::new(), LatencyRecorder::new()];
    let mut gaps = vec![0u64; phases];
    let mut over_1ms = vec![0u64; phases];
    let mut prev: Option<(u64, usize)> = None;
    let phase_of = |stamp: u64| {
        facts
            .iter()
            .position(|f| (f.window_ns.0..f.window_ns.1).contains(&stamp))
            .unwrap_or(TRANSITION)
    };
    for (&l, &(stamp, seq)) in lateness.iter().zip(stamps) {
        let phase = phase_of(stamp);
        if phase < phases {
            ik[phase].record_ns(l);
            ik_kind[phase % 2].record_ns(l);
            over_1ms[phase] += u64::from(l > 1_000_000);
            if let Some((ps, pp)) = prev
                && pp == phase
            {
                gaps[phase] += seq.saturating_sub(ps + 1);
            }
        }
        prev = Some((seq, phase));
    }
    let mut f = Figures::new("link-load");
    f.set("phase_s", args.phase_s);
    f.set("phases", phases as u64);
    f.set("interrupted", interrupted);
    f.set("flood_burst", args.flood_burst);
    f.set("flood_period_us", args.flood_period_us);
    f.set("flood_path_bytes", PATH_BYTES as u64);
    f.set("baseline_fifo", base_rt);
    f.set(
        "topology",
        "robot-role and remote-role apprentice-link on two iceoryx2 bus prefixes of one host; zenoh tcp on 127.0.0.1",
    );
    let mut phase_json = Vec::new();
    let mut total = BusyFacts::default();
    let (mut busy_s, mut robot_total, mut remote_total) =
        (0.0f64, LinkSummary::default(), LinkSummary::default());
    let (mut robot_missing, mut remote_missing) = (false, false);
    for (i, pf) in facts.iter().enumerate() {
        let (s_ik, s_base) = (ik[i].summary(), base[i].summary());
        out.say(format!(
            "{}\n{}",
            s_ik.line(&format!("{i} {}: IK lateness", phase_name(i))),
            s_base.line(&format!("{i} {}: bare sleeper", phase_name(i)))
        ));
        let mut o = Map::new();
        o.insert("name".into(), json!(phase_name(i)));
        o.insert("seconds".into(), json!((pf.seconds * 1e3).round() / 1e3));
        o.insert("ik_lateness".into(), summary_json(&s_ik));
        o.insert("baseline_lateness".into(), summary_json(&s_base));
        o.insert("ik_trace_gaps".into(), json!(gaps[i]));
        o.insert("ik_wakes_over_1ms".into(), json!(over_1ms[i]));
        o.insert("daemon_cpu_fraction".into(), json!(pf.daemon_cpu_fraction));
        o.insert("daemon_ik_overruns".into(), json!(pf.ik_overruns));
        o.insert(
            "daemon_ik_skipped_cycles".into(),
            json!(pf.ik_skipped_cycles),
        );
        o.insert("daemon_stale_events".into(), json!(pf.stale_events));
        if let Some(b) = &pf.busy {
            let s = pf.seconds;
            let in_n = b.in_samples();
            o.insert("flood_sent".into(), json!(b.flood_sent));
            o.insert("flood_send_failed".into(), json!(b.flood_send_failed));
            o.insert(
                "flood_taken_by_remote_link".into(),
                json!(b.remote.map(|r| r.copied_out)),
            );
            o.insert("in_samples".into(), json!(in_n));
            o.insert("in_samples_per_s".into(), json!(in_n.map(|n| n as f64 / s)));
            o.insert(
                "in_mb_per_s".into(),
                json!(in_n.map(|n| n as f64 * PATH_BYTES as f64 / s / 1e6)),
            );
            o.insert(
                "out_samples_per_s".into(),
                json!(b.out_samples() as f64 / s),
            );
            o.insert("out_mb_per_s".into(), json!(b.out_bytes() as f64 / s / 1e6));
            let by: Map<String, Value> = OUT_SERVICES
                .iter()
                .zip(b.out_counts)
                .map(|((name, _), n)| ((*name).to_string(), json!(n)))
                .collect();
            o.insert("out_samples_by_service".into(), Value::Object(by));
            o.insert("link_robot".into(), json!(b.robot.map(|r| r.to_json())));
            o.insert("link_remote".into(), json!(b.remote.map(|r| r.to_json())));
            o.insert(
                "link_robot_cpu_fraction".into(),
                json!(b.robot_cpu_fraction),
            );
            o.insert(
                "link_remote_cpu_fraction".into(),
                json!(b.remote_cpu_fraction),
            );
            o.insert(
                "links_up_s".into(),
                json!((b.link_up_s * 1e3).round() / 1e3),
            );
            out.say(format!(
                "  link: {} paths in ({:.0}/s, {:.1} MB/s) of {} sent ({} taken by the remote \
                 link); out {:.0} samples/s, {:.3} MB/s; links' CPU {:.1} % (robot) + {:.1} % \
                 (remote) of a core",
                in_n.map_or("?".into(), |n| n.to_string()),
                in_n.map_or(f64::NAN, |n| n as f64 / s),
                in_n.map_or(f64::NAN, |n| n as f64 * PATH_BYTES as f64 / s / 1e6),
                b.flood_sent,
                b.remote.map_or("?".into(), |r| r.copied_out.to_string()),
                b.out_samples() as f64 / s,
                b.out_bytes() as f64 / s / 1e6,
                b.robot_cpu_fraction.unwrap_or(f64::NAN) * 100.0,
                b.remote_cpu_fraction.unwrap_or(f64::NAN) * 100.0
            ));
            for (s, name) in [(&b.robot, "  robot link"), (&b.remote, "  remote link")] {
                match s {
                    Some(s) => out.say(s.line(name)),
                    None => out.say(format!("{name}: no exit line in its log")),
                }
            }
            busy_s += s;
            total.flood_sent += b.flood_sent;
            total.flood_send_failed += b.flood_send_failed;
            for (t, n) in total.out_counts.iter_mut().zip(b.out_counts) {
                *t += n;
            }
            match &b.robot {
                Some(r) => robot_total.add(r),
                None => robot_missing = true,
            }
            match &b.remote {
                Some(r) => remote_total.add(r),
                None => remote_missing = true,
            }
        }
        phase_json.push(Value::Object(o));
    }
    f.set("phase_figures", Value::Array(phase_json));
    // The kinds taken together, and their ratios.
    let (idle, busy) = (ik_kind[0].summary(), ik_kind[1].summary());
    let (bidle, bbusy) = (base_kind[0].summary(), base_kind[1].summary());
    f.set("ik_lateness_idle", summary_json(&idle));
    f.set("ik_lateness_busy", summary_json(&busy));
    f.set("baseline_lateness_idle", summary_json(&bidle));
    f.set("baseline_lateness_busy", summary_json(&bbusy));
    out.say(idle.line("all idle: IK lateness"));
    out.say(busy.line("all busy: IK lateness"));
    out.say(bidle.line("all idle: bare sleeper"));
    out.say(bbusy.line("all busy: bare sleeper"));
    type Pick = fn(&Summary) -> u64;
    let picks: [(&str, Pick); 4] = [
        ("p50", |s| s.p50_ns),
        ("p99", |s| s.p99_ns),
        ("p999", |s| s.p999_ns),
        ("max", |s| s.max_ns),
    ];
    let mut said = Vec::new();
    for (key, pick) in picks {
        let r = ratio(pick(&busy), pick(&idle));
        said.push(format!("{key} {r:?}"));
        f.set(&format!("ik_{key}_busy_over_idle"), r);
        f.set(
            &format!("baseline_{key}_busy_over_idle"),
            ratio(pick(&bbusy), pick(&bidle)),
        );
    }
    out.say(format!("IK lateness busy/idle: {}", said.join(", ")));
    // The run's own noise: how far the phases of one kind differ (largest
    // over smallest p99).
    for (kind, name) in [(0usize, "idle"), (1, "busy")] {
        let p99s: Vec<u64> = (kind..phases)
            .step_by(2)
            .map(|i| ik[i].summary().p99_ns)
            .collect();
        let spread = match (p99s.iter().max(), p99s.iter().min()) {
            (Some(&hi), Some(&lo)) if p99s.len() > 1 => ratio(hi, lo),
            _ => None,
        };
        f.set(&format!("ik_p99_{name}_spread"), spread);
    }
    if busy_s > 0.0 {
        let in_n = (!robot_missing).then_some(robot_total.copied_in);
        f.set("busy_s", (busy_s * 1e3).round() / 1e3);
        f.set("flood_sent", total.flood_sent);
        f.set("flood_send_failed", total.flood_send_failed);
        f.set("flood_sent_per_s", total.flood_sent as f64 / busy_s);
        f.set("link_in_samples", in_n);
        f.set("link_in_samples_per_s", in_n.map(|n| n as f64 / busy_s));
        f.set(
            "link_in_mb_per_s",
            in_n.map(|n| n as f64 * PATH_BYTES as f64 / busy_s / 1e6),
        );
        f.set(
            "flood_delivered_fraction",
            in_n.and_then(|n| (total.flood_sent > 0).then(|| n as f64 / total.flood_sent as f64)),
        );
        f.set(
            "link_out_samples_per_s",
            total.out_samples() as f64 / busy_s,
        );
        f.set("link_out_mb_per_s", total.out_bytes() as f64 / busy_s / 1e6);
        f.set(
            "link_robot",
            (!robot_missing).then(|| robot_total.to_json()),
        );
        f.set(
            "link_remote",
            (!remote_missing).then(|| remote_total.to_json()),
        );
        out.say(format!(
            "busy phases: {} paths in, {:.0}/s, {:.1} MB/s ({:.1} % of the {} sent); out {:.0} \
             samples/s, {:.3} MB/s",
            in_n.map_or("?".into(), |n| n.to_string()),
            in_n.map_or(f64::NAN, |n| n as f64 / busy_s),
            in_n.map_or(f64::NAN, |n| n as f64 * PATH_BYTES as f64 / busy_s / 1e6),
            in_n.map_or(f64::NAN, |n| n as f64 / total.flood_sent.max(1) as f64
                * 100.0),
            total.flood_sent,
            total.out_samples() as f64 / busy_s,
            total.out_bytes() as f64 / busy_s / 1e6
        ));
    }
    f.host();
    out.finish(&f);
    Ok(())
}
