//! `bus-rtt --link`: the round trip through two `apprentice-link` tunnels,
//! against plain Zenoh pub-sub and a TCP socket in the same run.
//!
//! Two iceoryx2 bus prefixes on this host stand for two hosts (A and B);
//! everything travels over 127.0.0.1, multicast never:
//!
//! - **link**: the pinger (this process) publishes a 224-byte
//!   [`JointState`] with a `seq` on A's `apprentice/joint_state` (its one
//!   writer: no servo runs). A link on A (a bench configuration: out =
//!   joint_state, in = status; listens on a free loopback port) carries it
//!   to a link on B (out = status, in = joint_state; connects), which
//!   writes it to B's joint_state and notifies its event. The echo process
//!   (the `bus-rtt` binary again, hidden role) sleeps on that event, and
//!   publishes a 648-byte [`DaemonStatus`] with the same `seq` on B's
//!   `apprentice/status`; it crosses back, and the pinger, polling A's
//!   status every `poll_us` (the status has no event), stops the clock.
//!   The links poll their buses every millisecond, so the round trip is
//!   ms-scale: four link-loop waits (out of A, into B, out of B, into A).
//!   A link drops incoming samples until it has a clock estimate of its
//!   peer (a few hundred ms after connecting), so the pinger first pings
//!   every 20 ms until an echo comes back, then warms up.
//! - **zenoh** (baseline): two Zenoh sessions of the workspace's `zenoh`
//!   (peer mode, multicast and gossip scouting off, TCP on loopback, the
//!   pinger listens, the echo connects), 224 bytes on
//!   `bench/link_rtt/ping`, 648 bytes back on `bench/link_rtt/pong`; both
//!   sides block in their subscriber's channel.
//! - **tcp** (baseline): one TCP connection on 127.0.0.1 (TCP_NODELAY),
//!   blocking reads of exactly 224 and 648 bytes.
//!
//! One fresh echo process per mode. Every process runs SCHED_OTHER,
//! unpinned: the links are nice +10 processes of their own, and threads a
//! SCHED_FIFO process starts (Zenoh's runtime) would inherit its policy.
//! A reply that does not come within 1 s is counted lost (the links may
//! drop a sample) and the next `seq` goes out.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use apprentice_daemon::rt::monotonic_ns;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schemas::{DaemonStatus, JointState, services};
use zenoh::Wait;

use crate::links::{self, LINK, LinkSummary};
use crate::procs::{self, Children};
use crate::{BenchError, Figures, LatencyRecorder, Out, fail, ratio};

type Svc = ipc::Service;

/// The hidden flag that starts the echo process in a role.
pub const ECHO_ROLE_FLAG: &str = "--link-echo-role";
/// The hidden flag with the echo's endpoint (Zenoh endpoint or `addr:port`).
pub const ENDPOINT_FLAG: &str = "--link-endpoint";
/// The echo's bus prefix (`bus-rtt`'s hidden `--prefix`).
pub const PREFIX_FLAG: &str = "--prefix";
/// The pinger's pid (`bus-rtt`'s hidden `--parent-pid`).
pub const PARENT_FLAG: &str = "--parent-pid";

/// Bytes of a ping: a joint state.
pub const PING_BYTES: usize = core::mem::size_of::<JointState>();
/// Bytes of a reply: a daemon status.
pub const PONG_BYTES: usize = core::mem::size_of::<DaemonStatus>();
/// Zenoh key of the baseline's pings.
pub const ZENOH_PING_KEY: &str = "bench/link_rtt/ping";
/// Zenoh key of the baseline's replies.
pub const ZENOH_PONG_KEY: &str = "bench/link_rtt/pong";

/// `seq` that tells an echo process to exit.
const QUIT_SEQ: u64 = u64::MAX;
/// A reply later than this is lost.
const REPLY_TIMEOUT: Duration = Duration::from_secs(1);
/// How long the first echo may take (the links' clock estimates).
const FIRST_REPLY_TIMEOUT: Duration = Duration::from_secs(30);
/// Period of the pings before the first echo.
const FIRST_PING_PERIOD: Duration = Duration::from_millis(20);
/// More consecutive lost replies than this: the path is broken.
const MAX_CONSECUTIVE_LOST: u64 = 20;
const BUILD_HINT: &str = "cargo build --release -p apprentice-link -p apprentice-bench";

/// The echo process's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EchoRole {
    /// On bus B: joint state in (its event), status out.
    Link,
    /// A Zenoh session: ping in, pong out.
    Zenoh,
    /// A TCP connection: 224 bytes in, 648 out.
    Tcp,
}

impl EchoRole {
    /// Every mode, in the order of a run.
    const ALL: [EchoRole; 3] = [EchoRole::Link, EchoRole::Zenoh, EchoRole::Tcp];

    fn name(self) -> &'static str {
        match self {
            EchoRole::Link => "link",
            EchoRole::Zenoh => "zenoh",
            EchoRole::Tcp => "tcp",
        }
    }

    fn label(self) -> &'static str {
        match self {
            EchoRole::Link => "two apprentice-link tunnels",
            EchoRole::Zenoh => "zenoh pub-sub (baseline)",
            EchoRole::Tcp => "tcp socket (baseline)",
        }
    }
}

/// What `bus-rtt --link` was asked for.
#[derive(Debug, Clone)]
pub struct Options {
    /// Only the final JSON line.
    pub json: bool,
    /// Measured round trips per mode.
    pub iterations: u64,
    /// Unmeasured round trips per mode after the first echo.
    pub warmup: u64,
    /// The pinger's poll period of A's status in the link mode, us.
    pub poll_us: u64,
    /// Directory of `apprentice-link` (default: this executable's).
    pub bin_dir: Option<PathBuf>,
}

// ---------------------------------------------------------------------------
// The pinger's side of each mode
// ---------------------------------------------------------------------------

/// One mode's transport, seen from the pinger.
trait Pinger {
    /// Sends ping `seq`.
    fn send(&mut self, seq: u64) -> Result<(), BenchError>;
    /// Waits for reply `seq` until `deadline`: `Ok(false)` when it did not
    /// come (older replies are skipped).
    fn wait_reply(&mut self, seq: u64, deadline: Instant) -> Result<bool, BenchError>;
}

struct LinkPinger {
    _node: Node<Svc>,
    state: Publisher<Svc, JointState, ()>,
    status: Subscriber<Svc, DaemonStatus, ()>,
    poll: Duration,
}

impl LinkPinger {
    fn open(prefix: &str, poll: Duration) -> Result<Self, BenchError> {
        let config = services::bus_config(Some(prefix))?;
        let node = services::node::<Svc>("bench-rtt-link-pinger", &config)?;
        let state = services::joint_state(&node)?
            .publisher_builder()
            .create()
            .map_err(|e| fail("joint_state publisher on A", e))?;
        let status = services::status(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| fail("status subscriber on A", e))?;
        Ok(Self {
            _node: node,
            state,
            status,
            poll,
        })
    }
}

impl Pinger for LinkPinger {
    fn send(&mut self, seq: u64) -> Result<(), BenchError> {
        let s = JointState {
            stamp_ns: monotonic_ns(),
            seq,
            joint_count: 7,
            ..JointState::default()
        };
        self.state
            .send_copy(s)
            .map(|_| ())
            .map_err(|e| fail("joint_state send", e))
    }

    fn wait_reply(&mut self, seq: u64, deadline: Instant) -> Result<bool, BenchError> {
        loop {
            while let Some(s) = self
                .status
                .receive()
                .map_err(|e| fail("status receive", e))?
            {
                if s.seq == seq {
                    return Ok(true);
                }
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            std::thread::sleep(self.poll);
        }
    }
}

fn seq_of(bytes: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?))
}

fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, BenchError> {
    let json = |v: &[String]| {
        let quoted: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", quoted.join(","))
    };
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
    ] {
        c.insert_json5(key, &value)
            .map_err(|e| BenchError(format!("zenoh configuration {key} = {value}: {e}")))?;
    }
    Ok(c)
}

struct ZenohPinger {
    publisher: zenoh::pubsub::Publisher<'static>,
    subscriber:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    // Dropped last: the publisher and subscriber belong to it.
    _session: zenoh::Session,
}

impl ZenohPinger {
    fn open(endpoint: &str) -> Result<Self, BenchError> {
        let session = zenoh::open(zenoh_config(&[endpoint.to_string()], &[])?)
            .wait()
            .map_err(|e| fail(&format!("zenoh session listening on {endpoint}"), e))?;
        let publisher = session
            .declare_publisher(ZENOH_PING_KEY)
            .wait()
            .map_err(|e| fail("zenoh ping publisher", e))?;
        let subscriber = session
            .declare_subscriber(ZENOH_PONG_KEY)
            .wait()
            .map_err(|e| fail("zenoh pong subscriber", e))?;
        Ok(Self {
            publisher,
            subscriber,
            _session: session,
        })
    }
}

impl Pinger for ZenohPinger {
    fn send(&mut self, seq: u64) -> Result<(), BenchError> {
        let mut buf = vec![0u8; PING_BYTES];
        buf[..8].copy_from_slice(&seq.to_le_bytes());
        self.publisher
            .put(buf)
            .wait()
            .map_err(|e| fail("zenoh put", e))
    }

    fn wait_reply(&mut self, seq: u64, deadline: Instant) -> Result<bool, BenchError> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self
                .subscriber
                .recv_timeout(left)
                .map_err(|e| fail("zenoh receive", e))?
            {
                Some(sample) => {
                    let bytes = sample.payload().to_bytes();
                    if bytes.len() == PONG_BYTES && seq_of(&bytes) == Some(seq) {
                        return Ok(true);
                    }
                }
                None => return Ok(false),
            }
        }
    }
}

struct TcpPinger {
    stream: TcpStream,
}

impl TcpPinger {
    /// Accepts the echo's connection on `listener`, within 20 s.
    fn accept(listener: &TcpListener, echo: &mut EchoProc) -> Result<Self, BenchError> {
        listener.set_nonblocking(true)?;
        let t0 = Instant::now();
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    echo.check_alive()?;
                    if t0.elapsed() > Duration::from_secs(20) {
                        return Err(BenchError(
                            "tcp: the echo did not connect within 20 s".into(),
                        ));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(e.into()),
            }
        };
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(REPLY_TIMEOUT))?;
        Ok(Self { stream })
    }
}

impl Pinger for TcpPinger {
    fn send(&mut self, seq: u64) -> Result<(), BenchError> {
        let mut buf = [0u8; PING_BYTES];
        buf[..8].copy_from_slice(&seq.to_le_bytes());
        self.stream.write_all(&buf)?;
        Ok(())
    }

    fn wait_reply(&mut self, seq: u64, _deadline: Instant) -> Result<bool, BenchError> {
        // A stream loses nothing: a missing reply is an error, not a loss.
        let mut buf = [0u8; PONG_BYTES];
        self.stream
            .read_exact(&mut buf)
            .map_err(|e| fail("tcp reply", e))?;
        match seq_of(&buf) {
            Some(s) if s == seq => Ok(true),
            other => Err(BenchError(format!(
                "tcp: reply seq {other:?} to ping {seq}"
            ))),
        }
    }
}

// ---------------------------------------------------------------------------
// The echo process
// ---------------------------------------------------------------------------

/// An echo process of one mode; killed and reaped on drop.
struct EchoProc {
    child: Child,
}

impl EchoProc {
    fn spawn(role: EchoRole, prefix: Option<&str>, endpoint: &str) -> Result<Self, BenchError> {
        let exe = std::env::current_exe()?;
        let mut cmd = Command::new(exe);
        cmd.arg(ECHO_ROLE_FLAG)
            .arg(role.name())
            .arg(ENDPOINT_FLAG)
            .arg(endpoint)
            .arg(PARENT_FLAG)
            .arg(std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if let Some(p) = prefix {
            cmd.arg(PREFIX_FLAG).arg(p);
        }
        let child = cmd
            .spawn()
            .map_err(|e| fail(&format!("starting the {} echo", role.name()), e))?;
        let mut me = Self { child };
        let stdout = me
            .child
            .stdout
            .take()
            .ok_or_else(|| BenchError("echo stdout not piped".into()))?;
        // Read the ready line on a thread: an echo that hangs in its set-up
        // must not hang the bench.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let r = BufReader::new(stdout).read_line(&mut line).map(|_| line);
            let _ = tx.send(r);
        });
        match rx.recv_timeout(Duration::from_secs(20)) {
            Ok(Ok(line)) if line.starts_with("ready") => Ok(me),
            Ok(Ok(line)) => Err(BenchError(format!(
                "the {} echo did not start: {line:?}",
                role.name()
            ))),
            Ok(Err(e)) => Err(fail(&format!("reading the {} echo", role.name()), e)),
            Err(_) => {
                let _ = me.child.kill();
                Err(BenchError(format!(
                    "the {} echo was not ready within 20 s",
                    role.name()
                )))
            }
        }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn check_alive(&mut self) -> Result<(), BenchError> {
        match self.child.try_wait() {
            Ok(Some(status)) => Err(BenchError(format!("the echo exited ({status})"))),
            _ => Ok(()),
        }
    }

    /// Waits up to 2 s for a clean exit; drop kills it after.
    fn finish(mut self) {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(2) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for EchoProc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn parent_gone(parent: Option<i32>) -> bool {
    // SAFETY: getppid has no preconditions.
    parent.is_some_and(|p| unsafe { libc::getppid() } != p)
}

fn say_ready() -> Result<(), BenchError> {
    let mut stdout = std::io::stdout();
    writeln!(stdout, "ready")?;
    stdout.flush()?;
    Ok(())
}

/// The echo process of `role` (started by the pinger with the hidden
/// flags above).
pub fn echo_main(
    role: EchoRole,
    prefix: Option<&str>,
    endpoint: Option<&str>,
    parent: Option<i32>,
) -> Result<(), BenchError> {
    // Die with the pinger, whatever happens to it.
    // SAFETY: prctl with constant arguments.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    if parent_gone(parent) {
        return Ok(());
    }
    links::tight_timer_slack();
    let need = |v: Option<&str>, flag: &str| {
        v.map(str::to_owned)
            .ok_or_else(|| BenchError(format!("{ECHO_ROLE_FLAG} {} needs {flag}", role.name())))
    };
    match role {
        EchoRole::Link => echo_link(&need(prefix, PREFIX_FLAG)?, parent),
        EchoRole::Zenoh => echo_zenoh(&need(endpoint, ENDPOINT_FLAG)?, parent),
        EchoRole::Tcp => echo_tcp(&need(endpoint, ENDPOINT_FLAG)?),
    }
}

fn echo_link(prefix: &str, parent: Option<i32>) -> Result<(), BenchError> {
    let config = services::bus_config(Some(prefix))?;
    let node = services::node::<Svc>("bench-rtt-link-echo", &config)?;
    let state = services::joint_state(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| fail("joint_state subscriber on B", e))?;
    let event = services::listener(
        &services::joint_state_event(&node)?,
        services::JOINT_STATE_EVENT,
    )?;
    let status = services::status(&node)?
        .publisher_builder()
        .create()
        .map_err(|e| fail("status publisher on B", e))?;
    say_ready()?;
    loop {
        // B's link notifies the joint state's event after each copy.
        event
            .timed_wait(|_| {}, Duration::from_millis(100))
            .map_err(|e| fail("echo timed_wait", e))?;
        while let Some(s) = state.receive().map_err(|e| fail("echo receive", e))? {
            if s.seq == QUIT_SEQ {
                return Ok(());
            }
            let reply = DaemonStatus {
                stamp_ns: monotonic_ns(),
                seq: s.seq,
                ..DaemonStatus::default()
            };
            status
                .send_copy(reply)
                .map_err(|e| fail("echo status send", e))?;
        }
        if parent_gone(parent) {
            return Ok(());
        }
    }
}

fn echo_zenoh(endpoint: &str, parent: Option<i32>) -> Result<(), BenchError> {
    let session = zenoh::open(zenoh_config(&[], &[endpoint.to_string()])?)
        .wait()
        .map_err(|e| fail(&format!("zenoh session connecting to {endpoint}"), e))?;
    let pings = session
        .declare_subscriber(ZENOH_PING_KEY)
        .wait()
        .map_err(|e| fail("zenoh ping subscriber", e))?;
    let pongs = session
        .declare_publisher(ZENOH_PONG_KEY)
        .wait()
        .map_err(|e| fail("zenoh pong publisher", e))?;
    say_ready()?;
    let mut reply = vec![0u8; PONG_BYTES];
    loop {
        match pings
            .recv_timeout(Duration::from_millis(200))
            .map_err(|e| fail("zenoh receive", e))?
        {
            Some(sample) => {
                let Some(seq) = seq_of(&sample.payload().to_bytes()) else {
                    continue;
                };
                if seq == QUIT_SEQ {
                    return Ok(());
                }
                reply[..8].copy_from_slice(&seq.to_le_bytes());
                pongs
                    .put(reply.clone())
                    .wait()
                    .map_err(|e| fail("zenoh put", e))?;
            }
            None if parent_gone(parent) => return Ok(()),
            None => {}
        }
    }
}

fn echo_tcp(endpoint: &str) -> Result<(), BenchError> {
    let mut stream =
        TcpStream::connect(endpoint).map_err(|e| fail(&format!("connecting to {endpoint}"), e))?;
    stream.set_nodelay(true)?;
    say_ready()?;
    let mut ping = [0u8; PING_BYTES];
    let mut reply = [0u8; PONG_BYTES];
    loop {
        match stream.read_exact(&mut ping) {
            Ok(()) => {}
            // The pinger closed its end: done.
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e.into()),
        }
        reply[..8].copy_from_slice(&ping[..8]);
        stream.write_all(&reply)?;
    }
}

// ---------------------------------------------------------------------------
// The measured loop
// ---------------------------------------------------------------------------

/// One mode's figures.
struct ModeRun {
    role: EchoRole,
    rec: LatencyRecorder,
    /// Measured round trips whose reply did not come within 1 s.
    lost: u64,
    /// From the first ping to the first echo, ms.
    first_reply_ms: f64,
    /// CPU time per measured round trip, ns: the echo, the pinger, and the
    /// `extra` processes together (the links).
    echo_cpu_ns_per_rtt: Option<f64>,
    pinger_cpu_ns_per_rtt: Option<f64>,
    extra_cpu_ns_per_rtt: Option<f64>,
    /// The `extra` processes' CPU time over the measured wall time (the
    /// links poll every millisecond, busy or not), cores.
    extra_cpu_fraction: Option<f64>,
    /// Wall time of the measured round trips, s.
    measured_s: f64,
}

fn cpu_sum(pids: &[u32]) -> Option<u64> {
    pids.iter().map(|&p| links::process_cpu_ns(p)).sum()
}

fn per_rtt(before: Option<u64>, after: Option<u64>, n: u64) -> Option<f64> {
    Some(after?.checked_sub(before?)? as f64 / n.max(1) as f64)
}

/// First echo, warm-up, then the measured round trips.
fn measure(
    o: &Options,
    role: EchoRole,
    pinger: &mut dyn Pinger,
    echo: &mut EchoProc,
    extra: &[u32],
) -> Result<ModeRun, BenchError> {
    let mut seq = 0u64;
    // Until the first echo: a ping every 20 ms (the links drop samples
    // until they have a clock estimate of each other).
    let t0 = Instant::now();
    loop {
        seq += 1;
        pinger.send(seq)?;
        if pinger.wait_reply(seq, Instant::now() + FIRST_PING_PERIOD)? {
            break;
        }
        echo.check_alive()?;
        if t0.elapsed() > FIRST_REPLY_TIMEOUT {
            return Err(BenchError(format!(
                "{}: no echo within {} s of the first ping",
                role.name(),
                FIRST_REPLY_TIMEOUT.as_secs()
            )));
        }
    }
    let first_reply_ms = t0.elapsed().as_secs_f64() * 1e3;
    for _ in 0..o.warmup {
        seq += 1;
        pinger.send(seq)?;
        pinger.wait_reply(seq, Instant::now() + REPLY_TIMEOUT)?;
    }
    let mut rec = LatencyRecorder::new();
    let (mut lost, mut consecutive) = (0u64, 0u64);
    let me = std::process::id();
    let (echo0, me0, extra0) = (
        links::process_cpu_ns(echo.pid()),
        links::process_cpu_ns(me),
        cpu_sum(extra),
    );
    let wall0 = Instant::now();
    for _ in 0..o.iterations {
        seq += 1;
        let start = monotonic_ns();
        pinger.send(seq)?;
        let deadline = Instant::now() + REPLY_TIMEOUT;
        if pinger.wait_reply(seq, deadline)? {
            rec.record_ns(monotonic_ns() - start);
            consecutive = 0;
        } else {
            lost += 1;
            consecutive += 1;
            echo.check_alive()?;
            if consecutive > MAX_CONSECUTIVE_LOST {
                return Err(BenchError(format!(
                    "{}: {consecutive} replies in a row did not come within 1 s",
                    role.name()
                )));
            }
        }
    }
    let measured_s = wall0.elapsed().as_secs_f64();
    let n = o.iterations;
    let extra1 = cpu_sum(extra);
    Ok(ModeRun {
        role,
        rec,
        lost,
        first_reply_ms,
        echo_cpu_ns_per_rtt: per_rtt(echo0, links::process_cpu_ns(echo.pid()), n),
        pinger_cpu_ns_per_rtt: per_rtt(me0, links::process_cpu_ns(me), n),
        extra_cpu_ns_per_rtt: if extra.is_empty() {
            None
        } else {
            per_rtt(extra0, extra1, n)
        },
        extra_cpu_fraction: if extra.is_empty() {
            None
        } else {
            per_rtt(extra0, extra1, 1).map(|ns| ns / 1e9 / measured_s.max(1e-9))
        },
        measured_s,
    })
}

/// The link mode: two links between prefixes A and B, the pinger on A,
/// the echo on B. Returns the run and the links' exit summaries.
fn run_link(
    o: &Options,
    link_bin: &std::path::Path,
    pid: u32,
) -> Result<(ModeRun, Option<LinkSummary>, Option<LinkSummary>), BenchError> {
    let (a, b) = (
        format!("bench_rttl_{pid}_a_"),
        format!("bench_rttl_{pid}_b_"),
    );
    let endpoint = links::loopback_endpoint(links::free_loopback_port()?);
    let tmp = std::env::temp_dir();
    let cfg_a = links::write_config(
        tmp.join(format!("{a}link.toml")),
        &[services::JOINT_STATE],
        &[services::STATUS],
        std::slice::from_ref(&endpoint),
        &[],
    )?;
    let cfg_b = links::write_config(
        tmp.join(format!("{b}link.toml")),
        &[services::STATUS],
        &[services::JOINT_STATE],
        &[],
        std::slice::from_ref(&endpoint),
    )?;
    let (ready_a, ready_b) = (
        procs::RemoveOnDrop(tmp.join(format!("{a}link.ready"))),
        procs::RemoveOnDrop(tmp.join(format!("{b}link.ready"))),
    );
    let mut children = Children::new("bus-rtt", &format!("bench_rttl_{pid}_"));
    let args = |cfg: &procs::RemoveOnDrop, prefix: &str, ready: &procs::RemoveOnDrop| {
        vec![
            "--config".to_string(),
            cfg.0.display().to_string(),
            "--bus-prefix".to_string(),
            prefix.to_string(),
            "--ready-file".to_string(),
            ready.0.display().to_string(),
        ]
    };
    let result = (|| {
        children.spawn("link-a", link_bin, &args(&cfg_a, &a, &ready_a))?;
        children.spawn("link-b", link_bin, &args(&cfg_b, &b, &ready_b))?;
        for (r, what) in [(&ready_a, "A's link"), (&ready_b, "B's link")] {
            links::wait_for_file(&r.0, &mut children, Duration::from_secs(20), what)?;
        }
        let mut pinger = LinkPinger::open(&a, Duration::from_micros(o.poll_us))?;
        let mut echo = EchoProc::spawn(EchoRole::Link, Some(&b), &endpoint)?;
        let run = measure(o, EchoRole::Link, &mut pinger, &mut echo, &children.pids())?;
        let _ = pinger.send(QUIT_SEQ);
        echo.finish();
        drop(pinger);
        Ok(run)
    })();
    let logs = children.stop_with_logs();
    let summary = |name: &str| {
        logs.iter()
            .find(|(n, _, _)| *n == name)
            .and_then(|(_, _, log)| LinkSummary::parse(log))
    };
    let (sa, sb) = (summary("link-a"), summary("link-b"));
    drop((cfg_a, cfg_b, ready_a, ready_b));
    procs::remove_bus_files(&[&a, &b]);
    result.map(|run| (run, sa, sb))
}

fn run_zenoh(o: &Options) -> Result<ModeRun, BenchError> {
    let endpoint = links::loopback_endpoint(links::free_loopback_port()?);
    let mut pinger = ZenohPinger::open(&endpoint)?;
    let mut echo = EchoProc::spawn(EchoRole::Zenoh, None, &endpoint)?;
    let run = measure(o, EchoRole::Zenoh, &mut pinger, &mut echo, &[])?;
    let _ = pinger.send(QUIT_SEQ);
    echo.finish();
    Ok(run)
}

fn run_tcp(o: &Options) -> Result<ModeRun, BenchError> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let endpoint = listener.local_addr()?.to_string();
    let mut echo = EchoProc::spawn(EchoRole::Tcp, None, &endpoint)?;
    let mut pinger = TcpPinger::accept(&listener, &mut echo)?;
    let run = measure(o, EchoRole::Tcp, &mut pinger, &mut echo, &[])?;
    // The echo exits when its read sees our end closed.
    drop(pinger);
    echo.finish();
    Ok(run)
}

/// `bus-rtt --link`: the three modes, their lines and the JSON line.
pub fn run(o: &Options) -> Result<(), BenchError> {
    let out = Out { json_only: o.json };
    if o.iterations == 0 {
        return Err(BenchError("--link-iterations must be at least 1".into()));
    }
    let paths = procs::find_binaries(o.bin_dir.as_deref(), &[LINK], BUILD_HINT)?;
    links::tight_timer_slack();
    let pid = std::process::id();
    out.say(format!(
        "bus-rtt --link: {} round trips per mode after the first echo and {} warm-up; \
         JointState {PING_BYTES} B out, DaemonStatus {PONG_BYTES} B back; \
         two bus prefixes on this host, Zenoh over TCP on 127.0.0.1; pinger polls A's status \
         every {} us",
        o.iterations, o.warmup, o.poll_us
    ));
    let mut runs = Vec::new();
    let mut summaries = (None, None);
    for role in EchoRole::ALL {
        let run = match role {
            EchoRole::Link => {
                let (run, sa, sb) = run_link(o, &paths[0], pid)?;
                summaries = (sa, sb);
                run
            }
            EchoRole::Zenoh => run_zenoh(o)?,
            EchoRole::Tcp => run_tcp(o)?,
        };
        let cpu = run.echo_cpu_ns_per_rtt.map_or_else(String::new, |c| {
            format!("  (echo CPU {:.1} us per round trip)", c / 1e3)
        });
        out.say(format!("{}{cpu}", run.rec.summary().line(role.label())));
        out.say(format!(
            "  first echo after {:.0} ms; {} of {} replies lost (none within 1 s); {:.1} s measured",
            run.first_reply_ms, run.lost, o.iterations, run.measured_s
        ));
        if let Some(f) = run.extra_cpu_fraction {
            out.say(format!(
                "  the two links used {:.1} % of a core ({:.1} us per round trip)",
                f * 100.0,
                run.extra_cpu_ns_per_rtt.unwrap_or(f64::NAN) / 1e3
            ));
        }
        runs.push(run);
    }
    let (sa, sb) = summaries;
    for (s, name) in [(&sa, "A's link (robot side)"), (&sb, "B's link")] {
        match s {
            Some(s) => out.say(s.line(name)),
            None => out.say(format!("{name}: no exit line in its log")),
        }
    }
    let summary = |r: EchoRole| {
        runs.iter()
            .find(|m| m.role == r)
            .map(|m| m.rec.summary())
            .unwrap_or_default()
    };
    let (l, z, t) = (
        summary(EchoRole::Link),
        summary(EchoRole::Zenoh),
        summary(EchoRole::Tcp),
    );
    out.say(format!(
        "ratios: link/zenoh p50 {:?} p99 {:?} p99.9 {:?}; link/tcp p50 {:?} p99 {:?} p99.9 {:?}; \
         zenoh/tcp p50 {:?}",
        ratio(l.p50_ns, z.p50_ns),
        ratio(l.p99_ns, z.p99_ns),
        ratio(l.p999_ns, z.p999_ns),
        ratio(l.p50_ns, t.p50_ns),
        ratio(l.p99_ns, t.p99_ns),
        ratio(l.p999_ns, t.p999_ns),
        ratio(z.p50_ns, t.p50_ns)
    ));
    let mut f = Figures::new("bus-rtt-link");
    f.set("iterations", o.iterations);
    f.set("warmup", o.warmup);
    f.set("poll_us", o.poll_us);
    f.set("ping_bytes", PING_BYTES as u64);
    f.set("pong_bytes", PONG_BYTES as u64);
    f.set(
        "topology",
        "two iceoryx2 bus prefixes on one host; zenoh tcp on 127.0.0.1",
    );
    f.set("fifo", false);
    f.set("pinned", false);
    for r in &runs {
        let name = r.role.name();
        f.latency(name, &r.rec.summary());
        f.set(&format!("{name}_lost"), r.lost);
        f.set(
            &format!("{name}_first_reply_ms"),
            (r.first_reply_ms * 10.0).round() / 10.0,
        );
        f.set(
            &format!("{name}_echo_cpu_us_per_rtt"),
            r.echo_cpu_ns_per_rtt.map(|c| c / 1e3),
        );
        f.set(
            &format!("{name}_pinger_cpu_us_per_rtt"),
            r.pinger_cpu_ns_per_rtt.map(|c| c / 1e3),
        );
    }
    if let Some(link) = runs.iter().find(|r| r.role == EchoRole::Link) {
        f.set(
            "link_links_cpu_us_per_rtt",
            link.extra_cpu_ns_per_rtt.map(|c| c / 1e3),
        );
        f.set("link_links_cpu_fraction", link.extra_cpu_fraction);
    }
    for (key, a, b) in [
        ("link_to_zenoh", l, z),
        ("link_to_tcp", l, t),
        ("zenoh_to_tcp", z, t),
    ] {
        f.set(&format!("ratio_{key}_p50"), ratio(a.p50_ns, b.p50_ns));
        f.set(&format!("ratio_{key}_p99"), ratio(a.p99_ns, b.p99_ns));
        f.set(&format!("ratio_{key}_p999"), ratio(a.p999_ns, b.p999_ns));
    }
    f.set("link_a", sa.map(|s| s.to_json()));
    f.set("link_b", sb.map(|s| s.to_json()));
    f.host();
    out.finish(&f);
    Ok(())
}
