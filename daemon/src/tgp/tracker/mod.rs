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
use shm_schemas::CameraFrameHeader;
use thiserror::Error;

use super::camera::{CameraError, PinholeCamera};

mod colour;
mod config;
mod labels;

use colour::ColourTest;
pub use config::{ObstacleClassConfig, TrackerConfig, TrackerConfigError};
use labels::{GridBox, Image, Labels, Region, Run, fetch_lines, find, merge_regions, union};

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

    /// An output with these confirmed tracks and no detections (the
    /// estimator's tests).
    #[cfg(test)]
    pub(crate) fn with_tracks(stamp_ns: u64, tracks: &[TrackEstimate]) -> Self {
        let mut out = Self {
            stamp_ns,
            ..Self::default()
        };
        out.tracks[..tracks.len()].copy_from_slice(tracks);
        out.track_count = tracks.len();
        out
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

#[cfg(test)]
mod tests {
    use super::config::largest_missable_disc_px;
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
