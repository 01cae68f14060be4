//! `apprentice calibrate pairs.csv`: the motion-capture (robot external)
//! to robot base (internal) transform from paired points (paper 003, eq. 1
//! and the rigid estimates of `apprentice_learner::lift::calibration`),
//! its residuals, which estimate to prefer, and the transform written to
//! the robot's configuration (`config/calibration.toml` by default).
//!
//! Which to prefer is decided on leave-one-out residuals (each pair
//! predicted by the fit to the others): the error at new points, which is
//! what the calibration is for. The more general fit is only recommended
//! when it beats the simpler one there by more than 10 %.
//!
//! The file written is read back by [`CalibrationFile`] (`apprentice demo
//! reach-table --calibration`): this module owns both sides of the format.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use apprentice_learner::lift::calibration::{
    Calibration, CalibrationConfig, CalibrationMethod, PointPair, Residuals, calibrate,
    read_pairs_csv_file,
};
use apprentice_learner::lift::frames::{Rigid, RobotExternal, RobotInternal};
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Deserialize;
use serde_json::json;

use crate::AnyError;

/// Where the calibration is written unless `--out` says otherwise.
pub const DEFAULT_OUT: &str = "config/calibration.toml";

/// Exit code for bad input data (the pairs file, too few or degenerate pairs).
const EXIT_BAD_INPUT: u8 = 2;

/// Options of `apprentice calibrate`.
pub struct CalibrateOptions<'a> {
    /// The pairs CSV.
    pub pairs: &'a Path,
    /// The estimate written.
    pub method: CalibrationMethod,
    /// Where to write it.
    pub out: Option<PathBuf>,
    /// One JSON object on stdout.
    pub json: bool,
}

/// `--method rigid|rigid-scaled|affine`.
pub fn parse_method(s: &str) -> Result<CalibrationMethod, String> {
    match s {
        "rigid" => Ok(CalibrationMethod::Rigid),
        "rigid-scaled" => Ok(CalibrationMethod::RigidScaled),
        "affine" => Ok(CalibrationMethod::Affine),
        _ => Err(format!("{s:?}: expected rigid, rigid-scaled or affine")),
    }
}

fn method_name(m: CalibrationMethod) -> &'static str {
    match m {
        CalibrationMethod::Rigid => "rigid",
        CalibrationMethod::RigidScaled => "rigid-scaled",
        CalibrationMethod::Affine => "affine",
    }
}

const METHODS: [CalibrationMethod; 3] = [
    CalibrationMethod::Rigid,
    CalibrationMethod::RigidScaled,
    CalibrationMethod::Affine,
];

/// Above this many pairs the held-out residuals come from
/// [`HELD_OUT_FOLDS`]-fold cross-validation instead of leave-one-out
/// (whose n fits of n - 1 pairs are O(n^2): 200,000 pairs ran for hours).
pub const LEAVE_ONE_OUT_MAX_PAIRS: usize = 2000;

/// Folds of the cross-validation of large pair sets.
pub const HELD_OUT_FOLDS: usize = 20;

/// Held-out residuals of `method` on `pairs`, m: each pair's residual
/// under the map fitted without it (leave-one-out up to
/// [`LEAVE_ONE_OUT_MAX_PAIRS`] pairs, else without its fold). None when a
/// subset cannot be fitted, e.g. too few pairs left.
fn leave_one_out_m(pairs: &[PointPair], method: CalibrationMethod) -> Option<Residuals> {
    let cfg = CalibrationConfig {
        method,
        ..CalibrationConfig::default()
    };
    let folds = if pairs.len() <= LEAVE_ONE_OUT_MAX_PAIRS {
        pairs.len()
    } else {
        HELD_OUT_FOLDS
    };
    let mut per = vec![0.0; pairs.len()];
    for f in 0..folds {
        let rest: Vec<PointPair> = pairs
            .iter()
            .enumerate()
            .filter(|&(j, _)| j % folds != f)
            .map(|(_, p)| *p)
            .collect();
        let c = calibrate(&rest, &cfg).ok()?;
        for (i, p) in pairs.iter().enumerate().filter(|(i, _)| i % folds == f) {
            per[i] = Residuals::of(&c.transform, std::slice::from_ref(p)).rms_m;
        }
    }
    let n = per.len().max(1) as f64;
    let (max_index, max_m) = per
        .iter()
        .copied()
        .enumerate()
        .fold((0, 0.0), |b, (i, v)| if v > b.1 { (i, v) } else { b });
    Some(Residuals {
        rms_m: (per.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        mean_m: per.iter().sum::<f64>() / n,
        max_m,
        max_index,
        per_pair_m: per,
    })
}

fn calibration_toml(
    c: &Calibration,
    source: &Path,
    pairs: usize,
    loo_rms_m: Option<f64>,
) -> String {
    let m = &c.matrix_row_major;
    let row = |r: usize| {
        format!(
            "[{:.12}, {:.12}, {:.12}, {:.12}]",
            m[r][0], m[r][1], m[r][2], m[r][3]
        )
    };
    format!(
        "# Written by `apprentice calibrate {}` ({pairs} pairs).\n\
         # Motion capture (the robot's external frame, its tracked torso body)\n\
         # to the robot's base (internal) frame: base_p = M ext_p, column\n\
         # vectors, m. Paper 003, eq. 1.\n\
         method = \"{}\"\n\
         pairs = {pairs}\n\
         internal_from_external = [\n  {},\n  {},\n  {},\n  {},\n]\n\
         scale = {:.12}\n\
         \n[residuals]\n\
         # On the fitted pairs, m.\n\
         rms_m = {:.9}\nmean_m = {:.9}\nmax_m = {:.9}\n\
         # Each pair predicted by the fit to the others (the error at new points), m.\n\
         leave_one_out_rms_m = {}\n",
        source.display(),
        method_name(c.method),
        row(0),
        row(1),
        row(2),
        row(3),
        c.scale,
        c.residuals.rms_m,
        c.residuals.mean_m,
        c.residuals.max_m,
        loo_rms_m.map_or("nan".to_string(), |v| format!("{v:.9}")),
    )
}

/// Largest calibration file read, bytes.
pub const MAX_CALIBRATION_FILE_BYTES: u64 = 1024 * 1024;
/// A rigid calibration's rotation may deviate from orthonormal by this
/// much (`max |R^T R - I|`; the file holds 12 decimals).
pub const RIGID_TOLERANCE: f64 = 1e-6;

/// The residual statistics of a calibration file (`[residuals]`), m.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFileResiduals {
    /// RMS on the fitted pairs.
    pub rms_m: f64,
    /// Mean on the fitted pairs.
    pub mean_m: f64,
    /// Largest on the fitted pairs.
    pub max_m: f64,
    /// RMS with each pair predicted by the fit to the others (`nan` when
    /// there were too few pairs).
    pub leave_one_out_rms_m: f64,
}

/// A calibration file as [`run`] writes it (`config/calibration.toml`):
/// `method`, `pairs`, `internal_from_external` (4x4, row-major, column
/// vectors: `base_p = M ext_p`, m), `scale` and `[residuals]`. Only
/// `method` and the matrix are required (a hand-written file may leave the
/// statistics out); unknown keys are refused.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// `rigid`, `rigid-scaled` or `affine`.
    pub method: String,
    /// Pairs it was fitted to.
    pub pairs: Option<usize>,
    /// External (motion capture, torso body) to internal (base), row-major.
    #[serde(deserialize_with = "apprentice_daemon::exact::matrix")]
    pub internal_from_external: [[f64; 4]; 4],
    /// The uniform scale.
    pub scale: Option<f64>,
    /// The residual statistics.
    pub residuals: Option<CalibrationFileResiduals>,
}

/// Why a calibration file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationFileError {
    /// It cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// It is larger than [`MAX_CALIBRATION_FILE_BYTES`].
    #[error(
        "{path}: {size} bytes, more than the {MAX_CALIBRATION_FILE_BYTES}-byte limit for a calibration"
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size, bytes.
        size: u64,
    },
    /// It is not the TOML `apprentice calibrate` writes.
    #[error("{path}: not a calibration file: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The TOML error (line and column).
        message: String,
    },
    /// Its values cannot be the transform asked for.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl CalibrationFile {
    /// Reads and parses a calibration file.
    pub fn read(path: &Path) -> Result<Self, CalibrationFileError> {
        let io = |source| CalibrationFileError::Io {
            path: path.to_owned(),
            source,
        };
        let size = std::fs::metadata(path).map_err(io)?.len();
        if size > MAX_CALIBRATION_FILE_BYTES {
            return Err(CalibrationFileError::TooLarge {
                path: path.to_owned(),
                size,
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        let text = String::from_utf8(bytes).map_err(|_| CalibrationFileError::Parse {
            path: path.to_owned(),
            message: "not UTF-8 text".into(),
        })?;
        Self::parse(&text, path)
    }

    /// Parses calibration TOML; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, CalibrationFileError> {
        let file: Self =
            toml::from_str(text).map_err(|e: toml::de::Error| CalibrationFileError::Parse {
                path: origin.to_owned(),
                message: e.to_string().trim_end().to_owned(),
            })?;
        // The statistics are printed and reported as the calibration's
        // quality: a NaN or negative one is a damaged file, not a figure.
        let mut checks: Vec<(&str, f64, bool)> = Vec::new();
        if let Some(s) = file.scale {
            checks.push(("scale", s, false));
        }
        if let Some(r) = &file.residuals {
            checks.extend([
                ("residuals.rms_m", r.rms_m, false),
                ("residuals.mean_m", r.mean_m, false),
                ("residuals.max_m", r.max_m, false),
                // NaN: too few pairs to leave one out (as written).
                ("residuals.leave_one_out_rms_m", r.leave_one_out_rms_m, true),
            ]);
        }
        for (key, v, nan_ok) in checks {
            let ok = (v.is_finite() && v >= 0.0 && (key != "scale" || v > 0.0))
                || (nan_ok && v.is_nan());
            if !ok {
                return Err(CalibrationFileError::Invalid {
                    path: origin.to_owned(),
                    reason: format!(
                        "`{key}` = {v}: must be a finite number {}",
                        if key == "scale" { "> 0" } else { ">= 0" }
                    ),
                });
            }
        }
        Ok(file)
    }

    /// The transform as a rigid map (rotation and translation), checked:
    /// method `rigid`, every entry finite, the last row `0 0 0 1`, the
    /// rotation orthonormal within [`RIGID_TOLERANCE`] and right-handed.
    /// `origin` names the file in errors.
    pub fn rigid(
        &self,
        origin: &Path,
    ) -> Result<Rigid<RobotInternal, RobotExternal>, CalibrationFileError> {
        let invalid = |reason: String| CalibrationFileError::Invalid {
            path: origin.to_owned(),
            reason,
        };
        let method = parse_method(&self.method).map_err(|e| invalid(format!("method {e}")))?;
        if method != CalibrationMethod::Rigid {
            return Err(invalid(format!(
                "method {:?}: a rigid calibration (rotation and translation) is needed; the \
                 frames are both metric, so recompute it with `apprentice calibrate PAIRS \
                 --method rigid` (the recommended estimate)",
                self.method
            )));
        }
        let m = &self.internal_from_external;
        for (r, row) in m.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(invalid(format!(
                        "internal_from_external[{r}][{c}] = {v} is not finite"
                    )));
                }
            }
        }
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(invalid(format!(
                "internal_from_external's last row is {:?}, not [0, 0, 0, 1]",
                m[3]
            )));
        }
        let r = Matrix3::from_fn(|i, j| m[i][j]);
        let err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if err > RIGID_TOLERANCE {
            return Err(invalid(format!(
                "method \"rigid\" but the rotation part is not orthonormal: max |R^T R - I| = \
                 {err:.2e} (tolerance {RIGID_TOLERANCE:.0e})"
            )));
        }
        let det = r.determinant();
        if det < 0.0 {
            return Err(invalid(format!(
                "the rotation part has determinant {det:.6}: a reflection, not a rotation"
            )));
        }
        Ok(Rigid::new(
            Rotation3::from_matrix_unchecked(r),
            Vector3::new(m[0][3], m[1][3], m[2][3]),
        ))
    }
}

fn input_error(e: &dyn std::fmt::Display, json: bool) -> ExitCode {
    if json {
        println!(
            "{}",
            json!({"error": "bad_input", "message": e.to_string()})
        );
    }
    eprintln!("apprentice: calibrate: {e}");
    ExitCode::from(EXIT_BAD_INPUT)
}

/// `apprentice calibrate`.
pub fn run(o: &CalibrateOptions) -> Result<ExitCode, AnyError> {
    let pairs = match read_pairs_csv_file(o.pairs) {
        Ok(p) => p,
        Err(e) => return Ok(input_error(&e, o.json)),
    };
    let mut fits = Vec::new();
    for method in METHODS {
        let cfg = CalibrationConfig {
            method,
            ..CalibrationConfig::default()
        };
        match calibrate(&pairs, &cfg) {
            Ok(c) => fits.push((c, leave_one_out_m(&pairs, method))),
            // The fit's own errors (too few pairs, degenerate points) are
            // about the file's contents: name it.
            Err(e) if method == o.method => {
                return Ok(input_error(&format!("{}: {e}", o.pairs.display()), o.json));
            }
            // Another estimate's failure (e.g. affine on coplanar points)
            // is reported below as missing, not fatal.
            Err(_) => {}
        }
    }
    // Prefer the simplest estimate unless a more general one predicts new
    // points more than 10 % better.
    let mut recommended: Option<(CalibrationMethod, f64)> = None;
    for (c, loo) in &fits {
        let Some(l) = loo.as_ref().map(|r| r.rms_m) else {
            continue;
        };
        match recommended {
            None => recommended = Some((c.method, l)),
            Some((_, best)) if l < 0.9 * best => recommended = Some((c.method, l)),
            _ => {}
        }
    }
    let chosen = fits
        .iter()
        .find(|(c, _)| c.method == o.method)
        .ok_or("the chosen estimate failed")?;
    let out = o.out.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_OUT));
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let text = calibration_toml(
        &chosen.0,
        o.pairs,
        pairs.len(),
        chosen.1.as_ref().map(|r| r.rms_m),
    );
    std::fs::write(&out, text).map_err(|e| format!("{}: {e}", out.display()))?;
    let why = match recommended {
        Some((CalibrationMethod::Rigid, _)) => {
            "rigid: both frames are metric, so a rotation and a translation (6 parameters) is the true map; the more general fits do not predict new points better".to_string()
        }
        Some((m, _)) => format!(
            "{}: it predicts held-out pairs more than 10 % better than the simpler fits, so the data carry a scale{} error the rigid map cannot absorb",
            method_name(m),
            if m == CalibrationMethod::Affine { " or shear" } else { "" }
        ),
        None => "none could be judged (too few pairs to leave one out)".to_string(),
    };
    if o.json {
        let fits_json: Vec<serde_json::Value> = fits
            .iter()
            .map(|(c, loo)| {
                json!({
                    "method": method_name(c.method),
                    "matrix_row_major": c.matrix_row_major,
                    "scale": c.scale,
                    "orthonormality_error": c.orthonormality_error,
                    "rms_m": c.residuals.rms_m,
                    "mean_m": c.residuals.mean_m,
                    "max_m": c.residuals.max_m,
                    "max_pair": c.residuals.max_index,
                    "leave_one_out_rms_m": loo.as_ref().map(|r| r.rms_m),
                    "leave_one_out_max_m": loo.as_ref().map(|r| r.max_m),
                })
            })
            .collect();
        println!(
            "{}",
            json!({
                "pairs": pairs.len(),
                "method": method_name(o.method),
                "matrix_row_major": chosen.0.matrix_row_major,
                "scale": chosen.0.scale,
                "rms_m": chosen.0.residuals.rms_m,
                "max_m": chosen.0.residuals.max_m,
                "leave_one_out_rms_m": chosen.1.as_ref().map(|r| r.rms_m),
                "recommended": recommended.map(|(m, _)| method_name(m)),
                "recommendation": why,
                "fits": fits_json,
                "out_file": out.display().to_string(),
            })
        );
        return Ok(ExitCode::SUCCESS);
    }
    let c = &chosen.0;
    println!(
        "calibration from {} ({} pairs), method {}: internal (base) = M external (motion capture)",
        o.pairs.display(),
        pairs.len(),
        method_name(c.method)
    );
    for r in &c.matrix_row_major {
        println!(
            "  [{:>10.6} {:>10.6} {:>10.6} {:>10.6}]",
            r[0], r[1], r[2], r[3]
        );
    }
    println!(
        "  scale {:.6}, orthonormality error {:.1e}",
        c.scale, c.orthonormality_error
    );
    println!("residuals (mm)        on the pairs: rms   mean    max (pair) | left out: rms    max");
    for (f, loo) in &fits {
        println!(
            "  {:<13}                {:>6.3} {:>6.3} {:>6.3} ({:>3}) |          {} {}",
            method_name(f.method),
            f.residuals.rms_m * 1e3,
            f.residuals.mean_m * 1e3,
            f.residuals.max_m * 1e3,
            f.residuals.max_index + 1,
            loo.as_ref()
                .map_or("   -  ".into(), |r| format!("{:>6.3}", r.rms_m * 1e3)),
            loo.as_ref()
                .map_or("   -  ".into(), |r| format!("{:>6.3}", r.max_m * 1e3)),
        );
    }
    println!("prefer {why}");
    println!("written to {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// `apprentice calibrate` arguments.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Pairs CSV: ext_x_m,ext_y_m,ext_z_m (motion capture) and
    /// base_x_m,base_y_m,base_z_m (forward kinematics), one pair a line.
    pub pairs: PathBuf,
    /// The estimate written: rigid (preferred), rigid-scaled or affine (eq. 1).
    #[arg(long, value_parser = parse_method, default_value = "rigid")]
    pub method: CalibrationMethod,
    /// Where to write it (default config/calibration.toml).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl CalibrateArgs {
    /// The options of [`run`].
    pub fn options(&self) -> CalibrateOptions<'_> {
        CalibrateOptions {
            pairs: &self.pairs,
            method: self.method,
            out: self.out.clone(),
            json: self.json,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apprentice_learner::lift::calibration::PointPair;

    /// The pair of `e` (external frame) under a known rigid map: a 0.4 rad
    /// turn about z and a translation.
    fn rigid_pair(e: [f64; 3]) -> PointPair {
        let (a, t) = (0.4f64, [0.1, -0.2, 0.3]);
        let b = [
            a.cos() * e[0] - a.sin() * e[1] + t[0],
            a.sin() * e[0] + a.cos() * e[1] + t[1],
            e[2] + t[2],
        ];
        PointPair::new(e, b)
    }

    fn fitted(method: CalibrationMethod) -> Calibration {
        let pairs: Vec<PointPair> = (0..12)
            .map(|i| {
                rigid_pair([
                    0.1 * (i % 3) as f64,
                    0.2 * ((i / 3) % 2) as f64,
                    0.05 * i as f64,
                ])
            })
            .collect();
        calibrate(
            &pairs,
            &CalibrationConfig {
                method,
                ..CalibrationConfig::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn held_out_residuals_of_a_large_set_are_cross_validated_and_exact_for_exact_pairs() {
        // 5000 exact pairs of a rigid map: leave-one-out would be 5000 fits.
        let pairs: Vec<PointPair> = (0..5000)
            .map(|i| {
                rigid_pair([
                    0.001 * (i % 97) as f64,
                    0.002 * (i % 89) as f64,
                    0.0005 * (i % 83) as f64,
                ])
            })
            .collect();
        let r = leave_one_out_m(&pairs, CalibrationMethod::Rigid).unwrap();
        assert_eq!(r.per_pair_m.len(), 5000);
        assert!(r.max_m < 1e-9, "{}", r.max_m);
    }

    #[test]
    fn the_written_file_reads_back_as_the_same_rigid_transform() {
        let c = fitted(CalibrationMethod::Rigid);
        let text = calibration_toml(&c, Path::new("pairs.csv"), 12, Some(1e-3));
        let f = CalibrationFile::parse(&text, Path::new("c.toml")).unwrap();
        assert_eq!(f.method, "rigid");
        assert_eq!(f.pairs, Some(12));
        assert_eq!(f.residuals.unwrap().leave_one_out_rms_m, 1e-3);
        let r = f.rigid(Path::new("c.toml")).unwrap();
        let m = r.matrix();
        for (i, row) in c.matrix_row_major.iter().enumerate() {
            for (j, want) in row.iter().enumerate() {
                assert!((m[(i, j)] - want).abs() < 1e-11, "{i} {j}");
            }
        }
        // Without leave-one-out figures: nan, still a file.
        let text = calibration_toml(&c, Path::new("pairs.csv"), 12, None);
        let f = CalibrationFile::parse(&text, Path::new("c.toml")).unwrap();
        assert!(f.residuals.unwrap().leave_one_out_rms_m.is_nan());
    }

    #[test]
    fn a_nan_or_negative_statistic_is_refused_with_its_key() {
        // Mutation round 4: `residuals.max_m = nan` was read and printed.
        let c = fitted(CalibrationMethod::Rigid);
        let text = calibration_toml(&c, Path::new("pairs.csv"), 12, Some(1e-3));
        let line = text
            .lines()
            .find(|l| l.starts_with("max_m"))
            .unwrap()
            .to_owned();
        for bad in ["nan", "-0.001", "inf"] {
            let damaged = text.replace(&line, &format!("max_m = {bad}"));
            let e = CalibrationFile::parse(&damaged, Path::new("c.toml")).unwrap_err();
            assert!(
                e.to_string().starts_with("c.toml: `residuals.max_m` ="),
                "{bad}: {e}"
            );
        }
        let line = text
            .lines()
            .find(|l| l.starts_with("scale"))
            .unwrap()
            .to_owned();
        let e = CalibrationFile::parse(&text.replace(&line, "scale = 0.0"), Path::new("c.toml"))
            .unwrap_err();
        assert!(e.to_string().contains("`scale` = 0"), "{e}");
    }

    #[test]
    fn bad_non_rigid_and_non_finite_files_are_refused_with_the_reason() {
        let origin = Path::new("c.toml");
        let e = CalibrationFile::parse(
            "method = \"rigid\"\ninternal_from_external = [1, 2]\n",
            origin,
        )
        .unwrap_err();
        assert!(
            e.to_string().starts_with("c.toml: not a calibration file"),
            "{e}"
        );
        let e = CalibrationFile::parse("method = \"rigid\"\nmatrix = 1\n", origin).unwrap_err();
        assert!(e.to_string().contains("matrix"), "{e}");
        let affine = fitted(CalibrationMethod::Affine);
        let text = calibration_toml(&affine, Path::new("p.csv"), 12, None);
        let e = CalibrationFile::parse(&text, origin)
            .unwrap()
            .rigid(origin)
            .unwrap_err();
        assert!(
            e.to_string().contains("\"affine\"") && e.to_string().contains("--method rigid"),
            "{e}"
        );
        let rigid = calibration_toml(
            &fitted(CalibrationMethod::Rigid),
            Path::new("p.csv"),
            12,
            None,
        );
        let mut f = CalibrationFile::parse(&rigid, origin).unwrap();
        f.internal_from_external[1][3] = f64::NAN;
        let e = f.rigid(origin).unwrap_err();
        assert!(e.to_string().contains("[1][3] = NaN is not finite"), "{e}");
        let mut f = CalibrationFile::parse(&rigid, origin).unwrap();
        f.internal_from_external[0][0] *= 1.01;
        assert!(
            f.rigid(origin)
                .unwrap_err()
                .to_string()
                .contains("not orthonormal")
        );
        let mut f2 = CalibrationFile::parse(&rigid, origin).unwrap();
        f2.internal_from_external = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        assert!(
            f2.rigid(origin)
                .unwrap_err()
                .to_string()
                .contains("reflection")
        );
        f2.internal_from_external[3] = [0.0, 0.0, 0.1, 1.0];
        assert!(
            f2.rigid(origin)
                .unwrap_err()
                .to_string()
                .contains("last row")
        );
    }

    // A fuzz target (docs/LIMITS.md): the shipped file mutated must parse
    // or be refused, never panic or hang (rt_tests/tests/fuzz_inputs.rs
    // has the other readers' targets and the allocation cap).
    proptest::proptest! {
        #![proptest_config(apprentice_rt_tests::fuzz::config())]
        #[test]
        fn fuzz_calibration_file(b in apprentice_rt_tests::fuzz::mutated(include_bytes!("../../learner/samples/reach/calibration/calibration.toml").to_vec())) {
            let _case = apprentice_rt_tests::fuzz::Case::start("calibration_file");
            let _ = CalibrationFile::parse(&String::from_utf8_lossy(&b), std::path::Path::new("fuzz.toml"));
        }
    }
}
