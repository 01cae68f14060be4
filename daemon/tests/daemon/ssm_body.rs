//! The separation monitor watches the whole arm, not only its flange: a
//! column beside the Panda's elbow, far from the flange, stops a motion
//! that sweeps the elbow towards it, and the arm comes to rest before any
//! of its spheres touches the column (the simulated world's contact, one
//! geometry with the monitor's: `robot::body`).
//!
//! The same motion with the monitor looking at the flange sphere alone
//! runs at full speed past the column: that is what this replaces.

use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::body::{BodyModel, BodySpheres};
use apprentice_daemon::robot::{JointVector, RobotModel};
use apprentice_daemon::safety::ssm::SeparationMonitor;
use nalgebra::Vector3;
use shm_schemas::{DaemonMode, JointState, ObstacleTracks, TrackedObstacle};

const IK_PERIOD_NS: u64 = 4_000_000;
use crate::TASK_PERIOD_NS;
const COLUMN_RADIUS_M: f64 = 0.05;
const COLUMN_HEIGHT_M: f64 = 1.0;

/// Distance from `p` to an upright solid cylinder on z = 0 (the reference
/// here, written apart from the monitor's).
fn to_column(p: &Vector3<f64>, axis_xy: [f64; 2]) -> f64 {
    let radial = (p.x - axis_xy[0]).hypot(p.y - axis_xy[1]) - COLUMN_RADIUS_M;
    let vertical = (p.z - COLUMN_HEIGHT_M).max(-p.z);
    if radial <= 0.0 && vertical <= 0.0 {
        radial.max(vertical)
    } else {
        radial.max(0.0).hypot(vertical.max(0.0))
    }
}

fn body_separation(s: &BodySpheres, axis_xy: [f64; 2]) -> f64 {
    (0..s.count)
        .map(|k| to_column(&s.centre_m[k], axis_xy) - s.radius_m[k])
        .fold(f64::INFINITY, f64::min)
}

fn tracks(now_ns: u64, seq: u64, axis_xy: [f64; 2]) -> ObstacleTracks {
    let mut t = ObstacleTracks {
        stamp_ns: now_ns,
        seq,
        source_frame_stamp_ns: now_ns,
        count: 1,
        ..ObstacleTracks::default()
    };
    t.tracks[0] = TrackedObstacle {
        base_p_m: [axis_xy[0], axis_xy[1], 0.0],
        base_v_m_s: [0.0; 3],
        position_sigma_m: 0.002,
        velocity_sigma_m_s: 0.02,
        radius_m: COLUMN_RADIUS_M,
        height_m: COLUMN_HEIGHT_M,
        measured_stamp_ns: now_ns,
        id: 1,
        class_id: 0,
    };
    t
}

#[test]
fn a_column_beside_the_elbow_stops_the_arm_before_any_link_touches_it() {
    let daemon = DaemonConfig::embedded();
    let config = IkLoopConfig::from_daemon_config(&daemon);
    let section = config.ssm.section;
    let model = RobotModel::builtin("panda").unwrap();
    let n = model.joint_count();
    let body = BodyModel::new(&model, section.robot_radius_m, section.link_radius_m).unwrap();
    let start = Vector3::new(0.45, 0.15, 0.25);
    let (_, rotation, q0) = crate::panda_at(&model, start);
    // The flange sweeps -y at 0.25 m/s for 1.2 s; the arm swings with it.
    let mut s0 = BodySpheres::default();
    body.place(&model, &q0, &mut s0);
    let run = |loop_config: &IkLoopConfig, axis: [f64; 2]| -> Run {
        let mut ik_loop = IkLoop::new(&model, loop_config).unwrap();
        // The monitor as it was before the links: the flange sphere alone.
        let mut flange_monitor = SeparationMonitor::new(config.ssm);
        let mut state = JointState {
            joint_count: n as u32,
            ..JointState::default()
        };
        state.q_rad[..n].copy_from_slice(&q0.as_slice()[..n]);
        let (speed, move_s) = (0.25, 1.2);
        let path = |t: f64| start + Vector3::new(0.0, -speed * t.min(move_s), 0.0);
        let mut r = Run {
            min_body_m: f64::INFINITY,
            min_flange_m: f64::INFINITY,
            flange_only_min_scale: 1.0,
            stopped_by_link: false,
            end: s0,
        };
        let mut spheres = BodySpheres::default();
        let mut p_prev = s0.flange_m();
        for k in 0..500u64 {
            let now = 1_000_000_000 + k * IK_PERIOD_NS;
            if k % 5 == 0 {
                let t = tracks(now, k / 5 + 1, axis);
                assert!(ik_loop.on_tracks(&t, now));
                assert!(flange_monitor.on_tracks(&t, now));
            }
            let sp = (k % (TASK_PERIOD_NS / IK_PERIOD_NS) == 0).then(|| {
                let t = (k * IK_PERIOD_NS) as f64 * 1e-9;
                let p = path(t);
                let v = (path(t + 0.02) - p) / 0.02;
                crate::flange_setpoint(now, k + 1, p, v, rotation, n)
            });
            state.seq = k + 1;
            state.stamp_ns = now;
            let (cmd, report) = ik_loop.step(now, Some(&state), sp.as_ref());
            let cmd = *cmd.expect("a command once the joint state arrived");
            assert_ne!(report.mode, DaemonMode::Hold, "cycle {k}");
            r.stopped_by_link |= report.ssm.stopped && report.ssm.sphere != 0;
            state.q_rad = cmd.q_rad;
            body.place(
                &model,
                &JointVector::from_column_slice(&cmd.q_rad),
                &mut spheres,
            );
            r.min_body_m = r.min_body_m.min(body_separation(&spheres, axis));
            r.min_flange_m = r
                .min_flange_m
                .min(to_column(&spheres.flange_m(), axis) - spheres.radius_m[0]);
            let v = (spheres.flange_m() - p_prev) / (IK_PERIOD_NS as f64 * 1e-9);
            let verdict = flange_monitor.evaluate_point(now, &p_prev, &v, 0.1);
            r.flange_only_min_scale = r.flange_only_min_scale.min(verdict.scale);
            p_prev = spheres.flange_m();
        }
        r.end = spheres;
        r
    };
    // Unmonitored and with nothing in the way: the link sphere at least
    // 0.3 m from the flange that travels farthest (the elbow), and where it
    // ends. The column stands just beyond, 3 cm into its sphere there.
    let mut off = config;
    off.ssm.section.enabled = false;
    let free = run(&off, [10.0, 10.0]).end;
    let travel = |k: usize| (free.centre_m[k] - s0.centre_m[k]).xy().norm();
    let elbow = (1..s0.count)
        .filter(|&k| (s0.centre_m[k] - s0.flange_m()).norm() > 0.3)
        .max_by(|&a, &b| travel(a).total_cmp(&travel(b)))
        .unwrap();
    let (e, e_end) = (s0.centre_m[elbow], free.centre_m[elbow]);
    assert!(travel(elbow) > 0.05, "the elbow moves {}", travel(elbow));
    let dir = (e_end - e).xy().normalize();
    let reach = COLUMN_RADIUS_M + section.link_radius_m - 0.03;
    let axis = [e_end.x + dir.x * reach, e_end.y + dir.y * reach];
    // Unmonitored, the sweep runs the elbow into the column, while the
    // flange passes far from it: a flange-only monitor never slows it.
    let unmonitored = run(&off, axis);
    assert!(unmonitored.min_body_m < -0.02, "{}", unmonitored.figures());
    assert!(unmonitored.min_flange_m > 0.1, "{}", unmonitored.figures());
    assert_eq!(
        unmonitored.flange_only_min_scale,
        1.0,
        "{}",
        unmonitored.figures()
    );
    // Monitored, a link's sphere stops the arm short of the column.
    let monitored = run(&config, axis);
    println!(
        "elbow sphere {elbow} from {e:.3?} to {e_end:.3?}: the body's min separation {:.1} mm monitored, {:.1} mm unmonitored (flange {:.0} mm)",
        monitored.min_body_m * 1e3,
        unmonitored.min_body_m * 1e3,
        unmonitored.min_flange_m * 1e3
    );
    assert!(monitored.stopped_by_link, "{}", monitored.figures());
    assert!(monitored.min_body_m > 0.0, "{}", monitored.figures());
}

/// One sweep's figures.
struct Run {
    /// Smallest separation of any sphere, m.
    min_body_m: f64,
    /// Smallest separation of the flange sphere, m.
    min_flange_m: f64,
    /// Smallest scale a flange-only monitor gave the same motion.
    flange_only_min_scale: f64,
    /// A separation stop set off by a link's sphere.
    stopped_by_link: bool,
    /// The body at the end.
    end: BodySpheres,
}

impl Run {
    fn figures(&self) -> String {
        format!(
            "body {:.4} m, flange {:.4} m, flange-only scale {:.3}, stopped by a link {}",
            self.min_body_m, self.min_flange_m, self.flange_only_min_scale, self.stopped_by_link
        )
    }
}
