//! Peers joining and leaving the IK thread's services put no allocation in
//! the counted IK cycle (`ik_cycle::run_cycle` through the daemon's
//! `threads::BusIkIo`), because the thread runs
//! `IkPorts::maintain_connections` before it (as `threads::run_ik_thread`
//! does). Without that call iceoryx2 connects inside the first receive, send
//! or notify after a change; the first half of the test shows that it then
//! reaches the heap, so the second half can fail.

use apprentice_daemon::bus::{self, IkPorts};
use apprentice_daemon::ik::IkConfig;
use apprentice_daemon::ik_cycle::run_cycle;
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, claim_rt_pool, count_allocations_in, step_heap_allocations,
    step_pool_allocations,
};
use apprentice_daemon::threads::{BusIkIo, Shared};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schemas::{JointCommand, JointState, TaskSetpoint, services};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

type Svc = ipc::Service;

/// Heap and pool allocations counted inside the steps of one run.
#[derive(Debug, Default, PartialEq)]
struct StepAllocations {
    heap: u64,
    pool: u64,
    cycles: u64,
}

/// Runs `cycles` IK cycles while a peer node adds and drops joint-command
/// subscribers and listeners every 50 cycles.
fn run_with_churn(ports: &IkPorts, prefix: &str, maintain: bool, cycles: u64) -> StepAllocations {
    let config = bus::config(Some(prefix)).unwrap();
    let model = RobotModel::builtin("panda").unwrap();
    let node = services::node::<Svc>("peer", &config).unwrap();
    let state_pub = services::joint_state(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let sp_pub = services::task_setpoint(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let cmd_service = services::joint_command(&node).unwrap();
    let event_service = services::joint_command_event(&node).unwrap();
    let mut subscribers: Vec<Subscriber<Svc, JointCommand, ()>> = Vec::new();
    let mut listeners: Vec<Listener<Svc>> = Vec::new();

    let mut ik_loop = IkLoop::new(
        &model,
        &IkLoopConfig::with_defaults(0.004, 3, IkConfig::default()),
    )
    .unwrap();
    let q0 = JointVector::from_column_slice(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0]);
    let home = model.fk(&q0);
    let mut state = JointState {
        joint_count: 7,
        ..JointState::default()
    };
    state.q_rad.copy_from_slice(q0.as_slice());
    let mut counted = StepAllocations::default();
    let shared = Shared::new();
    let mut io = BusIkIo::new(ports, &shared);
    for k in 0..cycles {
        let now = k * 4_000_000 + 1;
        // Peer side, not counted: every 50 cycles one more subscriber and
        // listener; every 150 cycles all of them leave.
        if k % 50 == 25 {
            subscribers.push(cmd_service.subscriber_builder().create().unwrap());
            listeners
                .push(services::listener(&event_service, services::JOINT_COMMAND_EVENT).unwrap());
        }
        if k % 150 == 140 {
            subscribers.clear();
            listeners.clear();
        }
        state.seq = k + 1;
        state.stamp_ns = now;
        state_pub.send_copy(state).unwrap();
        let (p, q) = pose_to_arrays(&home);
        let sp = TaskSetpoint {
            stamp_ns: now,
            seq: k + 1,
            motion_id: 1,
            valid_for_ns: 50_000_000,
            base_p_ee_m: p,
            base_quat_ee_xyzw: q,
            joint_count: 7,
            ..TaskSetpoint::default()
        };
        sp_pub.send_copy(sp).unwrap();

        if maintain {
            ports.maintain_connections().unwrap();
        }
        let heap0 = step_heap_allocations();
        let pool0 = step_pool_allocations();
        let report = count_allocations_in(|| run_cycle(&mut ik_loop, &mut io, now, k + 1));
        // A perfect servo.
        state.q_rad = report.q_command_rad;
        // Skip the first cycles: the peer's own ports connect there.
        if k >= 10 {
            counted.heap += step_heap_allocations() - heap0;
            counted.pool += step_pool_allocations() - pool0;
            counted.cycles += 1;
        }
        for sub in &subscribers {
            while let Ok(Some(_)) = sub.receive() {}
        }
    }
    assert_eq!(io.io_faults, 0);
    counted
}

#[test]
fn peers_joining_and_leaving_put_no_allocation_in_the_ik_step() {
    assert!(claim_rt_pool());
    let prefix = format!("test_churn_{}_", std::process::id());
    let config = bus::config(Some(&prefix)).unwrap();
    let ports = IkPorts::open(&config).unwrap();

    // Without maintenance, a joining listener makes the first notify after
    // it allocate its connection table (1.9 kB with 16 listeners) on the heap.
    let without = run_with_churn(&ports, &prefix, false, 400);
    assert!(
        without.heap > 0,
        "expected iceoryx2 to connect inside the step: {without:?}"
    );

    // With maintenance at the cycle boundary: no heap allocation at all, and
    // exactly two pooled allocations per cycle (iceoryx2's Arc per loaned
    // sample: the command and the cycle trace), the same as in steady state.
    let with = run_with_churn(&ports, &prefix, true, 400);
    assert_eq!(with.heap, 0, "{with:?}");
    assert_eq!(with.pool, 2 * with.cycles, "{with:?}");
}
