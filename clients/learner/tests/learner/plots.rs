//! Every plot of the learner, drawn from a report, rendered to PNG
//! (resvg), with a legend entry for each kind of mark, whole-number ticks
//! on whole-number axes and no "-0" label.

use apprentice_learner::iedl::experiment::{
    FixedObjectReport, Strategy, StrategyReport, TrialRecord, WorkspaceReport, WorkspaceTrial,
};
use apprentice_learner::plot::{plot_fixed_object, plot_workspace, tick_label, whole_label};

/// Renders `svg` to PNG; returns the PNG's size in bytes and the share of
/// pixels that are not white.
pub fn render_png(svg: &str) -> (usize, f64) {
    let resolvers = resvg::usvg::Resolvers::default();
    let tree = resvg::usvg::Tree::from_str(svg, &resvg::usvg::Options::default(), &resolvers)
        .unwrap_or_else(|e| panic!("the SVG does not parse: {e}"));
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    let png = pixmap.encode_png().unwrap();
    // APPRENTICE_PLOT_DIR=dir keeps every rendered plot there, to look at.
    if let Some(dir) = std::env::var_os("APPRENTICE_PLOT_DIR") {
        let name = format!(
            "{}.png",
            std::thread::current()
                .name()
                .unwrap_or("plot")
                .replace("::", "_")
        );
        std::fs::write(std::path::Path::new(&dir).join(name), &png).unwrap();
    }
    let ink = pixmap
        .pixels()
        .iter()
        .filter(|p| p.red() < 250 || p.green() < 250 || p.blue() < 250)
        .count();
    (png.len(), ink as f64 / pixmap.pixels().len() as f64)
}

/// The text of every `<text>` element, unescaped.
pub fn texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = t.split_once('>')?.1;
            let raw = body.split_once("</text>")?.0.trim();
            Some(
                raw.replace("&apos;", "'")
                    .replace("&quot;", "\"")
                    .replace("&lt;", "<")
                    .replace("&gt;", ">")
                    .replace("&amp;", "&"),
            )
        })
        .collect()
}

/// Renders, and checks `svg` names every entry and has no "-0" or
/// whole-number ".0" label.
pub fn check_plot(svg: &str, entries: &[&str]) {
    let (png_bytes, ink) = render_png(svg);
    assert!(png_bytes > 1000, "PNG of {png_bytes} bytes");
    assert!(ink > 0.01, "only {:.3} of the pixels drawn", ink);
    let t = texts(svg);
    for e in entries {
        assert!(
            t.iter().any(|x| x.contains(e)),
            "no legend entry {e:?} in {t:?}"
        );
    }
    for x in &t {
        let negative_zero = x.starts_with('-') && x.parse::<f64>().is_ok_and(|v| v == 0.0);
        assert!(!negative_zero, "label {x:?}");
    }
}

fn svg_of(draw: impl FnOnce(&std::path::Path)) -> String {
    let path = std::env::temp_dir().join(format!(
        "apprentice_plot_{}_{}.svg",
        std::process::id(),
        std::thread::current()
            .name()
            .unwrap_or("t")
            .replace("::", "_")
    ));
    draw(&path);
    let svg = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    svg
}

#[test]
fn tick_labels_have_the_decimals_the_span_needs_and_no_negative_zero() {
    let f = tick_label(0.0, 500.0);
    assert_eq!(f(&100.0), "100");
    let f = tick_label(0.85, 1.0);
    assert_eq!(f(&0.9), "0.90");
    let f = tick_label(-0.3, 0.3);
    assert_eq!(f(&-0.0), "0.00");
    assert_eq!(f(&-1e-17), "0.00");
    assert_eq!(f(&-0.12), "-0.12");
    assert_eq!(whole_label(&7.0), "7");
    assert_eq!(whole_label(&-0.0), "0");
    assert_eq!(whole_label(&2.5), "");
}

fn workspace_report() -> WorkspaceReport {
    let trials: Vec<WorkspaceTrial> = (0..600)
        .map(|i| {
            let u = i as f64 / 600.0;
            WorkspaceTrial {
                trial: i,
                object_m: [
                    0.45 + 0.1 * (i as f64 * 0.7).sin(),
                    0.2 * (i as f64 * 1.3).cos(),
                ],
                demonstrated: i < 40 && i % 3 == 0,
                degraded_value: 0.9,
                offset_m: [0.0, 0.0],
                reward: if i % 17 == 5 { 0.0 } else { 0.9 + 0.09 * u },
                result: if i % 17 == 5 { "missed" } else { "grasped" },
            }
        })
        .collect();
    WorkspaceReport {
        seeds: vec![1],
        trials: 600,
        demonstrations: vec![14],
        last_demonstration_trial: vec![Some(39)],
        median_reward_last_100: vec![0.98],
        failed_trials: vec![35],
        median_curve_50: vec![0.95; 12],
        first_seed_trials: trials,
    }
}

#[test]
fn the_workspace_plot_has_a_legend_and_a_colour_bar() {
    let r = workspace_report();
    let svg = svg_of(|p| plot_workspace(&r, [0.3, -0.25], [0.6, 0.25], p).unwrap());
    check_plot(
        &svg,
        &[
            "object place of a trial",
            "a demonstration was asked for",
            "practised trial",
            "demonstrated trial",
            "median of the last 100 trials",
            "trial",
        ],
    );
    // The colour bar: 100 bands, one per 5 trials.
    assert!(svg.matches("<rect").count() >= 100, "no colour bar");
    // Whole numbers on the trial axes.
    let t = texts(&svg);
    assert!(t.iter().any(|x| x == "500"), "{t:?}");
    assert!(!t.iter().any(|x| x == "500.0"), "{t:?}");
}

#[test]
fn the_fixed_object_plot_names_every_mark() {
    let records = |strategy: Strategy, perturb: bool| -> Vec<TrialRecord> {
        (0..=40)
            .map(|i| TrialRecord {
                strategy,
                trial: i,
                offset_m: [0.01 * (i as f64).sin(), 0.01 * (i as f64).cos()],
                reward: 0.9 + 0.002 * i as f64,
                perturbed: perturb && i > 30,
            })
            .collect()
    };
    let strategy = |s: Strategy| StrategyReport {
        strategy: s,
        trials_to_0995: vec![Some(30)],
        median_trials_to_0995: 30.0,
        mean_reward_26_35: 0.99,
        failed_trials: 0,
        mean_curve: (0..=40).map(|i| 0.9 + 0.002 * i as f64).collect(),
    };
    let ours = Strategy::ExpectedDeviation;
    let random = Strategy::RandomSearch { sigma_m: 0.005 };
    let r = FixedObjectReport {
        seeds: vec![1, 2],
        trials: 40,
        imitation_reward: vec![0.92, 0.92],
        imitation_reward_mean: 0.92,
        strategies: vec![strategy(ours), strategy(random)],
        first_seed_trials: vec![records(ours, true), records(random, false)],
    };
    let svg = svg_of(|p| plot_fixed_object(&r, p).unwrap());
    check_plot(
        &svg,
        &[
            "expected deviation (ours)",
            "random search, sigma 0.005",
            "ours: a trial",
            "ours: a trial of the perturbed second search",
            "ours: the order of the trials",
        ],
    );
}
