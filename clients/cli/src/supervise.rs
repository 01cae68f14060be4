//! Starting the daemon and the sim-servo as supervised child processes.
//!
//! Children are reaped (`try_wait`), stopped with SIGTERM then SIGKILL after a
//! grace period, and a child that exits on its own is reported by name.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use shm_schemas::{DaemonMode, DaemonStatus, services};

use crate::client::{ClientError, DaemonClient};

/// How to start the stack.
#[derive(Debug, Clone, Default)]
pub struct UpOptions {
    /// Bus prefix (None: environment or default).
    pub prefix: Option<String>,
    /// Robot name or URDF path.
    pub robot: Option<String>,
    /// Daemon config file.
    pub config: Option<PathBuf>,
    /// Daemon task file.
    pub task_config: Option<PathBuf>,
    /// Pass `--no-rt` to the daemon.
    pub no_rt: bool,
    /// Pass `--require-rt` to the daemon.
    pub require_rt: bool,
    /// Extra arguments for the sim-servo.
    pub servo_args: Vec<String>,
    /// Also start `apprentice-sim-world` with these arguments.
    pub world_args: Option<Vec<String>>,
    /// Silence the children's stderr.
    pub quiet: bool,
}

/// Start-up or supervision failure.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// A binary is missing.
    #[error(
        "cannot find {name} next to {dir} (build the workspace first: `cargo build --release`)"
    )]
    MissingBinary {
        /// Binary name.
        name: &'static str,
        /// Where it was looked for.
        dir: String,
    },
    /// Spawning failed.
    #[error("cannot start {name}: {source}")]
    Spawn {
        /// Binary name.
        name: &'static str,
        /// OS error.
        source: std::io::Error,
    },
    /// A child exited during start-up or operation.
    #[error("{name} exited unexpectedly ({status}){said}")]
    ChildExited {
        /// Which child.
        name: &'static str,
        /// How.
        status: ExitStatus,
        /// What it said last on stderr when that was silenced (`quiet`):
        /// `": <line>"`, or empty.
        said: String,
    },
    /// A daemon already runs on the prefix.
    #[error("a daemon is already running on bus prefix '{0}'; stop it first or use --bus-prefix")]
    AlreadyRunning(String),
    /// The daemon did not become ready.
    #[error("the daemon did not become ready within {0} s")]
    NotReady(u64),
    /// Bus problem.
    #[error(transparent)]
    Client(#[from] ClientError),
}

/// Finds a sibling binary of the running executable.
pub fn sibling_binary(name: &'static str) -> Result<PathBuf, SuperviseError> {
    let exe = std::env::current_exe().map_err(|source| SuperviseError::Spawn { name, source })?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    // Test binaries live in target/<profile>/deps; the programs one level up.
    for d in [dir.to_path_buf(), dir.join("..")] {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(SuperviseError::MissingBinary {
        name,
        dir: dir.display().to_string(),
    })
}

/// Makes a child get SIGTERM when this process dies, however it dies (a
/// killed CLI must not leave a daemon driving the arm).
fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl is async-signal-safe; nothing else runs in the hook.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
}

/// The running daemon + sim-servo.
pub struct Stack {
    children: Vec<(&'static str, Child)>,
    /// Bus prefix used.
    pub prefix: String,
    /// Where a child's stderr goes when `quiet` (a refusal of a bad
    /// config, URDF or argument is the reason a start fails), by name.
    logs: Vec<(&'static str, PathBuf)>,
}

/// `": <the file's last non-empty line>"` (at most 1 KiB of it), or empty.
fn last_line(path: &Path) -> String {
    let text = std::fs::read(path).unwrap_or_default();
    let tail = &text[text.len().saturating_sub(1024)..];
    String::from_utf8_lossy(tail)
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map_or(String::new(), |l| format!(": {}", l.trim()))
}

fn cleanup_dead_nodes(prefix: &str) -> u64 {
    let Ok(config) = services::bus_config(Some(prefix)) else {
        return 0;
    };
    let name = format!("apprentice-up-{}", std::process::id());
    match services::node::<ipc::Service>(&name, &config) {
        Ok(node) => node.try_cleanup_dead_nodes().cleanups,
        Err(_) => 0,
    }
}

impl Stack {
    /// Starts daemon and servo and waits until the daemon has joint state.
    pub fn start(opts: &UpOptions) -> Result<Self, SuperviseError> {
        let prefix = crate::client::effective_prefix(opts.prefix.as_deref());
        let cleaned = cleanup_dead_nodes(&prefix);
        if cleaned > 0 {
            eprintln!("apprentice: removed {cleaned} dead bus node(s) left by crashed processes");
        }
        {
            let mut probe = DaemonClient::connect(Some(&prefix))?;
            if probe.status(Duration::from_millis(300)).is_ok() {
                return Err(SuperviseError::AlreadyRunning(prefix));
            }
        }
        let daemon = sibling_binary("apprentice-daemon")?;
        let servo = sibling_binary("apprentice-sim-servo")?;
        let mut stack = Stack {
            children: Vec::new(),
            prefix: prefix.clone(),
            logs: Vec::new(),
        };
        let stderr = || {
            if opts.quiet {
                Stdio::null()
            } else {
                Stdio::inherit()
            }
        };
        let mut cmd = Command::new(&daemon);
        cmd.arg("--bus-prefix")
            .arg(&prefix)
            .stderr(stack.child_stderr("apprentice-daemon", opts.quiet))
            .stdout(stderr());
        if let Some(r) = &opts.robot {
            cmd.arg("--robot").arg(r);
        }
        if let Some(c) = &opts.config {
            cmd.arg("--config").arg(c);
        }
        if let Some(c) = &opts.task_config {
            cmd.arg("--task-config").arg(c);
        }
        if opts.no_rt {
            cmd.arg("--no-rt");
        }
        if opts.require_rt {
            cmd.arg("--require-rt");
        }
        die_with_parent(&mut cmd);
        let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
            name: "apprentice-daemon",
            source,
        })?;
        stack.children.push(("apprentice-daemon", child));
        let mut cmd = Command::new(&servo);
        cmd.arg("--bus-prefix").arg(&prefix);
        if !opts.no_rt {
            // The servo stands in for hardware: real-time, between the IK
            // thread (80) and the task thread (40).
            cmd.arg("--fifo-priority").arg("70");
            // On the IK thread's CPU: a stall of that CPU then delays the
            // simulated hardware and its controller alike, as one clock.
            cmd.arg("--cpu-affinity").arg("1");
        }
        cmd.args(&opts.servo_args)
            .stderr(stack.child_stderr("apprentice-sim-servo", opts.quiet))
            .stdout(stderr());
        if let Some(r) = &opts.robot {
            cmd.arg("--robot").arg(r);
        }
        die_with_parent(&mut cmd);
        let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
            name: "apprentice-sim-servo",
            source,
        })?;
        stack.children.push(("apprentice-sim-servo", child));
        if let Some(world_args) = &opts.world_args {
            let world = sibling_binary("apprentice-sim-world")?;
            let mut cmd = Command::new(&world);
            cmd.arg("--bus-prefix")
                .arg(&prefix)
                .args(world_args)
                .stderr(stack.child_stderr("apprentice-sim-world", opts.quiet))
                .stdout(stderr());
            if let Some(r) = &opts.robot {
                cmd.arg("--robot").arg(r);
            }
            die_with_parent(&mut cmd);
            let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
                name: "apprentice-sim-world",
                source,
            })?;
            stack.children.push(("apprentice-sim-world", child));
        }
        stack.wait_ready(Duration::from_secs(15))?;
        Ok(stack)
    }

    /// Waits until the daemon reports a mode past `Starting`.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<DaemonStatus, SuperviseError> {
        let mut client = DaemonClient::connect(Some(&self.prefix))?;
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Some((name, status)) = self.exited_child() {
                let said = self.said(name);
                return Err(SuperviseError::ChildExited { name, status, said });
            }
            if let Ok(s) = client.status(Duration::from_millis(200))
                && DaemonMode::from_u32(s.mode).is_some_and(|m| m != DaemonMode::Starting)
            {
                return Ok(s);
            }
        }
        Err(SuperviseError::NotReady(timeout.as_secs()))
    }

    /// Starts one more supervised child (stopped with the others).
    pub fn spawn_child(
        &mut self,
        name: &'static str,
        program: &Path,
        args: &[String],
        quiet: bool,
    ) -> Result<(), SuperviseError> {
        let out = || {
            if quiet {
                Stdio::null()
            } else {
                Stdio::inherit()
            }
        };
        let mut cmd = Command::new(program);
        cmd.args(args).stderr(out()).stdout(out());
        die_with_parent(&mut cmd);
        let child = cmd
            .spawn()
            .map_err(|source| SuperviseError::Spawn { name, source })?;
        self.children.push((name, child));
        Ok(())
    }

    /// The stderr of child `name`: inherited, or (`quiet`) a temp file
    /// whose last line [`Stack::said`] reports if it exits.
    fn child_stderr(&mut self, name: &'static str, quiet: bool) -> Stdio {
        if !quiet {
            return Stdio::inherit();
        }
        let path = std::env::temp_dir().join(format!("{}{name}.stderr", self.prefix));
        match std::fs::File::create(&path) {
            Ok(f) => {
                self.logs.push((name, path));
                Stdio::from(f)
            }
            Err(_) => Stdio::null(),
        }
    }

    /// `": <last line>"` of what child `name` said on a silenced stderr,
    /// or empty.
    pub fn said(&self, name: &str) -> String {
        self.logs
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(String::new(), |(_, p)| last_line(p))
    }

    /// A child that has exited (reaped), if any.
    pub fn exited_child(&mut self) -> Option<(&'static str, ExitStatus)> {
        for (name, child) in &mut self.children {
            if let Ok(Some(status)) = child.try_wait() {
                return Some((name, status));
            }
        }
        None
    }

    /// Stops all children: SIGTERM, then SIGKILL after 3 s. Returns how each ended.
    pub fn stop(&mut self) -> Vec<(&'static str, Option<ExitStatus>)> {
        // Servo first, like switching off the drive before the controller.
        for (_, child) in self.children.iter_mut().rev() {
            if let Ok(None) = child.try_wait() {
                // SAFETY: plain kill(2) on our own child's pid.
                unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut out = Vec::new();
        for (name, mut child) in self.children.drain(..) {
            let status = loop {
                match child.try_wait() {
                    Ok(Some(s)) => break Some(s),
                    Ok(None) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(10))
                    }
                    _ => {
                        let _ = child.kill();
                        break child.wait().ok();
                    }
                }
            };
            out.push((name, status));
        }
        out
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        if !self.children.is_empty() {
            self.stop();
        }
        for (_, log) in &self.logs {
            let _ = std::fs::remove_file(log);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quiet_child_that_exits_is_reported_with_its_last_stderr_line() {
        // The sim-world's refusal of an off-table obstacle used to end in
        // "apprentice-sim-world exited unexpectedly (exit status: 2)".
        let mut stack = Stack {
            children: Vec::new(),
            prefix: format!("said_test_{}_", std::process::id()),
            logs: Vec::new(),
        };
        let mut child = Command::new("sh")
            .args([
                "-c",
                "echo starting >&2; echo 'x.toml: start_m off the table' >&2; exit 2",
            ])
            .stderr(stack.child_stderr("apprentice-sim-world", true))
            .spawn()
            .unwrap();
        assert_eq!(child.wait().unwrap().code(), Some(2));
        assert_eq!(
            stack.said("apprentice-sim-world"),
            ": x.toml: start_m off the table"
        );
        assert_eq!(stack.said("apprentice-sim-servo"), "");
        let log = stack.logs[0].1.clone();
        drop(stack);
        assert!(!log.exists(), "the log is removed with the stack");
    }
}
