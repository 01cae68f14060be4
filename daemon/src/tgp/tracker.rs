//! Obstacle tracker: colour segmentation, connected components and
//! nearest-neighbour association of coloured cylinders seen by a calibrated
//! camera (paper 002, section 5: "an object tracker ... applies a colour
//! filtering algorithm", there OpenCV; here plain Rust).
//!
//! One call of [`Tracker::process`] per camera frame:
//!
//! 1. **Check** the header against the pixel slice ([`FrameError`]).
//! 2. **Colour test** per pixel (see below): each pixel gets at most one
//!    class, the nearest whose window contains it.
//! 3. **Connected components** (4-connected, same class): a single raster
//!    pass with union-find over provisional labels; the blob statistics
//!    (area, sum of u, sum of v, border contact) are accumulated per
//!    provisional label during the pass and merged into the roots afterwards,
//!    so only two label rows are kept, not a label image. No recursion, no
//!    growth: at most [`TrackerConfig::max_labels`] provisional labels; pixels
//!    beyond that are counted in [`FrameStats::label_overflow_px`].
//! 4. **Detections**: blobs with `min_blob_area_px <= area <= max_blob_area_px`;
//!    the pixel centroid is back-projected with
//!    [`PinholeCamera::pixel_to_plane`] onto the class's top-face plane
//!    z = `table_z_m + height_m`. A top-down camera sees the top face as a
//!    similar copy of the circle, so the centroid of its pixels is the image
//!    of the axis. Blobs touching the image border are reported
//!    (`truncated`) but never associated: a cut disc has a biased centroid.
//! 5. **Association** per class: all (track, detection) pairs whose distance
//!    from the track's prediction (last position + velocity x elapsed time)
//!    is within `gate_m`, sorted by distance, assigned greedily (global
//!    nearest neighbour, not optimal assignment; with the gate well below the
//!    obstacle spacing the two coincide).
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
//! `(R/S - r_k)^2 + (G/S - g_k)^2 <= tol_k^2`, with (r_k, g_k) the
//! chromaticity of the class's reference colour (evaluated without
//! division, `(R - r_k S)^2 + (G - g_k S)^2 <= tol_k^2 S^2`).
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
//! windows overlap.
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

const NO_CLASS: u8 = u8::MAX;

/// One obstacle class: a coloured upright cylinder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleClassConfig {
    /// Name, for logs and configs.
    pub name: String,
    /// Reference colour of the cylinder, 8-bit R, G, B.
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
}

impl TrackerConfig {
    /// Defaults for everything but the classes: 640x480 images, table at
    /// z = 0, blobs of 20..=20,000 px, a 5 cm gate, birth after 3 frames,
    /// loss after 10 missed frames, 16 tracks.
    pub fn with_classes(classes: Vec<ObstacleClassConfig>) -> Self {
        Self {
            classes,
            table_z_m: 0.0,
            min_rgb_sum: 90,
            min_blob_area_px: 20,
            max_blob_area_px: 20_000,
            gate_m: 0.05,
            birth_frames: 3,
            loss_frames: 10,
            max_tracks: 16,
            max_width_px: 640,
            max_height_px: 480,
            max_labels: 65_536,
            velocity_alpha: 0.3,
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
    /// Pixels that passed some class's colour test.
    pub classified_px: u32,
    /// Provisional labels used.
    pub labels_used: u32,
    /// Class pixels left unlabelled because `max_labels` ran out.
    pub label_overflow_px: u32,
    /// Blobs outside the area window.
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

#[derive(Debug, Clone, Copy)]
struct ClassParams {
    r: f32,
    g: f32,
    tol2: f32,
    plane_z_m: f64,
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
        }
    }
}

/// Detection and tracking of coloured cylinders; see the module docs.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    classes: [ClassParams; MAX_CLASSES],
    class_count: usize,
    prev_row: Vec<u32>,
    cur_row: Vec<u32>,
    // Per provisional label (index 0 unused = background).
    parent: Vec<u32>,
    label_class: Vec<u8>,
    label_area: Vec<u32>,
    label_sum_u: Vec<u64>,
    label_sum_v: Vec<u64>,
    label_border: Vec<bool>,
    tracks: [Track; MAX_TRACKS],
    // Association scratch: (distance, track slot, detection index).
    pairs: Vec<(f64, u8, u8)>,
    next_id: u32,
    last_stamp_ns: Option<u64>,
}

impl Tracker {
    /// Validates `config` and preallocates every buffer.
    pub fn new(config: TrackerConfig) -> Result<Self, TrackerConfigError> {
        config.validate()?;
        let mut classes = [ClassParams {
            r: 0.0,
            g: 0.0,
            tol2: 0.0,
            plane_z_m: 0.0,
        }; MAX_CLASSES];
        for (p, c) in classes.iter_mut().zip(&config.classes) {
            let (r, g) = chromaticity(c.rgb);
            *p = ClassParams {
                r: r as f32,
                g: g as f32,
                tol2: (c.chroma_tolerance * c.chroma_tolerance) as f32,
                plane_z_m: config.table_z_m + c.height_m,
            };
        }
        let w = config.max_width_px as usize;
        let labels = config.max_labels + 1;
        Ok(Self {
            class_count: config.classes.len(),
            classes,
            prev_row: vec![0; w],
            cur_row: vec![0; w],
            parent: vec![0; labels],
            label_class: vec![NO_CLASS; labels],
            label_area: vec![0; labels],
            label_sum_u: vec![0; labels],
            label_sum_v: vec![0; labels],
            label_border: vec![false; labels],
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
        let c = self.classify_px(rgb[0], rgb[1], rgb[2]);
        (c != NO_CLASS).then_some(c)
    }

    #[inline]
    fn classify_px(&self, r: u8, g: u8, b: u8) -> u8 {
        let s = r as u32 + g as u32 + b as u32;
        if s < self.config.min_rgb_sum {
            return NO_CLASS;
        }
        let sf = s as f32;
        let s2 = sf * sf;
        let (rf, gf) = (r as f32, g as f32);
        let mut best = NO_CLASS;
        let mut best_d = f32::MAX;
        for (k, c) in self.classes[..self.class_count].iter().enumerate() {
            let dr = rf - c.r * sf;
            let dg = gf - c.g * sf;
            let d = dr * dr + dg * dg;
            if d <= c.tol2 * s2 && d < best_d {
                best_d = d;
                best = k as u8;
            }
        }
        best
    }

    /// Processes one RGB8 frame: detection, association, track update; the
    /// result is written to `out` (cleared first). A refused frame leaves the
    /// tracker unchanged and `out` untouched.
    ///
    /// # Real-time
    /// No allocation, no lock, no syscall; O(pixels x classes) plus
    /// O(tracks x detections x log) for the association.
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

        let n_labels = self.label_components(pixels, w, h, stride, &mut out.stats);
        self.collect_detections(&cam, n_labels, out);
        self.associate(header.stamp_ns, out);
        Ok(())
    }

    /// Colour test and connected components in one raster pass; returns the
    /// number of provisional labels (1..=n).
    fn label_components(
        &mut self,
        pixels: &[u8],
        w: usize,
        h: usize,
        stride: usize,
        stats: &mut FrameStats,
    ) -> u32 {
        let max_labels = self.config.max_labels as u32;
        let mut n: u32 = 0;
        let mut prev = core::mem::take(&mut self.prev_row);
        let mut cur = core::mem::take(&mut self.cur_row);
        for v in 0..h {
            let row = &pixels[v * stride..v * stride + w * 3];
            let border_row = v == 0 || v + 1 == h;
            let mut left: u32 = 0;
            for (u, px) in row.chunks_exact(3).enumerate() {
                let c = self.classify_px(px[0], px[1], px[2]);
                if c == NO_CLASS {
                    cur[u] = 0;
                    left = 0;
                    continue;
                }
                stats.classified_px += 1;
                let up = if v > 0 { prev[u] } else { 0 };
                let up_ok = up != 0 && self.label_class[up as usize] == c;
                let left_ok = left != 0 && self.label_class[left as usize] == c;
                let lab = match (left_ok, up_ok) {
                    (true, true) => {
                        if left != up {
                            union(&mut self.parent, left, up);
                        }
                        left
                    }
                    (true, false) => left,
                    (false, true) => up,
                    (false, false) => {
                        if n >= max_labels {
                            stats.label_overflow_px += 1;
                            cur[u] = 0;
                            left = 0;
                            continue;
                        }
                        n += 1;
                        let l = n as usize;
                        self.parent[l] = n;
                        self.label_class[l] = c;
                        self.label_area[l] = 0;
                        self.label_sum_u[l] = 0;
                        self.label_sum_v[l] = 0;
                        self.label_border[l] = false;
                        n
                    }
                };
                let l = lab as usize;
                self.label_area[l] += 1;
                self.label_sum_u[l] += u as u64;
                self.label_sum_v[l] += v as u64;
                if border_row || u == 0 || u + 1 == w {
                    self.label_border[l] = true;
                }
                cur[u] = lab;
                left = lab;
            }
            core::mem::swap(&mut prev, &mut cur);
        }
        self.prev_row = prev;
        self.cur_row = cur;
        // Merge the statistics into the roots. Roots are the smallest label
        // of their set, so every root precedes its members.
        for l in 1..=n {
            let r = find(&mut self.parent, l);
            if r != l {
                let (l, r) = (l as usize, r as usize);
                self.label_area[r] += self.label_area[l];
                self.label_sum_u[r] += self.label_sum_u[l];
                self.label_sum_v[r] += self.label_sum_v[l];
                self.label_border[r] |= self.label_border[l];
                self.label_area[l] = 0;
            }
        }
        stats.labels_used = n;
        n
    }

    fn collect_detections(&mut self, cam: &PinholeCamera, n: u32, out: &mut TrackerOutput) {
        for l in 1..=n as usize {
            if self.parent[l] as usize != l {
                continue;
            }
            let area = self.label_area[l];
            if area < self.config.min_blob_area_px || area > self.config.max_blob_area_px {
                out.stats.blobs_rejected_area += 1;
                continue;
            }
            if out.detection_count >= MAX_DETECTIONS {
                out.stats.detections_dropped += 1;
                continue;
            }
            let class = self.label_class[l];
            let u = self.label_sum_u[l] as f64 / area as f64;
            let v = self.label_sum_v[l] as f64 / area as f64;
            let Some(p) = cam.pixel_to_plane(u, v, self.classes[class as usize].plane_z_m) else {
                out.stats.detections_dropped += 1;
                continue;
            };
            out.detections[out.detection_count] = Detection {
                class_id: class,
                u_px: u,
                v_px: v,
                area_px: area,
                base_p_m: Vector3::new(p.x, p.y, self.config.table_z_m),
                truncated: self.label_border[l],
            };
            out.detection_count += 1;
        }
    }

    fn associate(&mut self, stamp_ns: u64, out: &mut TrackerOutput) {
        let gate = self.config.gate_m;
        let slots = self.config.max_tracks;
        // Predictions at this frame's stamp.
        for t in self.tracks[..slots].iter_mut().filter(|t| t.active) {
            let dt = stamp_ns.saturating_sub(t.last_seen_ns) as f64 * 1e-9;
            t.predicted_m = t.last_p_m + t.v_m_s * dt;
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
                if dist <= gate {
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
                    && planar_distance(&t.predicted_m, &d.base_p_m) <= gate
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

    fn config() -> TrackerConfig {
        let mut c = TrackerConfig::with_classes(vec![red(), blue()]);
        c.min_blob_area_px = 2;
        c.birth_frames = 1;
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
        let mut t = Tracker::new(config()).unwrap();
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
