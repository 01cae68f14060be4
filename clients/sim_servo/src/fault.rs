//! Fault injection on the published joint state (test runs only).
//!
//! The servo pushes its state into a [`FaultInjector`] every dynamics step
//! and asks it for the sample to publish at the publish rate. The injector can
//!
//! - delay the state by a fixed latency (a delay line preallocated for the
//!   latency at the push rate). A delayed sample keeps the `stamp_ns` of its
//!   measurement, so a receiver sees its true age;
//! - add seeded Gaussian noise to the published `q_rad` (the dynamics are not
//!   affected);
//! - drop every Nth sample (its `seq` is used up, so receivers see the gap);
//! - freeze: publish nothing after a given time since the first push.
//!
//! Every published sample carries
//! [`joint_state_flags::FAULT_INJECTION_ACTIVE`] when any fault is configured.

use shm_schemas::{JointState, joint_state_flags};

/// Which faults to inject. [`FaultConfig::default`] injects none.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaultConfig {
    /// Extra latency of the published state, ns (0: none).
    pub latency_ns: u64,
    /// Standard deviation of the Gaussian noise on published `q_rad`, rad
    /// (0: none).
    pub noise_std_rad: f64,
    /// Drop every Nth published sample (0: none; 1 would drop all and is
    /// refused).
    pub drop_every: u32,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Stop publishing this long after the first sample, ns.
    pub freeze_after_ns: Option<u64>,
}

impl FaultConfig {
    /// True when any fault is configured.
    pub fn active(&self) -> bool {
        self.latency_ns > 0
            || self.noise_std_rad > 0.0
            || self.drop_every > 0
            || self.freeze_after_ns.is_some()
    }
}

/// A fault configuration [`FaultInjector::new`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FaultConfigError {
    /// The noise standard deviation is negative or not finite.
    #[error("fault noise must be a finite value >= 0 rad, got {0}")]
    BadNoise(f64),
    /// `drop_every` = 1 would drop every sample.
    #[error("fault drop-every must be 0 (off) or >= 2, got 1 (use freeze to stop publishing)")]
    DropAll,
    /// The push period is 0.
    #[error("sample period must be > 0 ns")]
    ZeroPeriod,
    /// The delay line would be unreasonably long.
    #[error("fault latency {latency_ns} ns is above the maximum of {max_ns} ns")]
    LatencyTooLong {
        /// The latency asked for, ns.
        latency_ns: u64,
        /// The maximum, ns.
        max_ns: u64,
    },
}

/// Longest supported injected latency, ns (10 s).
pub const MAX_LATENCY_NS: u64 = 10_000_000_000;

/// What [`FaultInjector::emit`] decided.
// The sample travels by value: boxing it would allocate on the real-time path.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Emission {
    /// Publish this sample (its `seq` is set).
    Publish(JointState),
    /// This sample is dropped (its `seq` was used up).
    Dropped,
    /// The freeze time has passed: publish nothing.
    Frozen,
    /// No sample is old enough yet for the injected latency.
    Empty,
}

/// A seeded Gaussian generator: SplitMix64 and the Box-Muller transform.
/// Deterministic for a seed on every platform.
#[derive(Debug, Clone)]
pub struct GaussianNoise {
    state: u64,
    spare: Option<f64>,
}

impl GaussianNoise {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed,
            spare: None,
        }
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn next_unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal sample.
    ///
    /// # Real-time
    /// No allocation, no lock, no system call.
    pub fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let r = (-2.0 * self.next_unit().ln()).sqrt();
        let theta = core::f64::consts::TAU * self.next_unit();
        self.spare = Some(r * theta.sin());
        r * theta.cos()
    }
}

/// The delay line and the fault state; all storage is allocated in
/// [`FaultInjector::new`].
#[derive(Debug, Clone)]
pub struct FaultInjector {
    config: FaultConfig,
    ring: Vec<JointState>,
    /// Index of the next write.
    head: usize,
    len: usize,
    noise: GaussianNoise,
    /// Emissions that picked a sample (published or dropped).
    emitted: u64,
    seq: u64,
    first_push_ns: Option<u64>,
}

impl FaultInjector {
    /// An injector for samples pushed every `push_period_ns`.
    pub fn new(config: FaultConfig, push_period_ns: u64) -> Result<Self, FaultConfigError> {
        if !config.noise_std_rad.is_finite() || config.noise_std_rad < 0.0 {
            return Err(FaultConfigError::BadNoise(config.noise_std_rad));
        }
        if config.drop_every == 1 {
            return Err(FaultConfigError::DropAll);
        }
        if push_period_ns == 0 {
            return Err(FaultConfigError::ZeroPeriod);
        }
        if config.latency_ns > MAX_LATENCY_NS {
            return Err(FaultConfigError::LatencyTooLong {
                latency_ns: config.latency_ns,
                max_ns: MAX_LATENCY_NS,
            });
        }
        // Enough history for the latency plus jitter of the push times.
        let capacity = (config.latency_ns / push_period_ns) as usize + 4;
        Ok(Self {
            config,
            ring: vec![JointState::default(); capacity],
            head: 0,
            len: 0,
            noise: GaussianNoise::new(config.seed),
            emitted: 0,
            seq: 0,
            first_push_ns: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FaultConfig {
        &self.config
    }

    /// Records the state measured at `sample.stamp_ns`.
    ///
    /// # Real-time
    /// No allocation, no lock, no system call.
    pub fn push(&mut self, sample: JointState) {
        if self.first_push_ns.is_none() {
            self.first_push_ns = Some(sample.stamp_ns);
        }
        let cap = self.ring.len();
        self.ring[self.head] = sample;
        self.head = (self.head + 1) % cap;
        self.len = (self.len + 1).min(cap);
    }

    /// The sample to publish at `now_ns`: the newest one at least the
    /// injected latency old, with noise, drops and freeze applied.
    ///
    /// # Real-time
    /// No allocation, no lock, no system call.
    pub fn emit(&mut self, now_ns: u64) -> Emission {
        let Some(first) = self.first_push_ns else {
            return Emission::Empty;
        };
        if let Some(freeze) = self.config.freeze_after_ns
            && now_ns.saturating_sub(first) >= freeze
        {
            return Emission::Frozen;
        }
        let cap = self.ring.len();
        let mut picked = None;
        for k in 1..=self.len {
            let s = &self.ring[(self.head + cap - k) % cap];
            if s.stamp_ns.saturating_add(self.config.latency_ns) <= now_ns {
                picked = Some(*s);
                break;
            }
        }
        let Some(mut s) = picked else {
            return Emission::Empty;
        };
        self.emitted += 1;
        self.seq += 1;
        if self.config.drop_every > 0
            && self
                .emitted
                .is_multiple_of(u64::from(self.config.drop_every))
        {
            return Emission::Dropped;
        }
        s.seq = self.seq;
        if self.config.noise_std_rad > 0.0 {
            let n = (s.joint_count as usize).min(s.q_rad.len());
            for q in &mut s.q_rad[..n] {
                *q += self.config.noise_std_rad * self.noise.sample();
            }
        }
        if self.config.active() {
            s.status_flags |= joint_state_flags::FAULT_INJECTION_ACTIVE;
        }
        Emission::Publish(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn sample(stamp_ns: u64, q0: f64) -> JointState {
        let mut s = JointState {
            stamp_ns,
            joint_count: 2,
            ..JointState::default()
        };
        s.q_rad[0] = q0;
        s.q_rad[1] = -q0;
        s
    }

    /// Pushes at 1 kHz and emits every 4th step, as the servo loop does.
    fn run(inj: &mut FaultInjector, steps: u64) -> Vec<(u64, Emission)> {
        let mut out = Vec::new();
        for k in 1..=steps {
            let now = k * MS;
            inj.push(sample(now, k as f64));
            if k % 4 == 0 {
                out.push((now, inj.emit(now)));
            }
        }
        out
    }

    fn published(out: &[(u64, Emission)]) -> Vec<JointState> {
        out.iter()
            .filter_map(|(_, e)| match e {
                Emission::Publish(s) => Some(*s),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn without_faults_the_newest_state_passes_unchanged_and_unflagged() {
        let mut inj = FaultInjector::new(FaultConfig::default(), MS).unwrap();
        assert_eq!(inj.emit(0), Emission::Empty);
        let out = run(&mut inj, 40);
        let p = published(&out);
        assert_eq!(p.len(), 10);
        for (i, (s, (now, _))) in p.iter().zip(&out).enumerate() {
            assert_eq!(s.stamp_ns, *now);
            assert_eq!(s.seq, i as u64 + 1);
            assert_eq!(s.q_rad[0], (*now / MS) as f64);
            assert_eq!(
                s.status_flags & joint_state_flags::FAULT_INJECTION_ACTIVE,
                0
            );
        }
    }

    #[test]
    fn every_nth_sample_is_dropped_and_its_seq_is_skipped() {
        let config = FaultConfig {
            drop_every: 3,
            ..FaultConfig::default()
        };
        let mut inj = FaultInjector::new(config, MS).unwrap();
        let out = run(&mut inj, 120);
        let dropped: Vec<usize> = out
            .iter()
            .enumerate()
            .filter(|(_, (_, e))| *e == Emission::Dropped)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(dropped, (0..30).filter(|i| i % 3 == 2).collect::<Vec<_>>());
        let seqs: Vec<u64> = published(&out).iter().map(|s| s.seq).collect();
        assert_eq!(seqs, (1..=30).filter(|s| s % 3 != 0).collect::<Vec<_>>());
        assert!(
            published(&out)
                .iter()
                .all(|s| s.status_flags & joint_state_flags::FAULT_INJECTION_ACTIVE != 0)
        );
    }

    #[test]
    fn latency_publishes_the_state_measured_that_long_ago_with_its_own_stamp() {
        let config = FaultConfig {
            latency_ns: 10 * MS,
            ..FaultConfig::default()
        };
        let mut inj = FaultInjector::new(config, MS).unwrap();
        let out = run(&mut inj, 200);
        // Nothing is old enough for the first 10 ms.
        assert_eq!(out[0].1, Emission::Empty);
        assert_eq!(out[1].1, Emission::Empty);
        for (now, e) in &out[3..] {
            let Emission::Publish(s) = e else {
                panic!("{e:?} at {now}")
            };
            assert_eq!(s.stamp_ns, now - 10 * MS);
            assert_eq!(s.q_rad[0], ((now - 10 * MS) / MS) as f64);
        }
    }

    #[test]
    fn noise_is_gaussian_with_the_given_std_and_reproducible_for_a_seed() {
        let config = |seed| FaultConfig {
            noise_std_rad: 0.01,
            seed,
            ..FaultConfig::default()
        };
        let noise_of = |seed| {
            let mut inj = FaultInjector::new(config(seed), MS).unwrap();
            published(&run(&mut inj, 80_000))
                .iter()
                .map(|s| s.q_rad[0] - (s.stamp_ns / MS) as f64)
                .collect::<Vec<f64>>()
        };
        let a = noise_of(42);
        assert_eq!(a, noise_of(42));
        assert_ne!(a, noise_of(43));
        let n = a.len() as f64;
        let mean = a.iter().sum::<f64>() / n;
        let std = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(mean.abs() < 0.0005, "mean {mean}");
        assert!((std - 0.01).abs() < 0.0005, "std {std}");
        // Unused joint slots stay zero.
        let mut inj = FaultInjector::new(config(1), MS).unwrap();
        assert!(
            published(&run(&mut inj, 40))
                .iter()
                .all(|s| s.q_rad[2] == 0.0)
        );
    }

    #[test]
    fn freeze_stops_publishing_after_the_given_time() {
        let config = FaultConfig {
            freeze_after_ns: Some(100 * MS),
            ..FaultConfig::default()
        };
        let mut inj = FaultInjector::new(config, MS).unwrap();
        let out = run(&mut inj, 400);
        for (now, e) in out {
            // The first push was at 1 ms.
            if now - MS >= 100 * MS {
                assert_eq!(e, Emission::Frozen, "at {now}");
            } else {
                assert!(matches!(e, Emission::Publish(_)), "at {now}");
            }
        }
    }

    #[test]
    fn impossible_fault_settings_are_refused() {
        let c = |f: fn(&mut FaultConfig)| {
            let mut c = FaultConfig::default();
            f(&mut c);
            FaultInjector::new(c, MS).map(|_| ())
        };
        assert_eq!(c(|c| c.drop_every = 1), Err(FaultConfigError::DropAll));
        assert_eq!(
            c(|c| c.noise_std_rad = -1.0),
            Err(FaultConfigError::BadNoise(-1.0))
        );
        assert!(c(|c| c.latency_ns = MAX_LATENCY_NS + 1).is_err());
        assert!(FaultInjector::new(FaultConfig::default(), 0).is_err());
    }
}
