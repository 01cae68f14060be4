//! Calibration between the motion-capture view of the robot and its own
//! control frame (paper 003, II.C and eq. 1): from pairs of the same hand
//! position measured by the motion capture (in the robot's external frame)
//! and by forward kinematics (in its internal frame), the 4x4 homogeneous
//! transform between them.
//!
//! Two estimates:
//!
//! - [`CalibrationMethod::Affine`], the paper's: linear least squares for
//!   the 12 entries of an affine map, `H = (A^T A)^-1 A^T B` (eq. 1) with
//!   the rows of `A` the external points `[x y z 1]` and the rows of `B` the
//!   internal ones. (Solved through an SVD of `A`, which gives the same `H`
//!   as the normal equations when `A` has full column rank, without
//!   squaring its condition number.)
//! - [`CalibrationMethod::Rigid`] and [`CalibrationMethod::RigidScaled`]:
//!   rotation and translation (and one scale) by Umeyama's closed form
//!   (Kabsch with the reflection guard; Umeyama 1991, eq. 40-42).
//!
//! # Which one to use
//!
//! Prefer **rigid**. Both frames are metric and right-handed, so the true
//! map is a rotation and a translation: 6 parameters instead of 12, the
//! result is orthonormal by construction (inverting and composing it stays
//! exact), and it needs fewer, less well spread pairs for the same
//! accuracy. Use **rigid with scale** when one side is known to be off by a
//! uniform factor (a motion-capture volume calibrated in the wrong unit or
//! with a wand length error). The **affine** fit absorbs scale and shear
//! errors (a miscalibrated capture volume, a kinematic model error that is
//! roughly linear over the arm's reach), but with few or poorly spread
//! pairs it fits the noise: its extra 6 parameters bend the map so the
//! residuals look smaller than the error at new points. Compare
//! [`Residuals::rms_m`] of both on held-out pairs before choosing affine.
//!
//! Pure: no IPC; [`read_pairs_csv_file`] reads one file.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::frames::{Affine, Point, Rigid, RobotExternal, RobotInternal};
use crate::lfd::demo::{csv_line, csv_reason, record_line};

/// Largest pairs file accepted, bytes.
pub const MAX_PAIRS_FILE_BYTES: u64 = 16 * 1024 * 1024;

/// Most pairs accepted (a calibration needs tens; 100,000 fit in well
/// under a second).
pub const MAX_PAIRS: usize = 100_000;

/// One hand position seen both ways.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPair {
    /// Measured by the motion capture, robot external frame, m.
    pub external: Point<RobotExternal>,
    /// From forward kinematics, robot internal (base) frame, m.
    pub internal: Point<RobotInternal>,
}

impl PointPair {
    /// A pair from raw coordinates, m.
    pub fn new(external_m: [f64; 3], internal_m: [f64; 3]) -> Self {
        Self {
            external: Point::new(Vector3::from(external_m)),
            internal: Point::new(Vector3::from(internal_m)),
        }
    }
}

/// Which estimate (see the module docs for which to prefer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationMethod {
    /// Rotation and translation (Kabsch / Umeyama without scale).
    #[default]
    Rigid,
    /// Rotation, translation and one uniform scale (Umeyama).
    RigidScaled,
    /// The paper's eq. 1: 12 affine entries by linear least squares.
    Affine,
}

/// Calibration settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// The estimate.
    pub method: CalibrationMethod,
    /// Fewest pairs accepted (at least 4).
    pub min_pairs: usize,
    /// The pairs must spread at least this much (RMS distance from their
    /// centroid) along the directions the estimate needs: two for rigid,
    /// three for affine, m.
    pub min_spread_m: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            method: CalibrationMethod::Rigid,
            min_pairs: 4,
            min_spread_m: 1e-3,
        }
    }
}

impl CalibrationConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if self.min_pairs < 4 {
            return Err(CalibrationError::Config(format!(
                "min_pairs = {}: at least 4 pairs are needed",
                self.min_pairs
            )));
        }
        if !(self.min_spread_m.is_finite() && self.min_spread_m > 0.0) {
            return Err(CalibrationError::Config(format!(
                "min_spread_m = {}: must be finite and > 0",
                self.min_spread_m
            )));
        }
        Ok(())
    }
}

/// Why a calibration could not be computed or its pairs read.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A setting is out of range.
    #[error("calibration config: {0}")]
    Config(String),
    /// Too few pairs.
    #[error("{got} point pair(s); the calibration needs at least {min}")]
    TooFewPairs {
        /// Pairs given.
        got: usize,
        /// Pairs needed.
        min: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("pair {index}: a coordinate is not finite")]
    NotFinite {
        /// 0-based pair.
        index: usize,
    },
    /// The points do not span the directions the estimate needs.
    #[error(
        "the {side} points are degenerate ({shape}): spread {spread_m:.3e} m along their \
         narrowest needed direction, less than {min_m:.3e} m; move the hand through all three \
         directions while collecting pairs"
    )]
    Degenerate {
        /// "external" or "internal".
        side: &'static str,
        /// "collinear" or "coplanar".
        shape: &'static str,
        /// RMS spread along that direction, m.
        spread_m: f64,
        /// The configured minimum, m.
        min_m: f64,
    },
    /// The least-squares system could not be solved.
    #[error("least squares failed: {0}")]
    Solve(String),
    /// The pairs file cannot be read.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The header misses or repeats a column, or names an unknown one.
    #[error("{path}:{line}: {reason}")]
    Header {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong.
        reason: String,
    },
    /// A row is malformed.
    #[error("{path}:{line}: {reason}")]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong.
        reason: String,
    },
}

/// How well the transform maps the pairs: `|T external - internal|`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Residuals {
    /// Root mean square, m.
    pub rms_m: f64,
    /// Mean, m.
    pub mean_m: f64,
    /// Largest, m.
    pub max_m: f64,
    /// Index of the largest.
    pub max_index: usize,
    /// Every pair's, m, in input order.
    pub per_pair_m: Vec<f64>,
}

impl Residuals {
    /// The residuals of `transform` on `pairs`.
    pub fn of(transform: &Affine<RobotInternal, RobotExternal>, pairs: &[PointPair]) -> Self {
        let per_pair_m: Vec<f64> = pairs
            .iter()
            .map(|p| (transform.apply(p.external).p_m - p.internal.p_m).norm())
            .collect();
        let n = per_pair_m.len().max(1) as f64;
        let (max_index, max_m) = per_pair_m
            .iter()
            .copied()
            .enumerate()
            .fold((0, 0.0), |b, (i, v)| if v > b.1 { (i, v) } else { b });
        Self {
            rms_m: (per_pair_m.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            mean_m: per_pair_m.iter().sum::<f64>() / n,
            max_m,
            max_index,
            per_pair_m,
        }
    }
}

/// A calibration result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// The estimate used.
    pub method: CalibrationMethod,
    /// `internal_T_external` as a 4x4 homogeneous matrix, row-major (column
    /// vectors: `internal = M external`), m.
    pub matrix_row_major: [[f64; 4]; 4],
    /// The uniform scale (1 for rigid; the cube root of the linear part's
    /// determinant for affine).
    pub scale: f64,
    /// Largest deviation of the linear part / scale from a rotation,
    /// `max |(L/s)^T (L/s) - I|` (0 up to rounding for the rigid estimates).
    pub orthonormality_error: f64,
    /// On the pairs it was fitted to.
    pub residuals: Residuals,
    /// The map itself.
    #[serde(skip)]
    pub transform: Affine<RobotInternal, RobotExternal>,
}

impl Calibration {
    /// The rigid part (rotation and translation) when the method was
    /// [`CalibrationMethod::Rigid`].
    pub fn rigid(&self) -> Option<Rigid<RobotInternal, RobotExternal>> {
        (self.method == CalibrationMethod::Rigid).then(|| {
            Rigid::new(
                Rotation3::from_matrix_unchecked(self.transform.linear),
                self.transform.translation_m,
            )
        })
    }
}

/// Estimates the transform from the robot's external to its internal frame.
pub fn calibrate(
    pairs: &[PointPair],
    cfg: &CalibrationConfig,
) -> Result<Calibration, CalibrationError> {
    cfg.validate()?;
    if pairs.len() < cfg.min_pairs {
        return Err(CalibrationError::TooFewPairs {
            got: pairs.len(),
            min: cfg.min_pairs,
        });
    }
    for (index, p) in pairs.iter().enumerate() {
        if !(p.external.p_m.iter().all(|v| v.is_finite())
            && p.internal.p_m.iter().all(|v| v.is_finite()))
        {
            return Err(CalibrationError::NotFinite { index });
        }
    }
    let ext: Vec<Vector3<f64>> = pairs.iter().map(|p| p.external.p_m).collect();
    let int: Vec<Vector3<f64>> = pairs.iter().map(|p| p.internal.p_m).collect();
    let transform = match cfg.method {
        CalibrationMethod::Affine => {
            check_spread("external", &ext, 3, cfg.min_spread_m)?;
            fit_affine(&ext, &int)?
        }
        CalibrationMethod::Rigid | CalibrationMethod::RigidScaled => {
            check_spread("external", &ext, 2, cfg.min_spread_m)?;
            check_spread("internal", &int, 2, cfg.min_spread_m)?;
            fit_umeyama(&ext, &int, cfg.method == CalibrationMethod::RigidScaled)?
        }
    };
    let det = transform.linear.determinant();
    let scale = det.signum() * det.abs().cbrt();
    let orthonormality_error = if scale != 0.0 {
        let l = transform.linear / scale;
        (l.transpose() * l - Matrix3::identity()).abs().max()
    } else {
        f64::INFINITY
    };
    let m = transform.matrix();
    let mut matrix_row_major = [[0.0; 4]; 4];
    for (r, row) in matrix_row_major.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    Ok(Calibration {
        method: cfg.method,
        matrix_row_major,
        scale,
        orthonormality_error,
        residuals: Residuals::of(&transform, pairs),
        transform,
    })
}

fn centroid(p: &[Vector3<f64>]) -> Vector3<f64> {
    p.iter().sum::<Vector3<f64>>() / p.len().max(1) as f64
}

/// RMS spread of the points along their principal directions, largest
/// first, m.
fn spreads_m(p: &[Vector3<f64>]) -> [f64; 3] {
    let c = centroid(p);
    let mut cov = Matrix3::zeros();
    for q in p {
        let d = q - c;
        cov += d * d.transpose();
    }
    cov /= p.len().max(1) as f64;
    let mut e: Vec<f64> = cov
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    e.sort_by(|a, b| b.total_cmp(a));
    [e[0], e[1], e[2]]
}

fn check_spread(
    side: &'static str,
    p: &[Vector3<f64>],
    directions: usize,
    min_m: f64,
) -> Result<(), CalibrationError> {
    let s = spreads_m(p);
    let spread_m = s[directions - 1];
    if spread_m < min_m {
        return Err(CalibrationError::Degenerate {
            side,
            shape: if s[1] < min_m {
                "collinear"
            } else {
                "coplanar"
            },
            spread_m,
            min_m,
        });
    }
    Ok(())
}

/// Eq. 1: `min |A H - B|` over the 4x3 `H`, `A = [ext 1]`, `B = int`; the
/// homogeneous transform (column vectors) is `H^T` with a last row `0 0 0 1`.
fn fit_affine(
    ext: &[Vector3<f64>],
    int: &[Vector3<f64>],
) -> Result<Affine<RobotInternal, RobotExternal>, CalibrationError> {
    let n = ext.len();
    let a = DMatrix::from_fn(n, 4, |r, c| if c < 3 { ext[r][c] } else { 1.0 });
    let b = DMatrix::from_fn(n, 3, |r, c| int[r][c]);
    let h = a
        .svd(true, true)
        .solve(&b, 1e-14)
        .map_err(|e| CalibrationError::Solve(e.to_string()))?;
    let linear = Matrix3::from_fn(|r, c| h[(c, r)]);
    let translation = Vector3::new(h[(3, 0)], h[(3, 1)], h[(3, 2)]);
    if !(linear.iter().all(|v| v.is_finite()) && translation.iter().all(|v| v.is_finite())) {
        return Err(CalibrationError::Solve("the solution is not finite".into()));
    }
    Ok(Affine::new(linear, translation))
}

/// Umeyama (1991): `int = c R ext + t` minimising the squared residuals.
fn fit_umeyama(
    ext: &[Vector3<f64>],
    int: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Affine<RobotInternal, RobotExternal>, CalibrationError> {
    let n = ext.len() as f64;
    let (mu_e, mu_i) = (centroid(ext), centroid(int));
    let mut sigma = Matrix3::zeros();
    let mut var_e = 0.0;
    for (e, i) in ext.iter().zip(int) {
        let (de, di) = (e - mu_e, i - mu_i);
        sigma += di * de.transpose();
        var_e += de.norm_squared();
    }
    sigma /= n;
    var_e /= n;
    let svd = sigma.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(CalibrationError::Solve("SVD did not converge".into()));
    };
    // Singular values are sorted (largest first): the reflection guard
    // flips the smallest.
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let c = if with_scale {
        if var_e <= 0.0 {
            return Err(CalibrationError::Solve(
                "the external points have no spread".into(),
            ));
        }
        (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / var_e
    } else {
        1.0
    };
    let linear = r * c;
    Ok(Affine::new(linear, mu_i - linear * mu_e))
}

/// The columns of a pairs file (any order; the `_m` suffix may be left
/// out): `ext_x_m, ext_y_m, ext_z_m` (motion capture, robot external
/// frame) and `base_x_m, base_y_m, base_z_m` (forward kinematics, robot
/// internal frame). Other columns are refused.
pub const PAIR_COLUMNS: [&str; 6] = [
    "ext_x_m", "ext_y_m", "ext_z_m", "base_x_m", "base_y_m", "base_z_m",
];

/// Largest coordinate a pairs file may give, m: a position in a robot cell
/// (squares of larger ones overflow the spread and fit arithmetic).
pub const MAX_COORDINATE_M: f64 = 1000.0;

/// Parses a pairs CSV (one header line, `#` comment lines); `origin` names
/// it in errors.
pub fn read_pairs_csv(bytes: &[u8], origin: &Path) -> Result<Vec<PointPair>, CalibrationError> {
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .has_headers(true)
        .from_reader(bytes);
    let headers = reader
        .headers()
        .map_err(|e| CalibrationError::Header {
            path: origin.to_owned(),
            line: csv_line(bytes, &e),
            reason: format!("cannot read the header: {e}"),
        })?
        .clone();
    let header_line = headers.position().map_or(1, |p| record_line(bytes, p));
    let header_err = |reason: String| CalibrationError::Header {
        path: origin.to_owned(),
        line: header_line,
        reason,
    };
    let mut index: [Option<usize>; 6] = [None; 6];
    for (i, name) in headers.iter().enumerate() {
        let k = PAIR_COLUMNS
            .iter()
            .position(|c| *c == name || c.strip_suffix("_m") == Some(name))
            .ok_or_else(|| {
                header_err(format!(
                    "unknown column {name:?}; expected {}",
                    PAIR_COLUMNS.join(",")
                ))
            })?;
        if index[k].replace(i).is_some() {
            return Err(header_err(format!(
                "column {} appears twice",
                PAIR_COLUMNS[k]
            )));
        }
    }
    let mut cols = [0usize; 6];
    for (k, c) in index.iter().enumerate() {
        cols[k] = c.ok_or_else(|| header_err(format!("missing column {}", PAIR_COLUMNS[k])))?;
    }
    let mut pairs = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        let more = reader
            .read_record(&mut record)
            .map_err(|e| CalibrationError::Row {
                path: origin.to_owned(),
                line: csv_line(bytes, &e),
                reason: csv_reason(&e),
            })?;
        if !more {
            break;
        }
        let line = record.position().map_or(0, |p| record_line(bytes, p));
        if pairs.len() == MAX_PAIRS {
            return Err(CalibrationError::Row {
                path: origin.to_owned(),
                line,
                reason: format!("more than {MAX_PAIRS} pairs (the limit)"),
            });
        }
        let mut v = [0.0; 6];
        for (k, &c) in cols.iter().enumerate() {
            let text = record.get(c).unwrap_or("");
            let x: f64 = text.parse().map_err(|_| CalibrationError::Row {
                path: origin.to_owned(),
                line,
                reason: format!("column {}: {text:?} is not a number", &headers[c]),
            })?;
            if !x.is_finite() {
                return Err(CalibrationError::Row {
                    path: origin.to_owned(),
                    line,
                    reason: format!("column {}: {text} is not finite", &headers[c]),
                });
            }
            if x.abs() > MAX_COORDINATE_M {
                return Err(CalibrationError::Row {
                    path: origin.to_owned(),
                    line,
                    reason: format!(
                        "column {}: {text} is beyond {MAX_COORDINATE_M} m (a position in the robot's cell)",
                        &headers[c]
                    ),
                });
            }
            v[k] = x;
        }
        pairs.push(PointPair::new([v[0], v[1], v[2]], [v[3], v[4], v[5]]));
    }
    Ok(pairs)
}

/// Reads and parses a pairs file (at most [`MAX_PAIRS_FILE_BYTES`]).
pub fn read_pairs_csv_file(path: &Path) -> Result<Vec<PointPair>, CalibrationError> {
    let io = |e: std::io::Error| CalibrationError::Io {
        path: path.to_owned(),
        reason: e.to_string(),
    };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_PAIRS_FILE_BYTES {
        return Err(CalibrationError::Io {
            path: path.to_owned(),
            reason: format!("{size} bytes, more than the {MAX_PAIRS_FILE_BYTES}-byte limit"),
        });
    }
    let bytes = std::fs::read(path).map_err(io)?;
    read_pairs_csv(&bytes, path)
}
