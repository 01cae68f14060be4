//! Reading a user's text file with its size bounded before it is read.
//!
//! The limits of each kind of file are in docs/LIMITS.md.
//!
//! ```
//! use apprentice_daemon::files::read_to_string_limited;
//! let e = read_to_string_limited(std::path::Path::new("/proc/self/exe"), 16).unwrap_err();
//! assert!(e.to_string().contains("more than the 16-byte limit"));
//! ```

use std::io::{Error, ErrorKind, Read};
use std::path::Path;

/// The largest configuration file (daemon, task, world, lift) accepted,
/// bytes.
pub const MAX_CONFIG_FILE_BYTES: u64 = 1 << 20;

/// The largest task-model file accepted, bytes (4096 points as TOML
/// take about 400 KiB).
pub const MAX_MODEL_FILE_BYTES: u64 = 8 << 20;

/// Reads `path` as UTF-8 text if it holds at most `limit` bytes.
///
/// # Errors
/// The OS error, or `InvalidData` naming the size and the limit (also
/// for a file that grows past the limit while it is read).
pub fn read_to_string_limited(path: &Path, limit: u64) -> Result<String, Error> {
    let file = std::fs::File::open(path)?;
    let size = file.metadata()?.len();
    let too_big = |size: u64| {
        Error::new(
            ErrorKind::InvalidData,
            format!("{size} bytes, more than the {limit}-byte limit"),
        )
    };
    if size > limit {
        return Err(too_big(size));
    }
    let mut text = String::new();
    file.take(limit + 1).read_to_string(&mut text)?;
    if text.len() as u64 > limit {
        return Err(too_big(text.len() as u64));
    }
    Ok(text)
}

/// An input the user gave that cannot be used (a file, a config, an
/// argument): exit code 2 in every binary (docs/LIMITS.md), where a refusal
/// or a failure is 1. Wrap a message in it where the error is a string.
#[derive(Debug)]
pub struct BadInput(pub String);

impl core::fmt::Display for BadInput {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Whether `e` is about unusable input: a [`BadInput`], or one of the
/// daemon crate's file and config errors (URDF, daemon config, task config,
/// task model). Binaries add their own reader errors.
pub fn is_bad_input(e: &(dyn std::error::Error + 'static)) -> bool {
    e.is::<BadInput>()
        || e.is::<crate::robot::RobotError>()
        || e.is::<crate::config::ConfigError>()
        || e.is::<crate::tgp::pipeline::TaskConfigError>()
        || e.is::<crate::tgp::pipeline::ModelError>()
        || e.is::<toml::de::Error>()
}
