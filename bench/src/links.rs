//! What the benches that run `apprentice-link` share: a free loopback
//! port, a link configuration file of their own, waiting for a link to be
//! up, and reading what a link prints when it exits (its copy counts and
//! the carrier's "inbox is full" warnings).
//!
//! Network rule of the benches: loopback only (127.0.0.1), never
//! multicast (the link never scouts by multicast; the benches' own Zenoh
//! sessions turn multicast and gossip scouting off).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::procs::{Children, RemoveOnDrop};
use crate::{BenchError, fail};

/// The link's binary.
pub const LINK: &str = "apprentice-link";

/// A TCP port on 127.0.0.1 that nothing listens on now (the kernel picks
/// it; another process could take it before the link binds it, which the
/// link then reports).
pub fn free_loopback_port() -> Result<u16, BenchError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| fail("a free port on 127.0.0.1", e))
}

/// The Zenoh endpoint of `port` on loopback.
pub fn loopback_endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// Writes a link configuration (peer mode, the given services one
/// direction each, `[peer]` defaults) to `path`; the file goes when the
/// returned guard drops.
pub fn write_config(
    path: PathBuf,
    out: &[&str],
    inbound: &[&str],
    listen: &[String],
    connect: &[String],
) -> Result<RemoveOnDrop, BenchError> {
    fn list<S: AsRef<str>>(v: &[S]) -> String {
        v.iter()
            .map(|s| format!("{:?}", s.as_ref()))
            .collect::<Vec<_>>()
            .join(", ")
    }
    let text = format!(
        "# Written by apprentice-bench for one run; removed at its end.\n\
         [zenoh]\nmode = \"peer\"\nlisten = [{}]\nconnect = [{}]\n\n\
         [services]\nout = [{}]\nin = [{}]\n",
        list(listen),
        list(connect),
        list(out),
        list(inbound)
    );
    std::fs::write(&path, text).map_err(|e| fail(&format!("writing {}", path.display()), e))?;
    Ok(RemoveOnDrop(path))
}

/// Waits until `path` exists (a link's `--ready-file`), checking that the
/// children are alive; an error after `timeout`.
pub fn wait_for_file(
    path: &Path,
    children: &mut Children,
    timeout: Duration,
    what: &str,
) -> Result<(), BenchError> {
    let t0 = Instant::now();
    while !path.exists() {
        children.check_alive()?;
        if t0.elapsed() > timeout {
            return Err(BenchError(format!(
                "{what} not ready within {} s",
                timeout.as_secs()
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// What one `apprentice-link` printed at exit (its line `copied N samples
/// out, M in; L lost (...); U in dropped without a clock estimate of the
/// peer; B bad heartbeats`), plus the carrier's warnings in its log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkSummary {
    /// Samples copied from this bus's real services to their stages.
    pub copied_out: u64,
    /// Samples copied from the stages into this bus's real services.
    pub copied_in: u64,
    /// Receive or send failures, out.
    pub lost_out: u64,
    /// Receive or send failures, in.
    pub lost_in: u64,
    /// Incoming samples dropped before the link had a clock estimate of
    /// its peer.
    pub unsynced_in: u64,
    /// Heartbeats that did not decode.
    pub bad_heartbeats: u64,
    /// iceoryx2 warnings "An arrival was dropped, the inbox is full" (the
    /// Zenoh carrier's per-service inbox of 64 frames overflowed).
    pub inbox_full: u64,
}

impl LinkSummary {
    /// Parses a link's log; `None` when its exit line is missing (it was
    /// killed, or the line's wording changed).
    pub fn parse(log: &str) -> Option<Self> {
        let line = log
            .lines()
            .rev()
            .find(|l| l.starts_with("apprentice-link: copied "))?;
        let n: Vec<u64> = line
            .split(|c: char| !c.is_ascii_digit())
            .filter(|s| !s.is_empty())
            .filter_map(|s| s.parse().ok())
            .collect();
        // copied out, in; lost (out, in); unsynced; bad heartbeats.
        let [out, inb, _lost, lost_out, lost_in, unsynced, bad] = n[..] else {
            return None;
        };
        Some(Self {
            copied_out: out,
            copied_in: inb,
            lost_out,
            lost_in,
            unsynced_in: unsynced,
            bad_heartbeats: bad,
            inbox_full: inbox_full_warnings(log),
        })
    }

    /// Adds `other`'s counts.
    pub fn add(&mut self, other: &LinkSummary) {
        self.copied_out += other.copied_out;
        self.copied_in += other.copied_in;
        self.lost_out += other.lost_out;
        self.lost_in += other.lost_in;
        self.unsynced_in += other.unsynced_in;
        self.bad_heartbeats += other.bad_heartbeats;
        self.inbox_full += other.inbox_full;
    }

    /// The counts as a JSON object.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "copied_out": self.copied_out,
            "copied_in": self.copied_in,
            "lost_out": self.lost_out,
            "lost_in": self.lost_in,
            "unsynced_in": self.unsynced_in,
            "bad_heartbeats": self.bad_heartbeats,
            "inbox_full_warnings": self.inbox_full,
        })
    }

    /// One human-readable line.
    pub fn line(&self, name: &str) -> String {
        format!(
            "{name}: copied {} out, {} in; lost {} out, {} in; {} in dropped before a clock \
             estimate; {} \"inbox is full\" warnings",
            self.copied_out,
            self.copied_in,
            self.lost_out,
            self.lost_in,
            self.unsynced_in,
            self.inbox_full
        )
    }
}

/// Lines of `log` with the carrier's "inbox is full" warning.
pub fn inbox_full_warnings(log: &str) -> u64 {
    log.lines().filter(|l| l.contains("inbox is full")).count() as u64
}

/// Nanoseconds process `pid` has run on a CPU, all its threads, up to now
/// (its process CPU-time clock); `None` if it cannot be read.
pub fn process_cpu_ns(pid: u32) -> Option<u64> {
    let mut clock: libc::clockid_t = 0;
    // SAFETY: writes one clockid_t into `clock`.
    if unsafe { libc::clock_getcpuclockid(pid as libc::pid_t, &mut clock) } != 0 {
        return None;
    }
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: writes one timespec into `ts`.
    if unsafe { libc::clock_gettime(clock, &mut ts) } != 0 {
        return None;
    }
    Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
}

/// Lowers the calling thread's timer slack to 1 us (the default is 50 us
/// for SCHED_OTHER threads): a bench thread that polls with short sleeps
/// then sleeps what it asks for.
pub fn tight_timer_slack() {
    // SAFETY: prctl with constant arguments, for the calling thread.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1_000 as libc::c_ulong) };
}

/// Sets the nice value of the calling thread (Linux: per thread).
pub fn nice_this_thread(nice: i32) -> bool {
    // SAFETY: gettid and setpriority on the calling thread.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_links_exit_line_parses_with_its_warnings() {
        let log = "apprentice-link: 1 services out, 1 in, commands not crossing; zenoh peer\n\
             [W] Inbox::push | An arrival was dropped, the inbox is full\n\
             [W] Inbox::push | An arrival was dropped, the inbox is full\n\
             apprentice-link: copied 120 samples out, 118 in; 3 lost (1 out, 2 in); 7 in \
             dropped without a clock estimate of the peer; 0 bad heartbeats\n";
        let s = LinkSummary::parse(log).unwrap();
        assert_eq!(
            s,
            LinkSummary {
                copied_out: 120,
                copied_in: 118,
                lost_out: 1,
                lost_in: 2,
                unsynced_in: 7,
                bad_heartbeats: 0,
                inbox_full: 2,
            }
        );
        assert_eq!(LinkSummary::parse("killed"), None);
    }

    #[test]
    fn a_written_config_names_the_services_and_endpoints() {
        let path = std::env::temp_dir().join(format!("links_test_{}.toml", std::process::id()));
        let guard = write_config(
            path.clone(),
            &["apprentice/joint_state"],
            &["apprentice/status"],
            &[loopback_endpoint(7447)],
            &[],
        )
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.contains("out = [\"apprentice/joint_state\"]"),
            "{text}"
        );
        assert!(text.contains("in = [\"apprentice/status\"]"), "{text}");
        assert!(text.contains("listen = [\"tcp/127.0.0.1:7447\"]"), "{text}");
        assert!(text.contains("connect = []"), "{text}");
        drop(guard);
        assert!(!path.exists());
    }
}
