//! The benches' child processes: the release binaries found next to the
//! bench, started with their output in log files, stopped and reaped on
//! every exit path.
//!
//! Children get SIGTERM when the bench's main thread dies
//! (`PR_SET_PDEATHSIG`), are stopped with SIGTERM (SIGKILL after 3 s) and
//! reaped on drop (end, error, panic, Ctrl-C); their logs are removed after
//! a clean exit and named otherwise.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::{BenchError, fail};

/// Finds `names` in `bin_dir` (default: this executable's directory); one
/// error naming every missing one, with `build_hint`.
pub fn find_binaries(
    bin_dir: Option<&Path>,
    names: &[&str],
    build_hint: &str,
) -> Result<Vec<PathBuf>, BenchError> {
    let dir = match bin_dir {
        Some(d) => d.to_path_buf(),
        None => std::env::current_exe()
            .map_err(|e| fail("locating this executable", e))?
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from(".")),
    };
    let paths: Vec<PathBuf> = names.iter().map(|n| dir.join(n)).collect();
    let missing: Vec<&str> = names
        .iter()
        .zip(&paths)
        .filter(|(_, p)| !p.is_file())
        .map(|(n, _)| *n)
        .collect();
    if !missing.is_empty() {
        return Err(BenchError(format!(
            "{} not found in {} (the bench starts the release binaries); build them with `{build_hint}`{}",
            missing.join(", "),
            dir.display(),
            if bin_dir.is_none() {
                " or pass --bin-dir"
            } else {
                ""
            }
        )));
    }
    Ok(paths)
}

/// A warning when a binary is older than this bench (built before a schema
/// change, it would refuse the bench's services).
pub fn staleness_note(paths: &[PathBuf], build_hint: &str) -> Option<String> {
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let me = std::env::current_exe().ok().and_then(|p| modified(&p))?;
    let old: Vec<String> = paths
        .iter()
        .filter(|p| modified(p).is_some_and(|t| t < me))
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    (!old.is_empty()).then(|| {
        format!(
            "{} older than this bench; if they predate a schema change they refuse its services: `{build_hint}`",
            old.join(", ")
        )
    })
}

/// One started process.
struct ChildProc {
    name: &'static str,
    child: Child,
    log: PathBuf,
}

/// The started processes: stopped and reaped on drop, whatever happened.
pub struct Children {
    bench: &'static str,
    procs: Vec<ChildProc>,
    prefix: String,
}

impl Children {
    /// No processes yet; `bench` names the bench in messages, `prefix`
    /// starts the log files' names.
    pub fn new(bench: &'static str, prefix: &str) -> Self {
        Self {
            bench,
            procs: Vec::new(),
            prefix: prefix.to_owned(),
        }
    }

    /// Starts `path` with `args`; its stderr and stdout go to a log file.
    pub fn spawn(
        &mut self,
        name: &'static str,
        path: &Path,
        args: &[String],
    ) -> Result<(), BenchError> {
        use std::os::unix::process::CommandExt;
        let log = std::env::temp_dir().join(format!("{}{name}.log", self.prefix));
        let file =
            File::create(&log).map_err(|e| fail(&format!("creating {}", log.display()), e))?;
        let file2 = file
            .try_clone()
            .map_err(|e| fail(&format!("duplicating {}", log.display()), e))?;
        let mut cmd = Command::new(path);
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::from(file2))
            .stderr(Stdio::from(file));
        // SAFETY: prctl is async-signal-safe; nothing else runs in the hook.
        // The signal fires when the spawning thread (this main thread, which
        // lives until the end) dies.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .map_err(|e| fail(&format!("starting {}", path.display()), e))?;
        self.procs.push(ChildProc { name, child, log });
        Ok(())
    }

    /// The children's process ids.
    pub fn pids(&self) -> Vec<u32> {
        self.procs.iter().map(|p| p.child.id()).collect()
    }

    /// An error naming the first child that exited, with its log's tail.
    pub fn check_alive(&mut self) -> Result<(), BenchError> {
        for p in &mut self.procs {
            if let Ok(Some(status)) = p.child.try_wait() {
                return Err(BenchError(format!(
                    "{} exited unexpectedly ({status}); its log ({}) ends with:\n{}",
                    p.name,
                    p.log.display(),
                    log_tail(&p.log, 12)
                )));
            }
        }
        Ok(())
    }

    /// SIGTERM (servo and world first, the daemon last), SIGKILL after 3 s;
    /// returns how each ended.
    pub fn stop(&mut self) -> Vec<(&'static str, Option<ExitStatus>)> {
        self.stop_inner(false)
            .into_iter()
            .map(|(name, status, _)| (name, status))
            .collect()
    }

    /// As [`stop`](Self::stop), and returns each child's log as it was when
    /// the child had ended (what a process prints at exit, its counts, is
    /// read before a clean exit's log is removed).
    pub fn stop_with_logs(&mut self) -> Vec<(&'static str, Option<ExitStatus>, String)> {
        self.stop_inner(true)
    }

    fn stop_inner(&mut self, read_logs: bool) -> Vec<(&'static str, Option<ExitStatus>, String)> {
        for p in self.procs.iter_mut().rev() {
            if let Ok(None) = p.child.try_wait() {
                // SAFETY: kill(2) on our own, not yet reaped child.
                unsafe { libc::kill(p.child.id() as i32, libc::SIGTERM) };
            }
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut out = Vec::new();
        for mut p in self.procs.drain(..).rev() {
            let status = loop {
                match p.child.try_wait() {
                    Ok(Some(s)) => break Some(s),
                    Ok(None) if Instant::now() < deadline => {
                        std::thread::sleep(Duration::from_millis(10))
                    }
                    _ => {
                        let _ = p.child.kill();
                        break p.child.wait().ok();
                    }
                }
            };
            let log = if read_logs {
                std::fs::read_to_string(&p.log).unwrap_or_default()
            } else {
                String::new()
            };
            if status.is_some_and(|s| s.success()) {
                let _ = std::fs::remove_file(&p.log);
            } else {
                eprintln!(
                    "{}: {} ended with {:?}; its log is {}",
                    self.bench,
                    p.name,
                    status,
                    p.log.display()
                );
            }
            out.push((p.name, status, log));
        }
        out
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        if !self.procs.is_empty() {
            self.stop();
        }
    }
}

/// Removes a temporary file on every exit path.
pub struct RemoveOnDrop(pub PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The last `lines` lines of a log, indented.
pub fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    let tail = &all[all.len().saturating_sub(lines)..];
    if tail.is_empty() {
        "  (empty)".into()
    } else {
        tail.iter()
            .map(|l| format!("  {l}"))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// Writes the embedded daemon config with `ik_loop.stale_cycles =
/// stale_cycles` and the `[simulation] relaxed` opt-in (a staleness beyond
/// a watched drive's needs it; the daemon then flags its status
/// SIMULATION_RELAXED) to a temporary file named after `prefix`; the file
/// goes when the returned guard drops.
pub fn relaxed_daemon_config(prefix: &str, stale_cycles: u32) -> Result<RemoveOnDrop, BenchError> {
    let path = std::env::temp_dir().join(format!("{prefix}daemon.toml"));
    let default_stale = "stale_cycles = 3";
    if !apprentice_daemon::config::DEFAULT_TOML.contains(default_stale) {
        return Err(BenchError(format!(
            "the embedded daemon config no longer contains `{default_stale}`; update the bench"
        )));
    }
    std::fs::write(
        &path,
        apprentice_daemon::config::DEFAULT_TOML
            .replace(default_stale, &format!("stale_cycles = {stale_cycles}"))
            .replace("relaxed = false", "relaxed = true"),
    )
    .map_err(|e| fail(&format!("writing {}", path.display()), e))?;
    Ok(RemoveOnDrop(path))
}

/// iceoryx2's files (its default configuration, which every process here
/// uses): shared memory in /dev/shm, service files and per-node
/// directories under /tmp/iceoryx2; each name starts with the bus prefix.
const BUS_FILE_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2/services"];
const BUS_NODE_DIR: &str = "/tmp/iceoryx2/nodes";

/// Removes every iceoryx2 file of the bus prefixes `prefixes` (shared
/// memory, service files, node files, and node directories left empty);
/// returns how many files went. Only for prefixes no live process uses:
/// call it after the children are reaped and the bench's own nodes
/// dropped.
pub fn remove_bus_files(prefixes: &[&str]) -> usize {
    let ours = |name: &str| {
        prefixes
            .iter()
            .any(|p| !p.is_empty() && name.starts_with(p))
    };
    let remove_in = |dir: &Path| -> usize {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return 0;
        };
        entries
            .flatten()
            .filter(|e| e.file_name().to_str().is_some_and(ours))
            .filter(|e| std::fs::remove_file(e.path()).is_ok())
            .count()
    };
    let mut removed: usize = BUS_FILE_DIRS.iter().map(|d| remove_in(Path::new(d))).sum();
    if let Ok(nodes) = std::fs::read_dir(BUS_NODE_DIR) {
        for node in nodes.flatten() {
            let dir = node.path();
            let n = remove_in(&dir);
            if n > 0 {
                // Only succeeds when empty: another prefix's node stays.
                let _ = std::fs::remove_dir(&dir);
            }
            removed += n;
        }
    }
    removed
}
