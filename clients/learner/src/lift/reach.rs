//! Reaching for the table (paper 003, III.A and Fig. 7): synthetic
//! demonstrations of a person's left wrist reaching the same grasp point of
//! a table from loose starting points, generalised by GMM/GMR
//! ([`super::gmm`]) in the table frame, then mapped through the frame chain
//! of eq. 10-12 and the calibration to the robot's internal (base) frame
//! for a new table pose, optionally mirrored for the other arm.
//!
//! # The simulated set-up
//!
//! There is no motion capture in the simulation, so [`ReachScene`] plays
//! it: the world frame `W` is the motion-capture volume, the robot's base
//! (its internal frame) stands at `world_from_internal` in it, and the
//! torso rigid body the motion capture tracks (the external frame) sits at
//! `internal_from_external` on the base (the map a calibration recovers).
//! A table pose given in the base frame (x, y, yaw; its top at
//! `table_height_m`) is turned into what the motion capture would report
//! (the table's and the torso's poses in `W`), and the reproduction then
//! only uses those reports, the calibration and the hand offset, as the
//! paper's does.
//!
//! # The demonstrations
//!
//! [`synthetic_demonstrations`]: minimum-jerk reaches in the table frame
//! from a start drawn within +-`start_spread_m` of a nominal start to
//! `grasp_m`, with an arc upwards, 1 mm of tremor fading to 0.3 mm at the
//! grasp, irregular sampling and different durations (the generator of
//! `scripts/goldens/lift_gmm_goldens.py`, with a start the Panda can
//! reach). The repository has no recorded hand demonstrations for this
//! task; files in the demonstration CSV format can be used instead.
//!
//! # Demonstration files
//!
//! [`read_reach_demos`] reads reach demonstrations with the parser and
//! validation of every other demonstration ([`crate::lfd::demo`]: `t_s,x_m,y_m,
//! z_m`, optional quaternion and gripper, unknown columns refused, errors
//! naming file and line). A person's wrist is not a flange path in the
//! robot base frame, the format's default, so a reach file must say which
//! frame it is in with the format's `# frame:` directive:
//!
//! - `# frame: world`: the wrist as the motion capture recorded it, in its
//!   world frame `W` (what a recording is in). The table stands still
//!   during a reach, and the file also gives its rigid body's pose as the
//!   motion capture reported it then: `# table_in_world: x_m, y_m, z_m, qx,
//!   qy, qz, qw` (origin in `W`, m; orientation in `W`, unit quaternion:
//!   its axes in `W`). Each sample is mapped into the table frame by eq. 10
//!   (`{}^{HLW}P_{TAB} = {}^{TAB}R_W ({}^{HLW}P_W - {}^{TAB}P_W)`) before
//!   the GMM, as in the paper.
//! - `# frame: table`: already in the table frame (eq. 10 applied).
//!
//! A file with no frame line (or `base`) is refused: learning a reach from
//! a flange path, or from wrist positions whose frame nobody stated, would
//! put the grasp wherever that frame happens to be. A frame line is a
//! comment, so existing files stay valid, and the base-frame readers
//! (teach import, the store) refuse a `world` or `table` file in turn.
//! Orientations and gripper values, when present, are validated and not
//! used (the reach is learned in position, eq. 3-9). The bundled samples,
//! `clients/learner/samples/reach` (and its README), are written by
//! `clients/learner/tests/learner/lift_reach_files.rs` (`scripts/reach_samples.sh`).
//!
//! Pure but for [`read_reach_demo_file`] and [`reach_demo_files_in`],
//! which read files: no IPC.

use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use super::frames::{
    Displacement, HandOffset, Point, Reproduction, Rigid, RobotExternal, RobotInternal, Table,
    World,
};
use super::gmm::{GmmConfig, GmmError, generalise};
use crate::lfd::demo::{
    DemoError, Demonstration, Directive, FRAME_DIRECTIVE, QUAT_NORM_TOLERANCE, directive,
};

/// The simulated scene of the reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachScene {
    /// The grasp point the person's wrist reaches, table frame, m.
    pub grasp_m: [f64; 3],
    /// The demonstrations' nominal start, table frame, m.
    pub start_m: [f64; 3],
    /// Each start is drawn within +- this per axis, m.
    pub start_spread_m: f64,
    /// Robot end effector minus human wrist at the same grasp, table
    /// frame, m (paper III.A.3).
    pub hand_offset_m: [f64; 3],
    /// Height of the table frame's origin (its top) above the robot base, m.
    pub table_height_m: f64,
    /// The robot base's pose in the motion-capture world: x, y, z (m) and
    /// yaw (rad).
    pub base_in_world: [f64; 4],
    /// The tracked torso body's pose on the base: x, y, z (m), yaw (rad).
    pub torso_on_base: [f64; 4],
}

impl Default for ReachScene {
    fn default() -> Self {
        Self {
            grasp_m: [-0.05, 0.25, 0.02],
            start_m: [-0.25, 0.40, -0.18],
            start_spread_m: 0.06,
            hand_offset_m: [0.0, -0.01, 0.03],
            table_height_m: 0.40,
            base_in_world: [1.2, 0.6, 0.0, 0.5],
            torso_on_base: [0.05, 0.0, 0.35, 0.0],
        }
    }
}

fn yaw_rotation(yaw_rad: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad)
}

impl ReachScene {
    /// Base to world (the robot base's pose in the motion-capture world).
    pub fn world_from_internal(&self) -> Rigid<World, RobotInternal> {
        let b = self.base_in_world;
        Rigid::new(yaw_rotation(b[3]), Vector3::new(b[0], b[1], b[2]))
    }

    /// The torso body on the base: external to internal (what the
    /// calibration estimates).
    pub fn internal_from_external(&self) -> Rigid<RobotInternal, RobotExternal> {
        let t = self.torso_on_base;
        Rigid::new(yaw_rotation(t[3]), Vector3::new(t[0], t[1], t[2]))
    }

    /// The table frame for a pose in the base frame (x, y m; yaw rad), as
    /// the map table -> base.
    pub fn internal_from_table(&self, table_pose: [f64; 3]) -> Rigid<RobotInternal, Table> {
        Rigid::new(
            yaw_rotation(table_pose[2]),
            Vector3::new(table_pose[0], table_pose[1], self.table_height_m),
        )
    }

    /// What the motion capture reports for that table pose, and the
    /// reproduction built from the reports, the given calibration and the
    /// hand offset (eq. 10-12).
    pub fn reproduction(
        &self,
        table_pose: [f64; 3],
        calibration: Rigid<RobotInternal, RobotExternal>,
    ) -> Reproduction {
        let w_i = self.world_from_internal();
        let world_from_table = w_i.compose(&self.internal_from_table(table_pose));
        let world_from_external = w_i.compose(&self.internal_from_external());
        Reproduction {
            table_from_world: world_from_table.inverse(),
            external_from_world: world_from_external.inverse(),
            internal_from_external: calibration.to_affine(),
            hand: HandOffset {
                table_d: Displacement::new(Vector3::from(self.hand_offset_m)),
            },
        }
    }
}

/// One demonstration: sample times (s) and wrist positions (table frame, m).
pub type Demo = (Vec<f64>, Vec<[f64; 3]>);

/// `count` synthetic reaches (see the module docs), seeded.
pub fn synthetic_demonstrations(scene: &ReachScene, count: usize, seed: u64) -> Vec<Demo> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let grasp = Vector3::from(scene.grasp_m);
    (0..count)
        .map(|_| {
            let n = rng.random_range(70..180usize);
            let duration_s = rng.random_range(1.5..3.0);
            let mut t = vec![0.0];
            for _ in 1..n {
                let dt: f64 = rng.random_range(0.7..1.3);
                t.push(t.last().copied().unwrap_or(0.0) + dt);
            }
            let t_end = t[n - 1];
            let t0 = rng.random_range(0.0..5.0);
            let w = scene.start_spread_m;
            let start = Vector3::from(scene.start_m)
                + Vector3::from_fn(|_, _| {
                    if w > 0.0 {
                        rng.random_range(-w..=w)
                    } else {
                        0.0
                    }
                });
            let arc_m = rng.random_range(0.05..0.12);
            let mut p = Vec::with_capacity(n);
            for tk in &mut t {
                let tau = *tk / t_end;
                *tk = tau * duration_s + t0;
                let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                let mut x = start + (grasp - start) * s;
                x.z += arc_m * (std::f64::consts::PI * s).sin().powi(2);
                let noise = 0.001 * (1.0 - tau) + 0.0003 * tau;
                for a in 0..3 {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    x[a] += noise * e;
                }
                p.push([x.x, x.y, x.z]);
            }
            (t, p)
        })
        .collect()
}

/// `# frame:` of a reach demonstration recorded by the motion capture.
pub const WORLD_FRAME: &str = "world";
/// `# frame:` of a reach demonstration already in the table frame.
pub const TABLE_FRAME: &str = "table";
/// The directive giving the table's pose during a `world` demonstration.
pub const TABLE_POSE_DIRECTIVE: &str = "table_in_world";
/// Fewest reach demonstrations GMM/GMR is given.
pub const MIN_REACH_DEMOS: usize = 3;
/// Most reach demonstrations read (each is resampled to 100 steps, so
/// this bounds the EM's work).
pub const MAX_REACH_DEMOS: usize = 200;

/// Why reach demonstration files cannot be used, and which file.
#[derive(Debug, thiserror::Error)]
pub enum ReachFileError {
    /// The file breaks the demonstration format (file and line named).
    #[error(transparent)]
    Demo(#[from] DemoError),
    /// No `# frame:` line.
    #[error(
        "{path}: no `# frame:` line, so by the demonstration format its positions are a flange \
         path in the robot base frame; a reach demonstration is a person's wrist: add \
         `# frame: world` (as recorded by the motion capture, with `# {TABLE_POSE_DIRECTIVE}:`) \
         or `# frame: table`"
    )]
    NoFrame {
        /// The file.
        path: PathBuf,
    },
    /// A frame a reach demonstration cannot be in.
    #[error(
        "{path}:{line}: `# frame: {frame}`: a reach demonstration is a person's wrist in the \
         motion-capture frame (`# frame: world`, with `# {TABLE_POSE_DIRECTIVE}:`) or in the table \
         frame (`# frame: table`)"
    )]
    WrongFrame {
        /// The file.
        path: PathBuf,
        /// 1-based line of the directive.
        line: u64,
        /// The frame named.
        frame: String,
    },
    /// A `world` demonstration without the table's pose.
    #[error(
        "{path}: `# frame: world` needs the table's pose while it was recorded: \
         `# {TABLE_POSE_DIRECTIVE}: x_m, y_m, z_m, qx, qy, qz, qw` (the table body's origin and \
         orientation in the motion-capture frame)"
    )]
    NoTablePose {
        /// The file.
        path: PathBuf,
    },
    /// The table's pose is malformed or out of place.
    #[error("{path}:{line}: `# {TABLE_POSE_DIRECTIVE}:` {reason}")]
    BadTablePose {
        /// The file.
        path: PathBuf,
        /// 1-based line of the directive.
        line: u64,
        /// What is wrong.
        reason: String,
    },
    /// A directory cannot be listed.
    #[error("{path}: {source}")]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A directory holds no CSV file.
    #[error("{path}: no *.csv demonstration files")]
    NoFiles {
        /// The directory.
        path: PathBuf,
    },
    /// The same file twice.
    #[error("{path}: given twice")]
    Duplicate {
        /// The file.
        path: PathBuf,
    },
    /// Too few demonstrations.
    #[error(
        "{count} reach demonstration file(s) ({files}); GMM/GMR needs at least {min}, each from \
         its own start"
    )]
    TooFew {
        /// Files given.
        count: usize,
        /// Their names.
        files: String,
        /// Demonstrations needed.
        min: usize,
    },
    /// Too many demonstrations.
    #[error("{count} reach demonstration files; at most {max} are read")]
    TooMany {
        /// Files given.
        count: usize,
        /// The limit.
        max: usize,
    },
}

/// Comma-separated finite numbers (`0.5, -0.2, 15`).
///
/// # Errors
/// The first item that is not a finite number, quoted.
pub fn finite_list(s: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{t:?} is not a finite number"))
        })
        .collect()
}

/// The table body's pose in a `# table_in_world:` directive, as eq. 10's
/// map from the world into the table frame.
fn table_from_world(d: &Directive, origin: &Path) -> Result<Rigid<Table, World>, ReachFileError> {
    let bad = |reason: String| ReachFileError::BadTablePose {
        path: origin.to_owned(),
        line: d.line,
        reason,
    };
    let v = finite_list(&d.value).map_err(bad)?;
    let [x, y, z, qx, qy, qz, qw] = <[f64; 7]>::try_from(v.as_slice()).map_err(|_| {
        bad(format!(
            "{} value(s); expected x_m, y_m, z_m, qx, qy, qz, qw (7)",
            v.len()
        ))
    })?;
    let q = Quaternion::new(qw, qx, qy, qz);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
        return Err(bad(format!(
            "quaternion norm {norm:.6} is not 1 (tolerance {QUAT_NORM_TOLERANCE})"
        )));
    }
    let axes = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Ok(Rigid::from_body_pose(axes, Vector3::new(x, y, z)))
}

/// A parsed demonstration file (`demo`, its `found` directives; `origin`
/// names it) as a reach demonstration in the table frame (see "Demonstration
/// files" in the module docs).
pub fn reach_demo_from(
    demo: &Demonstration,
    found: &[Directive],
    origin: &Path,
) -> Result<Demo, ReachFileError> {
    let frame = directive(found, FRAME_DIRECTIVE, origin)?.ok_or(ReachFileError::NoFrame {
        path: origin.to_owned(),
    })?;
    let pose = directive(found, TABLE_POSE_DIRECTIVE, origin)?;
    // The parser names the positions for its default frame; here they are
    // in the frame the file states.
    let points = &demo.base_p_m;
    let table_p_m: Vec<[f64; 3]> = match frame.value.as_str() {
        WORLD_FRAME => {
            let pose = pose.ok_or(ReachFileError::NoTablePose {
                path: origin.to_owned(),
            })?;
            let table_from_world = table_from_world(pose, origin)?;
            points
                .iter()
                .map(|p| {
                    let q = table_from_world.apply(Point::<World>::new(Vector3::from(*p))); // eq. 10
                    [q.p_m.x, q.p_m.y, q.p_m.z]
                })
                .collect()
        }
        TABLE_FRAME => {
            if let Some(d) = pose {
                return Err(ReachFileError::BadTablePose {
                    path: origin.to_owned(),
                    line: d.line,
                    reason: "only goes with `# frame: world`; this file is in the table frame \
                             already"
                        .into(),
                });
            }
            points.clone()
        }
        other => {
            return Err(ReachFileError::WrongFrame {
                path: origin.to_owned(),
                line: frame.line,
                frame: other.to_owned(),
            });
        }
    };
    Ok((demo.t_s.clone(), table_p_m))
}

/// Reads one reach demonstration file into the table frame.
pub fn read_reach_demo_file(path: &Path) -> Result<Demo, ReachFileError> {
    let (demo, found) = Demonstration::from_csv_file_with_directives(path)?;
    reach_demo_from(&demo, &found, path)
}

/// The `*.csv` files of `dir` (not its subdirectories), sorted by name.
pub fn reach_demo_files_in(dir: &Path) -> Result<Vec<PathBuf>, ReachFileError> {
    let io = |source| ReachFileError::Dir {
        path: dir.to_owned(),
        source,
    };
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io)? {
        let e = e.map_err(io)?;
        let p = e.path();
        if p.extension().is_some_and(|x| x == "csv") && e.file_type().map_err(io)?.is_file() {
            files.push(p);
        }
    }
    if files.is_empty() {
        return Err(ReachFileError::NoFiles {
            path: dir.to_owned(),
        });
    }
    files.sort();
    Ok(files)
}

/// Reads reach demonstration files into the table frame: at least
/// [`MIN_REACH_DEMOS`], at most [`MAX_REACH_DEMOS`], none twice; the first
/// bad file stops it with its error.
pub fn read_reach_demos(files: &[PathBuf]) -> Result<Vec<Demo>, ReachFileError> {
    if files.len() < MIN_REACH_DEMOS {
        return Err(ReachFileError::TooFew {
            count: files.len(),
            files: files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            min: MIN_REACH_DEMOS,
        });
    }
    if files.len() > MAX_REACH_DEMOS {
        return Err(ReachFileError::TooMany {
            count: files.len(),
            max: MAX_REACH_DEMOS,
        });
    }
    let mut seen = std::collections::BTreeSet::new();
    for f in files {
        // The same file by another spelling is still the same file.
        let key = std::fs::canonicalize(f).unwrap_or_else(|_| f.clone());
        if !seen.insert(key) {
            return Err(ReachFileError::Duplicate { path: f.clone() });
        }
    }
    files.iter().map(|f| read_reach_demo_file(f)).collect()
}

/// The reach generalised and reproduced for one table pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachPlan {
    /// Demonstrations used.
    pub demonstrations: usize,
    /// GMM components.
    pub components: usize,
    /// EM iterations and whether it converged.
    pub em_iterations: usize,
    /// EM converged within its tolerance.
    pub em_converged: bool,
    /// Mean log-likelihood per point after EM.
    pub log_likelihood: f64,
    /// GMR's spread (sqrt of the largest eigenvalue of eq. 9's covariance)
    /// at the first step, m: loose where the demonstrations start.
    pub start_spread_m: f64,
    /// The same at the last step (the grasp), m: tight.
    pub grasp_spread_m: f64,
    /// The GMR's last point minus the grasp point, table frame, m.
    pub generalised_grasp_error_m: f64,
    /// The mean demonstration duration (the path's), s.
    pub duration_s: f64,
    /// The generalised wrist path mapped to the robot's flange targets,
    /// base frame, m (mirrored if asked).
    pub base_p_targets_m: Vec<[f64; 3]>,
    /// The flange target at the table's grasp point, base frame, m
    /// (mirrored if asked).
    pub base_p_grasp_target_m: [f64; 3],
    /// Mirrored for the other arm.
    pub mirrored: bool,
}

/// GMM/GMR over `demos` (table frame), reproduced for `table_pose` (base
/// frame x, y m, yaw rad) through `reproduction` and mirrored if asked.
pub fn plan_reach(
    demos: &[Demo],
    scene: &ReachScene,
    reproduction: &Reproduction,
    gmm: &GmmConfig,
    mirror: bool,
) -> Result<ReachPlan, GmmError> {
    let g = generalise(demos, gmm)?;
    let spread = |i: usize| {
        g.points[i]
            .covariance_m2
            .symmetric_eigen()
            .eigenvalues
            .max()
            .max(0.0)
            .sqrt()
    };
    let map = |p: Point<Table>| {
        let q = if mirror {
            reproduction.mirrored_target(p)
        } else {
            reproduction.target(p)
        };
        [q.p_m.x, q.p_m.y, q.p_m.z]
    };
    let targets: Vec<[f64; 3]> = g.points.iter().map(|p| map(Point::new(p.mean_m))).collect();
    let grasp = Vector3::from(scene.grasp_m);
    let last = g.points.len() - 1;
    let duration_s = demos
        .iter()
        .map(|(t, _)| t[t.len() - 1] - t[0])
        .sum::<f64>()
        / demos.len() as f64;
    Ok(ReachPlan {
        demonstrations: demos.len(),
        components: g.gmm.components(),
        em_iterations: g.em.iterations,
        em_converged: g.em.converged,
        log_likelihood: g.em.log_likelihood,
        start_spread_m: spread(0),
        grasp_spread_m: spread(last),
        generalised_grasp_error_m: (g.points[last].mean_m - grasp).norm(),
        duration_s,
        base_p_targets_m: targets,
        base_p_grasp_target_m: map(Point::new(grasp)),
        mirrored: mirror,
    })
}

/// The flange target of a table-frame grasp point computed from the true
/// geometry directly (table -> base, the hand offset), without the motion
/// capture or the calibration: what the reproduction must agree with.
pub fn true_grasp_target_m(scene: &ReachScene, table_pose: [f64; 3], mirror: bool) -> [f64; 3] {
    let robot_table =
        Point::<Table>::new(Vector3::from(scene.grasp_m) + Vector3::from(scene.hand_offset_m));
    let mut p = scene.internal_from_table(table_pose).apply(robot_table);
    if mirror {
        p = p.mirrored();
    }
    [p.p_m.x, p.p_m.y, p.p_m.z]
}
