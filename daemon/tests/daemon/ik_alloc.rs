//! Proves the real-time claim of `DiffIk::step`: zero heap allocations across
//! 10,000 steps along a moving target.

use apprentice_daemon::ik::{DiffIk, IkConfig, IkTarget};
use apprentice_daemon::robot::{JointVector, RobotModel};
use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};
use nalgebra::Vector3;

#[test]
fn diff_ik_step_does_not_allocate_along_a_moving_target() {
    let model = RobotModel::builtin("panda").expect("built-in panda");
    let mut ik = DiffIk::new(&model, IkConfig::default());
    let mut q = JointVector::zeros();
    q.rows_mut(0, 7)
        .copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
    let start = model.fk(&q);
    let centre = start.translation.vector;
    let dt = ik.config().dt_s;
    let (radius_m, omega_rad_s) = (0.1, 1.5);
    let target_at = |k: usize| {
        let phase = omega_rad_s * dt * k as f64;
        let mut pose = start;
        pose.translation.vector =
            centre + radius_m * Vector3::new(phase.cos() - 1.0, phase.sin(), 0.0);
        let mut t = IkTarget::pose(pose);
        t.base_v_target_m_s = radius_m * omega_rad_s * Vector3::new(-phase.sin(), phase.cos(), 0.0);
        t
    };
    // Warm-up, plus one step with an explicit posture and one non-finite
    // input so those branches are measured too.
    for k in 0..5 {
        q = ik.step(&q, &target_at(k)).q_rad;
    }
    let mut flags_seen = 0u32;
    let mut max_error_m = 0.0f64;
    let before = thread_heap_allocations();
    for k in 5..10_005 {
        let mut target = target_at(k);
        if k % 1000 == 0 {
            target.posture_rad = Some(q);
        }
        if k == 5000 {
            target.base_v_target_m_s.x = f64::NAN;
        }
        let out = count_allocations_in(|| ik.step(&q, &target));
        flags_seen |= out.flags;
        if k > 1000 && out.position_error_m.is_finite() {
            max_error_m = max_error_m.max(out.position_error_m);
        }
        q = out.q_rad;
    }
    let allocations = thread_heap_allocations() - before;
    println!(
        "tracking error after 1000 ticks: max {:.3} mm, flags seen {flags_seen:#x}",
        max_error_m * 1e3
    );
    assert_eq!(allocations, 0, "DiffIk::step allocated {allocations} times");
    assert!(
        max_error_m < 5e-3,
        "the circle was not tracked (max error {max_error_m} m)"
    );
}
