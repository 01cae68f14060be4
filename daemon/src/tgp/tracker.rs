//! Obstacle tracker: colour segmentation, connected components and
//! nearest-neighbour association of coloured cylinders seen by a calibrated
//! camera (paper 002, section 5: "an object tracker ... applies a colour
//! filtering algorithm", there OpenCV; here plain Rust).
//!
//! One call of [`Tracker::process`] per camera frame:
//!
//! 1. **Check** the header against the pixel slice ([`FrameError`]).
//! 2. **Coarse pass**: the colour test (see below) on a grid of samples,
//!    every `coarse_step_u_px`-th pixel of every `coarse_step_v_px`-th row;
//!    the samples that pass are grouped (8-connected on the grid, any class)
//!    and the bounding box of each group, widened by one grid step on every
//!    side, is a *region*. Touching or overlapping regions are merged. Why:
//!    the obstacles cover a few per cent of the image, so testing every
//!    pixel (the tracker's cost before) is mostly spent on the table; the
//!    grid of the default config holds 1/12 of the pixels.
//! 3. **Connected components at full resolution inside the regions**
//!    (4-connected, same class), on pixel runs: each row of a region is
//!    classified and cut into runs of one class; a run joins the runs of
//!    the row above that share a column, through union-find over provisional
//!    labels. The blob statistics (area, sum of u, sum of v, border contact,
//!    first pixel) are accumulated per provisional label and merged into the
//!    roots afterwards. No recursion, no growth: at most
//!    [`TrackerConfig::max_labels`] provisional labels; pixels beyond that
//!    are counted in [`FrameStats::label_overflow_px`].
//!
//!    A region is checked to hold its blobs whole: where a class pixel on
//!    its edge has a pixel of the same class just outside, that side grows
//!    and the regions are labelled again (at most [`GROWTH_ROUNDS`] times).
//!    So every blob that contains a passing sample is measured exactly as a
//!    full-image labelling would measure it (same pixels, same centroid).
//!    No point of the image is farther than half a grid cell's diagonal,
//!    d = sqrt(step_u^2 + step_v^2) / 2, from a sample, so a disc of radius
//!    at least d always contains one; hence the rule
//!    `min_blob_area_px >= pi d^2`.
//!    Thinner blobs may fall between the samples and are then not seen.
//!
//!    The whole image is labelled instead (exhaustive, and bounded in time)
//!    when both steps are 1, when there are more than [`MAX_REGIONS`]
//!    regions, when the regions cover more than half the image, or when they
//!    still grow after [`GROWTH_ROUNDS`] rounds ([`FrameStats::full_frame`]).
//! 4. **Detections**: blobs with `min_blob_area_px <= area <= max_blob_area_px`,
//!    in raster order of their first pixel; the pixel centroid is
//!    back-projected with [`PinholeCamera::pixel_to_plane`] onto the class's
//!    top-face plane z = `table_z_m + height_m`. A top-down camera sees the
//!    top face as a similar copy of the circle, so the centroid of its pixels
//!    is the image of the axis. Blobs touching the image border are reported
//!    (`truncated`) but never associated: a cut disc has a biased centroid.
//! 5. **Association** per class: all (track, detection) pairs whose distance
//!    from the track's prediction (last position + velocity x elapsed time)
//!    is within `gate_m` (`gate_m + max_speed_m_s x elapsed` for a track
//!    that has no velocity yet or has missed frames), sorted by distance,
//!    assigned greedily (global nearest neighbour, not optimal assignment;
//!    with the gate well below the obstacle spacing the two coincide).
//! 6. **Life cycle**: an unassigned detection farther than the gate from
//!    every track of its class starts a tentative track; a track is
//!    confirmed at its `birth_frames`-th consecutive detection; a tentative
//!    track dies at its first miss; a confirmed track survives `loss_frames`
//!    consecutive misses (coasting on its velocity) and is dropped at the
//!    next one.
//!
//! # Colour test
//!
//! Normalised-RGB chromaticity: a pixel (R, G, B) with S = R + G + B is in
//! class k when S >= `min_rgb_sum` and
//! `(R/S - r_k)^2 + (G/S - g_k)^2 <= tol_k^2`, with (r_k, g_k) = (R_k/S_k,
//! G_k/S_k) the chromaticity of the class's reference colour. It is
//! evaluated without division and exactly, in integers:
//! `(R S_k - R_k S)^2 + (G S_k - G_k S)^2 <= tol_k^2 S_k^2 S^2`.
//!
//! Why this and not HSV windows: shading scales the three channels by a
//! common factor, which leaves (R/S, G/S) unchanged, so one window covers the
//! lit and the shaded side of a cylinder; the test is a smooth function of
//! the pixel (no hue wrap-around at red, the paper's obstacle colour, and no
//! hue jumps for greyish pixels); and its noise is easy to bound. Gaussian
//! pixel noise sigma per channel moves the chromaticity by about
//! `sigma * sqrt((1 - r)^2 + 2 r^2) / S` per coordinate: 0.04 for a red
//! (200, 40, 40) at sigma = 10, so a tolerance of 0.15 accepts > 99 % of disc
//! pixels. Dark pixels have unstable chromaticity; `min_rgb_sum` rejects
//! them. Validation refuses a class whose window contains neutral grey
//! (1/3, 1/3) (a grey table would match at any brightness) and classes whose
//! windows overlap (so a pixel passes at most one class).
//!
//! Per pixel the test is one lookup (the idea of CMVision's colour tables,
//! Bruce, Balch and Veloso 2000): the RGB cube is cut into 32^3 cells of
//! 8^3 colours, and [`Tracker::new`] marks each cell "all in class k", "all
//! in no class" or "mixed"; only pixels in mixed cells (near a window's edge
//! or near `min_rgb_sum`) run the arithmetic. A cell is "all in k" when its
//! 8 corners pass k (the window is a convex cone in RGB space) and "all out"
//! when the bounding box of its corners' chromaticities (which holds the
//! chromaticity of every colour of the cell) misses the window; both with a
//! margin, so the table never disagrees with the arithmetic (a unit test
//! checks all 2^24 colours).
//!
//! Frames: positions are in the robot base frame, m; a track's position is
//! the centre of the cylinder's base on the table (like
//! `shm_schemas::ObstacleTruth::base_p_m`), z = `table_z_m`.
//!
//! Pure: no IPC, no OS.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use shm_schemas::CameraFrameHeader;
use thiserror::Error;

use super::camera::{CameraError, PinholeCamera};

/// Most obstacle classes.
pub const MAX_CLASSES: usize = 8;
/// Most tracks (`max_tracks` may be smaller).
pub const MAX_TRACKS: usize = 32;
/// Most detections reported per frame; further blobs are counted in
/// [`FrameStats::detections_dropped`].
pub const MAX_DETECTIONS: usize = 64;
/// Most regions labelled at full resolution; with more, the whole image is
/// labelled.
pub const MAX_REGIONS: usize = 32;
/// Largest `coarse_step_u_px` and `coarse_step_v_px`.
pub const MAX_COARSE_STEP_PX: u32 = 16;
/// Times the regions may grow (a blob reaching past a region's edge) before
/// the whole image is labelled instead.
pub const GROWTH_ROUNDS: usize = 2;

const NO_CLASS: u8 = u8::MAX;
/// Colour-table entry of a cell whose colours do not all give one answer.
const MIXED: u8 = u8::MAX - 1;
/// Colour-table cells: 5 bits per channel.
const CELL_BITS: u32 = 5;
const CELL_SHIFT: u32 = 8 - CELL_BITS;
const TABLE_LEN: usize = 1 << (3 * CELL_BITS);
/// Relative margin of the colour table's cell decisions, far above the
/// rounding of the f64 arithmetic (~1e-16) and far below any colour step.
const TABLE_MARGIN: f64 = 1e-9;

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

fn default_max_speed_m_s() -> f64 {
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
fn largest_missable_disc_px(step_u_px: u32, step_v_px: u32) -> f64 {
    let diagonal2 = (step_u_px as f64).powi(2) + (step_v_px as f64).powi(2);
    core::f64::consts::FRAC_PI_4 * diagonal2
}

fn chromaticity(rgb: [u8; 3]) -> (f64, f64) {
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

/// Why a frame was refused (nothing in the tracker changed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// The header's size, encoding or calibration is invalid.
    #[error("camera header refused: {0:?}")]
    Camera(CameraError),
    /// The image is larger than the configured maximum.
    #[error("image {width_px}x{height_px} exceeds the configured maximum")]
    TooLarge {
        /// Header width, px.
        width_px: u32,
        /// Header height, px.
        height_px: u32,
    },
    /// The pixel slice is shorter than `(height - 1) * stride + width * 3`.
    #[error("pixel slice of {got} bytes, the header needs {needed}")]
    ShortSlice {
        /// Bytes the header describes.
        needed: u64,
        /// Bytes given.
        got: u64,
    },
    /// `stamp_ns` did not increase.
    #[error("frame stamp {stamp_ns} ns is not after the last one, {last_ns} ns")]
    StaleStamp {
        /// This frame's stamp.
        stamp_ns: u64,
        /// The previous accepted frame's stamp.
        last_ns: u64,
    },
}

impl From<CameraError> for FrameError {
    fn from(e: CameraError) -> Self {
        Self::Camera(e)
    }
}

/// One colour blob accepted by the area filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Class index into [`TrackerConfig::classes`].
    pub class_id: u8,
    /// Pixel centroid, px (column).
    pub u_px: f64,
    /// Pixel centroid, px (row).
    pub v_px: f64,
    /// Blob area, px.
    pub area_px: u32,
    /// Cylinder base centre, base frame, m (z = table).
    pub base_p_m: Vector3<f64>,
    /// The blob touches the image border: its centroid is biased, so it is
    /// not associated.
    pub truncated: bool,
}

impl Default for Detection {
    fn default() -> Self {
        Self {
            class_id: NO_CLASS,
            u_px: 0.0,
            v_px: 0.0,
            area_px: 0,
            base_p_m: Vector3::zeros(),
            truncated: false,
        }
    }
}

/// One confirmed track: what the Kalman stage consumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackEstimate {
    /// Track id, unique over the tracker's life (never reused).
    pub id: u32,
    /// Class index into [`TrackerConfig::classes`].
    pub class_id: u8,
    /// The associated detection's position this frame (base frame, m), or
    /// `None` when the track was not seen.
    pub measured_base_p_m: Option<Vector3<f64>>,
    /// The measurement if seen, else the last measurement moved on by the
    /// velocity to this frame's stamp, base frame, m.
    pub base_p_m: Vector3<f64>,
    /// Exponentially smoothed velocity from successive measurements, m/s.
    pub base_v_m_s: Vector3<f64>,
    /// Frames since the last measurement (0 = seen now).
    pub frames_since_seen: u32,
    /// Stamp of the last measurement, ns.
    pub last_seen_ns: u64,
}

impl Default for TrackEstimate {
    fn default() -> Self {
        Self {
            id: 0,
            class_id: NO_CLASS,
            measured_base_p_m: None,
            base_p_m: Vector3::zeros(),
            base_v_m_s: Vector3::zeros(),
            frames_since_seen: 0,
            last_seen_ns: 0,
        }
    }
}

/// Counters of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Pixels labelled at full resolution (inside the regions, or the whole
    /// image) that passed some class's colour test.
    pub classified_px: u32,
    /// Regions labelled at full resolution (1 when the whole image was).
    pub regions: u32,
    /// Pixels labelled at full resolution.
    pub region_px: u32,
    /// The whole image was labelled (see the module docs for when).
    pub full_frame: bool,
    /// Provisional labels used.
    pub labels_used: u32,
    /// Class pixels left unlabelled because `max_labels` ran out.
    pub label_overflow_px: u32,
    /// Blobs outside the area window (among those labelled).
    pub blobs_rejected_area: u32,
    /// Blobs beyond [`MAX_DETECTIONS`] or whose ray misses the plane.
    pub detections_dropped: u32,
    /// New tracks not started because all slots were taken.
    pub births_dropped: u32,
}

/// Result of one [`Tracker::process`] call; fixed capacity, reused.
#[derive(Debug, Clone)]
pub struct TrackerOutput {
    /// The frame's stamp, ns.
    pub stamp_ns: u64,
    /// Counters.
    pub stats: FrameStats,
    detections: [Detection; MAX_DETECTIONS],
    detection_count: usize,
    tracks: [TrackEstimate; MAX_TRACKS],
    track_count: usize,
}

impl Default for TrackerOutput {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            stats: FrameStats::default(),
            detections: [Detection::default(); MAX_DETECTIONS],
            detection_count: 0,
            tracks: [TrackEstimate::default(); MAX_TRACKS],
            track_count: 0,
        }
    }
}

impl TrackerOutput {
    /// This frame's detections (truncated ones included).
    pub fn detections(&self) -> &[Detection] {
        &self.detections[..self.detection_count]
    }

    /// Confirmed tracks, in slot order.
    pub fn tracks(&self) -> &[TrackEstimate] {
        &self.tracks[..self.track_count]
    }

    /// The confirmed track with this id.
    pub fn track(&self, id: u32) -> Option<&TrackEstimate> {
        self.tracks().iter().find(|t| t.id == id)
    }
}

/// One class in the integer form of the colour test.
#[derive(Debug, Clone, Copy)]
struct ClassParams {
    /// Reference colour's R, G and S = R + G + B.
    ref_r: i64,
    ref_g: i64,
    ref_s: i64,
    /// S_k^2 and tol^2 S_k^2.
    ref_s2: f64,
    tol2_ref_s2: f64,
    /// Reference chromaticity (R_k/S_k, G_k/S_k) and tolerance, for the table.
    chroma_r: f64,
    chroma_g: f64,
    tol: f64,
}

impl ClassParams {
    const UNUSED: Self = Self {
        ref_r: 0,
        ref_g: 0,
        ref_s: 1,
        ref_s2: 1.0,
        tol2_ref_s2: 0.0,
        chroma_r: 0.0,
        chroma_g: 0.0,
        tol: 0.0,
    };

    /// `(R S_k - R_k S)^2 + (G S_k - G_k S)^2`, exact: both terms are at most
    /// 765 * 255 in magnitude, so the sum is below 2^37 and an f64 holds it.
    #[inline]
    fn deviation(&self, r: i64, g: i64, s: i64) -> f64 {
        let dr = r * self.ref_s - self.ref_r * s;
        let dg = g * self.ref_s - self.ref_g * s;
        (dr * dr + dg * dg) as f64
    }
}

/// The colour test of the module docs: a table per cell of the RGB cube,
/// and the arithmetic for the cells that are mixed.
#[derive(Clone)]
struct ColourTest {
    classes: [ClassParams; MAX_CLASSES],
    class_count: usize,
    min_rgb_sum: i64,
    /// Per cell: a class id, `NO_CLASS`, or `MIXED`.
    table: Box<[u8; TABLE_LEN]>,
}

impl core::fmt::Debug for ColourTest {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mixed = self.table.iter().filter(|&&c| c == MIXED).count();
        f.debug_struct("ColourTest")
            .field("classes", &&self.classes[..self.class_count])
            .field("min_rgb_sum", &self.min_rgb_sum)
            .field("mixed_cells", &mixed)
            .finish()
    }
}

impl ColourTest {
    /// Builds the table (32,768 cells x 8 corners x classes: about a
    /// millisecond; set-up only).
    fn new(config: &TrackerConfig) -> Self {
        let mut classes = [ClassParams::UNUSED; MAX_CLASSES];
        for (p, c) in classes.iter_mut().zip(&config.classes) {
            let [r, g, b] = c.rgb.map(i64::from);
            let s = r + g + b;
            let (chroma_r, chroma_g) = chromaticity(c.rgb);
            *p = ClassParams {
                ref_r: r,
                ref_g: g,
                ref_s: s,
                ref_s2: (s * s) as f64,
                tol2_ref_s2: c.chroma_tolerance * c.chroma_tolerance * (s * s) as f64,
                chroma_r,
                chroma_g,
                tol: c.chroma_tolerance,
            };
        }
        let mut test = Self {
            classes,
            class_count: config.classes.len(),
            min_rgb_sum: config.min_rgb_sum as i64,
            table: Box::new([MIXED; TABLE_LEN]),
        };
        for cell in 0..TABLE_LEN {
            test.table[cell] = test.cell_answer(cell);
        }
        test
    }

    /// The class of a pixel.
    ///
    /// # Real-time
    /// No allocation.
    #[inline]
    fn classify(&self, r: u8, g: u8, b: u8) -> u8 {
        let cell = ((r as usize >> CELL_SHIFT) << (2 * CELL_BITS))
            | ((g as usize >> CELL_SHIFT) << CELL_BITS)
            | (b as usize >> CELL_SHIFT);
        // The mask only proves the index in range to the compiler.
        let c = self.table[cell & (TABLE_LEN - 1)];
        if c == MIXED { self.exact(r, g, b) } else { c }
    }

    /// The arithmetic test: the nearest class whose window holds the pixel
    /// (windows do not overlap, so there is at most one).
    ///
    /// # Real-time
    /// No allocation.
    #[inline(never)]
    fn exact(&self, r: u8, g: u8, b: u8) -> u8 {
        let (r, g) = (r as i64, g as i64);
        let s = r + g + b as i64;
        if s < self.min_rgb_sum {
            return NO_CLASS;
        }
        let s2 = (s * s) as f64;
        let mut best = NO_CLASS;
        let mut best_d = f64::MAX;
        for (k, c) in self.classes[..self.class_count].iter().enumerate() {
            let d = c.deviation(r, g, s);
            if d <= c.tol2_ref_s2 * s2 && d / c.ref_s2 < best_d {
                best_d = d / c.ref_s2;
                best = k as u8;
            }
        }
        best
    }

    /// The table entry of one cell: `NO_CLASS` or class k when every colour
    /// of the cell gives that answer, else `MIXED`.
    fn cell_answer(&self, cell: usize) -> u8 {
        let size = 1i64 << CELL_SHIFT;
        let lo = [
            (cell >> (2 * CELL_BITS)) as i64,
            ((cell >> CELL_BITS) & ((1 << CELL_BITS) - 1)) as i64,
            (cell & ((1 << CELL_BITS) - 1)) as i64,
        ]
        .map(|i| i * size);
        let hi = lo.map(|v| v + size - 1);
        if hi.iter().sum::<i64>() < self.min_rgb_sum {
            return NO_CLASS;
        }
        if lo.iter().sum::<i64>() < self.min_rgb_sum {
            return MIXED;
        }
        let classes = &self.classes[..self.class_count];
        // Chromaticity box of the corners; which classes hold all corners.
        let (mut r0, mut r1, mut g0, mut g1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        let mut holds_corners = [true; MAX_CLASSES];
        for corner in 0..8 {
            let pick = |axis: usize| {
                if corner & (1 << axis) == 0 {
                    lo[axis]
                } else {
                    hi[axis]
                }
            };
            let (r, g, b) = (pick(0), pick(1), pick(2));
            let s = r + g + b;
            let (cr, cg) = (r as f64 / s as f64, g as f64 / s as f64);
            r0 = r0.min(cr);
            r1 = r1.max(cr);
            g0 = g0.min(cg);
            g1 = g1.max(cg);
            for (k, c) in classes.iter().enumerate() {
                if c.deviation(r, g, s) > c.tol2_ref_s2 * (s * s) as f64 * (1.0 - TABLE_MARGIN) {
                    holds_corners[k] = false;
                }
            }
        }
        // The one class whose window may meet the cell, if any.
        let mut near = NO_CLASS;
        for (k, c) in classes.iter().enumerate() {
            let dr = (r0 - c.chroma_r).max(c.chroma_r - r1).max(0.0);
            let dg = (g0 - c.chroma_g).max(c.chroma_g - g1).max(0.0);
            let clear = (dr * dr + dg * dg).sqrt() > c.tol * (1.0 + TABLE_MARGIN) + 1e-12;
            if !clear {
                if near != NO_CLASS {
                    return MIXED;
                }
                near = k as u8;
            }
        }
        if near == NO_CLASS || holds_corners[near as usize] {
            near
        } else {
            MIXED
        }
    }
}

/// A pixel rectangle examined at full resolution, inclusive bounds, px.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Region {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    // A blob reaches past this side: found by the labelling, applied by
    // `Tracker::grow_regions`.
    grow_top: bool,
    grow_bottom: bool,
    grow_left: bool,
    grow_right: bool,
}

impl Region {
    fn whole(w: usize, h: usize) -> Self {
        Self {
            u1: w - 1,
            v1: h - 1,
            ..Self::default()
        }
    }

    /// The pixels of a group of coarse samples and one step around them.
    fn around(b: &GridBox, step_u: usize, step_v: usize, w: usize, h: usize) -> Self {
        Self {
            u0: (b.u0 as usize * step_u).saturating_sub(step_u),
            u1: (b.u1 as usize * step_u + step_u).min(w - 1),
            v0: (b.v0 as usize * step_v).saturating_sub(step_v),
            v1: (b.v1 as usize * step_v + step_v).min(h - 1),
            ..Self::default()
        }
    }

    fn area_px(&self) -> usize {
        (self.u1 - self.u0 + 1) * (self.v1 - self.v0 + 1)
    }

    /// Overlapping or side by side (a blob could cross from one to the other).
    fn touches(&self, o: &Self) -> bool {
        self.u0 <= o.u1 + 1 && o.u0 <= self.u1 + 1 && self.v0 <= o.v1 + 1 && o.v0 <= self.v1 + 1
    }

    fn union(&self, o: &Self) -> Self {
        Self {
            u0: self.u0.min(o.u0),
            u1: self.u1.max(o.u1),
            v0: self.v0.min(o.v0),
            v1: self.v1.max(o.v1),
            ..Self::default()
        }
    }
}

/// Merges touching regions until none touch (at most [`MAX_REGIONS`]
/// merges of O(regions^2) checks).
fn merge_regions(regions: &mut [Region; MAX_REGIONS], count: &mut usize) {
    'restart: loop {
        for i in 0..*count {
            for j in i + 1..*count {
                if regions[i].touches(&regions[j]) {
                    regions[i] = regions[i].union(&regions[j]);
                    regions[j] = regions[*count - 1];
                    *count -= 1;
                    continue 'restart;
                }
            }
        }
        return;
    }
}

/// Bounding box of a group of coarse samples, in sample-grid units.
#[derive(Debug, Clone, Copy, Default)]
struct GridBox {
    u0: u16,
    u1: u16,
    v0: u16,
    v1: u16,
}

impl GridBox {
    fn at(gu: usize, gv: usize) -> Self {
        // Grid coordinates are below 8192 (the largest image side).
        let (u, v) = (gu as u16, gv as u16);
        Self {
            u0: u,
            u1: u,
            v0: v,
            v1: v,
        }
    }

    fn include(&mut self, o: &Self) {
        self.u0 = self.u0.min(o.u0);
        self.u1 = self.u1.max(o.u1);
        self.v0 = self.v0.min(o.v0);
        self.v1 = self.v1.max(o.v1);
    }
}

/// A run of one class in one row of a region, inclusive columns, px.
#[derive(Debug, Clone, Copy, Default)]
struct Run {
    u0: u32,
    u1: u32,
    class: u8,
    /// Provisional label, 0 = none (`max_labels` ran out).
    label: u32,
}

/// Provisional labels of the full-resolution labelling and their blob
/// statistics (index 0 unused = no label).
#[derive(Debug, Clone)]
struct Labels {
    parent: Vec<u32>,
    class: Vec<u8>,
    area: Vec<u32>,
    sum_u: Vec<u64>,
    sum_v: Vec<u64>,
    border: Vec<bool>,
    /// Raster index v * width + u of the first pixel.
    first_px: Vec<u32>,
}

impl Labels {
    fn new(max_labels: usize) -> Self {
        let n = max_labels + 1;
        Self {
            parent: vec![0; n],
            class: vec![NO_CLASS; n],
            area: vec![0; n],
            sum_u: vec![0; n],
            sum_v: vec![0; n],
            border: vec![false; n],
            first_px: vec![0; n],
        }
    }

    fn start(&mut self, l: u32, class: u8, first_px: u32) {
        let i = l as usize;
        self.parent[i] = l;
        self.class[i] = class;
        self.area[i] = 0;
        self.sum_u[i] = 0;
        self.sum_v[i] = 0;
        self.border[i] = false;
        self.first_px[i] = first_px;
    }

    fn add_run(&mut self, l: u32, u0: usize, u1: usize, v: usize, border: bool) {
        let i = l as usize;
        let len = (u1 - u0 + 1) as u64;
        self.area[i] += len as u32;
        // u0 + ... + u1; one of the two factors is even.
        self.sum_u[i] += (u0 + u1) as u64 * len / 2;
        self.sum_v[i] += v as u64 * len;
        self.border[i] |= border;
    }

    /// Moves the statistics of labels 1..=n into their roots.
    fn merge_into_roots(&mut self, n: u32) {
        for l in 1..=n {
            let r = find(&mut self.parent, l);
            if r != l {
                let (l, r) = (l as usize, r as usize);
                self.area[r] += self.area[l];
                self.sum_u[r] += self.sum_u[l];
                self.sum_v[r] += self.sum_v[l];
                self.border[r] |= self.border[l];
                self.first_px[r] = self.first_px[r].min(self.first_px[l]);
                self.area[l] = 0;
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Track {
    active: bool,
    confirmed: bool,
    id: u32,
    class_id: u8,
    hits: u32,
    misses: u32,
    last_p_m: Vector3<f64>,
    last_seen_ns: u64,
    v_m_s: Vector3<f64>,
    has_v: bool,
    predicted_m: Vector3<f64>,
    /// Association gate at this frame, m (wider before a velocity exists).
    gate_m: f64,
}

impl Track {
    fn empty() -> Self {
        Self {
            active: false,
            confirmed: false,
            id: 0,
            class_id: NO_CLASS,
            hits: 0,
            misses: 0,
            last_p_m: Vector3::zeros(),
            last_seen_ns: 0,
            v_m_s: Vector3::zeros(),
            has_v: false,
            predicted_m: Vector3::zeros(),
            gate_m: 0.0,
        }
    }
}

/// Detection and tracking of coloured cylinders; see the module docs.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    colour: ColourTest,
    /// Top-face plane height per class, m.
    plane_z_m: [f64; MAX_CLASSES],
    // Coarse pass: label rows on the sample grid, and union-find and
    // bounding box per provisional label (index 0 unused).
    sample_class: Vec<u8>,
    coarse_prev_row: Vec<u32>,
    coarse_cur_row: Vec<u32>,
    coarse_parent: Vec<u32>,
    coarse_box: Vec<GridBox>,
    regions: [Region; MAX_REGIONS],
    region_count: usize,
    // Full-resolution pass: one row's classes, the runs of two rows.
    class_row: Vec<u8>,
    prev_runs: Vec<Run>,
    cur_runs: Vec<Run>,
    labels: Labels,
    // Root labels of the accepted blobs, sorted into raster order.
    blob_order: Vec<u32>,
    tracks: [Track; MAX_TRACKS],
    // Association scratch: (distance, track slot, detection index).
    pairs: Vec<(f64, u8, u8)>,
    next_id: u32,
    last_stamp_ns: Option<u64>,
}

impl Tracker {
    /// Validates `config`, builds the colour table and preallocates every
    /// buffer.
    pub fn new(config: TrackerConfig) -> Result<Self, TrackerConfigError> {
        config.validate()?;
        let mut plane_z_m = [0.0; MAX_CLASSES];
        for (z, c) in plane_z_m.iter_mut().zip(&config.classes) {
            *z = config.table_z_m + c.height_m;
        }
        let w = config.max_width_px as usize;
        let h = config.max_height_px as usize;
        let (step_u, step_v) = (
            config.coarse_step_u_px as usize,
            config.coarse_step_v_px as usize,
        );
        // A 1 x 1 grid labels the whole image and needs no sample buffers.
        let (grid_w, grid_cells) = if (step_u, step_v) != (1, 1) {
            (w.div_ceil(step_u), w.div_ceil(step_u) * h.div_ceil(step_v))
        } else {
            (0, 0)
        };
        Ok(Self {
            colour: ColourTest::new(&config),
            plane_z_m,
            sample_class: vec![NO_CLASS; grid_cells],
            coarse_prev_row: vec![0; grid_w],
            coarse_cur_row: vec![0; grid_w],
            coarse_parent: vec![0; grid_cells + 1],
            coarse_box: vec![GridBox::default(); grid_cells + 1],
            regions: [Region::default(); MAX_REGIONS],
            region_count: 0,
            class_row: vec![NO_CLASS; w],
            prev_runs: vec![Run::default(); w],
            cur_runs: vec![Run::default(); w],
            labels: Labels::new(config.max_labels),
            blob_order: vec![0; config.max_labels],
            tracks: [Track::empty(); MAX_TRACKS],
            pairs: vec![(0.0, 0, 0); MAX_TRACKS * MAX_DETECTIONS],
            next_id: 1,
            last_stamp_ns: None,
            config,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Forgets all tracks and the last stamp (ids keep counting).
    pub fn reset(&mut self) {
        self.tracks = [Track::empty(); MAX_TRACKS];
        self.last_stamp_ns = None;
    }

    /// The class a pixel belongs to, or `None`; the colour test of the
    /// module docs.
    ///
    /// # Real-time
    /// No allocation.
    pub fn classify(&self, rgb: [u8; 3]) -> Option<u8> {
        let c = self.colour.classify(rgb[0], rgb[1], rgb[2]);
        (c != NO_CLASS).then_some(c)
    }

    /// Processes one RGB8 frame: detection, association, track update; the
    /// result is written to `out` (cleared first). A refused frame leaves the
    /// tracker unchanged and `out` untouched.
    ///
    /// # Real-time
    /// No allocation, no lock, no syscall. Typically O(pixels / stride^2 +
    /// pixels of the regions); at worst (the whole image labelled after
    /// every growth round) a few times O(pixels); plus O(tracks x
    /// detections x log) for the association.
    pub fn process(
        &mut self,
        header: &CameraFrameHeader,
        pixels: &[u8],
        out: &mut TrackerOutput,
    ) -> Result<(), FrameError> {
        let cam = PinholeCamera::from_header(header)?;
        if header.width_px > self.config.max_width_px
            || header.height_px > self.config.max_height_px
        {
            return Err(FrameError::TooLarge {
                width_px: header.width_px,
                height_px: header.height_px,
            });
        }
        let w = header.width_px as usize;
        let h = header.height_px as usize;
        let stride = header.stride_bytes as usize;
        let needed = (h as u64 - 1) * stride as u64 + w as u64 * 3;
        if (pixels.len() as u64) < needed {
            return Err(FrameError::ShortSlice {
                needed,
                got: pixels.len() as u64,
            });
        }
        if let Some(last_ns) = self.last_stamp_ns
            && header.stamp_ns <= last_ns
        {
            return Err(FrameError::StaleStamp {
                stamp_ns: header.stamp_ns,
                last_ns,
            });
        }
        self.last_stamp_ns = Some(header.stamp_ns);

        out.stamp_ns = header.stamp_ns;
        out.stats = FrameStats::default();
        out.detection_count = 0;
        out.track_count = 0;

        let image = Image {
            pixels,
            w,
            h,
            stride,
        };
        let n_labels = self.find_blobs(&image, &mut out.stats);
        self.collect_detections(&cam, n_labels, out);
        self.associate(header.stamp_ns, out);
        Ok(())
    }

    /// Steps 2 and 3 of the module docs; returns the number of provisional
    /// labels (1..=n), merged into their roots.
    fn find_blobs(&mut self, image: &Image, stats: &mut FrameStats) -> u32 {
        let (step_u, step_v) = (self.config.coarse_step_u_px, self.config.coarse_step_v_px);
        let mut labelled = None;
        if (step_u, step_v) != (1, 1) && self.coarse_regions(image) {
            for round in 0..=GROWTH_ROUNDS {
                merge_regions(&mut self.regions, &mut self.region_count);
                let area: usize = self.regions[..self.region_count]
                    .iter()
                    .map(Region::area_px)
                    .sum();
                if 2 * area > image.w * image.h {
                    break;
                }
                let n = self.label_regions(image, stats);
                // The growth doubles each round: few rounds even for long blobs.
                let margin_px = (step_u.max(step_v) as usize) << (round + 1);
                if !self.grow_regions(margin_px, image) {
                    labelled = Some(n);
                    break;
                }
            }
        }
        let n = match labelled {
            Some(n) => n,
            None => {
                self.regions[0] = Region::whole(image.w, image.h);
                self.region_count = 1;
                stats.full_frame = true;
                self.label_regions(image, stats)
            }
        };
        self.labels.merge_into_roots(n);
        n
    }

    /// The coarse pass: colour test on the sample grid, 8-connected groups
    /// of passing samples (any class), one region per group. False when
    /// there are more than [`MAX_REGIONS`] groups.
    fn coarse_regions(&mut self, image: &Image) -> bool {
        let step_u = self.config.coarse_step_u_px as usize;
        let step_v = self.config.coarse_step_v_px as usize;
        let grid_w = image.w.div_ceil(step_u);
        let grid_h = image.h.div_ceil(step_v);
        let colour = &self.colour;
        let sample_class = &mut self.sample_class;
        let parent = &mut self.coarse_parent;
        let boxes = &mut self.coarse_box;
        let mut prev = &mut self.coarse_prev_row;
        let mut cur = &mut self.coarse_cur_row;
        // Pass 1, the colour test on every sample, the rows fetched first.
        for gv in 0..grid_h {
            fetch_lines(image.row(gv * step_v, 0, image.w - 1));
        }
        for gv in 0..grid_h {
            let row = image.row(gv * step_v, 0, image.w - 1);
            let classes = &mut sample_class[gv * grid_w..(gv + 1) * grid_w];
            let mut cells = row.chunks_exact(3 * step_u);
            for (c, p) in classes.iter_mut().zip(&mut cells) {
                *c = colour.classify(p[0], p[1], p[2]);
            }
            // A last, narrower cell when the width is not a multiple of the step.
            if let [r, g, b, ..] = *cells.remainder() {
                classes[grid_w - 1] = colour.classify(r, g, b);
            }
        }
        // Pass 2, 8-connected groups of passing samples (any class).
        let mut n: u32 = 0;
        for gv in 0..grid_h {
            let classes = &sample_class[gv * grid_w..(gv + 1) * grid_w];
            // Most rows have no hit: one vectorised test instead of a branch per sample.
            if classes.iter().all(|&c| c == NO_CLASS) {
                cur[..grid_w].fill(0);
                core::mem::swap(&mut prev, &mut cur);
                continue;
            }
            let mut left = 0;
            for (gu, &c) in classes.iter().enumerate() {
                if c == NO_CLASS {
                    cur[gu] = 0;
                    left = 0;
                    continue;
                }
                let mut lab = left;
                if gv > 0 {
                    let above = &prev[gu.saturating_sub(1)..=(gu + 1).min(grid_w - 1)];
                    for &a in above {
                        if a == 0 {
                            continue;
                        }
                        if lab == 0 {
                            lab = a;
                        } else if lab != a {
                            union(parent, lab, a);
                        }
                    }
                }
                let here = GridBox::at(gu, gv);
                if lab == 0 {
                    // At most one label per sample: the buffers cannot run out.
                    n += 1;
                    lab = n;
                    parent[n as usize] = n;
                    boxes[n as usize] = here;
                } else {
                    boxes[lab as usize].include(&here);
                }
                cur[gu] = lab;
                left = lab;
            }
            core::mem::swap(&mut prev, &mut cur);
        }
        for l in 1..=n {
            let r = find(parent, l);
            if r != l {
                let b = boxes[l as usize];
                boxes[r as usize].include(&b);
            }
        }
        self.region_count = 0;
        for l in 1..=n as usize {
            if parent[l] as usize != l {
                continue;
            }
            if self.region_count == MAX_REGIONS {
                return false;
            }
            self.regions[self.region_count] =
                Region::around(&boxes[l], step_u, step_v, image.w, image.h);
            self.region_count += 1;
        }
        true
    }

    /// Full-resolution labelling of every region; returns the number of
    /// provisional labels.
    fn label_regions(&mut self, image: &Image, stats: &mut FrameStats) -> u32 {
        stats.classified_px = 0;
        stats.label_overflow_px = 0;
        stats.regions = 0;
        stats.region_px = 0;
        // Fetch the regions' rows first (see `fetch_lines`).
        for r in &self.regions[..self.region_count] {
            for v in r.v0..=r.v1 {
                fetch_lines(image.row(v, r.u0, r.u1));
            }
        }
        let mut n = 0;
        for i in 0..self.region_count {
            n = self.label_region(i, n, image, stats);
        }
        stats.labels_used = n;
        n
    }

    /// Connected components of one region on pixel runs, continuing the
    /// provisional labels after `n`; flags the sides a blob reaches past.
    fn label_region(
        &mut self,
        index: usize,
        mut n: u32,
        image: &Image,
        stats: &mut FrameStats,
    ) -> u32 {
        let max_labels = self.config.max_labels as u32;
        let colour = &self.colour;
        let labels = &mut self.labels;
        let region = &mut self.regions[index];
        region.grow_top = false;
        region.grow_bottom = false;
        region.grow_left = false;
        region.grow_right = false;
        let Region { u0, u1, v0, v1, .. } = *region;
        let width = u1 - u0 + 1;
        let class_row = &mut self.class_row[..width];
        let mut prev_runs = &mut self.prev_runs;
        let mut cur_runs = &mut self.cur_runs;
        let mut n_prev = 0;
        let class_at = |u: usize, v: usize| {
            let p = image.row(v, u, u);
            colour.classify(p[0], p[1], p[2])
        };
        for v in v0..=v1 {
            let row = image.row(v, u0, u1);
            for (c, p) in class_row.iter_mut().zip(row.chunks_exact(3)) {
                *c = colour.classify(p[0], p[1], p[2]);
            }
            let border_row = v == 0 || v + 1 == image.h;
            let mut n_cur = 0;
            let mut first_above = 0;
            let mut k = 0;
            while k < width {
                let c = class_row[k];
                if c == NO_CLASS {
                    k += 1;
                    continue;
                }
                let start = k;
                while k < width && class_row[k] == c {
                    k += 1;
                }
                let (run_u0, run_u1) = (u0 + start, u0 + k - 1);
                let len = (k - start) as u32;
                stats.classified_px += len;
                // Join the runs of the row above that share a column.
                while first_above < n_prev && (prev_runs[first_above].u1 as usize) < run_u0 {
                    first_above += 1;
                }
                let mut label = 0;
                for above in &prev_runs[first_above..n_prev] {
                    if above.u0 as usize > run_u1 {
                        break;
                    }
                    if above.class != c || above.label == 0 {
                        continue;
                    }
                    if label == 0 {
                        label = above.label;
                    } else if label != above.label {
                        union(&mut labels.parent, label, above.label);
                    }
                }
                if label == 0 && n < max_labels {
                    n += 1;
                    label = n;
                    labels.start(n, c, (v * image.w + run_u0) as u32);
                }
                if label == 0 {
                    stats.label_overflow_px += len;
                } else {
                    let border = border_row || run_u0 == 0 || run_u1 + 1 == image.w;
                    labels.add_run(label, run_u0, run_u1, v, border);
                }
                // The blob goes on past the region where the pixel just
                // outside an edge pixel has the same class.
                if v == v0 && v0 > 0 && !region.grow_top {
                    region.grow_top = (run_u0..=run_u1).any(|u| class_at(u, v0 - 1) == c);
                }
                if v == v1 && v1 + 1 < image.h && !region.grow_bottom {
                    region.grow_bottom = (run_u0..=run_u1).any(|u| class_at(u, v1 + 1) == c);
                }
                if run_u0 == u0 && u0 > 0 && !region.grow_left {
                    region.grow_left = class_at(u0 - 1, v) == c;
                }
                if run_u1 == u1 && u1 + 1 < image.w && !region.grow_right {
                    region.grow_right = class_at(u1 + 1, v) == c;
                }
                cur_runs[n_cur] = Run {
                    u0: run_u0 as u32,
                    u1: run_u1 as u32,
                    class: c,
                    label,
                };
                n_cur += 1;
            }
            core::mem::swap(&mut prev_runs, &mut cur_runs);
            n_prev = n_cur;
        }
        stats.regions += 1;
        stats.region_px += (width * (v1 - v0 + 1)) as u32;
        n
    }

    /// Moves the flagged sides of the regions out by `margin_px`; true if
    /// any moved.
    fn grow_regions(&mut self, margin_px: usize, image: &Image) -> bool {
        let mut grew = false;
        for r in &mut self.regions[..self.region_count] {
            if r.grow_top {
                r.v0 = r.v0.saturating_sub(margin_px);
            }
            if r.grow_bottom {
                r.v1 = (r.v1 + margin_px).min(image.h - 1);
            }
            if r.grow_left {
                r.u0 = r.u0.saturating_sub(margin_px);
            }
            if r.grow_right {
                r.u1 = (r.u1 + margin_px).min(image.w - 1);
            }
            grew |= r.grow_top || r.grow_bottom || r.grow_left || r.grow_right;
        }
        grew
    }

    fn collect_detections(&mut self, cam: &PinholeCamera, n: u32, out: &mut TrackerOutput) {
        let mut accepted = 0;
        for l in 1..=n as usize {
            if self.labels.parent[l] as usize != l {
                continue;
            }
            let area = self.labels.area[l];
            if area < self.config.min_blob_area_px || area > self.config.max_blob_area_px {
                out.stats.blobs_rejected_area += 1;
                continue;
            }
            self.blob_order[accepted] = l as u32;
            accepted += 1;
        }
        // Raster order of the first pixel, as one labelling of the whole
        // image would give (regions are labelled one after the other).
        let order = &mut self.blob_order[..accepted];
        order.sort_unstable_by_key(|&l| self.labels.first_px[l as usize]);
        for &l in order.iter() {
            let l = l as usize;
            if out.detection_count >= MAX_DETECTIONS {
                out.stats.detections_dropped += 1;
                continue;
            }
            let area = self.labels.area[l];
            let class = self.labels.class[l];
            let u = self.labels.sum_u[l] as f64 / area as f64;
            let v = self.labels.sum_v[l] as f64 / area as f64;
            let Some(p) = cam.pixel_to_plane(u, v, self.plane_z_m[class as usize]) else {
                out.stats.detections_dropped += 1;
                continue;
            };
            out.detections[out.detection_count] = Detection {
                class_id: class,
                u_px: u,
                v_px: v,
                area_px: area,
                base_p_m: Vector3::new(p.x, p.y, self.config.table_z_m),
                truncated: self.labels.border[l],
            };
            out.detection_count += 1;
        }
    }

    fn associate(&mut self, stamp_ns: u64, out: &mut TrackerOutput) {
        let slots = self.config.max_tracks;
        // Predictions at this frame's stamp, and each track's gate: a track
        // without a velocity, or one that has missed frames (hidden by
        // another obstacle, whose edge then biased its last centroids and
        // velocity), may have moved at up to `max_speed_m_s` since it was
        // seen. With the plain gate, the column came back out of the gate
        // of its drifted prediction and was born again under a new id while
        // the old track coasted on: two tracks of one column, one of them
        // unmeasured for `loss_frames`.
        for t in self.tracks[..slots].iter_mut().filter(|t| t.active) {
            let dt = stamp_ns.saturating_sub(t.last_seen_ns) as f64 * 1e-9;
            t.predicted_m = t.last_p_m + t.v_m_s * dt;
            t.gate_m = if t.has_v && t.misses == 0 {
                self.config.gate_m
            } else {
                self.config.gate_m + self.config.max_speed_m_s * dt
            };
        }
        // Candidate pairs within the gate, same class, untruncated.
        let mut np = 0;
        for (i, t) in self.tracks[..slots].iter().enumerate() {
            if !t.active {
                continue;
            }
            for (j, d) in out.detections[..out.detection_count].iter().enumerate() {
                if d.truncated || d.class_id != t.class_id {
                    continue;
                }
                let dist = planar_distance(&t.predicted_m, &d.base_p_m);
                if dist <= t.gate_m {
                    self.pairs[np] = (dist, i as u8, j as u8);
                    np += 1;
                }
            }
        }
        let pairs = &mut self.pairs[..np];
        pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut track_taken = [false; MAX_TRACKS];
        let mut det_taken = [false; MAX_DETECTIONS];
        let alpha = self.config.velocity_alpha;
        for &(_, i, j) in pairs.iter() {
            let (i, j) = (i as usize, j as usize);
            if track_taken[i] || det_taken[j] {
                continue;
            }
            track_taken[i] = true;
            det_taken[j] = true;
            let t = &mut self.tracks[i];
            let p = out.detections[j].base_p_m;
            let dt = stamp_ns.saturating_sub(t.last_seen_ns) as f64 * 1e-9;
            if dt > 0.0 {
                let raw = (p - t.last_p_m) / dt;
                t.v_m_s = if t.has_v {
                    t.v_m_s + (raw - t.v_m_s) * alpha
                } else {
                    raw
                };
                t.has_v = true;
            }
            t.last_p_m = p;
            t.last_seen_ns = stamp_ns;
            t.predicted_m = p;
            t.misses = 0;
            t.hits = t.hits.saturating_add(1);
            if t.hits >= self.config.birth_frames {
                t.confirmed = true;
            }
        }
        // Misses.
        for (i, t) in self.tracks[..slots].iter_mut().enumerate() {
            if t.active && !track_taken[i] {
                t.misses += 1;
                t.hits = 0;
                if !t.confirmed || t.misses > self.config.loss_frames {
                    *t = Track::empty();
                }
            }
        }
        // Births: unassigned detections away from every track of the class
        // (a fragment of a tracked blob must not start a duplicate).
        for (d, &taken) in out.detections[..out.detection_count].iter().zip(&det_taken) {
            if taken || d.truncated {
                continue;
            }
            let near = self.tracks[..slots].iter().any(|t| {
                t.active
                    && t.class_id == d.class_id
                    && planar_distance(&t.predicted_m, &d.base_p_m) <= t.gate_m
            });
            if near {
                continue;
            }
            let Some(slot) = self.tracks[..slots].iter_mut().find(|t| !t.active) else {
                out.stats.births_dropped += 1;
                continue;
            };
            *slot = Track {
                active: true,
                confirmed: self.config.birth_frames <= 1,
                id: self.next_id,
                class_id: d.class_id,
                hits: 1,
                misses: 0,
                last_p_m: d.base_p_m,
                last_seen_ns: stamp_ns,
                v_m_s: Vector3::zeros(),
                has_v: false,
                predicted_m: d.base_p_m,
                gate_m: self.config.gate_m,
            };
            self.next_id = self.next_id.wrapping_add(1).max(1);
        }
        // Output confirmed tracks.
        for t in self.tracks[..slots]
            .iter()
            .filter(|t| t.active && t.confirmed)
        {
            out.tracks[out.track_count] = TrackEstimate {
                id: t.id,
                class_id: t.class_id,
                measured_base_p_m: (t.misses == 0).then_some(t.last_p_m),
                base_p_m: t.predicted_m,
                base_v_m_s: t.v_m_s,
                frames_since_seen: t.misses,
                last_seen_ns: t.last_seen_ns,
            };
            out.track_count += 1;
        }
    }
}

fn planar_distance(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// One frame's pixels as `process` checked them.
struct Image<'a> {
    pixels: &'a [u8],
    w: usize,
    h: usize,
    /// Bytes per row.
    stride: usize,
}

impl Image<'_> {
    /// Pixels `u0..=u1` of row `v`, RGB8.
    #[inline]
    fn row(&self, v: usize, u0: usize, u1: usize) -> &[u8] {
        let start = v * self.stride;
        &self.pixels[start + u0 * 3..start + (u1 + 1) * 3]
    }
}

/// Reads one byte of each 64-byte cache line of `bytes`, in a loop so tight
/// that the CPU has all of them in flight at once. On a frame not yet in
/// cache this halves the coarse pass: the colour test's own loop runs too
/// many instructions between two new lines to look that far ahead, so it
/// would wait for the lines one by one. Nothing is computed; `black_box`
/// only keeps the compiler from dropping the loads (if it did anyway, only
/// speed would suffer).
///
/// # Real-time
/// No allocation.
#[inline]
fn fetch_lines(bytes: &[u8]) {
    let mut x = 0u8;
    for &b in bytes.iter().step_by(64) {
        x ^= b;
    }
    if let Some(&last) = bytes.last() {
        x ^= last;
    }
    core::hint::black_box(x);
}

/// Root of `x`, halving the path on the way.
fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        let gp = parent[p as usize];
        parent[x as usize] = gp;
        x = gp;
    }
    x
}

/// Joins the sets of `a` and `b`; the smaller root becomes the root.
fn union(parent: &mut [u32], a: u32, b: u32) {
    let ra = find(parent, a);
    let rb = find(parent, b);
    if ra < rb {
        parent[rb as usize] = ra;
    } else if rb < ra {
        parent[ra as usize] = rb;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn red() -> ObstacleClassConfig {
        ObstacleClassConfig {
            name: "red".into(),
            rgb: [200, 40, 40],
            chroma_tolerance: 0.15,
            radius_m: 0.04,
            height_m: 0.1,
        }
    }

    fn blue() -> ObstacleClassConfig {
        ObstacleClassConfig {
            name: "blue".into(),
            rgb: [40, 70, 200],
            chroma_tolerance: 0.12,
            radius_m: 0.03,
            height_m: 0.15,
        }
    }

    /// Blobs down to 2 px, so every pixel is labelled (a 1 x 1 grid).
    fn config() -> TrackerConfig {
        let mut c = TrackerConfig::with_classes(vec![red(), blue()]);
        c.min_blob_area_px = 2;
        c.coarse_step_u_px = 1;
        c.coarse_step_v_px = 1;
        c.birth_frames = 1;
        c
    }

    /// The coarse pass on a `step` x `step` grid, with the smallest blob it
    /// allows.
    fn coarse_config(step: u32) -> TrackerConfig {
        let mut c = config();
        c.coarse_step_u_px = step;
        c.coarse_step_v_px = step;
        c.min_blob_area_px = largest_missable_disc_px(step, step).ceil() as u32;
        c
    }

    #[test]
    fn default_config_is_valid() {
        config().validate().unwrap();
        Tracker::new(config()).unwrap();
    }

    #[test]
    fn config_errors_name_the_field() {
        let field_of = |c: TrackerConfig| match c.validate() {
            Err(TrackerConfigError::Field { field, .. }) => field,
            Err(TrackerConfigError::Class { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let mut c = config();
        c.gate_m = f64::NAN;
        assert_eq!(field_of(c), "gate_m");
        let mut c = config();
        c.max_blob_area_px = 1;
        assert_eq!(field_of(c), "max_blob_area_px");
        let mut c = config();
        c.birth_frames = 0;
        assert_eq!(field_of(c), "birth_frames");
        let mut c = config();
        c.max_tracks = MAX_TRACKS + 1;
        assert_eq!(field_of(c), "max_tracks");
        let mut c = config();
        c.velocity_alpha = 0.0;
        assert_eq!(field_of(c), "velocity_alpha");
        let mut c = config();
        c.max_labels = 0;
        assert_eq!(field_of(c), "max_labels");
        for step in [0, MAX_COARSE_STEP_PX + 1] {
            let mut c = config();
            c.coarse_step_u_px = step;
            assert_eq!(field_of(c), "coarse_step_u_px");
            let mut c = config();
            c.coarse_step_v_px = step;
            assert_eq!(field_of(c), "coarse_step_v_px");
        }
        // Steps 3 and 4 need blobs of at least pi / 4 * 25 = 19.6 px.
        let mut c = config();
        c.coarse_step_u_px = 3;
        c.coarse_step_v_px = 4;
        c.min_blob_area_px = 19;
        assert_eq!(field_of(c.clone()), "coarse_step_v_px");
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains("min_blob_area_px"), "{msg}");
        c.min_blob_area_px = 20;
        c.validate().unwrap();
        let mut c = config();
        c.classes[1].radius_m = -1.0;
        assert_eq!(field_of(c.clone()), "radius_m");
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains("classes[1].radius_m"), "{msg}");
        let mut c = config();
        c.classes[0].rgb = [120, 120, 110];
        assert_eq!(field_of(c), "chroma_tolerance");
        let mut c = config();
        c.classes[1].name = "red".into();
        assert_eq!(field_of(c), "name");
        let mut c = config();
        c.classes[1].rgb = [190, 45, 45];
        assert_eq!(
            c.validate(),
            Err(TrackerConfigError::ClassesOverlap { a: 0, b: 1 })
        );
        let c = TrackerConfig::with_classes(vec![]);
        assert_eq!(c.validate(), Err(TrackerConfigError::ClassCount(0)));
    }

    #[test]
    fn colour_test_ignores_shading_and_rejects_grey_and_dark() {
        let t = Tracker::new(config()).unwrap();
        assert_eq!(t.classify([200, 40, 40]), Some(0));
        // Shaded to 40 %: same chromaticity.
        assert_eq!(t.classify([80, 16, 16]), Some(0));
        assert_eq!(t.classify([40, 70, 200]), Some(1));
        assert_eq!(t.classify([20, 35, 100]), Some(1));
        // Grey table at any brightness, and too dark to judge.
        for g in [60u8, 120, 200, 255] {
            assert_eq!(t.classify([g, g, g.saturating_sub(10)]), None);
        }
        assert_eq!(t.classify([40, 8, 8]), None);
    }

    #[test]
    fn colour_table_agrees_with_the_arithmetic_for_every_colour() {
        // The test classes, and the task config's (wider windows, darker
        // colours).
        let mut task = config();
        task.classes[0].rgb = [210, 30, 30];
        task.classes[1].rgb = [30, 60, 210];
        task.classes[1].chroma_tolerance = 0.15;
        for c in [config(), task] {
            let t = ColourTest::new(&c);
            let mut mixed_hits = 0u32;
            for r in 0..=255u8 {
                for g in 0..=255u8 {
                    for b in 0..=255u8 {
                        let exact = t.exact(r, g, b);
                        assert_eq!(t.classify(r, g, b), exact, "{:?}", [r, g, b]);
                        mixed_hits += u32::from(t.table[cell_of(r, g, b)] == MIXED);
                    }
                }
            }
            // The table decides most colours without the arithmetic.
            assert!(mixed_hits < (1 << 24) / 10, "{mixed_hits}");
        }
    }

    fn cell_of(r: u8, g: u8, b: u8) -> usize {
        ((r as usize >> CELL_SHIFT) << (2 * CELL_BITS))
            | ((g as usize >> CELL_SHIFT) << CELL_BITS)
            | (b as usize >> CELL_SHIFT)
    }

    fn frame(w: u32, h: u32, stamp_ns: u64) -> (CameraFrameHeader, Vec<u8>) {
        let cam = PinholeCamera::top_down(w, h, 60f64.to_radians(), 0.5, 0.0, 1.5);
        let mut hd = CameraFrameHeader::default();
        cam.fill_header(&mut hd);
        hd.stamp_ns = stamp_ns;
        (hd, vec![128; (w * h * 3) as usize])
    }

    fn paint(px: &mut [u8], w: u32, u: u32, v: u32, rgb: [u8; 3]) {
        let i = ((v * w + u) * 3) as usize;
        px[i..i + 3].copy_from_slice(&rgb);
    }

    #[test]
    fn u_shaped_blob_is_one_component_and_separate_blobs_are_two() {
        // Every pixel, and the coarse pass (whose samples miss both arms).
        for c in [config(), coarse_config(2)] {
            u_shaped_blob_case(c);
        }
    }

    fn u_shaped_blob_case(c: TrackerConfig) {
        let mut t = Tracker::new(c).unwrap();
        let (hd, mut px) = frame(20, 12, 1);
        // A "U": two columns joined only at the bottom, so the raster pass
        // sees two labels first and merges them later.
        for v in 2..8 {
            paint(&mut px, 20, 3, v, [200, 40, 40]);
            paint(&mut px, 20, 7, v, [200, 40, 40]);
        }
        for u in 3..=7 {
            paint(&mut px, 20, u, 8, [200, 40, 40]);
        }
        // A blue square touching the red one: a different component.
        for v in 2..5 {
            for u in 8..11 {
                paint(&mut px, 20, u, v, [40, 70, 200]);
            }
        }
        // A separate red square.
        for v in 3..6 {
            for u in 14..17 {
                paint(&mut px, 20, u, v, [200, 40, 40]);
            }
        }
        let mut out = TrackerOutput::default();
        t.process(&hd, &px, &mut out).unwrap();
        let d = out.detections();
        assert_eq!(d.len(), 3, "{d:?}");
        let u_blob = d.iter().find(|d| d.area_px == 17).unwrap();
        assert_eq!(u_blob.class_id, 0);
        let mean_u = (6.0 * 3.0 + 6.0 * 7.0 + 25.0) / 17.0;
        let mean_v = (2.0 * (2..8).sum::<u32>() as f64 + 5.0 * 8.0) / 17.0;
        assert!((u_blob.u_px - mean_u).abs() < 1e-12);
        assert!((u_blob.v_px - mean_v).abs() < 1e-12);
        assert!(d.iter().any(|d| d.class_id == 1 && d.area_px == 9));
        assert!(d.iter().any(|d| d.class_id == 0 && d.area_px == 9));
    }

    #[test]
    fn label_overflow_is_counted_not_fatal() {
        let mut c = config();
        c.max_labels = 2;
        let mut t = Tracker::new(c).unwrap();
        let (hd, mut px) = frame(20, 12, 1);
        for u in [2, 6, 10, 14] {
            paint(&mut px, 20, u, 5, [200, 40, 40]);
        }
        let mut out = TrackerOutput::default();
        t.process(&hd, &px, &mut out).unwrap();
        assert_eq!(out.stats.labels_used, 2);
        assert_eq!(out.stats.label_overflow_px, 2);
        // Through the coarse pass: the same pixels on samples.
        let mut c = coarse_config(2);
        c.max_labels = 2;
        let mut t = Tracker::new(c).unwrap();
        let (hd, mut px) = frame(20, 12, 1);
        for u in [2, 6, 10, 14] {
            paint(&mut px, 20, u, 4, [200, 40, 40]);
        }
        t.process(&hd, &px, &mut out).unwrap();
        assert!(!out.stats.full_frame);
        assert_eq!(out.stats.labels_used, 2);
        assert_eq!(out.stats.label_overflow_px, 2);
    }

    /// Detections of one frame with every pixel labelled and through the
    /// coarse pass at `stride`; the frame stats of the latter.
    fn both_ways(
        w: u32,
        h: u32,
        px: &[u8],
        stride: u32,
    ) -> (Vec<Detection>, Vec<Detection>, FrameStats) {
        let (hd, _) = frame(w, h, 1);
        let mut exhaustive = config();
        exhaustive.min_blob_area_px = largest_missable_disc_px(stride, stride).ceil() as u32;
        let mut out = TrackerOutput::default();
        Tracker::new(exhaustive)
            .unwrap()
            .process(&hd, px, &mut out)
            .unwrap();
        let all = out.detections().to_vec();
        Tracker::new(coarse_config(stride))
            .unwrap()
            .process(&hd, px, &mut out)
            .unwrap();
        (all, out.detections().to_vec(), out.stats)
    }

    #[test]
    fn regions_grow_until_they_hold_their_blobs() {
        // A 5x5 square with a 1-px tail along an odd row: no sample lies on
        // the tail, so the region around the square must grow along it.
        let (w, h) = (60, 20);
        for (tail_end, full_frame) in [(14, false), (55, true)] {
            let (_, mut px) = frame(w, h, 1);
            for v in 6..11 {
                for u in 6..11 {
                    paint(&mut px, w, u, v, [200, 40, 40]);
                }
            }
            for u in 11..=tail_end {
                paint(&mut px, w, u, 7, [200, 40, 40]);
            }
            let (all, coarse, stats) = both_ways(w, h, &px, 2);
            assert_eq!(all.len(), 1);
            assert_eq!(all[0].area_px, 25 + tail_end - 10);
            assert_eq!(coarse, all, "tail to {tail_end}");
            // A short tail: one growth; a long one: more than GROWTH_ROUNDS,
            // so the whole image is labelled.
            assert_eq!(stats.full_frame, full_frame, "tail to {tail_end}");
        }
    }

    #[test]
    fn blobs_meeting_across_regions_and_many_regions_give_the_same_detections() {
        let (w, h) = (120, 60);
        // Two squares joined by a 1-px bridge on an odd row, a blue square
        // touching one of them, and far away a disc at the border.
        let (_, mut px) = frame(w, h, 1);
        let fill = |px: &mut [u8], us: core::ops::Range<u32>, vs: core::ops::Range<u32>, rgb| {
            for v in vs {
                for u in us.clone() {
                    paint(px, w, u, v, rgb);
                }
            }
        };
        fill(&mut px, 10..16, 10..16, [200, 40, 40]);
        fill(&mut px, 30..36, 10..16, [200, 40, 40]);
        fill(&mut px, 16..30, 13..14, [200, 40, 40]);
        fill(&mut px, 16..22, 16..22, [40, 70, 200]);
        fill(&mut px, 110..120, 40..50, [200, 40, 40]);
        let (all, coarse, stats) = both_ways(w, h, &px, 2);
        assert_eq!(all.len(), 3, "{all:?}");
        assert_eq!(coarse, all);
        assert!(!stats.full_frame);
        assert!(all.iter().any(|d| d.truncated));
        // More groups than MAX_REGIONS: the whole image, same result.
        let (_, mut px) = frame(w, h, 1);
        for k in 0..40 {
            let (u, v) = (2 + (k % 20) * 6, 4 + (k / 20) * 30);
            fill(&mut px, u..u + 3, v..v + 3, [40, 70, 200]);
        }
        let (all, coarse, stats) = both_ways(w, h, &px, 2);
        assert_eq!(all.len(), 40);
        assert_eq!(coarse, all);
        assert!(stats.full_frame);
    }

    #[test]
    fn bad_frames_are_refused() {
        let mut t = Tracker::new(config()).unwrap();
        let mut out = TrackerOutput::default();
        let (hd, px) = frame(20, 12, 10);
        assert_eq!(
            t.process(&hd, &px[..px.len() - 1], &mut out),
            Err(FrameError::ShortSlice {
                needed: 720,
                got: 719
            })
        );
        let mut bad = hd;
        bad.stride_bytes = 30;
        assert_eq!(
            t.process(&bad, &px, &mut out),
            Err(FrameError::Camera(CameraError::BadEncoding))
        );
        let (big, big_px) = frame(641, 10, 10);
        assert!(matches!(
            t.process(&big, &big_px, &mut out),
            Err(FrameError::TooLarge { .. })
        ));
        t.process(&hd, &px, &mut out).unwrap();
        assert_eq!(
            t.process(&hd, &px, &mut out),
            Err(FrameError::StaleStamp {
                stamp_ns: 10,
                last_ns: 10
            })
        );
    }
}
