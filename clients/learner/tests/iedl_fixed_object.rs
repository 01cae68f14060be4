//! Paper 000's first experiment, headless: a fixed object, one imitated
//! demonstration with the artificial 15 cm offset, then self-improvement of
//! the two offsets (Fig. 5), against random search (Fig. 6).

use apprentice_learner::iedl::experiment::{
    FixedObject, Strategy, run_fixed_object, trials_to_level,
};

#[test]
fn fixed_object_experiment() {
    let cfg = FixedObject::default();
    let seeds = 0..10u64;
    let mut ours_tail = Vec::new();
    let mut first = Vec::new();
    let mut levels: Vec<(String, Vec<Option<usize>>)> = Vec::new();
    for strategy in [
        Strategy::ExpectedDeviation,
        Strategy::RandomSearch { sigma_m: 0.005 },
        Strategy::RandomSearch { sigma_m: 0.04 },
    ] {
        let mut l = Vec::new();
        for seed in seeds.clone() {
            let r = run_fixed_object(&cfg, strategy, seed).unwrap();
            if strategy == Strategy::ExpectedDeviation {
                first.push(r[0].reward);
                let tail: Vec<f64> = r[26..=35].iter().map(|t| t.reward).collect();
                ours_tail.push(tail.iter().sum::<f64>() / tail.len() as f64);
            }
            l.push(trials_to_level(&r, 0.995));
        }
        levels.push((format!("{strategy:?}"), l));
    }
    let imitation = first.iter().sum::<f64>() / first.len() as f64;
    let tail = ours_tail.iter().sum::<f64>() / ours_tail.len() as f64;
    println!("imitation reward: mean {imitation:.4} {first:.4?}");
    println!("ours, mean reward of trials 26-35: {tail:.4} per seed {ours_tail:.4?}");
    // Trials to a best reward of 0.995, median over the seeds (never in 60
    // trials counts as 61).
    let median = |l: &[Option<usize>]| {
        let mut v: Vec<usize> = l.iter().map(|t| t.unwrap_or(61)).collect();
        v.sort();
        (v[v.len() / 2 - 1] + v[v.len() / 2]) as f64 / 2.0
    };
    for (name, l) in &levels {
        println!(
            "{name}: trials to best >= 0.995: median {} {l:?}",
            median(l)
        );
    }
    // The paper: imitation about 0.92, then a mean of 0.998 within about 30
    // steps; random search needs about twice the trials.
    assert!((0.88..=0.95).contains(&imitation), "{imitation}");
    assert!(tail >= 0.998, "{tail}");
    let ours = median(&levels[0].1);
    for (name, l) in &levels[1..] {
        assert!(
            2.0 * ours <= median(l),
            "ours {ours} vs {name} {}",
            median(l)
        );
    }
}
