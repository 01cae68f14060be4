//! Harness for the end-to-end tests: start the real processes, each test on
//! its own iceoryx2 bus prefix so tests run in parallel, and watch the bus.
//!
//! The binaries come from the same `target/<profile>/` directory as the test
//! executable: build the workspace first (`cargo build --workspace`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, Once};
use std::time::{Duration, Instant};

use apprentice_daemon::rt::monotonic_ns;
use iceoryx2::port::client::Client;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schemas::services;
use shm_schemas::{
    CommandRequest, CommandResponse, DaemonMode, DaemonStatus, JointCommand, JointState,
};

/// The Panda home configuration the sim-servo starts in, rad.
pub use apprentice_daemon::robot::PANDA_READY_RAD as PANDA_HOME_RAD;

pub mod fuzz;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// The prefixes this test process handed out: their iceoryx2 files go when
/// it exits. A peer a test kills (SIGKILL, a frozen process) leaves its
/// shared memory and node files behind, and nothing else ever opens a
/// test's prefix again to clean them up: about 40 files a test, 13,000 in
/// /dev/shm on a development host after a day of CI runs.
static PREFIXES: Mutex<Vec<String>> = Mutex::new(Vec::new());
static CLEAN_AT_EXIT: Once = Once::new();

extern "C" fn remove_bus_files_at_exit() {
    // The tests have ended and their `Proc`s are reaped. try_lock: a
    // thread that still held the lock at exit must not hang the exit.
    if let Ok(prefixes) = PREFIXES.try_lock() {
        remove_bus_files(&prefixes);
    }
}

/// A bus prefix no other test or process uses (its files are removed when
/// the test process exits, see [`remove_bus_files`]).
pub fn unique_prefix(test: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let short: String = test
        .chars()
        .filter(char::is_ascii_alphanumeric)
        .take(12)
        .collect();
    let prefix = format!("rt_{short}_{}_{n}_", std::process::id());
    if let Ok(mut all) = PREFIXES.lock() {
        all.push(prefix.clone());
    }
    CLEAN_AT_EXIT.call_once(|| {
        // SAFETY: registers a plain function without captures.
        unsafe { libc::atexit(remove_bus_files_at_exit) };
    });
    prefix
}

/// iceoryx2's files (its default configuration, which every process here
/// uses): shared memory in /dev/shm, services and per-node directories
/// under /tmp/iceoryx2; each name starts with the bus prefix.
pub const SHM_DIR: &str = "/dev/shm";
pub const ICEORYX2_SERVICES_DIR: &str = "/tmp/iceoryx2/services";
pub const ICEORYX2_NODES_DIR: &str = "/tmp/iceoryx2/nodes";

/// Removes every iceoryx2 file of the bus prefixes `prefixes` (shared
/// memory, service files, node files, and node directories left empty);
/// returns how many files went. For prefixes no live process uses.
pub fn remove_bus_files(prefixes: &[String]) -> usize {
    let ours = |name: &str| prefixes.iter().any(|p| name.starts_with(p.as_str()));
    let mut removed = remove_files_in(Path::new(SHM_DIR), &ours)
        + remove_files_in(Path::new(ICEORYX2_SERVICES_DIR), &ours);
    if let Ok(nodes) = std::fs::read_dir(ICEORYX2_NODES_DIR) {
        for node in nodes.flatten() {
            let dir = node.path();
            let n = remove_files_in(&dir, &ours);
            if n > 0 {
                // Only succeeds when empty: another prefix's node stays.
                let _ = std::fs::remove_dir(&dir);
            }
            removed += n;
        }
    }
    removed
}

/// Names of the files in `dir` that `ours` accepts (none when `dir` is not
/// readable).
pub fn files_in(dir: &Path, ours: &dyn Fn(&str) -> bool) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_name().to_str().is_some_and(ours))
        .map(|e| e.path())
        .collect()
}

fn remove_files_in(dir: &Path, ours: &dyn Fn(&str) -> bool) -> usize {
    files_in(dir, ours)
        .into_iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// Path of a workspace binary next to the test executable.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile> directory");
    let p = dir.join(name);
    assert!(
        p.is_file(),
        "{} is missing: build the workspace first (cargo build --workspace)",
        p.display()
    );
    p
}

/// A child process that is killed and reaped when dropped.
pub struct Proc {
    /// Binary name, for messages.
    pub name: &'static str,
    child: Option<Child>,
}

impl Proc {
    /// Starts `name` with `args`; stderr is kept in the test's output.
    pub fn start(name: &'static str, args: &[String]) -> Self {
        let mut command = Command::new(binary(name));
        command.args(args);
        Self::spawn(name, command)
    }

    /// Starts `command` (a binary run through a wrapper, e.g. `nsenter`);
    /// `name` is for messages.
    pub fn spawn(name: &'static str, mut command: Command) -> Self {
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self {
            name,
            child: Some(child),
        }
    }

    /// The process id.
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// Sends a signal.
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.pid(), sig) };
    }

    /// SIGKILL and reap: a crash.
    pub fn kill9(mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// SIGTERM and wait for the exit status.
    pub fn terminate(mut self, timeout: Duration) -> Option<ExitStatus> {
        let mut c = self.child.take()?;
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        let start = Instant::now();
        loop {
            if let Ok(Some(s)) = c.try_wait() {
                return Some(s);
            }
            if start.elapsed() > timeout {
                let _ = c.kill();
                let _ = c.wait();
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits up to `timeout` for it to exit by itself (reaps it); `None`
    /// if it is still running.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.exited() {
                return Some(s);
            }
            if start.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Whether it has exited (reaps it).
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A daemon config file with `stale_cycles` replaced (other values
/// default); beyond the 20 ms a watched drive allows, with the explicit
/// `[simulation] relaxed = true` opt-in.
pub fn config_file(prefix: &str, stale_cycles: u32) -> PathBuf {
    let mut text = apprentice_daemon::config::DEFAULT_TOML.replace(
        "stale_cycles = 3",
        &format!("stale_cycles = {stale_cycles}"),
    );
    if f64::from(stale_cycles) / 250.0 > apprentice_daemon::config::SAFE_STALE_S {
        text = text.replace("relaxed = false", "relaxed = true");
    }
    let path = std::env::temp_dir().join(format!("{prefix}daemon.toml"));
    std::fs::write(&path, text).expect("write temp config");
    path
}

/// Starts the daemon on `prefix` with extra arguments.
pub fn start_daemon(prefix: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["--bus-prefix".to_string(), prefix.to_string()];
    args.extend(extra.iter().map(|s| s.to_string()));
    Proc::start("apprentice-daemon", &args)
}

/// Starts the sim-servo on `prefix` (SCHED_FIFO 70 on CPU 1, like `apprentice up`).
pub fn start_servo(prefix: &str, extra: &[&str]) -> Proc {
    let mut args: Vec<String> = [
        "--bus-prefix",
        prefix,
        "--fifo-priority",
        "70",
        "--cpu-affinity",
        "1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    Proc::start("apprentice-sim-servo", &args)
}

/// Starts the sim-world on `prefix` with extra arguments.
pub fn start_world(prefix: &str, extra: &[&str]) -> Proc {
    let mut args = vec!["--bus-prefix".to_string(), prefix.to_string()];
    args.extend(extra.iter().map(|s| s.to_string()));
    Proc::start("apprentice-sim-world", &args)
}

/// The sim-world with one static obstacle out of the task's way, as
/// `apprentice run` starts it, once it runs: a task plans only on fresh
/// camera frames (docs/SAFETY.md), so every test that runs one needs a
/// camera.
pub fn start_quiet_world(prefix: &str) -> Proc {
    let world = start_world(
        prefix,
        &[
            "--obstacle",
            "static",
            "--obstacle-at",
            "0.65,0.25",
            "--single-obstacle",
        ],
    );
    wait_world_running(prefix);
    world
}

/// Waits until the sim-world on `prefix` publishes (its truth, at 200 Hz)
/// and a few camera periods more, so its frames reach the daemon; panics
/// after 20 s (a hang guard).
pub fn wait_world_running(prefix: &str) {
    let config = services::bus_config(Some(prefix)).expect("bus config");
    let node = services::node::<Svc>(&format!("rt-world-wait-{}", std::process::id()), &config)
        .expect("node");
    let truth = services::world_truth(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let start = Instant::now();
    let mut seen = 0;
    // A tenth of a second of truth samples (and so of camera frames).
    while seen < 20 {
        if let Ok(Some(_)) = truth.receive() {
            seen += 1;
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the sim-world on {prefix} does not publish"
        );
    }
}

/// Runs the `apprentice` CLI to completion.
pub fn cli(prefix: &str, args: &[&str]) -> Output {
    Command::new(binary("apprentice"))
        .arg("--bus-prefix")
        .arg(prefix)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run apprentice")
}

/// Runs the CLI with `--json` and parses its single stdout object.
pub fn cli_json(prefix: &str, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let mut a: Vec<&str> = args.to_vec();
    a.push("--json");
    let out = cli(prefix, &a);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "apprentice {args:?} did not print one JSON object ({e}): stdout {stdout:?}, stderr {:?}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.code(), v)
}

type Svc = ipc::Service;

/// The test's own view of the bus.
pub struct Probe {
    _node: Node<Svc>,
    status: Subscriber<Svc, DaemonStatus, ()>,
    joint_state: Subscriber<Svc, JointState, ()>,
    joint_command: Subscriber<Svc, JointCommand, ()>,
    client: Client<Svc, CommandRequest, (), CommandResponse, ()>,
    /// Every joint command seen so far, in order.
    pub commands: Vec<JointCommand>,
    /// The newest joint state seen.
    pub last_state: Option<JointState>,
    /// The newest status seen.
    pub last_status: Option<DaemonStatus>,
    seq: u64,
}

impl Probe {
    /// Attaches to the bus of `prefix`.
    pub fn new(prefix: &str) -> Self {
        let config = services::bus_config(Some(prefix)).expect("bus config");
        let node = services::node::<Svc>(&format!("rt-probe-{}", std::process::id()), &config)
            .expect("probe node");
        let status = services::status(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let joint_state = services::joint_state(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let joint_command = services::joint_command(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let client = services::command(&node)
            .unwrap()
            .client_builder()
            .create()
            .unwrap();
        Self {
            _node: node,
            status,
            joint_state,
            joint_command,
            client,
            commands: Vec::new(),
            last_state: None,
            last_status: None,
            seq: 0,
        }
    }

    /// Drains every subscriber once.
    pub fn poll(&mut self) {
        while let Ok(Some(s)) = self.status.receive() {
            self.last_status = Some(*s);
        }
        while let Ok(Some(s)) = self.joint_state.receive() {
            self.last_state = Some(*s);
        }
        while let Ok(Some(c)) = self.joint_command.receive() {
            self.commands.push(*c);
        }
    }

    /// Polls every 2 ms until `pred` holds on the newest status; panics with
    /// `what` after `timeout` (a hang guard, not a latency bound).
    pub fn wait_status(
        &mut self,
        what: &str,
        timeout: Duration,
        mut pred: impl FnMut(&DaemonStatus) -> bool,
    ) -> DaemonStatus {
        let start = Instant::now();
        loop {
            self.poll();
            if let Some(s) = self.last_status
                && pred(&s)
            {
                return s;
            }
            assert!(
                start.elapsed() < timeout,
                "timed out waiting for {what}; last status: {:?}",
                self.last_status
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits until the daemon has joint state (mode past Starting).
    pub fn wait_ready(&mut self) -> DaemonStatus {
        self.wait_status("daemon ready", Duration::from_secs(20), |s| {
            s.mode != DaemonMode::Starting as u32 && s.stamp_ns + 500_000_000 > monotonic_ns()
        })
    }

    /// Collects joint commands for `d`.
    pub fn watch(&mut self, d: Duration) {
        let start = Instant::now();
        while start.elapsed() < d {
            self.poll();
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Sends a raw request (bypassing the CLI's own checks), with the
    /// probe's next `seq` and the current stamp, and waits for the answer.
    pub fn request(&mut self, mut req: CommandRequest) -> CommandResponse {
        self.seq += 1;
        req.seq = self.seq;
        req.stamp_ns = monotonic_ns();
        self.request_as_is(req)
    }

    /// Sends `req` with its own `seq` and `stamp_ns` and waits for the answer.
    pub fn request_as_is(&mut self, req: CommandRequest) -> CommandResponse {
        self.seq = self.seq.max(req.seq);
        let pending = self.client.send_copy(req).expect("send request");
        let start = Instant::now();
        loop {
            if let Ok(Some(r)) = pending.receive() {
                return *r;
            }
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "no answer to {req:?}"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// A slow Cartesian move to `xyz` (0.08 m/s: several seconds, so a fault
/// lands mid-motion).
pub fn slow_move_request(xyz: [f64; 3]) -> CommandRequest {
    CommandRequest {
        kind: shm_schemas::CommandKind::MoveCartesian as u32,
        target: shm_schemas::CartesianTarget {
            base_p_target_m: xyz,
            max_speed_m_s: 0.08,
            ..shm_schemas::CartesianTarget::default()
        },
        ..CommandRequest::default()
    }
}

/// Checks a stream of joint commands against the limits every command must
/// keep, over each run of consecutive `seq` (a probe may drop samples under
/// load): no step faster than a joint's velocity limit, and no change of
/// step (velocity) faster than `accel_rad_s2` allows. `period_s` is the IK
/// period. Returns the first violation, naming the command and joint.
///
/// The one designed step is an adoption: a servo back after a gap in its
/// joint state gets its own measurement as the command. Leave that command
/// out of the slice.
pub fn check_command_steps(
    commands: &[JointCommand],
    velocity_rad_s: &[f64],
    accel_rad_s2: f64,
    period_s: f64,
) -> Result<(), String> {
    let dv_max = accel_rad_s2 * period_s * period_s;
    for (k, w) in commands.windows(3).enumerate() {
        let consecutive = w[1].seq == w[0].seq + 1 && w[2].seq == w[1].seq + 1;
        for (i, &vmax) in velocity_rad_s.iter().enumerate() {
            let (a, b, c) = (w[0].q_rad[i], w[1].q_rad[i], w[2].q_rad[i]);
            if w[1].seq == w[0].seq + 1 && (b - a).abs() > vmax * period_s * 1.01 + 1e-12 {
                return Err(format!(
                    "command seq {} steps joint {i} by {} rad (velocity limit {vmax} rad/s)",
                    w[1].seq,
                    b - a
                ));
            }
            let dd = (c - b) - (b - a);
            if consecutive && dd.abs() > dv_max * 1.01 + 1e-12 {
                return Err(format!(
                    "commands seq {}..={} change joint {i}'s velocity by {} rad/s in one cycle \
                     (acceleration {} rad/s^2, limit {accel_rad_s2}); command {k} of {}",
                    w[0].seq,
                    w[2].seq,
                    dd / period_s,
                    dd / (period_s * period_s),
                    commands.len()
                ));
            }
        }
    }
    Ok(())
}

/// Writes `text` to a file named `{prefix}{name}` in the temp directory
/// (one per test: the prefix is unique) and returns its path.
pub fn temp_file(prefix: &str, name: &str, text: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!("{prefix}{name}"));
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("write {}: {e}", path.display()));
    path
}

/// A scratch copy of the learner's bundled transfer demonstrations (the
/// repository's stay untouched): the store directory.
pub fn copy_transfer_samples(prefix: &str) -> PathBuf {
    let samples = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../clients/learner/samples/transfer"
    );
    let store = std::env::temp_dir().join(format!("{prefix}store"));
    let _ = std::fs::remove_dir_all(&store);
    std::fs::create_dir_all(store.join("transfer")).unwrap();
    for e in std::fs::read_dir(samples).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), store.join("transfer").join(e.file_name())).unwrap();
    }
    store
}

static ONE_STACK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Held by a test that runs a whole stack doing heavy work (a task with the
/// camera, a learner, a recorder): such tests of one file run one at a
/// time, so that on a 2-core host none starves another's camera or
/// recorder.
pub fn one_stack() -> std::sync::MutexGuard<'static, ()> {
    ONE_STACK.lock().unwrap_or_else(|e| e.into_inner())
}
