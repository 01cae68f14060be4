//! The scene's state: obstacles moved by the person, the object, the goal
//! box, and the flange that follows the measured joints; contact counting,
//! clearance, grasp and place. Produces the [`WorldTruth`] sample.
//!
//! Geometry (base frame, m):
//! - An obstacle is a solid upright cylinder standing on the table
//!   (z = `table.z_m`), radius and height of its class. The person keeps it
//!   `physics.keep_clear_m` away from the goal box and from the pick spot
//!   (the object's footprint where it rested at start, for the whole run),
//!   sliding it along those keep-outs.
//! - The flange is a point `p` (FK of the measured joints) with a radius
//!   `arm.flange_radius_m`. It is **in contact** with an obstacle when its
//!   horizontal distance to the cylinder axis is below `radius +
//!   flange_radius_m` and `p.z` is below `top + contact_height_margin_m`.
//!   A collision is counted on every entry into contact (the flag
//!   `IN_COLLISION` is set while in contact).
//! - The **separation** is the distance from `p` to the nearest cylinder's
//!   surface minus `flange_radius_m` (negative inside); `min_separation_m` is
//!   its minimum since start.
//! - The object (box or cylinder, `object_base_p_m` = centre of its bottom
//!   face) is **grasped** when `p` comes within `grasp_tolerance_m` of the
//!   centre of its top face; it then hangs under the flange (top face at
//!   `p`). There is no gripper command yet, so the **release** rule is a
//!   simplification: a grasped object is let go as soon as `p` is over the
//!   goal box footprint and no higher than `goal top + object height +
//!   grasp_tolerance_m`; it then rests on the table inside the box
//!   (`PLACED`, final). `DROPPED` is never set by this rule.
//!
//! Pure: no IPC, no OS.

use nalgebra::Vector3;
use shm_schemas::{MAX_OBSTACLES, ObstacleTruth, WorldTruth, world_flags};

use crate::config::WorldConfig;
use crate::person::{Bounds, PersonMotion};

/// Distance from `p` to the surface of an upright solid cylinder with the
/// bottom-face centre `base`, radius `r`, height `h`; negative inside.
///
/// # Real-time
/// No allocation.
pub fn cylinder_surface_distance(p: &Vector3<f64>, base: &Vector3<f64>, r: f64, h: f64) -> f64 {
    let d = (p.x - base.x).hypot(p.y - base.y);
    let (bottom, top) = (base.z, base.z + h);
    let dr = d - r;
    let dz = (bottom - p.z).max(p.z - top);
    if dr <= 0.0 && dz <= 0.0 {
        dr.max(dz)
    } else {
        dr.max(0.0).hypot(dz.max(0.0))
    }
}

/// Flange contact test (see the module docs).
///
/// # Real-time
/// No allocation.
pub fn in_contact(
    p: &Vector3<f64>,
    base: &Vector3<f64>,
    r: f64,
    h: f64,
    flange_radius_m: f64,
    height_margin_m: f64,
) -> bool {
    let d = (p.x - base.x).hypot(p.y - base.y);
    d < r + flange_radius_m && p.z < base.z + h + height_margin_m && p.z > base.z - flange_radius_m
}

/// Grasp / place state of the object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectState {
    /// On the table at its start.
    Resting,
    /// In the gripper, moving with the flange.
    Grasped,
    /// Released inside the goal box (final).
    Placed,
}

struct Obstacle {
    motion: PersonMotion,
    class_id: u32,
    radius_m: f64,
    height_m: f64,
}

/// The whole simulated scene.
pub struct World {
    table_z_m: f64,
    obstacles: [Option<Obstacle>; MAX_OBSTACLES],
    obstacle_count: usize,
    object_p: Vector3<f64>,
    object_height_m: f64,
    object_state: ObjectState,
    goal_p: Vector3<f64>,
    goal_half_m: [f64; 2],
    goal_height_m: f64,
    flange_radius_m: f64,
    contact_margin_m: f64,
    grasp_tol_m: f64,
    ee: Option<Vector3<f64>>,
    contact: bool,
    collisions: u32,
    min_separation_m: f64,
}

impl World {
    /// The scene at t = 0 (validated config). Obstacle `i`'s random walk is
    /// seeded from `cfg.seed` and `i`.
    pub fn new(cfg: &WorldConfig) -> Self {
        let mut obstacles: [Option<Obstacle>; MAX_OBSTACLES] = Default::default();
        for (i, ob) in cfg.obstacle.iter().take(MAX_OBSTACLES).enumerate() {
            let class_id = cfg
                .obstacle_class
                .iter()
                .position(|k| k.name == ob.class)
                .unwrap_or(0);
            let class = &cfg.obstacle_class[class_id];
            let seed = cfg
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(i as u64 + 1);
            let mut motion = PersonMotion::new(ob, &cfg.table, class.radius_m, seed);
            // The goal box and the resting object are solid: obstacles go
            // around them (slot 1 is cleared once the object is grasped).
            motion.set_keep_out(
                0,
                Some(Bounds::around(
                    cfg.goal.position_m,
                    [0.5 * cfg.goal.size_m[0], 0.5 * cfg.goal.size_m[1]],
                    class.radius_m + cfg.physics.keep_clear_m,
                )),
            );
            let object_half = 0.5 * cfg.object.size_m;
            motion.set_keep_out(
                1,
                Some(Bounds::around(
                    cfg.object.position_m,
                    [object_half, object_half],
                    class.radius_m + cfg.physics.keep_clear_m,
                )),
            );
            obstacles[i] = Some(Obstacle {
                motion,
                class_id: class_id as u32,
                radius_m: class.radius_m,
                height_m: class.height_m,
            });
        }
        let z = cfg.table.z_m;
        Self {
            table_z_m: z,
            obstacles,
            obstacle_count: cfg.obstacle.len().min(MAX_OBSTACLES),
            object_p: Vector3::new(cfg.object.position_m[0], cfg.object.position_m[1], z),
            object_height_m: cfg.object.height_m,
            object_state: ObjectState::Resting,
            goal_p: Vector3::new(cfg.goal.position_m[0], cfg.goal.position_m[1], z),
            goal_half_m: [0.5 * cfg.goal.size_m[0], 0.5 * cfg.goal.size_m[1]],
            goal_height_m: cfg.goal.height_m,
            flange_radius_m: cfg.arm.flange_radius_m,
            contact_margin_m: cfg.arm.contact_height_margin_m,
            grasp_tol_m: cfg.arm.grasp_tolerance_m,
            ee: None,
            contact: false,
            collisions: 0,
            min_separation_m: f64::INFINITY,
        }
    }

    /// Sets the flange position (FK of the newest joint state); non-finite
    /// positions are ignored.
    pub fn set_flange(&mut self, base_p_ee_m: Vector3<f64>) {
        if base_p_ee_m.iter().all(|v| v.is_finite()) {
            self.ee = Some(base_p_ee_m);
        }
    }

    /// The flange position, if any joint state arrived.
    pub fn flange(&self) -> Option<Vector3<f64>> {
        self.ee
    }

    /// Object state.
    pub fn object_state(&self) -> ObjectState {
        self.object_state
    }

    /// Object bottom-face centre, m.
    pub fn object_position(&self) -> Vector3<f64> {
        self.object_p
    }

    /// Collisions counted since start.
    pub fn collisions(&self) -> u32 {
        self.collisions
    }

    /// Smallest separation since start, m (infinite before any flange).
    pub fn min_separation_m(&self) -> f64 {
        self.min_separation_m
    }

    /// Position of obstacle `i` (x, y), m.
    pub fn obstacle_position(&self, i: usize) -> Option<[f64; 2]> {
        self.obstacles
            .get(i)?
            .as_ref()
            .map(|o| o.motion.position_m())
    }

    /// Advances the person by `dt_s`, then updates contact, clearance and
    /// the object.
    ///
    /// # Real-time
    /// No allocation, no lock, no syscall.
    pub fn step(&mut self, dt_s: f64) {
        let target = self.ee.map(|p| [p.x, p.y]);
        for o in self.obstacles.iter_mut().flatten() {
            o.motion.step(dt_s, target);
        }
        self.update_contacts();
        self.update_object();
    }

    fn update_contacts(&mut self) {
        let Some(p) = self.ee else { return };
        let mut contact = false;
        let mut sep = f64::INFINITY;
        for o in self.obstacles.iter().flatten() {
            let q = o.motion.position_m();
            let base = Vector3::new(q[0], q[1], self.table_z_m);
            sep = sep.min(
                cylinder_surface_distance(&p, &base, o.radius_m, o.height_m) - self.flange_radius_m,
            );
            contact |= in_contact(
                &p,
                &base,
                o.radius_m,
                o.height_m,
                self.flange_radius_m,
                self.contact_margin_m,
            );
        }
        if contact && !self.contact {
            self.collisions = self.collisions.saturating_add(1);
        }
        self.contact = contact;
        self.min_separation_m = self.min_separation_m.min(sep);
    }

    fn update_object(&mut self) {
        let Some(p) = self.ee else { return };
        match self.object_state {
            ObjectState::Resting => {
                let top = self.object_p + Vector3::new(0.0, 0.0, self.object_height_m);
                if (p - top).norm() <= self.grasp_tol_m {
                    // The pick spot's keep-out stays: just grasped, the
                    // flange is at grasp height and needs about 0.25 s to
                    // rise over an obstacle, which an adversary waiting at
                    // the keep-out edge closes in 0.2 s.
                    self.object_state = ObjectState::Grasped;
                    self.object_p = p - Vector3::new(0.0, 0.0, self.object_height_m);
                }
            }
            ObjectState::Grasped => {
                self.object_p = p - Vector3::new(0.0, 0.0, self.object_height_m);
                let over_goal = (p.x - self.goal_p.x).abs() <= self.goal_half_m[0]
                    && (p.y - self.goal_p.y).abs() <= self.goal_half_m[1];
                let release_z =
                    self.goal_p.z + self.goal_height_m + self.object_height_m + self.grasp_tol_m;
                if over_goal && p.z <= release_z {
                    self.object_state = ObjectState::Placed;
                    self.object_p = Vector3::new(p.x, p.y, self.table_z_m);
                }
            }
            ObjectState::Placed => {}
        }
    }

    /// The ground-truth sample for this instant.
    ///
    /// # Real-time
    /// No allocation.
    pub fn truth(&self, stamp_ns: u64, seq: u64) -> WorldTruth {
        let mut t = WorldTruth {
            stamp_ns,
            seq,
            obstacle_count: self.obstacle_count as u32,
            collisions: self.collisions,
            min_separation_m: self.min_separation_m,
            object_base_p_m: self.object_p.into(),
            goal_base_p_m: self.goal_p.into(),
            ee_base_p_m: self.ee.map_or([f64::NAN; 3], Into::into),
            ..WorldTruth::default()
        };
        for (slot, o) in t.obstacles.iter_mut().zip(self.obstacles.iter()) {
            if let Some(o) = o {
                let p = o.motion.position_m();
                let v = o.motion.velocity_m_s();
                *slot = ObstacleTruth {
                    base_p_m: [p[0], p[1], self.table_z_m],
                    base_v_m_s: [v[0], v[1], 0.0],
                    radius_m: o.radius_m,
                    height_m: o.height_m,
                    class_id: o.class_id,
                    active: 1,
                };
            }
        }
        t.flags = match self.object_state {
            ObjectState::Resting => 0,
            ObjectState::Grasped => world_flags::GRASPED,
            ObjectState::Placed => world_flags::PLACED,
        } | if self.contact {
            world_flags::IN_COLLISION
        } else {
            0
        };
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{MotionKind, Overrides};

    fn world() -> (WorldConfig, World) {
        let mut cfg = WorldConfig::default_with(&Overrides::default()).unwrap();
        // One static-ish obstacle: an adversarial one without target moves
        // only toward the flange; keep the flange away unless testing.
        cfg.obstacle.truncate(1);
        cfg.obstacle[0].motion = MotionKind::Line;
        cfg.obstacle[0].speed_m_s = 0.1;
        let w = World::new(&cfg);
        (cfg, w)
    }

    #[test]
    fn cylinder_distance_outside_above_and_inside() {
        let base = Vector3::new(0.5, 0.0, 0.0);
        let d = |x: f64, y: f64, z: f64| {
            cylinder_surface_distance(&Vector3::new(x, y, z), &base, 0.05, 0.15)
        };
        assert!((d(0.6, 0.0, 0.1) - 0.05).abs() < 1e-12); // beside
        assert!((d(0.5, 0.0, 0.25) - 0.10).abs() < 1e-12); // above
        assert!((d(0.58, 0.0, 0.19) - 0.05).abs() < 1e-12); // 3-4-5 off the rim
        assert!((d(0.5, 0.0, 0.1) + 0.05).abs() < 1e-12); // inside, nearest: top/side
        assert!((d(0.53, 0.0, 0.075) + 0.02).abs() < 1e-12); // inside, nearest: side
    }

    #[test]
    fn contact_needs_the_flange_within_radius_and_below_top_plus_margin() {
        let base = Vector3::new(0.5, 0.0, 0.0);
        let c =
            |x: f64, z: f64| in_contact(&Vector3::new(x, 0.0, z), &base, 0.05, 0.15, 0.04, 0.02);
        assert!(c(0.58, 0.1));
        assert!(!c(0.6, 0.1));
        assert!(c(0.5, 0.16));
        assert!(!c(0.5, 0.18));
    }

    #[test]
    fn collisions_count_entries_and_min_separation_tracks_the_closest_pass() {
        let (_, mut w) = world();
        let q = w.obstacle_position(0).unwrap();
        let far = Vector3::new(q[0] - 0.3, q[1], 0.3);
        w.set_flange(far);
        w.step(1e-6);
        assert_eq!(w.collisions(), 0);
        assert!(w.min_separation_m() > 0.1);
        for pass in 1..=3 {
            let q = w.obstacle_position(0).unwrap();
            w.set_flange(Vector3::new(q[0], q[1], 0.1));
            w.step(1e-6);
            w.step(1e-6); // staying in contact is one collision
            assert_eq!(w.collisions(), pass);
            assert_ne!(w.truth(0, 0).flags & world_flags::IN_COLLISION, 0);
            let q = w.obstacle_position(0).unwrap();
            w.set_flange(Vector3::new(q[0] - 0.3, q[1], 0.3));
            w.step(1e-6);
            assert_eq!(w.truth(0, 0).flags & world_flags::IN_COLLISION, 0);
        }
        // Inside the 0.15 m high cylinder at 0.1: 0.05 to the top, minus 0.04.
        assert!((w.min_separation_m() - (-0.05 - 0.04)).abs() < 1e-6);
        let t = w.truth(5, 6);
        assert_eq!(t.collisions, 3);
        assert_eq!((t.stamp_ns, t.seq, t.obstacle_count), (5, 6, 1));
        assert_eq!(t.obstacles[0].active, 1);
        assert_eq!(t.obstacles[1].active, 0);
    }

    #[test]
    fn object_is_grasped_carried_and_placed_in_the_goal_box() {
        let (cfg, mut w) = world();
        let obj = w.object_position();
        let h = cfg.object.height_m;
        // 3 cm above the top face: outside the 2 cm tolerance.
        w.set_flange(obj + Vector3::new(0.0, 0.0, h + 0.03));
        w.step(1e-6);
        assert_eq!(w.object_state(), ObjectState::Resting);
        w.set_flange(obj + Vector3::new(0.005, 0.0, h + 0.015));
        w.step(1e-6);
        assert_eq!(w.object_state(), ObjectState::Grasped);
        assert_ne!(w.truth(0, 0).flags & world_flags::GRASPED, 0);
        // Carried high over the goal: still grasped, moving with the flange.
        let g = cfg.goal.position_m;
        let high = Vector3::new(g[0], g[1], 0.4);
        w.set_flange(high);
        w.step(1e-6);
        assert_eq!(w.object_state(), ObjectState::Grasped);
        assert!((w.object_position() - (high - Vector3::new(0.0, 0.0, h))).norm() < 1e-12);
        // Lowered to the release height beside the goal: still grasped.
        let release_z = cfg.goal.height_m + h + cfg.arm.grasp_tolerance_m;
        w.set_flange(Vector3::new(g[0] + 0.2, g[1], release_z - 0.001));
        w.step(1e-6);
        assert_eq!(w.object_state(), ObjectState::Grasped);
        // Over the goal at the release height: placed, on the table.
        w.set_flange(Vector3::new(g[0] + 0.01, g[1], release_z - 0.001));
        w.step(1e-6);
        assert_eq!(w.object_state(), ObjectState::Placed);
        let t = w.truth(0, 0);
        assert_eq!(
            t.flags & (world_flags::PLACED | world_flags::GRASPED),
            world_flags::PLACED
        );
        assert_eq!(t.object_base_p_m, [g[0] + 0.01, g[1], cfg.table.z_m]);
        // Final: the flange leaving does not pick it up again.
        w.set_flange(Vector3::new(g[0] + 0.01, g[1], h + 0.01));
        w.step(1e-6);
        assert_eq!(w.object_state(), ObjectState::Placed);
    }
}
