//! Dynamic time warping (DTW): aligns a generated trajectory with a
//! demonstration that runs at another pace, so that paper 002 eq. 4 can sum
//! `||e(k)||_2 + ||e(k)||_inf` over the aligned pairs `k` instead of over
//! equal times.
//!
//! # Definitions (those of dtaidistance 2.5.1)
//!
//! For sequences `a` (length `n`) and `b` (length `m`) of points of the same
//! dimension, with `D` an `(n + 1) x (m + 1)` matrix of accumulated squared
//! costs:
//!
//! ```text
//! c(i, j)         = sum_k (a[i][k] - b[j][k])^2           (k in order)
//! D[0][0]         = 0,  every other D[0][.] and D[.][0] = inf
//! D[i+1][j+1]     = c(i, j) + min(D[i][j], D[i][j+1], D[i+1][j])   inside the band
//!                 = inf                                              outside it
//! distance        = sqrt(D[n][m])
//! band (window w) = i - j < w + max(0, n - m)  and  j - i < w + max(0, m - n)
//! ```
//!
//! This is `dtw.distance` for 1-D points (`f64`) and `dtw_ndim.distance` for
//! n-D points: the squared Euclidean distance per point pair, accumulated,
//! square root at the end. The per-pair sum runs over the coordinates in
//! order, which is what numpy's `np.sum` does below 8 dimensions, so the 1-D
//! and 3-D results are bit-identical to the reference (the golden test
//! asserts 1e-12 relative and counts the bit-identical cases).
//!
//! The band is dtaidistance's Sakoe-Chiba band: it is widened by the length
//! difference, so it always contains the corner cell and a path to it, and
//! every window `w >= 1` is feasible for any lengths (`w = 1` with equal
//! lengths is the diagonal, i.e. the Euclidean distance). `None` is no band
//! (dtaidistance's `window=None`, i.e. `max(n, m)`). `Some(0)` is refused:
//! dtaidistance's docstring and C code read it as "no band", its pure-Python
//! code (the default) returns `inf`; a zero window is most likely a rounding
//! bug in the caller, so it gets an error rather than either guess.
//!
//! # Path (as `dtw.warping_path`, pure-Python default)
//!
//! From the cell `(n, m)` of `D`, step to the smallest of the diagonal
//! `(i-1, j-1)`, up `(i-1, j)` and left `(i, j-1)` neighbours, compared as
//! `sqrt(D)` (dtaidistance backtracks on the matrix after its square root);
//! on ties the diagonal wins, then up, then left (numpy's `argmin` over
//! `[diag, up, left]`, first minimum). Comparing square roots, not `D`,
//! matters: near `2^54` adjacent doubles share a square root, so values of
//! `D` that differ in the last bit tie, and the preference order decides.
//! dtaidistance's C `warping_path` (`use_c=True`) differs on ties: it
//! compares `D` and prefers left over up, so its path can differ while the
//! distance is the same.
//!
//! # Cost
//!
//! `O(n m)` time; with a window only the band's cells are computed (the
//! path version still fills its matrix with `inf` first). [`Dtw`] keeps its
//! buffers between calls: once warm it does not allocate. The distance alone
//! uses two rows (`2 (m + 1)` values), the path the full matrix
//! (`(n + 1)(m + 1)` values) plus the path (at most `n + m - 1` pairs).

use std::fmt;

/// A point of a sequence: its coordinates, all of one dimension per call.
///
/// Implemented for `f64` (1-D, `dtw.distance`), `[f64; N]` (n-D,
/// `dtw_ndim.distance`; `[f64; 3]` for positions), `Vec<f64>` and `&[f64]`
/// (dimension checked at run time).
pub trait Point {
    /// The coordinates.
    fn coords(&self) -> &[f64];
}

impl Point for f64 {
    fn coords(&self) -> &[f64] {
        std::slice::from_ref(self)
    }
}

impl<const N: usize> Point for [f64; N] {
    fn coords(&self) -> &[f64] {
        self
    }
}

impl Point for Vec<f64> {
    fn coords(&self) -> &[f64] {
        self
    }
}

impl Point for &[f64] {
    fn coords(&self) -> &[f64] {
        self
    }
}

/// Which of the two sequences an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sequence {
    /// The first argument (`a`, rows of `D`, first index of the path pairs).
    A,
    /// The second argument (`b`, columns of `D`).
    B,
}

impl fmt::Display for Sequence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Sequence::A => "a",
            Sequence::B => "b",
        })
    }
}

/// Why two sequences cannot be aligned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DtwError {
    /// A sequence has no point (dtaidistance has no defined result).
    #[error("sequence {0} is empty")]
    Empty(Sequence),
    /// The points have no coordinate: every cost would be 0.
    #[error("the points have dimension 0")]
    ZeroDimension,
    /// A point's dimension differs from that of the first point of `a`.
    #[error(
        "point {index} of sequence {sequence} has {found} coordinate(s), expected {expected} (point 0 of a)"
    )]
    DimensionMismatch {
        /// The sequence.
        sequence: Sequence,
        /// The point's index.
        index: usize,
        /// The dimension of point 0 of `a`.
        expected: usize,
        /// This point's dimension.
        found: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("coordinate {coord} of point {index} of sequence {sequence} is not finite")]
    NotFinite {
        /// The sequence.
        sequence: Sequence,
        /// The point's index.
        index: usize,
        /// The coordinate's index.
        coord: usize,
    },
    /// `window == Some(0)`: empty band in dtaidistance's Python code, no band
    /// in its C code; refused (use `None` for no band).
    #[error(
        "window 0 is ambiguous (dtaidistance: inf in Python, no band in C); use None for no band"
    )]
    ZeroWindow,
    /// The accumulated cost is infinite although the inputs are finite
    /// (coordinates near `f64::MAX`).
    #[error("the accumulated cost overflowed (coordinates too large)")]
    Overflow,
    /// The cost matrix (or the path) cannot be allocated.
    #[error("cannot allocate the DTW workspace for {len_a} x {len_b} points")]
    TooLarge {
        /// Length of `a`.
        len_a: usize,
        /// Length of `b`.
        len_b: usize,
    },
}

/// Reusable DTW workspace: call it in a loop (an optimiser) without
/// allocating once the buffers have grown to the largest sizes seen.
#[derive(Debug, Clone, Default)]
pub struct Dtw {
    /// Accumulated squared costs: two rows for [`Dtw::distance`], the full
    /// matrix (row-major, `m + 1` wide) for [`Dtw::align`].
    acc: Vec<f64>,
    /// The last path, in order.
    path: Vec<(usize, usize)>,
}

/// The optimal alignment of `a` with `b`, borrowed from the workspace.
#[derive(Debug)]
pub struct Alignment<'s, 'p, P> {
    distance: f64,
    path: &'s [(usize, usize)],
    a: &'p [P],
    b: &'p [P],
}

/// Norms of one aligned error vector `e(k) = a[i] - b[j]` (paper eq. 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorNorms {
    /// `||e(k)||_2`, in the unit of the coordinates (m for positions).
    pub l2: f64,
    /// `||e(k)||_inf`, same unit.
    pub linf: f64,
}

impl<'s, 'p, P: Point> Alignment<'s, 'p, P> {
    /// The DTW distance, `sqrt(D[n][m])` (as `distance` returns).
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// The aligned index pairs `(i, j)` (index into `a` first), from
    /// `(0, 0)` to `(n - 1, m - 1)`, each step advancing `i`, `j` or both by 1.
    pub fn path(&self) -> &'s [(usize, usize)] {
        self.path
    }

    /// The aligned point pairs `(a[i], b[j])`, in path order.
    pub fn pairs(&self) -> impl Iterator<Item = (&'p P, &'p P)> + use<'s, 'p, P> {
        let (a, b) = (self.a, self.b);
        self.path.iter().map(move |&(i, j)| (&a[i], &b[j]))
    }

    /// The norms of `e(k) = a[i] - b[j]` for each pair `k`, in path order:
    /// what eq. 4 sums, without allocating the error vectors.
    pub fn error_norms(&self) -> impl Iterator<Item = ErrorNorms> + use<'s, 'p, P> {
        self.pairs().map(|(x, y)| {
            let (mut sq, mut linf) = (0.0_f64, 0.0_f64);
            for (p, q) in x.coords().iter().zip(y.coords()) {
                let e = p - q;
                sq += e * e;
                linf = linf.max(e.abs());
            }
            ErrorNorms {
                l2: sq.sqrt(),
                linf,
            }
        })
    }
}

/// Squared Euclidean distance, coordinates summed in order (as numpy below
/// 8 dimensions).
#[inline]
fn squared_cost(x: &[f64], y: &[f64]) -> f64 {
    let mut sum = 0.0;
    for (p, q) in x.iter().zip(y) {
        let d = p - q;
        sum += d * d;
    }
    sum
}

/// Columns `[start, end)` of row `i` inside dtaidistance's band.
#[inline]
fn band(i: usize, len_a: usize, len_b: usize, window: usize) -> (usize, usize) {
    let start = (i + 1).saturating_sub(window.saturating_add(len_a.saturating_sub(len_b)));
    let end = len_b.min(
        i.saturating_add(len_b.saturating_sub(len_a))
            .saturating_add(window),
    );
    (start, end)
}

/// Checks the inputs; returns the effective window (`None` is `max(n, m)`).
fn validate<P: Point>(a: &[P], b: &[P], window: Option<usize>) -> Result<usize, DtwError> {
    let window = match window {
        Some(0) => return Err(DtwError::ZeroWindow),
        Some(w) => w,
        None => a.len().max(b.len()),
    };
    let first = a.first().ok_or(DtwError::Empty(Sequence::A))?;
    if b.is_empty() {
        return Err(DtwError::Empty(Sequence::B));
    }
    let dim = first.coords().len();
    if dim == 0 {
        return Err(DtwError::ZeroDimension);
    }
    for (sequence, points) in [(Sequence::A, a), (Sequence::B, b)] {
        for (index, point) in points.iter().enumerate() {
            let coords = point.coords();
            if coords.len() != dim {
                return Err(DtwError::DimensionMismatch {
                    sequence,
                    index,
                    expected: dim,
                    found: coords.len(),
                });
            }
            if let Some(coord) = coords.iter().position(|v| !v.is_finite()) {
                return Err(DtwError::NotFinite {
                    sequence,
                    index,
                    coord,
                });
            }
        }
    }
    Ok(window)
}

impl Dtw {
    /// An empty workspace (allocates on first use).
    pub fn new() -> Self {
        Self::default()
    }

    /// Refills `acc` with `len` infinities, reusing its capacity.
    fn reset_acc(
        &mut self,
        len: Option<usize>,
        len_a: usize,
        len_b: usize,
    ) -> Result<(), DtwError> {
        let too_large = DtwError::TooLarge { len_a, len_b };
        let Some(len) = len else {
            return Err(too_large);
        };
        self.acc.clear();
        self.acc.try_reserve(len).map_err(|_| too_large)?;
        self.acc.resize(len, f64::INFINITY);
        Ok(())
    }

    /// DTW distance (`dtw.distance` / `dtw_ndim.distance`) with two rows of
    /// memory.
    pub fn distance<P: Point>(
        &mut self,
        a: &[P],
        b: &[P],
        window: Option<usize>,
    ) -> Result<f64, DtwError> {
        let window = validate(a, b, window)?;
        let (n, m) = (a.len(), b.len());
        let width = m.checked_add(1);
        self.reset_acc(width.and_then(|w| w.checked_mul(2)), n, m)?;
        let width = m + 1;
        let (mut prev, mut cur) = self.acc.split_at_mut(width);
        prev[0] = 0.0;
        // Rows are reused two apart; the band only moves right, so a stale
        // value is never read once the left edge of each row is reset.
        for (i, x) in a.iter().enumerate() {
            let (start, end) = band(i, n, m, window);
            cur[start] = f64::INFINITY;
            let x = x.coords();
            for j in start..end {
                let best = prev[j].min(prev[j + 1]).min(cur[j]);
                cur[j + 1] = squared_cost(x, b[j].coords()) + best;
            }
            std::mem::swap(&mut prev, &mut cur);
        }
        let total = prev[m];
        if !total.is_finite() {
            return Err(DtwError::Overflow);
        }
        Ok(total.sqrt())
    }

    /// DTW distance and optimal path (`dtw.warping_path` /
    /// `dtw_ndim.warping_path`, same tie-breaking), borrowed from the
    /// workspace until the next call.
    pub fn align<'s, 'p, P: Point>(
        &'s mut self,
        a: &'p [P],
        b: &'p [P],
        window: Option<usize>,
    ) -> Result<Alignment<'s, 'p, P>, DtwError> {
        let window = validate(a, b, window)?;
        let (n, m) = (a.len(), b.len());
        let cells = n
            .checked_add(1)
            .and_then(|r| m.checked_add(1).and_then(|c| r.checked_mul(c)));
        self.reset_acc(cells, n, m)?;
        let width = m + 1;
        let acc = &mut self.acc[..];
        acc[0] = 0.0;
        for (i, x) in a.iter().enumerate() {
            let (start, end) = band(i, n, m, window);
            let (above, row) = acc[i * width..(i + 2) * width].split_at_mut(width);
            let x = x.coords();
            for j in start..end {
                let best = above[j].min(above[j + 1]).min(row[j]);
                row[j + 1] = squared_cost(x, b[j].coords()) + best;
            }
        }
        let total = acc[n * width + m];
        if !total.is_finite() {
            return Err(DtwError::Overflow);
        }

        // Backtrack as dtaidistance's best_path on sqrt(D): argmin over
        // [diag, up, left], first minimum wins.
        self.path.clear();
        self.path
            .try_reserve(n + m - 1)
            .map_err(|_| DtwError::TooLarge { len_a: n, len_b: m })?;
        self.path.push((n - 1, m - 1));
        let (mut i, mut j) = (n, m);
        // D[1][1] always steps to the origin D[0][0] = 0.
        while i > 1 || j > 1 {
            let diag = acc[(i - 1) * width + j - 1].sqrt();
            let up = acc[(i - 1) * width + j].sqrt();
            let left = acc[i * width + j - 1].sqrt();
            if diag <= up && diag <= left {
                i -= 1;
                j -= 1;
            } else if up <= left {
                i -= 1;
            } else {
                j -= 1;
            }
            // Unreachable with a finite total (row and column 0 are infinite
            // except the origin); mirrors the reference's loop guard.
            if i == 0 || j == 0 {
                break;
            }
            self.path.push((i - 1, j - 1));
        }
        self.path.reverse();
        Ok(Alignment {
            distance: total.sqrt(),
            path: &self.path,
            a,
            b,
        })
    }
}

/// DTW distance with a fresh workspace (one allocation); see
/// [`Dtw::distance`].
pub fn distance<P: Point>(a: &[P], b: &[P], window: Option<usize>) -> Result<f64, DtwError> {
    Dtw::new().distance(a, b, window)
}

/// Optimal path and DTW distance with a fresh workspace (two allocations),
/// in the order of `dtw.warping_path(..., include_distance=True)`; see
/// [`Dtw::align`].
pub fn warping_path<P: Point>(
    a: &[P],
    b: &[P],
    window: Option<usize>,
) -> Result<(Vec<(usize, usize)>, f64), DtwError> {
    let mut dtw = Dtw::new();
    let distance = dtw.align(a, b, window)?.distance();
    Ok((dtw.path, distance))
}
