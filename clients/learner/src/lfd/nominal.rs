//! Mimicking (paper 002, section 3): the nominal trajectory zeta^N as the GP
//! mean of several noisy demonstrations, with its variance.
//!
//! Demonstrations of one task take different times, so each is mapped to
//! the phase `s = (t - t_0) / T` in [0, 1] and the three axes are regressed
//! over s independently ([`crate::lfd::gp`], hyperparameters by maximum
//! likelihood per axis). The nominal trajectory is the GP mean sampled at
//! the requested number of phases, timed over the demonstrations' mean
//! duration. Each demonstration contributes at most
//! [`NominalOptions::max_points_per_demo`] samples, evenly spread over its
//! indices, because the fit is cubic in the number of points.

use crate::lfd::demo::Demonstration;
use crate::lfd::gp::{FitOptions, Gp, GpError, Kernel};

/// Why a nominal trajectory cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NominalError {
    /// No demonstrations.
    #[error("no demonstrations to learn from")]
    NoDemonstrations,
    /// A demonstration with fewer than two samples or zero duration.
    #[error("demonstration {index} has {samples} sample(s) over {duration_s} s")]
    Degenerate {
        /// Its index in the input.
        index: usize,
        /// Samples.
        samples: usize,
        /// Duration, s.
        duration_s: f64,
    },
    /// Fewer than two output samples asked for.
    #[error("asked for {0} samples; a trajectory needs at least 2")]
    TooFewSamples(usize),
    /// The regression failed on one axis.
    #[error("axis {axis}: {source}")]
    Gp {
        /// 0, 1, 2 for x, y, z.
        axis: usize,
        /// The GP error.
        source: GpError,
    },
}

/// Options of [`nominal_trajectory`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalOptions {
    /// Samples of the output trajectory.
    pub samples: usize,
    /// Largest number of samples taken from each demonstration.
    pub max_points_per_demo: usize,
    /// Start of the hyperparameter search (normalised targets, phase units).
    pub kernel: Kernel,
    /// GP fitting options.
    pub fit: FitOptions,
    /// Align the demonstrations in time by DTW before regressing (each
    /// sample takes the phase of the reference samples it is aligned
    /// with; the reference is the demonstration of median duration).
    /// Demonstrations differ in timing, not only in duration: mapped to
    /// phase by duration alone, the same point of the motion falls at
    /// different phases, and the GP blurs the path and reads the timing
    /// difference as noise (measured in `tests/nominal.rs`).
    pub align_demos: bool,
}

impl Default for NominalOptions {
    fn default() -> Self {
        Self {
            samples: 101,
            max_points_per_demo: 50,
            kernel: Kernel {
                signal_variance: 1.0,
                length_scale: 0.2,
                noise_variance: 1e-2,
            },
            // Structure finer than 5 % of the motion is noise: without the
            // bound, an axis that holds still (pure noise) is fitted as a
            // wiggly signal and its noise read as ~0.
            fit: FitOptions {
                length_scale_bounds: (0.05, 10.0),
                ..FitOptions::default()
            },
            align_demos: true,
        }
    }
}

/// The nominal trajectory with its uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct Nominal {
    /// Sample times from 0, s (the demonstrations' mean duration at the end).
    pub t_s: Vec<f64>,
    /// GP mean, base frame, m.
    pub base_p_m: Vec<[f64; 3]>,
    /// Variance of the mean function per axis, m^2 (no measurement noise).
    pub variance_m2: Vec<[f64; 3]>,
    /// Measurement-noise standard deviation per axis the fit found, m.
    pub noise_std_m: [f64; 3],
    /// Fitted kernel per axis (normalised targets, phase units).
    pub kernels: [Kernel; 3],
    /// Per input demonstration, the phase in [0, 1] each of its samples was
    /// regressed at (after the alignment, when on).
    pub demo_phases: Vec<Vec<f64>>,
}

/// Evenly spread indices, first and last included.
fn subsample(len: usize, at_most: usize) -> Vec<usize> {
    if len <= at_most || at_most < 2 {
        return (0..len).collect();
    }
    let mut idx: Vec<usize> = (0..at_most)
        .map(|i| ((i as f64) * (len - 1) as f64 / (at_most - 1) as f64).round() as usize)
        .collect();
    idx.dedup();
    idx
}

/// The phase (of `reference`) of every sample of `demo`: the mean phase of
/// the reference samples DTW pairs it with.
fn align_to(reference: &Demonstration, demo: &Demonstration) -> Option<Vec<f64>> {
    let (path, _) =
        crate::lfd::dtw::warping_path(&reference.base_p_m, &demo.base_p_m, None).ok()?;
    let t0 = *reference.t_s.first()?;
    let duration = reference.duration_s();
    let mut sum = vec![0.0; demo.len()];
    let mut count = vec![0usize; demo.len()];
    for (i, j) in path {
        sum[j] += (reference.t_s[i] - t0) / duration;
        count[j] += 1;
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &c)| (c > 0).then(|| s / c as f64))
        .collect()
}

/// Regresses the demonstrations into the nominal trajectory.
pub fn nominal_trajectory(
    demos: &[Demonstration],
    options: &NominalOptions,
) -> Result<Nominal, NominalError> {
    if demos.is_empty() {
        return Err(NominalError::NoDemonstrations);
    }
    if options.samples < 2 {
        return Err(NominalError::TooFewSamples(options.samples));
    }
    let mut phase = Vec::new();
    let mut targets: [Vec<f64>; 3] = Default::default();
    let mut duration_sum = 0.0;
    let mut demo_phases = Vec::with_capacity(demos.len());
    // The reference for the alignment: the demonstration of median duration.
    let mut by_duration: Vec<usize> = (0..demos.len()).collect();
    by_duration.sort_by(|&a, &b| demos[a].duration_s().total_cmp(&demos[b].duration_s()));
    let reference = &demos[by_duration[by_duration.len() / 2]];
    for (index, d) in demos.iter().enumerate() {
        let duration_s = d.duration_s();
        if d.len() < 2
            || !duration_s.is_finite()
            || duration_s <= 0.0
            || d.base_p_m.len() != d.len()
        {
            return Err(NominalError::Degenerate {
                index,
                samples: d.len(),
                duration_s,
            });
        }
        duration_sum += duration_s;
        let t0 = d.t_s[0];
        let own_phase: Vec<f64> = d.t_s.iter().map(|t| (t - t0) / duration_s).collect();
        let aligned_phase = if options.align_demos && !std::ptr::eq(d, reference) {
            align_to(reference, d).unwrap_or(own_phase)
        } else {
            own_phase
        };
        for i in subsample(d.len(), options.max_points_per_demo) {
            phase.push(aligned_phase[i]);
            for (a, t) in targets.iter_mut().enumerate() {
                t.push(d.base_p_m[i][a]);
            }
        }
        demo_phases.push(aligned_phase);
    }
    let duration_s = duration_sum / demos.len() as f64;
    let n = options.samples;
    let s: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
    let mut base_p_m = vec![[0.0; 3]; n];
    let mut variance_m2 = vec![[0.0; 3]; n];
    let mut noise_std_m = [0.0; 3];
    let mut kernels = [options.kernel; 3];
    for a in 0..3 {
        let gp = Gp::fit(&phase, &targets[a], options.kernel, &options.fit)
            .map_err(|source| NominalError::Gp { axis: a, source })?;
        let (mean, var) = gp.predict_latent(&s);
        for i in 0..n {
            base_p_m[i][a] = mean[i];
            variance_m2[i][a] = var[i];
        }
        let (_, y_std) = gp.normalisation();
        noise_std_m[a] = gp.kernel().noise_variance.sqrt() * y_std;
        kernels[a] = gp.kernel();
    }
    Ok(Nominal {
        t_s: s.iter().map(|v| v * duration_s).collect(),
        base_p_m,
        variance_m2,
        noise_std_m,
        kernels,
        demo_phases,
    })
}
