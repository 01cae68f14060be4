//! Loop statistics: lateness and compute-time histograms (non-RT side).
//!
//! The RT thread only pushes raw per-cycle figures into a bounded lock-free
//! queue; the histograms live in the non-RT thread that drains it.

use hdrhistogram::Histogram;
use shm_schemas::LatencySummary;

/// Histogram of durations in ns, 1 ns .. 10 s, 3 significant figures.
pub struct LatencyHistogram {
    hist: Histogram<u64>,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram (allocates its buckets once).
    pub fn new() -> Self {
        Self {
            // 1 ns .. 10 s at 3 significant figures: fixed bounds, never resizes.
            hist: Histogram::new_with_bounds(1, 10_000_000_000, 3)
                .expect("constant histogram bounds are valid"),
        }
    }

    /// Records one value (clamped into range).
    pub fn record(&mut self, ns: u64) {
        let _ = self.hist.record(ns.clamp(1, 10_000_000_000));
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Value at quantile `q` (0..=1), ns.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.hist.is_empty() {
            0
        } else {
            self.hist.value_at_quantile(q)
        }
    }

    /// p50 / p99 / p99.9 / max.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            p50_ns: self.quantile_ns(0.5),
            p99_ns: self.quantile_ns(0.99),
            p999_ns: self.quantile_ns(0.999),
            max_ns: if self.hist.is_empty() {
                0
            } else {
                self.hist.max()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = LatencyHistogram::new();
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let s = h.summary();
        // 3 significant figures: within 0.1 %.
        assert!((s.p50_ns as f64 - 500_000.0).abs() <= 500.0, "{s:?}");
        assert!((s.p99_ns as f64 - 990_000.0).abs() <= 1000.0, "{s:?}");
        assert!((s.max_ns as f64 - 1_000_000.0).abs() <= 1000.0, "{s:?}");
        assert_eq!(LatencyHistogram::new().summary(), LatencySummary::default());
    }
}
