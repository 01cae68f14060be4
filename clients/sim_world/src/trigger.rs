//! The camera's trigger: when to expose so that the frame is there just
//! before a task cycle of the daemon.
//!
//! A free-running camera at 30 Hz against the daemon's 50 Hz task loop
//! hands every frame to the next task cycle after a wait spread evenly over
//! 0 to 20 ms (`bench e2e`: half of the camera-to-command latency). A real
//! cell wires a trigger line from the controller's clock to the camera;
//! here the nearest thing on the bus is the task thread's cycle trace
//! (`apprentice/trace/task`), whose stamp is the instant each task cycle
//! woke. [`CycleLock`] learns the task grid from those stamps and places
//! each exposure `lead` before a task cycle, one frame every `k` cycles,
//! `k` = camera period / task period (an integer, else no lock).
//!
//! - Period: the median of the last [`DIFFS`] stamp differences of
//!   consecutive cycles (seq + 1), divided into the camera's period and
//!   rounded to the integer `k`; the task period is then the camera's
//!   period / `k`, exactly. A ratio more than 0.15 from an integer (30 Hz
//!   against 50 Hz: 1.67) cannot lock: the camera runs free.
//! - Phase: a wake is never before its deadline, so the earliest residual
//!   of the stamps on the grid is the grid: an earlier stamp moves the
//!   phase to it at once, a later one pulls it by 1/[`CREEP`] of the gap
//!   (so a grid that moved later is found again).
//! - Lost: no stamp for [`LOST_PERIODS`] camera periods, or `seq` going
//!   back (a new daemon), forgets the grid; the camera runs free until it
//!   is learned again.
//!
//! Pure: no IPC, no OS, no allocation.

/// Stamp differences the period estimate takes the median of.
pub const DIFFS: usize = 15;

/// A stamp later than the grid pulls the phase by 1/`CREEP` of the gap.
pub const CREEP: i128 = 64;

/// Camera periods without a task stamp before the lock is dropped.
pub const LOST_PERIODS: u64 = 3;

/// Largest distance of camera period / task period from an integer that
/// still locks.
pub const MAX_RATIO_ERROR: f64 = 0.15;

/// What the lock knows of the task grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LockState {
    /// Too few stamps yet (or none since the lock was lost).
    Learning,
    /// The camera's period is `k` task periods.
    Locked {
        /// The task period, ns.
        task_period_ns: u64,
        /// Task cycles per frame.
        k: u64,
    },
    /// The camera's period is no whole number of task periods.
    Incompatible {
        /// Camera period / the median task period.
        ratio: f64,
    },
}

/// Learns the task grid from cycle stamps; see the module doc.
#[derive(Debug, Clone)]
pub struct CycleLock {
    camera_period_ns: u64,
    lead_ns: u64,
    diffs: [u64; DIFFS],
    diff_count: usize,
    last: Option<(u64, u64)>,
    last_heard_ns: u64,
    /// A task wake instant on the grid (the earliest seen), ns.
    phase_ns: u64,
    state: LockState,
    /// The task wake the last exposure preceded.
    last_target_ns: Option<u64>,
}

impl CycleLock {
    /// A lock for a camera of `camera_period_ns` that exposes `lead_ns`
    /// before a task cycle (both > 0).
    pub fn new(camera_period_ns: u64, lead_ns: u64) -> Self {
        Self {
            camera_period_ns: camera_period_ns.max(1),
            lead_ns,
            diffs: [0; DIFFS],
            diff_count: 0,
            last: None,
            last_heard_ns: 0,
            phase_ns: 0,
            state: LockState::Learning,
            last_target_ns: None,
        }
    }

    /// What the lock knows.
    pub fn state(&self) -> LockState {
        self.state
    }

    /// A task cycle woke at `stamp_ns` (its `seq`), heard at `now_ns`.
    pub fn on_task_cycle(&mut self, stamp_ns: u64, seq: u64, now_ns: u64) {
        self.expire(now_ns);
        self.last_heard_ns = now_ns;
        if let Some((s0, q0)) = self.last
            && (seq <= q0 || stamp_ns < s0)
        {
            // A new daemon (seq restarts) or a stamp out of order.
            self.forget();
        }
        if let Some((s0, q0)) = self.last
            && seq == q0 + 1
        {
            self.diffs[self.diff_count % DIFFS] = stamp_ns - s0;
            self.diff_count += 1;
        }
        self.last = Some((stamp_ns, seq));
        match self.state {
            LockState::Locked { task_period_ns, .. } => {
                let d = wrap(stamp_ns as i128 - self.phase_ns as i128, task_period_ns);
                if d < 0 {
                    self.phase_ns = stamp_ns;
                } else {
                    self.phase_ns += (d / CREEP) as u64;
                }
            }
            LockState::Learning | LockState::Incompatible { .. } => {
                if self.diff_count >= DIFFS {
                    self.learn_period(stamp_ns);
                }
            }
        }
    }

    fn learn_period(&mut self, stamp_ns: u64) {
        let mut d = self.diffs;
        d.sort_unstable();
        let median = d[DIFFS / 2].max(1);
        let ratio = self.camera_period_ns as f64 / median as f64;
        let k = ratio.round();
        if k < 1.0 || (ratio - k).abs() > MAX_RATIO_ERROR {
            self.state = LockState::Incompatible { ratio };
            return;
        }
        let k = k as u64;
        self.state = LockState::Locked {
            task_period_ns: self.camera_period_ns / k,
            k,
        };
        self.phase_ns = stamp_ns;
    }

    fn forget(&mut self) {
        self.diff_count = 0;
        self.last = None;
        self.state = LockState::Learning;
        self.last_target_ns = None;
    }

    /// Drops the lock when the stamps stopped.
    fn expire(&mut self, now_ns: u64) {
        if self.last.is_some()
            && now_ns.saturating_sub(self.last_heard_ns) > LOST_PERIODS * self.camera_period_ns
        {
            self.forget();
        }
    }

    /// When the camera should next wake to expose (ns), after `now_ns`:
    /// `lead` before a task cycle, one camera period after the last
    /// exposure's cycle (the first cycle after `now + lead` when that one
    /// has passed). `None` when not locked: the caller runs free.
    pub fn next_wake(&mut self, now_ns: u64) -> Option<u64> {
        self.expire(now_ns);
        let LockState::Locked { task_period_ns, .. } = self.state else {
            return None;
        };
        let p = task_period_ns as i128;
        let want = match self.last_target_ns {
            Some(t) => t as i128 + self.camera_period_ns as i128,
            None => now_ns as i128 + self.lead_ns as i128 + p,
        };
        // Snap to the grid, then past now + lead.
        let phase = self.phase_ns as i128;
        let mut target = phase + ((want - phase) as f64 / p as f64).round() as i128 * p;
        while target - (self.lead_ns as i128) <= now_ns as i128 {
            target += p;
        }
        let target = u64::try_from(target).ok()?;
        self.last_target_ns = Some(target);
        Some(target - self.lead_ns)
    }
}

/// `d` wrapped into `[-p/2, p/2)`.
fn wrap(d: i128, p: u64) -> i128 {
    let p = p.max(1) as i128;
    (d + p / 2).rem_euclid(p) - p / 2
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// Feeds a 50 Hz grid at `phase` with wake-up lateness `late(i)`.
    fn feed(lock: &mut CycleLock, phase: u64, from: u64, to: u64, late: impl Fn(u64) -> u64) {
        for i in from..to {
            let s = phase + i * 20 * MS + late(i);
            lock.on_task_cycle(s, i + 1, s + 50_000);
        }
    }

    #[test]
    fn a_25_hz_camera_exposes_lead_before_every_other_50_hz_cycle() {
        let mut lock = CycleLock::new(40 * MS, 2 * MS);
        let phase = 7 * MS + 123_456;
        // Lateness 30-250 us, never early.
        let late = |i: u64| 30_000 + (i * 7919 % 220) * 1000;
        feed(&mut lock, phase, 0, 40, late);
        assert_eq!(
            lock.state(),
            LockState::Locked {
                task_period_ns: 20 * MS,
                k: 2
            }
        );
        let mut now = phase + 39 * 20 * MS + 300_000;
        let mut fed = 40;
        let mut wakes: Vec<u64> = Vec::new();
        for j in 0..10 {
            let w = lock.next_wake(now).unwrap();
            assert!(w > now);
            // On the grid to within the lateness the phase has crept by
            // (at most the 250 us of the latest wakes), 2 ms ahead, 40 ms
            // apart.
            let off = (w + 2 * MS - phase) % (20 * MS);
            assert!(off <= 250_000, "exposure {j}: {off} ns off the grid");
            if let Some(prev) = wakes.last() {
                let gap = (w - prev) as i64 - (40 * MS) as i64;
                assert!(
                    gap.abs() <= 250_000,
                    "exposure {j}: {gap} ns from 40 ms after the last"
                );
            }
            wakes.push(w);
            // The task cycles up to the one this frame precedes, then the
            // render (1 ms).
            let upto = (w + 2 * MS - phase) / (20 * MS) + 1;
            feed(&mut lock, phase, fed, upto, late);
            fed = upto;
            now = w + MS;
        }
    }

    #[test]
    fn a_30_hz_camera_cannot_lock_to_50_hz_and_runs_free() {
        let mut lock = CycleLock::new(33_333_333, 2 * MS);
        feed(&mut lock, 0, 0, 40, |_| 40_000);
        assert!(
            matches!(lock.state(), LockState::Incompatible { ratio } if (ratio - 1.6667).abs() < 0.01)
        );
        assert_eq!(lock.next_wake(41 * 20 * MS), None);
    }

    #[test]
    fn silence_or_a_restarted_daemon_drops_the_lock_and_it_is_learned_again() {
        let mut lock = CycleLock::new(20 * MS, 2 * MS);
        feed(&mut lock, 0, 0, 20, |_| 50_000);
        assert!(matches!(lock.state(), LockState::Locked { k: 1, .. }));
        // 3 camera periods without a stamp: free.
        assert!(lock.next_wake(19 * 20 * MS + 61 * MS).is_none());
        assert_eq!(lock.state(), LockState::Learning);
        // A new daemon, its grid 5 ms later, seq from 1 again.
        let phase = 1000 * MS + 5 * MS;
        for i in 0..20u64 {
            let s = phase + i * 20 * MS + 50_000;
            lock.on_task_cycle(s, i + 1, s + 10_000);
        }
        let w = lock.next_wake(phase + 19 * 20 * MS + 60_000).unwrap();
        assert_eq!((w + 2 * MS - phase) % (20 * MS), 50_000);
    }

    #[test]
    fn a_late_start_exposes_before_the_next_cycle_it_can_still_meet() {
        let mut lock = CycleLock::new(20 * MS, 2 * MS);
        feed(&mut lock, 0, 0, 20, |_| 0);
        let _ = lock.next_wake(19 * 20 * MS + 100);
        // The camera overslept by 50 ms: the next wake is after now.
        let now = 19 * 20 * MS + 50 * MS;
        let w = lock.next_wake(now).unwrap();
        assert!(w > now && w - now <= 20 * MS, "wake {w}, now {now}");
        assert_eq!((w + 2 * MS) % (20 * MS), 0);
    }

    #[test]
    fn wrap_is_centred() {
        assert_eq!(wrap(-1, 20), -1);
        assert_eq!(wrap(9, 20), 9);
        assert_eq!(wrap(10, 20), -10);
        assert_eq!(wrap(41, 20), 1);
    }
}
