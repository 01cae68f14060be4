//! Guided Q-learning for the lift (paper 003, eq. 13-14, Algorithm 1,
//! Fig. 8): the reward, the states, the update and the exploration rule
//! checked against hand computation; the constructed optimal policy
//! against value iteration on a Monte-Carlo model of the simulated lift;
//! Fig. 8's comparison over 100 seeds; the learned policy in closed loop.

use apprentice_learner::lift::experiment::{closed_loop, lift_report};
use apprentice_learner::lift::qlearn::{
    Exploration, LiftConfig, LiftError, LiftModel, LiftSim, LiftSimConfig, PersonPredictor, QTable,
    StateInput, estimate_model, learn, optimal_policy, policy_hand_step_m, state_of,
    value_iteration,
};

#[test]
fn eq_13_rewards_the_decrease_of_the_height_difference_and_telescopes() {
    let cfg = LiftSimConfig {
        reset_inclination_rad: 1.5,
        ..LiftSimConfig::default()
    };
    let mut sim = LiftSim::new(&cfg, 4);
    let first = (sim.robot_z_m() - sim.person_z_m()).abs();
    let mut total = 0.0;
    for i in 0..200 {
        let before = (sim.robot_z_m() - sim.person_z_m()).abs();
        let step = [0.01, -0.03, 0.0, 0.03][i % 4];
        let r = sim.step(step);
        let after = (sim.robot_z_m() - sim.person_z_m()).abs();
        assert!((r.reward_m - (before - after)).abs() < 1e-15);
        assert!(!r.reset);
        let inc = ((sim.person_z_m() - sim.robot_z_m()) / cfg.table_length_m).atan();
        assert!((r.inclination_rad - inc).abs() < 1e-15);
        total += r.reward_m;
    }
    let last = (sim.robot_z_m() - sim.person_z_m()).abs();
    assert!((total - (first - last)).abs() < 1e-12);
}

#[test]
fn the_person_lifts_and_lowers_within_the_scripted_range() {
    let cfg = LiftSimConfig::default();
    let mut sim = LiftSim::new(&cfg, 1);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut reversals = 0;
    let mut last_dir = 0.0;
    let mut prev = sim.person_z_m();
    for _ in 0..2000 {
        sim.step(0.0);
        let z = sim.person_z_m();
        lo = lo.min(z);
        hi = hi.max(z);
        let d = z - prev;
        if d.abs() > 0.004 {
            if last_dir != 0.0 && d.signum() != last_dir {
                reversals += 1;
            }
            last_dir = d.signum();
        }
        prev = z;
    }
    // 200 s: up to 0.2 +- 0.03 m and back down, about 10 times.
    assert!(lo > -0.01 && lo < 0.01, "{lo}");
    assert!(hi > 0.2 && hi < 0.24, "{hi}");
    assert!((12..=30).contains(&reversals), "{reversals}");
}

#[test]
fn states_bin_the_inclination_as_fig_4() {
    let cfg = LiftConfig::default().learning;
    let w = cfg.inclination_bin_rad;
    let cases = [
        (0.0, 2),
        (0.49 * w, 2),
        (-0.49 * w, 2),
        (0.51 * w, 3),
        (1.49 * w, 3),
        (1.51 * w, 4),
        (-1.51 * w, 0),
        (-0.7 * w, 1),
        (1.0, 4),
        (-1.0, 0),
        (f64::NAN, 2),
    ];
    for (inc, s) in cases {
        assert_eq!(state_of(inc, &cfg), s, "inclination {inc}");
    }
}

#[test]
fn eq_14_updates_one_entry_with_the_bootstrapped_target() {
    let mut q = QTable::new(3, 2);
    q.q_m = vec![0.1, 0.2, -0.3, 0.4, 0.0, -0.5];
    q.update(0, 1, 0.05, Some(1), 0.5, 0.9);
    // 0.2 + 0.5 (0.05 + 0.9 * 0.4 - 0.2)
    assert!((q.q(0, 1) - 0.305).abs() < 1e-15);
    q.update(2, 0, -0.1, None, 0.25, 0.9);
    assert!((q.q(2, 0) - (0.0 + 0.25 * (-0.1 - 0.0))).abs() < 1e-15);
    assert_eq!(q.q_m[2..4], [-0.3, 0.4]);
    // Greedy is strict: ties are not a policy.
    let mut t = QTable::new(2, 3);
    assert_eq!(t.greedy(0), None);
    t.q_m = vec![0.0, 0.1, 0.1, -0.2, 0.0, -0.1];
    assert_eq!(t.greedy(0), None);
    assert_eq!(t.greedy(1), Some(1));
}

#[test]
fn algorithm_1_visits_every_action_of_a_state_in_turn() {
    let cfg = LiftConfig::default();
    for seed in 0..20 {
        let run = learn(&cfg, Exploration::Guided, 300, seed).unwrap();
        let na = cfg.learning.hand_steps_m.len();
        for s in 0..cfg.learning.states {
            let row = &run.q.visits[s * na..(s + 1) * na];
            let (lo, hi) = (row.iter().min().unwrap(), row.iter().max().unwrap());
            assert!(hi - lo <= 1, "seed {seed} state {s}: {row:?}");
        }
        assert_eq!(run.q.visits.iter().sum::<u32>(), 300);
        // The first iteration with every pair tried, checked on the
        // shorter runs (the same run cut earlier).
        let at = run.all_visited_at.unwrap();
        let before = learn(&cfg, Exploration::Guided, at - 1, seed).unwrap();
        assert!(before.q.visits.contains(&0) && before.all_visited_at.is_none());
        let then = learn(&cfg, Exploration::Guided, at, seed).unwrap();
        assert!(!then.q.visits.contains(&0) && then.all_visited_at == Some(at));
    }
    // Random exploration does not balance them.
    let run = learn(&cfg, Exploration::Random, 300, 0).unwrap();
    let spread = (0..cfg.learning.states)
        .map(|s| {
            let row = &run.q.visits[s * 5..s * 5 + 5];
            row.iter().max().unwrap() - row.iter().min().unwrap()
        })
        .max()
        .unwrap();
    assert!(spread > 3, "{spread}");
}

#[test]
fn value_iteration_solves_a_known_chain() {
    // Two states, two actions: from 0, action 1 pays 1 and moves to 1;
    // action 0 pays 0 and stays; from 1 everything pays 0.5 and ends.
    let model = LiftModel {
        states: 2,
        actions: 2,
        reward_m: vec![0.0, 1.0, 0.5, 0.5],
        transition: vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        terminal: vec![0.0, 0.0, 1.0, 1.0],
        samples: vec![1; 4],
    };
    let q = value_iteration(&model, 0.9, 1e-14, 10_000);
    // Q(0,1) = 1 + 0.9 * 0.5; Q(0,0) = 0.9 * Q(0,1).
    assert!((q.q(0, 1) - 1.45).abs() < 1e-12);
    assert!((q.q(0, 0) - 0.9 * 1.45).abs() < 1e-12);
    assert!((q.q(1, 0) - 0.5).abs() < 1e-12);
}

#[test]
fn the_constructed_optimal_policy_is_what_value_iteration_finds() {
    let cfg = LiftConfig::default();
    let optimal = optimal_policy(&cfg);
    assert_eq!(
        optimal,
        vec![0, 1, 2, 3, 4],
        "the diagonal with the defaults"
    );
    let model = estimate_model(&cfg, 400_000, 77).unwrap();
    let q = value_iteration(&model, cfg.learning.discount, 1e-12, 100_000);
    for (s, &a) in optimal.iter().enumerate() {
        let row = q.row(s);
        let second = row
            .iter()
            .enumerate()
            .filter(|&(b, _)| b != a)
            .map(|(_, v)| *v)
            .fold(f64::NEG_INFINITY, f64::max);
        println!(
            "state {s}: Q* {row:.4?}, margin {:.2} mm",
            (row[a] - second) * 1e3
        );
        assert_eq!(q.greedy(s), Some(a), "state {s}: {row:?}");
        // A clear optimum: at least half a millimetre of expected return.
        assert!(
            row[a] - second > 5e-4,
            "state {s}: margin {}",
            row[a] - second
        );
    }
    // A discount near 1 flattens eq. 13's telescoping returns (see the
    // module docs): the inner states' optimum is then no longer the
    // geometric one.
    let q9 = value_iteration(&model, 0.95, 1e-12, 100_000);
    let greedy9: Vec<Option<usize>> = (0..5).map(|s| q9.greedy(s)).collect();
    println!("gamma 0.95: {greedy9:?}");
    assert_ne!(
        greedy9,
        optimal.iter().map(|&a| Some(a)).collect::<Vec<_>>()
    );
}

#[test]
fn fig_8_guided_exploration_reaches_the_optimal_policy_much_sooner_than_random() {
    let cfg = LiftConfig::default();
    let seeds: Vec<u64> = (0..100).collect();
    let mut ticks = 0;
    let r = lift_report(&cfg, &seeds, || ticks += 1).unwrap();
    assert_eq!(ticks, 500);
    assert_eq!(r.closed_loop_curves.len(), 4);
    for e in [&r.guided, &r.random] {
        println!(
            "{:?}: reached within {} in {}/100, mean {:.1} (not reached = {}), median {:.1}, \
             mean of those reached {:.1}, optimal at the end {}; within {}: reached {}, mean {:.1}, median {:.1}",
            e.exploration,
            r.iterations,
            e.reached,
            e.mean_iterations_censored,
            r.iterations + 1,
            e.median_iterations_censored,
            e.mean_iterations_reached,
            e.optimal_at_budget,
            r.extended_iterations,
            e.extended_reached,
            e.extended_mean_iterations,
            e.extended_median_iterations
        );
    }
    let json = serde_json::to_string(&r).unwrap();
    assert!(json.contains("\"guided\"") && json.contains("\"closed_loop\""));
    // The paper: guided within 40 on average, random more than 100. Here
    // (measured over seeds 0-99): guided 41.3 (median 36.5, 98 reached
    // within 100); random 72.9 within 100 (68 reached), 86.2 uncensored.
    let (g, rnd) = (&r.guided, &r.random);
    assert!(
        g.mean_iterations_censored <= 45.0,
        "{}",
        g.mean_iterations_censored
    );
    assert!(
        g.median_iterations_censored <= 40.0,
        "{}",
        g.median_iterations_censored
    );
    assert!(g.reached >= 95, "{}", g.reached);
    assert!(rnd.reached <= 80, "{}", rnd.reached);
    assert!(rnd.mean_iterations_censored > 1.6 * g.mean_iterations_censored);
    assert!(rnd.extended_mean_iterations > 1.8 * g.extended_mean_iterations);
    // Beyond the paper, the same seeds with the predicted state: guided
    // 38.4 within 100 (100 reached), random 71.9 (74 reached).
    let v = &r.variant;
    assert_eq!(v.state_input, StateInput::Predicted);
    assert!(v.guided.reached >= 95 && v.random.reached <= 80);
    assert!(v.guided.mean_iterations_censored < g.mean_iterations_censored);
    assert!(v.random.mean_iterations_censored > 1.6 * v.guided.mean_iterations_censored);
    assert!(v.closed_loop_table_optimal);
    assert!(
        v.closed_loop[0].mean_abs_inclination_rad
            < 0.85 * r.closed_loop[0].mean_abs_inclination_rad
    );
    // Fig. 8 as SVG.
    let path = std::env::temp_dir().join(format!("lift_fig8_{}.svg", std::process::id()));
    apprentice_learner::lift::plot::plot_lift(&r, &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(svg.starts_with("<svg") && svg.contains("guided exploration (Algorithm 1)"));
    assert!(svg.contains("random exploration") && svg.matches("<polyline").count() >= 8);
    assert!(svg.contains("guided, predicted state"));
    assert!(
        svg.contains("continuous, random, predicted state")
            && svg.matches("<polyline").count() >= 12
    );
    // The budgeted figures are the extended runs cut at the budget.
    for (a, b) in r
        .guided
        .iterations_to_optimal
        .iter()
        .zip(&r.guided.extended_iterations_to_optimal)
    {
        assert_eq!(*a, b.filter(|&i| i <= r.iterations));
    }
}

#[test]
fn the_learned_policy_keeps_the_table_level_while_the_person_lifts_and_lowers() {
    let cfg = LiftConfig::default();
    let run = learn(&cfg, Exploration::Guided, 1000, 3).unwrap();
    assert_eq!(
        run.q.states_matching(&optimal_policy(&cfg)),
        cfg.learning.states,
        "1000 guided iterations learn the optimal policy"
    );
    let learned = closed_loop(&cfg, "learned", 11, 120.0, |inc| {
        policy_hand_step_m(&run.q, inc, &cfg.learning)
    })
    .unwrap();
    let still = closed_loop(&cfg, "still", 11, 120.0, |_| Ok(0.0)).unwrap();
    println!("{learned:?}\n{still:?}");
    assert!(learned.person_max_height_m > 0.17);
    assert!(learned.person_cycles > 5.0);
    assert_eq!(learned.resets, 0);
    // Within two bins (2 cm of height difference over the table) always,
    // level most of the time.
    assert!(learned.max_abs_inclination_rad < 2.0 * cfg.learning.inclination_bin_rad);
    assert!(learned.level_fraction > 0.6, "{}", learned.level_fraction);
    assert!(still.resets > 10);
    assert!(still.mean_abs_inclination_rad > 3.0 * learned.mean_abs_inclination_rad);
}

#[test]
fn the_controller_refuses_a_table_of_the_wrong_shape_and_holds_still_when_unlearned() {
    let cfg = LiftConfig::default();
    let e = policy_hand_step_m(&QTable::new(3, 5), 0.0, &cfg.learning).unwrap_err();
    assert!(
        matches!(e, LiftError::TableShape { got_states: 3, .. }),
        "{e}"
    );
    let q = QTable::new(5, 5);
    for inc in [-0.05, 0.0, 0.05] {
        assert_eq!(policy_hand_step_m(&q, inc, &cfg.learning).unwrap(), 0.0);
    }
    let mut q = QTable::new(5, 5);
    q.q_m[4 * 5 + 4] = 0.01;
    let big = cfg.learning.hand_steps_m[4];
    assert_eq!(policy_hand_step_m(&q, 0.05, &cfg.learning).unwrap(), big);
}

#[test]
fn the_configuration_reads_from_toml_and_bad_values_name_their_key() {
    let cfg: LiftConfig = toml::from_str(
        "[learning]\ndiscount = 0.3\nhand_steps_m = [-0.02, 0.0, 0.02]\n[sim]\nperson_noise_m = 0.0\n",
    )
    .unwrap();
    assert_eq!(cfg.learning.discount, 0.3);
    assert_eq!(cfg.learning.states, 5);
    cfg.validate().unwrap();
    let e = toml::from_str::<LiftConfig>("[learning]\ndiscont = 0.3\n").unwrap_err();
    assert!(e.to_string().contains("discont"), "{e}");
    let bad = |f: &dyn Fn(&mut LiftConfig), key: &str| {
        let mut c = LiftConfig::default();
        f(&mut c);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(key), "{e} lacks {key}");
        // And the learning refuses to start.
        assert!(learn(&c, Exploration::Guided, 10, 0).is_err());
    };
    bad(&|c| c.learning.discount = 1.0, "learning.discount");
    bad(
        &|c| c.learning.learning_rate = 0.0,
        "learning.learning_rate",
    );
    bad(&|c| c.learning.states = 4, "learning.states");
    bad(
        &|c| c.learning.hand_steps_m = vec![0.01, 0.02],
        "learning.hand_steps_m",
    );
    bad(
        &|c| c.learning.hand_steps_m = vec![0.0, 0.01, 0.01],
        "learning.hand_steps_m",
    );
    bad(
        &|c| c.learning.inclination_bin_rad = f64::NAN,
        "learning.inclination_bin_rad",
    );
    bad(&|c| c.sim.table_length_m = -1.0, "sim.table_length_m");
    bad(
        &|c| c.sim.reset_inclination_rad = 0.001,
        "sim.reset_inclination_rad",
    );
    bad(&|c| c.experiment.iterations = 0, "experiment.iterations");
    // Too expensive: refused up front with the limit, not run for hours
    // (1e12 iterations allocated 8 TB; 1e9 states hung).
    bad(
        &|c| c.experiment.iterations = 1_000_000_000_000,
        "experiment.iterations",
    );
    bad(&|c| c.learning.states = 1_000_000_001, "learning.states");
    bad(
        &|c| c.experiment.closed_loop_s = 1e9,
        "experiment.closed_loop_s",
    );
    bad(&|c| c.sim.step_s = 1e-9, "sim.step_s");
    bad(
        &|c| c.learning.inclination_bin_rad = 2.0,
        "learning.inclination_bin_rad",
    );
    bad(
        &|c| c.learning.hand_steps_m = vec![0.0, 1e308],
        "learning.hand_steps_m",
    );
    bad(
        &|c| c.learning.prediction_window_steps = 0,
        "learning.prediction_window_steps",
    );
    bad(
        &|c| c.learning.prediction_window_steps = 33,
        "learning.prediction_window_steps",
    );
    let cfg: LiftConfig =
        toml::from_str("[learning]\nstate_input = \"predicted\"\nprediction_window_steps = 5\n")
            .unwrap();
    assert_eq!(cfg.learning.state_input, StateInput::Predicted);
    assert_eq!(cfg.learning.prediction_window_steps, 5);
    let e = toml::from_str::<LiftConfig>("[learning]\nstate_input = \"psychic\"\n").unwrap_err();
    assert!(e.to_string().contains("psychic"), "{e}");
    assert!(lift_report(&LiftConfig::default(), &[], || {}).is_err());
}

#[test]
fn the_predictor_extrapolates_the_mean_velocity_of_its_window() {
    let mut p = PersonPredictor::new(0.1);
    // One height seen: no motion yet.
    assert_eq!(p.next_m(3), 0.1);
    p.push(0.104);
    // Fewer steps than the window: the velocity of those there are.
    assert!((p.next_m(3) - 0.108).abs() < 1e-15);
    p.push(0.106);
    p.push(0.112);
    // Window 3: (0.112 - 0.1) / 3 per step; window 1: the last step.
    assert!((p.next_m(3) - (0.112 + 0.004)).abs() < 1e-15);
    assert!((p.next_m(1) - (0.112 + 0.006)).abs() < 1e-15);
    assert!((p.next_m(0) - p.next_m(1)).abs() < 1e-15, "0 clamps to 1");
    assert_eq!(p.last_m(), 0.112);
    // It keeps MAX_WINDOW_STEPS + 1 heights: on a ramp, any window is exact.
    let mut p = PersonPredictor::new(0.0);
    for i in 1..100 {
        p.push(0.002 * i as f64);
    }
    for w in [1, 7, PersonPredictor::MAX_WINDOW_STEPS, 1000] {
        assert!(
            (p.next_m(w) - 0.2).abs() < 1e-12,
            "window {w}: {}",
            p.next_m(w)
        );
    }
}

#[test]
fn the_measured_state_is_the_papers_and_the_predicted_one_leads_a_moving_person() {
    let cfg = LiftConfig::default();
    let mut pred = cfg.clone();
    pred.learning.state_input = StateInput::Predicted;
    let mut sim = LiftSim::new(&cfg.sim, 5);
    // The robot stays: the predicted state's inclination and the measured
    // one, each against the inclination at the end of the step (before any
    // levelling).
    let (mut err_measured, mut err_predicted, n) = (0.0, 0.0, 2000);
    for _ in 0..n {
        let (m, p) = (
            sim.state_inclination_rad(&cfg.learning),
            sim.state_inclination_rad(&pred.learning),
        );
        assert_eq!(m, sim.inclination_rad());
        let next = sim.step(0.0).inclination_rad;
        err_measured += (next - m).powi(2);
        err_predicted += (next - p).powi(2);
    }
    let (rm, rp) = (
        (err_measured / n as f64).sqrt(),
        (err_predicted / n as f64).sqrt(),
    );
    println!("rms error of the next inclination: measured {rm:.2e} rad, predicted {rp:.2e} rad");
    assert!(rp < 0.7 * rm, "{rp} vs {rm}");
}

#[test]
fn with_the_predicted_state_the_constructed_policy_is_still_what_value_iteration_finds() {
    let mut cfg = LiftConfig::default();
    cfg.learning.state_input = StateInput::Predicted;
    let optimal = optimal_policy(&cfg);
    let model = estimate_model(&cfg, 400_000, 78).unwrap();
    let q = value_iteration(&model, cfg.learning.discount, 1e-12, 100_000);
    for (s, &a) in optimal.iter().enumerate() {
        println!("state {s}: Q* {:.4?}", q.row(s));
        assert_eq!(q.greedy(s), Some(a), "state {s}: {:?}", q.row(s));
    }
}

#[test]
fn predicting_the_person_keeps_the_table_more_level_than_following_them() {
    // Beyond the paper: the same person (20 seeds, 120 s each), the
    // optimal policy of each state input, and the policy each learns in the
    // paper's 100 guided iterations.
    let measured = LiftConfig::default();
    let mut predicted = measured.clone();
    predicted.learning.state_input = StateInput::Predicted;
    let run = |cfg: &LiftConfig, seed: u64| {
        let l = &cfg.learning;
        let optimal = optimal_policy(cfg);
        closed_loop(cfg, "optimal", seed, 120.0, |inc| {
            Ok(l.hand_steps_m[optimal[state_of(inc, l)]])
        })
        .unwrap()
    };
    let (mut m_mean, mut p_mean, mut m_p95, mut p_p95) = (0.0, 0.0, 0.0, 0.0);
    let mut better = 0;
    for seed in 100..120 {
        let (m, p) = (run(&measured, seed), run(&predicted, seed));
        assert_eq!((m.resets, p.resets), (0, 0), "seed {seed}");
        m_mean += m.mean_abs_inclination_rad / 20.0;
        p_mean += p.mean_abs_inclination_rad / 20.0;
        m_p95 += m.p95_abs_inclination_rad / 20.0;
        p_p95 += p.p95_abs_inclination_rad / 20.0;
        better += usize::from(p.mean_abs_inclination_rad < m.mean_abs_inclination_rad);
    }
    println!(
        "20 people x 120 s: mean |incl| {:.3} -> {:.3} deg, p95 {:.3} -> {:.3} deg; predicted better on {better}/20",
        m_mean.to_degrees(),
        p_mean.to_degrees(),
        m_p95.to_degrees(),
        p_p95.to_degrees()
    );
    assert_eq!(better, 20);
    assert!(p_mean < 0.85 * m_mean && p_p95 < 0.8 * m_p95);
    // The learned predicted-state table is as good as its optimal policy.
    let r = learn(&predicted, Exploration::Guided, 100, 3).unwrap();
    assert_eq!(
        r.q.states_matching(&optimal_policy(&predicted)),
        predicted.learning.states
    );
}

#[test]
fn learn_is_algorithm_1_step_by_step_with_the_measured_state() {
    // Algorithm 1 written out on the simulated lift (the state and the
    // next state from the measured inclination, ties among the least
    // visited broken by the learner's own stream): the same table, visits
    // and iteration to the optimal policy as `learn`, bit for bit.
    use rand::{Rng, SeedableRng};
    let cfg = LiftConfig::default();
    let l = &cfg.learning;
    let na = l.hand_steps_m.len();
    let optimal = optimal_policy(&cfg);
    for seed in 0..5u64 {
        let mut sim = LiftSim::new(&cfg.sim, seed);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x0A11_6E0D);
        let mut q = QTable::new(l.states, na);
        let mut first = None;
        for i in 1..=500 {
            let s = state_of(sim.inclination_rad(), l);
            let row = &q.visits[s * na..(s + 1) * na];
            let least = *row.iter().min().unwrap();
            let ties: Vec<usize> = (0..na).filter(|&a| row[a] == least).collect();
            let a = ties[rng.random_range(0..ties.len())];
            let step = sim.step(l.hand_steps_m[a]);
            q.visits[s * na + a] += 1;
            let next = (!step.reset).then(|| state_of(step.inclination_rad, l));
            q.update(s, a, step.reward_m, next, l.learning_rate, l.discount);
            if first.is_none() && q.states_matching(&optimal) == l.states {
                first = Some(i);
            }
        }
        let run = learn(&cfg, Exploration::Guided, 500, seed).unwrap();
        assert_eq!(run.q, q, "seed {seed}");
        assert_eq!(run.iterations_to_optimal, first, "seed {seed}");
    }
}
