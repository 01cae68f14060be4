//! Criterion micro-benches of the pure kinematics: FK (Panda, UR5), FK with
//! the Jacobian, one `DiffIk::step`, one `IkLoop::step` and `ik::solve`.
//!
//! Run: `cargo bench -p apprentice-bench --bench kinematics`
//! (shorter: `-- --warm-up-time 1 --measurement-time 3`).

use std::hint::black_box;

use apprentice_daemon::ik::{self, DiffIk, IkConfig, IkTarget, SolveOptions};
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::{Jacobian, JointVector, RobotModel, pose_to_arrays};
use criterion::{Criterion, criterion_group, criterion_main};
use shm_schemas::{JointState, TaskSetpoint};

const PANDA_READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
const UR5_READY: [f64; 6] = [0.0, -1.571, 1.571, -1.571, -1.571, 0.0];

fn q(values: &[f64]) -> JointVector {
    let mut q = JointVector::zeros();
    q.rows_mut(0, values.len()).copy_from_slice(values);
    q
}

fn kinematics(c: &mut Criterion) {
    let panda = RobotModel::builtin("panda").expect("built-in panda");
    let ur5 = RobotModel::builtin("ur5").expect("built-in ur5");
    let qp = q(&PANDA_READY);
    let qu = q(&UR5_READY);

    c.bench_function("fk/panda", |b| b.iter(|| panda.fk(black_box(&qp))));
    c.bench_function("fk/ur5", |b| b.iter(|| ur5.fk(black_box(&qu))));
    let mut jac = Jacobian::zeros();
    c.bench_function("fk_jacobian/panda", |b| {
        b.iter(|| panda.fk_jacobian(black_box(&qp), &mut jac))
    });
    c.bench_function("fk_jacobian/ur5", |b| {
        b.iter(|| ur5.fk_jacobian(black_box(&qu), &mut jac))
    });

    // One differential-IK step toward a target 5 cm below the ready pose.
    let mut goal = panda.fk(&qp);
    goal.translation.vector.z -= 0.05;
    let target = IkTarget::pose(goal);
    let mut diff = DiffIk::new(&panda, IkConfig::default());
    c.bench_function("diff_ik_step/panda", |b| {
        b.iter(|| diff.step(black_box(&qp), black_box(&target)))
    });

    // One IkLoop::step in tracking: a fresh joint state and a setpoint.
    let config = IkLoopConfig::with_defaults(0.004, 3, IkConfig::default());
    let mut ik_loop = IkLoop::new(&panda, &config).unwrap();
    let mut state = JointState {
        joint_count: 7,
        ..JointState::default()
    };
    state.q_rad[..7].copy_from_slice(&PANDA_READY);
    let (p, quat) = pose_to_arrays(&goal);
    let mut sp = TaskSetpoint {
        motion_id: 1,
        valid_for_ns: 40_000_000,
        base_p_ee_m: p,
        base_quat_ee_xyzw: quat,
        joint_count: 7,
        ..TaskSetpoint::default()
    };
    let mut k = 0u64;
    c.bench_function("ik_loop_step/panda", |b| {
        b.iter(|| {
            k += 1;
            let now = k * 4_000_000;
            state.seq = k;
            state.stamp_ns = now;
            sp.seq = k;
            sp.stamp_ns = now;
            let (cmd, _) = ik_loop.step(now, Some(&state), Some(&sp));
            // Perfect servo: the next state is the command.
            if let Some(cmd) = cmd {
                state.q_rad = cmd.q_rad;
            }
        })
    });

    // The offline solver (reachability check, `apprentice kin ik`).
    let opts = SolveOptions::default();
    c.bench_function("ik_solve/panda", |b| {
        b.iter(|| ik::solve(&panda, black_box(&goal), black_box(&qp), &opts))
    });
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
