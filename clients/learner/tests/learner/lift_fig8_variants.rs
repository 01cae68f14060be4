//! Fig. 8's gap (paper 003: random exploration "more than 100" trials on
//! average, guided "within 40"): readings of the paper's setup measured
//! side by side on the same 100 seeds. The shipped reading is the first
//! row; the others show how much each open choice moves the figures. Run
//! with `--nocapture` to see the table (docs/RESULTS.md quotes it).

use apprentice_learner::lift::qlearn::{Exploration, LiftConfig, learn};

struct Figures {
    mean_first_100: f64,
    reached_100: usize,
    mean_first_uncut: f64,
    mean_settled_uncut: f64,
    mean_settled_100: f64,
}

fn measure(cfg: &LiftConfig, exploration: Exploration) -> Figures {
    measure_with(cfg, exploration, false)
}

/// `all_tried`: an optimal greedy policy counts only once every action of
/// every state has been tried (the learner has compared them all).
fn measure_with(cfg: &LiftConfig, exploration: Exploration, all_tried: bool) -> Figures {
    let (budget, uncut) = (100, 2000);
    let (mut f100, mut reached, mut f, mut settled, mut s100) = (0.0, 0, 0.0, 0.0, 0.0);
    for seed in 0..100u64 {
        let run = learn(cfg, exploration, uncut, seed).unwrap();
        let first = if all_tried {
            run.all_visited_at.and_then(|from| {
                (from..=uncut).find(|&i| run.optimal_states[i - 1] == cfg.learning.states)
            })
        } else {
            run.iterations_to_optimal
        };
        match first.filter(|&i| i <= budget) {
            Some(i) => {
                f100 += i as f64;
                reached += 1;
            }
            None => f100 += (budget + 1) as f64,
        }
        f += first.unwrap_or(uncut + 1) as f64;
        settled += run.settled_at.unwrap_or(uncut + 1) as f64;
        // Optimal from some iteration to the end of the paper's budget.
        let o = &run.optimal_states[..budget];
        s100 += match o.iter().rposition(|&m| m != cfg.learning.states) {
            None => 1,
            Some(last) if last + 1 < budget => last + 2,
            Some(_) => budget + 1,
        } as f64;
    }
    Figures {
        mean_first_100: f100 / 100.0,
        reached_100: reached,
        mean_first_uncut: f / 100.0,
        mean_settled_uncut: settled / 100.0,
        mean_settled_100: s100 / 100.0,
    }
}

#[test]
fn fig_8_readings_of_the_papers_setup_side_by_side() {
    let base = LiftConfig::default();
    let mut variants: Vec<(&str, LiftConfig)> =
        vec![("shipped (alpha 0.5, gamma 0.2)", base.clone())];
    for (name, alpha, gamma) in [
        ("alpha 0.1", 0.1, 0.2),
        ("alpha 1.0", 1.0, 0.2),
        ("gamma 0", 0.5, 0.0),
        ("gamma 0.5", 0.5, 0.5),
        ("alpha 0.1, gamma 0.5", 0.1, 0.5),
    ] {
        let mut c = base.clone();
        c.learning.learning_rate = alpha;
        c.learning.discount = gamma;
        variants.push((name, c));
    }
    let mut c = base.clone();
    c.sim.person_noise_m = 0.0;
    variants.push(("no tremor", c));
    let mut c = base.clone();
    c.sim.person_noise_m = 0.003;
    variants.push(("tremor 3 mm", c));
    let mut c = base.clone();
    c.sim.lift_duration_s = 4.0;
    c.sim.lift_duration_jitter_s = 0.8;
    variants.push(("person twice as fast", c));
    let mut c = base.clone();
    c.sim.hold_s = 4.0;
    variants.push(("holds 4 s", c));
    println!(
        "| reading | guided: mean first (100, not reached = 101) | reached | uncut first | uncut settled | settled within 100 | random: mean first (100) | reached | uncut first | uncut settled | settled within 100 |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut rows: Vec<(&str, &LiftConfig, bool)> =
        variants.iter().map(|(n, c)| (*n, c, false)).collect();
    rows.insert(1, ("every action of every state tried first", &base, true));
    for (name, cfg, all_tried) in rows {
        let g = measure_with(cfg, Exploration::Guided, all_tried);
        let r = measure_with(cfg, Exploration::Random, all_tried);
        println!(
            "| {name} | {:.1} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {:.1} | {:.1} | {:.1} |",
            g.mean_first_100,
            g.reached_100,
            g.mean_first_uncut,
            g.mean_settled_uncut,
            g.mean_settled_100,
            r.mean_first_100,
            r.reached_100,
            r.mean_first_uncut,
            r.mean_settled_uncut,
            r.mean_settled_100
        );
        // In every reading guided exploration is the faster one.
        assert!(g.mean_first_uncut < r.mean_first_uncut, "{name}");
    }
}

/// The closed loop of a configuration's optimal policy over 20 people of
/// 120 s each: mean, p95 and max |inclination|, deg.
fn closed_loop_over_people(cfg: &LiftConfig) -> (f64, f64, f64) {
    use apprentice_learner::lift::experiment::closed_loop;
    use apprentice_learner::lift::qlearn::{optimal_policy, state_of};
    let l = &cfg.learning;
    let optimal = optimal_policy(cfg);
    let (mut mean, mut p95, mut max) = (0.0, 0.0, 0.0f64);
    for seed in 100..120u64 {
        let s = closed_loop(cfg, "optimal", seed, 120.0, |inc| {
            Ok(l.hand_steps_m[optimal[state_of(inc, l)]])
        })
        .unwrap();
        mean += s.mean_abs_inclination_rad.to_degrees() / 20.0;
        p95 += s.p95_abs_inclination_rad.to_degrees() / 20.0;
        max = max.max(s.max_abs_inclination_rad.to_degrees());
    }
    (mean, p95, max)
}

#[test]
fn predicting_the_person_with_windows_side_by_side() {
    use apprentice_learner::lift::qlearn::StateInput;
    let measured = LiftConfig::default();
    let mut rows = vec![("measured (the paper)".to_string(), measured.clone())];
    for w in [1, 2, 3, 4, 6, 8] {
        let mut c = measured.clone();
        c.learning.state_input = StateInput::Predicted;
        c.learning.prediction_window_steps = w;
        rows.push((format!("predicted, window {w}"), c));
    }
    println!(
        "| state | guided first (100) | random first (100) | closed loop mean | p95 | max (deg, 20 people x 120 s) |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: |");
    let base = closed_loop_over_people(&measured);
    for (name, cfg) in &rows {
        let g = measure(cfg, Exploration::Guided);
        let r = measure(cfg, Exploration::Random);
        let (mean, p95, max) = closed_loop_over_people(cfg);
        println!(
            "| {name} | {:.1} | {:.1} | {mean:.3} | {p95:.3} | {max:.3} |",
            g.mean_first_100, r.mean_first_100
        );
        // Any prediction levels better than following on the mean.
        if cfg.learning.state_input == StateInput::Predicted {
            assert!(mean < base.0, "{name}: {mean} vs {}", base.0);
        }
        assert!(g.mean_first_uncut < r.mean_first_uncut, "{name}");
    }
}

#[test]
fn no_bin_width_reset_or_step_size_gives_the_papers_pair_of_figures() {
    // The geometry of the states and actions (Fig. 4 is not in the text):
    // bins of 0.75-2 cm, resets at 3-8 cm, small/big steps 5/15-15/30 mm
    // (2 cm bins with a 3 cm reset is no setup: the reset must lie beyond
    // the outer states' inner edge, and validation says so).
    println!(
        "| bin cm | reset cm | steps mm | guided first (100) | guided uncut | random first (100) | random uncut |"
    );
    println!("| ---: | ---: | --- | ---: | ---: | ---: | ---: |");
    let mut best_guided = f64::INFINITY;
    let cell = |bin_cm: f64, reset_cm: f64, small_mm: f64, big_mm: f64| {
        let mut c = LiftConfig::default();
        let l = c.sim.table_length_m;
        c.learning.inclination_bin_rad = (bin_cm / 100.0 / l).atan();
        c.sim.reset_inclination_rad = (reset_cm / 100.0 / l).atan();
        let (s, b) = (small_mm / 1000.0, big_mm / 1000.0);
        c.learning.hand_steps_m = vec![-b, -s, 0.0, s, b];
        c
    };
    let mut grid = Vec::new();
    for bin in [0.75, 1.0, 1.5, 2.0] {
        for reset in [3.0, 4.0, 6.0, 8.0] {
            grid.push((bin, reset, 10.0, 25.0));
        }
    }
    for (small, big) in [
        (5.0, 15.0),
        (5.0, 20.0),
        (8.0, 20.0),
        (10.0, 20.0),
        (10.0, 30.0),
        (15.0, 30.0),
    ] {
        grid.push((1.0, 4.0, small, big));
    }
    for (bin, reset, small, big) in grid {
        let cfg = cell(bin, reset, small, big);
        if cfg.validate().is_err() {
            continue;
        }
        let g = measure(&cfg, Exploration::Guided);
        let r = measure(&cfg, Exploration::Random);
        println!(
            "| {bin} | {reset} | {small}/{big} | {:.1} | {:.1} | {:.1} | {:.1} |",
            g.mean_first_100, g.mean_first_uncut, r.mean_first_100, r.mean_first_uncut
        );
        assert!(
            !(g.mean_first_100 <= 40.0 && r.mean_first_uncut > 100.0),
            "{bin} cm, {reset} cm, {small}/{big} mm reproduces the paper"
        );
        best_guided = best_guided.min(g.mean_first_100);
    }
    // The shipped geometry (1 cm, 4 cm, 10/25 mm) is the grid's fastest
    // for guided exploration.
    assert!(
        (best_guided - measure(&cell(1.0, 4.0, 10.0, 25.0), Exploration::Guided).mean_first_100)
            .abs()
            < 1e-9
    );
}
