//! Paper 000's first experiment, headless: a fixed object, one imitated
//! demonstration with the artificial 15 cm offset, then self-improvement of
//! the two offsets (Fig. 5), against random search (Fig. 6).

use apprentice_learner::iedl::experiment::{FixedObject, fixed_object_report};

#[test]
fn fixed_object_experiment_meets_the_papers_figures() {
    let seeds: Vec<u64> = (0..10).collect();
    let r = fixed_object_report(&FixedObject::default(), &seeds, || {}).unwrap();
    println!(
        "imitation reward: mean {:.4} {:.4?}",
        r.imitation_reward_mean, r.imitation_reward
    );
    for s in &r.strategies {
        println!(
            "{:?}: trials to best >= 0.995 median {} {:?}; mean reward 26-35 {:.4}; failed trials {}",
            s.strategy,
            s.median_trials_to_0995,
            s.trials_to_0995,
            s.mean_reward_26_35,
            s.failed_trials
        );
    }
    // The paper: imitation about 0.92, then a mean of 0.998 within about 30
    // steps; random search needs about twice the trials.
    assert!(
        (0.88..=0.95).contains(&r.imitation_reward_mean),
        "{}",
        r.imitation_reward_mean
    );
    let ours = &r.strategies[0];
    assert!(
        ours.mean_reward_26_35 >= 0.998,
        "{}",
        ours.mean_reward_26_35
    );
    assert_eq!(ours.failed_trials, 0);
    for s in &r.strategies[1..] {
        assert!(
            2.0 * ours.median_trials_to_0995 <= s.median_trials_to_0995,
            "ours {} vs {:?} {}",
            ours.median_trials_to_0995,
            s.strategy,
            s.median_trials_to_0995
        );
    }
}
