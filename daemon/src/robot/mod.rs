//! Robot model: URDF loading, forward kinematics and the geometric Jacobian.
//!
//! Pure: no IPC, no OS calls. FK and Jacobian are allocation-free.
//!
//! Frames: the *base* frame is the URDF root link, the *flange* frame is the
//! flange link (`panda_link8` for the Panda, `ee_link` for the UR5). Poses are
//! flange-in-base; lengths in m, angles in rad.
//!
//! ```
//! use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
//!
//! let panda = RobotModel::builtin("panda").unwrap();
//! assert_eq!(panda.joint_count(), 7);
//! let pose = panda.fk(&JointVector::zeros());
//! let (p, _xyzw) = pose_to_arrays(&pose);
//! assert!((p[0] - 0.088).abs() < 1e-12 && (p[2] - 0.926).abs() < 1e-12);
//! ```

use std::path::Path;

use nalgebra::{
    Isometry3, Matrix3, Quaternion, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector3,
};
pub use shm_schemas::MAX_JOINTS;

pub mod body;
mod error;
mod load;
pub mod prescan;

pub use error::RobotError;

/// Range given to continuous joints (±this), rad. The IK needs finite limits.
pub const CONTINUOUS_RANGE_RAD: f64 = load::CONTINUOUS_RANGE_RAD;

/// URDF of the built-in Panda (flange `panda_link8`).
pub const PANDA_URDF: &str = include_str!("../../../robots/panda.urdf");
/// URDF of the built-in UR5 (flange `ee_link`).
pub const UR5_URDF: &str = include_str!("../../../robots/ur5.urdf");

/// Most points [`RobotModel::chain_points`] returns: the base, two per
/// joint (a prismatic joint's origin before and after its travel), the
/// flange.
pub const MAX_CHAIN_POINTS: usize = 2 * MAX_JOINTS + 2;

/// Joint-space vector with [`MAX_JOINTS`] slots; slots past the robot's
/// joint count are zero.
pub type JointVector = SVector<f64, MAX_JOINTS>;

/// Geometric Jacobian of the flange in the base frame: rows 0..3 linear
/// velocity (m/s per rad/s), rows 3..6 angular velocity; columns past the
/// joint count are zero.
pub type Jacobian = SMatrix<f64, 6, MAX_JOINTS>;

/// Kind of a movable joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, rad.
    Revolute,
    /// Translation along the axis, m.
    Prismatic,
}

/// Joint limits in the robot's units (rad, rad/s, N m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limit, rad.
    pub lower_rad: JointVector,
    /// Upper position limit, rad.
    pub upper_rad: JointVector,
    /// Velocity limit (symmetric), rad/s.
    pub velocity_rad_s: JointVector,
    /// Effort limit (symmetric), N m.
    pub effort_nm: JointVector,
}

/// One precomputed FK step in the re-framed chain where every joint moves
/// along / about its local z axis: `G_i = G_{i-1} [rot, pos] Rz(q_i)`.
#[derive(Debug, Clone, Copy)]
struct Step {
    rot: Matrix3<f64>,
    pos: Vector3<f64>,
}

impl Step {
    const IDENTITY: Step = Step {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        pos: Vector3::new(0.0, 0.0, 0.0),
    };
}

/// A serial chain from the base link to the flange link.
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// Robot name from the URDF.
    pub name: String,
    /// Root link (the base frame).
    pub base_link: String,
    /// Tip link (the flange frame).
    pub flange_link: String,
    /// Names of the movable joints, base to tip.
    pub joint_names: Vec<String>,
    /// Limits of the movable joints.
    pub limits: JointLimits,
    joint_count: usize,
    /// parent-of-joint-i frame -> joint i frame at q = 0 (fixed joints folded in).
    origins: [Isometry3<f64>; MAX_JOINTS],
    axes: [Vector3<f64>; MAX_JOINTS],
    kinds: [JointKind; MAX_JOINTS],
    /// last joint frame -> flange frame.
    tip: Isometry3<f64>,
    /// The same chain re-framed for FK (see [`Step`]).
    steps: [Step; MAX_JOINTS],
    /// Last re-framed joint frame -> flange frame.
    tip_rot: Matrix3<f64>,
    tip_pos: Vector3<f64>,
}

impl RobotModel {
    /// Builds the chain from the URDF root link to `flange_link`.
    ///
    /// Without a flange link the tree must have exactly one leaf link.
    /// Fixed joints are folded into the origins; revolute, continuous
    /// (limits ±[`CONTINUOUS_RANGE_RAD`]) and prismatic joints are movable.
    /// Movable joints hanging off the chain after the flange (gripper
    /// fingers) are ignored; fixed side branches anywhere are ignored.
    ///
    /// # Errors
    /// Malformed XML, unknown links, floating/planar/spherical or mimic
    /// joints on the chain, movable joints branching off before the flange,
    /// more than [`MAX_JOINTS`] movable joints, zero or non-finite axes
    /// (non-unit axes are normalised), missing `<limit>`, lower > upper,
    /// non-finite limits or non-positive velocity limits. Each error names
    /// the joint or link.
    pub fn from_urdf_str(xml: &str, flange_link: Option<&str>) -> Result<RobotModel, RobotError> {
        let robot = load::parse(xml)?;
        load::build(&robot, flange_link)
    }

    /// [`from_urdf_str`](Self::from_urdf_str) on the contents of `path`.
    ///
    /// # Errors
    /// [`RobotError::Io`] if the file cannot be read; otherwise the errors
    /// of `from_urdf_str` wrapped in [`RobotError::File`] with the path.
    pub fn from_urdf_file(
        path: &Path,
        flange_link: Option<&str>,
    ) -> Result<RobotModel, RobotError> {
        let io = |source| RobotError::Io {
            path: path.to_owned(),
            source,
        };
        let bytes = std::fs::metadata(path).map_err(io)?.len();
        if bytes > prescan::MAX_URDF_BYTES as u64 {
            return Err(RobotError::File {
                path: path.to_owned(),
                error: Box::new(RobotError::TooLarge {
                    bytes: bytes as usize,
                    limit: prescan::MAX_URDF_BYTES,
                }),
            });
        }
        let xml = std::fs::read_to_string(path).map_err(io)?;
        Self::from_urdf_str(&xml, flange_link).map_err(|e| RobotError::File {
            path: path.to_owned(),
            error: Box::new(e),
        })
    }

    /// A built-in model: `"panda"` (flange `panda_link8`) or `"ur5"`
    /// (flange `ee_link`).
    ///
    /// # Errors
    /// [`RobotError::UnknownRobot`] for other names.
    pub fn builtin(name: &str) -> Result<RobotModel, RobotError> {
        let (xml, flange) = match name {
            "panda" => (PANDA_URDF, "panda_link8"),
            "ur5" => (UR5_URDF, "ee_link"),
            _ => {
                return Err(RobotError::UnknownRobot {
                    spec: name.to_owned(),
                });
            }
        };
        Self::from_urdf_str(xml, Some(flange))
    }

    /// A built-in name (see [`builtin`](Self::builtin)) or a path to a URDF
    /// file whose tree has a single leaf (the flange).
    ///
    /// # Errors
    /// [`RobotError::UnknownRobot`] if `spec` is neither a built-in name nor
    /// an existing file or a `.urdf` path; otherwise as
    /// [`from_urdf_file`](Self::from_urdf_file).
    pub fn load(spec: &str) -> Result<RobotModel, RobotError> {
        match spec {
            "panda" | "ur5" => Self::builtin(spec),
            _ => {
                let path = Path::new(spec);
                if path.is_file() || path.extension().is_some_and(|e| e == "urdf") {
                    Self::from_urdf_file(path, None)
                } else {
                    Err(RobotError::UnknownRobot {
                        spec: spec.to_owned(),
                    })
                }
            }
        }
    }

    /// Number of movable joints (1..=[`MAX_JOINTS`]).
    pub fn joint_count(&self) -> usize {
        self.joint_count
    }

    /// Kinds of the movable joints, base to tip.
    pub fn joint_kinds(&self) -> &[JointKind] {
        &self.kinds[..self.joint_count]
    }

    /// Joint `i`'s origin: frame of the previous movable joint's child link
    /// (or the base) -> joint `i` frame at q = 0, fixed joints folded in.
    pub fn joint_origin(&self, i: usize) -> Option<&Isometry3<f64>> {
        self.origins[..self.joint_count].get(i)
    }

    /// Joint `i`'s unit axis in its own frame.
    pub fn joint_axis(&self, i: usize) -> Option<&Vector3<f64>> {
        self.axes[..self.joint_count].get(i)
    }

    /// Last movable joint's child frame -> flange frame.
    pub fn tip_offset(&self) -> &Isometry3<f64> {
        &self.tip
    }

    /// Whether the first [`joint_count`](Self::joint_count) entries of `q`
    /// are finite and within the position limits.
    ///
    /// # Real-time
    /// Allocation-free, lock-free, no syscalls.
    pub fn within_limits(&self, q: &JointVector) -> bool {
        (0..self.joint_count).all(|i| {
            q[i].is_finite() && q[i] >= self.limits.lower_rad[i] && q[i] <= self.limits.upper_rad[i]
        })
    }

    /// Walks the chain; calls `visit(i, axis_world, origin_world)` for each
    /// movable joint and returns the flange rotation and position.
    #[inline(always)]
    fn walk(
        &self,
        q: &JointVector,
        mut visit: impl FnMut(usize, &Vector3<f64>, &Vector3<f64>),
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        let n = self.joint_count.min(MAX_JOINTS);
        for i in 0..n {
            let step = &self.steps[i];
            p += r * step.pos;
            r *= step.rot;
            match self.kinds[i] {
                JointKind::Revolute => {
                    let (s, c) = q[i].sin_cos();
                    let c0 = r.column(0).into_owned();
                    let c1 = r.column(1).into_owned();
                    r.set_column(0, &(c0 * c + c1 * s));
                    r.set_column(1, &(c1 * c - c0 * s));
                    visit(i, &r.column(2).into_owned(), &p);
                }
                JointKind::Prismatic => {
                    let z = r.column(2).into_owned();
                    visit(i, &z, &p);
                    p += z * q[i];
                }
            }
        }
        p += r * self.tip_pos;
        r *= self.tip_rot;
        (r, p)
    }

    /// Flange pose in the base frame at joint positions `q` (entries past
    /// [`joint_count`](Self::joint_count) are ignored).
    ///
    /// # Real-time
    /// Allocation-free (fixed-size nalgebra types on the stack), lock-free,
    /// no syscalls; O(joint count). Non-finite `q` gives a non-finite pose,
    /// never a panic.
    pub fn fk(&self, q: &JointVector) -> Isometry3<f64> {
        let (r, p) = self.walk(q, |_, _, _| {});
        to_isometry(&r, &p)
    }

    /// The chain's points in the base frame at `q`, into `out`: the base
    /// origin, each joint's origin (a prismatic joint's before and after
    /// its travel), the flange origin. Returns how many; the straight
    /// segment between two successive points is rigid in one link
    /// ([`body`]).
    ///
    /// # Real-time
    /// Allocation-free, lock-free, no syscalls; O(joint count).
    pub fn chain_points(
        &self,
        q: &JointVector,
        out: &mut [Vector3<f64>; MAX_CHAIN_POINTS],
    ) -> usize {
        out[0] = Vector3::zeros();
        let mut n = 1;
        let kinds = self.kinds;
        let (_, flange) = self.walk(q, |i, z, o| {
            out[n] = *o;
            n += 1;
            if kinds[i] == JointKind::Prismatic {
                out[n] = o + z * q[i];
                n += 1;
            }
        });
        out[n] = flange;
        n + 1
    }

    /// Flange pose (as [`fk`](Self::fk)) and, into `jac`, the geometric
    /// Jacobian in the base frame: rows 0..3 linear velocity of the flange
    /// origin, rows 3..6 angular velocity; columns past the joint count are
    /// set to zero.
    ///
    /// # Real-time
    /// Allocation-free (fixed-size nalgebra types on the stack), lock-free,
    /// no syscalls; O(joint count).
    pub fn fk_jacobian(&self, q: &JointVector, jac: &mut Jacobian) -> Isometry3<f64> {
        let mut axes = [Vector3::zeros(); MAX_JOINTS];
        let mut points = [Vector3::zeros(); MAX_JOINTS];
        let (r, p) = self.walk(q, |i, z, o| {
            axes[i] = *z;
            points[i] = *o;
        });
        jac.fill(0.0);
        for i in 0..self.joint_count.min(MAX_JOINTS) {
            let z = &axes[i];
            match self.kinds[i] {
                JointKind::Revolute => {
                    let v = z.cross(&(p - points[i]));
                    jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
                    jac.fixed_view_mut::<3, 1>(3, i).copy_from(z);
                }
                JointKind::Prismatic => {
                    jac.fixed_view_mut::<3, 1>(0, i).copy_from(z);
                }
            }
        }
        to_isometry(&r, &p)
    }
}

#[inline(always)]
fn to_isometry(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*p),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
    )
}

/// The Panda's "ready" pose, rad: [0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4],
/// well inside every joint's limits (Franka's documented default start).
pub const PANDA_READY_RAD: [f64; 7] = [
    0.0,
    -core::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * core::f64::consts::FRAC_PI_4,
    0.0,
    core::f64::consts::FRAC_PI_2,
    core::f64::consts::FRAC_PI_4,
];

impl RobotModel {
    /// A safe start configuration: [`PANDA_READY_RAD`] for the 7-joint
    /// Panda, otherwise the middle of each joint's range.
    pub fn home(&self) -> JointVector {
        let n = self.joint_count();
        let mut q = JointVector::zeros();
        let is_panda = self.name.to_ascii_lowercase().contains("panda") && n == 7;
        for i in 0..n {
            let (lo, hi) = (self.limits.lower_rad[i], self.limits.upper_rad[i]);
            q[i] = if is_panda {
                PANDA_READY_RAD[i]
            } else {
                0.5 * (lo + hi)
            }
            .clamp(lo, hi);
        }
        q
    }
}

/// Position (m) and unit quaternion `[x, y, z, w]` of a pose.
///
/// # Real-time
/// Allocation-free, lock-free, no syscalls.
pub fn pose_to_arrays(pose: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let t = &pose.translation.vector;
    let q = pose.rotation.quaternion();
    ([t.x, t.y, t.z], [q.i, q.j, q.k, q.w])
}

/// Pose from a position (m) and a quaternion `[x, y, z, w]`, which is
/// normalised. `None` if any value is non-finite or the quaternion norm is
/// below 1e-9.
///
/// # Real-time
/// Allocation-free, lock-free, no syscalls.
pub fn pose_from_arrays(position_m: &[f64; 3], xyzw: &[f64; 4]) -> Option<Isometry3<f64>> {
    if !position_m.iter().chain(xyzw.iter()).all(|v| v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    let norm = q.norm();
    if !(norm > 1e-9 && norm.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(position_m[0], position_m[1], position_m[2]),
        UnitQuaternion::new_unchecked(q / norm),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Straightforward FK from the URDF-level data, independent of the
    /// re-framed fast path.
    fn fk_reference(m: &RobotModel, q: &JointVector) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for i in 0..m.joint_count() {
            let axis = nalgebra::Unit::new_normalize(m.axes[i]);
            let motion = match m.kinds[i] {
                JointKind::Revolute => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&axis, q[i]),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(axis.into_inner() * q[i]),
                    UnitQuaternion::identity(),
                ),
            };
            t = t * m.origins[i] * motion;
        }
        t * m.tip
    }

    const ODD_ROBOT: &str = r#"<robot name="odd">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
      <link name="side"/>
      <joint name="j1" type="continuous"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.1"/><axis xyz="1 -2 0.5"/>
        <limit velocity="1" effort="2"/></joint>
      <joint name="fixed_mid" type="fixed"><parent link="b"/><child link="c"/>
        <origin xyz="0 0 0.2" rpy="0.5 0 0"/></joint>
      <joint name="slide" type="prismatic"><parent link="c"/><child link="d"/>
        <origin xyz="0.05 0 0" rpy="0 0.4 0"/><axis xyz="0 -3 0"/>
        <limit lower="-0.1" upper="0.4" velocity="0.5" effort="100"/></joint>
      <joint name="j3" type="revolute"><parent link="d"/><child link="e"/>
        <origin xyz="0 0.1 0" rpy="0 0 -0.7"/><axis xyz="0 0 -1"/>
        <limit lower="-1" upper="1" velocity="1" effort="2"/></joint>
      <joint name="mount" type="fixed"><parent link="b"/><child link="side"/></joint>
    </robot>"#;

    #[test]
    fn fast_fk_matches_reference_fk_on_odd_axes_and_prismatic_joints() {
        let m = RobotModel::from_urdf_str(ODD_ROBOT, Some("e")).unwrap();
        assert_eq!(m.joint_count(), 3);
        assert_eq!(
            m.joint_kinds(),
            &[
                JointKind::Revolute,
                JointKind::Prismatic,
                JointKind::Revolute
            ]
        );
        assert_eq!(m.limits.upper_rad[0], CONTINUOUS_RANGE_RAD);
        for k in 0..20 {
            let x = k as f64 * 0.37;
            let q = JointVector::from_column_slice(&[
                x.sin() * 3.0,
                0.2 * x.cos(),
                x - 3.0,
                0.,
                0.,
                0.,
                0.,
                0.,
            ]);
            let a = m.fk(&q);
            let b = fk_reference(&m, &q);
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-14);
            assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
        }
    }

    #[test]
    fn fk_jacobian_returns_the_same_pose_as_fk() {
        let m = RobotModel::builtin("panda").unwrap();
        let q = JointVector::from_column_slice(&[0.1, -0.3, 0.2, -2.0, 0.3, 1.9, 0.7, 0.0]);
        let mut j = Jacobian::from_element(7.0);
        let a = m.fk_jacobian(&q, &mut j);
        assert_eq!(a, m.fk(&q));
        assert!(j.column(7).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn pose_arrays_round_trip() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -1.0, 2.0),
        );
        let (p, q) = pose_to_arrays(&pose);
        let back = pose_from_arrays(&p, &q).unwrap();
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-12);
    }

    #[test]
    fn pose_from_arrays_rejects_zero_and_nan_quaternions() {
        assert!(pose_from_arrays(&[0.0; 3], &[0.0; 4]).is_none());
        assert!(pose_from_arrays(&[f64::NAN, 0.0, 0.0], &[0.0, 0.0, 0.0, 1.0]).is_none());
        let p = pose_from_arrays(&[0.0; 3], &[0.0, 0.0, 0.0, 2.0]).unwrap();
        assert_eq!(p.rotation, UnitQuaternion::identity());
    }

    #[test]
    fn builtin_models_have_the_published_joint_counts_and_flanges() {
        let p = RobotModel::builtin("panda").unwrap();
        assert_eq!(
            (
                p.joint_count(),
                p.base_link.as_str(),
                p.flange_link.as_str()
            ),
            (7, "panda_link0", "panda_link8")
        );
        assert_eq!(p.limits.upper_rad[5], 3.7525);
        let u = RobotModel::builtin("ur5").unwrap();
        assert_eq!((u.joint_count(), u.flange_link.as_str()), (6, "ee_link"));
        assert_eq!(u.limits.effort_nm[3], 28.0);
        assert!(matches!(
            RobotModel::builtin("kuka"),
            Err(RobotError::UnknownRobot { .. })
        ));
    }

    #[test]
    fn within_limits_checks_only_the_used_slots() {
        let p = RobotModel::builtin("panda").unwrap();
        let mut q = JointVector::zeros();
        q[3] = -1.0;
        q[7] = 100.0;
        assert!(p.within_limits(&q));
        q[3] = 0.0;
        assert!(!p.within_limits(&q));
        q[3] = f64::NAN;
        assert!(!p.within_limits(&q));
    }

    #[test]
    fn fixed_side_branches_are_ignored_but_movable_ones_refused() {
        // `side` hangs off `b` through a fixed joint: fine with an explicit flange.
        assert!(RobotModel::from_urdf_str(ODD_ROBOT, Some("e")).is_ok());
        // Without a flange there are two leaves.
        let e = RobotModel::from_urdf_str(ODD_ROBOT, None).unwrap_err();
        assert!(matches!(e, RobotError::AmbiguousFlange { .. }), "{e}");
        let movable = ODD_ROBOT.replace(
            r#"<joint name="mount" type="fixed"><parent link="b"/><child link="side"/></joint>"#,
            r#"<joint name="mount" type="revolute"><parent link="b"/><child link="side"/><limit lower="-1" upper="1" velocity="1"/></joint>"#,
        );
        let e = RobotModel::from_urdf_str(&movable, Some("e")).unwrap_err();
        assert!(
            matches!(e, RobotError::Branch { .. }) && e.to_string().contains("mount"),
            "{e}"
        );
        // Flange `side` -> the chain is a, b, side; j1 is on it, the rest hangs off b.
        let e = RobotModel::from_urdf_str(&movable, Some("side")).unwrap_err();
        assert!(
            matches!(e, RobotError::Branch { .. }) && e.to_string().contains("slide"),
            "{e}"
        );
    }
}
