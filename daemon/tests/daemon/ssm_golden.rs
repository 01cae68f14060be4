//! The separation monitor against an independent reference
//! (scripts/goldens/ssm_goldens.py: scipy's bounded minimiser for the
//! nearest point of each cylinder, brentq for the largest admissible speed
//! scale, the ISO/TS 15066 formula written from the standard): 60 seeded
//! cycles with one to three obstacles, measured and unmeasured speeds.

use apprentice_daemon::config::SsmSection;
use apprentice_daemon::safety::ssm::{SeparationMonitor, SsmConfig};
use nalgebra::Vector3;
use serde::Deserialize;
use shm_schemas::{ObstacleTracks, TrackedObstacle};

const GOLDEN: &str = include_str!("../data/ssm_cases.json");

#[derive(Deserialize)]
struct Golden {
    config: Config,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Config {
    human_speed_bound_m_s: f64,
    measured_velocity_sigma_max_m_s: f64,
    sigma_factor: f64,
    intrusion_distance_m: f64,
    sensing_uncertainty_m: f64,
    robot_uncertainty_m: f64,
    robot_radius_m: f64,
    drive_latency_s: f64,
    ik_period_s: f64,
}

#[derive(Deserialize)]
struct Case {
    p_m: [f64; 3],
    v_m_s: [f64; 3],
    stop_time_s: f64,
    obstacles: Vec<Obstacle>,
    scale: f64,
    separation_m: f64,
    protective_distance_m: f64,
}

#[derive(Deserialize)]
struct Obstacle {
    base_p_m: [f64; 3],
    base_v_m_s: [f64; 3],
    position_sigma_m: f64,
    velocity_sigma_m_s: f64,
    radius_m: f64,
    height_m: f64,
    age_s: f64,
}

#[test]
fn the_monitor_matches_the_iso_ts_15066_reference_on_every_case() {
    let g: Golden = serde_json::from_str(GOLDEN).expect("tests/data/ssm_cases.json parses");
    let c = &g.config;
    let config = SsmConfig {
        section: SsmSection {
            enabled: true,
            human_speed_bound_m_s: c.human_speed_bound_m_s,
            measured_velocity_sigma_max_m_s: c.measured_velocity_sigma_max_m_s,
            sigma_factor: c.sigma_factor,
            intrusion_distance_m: c.intrusion_distance_m,
            sensing_uncertainty_m: c.sensing_uncertainty_m,
            robot_uncertainty_m: c.robot_uncertainty_m,
            robot_radius_m: c.robot_radius_m,
            link_radius_m: 0.05,
            drive_latency_s: c.drive_latency_s,
            resume_margin_m: 0.02,
            tracks_max_age_s: 1.0,
            occlusion_radius_m: 0.1,
        },
        ik_period_s: c.ik_period_s,
        joint_accel_limit_rad_s2: 8.0,
    };
    let now_ns = 10_000_000_000u64;
    let (mut stops, mut scaled) = (0, 0);
    for (i, case) in g.cases.iter().enumerate() {
        // Every track was measured in the newest frame (its age is the
        // camera's latency): the reference has no occlusion, so none is
        // coasting under the arm.
        let oldest_ns = case
            .obstacles
            .iter()
            .map(|o| now_ns - (o.age_s * 1e9).round() as u64)
            .min()
            .unwrap_or(now_ns);
        let mut tracks = ObstacleTracks {
            stamp_ns: now_ns,
            seq: 1,
            source_frame_stamp_ns: oldest_ns,
            count: case.obstacles.len() as u32,
            ..ObstacleTracks::default()
        };
        for (slot, o) in tracks.tracks.iter_mut().zip(&case.obstacles) {
            *slot = TrackedObstacle {
                base_p_m: o.base_p_m,
                base_v_m_s: o.base_v_m_s,
                position_sigma_m: o.position_sigma_m,
                velocity_sigma_m_s: o.velocity_sigma_m_s,
                radius_m: o.radius_m,
                height_m: o.height_m,
                measured_stamp_ns: now_ns - (o.age_s * 1e9).round() as u64,
                id: 1,
                class_id: 0,
            };
        }
        let mut monitor = SeparationMonitor::new(config);
        assert!(
            monitor.on_tracks(&tracks, now_ns),
            "case {i}: tracks refused"
        );
        let v = monitor.evaluate_point(
            now_ns,
            &Vector3::from(case.p_m),
            &Vector3::from(case.v_m_s),
            case.stop_time_s,
        );
        // The reference's minimiser is good to ~1e-8 m; stamps round to 1 ns.
        let tol = 1e-6;
        assert!(
            (v.scale - case.scale).abs() < tol,
            "case {i}: scale {} vs reference {}",
            v.scale,
            case.scale
        );
        assert!(
            (v.separation_m - case.separation_m).abs() < tol,
            "case {i}: S {} vs reference {}",
            v.separation_m,
            case.separation_m
        );
        assert!(
            (v.protective_distance_m - case.protective_distance_m).abs() < tol,
            "case {i}: S_p {} vs reference {}",
            v.protective_distance_m,
            case.protective_distance_m
        );
        assert_eq!(v.stopped, case.scale == 0.0, "case {i}: stop");
        stops += usize::from(v.stopped);
        scaled += usize::from(v.scale > 0.0 && v.scale < 1.0);
    }
    // The cases cover all three outcomes.
    assert!(stops >= 5 && scaled >= 10, "stops {stops}, scaled {scaled}");
}
