//! The frames of the collaborative lift (paper 003, Table I and eq. 2,
//! 10-12), named in types so that a point in one frame cannot be used as a
//! point in another.
//!
//! | marker | paper | what it is |
//! | --- | --- | --- |
//! | [`World`] | `W` | the motion-capture (Vicon) frame every rigid body is measured in |
//! | [`Table`] | `TAB` | the table's rigid body; demonstrations are learned in it |
//! | [`RobotExternal`] | `RE` | the robot's torso rigid body, as the motion capture sees it |
//! | [`RobotInternal`] | (internal) | the robot's own control (base) frame its IK takes targets in |
//!
//! A [`Rigid<To, From>`] maps coordinates in `From` to coordinates in `To`
//! (`to_p = R from_p + t`); `b.compose(&a)` is "first `a`, then `b`" and
//! only type-checks when `a`'s `To` is `b`'s `From`. [`Affine<To, From>`]
//! is the general (scale, shear) map the least-squares calibration of
//! eq. 1 produces.
//!
//! The paper writes a body frame's pose as `{}^{B}R_W` and `{}^{B}P_W`: the
//! body's origin measured in `W`, and the rotation that takes a world
//! offset into the body's axes, so that `{}^{X}P_B = {}^{B}R_W ({}^{X}P_W -
//! {}^{B}P_W)` (eq. 2, 10, 12). [`Rigid::from_observation`] builds exactly
//! that map.
//!
//! Pure: no IPC, no OS.

use std::fmt;
use std::marker::PhantomData;

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};

/// The motion-capture (Vicon) world frame `W`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct World;
/// The table's frame `TAB` (its rigid body).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Table;
/// The robot's external frame `RE`: its torso rigid body seen by the
/// motion capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotExternal;
/// The robot's internal control frame (its base frame): what its IK takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotInternal;

/// A frame marker: names the frame in messages.
pub trait Frame: Copy + fmt::Debug {
    /// Short name, as the paper writes it.
    const NAME: &'static str;
}
impl Frame for World {
    const NAME: &'static str = "W";
}
impl Frame for Table {
    const NAME: &'static str = "TAB";
}
impl Frame for RobotExternal {
    const NAME: &'static str = "RE";
}
impl Frame for RobotInternal {
    const NAME: &'static str = "RI";
}

/// Frames whose x-z plane is the robot's plane of symmetry (x forward, y
/// to the robot's left, z up), where left-to-right mirroring is negating y.
/// The table and world frames are not: mirroring there would not give the
/// other arm's trajectory.
pub trait Sagittal: Frame {}
impl Sagittal for RobotExternal {}
impl Sagittal for RobotInternal {}

/// A position in frame `F`, m.
#[derive(Clone, Copy, PartialEq)]
pub struct Point<F> {
    /// Coordinates in `F`, m.
    pub p_m: Vector3<f64>,
    _frame: PhantomData<F>,
}

impl<F: Frame> fmt::Debug for Point<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Point<{}>({}, {}, {})",
            F::NAME,
            self.p_m.x,
            self.p_m.y,
            self.p_m.z
        )
    }
}

impl<F> Point<F> {
    /// A position given in `F`, m.
    pub fn new(p_m: Vector3<f64>) -> Self {
        Self {
            p_m,
            _frame: PhantomData,
        }
    }

    /// Moved by a displacement expressed in the same frame.
    pub fn offset(self, d: Displacement<F>) -> Self {
        Self::new(self.p_m + d.d_m)
    }

    /// The displacement from `origin` to `self`.
    pub fn minus(self, origin: Self) -> Displacement<F> {
        Displacement::new(self.p_m - origin.p_m)
    }
}

impl<F: Sagittal> Point<F> {
    /// Left-to-right mirror image (paper 003, III.A.5: x and z kept, y
    /// reversed): the left arm's point as the right arm's.
    pub fn mirrored(self) -> Self {
        Self::new(Vector3::new(self.p_m.x, -self.p_m.y, self.p_m.z))
    }
}

/// A displacement (free vector) in frame `F`, m: rotates with frame
/// changes but does not translate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Displacement<F> {
    /// Components in `F`, m.
    pub d_m: Vector3<f64>,
    _frame: PhantomData<F>,
}

impl<F> Displacement<F> {
    /// A displacement given in `F`, m.
    pub fn new(d_m: Vector3<f64>) -> Self {
        Self {
            d_m,
            _frame: PhantomData,
        }
    }
}

/// A rigid change of frame (rotation and translation) from `From` to `To`.
#[derive(Clone, Copy, PartialEq)]
pub struct Rigid<To, From> {
    /// Rotation taking `From` components to `To` components.
    pub rotation: Rotation3<f64>,
    /// `From`'s origin in `To`, m.
    pub translation_m: Vector3<f64>,
    _frames: PhantomData<(To, From)>,
}

impl<To: Frame, From: Frame> fmt::Debug for Rigid<To, From> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Rigid<{} <- {}>", To::NAME, From::NAME)?;
        f.debug_struct("")
            .field("rotation", self.rotation.matrix())
            .field("translation_m", &self.translation_m)
            .finish()
    }
}

impl<To, From> Rigid<To, From> {
    /// `to_p = rotation * from_p + translation_m`.
    pub fn new(rotation: Rotation3<f64>, translation_m: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation_m,
            _frames: PhantomData,
        }
    }

    /// The identity change (same origin and axes).
    pub fn identity() -> Self {
        Self::new(Rotation3::identity(), Vector3::zeros())
    }

    /// Eq. 2 / 10 / 12's map into a body frame `To` measured in `From`:
    /// `to_p = to_r_from (from_p - to_origin_in_from_m)`, with the paper's
    /// `{}^{B}R_W` as `to_r_from` and `{}^{B}P_W` as `to_origin_in_from_m`.
    pub fn from_observation(to_r_from: Rotation3<f64>, to_origin_in_from_m: Vector3<f64>) -> Self {
        Self::new(to_r_from, -(to_r_from * to_origin_in_from_m))
    }

    /// The same map from a body's orientation in `From` (its axes as the
    /// columns, the usual "pose" convention) and its origin in `From`.
    pub fn from_body_pose(
        body_axes_in_from: Rotation3<f64>,
        body_origin_in_from_m: Vector3<f64>,
    ) -> Self {
        Self::from_observation(body_axes_in_from.inverse(), body_origin_in_from_m)
    }

    /// The point's coordinates in `To`.
    pub fn apply(&self, p: Point<From>) -> Point<To> {
        Point::new(self.rotation * p.p_m + self.translation_m)
    }

    /// The displacement's components in `To` (rotation only).
    pub fn apply_displacement(&self, d: Displacement<From>) -> Displacement<To> {
        Displacement::new(self.rotation * d.d_m)
    }

    /// The inverse change, exact up to rounding (transposed rotation).
    pub fn inverse(&self) -> Rigid<From, To> {
        let r = self.rotation.inverse();
        Rigid::new(r, -(r * self.translation_m))
    }

    /// `self` after `first`: `From2 -> From -> To`.
    pub fn compose<From2>(&self, first: &Rigid<From, From2>) -> Rigid<To, From2> {
        Rigid::new(
            self.rotation * first.rotation,
            self.rotation * first.translation_m + self.translation_m,
        )
    }

    /// The 4x4 homogeneous matrix (column vectors).
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(self.rotation.matrix());
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&self.translation_m);
        m
    }

    /// As a general affine map.
    pub fn to_affine(&self) -> Affine<To, From> {
        Affine::new(*self.rotation.matrix(), self.translation_m)
    }
}

/// A general affine change of frame from `From` to `To` (the least-squares
/// calibration of eq. 1: rotation, scale and shear in `linear`).
#[derive(Clone, Copy, PartialEq)]
pub struct Affine<To, From> {
    /// Linear part taking `From` components to `To` components.
    pub linear: Matrix3<f64>,
    /// `From`'s origin in `To`, m.
    pub translation_m: Vector3<f64>,
    _frames: PhantomData<(To, From)>,
}

impl<To: Frame, From: Frame> fmt::Debug for Affine<To, From> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Affine<{} <- {}>", To::NAME, From::NAME)?;
        f.debug_struct("")
            .field("linear", &self.linear)
            .field("translation_m", &self.translation_m)
            .finish()
    }
}

impl<To, From> Affine<To, From> {
    /// `to_p = linear * from_p + translation_m`.
    pub fn new(linear: Matrix3<f64>, translation_m: Vector3<f64>) -> Self {
        Self {
            linear,
            translation_m,
            _frames: PhantomData,
        }
    }

    /// From a 4x4 homogeneous matrix (column vectors); the last row is
    /// ignored (the caller checks it is `0 0 0 1`).
    pub fn from_matrix(m: &Matrix4<f64>) -> Self {
        Self::new(
            m.fixed_view::<3, 3>(0, 0).into_owned(),
            m.fixed_view::<3, 1>(0, 3).into_owned(),
        )
    }

    /// The point's coordinates in `To`.
    pub fn apply(&self, p: Point<From>) -> Point<To> {
        Point::new(self.linear * p.p_m + self.translation_m)
    }

    /// The inverse change; `None` when the linear part is singular.
    pub fn try_inverse(&self) -> Option<Affine<From, To>> {
        let inv = self.linear.try_inverse()?;
        Some(Affine::new(inv, -(inv * self.translation_m)))
    }

    /// `self` after the rigid `first`.
    pub fn after_rigid<From2>(&self, first: &Rigid<From, From2>) -> Affine<To, From2> {
        Affine::new(
            self.linear * first.rotation.matrix(),
            self.linear * first.translation_m + self.translation_m,
        )
    }

    /// The 4x4 homogeneous matrix (column vectors).
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.linear);
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&self.translation_m);
        m
    }
}

/// The constant dimension difference between the human's wrist and the
/// robot's end effector (paper 003, III.A.3 and Fig. 3), in the table's
/// frame: `robot end effector = human wrist + table_d_m` when both touch
/// the same point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandOffset {
    /// Robot end effector minus human wrist, table frame, m.
    pub table_d: Displacement<Table>,
}

impl HandOffset {
    /// The paper's measurement: the human's wrist and the robot's end
    /// effector each touch the same point of a fixed object; the offset is
    /// the difference of the two coordinates (both in the table frame).
    pub fn measured(human_wrist: Point<Table>, robot_ee: Point<Table>) -> Self {
        Self {
            table_d: robot_ee.minus(human_wrist),
        }
    }

    /// Eq. 10's `{}^{RLW}P_{TAB}` from the human wrist's `{}^{HLW}P_{TAB}`.
    pub fn robot_from_human(&self, human_wrist: Point<Table>) -> Point<Table> {
        human_wrist.offset(self.table_d)
    }
}

/// Where the robot's hand must go for a point learned in the table frame
/// (paper 003, eq. 10-12 and the calibration): the human wrist's point in
/// the table frame, the hand offset, the table's and the torso's poses in
/// the world as the motion capture measured them during the reproduction,
/// and the calibration from the robot's external to its internal frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reproduction {
    /// World to table (eq. 10; the table's new pose).
    pub table_from_world: Rigid<Table, World>,
    /// World to the robot's torso rigid body (eq. 12).
    pub external_from_world: Rigid<RobotExternal, World>,
    /// The calibration (eq. 1), external to internal.
    pub internal_from_external: Affine<RobotInternal, RobotExternal>,
    /// Human wrist to robot end effector.
    pub hand: HandOffset,
}

impl Reproduction {
    /// Eq. 10-12 and the calibration for one point of the human wrist's
    /// generalised trajectory in the table frame: the robot's end-effector
    /// target in its internal frame.
    pub fn target(&self, human_wrist: Point<Table>) -> Point<RobotInternal> {
        let robot_table = self.hand.robot_from_human(human_wrist); // eq. 10
        let robot_world = self.table_from_world.inverse().apply(robot_table); // eq. 11
        let robot_external = self.external_from_world.apply(robot_world); // eq. 12
        self.internal_from_external.apply(robot_external)
    }

    /// The same target for the other arm (mirrored in the internal frame).
    pub fn mirrored_target(&self, human_wrist: Point<Table>) -> Point<RobotInternal> {
        self.target(human_wrist).mirrored()
    }
}
