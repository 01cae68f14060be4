//! The whole learning pipeline of one task (paper 002, sections 3-4):
//! demonstrations without obstacles -> the nominal trajectory (GP,
//! mimicking) -> a DMP trained on it (imitation, to new goals) ->
//! demonstrations with static obstacles -> theta per obstacle class
//! (emulation, eq. 4). The result is a task model in the file format of
//! `apprentice model push` plus a report of every figure.

use apprentice_daemon::tgp::mpc::utility::ObstacleClass;
use apprentice_daemon::tgp::pipeline::{TaskConfig, task_model_from_parts};
use nalgebra::{Matrix2, Vector3};
use serde::Serialize;
use shm_schemas::TaskModel;

use crate::lfd::demo::{DemoEntry, Demonstration, SamplingReport};
use crate::lfd::dmp::{Dmp, DmpConfig, DmpError};
use crate::lfd::emulation::{
    EmulationError, LearnOptions, MIN_LOSS_RISE, ObstacleDemo, SENSITIVITY_STEP, StaticObstacle,
    Utility, demo_figures, learn_theta, mse_r, pr_percent,
};
use crate::lfd::nominal::{NominalError, NominalOptions, nominal_trajectory};

/// Why a task cannot be learned.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// No demonstration without obstacles (the nominal needs some).
    #[error(
        "task has no demonstration without obstacles: the nominal trajectory needs at least one"
    )]
    NoNominalDemonstrations,
    /// A demonstration names an obstacle class the task model does not have.
    #[error("demonstration {demo:?}: obstacle class {class:?} is not one of {known:?}")]
    UnknownClass {
        /// The demonstration.
        demo: String,
        /// The class it names.
        class: String,
        /// The classes of the task model.
        known: Vec<String>,
    },
    /// Mimicking failed.
    #[error("nominal trajectory: {0}")]
    Nominal(#[from] NominalError),
    /// Imitation failed.
    #[error("DMP: {0}")]
    Dmp(#[from] DmpError),
    /// Emulation failed.
    #[error("obstacle terms: {0}")]
    Emulation(#[from] EmulationError),
}

/// Settings of [`learn_task`].
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// GP settings.
    pub nominal: NominalOptions,
    /// DMP settings.
    pub dmp: DmpConfig,
    /// DMP integration step, s (the reference integrator lags one step:
    /// keep it small).
    pub dmp_dt_s: f64,
    /// Period of the model's nominal points, s (the daemon's task period).
    pub period_s: f64,
    /// Attraction weight of the utility function, 1/m^2 (the MPC's).
    pub attraction_per_m2: f64,
    /// Class names and their current terms (start of the search; classes
    /// without demonstrations keep them).
    pub classes: Vec<(String, ObstacleClass)>,
    /// Eq. 4 search settings.
    pub learn: LearnOptions,
}

impl PipelineConfig {
    /// From the daemon's task configuration (the MPC's attraction and
    /// obstacle terms), with the DMP and GP defaults.
    pub fn from_task_config(task: &apprentice_daemon::tgp::pipeline::TaskConfig) -> Self {
        let classes = task
            .obstacle_term
            .iter()
            .map(|t| t.class.clone())
            .zip(task.obstacle_classes())
            .collect();
        Self {
            nominal: NominalOptions {
                samples: 201,
                ..NominalOptions::default()
            },
            dmp: DmpConfig {
                n_weights_per_dim: 30,
                ..DmpConfig::default()
            },
            dmp_dt_s: 0.001,
            period_s: task.period_s,
            attraction_per_m2: task.mpc.attraction_per_m2,
            classes,
            learn: LearnOptions::default(),
        }
    }
}

/// One demonstration in the report.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// Name.
    pub name: String,
    /// Provenance.
    pub source: String,
    /// Obstacle classes present (empty: a nominal demonstration).
    pub obstacles: Vec<String>,
    /// Sampling figures.
    pub sampling: SamplingReport,
}

/// The nominal trajectory in the report.
#[derive(Debug, Clone, Serialize)]
pub struct NominalReport {
    /// Demonstrations regressed.
    pub demonstrations: usize,
    /// Mean duration, s.
    pub duration_s: f64,
    /// Measurement noise per axis the GP found, m.
    pub noise_std_m: [f64; 3],
    /// GP length scale per axis, s.
    pub length_scale_s: [f64; 3],
    /// Largest standard deviation of the mean, m, and the time it occurs, s.
    pub max_std_m: f64,
    /// Time of that largest standard deviation, s.
    pub max_std_at_s: f64,
}

/// The DMP in the report.
#[derive(Debug, Clone, Serialize)]
pub struct DmpReport {
    /// Weights per dimension.
    pub weights_per_dim: usize,
    /// Largest distance of the reproduction (original start and goal) from
    /// the nominal trajectory, m.
    pub reproduction_max_error_m: f64,
    /// Its RMS, m.
    pub reproduction_rms_error_m: f64,
}

/// One obstacle class in the report.
#[derive(Debug, Clone, Serialize)]
pub struct ClassReport {
    /// Class name.
    pub class: String,
    /// Demonstrations that show it.
    pub demonstrations: usize,
    /// Learned (or kept) table-plane covariance, m^2.
    pub theta_xy_m2: [[f64; 2]; 2],
    /// Standard deviations along the principal axes, m (major, minor).
    pub sigma_principal_m: [f64; 2],
    /// Angle of the major axis from the base x axis, degrees.
    pub major_axis_deg: f64,
    /// Whether theta was learned (false: kept as given, see `not_learned`).
    pub learned: bool,
    /// Eq. 4's loss (mean per sample, m) at the start and at the end.
    pub loss_start_m: f64,
    /// The same at the learned theta, m.
    pub loss_m: f64,
    /// Mean MSE_U over its demonstrations (the paper's MSE_R), m^2.
    pub mse_r_m2: f64,
    /// The paper's Pr, %.
    pub pr_percent: f64,
    /// Per demonstration: the largest deviation of the demonstration from
    /// the nominal, m, and of the reproduction from the demonstration, m.
    pub deviations: Vec<DeviationReport>,
    /// Relative rise of eq. 4's loss for a 10 % change of the major and
    /// the minor sigma ([`crate::lfd::emulation::Sensitivity`]); `None`
    /// where theta was not searched.
    pub sensitivity: Option<[f64; 2]>,
    /// Why theta was not learned (kept as configured), if it was not.
    pub not_learned: Option<String>,
}

/// Where a demonstration with an obstacle deviates, and how well the
/// learned utility reproduces it.
#[derive(Debug, Clone, Serialize)]
pub struct DeviationReport {
    /// The demonstration.
    pub demo: String,
    /// Largest distance of the demonstration from the nominal trajectory, m.
    pub max_deviation_m: f64,
    /// The demonstration's point where it occurs, base frame, m.
    pub at_m: [f64; 3],
    /// Largest distance of a demonstration sample from the reproduction
    /// zeta_U over the DTW alignment MSE_R is computed on, m
    /// ([`crate::lfd::emulation::aligned_error`]).
    pub max_reproduction_error_m: f64,
    /// Footnote 2's MSE_d of this demonstration, m^2.
    pub mse_d_m2: f64,
    /// Its MSE_U (over the same alignment as `max_reproduction_error_m`,
    /// so `sqrt(mse_u_m2) <= max_reproduction_error_m`), m^2.
    pub mse_u_m2: f64,
}

/// Everything `apprentice learn` reports.
#[derive(Debug, Clone, Serialize)]
pub struct TaskReport {
    /// The task.
    pub task: String,
    /// The demonstrations used.
    pub demonstrations: Vec<DemoReport>,
    /// Mimicking.
    pub nominal: NominalReport,
    /// Imitation.
    pub dmp: DmpReport,
    /// Emulation, per class (in the task model's class order).
    pub classes: Vec<ClassReport>,
}

/// Where and how fast the learned task is to run (imitation: the DMP to a
/// new start, goal and duration); `None` keeps the demonstrated one. Also
/// the `--goal / --start / --duration` options of `apprentice learn` and
/// `apprentice-learner learn`.
#[derive(Debug, Clone, Copy, Default, PartialEq, clap::Args)]
pub struct Generalise {
    /// Generalise from this start, base frame, m: x,y,z (default: the
    /// demonstrated start).
    #[arg(long = "start", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub start_m: Option<[f64; 3]>,
    /// Generalise to this goal, base frame, m: x,y,z (default: the
    /// demonstrated goal).
    #[arg(long = "goal", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub goal_m: Option<[f64; 3]>,
    /// Take this long, s, in (0, 40] (default: the demonstrated duration).
    #[arg(long = "duration", value_parser = apprentice_daemon::numeric::timeout_s)]
    pub duration_s: Option<f64>,
}

impl Generalise {
    /// The same options as command-line arguments (to pass them on).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        for (flag, v) in [("--goal", self.goal_m), ("--start", self.start_m)] {
            if let Some(p) = v {
                a.push(flag.to_owned());
                a.push(format!("{},{},{}", p[0], p[1], p[2]));
            }
        }
        if let Some(d) = self.duration_s {
            a.push("--duration".to_owned());
            a.push(d.to_string());
        }
        a
    }
}

/// `x,y,z`: a position (a command-line value, `numeric::position_m`).
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    apprentice_daemon::numeric::position_m(s)
}

/// What the pipeline learned.
#[derive(Debug, Clone)]
pub struct LearnedTask {
    /// The GP nominal trajectory (its own sampling), base frame, m.
    pub nominal_m: Vec<Vector3<f64>>,
    /// Its times, s.
    pub nominal_t_s: Vec<f64>,
    /// Per-axis variance of the nominal, m^2.
    pub nominal_variance_m2: Vec<[f64; 3]>,
    /// Per nominal demonstration (in store order): its name and the phase
    /// of each sample after the time alignment.
    pub nominal_demo_phases: Vec<(String, Vec<f64>)>,
    /// The DMP trained on the nominal trajectory.
    pub dmp: Dmp,
    /// The classes with their learned terms, in order.
    pub classes: Vec<(String, ObstacleClass)>,
    /// Per obstacle demonstration: its name, obstacles and the solution
    /// trajectory zeta_U of the learned utility for them.
    pub reproductions: Vec<(String, Vec<StaticObstacle>, Vec<Vector3<f64>>)>,
    /// The figures.
    pub report: TaskReport,
}

impl LearnedTask {
    /// The task model the daemon runs: `points` (one per task period, from
    /// [`nominal_points`](Self::nominal_points)), the learned obstacle term
    /// per class and the DMP. `None` if the points do not fit
    /// ([`shm_schemas::MAX_MODEL_POINTS`]) or the DMP has more weights per
    /// dimension than the wire holds.
    pub fn task_model(
        &self,
        config: &TaskConfig,
        model_id: u64,
        points: &[[f64; 3]],
    ) -> Option<Box<TaskModel>> {
        let pts: Vec<Vector3<f64>> = points.iter().map(v3).collect();
        let classes: Vec<ObstacleClass> = self.classes.iter().map(|(_, c)| *c).collect();
        let mut m = task_model_from_parts(config, model_id, &pts, &[], &classes)?;
        m.dmp = self.dmp.to_wire()?;
        Some(m)
    }

    /// The nominal trajectory generalised by the DMP (imitation) to `to`'s
    /// start, goal and duration (each `None`: as demonstrated), sampled
    /// every `period_s`, base frame, m.
    pub fn nominal_points(
        &self,
        to: &Generalise,
        period_s: f64,
        dt_s: f64,
    ) -> Result<Vec<[f64; 3]>, DmpError> {
        let s = to
            .start_m
            .map_or_else(|| self.dmp.start().to_vec(), |v| v.to_vec());
        let g = to
            .goal_m
            .map_or_else(|| self.dmp.goal().to_vec(), |v| v.to_vec());
        let tau = to.duration_s.unwrap_or(self.dmp.execution_time_s());
        let r = self.dmp.rollout(&s, &g, tau, dt_s)?;
        let every = ((period_s / dt_s).round() as usize).max(1);
        let mut out: Vec<[f64; 3]> = r
            .positions
            .iter()
            .step_by(every)
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        // End exactly at the rollout's last sample.
        if let Some(last) = r.positions.last()
            && out.last().is_some_and(|l| l[..] != last[..3])
        {
            out.push([last[0], last[1], last[2]]);
        }
        Ok(out)
    }
}

fn v3(p: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

/// Principal standard deviations and the major axis angle of a 2x2 SPD.
fn principal(theta: &Matrix2<f64>) -> ([f64; 2], f64) {
    let e = nalgebra::SymmetricEigen::new(*theta);
    let (i, j) = if e.eigenvalues[0] >= e.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let v = e.eigenvectors.column(i);
    let mut angle = v[1].atan2(v[0]).to_degrees();
    if angle > 90.0 {
        angle -= 180.0;
    } else if angle <= -90.0 {
        angle += 180.0;
    }
    (
        [
            e.eigenvalues[i].max(0.0).sqrt(),
            e.eigenvalues[j].max(0.0).sqrt(),
        ],
        angle,
    )
}

/// Learns `task` from its stored demonstrations.
pub fn learn_task(
    task: &str,
    demos: &[(DemoEntry, Demonstration)],
    config: &PipelineConfig,
) -> Result<LearnedTask, PipelineError> {
    let known: Vec<String> = config.classes.iter().map(|c| c.0.clone()).collect();
    for (e, _) in demos {
        for o in &e.obstacles {
            if !known.contains(&o.class) {
                return Err(PipelineError::UnknownClass {
                    demo: e.name.clone(),
                    class: o.class.clone(),
                    known: known.clone(),
                });
            }
        }
    }
    let plain: Vec<Demonstration> = demos
        .iter()
        .filter(|(e, _)| e.obstacles.is_empty())
        .map(|(_, d)| d.clone())
        .collect();
    if plain.is_empty() {
        return Err(PipelineError::NoNominalDemonstrations);
    }

    // Mimicking.
    let nominal = nominal_trajectory(&plain, &config.nominal)?;
    let nominal_m: Vec<Vector3<f64>> = nominal.base_p_m.iter().map(v3).collect();
    let duration_s = nominal.t_s.last().copied().unwrap_or(0.0);
    let (max_std_i, max_std_m) = nominal
        .variance_m2
        .iter()
        .map(|v| (v[0] + v[1] + v[2]).sqrt())
        .enumerate()
        .fold((0, 0.0), |a, (i, s)| if s > a.1 { (i, s) } else { a });

    // Imitation.
    let positions: Vec<[f64; 3]> = nominal.base_p_m.clone();
    let dmp = Dmp::imitate(&nominal.t_s, &positions, config.dmp)?;
    let repro = dmp.rollout(
        dmp.start(),
        dmp.goal(),
        dmp.execution_time_s(),
        config.dmp_dt_s,
    )?;
    let (mut max_e, mut sq, mut n) = (0.0f64, 0.0, 0usize);
    for (i, t) in nominal.t_s.iter().enumerate() {
        let k =
            ((t / config.dmp_dt_s).round() as usize).min(repro.positions.len().saturating_sub(1));
        if let Some(p) = repro.positions.get(k) {
            let e = (Vector3::new(p[0], p[1], p[2]) - nominal_m[i]).norm();
            max_e = max_e.max(e);
            sq += e * e;
            n += 1;
        }
    }

    // Emulation.
    let utility = Utility::new(&nominal_m, config.attraction_per_m2)?;
    let mut classes: Vec<ObstacleClass> = config.classes.iter().map(|c| c.1).collect();
    let obstacle_demos: Vec<(String, ObstacleDemo)> = demos
        .iter()
        .filter(|(e, _)| !e.obstacles.is_empty())
        .map(|(e, d)| {
            let obstacles = e
                .obstacles
                .iter()
                .map(|o| StaticObstacle {
                    class: known.iter().position(|k| *k == o.class).unwrap_or(0),
                    base_p_m: v3(&o.base_p_m),
                })
                .collect();
            (
                e.name.clone(),
                ObstacleDemo {
                    base_p_m: d.base_p_m.iter().map(v3).collect(),
                    obstacles,
                },
            )
        })
        .collect();
    let mut class_reports = Vec::new();
    let mut reproductions = Vec::new();
    for (c, name) in known.iter().enumerate() {
        let shown: Vec<&(String, ObstacleDemo)> = obstacle_demos
            .iter()
            .filter(|(_, d)| d.obstacles.iter().any(|o| o.class == c))
            .collect();
        let mut report = ClassReport {
            class: name.clone(),
            demonstrations: shown.len(),
            theta_xy_m2: [[0.0; 2]; 2],
            sigma_principal_m: [0.0; 2],
            major_axis_deg: 0.0,
            learned: false,
            loss_start_m: 0.0,
            loss_m: 0.0,
            mse_r_m2: 0.0,
            pr_percent: 0.0,
            deviations: Vec::new(),
            sensitivity: None,
            not_learned: (shown.is_empty()).then(|| "no demonstration shows it".to_owned()),
        };
        if !shown.is_empty() {
            let ds: Vec<ObstacleDemo> = shown.iter().map(|(_, d)| d.clone()).collect();
            let l = learn_theta(&utility, &classes, c, &ds, &config.learn)?;
            report.loss_start_m = l.loss_start;
            report.loss_m = l.loss;
            report.sensitivity = Some(l.sensitivity.rise);
            let (axis, rise) = if l.sensitivity.rise[0] <= l.sensitivity.rise[1] {
                ("major", l.sensitivity.rise[0])
            } else {
                ("minor", l.sensitivity.rise[1])
            };
            // The figures are those of the theta the model keeps.
            let figures = if rise >= MIN_LOSS_RISE {
                classes[c] = crate::lfd::emulation::with_planar_theta(&classes[c], &l.theta_xy_m2);
                report.learned = true;
                l.reproductions
                    .into_iter()
                    .zip(l.figures)
                    .collect::<Vec<_>>()
            } else {
                let deviation_m = l
                    .figures
                    .iter()
                    .map(|f| f.to_nominal.max_m)
                    .fold(0.0, f64::max);
                let change = if rise > 0.0 {
                    format!("raises eq. 4's loss by only {:.3} %", rise * 100.0)
                } else {
                    "does not raise eq. 4's loss".to_owned()
                };
                report.not_learned = Some(format!(
                    "the demonstrations do not determine theta: a {:.0} % change of its {axis} sigma {change} (at least {:.1} % is needed); they deviate at most {:.1} mm from the nominal, so the obstacles are too far from the paths to bend them, or too few demonstrations pass them",
                    SENSITIVITY_STEP * 100.0,
                    MIN_LOSS_RISE * 100.0,
                    deviation_m * 1e3
                ));
                ds.iter()
                    .map(|d| demo_figures(&utility, &classes, d))
                    .collect::<Result<Vec<_>, _>>()?
            };
            let figs: Vec<_> = figures.iter().map(|(_, f)| *f).collect();
            report.mse_r_m2 = mse_r(&figs);
            report.pr_percent = pr_percent(&figs);
            // The reproduction is the one the figures were computed on.
            for ((dname, d), (z, fig)) in shown.iter().zip(&figures) {
                let (mut dev, mut at) = (0.0f64, [0.0; 3]);
                for p in &d.base_p_m {
                    let m = nominal_m
                        .iter()
                        .map(|q| (p - q).norm())
                        .fold(f64::INFINITY, f64::min);
                    if m > dev {
                        dev = m;
                        at = [p.x, p.y, p.z];
                    }
                }
                reproductions.push((dname.clone(), d.obstacles.clone(), z.clone()));
                report.deviations.push(DeviationReport {
                    demo: dname.clone(),
                    max_deviation_m: dev,
                    at_m: at,
                    max_reproduction_error_m: fig.to_reproduction.max_m,
                    mse_d_m2: fig.to_nominal.mse_m2,
                    mse_u_m2: fig.to_reproduction.mse_m2,
                });
            }
        }
        let theta: Matrix2<f64> = classes[c].theta_m2.fixed_view::<2, 2>(0, 0).into_owned();
        report.theta_xy_m2 = [
            [theta[(0, 0)], theta[(0, 1)]],
            [theta[(1, 0)], theta[(1, 1)]],
        ];
        let (s, a) = principal(&theta);
        report.sigma_principal_m = s;
        report.major_axis_deg = a;
        class_reports.push(report);
    }

    let report = TaskReport {
        task: task.to_owned(),
        demonstrations: demos
            .iter()
            .map(|(e, d)| DemoReport {
                name: e.name.clone(),
                source: e.source.clone(),
                obstacles: e.obstacles.iter().map(|o| o.class.clone()).collect(),
                sampling: d.sampling(),
            })
            .collect(),
        nominal: NominalReport {
            demonstrations: plain.len(),
            duration_s,
            noise_std_m: nominal.noise_std_m,
            length_scale_s: nominal.kernels.map(|k| k.length_scale * duration_s),
            max_std_m,
            max_std_at_s: nominal.t_s.get(max_std_i).copied().unwrap_or(0.0),
        },
        dmp: DmpReport {
            weights_per_dim: config.dmp.n_weights_per_dim,
            reproduction_max_error_m: max_e,
            reproduction_rms_error_m: (sq / n.max(1) as f64).sqrt(),
        },
        classes: class_reports,
    };
    Ok(LearnedTask {
        nominal_m,
        nominal_t_s: nominal.t_s,
        nominal_variance_m2: nominal.variance_m2,
        nominal_demo_phases: demos
            .iter()
            .filter(|(e, _)| e.obstacles.is_empty())
            .map(|(e, _)| e.name.clone())
            .zip(nominal.demo_phases)
            .collect(),
        dmp,
        classes: known.into_iter().zip(classes).collect(),
        reproductions,
        report,
    })
}
