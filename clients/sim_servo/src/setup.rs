//! Argument parsing and validation that goes beyond plain numbers.

use shm_schemas::MAX_JOINTS;

use crate::dynamics::{Joints, ServoLimits};

/// The Panda's usual "ready" pose, rad (the robot model's own constant).
pub use apprentice_daemon::robot::PANDA_READY_RAD as PANDA_HOME_RAD;

/// A joint list or initial position that could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetupError {
    /// An item of a comma-separated list is not a number.
    #[error("{what}: item {index} ('{item}') is not a number")]
    NotANumber {
        /// Which argument.
        what: &'static str,
        /// Item index, from 0.
        index: usize,
        /// The item text.
        item: String,
    },
    /// An item of a comma-separated list is NaN or infinite.
    #[error("{what}: item {index} ('{item}') is not finite")]
    NotFinite {
        /// Which argument.
        what: &'static str,
        /// Item index, from 0.
        index: usize,
        /// The item text.
        item: String,
    },
    /// Wrong number of values.
    #[error("{what}: got {got} values, the robot has {expected} joints{hint}")]
    Count {
        /// Which argument.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Joints of the robot.
        expected: usize,
        /// " (or one value for all)" where a single value is allowed.
        hint: &'static str,
    },
    /// A value is outside the joint's position limits.
    #[error("{what}: joint {joint} = {value} rad is outside its limits [{lower}, {upper}] rad")]
    OutsideLimits {
        /// Which argument.
        what: &'static str,
        /// Joint index, from 0.
        joint: usize,
        /// The value, rad.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
}

/// Parses `"a,b,c"` (spaces allowed) into numbers.
pub fn parse_list(what: &'static str, text: &str) -> Result<Vec<f64>, SetupError> {
    text.split(',')
        .enumerate()
        .map(|(index, item)| {
            let item = item.trim();
            let v = item.parse::<f64>().map_err(|_| SetupError::NotANumber {
                what,
                index,
                item: item.to_owned(),
            })?;
            // The servo's own limits may be infinite (a URDF without one);
            // a value typed on the command line is a number.
            if v.is_finite() {
                Ok(v)
            } else {
                Err(SetupError::NotFinite {
                    what,
                    index,
                    item: item.to_owned(),
                })
            }
        })
        .collect()
}

/// One value per joint from either one value (for all joints) or exactly
/// `joint_count` values; unused slots are zero.
pub fn per_joint(
    what: &'static str,
    values: &[f64],
    joint_count: usize,
) -> Result<Joints, SetupError> {
    let mut out = [0.0; MAX_JOINTS];
    match values.len() {
        1 => out[..joint_count].fill(values[0]),
        n if n == joint_count => out[..n].copy_from_slice(values),
        got => {
            return Err(SetupError::Count {
                what,
                got,
                expected: joint_count,
                hint: " (or one value for all)",
            });
        }
    }
    Ok(out)
}

/// The default initial position: [`PANDA_HOME_RAD`] for a 7-joint Panda,
/// otherwise the middle of each joint's range (0 clamped into the range for
/// joints with an unbounded side).
pub fn default_home(robot_name: &str, limits: &ServoLimits, joint_count: usize) -> Vec<f64> {
    let is_panda = robot_name.to_ascii_lowercase().contains("panda");
    (0..joint_count)
        .map(|j| {
            let (lo, hi) = (limits.lower_rad[j], limits.upper_rad[j]);
            let guess = if is_panda && joint_count == PANDA_HOME_RAD.len() {
                PANDA_HOME_RAD[j]
            } else if lo.is_finite() && hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                0.0
            };
            guess.clamp(lo, hi)
        })
        .collect()
}

/// Checks an initial position given by the user: count and limits.
pub fn validate_q0(q0: &[f64], limits: &ServoLimits, joint_count: usize) -> Result<(), SetupError> {
    if q0.len() != joint_count {
        return Err(SetupError::Count {
            what: "--q0",
            got: q0.len(),
            expected: joint_count,
            hint: "",
        });
    }
    for (j, &value) in q0.iter().enumerate() {
        let (lower, upper) = (limits.lower_rad[j], limits.upper_rad[j]);
        if !(value >= lower && value <= upper) {
            return Err(SetupError::OutsideLimits {
                what: "--q0",
                joint: j,
                value,
                lower,
                upper,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda_limits() -> ServoLimits {
        let lower = [
            -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
        ];
        let upper = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
        let mut l = ServoLimits::uniform(7, 0.0, 0.0, 2.0, 12.0);
        l.lower_rad[..7].copy_from_slice(&lower);
        l.upper_rad[..7].copy_from_slice(&upper);
        l
    }

    #[test]
    fn panda_home_is_the_ready_pose_and_inside_the_limits() {
        let l = panda_limits();
        let home = default_home("panda", &l, 7);
        assert_eq!(home, PANDA_HOME_RAD.to_vec());
        validate_q0(&home, &l, 7).unwrap();
        assert!((home[3] + 2.356194).abs() < 1e-6);
    }

    #[test]
    fn other_robots_start_at_the_middle_of_their_ranges() {
        let mut l = ServoLimits::uniform(3, -1.0, 3.0, 1.0, 1.0);
        l.lower_rad[2] = f64::NEG_INFINITY;
        l.upper_rad[2] = 5.0;
        l.lower_rad[1] = 0.5;
        assert_eq!(default_home("ur5", &l, 3), vec![1.0, 1.75, 0.0]);
    }

    #[test]
    fn q0_with_wrong_count_or_outside_limits_is_refused_with_the_joint() {
        let l = panda_limits();
        let e = validate_q0(&[0.0; 6], &l, 7).unwrap_err();
        assert!(e.to_string().contains("got 6 values"), "{e}");
        let mut q = PANDA_HOME_RAD.to_vec();
        q[3] = 0.5;
        let e = validate_q0(&q, &l, 7).unwrap_err();
        assert!(
            matches!(e, SetupError::OutsideLimits { joint: 3, .. }),
            "{e}"
        );
        q[3] = f64::NAN;
        assert!(validate_q0(&q, &l, 7).is_err());
    }

    #[test]
    fn lists_parse_with_spaces_and_name_the_bad_item() {
        assert_eq!(parse_list("x", "1, -2.5,3").unwrap(), vec![1.0, -2.5, 3.0]);
        let e = parse_list("--q0", "1,abc").unwrap_err();
        assert!(e.to_string().contains("item 1 ('abc')"), "{e}");
        for bad in ["inf", "-inf", "NaN"] {
            let e = parse_list("--accel-limit-rad-s2", &format!("1,{bad}")).unwrap_err();
            assert!(
                e.to_string().starts_with(&format!(
                    "--accel-limit-rad-s2: item 1 ('{bad}') is not finite"
                )),
                "{e}"
            );
        }
    }

    #[test]
    fn per_joint_broadcasts_one_value_or_takes_exactly_n() {
        let a = per_joint("a", &[3.0], 2).unwrap();
        assert_eq!(&a[..3], &[3.0, 3.0, 0.0]);
        let b = per_joint("a", &[1.0, 2.0], 2).unwrap();
        assert_eq!(&b[..2], &[1.0, 2.0]);
        assert!(per_joint("a", &[1.0, 2.0, 3.0], 2).is_err());
    }
}
