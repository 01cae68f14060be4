//! The daemon's integration tests that need no process-wide state of their
//! own, one module per file, in one test binary: one link instead of
//! eleven. A file's tests run with
//! `cargo test -p apprentice-daemon --test daemon <file>::`.
//!
//! Allocation proofs here count per thread (`count_allocations_in` and
//! `thread_heap_allocations` of `rt::alloc_counter`), so the modules' tests
//! run in parallel without counting each other. The proofs that claim the
//! process-wide RT or task pool (`ik_cycle_alloc`, `ik_peer_churn_alloc`,
//! `task_step_alloc`) stay binaries of their own: a pool has one owner
//! thread per process.

use apprentice_daemon::rt::alloc_counter::CountingAllocator;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[path = "../common/mod.rs"]
mod common;

/// The Panda's ready configuration, its flange rotation there, and the
/// joint configuration that puts the flange at `start_m` with that rotation.
pub(crate) fn panda_at(
    model: &apprentice_daemon::robot::RobotModel,
    start_m: nalgebra::Vector3<f64>,
) -> (
    apprentice_daemon::robot::JointVector,
    nalgebra::UnitQuaternion<f64>,
    apprentice_daemon::robot::JointVector,
) {
    use apprentice_daemon::ik::{self, SolveOptions};
    use nalgebra::{Isometry3, Translation3};
    let n = model.joint_count();
    let mut ready = apprentice_daemon::robot::JointVector::zeros();
    ready.as_mut_slice()[..n].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
    let rotation = model.fk(&ready).rotation;
    let q0 = ik::solve(
        model,
        &Isometry3::from_parts(Translation3::from(start_m), rotation),
        &ready,
        &SolveOptions::default(),
    )
    .expect("the start is reachable from the ready pose");
    (ready, rotation, q0)
}

/// The task loop's period (50 Hz).
pub(crate) const TASK_PERIOD_NS: u64 = 20_000_000;

/// A task setpoint that asks for the flange at `p_m` with `rotation`,
/// moving at `v_m_s` (base frame), valid for 2.5 task periods, as the task
/// thread sends them.
pub(crate) fn flange_setpoint(
    stamp_ns: u64,
    seq: u64,
    p_m: nalgebra::Vector3<f64>,
    v_m_s: nalgebra::Vector3<f64>,
    rotation: nalgebra::UnitQuaternion<f64>,
    joint_count: usize,
) -> shm_schemas::TaskSetpoint {
    use apprentice_daemon::robot::pose_to_arrays;
    use nalgebra::{Isometry3, Translation3};
    let (pa, qa) = pose_to_arrays(&Isometry3::from_parts(Translation3::from(p_m), rotation));
    shm_schemas::TaskSetpoint {
        stamp_ns,
        seq,
        motion_id: 1,
        valid_for_ns: TASK_PERIOD_NS * 5 / 2,
        base_p_ee_m: pa,
        base_quat_ee_xyzw: qa,
        base_v_ee_m_s: v_m_s.into(),
        joint_count: joint_count as u32,
        ..shm_schemas::TaskSetpoint::default()
    }
}

mod ik_alloc;
mod ik_converge;
mod ik_tracking;
mod kalman_golden;
mod mpc;
mod path_playback_alloc;
mod pipeline;
mod robot_fk;
mod ssm_body;
mod ssm_golden;
mod tracker;

/// The allocation proofs of every module rest on this binary's allocator:
/// without it they would all count zero.
#[test]
fn the_counting_allocator_sees_an_allocation_inside_a_counted_step() {
    use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};
    let before = thread_heap_allocations();
    let v = count_allocations_in(|| std::hint::black_box(vec![0u8; 64]));
    assert_eq!(v.len(), 64);
    assert_eq!(thread_heap_allocations() - before, 1);
}
