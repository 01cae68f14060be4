//! The decision rule and the self-improvement loop on a toy version of
//! paper 000's first experiment (fixed object, two offset parameters).

use apprentice_learner::iedl::decide::{
    DecideConfig, Decision, Rprop, best_known_action, decide, improve,
};
use apprentice_learner::iedl::gp::ArdKernel;
use apprentice_learner::iedl::mixture::{Outcome, RewardModel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn model() -> RewardModel {
    let k = |loc: f64, act: f64| ArdKernel {
        signal_variance: 1.0,
        widths: vec![loc, loc, act, act],
        noise_variance: 1e-6,
        prior_mean: 0.0,
    };
    RewardModel::new(k(0.2, 0.02), k(0.02, 0.002)).unwrap()
}

/// Displacement grows with the offset error; a miss beyond 10 cm.
fn reward(a: &[f64], best: &[f64]) -> (f64, Outcome) {
    let e = ((a[0] - best[0]).powi(2) + (a[1] - best[1]).powi(2)).sqrt();
    if e > 0.1 {
        (0.0, Outcome::Failure)
    } else {
        (1.0 - 1.2 * e, Outcome::Success)
    }
}

#[test]
fn rprop_climbs_a_quadratic_inside_its_bounds() {
    let r = Rprop::default();
    let (x, v) = r
        .maximise(
            |x, g| {
                g[0] = -2.0 * (x[0] - 0.3);
                g[1] = -2.0 * (x[1] - 2.0);
                Ok::<_, ()>(-(x[0] - 0.3).powi(2) - (x[1] - 2.0).powi(2))
            },
            &[0.0, 0.0],
            &[(-1.0, 1.0), (-1.0, 1.0)],
        )
        .unwrap();
    assert!((x[0] - 0.3).abs() < 1e-6, "{x:?}");
    assert_eq!(x[1], 1.0, "held at the bound");
    assert!((v + 1.0).abs() < 1e-6);
}

#[test]
fn it_asks_where_nothing_is_known_and_practises_next_to_a_good_demonstration() {
    let cfg = DecideConfig::new(2, vec![(-0.1, 0.3), (-0.1, 0.3)]);
    let mut m = model();
    let s = [0.35, 0.0];
    assert!(matches!(
        decide(&m, &s, &cfg).unwrap(),
        Decision::AskForDemonstration { best: None }
    ));
    m.add(&[0.35, 0.0, 0.08, 0.03], 0.92, Outcome::Success)
        .unwrap();
    let Decision::Practise { best } = decide(&m, &s, &cfg).unwrap() else {
        panic!("one good demonstration at this very place is enough to practise");
    };
    assert!((best.q_best - 0.92).abs() < 0.01, "{best:?}");
    assert!(best.degraded_value >= 0.8);
    // 30 cm away the wide location kernel (0.2) has faded: ask.
    let far = [0.35, 0.3];
    let d = decide(&m, &far, &cfg).unwrap();
    let Decision::AskForDemonstration { best: Some(b) } = d else {
        panic!("{d:?}");
    };
    assert!(b.degraded_value < 0.8, "{b:?}");
}

#[test]
fn self_improvement_from_a_092_demonstration_reaches_0998_safely() {
    let cfg = DecideConfig::new(2, vec![(-0.1, 0.3), (-0.1, 0.3)]);
    let mut m = model();
    let s = [0.35, 0.0];
    let optimum = [0.15, 0.05];
    let demo = [0.15 - 0.0667, 0.05];
    let (r0, o0) = reward(&demo, &optimum);
    m.add(&[s[0], s[1], demo[0], demo[1]], r0, o0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut rewards = vec![r0];
    let mut failures = 0;
    for _ in 0..40 {
        let best = best_known_action(&m, &s, &cfg).unwrap().unwrap();
        let step = improve(&m, &s, &best, &cfg, &mut rng).unwrap();
        let (r, o) = reward(&step.action, &optimum);
        if o == Outcome::Failure {
            failures += 1;
        }
        m.add(&[s[0], s[1], step.action[0], step.action[1]], r, o)
            .unwrap();
        rewards.push(r);
    }
    println!(
        "rewards: {:?}",
        rewards
            .iter()
            .map(|r| format!("{r:.4}"))
            .collect::<Vec<_>>()
    );
    let tail = &rewards[31..];
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    println!("mean of trials 31-40: {mean:.4}, misses {failures}");
    assert!(mean >= 0.99, "{mean}");
    assert_eq!(failures, 0, "the safe search never missed");
}
