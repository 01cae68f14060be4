//! Paper 001's interactive experiment (section 6.5, Fig. 7-8), headless:
//! objects anywhere in a 10 x 60 cm area, the robot asking for
//! demonstrations itself. Targets: at most 15 demonstrations, all within the
//! first 42 trials; median reward of trials 500-599 at least 0.99. (All 10
//! seeds are in docs/RESULTS.md; the test runs one.)

use apprentice_learner::iedl::experiment::{Workspace, workspace_report};

/// The slow set: run by CI after the README's test command (README, "Set-up").
mod slow {
    use super::*;

    #[test]
    #[ignore = "slow set (paper reproduction or long real-process run): cargo test --workspace --tests -- --ignored slow::"]
    fn the_robot_asks_early_and_then_grasps_everywhere() {
        let r = workspace_report(&Workspace::default(), &[0], || {}).unwrap();
        let t = &r.first_seed_trials;
        let asked: Vec<usize> = t
            .iter()
            .filter(|x| x.demonstrated)
            .map(|x| x.trial)
            .collect();
        println!(
            "demonstrations at {asked:?}; median reward of the last 100: {:.4}; failed trials {}; curve {:.3?}",
            r.median_reward_last_100[0], r.failed_trials[0], r.median_curve_50
        );
        assert_eq!(t.len(), 600);
        assert!(
            !asked.is_empty() && asked[0] == 0,
            "the first trial has nothing to go on"
        );
        assert!(asked.len() <= 15, "{asked:?}");
        assert!(asked.iter().all(|&k| k < 42), "{asked:?}");
        assert!(
            r.median_reward_last_100[0] >= 0.99,
            "{}",
            r.median_reward_last_100[0]
        );
        // Every request came with a low indicator, every practice with a high one.
        for x in t.iter().skip(1) {
            if x.demonstrated {
                assert!(x.degraded_value.is_nan() || x.degraded_value < 0.8, "{x:?}");
            } else {
                assert!(x.degraded_value >= 0.8, "{x:?}");
            }
        }
    }
}
