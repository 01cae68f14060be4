//! The robot's body as spheres, for separation and contact: the flange
//! sphere and spheres strung along the links.
//!
//! A link is the straight segment between two successive points of the
//! chain ([`RobotModel::chain_points`]: the base, each joint's origin, the
//! flange). A revolute joint's origin lies on its axis, so it is fixed in
//! both links it joins and each segment is rigid in its link. Segments that
//! no joint moves (the base column up to the first joint off the base's
//! axis) are left out: they cannot approach anything, and an obstacle that
//! walks into them meets a robot part at standstill. A moving segment is
//! covered whole, its fixed end (the shoulder) included.
//!
//! Each moving segment carries spheres of `link_radius_m` at spacing `h`
//! no greater than the radius, so their union covers the capsule of radius
//! `sqrt(r^2 - (h/2)^2) >= 0.87 r` around it. The flange sphere
//! (`flange_radius_m`, the hand and what it holds) is sphere 0.
//!
//! The daemon's separation monitor ([`crate::safety::ssm`]) and the
//! simulated world's contact test use this one geometry, so separation and
//! contact agree (contact is separation < 0).
//!
//! Pure; [`BodyModel::place`] is real-time (no allocation).

use nalgebra::Vector3;

use super::{JointVector, MAX_CHAIN_POINTS, RobotModel};

/// Most spheres a body has (the flange's included).
pub const MAX_BODY_SPHERES: usize = 64;

/// Chain points closer than this are one point, m.
const COINCIDENT_M: f64 = 1e-6;

/// Where a sphere sits: at `t` along the segment from chain point `a` to
/// chain point `a + 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SphereOnChain {
    a: usize,
    t: f64,
    radius_m: f64,
}

/// Errors building a body.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// A radius is not finite or not positive.
    #[error("{key} = {value}: must be a finite number > 0 (m)")]
    BadRadius {
        /// The radius's name.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// The links need more spheres than [`MAX_BODY_SPHERES`].
    #[error(
        "the robot's links need {needed} spheres of {link_radius_m} m, more than {MAX_BODY_SPHERES}: use a larger link radius"
    )]
    TooManySpheres {
        /// Spheres needed.
        needed: usize,
        /// The link radius asked for, m.
        link_radius_m: f64,
    },
}

/// The robot's body: spheres attached to the kinematic chain.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyModel {
    spheres: [SphereOnChain; MAX_BODY_SPHERES],
    count: usize,
    /// The chain point of the flange (the flange sphere's centre).
    flange_point: usize,
}

/// The body placed at one joint configuration: sphere centres (base frame,
/// m) and radii; sphere 0 is the flange's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodySpheres {
    /// Centres, base frame, m (first `count`).
    pub centre_m: [Vector3<f64>; MAX_BODY_SPHERES],
    /// Radii, m (first `count`).
    pub radius_m: [f64; MAX_BODY_SPHERES],
    /// Spheres in use.
    pub count: usize,
}

impl Default for BodySpheres {
    fn default() -> Self {
        Self {
            centre_m: [Vector3::zeros(); MAX_BODY_SPHERES],
            radius_m: [0.0; MAX_BODY_SPHERES],
            count: 0,
        }
    }
}

impl BodySpheres {
    /// One sphere: a body that is only its flange (a Cartesian arm in a
    /// test, or the monitor's golden cases).
    pub fn single(centre_m: Vector3<f64>, radius_m: f64) -> Self {
        let mut s = Self::default();
        s.centre_m[0] = centre_m;
        s.radius_m[0] = radius_m;
        s.count = 1;
        s
    }

    /// The flange sphere's centre (sphere 0), m.
    pub fn flange_m(&self) -> Vector3<f64> {
        self.centre_m[0]
    }
}

impl BodyModel {
    /// The body of `model`: the flange sphere, and spheres of
    /// `link_radius_m` along every segment of the chain that some joint
    /// moves (module docs).
    ///
    /// # Errors
    /// A radius that is not finite and positive; more spheres than
    /// [`MAX_BODY_SPHERES`].
    pub fn new(
        model: &RobotModel,
        flange_radius_m: f64,
        link_radius_m: f64,
    ) -> Result<Self, BodyError> {
        for (key, value) in [
            ("flange_radius_m", flange_radius_m),
            ("link_radius_m", link_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(BodyError::BadRadius { key, value });
            }
        }
        let moves = moving_points(model);
        let mut points = [Vector3::zeros(); MAX_CHAIN_POINTS];
        let n = model.chain_points(&model.home(), &mut points);
        let flange_point = n - 1;
        let mut spheres = Vec::new();
        spheres.push(SphereOnChain {
            a: flange_point.saturating_sub(1),
            t: 1.0,
            radius_m: flange_radius_m,
        });
        for a in 0..n - 1 {
            let length = (points[a + 1] - points[a]).norm();
            if length < COINCIDENT_M || !(moves[a] || moves[a + 1]) {
                continue;
            }
            let pieces = (length / link_radius_m).ceil().max(1.0) as usize;
            // The segment's end is the next one's start (or the flange's
            // sphere): each point once.
            for k in 0..pieces {
                let t = k as f64 / pieces as f64;
                spheres.push(SphereOnChain {
                    a,
                    t,
                    radius_m: link_radius_m,
                });
            }
        }
        if spheres.len() > MAX_BODY_SPHERES {
            return Err(BodyError::TooManySpheres {
                needed: spheres.len(),
                link_radius_m,
            });
        }
        let mut out = [SphereOnChain {
            a: 0,
            t: 0.0,
            radius_m: 0.0,
        }; MAX_BODY_SPHERES];
        out[..spheres.len()].copy_from_slice(&spheres);
        Ok(Self {
            spheres: out,
            count: spheres.len(),
            flange_point,
        })
    }

    /// Spheres in the body (the flange's included).
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the body has no sphere (never: the flange's is always there).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The spheres at joint positions `q`, into `out`.
    ///
    /// # Real-time
    /// No allocation: one walk of the chain.
    pub fn place(&self, model: &RobotModel, q: &JointVector, out: &mut BodySpheres) {
        let mut points = [Vector3::zeros(); MAX_CHAIN_POINTS];
        let n = model.chain_points(q, &mut points);
        for (k, s) in self.spheres[..self.count].iter().enumerate() {
            let centre = if s.a + 1 < n {
                points[s.a] + (points[s.a + 1] - points[s.a]) * s.t
            } else {
                points[n - 1]
            };
            out.centre_m[k] = centre;
            out.radius_m[k] = s.radius_m;
        }
        // The flange sphere exactly at the flange point.
        out.centre_m[0] = points[self.flange_point.min(n - 1)];
        out.count = self.count;
    }
}

/// Which chain points some joint moves: a point is fixed when it stays put
/// over configurations that move every joint.
fn moving_points(model: &RobotModel) -> [bool; MAX_CHAIN_POINTS] {
    let home = model.home();
    let mut reference = [Vector3::zeros(); MAX_CHAIN_POINTS];
    let n = model.chain_points(&home, &mut reference);
    let mut moves = [false; MAX_CHAIN_POINTS];
    let mut points = [Vector3::zeros(); MAX_CHAIN_POINTS];
    let l = &model.limits;
    for fraction in [0.2, 0.5, 0.8] {
        let mut q = home;
        for i in 0..model.joint_count() {
            q[i] = l.lower_rad[i] + fraction * (l.upper_rad[i] - l.lower_rad[i]);
        }
        model.chain_points(&q, &mut points);
        for k in 0..n {
            moves[k] |= (points[k] - reference[k]).norm() > COINCIDENT_M;
        }
    }
    moves
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::PANDA_READY_RAD;

    fn panda() -> RobotModel {
        RobotModel::builtin("panda").unwrap()
    }

    /// The distance from `p` to the segment `a`-`b`.
    fn to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        let ab = b - a;
        let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        (p - (a + ab * t)).norm()
    }

    #[test]
    fn the_flange_sphere_is_at_the_flange_and_the_links_are_covered() {
        let model = panda();
        let r = 0.05;
        let body = BodyModel::new(&model, 0.04, r).unwrap();
        let mut q = JointVector::zeros();
        q.fixed_rows_mut::<7>(0)
            .copy_from(&nalgebra::SVector::<f64, 7>::from(PANDA_READY_RAD));
        let mut s = BodySpheres::default();
        body.place(&model, &q, &mut s);
        assert!((s.flange_m() - model.fk(&q).translation.vector).norm() < 1e-12);
        assert_eq!(s.radius_m[0], 0.04);
        // Every point of every moving link is within 0.87 r of a sphere's
        // centre, so inside the union; the fixed base column has none.
        let mut points = [Vector3::zeros(); MAX_CHAIN_POINTS];
        let n = model.chain_points(&q, &mut points);
        let moves = moving_points(&model);
        for a in 0..n - 1 {
            if !(moves[a] || moves[a + 1]) {
                continue;
            }
            for k in 0..=100 {
                let p = points[a] + (points[a + 1] - points[a]) * (k as f64 / 100.0);
                let nearest = (0..s.count)
                    .map(|j| (p - s.centre_m[j]).norm())
                    .fold(f64::INFINITY, f64::min);
                assert!(nearest <= 0.87 * r + 1e-9, "segment {a}, t {k}%: {nearest}");
            }
        }
        // The Panda's base column (up to the shoulder, 0.333 m) never moves.
        for j in 0..s.count {
            let c = s.centre_m[j];
            assert!(
                to_segment(&c, &Vector3::zeros(), &Vector3::new(0.0, 0.0, 0.333)) > 1e-9
                    || c.z >= 0.333 - 1e-9,
                "sphere {j} on the base column: {c:?}"
            );
        }
    }

    #[test]
    fn the_spheres_follow_the_links_as_the_joints_move() {
        // Each sphere is rigid in its link: its distance to the two chain
        // points of its segment does not change with q.
        let model = panda();
        let body = BodyModel::new(&model, 0.04, 0.05).unwrap();
        let (mut s0, mut s1) = (BodySpheres::default(), BodySpheres::default());
        let q0 = model.home();
        let mut q1 = q0;
        for (i, d) in [0.3, -0.2, 0.5, 0.4, -0.6, 0.2, 0.9].iter().enumerate() {
            q1[i] += d;
        }
        body.place(&model, &q0, &mut s0);
        body.place(&model, &q1, &mut s1);
        let (mut p0, mut p1) = (
            [Vector3::zeros(); MAX_CHAIN_POINTS],
            [Vector3::zeros(); MAX_CHAIN_POINTS],
        );
        model.chain_points(&q0, &mut p0);
        model.chain_points(&q1, &mut p1);
        for (k, sphere) in body.spheres[..body.count].iter().enumerate() {
            let (a, b) = (sphere.a, sphere.a + 1);
            let d0 = (
                (s0.centre_m[k] - p0[a]).norm(),
                (s0.centre_m[k] - p0[b]).norm(),
            );
            let d1 = (
                (s1.centre_m[k] - p1[a]).norm(),
                (s1.centre_m[k] - p1[b]).norm(),
            );
            assert!((d0.0 - d1.0).abs() < 1e-12 && (d0.1 - d1.1).abs() < 1e-12);
        }
        // And it moved: some sphere travelled.
        assert!((0..s0.count).any(|k| (s0.centre_m[k] - s1.centre_m[k]).norm() > 0.05));
    }

    #[test]
    fn bad_radii_and_too_many_spheres_are_refused() {
        let model = panda();
        assert!(matches!(
            BodyModel::new(&model, f64::NAN, 0.05),
            Err(BodyError::BadRadius {
                key: "flange_radius_m",
                ..
            })
        ));
        assert!(matches!(
            BodyModel::new(&model, 0.04, 0.0),
            Err(BodyError::BadRadius {
                key: "link_radius_m",
                ..
            })
        ));
        let e = BodyModel::new(&model, 0.04, 0.001).unwrap_err();
        assert!(e.to_string().contains("larger link radius"), "{e}");
    }

    #[test]
    fn the_ur5_has_a_body_too() {
        let model = RobotModel::builtin("ur5").unwrap();
        let body = BodyModel::new(&model, 0.04, 0.05).unwrap();
        assert!(body.len() > 10, "{}", body.len());
    }
}
