//! The continuous lift learner (beyond paper 003): fitted Q iteration on a
//! quadratic Q checked on problems whose answer is known in closed form,
//! the greedy step, and the learned policies against the tabular ones in
//! closed loop on the same seeds and people.

use apprentice_learner::lift::continuous::{
    QuadraticQ, Transition, explore, fit, learn_continuous, max_step_m, scale_m,
};
use apprentice_learner::lift::experiment::{Learner, closed_loop_curves};
use apprentice_learner::lift::qlearn::{LiftConfig, StateInput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn features(s: f64, d: f64, a: f64) -> [f64; 6] {
    let (u, v) = (d / s, a / s);
    [1.0, u, v, u * u, u * v, v * v]
}

#[test]
fn a_reward_that_is_a_quadratic_of_the_features_is_recovered() {
    let cfg = LiftConfig::default();
    let (s, a_max) = (scale_m(&cfg), max_step_m(&cfg));
    let truth = [0.003, -0.002, 0.001, -0.0005, 0.0012, -0.0021];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let transitions: Vec<Transition> = (0..300)
        .map(|_| {
            let d = rng.random_range(-0.04..0.04);
            let a = rng.random_range(-a_max..a_max);
            let r: f64 = features(s, d, a)
                .iter()
                .zip(&truth)
                .map(|(f, t)| f * t)
                .sum();
            Transition {
                d_m: d,
                a_m: a,
                reward_m: r,
                next_d_m: None, // terminal: Q is the reward
            }
        })
        .collect();
    let q = fit(&cfg, &transitions).unwrap();
    for (got, want) in q.theta.iter().zip(&truth) {
        assert!((got - want).abs() < 1e-9, "{:?} vs {truth:?}", q.theta);
    }
}

#[test]
fn fitted_q_iteration_finds_the_levelling_q_of_a_deterministic_table() {
    // r = -(d - a)^2 and d' = d - a: any d' is levelled by the next step
    // (|d'| <= a_max), so max_a' Q*(d', a') = 0 and Q*(d, a) = -(d - a)^2
    // for every discount, in the features s^2 (-u^2 + 2 u v - v^2).
    let mut cfg = LiftConfig::default();
    cfg.learning.discount = 0.5;
    let (s, a_max) = (scale_m(&cfg), max_step_m(&cfg));
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let transitions: Vec<Transition> = (0..400)
        .map(|_| {
            let d: f64 = rng.random_range(-a_max / 2.0..a_max / 2.0);
            let a: f64 = rng.random_range(-a_max / 2.0..a_max / 2.0);
            Transition {
                d_m: d,
                a_m: a,
                reward_m: -(d - a).powi(2),
                next_d_m: Some(d - a),
            }
        })
        .collect();
    let q = fit(&cfg, &transitions).unwrap();
    let want = [0.0, 0.0, 0.0, -s * s, 2.0 * s * s, -s * s];
    for (got, w) in q.theta.iter().zip(&want) {
        // The ridge's pull, relative: ~1e-8.
        assert!((got - w).abs() < 1e-6 * s * s, "{:?} vs {want:?}", q.theta);
    }
    for d in [-0.02, -0.005, 0.0, 0.011, 0.024] {
        let (a, v) = q.greedy(d);
        assert!(
            (a - d).abs() < 1e-8 && v.abs() < 1e-10,
            "d {d}: step {a}, Q {v}"
        );
    }
    // Beyond the step bound the greedy step saturates.
    assert!((q.greedy(0.1).0 - a_max).abs() < 1e-12);
    assert!((q.greedy(-0.1).0 + a_max).abs() < 1e-12);
}

#[test]
fn the_greedy_step_is_the_vertex_when_concave_and_the_better_end_otherwise() {
    let base = QuadraticQ {
        theta: [0.0; 6],
        scale_m: 0.01,
        max_step_m: 0.025,
    };
    // Concave in v: -(v - 1)^2 -> vertex at a = 0.01.
    let q = QuadraticQ {
        theta: [-1.0, 0.0, 2.0, 0.0, 0.0, -1.0],
        ..base
    };
    assert!((q.greedy(0.0).0 - 0.01).abs() < 1e-15);
    // Convex in v: v^2 - v -> the far end, a = -0.025 (v = -2.5).
    let q = QuadraticQ {
        theta: [0.0, 0.0, -1.0, 0.0, 0.0, 1.0],
        ..base
    };
    assert_eq!(q.greedy(0.0).0, -0.025);
    // Convex with the other end better: v^2 + v -> a = +0.025.
    let q = QuadraticQ {
        theta: [0.0, 0.0, 1.0, 0.0, 0.0, 1.0],
        ..base
    };
    assert_eq!(q.greedy(0.0).0, 0.025);
    // Concave with the vertex beyond the bound: -(v - 4)^2 -> a = +0.025.
    let q = QuadraticQ {
        theta: [-16.0, 0.0, 8.0, 0.0, 0.0, -1.0],
        ..base
    };
    assert_eq!(q.greedy(0.0).0, 0.025);
    // A state that is no number holds still.
    assert_eq!(q.hand_step_m(f64::NAN, 0.8), 0.0);
}

#[test]
fn exploration_is_seeded_bounded_and_ends_at_resets() {
    let cfg = LiftConfig::default();
    let a = explore(&cfg, 500, 3).unwrap();
    assert_eq!(a, explore(&cfg, 500, 3).unwrap());
    assert_ne!(a, explore(&cfg, 500, 4).unwrap());
    let a_max = max_step_m(&cfg);
    assert!(a.iter().all(|t| t.a_m.abs() <= a_max));
    // Each next state is the following transition's state, except after a
    // reset (the table levelled: d = 0).
    let mut resets = 0;
    for w in a.windows(2) {
        match w[0].next_d_m {
            Some(d) => assert_eq!(d, w[1].d_m),
            None => {
                resets += 1;
                assert!(w[1].d_m.abs() < 1e-15);
            }
        }
    }
    assert!(resets > 0, "random steps reset the table now and then");
    // With the predicted state too the chain holds (the state after a
    // reset is then the person's predicted motion, not 0).
    let mut pred = cfg.clone();
    pred.learning.state_input = StateInput::Predicted;
    let p = explore(&pred, 500, 3).unwrap();
    assert_eq!(
        p.iter().map(|t| t.a_m).collect::<Vec<_>>(),
        a.iter().map(|t| t.a_m).collect::<Vec<_>>(),
        "the same exploration stream"
    );
    for w in p.windows(2) {
        if let Some(d) = w[0].next_d_m {
            assert_eq!(d, w[1].d_m);
        }
    }
    assert!(p.iter().zip(&a).any(|(x, y)| x.d_m != y.d_m));
    // The bad configuration is refused.
    let mut bad = cfg.clone();
    bad.learning.discount = 2.0;
    assert!(explore(&bad, 10, 0).is_err() && learn_continuous(&bad, 10, 0).is_err());
}

#[test]
fn the_learned_continuous_policy_is_a_levelling_proportional_controller() {
    // Eq. 13 rewards levelling: the greedy step follows the height
    // difference with a gain near 1 (the person's motion adds a little).
    for input in [StateInput::Measured, StateInput::Predicted] {
        let mut cfg = LiftConfig::default();
        cfg.learning.state_input = input;
        let (mut gains, mut offsets) = (Vec::new(), Vec::new());
        for seed in 0..20 {
            let q = learn_continuous(&cfg, 100, seed).unwrap();
            gains.push((q.greedy(0.01).0 - q.greedy(-0.01).0) / 0.02);
            offsets.push(q.greedy(0.0).0 * 1e3);
        }
        println!("{input:?}: gains {gains:.2?}, offsets {offsets:.1?} mm");
        // From 100 noisy rewards each gain is within +-60 %, their mean
        // near 1.
        assert!(gains.iter().all(|g| (0.6..1.6).contains(g)), "{gains:?}");
        let mean_gain = gains.iter().sum::<f64>() / 20.0;
        assert!((0.9..1.2).contains(&mean_gain), "{mean_gain}");
        // A step at level that the person's motion, not the geometry,
        // explains: a few millimetres, either way.
        assert!(offsets.iter().all(|o| o.abs() < 6.0), "{offsets:?}");
        let mean_offset = offsets.iter().sum::<f64>() / 20.0;
        assert!(mean_offset.abs() < 1.5, "{mean_offset}");
    }
}

#[test]
fn continuous_steps_on_the_predicted_state_keep_the_table_levelest_and_the_hand_smoothest() {
    let cfg = LiftConfig::default();
    let seeds: Vec<u64> = (0..20).collect();
    let mut ticks = 0;
    let curves = closed_loop_curves(&cfg, &seeds, || ticks += 1).unwrap();
    assert_eq!(ticks, 20);
    let find = |l: Learner, s: StateInput| {
        curves
            .iter()
            .find(|c| c.learner == l && c.state_input == s)
            .unwrap()
    };
    let paper = find(Learner::TabularGuided, StateInput::Measured);
    let best = find(Learner::ContinuousRandom, StateInput::Predicted);
    let at = |n: usize| paper.iterations.iter().position(|&i| i == n).unwrap();
    let (i10, i100) = (at(10), at(100));
    for c in &curves {
        println!(
            "{:?} {:?}: mean {:.3?} deg, p95 {:.3?} deg, step change {:.1?} mm, resets {:?}",
            c.learner,
            c.state_input,
            c.mean_abs_inclination_rad
                .iter()
                .map(|v| v.to_degrees())
                .collect::<Vec<_>>(),
            c.p95_abs_inclination_rad
                .iter()
                .map(|v| v.to_degrees())
                .collect::<Vec<_>>(),
            c.rms_hand_step_change_m
                .iter()
                .map(|v| v * 1e3)
                .collect::<Vec<_>>(),
            c.resets
        );
        // Every learner improves with practice.
        assert!(c.mean_abs_inclination_rad[i100] < 0.5 * c.mean_abs_inclination_rad[i10]);
    }
    // After the paper's 100 iterations: less than half the tabular
    // learner's inclination, and a hand that changes its step less than
    // half as much (the paper's "smoother").
    assert!(best.mean_abs_inclination_rad[i100] < 0.5 * paper.mean_abs_inclination_rad[i100]);
    assert!(best.p95_abs_inclination_rad[i100] < 0.5 * paper.p95_abs_inclination_rad[i100]);
    assert!(best.rms_hand_step_change_m[i100] < 0.5 * paper.rms_hand_step_change_m[i100]);
    assert_eq!(best.resets[i100], 0);
}
