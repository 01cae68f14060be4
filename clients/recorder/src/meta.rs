//! What the recording says about itself: the metadata records.
//!
//! - `apprentice.recorder`: software version, git revision, bus prefix,
//!   services, clocks (both MCAP times are CLOCK_MONOTONIC ns;
//!   `wall_minus_monotonic_ns` converts them: wall-clock ns since the Unix
//!   epoch = monotonic ns + offset, measured once at start).
//! - `apprentice.config`: the daemon and sim-world configuration texts.
//! - `apprentice.seeds`: the RNG seeds given with `--seed-info`.
//! - `apprentice.recorder.stats` (at the end): see [`crate::record`].
//!
//! The robot URDF is an attachment.

use std::collections::BTreeMap;

/// Software version of the recorder (the workspace version).
pub const SOFTWARE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// Git revision of the source tree at build time, or "unknown".
pub const GIT_REVISION: &str = env!("APPRENTICE_GIT_REVISION");

/// A clock reading: CLOCK_MONOTONIC and CLOCK_REALTIME at (about) the same
/// instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockPair {
    /// CLOCK_MONOTONIC, ns.
    pub monotonic_ns: u64,
    /// CLOCK_REALTIME, ns since the Unix epoch.
    pub wall_ns: i128,
    /// Half the time between the two monotonic reads around the wall
    /// read: the uncertainty of the offset, ns.
    pub uncertainty_ns: u64,
}

impl ClockPair {
    /// Reads both clocks (wall clock between two monotonic reads; the
    /// monotonic value is their midpoint).
    pub fn now() -> Self {
        let a = apprentice_daemon::rt::monotonic_ns();
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i128)
            .unwrap_or(0);
        let b = apprentice_daemon::rt::monotonic_ns();
        Self {
            monotonic_ns: a + (b - a) / 2,
            wall_ns: wall,
            uncertainty_ns: (b - a).div_ceil(2),
        }
    }

    /// Wall-clock ns minus monotonic ns.
    pub fn offset_ns(&self) -> i128 {
        self.wall_ns - self.monotonic_ns as i128
    }
}

/// Inputs of the metadata records.
#[derive(Debug, Clone, Default)]
pub struct MetaInputs {
    /// Bus prefix recorded.
    pub bus_prefix: String,
    /// Services recorded.
    pub services: Vec<String>,
    /// The command line.
    pub command_line: Vec<String>,
    /// Robot spec (`panda` or a URDF path) and its name.
    pub robot: String,
    /// Daemon configuration text and where it came from.
    pub daemon_config: (String, String),
    /// The daemon's task file text and where it came from.
    pub task_config: (String, String),
    /// Sim-world configuration text and where it came from.
    pub world_config: (String, String),
    /// `key=value` seeds.
    pub seeds: Vec<(String, String)>,
}

/// Name of the metadata record about the recorder and its clocks.
pub const RECORDER_RECORD: &str = "apprentice.recorder";

/// The metadata records (name, map) for the start of a recording.
pub fn records(inputs: &MetaInputs, clock: &ClockPair) -> Vec<(String, BTreeMap<String, String>)> {
    let s = |v: &str| v.to_owned();
    let recorder = BTreeMap::from([
        (s("software"), s("apprentice-recorder")),
        (s("software_version"), s(SOFTWARE_VERSION)),
        (s("git_revision"), s(GIT_REVISION)),
        (s("bus_prefix"), inputs.bus_prefix.clone()),
        (s("services"), inputs.services.join(",")),
        (s("command_line"), inputs.command_line.join(" ")),
        (s("robot"), inputs.robot.clone()),
        (
            s("time_clock"),
            s(
                "log_time: wall clock, ns since the Unix epoch (CLOCK_MONOTONIC receive time + wall_minus_monotonic_ns); publish_time and every payload stamp: CLOCK_MONOTONIC ns",
            ),
        ),
        (
            s("publish_time"),
            s("the sample's stamp_ns (CLOCK_MONOTONIC)"),
        ),
        (
            s("log_time"),
            s("receive time in the recorder, on the wall clock"),
        ),
        (s("start_monotonic_ns"), clock.monotonic_ns.to_string()),
        (s("start_wall_ns"), clock.wall_ns.to_string()),
        (s("wall_minus_monotonic_ns"), clock.offset_ns().to_string()),
        (
            s("wall_minus_monotonic_uncertainty_ns"),
            clock.uncertainty_ns.to_string(),
        ),
    ]);
    let config = BTreeMap::from([
        (s("daemon_config_origin"), inputs.daemon_config.0.clone()),
        (s("daemon_config_toml"), inputs.daemon_config.1.clone()),
        (s("task_config_origin"), inputs.task_config.0.clone()),
        (s("task_config_toml"), inputs.task_config.1.clone()),
        (s("world_config_origin"), inputs.world_config.0.clone()),
        (s("world_config_toml"), inputs.world_config.1.clone()),
    ]);
    let seeds: BTreeMap<String, String> = inputs.seeds.iter().cloned().collect();
    vec![
        (s(RECORDER_RECORD), recorder),
        (s("apprentice.config"), config),
        (s("apprentice.seeds"), seeds),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_offset_converts_monotonic_to_wall_time() {
        let c = ClockPair::now();
        let later = ClockPair::now();
        // The offset is the same instant to instant (within the reads'
        // uncertainty plus any wall-clock step, which we do not expect here).
        let drift = (later.offset_ns() - c.offset_ns()).abs();
        assert!(drift < 50_000_000, "offset moved by {drift} ns");
        assert!(c.wall_ns > 1_600_000_000_000_000_000);
    }

    #[test]
    fn records_hold_version_revision_config_and_seeds() {
        let inputs = MetaInputs {
            seeds: vec![("world".into(), "3".into())],
            daemon_config: ("<embedded>".into(), "robot = \"panda\"".into()),
            ..Default::default()
        };
        let r = records(&inputs, &ClockPair::now());
        let rec = &r[0].1;
        assert_eq!(rec["software_version"], SOFTWARE_VERSION);
        assert!(!rec["git_revision"].is_empty());
        assert!(rec["wall_minus_monotonic_ns"].parse::<i128>().is_ok());
        assert_eq!(r[1].1["daemon_config_origin"], "<embedded>");
        assert_eq!(r[2].1["world"], "3");
    }
}
