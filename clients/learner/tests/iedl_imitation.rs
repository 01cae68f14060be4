//! Imitation of the 31-parameter primitive (paper 001, section 5.2, Fig. 3):
//! 30 demonstrated grasps at different places on a 10 x 60 cm table area,
//! 23 parameters in closed form, 8 by Nelder-Mead on eq. 7.
//!
//! The demonstrations do not come from the primitive: a human-like reach
//! (minimum-jerk progress along the table, a lift that peaks before the
//! middle, 0.5 mm noise, 100 Hz), so the fit has to approximate, not
//! recover.

use apprentice_learner::iedl::imitation::{Demonstrated, ImitationOptions, closed_form, imitate};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn human_reach(goal: Vector3<f64>, seed: u64) -> Demonstrated {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.0005).unwrap();
    let start = Vector3::new(0.2, 0.3, 0.1);
    let duration = 1.4 + 0.1 * (seed % 3) as f64;
    let lift = 0.15 + 0.02 * (seed % 4) as f64;
    let n = (duration / 0.01) as usize;
    let (mut t_s, mut p_m, mut opening) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..=n {
        let tau = i as f64 / n as f64;
        let s = 10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5);
        let mut p = start + (goal - start) * s;
        p.z += lift * (std::f64::consts::PI * s.powf(0.8)).sin().powi(2);
        let d = (goal - p).norm();
        let o = if d > 0.1 {
            0.9 * (1.0 - d / (goal - start).norm()).clamp(0.0, 1.0) / 0.75
        } else {
            0.9 * d / 0.1
        };
        t_s.push(i as f64 * 0.01);
        p_m.push(
            p + Vector3::new(
                noise.sample(&mut rng),
                noise.sample(&mut rng),
                noise.sample(&mut rng),
            ),
        );
        opening.push(o.clamp(0.0, 1.0));
    }
    Demonstrated { t_s, p_m, opening }
}

#[test]
fn thirty_grasps_across_the_table_are_imitated_below_1e4_within_150_iterations() {
    let opts = ImitationOptions::default();
    let mut costs = Vec::new();
    let mut starts = Vec::new();
    let mut curve = vec![0.0; 151];
    for k in 0..30u64 {
        // 10 x 60 cm: x 0.45..0.55, y -0.3..0.3.
        let goal = Vector3::new(
            0.45 + 0.1 * (k % 3) as f64 / 2.0,
            -0.3 + 0.6 * (k / 3) as f64 / 9.0,
            0.05,
        );
        let demo = human_reach(goal, k);
        let closed = closed_form(&demo).unwrap();
        assert!((closed.goal_m - demo.p_m.last().unwrap()).norm() < 1e-12);
        let fit = imitate(&demo, &opts).unwrap();
        assert!(fit.iterations <= 150);
        assert!(fit.cost <= fit.cost_start);
        for (i, c) in curve.iter_mut().enumerate() {
            *c += fit
                .history
                .get(i)
                .or(fit.history.last())
                .copied()
                .unwrap_or(fit.cost)
                / 30.0;
        }
        costs.push(fit.cost);
        starts.push(fit.cost_start);
    }
    let mean = costs.iter().sum::<f64>() / 30.0;
    let mean_start = starts.iter().sum::<f64>() / 30.0;
    let worst = costs.iter().copied().fold(0.0, f64::max);
    println!(
        "eq. 7 over 30 grasps: start {mean_start:.2e}, after 25 / 50 / 100 / 150 iterations {:.2e} / {:.2e} / {:.2e} / {:.2e}; worst {worst:.2e}",
        curve[24], curve[49], curve[99], curve[149]
    );
    assert!(mean < 1e-4, "mean cost {mean}");
}
