//! Demonstrations as data: the CSV format, validation while importing, the
//! sampling report, and the on-disk store (one directory per task, a
//! manifest with provenance).
//!
//! # CSV format
//!
//! One header line, then one row per sample; `#` starts a comment line.
//!
//! | column | unit | required |
//! | --- | --- | --- |
//! | `t_s` | s, strictly increasing | yes |
//! | `x_m`, `y_m`, `z_m` | flange position, robot base frame, m | yes |
//! | `qx`, `qy`, `qz`, `qw` | flange orientation, unit quaternion | all four or none |
//! | `gripper` | opening, 0 (closed) .. 1 (open) | no |
//!
//! Columns may come in any order; an unknown column is refused (a typo must
//! not silently drop data). Values are written back with Rust's shortest
//! round-trip formatting, so stored timestamps are exact.
//!
//! # Directives
//!
//! A comment line of the form `# key: value` (a lower-case key of letters,
//! digits and `_`, then a colon) is a directive ([`directives`]); any other
//! comment is only a comment, and so is a directive no reader knows. One
//! directive is part of the format:
//!
//! - `# frame: NAME`: the frame the positions (and orientations) are in.
//!   Absent, or `base`, means the robot base frame of the table above:
//!   every existing file, and the only frame [`Demonstration::from_csv_file`]
//!   (teach import, the store) accepts; a file naming another frame is
//!   refused there, so that, say, a person's wrist recorded by motion
//!   capture is never learned as a flange path. Readers that take other
//!   frames use [`Demonstration::from_csv_file_with_directives`] and
//!   document which (`apprentice demo reach-table`: `world` and `table`,
//!   see `lift::reach`).

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Largest demonstration file accepted, bytes (checked before parsing).
pub const MAX_DEMO_FILE_BYTES: u64 = 64 * 1024 * 1024;
/// An interval longer than this many times the median is reported as a gap.
pub const GAP_FACTOR: f64 = 2.5;
/// A quaternion whose norm is farther than this from 1 is refused (the
/// daemon's and the CLI's tolerance).
pub use apprentice_daemon::numeric::QUAT_NORM_TOLERANCE;

/// What is wrong with a demonstration file, and where.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is larger than the limit (checked before reading it).
    #[error("{path}: {size} bytes, more than the {limit}-byte limit for a demonstration")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size, bytes.
        size: u64,
        /// The limit, bytes.
        limit: u64,
    },
    /// The header is missing a column, repeats one, or names an unknown one.
    #[error("{path}:{line}: {reason}")]
    Header {
        /// The file.
        path: PathBuf,
        /// 1-based line of the header.
        line: u64,
        /// What is wrong.
        reason: String,
    },
    /// A row is malformed or breaks a rule (finite, monotonic, unit quaternion).
    #[error("{path}:{line}: {reason}")]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line in the file.
        line: u64,
        /// What is wrong.
        reason: String,
    },
    /// Too few samples to be a trajectory.
    #[error("{path}: {samples} sample(s); a demonstration needs at least {min}")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Samples found.
        samples: usize,
        /// Samples needed.
        min: usize,
    },
    /// A task or demonstration name that cannot be a directory or file name.
    #[error("bad {what} name {name:?}: use 1-64 characters of A-Z a-z 0-9 _ -")]
    BadName {
        /// "task" or "demonstration".
        what: &'static str,
        /// The name given.
        name: String,
    },
    /// The store already has a demonstration of that name.
    #[error("task {task:?} already has a demonstration named {name:?}")]
    Exists {
        /// The task.
        task: String,
        /// The name.
        name: String,
    },
    /// The file's `# frame:` directive names a frame the reader does not take.
    #[error(
        "{path}:{line}: `# frame: {frame}`: this reader takes positions in the robot base \
         frame (`# frame: base`, or no frame line)"
    )]
    Frame {
        /// The file.
        path: PathBuf,
        /// 1-based line of the directive.
        line: u64,
        /// The frame it names.
        frame: String,
    },
    /// A directive is given twice.
    #[error("{path}:{line}: `# {key}:` is given twice (first on line {first})")]
    DuplicateDirective {
        /// The file.
        path: PathBuf,
        /// 1-based line of the repetition.
        line: u64,
        /// 1-based line of the first.
        first: u64,
        /// The key.
        key: String,
    },
    /// The manifest cannot be read or written.
    #[error("{path}: {reason}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// Fewest samples a demonstration may have.
pub const MIN_SAMPLES: usize = 2;

/// The `# frame:` directive's key.
pub const FRAME_DIRECTIVE: &str = "frame";
/// The robot base frame's name in `# frame:` (the default).
pub const BASE_FRAME: &str = "base";

/// A `# key: value` comment line (see "Directives" in the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Directive {
    /// 1-based line in the file.
    pub line: u64,
    /// The key.
    pub key: String,
    /// The rest of the line after the colon, trimmed.
    pub value: String,
}

/// Every directive of a CSV text, in file order: comment lines (`#` as
/// the line's first byte) of the form `# key: value`. Lines that are not
/// UTF-8 are skipped here (the parser refuses them).
pub fn directives(bytes: &[u8]) -> Vec<Directive> {
    bytes
        .split(|&b| b == b'\n')
        .enumerate()
        .filter_map(|(i, raw)| {
            // A comment starts at the line's first byte (as the CSV reader
            // has it).
            let text = std::str::from_utf8(raw).ok()?;
            let (key, value) = text.strip_prefix('#')?.split_once(':')?;
            let key = key.trim();
            let ok = key.starts_with(|c: char| c.is_ascii_lowercase())
                && key
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
            ok.then(|| Directive {
                line: i as u64 + 1,
                key: key.to_owned(),
                value: value.trim().to_owned(),
            })
        })
        .collect()
}

/// The one directive `key` among `found`, if any (given twice: an error
/// naming `origin` and both lines).
pub fn directive<'a>(
    found: &'a [Directive],
    key: &str,
    origin: &Path,
) -> Result<Option<&'a Directive>, DemoError> {
    let mut it = found.iter().filter(|d| d.key == key);
    let first = it.next();
    if let (Some(a), Some(b)) = (first, it.next()) {
        return Err(DemoError::DuplicateDirective {
            path: origin.to_owned(),
            line: b.line,
            first: a.line,
            key: key.to_owned(),
        });
    }
    Ok(first)
}

/// One demonstration: the flange path in the robot base frame over time
/// (or, read by [`Demonstration::from_csv_file_with_directives`], in the
/// frame its `# frame:` directive names).
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// Sample times, s, strictly increasing.
    pub t_s: Vec<f64>,
    /// Flange positions, base frame, m.
    pub base_p_m: Vec<[f64; 3]>,
    /// Flange orientations, base frame, unit quaternions x y z w.
    pub base_quat_xyzw: Option<Vec<[f64; 4]>>,
    /// Gripper opening, 0 (closed) .. 1 (open).
    pub gripper: Option<Vec<f64>>,
}

/// Sampling statistics of a demonstration: what a user should know before
/// learning from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SamplingReport {
    /// Number of samples.
    pub samples: usize,
    /// Last minus first time, s.
    pub duration_s: f64,
    /// Median interval, s.
    pub median_dt_s: f64,
    /// Shortest interval, s.
    pub min_dt_s: f64,
    /// Longest interval, s.
    pub max_dt_s: f64,
    /// Standard deviation of the intervals, s (the jitter).
    pub jitter_std_s: f64,
    /// Intervals longer than [`GAP_FACTOR`] times the median.
    pub gaps: Vec<Gap>,
}

/// An interval much longer than the median.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gap {
    /// Index of the sample the gap ends at.
    pub index: usize,
    /// Time of that sample, s.
    pub t_s: f64,
    /// Length of the interval, s.
    pub dt_s: f64,
}

impl Demonstration {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Last minus first time, s (0 when fewer than two samples).
    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Reads and validates a CSV file (see the module documentation); its
    /// positions must be in the robot base frame.
    pub fn from_csv_file(path: &Path) -> Result<Self, DemoError> {
        Self::from_csv_bytes(&read_limited(path)?, path)
    }

    /// Reads and validates a CSV file like [`Self::from_csv_file`], in
    /// whatever frame its `# frame:` directive names, and returns its
    /// directives: the caller checks the frame.
    pub fn from_csv_file_with_directives(path: &Path) -> Result<(Self, Vec<Directive>), DemoError> {
        let bytes = read_limited(path)?;
        let found = directives(&bytes);
        directive(&found, FRAME_DIRECTIVE, path)?;
        Ok((Self::parse_csv(&bytes, path)?, found))
    }

    /// Parses and validates CSV text; `origin` names it in errors. Its
    /// positions must be in the robot base frame.
    pub fn from_csv_bytes(bytes: &[u8], origin: &Path) -> Result<Self, DemoError> {
        let found = directives(bytes);
        if let Some(d) = directive(&found, FRAME_DIRECTIVE, origin)?
            && d.value != BASE_FRAME
        {
            return Err(DemoError::Frame {
                path: origin.to_owned(),
                line: d.line,
                frame: d.value.clone(),
            });
        }
        Self::parse_csv(bytes, origin)
    }

    fn parse_csv(bytes: &[u8], origin: &Path) -> Result<Self, DemoError> {
        let mut reader = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .has_headers(true)
            .from_reader(bytes);
        let header_err = |line: u64, reason: String| DemoError::Header {
            path: origin.to_owned(),
            line,
            reason,
        };
        let headers = reader
            .headers()
            .map_err(|e| header_err(csv_line(bytes, &e), format!("cannot read the header: {e}")))?
            .clone();
        let header_line = headers.position().map_or(1, |p| record_line(bytes, p));
        let cols = Columns::from_header(&headers).map_err(|r| header_err(header_line, r))?;

        let mut demo = Demonstration {
            t_s: Vec::new(),
            base_p_m: Vec::new(),
            base_quat_xyzw: cols.quat.map(|_| Vec::new()),
            gripper: cols.gripper.map(|_| Vec::new()),
        };
        let mut record = csv::StringRecord::new();
        loop {
            let more = reader
                .read_record(&mut record)
                .map_err(|e| DemoError::Row {
                    path: origin.to_owned(),
                    line: csv_line(bytes, &e),
                    reason: csv_reason(&e),
                })?;
            if !more {
                break;
            }
            let line = record.position().map_or(0, |p| record_line(bytes, p));
            let row_err = |reason: String| DemoError::Row {
                path: origin.to_owned(),
                line,
                reason,
            };
            let value = |i: usize| -> Result<f64, DemoError> {
                let name = &headers[i];
                let text = record.get(i).unwrap_or("");
                let v: f64 = text
                    .parse()
                    .map_err(|_| row_err(format!("column {name}: {text:?} is not a number")))?;
                if !v.is_finite() {
                    return Err(row_err(format!("column {name}: {text} is not finite")));
                }
                Ok(v)
            };
            let t = value(cols.t)?;
            if let Some(&prev) = demo.t_s.last()
                && t <= prev
            {
                return Err(row_err(format!(
                    "t_s = {t} does not increase (previous sample at {prev})"
                )));
            }
            let p = [value(cols.p[0])?, value(cols.p[1])?, value(cols.p[2])?];
            // A position beyond any reach (1e308 broke the GMM's covariance
            // far from the file): refused here, with its line and column.
            let max = apprentice_daemon::numeric::MAX_POSITION_M;
            if let Some(k) = (0..3).find(|&k| p[k].abs() > max) {
                return Err(row_err(format!(
                    "column {}: {} is beyond ±{max} m (not a position)",
                    &headers[cols.p[k]], p[k]
                )));
            }
            if let (Some(q), Some(out)) = (cols.quat, demo.base_quat_xyzw.as_mut()) {
                let q = [value(q[0])?, value(q[1])?, value(q[2])?, value(q[3])?];
                let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
                    return Err(row_err(format!(
                        "quaternion norm {norm:.6} is not 1 (tolerance {QUAT_NORM_TOLERANCE})"
                    )));
                }
                out.push(q.map(|v| v / norm));
            }
            if let (Some(g), Some(out)) = (cols.gripper, demo.gripper.as_mut()) {
                let g = value(g)?;
                if !(0.0..=1.0).contains(&g) {
                    return Err(row_err(format!("gripper = {g} is outside 0..1")));
                }
                out.push(g);
            }
            demo.t_s.push(t);
            demo.base_p_m.push(p);
        }
        if demo.len() < MIN_SAMPLES {
            return Err(DemoError::TooShort {
                path: origin.to_owned(),
                samples: demo.len(),
                min: MIN_SAMPLES,
            });
        }
        Ok(demo)
    }

    /// Writes the demonstration in the canonical CSV format (exact values).
    pub fn to_csv(&self) -> String {
        let mut out = String::from("t_s,x_m,y_m,z_m");
        if self.base_quat_xyzw.is_some() {
            out.push_str(",qx,qy,qz,qw");
        }
        if self.gripper.is_some() {
            out.push_str(",gripper");
        }
        out.push('\n');
        for i in 0..self.len() {
            let p = self.base_p_m[i];
            out.push_str(&format!("{},{},{},{}", self.t_s[i], p[0], p[1], p[2]));
            if let Some(q) = self.base_quat_xyzw.as_ref().and_then(|q| q.get(i)) {
                out.push_str(&format!(",{},{},{},{}", q[0], q[1], q[2], q[3]));
            }
            if let Some(g) = self.gripper.as_ref().and_then(|g| g.get(i)) {
                out.push_str(&format!(",{g}"));
            }
            out.push('\n');
        }
        out
    }

    /// Interval statistics and gaps.
    pub fn sampling(&self) -> SamplingReport {
        let dts: Vec<f64> = self.t_s.windows(2).map(|w| w[1] - w[0]).collect();
        let mut sorted = dts.clone();
        sorted.sort_by(f64::total_cmp);
        let median = match sorted.len() {
            0 => 0.0,
            n if n % 2 == 1 => sorted[n / 2],
            n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
        };
        let mean = if dts.is_empty() {
            0.0
        } else {
            dts.iter().sum::<f64>() / dts.len() as f64
        };
        let var = if dts.is_empty() {
            0.0
        } else {
            dts.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / dts.len() as f64
        };
        let gaps = dts
            .iter()
            .enumerate()
            .filter(|(_, d)| **d > GAP_FACTOR * median)
            .map(|(i, d)| Gap {
                index: i + 1,
                t_s: self.t_s[i + 1],
                dt_s: *d,
            })
            .collect();
        SamplingReport {
            samples: self.len(),
            duration_s: self.duration_s(),
            median_dt_s: median,
            min_dt_s: sorted.first().copied().unwrap_or(0.0),
            max_dt_s: sorted.last().copied().unwrap_or(0.0),
            jitter_std_s: var.sqrt(),
            gaps,
        }
    }
}

/// The file's bytes, refusing one larger than [`MAX_DEMO_FILE_BYTES`]
/// before reading it.
fn read_limited(path: &Path) -> Result<Vec<u8>, DemoError> {
    let io = |source| DemoError::Io {
        path: path.to_owned(),
        source,
    };
    let size = fs::metadata(path).map_err(io)?.len();
    if size > MAX_DEMO_FILE_BYTES {
        return Err(DemoError::TooLarge {
            path: path.to_owned(),
            size,
            limit: MAX_DEMO_FILE_BYTES,
        });
    }
    fs::read(path).map_err(io)
}

/// The line a record starts on. The CSV reader stamps a record with its
/// position before the comment and blank lines it skipped to reach it (a
/// header after `# frame:` lines would be "line 1"): skip those here.
/// The 1-based line of a record at `pos`: the csv reader's position is
/// where it began reading, before the comment and empty lines it skipped.
pub(crate) fn record_line(bytes: &[u8], pos: &csv::Position) -> u64 {
    let mut line = pos.line();
    let mut rest = usize::try_from(pos.byte())
        .ok()
        .and_then(|b| bytes.get(b..))
        .unwrap_or(&[]);
    while let Some(end) = rest.iter().position(|&b| b == b'\n') {
        let this = &rest[..end];
        if !(this.first() == Some(&b'#') || this.is_empty() || this == b"\r") {
            break;
        }
        line += 1;
        rest = &rest[end + 1..];
    }
    line
}

/// The line of a csv error ([`record_line`]), 0 if it has none.
pub(crate) fn csv_line(bytes: &[u8], e: &csv::Error) -> u64 {
    e.position().map_or(0, |p| record_line(bytes, p))
}

/// A csv error in words.
pub(crate) fn csv_reason(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("{len} field(s), the header has {expected_len}"),
        csv::ErrorKind::Utf8 { .. } => "not UTF-8 text".to_owned(),
        _ => e.to_string(),
    }
}

/// Column indices from the header.
struct Columns {
    t: usize,
    p: [usize; 3],
    quat: Option<[usize; 4]>,
    gripper: Option<usize>,
}

impl Columns {
    fn from_header(h: &csv::StringRecord) -> Result<Self, String> {
        const KNOWN: [&str; 9] = [
            "t_s", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw", "gripper",
        ];
        let mut at = BTreeMap::new();
        for (i, name) in h.iter().enumerate() {
            if !KNOWN.contains(&name) {
                return Err(format!(
                    "unknown column {name:?} (known: {})",
                    KNOWN.join(", ")
                ));
            }
            if at.insert(name, i).is_some() {
                return Err(format!("column {name:?} appears twice"));
            }
        }
        let need = |name: &str| {
            at.get(name)
                .copied()
                .ok_or(format!("missing column {name:?}"))
        };
        let q: Vec<Option<usize>> = ["qx", "qy", "qz", "qw"]
            .iter()
            .map(|n| at.get(n).copied())
            .collect();
        let quat = match (q[0], q[1], q[2], q[3]) {
            (Some(a), Some(b), Some(c), Some(d)) => Some([a, b, c, d]),
            (None, None, None, None) => None,
            _ => return Err("give all of qx, qy, qz, qw or none of them".to_owned()),
        };
        Ok(Self {
            t: need("t_s")?,
            p: [need("x_m")?, need("y_m")?, need("z_m")?],
            quat,
            gripper: at.get("gripper").copied(),
        })
    }
}

/// A static obstacle present during a demonstration (for learning its
/// class's term, eq. 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoObstacle {
    /// Obstacle class (as in the task model: "red", "blue", ...).
    pub class: String,
    /// Position, base frame, m.
    #[serde(deserialize_with = "apprentice_daemon::exact::array")]
    pub base_p_m: [f64; 3],
}

/// One manifest entry: where a demonstration came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoEntry {
    /// Name, unique in the task.
    pub name: String,
    /// CSV file in the task directory.
    pub file: String,
    /// How it was made: `import:<path>`, `record:<bus prefix>`, `teacher:<seed>`.
    pub source: String,
    /// When it was stored, seconds since the Unix epoch.
    pub stored_unix_s: u64,
    /// Samples.
    pub samples: usize,
    /// Duration, s.
    pub duration_s: f64,
    /// Static obstacles present (none: a nominal demonstration).
    #[serde(default)]
    pub obstacles: Vec<DemoObstacle>,
}

/// The manifest of one task directory.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version (1).
    pub version: u32,
    /// The demonstrations, in the order they were stored.
    #[serde(default)]
    pub demonstrations: Vec<DemoEntry>,
}

impl Manifest {
    /// The numbers a learner uses: finite durations and obstacle positions
    /// within [`MAX_OBSTACLE_COORDINATE_M`] (`Err`: the key and why).
    fn check(&self) -> Result<(), String> {
        for (i, d) in self.demonstrations.iter().enumerate() {
            if !(d.duration_s.is_finite() && d.duration_s >= 0.0) {
                return Err(format!(
                    "demonstrations[{i}].duration_s = {}: must be finite and >= 0",
                    d.duration_s
                ));
            }
            for (j, o) in d.obstacles.iter().enumerate() {
                if !o
                    .base_p_m
                    .iter()
                    .all(|v| v.is_finite() && v.abs() <= MAX_OBSTACLE_COORDINATE_M)
                {
                    return Err(format!(
                        "demonstrations[{i}].obstacles[{j}].base_p_m = {:?}: each coordinate must be finite and within {MAX_OBSTACLE_COORDINATE_M} m",
                        o.base_p_m
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Largest obstacle coordinate a manifest may give, m (a robot's reach is
/// about a metre; this only refuses what cannot be a position).
pub const MAX_OBSTACLE_COORDINATE_M: f64 = 100.0;

/// The file name of a task's manifest.
pub const MANIFEST_FILE: &str = "manifest.toml";

/// The demonstration store: `<root>/<task>/manifest.toml` and one CSV per
/// demonstration. Writes go to a temporary file that is renamed into
/// place, so an interrupted write never leaves a half-written file.
#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
}

fn check_name(what: &'static str, name: &str) -> Result<(), DemoError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(DemoError::BadName {
            what,
            name: name.to_owned(),
        })
    }
}

fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), DemoError> {
    let io = |source| DemoError::Io {
        path: path.to_owned(),
        source,
    };
    let tmp = path.with_extension("tmp");
    {
        let mut f = fs::File::create(&tmp).map_err(io)?;
        f.write_all(contents).map_err(io)?;
        f.sync_all().map_err(io)?;
    }
    fs::rename(&tmp, path).map_err(io)
}

impl Store {
    /// A store rooted at `root` (created on the first write).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The store's root directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Tasks in the store (directories with a manifest), sorted.
    pub fn tasks(&self) -> Result<Vec<String>, DemoError> {
        let mut out = Vec::new();
        let entries = match fs::read_dir(&self.root) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
            Err(source) => {
                return Err(DemoError::Io {
                    path: self.root.clone(),
                    source,
                });
            }
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.path().join(MANIFEST_FILE).is_file() && check_name("task", &name).is_ok() {
                out.push(name);
            }
        }
        out.sort();
        Ok(out)
    }

    /// The manifest of `task` (empty when the task has none yet).
    pub fn manifest(&self, task: &str) -> Result<Manifest, DemoError> {
        check_name("task", task)?;
        let path = self.root.join(task).join(MANIFEST_FILE);
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(Manifest {
                    version: 1,
                    demonstrations: Vec::new(),
                });
            }
            Err(source) => return Err(DemoError::Io { path, source }),
        };
        let m: Manifest = toml::from_str(&text).map_err(|e| DemoError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if m.version != 1 {
            return Err(DemoError::Manifest {
                path,
                reason: format!("version {} (this build reads version 1)", m.version),
            });
        }
        if let Err(reason) = m.check() {
            return Err(DemoError::Manifest { path, reason });
        }
        Ok(m)
    }

    /// Stores `demo` under `task` as `name` and records it in the manifest.
    pub fn add(
        &self,
        task: &str,
        name: &str,
        demo: &Demonstration,
        source: &str,
        obstacles: Vec<DemoObstacle>,
        stored_unix_s: u64,
    ) -> Result<DemoEntry, DemoError> {
        check_name("task", task)?;
        check_name("demonstration", name)?;
        let mut manifest = self.manifest(task)?;
        if manifest.demonstrations.iter().any(|d| d.name == name) {
            return Err(DemoError::Exists {
                task: task.to_owned(),
                name: name.to_owned(),
            });
        }
        let dir = self.root.join(task);
        fs::create_dir_all(&dir).map_err(|source| DemoError::Io {
            path: dir.clone(),
            source,
        })?;
        let file = format!("{name}.csv");
        write_atomic(&dir.join(&file), demo.to_csv().as_bytes())?;
        let entry = DemoEntry {
            name: name.to_owned(),
            file,
            source: source.to_owned(),
            stored_unix_s,
            samples: demo.len(),
            duration_s: demo.duration_s(),
            obstacles,
        };
        manifest.version = 1;
        manifest.demonstrations.push(entry.clone());
        let path = dir.join(MANIFEST_FILE);
        let text = toml::to_string(&manifest).map_err(|e| DemoError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        write_atomic(&path, text.as_bytes())?;
        Ok(entry)
    }

    /// Loads every demonstration of `task` with its manifest entry.
    pub fn load(&self, task: &str) -> Result<Vec<(DemoEntry, Demonstration)>, DemoError> {
        let manifest = self.manifest(task)?;
        let dir = self.root.join(task);
        manifest
            .demonstrations
            .into_iter()
            .map(|e| {
                check_name("demonstration", &e.name)?;
                // The manifest names only files in the task directory.
                if e.file != format!("{}.csv", e.name) {
                    return Err(DemoError::Manifest {
                        path: dir.join(MANIFEST_FILE),
                        reason: format!(
                            "demonstration {:?}: file {:?} is not {:?}",
                            e.name,
                            e.file,
                            format!("{}.csv", e.name)
                        ),
                    });
                }
                let demo = Demonstration::from_csv_file(&dir.join(&e.file))?;
                Ok((e, demo))
            })
            .collect()
    }
}
