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
//! task; stored ones (the demonstration CSV format) can be used instead.
//!
//! Pure: no IPC, no OS.

use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use super::frames::{
    Displacement, HandOffset, Point, Reproduction, Rigid, RobotExternal, RobotInternal, Table,
    World,
};
use super::gmm::{GmmConfig, GmmError, generalise};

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
    fn world_from_internal(&self) -> Rigid<World, RobotInternal> {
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
