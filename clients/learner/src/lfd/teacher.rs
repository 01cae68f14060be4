//! A simulated teacher: human-like demonstrations of a transfer across the
//! table, with and without a static obstacle, for the bundled samples and
//! the tests.
//!
//! A demonstration is a minimum-jerk transfer (the bell-shaped speed
//! profile of human reaching) with a lift in the middle, timed a little
//! differently each time (duration and a smooth time warp), sampled at
//! about 100 Hz with jitter, with positional noise. With an obstacle the
//! teacher avoids it the way the utility function of eq. 3 does with the
//! teacher's own covariance (a person's avoidance is not that function,
//! but this makes the recovered theta checkable). Eq. 3's pointwise
//! minimiser can jump where the branch it follows folds (an obstacle close
//! to the path: the detour snaps back in one sample, tens of cm at 15 m/s);
//! the teacher refuses such a placement ([`EmulationError::TeacherJump`])
//! instead of recording a motion no person makes.

use apprentice_daemon::tgp::mpc::utility::ObstacleClass;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::lfd::demo::Demonstration;
use crate::lfd::emulation::{EmulationError, StaticObstacle, Utility};

/// What the teacher demonstrates.
#[derive(Debug, Clone, PartialEq)]
pub struct Lesson {
    /// Start of the transfer, base frame, m.
    pub start_m: [f64; 3],
    /// End of the transfer, base frame, m.
    pub goal_m: [f64; 3],
    /// Height of the lift in the middle, m.
    pub lift_m: f64,
    /// Nominal duration, s.
    pub duration_s: f64,
    /// Positional noise (standard deviation per axis), m.
    pub noise_m: f64,
    /// Mean sampling interval, s.
    pub sample_dt_s: f64,
}

impl Default for Lesson {
    fn default() -> Self {
        Self {
            start_m: [0.45, 0.2, 0.13],
            goal_m: [0.45, -0.25, 0.13],
            lift_m: 0.01,
            duration_s: 2.0,
            noise_m: 0.0015,
            sample_dt_s: 0.01,
        }
    }
}

impl Lesson {
    /// The teacher's intended path at phase `s` in [0, 1].
    pub fn path(&self, s: f64) -> Vector3<f64> {
        let s = s.clamp(0.0, 1.0);
        let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let a = Vector3::from(self.start_m);
        let b = Vector3::from(self.goal_m);
        a + (b - a) * m + Vector3::z() * (self.lift_m * (std::f64::consts::PI * s).sin().powi(2))
    }
}

/// Samples of the teacher's dense path (phase 0..=1).
const PATH_SAMPLES: usize = 400;

/// The largest step between two dense path samples the teacher accepts,
/// m: 4 times the fastest nominal step of the default lesson (0.45 m in
/// 400 samples, minimum-jerk peak 1.875 times the mean: 2.1 mm), room for
/// the longer arc around an obstacle.
pub const MAX_PATH_STEP_M: f64 = 0.0085;

/// One demonstration (`seed` varies timing, warp and noise). With
/// `obstacle`, the teacher avoids it with `class` against attraction
/// `attraction_per_m2`.
pub fn demonstrate(
    lesson: &Lesson,
    seed: u64,
    obstacle: Option<(&ObstacleClass, Vector3<f64>)>,
    attraction_per_m2: f64,
) -> Result<Demonstration, EmulationError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, lesson.noise_m.max(0.0))
        .map_err(|e| EmulationError::Optimiser(e.to_string()))?;
    // The path the teacher follows, densely sampled.
    let dense: Vec<Vector3<f64>> = (0..=PATH_SAMPLES)
        .map(|i| lesson.path(i as f64 / PATH_SAMPLES as f64))
        .collect();
    let path = match obstacle {
        Some((class, y)) => {
            let utility = Utility::new(&dense, attraction_per_m2)?;
            let path = utility.solve(
                &[*class],
                &[StaticObstacle {
                    class: 0,
                    base_p_m: y,
                }],
            )?;
            let (k, step_m) = path
                .windows(2)
                .map(|w| (w[1] - w[0]).norm())
                .enumerate()
                .fold((0, 0.0), |a, (k, s)| if s > a.1 { (k, s) } else { a });
            if step_m > MAX_PATH_STEP_M {
                return Err(EmulationError::TeacherJump {
                    step_m,
                    phase: k as f64 / PATH_SAMPLES as f64,
                    limit_m: MAX_PATH_STEP_M,
                });
            }
            path
        }
        None => dense,
    };
    let duration_s = lesson.duration_s * rng.random_range(0.85..1.15);
    let warp: f64 = rng.random_range(-0.25..0.25);
    let t0_s = rng.random_range(0.0..5.0);
    let mut t_s = Vec::new();
    let mut base_p_m = Vec::new();
    let mut t = 0.0f64;
    loop {
        let s_time = (t / duration_s).min(1.0);
        // A smooth warp of phase against time (monotonic for |warp| < 1).
        let s = s_time + warp * (std::f64::consts::PI * s_time).sin() / std::f64::consts::PI;
        let x = s.clamp(0.0, 1.0) * (path.len() - 1) as f64;
        let k = (x.floor() as usize).min(path.len() - 2);
        let f = x - k as f64;
        let p = path[k] * (1.0 - f) + path[k + 1] * f;
        t_s.push(t0_s + t);
        base_p_m.push([
            p.x + noise.sample(&mut rng),
            p.y + noise.sample(&mut rng),
            p.z + noise.sample(&mut rng),
        ]);
        if s_time >= 1.0 {
            break;
        }
        t += lesson.sample_dt_s * rng.random_range(0.8..1.2);
    }
    Ok(Demonstration {
        t_s,
        base_p_m,
        base_quat_xyzw: None,
        gripper: None,
    })
}
