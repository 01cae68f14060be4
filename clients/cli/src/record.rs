//! `apprentice record` and `apprentice replay` (wrappers of the
//! `apprentice-recorder` and `apprentice-replay` processes), and
//! `--record FILE` of the commands that run the system (`demo pick-place`,
//! `learn grasp`): a recorder started once the stack is up, waited for
//! until it has subscribed to every service on the bus, stopped with
//! SIGTERM after the run, its summary part of the command's output.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use apprentice_daemon::rt;
use clap::Args;
use serde_json::{Value, json};

use crate::AnyError;
use crate::supervise::{UpOptions, sibling_binary};

/// `apprentice record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Output file (default: apprentice-YYYYMMDD-HHMMSS.mcap, UTC).
    #[arg(short = 'o', long = "output", value_name = "FILE.mcap")]
    output: Option<PathBuf>,
    /// Overwrite the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Services to record: full names (apprentice/camera/top), short names
    /// (camera/top) or topics, `*` as a wildcard (joint_*). Default: all.
    #[arg(long, num_args = 1.., value_name = "PATTERN")]
    services: Vec<String>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S", value_parser = apprentice_daemon::numeric::timeout_s)]
    duration: Option<f64>,
    /// The camera's Foxglove image view for every N-th frame only (0:
    /// never); every frame stays on the exact channel for replay and
    /// re-execution.
    #[arg(long, value_name = "N")]
    camera_view_every: Option<u32>,
    /// File format: `apprentice` (default; exact channels for replay and
    /// re-execution, Foxglove views) or `ros2` (a rosbag2 for ROS 2 tools:
    /// CDR messages on /joint_states, /tf, /apprentice/status, ...; it
    /// cannot be replayed onto the bus).
    #[arg(long, value_parser = ["apprentice", "ros2"])]
    format: Option<String>,
    /// With --format ros2: the clock of the header stamps, `monotonic`
    /// (default, as on the bus) or `wall` (the log times' clock).
    #[arg(long, value_name = "CLOCK", value_parser = ["monotonic", "wall"])]
    ros2_stamps: Option<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

/// `apprentice replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording.
    file: PathBuf,
    /// Replay speed (the recorded time between samples is divided by it).
    #[arg(long, conflicts_with = "as_fast_as_possible", value_parser = apprentice_daemon::numeric::replay_factor)]
    speed: Option<f64>,
    /// Publish back to back, ignoring the recorded timing.
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Services to replay (default: every recorded one).
    #[arg(long, num_args = 1.., value_name = "PATTERN")]
    services: Vec<String>,
    /// Before the first sample, wait up to S seconds for a reader on every
    /// replayed service.
    #[arg(long, value_name = "S", value_parser = apprentice_daemon::numeric::timeout_s)]
    wait_for_readers: Option<f64>,
    /// Publish nothing: re-run the daemon's task and IK steps on the
    /// recorded inputs and compare their outputs with the recorded ones,
    /// byte for byte (exit code 1 on a difference). Needs a recording
    /// started before the daemon, as `apprentice demo pick-place --record`
    /// makes.
    #[arg(long, conflicts_with_all = ["speed", "as_fast_as_possible", "services", "wait_for_readers"])]
    reexecute: bool,
    /// With --reexecute: use this daemon configuration instead of the
    /// recorded one (what-if: where do the outputs first differ?).
    #[arg(long, value_name = "FILE", requires = "reexecute")]
    daemon_config: Option<PathBuf>,
    /// With --reexecute: sleep this long before each task step, as the
    /// live thread sleeps between cycles; `task_step_time` in the report
    /// compares the live step time with the re-executed one.
    #[arg(long, value_name = "MS", requires = "reexecute", value_parser = apprentice_daemon::numeric::pace_ms)]
    task_pace_ms: Option<f64>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

/// `apprentice view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Address to listen on (default 127.0.0.1: this host only; the
    /// protocol has no authentication).
    #[arg(long)]
    host: Option<String>,
    /// TCP port (default 8765, Foxglove's; 0: any free port).
    #[arg(long)]
    port: Option<u16>,
    /// Services to serve (as `record --services`). Default: all.
    #[arg(long, num_args = 1.., value_name = "PATTERN")]
    services: Vec<String>,
    /// Send every N-th camera image (0: none).
    #[arg(long, value_name = "N")]
    camera_every: Option<u32>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S", value_parser = apprentice_daemon::numeric::timeout_s)]
    duration: Option<f64>,
}

/// `apprentice link` flags (passed to `apprentice-link`).
#[derive(Debug, clap::Args)]
pub struct LinkArgs {
    /// `robot` (the daemon's host: state out, paths, models and
    /// demonstrations in) or `remote` (the mirror image).
    #[arg(long, default_value = "robot", value_parser = ["robot", "remote"])]
    role: String,
    /// A link configuration file instead of the role's embedded one
    /// (config/link_robot.toml, config/link_remote.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Zenoh endpoints to listen on (tcp/<address>:<port>), replacing the
    /// file's.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoints to connect to, replacing the file's.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "S", value_parser = apprentice_daemon::numeric::timeout_s)]
    duration: Option<f64>,
}

/// `apprentice link`: runs `apprentice-link` (the bus to another host over
/// Zenoh) on the bus prefix until Ctrl-C or `--duration`.
pub fn link(prefix: Option<&str>, a: &LinkArgs) -> Result<ExitCode, AnyError> {
    let bin = sibling_binary("apprentice-link")?;
    let mut cmd = Command::new(bin);
    prefix_args(&mut cmd, prefix);
    cmd.arg("--role").arg(&a.role);
    if let Some(c) = &a.config {
        cmd.arg("--config").arg(c);
    }
    for e in &a.listen {
        cmd.arg("--listen").arg(e);
    }
    for e in &a.connect {
        cmd.arg("--connect").arg(e);
    }
    if let Some(d) = a.duration {
        cmd.arg("--duration").arg(d.to_string());
    }
    foreground("apprentice-link", cmd)
}

/// Makes a child get SIGTERM when this process dies.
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

fn terminate(child: &Child) {
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
}

/// Runs `cmd` in the foreground: Ctrl-C reaches it through the terminal,
/// SIGTERM to us is passed on; returns its exit code.
fn foreground(name: &str, mut cmd: Command) -> Result<ExitCode, AnyError> {
    let stop = rt::install_stop_signals()?;
    die_with_parent(&mut cmd);
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("cannot start {name}: {e}"))?;
    let mut passed_on = false;
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if stop.load(Ordering::Relaxed) && !passed_on {
            terminate(&child);
            passed_on = true;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Ok(ExitCode::from(
        status
            .code()
            .and_then(|c| u8::try_from(c).ok())
            .unwrap_or(1),
    ))
}

fn prefix_args(cmd: &mut Command, prefix: Option<&str>) {
    let prefix = crate::client::effective_prefix(prefix);
    cmd.arg("--bus-prefix").arg(prefix);
}

/// `apprentice record`: runs `apprentice-recorder` on the bus prefix with
/// the flags; it prints its summary when it stops (Ctrl-C or `--duration`).
pub fn record(prefix: Option<&str>, a: &RecordArgs) -> Result<ExitCode, AnyError> {
    let bin = sibling_binary("apprentice-recorder")?;
    let mut cmd = Command::new(bin);
    prefix_args(&mut cmd, prefix);
    if let Some(o) = &a.output {
        cmd.arg("-o").arg(o);
    }
    if a.force {
        cmd.arg("--force");
    }
    if !a.services.is_empty() {
        cmd.arg("--services").args(&a.services);
    }
    if let Some(d) = a.duration {
        cmd.arg("--duration").arg(d.to_string());
    }
    if let Some(n) = a.camera_view_every {
        cmd.arg("--camera-view-every").arg(n.to_string());
    }
    if let Some(f) = &a.format {
        cmd.arg("--format").arg(f);
    }
    if let Some(c) = &a.ros2_stamps {
        cmd.arg("--ros2-stamps").arg(c);
    }
    if a.json {
        cmd.arg("--json");
    }
    foreground("apprentice-recorder", cmd)
}

/// `apprentice view`: runs `apprentice-view` (the Foxglove WebSocket
/// server) on the bus prefix until Ctrl-C or `--duration`.
pub fn view(prefix: Option<&str>, a: &ViewArgs) -> Result<ExitCode, AnyError> {
    let bin = sibling_binary("apprentice-view")?;
    let mut cmd = Command::new(bin);
    prefix_args(&mut cmd, prefix);
    if let Some(h) = &a.host {
        cmd.arg("--host").arg(h);
    }
    if let Some(p) = a.port {
        cmd.arg("--port").arg(p.to_string());
    }
    if !a.services.is_empty() {
        cmd.arg("--services").args(&a.services);
    }
    if let Some(n) = a.camera_every {
        cmd.arg("--camera-every").arg(n.to_string());
    }
    if let Some(d) = a.duration {
        cmd.arg("--duration").arg(d.to_string());
    }
    foreground("apprentice-view", cmd)
}

/// `apprentice replay`: runs `apprentice-replay` on the bus prefix.
pub fn replay(prefix: Option<&str>, a: &ReplayArgs) -> Result<ExitCode, AnyError> {
    let bin = sibling_binary("apprentice-replay")?;
    let mut cmd = Command::new(bin);
    cmd.arg(&a.file);
    prefix_args(&mut cmd, prefix);
    if let Some(s) = a.speed {
        cmd.arg("--speed").arg(s.to_string());
    }
    if a.as_fast_as_possible {
        cmd.arg("--as-fast-as-possible");
    }
    if !a.services.is_empty() {
        cmd.arg("--services").args(&a.services);
    }
    if let Some(w) = a.wait_for_readers {
        cmd.arg("--wait-for-readers").arg(w.to_string());
    }
    if a.reexecute {
        cmd.arg("--reexecute");
    }
    if let Some(c) = &a.daemon_config {
        cmd.arg("--daemon-config").arg(c);
    }
    if let Some(ms) = a.task_pace_ms {
        cmd.arg("--task-pace-ms").arg(ms.to_string());
    }
    if a.json {
        cmd.arg("--json");
    }
    foreground("apprentice-replay", cmd)
}

/// Checks before anything starts that `path` can be written (the recorder
/// re-creates it).
pub fn check_writable(path: &Path) -> Result<(), AnyError> {
    std::fs::File::create(path).map_err(|e| format!("--record {}: {e}", path.display()))?;
    Ok(())
}

/// A recorder running beside a supervised run.
pub struct RunRecording {
    child: Option<Child>,
    path: PathBuf,
    ready_file: PathBuf,
}

impl RunRecording {
    /// Starts `apprentice-recorder` on `prefix` writing `path` (overwritten),
    /// with the robot and configuration of `up` and the seeds for the
    /// metadata, and waits (at most 15 s) until it has subscribed to every
    /// service on the bus.
    pub fn start(
        prefix: &str,
        path: &Path,
        up: &UpOptions,
        seeds: &[(&str, String)],
    ) -> Result<Self, AnyError> {
        Self::spawn(prefix, path, up, seeds, false)
    }

    /// Like [`Self::start`], for a recorder started before the stack: it
    /// creates every service at once (`--create-services`), so it records
    /// every sample from the daemon's first cycle, which
    /// `apprentice replay --reexecute` needs.
    pub fn start_first(
        prefix: &str,
        path: &Path,
        up: &UpOptions,
        seeds: &[(&str, String)],
    ) -> Result<Self, AnyError> {
        Self::spawn(prefix, path, up, seeds, true)
    }

    fn spawn(
        prefix: &str,
        path: &Path,
        up: &UpOptions,
        seeds: &[(&str, String)],
        create_services: bool,
    ) -> Result<Self, AnyError> {
        let bin = sibling_binary("apprentice-recorder")?;
        let ready_file = std::env::temp_dir().join(format!(
            "apprentice-recorder-ready-{}-{prefix}",
            std::process::id()
        ));
        let _ = std::fs::remove_file(&ready_file);
        let mut cmd = Command::new(bin);
        cmd.arg("--bus-prefix")
            .arg(prefix)
            .arg("-o")
            .arg(path)
            .args(["--force", "--json", "--retry-ms", "20"])
            .arg("--ready-file")
            .arg(&ready_file)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if let Some(r) = &up.robot {
            cmd.arg("--robot").arg(r);
        }
        if let Some(c) = &up.config {
            cmd.arg("--config").arg(c);
        }
        if let Some(c) = &up.task_config {
            cmd.arg("--task-config").arg(c);
        }
        if create_services {
            cmd.arg("--create-services");
        }
        for (k, v) in seeds {
            cmd.arg("--seed-info").arg(format!("{k}={v}"));
        }
        die_with_parent(&mut cmd);
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start apprentice-recorder: {e}"))?;
        let mut r = Self {
            child: Some(child),
            path: path.to_owned(),
            ready_file,
        };
        r.wait_ready(Duration::from_secs(15))?;
        Ok(r)
    }

    fn wait_ready(&mut self, limit: Duration) -> Result<(), AnyError> {
        let start = Instant::now();
        loop {
            if self.ready_file.exists() {
                let _ = std::fs::remove_file(&self.ready_file);
                return Ok(());
            }
            if let Some(c) = self.child.as_mut()
                && let Some(status) = c.try_wait()?
            {
                self.child = None;
                return Err(format!(
                    "apprentice-recorder exited before it was ready ({status}); --record {}",
                    self.path.display()
                )
                .into());
            }
            if start.elapsed() > limit {
                return Err(format!(
                    "apprentice-recorder was not ready within {} s",
                    limit.as_secs()
                )
                .into());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Stops the recorder (SIGTERM; SIGKILL after 30 s) and returns its
    /// summary (the recorder's JSON object), or `{"file", "error"}`.
    pub fn stop(mut self) -> Value {
        let Some(mut child) = self.child.take() else {
            return json!({"file": self.path.display().to_string(), "error": "not running"});
        };
        terminate(&child);
        let deadline = Instant::now() + Duration::from_secs(30);
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    let _ = child.kill();
                    break child.wait().ok();
                }
            }
        };
        let mut out = String::new();
        if let Some(mut s) = child.stdout.take() {
            let _ = s.read_to_string(&mut out);
        }
        match serde_json::from_str::<Value>(out.trim()) {
            Ok(v) if v.is_object() => v,
            _ => json!({
                "file": self.path.display().to_string(),
                "error": format!(
                    "the recorder ended ({}) without a summary",
                    status.map_or("unknown status".to_string(), |s| s.to_string())
                ),
            }),
        }
    }
}

impl Drop for RunRecording {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            terminate(&c);
            let _ = c.wait();
        }
        let _ = std::fs::remove_file(&self.ready_file);
    }
}

/// The seeds among a command's arguments (`--seed N`), for the metadata.
pub fn seeds_from_args(args: &[String]) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    for w in args.windows(2) {
        match w[0].as_str() {
            "--seed" => out.push(("seed", w[1].clone())),
            "--seeds" => out.push(("seeds", w[1].clone())),
            _ => {}
        }
    }
    out
}

/// Runs `cmd` to its end; with a recording, stops the recorder afterwards
/// and adds its summary to the output: inside the child's JSON object as
/// `"recording"` when the child was given `--json` (its stdout is taken
/// and printed again), else one line after the child's output.
pub fn run_child_recorded(
    cmd: &mut Command,
    recording: Option<RunRecording>,
) -> std::io::Result<std::process::ExitStatus> {
    let Some(recording) = recording else {
        return cmd.status();
    };
    let json_out = cmd.get_args().any(|a| a == "--json");
    if !json_out {
        let status = cmd.status();
        let summary = recording.stop();
        println!("{}", summary_line(&summary));
        return status;
    }
    let out = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .and_then(|c| c.wait_with_output());
    let summary = recording.stop();
    let out = out?;
    let text = String::from_utf8_lossy(&out.stdout);
    match serde_json::from_str::<Value>(text.trim()) {
        Ok(Value::Object(mut m)) => {
            m.insert("recording".into(), summary);
            println!("{}", Value::Object(m));
        }
        _ => {
            // Not one JSON object: pass it through, the summary on stderr.
            print!("{text}");
            eprintln!("{}", summary_line(&summary));
        }
    }
    Ok(out.status)
}

/// One line about a recording summary for the text output.
pub fn summary_line(v: &Value) -> String {
    if let Some(e) = v.get("error").and_then(Value::as_str)
        && v.get("messages").is_none()
    {
        return format!("recording {}: {e}", v["file"].as_str().unwrap_or("?"));
    }
    let drops: u64 = v["services"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|s| {
                    s["queue_drops"].as_u64().unwrap_or(0) + s["bus_gaps"].as_u64().unwrap_or(0)
                })
                .sum()
        })
        .unwrap_or(0);
    format!(
        "recording: {} messages, {:.1} MiB in {} ({} channels, {drops} samples missed or dropped){}",
        v["messages"].as_u64().unwrap_or(0),
        v["bytes"].as_u64().unwrap_or(0) as f64 / (1024.0 * 1024.0),
        v["file"].as_str().unwrap_or("?"),
        v["channels"].as_array().map_or(0, Vec::len),
        if v["complete"] == true {
            ""
        } else {
            " (incomplete)"
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_taken_from_the_arguments() {
        let a: Vec<String> = ["grasp", "--seed", "4", "--seeds", "2", "--json"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(
            seeds_from_args(&a),
            [("seed", "4".to_string()), ("seeds", "2".to_string())]
        );
    }

    #[test]
    fn summary_line_counts_messages_and_losses() {
        let v = json!({"file": "a.mcap", "bytes": 2097152, "messages": 10, "complete": true,
            "channels": [{}, {}], "services": [{"queue_drops": 1, "bus_gaps": 2}]});
        let l = summary_line(&v);
        assert!(
            l.contains("10 messages") && l.contains("2.0 MiB") && l.contains("3 samples"),
            "{l}"
        );
        let e = summary_line(&json!({"file": "b.mcap", "error": "boom"}));
        assert_eq!(e, "recording b.mcap: boom");
    }
}
