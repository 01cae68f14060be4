//! Offline IK: iterate the differential step to convergence, with restarts.
//! Not real-time (allocates the [`DiffIk`] once per call).

use nalgebra::Isometry3;
use thiserror::Error;

use super::{DiffIk, IkConfig, IkTarget};
use crate::robot::{JointVector, RobotModel};

/// Options of [`solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Iterations per attempt (the seed, then each restart).
    pub max_iterations: usize,
    /// Pseudo-random restarts after the seed attempt fails.
    pub restarts: usize,
    /// Seed of the restart generator (same seed, same restarts).
    pub seed: u64,
    /// Required position accuracy, m.
    pub position_tolerance_m: f64,
    /// Required orientation accuracy, rad.
    pub orientation_tolerance_rad: f64,
    /// Solve for the position only.
    pub ignore_orientation: bool,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            restarts: 30,
            seed: 0,
            position_tolerance_m: 1e-4,
            orientation_tolerance_rad: 0.1_f64.to_radians(),
            ignore_orientation: false,
        }
    }
}

/// Why [`solve`] failed.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum IkError {
    /// No attempt met both tolerances within the joint limits.
    #[error(
        "IK target unreachable within joint limits: best attempt missed by \
         {:.3} mm and {:.3} deg",
        best_position_error_m * 1e3,
        best_orientation_error_rad.to_degrees()
    )]
    Unreachable {
        /// Smallest position error found, m.
        best_position_error_m: f64,
        /// Orientation error of that attempt, rad.
        best_orientation_error_rad: f64,
    },
}

/// Tiny deterministic PRNG (splitmix64) for the restarts.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Pseudo-time step of the offline iteration: with gain 1/s and dt 1 s each
/// iteration is a (damped) Gauss-Newton step.
const SOLVE_DT_S: f64 = 1.0;
/// Largest joint move per iteration as a fraction of the velocity limit (rad/s
/// times 1 s): about 0.4-0.5 rad on the Panda and UR5, to stay in the region
/// where the linearisation holds.
const SOLVE_STEP_SCALE: f64 = 0.2;
/// Margin kept from the joint limits so solutions are strictly inside, rad.
const SOLVE_LIMIT_MARGIN_RAD: f64 = 1e-4;
/// An attempt stops after this many iterations without improvement.
const SOLVE_STALL_ITERATIONS: usize = 40;
/// An attempt that ends closer than this is polished, m.
const SOLVE_POLISH_BELOW_M: f64 = 0.01;
/// Iterations of the polish.
const SOLVE_POLISH_ITERATIONS: usize = 100;

/// Joint position reaching `base_t_target` (flange pose in the base frame)
/// within the tolerances and strictly inside the joint limits.
///
/// Iterates [`DiffIk::step`] from `q_seed` (clamped into the limits), then
/// from `opts.restarts` pseudo-random positions drawn from `opts.seed`.
/// Deterministic. Not real-time.
pub fn solve(
    model: &RobotModel,
    base_t_target: &Isometry3<f64>,
    q_seed: &JointVector,
    opts: &SolveOptions,
) -> Result<JointVector, IkError> {
    let config = IkConfig {
        dt_s: SOLVE_DT_S,
        position_gain_1_s: 1.0,
        orientation_gain_1_s: 1.0,
        posture_gain_1_s: 0.05,
        joint_limit_margin_rad: SOLVE_LIMIT_MARGIN_RAD,
        velocity_limit_scale: SOLVE_STEP_SCALE,
        position_tolerance_m: opts.position_tolerance_m,
        orientation_tolerance_rad: opts.orientation_tolerance_rad,
        ignore_orientation: opts.ignore_orientation,
        ..IkConfig::default()
    };
    let mut ik = DiffIk::new(model, config);
    // Near-singular targets make the damped step crawl the last fraction of a
    // millimetre; a nearly undamped Gauss-Newton polish from the best point
    // of an attempt finishes them (measured: tests/daemon/ik_converge.rs).
    let mut polish = DiffIk::new(
        model,
        IkConfig {
            damping_max: 1e-6,
            singular_value_threshold: 1e-6,
            posture_gain_1_s: 0.0,
            velocity_limit_scale: 0.05,
            ..config
        },
    );
    let n = ik.joint_count();
    let (lo, hi) = {
        let (lo, hi) = ik.commanded_range_rad();
        (*lo, *hi)
    };
    let target = IkTarget::pose(*base_t_target);
    let cost = |p: f64, o: f64| {
        let c = p / opts.position_tolerance_m.max(f64::MIN_POSITIVE);
        if opts.ignore_orientation {
            c
        } else {
            c + o / opts.orientation_tolerance_rad.max(f64::MIN_POSITIVE)
        }
    };
    let mut best = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut rng = SplitMix64::new(opts.seed);
    for attempt in 0..=opts.restarts {
        let mut q = JointVector::zeros();
        for i in 0..n {
            q[i] = if attempt == 0 {
                if q_seed[i].is_finite() {
                    q_seed[i].clamp(lo[i], hi[i])
                } else {
                    0.5 * (lo[i] + hi[i])
                }
            } else {
                lo[i] + rng.next_f64() * (hi[i] - lo[i])
            };
        }
        let mut run_best = f64::INFINITY;
        let mut run_best_q = q;
        let mut run_best_p = f64::INFINITY;
        let mut stall = 0;
        let accept = |p: f64, o: f64, q: &JointVector| {
            let ok_o = opts.ignore_orientation || o <= opts.orientation_tolerance_rad;
            p <= opts.position_tolerance_m && ok_o && within(q, model, n)
        };
        for _ in 0..=opts.max_iterations {
            let out = ik.step(&q, &target);
            let (p, o) = (out.position_error_m, out.orientation_error_rad);
            if accept(p, o, &q) {
                return Ok(q);
            }
            let c = cost(p, o);
            if c < best.0 {
                best = (c, p, o);
            }
            if c < run_best * (1.0 - 1e-3) {
                run_best = c;
                run_best_q = q;
                run_best_p = p;
                stall = 0;
            } else {
                stall += 1;
                if stall > SOLVE_STALL_ITERATIONS {
                    break;
                }
            }
            q = out.q_rad;
        }
        if run_best_p < SOLVE_POLISH_BELOW_M {
            let mut q = run_best_q;
            for _ in 0..SOLVE_POLISH_ITERATIONS {
                let out = polish.step(&q, &target);
                let (p, o) = (out.position_error_m, out.orientation_error_rad);
                if accept(p, o, &q) {
                    return Ok(q);
                }
                let c = cost(p, o);
                if c < best.0 {
                    best = (c, p, o);
                }
                q = out.q_rad;
            }
        }
    }
    Err(IkError::Unreachable {
        best_position_error_m: best.1,
        best_orientation_error_rad: best.2,
    })
}

/// Strictly inside the model's limits.
fn within(q: &JointVector, model: &RobotModel, n: usize) -> bool {
    (0..n).all(|i| q[i] > model.limits.lower_rad[i] && q[i] < model.limits.upper_rad[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_reference_sequence() {
        // Reference values of splitmix64 seeded with 1234567 (Vigna's C code).
        let mut r = SplitMix64::new(1234567);
        let got: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(
            got,
            [
                6457827717110365317,
                3203168211198807973,
                9817491932198370423
            ]
        );
    }

    #[test]
    fn unit_draws_stay_in_half_open_interval() {
        let mut r = SplitMix64::new(7);
        assert!(
            (0..10_000)
                .map(|_| r.next_f64())
                .all(|x| (0.0..1.0).contains(&x))
        );
    }
}
