//! Playing a client's pose path in the task step (sampling it every 20 ms
//! from before its start to after its end) does not allocate: counted by
//! the crate's global allocator around each step, as the task thread does.

use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};
use apprentice_daemon::tgp::path::{path_duration_s, sample_path};
use nalgebra::{UnitQuaternion, Vector3};
use shm_schemas::{MAX_PATH_POSES, PosePath};

#[test]
fn sampling_a_full_path_in_counted_steps_never_reaches_the_heap() {
    let mut path = Box::<PosePath>::default();
    path.path_id = 1;
    path.dt_ns = 10_000_000;
    path.pose_count = MAX_PATH_POSES as u32;
    for (i, pose) in path.poses.iter_mut().enumerate() {
        let s = i as f64 / (MAX_PATH_POSES - 1) as f64;
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2.0 * s);
        pose.base_p_ee_m = [0.4 + 0.1 * s, 0.2 * (6.0 * s).sin(), 0.3];
        pose.base_quat_ee_xyzw = [q.i, q.j, q.k, q.w];
    }
    let end_s = path_duration_s(&path);
    let before = thread_heap_allocations();
    let mut finished = 0;
    let mut turned = 0.0;
    for k in 0..(end_s / 0.02) as usize + 20 {
        let t_s = k as f64 * 0.02 - 0.1;
        let s = count_allocations_in(|| sample_path(&path, t_s));
        finished += usize::from(s.finished);
        turned += s.base_w_ee_rad_s.z * 0.02;
    }
    assert_eq!(thread_heap_allocations(), before, "a path step allocated");
    // The steps really played the path: it ended, having turned its 2 rad.
    assert!(finished > 0);
    assert!((turned - 2.0).abs() < 0.05, "turned {turned} rad");
}
