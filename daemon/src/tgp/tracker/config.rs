//! The tracker's configuration: its obstacle classes and the checks a
//! `[tracker]` table must pass.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{MAX_CLASSES, MAX_COARSE_STEP_PX, MAX_TRACKS};

/// One obstacle class: a coloured upright cylinder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleClassConfig {
    /// Name, for logs and configs.
    pub name: String,
    /// Reference colour of the cylinder, 8-bit R, G, B.
    #[serde(deserialize_with = "crate::exact::array")]
    pub rgb: [u8; 3],
    /// Radius of the accepted window in (R/S, G/S) chromaticity, unitless,
    /// in (0, 0.5].
    pub chroma_tolerance: f64,
    /// Cylinder radius, m.
    pub radius_m: f64,
    /// Cylinder height above the table, m (the top face seen by the camera).
    pub height_m: f64,
}

/// Tracker set-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerConfig {
    /// Obstacle classes, 1..=[`MAX_CLASSES`]; the index is the class id.
    pub classes: Vec<ObstacleClassConfig>,
    /// Table surface height in the base frame, m.
    pub table_z_m: f64,
    /// Darkest pixel the colour test accepts: R + G + B, in 1..=765.
    pub min_rgb_sum: u32,
    /// Smallest blob taken as an obstacle, px.
    pub min_blob_area_px: u32,
    /// Largest blob taken as an obstacle, px.
    pub max_blob_area_px: u32,
    /// Coarse pass: distance between two samples of a row, px, in
    /// 1..=[`MAX_COARSE_STEP_PX`].
    pub coarse_step_u_px: u32,
    /// Coarse pass: distance between two sampled rows, px, in
    /// 1..=[`MAX_COARSE_STEP_PX`]. Both steps 1: the whole image is labelled.
    /// Else `min_blob_area_px` must be at least
    /// pi / 4 * (coarse_step_u_px^2 + coarse_step_v_px^2), the area of the
    /// largest disc that can fall between the samples.
    pub coarse_step_v_px: u32,
    /// Association gate: largest distance between a track's prediction and
    /// a detection, m.
    pub gate_m: f64,
    /// Consecutive detections that confirm a track (1 = at once).
    pub birth_frames: u32,
    /// Consecutive misses a confirmed track survives.
    pub loss_frames: u32,
    /// Track capacity, 1..=[`MAX_TRACKS`].
    pub max_tracks: usize,
    /// Largest image accepted, px.
    pub max_width_px: u32,
    /// Largest image accepted, px.
    pub max_height_px: u32,
    /// Provisional connected-component labels per frame.
    pub max_labels: usize,
    /// Weight of a new velocity sample in the exponential smoothing, (0, 1].
    pub velocity_alpha: f64,
    /// Fastest an obstacle may move, m/s, in [0, 10]: a track without a
    /// velocity yet (its first frame) gates at `gate_m + max_speed_m_s * dt`,
    /// so an obstacle crossing more than `gate_m` per frame is still
    /// confirmed (at 2.0 m/s and 30 Hz it moves 67 mm per frame). Default
    /// 2.0, ISO 13855's hand-arm approach speed.
    #[serde(default = "default_max_speed_m_s")]
    pub max_speed_m_s: f64,
}

pub(super) fn default_max_speed_m_s() -> f64 {
    2.0
}

impl TrackerConfig {
    /// Defaults for everything but the classes: 640x480 images, table at
    /// z = 0, blobs of 20..=20,000 px, a coarse pass on every third pixel
    /// of every fourth row (the largest grid that 20 px allows), a 5 cm
    /// gate, birth after 3 frames, loss after 10 missed frames, 16 tracks.
    pub fn with_classes(classes: Vec<ObstacleClassConfig>) -> Self {
        Self {
            classes,
            table_z_m: 0.0,
            min_rgb_sum: 90,
            min_blob_area_px: 20,
            max_blob_area_px: 20_000,
            coarse_step_u_px: 3,
            coarse_step_v_px: 4,
            gate_m: 0.05,
            birth_frames: 3,
            loss_frames: 10,
            max_tracks: 16,
            max_width_px: 640,
            max_height_px: 480,
            max_labels: 65_536,
            velocity_alpha: 0.3,
            max_speed_m_s: default_max_speed_m_s(),
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), TrackerConfigError> {
        let n = self.classes.len();
        if n == 0 || n > MAX_CLASSES {
            return Err(TrackerConfigError::ClassCount(n));
        }
        let field = |field: &'static str, value: f64, reason: &'static str| {
            Err(TrackerConfigError::Field {
                field,
                value,
                reason,
            })
        };
        if !self.table_z_m.is_finite() {
            return field("table_z_m", self.table_z_m, "must be finite");
        }
        if !(1..=765).contains(&self.min_rgb_sum) {
            return field("min_rgb_sum", self.min_rgb_sum as f64, "must be in 1..=765");
        }
        if self.min_blob_area_px == 0 {
            return field("min_blob_area_px", 0.0, "must be at least 1");
        }
        if self.max_blob_area_px < self.min_blob_area_px {
            return field(
                "max_blob_area_px",
                self.max_blob_area_px as f64,
                "must be >= min_blob_area_px",
            );
        }
        for (name, step) in [
            ("coarse_step_u_px", self.coarse_step_u_px),
            ("coarse_step_v_px", self.coarse_step_v_px),
        ] {
            if !(1..=MAX_COARSE_STEP_PX).contains(&step) {
                return field(name, step as f64, "must be in 1..=MAX_COARSE_STEP_PX (16)");
            }
        }
        let (step_u, step_v) = (self.coarse_step_u_px, self.coarse_step_v_px);
        if (step_u, step_v) != (1, 1)
            && (self.min_blob_area_px as f64) < largest_missable_disc_px(step_u, step_v)
        {
            return field(
                "coarse_step_v_px",
                step_v as f64,
                "needs min_blob_area_px >= pi / 4 * (coarse_step_u_px^2 + coarse_step_v_px^2): \
                 a disc of min_blob_area_px could fall between the coarse samples",
            );
        }
        if !(self.gate_m.is_finite() && self.gate_m > 0.0) {
            return field("gate_m", self.gate_m, "must be finite and > 0");
        }
        if self.birth_frames == 0 {
            return field("birth_frames", 0.0, "must be at least 1");
        }
        if self.max_tracks == 0 || self.max_tracks > MAX_TRACKS {
            return field(
                "max_tracks",
                self.max_tracks as f64,
                "must be in 1..=MAX_TRACKS (32)",
            );
        }
        if self.max_width_px == 0 || self.max_width_px > 8192 {
            return field(
                "max_width_px",
                self.max_width_px as f64,
                "must be in 1..=8192",
            );
        }
        if self.max_height_px == 0 || self.max_height_px > 8192 {
            return field(
                "max_height_px",
                self.max_height_px as f64,
                "must be in 1..=8192",
            );
        }
        let pixels = self.max_width_px as usize * self.max_height_px as usize;
        if self.max_labels == 0 || self.max_labels > pixels || self.max_labels >= u32::MAX as usize
        {
            return field(
                "max_labels",
                self.max_labels as f64,
                "must be in 1..=max_width_px * max_height_px",
            );
        }
        if !(self.velocity_alpha.is_finite()
            && self.velocity_alpha > 0.0
            && self.velocity_alpha <= 1.0)
        {
            return field("velocity_alpha", self.velocity_alpha, "must be in (0, 1]");
        }
        if !(self.max_speed_m_s.is_finite() && (0.0..=10.0).contains(&self.max_speed_m_s)) {
            return field("max_speed_m_s", self.max_speed_m_s, "must be in [0, 10]");
        }
        for (index, c) in self.classes.iter().enumerate() {
            let class = |field: &'static str, value: String, reason: &'static str| {
                Err(TrackerConfigError::Class {
                    index,
                    field,
                    value,
                    reason,
                })
            };
            if c.name.is_empty() {
                return class("name", String::new(), "must not be empty");
            }
            if self.classes[..index].iter().any(|o| o.name == c.name) {
                return class("name", c.name.clone(), "duplicates an earlier class");
            }
            if !(c.chroma_tolerance.is_finite()
                && c.chroma_tolerance > 0.0
                && c.chroma_tolerance <= 0.5)
            {
                return class(
                    "chroma_tolerance",
                    c.chroma_tolerance.to_string(),
                    "must be in (0, 0.5]",
                );
            }
            if !(c.radius_m.is_finite() && c.radius_m > 0.0) {
                return class("radius_m", c.radius_m.to_string(), "must be finite and > 0");
            }
            if !(c.height_m.is_finite() && c.height_m >= 0.0) {
                return class(
                    "height_m",
                    c.height_m.to_string(),
                    "must be finite and >= 0",
                );
            }
            let sum: u32 = c.rgb.iter().map(|&v| v as u32).sum();
            if sum < self.min_rgb_sum {
                return class(
                    "rgb",
                    format!("{:?}", c.rgb),
                    "darker than min_rgb_sum: the colour test would reject it",
                );
            }
            let (r, g) = chromaticity(c.rgb);
            let grey = 1.0 / 3.0;
            if ((r - grey).powi(2) + (g - grey).powi(2)).sqrt() <= c.chroma_tolerance {
                return class(
                    "chroma_tolerance",
                    c.chroma_tolerance.to_string(),
                    "window contains neutral grey: a grey table would match",
                );
            }
        }
        for a in 0..n {
            for b in a + 1..n {
                let (ra, ga) = chromaticity(self.classes[a].rgb);
                let (rb, gb) = chromaticity(self.classes[b].rgb);
                let d = ((ra - rb).powi(2) + (ga - gb).powi(2)).sqrt();
                if d <= self.classes[a].chroma_tolerance + self.classes[b].chroma_tolerance {
                    return Err(TrackerConfigError::ClassesOverlap { a, b });
                }
            }
        }
        Ok(())
    }
}

/// Area of the largest disc that can lie between the samples of a coarse
/// pass (its radius is half the diagonal of a grid cell), px.
pub(super) fn largest_missable_disc_px(step_u_px: u32, step_v_px: u32) -> f64 {
    let diagonal2 = (step_u_px as f64).powi(2) + (step_v_px as f64).powi(2);
    core::f64::consts::FRAC_PI_4 * diagonal2
}

pub(super) fn chromaticity(rgb: [u8; 3]) -> (f64, f64) {
    let s = (rgb[0] as f64 + rgb[1] as f64 + rgb[2] as f64).max(1.0);
    (rgb[0] as f64 / s, rgb[1] as f64 / s)
}

/// Why a tracker configuration was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrackerConfigError {
    /// Too few or too many classes.
    #[error("tracker config: `classes` must list 1..=8 classes, got {0}")]
    ClassCount(usize),
    /// A scalar field out of range.
    #[error("tracker config: `{field}` = {value}: {reason}")]
    Field {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// A field of one class out of range.
    #[error("tracker config: `classes[{index}].{field}` = {value}: {reason}")]
    Class {
        /// Class index.
        index: usize,
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: String,
        /// What is required.
        reason: &'static str,
    },
    /// Two classes' colour windows overlap, so a pixel could be both.
    #[error(
        "tracker config: `classes[{a}]` and `classes[{b}]`: chromaticity windows overlap \
         (reference distance <= sum of chroma_tolerance)"
    )]
    ClassesOverlap {
        /// First class index.
        a: usize,
        /// Second class index.
        b: usize,
    },
}
