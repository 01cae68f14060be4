//! Expected deviation of a Gaussian estimate from a value level (paper 000,
//! section III.B).
//!
//! For `f(x) ~ N(mu, sigma^2)` and a level `f_bar`, the improvement and the
//! degradation from `f_bar` are (eq. 4)
//!
//! ```text
//! D+(x, f_bar) = max(f(x) - f_bar, 0)        D-(x, f_bar) = max(f_bar - f(x), 0)
//! ```
//!
//! and their expectations have the closed form (eq. 5)
//!
//! ```text
//! ED(x, f_bar) = sigma (u Phi(u) + phi(u)),   u+ = (mu - f_bar) / sigma,   u- = (f_bar - mu) / sigma
//! ```
//!
//! (`Phi`, `phi`: the standard normal CDF and density). The expected
//! improved and degraded values towards `f_bar` are (eq. 6)
//!
//! ```text
//! mu+(x, f_bar) = f_bar + ED+(x, f_bar)      mu-(x, f_bar) = f_bar - ED-(x, f_bar)
//! ```
//!
//! With `sigma = 0` the estimate is exact: `ED+ = max(mu - f_bar, 0)` (and
//! likewise `ED-`), which is also the limit of the formula.
//!
//! The partial derivatives with respect to `mu` and `sigma` (for the
//! searches that climb these surfaces) follow from
//! `d/du (u Phi(u) + phi(u)) = Phi(u)`:
//!
//! ```text
//! dED+/dmu = Phi(u+)    dED+/dsigma = phi(u+)
//! dED-/dmu = -Phi(u-)   dED-/dsigma = phi(u-)
//! ```

/// `1 / sqrt(2 pi)`.
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// Standard normal density.
pub fn normal_pdf(u: f64) -> f64 {
    FRAC_1_SQRT_2PI * (-0.5 * u * u).exp()
}

/// Standard normal CDF, through `erfc` (accurate in both tails).
pub fn normal_cdf(u: f64) -> f64 {
    0.5 * libm::erfc(-u * std::f64::consts::FRAC_1_SQRT_2)
}

/// `E[max(z + u, 0)]` for `z ~ N(0, 1)` times nothing: `u Phi(u) + phi(u)`.
fn expected_positive_part(u: f64) -> f64 {
    u * normal_cdf(u) + normal_pdf(u)
}

/// An expected deviation and its partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deviation {
    /// The expectation (eq. 5).
    pub value: f64,
    /// Its derivative with respect to the mean.
    pub d_mu: f64,
    /// Its derivative with respect to the standard deviation.
    pub d_sigma: f64,
}

/// Expected improvement `ED+(x, f_bar)` of `N(mu, sigma^2)` over `f_bar`.
/// `sigma` must be >= 0 (a negative one is treated as 0).
pub fn expected_improvement(mu: f64, sigma: f64, f_bar: f64) -> Deviation {
    deviation(mu - f_bar, sigma, 1.0)
}

/// Expected degradation `ED-(x, f_bar)` of `N(mu, sigma^2)` below `f_bar`.
pub fn expected_degradation(mu: f64, sigma: f64, f_bar: f64) -> Deviation {
    deviation(f_bar - mu, sigma, -1.0)
}

/// `E[max(d + sigma z, 0)]` with `d` the signed distance; `sign` is
/// `d d / d mu`.
fn deviation(d: f64, sigma: f64, sign: f64) -> Deviation {
    if sigma <= 0.0 {
        let above = d > 0.0;
        return Deviation {
            value: d.max(0.0),
            d_mu: if above { sign } else { 0.0 },
            d_sigma: 0.0,
        };
    }
    let u = d / sigma;
    Deviation {
        value: sigma * expected_positive_part(u),
        d_mu: sign * normal_cdf(u),
        d_sigma: normal_pdf(u),
    }
}

/// Expected improved value `mu+(x, f_bar) = f_bar + ED+` (eq. 6).
pub fn expected_improved_value(mu: f64, sigma: f64, f_bar: f64) -> f64 {
    f_bar + expected_improvement(mu, sigma, f_bar).value
}

/// Expected degraded value `mu-(x, f_bar) = f_bar - ED-` (eq. 6).
pub fn expected_degraded_value(mu: f64, sigma: f64, f_bar: f64) -> f64 {
    f_bar - expected_degradation(mu, sigma, f_bar).value
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn the_closed_forms_agree_with_monte_carlo() {
        // 2e6 samples: the Monte-Carlo standard error of a mean of
        // max(f - f_bar, 0) is below sigma / sqrt(n) = 7e-4 sigma.
        let n = 2_000_000;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let z: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
        for &(mu, sigma, f_bar) in &[
            (0.9, 0.05, 0.92),
            (0.5, 0.3, 0.8),
            (0.95, 0.01, 0.8),
            (-0.2, 1.0, 0.0),
            (0.8, 0.2, 0.8),
        ] {
            let (mut imp, mut deg) = (0.0, 0.0);
            for &zi in &z {
                let f = mu + sigma * zi;
                imp += (f - f_bar).max(0.0);
                deg += (f_bar - f).max(0.0);
            }
            let (imp, deg) = (imp / n as f64, deg / n as f64);
            let tol = 4.0 * sigma / (n as f64).sqrt();
            let ei = expected_improvement(mu, sigma, f_bar).value;
            let ed = expected_degradation(mu, sigma, f_bar).value;
            assert!(
                (ei - imp).abs() < tol,
                "ED+ {ei} vs MC {imp} at {mu} {sigma} {f_bar}"
            );
            assert!(
                (ed - deg).abs() < tol,
                "ED- {ed} vs MC {deg} at {mu} {sigma} {f_bar}"
            );
            // E[f - f_bar] = ED+ - ED-, exactly.
            assert!((ei - ed - (mu - f_bar)).abs() < 1e-14);
            assert!(
                (expected_degraded_value(mu, sigma, f_bar) - (f_bar - deg)).abs() < tol,
                "mu-"
            );
            assert!(
                (expected_improved_value(mu, sigma, f_bar) - (f_bar + imp)).abs() < tol,
                "mu+"
            );
        }
    }

    #[test]
    fn the_derivatives_match_finite_differences() {
        let h = 1e-6;
        for &(mu, sigma, f_bar) in &[(0.9, 0.05, 0.92), (0.5, 0.3, 0.8), (0.1, 0.7, -0.3)] {
            for f in [expected_improvement, expected_degradation] {
                let d = f(mu, sigma, f_bar);
                let dmu =
                    (f(mu + h, sigma, f_bar).value - f(mu - h, sigma, f_bar).value) / (2.0 * h);
                let ds =
                    (f(mu, sigma + h, f_bar).value - f(mu, sigma - h, f_bar).value) / (2.0 * h);
                assert!((d.d_mu - dmu).abs() < 1e-8, "{} vs {dmu}", d.d_mu);
                assert!((d.d_sigma - ds).abs() < 1e-8, "{} vs {ds}", d.d_sigma);
            }
        }
    }

    #[test]
    fn a_certain_estimate_deviates_by_its_distance_and_the_cdf_keeps_its_tails() {
        assert_eq!(expected_improvement(0.9, 0.0, 0.8).value, 0.9 - 0.8);
        assert_eq!(expected_improvement(0.7, 0.0, 0.8).value, 0.0);
        assert_eq!(expected_degradation(0.7, 0.0, 0.8).value, 0.8 - 0.7);
        // The formula tends to the same limit.
        assert!((expected_improvement(0.9, 1e-9, 0.8).value - 0.1).abs() < 1e-12);
        // Far tail: erfc keeps relative accuracy where 1 - erf would be 0.
        let p = normal_cdf(-10.0);
        assert!((p / 7.619_853_024_160_527e-24 - 1.0).abs() < 1e-12, "{p}");
        assert_eq!(normal_cdf(0.0), 0.5);
    }
}
