//! Warnings from real-time loops: the loop pushes small `Copy` events into a
//! bounded lock-free queue (dropping and counting when full); a non-RT
//! reporter drains it and logs each kind at most once per interval, with the
//! number held back in between.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;

/// An event a loop reports; `kind()` selects its rate-limit slot.
pub trait LoopEvent: Copy + Send {
    /// Number of kinds (`kind()` is below it).
    const KINDS: usize;
    /// This event's kind.
    fn kind(&self) -> usize;
}

/// The loop's end of the reporting channel.
pub struct EventQueue<E> {
    queue: Arc<ArrayQueue<E>>,
    lost: Arc<AtomicU64>,
}

impl<E> Clone for EventQueue<E> {
    fn clone(&self) -> Self {
        Self {
            queue: self.queue.clone(),
            lost: self.lost.clone(),
        }
    }
}

impl<E: LoopEvent> EventQueue<E> {
    /// A queue of `capacity` events (allocates; before the loop).
    pub fn new(capacity: usize) -> Self {
        Self {
            queue: Arc::new(ArrayQueue::new(capacity.max(1))),
            lost: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Reports an event; drops and counts it when the queue is full.
    ///
    /// # Real-time
    /// Lock-free, no allocation.
    pub fn emit(&self, event: E) {
        if self.queue.push(event).is_err() {
            // SYNC: Relaxed: a statistic.
            self.lost.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Drains the queue every 50 ms until `done`, calling `log(event, held
    /// back since the last log of this kind)` at most once per kind and
    /// `interval`. Runs on a non-RT thread.
    pub fn report(&self, done: &AtomicBool, interval: Duration, mut log: impl FnMut(E, u64)) {
        let mut last_log: Vec<Option<Instant>> = vec![None; E::KINDS];
        let mut held_back = vec![0u64; E::KINDS];
        let mut lost_seen = 0;
        // SYNC: Relaxed: `done` carries no data.
        while !done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(50));
            while let Some(event) = self.queue.pop() {
                let k = event.kind().min(E::KINDS - 1);
                let now = Instant::now();
                if last_log[k].is_some_and(|t| now.duration_since(t) < interval) {
                    held_back[k] += 1;
                    continue;
                }
                last_log[k] = Some(now);
                log(event, std::mem::take(&mut held_back[k]));
            }
            // SYNC: Relaxed: a statistic.
            let lost = self.lost.load(Ordering::Relaxed);
            if lost != lost_seen {
                tracing::warn!("{} loop event(s) lost (queue full)", lost - lost_seen);
                lost_seen = lost;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Ev {
        A(u32),
        B,
    }

    impl LoopEvent for Ev {
        const KINDS: usize = 2;
        fn kind(&self) -> usize {
            match self {
                Ev::A(_) => 0,
                Ev::B => 1,
            }
        }
    }

    #[test]
    fn each_kind_is_logged_once_per_interval_with_the_count_held_back() {
        let q = EventQueue::new(16);
        for i in 0..5 {
            q.emit(Ev::A(i));
        }
        q.emit(Ev::B);
        let done = Arc::new(AtomicBool::new(false));
        let logged = std::thread::scope(|s| {
            let h = s.spawn(|| {
                let mut logged = Vec::new();
                q.report(&done, Duration::from_secs(60), |e, n| logged.push((e, n)));
                logged
            });
            // Waits on the drained queue, not on the clock.
            let drained = || {
                let t0 = Instant::now();
                while !q.queue.is_empty() && t0.elapsed() < Duration::from_secs(10) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                assert!(q.queue.is_empty(), "the reporter never drained the queue");
            };
            drained();
            q.emit(Ev::A(9));
            drained();
            done.store(true, Ordering::Relaxed);
            h.join().unwrap()
        });
        // One A and one B logged; the other five A events were held back.
        assert_eq!(logged, vec![(Ev::A(0), 0), (Ev::B, 0)]);
    }

    #[test]
    fn a_full_queue_drops_instead_of_blocking() {
        let q = EventQueue::new(2);
        for _ in 0..5 {
            q.emit(Ev::B);
        }
        assert_eq!(q.lost.load(Ordering::Relaxed), 3);
    }
}
