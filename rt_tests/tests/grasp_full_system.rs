//! The grasp task through the real processes: the daemon plays client pose
//! paths (and refuses bad ones, naming the pose), and `apprentice learn
//! grasp` runs paper 000's fixed-object experiment with every primitive
//! executed on the sim-servo and judged by sim-world, agreeing with the
//! headless mode on the same primitives.

use std::time::{Duration, Instant};

use apprentice_daemon::robot::{JointVector, RobotModel};
use apprentice_daemon::rt::monotonic_ns;
use apprentice_rt_tests::*;
use iceoryx2::prelude::*;
use nalgebra::{UnitQuaternion, Vector3};
use shm_schemas::{
    CommandKind, CommandRequest, ErrorCode, MotionState, PathPose, PosePath, services,
};

fn follow(probe: &mut Probe, path_id: u64) -> shm_schemas::CommandResponse {
    probe.request(CommandRequest {
        kind: CommandKind::FollowPath as u32,
        path_id,
        ..CommandRequest::default()
    })
}

/// `follow` once the daemon has received path `path_id`: a path is a
/// sample on its own topic, the request another port, so a request sent
/// right after the path may overtake it (fixed 50 ms sleeps did this under a
/// VM stall). Waits on the answer, not on the clock.
fn follow_received(probe: &mut Probe, path_id: u64) -> shm_schemas::CommandResponse {
    let t0 = Instant::now();
    loop {
        let r = follow(probe, path_id);
        if r.error != ErrorCode::UnknownPath as u32 || t0.elapsed() > Duration::from_secs(10) {
            return r;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn a_pose_path_is_followed_and_bad_paths_are_refused_with_the_pose() {
        let prefix = unique_prefix("path");
        let config = config_file(&prefix, 50);
        let _daemon = start_daemon(&prefix, &["--config", config.to_str().unwrap()]);
        let _servo = start_servo(&prefix, &[]);
        let mut probe = Probe::new(&prefix);
        let ready = probe.wait_ready();
        let start = Vector3::from(ready.base_p_ee_m);
        let q = ready.base_quat_ee_xyzw;

        let bus = services::bus_config(Some(&prefix)).unwrap();
        let node = services::node::<ipc::Service>("rt-path-client", &bus).unwrap();
        let publisher = services::pose_path(&node)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        // A 1.5 s arc of 12 cm radius in the horizontal plane from the start,
        // turning the hand 0.3 rad about z on the way, at 10 ms.
        let n = 151;
        let mut path = Box::<PosePath>::default();
        path.path_id = 7;
        path.dt_ns = 10_000_000;
        path.pose_count = n as u32;
        let r0 = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
        let point = |s: f64| {
            let a = std::f64::consts::PI * (0.5 - 0.5 * (std::f64::consts::PI * s).cos());
            start + Vector3::new(0.12 * a.sin(), 0.12 * (1.0 - a.cos()), 0.0)
        };
        for i in 0..n {
            let s = i as f64 / (n - 1) as f64;
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3 * s) * r0;
            let c = r.quaternion().coords;
            path.poses[i] = PathPose {
                base_p_ee_m: point(s).into(),
                base_quat_ee_xyzw: [c[0], c[1], c[2], c[3]],
                hand_opening: 1.0 - s,
            };
        }
        publisher.send_copy(*path).unwrap();

        // An id the daemon has not received: the answer names the one it has
        // (asked until path 7 has arrived).
        let t0 = Instant::now();
        let r = loop {
            let r = follow(&mut probe, 8);
            if r.detail_value == 7.0 || t0.elapsed() > Duration::from_secs(10) {
                break r;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(r.error, ErrorCode::UnknownPath as u32, "{r:?}");
        assert_eq!(r.detail_value, 7.0);
        // A jump of 3 cm in 10 ms at pose 40 (3 m/s).
        let mut bad = path.clone();
        bad.path_id = 9;
        bad.poses[40].base_p_ee_m[2] += 0.03;
        publisher.send_copy(*bad).unwrap();
        let r = follow_received(&mut probe, 9);
        assert_eq!(r.error, ErrorCode::PathTooFast as u32, "{r:?}");
        assert_eq!(r.detail_index, 40);
        assert!(r.detail_value > 2.9, "{r:?}");

        // The good one, followed: the measured flange stays on the arc.
        publisher.send_copy(*path).unwrap();
        let r = follow_received(&mut probe, 7);
        assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
        let model = RobotModel::load("panda").unwrap();
        let t0 = Instant::now();
        let mut worst_m: f64 = 0.0;
        let mut samples = 0;
        let done = loop {
            probe.poll();
            if let Some(js) = probe.last_state {
                let mut q = JointVector::zeros();
                q.as_mut_slice()[..7].copy_from_slice(&js.q_rad[..7]);
                let p = model.fk(&q).translation.vector;
                // Distance to the arc (dense samples of it).
                let d = (0..=3000)
                    .map(|k| (point(k as f64 / 3000.0) - p).norm())
                    .fold(f64::INFINITY, f64::min);
                worst_m = worst_m.max(d);
                samples += 1;
            }
            if let Some(s) = probe.last_status
                && s.motion_id == r.motion_id
                && s.motion_state != MotionState::Moving as u32
            {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the path did not finish"
            );
            std::thread::sleep(Duration::from_millis(4));
        };
        assert_eq!(done.motion_state, MotionState::Arrived as u32, "{done:?}");
        assert!(samples > 100, "{samples}");
        assert!(worst_m < 0.005, "the flange left the arc by {worst_m} m");
        let end = Vector3::from(done.base_p_ee_m);
        assert!((end - point(1.0)).norm() < 0.001, "ended {end:?}");
        let turned = (UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            done.base_quat_ee_xyzw[3],
            done.base_quat_ee_xyzw[0],
            done.base_quat_ee_xyzw[1],
            done.base_quat_ee_xyzw[2],
        )) * r0.inverse())
        .angle();
        assert!((turned - 0.3).abs() < 0.01, "turned {turned} rad");

        // The same arc played four times slower (6 s, longer than the
        // daemon's 3 s arrival timeout), its last pose 2.5 cm higher (0.6 m/s in
        // the last 40 ms: the arm settles there after the path's end). Arrival
        // is counted from the path's end, not from the approach's, which once
        // failed every path longer than the timeout that was not within 0.5 mm
        // at its last instant.
        let mut slow = path.clone();
        slow.path_id = 10;
        slow.dt_ns = 40_000_000;
        slow.poses[n - 1].base_p_ee_m[2] += 0.025;
        publisher.send_copy(*slow).unwrap();
        let r = follow_received(&mut probe, 10);
        assert_eq!(r.error, ErrorCode::Ok as u32, "{r:?}");
        let t0 = Instant::now();
        let done = loop {
            probe.poll();
            if let Some(s) = probe.last_status
                && s.motion_id == r.motion_id
                && s.motion_state != MotionState::Moving as u32
            {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "the slow path did not finish"
            );
            std::thread::sleep(Duration::from_millis(4));
        };
        assert_eq!(done.motion_state, MotionState::Arrived as u32, "{done:?}");
        assert!(
            t0.elapsed() > Duration::from_secs(6),
            "played at its own timing"
        );
        let _ = monotonic_ns();
    }

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn the_grasp_experiment_runs_through_the_real_processes_and_agrees_with_headless() {
        let prefix = unique_prefix("graspbus");
        // Staleness relaxed: this is about the task, not the host's stalls
        // (the learner repeats a trial the daemon stopped for one).
        let config = config_file(&prefix, 50);
        let trials = std::env::temp_dir().join(format!("{prefix}trials.jsonl"));
        let (code, v) = cli_json(
            &prefix,
            &[
                "learn",
                "grasp",
                "--trials",
                "6",
                "--config",
                config.to_str().unwrap(),
                "--trials-out",
                trials.to_str().unwrap(),
            ],
        );
        assert_eq!(code, Some(0), "{v}");
        assert_eq!(v["mode"], "full_system");
        assert_eq!(v["experiment"], "fixed_object");
        // The demonstration was asked for on the bus and answered by the
        // simulated teacher (a separate process).
        let req = &v["requests"][0];
        assert_eq!(req["answered"], true, "{req}");
        let run = &v["runs"][0];
        let imitation = run["imitation_reward"].as_array().unwrap();
        let (bus, headless) = (
            imitation[0].as_f64().unwrap(),
            imitation[1].as_f64().unwrap(),
        );
        // The same demonstration imitated in both modes; the reward differs
        // only by how the arm tracked the path (the papers: about 0.92).
        assert!((0.88..0.95).contains(&bus), "{run}");
        assert!((bus - headless).abs() < 0.002, "{run}");
        // Headless with the arm in the loop (the daemon's loops and the
        // servo's dynamics in the learner's process) judges the same.
        let with_arm = imitation[2].as_f64().unwrap();
        assert!((bus - with_arm).abs() < 0.002, "{run}");
        let r = &v["arm_agreement"];
        assert_eq!(r["trials"], 7, "{r}");
        assert_eq!(r["aligned_trials"], 7, "{r}");
        assert_eq!(r["outcome_mismatches"], 0, "{r}");
        assert!(r["mean_abs_reward_diff"].as_f64().unwrap() < 0.002, "{r}");
        let a = &v["agreement"];
        assert_eq!(a["trials"], 7, "{a}");
        assert_eq!(a["daemon_refusals"], 0, "{a}");
        assert_eq!(a["outcome_mismatches"], 0, "{a}");
        assert!(a["mean_abs_reward_diff"].as_f64().unwrap() < 0.002, "{a}");
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&trials)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 7);
        for (i, l) in lines.iter().enumerate() {
            // The experiment's record of the trial, with both modes' view.
            assert_eq!(l["trial"], i, "{l}");
            assert_eq!(l["strategy"], "ExpectedDeviation", "{l}");
            assert_eq!(l["bus"]["result"], "grasped", "{l}");
            assert_eq!(l["bus"]["reward"], l["reward"], "{l}");
            assert!(l["bus"]["path_poses"].as_u64().unwrap() > 100, "{l}");
        }
        // Self-improvement: the reward rises from the imitation's.
        let best = lines
            .iter()
            .map(|l| l["reward"].as_f64().unwrap())
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(best > bus + 0.01, "best {best} after imitation {bus}");
        let _ = std::fs::remove_file(trials);
    }
}
