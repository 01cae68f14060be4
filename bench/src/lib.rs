//! Shared helpers of the Apprentice benchmarks.
//!
//! Every benchmark binary of this crate measures a figure *and* a baseline in
//! the same run (a Unix socket, a bare `clock_nanosleep` thread), prints
//! human-readable lines and ends with exactly one JSON line of figures on
//! stdout, with units in the key names (`_us`, `_ns`). This module holds what
//! they share: host description, percentile summaries, the JSON assembly and
//! the real-time set-up of a bench thread.
//!
//! ```
//! use apprentice_bench::{Figures, LatencyRecorder};
//! let mut r = LatencyRecorder::new();
//! for ns in [1_000, 2_000, 3_000] {
//!     r.record_ns(ns);
//! }
//! let mut f = Figures::new("example");
//! f.latency("rtt", &r.summary());
//! assert!(f.to_json_line().starts_with("{\"bench\":\"example\""));
//! ```
#![warn(missing_docs)]

use std::ffi::CStr;

pub mod link_rtt;
pub mod links;
pub mod procs;

use apprentice_daemon::rt::RtConfig;
use hdrhistogram::Histogram;
use serde_json::{Map, Value, json};

/// Largest value a [`LatencyRecorder`] keeps apart from the others, ns (60 s).
const MAX_RECORDABLE_NS: u64 = 60_000_000_000;

/// Histogram of durations in ns (1 ns .. 60 s, 3 significant figures).
pub struct LatencyRecorder {
    hist: Histogram<u64>,
}

impl Default for LatencyRecorder {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyRecorder {
    /// An empty recorder (allocates its buckets once; recording never grows it).
    pub fn new() -> Self {
        Self {
            hist: Histogram::new_with_bounds(1, MAX_RECORDABLE_NS, 3)
                .expect("constant histogram bounds are valid"),
        }
    }

    /// Records one duration, ns (clamped into 1 ns .. 60 s).
    pub fn record_ns(&mut self, ns: u64) {
        // Cannot fail: the value is clamped into the bounds.
        let _ = self.hist.record(ns.clamp(1, MAX_RECORDABLE_NS));
    }

    /// Number of recorded values.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// p50 / p99 / p99.9 / max and the count.
    pub fn summary(&self) -> Summary {
        if self.hist.is_empty() {
            return Summary::default();
        }
        Summary {
            count: self.hist.len(),
            p50_ns: self.hist.value_at_quantile(0.5),
            p99_ns: self.hist.value_at_quantile(0.99),
            p999_ns: self.hist.value_at_quantile(0.999),
            max_ns: self.hist.max(),
        }
    }
}

/// Percentiles of one latency figure, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    /// Number of samples.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

fn us(ns: u64) -> f64 {
    // ns resolution: three decimals of µs.
    ns as f64 / 1e3
}

impl Summary {
    /// One human-readable line: `name: p50 .. max (n samples)` in µs.
    pub fn line(&self, name: &str) -> String {
        format!(
            "{name:<28} p50 {:>9.3} us  p99 {:>9.3} us  p99.9 {:>9.3} us  max {:>10.3} us  (n = {})",
            us(self.p50_ns),
            us(self.p99_ns),
            us(self.p999_ns),
            us(self.max_ns),
            self.count
        )
    }
}

/// `a / b`, rounded to 3 decimals; `None` (JSON null) when `b` is 0.
pub fn ratio(a: u64, b: u64) -> Option<f64> {
    (b > 0).then(|| (a as f64 / b as f64 * 1e3).round() / 1e3)
}

/// Moments of raw samples next to their percentiles, for figures that
/// report mean and standard deviation (the paper's Table 1 gives mean,
/// std, min, max). Mean, std, min and max are exact; the percentiles are
/// the [`LatencyRecorder`]'s (hdrhistogram, 3 significant figures), the
/// one percentile implementation of the workspace.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SampleStats {
    /// Number of samples.
    pub count: usize,
    /// Arithmetic mean, ns.
    pub mean_ns: f64,
    /// Sample standard deviation (n - 1 in the denominator), ns; 0 for one sample.
    pub std_ns: f64,
    /// Smallest sample, ns.
    pub min_ns: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Largest sample, ns.
    pub max_ns: u64,
}

impl SampleStats {
    /// Statistics of `samples_ns` (sorts a copy; not for RT code). All zero
    /// when empty.
    pub fn of(samples_ns: &[u64]) -> Self {
        let n = samples_ns.len();
        if n == 0 {
            return Self::default();
        }
        let mean = samples_ns.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = if n > 1 {
            samples_ns
                .iter()
                .map(|&v| (v as f64 - mean).powi(2))
                .sum::<f64>()
                / (n - 1) as f64
        } else {
            0.0
        };
        let mut recorder = LatencyRecorder::new();
        for &v in samples_ns {
            recorder.record_ns(v);
        }
        let p = recorder.summary();
        Self {
            count: n,
            mean_ns: mean,
            std_ns: var.sqrt(),
            min_ns: samples_ns.iter().copied().min().unwrap_or(0),
            p50_ns: p.p50_ns,
            p99_ns: p.p99_ns,
            p999_ns: p.p999_ns,
            max_ns: samples_ns.iter().copied().max().unwrap_or(0),
        }
    }

    /// One human-readable line in µs.
    pub fn line(&self, name: &str) -> String {
        format!(
            "{name:<28} mean {:>9.1} std {:>9.1} min {:>8.1} p50 {:>8.1} p99 {:>9.1} p99.9 {:>9.1} max {:>9.1} us (n = {})",
            self.mean_ns / 1e3,
            self.std_ns / 1e3,
            us(self.min_ns),
            us(self.p50_ns),
            us(self.p99_ns),
            us(self.p999_ns),
            us(self.max_ns),
            self.count
        )
    }
}

fn us_f(ns: f64) -> f64 {
    (ns * 1e3).round() / 1e6
}

/// The figures of one bench run, assembled into the final JSON line.
pub struct Figures {
    map: Map<String, Value>,
}

impl Figures {
    /// Starts the JSON object with `"bench": name`.
    pub fn new(bench: &str) -> Self {
        let mut map = Map::new();
        map.insert("bench".into(), json!(bench));
        Self { map }
    }

    /// Sets `key` to `value`.
    pub fn set(&mut self, key: &str, value: impl Into<Value>) {
        self.map.insert(key.to_owned(), value.into());
    }

    /// Adds `{prefix}_p50_us`, `_p99_us`, `_p999_us`, `_max_us` and
    /// `{prefix}_samples`.
    pub fn latency(&mut self, prefix: &str, s: &Summary) {
        self.set(&format!("{prefix}_p50_us"), us(s.p50_ns));
        self.set(&format!("{prefix}_p99_us"), us(s.p99_ns));
        self.set(&format!("{prefix}_p999_us"), us(s.p999_ns));
        self.set(&format!("{prefix}_max_us"), us(s.max_ns));
        self.set(&format!("{prefix}_samples"), s.count);
    }

    /// Adds `{prefix}_mean_us`, `_std_us`, `_min_us`, `_p50_us`, `_p99_us`,
    /// `_p999_us`, `_max_us` and `{prefix}_samples`.
    pub fn stats(&mut self, prefix: &str, s: &SampleStats) {
        self.set(&format!("{prefix}_mean_us"), us_f(s.mean_ns));
        self.set(&format!("{prefix}_std_us"), us_f(s.std_ns));
        self.set(&format!("{prefix}_min_us"), us(s.min_ns));
        self.set(&format!("{prefix}_p50_us"), us(s.p50_ns));
        self.set(&format!("{prefix}_p99_us"), us(s.p99_ns));
        self.set(&format!("{prefix}_p999_us"), us(s.p999_ns));
        self.set(&format!("{prefix}_max_us"), us(s.max_ns));
        self.set(&format!("{prefix}_samples"), s.count);
    }

    /// Adds `"host"`: see [`host_info`].
    pub fn host(&mut self) {
        self.set("host", host_info());
    }

    /// The object as one line of JSON.
    pub fn to_json_line(&self) -> String {
        Value::Object(self.map.clone()).to_string()
    }
}

/// Prints human-readable lines unless the bench runs with `--json`.
#[derive(Debug, Clone, Copy)]
pub struct Out {
    /// Only the final JSON line goes to stdout.
    pub json_only: bool,
}

impl Out {
    /// Prints `line` to stdout unless `json_only`.
    pub fn say(&self, line: impl AsRef<str>) {
        if !self.json_only {
            println!("{}", line.as_ref());
        }
    }

    /// Prints the final JSON line (always).
    pub fn finish(&self, figures: &Figures) {
        println!("{}", figures.to_json_line());
    }
}

/// `{"nproc", "kernel", "cpu_model", "date_utc", "sched_rt_runtime_us",
/// "sched_rt_period_us"}` of this machine. The RT bandwidth is there because
/// it explains a class of maxima: a SCHED_FIFO thread that does not sleep
/// for `runtime` of a `period` is preempted for the rest of it (see
/// [`PACE_REASON`]).
pub fn host_info() -> Value {
    json!({
        "nproc": nproc(),
        "kernel": kernel(),
        "cpu_model": cpu_model(),
        "date_utc": utc_date(),
        "sched_rt_runtime_us": proc_sys_i64("/proc/sys/kernel/sched_rt_runtime_us"),
        "sched_rt_period_us": proc_sys_i64("/proc/sys/kernel/sched_rt_period_us"),
    })
}

/// Why a bench loop that runs SCHED_FIFO steps back to back rests between
/// them ([`Breather`]), as the daemon's loops sleep every cycle.
///
/// Linux lets real-time threads use at most `sched_rt_runtime_us` of every
/// `sched_rt_period_us` (950 ms of 1 s by default; since 6.12 the fair
/// deadline server enforces it, 50 ms per second for SCHED_OTHER tasks).
/// A FIFO thread that has not slept for about 950 ms is preempted for up to
/// 50 ms while a normal task runs: one 47-50 ms "step" per second of
/// back-to-back work, landing in whichever step is running. The daemon's
/// loops sleep every cycle and never reach the limit; a bench that does not
/// sleep measures the kernel's throttle instead of the step.
pub const PACE_REASON: &str = "a SCHED_FIFO thread that does not sleep for 950 ms of a 1 s period is preempted for up to 50 ms (sched_rt_runtime_us, the fair deadline server): the bench rests 1 ms per 5 ms of work between steps";

/// Keeps a SCHED_FIFO bench loop under the kernel's RT budget (see
/// [`PACE_REASON`]): between two timed steps, once 5 ms of work have run
/// since the last rest, it sleeps a fifth of that work (at least 1 ms). The
/// loop's duty cycle stays at or below 5/6, so normal tasks get more than
/// their 50 ms a second during the rests and the kernel never has to take
/// the CPU inside a timed step. A rest is never inside a timed section.
///
/// ```
/// let mut b = apprentice_bench::Breather::new();
/// for _ in 0..3 {
///     // ... one timed step ...
///     b.between_steps();
/// }
/// ```
#[derive(Debug)]
pub struct Breather {
    since: std::time::Instant,
    rests: u64,
}

impl Breather {
    /// Work between two rests, at least.
    const WORK: std::time::Duration = std::time::Duration::from_millis(5);
    /// Shortest rest.
    const MIN_REST: std::time::Duration = std::time::Duration::from_millis(1);

    /// Starts counting work now.
    pub fn new() -> Self {
        Self {
            since: std::time::Instant::now(),
            rests: 0,
        }
    }

    /// Rests if enough work ran since the last rest; call between steps.
    pub fn between_steps(&mut self) {
        let worked = self.since.elapsed();
        if worked >= Self::WORK {
            std::thread::sleep((worked / 5).max(Self::MIN_REST));
            self.rests += 1;
            self.since = std::time::Instant::now();
        }
    }

    /// Rests taken so far.
    pub fn rests(&self) -> u64 {
        self.rests
    }
}

impl Default for Breather {
    fn default() -> Self {
        Self::new()
    }
}

/// Wake lateness of each cycle of a loop on a fixed `period_ns` grid, from
/// `(woke_ns, seq)` pairs (the IK thread's cycle traces: `stamp_ns` is the
/// wake, `seq` counts the clock's waits from 1), ns.
///
/// Cycle `seq` is due at `grid + seq * period` while no deadline is
/// skipped, so `woke - seq * period` is the grid plus that cycle's
/// lateness: its minimum over the run is the grid (low by that earliest
/// wake's own lateness, a few us), found without reading residues modulo
/// the period. A wake later than a period, or the cycles after a skipped
/// deadline (a [`apprentice_daemon::rt::PeriodicClock`] skips missed
/// ones), are read modulo the period. Traces a reader lost do not matter
/// (their `seq` is known). `apprentice_daemon::rt::grid_lateness_ns`,
/// which `view-load` uses, reads residues wrapped at half a period: one
/// wake more than 2 ms late on a 4 ms grid becomes the grid there and
/// shifts every other lateness by about 2 ms.
///
/// ```
/// let p = 4_000_000u64;
/// let grid = 1_000_003_900_000u64;
/// let cycles = [(grid + p + 50_000, 1), (grid + 2 * p + 150_000, 2), (grid + 3 * p + 20_000, 3),
///               (grid + 4 * p + 2_500_000, 4), (grid + 6 * p + 30_000, 6)];
/// let l = apprentice_bench::cycle_lateness_ns(&cycles, p);
/// assert_eq!(l, vec![30_000, 130_000, 0, 2_480_000, 10_000]);
/// ```
pub fn cycle_lateness_ns(cycles: &[(u64, u64)], period_ns: u64) -> Vec<u64> {
    let p = i128::from(period_ns.max(1));
    let offset = |&(woke, seq): &(u64, u64)| i128::from(woke) - i128::from(seq) * p;
    let Some(grid) = cycles.iter().map(offset).min() else {
        return Vec::new();
    };
    cycles
        .iter()
        .map(|c| (offset(c) - grid).rem_euclid(p) as u64)
        .collect()
}

/// A goal of docs/BENCHMARKS.md as it appears in a bench's JSON
/// (`goal_*` keys): `"pass"` or `"fail"`.
pub fn goal(met: bool) -> &'static str {
    if met { "pass" } else { "fail" }
}

fn proc_sys_i64(path: &str) -> Option<i64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

fn kernel() -> String {
    // SAFETY: utsname is plain data; uname fills it with NUL-terminated strings.
    unsafe {
        let mut u: libc::utsname = core::mem::zeroed();
        if libc::uname(&mut u) != 0 {
            return "unknown".into();
        }
        let field = |f: &[libc::c_char]| CStr::from_ptr(f.as_ptr()).to_string_lossy().into_owned();
        format!(
            "{} {} {} {}",
            field(&u.sysname),
            field(&u.release),
            field(&u.version),
            field(&u.machine)
        )
    }
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Today's date (UTC) as `YYYY-MM-DD`, from the realtime clock.
pub fn utc_date() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    // Civil-from-days (H. Hinnant), proleptic Gregorian calendar.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// Number of online CPUs of the machine (at least 1), whatever the calling
/// thread's affinity mask (`available_parallelism` would count only the CPUs
/// a pinned thread may use).
pub fn nproc() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// What [`setup_rt_thread`] achieved for the calling thread.
#[derive(Debug, Clone, Default)]
pub struct RtOutcome {
    /// SCHED_FIFO is in effect.
    pub fifo: bool,
    /// The CPU pinning is in effect.
    pub pinned: bool,
    /// The refused steps, for the report.
    pub refused: Vec<String>,
}

/// Puts the calling thread under SCHED_FIFO `priority` (when `Some`) and pins
/// it to `cpu` (when `Some`). Refusals are returned, never fatal: the bench
/// reports them next to the figures.
pub fn setup_rt_thread(priority: Option<i32>, cpu: Option<usize>) -> RtOutcome {
    let config = RtConfig {
        fifo_priority: priority,
        cpu_affinity: cpu.into_iter().collect(),
        lock_memory: false,
        require_rt: false,
    };
    let (report, errors) = config.apply();
    RtOutcome {
        fifo: report.fifo,
        pinned: report.affinity,
        refused: errors.iter().map(ToString::to_string).collect(),
    }
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)` for the process; the error text when refused.
pub fn lock_memory() -> Result<(), String> {
    let config = RtConfig {
        lock_memory: true,
        ..RtConfig::none()
    };
    let (_, errors) = config.apply();
    match errors.first() {
        None => Ok(()),
        Some(e) => Err(e.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_a_known_distribution_is_within_histogram_precision() {
        let mut r = LatencyRecorder::new();
        for v in 1..=1000u64 {
            r.record_ns(v * 1000);
        }
        let s = r.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50_ns as f64 - 500_000.0).abs() <= 500.0, "{s:?}");
        assert!((s.p99_ns as f64 - 990_000.0).abs() <= 1000.0, "{s:?}");
        assert!((s.max_ns as f64 - 1_000_000.0).abs() <= 1000.0, "{s:?}");
    }

    #[test]
    fn figures_end_up_as_one_json_line_with_units_in_keys() {
        let mut f = Figures::new("t");
        f.latency(
            "x",
            &Summary {
                count: 1,
                p50_ns: 1500,
                p99_ns: 2000,
                p999_ns: 2000,
                max_ns: 2000,
            },
        );
        f.set("ratio", ratio(3, 2));
        let line = f.to_json_line();
        assert!(!line.contains('\n'));
        let v: Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["x_p50_us"], json!(1.5));
        assert_eq!(v["ratio"], json!(1.5));
        assert_eq!(ratio(1, 0), None);
    }

    #[test]
    fn sample_stats_match_hand_computed_moments_and_the_histograms_percentiles() {
        let s = SampleStats::of(&[4_000, 1_000, 3_000, 2_000]);
        assert_eq!(s.count, 4);
        assert_eq!(s.mean_ns, 2_500.0);
        // Sample variance: (2.25 + 0.25 + 0.25 + 2.25) / 3 * 1e6.
        assert!((s.std_ns - (5.0f64 / 3.0).sqrt() * 1e3).abs() < 1e-9);
        assert_eq!((s.min_ns, s.max_ns), (1_000, 4_000));
        // hdrhistogram at 3 significant figures: exact below 2048 ns, the
        // top of a 2 ns bucket above.
        assert_eq!((s.p50_ns, s.p99_ns), (2_000, 4_001));
        assert_eq!(SampleStats::of(&[]), SampleStats::default());
        let mut f = Figures::new("t");
        f.stats("x", &s);
        let v: Value = serde_json::from_str(&f.to_json_line()).unwrap();
        assert_eq!(v["x_mean_us"], json!(2.5));
        assert_eq!(v["x_min_us"], json!(1.0));
    }

    #[test]
    fn a_breather_rests_at_least_a_millisecond_once_five_of_work_have_run() {
        let mut b = Breather::new();
        let start = std::time::Instant::now();
        while start.elapsed() < std::time::Duration::from_millis(6) {
            std::hint::spin_loop();
        }
        let before = std::time::Instant::now();
        b.between_steps();
        assert_eq!(b.rests(), 1);
        assert!(before.elapsed() >= std::time::Duration::from_millis(1));
    }

    #[test]
    fn host_info_reports_the_rt_bandwidth_the_kernel_enforces() {
        let h = host_info();
        // Linux has had both knobs since 2.6.25; -1 means unlimited.
        let runtime = h["sched_rt_runtime_us"].as_i64().unwrap();
        let period = h["sched_rt_period_us"].as_i64().unwrap();
        assert!(period > 0 && runtime <= period, "{h}");
    }

    #[test]
    fn cycle_lateness_reads_a_wake_later_than_half_a_period_as_late() {
        let p = 4_000_000u64;
        // Grid phase near the wrap; typical wakes 10..60 us late, one 2.6 ms
        // and one 3.9 ms late, a lost trace (seq 6) and, before the last
        // cycle, a skipped deadline.
        let grid = 7 * p + 3_990_000;
        let late = [
            40_000u64, 10_000, 60_000, 2_600_000, 30_000, 3_900_000, 20_000, 25_000,
        ];
        let seqs = [1u64, 2, 3, 4, 5, 7, 8, 9];
        let cycles: Vec<(u64, u64)> = late
            .iter()
            .zip(seqs)
            .map(|(&l, seq)| (grid + (seq + u64::from(seq == 9)) * p + l, seq))
            .collect();
        let got = cycle_lateness_ns(&cycles, p);
        let want: Vec<u64> = late.iter().map(|l| l - 10_000).collect();
        assert_eq!(got, want);
        assert!(cycle_lateness_ns(&[], p).is_empty());
    }

    #[test]
    fn utc_date_has_iso_shape() {
        let d = utc_date();
        assert_eq!(d.len(), 10);
        assert!(d.starts_with("20"), "{d}");
    }
}

/// A benchmark set-up or run failure, with the message to print.
#[derive(Debug)]
pub struct BenchError(pub String);

impl std::fmt::Display for BenchError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BenchError {}

impl From<shm_schemas::services::OpenError> for BenchError {
    fn from(e: shm_schemas::services::OpenError) -> Self {
        Self(e.to_string())
    }
}

impl From<std::io::Error> for BenchError {
    fn from(e: std::io::Error) -> Self {
        Self(format!("i/o: {e}"))
    }
}

/// `what: <e:?>` as a [`BenchError`] (for foreign errors without `Display`).
pub fn fail(what: &str, e: impl std::fmt::Debug) -> BenchError {
    BenchError(format!("{what}: {e:?}"))
}
