//! Normal-plane (cotangent-space) bases of the nominal trajectory.
//!
//! For every sample `i` of the nominal trajectory zeta^N the unit tangent is
//! the central difference `tau_i = (p_{i+1} - p_{i-1}) / |.|` (one-sided at
//! the ends). The decision variables of the MPC live in the plane orthogonal
//! to `tau_i`, spanned by the orthonormal pair `{n1_i, n2_i}` with
//! `n2_i = tau_i x n1_i`, so `{tau_i, n1_i, n2_i}` is right-handed.
//!
//! Stationary parts (`|p_{i+1} - p_{i-1}| < STATIONARY_M`, e.g. the rest at the
//! start and the end of a motion, or a pause) have no tangent of their own:
//! they take the tangent of the nearest moving sample before them, or after
//! them for a leading rest. A nominal trajectory that never moves takes the
//! configured fallback tangent (vertical by default, so the robot dodges in
//! the table plane).
//!
//! `n1` is carried along by parallel transport (projecting the previous `n1`
//! onto the new normal plane), which keeps the basis continuous; it starts as
//! the horizontal normal `z x tau` (or `x x tau` for a vertical tangent).
//!
//! Pure: no IPC, no OS.

use nalgebra::Vector3;

/// Two samples closer than this (m) count as a stationary part.
pub const STATIONARY_M: f64 = 1e-9;

/// Orthonormal basis of the normal plane at one nominal sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalFrame {
    /// Unit tangent of the nominal trajectory.
    pub tangent: Vector3<f64>,
    /// First normal direction (horizontal where the path is not vertical).
    pub n1: Vector3<f64>,
    /// Second normal direction, `tangent x n1`.
    pub n2: Vector3<f64>,
}

impl NormalFrame {
    /// The 3-D offset `n1 u0 + n2 u1` of normal-plane coordinates `u`.
    #[inline]
    pub fn offset(&self, u0: f64, u1: f64) -> Vector3<f64> {
        self.n1 * u0 + self.n2 * u1
    }

    /// Normal-plane coordinates of a 3-D vector (its tangent part dropped).
    #[inline]
    pub fn coords(&self, v: &Vector3<f64>) -> (f64, f64) {
        (self.n1.dot(v), self.n2.dot(v))
    }

    /// Basis vector `c` (0 -> n1, 1 -> n2).
    #[inline]
    pub fn axis(&self, c: usize) -> &Vector3<f64> {
        if c == 0 { &self.n1 } else { &self.n2 }
    }
}

fn initial_normal(tangent: &Vector3<f64>) -> Vector3<f64> {
    let n = Vector3::z().cross(tangent);
    if n.norm() > 0.1 {
        n.normalize()
    } else {
        Vector3::x().cross(tangent).normalize()
    }
}

/// Fills `out` (cleared first, its capacity reused) with one frame per point.
///
/// `fallback_tangent` must be finite and non-zero (checked by the caller).
///
/// # Real-time
/// No allocation when `out` already has capacity for `points.len()` frames.
pub fn compute_frames(
    points: &[Vector3<f64>],
    fallback_tangent: &Vector3<f64>,
    out: &mut Vec<NormalFrame>,
) {
    compute_frames_over(points, 0.0, fallback_tangent, out);
}

/// As [`compute_frames`], with each tangent a difference over at least
/// `baseline_m` of path (half before the sample, half after, fewer at the
/// ends) instead of over its two neighbours; 0 is [`compute_frames`].
///
/// For a nominal that is an estimate (the learner's GP mean): near a slow
/// end its samples are a fraction of a millimetre apart and the mean's
/// sub-millimetre wiggle turns a neighbour difference by up to 180 degrees
/// within a few samples, so the normal planes there sweep through the
/// workspace (measured on clients/learner/tests/data/eq3).
///
/// # Real-time
/// As [`compute_frames`].
pub fn compute_frames_over(
    points: &[Vector3<f64>],
    baseline_m: f64,
    fallback_tangent: &Vector3<f64>,
    out: &mut Vec<NormalFrame>,
) {
    out.clear();
    let n = points.len();
    let half = 0.5 * baseline_m;
    let zero = NormalFrame {
        tangent: Vector3::zeros(),
        n1: Vector3::zeros(),
        n2: Vector3::zeros(),
    };
    // Raw tangents; zero marks "stationary".
    for i in 0..n {
        let mut a = i.saturating_sub(1);
        while a > 0 && (points[i] - points[a]).norm() < half {
            a -= 1;
        }
        let mut b = (i + 1).min(n - 1);
        while b + 1 < n && (points[b] - points[i]).norm() < half {
            b += 1;
        }
        let d = points[b] - points[a];
        let tangent = if d.norm() >= STATIONARY_M {
            d.normalize()
        } else {
            Vector3::zeros()
        };
        out.push(NormalFrame { tangent, ..zero });
    }
    // Stationary samples take the tangent of the nearest moving sample
    // before them; a leading rest takes the first moving one after it.
    let mut last: Option<Vector3<f64>> = None;
    for f in out.iter_mut() {
        if f.tangent == Vector3::zeros() {
            if let Some(t) = last {
                f.tangent = t;
            }
        } else {
            last = Some(f.tangent);
        }
    }
    let first = out
        .iter()
        .map(|f| f.tangent)
        .find(|t| *t != Vector3::zeros())
        .unwrap_or_else(|| fallback_tangent.normalize());
    for f in out.iter_mut() {
        if f.tangent == Vector3::zeros() {
            f.tangent = first;
        } else {
            break;
        }
    }
    // Parallel transport of n1.
    let mut prev_n1: Option<Vector3<f64>> = None;
    for f in out.iter_mut() {
        let t = f.tangent;
        let n1 = match prev_n1 {
            Some(p) => {
                let q = p - t * p.dot(&t);
                if q.norm() > 0.1 {
                    q.normalize()
                } else {
                    initial_normal(&t)
                }
            }
            None => initial_normal(&t),
        };
        f.n1 = n1;
        f.n2 = t.cross(&n1);
        prev_n1 = Some(n1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_orthonormal(f: &NormalFrame) {
        assert!((f.tangent.norm() - 1.0).abs() < 1e-12);
        assert!((f.n1.norm() - 1.0).abs() < 1e-12);
        assert!((f.n2.norm() - 1.0).abs() < 1e-12);
        assert!(f.tangent.dot(&f.n1).abs() < 1e-12);
        assert!(f.tangent.dot(&f.n2).abs() < 1e-12);
        assert!(f.n1.dot(&f.n2).abs() < 1e-12);
    }

    #[test]
    fn frames_are_orthonormal_and_stationary_parts_borrow_a_neighbour_tangent() {
        let mut pts = vec![Vector3::new(0.3, 0.0, 0.2); 5];
        for i in 0..20 {
            pts.push(Vector3::new(0.3 + 0.01 * i as f64, 0.0, 0.2));
        }
        let end = *pts.last().unwrap();
        pts.extend(std::iter::repeat_n(end, 5));
        let mut out = Vec::new();
        compute_frames(&pts, &Vector3::z(), &mut out);
        assert_eq!(out.len(), pts.len());
        for f in &out {
            check_orthonormal(f);
            assert!((f.tangent - Vector3::x()).norm() < 1e-12);
            // Horizontal first normal for a horizontal path.
            assert!(f.n1.z.abs() < 1e-12);
        }
    }

    #[test]
    fn a_baseline_keeps_the_tangent_of_a_slow_wiggling_end_and_zero_is_the_neighbour_difference() {
        // Along x, then an end where the samples are 0.02 mm apart and
        // wiggle 0.01 mm sideways (a GP mean at rest).
        let mut pts: Vec<_> = (0..50)
            .map(|i| Vector3::new(0.005 * i as f64, 0.0, 0.1))
            .collect();
        let end = *pts.last().unwrap();
        for i in 1..30 {
            let side = if i % 2 == 0 { 1e-5 } else { -1e-5 };
            pts.push(end + Vector3::new(2e-5 * i as f64, side, 0.0));
        }
        let (mut plain, mut over) = (Vec::new(), Vec::new());
        compute_frames(&pts, &Vector3::z(), &mut plain);
        compute_frames_over(&pts, 0.0, &Vector3::z(), &mut over);
        assert_eq!(plain, over);
        let worst = plain.iter().map(|f| f.tangent.x).fold(1.0, f64::min);
        assert!(
            worst < 0.95,
            "the neighbour difference turns with the wiggle: {worst}"
        );
        compute_frames_over(&pts, 0.01, &Vector3::z(), &mut over);
        for f in &over {
            check_orthonormal(f);
            assert!(f.tangent.x > 0.999, "{:?}", f.tangent);
        }
    }

    #[test]
    fn a_path_that_never_moves_uses_the_fallback_tangent() {
        let pts = vec![Vector3::new(0.1, 0.2, 0.3); 4];
        let mut out = Vec::new();
        compute_frames(&pts, &Vector3::z(), &mut out);
        for f in &out {
            check_orthonormal(f);
            assert_eq!(f.tangent, Vector3::z());
        }
    }

    #[test]
    fn the_basis_is_transported_continuously_along_a_curve() {
        let pts: Vec<_> = (0..100)
            .map(|i| {
                let a = i as f64 * 0.05;
                Vector3::new(a.cos(), a.sin(), 0.01 * i as f64)
            })
            .collect();
        let mut out = Vec::new();
        compute_frames(&pts, &Vector3::z(), &mut out);
        for w in out.windows(2) {
            check_orthonormal(&w[1]);
            assert!(w[0].n1.dot(&w[1].n1) > 0.99);
        }
    }
}
