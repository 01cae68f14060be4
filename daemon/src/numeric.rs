//! One parser for the numbers a user or a file gives: finite, in range, and
//! refused with the range named. The command-line tools use the clap value
//! parsers below (`#[arg(value_parser = numeric::timeout_s)]`); readers of
//! files and configs call [`check`] with their key.
//!
//! ```
//! use apprentice_daemon::numeric::{check, timeout_s};
//! assert_eq!(timeout_s("2.5"), Ok(2.5));
//! assert!(timeout_s("1e308").unwrap_err().contains("(0, 86400] s"));
//! assert!(timeout_s("NaN").unwrap_err().contains("not finite"));
//! assert!(check("speed", 3.0, 0.0..=2.0, "m/s").is_err());
//! assert!(apprentice_daemon::numeric::position_m("0.45,1e308,0.13")
//!     .unwrap_err()
//!     .contains("y = 1e308 is outside [-100, 100] m"));
//! ```

use std::ops::RangeInclusive;
use std::time::Duration;

/// The longest timeout or duration a tool accepts, s (a day).
pub const MAX_TIMEOUT_S: f64 = 86_400.0;

/// The fastest flange speed a tool may ask for, m/s (the daemon's own
/// limit, `safety.setpoint_max_speed_m_s`, is checked by the daemon).
pub const MAX_SPEED_M_S: f64 = 2.0;

/// The farthest a position argument may be from the base, per coordinate,
/// m (a robot reaches about a metre; the daemon's workspace box is within
/// 2 m).
pub const MAX_POSITION_M: f64 = 100.0;

/// Parses `x,y,z`: a position, base frame, m, each coordinate finite and
/// within [`MAX_POSITION_M`].
///
/// # Errors
/// Not three numbers, or a coordinate not finite or out of range.
pub fn position_m(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y, z] = parts[..] else {
        return Err(format!("expected three numbers x,y,z, got {s:?}"));
    };
    let mut out = [0.0; 3];
    for (o, (axis, t)) in out
        .iter_mut()
        .zip(["x", "y", "z"].into_iter().zip([x, y, z]))
    {
        let v = finite(t)?;
        *o = check(axis, v, -MAX_POSITION_M..=MAX_POSITION_M, "m")?;
    }
    Ok(out)
}

/// How far from 1 a quaternion's norm may be: the daemon's check of a
/// Cartesian target, `--quat` arguments, demonstration files.
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;

/// Parses `x,y,z,w`: a unit quaternion (norm within
/// [`QUAT_NORM_TOLERANCE`] of 1), each component finite.
///
/// # Errors
/// Not four numbers, a component not finite, or not of unit norm.
pub fn unit_quaternion_xyzw(s: &str) -> Result<[f64; 4], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [_, _, _, _] = parts[..] else {
        return Err(format!("expected four numbers x,y,z,w, got {s:?}"));
    };
    let mut q = [0.0; 4];
    for (o, t) in q.iter_mut().zip(parts) {
        *o = finite(t)?;
    }
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    // Finite components: the norm is finite or, on overflow, +inf.
    if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
        return Err(format!(
            "{s:?} has norm {norm}; it must be a unit quaternion (within {QUAT_NORM_TOLERANCE})"
        ));
    }
    Ok(q)
}

/// Parses a finite number.
///
/// # Errors
/// What `s` is instead: not a number, or NaN / infinite.
pub fn finite(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let v: f64 = t.parse().map_err(|_| format!("'{t}' is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("'{t}' is not finite"))
    }
}

/// `v` if it is finite and in `range`.
///
/// # Errors
/// `"<what> = <v> is outside [lo, hi] <unit>"`.
pub fn check(what: &str, v: f64, range: RangeInclusive<f64>, unit: &str) -> Result<f64, String> {
    if v.is_finite() && range.contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{what} = {v:?} is outside [{}, {}] {unit}",
            range.start(),
            range.end()
        ))
    }
}

/// A finite number with `lo < v <= hi`.
///
/// # Errors
/// Not a number, not finite, or outside `(lo, hi] unit`.
pub fn positive_up_to(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > lo && v <= hi {
        Ok(v)
    } else {
        Err(format!("'{}' is outside ({lo}, {hi}] {unit}", s.trim()))
    }
}

/// A timeout or duration: (0, [`MAX_TIMEOUT_S`]] s.
///
/// # Errors
/// As [`positive_up_to`].
pub fn timeout_s(s: &str) -> Result<f64, String> {
    positive_up_to(s, 0.0, MAX_TIMEOUT_S, "s")
}

/// A sleep between re-executed steps: [0, 1000] ms.
///
/// # Errors
/// Not a number, not finite, or outside [0, 1000] ms.
pub fn pace_ms(s: &str) -> Result<f64, String> {
    check(&format!("'{}'", s.trim()), finite(s)?, 0.0..=1000.0, "ms")
}

/// A timeout as a [`Duration`] (never panics: the range fits).
///
/// # Errors
/// As [`timeout_s`].
pub fn timeout(s: &str) -> Result<Duration, String> {
    timeout_s(s).map(Duration::from_secs_f64)
}

/// A flange speed: (0, [`MAX_SPEED_M_S`]] m/s.
///
/// # Errors
/// As [`positive_up_to`].
pub fn speed_m_s(s: &str) -> Result<f64, String> {
    positive_up_to(s, 0.0, MAX_SPEED_M_S, "m/s")
}

/// A replay speed factor: [0.001, 1e6] (the recorded time between samples
/// is divided by it).
///
/// # Errors
/// Not a number, not finite, or outside the range.
pub fn replay_factor(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    check("the replay speed", v, 1e-3..=1e6, "(a factor)")
}

/// The largest count (seeds, trials, iterations, demonstrations) a tool
/// accepts: each is at least one simulated run or step.
pub const MAX_COUNT: u64 = 1_000_000;

/// A count: 0 ..= [`MAX_COUNT`].
///
/// # Errors
/// Not a whole number, or above the limit.
pub fn count(s: &str) -> Result<usize, String> {
    let t = s.trim();
    let v: u64 = t
        .parse()
        .map_err(|_| format!("'{t}' is not a whole number"))?;
    if v > MAX_COUNT {
        return Err(format!("'{t}' is above the limit of {MAX_COUNT}"));
    }
    Ok(v as usize)
}

/// A count as `u64` (seeds).
///
/// # Errors
/// As [`count`].
pub fn count_u64(s: &str) -> Result<u64, String> {
    count(s).map(|v| v as u64)
}

/// A duration in seconds from a computed value, saturated into
/// `[0, MAX_TIMEOUT_S]` (NaN: 0): for deadlines derived from inputs.
pub fn duration_saturating(seconds: f64) -> Duration {
    if seconds.is_nan() {
        return Duration::ZERO;
    }
    Duration::from_secs_f64(seconds.clamp(0.0, MAX_TIMEOUT_S))
}

/// `cmd` and every subcommand, recursively, taking `-1` or `-0.5` as an
/// argument's value rather than as an unknown flag (clap does not propagate
/// the setting): `--x -0.3` is a number a user types.
pub fn with_negative_numbers(cmd: clap::Command) -> clap::Command {
    cmd.allow_negative_numbers(true)
        .mut_subcommands(with_negative_numbers)
}

/// Parses the command line of `P` with [`with_negative_numbers`] and
/// [`joined_non_finite_values`]; exits with clap's message and code 2 on a
/// bad argument, like `P::parse`.
pub fn parse_args<P: clap::Parser>() -> P {
    let args = joined_non_finite_values(std::env::args_os());
    let matches = with_negative_numbers(P::command()).get_matches_from(args);
    P::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

/// `--flag -inf` (or `-nan`, `-infinity`, any case) joined into
/// `--flag=-inf`. clap's negative-number rule covers only what parses as a
/// number, so it took `-inf` for the short flags `-i -n -f` and said
/// "unexpected argument '-i'" without naming `--flag`; joined, the value
/// reaches the flag's own parser, whose error names the flag and its range.
pub fn joined_non_finite_values(
    args: impl IntoIterator<Item = std::ffi::OsString>,
) -> Vec<std::ffi::OsString> {
    let mut out: Vec<std::ffi::OsString> = Vec::new();
    for arg in args {
        let word = arg.to_str().map(str::to_ascii_lowercase);
        let non_finite = matches!(word.as_deref(), Some("-inf" | "-infinity" | "-nan"));
        let after_flag = out
            .last()
            .and_then(|a| a.to_str())
            .is_some_and(|a| a.len() > 2 && a.starts_with("--") && !a.contains('='));
        match (non_finite, after_flag, out.last_mut()) {
            (true, true, Some(flag)) => {
                flag.push("=");
                flag.push(&arg);
            }
            _ => out.push(arg),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quaternion_argument_must_be_four_finite_numbers_of_unit_norm() {
        assert_eq!(unit_quaternion_xyzw("0,0,0,1"), Ok([0.0, 0.0, 0.0, 1.0]));
        assert!(unit_quaternion_xyzw("0,0,0.0007,1").is_ok());
        // Mutation round 7: `move --quat 1,0,0,1e20` went to the daemon
        // (and, without one, ended in "no daemon is running").
        for (bad, says) in [
            ("1,0,0,1e20", "norm"),
            ("1,0,0,1e308", "norm inf"),
            ("1,0,0,-1", "norm 1.414"),
            ("0,0,0,0", "norm 0"),
            ("0,0,1", "four numbers"),
            ("0,0,0,1,0", "four numbers"),
            ("0,0,nan,1", "not finite"),
        ] {
            let e = unit_quaternion_xyzw(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_non_finite_negative_value_is_joined_to_its_flag_and_nothing_else_is() {
        let v = |a: &[&str]| -> Vec<String> {
            joined_non_finite_values(a.iter().map(std::ffi::OsString::from))
                .into_iter()
                .map(|s| s.into_string().unwrap())
                .collect()
        };
        assert_eq!(
            v(&["apprentice", "move", "--speed", "-inf", "--timeout", "-NaN"]),
            ["apprentice", "move", "--speed=-inf", "--timeout=-NaN"]
        );
        // Not after a flag, after a joined flag, a finite number, a word.
        assert_eq!(v(&["x", "-inf"]), ["x", "-inf"]);
        assert_eq!(v(&["x", "--a=1", "-inf"]), ["x", "--a=1", "-inf"]);
        assert_eq!(v(&["x", "--a", "-1"]), ["x", "--a", "-1"]);
        assert_eq!(v(&["x", "--a", "-info"]), ["x", "--a", "-info"]);
        assert_eq!(v(&["x", "--", "-inf"]), ["x", "--", "-inf"]);
    }

    #[test]
    fn numbers_out_of_range_name_the_range_and_never_panic() {
        for bad in ["1e308", "-1", "0", "inf", "-inf", "NaN", "", "x", "86400.1"] {
            assert!(timeout_s(bad).is_err(), "{bad}");
            assert!(timeout(bad).is_err(), "{bad}");
        }
        assert_eq!(timeout("86400"), Ok(Duration::from_secs(86_400)));
        assert!(speed_m_s("1e308").unwrap_err().contains("(0, 2] m/s"));
        assert_eq!(speed_m_s(" 0.1 "), Ok(0.1));
        assert_eq!(duration_saturating(f64::NAN), Duration::ZERO);
        assert_eq!(duration_saturating(1e308), Duration::from_secs(86_400));
        assert_eq!(duration_saturating(-3.0), Duration::ZERO);
        assert_eq!(count("7"), Ok(7));
        for bad in ["1e12", "-1", "1000001", "x", "2.5"] {
            assert!(count(bad).is_err(), "{bad}");
        }
    }
}
