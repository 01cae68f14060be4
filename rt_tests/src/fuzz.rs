//! What the fuzz targets share (`rt_tests/tests/fuzz_inputs.rs` and the
//! CLI's readers in `clients/cli`): the mutation of a seed file and a
//! watchdog that fails a case that runs too long.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, Once};
use std::time::Duration;

use apprentice_daemon::rt::monotonic_ns;
use proptest::prelude::*;
use proptest::sample::Index;

/// One edit of a seed.
#[derive(Debug, Clone)]
pub enum Edit {
    /// Overwrite a byte.
    Set(Index, u8),
    /// Insert a byte.
    Insert(Index, u8),
    /// Remove a byte.
    Remove(Index),
    /// A run of digits (huge numbers, counts and lengths).
    Digits(Index, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<Index>().prop_map(Edit::Remove),
        (any::<Index>(), 1usize..40).prop_map(|(i, n)| Edit::Digits(i, n)),
    ]
}

/// `seed` with 1 to 8 edits, and sometimes cut short.
pub fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    (prop::collection::vec(edit(), 1..8), any::<Option<Index>>()).prop_map(move |(edits, cut)| {
        let mut b = seed.clone();
        for e in edits {
            let at = |i: &Index, len: usize| i.index(len.max(1)).min(len);
            match e {
                Edit::Set(i, v) if !b.is_empty() => {
                    let k = at(&i, b.len() - 1);
                    b[k] = v;
                }
                Edit::Insert(i, v) => {
                    let k = at(&i, b.len());
                    b.insert(k, v);
                }
                Edit::Remove(i) if !b.is_empty() => {
                    let k = at(&i, b.len() - 1);
                    b.remove(k);
                }
                Edit::Digits(i, n) => {
                    let k = at(&i, b.len());
                    b.splice(k..k, std::iter::repeat_n(b'9', n));
                }
                _ => {}
            }
        }
        if let Some(c) = cut {
            b.truncate(c.index(b.len() + 1));
        }
        b
    })
}

/// Cases per target: `PROPTEST_CASES` (default 256); a failing input is
/// kept in the target's `proptest-regressions` file, replayed first on every
/// later run (commit it with the fix).
pub fn config() -> ProptestConfig {
    ProptestConfig {
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(256),
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::WithSource("proptest-regressions"),
        )),
        ..ProptestConfig::default()
    }
}

/// The longest a single fuzz case may run before the watchdog aborts the
/// test binary (a hang is a finding, like a panic). Generous: the slowest
/// reader takes milliseconds, a debug build under a parallel build tens.
pub const CASE_TIMEOUT: Duration = Duration::from_secs(20);

/// Start times of the cases running now, ns (0: a free slot); the test
/// harness runs targets on several threads.
static STARTED_NS: [AtomicU64; 64] = [const { AtomicU64::new(0) }; 64];
static WHAT: Mutex<[&str; 64]> = Mutex::new([""; 64]);
static WATCHDOG: Once = Once::new();

/// A running case: the watchdog aborts the process if it is not dropped
/// within [`CASE_TIMEOUT`], naming the target.
pub struct Case(usize);

impl Case {
    /// Marks the start of one case of target `name`.
    pub fn start(name: &'static str) -> Self {
        WATCHDOG.call_once(|| {
            std::thread::spawn(|| {
                loop {
                    std::thread::sleep(Duration::from_millis(200));
                    let now = monotonic_ns();
                    for (i, s) in STARTED_NS.iter().enumerate() {
                        let t = s.load(Ordering::Acquire);
                        if t != 0 && now.saturating_sub(t) > CASE_TIMEOUT.as_nanos() as u64 {
                            let what = WHAT.lock().map(|w| w[i]).unwrap_or("?");
                            eprintln!(
                                "fuzz target {what}: a case ran longer than {CASE_TIMEOUT:?}: a hang"
                            );
                            std::process::abort();
                        }
                    }
                }
            });
        });
        loop {
            for (i, s) in STARTED_NS.iter().enumerate() {
                if s.compare_exchange(
                    0,
                    monotonic_ns().max(1),
                    Ordering::AcqRel,
                    Ordering::Relaxed,
                )
                .is_ok()
                {
                    if let Ok(mut w) = WHAT.lock() {
                        w[i] = name;
                    }
                    return Self(i);
                }
            }
            std::thread::yield_now();
        }
    }
}

impl Drop for Case {
    fn drop(&mut self) {
        STARTED_NS[self.0].store(0, Ordering::Release);
    }
}
