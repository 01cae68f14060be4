//! `apprentice-learner learn` and `teach`: paper 002, a task model from
//! stored demonstrations, and the simulated teacher that stores them.

use std::path::PathBuf;

use apprentice_daemon::tgp::mpc::utility::ObstacleDims;
use apprentice_daemon::tgp::pipeline::TaskConfig;
use apprentice_learner::bus::handoff::{Handoff, Verdict};
use apprentice_learner::lfd::demo::{DemoObstacle, Store};
use apprentice_learner::lfd::pipeline::{
    Generalise, LearnedTask, PipelineConfig, TaskReport, learn_task,
};
use apprentice_learner::lfd::teacher::{Lesson, demonstrate};
use nalgebra::Vector3;

use crate::AnyError;

#[derive(Debug, clap::Args)]
pub(crate) struct LearnArgs {
    /// Demonstration store (one directory per task).
    #[arg(long)]
    pub(crate) store: PathBuf,
    /// Task name.
    #[arg(long)]
    pub(crate) task: String,
    /// The daemon's task configuration (attraction, obstacle classes,
    /// period; default: the embedded config/task.toml).
    #[arg(long)]
    pub(crate) task_config: Option<PathBuf>,
    /// Write the model here (default: <store>/<task>/model.toml).
    #[arg(long)]
    pub(crate) model_out: Option<PathBuf>,
    /// Model id (> 0; default: with --publish one above the ids the daemon
    /// holds, else 1).
    #[arg(long)]
    pub(crate) model_id: Option<u64>,
    /// Publish the model to the daemon on the bus and wait for its verdict
    /// (exit code 3 if it refuses the model).
    #[arg(long)]
    pub(crate) publish: bool,
    /// Bus prefix (default: $APPRENTICE_BUS_PREFIX, else apprentice_).
    #[arg(long)]
    pub(crate) prefix: Option<String>,
    /// Seconds to wait for the daemon's verdict with --publish.
    #[arg(long, default_value_t = 30.0, value_parser = apprentice_daemon::numeric::timeout_s)]
    pub(crate) timeout: f64,
    /// The DMP's new start, goal and duration.
    #[command(flatten)]
    pub(crate) to: Generalise,
    /// Also draw the demonstrations, the nominal trajectory with its
    /// band and the obstacle response to this SVG file.
    #[arg(long)]
    pub(crate) plot: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn task_config(path: Option<PathBuf>) -> Result<TaskConfig, AnyError> {
    Ok(match path {
        Some(p) => TaskConfig::from_file(&p)?,
        None => TaskConfig::embedded()?,
    })
}

pub(crate) fn teach(
    store: &std::path::Path,
    task: &str,
    demos: usize,
    obstacle_demos: usize,
    seed: u64,
) -> Result<(), AnyError> {
    let config = task_config(None)?;
    let pipeline = PipelineConfig::from_task_config(&config);
    let store = Store::new(store);
    let lesson = Lesson::default();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // The teacher avoids red obstacles with its own, elongated covariance,
    // wide enough that the flange (4 cm) passes the column (5 cm) with room
    // to spare: about 15 cm between the centres across the short axis.
    let (red_name, red) = pipeline
        .classes
        .first()
        .cloned()
        .ok_or("the task config has no obstacle class")?;
    let mut teacher_red = red;
    let t = nalgebra::Matrix2::new(
        0.06f64.powi(2),
        0.3 * 0.06 * 0.045,
        0.3 * 0.06 * 0.045,
        0.045f64.powi(2),
    );
    teacher_red
        .theta_m2
        .fixed_view_mut::<2, 2>(0, 0)
        .copy_from(&t);
    for i in 0..demos {
        let s = seed + i as u64;
        let d = demonstrate(&lesson, s, None, pipeline.attraction_per_m2)?;
        let e = store.add(
            task,
            &format!("plain_{s}"),
            &d,
            &format!("teacher:{s}"),
            vec![],
            now,
        )?;
        println!(
            "stored {} ({} samples, {:.2} s)",
            e.name, e.samples, e.duration_s
        );
    }
    // Obstacles beside the path at a few places along it (phase, offset in
    // x, m): far enough out that the teacher's detour is continuous
    // (teacher::MAX_PATH_STEP_M; closer ones make it jump).
    let spots = [(0.45, 0.08), (0.55, -0.07), (0.5, 0.09), (0.6, -0.08)];
    for i in 0..obstacle_demos {
        let s = seed + 100 + i as u64;
        let (phase, offset) = spots[i % spots.len()];
        let p = lesson.path(phase);
        let y = Vector3::new(p.x + offset, p.y, 0.0);
        let d = demonstrate(
            &lesson,
            s,
            Some((&teacher_red, y)),
            pipeline.attraction_per_m2,
        )?;
        let obstacle = DemoObstacle {
            class: red_name.clone(),
            base_p_m: [y.x, y.y, y.z],
        };
        let e = store.add(
            task,
            &format!("{red_name}_{s}"),
            &d,
            &format!("teacher:{s}"),
            vec![obstacle],
            now,
        )?;
        println!(
            "stored {} ({} samples, {:.2} s, {red_name} obstacle at ({:.3}, {:.3}))",
            e.name, e.samples, e.duration_s, y.x, y.y
        );
    }
    Ok(())
}

/// `learn`; returns false when the daemon refused the published model.
pub(crate) fn learn(args: &LearnArgs) -> Result<bool, AnyError> {
    let LearnArgs {
        store: store_dir,
        task,
        task_config: task_config_path,
        model_out,
        model_id,
        publish,
        prefix,
        timeout,
        to,
        plot,
        json,
    } = args;
    let json = *json;
    if let Some(d) = to.duration_s
        && !(d.is_finite() && d > 0.0 && d <= 40.0)
    {
        return Err(format!("--duration {d}: must be a number of seconds in (0, 40]").into());
    }
    if *model_id == Some(0) {
        return Err("--model-id must be > 0".into());
    }
    if !(timeout.is_finite() && *timeout > 0.0) {
        return Err(format!("--timeout {timeout}: must be a positive number of seconds").into());
    }
    let config = task_config(task_config_path.clone())?;
    let pipeline = PipelineConfig::from_task_config(&config);
    let store = Store::new(store_dir);
    let demos = store.load(task)?;
    if demos.is_empty() {
        return Err(format!(
            "no demonstrations of task {task:?} in {} (apprentice teach list)",
            store_dir.display()
        )
        .into());
    }
    // Attach before the (long) learning, so a missing daemon or a busy
    // model publisher is reported at once.
    let mut handoff = match publish {
        true => {
            let mut h = Handoff::connect(prefix.as_deref(), "learner")?;
            h.status()?;
            Some(h)
        }
        false => None,
    };
    let t0 = std::time::Instant::now();
    let learned = learn_task(task, &demos, &pipeline)?;
    let learn_s = t0.elapsed().as_secs_f64();
    let points = learned.nominal_points(to, pipeline.period_s, pipeline.dmp_dt_s)?;
    let model_id = match (model_id, handoff.as_mut()) {
        (Some(id), _) => *id,
        (None, Some(h)) => h.next_model_id()?,
        (None, None) => 1,
    };
    let mut model = learned
        .task_model(&config, model_id, &points)
        .ok_or_else(|| {
            format!(
                "the learned task does not fit a task model ({} points, at most {}; {} DMP weights per axis, at most {})",
                points.len(),
                shm_schemas::MAX_MODEL_POINTS,
                pipeline.dmp.n_weights_per_dim,
                shm_schemas::MAX_DMP_WEIGHTS_PER_DIM
            )
        })?;
    let out = model_out
        .clone()
        .unwrap_or_else(|| store_dir.join(task).join("model.toml"));
    std::fs::write(&out, model_toml(&learned, &points, model_id))
        .map_err(|e| format!("{}: {e}", out.display()))?;
    if let Some(p) = &plot {
        let extras = apprentice_learner::plot::TaskPlotExtras {
            model_path_m: Some(&points),
            goal_m: to.goal_m,
        };
        apprentice_learner::plot::plot_task(&learned, &demos, extras, p)?;
    }
    let verdict = match handoff.as_mut() {
        Some(h) => Some(h.publish_and_wait(
            &mut model,
            std::time::Duration::from_secs_f64(*timeout),
            || {
                if !json {
                    println!(
                        "model {model_id} is valid; the daemon adopts it when the running task ends"
                    );
                }
            },
        )?),
        None => None,
    };
    let adopted = !matches!(verdict, Some(Verdict::Rejected { .. }));
    if json {
        let mut v = serde_json::to_value(&learned.report)?;
        v["model_file"] = serde_json::json!(out.display().to_string());
        v["model_id"] = serde_json::json!(model_id);
        v["model_points"] = serde_json::json!(points.len());
        v["learn_s"] = serde_json::json!(learn_s);
        v["plot_file"] = serde_json::json!(plot.as_ref().map(|p| p.display().to_string()));
        v["handoff"] = verdict_json(verdict.as_ref());
        println!("{v}");
    } else {
        print_report(&learned.report);
        println!(
            "model {model_id}: {} ({} points at {:.0} ms), learned in {learn_s:.1} s",
            out.display(),
            points.len(),
            pipeline.period_s * 1e3
        );
    }
    match &verdict {
        Some(Verdict::Adopted { .. }) if !json => {
            println!("model {model_id} adopted by the daemon")
        }
        Some(Verdict::Rejected { message, .. }) => {
            eprintln!("apprentice-learner: model {model_id} rejected by the daemon: {message}")
        }
        Some(Verdict::NoVerdict { pending }) => {
            return Err(format!(
                "model {model_id}: no verdict within {timeout} s ({})",
                if *pending {
                    "it is still pending: the running task has not ended"
                } else {
                    "the daemon neither adopted nor rejected it"
                }
            )
            .into());
        }
        _ => {}
    }
    Ok(adopted)
}

/// The hand-off outcome for `--json` (null without `--publish`).
pub(crate) fn verdict_json(v: Option<&Verdict>) -> serde_json::Value {
    use serde_json::json;
    let finite = |x: f64| if x.is_finite() { json!(x) } else { json!(null) };
    match v {
        None => json!(null),
        Some(Verdict::Adopted { waited_for_task }) => {
            json!({"outcome": "adopted", "adopted": true, "waited_for_task": waited_for_task})
        }
        Some(Verdict::Rejected {
            rejection: w,
            message,
        }) => json!({
            "outcome": "rejected", "adopted": false, "error": w.code.name(), "message": message,
            "index": w.index, "axis": w.axis, "value": finite(w.value), "limit": finite(w.limit)
        }),
        Some(Verdict::NoVerdict { pending }) => json!({
            "outcome": if *pending { "pending" } else { "timeout" }, "adopted": false
        }),
    }
}

pub(crate) fn model_toml(learned: &LearnedTask, points: &[[f64; 3]], model_id: u64) -> String {
    let mut s = format!(
        "# Learned by apprentice-learner from task {:?}: the DMP rollout of the\n# GP nominal trajectory, and theta per class from eq. 4.\nmodel_id = {model_id}\n\n[nominal]\npoints_m = [\n",
        learned.report.task
    );
    for p in points {
        s.push_str(&format!("  [{}, {}, {}],\n", p[0], p[1], p[2]));
    }
    s.push_str("]\n");
    for (name, c) in &learned.classes {
        let t = c.theta_m2;
        s.push_str(&format!(
            "\n[[obstacle_term]]\nclass = {name:?}\ntheta_m2 = [[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]]\nweight = {}\ndims = {:?}\n",
            t[(0, 0)], t[(0, 1)], t[(0, 2)], t[(1, 0)], t[(1, 1)], t[(1, 2)], t[(2, 0)], t[(2, 1)], t[(2, 2)],
            c.weight,
            match c.dims {
                ObstacleDims::Planar => "planar",
                ObstacleDims::Spatial => "spatial",
            }
        ));
        if c.dims == ObstacleDims::Spatial {
            s.push_str(&format!("top_m = {}\n", c.top_m));
        }
    }
    let d = &learned.dmp;
    let cfg = d.config();
    let v3 = |v: &[f64]| format!("[{}, {}, {}]", v[0], v[1], v[2]);
    s.push_str(&format!(
        "\n# The DMP the points are rolled out from (trained start and goal).\n[dmp]\nexecution_time_s = {}\nalpha_y = {}\nbeta_y = {}\nstart_m = {}\ngoal_m = {}\nweights = [\n",
        d.execution_time_s(),
        cfg.alpha_y,
        cfg.beta_y,
        v3(d.start()),
        v3(d.goal())
    ));
    for dim in 0..d.n_dims() {
        let row: Vec<String> = d
            .weights_of_dim(dim)
            .unwrap_or_default()
            .iter()
            .map(|w| w.to_string())
            .collect();
        s.push_str(&format!("  [{}],\n", row.join(", ")));
    }
    s.push_str("]\n");
    s
}

pub(crate) fn print_report(r: &TaskReport) {
    println!("task {}: {} demonstrations", r.task, r.demonstrations.len());
    for d in &r.demonstrations {
        let s = &d.sampling;
        println!(
            "  {:<14} {:>5} samples {:>6.2} s  dt {:.1} ms (jitter {:.2} ms, {} gaps)  {}",
            d.name,
            s.samples,
            s.duration_s,
            s.median_dt_s * 1e3,
            s.jitter_std_s * 1e3,
            s.gaps.len(),
            if d.obstacles.is_empty() {
                "nominal".to_string()
            } else {
                format!("obstacles: {}", d.obstacles.join(", "))
            }
        );
    }
    let n = &r.nominal;
    println!(
        "mimicking: GP over {} demonstrations, {:.2} s; noise {:.2} / {:.2} / {:.2} mm; length scale {:.2} / {:.2} / {:.2} s; widest band {:.2} mm at {:.2} s",
        n.demonstrations,
        n.duration_s,
        n.noise_std_m[0] * 1e3,
        n.noise_std_m[1] * 1e3,
        n.noise_std_m[2] * 1e3,
        n.length_scale_s[0],
        n.length_scale_s[1],
        n.length_scale_s[2],
        n.max_std_m * 1e3,
        n.max_std_at_s
    );
    println!(
        "imitation: DMP with {} weights per axis reproduces the nominal within {:.3} mm (rms {:.3} mm)",
        r.dmp.weights_per_dim,
        r.dmp.reproduction_max_error_m * 1e3,
        r.dmp.reproduction_rms_error_m * 1e3
    );
    for c in &r.classes {
        if !c.learned {
            println!(
                "emulation: class {} from {} demonstrations: theta not learned, kept (sigma {:.1} x {:.1} cm): {}",
                c.class,
                c.demonstrations,
                c.sigma_principal_m[0] * 100.0,
                c.sigma_principal_m[1] * 100.0,
                c.not_learned.as_deref().unwrap_or("no reason given")
            );
            continue;
        }
        println!(
            "emulation: class {} from {} demonstrations: sigma {:.1} x {:.1} cm, major axis {:.0} deg; loss {:.2} -> {:.2} mm; MSE_R {:.2e} m^2, Pr {:.1} %",
            c.class,
            c.demonstrations,
            c.sigma_principal_m[0] * 100.0,
            c.sigma_principal_m[1] * 100.0,
            c.major_axis_deg,
            c.loss_start_m * 1e3,
            c.loss_m * 1e3,
            c.mse_r_m2,
            c.pr_percent
        );
        for d in &c.deviations {
            println!(
                "  {:<14} deviates up to {:.1} mm from the nominal (at {:.3}, {:.3}, {:.3}); reproduced within {:.1} mm (rms {:.2} mm)",
                d.demo,
                d.max_deviation_m * 1e3,
                d.at_m[0],
                d.at_m[1],
                d.at_m[2],
                d.max_reproduction_error_m * 1e3,
                d.mse_u_m2.sqrt() * 1e3
            );
        }
    }
}
