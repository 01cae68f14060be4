//! `bus-rtt`: JointCommand -> JointState round trip between two processes.
//!
//! The pinger (this process) publishes a [`JointCommand`] on the real
//! `apprentice/joint_command` service; an echo process (this binary again,
//! started with the hidden `--echo-role`) copies its `seq` into a
//! [`JointState`] and publishes it on `apprentice/joint_state`. Three modes,
//! one fresh echo process each, in this order:
//!
//! 1. `event`: both sides sleep on the paired event services
//!    (`.../event`, iceoryx2 listener `timed_wait`) and are woken by the
//!    other side's `notify` after each sample, as the daemon and servo do;
//! 2. `polled`: both sides spin on `receive()`;
//! 3. `uds` (the baseline): the same 168-byte / 224-byte payloads over a
//!    Unix-domain stream socket pair, blocking reads.
//!
//! The bus prefix (`bench_rtt_<pid>_`) is private to the run; the echo child
//! dies with the pinger (`PR_SET_PDEATHSIG`) and is always reaped.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::os::unix::net::UnixStream;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use apprentice_bench::{
    BenchError, Figures, LatencyRecorder, Out, fail, goal, nproc, ratio, setup_rt_thread,
};
use apprentice_daemon::rt::monotonic_ns;
use clap::{Parser, ValueEnum};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schemas::services;
use shm_schemas::{JointCommand, JointState};

type Svc = ipc::Service;

/// `seq` of the command that tells the echo process to exit.
const QUIT_SEQ: u64 = u64::MAX;
/// A round trip slower than this means the peer is gone.
const PEER_TIMEOUT_NS: u64 = 5_000_000_000;
const COMMAND_BYTES: usize = core::mem::size_of::<JointCommand>();
const STATE_BYTES: usize = core::mem::size_of::<JointState>();

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    Event,
    Polled,
    Uds,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Event => "event",
            Mode::Polled => "polled",
            Mode::Uds => "uds",
        }
    }
}

/// JointCommand -> JointState round trip between two processes: iceoryx2
/// event-driven, iceoryx2 polled, and a Unix-domain socket baseline.
#[derive(Debug, Parser)]
#[command(name = "bus-rtt")]
struct Args {
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
    /// Measured round trips per mode.
    #[arg(long, default_value_t = 20_000)]
    iterations: u64,
    /// Unmeasured round trips per mode before the measured ones.
    #[arg(long, default_value_t = 1_000)]
    warmup: u64,
    /// Do not ask for SCHED_FIFO (by default both processes try it).
    #[arg(long)]
    no_fifo: bool,
    /// SCHED_FIFO priority of both processes.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo_priority: i32,
    /// Do not pin the pinger to CPU 0 and the echo process to `--echo-cpu`.
    #[arg(long)]
    no_pin: bool,
    /// CPU of the echo process (the pinger is on CPU 0; 0 puts both on one
    /// CPU, so every wake-up is a local one).
    #[arg(long, default_value_t = 1)]
    echo_cpu: usize,
    /// Internal: run as the echo process of this mode.
    #[arg(long, hide = true, value_enum)]
    echo_role: Option<Mode>,
    /// Internal: bus prefix of the echo process.
    #[arg(long, hide = true)]
    prefix: Option<String>,
    /// Internal: pid of the pinger (the echo process exits when it is gone).
    #[arg(long, hide = true)]
    parent_pid: Option<i32>,
    /// Internal: CPU of the echo process.
    #[arg(long, hide = true)]
    cpu: Option<usize>,
}

fn main() {
    let args = Args::parse();
    let result = match args.echo_role {
        Some(mode) => echo_main(&args, mode),
        None => pinger_main(&args),
    };
    if let Err(e) = result {
        eprintln!("bus-rtt: {e}");
        std::process::exit(1);
    }
}

// ---------------------------------------------------------------------------
// Payload bytes for the socket baseline
// ---------------------------------------------------------------------------

fn command_to_bytes(c: &JointCommand) -> [u8; COMMAND_BYTES] {
    // SAFETY: JointCommand is repr(C), 168 bytes without padding (asserted in
    // shm_schemas), so every byte is initialised.
    unsafe { core::mem::transmute::<JointCommand, [u8; COMMAND_BYTES]>(*c) }
}

fn command_from_bytes(b: &[u8; COMMAND_BYTES]) -> JointCommand {
    // SAFETY: every field is an integer or f64, for which all bit patterns
    // are valid; sizes match (asserted in shm_schemas).
    unsafe { core::mem::transmute::<[u8; COMMAND_BYTES], JointCommand>(*b) }
}

fn state_to_bytes(s: &JointState) -> [u8; STATE_BYTES] {
    // SAFETY: as for `command_to_bytes`: 224 bytes, no padding.
    unsafe { core::mem::transmute::<JointState, [u8; STATE_BYTES]>(*s) }
}

fn state_from_bytes(b: &[u8; STATE_BYTES]) -> JointState {
    // SAFETY: as for `command_from_bytes`.
    unsafe { core::mem::transmute::<[u8; STATE_BYTES], JointState>(*b) }
}

fn sample_command() -> JointCommand {
    let mut c = JointCommand {
        joint_count: 7,
        mode: 0,
        ..JointCommand::default()
    };
    c.q_rad[..7].copy_from_slice(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]);
    c
}

fn echo_state(cmd: &JointCommand) -> JointState {
    JointState {
        stamp_ns: monotonic_ns(),
        seq: cmd.seq,
        q_rad: cmd.q_rad,
        joint_count: cmd.joint_count,
        last_command_seq: cmd.seq,
        ..JointState::default()
    }
}

// ---------------------------------------------------------------------------
// Ports
// ---------------------------------------------------------------------------

fn publish<T: Copy + core::fmt::Debug + ZeroCopySend>(
    publisher: &Publisher<Svc, T, ()>,
    value: &T,
) -> Result<(), BenchError> {
    let sample = publisher.loan_uninit().map_err(|e| fail("loan", e))?;
    sample
        .write_payload(*value)
        .send()
        .map_err(|e| fail("send", e))?;
    Ok(())
}

struct PingerPorts {
    node: Node<Svc>,
    command: Publisher<Svc, JointCommand, ()>,
    command_event: Notifier<Svc>,
    state: Subscriber<Svc, JointState, ()>,
    state_event: Listener<Svc>,
}

impl PingerPorts {
    fn open(config: &iceoryx2::config::Config) -> Result<Self, BenchError> {
        let node = services::node::<Svc>("bench-rtt-pinger", config)?;
        let command = services::joint_command(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| fail("joint_command publisher", e))?;
        let state = services::joint_state(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("joint_state subscriber", e))?;
        let command_event = services::notifier(
            &services::joint_command_event(&node)?,
            services::JOINT_COMMAND_EVENT,
        )?;
        let state_event = services::listener(
            &services::joint_state_event(&node)?,
            services::JOINT_STATE_EVENT,
        )?;
        Ok(Self {
            node,
            command,
            command_event,
            state,
            state_event,
        })
    }
}

struct EchoPorts {
    _node: Node<Svc>,
    command: Subscriber<Svc, JointCommand, ()>,
    command_event: Listener<Svc>,
    state: Publisher<Svc, JointState, ()>,
    state_event: Notifier<Svc>,
}

impl EchoPorts {
    fn open(config: &iceoryx2::config::Config) -> Result<Self, BenchError> {
        let node = services::node::<Svc>("bench-rtt-echo", config)?;
        let command = services::joint_command(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("joint_command subscriber", e))?;
        let state = services::joint_state(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| fail("joint_state publisher", e))?;
        let command_event = services::listener(
            &services::joint_command_event(&node)?,
            services::JOINT_COMMAND_EVENT,
        )?;
        let state_event = services::notifier(
            &services::joint_state_event(&node)?,
            services::JOINT_STATE_EVENT,
        )?;
        Ok(Self {
            _node: node,
            command,
            command_event,
            state,
            state_event,
        })
    }
}

// ---------------------------------------------------------------------------
// Echo process
// ---------------------------------------------------------------------------

fn parent_gone(parent: Option<i32>) -> bool {
    // SAFETY: getppid has no preconditions.
    parent.is_some_and(|p| unsafe { libc::getppid() } != p)
}

fn echo_main(args: &Args, mode: Mode) -> Result<(), BenchError> {
    // Die with the pinger, whatever happens to it.
    // SAFETY: prctl with constant arguments.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    if parent_gone(args.parent_pid) {
        return Ok(());
    }
    let rt = setup_rt_thread((!args.no_fifo).then_some(args.fifo_priority), args.cpu);
    let mut ready = format!("ready fifo={} pinned={}", rt.fifo, rt.pinned);
    for r in &rt.refused {
        ready.push_str(&format!(" refused: {r};"));
    }
    let mut stdout = std::io::stdout();
    match mode {
        Mode::Event | Mode::Polled => {
            let prefix = args
                .prefix
                .as_deref()
                .ok_or_else(|| BenchError("--echo-role needs --prefix".into()))?;
            let config = services::bus_config(Some(prefix))?;
            let ports = EchoPorts::open(&config)?;
            writeln!(stdout, "{ready}")?;
            stdout.flush()?;
            if mode == Mode::Event {
                echo_event(&ports, args.parent_pid)
            } else {
                echo_polled(&ports, args.parent_pid, rt.pinned && args.cpu != Some(0))
            }
        }
        Mode::Uds => {
            // The pinger hands us our end of the socket pair as stdin.
            let fd: OwnedFd = std::io::stdin().as_fd().try_clone_to_owned()?;
            let sock = UnixStream::from(fd);
            writeln!(stdout, "{ready}")?;
            stdout.flush()?;
            echo_uds(sock)
        }
    }
}

fn echo_event(ports: &EchoPorts, parent: Option<i32>) -> Result<(), BenchError> {
    loop {
        ports
            .command_event
            .timed_wait(|_| {}, Duration::from_millis(500))
            .map_err(|e| fail("echo timed_wait", e))?;
        while let Some(cmd) = ports.command.receive().map_err(|e| fail("receive", e))? {
            if cmd.seq == QUIT_SEQ {
                return Ok(());
            }
            publish(&ports.state, &echo_state(&cmd))?;
            ports
                .state_event
                .notify()
                .map_err(|e| fail("echo notify", e))?;
        }
        if parent_gone(parent) {
            return Ok(());
        }
    }
}

/// Waits a little between two polls: a pause instruction when this process
/// has a CPU of its own, else `sched_yield` (two SCHED_FIFO spinners sharing
/// a CPU would starve each other).
fn poll_pause(own_cpu: bool) {
    if own_cpu {
        std::hint::spin_loop();
    } else {
        std::thread::yield_now();
    }
}

fn echo_polled(ports: &EchoPorts, parent: Option<i32>, own_cpu: bool) -> Result<(), BenchError> {
    let mut idle = 0u64;
    loop {
        match ports.command.receive().map_err(|e| fail("receive", e))? {
            Some(cmd) => {
                if cmd.seq == QUIT_SEQ {
                    return Ok(());
                }
                publish(&ports.state, &echo_state(&cmd))?;
                idle = 0;
            }
            None => {
                idle += 1;
                if idle.is_multiple_of(1 << 16) && parent_gone(parent) {
                    return Ok(());
                }
                poll_pause(own_cpu);
            }
        }
    }
}

fn echo_uds(mut sock: UnixStream) -> Result<(), BenchError> {
    let mut buf = [0u8; COMMAND_BYTES];
    loop {
        match sock.read_exact(&mut buf) {
            Ok(()) => {}
            // The pinger closed its end: done.
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e.into()),
        }
        let cmd = command_from_bytes(&buf);
        sock.write_all(&state_to_bytes(&echo_state(&cmd)))?;
    }
}

// ---------------------------------------------------------------------------
// Pinger
// ---------------------------------------------------------------------------

/// The echo process; killed and reaped on drop, whatever happened.
struct EchoChild {
    child: Child,
    ready: String,
}

impl EchoChild {
    fn spawn(
        args: &Args,
        mode: Mode,
        prefix: &str,
        stdin: Option<OwnedFd>,
    ) -> Result<Self, BenchError> {
        let exe = std::env::current_exe()?;
        let mut cmd = Command::new(exe);
        cmd.arg("--echo-role")
            .arg(mode.name())
            .arg("--prefix")
            .arg(prefix)
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .arg("--fifo-priority")
            .arg(args.fifo_priority.to_string())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if args.no_fifo {
            cmd.arg("--no-fifo");
        }
        if !args.no_pin && args.echo_cpu < nproc() {
            cmd.arg("--cpu").arg(args.echo_cpu.to_string());
        }
        cmd.stdin(stdin.map_or_else(Stdio::null, Stdio::from));
        let child = cmd.spawn()?;
        let mut me = Self {
            child,
            ready: String::new(),
        };
        let stdout = me
            .child
            .stdout
            .take()
            .ok_or_else(|| BenchError("echo stdout not piped".into()))?;
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line)?;
        if !line.starts_with("ready") {
            return Err(BenchError(format!(
                "echo process ({}) did not start: {:?}",
                mode.name(),
                line
            )));
        }
        me.ready = line.trim().to_owned();
        Ok(me)
    }

    /// Waits up to 2 s for a clean exit, then kills.
    fn finish(mut self) {
        let deadline = monotonic_ns() + 2_000_000_000;
        while monotonic_ns() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // Drop kills.
    }
}

impl Drop for EchoChild {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn timed_out(t0: u64, what: &str) -> Result<(), BenchError> {
    if monotonic_ns() - t0 > PEER_TIMEOUT_NS {
        Err(BenchError(format!(
            "{what}: no reply within 5 s (echo process gone?)"
        )))
    } else {
        Ok(())
    }
}

fn run_bus(
    args: &Args,
    prefix: &str,
    mode: Mode,
    own_cpu: bool,
) -> Result<(LatencyRecorder, String), BenchError> {
    let config = services::bus_config(Some(prefix))?;
    // Fresh ports per mode: a new publisher has no history, so the new echo
    // process never sees the previous one's quit sample.
    let ports = PingerPorts::open(&config)?;
    let child = EchoChild::spawn(args, mode, prefix, None)?;
    let mut rec = LatencyRecorder::new();
    let mut cmd = sample_command();
    let total = args.warmup + args.iterations;
    for i in 0..total {
        let seq = i + 1;
        cmd.seq = seq;
        let t0 = monotonic_ns();
        cmd.stamp_ns = t0;
        publish(&ports.command, &cmd)?;
        if mode == Mode::Event {
            ports
                .command_event
                .notify()
                .map_err(|e| fail("notify", e))?;
        }
        let mut polls = 0u64;
        loop {
            match ports.state.receive().map_err(|e| fail("receive", e))? {
                Some(s) if s.seq == seq => break,
                Some(_) => continue,
                None => {}
            }
            if mode == Mode::Event {
                ports
                    .state_event
                    .timed_wait(|_| {}, Duration::from_millis(500))
                    .map_err(|e| fail("timed_wait", e))?;
                timed_out(t0, mode.name())?;
            } else {
                polls += 1;
                if polls.is_multiple_of(4096) {
                    timed_out(t0, mode.name())?;
                }
                poll_pause(own_cpu);
            }
        }
        let t1 = monotonic_ns();
        if i >= args.warmup {
            rec.record_ns(t1 - t0);
        }
    }
    cmd.seq = QUIT_SEQ;
    publish(&ports.command, &cmd)?;
    let _ = ports.command_event.notify();
    let ready = child.ready.clone();
    child.finish();
    // Resources of a killed echo node, if any.
    let _ = ports.node.try_cleanup_dead_nodes();
    Ok((rec, ready))
}

fn run_uds(args: &Args, prefix: &str) -> Result<(LatencyRecorder, String), BenchError> {
    let (mut mine, theirs) = UnixStream::pair()?;
    let child = EchoChild::spawn(args, Mode::Uds, prefix, Some(OwnedFd::from(theirs)))?;
    mine.set_read_timeout(Some(Duration::from_nanos(PEER_TIMEOUT_NS)))?;
    let mut rec = LatencyRecorder::new();
    let mut cmd = sample_command();
    let mut reply = [0u8; STATE_BYTES];
    for i in 0..args.warmup + args.iterations {
        let seq = i + 1;
        cmd.seq = seq;
        let t0 = monotonic_ns();
        cmd.stamp_ns = t0;
        mine.write_all(&command_to_bytes(&cmd))?;
        mine.read_exact(&mut reply)?;
        let t1 = monotonic_ns();
        let s = state_from_bytes(&reply);
        if s.seq != seq {
            return Err(BenchError(format!(
                "uds: reply seq {} for request {seq}",
                s.seq
            )));
        }
        if i >= args.warmup {
            rec.record_ns(t1 - t0);
        }
    }
    drop(mine);
    let ready = child.ready.clone();
    child.finish();
    Ok((rec, ready))
}

fn pinger_main(args: &Args) -> Result<(), BenchError> {
    let out = Out {
        json_only: args.json,
    };
    let pin = !args.no_pin;
    let rt = setup_rt_thread(
        (!args.no_fifo).then_some(args.fifo_priority),
        pin.then_some(0),
    );
    for r in &rt.refused {
        eprintln!("bus-rtt: WARNING: {r}; figures are without it");
    }
    let echo_pinned_apart = pin && args.echo_cpu != 0 && args.echo_cpu < nproc();
    // Both processes spin without yielding only when each has its own CPU.
    let own_cpu = rt.pinned && echo_pinned_apart;
    let prefix = format!("bench_rtt_{}_", std::process::id());
    out.say(format!(
        "bus-rtt: {} round trips per mode after {} warm-up, JointCommand {COMMAND_BYTES} B -> JointState {STATE_BYTES} B",
        args.iterations, args.warmup
    ));
    out.say(format!(
        "pinger: SCHED_FIFO {} ({}), pinned to CPU 0: {}; echo on CPU {}; bus prefix {prefix}",
        if rt.fifo { "on" } else { "off" },
        args.fifo_priority,
        rt.pinned,
        args.echo_cpu
    ));
    let (event, event_ready) = run_bus(args, &prefix, Mode::Event, own_cpu)?;
    out.say(format!("echo (event):  {event_ready}"));
    out.say(event.summary().line("iceoryx2 event-driven"));
    let (polled, polled_ready) = run_bus(args, &prefix, Mode::Polled, own_cpu)?;
    out.say(format!("echo (polled): {polled_ready}"));
    out.say(polled.summary().line("iceoryx2 polled"));
    let (uds, uds_ready) = run_uds(args, &prefix)?;
    out.say(format!("echo (uds):    {uds_ready}"));
    out.say(uds.summary().line("unix socket (baseline)"));

    let (e, p, u) = (event.summary(), polled.summary(), uds.summary());
    let echo_fifo = [&event_ready, &polled_ready, &uds_ready]
        .iter()
        .all(|r| r.contains("fifo=true"));
    let echo_pinned = [&event_ready, &polled_ready, &uds_ready]
        .iter()
        .all(|r| r.contains("pinned=true"));
    out.say(format!(
        "ratios vs unix socket: event p50 {:?} p99 {:?}; polled p50 {:?} p99 {:?}",
        ratio(e.p50_ns, u.p50_ns),
        ratio(e.p99_ns, u.p99_ns),
        ratio(p.p50_ns, u.p50_ns),
        ratio(p.p99_ns, u.p99_ns)
    ));
    let mut f = Figures::new("bus-rtt");
    f.set("iterations", args.iterations);
    f.set("warmup", args.warmup);
    f.set("command_bytes", COMMAND_BYTES as u64);
    f.set("state_bytes", STATE_BYTES as u64);
    f.set("fifo", rt.fifo && echo_fifo);
    f.set("fifo_priority", args.fifo_priority);
    f.set("pinned", rt.pinned && echo_pinned);
    f.set("pinger_cpu", 0);
    f.set("echo_cpu", args.echo_cpu as u64);
    f.latency("event", &e);
    f.latency("polled", &p);
    f.latency("uds", &u);
    f.set("ratio_event_to_uds_p50", ratio(e.p50_ns, u.p50_ns));
    f.set("ratio_event_to_uds_p99", ratio(e.p99_ns, u.p99_ns));
    f.set("ratio_polled_to_uds_p50", ratio(p.p50_ns, u.p50_ns));
    f.set("ratio_polled_to_uds_p99", ratio(p.p99_ns, u.p99_ns));
    // The goals of docs/BENCHMARKS.md (issue 20): the event round trip no
    // slower than the socket's, in the same run.
    f.set("goal_event_rtt_p50_le_uds", goal(e.p50_ns <= u.p50_ns));
    f.set("goal_event_rtt_p99_le_uds", goal(e.p99_ns <= u.p99_ns));
    f.host();
    out.finish(&f);
    Ok(())
}
