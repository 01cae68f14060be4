//! Errors from loading a robot model.

use std::path::PathBuf;

/// Why a URDF could not be turned into a [`RobotModel`](super::RobotModel).
///
/// Every message names the offending element (joint or link). Errors from
/// [`RobotModel::from_urdf_file`](super::RobotModel::from_urdf_file) are
/// wrapped in [`RobotError::File`], whose message starts with the path; use
/// [`RobotError::innermost`] to match on the cause.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    /// An error in the URDF file at `path`.
    #[error("{}: {error}", path.display())]
    File {
        /// The URDF file.
        path: PathBuf,
        /// What was wrong with it.
        #[source]
        error: Box<RobotError>,
    },
    /// The file could not be read.
    #[error("{}: cannot read URDF: {source}", path.display())]
    Io {
        /// The URDF file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Found by the pass before the parser: the line and element.
    #[error("line {line}, {element}: {problem}")]
    Xml {
        /// 1-based line.
        line: usize,
        /// The element (and its joint or link).
        element: String,
        /// What is wrong.
        problem: String,
    },
    /// The URDF is over the size limit.
    #[error("the URDF is {bytes} bytes; the limit is {limit}")]
    TooLarge {
        /// Its size.
        bytes: usize,
        /// The limit.
        limit: usize,
    },
    /// Not well-formed XML, or not a URDF `<robot>` document.
    #[error("malformed URDF: {message}")]
    Parse {
        /// The parser's message.
        message: String,
    },
    /// `spec` is neither a built-in robot name nor a `.urdf` file.
    #[error("unknown robot `{spec}`: not a built-in model (panda, ur5) nor a path to a .urdf file")]
    UnknownRobot {
        /// What was asked for.
        spec: String,
    },
    /// Two links or two joints share a name.
    #[error("duplicate {element} name `{name}`")]
    DuplicateName {
        /// "link" or "joint".
        element: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A joint refers to a link that is not declared.
    #[error("joint `{joint}` refers to unknown link `{link}`")]
    UnknownLink {
        /// The joint.
        joint: String,
        /// The missing link.
        link: String,
    },
    /// The requested flange link is not in the URDF.
    #[error("flange link `{link}` is not a link of the URDF")]
    UnknownFlange {
        /// The requested link.
        link: String,
    },
    /// No flange link was given and the tree does not have exactly one leaf.
    #[error("no flange link given and the URDF has {} leaf links ({}); name the flange link", leaves.len(), leaves.join(", "))]
    AmbiguousFlange {
        /// The leaf links found.
        leaves: Vec<String>,
    },
    /// The links do not form one tree (no root, several roots, a link with
    /// two parents, or a cycle).
    #[error("link `{link}`: {problem}")]
    NotATree {
        /// The link where the problem was found.
        link: String,
        /// What is wrong.
        problem: &'static str,
    },
    /// A joint type the model does not support (floating, planar, spherical)
    /// or a mimic joint.
    #[error(
        "joint `{joint}` has unsupported type `{kind}` (only revolute, continuous, prismatic and fixed are supported)"
    )]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its type.
        kind: &'static str,
    },
    /// A movable joint branches off the chain before the flange, so it is
    /// ambiguous which joints the controller commands.
    #[error("movable joint `{joint}` branches off the base-to-flange chain at link `{link}`")]
    Branch {
        /// The off-chain movable joint.
        joint: String,
        /// The chain link it hangs from (directly or through fixed joints).
        link: String,
    },
    /// More movable joints than the fixed-size vectors hold.
    #[error(
        "the chain to flange `{flange}` has {count} movable joints; at most {max} are supported"
    )]
    TooManyJoints {
        /// The flange link.
        flange: String,
        /// Movable joints found.
        count: usize,
        /// [`MAX_JOINTS`](super::MAX_JOINTS).
        max: usize,
    },
    /// The chain from the root to the flange has no movable joint.
    #[error("the chain from `{base}` to flange `{flange}` has no movable joint")]
    NoMovableJoints {
        /// Root link.
        base: String,
        /// Flange link.
        flange: String,
    },
    /// A joint axis is zero or not finite.
    #[error("joint `{joint}` has an invalid axis {axis:?} (must be finite and non-zero)")]
    BadAxis {
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint origin has a non-finite value.
    #[error("joint `{joint}` has a non-finite origin (xyz {xyz:?}, rpy {rpy:?})")]
    BadOrigin {
        /// The joint.
        joint: String,
        /// Position, m.
        xyz: [f64; 3],
        /// Roll, pitch, yaw, rad.
        rpy: [f64; 3],
    },
    /// A revolute, prismatic or continuous joint without `<limit>`.
    #[error(
        "joint `{joint}` has no <limit> element (needed: lower, upper, velocity, effort; for continuous joints velocity and effort)"
    )]
    MissingLimit {
        /// The joint.
        joint: String,
    },
    /// A limit value is out of range.
    #[error(
        "joint `{joint}`: {problem} (lower {lower}, upper {upper}, velocity {velocity}, effort {effort})"
    )]
    BadLimit {
        /// The joint.
        joint: String,
        /// What is wrong.
        problem: &'static str,
        /// Lower position limit as written.
        lower: f64,
        /// Upper position limit as written.
        upper: f64,
        /// Velocity limit as written.
        velocity: f64,
        /// Effort limit as written.
        effort: f64,
    },
}

impl RobotError {
    /// The cause, with any [`RobotError::File`] wrapper removed.
    pub fn innermost(&self) -> &RobotError {
        match self {
            RobotError::File { error, .. } => error.innermost(),
            other => other,
        }
    }
}
