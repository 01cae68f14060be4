//! The whole IK cycle as the daemon runs it (`ik_cycle::run_cycle` through
//! the daemon's bus adapter `threads::BusIkIo`: mode requests, bus receive,
//! `IkLoop::step`, command and trace sent) allocates nothing in steady
//! state: counted by a global allocator over 10,000 cycles, with a peer
//! publishing joint state, setpoints and obstacle tracks (an obstacle that
//! comes and goes, so the separation monitor scales, stops and restarts
//! the arm) and a hold / resume pair every second going through the
//! service thread's queue.

use apprentice_daemon::bus::{self, IkPorts};
use apprentice_daemon::ik::IkConfig;
use apprentice_daemon::ik_cycle::{IkPhase, run_cycle};
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, claim_rt_pool, count_allocations_in, last_step_heap_allocation,
    pool_free_blocks, step_heap_allocations, step_pool_allocations,
};
use apprentice_daemon::safety::ModeRequest;
use apprentice_daemon::threads::{BusIkIo, Shared};
use iceoryx2::prelude::*;
use shm_schemas::{JointState, ObstacleTracks, TaskSetpoint, TrackedObstacle, services};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn steady_state_ik_cycle_with_bus_io_allocates_nothing() {
    assert!(claim_rt_pool());
    let prefix = format!("test_cyclealloc_{}_", std::process::id());
    let config = bus::config(Some(&prefix)).unwrap();
    let model = RobotModel::builtin("panda").unwrap();
    let ports = IkPorts::open(&config).unwrap();

    // The peer: a servo and a task loop in one node.
    let node = services::node::<ipc::Service>("peer", &config).unwrap();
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
    let tracks_pub = services::obstacle_tracks(&node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let cmd_sub = services::joint_command(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();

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
    let shared = Shared::new();
    let mut io = BusIkIo::new(&ports, &shared);
    let (mut heap, mut counted, mut replies) = (0u64, 0u64, 0u64);
    let mut free_after_warmup = 0;
    let cycles = 10_500u64;
    for k in 0..cycles {
        let now = k * 4_000_000 + 1;
        // Peer side (not counted).
        state.seq = k + 1;
        state.stamp_ns = now;
        state_pub.send_copy(state).unwrap();
        let t = k as f64 * 0.004;
        let mut pose = home;
        // Back and forth towards the obstacle's side at up to 0.3 m/s.
        pose.translation.vector.x += 0.1 * (t * 3.0).sin();
        pose.translation.vector.z += 0.05 * (t * 1.5).cos() - 0.05;
        let (p, q) = pose_to_arrays(&pose);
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
        if k % 5 == 0 {
            // A column beside the flange's mean position, touching it to
            // 50 cm away and back every 2 s.
            let gap_m = 0.25 - 0.27 * (t * std::f64::consts::PI).cos();
            let speed_m_s = 0.27 * std::f64::consts::PI * (t * std::f64::consts::PI).sin();
            let mut tracks = ObstacleTracks {
                stamp_ns: now,
                seq: k / 5 + 1,
                source_frame_stamp_ns: now,
                count: 1,
                ..ObstacleTracks::default()
            };
            let x = home.translation.vector.x + 0.04 + 0.05 + gap_m;
            tracks.tracks[0] = TrackedObstacle {
                base_p_m: [x, 0.0, 0.0],
                base_v_m_s: [speed_m_s, 0.0, 0.0],
                position_sigma_m: 0.005,
                velocity_sigma_m_s: 0.05,
                radius_m: 0.05,
                height_m: 1.0,
                measured_stamp_ns: now,
                id: 1,
                class_id: 0,
            };
            tracks_pub.send_copy(tracks).unwrap();
        }
        // The service thread's side: a hold, and a resume a cycle later.
        if k % 250 == 100 {
            assert!(shared.push_mode_request(k, ModeRequest::Hold));
        }
        if k % 250 == 101 {
            assert!(shared.push_mode_request(k, ModeRequest::Resume));
        }
        // The counted cycle: the daemon's own.
        let before = step_heap_allocations();
        count_allocations_in(|| run_cycle(&mut ik_loop, &mut io, now, k + 1));
        let after = step_heap_allocations();
        while let Some((id, result)) = shared.pop_mode_reply() {
            assert_eq!(result, Ok(()), "mode request of cycle {id}");
            replies += 1;
        }
        while let Some(c) = cmd_sub.receive().unwrap() {
            // Follow the command like a perfect servo.
            state.q_rad = c.q_rad;
        }
        if k == 500 {
            free_after_warmup = pool_free_blocks();
        }
        if k >= 500 {
            heap += after - before;
            counted += 1;
        }
    }
    let phase = last_step_heap_allocation().map(|(p, bytes)| (IkPhase::name_of(p), bytes));
    assert_eq!(
        heap, 0,
        "heap allocations over {counted} cycles (the newest: phase and bytes {phase:?})"
    );
    assert_eq!(replies, 2 * (cycles / 250), "every mode request answered");
    // The monitor's whole path ran: scaled, stopped and restarted.
    let m = ik_loop.separation_monitor();
    assert!(m.scaled_cycles > 500, "scaled cycles {}", m.scaled_cycles);
    assert!(m.stops >= 5, "separation stops {}", m.stops);
    assert!(
        m.stop_cycles > 100 && m.stop_cycles < counted,
        "stop cycles {}",
        m.stop_cycles
    );
    assert_eq!(ik_loop.mode(), shm_schemas::DaemonMode::Tracking);
    // iceoryx2 0.10 allocates one small Arc per loaned sample: those came
    // from the RT pool, and every block went back to it.
    assert!(
        step_pool_allocations() >= counted,
        "{}",
        step_pool_allocations()
    );
    // Pool use does not grow in steady state (long-lived blocks taken while
    // connecting, before cycle 500, may stay).
    assert_eq!(pool_free_blocks(), free_after_warmup);
}
