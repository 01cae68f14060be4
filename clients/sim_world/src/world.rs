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
//! - The robot is a set of spheres ([`apprentice_daemon::robot::body`],
//!   the geometry the daemon's separation monitor uses): the flange, a
//!   point `p` (FK of the measured joints) with a radius
//!   `arm.flange_radius_m`, and spheres of `arm.link_radius_m` strung
//!   along the links from the shoulder. The **separation** of a sphere
//!   from an obstacle is the distance from its centre to the cylinder's
//!   surface minus its radius (negative inside; [`separation_m`]); the
//!   robot's is the smallest over its spheres, and it is **in contact**
//!   exactly when the smallest separation over the obstacles is below 0:
//!   one definition, so a link or the flange beside a column, on its top
//!   face or dipping into it are all contact, and `min_separation_m < 0` if
//!   and only if a contact happened. A collision is counted on every entry into
//!   contact (the flag `IN_COLLISION` is set while in contact);
//!   `min_separation_m` is the minimum separation since start.
//! - The robot **moves** while its fastest sphere's speed is above
//!   `arm.standstill_speed_m_s` (flag `MOVING`). The speed is the distance
//!   between a sphere's two newest positions over the difference of their
//!   joint-state stamps (CLOCK_MONOTONIC ns, [`World::set_flange`]); a
//!   sample whose stamp is not newer than the last taken one (a duplicate
//!   or a reordered sample) is ignored, position and all. Before the second
//!   sample the speed is unknown and the robot counts as standing still;
//!   between samples the last estimate holds.
//! - **Contacts while moving**: a contact (one entry into contact, counted
//!   in `collisions`) counts once in `contacts_while_moving` at the first
//!   world step of it at which the robot moves, i.e. when it begins while
//!   the robot moves, or when the robot starts moving while it lasts (a
//!   robot pushing out of a contact it was standing in). A contact that
//!   starts and ends while the robot stands still is a **contact at
//!   standstill** (`collisions - contacts_while_moving`: an obstacle moved
//!   into the standing robot, which speed-and-separation monitoring
//!   allows). `min_separation_while_moving_m` is the minimum separation
//!   over the world steps at which the robot moves.
//! - Contact and separation are evaluated at every world step ([`World::step`])
//!   with the newest flange position and moving state.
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

use apprentice_daemon::robot::body::{BodySpheres, MAX_BODY_SPHERES};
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

/// Separation of the flange sphere (centre `p`, radius `flange_radius_m`)
/// from an upright solid cylinder (see [`cylinder_surface_distance`]), m;
/// negative: the sphere enters the cylinder.
///
/// # Real-time
/// No allocation.
pub fn separation_m(
    p: &Vector3<f64>,
    base: &Vector3<f64>,
    r: f64,
    h: f64,
    flange_radius_m: f64,
) -> f64 {
    cylinder_surface_distance(p, base, r, h) - flange_radius_m
}

/// Flange contact test: exactly [`separation_m`] `< 0` (see the module
/// docs).
///
/// # Real-time
/// No allocation.
pub fn in_contact(
    p: &Vector3<f64>,
    base: &Vector3<f64>,
    r: f64,
    h: f64,
    flange_radius_m: f64,
) -> bool {
    separation_m(p, base, r, h, flange_radius_m) < 0.0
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
    standstill_speed_m_s: f64,
    grasp_tol_m: f64,
    ee: Option<Vector3<f64>>,
    /// Joint-state stamp of `ee`, ns.
    ee_stamp_ns: u64,
    /// The robot's spheres at `ee_stamp_ns` (sphere 0 the flange's).
    body: BodySpheres,
    /// Fastest sphere's speed from the two newest samples, m/s (None
    /// before two).
    speed_m_s: Option<f64>,
    moving: bool,
    contact: bool,
    /// The current contact has been counted in `contacts_while_moving`.
    contact_counted_moving: bool,
    collisions: u32,
    contacts_while_moving: u32,
    min_separation_m: f64,
    min_separation_while_moving_m: f64,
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
            standstill_speed_m_s: cfg.arm.standstill_speed_m_s,
            grasp_tol_m: cfg.arm.grasp_tolerance_m,
            ee: None,
            ee_stamp_ns: 0,
            body: BodySpheres::default(),
            speed_m_s: None,
            moving: false,
            contact: false,
            contact_counted_moving: false,
            collisions: 0,
            contacts_while_moving: 0,
            min_separation_m: f64::INFINITY,
            min_separation_while_moving_m: f64::INFINITY,
        }
    }

    /// Sets the flange alone (a body of one sphere of `arm.flange_radius_m`)
    /// at `base_p_ee_m`; see [`World::set_body`].
    ///
    /// # Real-time
    /// No allocation.
    pub fn set_flange(&mut self, base_p_ee_m: Vector3<f64>, stamp_ns: u64) -> bool {
        self.set_body(
            &BodySpheres::single(base_p_ee_m, self.flange_radius_m),
            stamp_ns,
        )
    }

    /// Sets the robot's body (its spheres at the newest joint state, sphere
    /// 0 the flange's: [`apprentice_daemon::robot::body`]) measured at
    /// `stamp_ns` (the joint state's CLOCK_MONOTONIC stamp) and updates the
    /// speed and the moving state (see the module docs). Returns whether
    /// the sample was taken: an empty body, a non-finite centre or radius,
    /// or a stamp not newer than the last taken sample's (duplicate or out
    /// of order), is ignored and changes nothing.
    ///
    /// # Real-time
    /// No allocation.
    pub fn set_body(&mut self, body: &BodySpheres, stamp_ns: u64) -> bool {
        let n = body.count.min(MAX_BODY_SPHERES);
        let finite = n > 0
            && body.centre_m[..n]
                .iter()
                .all(|c| c.iter().all(|v| v.is_finite()))
            && body.radius_m[..n]
                .iter()
                .all(|r| r.is_finite() && *r >= 0.0);
        if !finite {
            return false;
        }
        if self.ee.is_some() {
            if stamp_ns <= self.ee_stamp_ns {
                return false;
            }
            // > 0 ns: checked above. Spheres that are in both samples (a
            // body of another size compares its flange only).
            let dt_s = (stamp_ns - self.ee_stamp_ns) as f64 * 1e-9;
            let common = if self.body.count == n { n } else { 1 };
            let speed = (0..common)
                .map(|k| (body.centre_m[k] - self.body.centre_m[k]).norm() / dt_s)
                .fold(0.0, f64::max);
            self.speed_m_s = Some(speed);
            self.moving = speed > self.standstill_speed_m_s;
        }
        self.ee = Some(body.flange_m());
        self.ee_stamp_ns = stamp_ns;
        self.body = *body;
        true
    }

    /// The flange position, if any joint state arrived.
    pub fn flange(&self) -> Option<Vector3<f64>> {
        self.ee
    }

    /// The fastest sphere's speed from the two newest samples, m/s (None
    /// before two).
    pub fn flange_speed_m_s(&self) -> Option<f64> {
        self.speed_m_s
    }

    /// Whether the robot moves (fastest sphere's speed above
    /// `arm.standstill_speed_m_s`).
    pub fn moving(&self) -> bool {
        self.moving
    }

    /// Object state.
    pub fn object_state(&self) -> ObjectState {
        self.object_state
    }

    /// Object bottom-face centre, m.
    pub fn object_position(&self) -> Vector3<f64> {
        self.object_p
    }

    /// Collisions counted since start: entries into contact, moving or not.
    pub fn collisions(&self) -> u32 {
        self.collisions
    }

    /// Contacts while the robot moves since start (see the module docs);
    /// at most [`World::collisions`].
    pub fn contacts_while_moving(&self) -> u32 {
        self.contacts_while_moving
    }

    /// Smallest separation since start, m (infinite before any flange).
    pub fn min_separation_m(&self) -> f64 {
        self.min_separation_m
    }

    /// Smallest separation over the steps at which the robot moved, m
    /// (infinite while it has not moved).
    pub fn min_separation_while_moving_m(&self) -> f64 {
        self.min_separation_while_moving_m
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
        if self.ee.is_none() {
            return;
        }
        let mut sep = f64::INFINITY;
        let n = self.body.count.min(MAX_BODY_SPHERES);
        for o in self.obstacles.iter().flatten() {
            let q = o.motion.position_m();
            let base = Vector3::new(q[0], q[1], self.table_z_m);
            for k in 0..n {
                sep = sep.min(separation_m(
                    &self.body.centre_m[k],
                    &base,
                    o.radius_m,
                    o.height_m,
                    self.body.radius_m[k],
                ));
            }
        }
        let contact = sep < 0.0;
        if contact && !self.contact {
            self.collisions = self.collisions.saturating_add(1);
            self.contact_counted_moving = false;
        }
        if contact && self.moving && !self.contact_counted_moving {
            self.contacts_while_moving = self.contacts_while_moving.saturating_add(1);
            self.contact_counted_moving = true;
        }
        self.contact = contact;
        self.min_separation_m = self.min_separation_m.min(sep);
        if self.moving {
            self.min_separation_while_moving_m = self.min_separation_while_moving_m.min(sep);
        }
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
            contacts_while_moving: self.contacts_while_moving,
            min_separation_while_moving_m: self.min_separation_while_moving_m,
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
        } | if self.moving { world_flags::MOVING } else { 0 };
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{MotionKind, Overrides};

    /// 5 ms, the world period of the default scene.
    const DT_NS: u64 = 5_000_000;

    fn world() -> (WorldConfig, World) {
        let mut cfg = WorldConfig::default_with(&Overrides::default()).unwrap();
        // One obstacle, back and forth along y at x = 0.65 (start y = 0.25,
        // end y = -0.25) at 0.1 m/s.
        cfg.obstacle.truncate(1);
        cfg.obstacle[0].motion = MotionKind::Line;
        cfg.obstacle[0].speed_m_s = 0.1;
        let w = World::new(&cfg);
        (cfg, w)
    }

    /// One red column (r 0.05 m, h 0.15 m) standing at (0.65, 0.0), clear
    /// of the goal and pick keep-outs.
    fn static_world() -> (WorldConfig, World) {
        let mut cfg = WorldConfig::default_with(&Overrides::default()).unwrap();
        cfg.obstacle.truncate(1);
        cfg.obstacle[0].motion = MotionKind::Static;
        cfg.obstacle[0].start_m = [0.65, 0.0];
        cfg.validate("test").unwrap();
        let w = World::new(&cfg);
        assert_eq!(w.obstacle_position(0), Some([0.65, 0.0]));
        (cfg, w)
    }

    /// Feeds joint-state samples every `DT_NS` and steps the world once per
    /// sample.
    struct Feed {
        t_ns: u64,
    }

    impl Feed {
        fn new() -> Self {
            Self {
                t_ns: 1_000_000_000,
            }
        }

        fn at(&mut self, w: &mut World, p: Vector3<f64>) {
            self.t_ns += DT_NS;
            assert!(w.set_flange(p, self.t_ns));
            w.step(DT_NS as f64 * 1e-9);
        }
    }

    fn flags(w: &World) -> u32 {
        w.truth(0, 0).flags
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
    fn contact_is_exactly_a_negative_separation_on_the_side_and_on_the_top() {
        let base = Vector3::new(0.5, 0.0, 0.0);
        let c = |x: f64, z: f64| in_contact(&Vector3::new(x, 0.0, z), &base, 0.05, 0.15, 0.04);
        // Touching the side: 3 cm from the side, radius 4 cm.
        assert!(c(0.58, 0.1));
        assert!(!c(0.6, 0.1));
        // Dipping into the top: 3 cm above it (the old rule, below the top
        // plus a 2 cm margin, missed this while the separation was -1 cm).
        assert!(c(0.5, 0.18));
        assert!(!c(0.5, 0.2));
        // Over the rim: 3-4-5 is 5 cm away, beyond the radius.
        assert!(!c(0.58, 0.19));
        assert!(c(0.57, 0.17));
        // Inside.
        assert!(c(0.5, 0.1));
        // The one definition: contact if and only if separation < 0, over
        // a grid around and over the column.
        for i in 0..=40 {
            for k in 0..=40 {
                let p = Vector3::new(0.35 + 0.0075 * i as f64, 0.01, -0.05 + 0.0075 * k as f64);
                let sep = separation_m(&p, &base, 0.05, 0.15, 0.04);
                assert_eq!(in_contact(&p, &base, 0.05, 0.15, 0.04), sep < 0.0, "{p:?}");
            }
        }
    }

    #[test]
    fn a_flange_dipping_into_a_column_top_is_a_collision_and_above_it_is_not() {
        for (p, contact, sep) in [
            // 3 cm into the top's sphere: -1 cm.
            (Vector3::new(0.65, 0.0, 0.18), true, -0.01),
            // 5 cm over the top: +1 cm.
            (Vector3::new(0.65, 0.0, 0.20), false, 0.01),
            // Beside, 3 cm off the side: -1 cm.
            (Vector3::new(0.57, 0.0, 0.10), true, -0.01),
            // Beside, 5 cm off the side: +1 cm.
            (Vector3::new(0.65, 0.1, 0.05), false, 0.01),
        ] {
            let (_, mut w) = static_world();
            assert!(w.set_flange(p, 1));
            w.step(1e-3);
            let t = w.truth(0, 0);
            assert!((t.min_separation_m - sep).abs() < 1e-9, "{p:?}: {t:?}");
            assert_eq!(t.collisions, u32::from(contact), "{p:?}");
            assert_eq!(t.flags & world_flags::IN_COLLISION != 0, contact, "{p:?}");
            // Separation and contact agree.
            assert_eq!(t.min_separation_m < 0.0, t.collisions > 0, "{p:?}");
            // One sample: no speed, standing still.
            assert_eq!(t.flags & world_flags::MOVING, 0);
            assert_eq!(t.contacts_while_moving, 0);
            assert_eq!(t.min_separation_while_moving_m, f64::INFINITY);
        }
    }

    #[test]
    fn a_link_sphere_in_a_column_is_a_contact_and_a_moving_link_moves_the_robot() {
        // A body of three spheres: the flange 0.35 m above the red column
        // at (0.65, 0.0) (h 0.15 m), a link sphere (r 0.05) 4 cm off its
        // side at mid-height (separation -1 cm), one more far away.
        let mut s = BodySpheres::single(Vector3::new(0.65, 0.0, 0.5), 0.04);
        for (k, c) in [[0.56, 0.0, 0.075], [0.3, 0.0, 0.4]].iter().enumerate() {
            s.centre_m[k + 1] = Vector3::from(*c);
            s.radius_m[k + 1] = 0.05;
        }
        s.count = 3;
        let (_, mut w) = static_world();
        assert!(w.set_body(&s, 1));
        w.step(1e-3);
        let t = w.truth(0, 0);
        assert!((t.min_separation_m + 0.01).abs() < 1e-9, "{t:?}");
        assert_eq!(t.collisions, 1);
        // The flange alone there is clear of the column.
        let (_, mut alone) = static_world();
        assert!(alone.set_flange(s.flange_m(), 1));
        alone.step(1e-3);
        assert_eq!(alone.truth(0, 0).collisions, 0);
        // Only a link moves (the flange stays): the robot moves, and the
        // contact counts as one while moving.
        let mut moved = s;
        moved.centre_m[1].x += 0.001;
        assert!(w.set_body(&moved, 1 + DT_NS));
        w.step(1e-3);
        assert!(w.moving());
        assert_eq!(w.contacts_while_moving(), 1);
        // A body with a non-finite centre is refused.
        let mut bad = moved;
        bad.centre_m[2].y = f64::NAN;
        assert!(!w.set_body(&bad, 1 + 2 * DT_NS));
    }

    #[test]
    fn collisions_count_entries_and_min_separation_tracks_the_closest_pass() {
        let (_, mut w) = world();
        let mut feed = Feed::new();
        let q = w.obstacle_position(0).unwrap();
        feed.at(&mut w, Vector3::new(q[0] - 0.3, q[1], 0.3));
        assert_eq!(w.collisions(), 0);
        assert!(w.min_separation_m() > 0.1);
        for pass in 1..=3 {
            let q = w.obstacle_position(0).unwrap();
            let inside = Vector3::new(q[0], q[1], 0.1);
            feed.at(&mut w, inside);
            // Staying (the flange still, the obstacle crawling) is one
            // collision.
            feed.at(&mut w, inside);
            assert_eq!(w.collisions(), pass);
            // Entered while moving (0.3 m in 5 ms).
            assert_eq!(w.contacts_while_moving(), pass);
            assert_ne!(flags(&w) & world_flags::IN_COLLISION, 0);
            let q = w.obstacle_position(0).unwrap();
            feed.at(&mut w, Vector3::new(q[0] - 0.3, q[1], 0.3));
            assert_eq!(flags(&w) & world_flags::IN_COLLISION, 0);
        }
        // Inside the 0.15 m high cylinder at 0.1: 0.05 to the top, minus 0.04.
        assert!((w.min_separation_m() - (-0.05 - 0.04)).abs() < 1e-3);
        let t = w.truth(5, 6);
        assert_eq!(t.collisions, 3);
        assert_eq!((t.stamp_ns, t.seq, t.obstacle_count), (5, 6, 1));
        assert_eq!(t.obstacles[0].active, 1);
        assert_eq!(t.obstacles[1].active, 0);
    }

    #[test]
    fn moving_follows_the_flange_speed_and_ignores_duplicate_and_backward_stamps() {
        let (cfg, mut w) = static_world();
        assert_eq!(cfg.arm.standstill_speed_m_s, 0.005);
        let p0 = Vector3::new(0.4, 0.0, 0.3);
        let ms = 1_000_000u64;
        // No joint state yet; then one: no speed, standing still.
        assert_eq!(w.flange_speed_m_s(), None);
        assert!(!w.moving());
        assert!(w.set_flange(p0, 100 * ms));
        assert_eq!(w.flange_speed_m_s(), None);
        assert!(!w.moving());
        // 1 mm in 10 ms: 0.1 m/s, moving.
        let p1 = p0 + Vector3::new(0.001, 0.0, 0.0);
        assert!(w.set_flange(p1, 110 * ms));
        assert!((w.flange_speed_m_s().unwrap() - 0.1).abs() < 1e-9);
        assert!(w.moving());
        w.step(1e-3);
        assert_ne!(flags(&w) & world_flags::MOVING, 0);
        // A duplicate stamp (even with another position) and a stamp from
        // the past are ignored: no division by zero, nothing changes.
        assert!(!w.set_flange(p1 + Vector3::new(0.1, 0.0, 0.0), 110 * ms));
        assert!(!w.set_flange(p0, 105 * ms));
        assert!(!w.set_flange(p0, 0));
        assert_eq!(w.flange(), Some(p1));
        assert!((w.flange_speed_m_s().unwrap() - 0.1).abs() < 1e-9);
        assert!(w.moving());
        // Non-finite: ignored too.
        assert!(!w.set_flange(Vector3::new(f64::NAN, 0.0, 0.3), 200 * ms));
        assert_eq!(w.flange(), Some(p1));
        // The next sample is measured against the last one taken (p1 at
        // 110 ms): 0.02 mm in 10 ms = 0.002 m/s, standing still.
        let p2 = p1 + Vector3::new(0.0, 0.00002, 0.0);
        assert!(w.set_flange(p2, 120 * ms));
        assert!((w.flange_speed_m_s().unwrap() - 0.002).abs() < 1e-9);
        assert!(!w.moving());
        w.step(1e-3);
        assert_eq!(flags(&w) & world_flags::MOVING, 0);
        // Between samples the last estimate holds.
        w.step(1e-3);
        assert!(!w.moving());
        // 0.006 m/s is above the 0.005 m/s threshold; 0.004 is below.
        let p3 = p2 + Vector3::new(0.0, 0.0, 0.00006);
        assert!(w.set_flange(p3, 130 * ms));
        assert!(w.moving());
        let p4 = p3 + Vector3::new(0.0, 0.0, 0.00004);
        assert!(w.set_flange(p4, 140 * ms));
        assert!(!w.moving());
        // A huge gap does not overflow: a slow average, standing still.
        assert!(w.set_flange(p4 + Vector3::new(0.1, 0.0, 0.0), u64::MAX));
        assert!(!w.moving());
        // After u64::MAX nothing is newer: ignored, no panic.
        assert!(!w.set_flange(p0, u64::MAX));
        assert!(!w.set_flange(p0, 0));
        // Never in contact here.
        assert_eq!((w.collisions(), w.contacts_while_moving()), (0, 0));
    }

    #[test]
    fn an_obstacle_reaching_the_standing_robot_is_a_contact_at_standstill_until_it_moves() {
        let (_, mut w) = world();
        let mut feed = Feed::new();
        // The flange stands in the obstacle's way (it comes along -y at
        // 0.1 m/s, contact once its axis is 9 cm from the flange).
        let mut p = Vector3::new(0.65, 0.0, 0.1);
        let mut k = 0;
        while w.collisions() == 0 {
            feed.at(&mut w, p);
            k += 1;
            assert!(k < 600, "no contact within 3 s");
        }
        assert_eq!(w.flange_speed_m_s(), Some(0.0));
        assert_eq!(w.contacts_while_moving(), 0);
        let f = flags(&w);
        assert_ne!(f & world_flags::IN_COLLISION, 0);
        assert_eq!(f & world_flags::MOVING, 0);
        assert!(w.min_separation_m() < 0.0);
        assert_eq!(w.min_separation_while_moving_m(), f64::INFINITY);
        // Standing in the contact: still a contact at standstill.
        for _ in 0..10 {
            feed.at(&mut w, p);
        }
        assert_eq!((w.collisions(), w.contacts_while_moving()), (1, 0));
        // The robot starts moving (0.05 m/s along +x) while the contact
        // lasts: it counts once, when motion starts.
        let step = Vector3::new(0.05 * DT_NS as f64 * 1e-9, 0.0, 0.0);
        p += step;
        feed.at(&mut w, p);
        assert!(w.moving());
        assert_ne!(flags(&w) & world_flags::IN_COLLISION, 0);
        assert_ne!(flags(&w) & world_flags::MOVING, 0);
        assert_eq!((w.collisions(), w.contacts_while_moving()), (1, 1));
        assert!(w.min_separation_while_moving_m() < 0.0);
        assert!(w.min_separation_while_moving_m() >= w.min_separation_m());
        // Moving on, stopping and moving again inside the same contact:
        // still one.
        for _ in 0..5 {
            p += step;
            feed.at(&mut w, p);
        }
        for _ in 0..5 {
            feed.at(&mut w, p);
        }
        assert!(!w.moving());
        for _ in 0..5 {
            p += step;
            feed.at(&mut w, p);
        }
        assert_ne!(flags(&w) & world_flags::IN_COLLISION, 0);
        assert_eq!((w.collisions(), w.contacts_while_moving()), (1, 1));
    }

    #[test]
    fn contacts_entered_while_moving_count_once_each_and_standstill_ones_do_not() {
        let (_, mut w) = static_world();
        let mut feed = Feed::new();
        // Toward the column's side at 0.2 m/s (1 mm per 5 ms) from 10 cm
        // of separation, through contact, and back out.
        let v = Vector3::new(0.001, 0.0, 0.0);
        let mut p = Vector3::new(0.65 - 0.05 - 0.04 - 0.1, 0.0, 0.1);
        feed.at(&mut w, p);
        for _ in 0..120 {
            p += v;
            feed.at(&mut w, p);
            assert!(w.moving());
        }
        assert_eq!((w.collisions(), w.contacts_while_moving()), (1, 1));
        // 2 cm deep; every instant was moving: both minima agree.
        assert!((w.min_separation_m() + 0.02).abs() < 1e-9);
        assert_eq!(w.min_separation_while_moving_m(), w.min_separation_m());
        for _ in 0..120 {
            p -= v;
            feed.at(&mut w, p);
        }
        assert_eq!(flags(&w) & world_flags::IN_COLLISION, 0);
        // In again, while moving, 1 cm deep: a second one.
        for _ in 0..110 {
            p += v;
            feed.at(&mut w, p);
        }
        assert_eq!((w.collisions(), w.contacts_while_moving()), (2, 2));
        // Out while moving; then a sample 3 cm deep after a long pause (on
        // average the robot stood still: 13 cm in 100 s) and standing there.
        for _ in 0..110 {
            p -= v;
            feed.at(&mut w, p);
        }
        assert_eq!(flags(&w) & world_flags::IN_COLLISION, 0);
        let inside = Vector3::new(0.65 - 0.05 - 0.01, 0.0, 0.1);
        feed.t_ns += 100_000_000_000;
        feed.at(&mut w, inside);
        assert!(!w.moving());
        feed.at(&mut w, inside);
        assert_ne!(flags(&w) & world_flags::IN_COLLISION, 0);
        assert_eq!((w.collisions(), w.contacts_while_moving()), (3, 2));
        // collisions - contacts_while_moving: the contacts at standstill.
        let t = w.truth(0, 0);
        assert_eq!(t.collisions - t.contacts_while_moving, 1);
        // The deepest contact was at standstill: the minima differ.
        assert!(
            (t.min_separation_m + 0.03).abs() < 1e-9,
            "{}",
            t.min_separation_m
        );
        assert!(
            (t.min_separation_while_moving_m + 0.02).abs() < 1e-9,
            "{}",
            t.min_separation_while_moving_m
        );
    }

    #[test]
    fn object_is_grasped_carried_and_placed_in_the_goal_box() {
        let (cfg, mut w) = world();
        let mut feed = Feed::new();
        let obj = w.object_position();
        let h = cfg.object.height_m;
        // 3 cm above the top face: outside the 2 cm tolerance.
        feed.at(&mut w, obj + Vector3::new(0.0, 0.0, h + 0.03));
        assert_eq!(w.object_state(), ObjectState::Resting);
        feed.at(&mut w, obj + Vector3::new(0.005, 0.0, h + 0.015));
        assert_eq!(w.object_state(), ObjectState::Grasped);
        assert_ne!(flags(&w) & world_flags::GRASPED, 0);
        // Carried high over the goal: still grasped, moving with the flange.
        let g = cfg.goal.position_m;
        let high = Vector3::new(g[0], g[1], 0.4);
        feed.at(&mut w, high);
        assert_eq!(w.object_state(), ObjectState::Grasped);
        assert!((w.object_position() - (high - Vector3::new(0.0, 0.0, h))).norm() < 1e-12);
        // Lowered to the release height beside the goal: still grasped.
        let release_z = cfg.goal.height_m + h + cfg.arm.grasp_tolerance_m;
        feed.at(&mut w, Vector3::new(g[0] + 0.2, g[1], release_z - 0.001));
        assert_eq!(w.object_state(), ObjectState::Grasped);
        // Over the goal at the release height: placed, on the table.
        feed.at(&mut w, Vector3::new(g[0] + 0.01, g[1], release_z - 0.001));
        assert_eq!(w.object_state(), ObjectState::Placed);
        let t = w.truth(0, 0);
        assert_eq!(
            t.flags & (world_flags::PLACED | world_flags::GRASPED),
            world_flags::PLACED
        );
        assert_eq!(t.object_base_p_m, [g[0] + 0.01, g[1], cfg.table.z_m]);
        // Final: the flange leaving does not pick it up again.
        feed.at(&mut w, Vector3::new(g[0] + 0.01, g[1], h + 0.01));
        assert_eq!(w.object_state(), ObjectState::Placed);
    }
}
