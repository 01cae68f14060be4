//! `bus-rtt`: JointCommand -> JointState round trip between two processes,
//! and what the wake-up costs.
//!
//! The pinger (this process) publishes a [`JointCommand`] on the real
//! `apprentice/joint_command` service; an echo process (this binary again,
//! started with the hidden `--echo-role`) copies its `seq` into a
//! [`JointState`] and publishes it on `apprentice/joint_state`. In the
//! first five modes the samples travel through iceoryx2; they differ in how each side sleeps
//! until the other's sample is there, and how it wakes the other (one fresh
//! echo process each, in this order):
//!
//! 1. `event`: the paired event services (iceoryx2 listener `timed_wait`
//!    after the other side's `notify`), as the daemon and servo do. The
//!    event is iceoryx2's default for `ipc::Service`: a Unix datagram
//!    socket, so a listener has a file descriptor and can sit in a WaitSet;
//! 2. `waitset`: the same listeners, waited on through an iceoryx2 WaitSet
//!    (epoll underneath), as a process with several inputs would;
//! 3. `semaphore`: `ipc::Service` with one concept changed: iceoryx2's
//!    POSIX-semaphore event in shared memory. Its listeners have no file
//!    descriptor, so they cannot sit in a WaitSet, and its `timed_wait`
//!    (iceoryx2-bb-posix 0.10, `AdaptiveWait`) is not a sleep on the
//!    semaphore: 10,000 `sched_yield`s, then 100 us sleeps, then 10 ms
//!    sleeps, polling. Fast while it yields, at the price of the CPU (see
//!    the echo's CPU time); only `blocking_wait`, without a timeout, sleeps;
//! 4. `futex`: no iceoryx2 event: a futex word per direction in a
//!    shared-memory file, FUTEX_WAKE after the send, FUTEX_WAIT on the
//!    value last seen (the kernel compares first, so no wake is lost);
//! 5. `polled`: both sides spin on `receive()` (a core each when each has
//!    its own CPU, else they `sched_yield`): the floor;
//! 6. `uds` (the baseline): the same 168-byte / 224-byte payloads over a
//!    Unix-domain stream socket pair, blocking reads.
//!
//! For each mode the echo's and the pinger's CPU time per round trip come
//! from their process CPU-time clocks (`clock_getcpuclockid`, which counts
//! a running task's time up to the call, unlike `/proc/<pid>/schedstat`):
//! what a wake-up costs in CPU, not only in latency (a spinning echo costs
//! its whole core).
//!
//! The bus prefix (`bench_rtt_<pid>_`, and `bench_rtt_sem_<pid>_` for the
//! semaphore mode's other service type) is private to the run; the echo
//! child dies with the pinger (`PR_SET_PDEATHSIG`) and is always reaped.
//!
//! `--link` runs another figure instead of the six modes: the round trip
//! through two `apprentice-link` tunnels between two bus prefixes, against
//! plain Zenoh pub-sub and a TCP socket (`apprentice_bench::link_rtt`).

use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use apprentice_bench::link_rtt;
use apprentice_bench::{
    BenchError, Figures, LatencyRecorder, Out, fail, goal, nproc, ratio, setup_rt_thread,
};
use apprentice_daemon::rt::monotonic_ns;
use clap::{Parser, ValueEnum};
use core::fmt::Debug;
use core::sync::atomic::{AtomicU32, Ordering};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use shm_schemas::services;
use shm_schemas::{JointCommand, JointState};

type Svc = ipc::Service;

/// `ipc::Service` with its event concept swapped for iceoryx2's POSIX
/// semaphore in shared memory; every other concept is `ipc::Service`'s
/// (iceoryx2 0.10, `service/ipc.rs`).
#[derive(Debug, Clone)]
struct SemIpc;

impl iceoryx2::service::Service for SemIpc {
    type StaticStorage = iceoryx2_cal::static_storage::recommended::Ipc;
    type ConfigSerializer = iceoryx2_cal::serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        iceoryx2_cal::dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = iceoryx2_cal::bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        iceoryx2_cal::dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = iceoryx2_cal::hash::recommended::Recommended;
    type SharedMemory = iceoryx2_cal::shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory =
        iceoryx2_cal::resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = iceoryx2_cal::zero_copy_connection::recommended::Ipc;
    type Event = iceoryx2_cal::event::SemaphoreShmCountingBitSet;
    type Monitoring = iceoryx2_cal::monitoring::recommended::Ipc;
    type Reactor = iceoryx2_cal::reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        iceoryx2_cal::arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        iceoryx2_cal::dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = iceoryx2_cal::shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<SemIpc> for SemIpc {}

/// `seq` of the command that tells the echo process to exit.
const QUIT_SEQ: u64 = u64::MAX;
/// A round trip slower than this means the peer is gone.
const PEER_TIMEOUT_NS: u64 = 5_000_000_000;
const COMMAND_BYTES: usize = core::mem::size_of::<JointCommand>();
const STATE_BYTES: usize = core::mem::size_of::<JointState>();

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    Event,
    Waitset,
    Semaphore,
    Futex,
    Polled,
    Uds,
}

impl Mode {
    /// Every mode, in the order of a run.
    const ALL: [Mode; 6] = [
        Mode::Event,
        Mode::Waitset,
        Mode::Semaphore,
        Mode::Futex,
        Mode::Polled,
        Mode::Uds,
    ];

    fn name(self) -> &'static str {
        match self {
            Mode::Event => "event",
            Mode::Waitset => "waitset",
            Mode::Semaphore => "semaphore",
            Mode::Futex => "futex",
            Mode::Polled => "polled",
            Mode::Uds => "uds",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Mode::Event => "iceoryx2 event (unix datagram socket)",
            Mode::Waitset => "iceoryx2 event through a WaitSet",
            Mode::Semaphore => "iceoryx2 event (shm semaphore)",
            Mode::Futex => "iceoryx2 samples + a shm futex",
            Mode::Polled => "iceoryx2 polled (spinning)",
            Mode::Uds => "unix socket (baseline)",
        }
    }
}

/// JointCommand -> JointState round trip between two processes: iceoryx2
/// with five ways to wake the peer (event, WaitSet, semaphore event, futex,
/// spinning) against a Unix-domain socket baseline.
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
    /// Instead of the six modes: the round trip through two apprentice-link
    /// tunnels (two bus prefixes, Zenoh over TCP on 127.0.0.1), against
    /// plain Zenoh pub-sub and a TCP socket. Every process SCHED_OTHER,
    /// unpinned.
    #[arg(
        long,
        conflicts_with_all = ["iterations", "warmup", "no_fifo", "fifo_priority", "no_pin", "echo_cpu"]
    )]
    link: bool,
    /// With --link: measured round trips per mode.
    #[arg(long, default_value_t = 10_000, requires = "link",
          value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    link_iterations: u64,
    /// With --link: unmeasured round trips per mode after the first echo.
    #[arg(long, default_value_t = 200, requires = "link")]
    link_warmup: u64,
    /// With --link: how often the pinger looks for the reply on A's status
    /// (it has no event), us.
    #[arg(long, default_value_t = 100, requires = "link",
          value_parser = clap::value_parser!(u64).range(1..=10_000))]
    link_poll_us: u64,
    /// With --link: directory of apprentice-link (default: this
    /// executable's).
    #[arg(long, requires = "link")]
    bin_dir: Option<PathBuf>,
    /// Internal: run as the echo process of a --link mode.
    #[arg(long, hide = true, value_enum)]
    link_echo_role: Option<link_rtt::EchoRole>,
    /// Internal: the --link echo's endpoint.
    #[arg(long, hide = true)]
    link_endpoint: Option<String>,
}

fn main() {
    let args = Args::parse();
    let result = match (args.link_echo_role, args.echo_role) {
        (Some(role), _) => link_rtt::echo_main(
            role,
            args.prefix.as_deref(),
            args.link_endpoint.as_deref(),
            args.parent_pid,
        ),
        (None, Some(mode)) => echo_main(&args, mode),
        (None, None) if args.link => link_rtt::run(&link_rtt::Options {
            json: args.json,
            iterations: args.link_iterations,
            warmup: args.link_warmup,
            poll_us: args.link_poll_us,
            bin_dir: args.bin_dir.clone(),
        }),
        (None, None) => pinger_main(&args),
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

fn publish<S: Service, T: Copy + Debug + ZeroCopySend>(
    publisher: &Publisher<S, T, ()>,
    value: &T,
) -> Result<(), BenchError> {
    let sample = publisher.loan_uninit().map_err(|e| fail("loan", e))?;
    sample
        .write_payload(*value)
        .send()
        .map_err(|e| fail("send", e))?;
    Ok(())
}

struct PingerPorts<S: Service> {
    node: Node<S>,
    command: Publisher<S, JointCommand, ()>,
    command_event: Notifier<S>,
    state: Subscriber<S, JointState, ()>,
    state_event: Listener<S>,
}

impl<S: Service> PingerPorts<S> {
    fn open(config: &iceoryx2::config::Config) -> Result<Self, BenchError> {
        let node = services::node::<S>("bench-rtt-pinger", config)?;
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

struct EchoPorts<S: Service> {
    _node: Node<S>,
    command: Subscriber<S, JointCommand, ()>,
    command_event: Listener<S>,
    state: Publisher<S, JointState, ()>,
    state_event: Notifier<S>,
}

impl<S: Service> EchoPorts<S> {
    fn open(config: &iceoryx2::config::Config) -> Result<Self, BenchError> {
        let node = services::node::<S>("bench-rtt-echo", config)?;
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
// The futex notifier
// ---------------------------------------------------------------------------

/// Word of [`FutexPair`] the pinger bumps after each command.
const COMMAND_WORD: usize = 0;
/// Word of [`FutexPair`] the echo process bumps after each state.
const STATE_WORD: usize = 1;

/// Two futex words, one per direction, in a shared-memory file both
/// processes map. The waker bumps its word and calls FUTEX_WAKE; the
/// sleeper calls FUTEX_WAIT with the value it read before it last looked
/// for a sample, so a wake in between is not lost (the kernel compares
/// the word before sleeping).
struct FutexPair {
    words: *mut AtomicU32,
    path: String,
    owner: bool,
}

impl FutexPair {
    fn path_of(prefix: &str) -> String {
        format!("/dev/shm/{prefix}futex")
    }

    /// The pinger's side: creates the file (removed on drop).
    fn create(prefix: &str) -> Result<Self, BenchError> {
        let path = Self::path_of(prefix);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| BenchError(format!("futex file {path}: {e}")))?;
        let mapped = file
            .set_len(4096)
            .map_err(BenchError::from)
            .and_then(|()| Self::map(&file, path.clone(), true));
        if mapped.is_err() {
            let _ = std::fs::remove_file(&path);
        }
        mapped
    }

    /// The echo process's side.
    fn open(prefix: &str) -> Result<Self, BenchError> {
        let path = Self::path_of(prefix);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
            .map_err(|e| BenchError(format!("futex file {path}: {e}")))?;
        Self::map(&file, path, false)
    }

    fn map(file: &std::fs::File, path: String, owner: bool) -> Result<Self, BenchError> {
        use std::os::fd::AsRawFd;
        // SAFETY: a fresh shared mapping of 4096 bytes of a file at least
        // that long; unmapped in Drop.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                4096,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(BenchError(format!(
                "mmap {path}: {}",
                std::io::Error::last_os_error()
            )));
        }
        Ok(Self {
            words: p.cast(),
            path,
            owner,
        })
    }

    fn word(&self, i: usize) -> &AtomicU32 {
        // SAFETY: the mapping is page-aligned and 4096 bytes long, so words
        // 0 and 1 are in bounds and aligned; AtomicU32 has u32's layout.
        unsafe { &*self.words.add(i) }
    }

    fn seen(&self, i: usize) -> u32 {
        self.word(i).load(Ordering::Acquire)
    }

    fn wake(&self, i: usize) {
        let w = self.word(i);
        w.fetch_add(1, Ordering::Release);
        // SAFETY: FUTEX_WAKE on a valid shared word (not PRIVATE: the
        // sleeper is another process).
        unsafe { libc::syscall(libc::SYS_futex, w.as_ptr(), libc::FUTEX_WAKE, 1) };
    }

    /// Sleeps while word `i` still holds `seen`, at most `timeout_ns`.
    /// Returns early on a wake, a changed word or a signal: the caller
    /// looks for its sample either way.
    fn wait(&self, i: usize, seen: u32, timeout_ns: u64) {
        let ts = libc::timespec {
            tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: FUTEX_WAIT on a valid shared word with a relative timeout.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                self.word(i).as_ptr(),
                libc::FUTEX_WAIT,
                seen,
                &ts as *const libc::timespec,
            )
        };
    }
}

impl Drop for FutexPair {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        unsafe { libc::munmap(self.words.cast(), 4096) };
        if self.owner {
            let _ = std::fs::remove_file(&self.path);
        }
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
    if mode == Mode::Uds {
        // The pinger hands us our end of the socket pair as stdin.
        let fd: OwnedFd = std::io::stdin().as_fd().try_clone_to_owned()?;
        let sock = UnixStream::from(fd);
        say_ready(&ready)?;
        return echo_uds(sock);
    }
    let prefix = args
        .prefix
        .as_deref()
        .ok_or_else(|| BenchError("--echo-role needs --prefix".into()))?;
    let config = services::bus_config(Some(prefix))?;
    let parent = args.parent_pid;
    match mode {
        Mode::Semaphore => {
            let ports = EchoPorts::<SemIpc>::open(&config)?;
            say_ready(&ready)?;
            echo_event(&ports, parent)
        }
        Mode::Event => {
            let ports = EchoPorts::<Svc>::open(&config)?;
            say_ready(&ready)?;
            echo_event(&ports, parent)
        }
        Mode::Waitset => {
            let ports = EchoPorts::<Svc>::open(&config)?;
            say_ready(&ready)?;
            echo_waitset(&ports, parent)
        }
        Mode::Futex => {
            let ports = EchoPorts::<Svc>::open(&config)?;
            let futex = FutexPair::open(prefix)?;
            say_ready(&ready)?;
            echo_futex(&ports, &futex, parent)
        }
        Mode::Polled => {
            let ports = EchoPorts::<Svc>::open(&config)?;
            say_ready(&ready)?;
            echo_polled(&ports, parent, rt.pinned && args.cpu != Some(0))
        }
        Mode::Uds => unreachable!("handled above"),
    }
}

fn say_ready(ready: &str) -> Result<(), BenchError> {
    let mut stdout = std::io::stdout();
    writeln!(stdout, "{ready}")?;
    stdout.flush()?;
    Ok(())
}

/// Answers every command that is there; `Ok(true)` on the quit command.
fn echo_pending<S: Service>(
    ports: &EchoPorts<S>,
    futex: Option<&FutexPair>,
) -> Result<bool, BenchError> {
    while let Some(cmd) = ports.command.receive().map_err(|e| fail("receive", e))? {
        if cmd.seq == QUIT_SEQ {
            return Ok(true);
        }
        publish(&ports.state, &echo_state(&cmd))?;
        match futex {
            Some(f) => f.wake(STATE_WORD),
            None => {
                ports
                    .state_event
                    .notify()
                    .map_err(|e| fail("echo notify", e))?;
            }
        }
    }
    Ok(false)
}

fn echo_event<S: Service>(ports: &EchoPorts<S>, parent: Option<i32>) -> Result<(), BenchError> {
    loop {
        ports
            .command_event
            .timed_wait(|_| {}, Duration::from_millis(500))
            .map_err(|e| fail("echo timed_wait", e))?;
        if echo_pending(ports, None)? || parent_gone(parent) {
            return Ok(());
        }
    }
}

fn echo_waitset(ports: &EchoPorts<Svc>, parent: Option<i32>) -> Result<(), BenchError> {
    // Signals stay the process's (as `services::node` keeps them): by
    // default a WaitSet installs iceoryx2's termination handlers.
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| fail("echo waitset", e))?;
    let _guard = waitset
        .attach_notification(&ports.command_event)
        .map_err(|e| fail("echo waitset attach", e))?;
    loop {
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Stop,
                Duration::from_millis(500),
            )
            .map_err(|e| fail("echo waitset wait", e))?;
        // Consume the events, or the socket stays readable.
        ports
            .command_event
            .try_wait(|_| {})
            .map_err(|e| fail("echo try_wait", e))?;
        if echo_pending(ports, None)? || parent_gone(parent) {
            return Ok(());
        }
    }
}

fn echo_futex(
    ports: &EchoPorts<Svc>,
    futex: &FutexPair,
    parent: Option<i32>,
) -> Result<(), BenchError> {
    loop {
        let seen = futex.seen(COMMAND_WORD);
        if echo_pending(ports, Some(futex))? || parent_gone(parent) {
            return Ok(());
        }
        futex.wait(COMMAND_WORD, seen, 500_000_000);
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

fn echo_polled(
    ports: &EchoPorts<Svc>,
    parent: Option<i32>,
    own_cpu: bool,
) -> Result<(), BenchError> {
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

/// Nanoseconds process `pid` has run on a CPU, all its threads, up to
/// now: its process CPU-time clock. (`/proc/<pid>/schedstat` lags a task
/// that spins without syscalls by up to a scheduler tick.) `None` if the
/// clock cannot be read.
fn cpu_time_ns(pid: u32) -> Option<u64> {
    apprentice_bench::links::process_cpu_ns(pid)
}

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

    fn cpu_time_ns(&self) -> Option<u64> {
        cpu_time_ns(self.child.id())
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

/// One mode's figures.
struct ModeRun {
    mode: Mode,
    rec: LatencyRecorder,
    ready: String,
    /// The echo process's CPU time over the measured round trips, per round
    /// trip, ns.
    echo_cpu_ns_per_rtt: Option<f64>,
    /// The same for the pinger process.
    pinger_cpu_ns_per_rtt: Option<f64>,
}

/// CPU time per round trip between two readings.
fn per_rtt(before: Option<u64>, after: Option<u64>, n: u64) -> Option<f64> {
    Some(after?.checked_sub(before?)? as f64 / n.max(1) as f64)
}

/// How the pinger waits for the echo's state; the ports are `S`'s.
enum PingerWait<'w, S: Service> {
    Listener,
    Waitset(&'w WaitSet<S>),
    Futex(&'w FutexPair),
    Spin,
}

fn run_bus<S: Service>(
    args: &Args,
    prefix: &str,
    mode: Mode,
    own_cpu: bool,
) -> Result<ModeRun, BenchError> {
    let config = services::bus_config(Some(prefix))?;
    let ports = PingerPorts::<S>::open(&config)?;
    let futex = match mode {
        Mode::Futex => Some(FutexPair::create(prefix)?),
        _ => None,
    };
    let child = EchoChild::spawn(args, mode, prefix, None)?;
    let wait = match (&futex, mode) {
        (Some(f), _) => PingerWait::Futex(f),
        (None, Mode::Polled) => PingerWait::Spin,
        (None, _) => PingerWait::Listener,
    };
    let run = ping(args, &ports, &child, wait, mode, own_cpu)?;
    finish_bus(&ports, child, futex.as_ref(), run)
}

/// The `waitset` mode: the ipc service's listener in a WaitSet. Only
/// `ipc::Service` can do it: a listener goes into a WaitSet only if its
/// event has a file descriptor (iceoryx2's `SynchronousMultiplexing`),
/// which the semaphore event does not.
fn run_waitset(args: &Args, prefix: &str, own_cpu: bool) -> Result<ModeRun, BenchError> {
    let config = services::bus_config(Some(prefix))?;
    let ports = PingerPorts::<Svc>::open(&config)?;
    let child = EchoChild::spawn(args, Mode::Waitset, prefix, None)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| fail("waitset", e))?;
    let guard = waitset
        .attach_notification(&ports.state_event)
        .map_err(|e| fail("waitset attach", e))?;
    let run = ping(
        args,
        &ports,
        &child,
        PingerWait::Waitset(&waitset),
        Mode::Waitset,
        own_cpu,
    )?;
    drop(guard);
    finish_bus(&ports, child, None, run)
}

/// Tells the echo process to quit, reaps it, and completes `run`.
fn finish_bus<S: Service>(
    ports: &PingerPorts<S>,
    child: EchoChild,
    futex: Option<&FutexPair>,
    run: ModeRun,
) -> Result<ModeRun, BenchError> {
    let mut cmd = sample_command();
    cmd.seq = QUIT_SEQ;
    publish(&ports.command, &cmd)?;
    let _ = ports.command_event.notify();
    if let Some(f) = futex {
        f.wake(COMMAND_WORD);
    }
    let ready = child.ready.clone();
    child.finish();
    // Resources of a killed echo node, if any.
    let _ = ports.node.try_cleanup_dead_nodes();
    Ok(ModeRun { ready, ..run })
}

/// The measured loop of one bus mode: warm-up, then `iterations` round
/// trips, with both processes' CPU time read around the measured ones.
fn ping<S: Service>(
    args: &Args,
    ports: &PingerPorts<S>,
    child: &EchoChild,
    wait: PingerWait<'_, S>,
    mode: Mode,
    own_cpu: bool,
) -> Result<ModeRun, BenchError> {
    let mut rec = LatencyRecorder::new();
    let mut cmd = sample_command();
    let total = args.warmup + args.iterations;
    let (mut echo_cpu0, mut own_cpu0) = (None, None);
    for i in 0..total {
        if i == args.warmup {
            echo_cpu0 = child.cpu_time_ns();
            own_cpu0 = cpu_time_ns(std::process::id());
        }
        let seq = i + 1;
        cmd.seq = seq;
        let t0 = monotonic_ns();
        cmd.stamp_ns = t0;
        publish(&ports.command, &cmd)?;
        match wait {
            PingerWait::Listener | PingerWait::Waitset(_) => {
                ports
                    .command_event
                    .notify()
                    .map_err(|e| fail("notify", e))?;
            }
            PingerWait::Futex(f) => f.wake(COMMAND_WORD),
            PingerWait::Spin => {}
        }
        let mut polls = 0u64;
        loop {
            let seen = match wait {
                PingerWait::Futex(f) => f.seen(STATE_WORD),
                _ => 0,
            };
            match ports.state.receive().map_err(|e| fail("receive", e))? {
                Some(s) if s.seq == seq => break,
                Some(_) => continue,
                None => {}
            }
            match wait {
                PingerWait::Listener => {
                    ports
                        .state_event
                        .timed_wait(|_| {}, Duration::from_millis(500))
                        .map_err(|e| fail("timed_wait", e))?;
                    timed_out(t0, mode.name())?;
                }
                PingerWait::Waitset(ws) => {
                    ws.wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Stop,
                        Duration::from_millis(500),
                    )
                    .map_err(|e| fail("waitset wait", e))?;
                    ports
                        .state_event
                        .try_wait(|_| {})
                        .map_err(|e| fail("try_wait", e))?;
                    timed_out(t0, mode.name())?;
                }
                PingerWait::Futex(f) => {
                    f.wait(STATE_WORD, seen, 500_000_000);
                    timed_out(t0, mode.name())?;
                }
                PingerWait::Spin => {
                    polls += 1;
                    if polls.is_multiple_of(4096) {
                        timed_out(t0, mode.name())?;
                    }
                    poll_pause(own_cpu);
                }
            }
        }
        let t1 = monotonic_ns();
        if i >= args.warmup {
            rec.record_ns(t1 - t0);
        }
    }
    Ok(ModeRun {
        mode,
        rec,
        ready: String::new(),
        echo_cpu_ns_per_rtt: per_rtt(echo_cpu0, child.cpu_time_ns(), args.iterations),
        pinger_cpu_ns_per_rtt: per_rtt(own_cpu0, cpu_time_ns(std::process::id()), args.iterations),
    })
}

fn run_uds(args: &Args, prefix: &str) -> Result<ModeRun, BenchError> {
    let (mut mine, theirs) = UnixStream::pair()?;
    let child = EchoChild::spawn(args, Mode::Uds, prefix, Some(OwnedFd::from(theirs)))?;
    mine.set_read_timeout(Some(Duration::from_nanos(PEER_TIMEOUT_NS)))?;
    let mut rec = LatencyRecorder::new();
    let mut cmd = sample_command();
    let mut reply = [0u8; STATE_BYTES];
    let (mut echo_cpu0, mut own_cpu0) = (None, None);
    for i in 0..args.warmup + args.iterations {
        if i == args.warmup {
            echo_cpu0 = child.cpu_time_ns();
            own_cpu0 = cpu_time_ns(std::process::id());
        }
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
    let echo_cpu_ns_per_rtt = per_rtt(echo_cpu0, child.cpu_time_ns(), args.iterations);
    let pinger_cpu_ns_per_rtt = per_rtt(own_cpu0, cpu_time_ns(std::process::id()), args.iterations);
    drop(mine);
    let ready = child.ready.clone();
    child.finish();
    Ok(ModeRun {
        mode: Mode::Uds,
        rec,
        ready,
        echo_cpu_ns_per_rtt,
        pinger_cpu_ns_per_rtt,
    })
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
    let mut runs = Vec::new();
    for mode in Mode::ALL {
        // The semaphore mode's services are of another service type under
        // the same names: a bus of their own. The other modes take turns
        // on one (fresh ports each, so no history crosses over).
        let p = match mode {
            Mode::Semaphore => format!("bench_rtt_sem_{}_", std::process::id()),
            _ => prefix.clone(),
        };
        let run = match mode {
            Mode::Semaphore => run_bus::<SemIpc>(args, &p, mode, own_cpu)?,
            Mode::Waitset => run_waitset(args, &p, own_cpu)?,
            Mode::Uds => run_uds(args, &p)?,
            _ => run_bus::<Svc>(args, &p, mode, own_cpu)?,
        };
        out.say(format!("echo ({}): {}", mode.name(), run.ready));
        let cpu = run.echo_cpu_ns_per_rtt.map_or_else(String::new, |c| {
            format!("  (echo CPU {:.1} us per round trip)", c / 1e3)
        });
        out.say(format!("{}{cpu}", run.rec.summary().line(mode.label())));
        runs.push(run);
    }
    let summary = |m: Mode| runs.iter().find(|r| r.mode == m).map(|r| r.rec.summary());
    let u = summary(Mode::Uds).ok_or_else(|| BenchError("no uds run".into()))?;
    let e = summary(Mode::Event).ok_or_else(|| BenchError("no event run".into()))?;
    let ratios: Vec<String> = runs
        .iter()
        .filter(|r| r.mode != Mode::Uds)
        .map(|r| {
            let s = r.rec.summary();
            format!(
                "{} p50 {:?} p99 {:?}",
                r.mode.name(),
                ratio(s.p50_ns, u.p50_ns),
                ratio(s.p99_ns, u.p99_ns)
            )
        })
        .collect();
    out.say(format!("ratios vs unix socket: {}", ratios.join("; ")));
    let echo_fifo = runs.iter().all(|r| r.ready.contains("fifo=true"));
    let echo_pinned = runs.iter().all(|r| r.ready.contains("pinned=true"));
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
    for r in &runs {
        let name = r.mode.name();
        let s = r.rec.summary();
        f.latency(name, &s);
        if r.mode != Mode::Uds {
            f.set(
                &format!("ratio_{name}_to_uds_p50"),
                ratio(s.p50_ns, u.p50_ns),
            );
            f.set(
                &format!("ratio_{name}_to_uds_p99"),
                ratio(s.p99_ns, u.p99_ns),
            );
        }
        f.set(
            &format!("{name}_echo_cpu_us_per_rtt"),
            r.echo_cpu_ns_per_rtt.map(|c| c / 1e3),
        );
        f.set(
            &format!("{name}_pinger_cpu_us_per_rtt"),
            r.pinger_cpu_ns_per_rtt.map(|c| c / 1e3),
        );
    }
    // The sleeping mode with the lowest p99. Spinning burns a core (the
    // floor, not a candidate), and the semaphore event's timed wait yields
    // 10,000 times before it sleeps: it polls too.
    let best = runs
        .iter()
        .filter(|r| !matches!(r.mode, Mode::Polled | Mode::Semaphore | Mode::Uds))
        .min_by_key(|r| r.rec.summary().p99_ns)
        .map(|r| r.mode.name());
    f.set("best_sleeping_wake_p99", best);
    // The goals of docs/BENCHMARKS.md (issue 20): the event round trip no
    // slower than the socket's, in the same run.
    f.set("goal_event_rtt_p50_le_uds", goal(e.p50_ns <= u.p50_ns));
    f.set("goal_event_rtt_p99_le_uds", goal(e.p99_ns <= u.p99_ns));
    f.host();
    out.finish(&f);
    Ok(())
}
