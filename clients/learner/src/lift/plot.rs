//! Paper 003's Fig. 8 as SVG: one experiment's learning performance for
//! random (a) and guided (b) exploration, and over all seeds the share of
//! experiments that had reached the optimal policy by each iteration (with
//! the other state input's, the report's variant, beside them); and,
//! beyond the paper, the learners' closed-loop curves.

use std::path::Path;

use plotters::prelude::*;

use super::experiment::{ExplorationReport, LiftReport};
use crate::plot::{PlotError, tick_label, whole_label};

/// Writes the lift experiment's figure to `path` (SVG).
pub fn plot_lift(report: &LiftReport, path: &Path) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let root = SVGBackend::new(path, (1300, 1300)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (upper, rest) = root.split_vertically(450);
    let (lower, curves) = rest.split_vertically(450);
    let (left, right) = upper.split_horizontally(650);
    let colours = [RGBColor(230, 120, 0), BLUE];
    let states = report.states as f64;
    let panels: [(&ExplorationReport, &str); 2] = [
        (&report.random, "(a) random exploration"),
        (&report.guided, "(b) guided exploration (Algorithm 1)"),
    ];
    for ((r, title), (area, colour)) in panels
        .iter()
        .zip([(&left, colours[0]), (&right, colours[1])])
    {
        let reached = r
            .iterations_to_optimal
            .first()
            .copied()
            .flatten()
            .map_or("not reached".to_string(), |i| format!("optimal at {i}"));
        let mut c = ChartBuilder::on(area)
            .caption(
                format!("{title}: first seed, {reached}"),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..report.iterations as f64, 0f64..states + 0.5)
            .map_err(|e| err(&e))?;
        c.configure_mesh()
            .x_desc("iteration")
            .y_desc("states with the optimal greedy action")
            .x_label_formatter(&whole_label)
            .y_label_formatter(&whole_label)
            .draw()
            .map_err(|e| err(&e))?;
        c.draw_series(LineSeries::new(
            r.mean_optimal_states
                .iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64, *v)),
            colour.mix(0.4).stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label(format!("mean over {} seeds", report.seeds.len()))
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 18, y)], colour.mix(0.4).stroke_width(2))
        });
        c.draw_series(LineSeries::new(
            r.first_seed_optimal_states
                .iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64, *v as f64)),
            colour.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label("first seed")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }

    let n = report.guided.reached_fraction.len().max(1) as f64;
    let mut c = ChartBuilder::on(&lower)
        .caption(
            format!(
                "experiments that reached the optimal policy (of {}); guided mean {:.1}, random {:.1} within {} (not reached: {})",
                report.seeds.len(),
                report.guided.mean_iterations_censored,
                report.random.mean_iterations_censored,
                report.iterations,
                report.iterations + 1
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((1f64..n).log_scale(), 0f64..1.02)
        .map_err(|e| err(&e))?;
    let ff = tick_label(0.0, 1.02);
    c.configure_mesh()
        .x_desc("iteration (log scale)")
        .y_desc("fraction reached")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&ff)
        .draw()
        .map_err(|e| err(&e))?;
    for (r, colour) in [(&report.random, colours[0]), (&report.guided, colours[1])] {
        c.draw_series(LineSeries::new(
            r.reached_fraction
                .iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64, *v)),
            colour.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label(match r.exploration {
            super::qlearn::Exploration::Guided => "guided",
            super::qlearn::Exploration::Random => "random",
        })
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    // The other state input on the same seeds, thinner and lighter.
    let v = &report.variant;
    let input = match v.state_input {
        super::qlearn::StateInput::Measured => "measured state",
        super::qlearn::StateInput::Predicted => "predicted state",
    };
    for (r, colour, name) in [
        (&v.random, colours[0], "random"),
        (&v.guided, colours[1], "guided"),
    ] {
        let style = colour.mix(0.45).stroke_width(1);
        c.draw_series(LineSeries::new(
            r.reached_fraction
                .iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64, *v)),
            style,
        ))
        .map_err(|e| err(&e))?
        .label(format!("{name}, {input}"))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    }
    let budget = report.iterations as f64;
    c.draw_series(LineSeries::new(
        [(budget, 0.0), (budget, 1.02)],
        BLACK.mix(0.5).stroke_width(1),
    ))
    .map_err(|e| err(&e))?;
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;

    // Beyond the paper: each learner's policy after N iterations, in
    // closed loop.
    let top = report
        .closed_loop_curves
        .iter()
        .flat_map(|c| c.mean_abs_inclination_rad.iter())
        .fold(0.0f64, |m, v| m.max(v.to_degrees()))
        .max(0.1)
        * 1.1;
    let budgets = || {
        report
            .closed_loop_curves
            .iter()
            .flat_map(|c| c.iterations.iter().copied())
    };
    let n_min = budgets().min().unwrap_or(1).max(1) as f64;
    let n_max = (budgets().max().unwrap_or(1) as f64).max(2.0 * n_min);
    let mut c = ChartBuilder::on(&curves)
        .caption(
            format!(
                "beyond the paper: the policy after N iterations in closed loop ({} seeds, each against its own person)",
                report.seeds.len()
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((0.8 * n_min..1.25 * n_max).log_scale(), 0f64..top)
        .map_err(|e| err(&e))?;
    c.configure_mesh()
        .x_labels(6)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .x_desc("learning iterations N (log scale)")
        .y_desc("mean |inclination|, deg")
        .draw()
        .map_err(|e| err(&e))?;
    for curve in &report.closed_loop_curves {
        use super::experiment::Learner;
        use super::qlearn::StateInput;
        let colour = match curve.learner {
            Learner::TabularGuided => colours[1],
            Learner::ContinuousRandom => RGBColor(0, 150, 60),
        };
        let (style, input) = match curve.state_input {
            StateInput::Measured => (colour.mix(0.5).stroke_width(2), "measured"),
            StateInput::Predicted => (colour.stroke_width(3), "predicted"),
        };
        let name = match curve.learner {
            Learner::TabularGuided => "tabular, guided",
            Learner::ContinuousRandom => "continuous, random",
        };
        let points: Vec<(f64, f64)> = curve
            .iterations
            .iter()
            .zip(&curve.mean_abs_inclination_rad)
            .map(|(&n, v)| (n as f64, v.to_degrees()))
            .collect();
        c.draw_series(PointSeries::of_element(
            points.clone(),
            4,
            style,
            &|p, s, st| Circle::new(p, s, st.filled()),
        ))
        .map_err(|e| err(&e))?;
        c.draw_series(LineSeries::new(points, style))
            .map_err(|e| err(&e))?
            .label(format!("{name}, {input} state"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
