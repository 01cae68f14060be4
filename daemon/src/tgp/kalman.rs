//! Linear Kalman filter and horizon prediction for moving obstacles
//! (paper 002, section 5: "Extension to dynamic environments").
//!
//! The object tracker gives a noisy position `y_j(k)` of each obstacle in the
//! table plane once per task-generation cycle. A [`KalmanTrack`] filters it
//! into `y^_{j,0}(k)` (the feedback term, eq. 5) and [`KalmanTrack::predict_horizon`]
//! extrapolates `y^_{j,1}(k) .. y^_{j,t_p}(k)` with the same linear model
//! (the feedforward term, eq. 6). [`UncertaintySampler`] then draws the `n_s`
//! samples `y~_{j,t,s}(k) ~ N(y^_{j,t}(k), sigma_t^2 I)` with the uncertainty
//! bound `sigma_t = sigma_a * t + sigma_b` that the MPC of eq. 7 sums over.
//!
//! Pure: no IPC, no OS. Everything after construction is allocation-free.
//!
//! # Model (constant velocity, table plane)
//!
//! State `x = [p_x, p_y, v_x, v_y]` (m, m, m/s, m/s), measurement
//! `z = [p_x, p_y]` (m), both in the table frame the tracker reports in.
//! With period `dt = dt_s`:
//!
//! ```text
//! x(k+1) = F x(k) + w(k),   F = [ I2  dt*I2 ]     w ~ N(0, Q)
//!                               [ 0   I2    ]
//! z(k)   = H x(k) + v(k),   H = [ I2  0 ]         v ~ N(0, R),  R = sigma_meas^2 I2
//! ```
//!
//! Process noise is the discrete white-noise-acceleration model: a constant
//! acceleration `a ~ N(0, sigma_acc^2)` per axis held over each period, which
//! enters through `G = [dt^2/2, dt]^T`, so per axis `Q_axis = sigma_acc^2 G G^T`
//! and, in the interleaved-by-derivative state order used here,
//!
//! ```text
//! Q = sigma_acc^2 [ dt^4/4 I2   dt^3/2 I2 ]
//!                 [ dt^3/2 I2   dt^2   I2 ]
//! ```
//!
//! This is exactly filterpy's
//! `Q_discrete_white_noise(dim=2, dt, var=sigma_acc^2, block_size=2, order_by_dim=False)`
//! (checked against it in `tests/daemon/kalman_golden.rs`).
//!
//! A track starts from its first measurement `z0` with
//! `x0 = [z0, 0, 0]` and `P0 = diag(sigma_meas^2, sigma_meas^2, sigma_v0^2, sigma_v0^2)`.
//!
//! Predict: `x <- F x`, `P <- F P F^T + Q`.
//! Update (Joseph form, as filterpy's `KalmanFilter.update`):
//! `y = z - H x`, `S = H P H^T + R`, `K = P H^T S^-1`, `x <- x + K y`,
//! `P <- (I - K H) P (I - K H)^T + K R K^T`, then `P <- (P + P^T) / 2` so it
//! stays exactly symmetric.
//!
//! # Horizon and uncertainty samples
//!
//! For `t = 1..=t_p` (steps of `dt_s`): mean `y^_t = p + v * t * dt` (the mean
//! of `F^t x`), bound `sigma_t = sigma_a * t + sigma_b` (metres, a standard
//! deviation per axis; the paper sets sigma_a, sigma_b empirically and does not
//! use the filter covariance here), and `n_s` samples per step.
//!
//! Samples are **independent draws** for every `(t, s)`: the paper writes each
//! `y~_{j,t,s}(k) = N(y^_{j,t}(k), sigma_t)` as its own marginal and eq. 6
//! averages over `s` separately at every `t`, so it never ties sample `s` at
//! step `t` to sample `s` at step `t+1`; it does not describe trajectories.
//! Independent draws are the literal reading; sample index `s` therefore
//! carries no meaning across steps.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Matrix4x2, Vector2, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;

/// Largest prediction horizon `t_p` a [`Prediction`] holds, steps.
pub const MAX_HORIZON: usize = 32;
/// Largest number of samples per step `n_s` a [`Prediction`] holds.
pub const MAX_SAMPLES: usize = 32;

/// Filter state `[p_x_m, p_y_m, v_x_m_s, v_y_m_s]`, table frame.
pub type State = Vector4<f64>;
/// State covariance (m^2, m^2/s, m^2/s^2 blocks).
pub type StateCov = Matrix4<f64>;
/// A position in the table plane, m.
pub type Position = Vector2<f64>;

/// Parameters of the obstacle filter and of the horizon prediction.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanConfig {
    /// Filter period (one prediction step), s. The task-generation period.
    pub dt_s: f64,
    /// Standard deviation of the white-noise acceleration per axis, m/s^2.
    pub process_accel_std_m_s2: f64,
    /// Standard deviation of the tracker's position measurement per axis, m.
    pub measurement_std_m: f64,
    /// Prior standard deviation of the velocity of a new track per axis, m/s.
    pub initial_velocity_std_m_s: f64,
    /// Prediction horizon `t_p`, steps of `dt_s` (1..=[`MAX_HORIZON`]).
    pub horizon_steps: usize,
    /// Samples per predicted step `n_s` (1..=[`MAX_SAMPLES`]).
    pub samples_per_step: usize,
    /// Growth of the uncertainty bound `sigma_a`, m per step.
    pub sigma_a_m_per_step: f64,
    /// Offset of the uncertainty bound `sigma_b`, m.
    pub sigma_b_m: f64,
    /// Seed of the sampler's ChaCha8 generator.
    pub seed: u64,
}

impl Default for KalmanConfig {
    /// 50 Hz, a hand-moved object (2 m/s^2), 5 mm tracker noise, horizon 5
    /// (as in the paper's Fig. 6), 10 samples per step, 1 cm + 1 cm/step bound.
    fn default() -> Self {
        Self {
            dt_s: 0.02,
            process_accel_std_m_s2: 2.0,
            measurement_std_m: 0.005,
            initial_velocity_std_m_s: 0.5,
            horizon_steps: 5,
            samples_per_step: 10,
            sigma_a_m_per_step: 0.01,
            sigma_b_m: 0.01,
            seed: 0,
        }
    }
}

/// A [`KalmanConfig`] field with an invalid value.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum KalmanConfigError {
    /// The field must be finite and strictly positive.
    #[error("kalman config: `{field}` = {value} must be finite and > 0")]
    NotPositive {
        /// Field name as in [`KalmanConfig`].
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// The field must be finite and not negative.
    #[error("kalman config: `{field}` = {value} must be finite and >= 0")]
    Negative {
        /// Field name as in [`KalmanConfig`].
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// The count is outside `1..=max`.
    #[error("kalman config: `{field}` = {value} must be in 1..={max}")]
    OutOfRange {
        /// Field name as in [`KalmanConfig`].
        field: &'static str,
        /// Offending value.
        value: usize,
        /// Largest accepted value (the buffer capacity).
        max: usize,
    },
}

impl KalmanConfigError {
    /// Name of the offending [`KalmanConfig`] field.
    pub fn field(&self) -> &'static str {
        match *self {
            Self::NotPositive { field, .. }
            | Self::Negative { field, .. }
            | Self::OutOfRange { field, .. } => field,
        }
    }
}

impl KalmanConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), KalmanConfigError> {
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(KalmanConfigError::NotPositive { field, value })
            }
        };
        let non_negative = |field, value: f64| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(KalmanConfigError::Negative { field, value })
            }
        };
        let count = |field, value: usize, max: usize| {
            if (1..=max).contains(&value) {
                Ok(())
            } else {
                Err(KalmanConfigError::OutOfRange { field, value, max })
            }
        };
        positive("dt_s", self.dt_s)?;
        non_negative("process_accel_std_m_s2", self.process_accel_std_m_s2)?;
        positive("measurement_std_m", self.measurement_std_m)?;
        non_negative("initial_velocity_std_m_s", self.initial_velocity_std_m_s)?;
        count("horizon_steps", self.horizon_steps, MAX_HORIZON)?;
        count("samples_per_step", self.samples_per_step, MAX_SAMPLES)?;
        non_negative("sigma_a_m_per_step", self.sigma_a_m_per_step)?;
        non_negative("sigma_b_m", self.sigma_b_m)?;
        Ok(())
    }
}

/// The constant-velocity model built from a validated [`KalmanConfig`]:
/// `F`, `H`, `Q`, `R`, the prior of new tracks and the horizon parameters.
/// `Copy`, 0.5 KiB; every [`KalmanTrack`] carries its own copy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CvModel {
    dt_s: f64,
    f: Matrix4<f64>,
    h: Matrix2x4<f64>,
    q: Matrix4<f64>,
    r: Matrix2<f64>,
    measurement_var_m2: f64,
    initial_velocity_var_m2_s2: f64,
    horizon_steps: usize,
    sigma_a_m_per_step: f64,
    sigma_b_m: f64,
}

impl CvModel {
    /// Builds the model; fails if `config` does not validate.
    pub fn new(config: &KalmanConfig) -> Result<Self, KalmanConfigError> {
        config.validate()?;
        let dt = config.dt_s;
        let var = config.process_accel_std_m_s2 * config.process_accel_std_m_s2;
        let i2 = Matrix2::<f64>::identity();
        let mut f = Matrix4::identity();
        f.fixed_view_mut::<2, 2>(0, 2).copy_from(&(i2 * dt));
        let mut h = Matrix2x4::zeros();
        h.fixed_view_mut::<2, 2>(0, 0).copy_from(&i2);
        let (q_pp, q_pv, q_vv) = (
            0.25 * dt * dt * dt * dt * var,
            0.5 * dt * dt * dt * var,
            dt * dt * var,
        );
        let mut q = Matrix4::zeros();
        q.fixed_view_mut::<2, 2>(0, 0).copy_from(&(i2 * q_pp));
        q.fixed_view_mut::<2, 2>(0, 2).copy_from(&(i2 * q_pv));
        q.fixed_view_mut::<2, 2>(2, 0).copy_from(&(i2 * q_pv));
        q.fixed_view_mut::<2, 2>(2, 2).copy_from(&(i2 * q_vv));
        let measurement_var_m2 = config.measurement_std_m * config.measurement_std_m;
        Ok(Self {
            dt_s: dt,
            f,
            h,
            q,
            r: i2 * measurement_var_m2,
            measurement_var_m2,
            initial_velocity_var_m2_s2: config.initial_velocity_std_m_s
                * config.initial_velocity_std_m_s,
            horizon_steps: config.horizon_steps,
            sigma_a_m_per_step: config.sigma_a_m_per_step,
            sigma_b_m: config.sigma_b_m,
        })
    }

    /// Period of one step, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    /// State transition `F`.
    pub fn f(&self) -> &Matrix4<f64> {
        &self.f
    }
    /// Measurement matrix `H`.
    pub fn h(&self) -> &Matrix2x4<f64> {
        &self.h
    }
    /// Process noise `Q` (see the module docs).
    pub fn q(&self) -> &Matrix4<f64> {
        &self.q
    }
    /// Measurement noise `R = sigma_meas^2 I2`, m^2.
    pub fn r(&self) -> &Matrix2<f64> {
        &self.r
    }
    /// Prediction horizon `t_p`, steps.
    pub fn horizon_steps(&self) -> usize {
        self.horizon_steps
    }
    /// Uncertainty bound `sigma_t = sigma_a * t + sigma_b` at step `t`, m.
    pub fn sigma_t_m(&self, t: usize) -> f64 {
        self.sigma_a_m_per_step * t as f64 + self.sigma_b_m
    }
    /// Prior covariance `P0` of a track started from one measurement.
    pub fn initial_covariance(&self) -> StateCov {
        StateCov::from_diagonal(&Vector4::new(
            self.measurement_var_m2,
            self.measurement_var_m2,
            self.initial_velocity_var_m2_s2,
            self.initial_velocity_var_m2_s2,
        ))
    }
}

/// Why [`KalmanTrack::update`] rejected a measurement; the track is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum KalmanUpdateError {
    /// The measurement has a NaN or infinite coordinate.
    #[error("measurement is not finite")]
    NonFiniteMeasurement,
    /// The innovation covariance `S` could not be inverted (only possible if
    /// the state covariance has become non-finite).
    #[error("innovation covariance is singular or not finite")]
    SingularInnovation,
}

/// One obstacle's filter: state, covariance and its model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanTrack {
    model: CvModel,
    x: State,
    p: StateCov,
    predictions_since_update: u32,
}

impl KalmanTrack {
    /// Starts a track at the first measurement `z0_m` with zero velocity and
    /// the model's prior covariance (module docs).
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn from_measurement(model: &CvModel, z0_m: &Position) -> Self {
        Self::from_state(
            model,
            &State::new(z0_m.x, z0_m.y, 0.0, 0.0),
            &model.initial_covariance(),
        )
    }

    /// A track with an explicit state and covariance.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn from_state(model: &CvModel, x: &State, p: &StateCov) -> Self {
        Self {
            model: *model,
            x: *x,
            p: *p,
            predictions_since_update: 0,
        }
    }

    /// Advances one period: `x <- F x`, `P <- F P F^T + Q`.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn predict(&mut self) {
        let f = &self.model.f;
        self.x = f * self.x;
        let p = f * self.p * f.transpose() + self.model.q;
        self.p = symmetrize(&p);
        self.predictions_since_update = self.predictions_since_update.saturating_add(1);
    }

    /// Corrects with a tracker measurement `z_m` (Joseph form, module docs).
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn update(&mut self, z_m: &Position) -> Result<(), KalmanUpdateError> {
        if !(z_m.x.is_finite() && z_m.y.is_finite()) {
            return Err(KalmanUpdateError::NonFiniteMeasurement);
        }
        let m = &self.model;
        let y = z_m - m.h * self.x;
        let pht: Matrix4x2<f64> = self.p * m.h.transpose();
        let s = m.h * pht + m.r;
        let si = s
            .try_inverse()
            .filter(|si| si.iter().all(|v| v.is_finite()))
            .ok_or(KalmanUpdateError::SingularInnovation)?;
        let k = pht * si;
        let i_kh = Matrix4::identity() - k * m.h;
        let p = i_kh * self.p * i_kh.transpose() + k * m.r * k.transpose();
        self.x += k * y;
        self.p = symmetrize(&p);
        self.predictions_since_update = 0;
        Ok(())
    }

    /// Squared Mahalanobis distance `y^T S^-1 y` of `z_m` from the predicted
    /// measurement, for the tracker's gating (chi-square with 2 degrees of
    /// freedom: 9.21 is the 99 % gate). Call after [`predict`](Self::predict)
    /// and before [`update`](Self::update). `f64::INFINITY` if `z_m` is not
    /// finite or `S` cannot be inverted, so such a measurement never gates in.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn innovation_mahalanobis2(&self, z_m: &Position) -> f64 {
        if !(z_m.x.is_finite() && z_m.y.is_finite()) {
            return f64::INFINITY;
        }
        let m = &self.model;
        let y = z_m - m.h * self.x;
        let s = m.h * self.p * m.h.transpose() + m.r;
        match s.try_inverse() {
            Some(si) => {
                let d2 = (y.transpose() * si * y)[0];
                if d2.is_finite() { d2 } else { f64::INFINITY }
            }
            None => f64::INFINITY,
        }
    }

    /// Filtered position `y^_{j,0}(k)`, m.
    pub fn position_m(&self) -> Position {
        Position::new(self.x[0], self.x[1])
    }
    /// Filtered velocity, m/s.
    pub fn velocity_m_s(&self) -> Vector2<f64> {
        Vector2::new(self.x[2], self.x[3])
    }
    /// Full state `[p_x, p_y, v_x, v_y]`.
    pub fn state(&self) -> &State {
        &self.x
    }
    /// State covariance `P`.
    pub fn covariance(&self) -> &StateCov {
        &self.p
    }
    /// Position block of `P`, m^2.
    pub fn position_covariance_m2(&self) -> Matrix2<f64> {
        self.p.fixed_view::<2, 2>(0, 0).into_owned()
    }
    /// Predictions since the last accepted update (for the tracker to drop
    /// tracks that coast too long).
    pub fn predictions_since_update(&self) -> u32 {
        self.predictions_since_update
    }
    /// The model this track runs.
    pub fn model(&self) -> &CvModel {
        &self.model
    }

    /// Writes the predicted mean position `y^_t = p + v t dt` and the bound
    /// `sigma_t` for `t = 1..=t_p` into `out` and clears its samples (fill
    /// them with [`UncertaintySampler::sample`]). Does not change the track.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn predict_horizon<const H: usize, const S: usize>(&self, out: &mut Prediction<H, S>) {
        let steps = self.model.horizon_steps.min(H);
        let p = self.position_m();
        let v = self.velocity_m_s();
        for t in 1..=steps {
            out.mean_m[t - 1] = p + v * (t as f64 * self.model.dt_s);
            out.sigma_m[t - 1] = self.model.sigma_t_m(t);
        }
        out.steps = steps;
        out.samples = 0;
    }
}

fn symmetrize(p: &StateCov) -> StateCov {
    (p + p.transpose()) * 0.5
}

/// A preallocated horizon prediction: `H` steps of mean, bound and up to `S`
/// samples each. Index `t - 1` holds prediction step `t`.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction<const H: usize = MAX_HORIZON, const S: usize = MAX_SAMPLES> {
    steps: usize,
    samples: usize,
    mean_m: [Position; H],
    sigma_m: [f64; H],
    samples_m: [[Position; S]; H],
}

impl<const H: usize, const S: usize> Default for Prediction<H, S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const H: usize, const S: usize> Prediction<H, S> {
    /// An empty prediction (16 KiB at the default capacities; box it if the
    /// stack is tight).
    pub fn new() -> Self {
        Self {
            steps: 0,
            samples: 0,
            mean_m: [Position::zeros(); H],
            sigma_m: [0.0; H],
            samples_m: [[Position::zeros(); S]; H],
        }
    }
    /// Number of predicted steps `t_p` (0 before the first prediction).
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// Samples per step `n_s` currently held (0 until sampled).
    pub fn samples_per_step(&self) -> usize {
        self.samples
    }
    /// Mean positions `y^_1 .. y^_{t_p}`, m.
    pub fn means_m(&self) -> &[Position] {
        &self.mean_m[..self.steps]
    }
    /// Bounds `sigma_1 .. sigma_{t_p}`, m.
    pub fn sigmas_m(&self) -> &[f64] {
        &self.sigma_m[..self.steps]
    }
    /// The `n_s` samples of step `t` (1-based), m; empty if `t` is outside
    /// `1..=steps()`.
    pub fn samples_m(&self, t: usize) -> &[Position] {
        if (1..=self.steps).contains(&t) {
            &self.samples_m[t - 1][..self.samples]
        } else {
            &[]
        }
    }
}

/// Draws the uncertainty samples of eq. 6-7 from a seeded ChaCha8 generator.
/// One sampler may serve several tracks; the draws then depend on the order
/// in which the tracks are sampled.
#[derive(Debug, Clone)]
pub struct UncertaintySampler {
    rng: ChaCha8Rng,
    samples_per_step: usize,
}

impl UncertaintySampler {
    /// A sampler seeded with `config.seed`; fails if `config` does not validate.
    pub fn new(config: &KalmanConfig) -> Result<Self, KalmanConfigError> {
        config.validate()?;
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            samples_per_step: config.samples_per_step,
        })
    }

    /// Samples per step `n_s`.
    pub fn samples_per_step(&self) -> usize {
        self.samples_per_step
    }

    /// Fills `n_s` independent samples `mean_t + sigma_t * e`, `e ~ N(0, I2)`,
    /// for each step already in `out` (module docs). Draw order: step by
    /// step, sample by sample, x before y.
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn sample<const H: usize, const S: usize>(&mut self, out: &mut Prediction<H, S>) {
        let n = self.samples_per_step.min(S);
        for t in 0..out.steps {
            let mean = out.mean_m[t];
            let sigma = out.sigma_m[t];
            for s in out.samples_m[t][..n].iter_mut() {
                let ex: f64 = StandardNormal.sample(&mut self.rng);
                let ey: f64 = StandardNormal.sample(&mut self.rng);
                *s = mean + Position::new(ex, ey) * sigma;
            }
        }
        out.samples = n;
    }

    /// [`KalmanTrack::predict_horizon`] followed by [`sample`](Self::sample).
    ///
    /// # Real-time
    /// No allocation, no lock.
    pub fn predict_and_sample<const H: usize, const S: usize>(
        &mut self,
        track: &KalmanTrack,
        out: &mut Prediction<H, S>,
    ) {
        track.predict_horizon(out);
        self.sample(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> CvModel {
        CvModel::new(&KalmanConfig::default()).unwrap()
    }

    #[test]
    fn default_config_validates() {
        assert_eq!(KalmanConfig::default().validate(), Ok(()));
    }

    #[test]
    fn config_validation_names_the_bad_field() {
        type Edit = fn(&mut KalmanConfig);
        let cases: [(&str, Edit); 12] = [
            ("dt_s", |c| c.dt_s = 0.0),
            ("dt_s", |c| c.dt_s = f64::NAN),
            ("process_accel_std_m_s2", |c| {
                c.process_accel_std_m_s2 = -1.0
            }),
            ("measurement_std_m", |c| c.measurement_std_m = 0.0),
            ("initial_velocity_std_m_s", |c| {
                c.initial_velocity_std_m_s = f64::INFINITY
            }),
            ("horizon_steps", |c| c.horizon_steps = 0),
            ("horizon_steps", |c| c.horizon_steps = MAX_HORIZON + 1),
            ("samples_per_step", |c| c.samples_per_step = 0),
            ("samples_per_step", |c| c.samples_per_step = MAX_SAMPLES + 1),
            ("sigma_a_m_per_step", |c| c.sigma_a_m_per_step = -0.1),
            ("sigma_b_m", |c| c.sigma_b_m = f64::NAN),
            ("sigma_b_m", |c| c.sigma_b_m = -1e-3),
        ];
        for (field, edit) in cases {
            let mut c = KalmanConfig::default();
            edit(&mut c);
            let err = c.validate().unwrap_err();
            assert_eq!(err.field(), field, "{err}");
            assert!(err.to_string().contains(field));
            // (Compared as text: a NaN value is not equal to itself.)
            assert_eq!(CvModel::new(&c).unwrap_err().to_string(), err.to_string());
            assert_eq!(
                UncertaintySampler::new(&c).unwrap_err().to_string(),
                err.to_string()
            );
        }
        // Zero noise and zero bound are allowed (a deterministic model).
        let c = KalmanConfig {
            process_accel_std_m_s2: 0.0,
            initial_velocity_std_m_s: 0.0,
            sigma_a_m_per_step: 0.0,
            sigma_b_m: 0.0,
            ..KalmanConfig::default()
        };
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn config_parses_from_toml_and_rejects_unknown_fields() {
        let c: KalmanConfig = toml::from_str(
            "dt_s = 0.02\nprocess_accel_std_m_s2 = 2.0\nmeasurement_std_m = 0.005\n\
             initial_velocity_std_m_s = 0.5\nhorizon_steps = 5\nsamples_per_step = 10\n\
             sigma_a_m_per_step = 0.01\nsigma_b_m = 0.01\nseed = 0\n",
        )
        .unwrap();
        assert_eq!(c, KalmanConfig::default());
        assert!(toml::from_str::<KalmanConfig>("dt = 0.02").is_err());
    }

    #[test]
    fn process_noise_is_the_white_noise_acceleration_model() {
        let c = KalmanConfig {
            dt_s: 0.1,
            process_accel_std_m_s2: 3.0,
            ..KalmanConfig::default()
        };
        let m = CvModel::new(&c).unwrap();
        let g = Vector2::new(0.5 * 0.1 * 0.1, 0.1);
        let q_axis = g * g.transpose() * 9.0;
        for axis in 0..2 {
            for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let q = m.q()[(axis + 2 * i, axis + 2 * j)];
                assert!((q - q_axis[(i, j)]).abs() < 1e-18, "{q}");
            }
        }
        // Axes are uncoupled.
        assert_eq!(m.q()[(0, 1)], 0.0);
        assert_eq!(m.q()[(0, 3)], 0.0);
        assert_eq!(m.q(), &m.q().transpose());
    }

    #[test]
    fn sigma_t_grows_linearly_and_means_extrapolate_the_velocity() {
        let c = KalmanConfig {
            horizon_steps: 7,
            sigma_a_m_per_step: 0.02,
            sigma_b_m: 0.005,
            ..KalmanConfig::default()
        };
        let m = CvModel::new(&c).unwrap();
        let track = KalmanTrack::from_state(
            &m,
            &State::new(0.3, -0.1, 0.5, -0.25),
            &m.initial_covariance(),
        );
        let mut out = Prediction::<MAX_HORIZON, MAX_SAMPLES>::new();
        track.predict_horizon(&mut out);
        assert_eq!(out.steps(), 7);
        assert_eq!(out.samples_per_step(), 0);
        for t in 1..=7 {
            let sigma = out.sigmas_m()[t - 1];
            assert!((sigma - (0.02 * t as f64 + 0.005)).abs() < 1e-15);
            let mean = out.means_m()[t - 1];
            let dt = t as f64 * c.dt_s;
            assert!((mean - Vector2::new(0.3 + 0.5 * dt, -0.1 - 0.25 * dt)).norm() < 1e-15);
            // Same as t predict() steps of the filter itself.
            let mut k = track;
            for _ in 0..t {
                k.predict();
            }
            assert!((k.position_m() - mean).norm() < 1e-14);
        }
        assert!(out.samples_m(0).is_empty() && out.samples_m(8).is_empty());
    }

    #[test]
    fn horizon_is_capped_by_the_buffer_capacity() {
        let c = KalmanConfig {
            horizon_steps: 10,
            samples_per_step: 8,
            ..KalmanConfig::default()
        };
        let m = CvModel::new(&c).unwrap();
        let track = KalmanTrack::from_measurement(&m, &Vector2::new(0.0, 0.0));
        let mut out = Prediction::<4, 3>::new();
        UncertaintySampler::new(&c)
            .unwrap()
            .predict_and_sample(&track, &mut out);
        assert_eq!(out.steps(), 4);
        assert_eq!(out.samples_per_step(), 3);
        assert_eq!(out.samples_m(4).len(), 3);
    }

    #[test]
    fn samples_have_the_predicted_mean_and_sigma_t() {
        let c = KalmanConfig {
            horizon_steps: 4,
            samples_per_step: MAX_SAMPLES,
            sigma_a_m_per_step: 0.03,
            sigma_b_m: 0.01,
            seed: 7,
            ..KalmanConfig::default()
        };
        let m = CvModel::new(&c).unwrap();
        let track = KalmanTrack::from_state(
            &m,
            &State::new(0.4, 0.2, -0.3, 0.6),
            &m.initial_covariance(),
        );
        let mut sampler = UncertaintySampler::new(&c).unwrap();
        let mut out = Prediction::<MAX_HORIZON, MAX_SAMPLES>::new();
        let rounds = 2000;
        let n = (rounds * MAX_SAMPLES) as f64;
        let mut sum = [Vector2::<f64>::zeros(); 4];
        let mut sum2 = [Vector2::<f64>::zeros(); 4];
        // Cross-step product of sample s at t=1 and t=2 (x axis), centred.
        let mut cross = 0.0;
        for _ in 0..rounds {
            sampler.predict_and_sample(&track, &mut out);
            for t in 1..=4 {
                let mean = out.means_m()[t - 1];
                for s in out.samples_m(t) {
                    let d = s - mean;
                    sum[t - 1] += d;
                    sum2[t - 1] += d.component_mul(&d);
                }
            }
            for (a, b) in out.samples_m(1).iter().zip(out.samples_m(2)) {
                cross += (a.x - out.means_m()[0].x) * (b.x - out.means_m()[1].x);
            }
        }
        for t in 1..=4 {
            let sigma = 0.03 * t as f64 + 0.01;
            for axis in 0..2 {
                let mean_err = sum[t - 1][axis] / n;
                let std = (sum2[t - 1][axis] / n).sqrt();
                // 64,000 draws: the standard error of the mean is sigma/253,
                // that of the std about sigma/358.
                assert!(mean_err.abs() < 5.0 * sigma / n.sqrt(), "t={t} {mean_err}");
                assert!((std / sigma - 1.0).abs() < 0.02, "t={t} {std} vs {sigma}");
            }
        }
        // Independent draws per step: correlation across steps is ~0.
        let corr = cross / n / ((0.04) * (0.07));
        assert!(corr.abs() < 0.03, "{corr}");
    }

    #[test]
    fn sampling_is_reproducible_for_a_seed() {
        let c = KalmanConfig {
            seed: 42,
            ..KalmanConfig::default()
        };
        let m = CvModel::new(&c).unwrap();
        let track = KalmanTrack::from_measurement(&m, &Vector2::new(0.1, 0.2));
        let run = |seed: u64| {
            let mut s = UncertaintySampler::new(&KalmanConfig { seed, ..c }).unwrap();
            let mut out = Prediction::<MAX_HORIZON, MAX_SAMPLES>::new();
            s.predict_and_sample(&track, &mut out);
            s.predict_and_sample(&track, &mut out);
            out
        };
        assert_eq!(run(42), run(42));
        assert_ne!(run(42), run(43));
    }

    #[test]
    fn update_pulls_toward_the_measurement_and_shrinks_the_covariance() {
        let m = model();
        let mut k = KalmanTrack::from_measurement(&m, &Vector2::new(0.0, 0.0));
        k.predict();
        k.predict();
        assert_eq!(k.predictions_since_update(), 2);
        let before = k.position_covariance_m2();
        k.update(&Vector2::new(0.01, -0.02)).unwrap();
        assert_eq!(k.predictions_since_update(), 0);
        assert!(k.position_m().x > 0.0 && k.position_m().y < 0.0);
        assert!(k.position_covariance_m2()[(0, 0)] < before[(0, 0)]);
        assert_eq!(k.covariance(), &k.covariance().transpose());
    }

    #[test]
    fn non_finite_measurements_are_rejected_and_never_gate_in() {
        let m = model();
        let mut k = KalmanTrack::from_measurement(&m, &Vector2::new(0.1, 0.1));
        k.predict();
        let before = k;
        let bad = Vector2::new(f64::NAN, 0.0);
        assert_eq!(k.update(&bad), Err(KalmanUpdateError::NonFiniteMeasurement));
        assert_eq!(k, before);
        assert_eq!(k.innovation_mahalanobis2(&bad), f64::INFINITY);
        assert_eq!(k.innovation_mahalanobis2(&Vector2::new(0.1, 0.1)), 0.0);
    }

    #[test]
    fn a_constant_velocity_target_is_tracked_and_covariance_stays_symmetric() {
        let m = model();
        let v = Vector2::new(0.2, -0.1);
        let mut k = KalmanTrack::from_measurement(&m, &Vector2::zeros());
        for step in 1..=500 {
            k.predict();
            let z = v * (step as f64 * m.dt_s());
            k.update(&z).unwrap();
            let p = k.covariance();
            assert_eq!(p, &p.transpose());
            assert!(p.symmetric_eigenvalues().iter().all(|&e| e > 0.0));
        }
        assert!((k.velocity_m_s() - v).norm() < 1e-6, "{}", k.velocity_m_s());
    }
}
