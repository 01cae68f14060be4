//! The task-model hand-off (learner / `apprentice model push` -> daemon task
//! loop) over the real processes, daemon + sim-servo, each test on its own
//! bus prefix: a valid model is adopted at a cycle boundary and used by the
//! next task while the IK loop keeps running; an invalid one (a NaN point, a
//! jump, a bad theta) is refused with its code and the old model stays; a
//! model arriving mid-task waits for the task to end. In-process: a nominal
//! swap makes no heap allocation.
//!
//! No timing asserts (timeouts only guard against hangs).

use std::time::Duration;

use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, count_allocations_in, thread_heap_allocations,
};
use apprentice_daemon::tgp::pipeline::{
    ModelScratch, TaskConfig, TaskGenerator, task_model_from_config, task_model_from_parts,
};
use apprentice_rt_tests::*;
use nalgebra::Vector3;
use shm_schemas::{
    CommandKind, CommandRequest, DaemonMode, DaemonStatus, ErrorCode, ModelRejection, MotionState,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Tolerant of scheduling stalls on shared VMs, as in end_to_end.rs.
const RELAXED_STALE_CYCLES: u32 = 50;

/// The tests here each run a whole stack with a sim-world rendering its
/// camera: one at a time, so four cameras and trackers do not starve each
/// other's frames on this 2-core machine (a task stops, correctly, when its
/// frames are late: docs/SAFETY.md).
static ONE_STACK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Daemon + servo (and a sim-world, the camera a task needs) on
/// `prefix`, and a probe that has seen the daemon ready. The guard keeps
/// the other tests' stacks out until the test ends.
fn stack(
    prefix: &str,
) -> (
    Proc,
    [Proc; 2],
    Probe,
    DaemonStatus,
    std::sync::MutexGuard<'static, ()>,
) {
    let guard = ONE_STACK.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config_file(prefix, RELAXED_STALE_CYCLES);
    let daemon = start_daemon(prefix, &["--config", cfg.to_str().unwrap()]);
    let servo = [start_servo(prefix, &[]), start_quiet_world(prefix)];
    let mut probe = Probe::new(prefix);
    let ready = probe.wait_ready();
    // Read at start-up: no longer needed.
    let _ = std::fs::remove_file(cfg);
    (daemon, servo, probe, ready, guard)
}

/// The built-in task's start (the servo starts at the ready pose).
fn start_m() -> [f64; 3] {
    TaskConfig::embedded().unwrap().task.waypoints[0].p_m
}

/// `n` points from the task's start, a minimum-jerk move of `dy_m` along y
/// (peak step 1.875 dy / n, far below the 11 mm bound for the values used).
fn line(n: usize, dy_m: f64) -> Vec<[f64; 3]> {
    let p0 = start_m();
    (0..n)
        .map(|i| {
            let (s, _) = apprentice_daemon::tgp::min_jerk(i as f64 / (n - 1) as f64);
            [p0[0], p0[1] + dy_m * s, p0[2]]
        })
        .collect()
}

/// A model file with explicit points and isotropic planar terms (red,
/// blue) of the given sigmas.
fn model_toml(id: u64, points: &[[f64; 3]], sigma_m: [f64; 2]) -> String {
    let pts: Vec<String> = points
        .iter()
        .map(|p| {
            let f = |v: f64| {
                if v.is_nan() {
                    "nan".to_string()
                } else {
                    format!("{v:?}")
                }
            };
            format!("[{}, {}, {}]", f(p[0]), f(p[1]), f(p[2]))
        })
        .collect();
    format!(
        "model_id = {id}\n[nominal]\npoints_m = [{}]\n\n\
         [[obstacle_term]]\nclass = \"red\"\nsigma_m = {:?}\nweight = 15.0\n\n\
         [[obstacle_term]]\nclass = \"blue\"\nsigma_m = {:?}\nweight = 9.0\n",
        pts.join(", "),
        sigma_m[0],
        sigma_m[1]
    )
}

fn push(prefix: &str, name: &str, text: &str) -> (Option<i32>, serde_json::Value) {
    let path = temp_file(prefix, name, text);
    let out = cli_json(prefix, &["model", "push", path.to_str().unwrap()]);
    let _ = std::fs::remove_file(path);
    out
}

fn healthy(s: &DaemonStatus) {
    assert!(
        !matches!(
            DaemonMode::from_u32(s.mode),
            Some(DaemonMode::FaultHold | DaemonMode::EStop | DaemonMode::Starting)
        ),
        "daemon not healthy: {s:?}"
    );
    assert_eq!(s.ik_step_allocations, 0, "IK steps allocated: {s:?}");
}

/// A status published after `after` (stamp), so it reflects what happened since.
fn status_after(probe: &mut Probe, after: &DaemonStatus) -> DaemonStatus {
    let t = after.stamp_ns;
    probe.wait_status("a fresh status", Duration::from_secs(5), |s| s.stamp_ns > t)
}

fn run_task(probe: &mut Probe) -> u64 {
    let r = probe.request(CommandRequest {
        kind: CommandKind::RunTask as u32,
        ..CommandRequest::default()
    });
    assert_eq!(r.error, ErrorCode::Ok as u32, "RunTask refused: {r:?}");
    assert!(r.motion_id > 0);
    r.motion_id
}

fn wait_arrived(probe: &mut Probe, motion_id: u64) -> DaemonStatus {
    let s = probe.wait_status("task end", Duration::from_secs(60), |s| {
        s.motion_id == motion_id
            && matches!(
                MotionState::from_u32(s.motion_state),
                Some(MotionState::Arrived | MotionState::Failed)
            )
    });
    assert_eq!(
        s.motion_state,
        MotionState::Arrived as u32,
        "task {motion_id} failed: {:?}",
        ErrorCode::from_u32(s.motion_error)
    );
    s
}

#[test]
fn an_invalid_model_is_rejected_with_its_reason_and_the_old_model_stays_active() {
    let prefix = unique_prefix("reject");
    let (daemon, servo, mut probe, _, _one) = stack(&prefix);
    let pts = line(150, 0.08);
    let (code, v) = push(&prefix, "ok.toml", &model_toml(201, &pts, [0.05, 0.05]));
    assert_eq!(code, Some(0), "{v}");

    // A NaN coordinate.
    let mut nan = pts.clone();
    nan[17][1] = f64::NAN;
    let (code, v) = push(&prefix, "nan.toml", &model_toml(202, &nan, [0.05, 0.05]));
    assert_eq!(code, Some(3), "{v}");
    assert_eq!(v["outcome"], "rejected", "{v}");
    assert_eq!(v["error"], ModelRejection::NonFinitePoint.name(), "{v}");
    assert_eq!(v["index"], 17, "{v}");
    assert_eq!(v["axis"], 1, "{v}");
    let s = probe.wait_status("rejection of 202", Duration::from_secs(5), |s| {
        s.model_rejected_id == 202
    });
    assert_eq!(s.model_id, 201, "the old model must stay active");
    assert_eq!(s.model_rejection, ModelRejection::NonFinitePoint as u32);
    assert_eq!(s.models_rejected, 1);

    // A jump of 3 cm between two points (the bound is 11 mm per axis).
    let mut jump = pts.clone();
    for p in &mut jump[40..] {
        p[1] += 0.03;
    }
    let (code, v) = push(&prefix, "jump.toml", &model_toml(203, &jump, [0.05, 0.05]));
    assert_eq!(code, Some(3), "{v}");
    assert_eq!(v["error"], ModelRejection::StepTooLarge.name(), "{v}");
    assert_eq!(v["index"], 40, "{v}");
    let msg = v["message"].as_str().unwrap();
    assert!(
        msg.starts_with("point 40: 0.03") && msg.contains("from point 39 along y"),
        "{msg}"
    );

    // A point outside the MPC workspace box and a theta that is not
    // positive definite (an explicit theta_m2 with a negative eigenvalue;
    // sigma_m = 0 is refused by the CLI before it is sent, exit 2).
    let mut out = pts.clone();
    out[5][2] = 0.01;
    let (code, v) = push(&prefix, "out.toml", &model_toml(204, &out, [0.05, 0.05]));
    assert_eq!(code, Some(3), "{v}");
    assert_eq!(v["error"], ModelRejection::OutsideWorkspace.name(), "{v}");
    let (code, v) = push(&prefix, "sigma0.toml", &model_toml(205, &pts, [0.05, 0.0]));
    assert_eq!(code, Some(2), "{v}");
    assert_eq!(v["error"], "bad_input", "{v}");
    assert!(
        v["message"]
            .as_str()
            .unwrap()
            .contains("`obstacle_term[1].sigma_m`: 0: must be finite and > 0"),
        "{v}"
    );
    let not_pd = model_toml(205, &pts, [0.05, 0.05]).replacen(
        "sigma_m = 0.05\nweight = 9.0",
        "theta_m2 = [[0.0025, 0.0, 0.0], [0.0, -0.0025, 0.0], [0.0, 0.0, 0.0025]]\nweight = 9.0",
        1,
    );
    assert!(not_pd.contains("theta_m2"));
    let (code, v) = push(&prefix, "theta.toml", &not_pd);
    assert_eq!(code, Some(3), "{v}");
    assert_eq!(
        v["error"],
        ModelRejection::ThetaNotPositiveDefinite.name(),
        "{v}"
    );
    assert_eq!(v["index"], 1, "{v}");

    let s = probe.wait_status("rejection of 205", Duration::from_secs(5), |s| {
        s.model_rejected_id == 205
    });
    assert_eq!(s.model_id, 201);
    assert_eq!(s.models_rejected, 4);
    assert_eq!(s.models_adopted, 1);
    healthy(&s);
    let (code, st) = cli_json(&prefix, &["status"]);
    assert_eq!(code, Some(0));
    assert_eq!(st["model_id"], 201, "{st}");
    assert_eq!(st["model_rejection"], "theta_not_positive_definite", "{st}");
    drop(servo);
    assert!(
        daemon
            .terminate(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    );
}

#[test]
fn the_bundled_model_file_is_published_again_with_id_next_and_refused_as_not_newer_without_it() {
    let prefix = unique_prefix("idnext");
    let (daemon, servo, mut probe, _, _one) = stack(&prefix);
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../clients/cli/models/pick_place.toml"
    );
    let (code, v) = cli_json(&prefix, &["model", "push", file]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["model_id"], 1, "{v}");

    // The same file again: its id is not newer than the one in use.
    let (code, v) = cli_json(&prefix, &["model", "push", file]);
    assert_eq!(code, Some(3), "{v}");
    assert_eq!(v["error"], ModelRejection::NotNewer.name(), "{v}");

    // `--id next` takes one above every id the daemon holds, twice in a row.
    for want in [2, 3] {
        let (code, v) = cli_json(&prefix, &["model", "push", file, "--id", "next"]);
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["model_id"], want, "{v}");
        assert_eq!(v["outcome"], "adopted", "{v}");
    }
    let (code, v) = cli_json(&prefix, &["model", "push", file, "--id", "10"]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["model_id"], 10, "{v}");
    let s = probe.wait_status("model 10 in use", Duration::from_secs(5), |s| {
        s.model_id == 10
    });
    assert_eq!(s.models_adopted, 4);
    assert_eq!(s.models_rejected, 1);
    healthy(&s);

    // A bad id is refused by the CLI before anything is sent (exit 2).
    let out = cli(&prefix, &["model", "push", file, "--id", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("0 is reserved"),
        "{out:?}"
    );
    drop(servo);
    assert!(
        daemon
            .terminate(Duration::from_secs(5))
            .is_some_and(|s| s.success())
    );
}

#[test]
fn swapping_the_nominal_makes_no_heap_allocation_and_new_thetas_rebuild_the_mpc() {
    let cfg = TaskConfig::embedded().unwrap();
    let mut g = TaskGenerator::new(&cfg).unwrap();
    let mut scratch = ModelScratch::new(&cfg);
    let built_in = task_model_from_config(&cfg, 1).unwrap();
    let pts: Vec<Vector3<f64>> = line(400, 0.1).into_iter().map(Vector3::from).collect();
    let short = task_model_from_parts(&cfg, 2, &pts, &[], &cfg.obstacle_classes()).unwrap();
    for (m, what) in [
        (&short, "a shorter nominal"),
        (&built_in, "the longer built-in nominal"),
        (&short, "the shorter one again"),
    ] {
        let before = thread_heap_allocations();
        count_allocations_in(|| g.try_replace_model(m, &mut scratch)).unwrap();
        assert_eq!(
            thread_heap_allocations() - before,
            0,
            "swapping in {what} allocated"
        );
        assert!(!scratch.mpc_rebuilt());
        assert_eq!(g.nominal().len(), m.point_count as usize);
    }
    let mut new_terms = short.clone();
    new_terms.model_id = 3;
    new_terms.classes[0].theta_m2[0] = 0.003;
    let before = thread_heap_allocations();
    count_allocations_in(|| g.try_replace_model(&new_terms, &mut scratch)).unwrap();
    assert!(scratch.mpc_rebuilt());
    eprintln!(
        "new obstacle terms: the MPC rebuild made {} heap allocations",
        thread_heap_allocations() - before
    );
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_valid_model_is_adopted_and_drives_the_next_task_while_the_ik_loop_keeps_running() {
        let prefix = unique_prefix("adopt");
        let (daemon, servo, mut probe, s0, _one) = stack(&prefix);
        assert_eq!(s0.model_id, 0, "the built-in model is id 0");

        // Same obstacle terms as the built-in model: only the nominal changes.
        let pts = line(150, 0.08);
        let (code, v) = push(&prefix, "a.toml", &model_toml(101, &pts, [0.05, 0.05]));
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["outcome"], "adopted", "{v}");
        assert_eq!(v["points"], 150);
        let s1 = probe.wait_status("model 101 active", Duration::from_secs(5), |s| {
            s.model_id == 101
        });
        assert_eq!(s1.models_adopted, s0.models_adopted + 1);
        assert_eq!(s1.models_rejected, 0);
        assert_eq!(s1.model_pending_id, 0);

        // New thetas: the daemon rebuilds its MPC (between tasks, on the task
        // thread); the IK loop must not notice.
        let (code, v) = push(&prefix, "b.toml", &model_toml(102, &pts, [0.04, 0.045]));
        assert_eq!(code, Some(0), "{v}");
        let s2 = probe.wait_status("model 102 active", Duration::from_secs(5), |s| {
            s.model_id == 102
        });
        let s3 = status_after(&mut probe, &s2);
        healthy(&s3);
        assert!(s3.ik_cycles > s0.ik_cycles, "IK cycles stopped advancing");
        assert!(
            s3.task_cycles > s0.task_cycles,
            "task cycles stopped advancing"
        );
        eprintln!(
            "IK overruns across two adoptions: {} (of {} cycles), task overruns {}",
            s3.ik_overruns - s0.ik_overruns,
            s3.ik_cycles - s0.ik_cycles,
            s3.task_overruns - s0.task_overruns
        );

        // The next task follows the new nominal: its goal is the model's end.
        let id = run_task(&mut probe);
        let end = wait_arrived(&mut probe, id);
        let last = pts[pts.len() - 1];
        let goal = Vector3::from(end.base_p_goal_m);
        assert!(
            (goal - Vector3::from(last)).norm() < 1e-9,
            "goal {goal:?}, model end {last:?}"
        );
        healthy(&end);
        assert_eq!(end.model_id, 102);
        drop(servo);
        assert!(
            daemon
                .terminate(Duration::from_secs(5))
                .is_some_and(|s| s.success())
        );
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_model_arriving_mid_task_waits_for_the_task_to_end_and_is_then_adopted() {
        let prefix = unique_prefix("pending");
        let (daemon, servo, mut probe, _, _one) = stack(&prefix);
        // A 6 s task.
        let first = line(300, 0.1);
        let (code, v) = push(
            &prefix,
            "first.toml",
            &model_toml(301, &first, [0.05, 0.05]),
        );
        assert_eq!(code, Some(0), "{v}");
        let id = run_task(&mut probe);
        probe.wait_status("task running", Duration::from_secs(20), |s| {
            s.motion_id == id && s.motion_state == MotionState::Moving as u32
        });

        let second = line(100, -0.05);
        let pusher = std::thread::spawn({
            let prefix = prefix.clone();
            let text = model_toml(302, &second, [0.05, 0.05]);
            move || push(&prefix, "second.toml", &text)
        });
        let s = probe.wait_status("model 302 pending", Duration::from_secs(10), |s| {
            s.model_pending_id == 302
        });
        assert_eq!(s.model_id, 301, "adopted mid-task: {s:?}");
        assert_eq!(s.motion_state, MotionState::Moving as u32);

        let end = wait_arrived(&mut probe, id);
        // The task finished on the model it started with.
        assert!((Vector3::from(end.base_p_goal_m) - Vector3::from(first[299])).norm() < 1e-9);
        let s = probe.wait_status("model 302 active", Duration::from_secs(5), |s| {
            s.model_id == 302
        });
        assert_eq!(s.model_pending_id, 0);
        let (code, v) = pusher.join().unwrap();
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["outcome"], "adopted", "{v}");
        assert_eq!(v["waited_for_task"], true, "{v}");
        healthy(&s);
        drop(servo);
        assert!(
            daemon
                .terminate(Duration::from_secs(5))
                .is_some_and(|s| s.success())
        );
    }
}
