//! Per-service counters: what was received, written, missed and dropped.
//!
//! Missed samples are found from the payloads' `seq` (incremented by one per
//! sample by its publisher): a jump from 5 to 9 means 3 samples never
//! reached the recorder (its subscriber buffer overflowed, or the publisher
//! dropped them). Queue drops are samples the recorder received but threw
//! away because its writer fell behind.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use serde::Serialize;

use crate::catalog::{SERVICE_COUNT, Service};

/// What one sequence number says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The first sample seen.
    First,
    /// The next one in order.
    Next,
    /// `missed` samples are missing before this one.
    Gap {
        /// Samples skipped.
        missed: u64,
    },
    /// The sequence went backwards or repeated (a restarted publisher).
    Restart,
}

/// Follows one stream's `seq`.
#[derive(Debug, Clone, Copy, Default)]
pub struct SeqTracker {
    last: Option<u64>,
}

impl SeqTracker {
    /// Takes the next sample's `seq`.
    pub fn observe(&mut self, seq: u64) -> SeqEvent {
        let ev = match self.last {
            None => SeqEvent::First,
            Some(last) if seq == last.wrapping_add(1) => SeqEvent::Next,
            Some(last) if seq > last => SeqEvent::Gap {
                missed: seq - last - 1,
            },
            Some(_) => SeqEvent::Restart,
        };
        self.last = Some(seq);
        ev
    }
}

/// Counters of one service, shared by the receive and the writer threads.
#[derive(Debug, Default)]
pub struct ServiceCounters {
    /// Subscribed (the service appeared and the port was created).
    pub open: AtomicBool,
    /// Samples taken from the bus.
    pub received: AtomicU64,
    /// Samples written to the exact channel.
    pub written: AtomicU64,
    /// Samples missed on the bus (sequence gaps).
    pub bus_gaps: AtomicU64,
    /// Samples dropped because the writer queue was full.
    pub queue_drops: AtomicU64,
    /// Samples left out of their Foxglove views (malformed).
    pub invalid: AtomicU64,
    /// Sequence restarts.
    pub seq_restarts: AtomicU64,
}

/// One [`ServiceCounters`] per [`Service`].
#[derive(Debug, Default)]
pub struct Counters {
    services: [ServiceCounters; SERVICE_COUNT],
    /// The most samples the writer's queue held at once.
    queue_peak: AtomicU64,
}

impl Counters {
    /// Notes the writer's queue length after a send.
    pub fn note_queue_len(&self, len: usize) {
        // SYNC: Relaxed, see `bump`.
        self.queue_peak.fetch_max(len as u64, Ordering::Relaxed);
    }

    /// The most samples the writer's queue held at once.
    pub fn queue_peak(&self) -> u64 {
        // SYNC: Relaxed, see `bump`.
        self.queue_peak.load(Ordering::Relaxed)
    }

    /// The counters of `s`.
    pub fn of(&self, s: Service) -> &ServiceCounters {
        &self.services[s.index()]
    }

    /// Adds one to a counter.
    pub fn bump(counter: &AtomicU64, by: u64) {
        // SYNC: Relaxed: independent statistics; readers only need the
        // eventual value (the threads' join orders the final read).
        counter.fetch_add(by, Ordering::Relaxed);
    }

    /// A snapshot of the counters of `services`.
    pub fn snapshot(&self, services: &[Service]) -> Vec<ServiceStats> {
        // SYNC: Relaxed loads, see `bump`.
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        services
            .iter()
            .map(|&s| {
                let c = self.of(s);
                ServiceStats {
                    service: s.service_name(),
                    open: c.open.load(Ordering::Relaxed),
                    received: l(&c.received),
                    written: l(&c.written),
                    bus_gaps: l(&c.bus_gaps),
                    queue_drops: l(&c.queue_drops),
                    invalid: l(&c.invalid),
                    seq_restarts: l(&c.seq_restarts),
                }
            })
            .collect()
    }
}

/// The counts of one service at one instant (the `/recorder/stats`
/// message entries and the exit summary).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ServiceStats {
    /// iceoryx2 service name.
    pub service: &'static str,
    /// Whether the recorder subscribed to it.
    pub open: bool,
    /// Samples taken from the bus.
    pub received: u64,
    /// Samples written to the exact channel.
    pub written: u64,
    /// Samples missed on the bus (sequence gaps).
    pub bus_gaps: u64,
    /// Samples dropped because the writer fell behind.
    pub queue_drops: u64,
    /// Samples left out of their Foxglove views.
    pub invalid: u64,
    /// Sequence restarts.
    pub seq_restarts: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_and_restarts_are_told_apart() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(5), SeqEvent::First);
        assert_eq!(t.observe(6), SeqEvent::Next);
        assert_eq!(t.observe(10), SeqEvent::Gap { missed: 3 });
        assert_eq!(t.observe(10), SeqEvent::Restart);
        assert_eq!(t.observe(1), SeqEvent::Restart);
        assert_eq!(t.observe(2), SeqEvent::Next);
    }
}
