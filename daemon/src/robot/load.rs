//! URDF -> [`RobotModel`]: chain extraction and validation. Setup only (allocates).

use std::collections::{HashMap, HashSet};
use std::f64::consts::TAU;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use urdf_rs::{JointLimit, JointType};

use super::{JointKind, JointLimits, JointVector, MAX_JOINTS, RobotError, RobotModel, Step};

/// Range given to continuous joints, rad: the IK needs finite limits.
pub(super) const CONTINUOUS_RANGE_RAD: f64 = TAU;

/// Parses URDF text; a parser panic is reported as a parse error.
pub(super) fn parse(xml: &str) -> Result<urdf_rs::Robot, RobotError> {
    // Bounds and line-numbered checks first: the parser recurses.
    super::prescan::prescan(xml)?;
    // The XML crates under urdf-rs are not documented as panic-free; the
    // daemon must not die on a bad config file, so contain any panic here.
    let result = std::panic::catch_unwind(|| urdf_rs::read_from_string(xml));
    match result {
        Ok(Ok(robot)) => Ok(robot),
        Ok(Err(e)) => Err(RobotError::Parse {
            message: e.to_string(),
        }),
        Err(_) => Err(RobotError::Parse {
            message: "the URDF parser panicked on this input".to_owned(),
        }),
    }
}

fn joint_type_name(t: &JointType) -> &'static str {
    match t {
        JointType::Revolute => "revolute",
        JointType::Continuous => "continuous",
        JointType::Prismatic => "prismatic",
        JointType::Fixed => "fixed",
        JointType::Floating => "floating",
        JointType::Planar => "planar",
        JointType::Spherical => "spherical",
    }
}

fn origin_of(j: &urdf_rs::Joint) -> Result<Isometry3<f64>, RobotError> {
    let xyz = j.origin.xyz.0;
    let rpy = j.origin.rpy.0;
    if !xyz.iter().chain(rpy.iter()).all(|v| v.is_finite()) {
        return Err(RobotError::BadOrigin {
            joint: j.name.clone(),
            xyz,
            rpy,
        });
    }
    // URDF: R = Rz(yaw) Ry(pitch) Rx(roll), which is nalgebra's convention.
    Ok(Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

/// Position, velocity and effort limits of a movable joint.
fn limits_of(j: &urdf_rs::Joint, kind: &JointType) -> Result<[f64; 4], RobotError> {
    let l = &j.limit;
    // urdf-rs substitutes `JointLimit::default()` for a missing <limit>; a
    // present <limit> must carry `velocity`, so the two can only be confused
    // for an explicit all-zero limit, which is rejected either way.
    if *l == JointLimit::default() {
        return Err(RobotError::MissingLimit {
            joint: j.name.clone(),
        });
    }
    let bad = |problem| RobotError::BadLimit {
        joint: j.name.clone(),
        problem,
        lower: l.lower,
        upper: l.upper,
        velocity: l.velocity,
        effort: l.effort,
    };
    let (lower, upper) = if *kind == JointType::Continuous {
        (-CONTINUOUS_RANGE_RAD, CONTINUOUS_RANGE_RAD)
    } else {
        if !(l.lower.is_finite() && l.upper.is_finite()) {
            return Err(bad("position limits must be finite"));
        }
        if l.lower > l.upper {
            return Err(bad("lower position limit is above the upper one"));
        }
        (l.lower, l.upper)
    };
    if !(l.velocity.is_finite() && l.velocity > 0.0) {
        return Err(bad("velocity limit must be finite and positive"));
    }
    if !(l.effort.is_finite() && l.effort >= 0.0) {
        return Err(bad("effort limit must be finite and non-negative"));
    }
    Ok([lower, upper, l.velocity, l.effort])
}

/// A rotation whose third column is the unit vector `a` (exact for
/// coordinate axes).
fn frame_with_z(a: &Vector3<f64>) -> Matrix3<f64> {
    if *a == Vector3::z() {
        return Matrix3::identity();
    }
    // Cross with the coordinate axis least aligned with `a`.
    let abs = a.abs();
    let e = if abs.x <= abs.y && abs.x <= abs.z {
        Vector3::x()
    } else if abs.y <= abs.z {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let u = a.cross(&e).normalize();
    let v = a.cross(&u);
    Matrix3::from_columns(&[u, v, *a])
}

struct Movable {
    origin: Isometry3<f64>,
    axis: Vector3<f64>,
    kind: JointKind,
    name: String,
    limits: [f64; 4],
}

pub(super) fn build(
    robot: &urdf_rs::Robot,
    flange: Option<&str>,
) -> Result<RobotModel, RobotError> {
    let mut links: HashSet<&str> = HashSet::new();
    for l in &robot.links {
        if !links.insert(l.name.as_str()) {
            return Err(RobotError::DuplicateName {
                element: "link",
                name: l.name.clone(),
            });
        }
    }
    let mut joint_names: HashSet<&str> = HashSet::new();
    let mut parent_joint: HashMap<&str, usize> = HashMap::new();
    for (i, j) in robot.joints.iter().enumerate() {
        if !joint_names.insert(j.name.as_str()) {
            return Err(RobotError::DuplicateName {
                element: "joint",
                name: j.name.clone(),
            });
        }
        for link in [&j.parent.link, &j.child.link] {
            if !links.contains(link.as_str()) {
                return Err(RobotError::UnknownLink {
                    joint: j.name.clone(),
                    link: link.clone(),
                });
            }
        }
        if parent_joint.insert(j.child.link.as_str(), i).is_some() {
            return Err(RobotError::NotATree {
                link: j.child.link.clone(),
                problem: "is the child of more than one joint",
            });
        }
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !parent_joint.contains_key(l))
        .collect();
    let base = match roots.as_slice() {
        [root] => *root,
        [] => {
            return Err(RobotError::NotATree {
                link: robot
                    .links
                    .first()
                    .map(|l| l.name.clone())
                    .unwrap_or_default(),
                problem: "no root link: the URDF has no links, or every link has a parent (a cycle)",
            });
        }
        [_, second, ..] => {
            return Err(RobotError::NotATree {
                link: (*second).to_owned(),
                problem: "is a second root link (the links are not all connected)",
            });
        }
    };

    let flange: &str = match flange {
        Some(f) if links.contains(f) => f,
        Some(f) => {
            return Err(RobotError::UnknownFlange { link: f.to_owned() });
        }
        None => {
            let parents: HashSet<&str> = robot
                .joints
                .iter()
                .map(|j| j.parent.link.as_str())
                .collect();
            let leaves: Vec<&str> = robot
                .links
                .iter()
                .map(|l| l.name.as_str())
                .filter(|l| !parents.contains(l))
                .collect();
            match leaves.as_slice() {
                [leaf] => leaf,
                _ => {
                    return Err(RobotError::AmbiguousFlange {
                        leaves: leaves.iter().map(|s| (*s).to_owned()).collect(),
                    });
                }
            }
        }
    };

    // Walk up from `link`; returns the joints passed, tip first. A walk
    // longer than the joint count means a cycle.
    let walk_up =
        |start: &str, stop: &dyn Fn(&str) -> bool| -> Result<(Vec<usize>, String), RobotError> {
            let mut path = Vec::new();
            let mut link = start;
            while !stop(link) {
                let Some(&j) = parent_joint.get(link) else {
                    break;
                };
                path.push(j);
                if path.len() > robot.joints.len() {
                    return Err(RobotError::NotATree {
                        link: start.to_owned(),
                        problem: "lies on a cycle of joints",
                    });
                }
                link = robot.joints[j].parent.link.as_str();
            }
            Ok((path, link.to_owned()))
        };

    let (mut chain, _) = walk_up(flange, &|_| false)?;
    chain.reverse();
    let on_chain: HashSet<usize> = chain.iter().copied().collect();
    let chain_links: HashSet<&str> = std::iter::once(base)
        .chain(chain.iter().map(|&j| robot.joints[j].child.link.as_str()))
        .collect();

    // Movable joints off the chain are fine after the flange (grippers),
    // not before it. Fixed side branches (sensor mounts) are ignored.
    // Every walk also proves the joint is connected without a cycle.
    for (i, j) in robot.joints.iter().enumerate() {
        if on_chain.contains(&i) {
            continue;
        }
        let (_, top) = walk_up(j.parent.link.as_str(), &|l| chain_links.contains(l))?;
        if j.joint_type != JointType::Fixed && top != flange {
            return Err(RobotError::Branch {
                joint: j.name.clone(),
                link: top,
            });
        }
    }

    let movable_count = chain
        .iter()
        .filter(|&&j| robot.joints[j].joint_type != JointType::Fixed)
        .count();
    if movable_count > MAX_JOINTS {
        return Err(RobotError::TooManyJoints {
            flange: flange.to_owned(),
            count: movable_count,
            max: MAX_JOINTS,
        });
    }

    let mut movables: Vec<Movable> = Vec::with_capacity(movable_count);
    let mut pending = Isometry3::identity(); // fixed joints since the last movable one
    for &ji in &chain {
        let j = &robot.joints[ji];
        let origin = origin_of(j)?;
        let kind = match j.joint_type {
            JointType::Fixed => {
                pending *= origin;
                continue;
            }
            JointType::Revolute | JointType::Continuous => JointKind::Revolute,
            JointType::Prismatic => JointKind::Prismatic,
            ref other => {
                return Err(RobotError::UnsupportedJoint {
                    joint: j.name.clone(),
                    kind: joint_type_name(other),
                });
            }
        };
        if j.mimic.is_some() {
            return Err(RobotError::UnsupportedJoint {
                joint: j.name.clone(),
                kind: "mimic",
            });
        }
        let a = j.axis.xyz.0;
        let axis = Vector3::new(a[0], a[1], a[2]);
        let norm = axis.norm();
        if !(norm.is_finite() && norm > 1e-12) {
            return Err(RobotError::BadAxis {
                joint: j.name.clone(),
                axis: a,
            });
        }
        let limits = limits_of(j, &j.joint_type)?;
        movables.push(Movable {
            origin: pending * origin,
            axis: axis / norm,
            kind,
            name: j.name.clone(),
            limits,
        });
        pending = Isometry3::identity();
    }
    if movables.is_empty() {
        return Err(RobotError::NoMovableJoints {
            base: base.to_owned(),
            flange: flange.to_owned(),
        });
    }

    let mut model = RobotModel {
        name: robot.name.clone(),
        base_link: base.to_owned(),
        flange_link: flange.to_owned(),
        joint_names: movables.iter().map(|m| m.name.clone()).collect(),
        limits: JointLimits {
            lower_rad: JointVector::zeros(),
            upper_rad: JointVector::zeros(),
            velocity_rad_s: JointVector::zeros(),
            effort_nm: JointVector::zeros(),
        },
        joint_count: movables.len(),
        origins: [Isometry3::identity(); MAX_JOINTS],
        axes: [Vector3::z(); MAX_JOINTS],
        kinds: [JointKind::Revolute; MAX_JOINTS],
        tip: pending,
        steps: [Step::IDENTITY; MAX_JOINTS],
        tip_rot: Matrix3::identity(),
        tip_pos: Vector3::zeros(),
    };

    // Re-frame every joint so that it moves along / about its local z:
    // with A_i (third column = axis_i), G_i = F_i A_i and
    // G_i = G_{i-1} [A_{i-1}^T O_i A_i] Rz(q_i)  (or Tz(q_i)).
    let mut prev_a = Matrix3::identity();
    for (i, m) in movables.iter().enumerate() {
        model.origins[i] = m.origin;
        model.axes[i] = m.axis;
        model.kinds[i] = m.kind;
        model.limits.lower_rad[i] = m.limits[0];
        model.limits.upper_rad[i] = m.limits[1];
        model.limits.velocity_rad_s[i] = m.limits[2];
        model.limits.effort_nm[i] = m.limits[3];
        let a = frame_with_z(&m.axis);
        let r = m.origin.rotation.to_rotation_matrix().into_inner();
        model.steps[i] = Step {
            rot: prev_a.transpose() * r * a,
            pos: prev_a.transpose() * m.origin.translation.vector,
        };
        prev_a = a;
    }
    model.tip_rot = prev_a.transpose() * model.tip.rotation.to_rotation_matrix().into_inner();
    model.tip_pos = prev_a.transpose() * model.tip.translation.vector;
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_with_z_is_a_rotation_with_the_axis_as_third_column() {
        for a in [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
            -Vector3::y(),
            Vector3::new(1.0, -2.0, 0.5).normalize(),
        ] {
            let m = frame_with_z(&a);
            assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-15);
            assert!((m.determinant() - 1.0).abs() < 1e-15);
            assert_eq!(m.column(2).into_owned(), a);
        }
    }

    #[test]
    fn frame_with_z_is_exact_for_coordinate_axes() {
        let m = frame_with_z(&Vector3::y());
        assert!(m.iter().all(|v| *v == 0.0 || v.abs() == 1.0));
    }
}
