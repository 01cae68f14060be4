//! The anthropomorphic motion primitive of paper 001 (section 4, Table 1):
//! 31 parameters that generate a grasping movement as end-effector poses
//! and hand opening at regular intervals.
//!
//! # Trajectory (section 4.1)
//!
//! Two segments, start -> via -> goal (the via point is the movement's
//! highest point). In a segment from `P_A` to `P_E` with tangent
//! directions `d_A`, `d_E`, the next pose is found from the auxiliary
//! points on the tangent lines (eq. 1)
//!
//! ```text
//! H_A = P_A + alpha_A |P_A - P| d_A        H_E = P_E - alpha_E |P_E - P| d_E
//! d   = f unit(H_A - P) + (1 - f) unit(H_E - P)                         (eq. 2)
//! P*  = P + v dt unit(d)                                                  (eq. 4)
//! ```
//!
//! The weight `f` of the initial tangent starts at 1 and reaches 0 when the
//! movement has covered the fraction theta of the segment's chord:
//! `f = clamp(1 - |P - P_A| / (theta |P_E - P_A|), 0, 1)`. (Eq. 3 as
//! printed, `1 - |P_E - P| / (theta |P_E - P_A|)`, would grow from
//! `1 - 1/theta` to 1 towards the goal, the opposite of what the text
//! around it says: "f starts near 1 and gradually shifts towards 0 ... at a
//! certain distance, determined by theta, the influence of the initial
//! direction vanishes completely". We follow the text.) `d` is normalised
//! so that `v` is the speed.
//!
//! Every step keeps at least `cos 80 deg` of its length towards the
//! segment's end (our guard: for tangents that disagree with the points,
//! the pursuit of `H_E` can otherwise orbit the end and never arrive;
//! consistent parameters never reach the guard).
//!
//! Speed: from rest it grows at `accel[0]` until the via point (where it
//! peaks, `v_max` of the paper follows from the acceleration); in the
//! second segment it is `min(v_via, sqrt(2 accel[1] |P_E - P|))`, braking
//! at `accel[1]` to rest at the goal. The segment ends when the goal is
//! within one step.
//!
//! # Hand (section 4.2)
//!
//! Orientation: the first segment keeps a convenient pose (configured);
//! after the via point the hand turns towards the object by interpolating
//! (slerp, over the second segment's progress) to the grasp orientation,
//! whose approach axis (tool z) is the goal tangent. Opening (0 closed, 1
//! open): closed at the start, opening linearly to `opening_at_via` at the
//! via point, then to `opening_max` at `opening_max_at_m` from the goal,
//! and closing linearly to 0 at the goal (people close the hand before they
//! reach the object).
//!
//! # Offsets
//!
//! The two offsets shift the grasp position on the table (x, y of the goal,
//! base frame); the reinforcement learning tunes them (paper 001, 6.4).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Number of parameters (Table 1).
pub const PARAMETER_COUNT: usize = 31;

/// Why a primitive cannot generate a movement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PrimitiveError {
    /// A parameter is out of its domain.
    #[error("parameter {index} ({name}) = {value}: {rule}")]
    BadParameter {
        /// Index in [`Primitive::to_array`] order.
        index: usize,
        /// Its name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        rule: &'static str,
    },
    /// The generator did not reach the goal within its sample budget.
    #[error(
        "segment {segment} did not reach its end within {samples} samples ({remaining_m:.4} m left)"
    )]
    NoArrival {
        /// 1 or 2.
        segment: usize,
        /// The budget.
        samples: usize,
        /// Distance left, m.
        remaining_m: f64,
    },
    /// The generation settings are invalid.
    #[error("generation: {0}")]
    BadConfig(&'static str),
}

/// The 31 parameters. Positions and directions in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Primitive {
    /// Initial point, m.
    pub start_m: Vector3<f64>,
    /// Via point (the highest point), m.
    pub via_m: Vector3<f64>,
    /// Final point, m (before the offsets).
    pub goal_m: Vector3<f64>,
    /// Direction at the initial point.
    pub start_dir: Vector3<f64>,
    /// Direction at the via point.
    pub via_dir: Vector3<f64>,
    /// Direction at the final point (the approach direction).
    pub goal_dir: Vector3<f64>,
    /// Hand opening reached at the via point, [0, 1].
    pub opening_at_via: f64,
    /// Largest hand opening, [0, 1].
    pub opening_max: f64,
    /// Distance from the goal where the opening is largest, m (>= 0).
    pub opening_max_at_m: f64,
    /// Acceleration to the via point and braking to the goal, m/s^2 (> 0).
    pub accel_m_s2: [f64; 2],
    /// theta per segment: the chord fraction after which the initial
    /// tangent no longer acts (> 0).
    pub theta: [f64; 2],
    /// alpha_A, alpha_E per segment (>= 0): how far out the auxiliary
    /// points sit, i.e. how much the segment bends. alpha_A > 1 puts H_A
    /// ahead of a point that moves along the initial tangent (below 1 it
    /// lies behind it and pulls the movement back).
    pub tangent_scale: [[f64; 2]; 2],
    /// Offsets of the grasp position on the table (x, y), m.
    pub offset_m: [f64; 2],
}

/// Parameter names in [`Primitive::to_array`] order.
pub const PARAMETER_NAMES: [&str; PARAMETER_COUNT] = [
    "start.x",
    "start.y",
    "start.z",
    "via.x",
    "via.y",
    "via.z",
    "goal.x",
    "goal.y",
    "goal.z",
    "start_dir.x",
    "start_dir.y",
    "start_dir.z",
    "via_dir.x",
    "via_dir.y",
    "via_dir.z",
    "goal_dir.x",
    "goal_dir.y",
    "goal_dir.z",
    "opening_at_via",
    "opening_max",
    "opening_max_at_m",
    "accel_1",
    "accel_2",
    "theta_1",
    "theta_2",
    "alpha_A_1",
    "alpha_E_1",
    "alpha_A_2",
    "alpha_E_2",
    "offset.x",
    "offset.y",
];

/// Indices of the 8 parameters fitted iteratively (paper 001, 5.2): the
/// two theta, the four tangent scales, the two offsets.
pub const ITERATIVE: [usize; 8] = [23, 24, 25, 26, 27, 28, 29, 30];

/// Indices of the two offsets.
pub const OFFSETS: [usize; 2] = [29, 30];

impl Primitive {
    /// All 31 values.
    pub fn to_array(&self) -> [f64; PARAMETER_COUNT] {
        let v = |a: &Vector3<f64>| [a.x, a.y, a.z];
        let mut o = [0.0; PARAMETER_COUNT];
        o[0..3].copy_from_slice(&v(&self.start_m));
        o[3..6].copy_from_slice(&v(&self.via_m));
        o[6..9].copy_from_slice(&v(&self.goal_m));
        o[9..12].copy_from_slice(&v(&self.start_dir));
        o[12..15].copy_from_slice(&v(&self.via_dir));
        o[15..18].copy_from_slice(&v(&self.goal_dir));
        o[18] = self.opening_at_via;
        o[19] = self.opening_max;
        o[20] = self.opening_max_at_m;
        o[21..23].copy_from_slice(&self.accel_m_s2);
        o[23..25].copy_from_slice(&self.theta);
        o[25..27].copy_from_slice(&self.tangent_scale[0]);
        o[27..29].copy_from_slice(&self.tangent_scale[1]);
        o[29..31].copy_from_slice(&self.offset_m);
        o
    }

    /// From 31 values (see [`PARAMETER_NAMES`]); checked by
    /// [`validate`](Self::validate) when generating.
    pub fn from_array(o: &[f64; PARAMETER_COUNT]) -> Self {
        let v = |i: usize| Vector3::new(o[i], o[i + 1], o[i + 2]);
        Self {
            start_m: v(0),
            via_m: v(3),
            goal_m: v(6),
            start_dir: v(9),
            via_dir: v(12),
            goal_dir: v(15),
            opening_at_via: o[18],
            opening_max: o[19],
            opening_max_at_m: o[20],
            accel_m_s2: [o[21], o[22]],
            theta: [o[23], o[24]],
            tangent_scale: [[o[25], o[26]], [o[27], o[28]]],
            offset_m: [o[29], o[30]],
        }
    }

    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<(), PrimitiveError> {
        let o = self.to_array();
        let bad = |index: usize, rule| {
            Err(PrimitiveError::BadParameter {
                index,
                name: PARAMETER_NAMES[index],
                value: o[index],
                rule,
            })
        };
        if let Some(i) = o.iter().position(|v| !v.is_finite()) {
            return bad(i, "must be finite");
        }
        for (i, d) in [
            (9, &self.start_dir),
            (12, &self.via_dir),
            (15, &self.goal_dir),
        ] {
            if d.norm() < 1e-9 {
                return bad(i, "a direction must not be zero");
            }
        }
        for i in [18, 19] {
            if !(0.0..=1.0).contains(&o[i]) {
                return bad(i, "must be in [0, 1]");
            }
        }
        if o[20] < 0.0 {
            return bad(20, "must be >= 0");
        }
        for i in [21, 22, 23, 24] {
            if o[i] <= 0.0 {
                return bad(i, "must be > 0");
            }
        }
        if let Some(k) = o[25..29].iter().position(|v| *v < 0.0) {
            return bad(25 + k, "must be >= 0");
        }
        // H_E behind the segment's end by more than the distance left makes
        // the pursuit overshoot and orbit the end instead of arriving.
        for i in [26, 28] {
            if o[i] >= 1.0 {
                return bad(i, "must be < 1 (alpha_E >= 1 orbits the segment's end)");
            }
        }
        if (self.via_m - self.start_m).norm() < 1e-6 {
            return bad(3, "the via point must differ from the start");
        }
        if (self.goal() - self.via_m).norm() < 1e-6 {
            return bad(6, "the goal must differ from the via point");
        }
        Ok(())
    }

    /// The final point with the offsets applied, m.
    pub fn goal(&self) -> Vector3<f64> {
        self.goal_m + Vector3::new(self.offset_m[0], self.offset_m[1], 0.0)
    }
}

/// How a movement is sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Generation {
    /// Time between poses, s.
    pub dt_s: f64,
    /// Most samples per segment.
    pub max_samples: usize,
    /// Orientation of the hand during the first segment (base frame).
    pub carry_orientation: UnitQuaternion<f64>,
    /// Slowest speed in the braking phase, m/s (so the goal is reached in
    /// finite time).
    pub min_speed_m_s: f64,
}

impl Default for Generation {
    fn default() -> Self {
        Self {
            dt_s: 0.01,
            max_samples: 2000,
            // Flange pointing down (tool z along -z of the base).
            carry_orientation: UnitQuaternion::from_axis_angle(
                &Vector3::x_axis(),
                std::f64::consts::PI,
            ),
            min_speed_m_s: 0.005,
        }
    }
}

/// One generated pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Time from the start, s.
    pub t_s: f64,
    /// Position, base frame, m.
    pub p_m: Vector3<f64>,
    /// Hand orientation, base frame.
    pub orientation: UnitQuaternion<f64>,
    /// Hand opening, [0, 1].
    pub opening: f64,
    /// Speed, m/s.
    pub speed_m_s: f64,
}

/// The orientation whose tool z axis is `approach`, with its x axis as
/// close as possible to `reference`'s.
pub fn grasp_orientation(
    approach: &Vector3<f64>,
    reference: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    let z = approach.normalize();
    let mut x = reference * Vector3::x();
    x -= z * x.dot(&z);
    if x.norm() < 1e-6 {
        x = reference * Vector3::y();
        x -= z * x.dot(&z);
    }
    let x = x.normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

fn unit_or(v: Vector3<f64>, fallback: Vector3<f64>) -> Vector3<f64> {
    let n = v.norm();
    if n > 1e-9 { v / n } else { fallback }
}

/// Smallest component of a step towards its segment's end, as a cosine
/// (80 degrees): a guard against orbiting, inactive for consistent
/// parameters.
const MIN_ALONG: f64 = 0.17;

/// Segment geometry.
struct Segment {
    a: Vector3<f64>,
    e: Vector3<f64>,
    d_a: Vector3<f64>,
    d_e: Vector3<f64>,
    theta: f64,
    alpha: [f64; 2],
}

impl Segment {
    /// The unit direction of the next step from `p` (eq. 1-3).
    fn direction(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let chord = (self.e - self.a).norm();
        let h_a = self.a + self.d_a * (self.alpha[0] * (self.a - p).norm());
        let h_e = self.e - self.d_e * (self.alpha[1] * (self.e - p).norm());
        let f = (1.0 - (p - self.a).norm() / (self.theta * chord)).clamp(0.0, 1.0);
        let to_e = unit_or(h_e - p, self.e - p);
        let d = unit_or(h_a - p, self.d_a) * f + unit_or(to_e, self.d_e) * (1.0 - f);
        let d = unit_or(d, unit_or(self.e - p, self.d_e));
        // Every step must shorten the way to the end: tangents that
        // disagree with the points (a shape moved to another place) would
        // otherwise make the pursuit of H_E orbit the end.
        let c = unit_or(self.e - p, self.d_e);
        let along = d.dot(&c);
        if along >= MIN_ALONG {
            return d;
        }
        let side = unit_or(d - c * along, Vector3::zeros());
        side * (1.0 - MIN_ALONG * MIN_ALONG).sqrt() + c * MIN_ALONG
    }
}

impl Primitive {
    /// The movement: poses every `g.dt_s` from the start to the goal.
    pub fn generate(&self, g: &Generation) -> Result<Vec<Pose>, PrimitiveError> {
        self.validate()?;
        if !(g.dt_s.is_finite() && g.dt_s > 0.0 && g.min_speed_m_s > 0.0 && g.max_samples > 0) {
            return Err(PrimitiveError::BadConfig(
                "dt_s and min_speed_m_s must be > 0, max_samples >= 1",
            ));
        }
        let goal = self.goal();
        let segs = [
            Segment {
                a: self.start_m,
                e: self.via_m,
                d_a: self.start_dir.normalize(),
                d_e: self.via_dir.normalize(),
                theta: self.theta[0],
                alpha: self.tangent_scale[0],
            },
            Segment {
                a: self.via_m,
                e: goal,
                d_a: self.via_dir.normalize(),
                d_e: self.goal_dir.normalize(),
                theta: self.theta[1],
                alpha: self.tangent_scale[1],
            },
        ];
        let carry = g.carry_orientation;
        let grasp = grasp_orientation(&self.goal_dir, &carry);
        let chord2 = (goal - self.via_m).norm();
        let opening = |seg: usize, p: &Vector3<f64>| -> f64 {
            if seg == 0 {
                let c = (self.via_m - self.start_m).norm();
                let progress = (1.0 - (self.via_m - p).norm() / c).clamp(0.0, 1.0);
                return self.opening_at_via * progress;
            }
            let d = (goal - p).norm();
            let knee = self.opening_max_at_m.min(chord2);
            if d >= knee {
                let span = (chord2 - knee).max(1e-9);
                let u = ((chord2 - d) / span).clamp(0.0, 1.0);
                self.opening_at_via + (self.opening_max - self.opening_at_via) * u
            } else {
                self.opening_max * d / knee.max(1e-9)
            }
        };
        let mut out = vec![Pose {
            t_s: 0.0,
            p_m: self.start_m,
            orientation: carry,
            opening: 0.0,
            speed_m_s: 0.0,
        }];
        let mut p = self.start_m;
        let mut v = 0.0f64;
        let mut t = 0.0;
        let mut v_via = 0.0f64;
        for (k, seg) in segs.iter().enumerate() {
            let mut n = 0;
            loop {
                let remaining = (seg.e - p).norm();
                v = if k == 0 {
                    v + self.accel_m_s2[0] * g.dt_s
                } else {
                    v_via
                        .min((2.0 * self.accel_m_s2[1] * remaining).sqrt())
                        .max(g.min_speed_m_s)
                };
                t += g.dt_s;
                let arrived = remaining <= v * g.dt_s;
                p = if arrived {
                    seg.e
                } else {
                    p + seg.direction(&p) * (v * g.dt_s)
                };
                let orientation = if k == 0 {
                    carry
                } else {
                    let u = (1.0 - (goal - p).norm() / chord2).clamp(0.0, 1.0);
                    carry.slerp(&grasp, u)
                };
                out.push(Pose {
                    t_s: t,
                    p_m: p,
                    orientation,
                    opening: if arrived && k == 1 {
                        0.0
                    } else {
                        opening(k, &p)
                    },
                    speed_m_s: v,
                });
                if arrived {
                    break;
                }
                n += 1;
                if n >= g.max_samples {
                    return Err(PrimitiveError::NoArrival {
                        segment: k + 1,
                        samples: g.max_samples,
                        remaining_m: (seg.e - p).norm(),
                    });
                }
            }
            if k == 0 {
                v_via = v;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grasp from beside the body to an object on the table.
    pub(crate) fn reach() -> Primitive {
        Primitive {
            start_m: Vector3::new(0.2, 0.3, 0.1),
            via_m: Vector3::new(0.35, 0.15, 0.3),
            goal_m: Vector3::new(0.5, 0.0, 0.05),
            start_dir: Vector3::new(0.3, -0.2, 1.0),
            via_dir: Vector3::new(1.0, -1.0, 0.0),
            goal_dir: Vector3::new(0.3, 0.0, -1.0),
            opening_at_via: 0.4,
            opening_max: 0.9,
            opening_max_at_m: 0.08,
            accel_m_s2: [1.0, 0.8],
            theta: [0.6, 0.5],
            tangent_scale: [[1.5, 0.5], [1.4, 0.6]],
            offset_m: [0.0, 0.0],
        }
    }

    #[test]
    fn the_movement_joins_its_points_along_its_tangents_and_peaks_at_the_via_point() {
        let m = reach();
        let poses = m.generate(&Generation::default()).unwrap();
        let first = poses[0];
        let last = poses.last().unwrap();
        assert_eq!(first.p_m, m.start_m);
        assert_eq!(last.p_m, m.goal());
        assert_eq!(first.opening, 0.0);
        assert_eq!(last.opening, 0.0);
        // Leaves along the start tangent.
        let d0 = (poses[3].p_m - poses[0].p_m).normalize();
        assert!(d0.dot(&m.start_dir.normalize()) > 0.99, "{d0:?}");
        // Passes the via point exactly, at the peak speed.
        let iv = poses
            .iter()
            .position(|p| p.p_m == m.via_m)
            .expect("via point sampled");
        let vmax = poses.iter().map(|p| p.speed_m_s).fold(0.0, f64::max);
        assert_eq!(poses[iv].speed_m_s, vmax);
        assert!((poses[iv].opening - m.opening_at_via).abs() < 1e-9);
        // Crosses the via point along its tangent.
        let dv = (poses[iv + 1].p_m - poses[iv - 1].p_m).normalize();
        assert!(dv.dot(&m.via_dir.normalize()) > 0.97, "{dv:?}");
        // Arrives along the goal tangent, slowly, with the hand turned.
        let n = poses.len();
        let de = (poses[n - 1].p_m - poses[n - 4].p_m).normalize();
        assert!(de.dot(&m.goal_dir.normalize()) > 0.95, "{de:?}");
        assert!(poses[n - 2].speed_m_s < 0.1 * vmax);
        let z = last.orientation * Vector3::z();
        assert!((z - m.goal_dir.normalize()).norm() < 1e-9);
        // The hand is widest about opening_max_at_m before the goal.
        let widest = poses
            .iter()
            .max_by(|a, b| a.opening.total_cmp(&b.opening))
            .unwrap();
        assert!((widest.opening - m.opening_max).abs() < 0.02);
        assert!(((widest.p_m - m.goal()).norm() - m.opening_max_at_m).abs() < 0.02);
    }

    #[test]
    fn parameters_round_trip_and_bad_ones_say_which() {
        let m = reach();
        assert_eq!(Primitive::from_array(&m.to_array()), m);
        let mut o = m.to_array();
        o[24] = 0.0;
        let e = Primitive::from_array(&o)
            .generate(&Generation::default())
            .unwrap_err();
        assert_eq!(e.to_string(), "parameter 24 (theta_2) = 0: must be > 0");
        let mut o = m.to_array();
        o[19] = 1.5;
        let e = Primitive::from_array(&o).validate().unwrap_err();
        assert!(
            e.to_string()
                .contains("(opening_max) = 1.5: must be in [0, 1]"),
            "{e}"
        );
        let mut bad = m;
        bad.via_dir = Vector3::zeros();
        assert!(bad.validate().is_err());
    }

    #[test]
    fn the_offsets_move_the_grasp_on_the_table() {
        let mut m = reach();
        m.offset_m = [0.15, -0.02];
        let poses = m.generate(&Generation::default()).unwrap();
        let end = poses.last().unwrap().p_m;
        assert!((end - Vector3::new(0.65, -0.02, 0.05)).norm() < 1e-12);
    }
}
