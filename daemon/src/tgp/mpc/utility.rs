//! The emulation utility function of paper 002 (eq. 2-3, 5-6): one Gaussian
//! term per obstacle, with a covariance `theta` per obstacle class, and the
//! predicted obstacle samples it is evaluated at.
//!
//! A term is `w exp(-0.5 d^T theta^-1 d)` with `d = P (x - y)`, where `P`
//! keeps x and y for a [`ObstacleDims::Planar`] class (obstacles on the table,
//! `theta` is the top-left 2x2 block) and all three axes for
//! [`ObstacleDims::Spatial`]. The paper writes `exp(-f^T theta^-1 f)`; its
//! `theta` is twice the covariance used here.
//!
//! Beyond the paper (whose obstacles are points in a plane): a spatial class
//! may be a vertical *column* of height `top_m` standing at `y`. Then `d` is
//! the offset from the nearest point of the segment `y .. y + top_m z`: its
//! z part is zero beside the column and the term is the planar Gaussian
//! there, and it fades with `theta`'s z variance above the top. With
//! `top_m = 0` the column is the point `y`. A Gaussian centred on a point
//! cannot tell "beside a tall obstacle" from "above it", so passing over
//! costs about as much as passing around; the column makes the escape over
//! a short obstacle cheap where it is clear (the MPC seeds it as a
//! candidate, see `Mpc::step`).
//!
//! Pure: no IPC, no OS.

use nalgebra::{Matrix2, Matrix3, Vector3};

/// Which axes an obstacle class acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleDims {
    /// Table-plane obstacle: only x and y of the base frame matter.
    Planar,
    /// Full 3-D obstacle.
    Spatial,
}

/// An obstacle class: its learnt covariance `theta` and the term's weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleClass {
    /// Axes the term acts on.
    pub dims: ObstacleDims,
    /// Covariance `theta`, m^2, symmetric positive definite (for a planar
    /// class only the top-left 2x2 block is used).
    pub theta_m2: Matrix3<f64>,
    /// Peak value of the term (cost units; the attraction is in 1/m^2).
    pub weight: f64,
    /// Height of the column the term is flat along, m above `y` (spatial
    /// classes; 0: a point; planar classes ignore it).
    pub top_m: f64,
}

impl ObstacleClass {
    /// An isotropic class with standard deviation `sigma_m` (a point:
    /// `top_m = 0`).
    pub fn isotropic(dims: ObstacleDims, sigma_m: f64, weight: f64) -> Self {
        Self {
            dims,
            theta_m2: Matrix3::identity() * (sigma_m * sigma_m),
            weight,
            top_m: 0.0,
        }
    }
}

/// Why an obstacle class was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ClassError {
    /// `theta` is not finite, not symmetric or not positive definite.
    #[error("theta is not a finite symmetric positive-definite covariance")]
    NotSpd,
    /// The weight is not finite or negative.
    #[error("weight is not finite and >= 0")]
    BadWeight,
    /// The column height is not finite or negative.
    #[error("top_m is not finite and >= 0")]
    BadTop,
}

/// A class prepared for evaluation: `theta^-1` embedded in 3x3 (zero z row
/// and column for planar classes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussianTerm {
    /// `P^T theta^-1 P`, 1/m^2.
    pub inv_theta: Matrix3<f64>,
    /// Peak value.
    pub weight: f64,
    /// Column height above the obstacle position, m (0: a point).
    pub top_m: f64,
}

impl GaussianTerm {
    /// Checks and inverts a class.
    pub fn new(class: &ObstacleClass) -> Result<Self, ClassError> {
        if !(class.weight.is_finite() && class.weight >= 0.0) {
            return Err(ClassError::BadWeight);
        }
        if !(class.top_m.is_finite() && class.top_m >= 0.0) {
            return Err(ClassError::BadTop);
        }
        let t = class.theta_m2;
        if !t.iter().all(|v| v.is_finite()) {
            return Err(ClassError::NotSpd);
        }
        let inv_theta = match class.dims {
            ObstacleDims::Spatial => {
                if (t - t.transpose()).amax() > 1e-12 * t.amax() {
                    return Err(ClassError::NotSpd);
                }
                let c = t.cholesky().ok_or(ClassError::NotSpd)?;
                c.inverse()
            }
            ObstacleDims::Planar => {
                let t2: Matrix2<f64> = t.fixed_view::<2, 2>(0, 0).into_owned();
                if (t2[(0, 1)] - t2[(1, 0)]).abs() > 1e-12 * t2.amax() {
                    return Err(ClassError::NotSpd);
                }
                let c = t2.cholesky().ok_or(ClassError::NotSpd)?;
                let i2 = c.inverse();
                let mut m = Matrix3::zeros();
                m.fixed_view_mut::<2, 2>(0, 0).copy_from(&i2);
                m
            }
        };
        Ok(Self {
            inv_theta,
            weight: class.weight,
            top_m: match class.dims {
                ObstacleDims::Spatial => class.top_m,
                ObstacleDims::Planar => 0.0,
            },
        })
    }

    /// The offset `d` of `x` from the obstacle at `y` (from the nearest point
    /// of its column), and whether its z part varies with `x` (false beside
    /// the column, where it is zero).
    #[inline]
    pub fn offset(&self, x: &Vector3<f64>, y: &Vector3<f64>) -> (Vector3<f64>, bool) {
        let mut d = x - y;
        let dz = d.z;
        d.z = dz - dz.clamp(0.0, self.top_m);
        (d, !(0.0..=self.top_m).contains(&dz) || self.top_m == 0.0)
    }

    /// The term at `x` for an obstacle at `y`.
    ///
    /// # Real-time
    /// No allocation.
    #[inline]
    pub fn value(&self, x: &Vector3<f64>, y: &Vector3<f64>) -> f64 {
        let (d, _) = self.offset(x, y);
        self.weight * (-0.5 * d.dot(&(self.inv_theta * d))).exp()
    }

    /// `S d` and the value for offset `(d, z_varies)` from
    /// [`offset`](Self::offset), with the z part of `S d` dropped where d's z
    /// does not vary (the gradient is then `-g J S d`, `J = diag(1, 1, 0)`).
    #[inline]
    pub fn sd_and_value(&self, d: &Vector3<f64>, z_varies: bool) -> (Vector3<f64>, f64) {
        let mut sd = self.inv_theta * d;
        let v = self.weight * (-0.5 * d.dot(&sd)).exp();
        if !z_varies {
            sd.z = 0.0;
        }
        (sd, v)
    }

    /// `theta^-1` with the z row and column dropped where d's z does not
    /// vary (`J S J`).
    #[inline]
    pub fn curvature(&self, z_varies: bool) -> Matrix3<f64> {
        let mut s = self.inv_theta;
        if !z_varies {
            for i in 0..3 {
                s[(2, i)] = 0.0;
                s[(i, 2)] = 0.0;
            }
        }
        s
    }

    /// Adds `scale` times the term's gradient and Hessian (w.r.t. `x`) to
    /// `grad` and `hess`; returns `scale` times the value.
    ///
    /// `grad = -g J S d`, `hess = g (J S d)(J S d)^T - g J S J` with
    /// `S = theta^-1` and `J` as in [`sd_and_value`](Self::sd_and_value)
    /// (the Hessian jumps at the column's ends, where the term is C1).
    ///
    /// # Real-time
    /// No allocation.
    #[inline]
    pub fn accumulate(
        &self,
        x: &Vector3<f64>,
        y: &Vector3<f64>,
        scale: f64,
        grad: &mut Vector3<f64>,
        hess: &mut Matrix3<f64>,
    ) -> f64 {
        let (d, z_varies) = self.offset(x, y);
        let (sd, v) = self.sd_and_value(&d, z_varies);
        let g = scale * v;
        *grad -= sd * g;
        *hess += (sd * sd.transpose() - self.curvature(z_varies)) * g;
        g
    }

    /// Standard deviation (m) of the term along unit direction `dir`,
    /// `1 / sqrt(dir^T S dir)`; infinite where the term does not vary.
    pub fn sigma_along(&self, dir: &Vector3<f64>) -> f64 {
        let s = dir.dot(&(self.inv_theta * dir));
        if s > 0.0 {
            1.0 / s.sqrt()
        } else {
            f64::INFINITY
        }
    }
}

/// Clearance encoded by a Gaussian term against the attraction, for an
/// obstacle on a straight nominal path (the static 1-D balance).
///
/// Along the deviation `u` the cost is `w_a u^2 + w exp(-u^2 / (2 sigma^2))`.
/// Its minimiser away from the path, where the obstacle's gradient balances
/// the attraction, is `u* = sigma sqrt(2 ln(w / (2 w_a sigma^2)))`; it exists
/// only for `w > 2 w_a sigma^2` (else the path is not deflected, `None`). For
/// an isotropic term the same balance holds at every point beside the
/// obstacle, so the equilibrium path is a circle of radius `u*` around it:
/// `u*` is the clearance.
pub fn clearance_m(sigma_m: f64, weight: f64, attraction_per_m2: f64) -> Option<f64> {
    let r = weight / (2.0 * attraction_per_m2 * sigma_m * sigma_m);
    (r > 1.0).then(|| sigma_m * (2.0 * r.ln()).sqrt())
}

/// The smallest weight at which a term whose planar covariance has the
/// eigenvalues `variances_m2` keeps at least `need_m` of clearance
/// ([`clearance_m`]) in every direction beside the obstacle.
///
/// Along a direction `e` the term's variance is `1 / (e^T theta^-1 e)`,
/// between the two eigenvalues, and the squared clearance
/// `2 s ln(w / (2 w_a s))` is concave in the variance `s`: its minimum over
/// the directions is at an eigenvalue. Inverting [`clearance_m`] at each
/// gives `w = 2 w_a s exp(need^2 / (2 s))`; the larger of the two holds in
/// every direction.
pub fn weight_for_clearance(variances_m2: [f64; 2], need_m: f64, attraction_per_m2: f64) -> f64 {
    variances_m2
        .iter()
        .map(|&s| 2.0 * attraction_per_m2 * s * (need_m * need_m / (2.0 * s)).exp())
        .fold(0.0, f64::max)
}

/// Obstacle `j` could not be added.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("obstacle buffer full ({capacity} obstacles)")]
pub struct ObstaclesFull {
    /// Capacity of the buffer.
    pub capacity: usize,
}

/// Filtered and predicted obstacle positions for one MPC cycle: the input of
/// the feedback (eq. 5) and feed-forward (eq. 6) terms.
///
/// Per obstacle: its class id, the filtered position `y_hat_{j,0}(k)` and,
/// for each prediction step `t = 1..=t_p`, `n_s` sample positions
/// `y_tilde_{j,t,s}(k)` (base frame, m; z is ignored for planar classes).
/// Preallocated: [`clear`](Self::clear) and [`push`](Self::push) never
/// allocate.
#[derive(Debug, Clone)]
pub struct PredictedObstacles {
    capacity: usize,
    horizon_steps: usize,
    samples_per_step: usize,
    class: Vec<usize>,
    filtered_m: Vec<Vector3<f64>>,
    samples_m: Vec<Vector3<f64>>,
}

impl PredictedObstacles {
    /// A buffer for up to `capacity` obstacles, `horizon_steps` (t_p)
    /// prediction steps and `samples_per_step` (n_s >= 1) samples per step.
    pub fn new(capacity: usize, horizon_steps: usize, samples_per_step: usize) -> Self {
        let samples_per_step = samples_per_step.max(1);
        Self {
            capacity,
            horizon_steps,
            samples_per_step,
            class: Vec::with_capacity(capacity),
            filtered_m: Vec::with_capacity(capacity),
            samples_m: vec![Vector3::zeros(); capacity * horizon_steps * samples_per_step],
        }
    }

    /// Removes all obstacles.
    ///
    /// # Real-time
    /// No allocation.
    pub fn clear(&mut self) {
        self.class.clear();
        self.filtered_m.clear();
    }

    /// Adds an obstacle with all its predicted samples at `filtered_m` (a
    /// static obstacle); overwrite them with [`samples_mut`](Self::samples_mut).
    /// Returns its index.
    ///
    /// # Real-time
    /// No allocation.
    pub fn push(
        &mut self,
        class_id: usize,
        filtered_m: Vector3<f64>,
    ) -> Result<usize, ObstaclesFull> {
        let j = self.class.len();
        if j >= self.capacity {
            return Err(ObstaclesFull {
                capacity: self.capacity,
            });
        }
        self.class.push(class_id);
        self.filtered_m.push(filtered_m);
        let n = self.horizon_steps * self.samples_per_step;
        self.samples_m[j * n..(j + 1) * n].fill(filtered_m);
        Ok(j)
    }

    /// Number of obstacles.
    pub fn len(&self) -> usize {
        self.class.len()
    }

    /// True without obstacles.
    pub fn is_empty(&self) -> bool {
        self.class.is_empty()
    }

    /// Prediction steps t_p.
    pub fn horizon_steps(&self) -> usize {
        self.horizon_steps
    }

    /// Samples per step n_s.
    pub fn samples_per_step(&self) -> usize {
        self.samples_per_step
    }

    /// Class id of obstacle `j`.
    pub fn class(&self, j: usize) -> usize {
        self.class[j]
    }

    /// Filtered position of obstacle `j`.
    pub fn filtered(&self, j: usize) -> &Vector3<f64> {
        &self.filtered_m[j]
    }

    /// Mutable filtered position of obstacle `j`.
    pub fn filtered_mut(&mut self, j: usize) -> &mut Vector3<f64> {
        &mut self.filtered_m[j]
    }

    /// The `n_s` samples of obstacle `j` at prediction step `t` (1..=t_p).
    /// Panics when out of range.
    pub fn samples(&self, j: usize, t: usize) -> &[Vector3<f64>] {
        let i = self.sample_base(j, t);
        &self.samples_m[i..i + self.samples_per_step]
    }

    /// Mutable samples of obstacle `j` at prediction step `t` (1..=t_p).
    pub fn samples_mut(&mut self, j: usize, t: usize) -> &mut [Vector3<f64>] {
        let i = self.sample_base(j, t);
        &mut self.samples_m[i..i + self.samples_per_step]
    }

    fn sample_base(&self, j: usize, t: usize) -> usize {
        assert!(j < self.len() && (1..=self.horizon_steps).contains(&t));
        (j * self.horizon_steps + (t - 1)) * self.samples_per_step
    }

    /// True when every position is finite.
    pub fn all_finite(&self) -> bool {
        let n = self.len() * self.horizon_steps * self.samples_per_step;
        self.filtered_m
            .iter()
            .all(|p| p.iter().all(|v| v.is_finite()))
            && self.samples_m[..n]
                .iter()
                .all(|p| p.iter().all(|v| v.is_finite()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let class = ObstacleClass {
            dims: ObstacleDims::Spatial,
            theta_m2: Matrix3::new(0.004, 0.001, 0.0, 0.001, 0.003, 0.0005, 0.0, 0.0005, 0.002),
            weight: 2.0,
            top_m: 0.0,
        };
        for (top_m, x) in [
            (0.0, Vector3::new(0.43, 0.08, 0.23)),
            (0.0, Vector3::new(0.43, 0.08, 0.17)),
            // A column: beside it, above its top.
            (0.1, Vector3::new(0.43, 0.08, 0.23)),
            (0.1, Vector3::new(0.43, 0.08, 0.33)),
        ] {
            check_derivatives(&ObstacleClass { top_m, ..class }, &x);
        }
    }

    fn check_derivatives(class: &ObstacleClass, x: &Vector3<f64>) {
        let term = GaussianTerm::new(class).unwrap();
        let y = Vector3::new(0.4, 0.1, 0.2);
        let x = *x;
        let mut g = Vector3::zeros();
        let mut h = Matrix3::zeros();
        let v = term.accumulate(&x, &y, 1.0, &mut g, &mut h);
        assert!((v - term.value(&x, &y)).abs() < 1e-15);
        let eps = 1e-6;
        for i in 0..3 {
            let mut e = Vector3::zeros();
            e[i] = eps;
            let fd = (term.value(&(x + e), &y) - term.value(&(x - e), &y)) / (2.0 * eps);
            assert!((fd - g[i]).abs() < 1e-6, "{fd} {}", g[i]);
            let (mut gp, mut gm) = (Vector3::zeros(), Vector3::zeros());
            let mut hh = Matrix3::zeros();
            term.accumulate(&(x + e), &y, 1.0, &mut gp, &mut hh);
            term.accumulate(&(x - e), &y, 1.0, &mut gm, &mut hh);
            let col = (gp - gm) / (2.0 * eps);
            assert!((col - h.column(i)).amax() < 1e-4);
        }
    }

    #[test]
    fn a_column_is_planar_beside_it_and_fades_above_its_top() {
        let mut class = ObstacleClass::isotropic(ObstacleDims::Spatial, 0.05, 1.0);
        class.theta_m2[(2, 2)] = 0.02 * 0.02;
        class.top_m = 0.15;
        let column = GaussianTerm::new(&class).unwrap();
        let planar =
            GaussianTerm::new(&ObstacleClass::isotropic(ObstacleDims::Planar, 0.05, 1.0)).unwrap();
        let y = Vector3::new(0.4, 0.1, 0.0);
        for z in [0.0, 0.07, 0.15] {
            let x = Vector3::new(0.43, 0.12, z);
            assert_eq!(column.value(&x, &y), planar.value(&x, &y));
        }
        // 2 sigma_z above the top: exp(-2) of the planar value.
        let x = Vector3::new(0.43, 0.12, 0.19);
        let ratio = column.value(&x, &y) / planar.value(&x, &y);
        assert!((ratio - (-2.0f64).exp()).abs() < 1e-12, "{ratio}");
        // The top must be finite and >= 0.
        class.top_m = -0.1;
        assert_eq!(GaussianTerm::new(&class), Err(ClassError::BadTop));
    }

    #[test]
    fn planar_classes_ignore_height_and_bad_covariances_are_rejected() {
        let term =
            GaussianTerm::new(&ObstacleClass::isotropic(ObstacleDims::Planar, 0.05, 1.0)).unwrap();
        let y = Vector3::new(0.0, 0.0, 0.0);
        assert_eq!(
            term.value(&Vector3::new(0.01, 0.0, 0.5), &y),
            term.value(&Vector3::new(0.01, 0.0, 0.0), &y)
        );
        let mut bad = ObstacleClass::isotropic(ObstacleDims::Spatial, 0.05, 1.0);
        bad.theta_m2[(2, 2)] = -1.0;
        assert_eq!(GaussianTerm::new(&bad), Err(ClassError::NotSpd));
    }

    #[test]
    fn clearance_is_where_the_obstacle_gradient_balances_the_attraction() {
        let (sigma, w, wa) = (0.04, 8.0, 100.0);
        let u = clearance_m(sigma, w, wa).unwrap();
        let grad = 2.0 * wa * u - w * u / (sigma * sigma) * (-u * u / (2.0 * sigma * sigma)).exp();
        assert!(grad.abs() < 1e-9);
        assert_eq!(clearance_m(sigma, 0.1, wa), None);
    }

    #[test]
    fn the_weight_for_a_clearance_keeps_it_in_every_direction_and_no_more_than_needed() {
        // The learned red term of the rt test: principal sigmas 63 and 41 mm.
        let theta = nalgebra::Matrix2::new(0.0036, 0.0008, 0.0008, 0.0020);
        let eig = theta.symmetric_eigenvalues();
        let (need, wa) = (0.14, 100.0);
        let w = weight_for_clearance([eig[0], eig[1]], need, wa);
        let inv = theta.try_inverse().unwrap();
        let mut least = f64::INFINITY;
        for k in 0..3600 {
            let a = k as f64 * std::f64::consts::PI / 3600.0;
            let e = nalgebra::Vector2::new(a.cos(), a.sin());
            let var = 1.0 / (e.transpose() * inv * e)[0];
            least = least.min(clearance_m(var.sqrt(), w, wa).unwrap());
        }
        // Binding in the narrow direction, within the angular sampling.
        assert!(least >= need - 1e-9 && least < need + 1e-6, "{least}");
    }
}
