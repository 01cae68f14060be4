//! The report as a picture (SVG): the demonstrations seen from above with
//! the nominal trajectory, each obstacle's learned 1-sigma ellipse and the
//! learned utility's response; and the nominal per axis over time with its
//! 2-sigma band among the demonstrations' samples.

use std::path::Path;

use nalgebra::Matrix2;
use plotters::prelude::*;

use crate::lfd::demo::{DemoEntry, Demonstration};
use crate::lfd::pipeline::LearnedTask;

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct PlotError {
    /// The output file.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if lo.is_finite() && hi.is_finite() {
        (lo - pad, hi + pad)
    } else {
        (0.0, 1.0)
    }
}

/// Writes the task's plot to `path` (SVG).
pub fn plot_task(
    learned: &LearnedTask,
    demos: &[(DemoEntry, Demonstration)],
    path: &Path,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let root = SVGBackend::new(path, (1400, 620)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(640);

    // Top view.
    let all = demos.iter().flat_map(|(_, d)| d.base_p_m.iter());
    let (x0, x1) = range(all.clone().map(|p| p[0]), 0.05);
    let (y0, y1) = range(all.map(|p| p[1]), 0.05);
    let span = (x1 - x0).max(y1 - y0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut top = ChartBuilder::on(&left)
        .caption(
            format!("{}: seen from above (base frame)", learned.report.task),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(
            cy + 0.5 * span..cy - 0.5 * span,
            cx - 0.5 * span..cx + 0.5 * span,
        )
        .map_err(|e| err(&e))?;
    top.configure_mesh()
        .x_desc("y, m")
        .y_desc("x, m")
        .draw()
        .map_err(|e| err(&e))?;
    for (e, d) in demos {
        let colour = if e.obstacles.is_empty() {
            RGBColor(170, 170, 170)
        } else {
            RGBColor(240, 150, 60)
        };
        top.draw_series(LineSeries::new(
            d.base_p_m.iter().map(|p| (p[1], p[0])),
            colour.stroke_width(1),
        ))
        .map_err(|e| err(&e))?;
    }
    top.draw_series(LineSeries::new(
        learned.nominal_m.iter().map(|p| (p.y, p.x)),
        BLUE.stroke_width(3),
    ))
    .map_err(|e| err(&e))?
    .label("nominal (GP mean)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(3)));
    for (_, obstacles, z) in &learned.reproductions {
        top.draw_series(LineSeries::new(
            z.iter().map(|p| (p.y, p.x)),
            RED.stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
        for o in obstacles {
            let Some((_, class)) = learned.classes.get(o.class) else {
                continue;
            };
            let theta: Matrix2<f64> = class.theta_m2.fixed_view::<2, 2>(0, 0).into_owned();
            let Some(c) = theta.cholesky() else { continue };
            let l = c.l();
            let ellipse: Vec<(f64, f64)> = (0..=64)
                .map(|i| {
                    let a = i as f64 / 64.0 * std::f64::consts::TAU;
                    let v = l * nalgebra::Vector2::new(a.cos(), a.sin());
                    (o.base_p_m.y + v.y, o.base_p_m.x + v.x)
                })
                .collect();
            top.draw_series(LineSeries::new(ellipse, BLACK.stroke_width(2)))
                .map_err(|e| err(&e))?;
            top.draw_series(std::iter::once(Circle::new(
                (o.base_p_m.y, o.base_p_m.x),
                4,
                BLACK.filled(),
            )))
            .map_err(|e| err(&e))?;
        }
    }
    top.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(|e| err(&e))?;

    // Each axis over time, with the 2-sigma band.
    let panels = right.split_evenly((3, 1));
    let names = ["x", "y", "z"];
    let t_end = learned.nominal_t_s.last().copied().unwrap_or(1.0).max(1e-3);
    for (a, area) in panels.iter().enumerate() {
        // Each sample at the phase it was regressed at (after the time
        // alignment), on the nominal's time axis.
        let samples = learned
            .nominal_demo_phases
            .iter()
            .flat_map(|(name, phases)| {
                demos
                    .iter()
                    .find(|(e, _)| &e.name == name)
                    .into_iter()
                    .flat_map(move |(_, d)| {
                        phases
                            .iter()
                            .zip(&d.base_p_m)
                            .map(move |(s, p)| (s * t_end, p[a]))
                    })
            });
        let (v0, v1) = range(
            samples
                .clone()
                .map(|s| s.1)
                .chain(learned.nominal_m.iter().map(|p| p[a])),
            0.005,
        );
        let mut ch = ChartBuilder::on(area)
            .caption(
                format!(
                    "{}: nominal, 2-sigma band, demonstrations (time-aligned)",
                    names[a]
                ),
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, v0..v1)
            .map_err(|e| err(&e))?;
        ch.configure_mesh()
            .x_desc("t, s")
            .y_desc(format!("{}, m", names[a]))
            .draw()
            .map_err(|e| err(&e))?;
        ch.draw_series(
            samples.map(|(t, v)| Circle::new((t, v), 1, RGBColor(150, 150, 150).filled())),
        )
        .map_err(|e| err(&e))?;
        let band: Vec<(f64, f64)> = learned
            .nominal_t_s
            .iter()
            .zip(&learned.nominal_m)
            .zip(&learned.nominal_variance_m2)
            .map(|((t, p), v)| (*t, p[a] + 2.0 * v[a].sqrt()))
            .chain(
                learned
                    .nominal_t_s
                    .iter()
                    .zip(&learned.nominal_m)
                    .zip(&learned.nominal_variance_m2)
                    .rev()
                    .map(|((t, p), v)| (*t, p[a] - 2.0 * v[a].sqrt())),
            )
            .collect();
        ch.draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.25).filled())))
            .map_err(|e| err(&e))?;
        ch.draw_series(LineSeries::new(
            learned
                .nominal_t_s
                .iter()
                .zip(&learned.nominal_m)
                .map(|(t, p)| (*t, p[a])),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Paper 000's Fig. 5 and 6 for the fixed-object experiment: the mean
/// reward per trial of each strategy over the seeds, and the offsets the
/// first seed tried (ours: filled without, hollow with the perturbed
/// second search; random search with sigma 0.005 as crosses).
pub fn plot_fixed_object(
    report: &crate::iedl::experiment::FixedObjectReport,
    path: &Path,
) -> Result<(), PlotError> {
    use crate::iedl::experiment::Strategy;
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let root = SVGBackend::new(path, (1300, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(700);
    let colours = [BLUE, RGBColor(230, 120, 0), RGBColor(0, 150, 60)];
    let label = |s: &Strategy| match s {
        Strategy::ExpectedDeviation => "expected deviation (ours)".to_string(),
        Strategy::RandomSearch { sigma_m } => format!("random search, sigma {sigma_m}"),
    };
    let mut c = ChartBuilder::on(&left)
        .caption(
            format!("reward per trial, mean over {} seeds", report.seeds.len()),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..report.trials as f64, 0.85f64..1.0)
        .map_err(|e| err(&e))?;
    c.configure_mesh()
        .x_desc("trial (0: the imitated demonstration)")
        .y_desc("reward (eq. 10)")
        .draw()
        .map_err(|e| err(&e))?;
    for (s, colour) in report.strategies.iter().zip(colours) {
        c.draw_series(LineSeries::new(
            s.mean_curve
                .iter()
                .enumerate()
                .map(|(i, r)| (i as f64, r.max(0.85))),
            colour.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label(label(&s.strategy))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;

    let all = report.first_seed_trials.iter().take(2).flatten();
    let (x0, x1) = range(all.clone().map(|t| t.offset_m[0]), 0.01);
    let (y0, y1) = range(all.map(|t| t.offset_m[1]), 0.01);
    let mut o = ChartBuilder::on(&right)
        .caption("offsets tried (first seed)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x1..x0, y0..y1)
        .map_err(|e| err(&e))?;
    o.configure_mesh()
        .x_desc("offset x, m")
        .y_desc("offset y, m")
        .draw()
        .map_err(|e| err(&e))?;
    if let Some(rs) = report.first_seed_trials.get(1) {
        o.draw_series(rs.iter().map(|t| {
            Cross::new(
                (t.offset_m[0], t.offset_m[1]),
                4,
                colours[1].stroke_width(1),
            )
        }))
        .map_err(|e| err(&e))?;
    }
    if let Some(ours) = report.first_seed_trials.first() {
        o.draw_series(LineSeries::new(
            ours.iter().map(|t| (t.offset_m[0], t.offset_m[1])),
            BLUE.mix(0.3),
        ))
        .map_err(|e| err(&e))?;
        o.draw_series(ours.iter().map(|t| {
            let style = if t.perturbed {
                RED.stroke_width(2)
            } else {
                BLUE.filled()
            };
            Circle::new((t.offset_m[0], t.offset_m[1]), 4, style)
        }))
        .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Paper 001's Fig. 7 and 8 for the workspace experiment (first seed): the
/// table area seen from above with every object position (grey) and those
/// where the robot asked for a demonstration (blue), the reward of every
/// trial with the median over a window of 100, and the reward against the
/// object's place coloured by trial.
pub fn plot_workspace(
    report: &crate::iedl::experiment::WorkspaceReport,
    area_min_m: [f64; 2],
    area_max_m: [f64; 2],
    path: &Path,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let t = &report.first_seed_trials;
    let root = SVGBackend::new(path, (1300, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (upper, lower) = root.split_vertically(540);
    let (left, right) = upper.split_horizontally(420);
    let mut top = ChartBuilder::on(&left)
        .caption("demonstrations asked for (first seed)", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(
            (area_max_m[1] + 0.02)..(area_min_m[1] - 0.02),
            (area_min_m[0] - 0.02)..(area_max_m[0] + 0.02),
        )
        .map_err(|e| err(&e))?;
    top.configure_mesh()
        .x_desc("object y, m")
        .y_desc("object x, m")
        .draw()
        .map_err(|e| err(&e))?;
    top.draw_series(
        t.iter()
            .map(|x| Circle::new((x.object_m[1], x.object_m[0]), 1, BLACK.mix(0.25).filled())),
    )
    .map_err(|e| err(&e))?;
    top.draw_series(
        t.iter()
            .filter(|x| x.demonstrated)
            .map(|x| Circle::new((x.object_m[1], x.object_m[0]), 5, BLUE.filled())),
    )
    .map_err(|e| err(&e))?;
    let n = t.len() as f64;
    let mut c = ChartBuilder::on(&right)
        .caption(
            format!(
                "reward per trial (first seed; {} demonstrations)",
                t.iter().filter(|x| x.demonstrated).count()
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..n, 0.85f64..1.0)
        .map_err(|e| err(&e))?;
    c.configure_mesh()
        .x_desc("trial")
        .y_desc("reward (eq. 10; below 0.85: not plotted)")
        .draw()
        .map_err(|e| err(&e))?;
    c.draw_series(t.iter().filter(|x| x.reward >= 0.85).map(|x| {
        let colour = if x.demonstrated {
            BLUE.mix(1.0)
        } else {
            BLACK.mix(0.4)
        };
        Circle::new((x.trial as f64, x.reward), 2, colour.filled())
    }))
    .map_err(|e| err(&e))?;
    let running: Vec<(f64, f64)> = (0..t.len())
        .map(|i| {
            let lo = i.saturating_sub(99);
            let mut w: Vec<f64> = t[lo..=i].iter().map(|x| x.reward).collect();
            w.sort_by(f64::total_cmp);
            (i as f64, w[w.len() / 2].max(0.85))
        })
        .collect();
    c.draw_series(LineSeries::new(
        running,
        RGBColor(230, 120, 0).stroke_width(2),
    ))
    .map_err(|e| err(&e))?;

    // Fig. 8, bottom: reward against the object's place across the table,
    // the trial encoded by colour (first 500 trials, failures left out).
    let shown: Vec<_> = t.iter().take(500).filter(|x| x.reward > 0.0).collect();
    let mut by_place = ChartBuilder::on(&lower)
        .caption(
            "reward by object place y (colour: trial, dark early -> light late; first 500, failures left out)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d((area_max_m[1] + 0.02)..(area_min_m[1] - 0.02), 0.85f64..1.0)
        .map_err(|e| err(&e))?;
    by_place
        .configure_mesh()
        .x_desc("object y, m")
        .y_desc("reward")
        .draw()
        .map_err(|e| err(&e))?;
    by_place
        .draw_series(shown.iter().map(|x| {
            let u = x.trial as f64 / 500.0;
            let colour = HSLColor(0.7 - 0.55 * u, 0.8, 0.25 + 0.45 * u);
            Circle::new((x.object_m[1], x.reward.max(0.85)), 3, colour.filled())
        }))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
