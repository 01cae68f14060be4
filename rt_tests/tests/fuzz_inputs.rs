//! Property-based fuzzing of every reader of user and peer input, run by
//! the test command (so in CI): each target takes a seed of the shipped
//! files (or a generated recording), mutates it (byte overwrites,
//! insertions, deletions, runs of digits, truncation) and must return
//! `Ok` or an error: never a panic, and never an allocation over
//! [`ALLOCATION_LIMIT`] (the allocator below refuses it, which aborts the
//! test binary: a failure). Bus payloads are filled with arbitrary bytes
//! (every field of the `#[repr(C)]` types is a plain number, so any bit
//! pattern is a value a peer can send).
//!
//! A case that runs longer than [`apprentice_rt_tests::fuzz::CASE_TIMEOUT`]
//! aborts the binary too (a hang).
//!
//! Cases per target: `PROPTEST_CASES` (default 256 here). A failing input
//! is kept by proptest in `rt_tests/tests/fuzz_inputs.proptest-regressions`
//! and replayed first on every later run: commit it with the fix.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;

use apprentice_daemon::command_check::{RequestContext, decide};
use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::robot::RobotModel;
use apprentice_daemon::safety::ssm::SeparationMonitor;
use apprentice_daemon::tgp::pipeline::{TaskConfig, TaskGenerator};
use apprentice_learner::lfd::demo::Demonstration;
use apprentice_learner::lift::calibration::read_pairs_csv;
use apprentice_learner::lift::qlearn::LiftConfig;
use apprentice_rt_tests::fuzz::{Case, mutated};
use proptest::prelude::*;
use shm_schemas::{CommandRequest, DaemonMode, ObstacleTracks, PosePath, TaskModel};

/// The largest single allocation any reader may make, bytes (the largest
/// accepted input is 64 MiB, an MCAP chunk).
const ALLOCATION_LIMIT: usize = 256 << 20;

struct Capped;

// SAFETY: forwards to the system allocator; a request over the limit gets
// null, which the caller's alloc-error handler turns into an abort.
unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > ALLOCATION_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: as `System.alloc`.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > ALLOCATION_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: as `System.alloc_zeroed`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > ALLOCATION_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: as `System.realloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Capped = Capped;

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn seed_file(rel: &str) -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel))
        .unwrap_or_else(|e| panic!("seed {rel}: {e}"))
}

/// A small recording with the recorder's exact channels (the seed of the
/// MCAP targets): joint states and commands in zstd chunks, metadata.
fn recording() -> Vec<u8> {
    use apprentice_recorder::catalog::Service;
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(2048))
            .create(&mut out)
            .unwrap();
        w.write_metadata(&mcap::records::Metadata {
            name: "apprentice.recorder".into(),
            metadata: [("robot".to_owned(), "panda (panda)".to_owned())].into(),
        })
        .unwrap();
        for s in [Service::JointState, Service::JointCommand] {
            let (name, doc) = apprentice_recorder::record::exact_schema(s);
            let schema = w
                .add_schema(
                    &name,
                    apprentice_recorder::layout::SCHEMA_ENCODING,
                    &serde_json::to_vec(&doc).unwrap(),
                )
                .unwrap();
            let ch = w
                .add_channel(
                    schema,
                    s.exact_topic(),
                    apprentice_recorder::layout::MESSAGE_ENCODING,
                    &Default::default(),
                )
                .unwrap();
            let size = apprentice_recorder::replay::payload_layout(s).size_bytes;
            for i in 0..20u32 {
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch,
                        sequence: i,
                        log_time: u64::from(i) * 4_000_000,
                        publish_time: u64::from(i) * 4_000_000,
                    },
                    &vec![i as u8; size],
                )
                .unwrap();
            }
        }
        w.finish().unwrap();
    }
    out.into_inner()
}

/// Arbitrary bytes as a `#[repr(C)]` payload of plain numbers.
fn payload<T: Copy + Default>(bytes: &[u8]) -> Box<T> {
    let mut v = Box::<T>::default();
    let n = bytes.len().min(std::mem::size_of::<T>());
    // SAFETY: `T` is a `#[repr(C)]` bus payload of u64 / f64 / u32 / i32
    // fields (shm_schemas asserts the layouts): every bit pattern is valid.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), (&mut *v as *mut T).cast::<u8>(), n);
    }
    v
}

proptest! {
    #![proptest_config(apprentice_rt_tests::fuzz::config())]

    #[test]
    fn urdf(b in mutated(seed_file("robots/panda.urdf"))) {
        let _case = Case::start("urdf");
        let _ = RobotModel::from_urdf_str(&text(&b), None);
    }

    #[test]
    fn daemon_config(b in mutated(apprentice_daemon::config::DEFAULT_TOML.as_bytes().to_vec())) {
        let _case = Case::start("daemon_config");
        let _ = DaemonConfig::from_toml(&text(&b), "fuzz.toml");
    }

    #[test]
    fn task_config(b in mutated(seed_file("config/task.toml"))) {
        let _case = Case::start("task_config");
        if let Ok(c) = TaskConfig::parse(&text(&b), "fuzz.toml") {
            // A config that parses builds its pipeline or says why.
            let _ = TaskGenerator::new(&c);
        }
    }

    #[test]
    fn demonstration_csv(b in mutated(seed_file("clients/learner/samples/transfer/plain_1.csv"))) {
        let _case = Case::start("demonstration_csv");
        let _ = Demonstration::from_csv_bytes(&b, Path::new("fuzz.csv"));
    }

    #[test]
    fn calibration_csv(b in mutated(seed_file("clients/learner/samples/reach/calibration/pairs.csv"))) {
        let _case = Case::start("calibration_csv");
        let _ = read_pairs_csv(&b, Path::new("fuzz.csv"));
    }

    #[test]
    fn lift_config(b in mutated(toml::to_string(&LiftConfig::default()).unwrap().into_bytes())) {
        let _case = Case::start("lift_config");
        if let Ok(c) = toml::from_str::<LiftConfig>(&text(&b)) {
            let _ = c.validate();
        }
    }

    #[test]
    fn recording_walk_and_replay_read(b in mutated(recording())) {
        let _case = Case::start("recording_walk_and_replay_read");
        let _ = apprentice_recorder::walk::walk(&b, |_, _| Ok::<(), ()>(()));
        let _ = apprentice_recorder::replay::read_exact(
            &b,
            &apprentice_recorder::catalog::Service::ALL,
            |_| Ok(()),
        );
    }

    #[test]
    fn world_config(b in mutated(seed_file("config/world.toml"))) {
        let _case = Case::start("world_config");
        let _ = apprentice_sim_world::config::WorldConfig::parse(
            &text(&b),
            "fuzz.toml",
            &apprentice_sim_world::config::Overrides::default(),
        );
    }

    #[test]
    fn demonstration_manifest(b in mutated(seed_file("clients/learner/samples/transfer/manifest.toml"))) {
        let _case = Case::start("demonstration_manifest");
        // The store reads its manifest from disk: one scratch store per
        // case, the bundled CSVs beside the mutated manifest.
        let dir = std::env::temp_dir().join(format!(
            "apprentice-fuzz-manifest-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let task = dir.join("transfer");
        std::fs::create_dir_all(&task).unwrap();
        let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/learner/samples/transfer");
        for e in std::fs::read_dir(&samples).unwrap().flatten() {
            if e.path().extension().is_some_and(|x| x == "csv") {
                std::fs::copy(e.path(), task.join(e.file_name())).unwrap();
            }
        }
        std::fs::write(task.join("manifest.toml"), &b).unwrap();
        let store = apprentice_learner::lfd::demo::Store::new(&dir);
        let _ = store.load("transfer");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bus_payloads(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        let _case = Case::start("bus_payloads");
        let config = DaemonConfig::embedded();
        let model = RobotModel::builtin("panda").unwrap();
        let path = PosePath::default();
        let mut q = apprentice_daemon::robot::JointVector::zeros();
        for (i, v) in apprentice_daemon::robot::PANDA_READY_RAD.iter().enumerate() {
            q[i] = *v;
        }
        let req = payload::<CommandRequest>(&bytes);
        for mode in [DaemonMode::Idle, DaemonMode::Tracking, DaemonMode::Hold] {
            let ctx = RequestContext {
                model: &model,
                config: &config,
                mode,
                q_measured: Some(&q),
                task_available: true,
                latest_path: &path,
            };
            let _ = decide(&ctx, &req);
        }
        let mut ssm = SeparationMonitor::new(
            config.ssm.monitor_config(0.004, config.ik_loop.joint_accel_limit_rad_s2),
        );
        let tracks = payload::<ObstacleTracks>(&bytes);
        let _ = ssm.on_tracks(&tracks, 1_000_000_000);
        let task = TaskConfig::embedded().unwrap();
        let g = TaskGenerator::new(&task).unwrap();
        let m = payload::<TaskModel>(&bytes);
        let _ = g.validate_model(&m);
    }
}
