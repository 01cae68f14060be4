//! Connected-component labelling of the classified pixels: the regions of
//! the coarse pass, the full-resolution boxes, runs and their union-find.

use super::{MAX_REGIONS, NO_CLASS};

/// A pixel rectangle examined at full resolution, inclusive bounds, px.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Region {
    pub(super) u0: usize,
    pub(super) u1: usize,
    pub(super) v0: usize,
    pub(super) v1: usize,
    // A blob reaches past this side: found by the labelling, applied by
    // `Tracker::grow_regions`.
    pub(super) grow_top: bool,
    pub(super) grow_bottom: bool,
    pub(super) grow_left: bool,
    pub(super) grow_right: bool,
}

impl Region {
    pub(super) fn whole(w: usize, h: usize) -> Self {
        Self {
            u1: w - 1,
            v1: h - 1,
            ..Self::default()
        }
    }

    /// The pixels of a group of coarse samples and one step around them.
    pub(super) fn around(b: &GridBox, step_u: usize, step_v: usize, w: usize, h: usize) -> Self {
        Self {
            u0: (b.u0 as usize * step_u).saturating_sub(step_u),
            u1: (b.u1 as usize * step_u + step_u).min(w - 1),
            v0: (b.v0 as usize * step_v).saturating_sub(step_v),
            v1: (b.v1 as usize * step_v + step_v).min(h - 1),
            ..Self::default()
        }
    }

    pub(super) fn area_px(&self) -> usize {
        (self.u1 - self.u0 + 1) * (self.v1 - self.v0 + 1)
    }

    /// Overlapping or side by side (a blob could cross from one to the other).
    pub(super) fn touches(&self, o: &Self) -> bool {
        self.u0 <= o.u1 + 1 && o.u0 <= self.u1 + 1 && self.v0 <= o.v1 + 1 && o.v0 <= self.v1 + 1
    }

    pub(super) fn union(&self, o: &Self) -> Self {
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
pub(super) fn merge_regions(regions: &mut [Region; MAX_REGIONS], count: &mut usize) {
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
pub(super) struct GridBox {
    pub(super) u0: u16,
    pub(super) u1: u16,
    pub(super) v0: u16,
    pub(super) v1: u16,
}

impl GridBox {
    pub(super) fn at(gu: usize, gv: usize) -> Self {
        // Grid coordinates are below 8192 (the largest image side).
        let (u, v) = (gu as u16, gv as u16);
        Self {
            u0: u,
            u1: u,
            v0: v,
            v1: v,
        }
    }

    pub(super) fn include(&mut self, o: &Self) {
        self.u0 = self.u0.min(o.u0);
        self.u1 = self.u1.max(o.u1);
        self.v0 = self.v0.min(o.v0);
        self.v1 = self.v1.max(o.v1);
    }
}

/// A run of one class in one row of a region, inclusive columns, px.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Run {
    pub(super) u0: u32,
    pub(super) u1: u32,
    pub(super) class: u8,
    /// Provisional label, 0 = none (`max_labels` ran out).
    pub(super) label: u32,
}

/// Provisional labels of the full-resolution labelling and their blob
/// statistics (index 0 unused = no label).
#[derive(Debug, Clone)]
pub(super) struct Labels {
    pub(super) parent: Vec<u32>,
    pub(super) class: Vec<u8>,
    pub(super) area: Vec<u32>,
    pub(super) sum_u: Vec<u64>,
    pub(super) sum_v: Vec<u64>,
    pub(super) border: Vec<bool>,
    /// Raster index v * width + u of the first pixel.
    pub(super) first_px: Vec<u32>,
}

impl Labels {
    pub(super) fn new(max_labels: usize) -> Self {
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

    pub(super) fn start(&mut self, l: u32, class: u8, first_px: u32) {
        let i = l as usize;
        self.parent[i] = l;
        self.class[i] = class;
        self.area[i] = 0;
        self.sum_u[i] = 0;
        self.sum_v[i] = 0;
        self.border[i] = false;
        self.first_px[i] = first_px;
    }

    pub(super) fn add_run(&mut self, l: u32, u0: usize, u1: usize, v: usize, border: bool) {
        let i = l as usize;
        let len = (u1 - u0 + 1) as u64;
        self.area[i] += len as u32;
        // u0 + ... + u1; one of the two factors is even.
        self.sum_u[i] += (u0 + u1) as u64 * len / 2;
        self.sum_v[i] += v as u64 * len;
        self.border[i] |= border;
    }

    /// Moves the statistics of labels 1..=n into their roots.
    pub(super) fn merge_into_roots(&mut self, n: u32) {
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

/// One frame's pixels as `process` checked them.
pub(super) struct Image<'a> {
    pub(super) pixels: &'a [u8],
    pub(super) w: usize,
    pub(super) h: usize,
    /// Bytes per row.
    pub(super) stride: usize,
}

impl Image<'_> {
    /// Pixels `u0..=u1` of row `v`, RGB8.
    #[inline]
    pub(super) fn row(&self, v: usize, u0: usize, u1: usize) -> &[u8] {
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
pub(super) fn fetch_lines(bytes: &[u8]) {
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
pub(super) fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        let gp = parent[p as usize];
        parent[x as usize] = gp;
        x = gp;
    }
    x
}

/// Joins the sets of `a` and `b`; the smaller root becomes the root.
pub(super) fn union(parent: &mut [u32], a: u32, b: u32) {
    let ra = find(parent, a);
    let rb = find(parent, b);
    if ra < rb {
        parent[rb as usize] = ra;
    } else if rb < ra {
        parent[ra as usize] = rb;
    }
}
