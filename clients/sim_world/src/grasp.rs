//! The grasp task's scene and reward (paper 000, section VI and eq. 10;
//! paper 001, 6.2): an object on a table, the robot's hand watched while a
//! primitive runs, and the reward when the hand closes.
//!
//! One model for both modes: the headless learner evaluates the poses its
//! primitive generates; the full system (`apprentice-sim-world`) evaluates
//! the flange positions measured on the real bus (FK of the joint state).
//!
//! # Model
//!
//! - The grasp centre is the flange position plus a fixed `hand_offset_m`
//!   (the kinematic difference between the teacher's hand and the robot's
//!   that reinforcement learning has to compensate; paper 001, 6.4: "in
//!   simulation ... we add an artificial x-offset of 15 cm").
//! - Workspace failure: a grasp centre outside `workspace_min_m` ..
//!   `workspace_max_m`.
//! - Collision: the grasp centre below `table_clearance_m` above the table.
//!   (A hand that meets the object on its way pushes it: the displacement
//!   at the end stands for that, as in the papers, where a grasp 8 cm off
//!   still scores 0.92.)
//! - At the end the hand closes: an object within `capture_radius_m` of the
//!   grasp centre (horizontally) is drawn to it and grasped, displaced by
//!   that distance `Delta`; farther away it is missed.
//! - Reward (eq. 10): -1 collision or workspace failure, 0 missed,
//!   `1 - Delta` otherwise.
//!
//! The capture radius (12 cm) is what makes the papers' numbers
//! consistent: their imitation with the artificial offset already grasps
//! with reward 0.92, an 8 cm displacement.

use nalgebra::Vector3;
use shm_schemas::GraspSceneSpec;

/// The scene and the hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspScene {
    /// Object position on the table (x, y), base frame, m.
    pub object_m: [f64; 2],
    /// Object radius, m.
    pub object_radius_m: f64,
    /// Object height, m.
    pub object_height_m: f64,
    /// Table height, m.
    pub table_z_m: f64,
    /// Grasp centre minus flange position, m.
    pub hand_offset_m: Vector3<f64>,
    /// Lowest allowed grasp-centre height above the table, m.
    pub table_clearance_m: f64,
    /// Objects nearer than this to the grasp centre are grasped, m.
    pub capture_radius_m: f64,
    /// Workspace box, m.
    pub workspace_min_m: Vector3<f64>,
    /// Workspace box, m.
    pub workspace_max_m: Vector3<f64>,
}

impl Default for GraspScene {
    fn default() -> Self {
        Self {
            object_m: [0.5, 0.0],
            object_radius_m: 0.03,
            object_height_m: 0.1,
            table_z_m: 0.0,
            hand_offset_m: Vector3::new(-0.07, 0.0, 0.0),
            table_clearance_m: 0.01,
            capture_radius_m: 0.12,
            workspace_min_m: Vector3::new(0.05, -0.7, 0.0),
            workspace_max_m: Vector3::new(0.9, 0.7, 0.9),
        }
    }
}

/// A scene a peer sent that cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("grasp scene field {field} = {value} {why}")]
pub struct SceneError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What is wrong.
    pub why: &'static str,
}

/// What a trial came to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GraspResult {
    /// Grasped, displaced by `displacement_m`.
    Grasped {
        /// Delta, m.
        displacement_m: f64,
    },
    /// Closed the hand beside the object.
    Missed {
        /// Distance from grasp centre to the object, m.
        distance_m: f64,
    },
    /// The hand went below the table clearance.
    Collision {
        /// Index of the sample.
        sample: usize,
    },
    /// The hand left the workspace.
    WorkspaceFailure {
        /// Index of the sample.
        sample: usize,
    },
}

impl GraspResult {
    /// Eq. 10.
    pub fn reward(&self) -> f64 {
        match self {
            Self::Grasped { displacement_m } => 1.0 - displacement_m,
            Self::Missed { .. } => 0.0,
            Self::Collision { .. } | Self::WorkspaceFailure { .. } => -1.0,
        }
    }

    /// Lower-case name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Grasped { .. } => "grasped",
            Self::Missed { .. } => "missed",
            Self::Collision { .. } => "collision",
            Self::WorkspaceFailure { .. } => "workspace",
        }
    }
}

impl GraspScene {
    /// The scene of a wire spec, checked: every value finite, radii and
    /// clearance positive, the box not empty.
    pub fn from_spec(s: &GraspSceneSpec) -> Result<Self, SceneError> {
        let finite = [
            ("object_base_p_m[0]", s.object_base_p_m[0]),
            ("object_base_p_m[1]", s.object_base_p_m[1]),
            ("table_z_m", s.table_z_m),
            ("hand_offset_m[0]", s.hand_offset_m[0]),
            ("hand_offset_m[1]", s.hand_offset_m[1]),
            ("hand_offset_m[2]", s.hand_offset_m[2]),
            ("workspace_min_m[0]", s.workspace_min_m[0]),
            ("workspace_min_m[1]", s.workspace_min_m[1]),
            ("workspace_min_m[2]", s.workspace_min_m[2]),
            ("workspace_max_m[0]", s.workspace_max_m[0]),
            ("workspace_max_m[1]", s.workspace_max_m[1]),
            ("workspace_max_m[2]", s.workspace_max_m[2]),
        ];
        for (field, value) in finite {
            if !value.is_finite() {
                return Err(SceneError {
                    field,
                    value,
                    why: "is not finite",
                });
            }
        }
        for (field, value) in [
            ("object_radius_m", s.object_radius_m),
            ("object_height_m", s.object_height_m),
            ("table_clearance_m", s.table_clearance_m),
            ("capture_radius_m", s.capture_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SceneError {
                    field,
                    value,
                    why: "must be a positive number",
                });
            }
        }
        for a in 0..3 {
            if s.workspace_min_m[a] >= s.workspace_max_m[a] {
                return Err(SceneError {
                    field: [
                        "workspace_max_m[0]",
                        "workspace_max_m[1]",
                        "workspace_max_m[2]",
                    ][a],
                    value: s.workspace_max_m[a],
                    why: "must be above workspace_min_m on the same axis",
                });
            }
        }
        Ok(Self {
            object_m: s.object_base_p_m,
            object_radius_m: s.object_radius_m,
            object_height_m: s.object_height_m,
            table_z_m: s.table_z_m,
            hand_offset_m: Vector3::from(s.hand_offset_m),
            table_clearance_m: s.table_clearance_m,
            capture_radius_m: s.capture_radius_m,
            workspace_min_m: Vector3::from(s.workspace_min_m),
            workspace_max_m: Vector3::from(s.workspace_max_m),
        })
    }

    /// The wire spec of this scene.
    pub fn to_spec(&self) -> GraspSceneSpec {
        GraspSceneSpec {
            object_base_p_m: self.object_m,
            object_radius_m: self.object_radius_m,
            object_height_m: self.object_height_m,
            table_z_m: self.table_z_m,
            hand_offset_m: self.hand_offset_m.into(),
            table_clearance_m: self.table_clearance_m,
            capture_radius_m: self.capture_radius_m,
            workspace_min_m: self.workspace_min_m.into(),
            workspace_max_m: self.workspace_max_m.into(),
        }
    }

    /// Evaluates a whole hand trajectory (flange positions, base frame):
    /// `None` for an empty one.
    pub fn evaluate_positions(
        &self,
        flange_m: impl IntoIterator<Item = Vector3<f64>>,
    ) -> Option<GraspResult> {
        let mut watch = GraspWatch::new(*self);
        for p in flange_m {
            watch.observe(&p);
        }
        watch.close()
    }
}

/// Watches the hand during a trial, sample by sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspWatch {
    scene: GraspScene,
    samples: usize,
    failure: Option<GraspResult>,
    last_m: Option<Vector3<f64>>,
}

impl GraspWatch {
    /// Starts watching.
    pub fn new(scene: GraspScene) -> Self {
        Self {
            scene,
            samples: 0,
            failure: None,
            last_m: None,
        }
    }

    /// The scene watched.
    pub fn scene(&self) -> &GraspScene {
        &self.scene
    }

    /// Samples seen.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Takes one flange position (the first failure sticks).
    pub fn observe(&mut self, flange_m: &Vector3<f64>) {
        let i = self.samples;
        self.samples += 1;
        self.last_m = Some(*flange_m);
        if self.failure.is_some() {
            return;
        }
        let s = &self.scene;
        let q = flange_m + s.hand_offset_m;
        if (0..3).any(|a| !(q[a] >= s.workspace_min_m[a] && q[a] <= s.workspace_max_m[a])) {
            self.failure = Some(GraspResult::WorkspaceFailure { sample: i });
        } else if q.z < s.table_z_m + s.table_clearance_m {
            self.failure = Some(GraspResult::Collision { sample: i });
        }
    }

    /// The grasp centre of the newest sample, m.
    pub fn grasp_centre_m(&self) -> Option<Vector3<f64>> {
        self.last_m.map(|p| p + self.scene.hand_offset_m)
    }

    /// Closes the hand at the newest sample: the outcome (`None` with no
    /// sample).
    pub fn close(&self) -> Option<GraspResult> {
        if let Some(f) = self.failure {
            return Some(f);
        }
        let g = self.grasp_centre_m()?;
        let o = self.scene.object_m;
        let e = ((g.x - o[0]).powi(2) + (g.y - o[1]).powi(2)).sqrt();
        Some(if e <= self.scene.capture_radius_m {
            GraspResult::Grasped { displacement_m: e }
        } else {
            GraspResult::Missed { distance_m: e }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(from: [f64; 3], to: [f64; 3], n: usize) -> Vec<Vector3<f64>> {
        let (a, b) = (Vector3::from(from), Vector3::from(to));
        (0..=n)
            .map(|i| a + (b - a) * (i as f64 / n as f64))
            .collect()
    }

    #[test]
    fn eq_10_rewards_by_displacement_and_punishes_failures() {
        let s = GraspScene::default();
        // Ends 7 cm ahead of the object: the hand offset brings it onto it.
        let r = s.evaluate_positions(line([0.2, 0.3, 0.1], [0.57, 0.0, 0.05], 50));
        assert!(r.is_some_and(|r| (r.reward() - 1.0).abs() < 1e-12), "{r:?}");
        let r = s
            .evaluate_positions(line([0.2, 0.3, 0.1], [0.6, 0.04, 0.05], 50))
            .unwrap();
        assert!((r.reward() - 0.95).abs() < 1e-12, "{r:?}");
        let r = s
            .evaluate_positions(line([0.2, 0.3, 0.1], [0.3, 0.3, 0.05], 50))
            .unwrap();
        assert_eq!((r.name(), r.reward()), ("missed", 0.0));
        // Through the table: z = 0.1 - 0.0025 i is first below the 1 cm
        // clearance at i = 37.
        let r = s
            .evaluate_positions(line([0.2, 0.3, 0.1], [0.57, 0.0, -0.025], 50))
            .unwrap();
        assert_eq!(r, GraspResult::Collision { sample: 37 });
        assert_eq!(r.reward(), -1.0);
        let r = s
            .evaluate_positions(line([0.2, 0.3, 0.1], [1.2, 0.0, 0.1], 10))
            .unwrap();
        assert!(
            matches!(r, GraspResult::WorkspaceFailure { sample: 8 }),
            "{r:?}"
        );
        assert_eq!(s.evaluate_positions(Vec::new()), None);
    }

    #[test]
    fn a_spec_round_trips_and_bad_specs_name_the_field() {
        let s = GraspScene::default();
        assert_eq!(GraspScene::from_spec(&s.to_spec()), Ok(s));
        let mut spec = s.to_spec();
        spec.hand_offset_m[1] = f64::NAN;
        assert_eq!(
            GraspScene::from_spec(&spec).unwrap_err().field,
            "hand_offset_m[1]"
        );
        let mut spec = s.to_spec();
        spec.capture_radius_m = 0.0;
        assert_eq!(
            GraspScene::from_spec(&spec).unwrap_err().field,
            "capture_radius_m"
        );
        let mut spec = s.to_spec();
        spec.workspace_max_m[2] = -1.0;
        let e = GraspScene::from_spec(&spec).unwrap_err();
        assert_eq!(e.field, "workspace_max_m[2]");
        assert!(e.to_string().contains("workspace_min_m"), "{e}");
    }
}
