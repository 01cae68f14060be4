//! Behaviour of the 50 Hz task-generation pipeline (tracker -> Kalman ->
//! MPC): the embedded config, exact nominal tracking without obstacles,
//! avoidance of a static obstacle seen through synthetic camera frames
//! (rendered here, independently of the tracker), setpoint invariants, and
//! the allocation count of steady-state `on_frame` + `step`.

use apprentice_daemon::rt::alloc_counter::{count_allocations_in, thread_heap_allocations};

use apprentice_daemon::tgp::pipeline::{
    StartError, TaskConfig, TaskGenerator, TaskOutput, TaskStatus,
};
use nalgebra::Vector3;

// The crate's counting allocator; each test thread reads its own count.

/// Runs `f`, counting its heap allocations on this thread when `on`.
fn counted<R>(on: bool, f: impl FnOnce() -> R) -> R {
    if on { count_allocations_in(f) } else { f() }
}

// ---- helpers ----

const PERIOD_NS: u64 = 20_000_000;
const T0_NS: u64 = 1_000_000_000;

use crate::common::Scene;

const RED: [u8; 3] = [210, 30, 30];

/// Runs the task to the end (or `max_steps`), a frame every other step
/// (25 Hz) when `obstacle` is given. Returns every output.
fn run(
    cfg: &TaskConfig,
    obstacle: Option<(f64, f64)>,
    max_steps: usize,
) -> (TaskGenerator, Vec<TaskOutput>) {
    let mut tg = TaskGenerator::new(cfg).unwrap();
    let start = tg.nominal()[0];
    tg.start(T0_NS, start).unwrap();
    let mut scene = Scene::new();
    let class = &cfg.tracker.classes[0];
    let mut outs = Vec::new();
    for k in 1..=max_steps {
        let now = T0_NS + k as u64 * PERIOD_NS;
        if let Some((x, y)) = obstacle
            && k % 2 == 0
        {
            let h = scene.render(now - 1, &[(x, y, class.radius_m, class.height_m, RED)]);
            tg.on_frame(&h, &scene.image).unwrap();
        }
        let out = tg.step(now);
        let done = out.status == TaskStatus::Finished;
        outs.push(out);
        if done {
            break;
        }
    }
    (tg, outs)
}

fn assert_valid_setpoints(cfg: &TaskConfig, start: Vector3<f64>, outs: &[TaskOutput]) {
    let mut prev = start;
    let (lo, hi, a) = (
        cfg.mpc.workspace_min_m,
        cfg.mpc.workspace_max_m,
        cfg.mpc.max_action_m,
    );
    for (k, o) in outs.iter().enumerate() {
        let p = o.base_p_ee_m;
        for i in 0..3 {
            assert!(p[i].is_finite(), "step {k}: not finite");
            assert!(
                p[i] >= lo[i] - 1e-9 && p[i] <= hi[i] + 1e-9,
                "step {k}: {p} outside"
            );
            assert!(
                (p[i] - prev[i]).abs() <= a[i] + 1e-9,
                "step {k}: step {}",
                p - prev
            );
        }
        let v_fd = (p - prev) / 0.02;
        assert!((o.base_v_ee_m_s - v_fd).norm() < 1e-9, "step {k}: velocity");
        prev = p;
    }
}

// ---- tests ----

#[test]
fn embedded_config_is_valid_and_matches_the_sim_world_scene() {
    let cfg = TaskConfig::embedded().unwrap();
    assert_eq!(cfg.kalman.dt_s, cfg.period_s);
    // The obstacle classes are world.toml's (colour, radius, height).
    let world: toml::Value = toml::from_str(include_str!("../../../config/world.toml")).unwrap();
    let classes = world["obstacle_class"].as_array().unwrap();
    assert_eq!(classes.len(), cfg.tracker.classes.len());
    for (w, c) in classes.iter().zip(&cfg.tracker.classes) {
        assert_eq!(w["name"].as_str().unwrap(), c.name);
        assert_eq!(w["radius_m"].as_float().unwrap(), c.radius_m);
        assert_eq!(w["height_m"].as_float().unwrap(), c.height_m);
        let rgb: Vec<u8> = w["colour_rgb"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_integer().unwrap() as u8)
            .collect();
        assert_eq!(rgb, c.rgb);
    }
    // Every class's term keeps the flange outside radius + flange radius.
    for (i, c) in cfg.tracker.classes.iter().enumerate() {
        let clearance = cfg.class_clearance_m(i).unwrap();
        assert!(
            clearance > c.radius_m + cfg.task.flange_radius_m,
            "{}",
            c.name
        );
    }
    // The grasp and release waypoints satisfy the sim's rules.
    let obj = world["object"]["position_m"].as_array().unwrap();
    let obj_h = world["object"]["height_m"].as_float().unwrap();
    let grasp = cfg
        .task
        .waypoints
        .iter()
        .find(|w| w.name == "grasp")
        .unwrap();
    let top = Vector3::new(
        obj[0].as_float().unwrap(),
        obj[1].as_float().unwrap(),
        obj_h,
    );
    assert!((Vector3::from(grasp.p_m) - top).norm() < 0.02 - cfg.task.arrival_tolerance_m);
    let goal = &world["goal"];
    let release = cfg
        .task
        .waypoints
        .iter()
        .find(|w| w.name == "release")
        .unwrap();
    let release_z = goal["height_m"].as_float().unwrap() + obj_h + 0.02;
    assert!(release.p_m[2] + cfg.task.arrival_tolerance_m < release_z);
    let g = goal["position_m"].as_array().unwrap();
    assert!((release.p_m[0] - g[0].as_float().unwrap()).abs() < 0.03);
    assert!((release.p_m[1] - g[1].as_float().unwrap()).abs() < 0.03);
    TaskGenerator::new(&cfg).unwrap();
}

#[test]
fn config_errors_name_the_key() {
    let text = include_str!("../../../config/task.toml");
    let e = TaskConfig::parse(&text.replace("weight = 83.68", "weight = 0.5"), "t.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("t.toml") && e.contains("obstacle_term[0].weight"),
        "{e}"
    );
    let e = TaskConfig::parse(&text.replace("dt_s = 0.02", "dt_s = 0.01"), "t.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("kalman.dt_s"), "{e}");
    let e = TaskConfig::parse(
        &text.replace("cruise_speed_m_s = 0.2", "cruise_speed_m_s = 0.5"),
        "t.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("task.cruise_speed_m_s"), "{e}");
    let e = TaskConfig::parse(
        &text.replace("sigma_z_m = 0.032", "sigma_z_m = -1"),
        "t.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("obstacle_term[0].sigma_z_m"), "{e}");
    let e = TaskConfig::parse(
        &text.replace("max_retime_s = 3.0", "max_retime_s = nan"),
        "t.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("task.max_retime_s"), "{e}");
    // The MPC's own ranges are the file's too (mutation round 5: a NaN
    // smoothness weight passed the learner, which builds no MPC).
    for (from, to, key) in [
        (
            "smoothness_per_m2 = 20.0",
            "smoothness_per_m2 = nan",
            "mpc.smoothness_per_m2",
        ),
        (
            "attraction_per_m2 = 100.0",
            "attraction_per_m2 = -1.0",
            "mpc.attraction_per_m2",
        ),
        (
            "trust_region_m = 0.05",
            "trust_region_m = inf",
            "mpc.trust_region_m",
        ),
        (
            "max_deviation_m = 0.3",
            "max_deviation_m = 0.0",
            "mpc.max_deviation_m",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        let e = TaskConfig::parse(&text.replace(from, to), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml") && e.contains(key), "{to}: {e}");
    }
    let e = TaskConfig::parse(&format!("{text}\nbogus = 1\n"), "t.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bogus"), "{e}");
}

#[test]
fn start_far_from_the_nominal_start_is_refused() {
    let cfg = TaskConfig::embedded().unwrap();
    let mut tg = TaskGenerator::new(&cfg).unwrap();
    assert_eq!(tg.step(T0_NS).status, TaskStatus::Idle);
    let far = tg.nominal()[0] + Vector3::new(0.1, 0.0, 0.0);
    assert!(matches!(
        tg.start(T0_NS, far),
        Err(StartError::FarFromStart { .. })
    ));
}

#[test]
fn a_column_term_whose_pass_over_the_top_would_not_keep_the_margin_is_refused() {
    // The shipped sigma_z (32 mm) keeps the flange sphere + the daemon's
    // raised margin (0.06 m, [ssm]) above both tops: 0.111 and 0.105 m.
    let mut cfg = TaskConfig::embedded().unwrap();
    cfg.task.min_clearance_margin_m = 0.06;
    assert!(TaskGenerator::new(&cfg).is_ok());
    // The former 20 mm gives 0.075 / 0.071 m: the path passed 3 cm over a
    // column's top, inside the monitor's stop distance of one under it.
    let text = apprentice_daemon::tgp::pipeline::EMBEDDED_TASK_TOML
        .replace("sigma_z_m = 0.032", "sigma_z_m = 0.02");
    let mut cfg = TaskConfig::parse(&text, "t.toml").unwrap();
    cfg.task.min_clearance_margin_m = 0.06;
    let e = TaskGenerator::new(&cfg).unwrap_err().to_string();
    assert!(
        e.contains("obstacle_term[0].sigma_z_m") && e.contains("above the top"),
        "{e}"
    );
}

#[test]
fn an_sqp_budget_of_2_pow_63_is_refused_with_its_key() {
    // toml 0.9 reads 9223372036854775808 (beyond TOML's i64) into a usize.
    let text = apprentice_daemon::tgp::pipeline::EMBEDDED_TASK_TOML.replacen(
        "sqp_iterations = 2",
        "sqp_iterations = 9223372036854775808",
        1,
    );
    let e = TaskConfig::parse(&text, "t.toml").unwrap_err().to_string();
    assert!(
        e.contains("t.toml") && e.contains("mpc.sqp_iterations"),
        "{e}"
    );
}

#[test]
fn without_obstacles_the_setpoints_follow_the_nominal_exactly_and_finish() {
    let cfg = TaskConfig::embedded().unwrap();
    let n = TaskGenerator::new(&cfg).unwrap().nominal().len();
    let (tg, outs) = run(&cfg, None, n + 10);
    let nominal = tg.nominal().to_vec();
    assert_eq!(outs.last().unwrap().status, TaskStatus::Finished);
    // One setpoint per nominal sample after the start, no waiting needed.
    assert_eq!(outs.len(), n - 1);
    for (k, o) in outs.iter().enumerate() {
        assert_eq!(o.diag.nominal_index, k + 1);
        assert!(
            (o.base_p_ee_m - nominal[k + 1]).norm() < 1e-9,
            "step {k}: {} vs {}",
            o.base_p_ee_m,
            nominal[k + 1]
        );
        assert_eq!(o.diag.tracks, 0);
        if k + 2 < outs.len() {
            assert_eq!(o.status, TaskStatus::Planned);
        }
    }
    assert_valid_setpoints(&cfg, nominal[0], &outs);
}

#[test]
fn a_static_obstacle_on_the_path_causes_a_deviation_that_keeps_the_clearance() {
    // The transfer at 13 cm, below the column's top (the shipped one
    // passes over it at 27 cm): the MPC must steer around or over.
    let mut cfg = TaskConfig::embedded().unwrap();
    assert_eq!(cfg.set_transfer_z_m(0.13), 3);
    let n = TaskGenerator::new(&cfg).unwrap().nominal().len();
    // On the transfer from above the object (0.45, 0.2) to above the goal
    // (0.45, -0.25), slightly off-centre.
    let obstacle = (0.455, -0.02);
    let (tg, outs) = run(&cfg, Some(obstacle), 2 * n);
    assert_eq!(outs.last().unwrap().status, TaskStatus::Finished);
    // The red class is a column (a spatial term with a height): the plan
    // may pass beside it or over it. Over: the flange sphere clears the
    // top. Beside: the planar distance keeps radius + flange + margin.
    let class = &cfg.tracker.classes[0];
    let over_z = cfg.tracker.table_z_m + class.height_m + cfg.task.flange_radius_m;
    let planar = |o: &TaskOutput| {
        (o.base_p_ee_m.xy() - Vector3::new(obstacle.0, obstacle.1, 0.0).xy()).norm()
    };
    let min_d = outs
        .iter()
        .filter(|o| o.base_p_ee_m.z < over_z)
        .map(planar)
        .fold(f64::INFINITY, f64::min);
    let passed_over = outs
        .iter()
        .any(|o| planar(o) < class.radius_m && o.base_p_ee_m.z >= over_z);
    let max_dev = outs
        .iter()
        .map(|o| {
            tg.nominal()
                .iter()
                .map(|p| (p - o.base_p_ee_m).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    let clearance = cfg.class_clearance_m(0).unwrap();
    let contact = class.radius_m + cfg.task.flange_radius_m;
    let need = contact + cfg.task.min_clearance_margin_m;
    println!(
        "static obstacle: min planar distance below {over_z:.3} m {min_d:.4} m, passed over \
         {passed_over}, equilibrium clearance {clearance:.4} m, contact at {contact:.3} m, \
         largest deviation {max_dev:.4} m, {} steps (nominal {n})",
        outs.len()
    );
    assert!(max_dev > 0.05, "no deviation");
    // Lifting 6 cm over the 0.15 m column costs less than a 0.16 m detour.
    assert!(passed_over, "the plan did not pass over the column");
    // Below the top the pass keeps the required clearance, with small slack
    // for the tracker's pixel quantisation.
    assert!(min_d >= need - 0.005, "{min_d} < {need}");
    assert!(outs.iter().any(|o| o.diag.tracks == 1));
    assert_valid_setpoints(&cfg, tg.nominal()[0], &outs);
}

#[test]
fn setpoints_stay_valid_with_an_obstacle_jumping_around() {
    let cfg = TaskConfig::embedded().unwrap();
    let mut tg = TaskGenerator::new(&cfg).unwrap();
    let start = tg.nominal()[0];
    tg.start(T0_NS, start).unwrap();
    let mut scene = Scene::new();
    let mut outs = Vec::new();
    let c = &cfg.tracker.classes[0];
    for k in 1..=900u64 {
        let now = T0_NS + k * PERIOD_NS;
        // A teleporting obstacle (worst case for the filter and the warm
        // start): a new spot near the path every 0.4 s.
        let phase = (k / 20) as f64;
        let x = 0.45 + 0.05 * (phase * 1.7).sin();
        let y = 0.2 * (phase * 0.9).cos();
        let h = scene.render(now - 1, &[(x, y, c.radius_m, c.height_m, RED)]);
        tg.on_frame(&h, &scene.image).unwrap();
        outs.push(tg.step(now));
    }
    assert_valid_setpoints(&cfg, start, &outs);
}

#[test]
fn steady_state_frame_and_step_allocate_only_clarabels_timer_without_the_task_pool() {
    let cfg = TaskConfig::embedded().unwrap();
    let mut tg = TaskGenerator::new(&cfg).unwrap();
    let start = tg.nominal()[0];
    tg.start(T0_NS, start).unwrap();
    let mut scene = Scene::new();
    let c = &cfg.tracker.classes[0];
    let (mut frame_allocs, mut step_allocs, mut solves, mut frames) = (0u64, 0u64, 0u64, 0u64);
    let steps = tg.nominal().len() as u64;
    for k in 1..=steps {
        let now = T0_NS + k * PERIOD_NS;
        let y = 0.2 * (k as f64 * 0.01).sin();
        let mut header = None;
        if k % 2 == 0 {
            header = Some(scene.render(now - 1, &[(0.45, y, c.radius_m, c.height_m, RED)]));
        }
        let counting = k > 10;
        let a0 = thread_heap_allocations();
        if let Some(h) = header {
            counted(counting, || tg.on_frame(&h, &scene.image)).unwrap();
        }
        let after_frame = thread_heap_allocations() - a0;
        let out = counted(counting, || tg.step(now));
        if counting {
            frames += header.is_some() as u64;
            frame_allocs += after_frame;
            step_allocs += thread_heap_allocations() - a0 - after_frame;
            solves += out.diag.qp_solves as u64;
        }
    }
    println!(
        "allocations over {} steps: on_frame {frame_allocs} ({frames} frames), step {step_allocs} \
         over {solves} QP solves",
        steps - 10
    );
    assert_eq!(frame_allocs, 0, "on_frame allocated");
    // Without the task thread's pool, clarabel 0.11's solve allocates once
    // (its solve timer; see tests/daemon/mpc.rs); clarabel is only the fallback of
    // the exact QP paths, so `solves` is usually 0. tests/task_step_alloc.rs
    // proves the pooled step reaches the heap never.
    assert_eq!(
        step_allocs, solves,
        "step allocated beyond clarabel's timer"
    );
}
