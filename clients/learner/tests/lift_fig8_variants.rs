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
    let (budget, uncut) = (100, 2000);
    let (mut f100, mut reached, mut f, mut settled, mut s100) = (0.0, 0, 0.0, 0.0, 0.0);
    for seed in 0..100u64 {
        let run = learn(cfg, exploration, uncut, seed).unwrap();
        let first = run.iterations_to_optimal;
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
    for (name, cfg) in &variants {
        let g = measure(cfg, Exploration::Guided);
        let r = measure(cfg, Exploration::Random);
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
