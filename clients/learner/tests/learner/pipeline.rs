//! The whole pipeline on the simulated teacher's demonstrations (as
//! `apprentice teach teacher` stores them): the report's figures, the
//! teacher's covariance recovered, a model that ends at a new goal.

use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_learner::lfd::demo::{DemoEntry, DemoObstacle, Demonstration};
use apprentice_learner::lfd::pipeline::{Generalise, PipelineConfig, PipelineError, learn_task};
use apprentice_learner::lfd::teacher::{Lesson, demonstrate};
use nalgebra::{Matrix2, Vector3};

fn entry(name: &str, d: &Demonstration, obstacles: Vec<DemoObstacle>) -> DemoEntry {
    DemoEntry {
        name: name.into(),
        file: format!("{name}.csv"),
        source: "teacher".into(),
        stored_unix_s: 0,
        samples: d.len(),
        duration_s: d.duration_s(),
        obstacles,
    }
}

#[test]
fn the_teachers_task_is_learned_and_generalises_to_a_new_goal() {
    let config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
    let lesson = Lesson::default();
    let (red_name, red) = config.classes[0].clone();
    let mut teacher = red;
    let theta = Matrix2::new(
        0.035f64.powi(2),
        0.3 * 0.035 * 0.025,
        0.3 * 0.035 * 0.025,
        0.025f64.powi(2),
    );
    teacher
        .theta_m2
        .fixed_view_mut::<2, 2>(0, 0)
        .copy_from(&theta);
    let mut demos = Vec::new();
    for s in 1..=4 {
        let d = demonstrate(&lesson, s, None, config.attraction_per_m2).unwrap();
        demos.push((entry(&format!("plain_{s}"), &d, vec![]), d));
    }
    for (s, (phase, offset)) in [
        (101, (0.45, 0.05)),
        (102, (0.5, -0.05)),
        (103, (0.55, 0.05)),
    ] {
        let p = lesson.path(phase);
        let y = Vector3::new(p.x + offset, p.y, 0.0);
        let d = demonstrate(&lesson, s, Some((&teacher, y)), config.attraction_per_m2).unwrap();
        let o = DemoObstacle {
            class: red_name.clone(),
            base_p_m: [y.x, y.y, y.z],
        };
        demos.push((entry(&format!("red_{s}"), &d, vec![o]), d));
    }
    let learned = learn_task("transfer", &demos, &config).unwrap();
    let r = &learned.report;
    println!("{}", serde_json::to_string_pretty(r).unwrap());
    // Mimicking: the teacher's noise (1.5 mm per axis) is what the GP finds.
    for a in 0..3 {
        assert!(
            (r.nominal.noise_std_m[a] / lesson.noise_m - 1.0).abs() < 0.2,
            "axis {a}: {:?}",
            r.nominal.noise_std_m
        );
    }
    // Imitation: the DMP reproduces the nominal within 1 mm.
    assert!(
        r.dmp.reproduction_max_error_m < 1e-3,
        "{}",
        r.dmp.reproduction_max_error_m
    );
    // Emulation: the teacher's covariance, and the paper's figures.
    let red_report = &r.classes[0];
    assert!(red_report.learned && red_report.demonstrations == 3);
    let t = red_report.theta_xy_m2;
    let learned_theta = Matrix2::new(t[0][0], t[0][1], t[1][0], t[1][1]);
    let rel = (learned_theta - theta).norm() / theta.norm();
    println!("teacher theta recovered within {:.1} %", rel * 100.0);
    assert!(rel < 0.15, "{learned_theta} vs {theta}");
    assert!(
        red_report.pr_percent >= 77.0,
        "Pr {}",
        red_report.pr_percent
    );
    // The paper's MSE_R, 5.7e-5 (their footnote 2; ours in m^2).
    assert!(
        red_report.mse_r_m2 <= 5.7e-5,
        "MSE_R {}",
        red_report.mse_r_m2
    );
    // Blue was never shown: kept as configured.
    assert!(!r.classes[1].learned);
    assert_eq!(learned.classes[1].1, config.classes[1].1);
    // Generalisation: the model's nominal ends at a new goal, one point per
    // task period, each step within the MPC's action bound.
    let goal = [0.40, -0.20, 0.15];
    let pts = learned
        .nominal_points(
            &Generalise {
                goal_m: Some(goal),
                ..Generalise::default()
            },
            config.period_s,
            config.dmp_dt_s,
        )
        .unwrap();
    let end = pts.last().unwrap();
    let miss =
        ((end[0] - goal[0]).powi(2) + (end[1] - goal[1]).powi(2) + (end[2] - goal[2]).powi(2))
            .sqrt();
    println!(
        "new goal missed by {:.2} mm over {} points",
        miss * 1e3,
        pts.len()
    );
    assert!(miss < 1e-3);
    // The plot (`learn demos --plot`): every kind of mark in the legend,
    // the model's path to the new goal drawn and the goal marked.
    let path =
        std::env::temp_dir().join(format!("apprentice_task_plot_{}.svg", std::process::id()));
    let extras = apprentice_learner::plot::TaskPlotExtras {
        model_path_m: Some(&pts),
        goal_m: Some(goal),
    };
    apprentice_learner::plot::plot_task(&learned, &demos, extras, &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    crate::plots::check_plot(
        &svg,
        &[
            "demonstration, no obstacle",
            "demonstration around obstacles",
            "nominal (GP mean)",
            "learned utility's solution (eq. 4) for a demonstration's obstacles",
            "learned 1-sigma ellipse of the obstacle's class",
            "obstacle",
            "the model's path (DMP) to the requested start and goal",
            "requested goal",
            "demonstration samples",
            "2-sigma band",
        ],
    );
    // A new start and duration too: from it, one point per period, coming
    // to rest at the goal (the DMP's phase ends at 0.01, not 0: the last
    // period still moves ~0.14 mm, 7 mm/s).
    let to = Generalise {
        start_m: Some([0.5, 0.15, 0.2]),
        goal_m: Some(goal),
        duration_s: Some(3.0),
    };
    let slow = learned
        .nominal_points(&to, config.period_s, config.dmp_dt_s)
        .unwrap();
    assert_eq!(slow[0], [0.5, 0.15, 0.2]);
    assert_eq!(slow.len(), 151, "3 s at 20 ms");
    let n = slow.len();
    let last_step = (0..3)
        .map(|a| (slow[n - 1][a] - slow[n - 2][a]).abs())
        .fold(0.0, f64::max);
    assert!(
        last_step < 2e-4,
        "still moving at the goal: {last_step} m per period"
    );
    let peak = slow
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|a| (w[1][a] - w[0][a]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(last_step < 0.05 * peak, "{last_step} vs peak {peak}");
    for w in pts.windows(2) {
        for a in 0..3 {
            assert!(
                (w[1][a] - w[0][a]).abs() <= 0.011,
                "step {:?} -> {:?}",
                w[0],
                w[1]
            );
        }
    }
}

#[test]
fn the_teacher_refuses_an_obstacle_its_avoidance_would_jump_around() {
    let config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
    let lesson = Lesson::default();
    // The bundled teacher's covariance (6 x 4.5 cm, rho 0.3).
    let theta = Matrix2::new(
        0.0036,
        0.3 * 0.06 * 0.045,
        0.3 * 0.06 * 0.045,
        0.045f64.powi(2),
    );
    let red = apprentice_learner::lfd::emulation::with_planar_theta(&config.classes[0].1, &theta);
    // 2 cm beside the path: eq. 3's branch folds and the detour snaps back.
    let p = lesson.path(0.55);
    let close = Vector3::new(p.x + 0.02, p.y, 0.0);
    let Err(e) = demonstrate(&lesson, 7, Some((&red, close)), config.attraction_per_m2) else {
        panic!("a demonstration with a jump was recorded");
    };
    assert!(
        matches!(e, apprentice_learner::lfd::emulation::EmulationError::TeacherJump { step_m, .. } if step_m > 0.05),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("place the obstacle further from the path"),
        "{e}"
    );
    // 9 cm beside it the detour is continuous.
    let far = Vector3::new(p.x + 0.09, p.y, 0.0);
    let d = demonstrate(&lesson, 7, Some((&red, far)), config.attraction_per_m2).unwrap();
    let fastest = d
        .base_p_m
        .windows(2)
        .zip(d.t_s.windows(2))
        .map(|(p, t)| {
            let s = ((p[1][0] - p[0][0]).powi(2) + (p[1][1] - p[0][1]).powi(2)).sqrt();
            s / (t[1] - t[0])
        })
        .fold(0.0, f64::max);
    assert!(fastest < 2.5, "{fastest} m/s in the table plane");
}

#[test]
fn a_task_without_nominal_demonstrations_or_with_an_unknown_class_is_refused() {
    let config = PipelineConfig::from_task_config(&TaskConfig::embedded().unwrap());
    let lesson = Lesson::default();
    let d = demonstrate(&lesson, 1, None, config.attraction_per_m2).unwrap();
    let o = DemoObstacle {
        class: "green".into(),
        base_p_m: [0.4, 0.0, 0.0],
    };
    let e = learn_task("t", &[(entry("a", &d, vec![o]), d.clone())], &config).unwrap_err();
    assert!(matches!(e, PipelineError::UnknownClass { .. }), "{e}");
    assert!(e.to_string().contains("green"));
    let o = DemoObstacle {
        class: "red".into(),
        base_p_m: [0.4, 0.0, 0.0],
    };
    let e = learn_task("t", &[(entry("a", &d, vec![o]), d)], &config).unwrap_err();
    assert!(matches!(e, PipelineError::NoNominalDemonstrations), "{e}");
}
