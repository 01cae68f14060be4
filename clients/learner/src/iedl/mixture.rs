//! The reward model for a piecewise reward (paper 001, section 6.2): one GP
//! per outcome, combined as a Gaussian mixture.
//!
//! The grasp reward (paper 000, eq. 10) is `1 - displacement` for a grasp,
//! 0 for a miss and -1 for a collision or leaving the workspace: not a
//! draw from one GP. The papers fit "GPR for each component and combine
//! the predictions in a Gaussian mixture model", with wide kernels for the
//! successful trials (0.2 on the object location, 0.02 on the motion
//! parameters) and narrow ones for the failed trials (0.02 and 0.002), but
//! do not say how the components are weighted. Here:
//!
//! - `success`: a GP on the successful trials' rewards; `failure`: a GP on
//!   the failed trials' rewards (0 or -1).
//! - Each component's *support* at `x` is how much its data explains there,
//!   `c(x) = 1 - sigma_c^2(x) / s_f,c^2` in [0, 1] (0 far from its trials, 1
//!   on a noise-free one).
//! - Weights `pi_c = c_c / (c_s + c_f)`; with no support at all (no trial
//!   anywhere near) the model returns the prior of the success GP (its
//!   prior mean and variance), which the decision rule then reads as
//!   "unknown".
//! - The mixture's first two moments: `mu = sum pi_c mu_c`,
//!   `sigma^2 = sum pi_c (sigma_c^2 + mu_c^2) - mu^2`; the expected
//!   deviations (eq. 5) are taken of the Gaussian with these moments.
//!
//! A failure therefore carves a narrow hole into the success surface where
//! it happened, and the hole's edge is uncertain (both weights between 0
//! and 1, means far apart: a large mixture variance), which is what keeps
//! the safe search (eq. 9) away from it.

use super::gp::{ArdKernel, GpError, IncrementalGp, Prediction};

/// A trial's outcome class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The reward came from the success branch (a grasp).
    Success,
    /// A miss, a collision or a workspace failure.
    Failure,
}

/// Two GPs, one per outcome class.
#[derive(Debug, Clone)]
pub struct RewardModel {
    success: IncrementalGp,
    failure: IncrementalGp,
    success_prior_from_data: bool,
}

/// The mixture's prediction with its gradients.
#[derive(Debug, Clone, PartialEq)]
pub struct MixturePrediction {
    /// Mixture mean and variance.
    pub prediction: Prediction,
    /// Weight of the success component, in [0, 1].
    pub success_weight: f64,
    /// d mean / d x.
    pub d_mean: Vec<f64>,
    /// d std / d x (0 where the std is 0).
    pub d_std: Vec<f64>,
}

impl RewardModel {
    /// Two empty GPs; both kernels must have the same input dimension.
    pub fn new(success: ArdKernel, failure: ArdKernel) -> Result<Self, GpError> {
        if success.widths.len() != failure.widths.len() {
            return Err(GpError::Dimension {
                got: failure.widths.len(),
                want: success.widths.len(),
            });
        }
        Ok(Self {
            success: IncrementalGp::new(success)?,
            failure: IncrementalGp::new(failure)?,
            success_prior_from_data: false,
        })
    }

    /// Let the success GP's prior mean follow the mean of the successful
    /// rewards (scikit-learn's `normalize_y` without the scaling) instead
    /// of its kernel's fixed value: away from the trials it then predicts
    /// the typical grasp, not a miss.
    pub fn with_success_prior_from_data(mut self) -> Self {
        self.success_prior_from_data = true;
        self
    }

    /// Input dimensions.
    pub fn dim(&self) -> usize {
        self.success.dim()
    }

    /// Trials held: (successes, failures).
    pub fn len(&self) -> (usize, usize) {
        (self.success.len(), self.failure.len())
    }

    /// The component GPs.
    pub fn components(&self) -> (&IncrementalGp, &IncrementalGp) {
        (&self.success, &self.failure)
    }

    /// Adds a trial to its component.
    pub fn add(&mut self, x: &[f64], reward: f64, outcome: Outcome) -> Result<(), GpError> {
        match outcome {
            Outcome::Success => {
                self.success.add(x, reward)?;
                if self.success_prior_from_data {
                    self.success.set_prior_mean(self.success.target_mean())?;
                }
                Ok(())
            }
            Outcome::Failure => self.failure.add(x, reward),
        }
    }

    /// The mixture at `x`, with gradients.
    pub fn predict(&self, x: &[f64]) -> Result<MixturePrediction, GpError> {
        let dim = self.dim();
        let (mut dms, mut dss) = (vec![0.0; dim], vec![0.0; dim]);
        let (mut dmf, mut dsf) = (vec![0.0; dim], vec![0.0; dim]);
        let s = self.success.predict_with_gradient(x, &mut dms, &mut dss)?;
        let f = self.failure.predict_with_gradient(x, &mut dmf, &mut dsf)?;
        let (vs0, vf0) = (
            self.success.kernel().signal_variance,
            self.failure.kernel().signal_variance,
        );
        let cs = (1.0 - s.variance / vs0).clamp(0.0, 1.0);
        let cf = (1.0 - f.variance / vf0).clamp(0.0, 1.0);
        let total = cs + cf;
        if total <= 1e-12 {
            // Nothing known near x: the success prior.
            let p = self.success.kernel();
            return Ok(MixturePrediction {
                prediction: Prediction {
                    mean: p.prior_mean,
                    variance: p.signal_variance,
                },
                success_weight: 1.0,
                d_mean: vec![0.0; dim],
                d_std: vec![0.0; dim],
            });
        }
        let ps = cs / total;
        let pf = 1.0 - ps;
        let mean = ps * s.mean + pf * f.mean;
        let second = ps * (s.variance + s.mean * s.mean) + pf * (f.variance + f.mean * f.mean);
        let variance = (second - mean * mean).max(0.0);
        let std = variance.sqrt();
        let (sd_s, sd_f) = (s.std(), f.std());
        let mut d_mean = vec![0.0; dim];
        let mut d_std = vec![0.0; dim];
        for d in 0..dim {
            // d var_c = 2 sigma_c d sigma_c;  d c_c = -d var_c / s_f,c^2.
            let dvs = 2.0 * sd_s * dss[d];
            let dvf = 2.0 * sd_f * dsf[d];
            let dcs = -dvs / vs0;
            let dcf = -dvf / vf0;
            // ps = cs / (cs + cf) (clamps inactive away from their bounds).
            let dps = (dcs * cf - cs * dcf) / (total * total);
            let dm = dps * (s.mean - f.mean) + ps * dms[d] + pf * dmf[d];
            let dsecond = dps * ((s.variance + s.mean * s.mean) - (f.variance + f.mean * f.mean))
                + ps * (dvs + 2.0 * s.mean * dms[d])
                + pf * (dvf + 2.0 * f.mean * dmf[d]);
            d_mean[d] = dm;
            d_std[d] = if std > 0.0 {
                (dsecond - 2.0 * mean * dm) / (2.0 * std)
            } else {
                0.0
            };
        }
        Ok(MixturePrediction {
            prediction: Prediction { mean, variance },
            success_weight: ps,
            d_mean,
            d_std,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's widths: 2-D location, 2-D offsets.
    fn model() -> RewardModel {
        let k = |loc: f64, act: f64, prior_mean: f64| ArdKernel {
            signal_variance: 1.0,
            widths: vec![loc, loc, act, act],
            noise_variance: 1e-4,
            prior_mean,
        };
        RewardModel::new(k(0.2, 0.02, 0.0), k(0.02, 0.002, 0.0)).unwrap()
    }

    #[test]
    fn far_from_every_trial_the_model_is_the_prior_and_near_successes_it_is_their_gp() {
        let mut m = model();
        let p = m.predict(&[0.35, 0.0, 0.1, 0.0]).unwrap();
        assert_eq!((p.prediction.mean, p.prediction.variance), (0.0, 1.0));
        m.add(&[0.35, 0.0, 0.1, 0.0], 0.92, Outcome::Success)
            .unwrap();
        m.add(&[0.35, 0.0, 0.12, 0.0], 0.95, Outcome::Success)
            .unwrap();
        let p = m.predict(&[0.35, 0.0, 0.11, 0.0]).unwrap();
        let s = m.components().0.predict(&[0.35, 0.0, 0.11, 0.0]).unwrap();
        assert_eq!(p.success_weight, 1.0);
        assert!((p.prediction.mean - s.mean).abs() < 1e-15);
        assert!((p.prediction.variance - s.variance).abs() < 1e-15);
    }

    #[test]
    fn a_failure_carves_a_narrow_uncertain_hole_into_the_success_surface() {
        let mut m = model();
        for k in 0..5 {
            m.add(
                &[0.35, 0.0, 0.08 + 0.01 * k as f64, 0.0],
                0.95,
                Outcome::Success,
            )
            .unwrap();
        }
        m.add(&[0.35, 0.0, 0.1, 0.0], -1.0, Outcome::Failure)
            .unwrap();
        let at = m.predict(&[0.35, 0.0, 0.1, 0.0]).unwrap();
        let edge = m.predict(&[0.35, 0.0, 0.1025, 0.0]).unwrap();
        let away = m.predict(&[0.35, 0.0, 0.115, 0.0]).unwrap();
        assert!(at.prediction.mean < 0.0, "{at:?}");
        assert!(edge.prediction.std() > 0.3, "{edge:?}");
        assert!(
            away.prediction.mean > 0.9 && away.success_weight > 0.99,
            "{away:?}"
        );
    }

    #[test]
    fn the_mixture_gradients_match_finite_differences() {
        let mut m = model();
        for k in 0..5 {
            m.add(
                &[0.35, 0.01 * k as f64, 0.08 + 0.01 * k as f64, 0.0],
                0.9,
                Outcome::Success,
            )
            .unwrap();
        }
        m.add(&[0.35, 0.02, 0.1, 0.001], -1.0, Outcome::Failure)
            .unwrap();
        let h = 1e-7;
        for q in [[0.35, 0.02, 0.1015, 0.0], [0.36, 0.015, 0.095, 0.002]] {
            let p = m.predict(&q).unwrap();
            for d in 0..4 {
                let (mut a, mut b) = (q, q);
                a[d] += h;
                b[d] -= h;
                let (pa, pb) = (m.predict(&a).unwrap(), m.predict(&b).unwrap());
                let fm = (pa.prediction.mean - pb.prediction.mean) / (2.0 * h);
                let fs = (pa.prediction.std() - pb.prediction.std()) / (2.0 * h);
                assert!(
                    (p.d_mean[d] - fm).abs() < 1e-4 * fm.abs().max(1.0),
                    "mean x{d}: {} vs {fm}",
                    p.d_mean[d]
                );
                assert!(
                    (p.d_std[d] - fs).abs() < 1e-4 * fs.abs().max(1.0),
                    "std x{d}: {} vs {fs}",
                    p.d_std[d]
                );
            }
        }
    }
}
