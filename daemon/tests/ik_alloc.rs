//! Proves the real-time claim of `DiffIk::step`: zero heap allocations across
//! 10,000 steps along a moving target.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use apprentice_daemon::ik::{DiffIk, IkConfig, IkTarget};
use apprentice_daemon::robot::{JointVector, RobotModel};
use nalgebra::Vector3;

struct CountingAllocator;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SYNC: Relaxed; the flag and counter are only read on this test's
        // thread after the measured loop (no ordering with other data).
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SYNC: Relaxed, as in `alloc`.
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SYNC: Relaxed, as in `alloc`.
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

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
    // SYNC: Relaxed; same thread, see the allocator.
    COUNTING.store(true, Ordering::Relaxed);
    for k in 5..10_005 {
        let mut target = target_at(k);
        if k % 1000 == 0 {
            target.posture_rad = Some(q);
        }
        if k == 5000 {
            target.base_v_target_m_s.x = f64::NAN;
        }
        let out = ik.step(&q, &target);
        flags_seen |= out.flags;
        if k > 1000 && out.position_error_m.is_finite() {
            max_error_m = max_error_m.max(out.position_error_m);
        }
        q = out.q_rad;
    }
    COUNTING.store(false, Ordering::Relaxed);
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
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
