//! Imitation of the 31-parameter primitive (paper 001, section 5.2, Fig. 3):
//! 30 demonstrated grasps at different places on a 10 x 60 cm table area,
//! 23 parameters in closed form, 8 by Nelder-Mead on eq. 7.
//!
//! The demonstrations do not come from the primitive: the simulated
//! teacher's human-like reach (minimum-jerk progress along the table, a
//! lift that peaks before the middle, 0.5 mm noise, 100 Hz), so the fit has
//! to approximate, not recover.

use apprentice_learner::iedl::experiment::GraspTeacher;
use apprentice_learner::iedl::imitation::{ImitationOptions, closed_form, imitate};

#[test]
fn thirty_grasps_across_the_table_are_imitated_below_1e4_within_150_iterations() {
    let opts = ImitationOptions::default();
    let mut costs = Vec::new();
    let mut starts = Vec::new();
    let mut curve = vec![0.0; 151];
    for k in 0..30u64 {
        // 10 x 60 cm: x 0.45..0.55, y -0.3..0.3.
        let goal = [
            0.45 + 0.1 * (k % 3) as f64 / 2.0,
            -0.3 + 0.6 * (k / 3) as f64 / 9.0,
        ];
        let demo = GraspTeacher::default().demonstrate(goal, k);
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
