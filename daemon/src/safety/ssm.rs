//! Speed and separation monitoring (ISO/TS 15066:2016, 5.5.4), in the IK
//! loop: the layer that holds when planning fails.
//!
//! Every IK cycle, for each tracked obstacle `j` (an upright cylinder on the
//! table, from the task loop's Kalman tracks) and each sphere of the
//! robot's body ([`crate::robot::body`]: the flange's, of `robot_radius_m`,
//! and those along the links, of `link_radius_m`; at the last command,
//! each moving with its own candidate velocity `v`), the monitor compares
//! the separation `S_j` (distance between the two surfaces) with the
//! protective separation distance
//!
//! ```text
//! S_p = S_h + S_r + S_s + C + Z_d + Z_r
//!     = v_h (T_r + T_s) + v_r T_r + v_r T_s / 2 + C + Z_d + Z_r
//! ```
//!
//! - `v_h`: the obstacle's speed towards the flange: its measured speed
//!   `|v_j| + k sigma_v` once the track's velocity is known to
//!   `measured_velocity_sigma_max_m_s`, else `human_speed_bound_m_s`
//!   (ISO 13855: 1.6 m/s walking, 2.0 m/s hand-arm), times `|n_xy|`, the
//!   horizontal part of the separation direction `n` (a column slides on
//!   the table; it cannot rise to a flange above its top).
//! - `v_r = max(0, -v . n)`: the sphere's speed towards the obstacle.
//! - `T_r`: reaction time, measured per track: the age of its newest camera
//!   measurement (camera latency + task loop delay, and the time it has
//!   coasted unseen) + one IK period + the drive's latency. A track the
//!   camera has not measured for a while (another obstacle hides it, or it
//!   left the image) is not a blind spot: its Kalman prediction stands,
//!   with `S_p` growing by `v_h` per second of age and `Z_d` by its
//!   growing `sigma_p`, and its speed falls back to the bound once its
//!   velocity sigma grows past `measured_velocity_sigma_max_m_s`. The
//!   tracker drops it after `loss_frames`. A track that vanished under the
//!   arm (the top-down camera cannot see there), or that the newest frame
//!   did not measure near the flange's vertical (the arm may be what hides
//!   it, and its prediction coasts away from a person who follows the
//!   arm), is held as hidden, and
//!   placed at its worst: its axis right under each sphere. Its separation
//!   is the sphere's height above its top (negative at or below the top:
//!   a stop); a column cannot rise, so only the sphere's own downward
//!   speed enters its `S_p`.
//! - `T_s = max_i |qd_i| / a_joint`: the controlled stop decelerates every
//!   joint with one scale at the joint acceleration limit
//!   ([`crate::ik_loop`]), so every sphere's speed falls linearly to zero
//!   and it travels `v_r T_s / 2` towards the obstacle.
//! - `C` (intrusion distance), `Z_d = sensing_uncertainty_m + k sigma_p`
//!   (the track's position uncertainty) and `Z_r` (the robot's position
//!   uncertainty: its tracking lag) are margins.
//!
//! Scaling the commanded velocity by `s` scales `v_r` and `T_s`, so `S_p`
//! is a quadratic in `s`; the monitor takes the largest `s` in `[0, 1]`
//! with `S_p(s) <= S_j` for every pair of sphere and obstacle. When even `s = 0` does not
//! satisfy it (`S_j < S_p(0)`), the arm is brought to a separation stop: a
//! monitored standstill (stop category 2). No motion is let through in the
//! stop, not even one away from the obstacle: a retreat was tried and, in
//! the closed-loop runs, turned contacts at standstill into contacts while
//! moving (an obstacle that turned back met the retreating arm). It goes on
//! by itself once every obstacle is `resume_margin_m` beyond its `S_p(0)`:
//! in ISO/TS 15066 an ordinary separation event restarts automatically; a
//! sensor fault does not (that is the perception watchdog's latched
//! protective stop).
//!
//! Pure: no IPC, no OS; every method is real-time (no allocation).

use nalgebra::Vector3;
use shm_schemas::{MAX_TRACKED_OBSTACLES, ObstacleTracks, TrackedObstacle};

use crate::config::SsmSection;
use crate::robot::body::{BodySpheres, MAX_BODY_SPHERES};

/// The monitor's configuration: `[ssm]` of the daemon configuration as
/// read (its fields are the terms above) and what the IK loop adds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SsmConfig {
    /// `[ssm]`: C, Z_d, Z_r, the speed bound, the robot sphere, margins.
    pub section: SsmSection,
    /// IK period, s.
    pub ik_period_s: f64,
    /// Joint acceleration limit of the controlled stop, rad/s^2.
    pub joint_accel_limit_rad_s2: f64,
}

/// What the monitor decided for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SsmVerdict {
    /// Speed scale for the commanded velocity, `[0, 1]`.
    pub scale: f64,
    /// Separation S to the obstacle that limits the speed most, m
    /// (infinite: none tracked).
    pub separation_m: f64,
    /// S_p of that obstacle at the scaled speed, m.
    pub protective_distance_m: f64,
    /// In a separation stop.
    pub stopped: bool,
    /// This cycle entered the stop.
    pub stop_began: bool,
    /// The body sphere of that pair (0: the flange's).
    pub sphere: u32,
}

impl SsmVerdict {
    /// No constraint (monitor off, or nothing tracked).
    pub const FREE: Self = Self {
        scale: 1.0,
        separation_m: f64::INFINITY,
        protective_distance_m: 0.0,
        stopped: false,
        stop_began: false,
        sphere: 0,
    };
}

/// Distance from the point `p` to an upright solid cylinder (bottom-face
/// centre `base`, radius `r`, height `h`; negative inside) and the unit
/// direction in which it grows fastest (from the cylinder towards `p`).
///
/// # Real-time
/// No allocation.
pub fn cylinder_distance(
    p: &Vector3<f64>,
    base: &Vector3<f64>,
    r: f64,
    h: f64,
) -> (f64, Vector3<f64>) {
    let dx = p.x - base.x;
    let dy = p.y - base.y;
    let d = dx.hypot(dy);
    let radial = if d > 1e-12 {
        Vector3::new(dx / d, dy / d, 0.0)
    } else {
        Vector3::x()
    };
    let (bottom, top) = (base.z, base.z + h);
    let dr = d - r;
    let dz_up = p.z - top;
    let dz_down = bottom - p.z;
    let dz = dz_up.max(dz_down);
    let up = if dz_up >= dz_down {
        Vector3::z()
    } else {
        -Vector3::z()
    };
    if dr <= 0.0 && dz <= 0.0 {
        // Inside: the nearest face.
        return if dr > dz { (dr, radial) } else { (dz, up) };
    }
    let (a, b) = (dr.max(0.0), dz.max(0.0));
    let dist = a.hypot(b);
    let n = (radial * a + up * b) / dist;
    (dist, n)
}

/// The largest `s` in `[0, 1]` with
/// `v_h (T_r + s T_1) + s a T_r + s^2 a T_1 / 2 + margin <= separation`
/// (`None` when even `s = 0` fails).
fn largest_scale(
    separation_m: f64,
    human_m_s: f64,
    approach_m_s: f64,
    reaction_s: f64,
    stop_time_1_s: f64,
    margin_m: f64,
) -> Option<f64> {
    let c0 = human_m_s * reaction_s + margin_m - separation_m;
    if c0 > 0.0 || c0.is_nan() {
        return None;
    }
    let a = 0.5 * approach_m_s * stop_time_1_s;
    let b = human_m_s * stop_time_1_s + approach_m_s * reaction_s;
    let s = if a > 1e-12 {
        (-b + (b * b - 4.0 * a * c0).sqrt()) / (2.0 * a)
    } else if b > 1e-12 {
        -c0 / b
    } else {
        1.0
    };
    Some(s.clamp(0.0, 1.0))
}

/// The protective separation distance (module docs) at scale `s`, m.
fn protective_distance_m(
    s: f64,
    human_m_s: f64,
    approach_m_s: f64,
    reaction_s: f64,
    stop_time_1_s: f64,
    margin_m: f64,
) -> f64 {
    let stop_s = s * stop_time_1_s;
    human_m_s * (reaction_s + stop_s)
        + s * approach_m_s * reaction_s
        + 0.5 * s * approach_m_s * stop_s
        + margin_m
}

/// The monitor's state: the newest tracks, the stop latch and counters.
#[derive(Debug, Clone)]
pub struct SeparationMonitor {
    config: SsmConfig,
    tracks: Box<ObstacleTracks>,
    /// Tracks that vanished under the arm, kept where they were last seen
    /// (their measurement ages: the arm stays stopped while any is held).
    hidden: Box<[TrackedObstacle; MAX_TRACKED_OBSTACLES]>,
    hidden_count: usize,
    /// When each track of `tracks` was first seen (`stamp_ns` of the first
    /// sample that held its id), by slot.
    first_seen_ns: Box<[u64; MAX_TRACKED_OBSTACLES]>,
    /// The flange at the last evaluation (for the occlusion test).
    last_p_m: Option<Vector3<f64>>,
    have_tracks: bool,
    last_seq: Option<u64>,
    stopped: bool,
    /// Entries into a separation stop.
    pub stops: u64,
    /// Cycles in a separation stop.
    pub stop_cycles: u64,
    /// Cycles whose speed was scaled down.
    pub scaled_cycles: u64,
    /// Smallest separation while the arm was commanded to move, m.
    pub min_separation_m: f64,
    /// Tracks samples refused (malformed), so far.
    pub rejected: u64,
}

/// Flange speeds below this count as standstill (for
/// [`SeparationMonitor::min_separation_m`]), m/s.
const MOVING_M_S: f64 = 1e-3;

impl SeparationMonitor {
    /// A monitor with no tracks yet (allocates the track buffer once).
    pub fn new(config: SsmConfig) -> Self {
        Self {
            config,
            tracks: Box::default(),
            hidden: Box::new([TrackedObstacle::default(); MAX_TRACKED_OBSTACLES]),
            hidden_count: 0,
            first_seen_ns: Box::new([0; MAX_TRACKED_OBSTACLES]),
            last_p_m: None,
            have_tracks: false,
            last_seq: None,
            stopped: false,
            stops: 0,
            stop_cycles: 0,
            scaled_cycles: 0,
            min_separation_m: f64::INFINITY,
            rejected: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SsmConfig {
        &self.config
    }

    /// Takes a tracks sample from the task loop. A malformed one (count
    /// beyond the slots, a non-finite or negative field, a stamp in the
    /// future) is refused and counted; a duplicate or older `seq` is
    /// ignored. Returns whether it was taken.
    ///
    /// # Real-time
    /// No allocation (a 3 KiB copy).
    pub fn on_tracks(&mut self, t: &ObstacleTracks, now_ns: u64) -> bool {
        let future_tolerance_ns = (self.config.ik_period_s * 1e9) as u64;
        let well_formed = (t.count as usize) <= MAX_TRACKED_OBSTACLES
            && t.stamp_ns <= now_ns.saturating_add(future_tolerance_ns)
            && t.active()
                .iter()
                .all(|o| well_formed_track(o, now_ns, future_tolerance_ns));
        if !well_formed {
            self.rejected += 1;
            return false;
        }
        if self.last_seq.is_some_and(|last| t.seq <= last) {
            return false;
        }
        self.last_seq = Some(t.seq);
        self.update_first_seen(t);
        self.update_hidden(t);
        *self.tracks = *t;
        self.have_tracks = true;
        true
    }

    /// Carries each track's first-seen stamp from the old sample to `new`
    /// (by id); a new id is first seen now. Called before `tracks` becomes
    /// `new`: `first_seen_ns` is then indexed by `new`'s slots.
    fn update_first_seen(&mut self, new: &ObstacleTracks) {
        let mut next = [0u64; MAX_TRACKED_OBSTACLES];
        let old = self.tracks.active();
        for (slot, n) in new.active().iter().enumerate() {
            next[slot] = old
                .iter()
                .position(|o| o.id == n.id)
                .map_or(new.stamp_ns, |k| self.first_seen_ns[k]);
        }
        *self.first_seen_ns = next;
    }

    /// Occlusion: a track of the old sample missing from `new` that stood
    /// under the arm is held as hidden; a hidden track is let go once `new`
    /// has a track of its class first seen after the hidden one's last
    /// measurement (re-acquired, maybe under a new id while the old one
    /// still coasted). Needs `first_seen_ns` of `new` ([`Self::update_first_seen`]).
    fn update_hidden(&mut self, new: &ObstacleTracks) {
        let old = self.tracks.active();
        // Hold first, then release: a track dropped and re-born under a new
        // id in the same sample (an id switch) is seen, not hidden.
        if let Some(p) = self.last_p_m {
            for o in old {
                let gone = !new.active().iter().any(|n| n.id == o.id);
                // As in `evaluate`: a track that coasted away from under
                // the arm before the tracker dropped it may still be there.
                let coast_s =
                    self.tracks.stamp_ns.saturating_sub(o.measured_stamp_ns) as f64 * 1e-9;
                let under = maybe_under(o, &p, coast_s, self.config.section.occlusion_radius_m);
                let held = self.hidden[..self.hidden_count]
                    .iter()
                    .any(|h| h.id == o.id);
                if gone && under && !held && self.hidden_count < MAX_TRACKED_OBSTACLES {
                    self.hidden[self.hidden_count] = *o;
                    self.hidden_count += 1;
                }
            }
        }
        let first_seen = &self.first_seen_ns;
        let seen_since = |h: &TrackedObstacle| {
            new.active().iter().enumerate().any(|(slot, n)| {
                n.class_id == h.class_id && n.id != h.id && first_seen[slot] >= h.measured_stamp_ns
            })
        };
        let mut k = 0;
        while k < self.hidden_count {
            if seen_since(&self.hidden[k]) {
                self.hidden_count -= 1;
                self.hidden[k] = self.hidden[self.hidden_count];
            } else {
                k += 1;
            }
        }
    }

    /// Tracks held as hidden under the arm.
    pub fn hidden_count(&self) -> usize {
        self.hidden_count
    }

    /// Lets go of the hidden tracks: an operator's explicit `resume`
    /// (who sees the scene) vouches that nothing is under the arm.
    pub fn clear_hidden(&mut self) {
        self.hidden_count = 0;
    }

    /// Enabled and holding tracks: only then can [`Self::evaluate`] return
    /// anything but [`SsmVerdict::FREE`] (callers skip the flange's FK).
    pub fn watching(&self) -> bool {
        self.config.section.enabled && self.have_tracks
    }

    /// In a separation stop.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// Forgets the stop (the arm left tracking: a hold of any kind takes
    /// over, and the next motion starts from a fresh verdict).
    pub fn reset_stop(&mut self) {
        self.stopped = false;
    }

    /// The verdict for the flange sphere alone at `p_m` (commanded, base
    /// frame, radius `robot_radius_m`) moving with `v_m_s`: a body that is
    /// only its flange (a Cartesian arm; the golden cases).
    ///
    /// # Real-time
    /// No allocation.
    pub fn evaluate_point(
        &mut self,
        now_ns: u64,
        p_m: &Vector3<f64>,
        v_m_s: &Vector3<f64>,
        stop_time_s: f64,
    ) -> SsmVerdict {
        let body = BodySpheres::single(*p_m, self.config.section.robot_radius_m);
        let mut v = [Vector3::zeros(); MAX_BODY_SPHERES];
        v[0] = *v_m_s;
        self.evaluate(now_ns, &body, &v, stop_time_s)
    }

    /// The verdict for the robot's body: its spheres `body` (at the last
    /// command, base frame; sphere 0 the flange's), each moving with its
    /// candidate velocity `v_m_s[k]`, and a controlled stop that would
    /// take `stop_time_s` (at scale 1). Every sphere is checked against
    /// every obstacle; the tightest pair sets the verdict.
    ///
    /// # Real-time
    /// No allocation: one pass over the spheres for each of at most 32
    /// tracks (and the hidden ones).
    pub fn evaluate(
        &mut self,
        now_ns: u64,
        body: &BodySpheres,
        v_m_s: &[Vector3<f64>; MAX_BODY_SPHERES],
        stop_time_s: f64,
    ) -> SsmVerdict {
        let c = self.config;
        if !c.section.enabled || !self.have_tracks || body.count == 0 {
            return SsmVerdict::FREE;
        }
        let mut verdict = SsmVerdict::FREE;
        let mut blind = false;
        // The tightest pair: smallest scale, then smallest S - S_p(0).
        let mut tightest = (f64::INFINITY, f64::INFINITY);
        let mut resume_ok = true;
        let mut cycle_min_m = f64::INFINITY;
        let sample_age_s = now_ns.saturating_sub(self.tracks.stamp_ns) as f64 * 1e-9;
        if sample_age_s > c.section.tracks_max_age_s {
            blind = true;
        }
        let count = body.count.min(MAX_BODY_SPHERES);
        let flange = body.flange_m();
        self.last_p_m = Some(flange);
        let seen_count = self.tracks.active().len();
        let newest_frame_ns = self.tracks.source_frame_stamp_ns;
        let occlusion_m = c.section.occlusion_radius_m;
        let hidden = &self.hidden[..self.hidden_count];
        for (k, o) in self.tracks.active().iter().chain(hidden).enumerate() {
            let measured_age_s = now_ns.saturating_sub(o.measured_stamp_ns) as f64 * 1e-9;
            let reaction_s = measured_age_s + c.ik_period_s + c.section.drive_latency_s;
            let speed = Vector3::from(o.base_v_m_s).norm();
            // Under the arm already: a track the newest frame did not
            // measure, last measured near the flange's vertical, is as good
            // as hidden (the arm may be what hides it) before the tracker
            // drops it. Its prediction cannot be trusted there: a person
            // who follows the arm stays under it while the prediction
            // coasts away (at `speed`, for `measured_age_s`).
            let unseen_under_arm = k < seen_count
                && o.measured_stamp_ns < newest_frame_ns
                && maybe_under(o, &flange, measured_age_s, occlusion_m);
            let worst_place = k >= seen_count || unseen_under_arm;
            let v_h = if o.velocity_sigma_m_s <= c.section.measured_velocity_sigma_max_m_s {
                speed + c.section.sigma_factor * o.velocity_sigma_m_s
            } else {
                c.section.human_speed_bound_m_s.max(speed)
            };
            let margin = c.section.intrusion_distance_m
                + c.section.sensing_uncertainty_m
                + c.section.sigma_factor * o.position_sigma_m
                + c.section.robot_uncertainty_m;
            for (j, (p, v)) in body.centre_m[..count]
                .iter()
                .zip(&v_m_s[..count])
                .enumerate()
            {
                // A column hidden under the arm may stand anywhere the
                // camera cannot see: the worst place is right under each
                // sphere (the module docs). A track hidden elsewhere is a
                // prediction.
                let base = if worst_place {
                    Vector3::new(p.x, p.y, o.base_p_m[2])
                } else {
                    Vector3::from(o.base_p_m)
                };
                let (d, n) = cylinder_distance(p, &base, o.radius_m, o.height_m);
                let separation = d - body.radius_m[j];
                let human = v_h * n.xy().norm();
                let approach = (-v.dot(&n)).max(0.0);
                let at_rest = protective_distance_m(0.0, human, approach, reaction_s, 0.0, margin);
                let s = largest_scale(separation, human, approach, reaction_s, stop_time_s, margin)
                    .unwrap_or(0.0);
                if separation - at_rest < c.section.resume_margin_m {
                    resume_ok = false;
                }
                let key = (s, separation - at_rest);
                if key < tightest {
                    tightest = key;
                    verdict.scale = s;
                    verdict.separation_m = separation;
                    verdict.protective_distance_m =
                        protective_distance_m(s, human, approach, reaction_s, stop_time_s, margin);
                    verdict.sphere = j as u32;
                }
                cycle_min_m = cycle_min_m.min(separation);
            }
        }
        let must_stop = blind || verdict.scale <= 0.0;
        let was_stopped = self.stopped;
        self.stopped = if was_stopped {
            must_stop || !resume_ok
        } else {
            must_stop
        };
        if self.stopped {
            verdict.scale = 0.0;
            self.stop_cycles += 1;
        } else if verdict.scale < 1.0 {
            self.scaled_cycles += 1;
        }
        verdict.stopped = self.stopped;
        verdict.stop_began = self.stopped && !was_stopped;
        if verdict.stop_began {
            self.stops += 1;
        }
        let moving = v_m_s[..count].iter().any(|v| v.norm() > MOVING_M_S);
        if moving {
            self.min_separation_m = self.min_separation_m.min(cycle_min_m);
        }
        verdict
    }
}

fn well_formed_track(o: &TrackedObstacle, now_ns: u64, future_tolerance_ns: u64) -> bool {
    let finite = o
        .base_p_m
        .iter()
        .chain(o.base_v_m_s.iter())
        .all(|v| v.is_finite());
    let non_negative = [
        o.position_sigma_m,
        o.velocity_sigma_m_s,
        o.radius_m,
        o.height_m,
    ]
    .iter()
    .all(|v| v.is_finite() && *v >= 0.0);
    finite
        && non_negative
        && o.radius_m < 10.0
        && o.height_m < 10.0
        && o.measured_stamp_ns <= now_ns.saturating_add(future_tolerance_ns)
}

/// Whether `o` may stand under the flange at `flange_m`: its axis within
/// its radius plus `occlusion_m` of the flange's vertical, widened by how
/// far its prediction has coasted since its last measurement (its speed
/// times `coast_s`): a person who follows the arm stays under it while
/// the prediction drifts away.
fn maybe_under(
    o: &TrackedObstacle,
    flange_m: &Vector3<f64>,
    coast_s: f64,
    occlusion_m: f64,
) -> bool {
    let speed = Vector3::from(o.base_v_m_s).norm();
    (flange_m.x - o.base_p_m[0]).hypot(flange_m.y - o.base_p_m[1])
        <= o.radius_m + occlusion_m + speed * coast_s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> SsmConfig {
        SsmConfig {
            section: SsmSection {
                enabled: true,
                human_speed_bound_m_s: 1.6,
                measured_velocity_sigma_max_m_s: 0.25,
                sigma_factor: 2.0,
                intrusion_distance_m: 0.01,
                sensing_uncertainty_m: 0.01,
                robot_uncertainty_m: 0.01,
                robot_radius_m: 0.04,
                link_radius_m: 0.05,
                drive_latency_s: 0.004,
                resume_margin_m: 0.02,
                tracks_max_age_s: 0.2,
                occlusion_radius_m: 0.1,
            },
            ik_period_s: 0.004,
            joint_accel_limit_rad_s2: 8.0,
        }
    }

    fn tracks(now_ns: u64, x: f64, vx: f64) -> ObstacleTracks {
        let mut t = ObstacleTracks {
            stamp_ns: now_ns,
            seq: now_ns,
            source_frame_stamp_ns: now_ns,
            count: 1,
            ..ObstacleTracks::default()
        };
        t.tracks[0] = TrackedObstacle {
            base_p_m: [x, 0.0, 0.0],
            base_v_m_s: [vx, 0.0, 0.0],
            position_sigma_m: 0.0,
            velocity_sigma_m_s: 0.0,
            radius_m: 0.05,
            height_m: 0.3,
            measured_stamp_ns: now_ns,
            id: 1,
            class_id: 0,
        };
        t
    }

    #[test]
    fn cylinder_distance_is_the_surface_distance_and_its_direction() {
        let base = Vector3::new(0.0, 0.0, 0.0);
        // Beside: radial.
        let (d, n) = cylinder_distance(&Vector3::new(0.3, 0.0, 0.1), &base, 0.1, 0.2);
        assert!((d - 0.2).abs() < 1e-12 && (n - Vector3::x()).norm() < 1e-12);
        // Above the top: vertical.
        let (d, n) = cylinder_distance(&Vector3::new(0.05, 0.0, 0.5), &base, 0.1, 0.2);
        assert!((d - 0.3).abs() < 1e-12 && (n - Vector3::z()).norm() < 1e-12);
        // Off the rim: diagonal, a 3-4-5 triangle.
        let (d, n) = cylinder_distance(&Vector3::new(0.4, 0.0, 0.6), &base, 0.1, 0.2);
        assert!((d - 0.5).abs() < 1e-12);
        assert!((n - Vector3::new(0.6, 0.0, 0.8)).norm() < 1e-12);
        // Inside: negative.
        let (d, _) = cylinder_distance(&Vector3::new(0.08, 0.0, 0.1), &base, 0.1, 0.2);
        assert!((d + 0.02).abs() < 1e-12);
    }

    #[test]
    fn the_scale_meets_the_protective_distance_exactly_when_it_binds() {
        // S_p(s) = S at the returned scale: the largest admissible one.
        let (sep, vh, a, tr, t1, m) = (0.4, 1.0, 0.8, 0.05, 0.2, 0.03);
        let s = largest_scale(sep, vh, a, tr, t1, m).unwrap();
        assert!(s > 0.0 && s < 1.0);
        let sp = protective_distance_m(s, vh, a, tr, t1, m);
        assert!((sp - sep).abs() < 1e-12, "S_p {sp} vs S {sep}");
        // Closer than S_p(0): no admissible speed.
        assert!(largest_scale(vh * tr + m - 1e-6, vh, a, tr, t1, m).is_none());
        // Far away: full speed.
        assert_eq!(largest_scale(5.0, vh, a, tr, t1, m), Some(1.0));
    }

    #[test]
    fn an_approaching_obstacle_slows_then_stops_the_arm_and_leaving_restarts_it() {
        let mut m = SeparationMonitor::new(config());
        let p = Vector3::new(0.0, 0.0, 0.1);
        let v = Vector3::new(0.5, 0.0, 0.0); // towards +x
        let now = 1_000_000_000;
        // Nothing tracked yet: free.
        assert_eq!(m.evaluate_point(now, &p, &v, 0.2), SsmVerdict::FREE);
        // An obstacle 1.5 m ahead, coming at 1 m/s: full speed.
        assert!(m.on_tracks(&tracks(now, 1.5, -1.0), now));
        let far = m.evaluate_point(now, &p, &v, 0.2);
        assert_eq!(far.scale, 1.0);
        // 0.2 m ahead: scaled down, S_p(s) = S.
        assert!(m.on_tracks(&tracks(now + 1, 0.2 + 0.05 + 0.04, -1.0), now + 1));
        let near = m.evaluate_point(now + 1, &p, &v, 0.2);
        assert!(near.scale > 0.0 && near.scale < 1.0, "{near:?}");
        assert!((near.separation_m - 0.2).abs() < 1e-9);
        assert!((near.protective_distance_m - near.separation_m).abs() < 1e-9);
        assert!(!near.stopped);
        // 3 cm: inside S_p(0) = 1.0 m/s * 0.008 s + 0.03 m: a stop.
        assert!(m.on_tracks(&tracks(now + 2, 0.03 + 0.09, -1.0), now + 2));
        let stop = m.evaluate_point(now + 2, &p, &v, 0.2);
        assert!(stop.stopped && stop.stop_began && stop.scale == 0.0);
        assert_eq!(m.stops, 1);
        // Beyond S_p(0) (0.03 m for a resting obstacle), within the resume
        // margin: still stopped.
        assert!(m.on_tracks(&tracks(now + 3, 0.045 + 0.09, 0.0), now + 3));
        let held = m.evaluate_point(now + 3, &p, &Vector3::zeros(), 0.0);
        assert!(held.stopped && !held.stop_began);
        // The obstacle walked away: the arm goes on by itself.
        assert!(m.on_tracks(&tracks(now + 4, 1.0, 1.0), now + 4));
        let gone = m.evaluate_point(now + 4, &p, &v, 0.2);
        assert!(!gone.stopped && gone.scale > 0.0);
        assert_eq!(m.stops, 1);
    }

    #[test]
    fn every_sphere_of_the_body_is_monitored_with_its_own_velocity() {
        // A body of two spheres: the flange far from the obstacle, a link
        // sphere (radius 0.05) 0.1 m beside it and moving towards it.
        let now = 1_000_000_000;
        let mut body = BodySpheres::single(Vector3::new(-1.0, 0.0, 0.1), 0.04);
        body.centre_m[1] = Vector3::new(0.0, 0.0, 0.1);
        body.radius_m[1] = 0.05;
        body.count = 2;
        let mut v = [Vector3::zeros(); MAX_BODY_SPHERES];
        v[0] = Vector3::new(-0.5, 0.0, 0.0); // the flange moves away
        v[1] = Vector3::new(0.5, 0.0, 0.0); // the link towards +x
        let mut m = SeparationMonitor::new(config());
        // The obstacle's surface 0.12 m from the link sphere's centre: a
        // separation of 0.07 m, inside S_p at full speed (0.084 m).
        assert!(m.on_tracks(&tracks(now, 0.12 + 0.05, 0.0), now));
        let verdict = m.evaluate(now, &body, &v, 0.2);
        assert_eq!(verdict.sphere, 1, "{verdict:?}");
        assert!((verdict.separation_m - 0.07).abs() < 1e-12, "{verdict:?}");
        assert!(verdict.scale > 0.0 && verdict.scale < 1.0, "{verdict:?}");
        assert!(
            (verdict.protective_distance_m - 0.07).abs() < 1e-9,
            "{verdict:?}"
        );
        // The flange alone, in the same place: free.
        let mut flange_only = SeparationMonitor::new(config());
        assert!(flange_only.on_tracks(&tracks(now, 0.12 + 0.05, 0.0), now));
        let alone = flange_only.evaluate_point(now, &body.centre_m[0], &v[0], 0.2);
        assert_eq!(alone.scale, 1.0, "{alone:?}");
        // The link sphere 1 cm from the obstacle: a stop, and the minimum
        // separation while moving is the link's.
        assert!(m.on_tracks(&tracks(now + 1, 0.06 + 0.05, 0.0), now + 1));
        let stop = m.evaluate(now + 1, &body, &v, 0.2);
        assert!(stop.stopped && stop.sphere == 1, "{stop:?}");
        assert!(
            (m.min_separation_m - 0.01).abs() < 1e-12,
            "{}",
            m.min_separation_m
        );
    }

    #[test]
    fn in_a_stop_no_motion_is_let_through_not_even_away() {
        let mut m = SeparationMonitor::new(config());
        let p = Vector3::new(0.0, 0.0, 0.1);
        let now = 1_000_000_000;
        // A resting obstacle 2 cm from the flange (+x): inside S_p(0).
        assert!(m.on_tracks(&tracks(now, 0.02 + 0.09, 0.0), now));
        for (k, v) in [[0.3, 0.0, 0.0], [-0.3, 0.0, 0.0], [0.0, 0.3, 0.0]]
            .into_iter()
            .enumerate()
        {
            let verdict = m.evaluate_point(now + k as u64, &p, &Vector3::from(v), 0.1);
            assert!(
                verdict.stopped && verdict.scale == 0.0,
                "{v:?}: {verdict:?}"
            );
        }
        assert_eq!((m.stops, m.stop_cycles), (1, 3));
    }

    #[test]
    fn a_track_that_vanishes_under_the_arm_keeps_it_stopped_until_seen_again() {
        let mut m = SeparationMonitor::new(config());
        let p = Vector3::new(0.0, 0.0, 0.3); // above the column's axis
        let v = Vector3::new(0.0, 0.0, -0.2); // coming down
        let now = 1_000_000_000;
        let ms = 1_000_000;
        // A column right under the flange: seen, then its track is dropped
        // (the arm hides it from the top-down camera).
        let mut seen = tracks(now, 0.0, 0.0);
        seen.tracks[0].position_sigma_m = 0.0;
        assert!(m.on_tracks(&seen, now));
        m.evaluate_point(now, &p, &v, 0.1);
        let mut empty = ObstacleTracks {
            stamp_ns: now + 20 * ms,
            seq: seen.seq + 1,
            ..ObstacleTracks::default()
        };
        assert!(m.on_tracks(&empty, now + 20 * ms));
        assert_eq!(m.hidden_count(), 1);
        // The flange is level with the column's top (0.3 m): held right
        // under it, the column touches the sphere. A stop at once, however
        // long the tracks stay empty.
        for k in 0..=20 {
            let t = now + 20 * ms + k * 50 * ms;
            empty.seq += 1;
            empty.stamp_ns = t;
            assert!(m.on_tracks(&empty, t));
            let verdict = m.evaluate_point(t, &p, &v, 0.1);
            assert!(verdict.stopped && verdict.scale == 0.0, "{k}: {verdict:?}");
        }
        // The camera sees a column of that class again (a new track, away
        // from the arm): the hidden one is let go and the arm goes on.
        let t = now + 2_000 * ms;
        let mut back = tracks(t, 1.0, 0.0);
        back.seq = empty.seq + 1;
        back.tracks[0].id = 2;
        assert!(m.on_tracks(&back, t));
        assert_eq!(m.hidden_count(), 0);
        assert!(!m.evaluate_point(t, &p, &v, 0.1).stopped);
        // An id switch under the arm (dropped and re-born in one sample):
        // seen, so not held.
        let mut under = back;
        under.seq += 1;
        under.tracks[0].base_p_m = [0.05, 0.0, 0.0];
        assert!(m.on_tracks(&under, t));
        m.evaluate_point(t, &p, &v, 0.1);
        let mut switched = under;
        switched.seq += 1;
        switched.tracks[0].id = 3;
        assert!(m.on_tracks(&switched, t));
        assert_eq!(m.hidden_count(), 0);
        // A track that vanishes far from the arm (it left the image) is not
        // held.
        let mut far = switched;
        far.seq += 1;
        far.tracks[0].base_p_m = [1.0, 0.0, 0.0];
        assert!(m.on_tracks(&far, t));
        let mut gone = far;
        gone.seq += 1;
        gone.count = 0;
        assert!(m.on_tracks(&gone, t + ms));
        assert_eq!(m.hidden_count(), 0);
    }

    #[test]
    fn a_hidden_column_is_under_the_flange_wherever_it_goes_and_lets_it_pass_above_its_top() {
        let ms = 1_000_000;
        let now = 1_000_000_000;
        let mut m = SeparationMonitor::new(config());
        let mut seen = tracks(now, 0.05, 0.0);
        seen.tracks[0].height_m = 0.15;
        assert!(m.on_tracks(&seen, now));
        // The flange 0.27 m up, 5 cm beside the column's axis: the camera
        // loses the column under the arm's disc.
        let high = Vector3::new(0.0, 0.0, 0.27);
        let across = Vector3::new(0.0, 0.2, 0.0);
        assert!(!m.evaluate_point(now, &high, &across, 0.05).stopped);
        let mut empty = ObstacleTracks {
            stamp_ns: now + 20 * ms,
            seq: seen.seq + 1,
            ..ObstacleTracks::default()
        };
        assert!(m.on_tracks(&empty, now + 20 * ms));
        assert_eq!(m.hidden_count(), 1);
        // Moving across, 0.3 m away from where it was last seen, and long
        // after: the separation is the height above the top, 0.27 - 0.15 -
        // 0.04 = 80 mm, beyond S_p (margins 30 mm, no downward speed).
        for k in 1..=20u64 {
            let t = now + 20 * ms + k * 50 * ms;
            empty.seq += 1;
            empty.stamp_ns = t;
            assert!(m.on_tracks(&empty, t));
            let p = Vector3::new(0.0, 0.3 * k as f64 / 20.0, 0.27);
            let verdict = m.evaluate_point(t, &p, &across, 0.05);
            assert!(!verdict.stopped && verdict.scale == 1.0, "{k}: {verdict:?}");
            assert!((verdict.separation_m - 0.08).abs() < 1e-12, "{verdict:?}");
        }
        // Coming down towards the top: scaled, then stopped.
        let t = now + 1_100 * ms;
        let down = Vector3::new(0.0, 0.0, -0.3);
        let v = m.evaluate_point(t, &Vector3::new(0.0, 0.3, 0.23), &down, 0.1);
        assert!(!v.stopped && v.scale < 1.0, "{v:?}");
        let v = m.evaluate_point(t, &Vector3::new(0.0, 0.3, 0.21), &down, 0.1);
        assert!(v.stopped, "{v:?}");
    }

    /// A 0.15 m column last measured under the flange (at the origin) 0.5
    /// s before `now`, its track coasted 0.3 m away at 0.6 m/s; the newest
    /// frame, 10 ms old, did not measure it.
    fn coasting_from_under_the_flange(now: u64) -> ObstacleTracks {
        let ms = 1_000_000;
        let mut t = tracks(now, 0.30, 0.6);
        t.tracks[0].height_m = 0.15;
        t.tracks[0].measured_stamp_ns = now - 500 * ms;
        t.source_frame_stamp_ns = now - 10 * ms;
        t
    }

    #[test]
    fn a_track_the_newest_frame_missed_under_the_arm_is_placed_at_its_worst_at_once() {
        // A person follows the arm, right under the flange, and the arm
        // hides them from the camera: the tracker coasts their track away
        // on its old velocity (0.6 m/s for 0.5 s: 0.3 m off) before it
        // drops it. The arm coming down must stop on what may be under it,
        // not on the drifted prediction (the 13 cm campaign, seed 5005 at
        // 1.0 m/s: -50 mm while moving, docs/RESULTS.md).
        let ms = 1_000_000;
        let now = 1_000_000_000;
        let coasting = coasting_from_under_the_flange(now);
        // The flange 0.2 m up, over the column's last place, coming down.
        let p = Vector3::new(0.0, 0.0, 0.20);
        let down = Vector3::new(0.0, 0.0, -0.4);
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&coasting, now));
        // Placed under the flange: 0.20 - 0.15 - 0.04 = 10 mm above the top.
        let v = m.evaluate_point(now, &p, &down, 0.1);
        assert!(v.stopped, "{v:?}");
        assert!((v.separation_m - 0.01).abs() < 1e-12, "{v:?}");
        // The same estimate measured in the newest frame is believed: the
        // column stands 0.3 m off, and the arm goes on.
        let mut seen = coasting;
        seen.tracks[0].measured_stamp_ns = seen.source_frame_stamp_ns;
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&seen, now));
        let v = m.evaluate_point(now, &p, &down, 0.1);
        assert!(!v.stopped && v.separation_m > 0.2, "{v:?}");
        // Unseen for one frame but last measured far from the flange's
        // vertical: a prediction, as before.
        let mut far = coasting;
        far.tracks[0].base_p_m = [1.0, 0.0, 0.0];
        far.tracks[0].measured_stamp_ns = now - 50 * ms;
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&far, now));
        let v = m.evaluate_point(now, &p, &down, 0.1);
        assert!(!v.stopped && v.separation_m > 0.8, "{v:?}");
    }

    #[test]
    fn a_track_dropped_after_coasting_away_from_under_the_arm_is_held_as_hidden() {
        // The same person under the arm: the tracker coasts the track 0.3 m
        // away (0.6 m/s, 0.5 s) and then drops it. Dropped, it is held
        // under the arm, not forgotten because its prediction drifted
        // beyond radius + occlusion_radius_m (the 13 cm campaign, seed 5038
        // at 1.6 m/s: -47 mm while moving, docs/RESULTS.md).
        let ms = 1_000_000;
        let now = 1_000_000_000;
        let coasting = coasting_from_under_the_flange(now);
        let p = Vector3::new(0.0, 0.0, 0.20);
        let down = Vector3::new(0.0, 0.0, -0.4);
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&coasting, now));
        assert!(m.evaluate_point(now, &p, &down, 0.1).stopped);
        let t = now + 20 * ms;
        let dropped = ObstacleTracks {
            stamp_ns: t,
            seq: t,
            source_frame_stamp_ns: t - 10 * ms,
            count: 0,
            ..ObstacleTracks::default()
        };
        assert!(m.on_tracks(&dropped, t));
        assert_eq!(m.hidden_count(), 1);
        let v = m.evaluate_point(t, &p, &down, 0.1);
        assert!(v.stopped, "{v:?}");
        assert!((v.separation_m - 0.01).abs() < 1e-12, "{v:?}");
        // Dropped far from the flange's vertical (1 m off, coasted 30 mm):
        // forgotten, as before.
        let mut far = coasting;
        far.tracks[0].base_p_m = [1.0, 0.0, 0.0];
        far.tracks[0].measured_stamp_ns = now - 50 * ms;
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&far, now));
        m.evaluate_point(now, &p, &down, 0.1);
        assert!(m.on_tracks(&dropped, t));
        assert_eq!(m.hidden_count(), 0);
        assert!(!m.evaluate_point(t, &p, &down, 0.1).stopped);
    }

    #[test]
    fn a_track_the_camera_lost_sight_of_is_a_growing_prediction_not_a_blind_spot() {
        // Another obstacle hides a column from the camera: its track coasts
        // while the others are measured. Far away it does not stop the arm;
        // its protective distance grows with the age of its measurement.
        let ms = 1_000_000;
        let now = 1_000_000_000;
        let p = Vector3::new(0.0, 0.0, 0.1);
        let v = Vector3::new(0.1, 0.0, 0.0);
        let coasting = |age_ms: u64, x: f64| {
            let mut t = tracks(now, x, 0.0);
            t.tracks[0].measured_stamp_ns = now - age_ms * ms;
            t.tracks[0].velocity_sigma_m_s = 0.1;
            t.tracks[0].base_v_m_s = [-0.3, 0.0, 0.0];
            t
        };
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&coasting(300, 0.6), now));
        let far = m.evaluate_point(now, &p, &v, 0.1);
        assert!(!far.stopped && far.scale == 1.0, "{far:?}");
        // S_p grows by v_h = |v| + k sigma_v = 0.5 m/s per second of age.
        let sp_at = |age_ms: u64| {
            let mut m = SeparationMonitor::new(config());
            assert!(m.on_tracks(&coasting(age_ms, 0.3), now));
            m.evaluate_point(now, &p, &Vector3::zeros(), 0.0)
                .protective_distance_m
        };
        assert!((sp_at(300) - sp_at(100) - 0.5 * 0.2).abs() < 1e-9);
        // Close, it does stop.
        let mut m = SeparationMonitor::new(config());
        assert!(m.on_tracks(&coasting(300, 0.05 + 0.04 + 0.1), now));
        assert!(m.evaluate_point(now, &p, &v, 0.1).stopped);
    }

    #[test]
    fn a_hidden_track_is_let_go_when_its_class_was_seen_since_even_under_an_id_born_earlier() {
        // The tracker lost a column (coasting id 1) and re-acquired it as
        // id 2; then id 1 coasts under the flange and is dropped. Id 2,
        // first seen after id 1's last measurement, is that column.
        let ms = 1_000_000;
        let now = 1_000_000_000;
        let p = Vector3::new(0.0, 0.0, 0.3);
        let mut m = SeparationMonitor::new(config());
        let mut both = tracks(now, 0.02, 0.0);
        both.tracks[0].measured_stamp_ns = now - 250 * ms;
        both.tracks[1] = both.tracks[0];
        both.tracks[1].id = 2;
        both.tracks[1].base_p_m = [0.5, 0.0, 0.0];
        both.tracks[1].measured_stamp_ns = now;
        both.count = 2;
        assert!(m.on_tracks(&both, now));
        m.evaluate_point(now, &p, &Vector3::zeros(), 0.0);
        let mut dropped = both;
        dropped.seq += 1;
        dropped.stamp_ns = now + 20 * ms;
        dropped.tracks[0] = dropped.tracks[1];
        dropped.count = 1;
        assert!(m.on_tracks(&dropped, now + 20 * ms));
        assert_eq!(m.hidden_count(), 0, "re-acquired before it vanished");
        assert!(
            !m.evaluate_point(now + 20 * ms, &p, &Vector3::zeros(), 0.0)
                .stopped
        );

        // Without that second track, the same drop is held, and stops the arm.
        let mut m = SeparationMonitor::new(config());
        let mut one = both;
        one.count = 1;
        assert!(m.on_tracks(&one, now));
        m.evaluate_point(now, &p, &Vector3::zeros(), 0.0);
        let mut empty = one;
        empty.seq += 1;
        empty.stamp_ns = now + 20 * ms;
        empty.count = 0;
        assert!(m.on_tracks(&empty, now + 20 * ms));
        assert_eq!(m.hidden_count(), 1);
        assert!(
            m.evaluate_point(now + 20 * ms, &p, &Vector3::zeros(), 0.0)
                .stopped
        );
    }

    #[test]
    fn tracks_that_stop_arriving_stop_the_arm() {
        let mut m = SeparationMonitor::new(config());
        let p = Vector3::new(0.0, 0.0, 0.1);
        let now = 1_000_000_000;
        assert!(m.on_tracks(&tracks(now, 1.5, 0.0), now));
        assert!(!m.evaluate_point(now, &p, &Vector3::zeros(), 0.0).stopped);
        let later = now + 250_000_000;
        assert!(m.evaluate_point(later, &p, &Vector3::zeros(), 0.0).stopped);
    }

    #[test]
    fn malformed_tracks_are_refused_and_old_ones_ignored() {
        let mut m = SeparationMonitor::new(config());
        let now = 1_000_000_000;
        let mut bad = tracks(now, 1.0, 0.0);
        bad.count = 33;
        assert!(!m.on_tracks(&bad, now));
        let mut bad = tracks(now, 1.0, 0.0);
        bad.tracks[0].radius_m = f64::NAN;
        assert!(!m.on_tracks(&bad, now));
        let mut bad = tracks(now, 1.0, 0.0);
        bad.tracks[0].measured_stamp_ns = now + 1_000_000_000;
        assert!(!m.on_tracks(&bad, now));
        assert_eq!(m.rejected, 3);
        assert!(m.on_tracks(&tracks(now, 1.0, 0.0), now));
        assert!(!m.on_tracks(&tracks(now, 1.0, 0.0), now), "same seq");
    }
}
