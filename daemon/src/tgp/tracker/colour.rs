//! The colour test in integer form: each class's chromaticity window as a
//! lookup table over quantised RGB cells.

use super::config::{TrackerConfig, chromaticity};
use super::{CELL_BITS, CELL_SHIFT, MAX_CLASSES, MIXED, NO_CLASS, TABLE_LEN, TABLE_MARGIN};

/// One class in the integer form of the colour test.
#[derive(Debug, Clone, Copy)]
pub(super) struct ClassParams {
    /// Reference colour's R, G and S = R + G + B.
    pub(super) ref_r: i64,
    pub(super) ref_g: i64,
    pub(super) ref_s: i64,
    /// S_k^2 and tol^2 S_k^2.
    pub(super) ref_s2: f64,
    pub(super) tol2_ref_s2: f64,
    /// Reference chromaticity (R_k/S_k, G_k/S_k) and tolerance, for the table.
    pub(super) chroma_r: f64,
    pub(super) chroma_g: f64,
    pub(super) tol: f64,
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
    pub(super) fn deviation(&self, r: i64, g: i64, s: i64) -> f64 {
        let dr = r * self.ref_s - self.ref_r * s;
        let dg = g * self.ref_s - self.ref_g * s;
        (dr * dr + dg * dg) as f64
    }
}

/// The colour test of the module docs: a table per cell of the RGB cube,
/// and the arithmetic for the cells that are mixed.
#[derive(Clone)]
pub(super) struct ColourTest {
    pub(super) classes: [ClassParams; MAX_CLASSES],
    pub(super) class_count: usize,
    pub(super) min_rgb_sum: i64,
    /// Per cell: a class id, `NO_CLASS`, or `MIXED`.
    pub(super) table: Box<[u8; TABLE_LEN]>,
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
    pub(super) fn new(config: &TrackerConfig) -> Self {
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
    pub(super) fn classify(&self, r: u8, g: u8, b: u8) -> u8 {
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
    pub(super) fn exact(&self, r: u8, g: u8, b: u8) -> u8 {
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
    pub(super) fn cell_answer(&self, cell: usize) -> u8 {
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
