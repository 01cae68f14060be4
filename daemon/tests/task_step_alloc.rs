//! The whole 50 Hz task step (camera frame -> tracker -> Kalman -> MPC) does
//! not reach the system heap in steady state on a thread that owns the task
//! pool, as the daemon's task thread does: counted by the crate's global
//! allocator over 1200 steps after a warm-up, with two obstacles moving
//! across the path and the task restarted whenever it finishes.
//!
//! The MPC solves its QPs without clarabel unless its active-set method
//! gives up, so the same counted step also runs a second MPC on the same
//! obstacles with clarabel solving every QP (the worst case of the
//! fallback): clarabel 0.11 allocates one timer map per solve, and the pool
//! must serve every one of them.

use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, TASK_POOL_BLOCK_BYTES, TASK_POOL_BLOCKS, claim_rt_pool, claim_task_pool,
    count_allocations_in, last_step_heap_allocation, last_task_step_heap_allocation,
    pool_free_blocks, pool_min_free_blocks, step_heap_allocations, task_step_heap_allocations,
    task_step_pool_allocations, thread_heap_allocations,
};
use apprentice_daemon::tgp::mpc::{Mpc, MpcConfig, MpcInput};
use apprentice_daemon::tgp::pipeline::{TaskConfig, TaskGenerator, TaskStatus};
use nalgebra::Vector3;

mod common;
use common::Scene;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const PERIOD_NS: u64 = 20_000_000;
const T0_NS: u64 = 1_000_000_000;
const WARMUP_STEPS: u64 = 100;
const COUNTED_STEPS: u64 = 1200;

/// Red sweeps along x across the transfer (x = 0.45, y 0.2 -> -0.25) at
/// y = 0, blue along y beside it; periods 6 s and 4.4 s.
fn obstacle_xy(k: u64) -> [(f64, f64); 2] {
    let t = k as f64 * 0.02;
    let tau = std::f64::consts::TAU;
    [
        (0.45 + 0.12 * (tau * t / 6.0).sin(), 0.0),
        (0.58, -0.12 + 0.1 * (tau * t / 4.4).sin()),
    ]
}

/// Size of clarabel's per-solve allocation, measured on a thread without a
/// pool (the allocation reaches the heap there and is recorded).
fn clarabel_allocation_bytes(cfg: &TaskConfig) -> usize {
    let mpc_cfg = MpcConfig {
        newton_shortcut: false,
        active_set_qp: false,
        ..cfg.mpc_config()
    };
    let classes = cfg.obstacle_classes();
    let nominal = TaskGenerator::new(cfg).unwrap().nominal().to_vec();
    std::thread::spawn(move || {
        let mut mpc = Mpc::new(mpc_cfg, &classes).unwrap();
        mpc.set_nominal(&nominal).unwrap();
        let mut obs = mpc.obstacle_buffer(10);
        obs.push(0, nominal[60] + Vector3::new(0.0, 0.02, 0.0))
            .unwrap();
        let (a0, mut solves) = (thread_heap_allocations(), 0);
        let mut current = nominal[0];
        for k in 0..60 {
            let out = count_allocations_in(|| {
                mpc.step(&MpcInput {
                    index: k,
                    current_m: current,
                    obstacles: &obs,
                })
            });
            solves += out.qp_solves;
            current = mpc.plan()[0];
        }
        assert!(solves > 0);
        assert_eq!(thread_heap_allocations() - a0, u64::from(solves));
        last_step_heap_allocation().unwrap().1
    })
    .join()
    .unwrap()
}

#[test]
fn steady_state_task_step_is_served_by_the_task_pool_and_never_reaches_the_heap() {
    let cfg = TaskConfig::embedded().unwrap();
    let bytes = clarabel_allocation_bytes(&cfg);
    println!("clarabel's per-solve allocation: {bytes} bytes (pool block {TASK_POOL_BLOCK_BYTES})");
    assert!(bytes <= TASK_POOL_BLOCK_BYTES);

    assert!(claim_task_pool());
    // One pool per thread, one thread per pool.
    assert!(!claim_rt_pool());
    assert!(!claim_task_pool());
    assert!(
        !std::thread::spawn(claim_task_pool).join().unwrap(),
        "a second thread claimed the task pool"
    );

    let mut tg = TaskGenerator::new(&cfg).unwrap();
    let nominal = tg.nominal().to_vec();
    // The fallback's worst case: clarabel for every QP, same obstacles.
    let mut fallback = Mpc::new(
        MpcConfig {
            newton_shortcut: false,
            active_set_qp: false,
            ..cfg.mpc_config()
        },
        &cfg.obstacle_classes(),
    )
    .unwrap();
    fallback.set_nominal(&nominal).unwrap();
    let mut fallback_current = nominal[0];
    tg.start(T0_NS, nominal[0]).unwrap();

    let mut scene = Scene::new();
    let classes = &cfg.tracker.classes;
    let (red, blue) = (classes[0].clone(), classes[1].clone());
    let ik_heap_before = step_heap_allocations();
    let (mut heap, mut thread_heap, mut pool, mut solves) = (0u64, 0u64, 0u64, 0u64);
    let (mut restarts, mut frames, mut tracked_steps, mut fallback_solves) =
        (0u64, 0u64, 0u64, 0u64);
    let mut in_use_after_warmup = 0;
    let mut in_use_max = 0;
    for k in 1..=WARMUP_STEPS + COUNTED_STEPS {
        let now = T0_NS + k * PERIOD_NS;
        let [(rx, ry), (bx, by)] = obstacle_xy(k);
        let header = (k % 2 == 0).then(|| {
            scene.render(
                now - 1,
                &[
                    (rx, ry, red.radius_m, red.height_m, red.rgb),
                    (bx, by, blue.radius_m, blue.height_m, blue.rgb),
                ],
            )
        });
        let (h0, t0, p0) = (
            task_step_heap_allocations(),
            thread_heap_allocations(),
            task_step_pool_allocations(),
        );
        // The step as the task thread runs it (frame, step, restart when
        // finished), plus the clarabel-only MPC on the step's obstacles.
        let (out, fb) = count_allocations_in(|| {
            if let Some(h) = &header {
                tg.on_frame(h, &scene.image).unwrap();
            }
            let out = tg.step(now);
            let index = out.diag.nominal_index;
            let fb = fallback.step(&MpcInput {
                index,
                current_m: fallback_current,
                obstacles: tg.obstacles(),
            });
            fallback_current = fallback.plan()[0];
            if out.status == TaskStatus::Finished {
                tg.start(now, nominal[0]).unwrap();
                fallback.reset();
                fallback_current = nominal[0];
            }
            (out, fb)
        });
        if k == WARMUP_STEPS {
            in_use_after_warmup = TASK_POOL_BLOCKS as u32 - pool_free_blocks();
        }
        if k <= WARMUP_STEPS {
            continue;
        }
        heap += task_step_heap_allocations() - h0;
        thread_heap += thread_heap_allocations() - t0;
        pool += task_step_pool_allocations() - p0;
        solves += u64::from(out.diag.qp_solves) + u64::from(fb.qp_solves);
        fallback_solves += u64::from(fb.qp_solves);
        restarts += u64::from(out.status == TaskStatus::Finished);
        frames += u64::from(header.is_some());
        tracked_steps += u64::from(out.diag.tracks > 0);
        in_use_max = in_use_max.max(TASK_POOL_BLOCKS as u32 - pool_free_blocks());
    }
    let peak = TASK_POOL_BLOCKS as u32 - pool_min_free_blocks();
    println!(
        "{COUNTED_STEPS} counted steps ({frames} frames, {tracked_steps} with tracks, {restarts} restarts): \
         {heap} heap allocations, {pool} pool allocations for {solves} clarabel solves \
         ({fallback_solves} by the clarabel-only MPC); pool blocks in use after warm-up \
         {in_use_after_warmup}, at most {in_use_max} after a step, peak {peak}; newest task heap \
         allocation {:?}",
        last_task_step_heap_allocation()
    );
    assert!(
        tracked_steps > COUNTED_STEPS / 2,
        "the obstacles were not tracked"
    );
    assert!(restarts >= 1, "the task never finished: not a full cycle");
    assert_eq!(heap, 0, "the task step reached the system heap");
    assert_eq!(thread_heap, 0);
    assert_eq!(last_task_step_heap_allocation(), None);
    assert_eq!(
        step_heap_allocations(),
        ik_heap_before,
        "the task thread's figures leaked into the IK thread's"
    );
    // The pool serves clarabel's one allocation per solve...
    assert!(fallback_solves > COUNTED_STEPS / 2, "clarabel barely ran");
    assert_eq!(pool, solves);
    // ...and holds one timer map per clarabel instance (two per MPC)
    // between solves: bounded by the instances, not growing with the steps.
    assert!(peak <= 4, "peak pool use {peak} blocks");
    assert!(in_use_max <= 4);
}
