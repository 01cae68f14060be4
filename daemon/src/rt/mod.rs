//! Real-time thread set-up and the deadline clock.
//!
//! `mlockall`, SCHED_FIFO and CPU affinity happen once, before a loop starts
//! ([`RtConfig::apply`]); [`PeriodicClock`] then sleeps to absolute deadlines
//! with `clock_nanosleep(TIMER_ABSTIME)` and skips (never catches up) cycles
//! missed after an overrun.

pub mod alloc_counter;
pub mod events;
pub mod stats;

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};

/// Clock `id` now, ns.
#[inline]
fn clock_ns(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; both callers' clocks always exist
    // on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_MONOTONIC now, ns.
///
/// # Real-time
/// One vDSO call: no allocation, no lock, no blocking.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time the calling thread has used, ns (CLOCK_THREAD_CPUTIME_ID).
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (returns at once if it
/// already has). Restarts after signal interruptions.
///
/// # Real-time
/// No allocation, no lock; blocks only until the deadline.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// How a thread should be set up for real-time work.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtConfig {
    /// SCHED_FIFO priority 1..=99; `None` leaves the thread SCHED_OTHER.
    pub fifo_priority: Option<i32>,
    /// CPUs the thread may run on; empty means no change.
    pub cpu_affinity: Vec<usize>,
    /// Lock all current and future pages in memory (process-wide).
    pub lock_memory: bool,
    /// Fail instead of warn when a step above is refused.
    pub require_rt: bool,
}

/// What [`RtConfig::apply`] achieved.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO is in effect for the calling thread.
    pub fifo: bool,
    /// The affinity mask was applied.
    pub affinity: bool,
    /// mlockall succeeded.
    pub memory_locked: bool,
}

impl RtReport {
    /// True when everything asked for was achieved.
    pub fn complete(&self, config: &RtConfig) -> bool {
        (config.fifo_priority.is_none() || self.fifo)
            && (config.cpu_affinity.is_empty() || self.affinity)
            && (!config.lock_memory || self.memory_locked)
    }
}

/// A real-time set-up step the OS refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtError {
    /// The step (`mlockall`, `sched_setscheduler`, `sched_setaffinity`).
    pub step: &'static str,
    /// `errno` text.
    pub reason: String,
}

impl fmt::Display for RtError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "real-time set-up failed at {}: {}",
            self.step, self.reason
        )
    }
}

impl std::error::Error for RtError {}

fn last_os_error(step: &'static str) -> RtError {
    RtError {
        step,
        reason: std::io::Error::last_os_error().to_string(),
    }
}

impl RtConfig {
    /// No real-time measures at all (tests, tools).
    pub fn none() -> Self {
        Self {
            fifo_priority: None,
            cpu_affinity: Vec::new(),
            lock_memory: false,
            require_rt: false,
        }
    }

    /// Applies the configuration to the calling thread. Each refused step is
    /// returned in the error list; with `require_rt` the caller must treat a
    /// non-empty list as fatal.
    pub fn apply(&self) -> (RtReport, Vec<RtError>) {
        let mut report = RtReport::default();
        let mut errors = Vec::new();
        if self.lock_memory {
            // SAFETY: plain syscall with constant flags.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
                report.memory_locked = true;
            } else {
                errors.push(last_os_error("mlockall"));
            }
        }
        if !self.cpu_affinity.is_empty() {
            // SAFETY: cpu_set_t is plain data; CPU_SET writes inside it for cpu < CPU_SETSIZE.
            unsafe {
                let mut set: libc::cpu_set_t = core::mem::zeroed();
                let mut valid = true;
                for &cpu in &self.cpu_affinity {
                    if cpu >= libc::CPU_SETSIZE as usize {
                        valid = false;
                        break;
                    }
                    libc::CPU_SET(cpu, &mut set);
                }
                if !valid {
                    errors.push(RtError {
                        step: "sched_setaffinity",
                        reason: format!("cpu index out of range in {:?}", self.cpu_affinity),
                    });
                } else if libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
                    == 0
                {
                    report.affinity = true;
                } else {
                    errors.push(last_os_error("sched_setaffinity"));
                }
            }
        }
        if let Some(priority) = self.fifo_priority {
            let param = libc::sched_param {
                sched_priority: priority,
            };
            // SAFETY: `param` is valid; pid 0 means the calling thread.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
                report.fifo = true;
            } else {
                errors.push(last_os_error("sched_setscheduler(SCHED_FIFO)"));
            }
        }
        (report, errors)
    }
}

/// Sets the nice value of the calling thread (`setpriority`); positive values
/// lower its priority for background work.
pub fn set_nice(nice: i32) -> Result<(), RtError> {
    // SAFETY: plain syscall on the calling thread (tid 0).
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } == 0 {
        Ok(())
    } else {
        Err(last_os_error("setpriority"))
    }
}

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_signal: libc::c_int) {
    // SYNC: Relaxed: async-signal-safe store of a flag polled by the loops.
    STOP_REQUESTED.store(true, Ordering::Relaxed);
}

/// Installs SIGINT and SIGTERM handlers that only set a flag, and returns
/// the flag ([`stop_requested`] reads it too). The process owns its signals
/// (iceoryx2's own handling is disabled in `shm_schemas::services::node`).
pub fn install_stop_signals() -> Result<&'static AtomicBool, RtError> {
    for (signal, name) in [
        (libc::SIGINT, "sigaction(SIGINT)"),
        (libc::SIGTERM, "sigaction(SIGTERM)"),
    ] {
        // SAFETY: the handler is async-signal-safe (one atomic store); the
        // sigaction struct is fully initialised.
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = on_stop_signal as *const () as usize;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(last_os_error(name));
        }
    }
    Ok(&STOP_REQUESTED)
}

/// Whether SIGINT / SIGTERM arrived or [`request_stop`] was called.
pub fn stop_requested() -> bool {
    // SYNC: Relaxed: a flag polled by loops; no data is published with it.
    STOP_REQUESTED.load(Ordering::Relaxed)
}

/// Asks every loop polling [`stop_requested`] to stop.
pub fn request_stop() {
    // SYNC: Relaxed, see `stop_requested`.
    STOP_REQUESTED.store(true, Ordering::Relaxed);
}

/// Timing of one cycle of a [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this cycle was scheduled for, ns.
    pub deadline_ns: u64,
    /// When the thread actually woke, ns.
    pub woke_ns: u64,
    /// Deadlines skipped before this one because the previous cycle overran.
    pub skipped: u64,
}

impl Tick {
    /// Wake-up lateness, ns.
    pub fn lateness_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.deadline_ns)
    }
}

/// An absolute-deadline periodic clock that skips missed cycles.
///
/// ```
/// use apprentice_daemon::rt::PeriodicClock;
/// let mut clock = PeriodicClock::new(1_000_000); // 1 kHz
/// let a = clock.wait();
/// let b = clock.wait();
/// assert!(b.deadline_ns > a.deadline_ns);
/// ```
#[derive(Debug, Clone)]
pub struct PeriodicClock {
    period_ns: u64,
    next_deadline_ns: u64,
}

impl PeriodicClock {
    /// A clock whose first deadline is one period from now.
    pub fn new(period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            next_deadline_ns: monotonic_ns() + period_ns,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sleeps to the next deadline. If that deadline has already passed by
    /// more than a period (an overrun), the missed deadlines are skipped and
    /// counted in [`Tick::skipped`]: the loop never runs a burst to catch up.
    ///
    /// # Real-time
    /// No allocation, no lock; blocks only in `clock_nanosleep`.
    pub fn wait(&mut self) -> Tick {
        let now = monotonic_ns();
        let mut skipped = 0;
        if now >= self.next_deadline_ns + self.period_ns {
            // Skip to the latest deadline not in the future.
            let behind = (now - self.next_deadline_ns) / self.period_ns;
            skipped = behind;
            self.next_deadline_ns += behind * self.period_ns;
        }
        let deadline_ns = self.next_deadline_ns;
        sleep_until_ns(deadline_ns);
        let woke_ns = monotonic_ns();
        self.next_deadline_ns += self.period_ns;
        Tick {
            deadline_ns,
            woke_ns,
            skipped,
        }
    }

    /// The next deadline, ns.
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_deadline_ns
    }
}

/// Wake lateness of each stamp (a [`Tick::woke_ns`] of a
/// [`PeriodicClock`] with `period_ns`, in the order given), ns, on the grid
/// whose phase is the earliest wake: a wake is never before its deadline,
/// so the earliest residue is the grid (low by that wake's own lateness).
/// The residues are taken from the first stamp's, so a grid near the
/// period's wrap is found too; lateness beyond a period aliases (a skipped
/// cycle). For readers of cycle traces (benches, plots), not for a loop.
pub fn grid_lateness_ns(stamps: &[u64], period_ns: u64) -> Vec<u64> {
    let Some(&first) = stamps.first() else {
        return Vec::new();
    };
    let p = i128::from(period_ns.max(1));
    let wrap = |d: i128| (d + p / 2).rem_euclid(p) - p / 2;
    let earliest = stamps
        .iter()
        .map(|&s| wrap(i128::from(s) - i128::from(first)))
        .min()
        .unwrap_or(0);
    let grid = i128::from(first) + earliest;
    stamps
        .iter()
        .map(|&s| (i128::from(s) - grid).rem_euclid(p) as u64)
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn grid_lateness_finds_the_grid_from_the_earliest_wake_even_across_the_wrap() {
        // Grid phase 3.9 ms on a 4 ms period; wakes 50, 150 and 20 us late;
        // the first stamp's residue (3.95 ms) is past the wrap of the next.
        let grid = 1_000_003_900_000u64;
        let stamps = [
            grid + 50_000,
            grid + 4_000_000 + 150_000,
            grid + 8_000_000 + 20_000,
        ];
        assert_eq!(
            super::grid_lateness_ns(&stamps, 4_000_000),
            [30_000, 130_000, 0]
        );
        assert!(super::grid_lateness_ns(&[], 4_000_000).is_empty());
    }

    use super::*;

    #[test]
    fn clock_skips_missed_deadlines_instead_of_catching_up() {
        let mut clock = PeriodicClock::new(1_000_000);
        let first = clock.wait();
        assert_eq!(first.skipped, 0);
        // Simulate an overrun of ~5.5 periods.
        sleep_until_ns(monotonic_ns() + 5_500_000);
        let late = clock.wait();
        assert!(late.skipped >= 4, "skipped {}", late.skipped);
        // The deadline after the skip is on the original grid.
        assert_eq!((late.deadline_ns - first.deadline_ns) % 1_000_000, 0);
        // And the cycle after it is on the grid too, one period later plus
        // whatever a stall of this host skipped: no burst of catch-up
        // cycles (no wall-clock exactness asserted).
        let next = clock.wait();
        assert_eq!(
            next.deadline_ns - late.deadline_ns,
            (next.skipped + 1) * 1_000_000
        );
    }

    #[test]
    fn sleep_until_a_past_deadline_returns_at_once() {
        let t0 = monotonic_ns();
        sleep_until_ns(t0.saturating_sub(1_000_000));
        assert!(monotonic_ns() >= t0);
    }

    #[test]
    fn empty_config_reports_complete() {
        let c = RtConfig::none();
        let (report, errors) = c.apply();
        assert!(errors.is_empty());
        assert!(report.complete(&c));
    }
}
