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

/// Tick labels for an axis over `lo..hi`: as many decimals as a tenth of
/// the span needs (none on an axis of whole numbers: "100", not "100.0"),
/// and never "-0".
pub fn tick_label(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let step = ((hi - lo).abs() / 10.0).max(1e-12);
    let decimals = (-step.log10()).ceil().clamp(0.0, 6.0) as usize;
    move |v: &f64| {
        let text = format!("{v:.decimals$}");
        match text.strip_prefix('-') {
            Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_owned(),
            _ => text,
        }
    }
}

/// Tick labels for an axis of whole numbers (trials, iterations): a whole
/// number as such ("7"), a tick between two left blank.
pub fn whole_label(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        let r = v.round();
        format!("{}", if r == 0.0 { 0.0 } else { r })
    } else {
        String::new()
    }
}

/// What a task's plot shows beyond the learned task and its
/// demonstrations: the model's path generalised to the requested start and
/// goal (`apprentice learn demos --goal`).
#[derive(Debug, Clone, Copy, Default)]
pub struct TaskPlotExtras<'a> {
    /// The model's path (the DMP's rollout the daemon runs), base frame, m.
    pub model_path_m: Option<&'a [[f64; 3]]>,
    /// The requested goal, base frame, m (drawn when given).
    pub goal_m: Option<[f64; 3]>,
}

/// Writes the task's plot to `path` (SVG).
pub fn plot_task(
    learned: &LearnedTask,
    demos: &[(DemoEntry, Demonstration)],
    extras: TaskPlotExtras<'_>,
    path: &Path,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let root = SVGBackend::new(path, (1400, 620)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(640);

    // Top view. The model path and the goal count for the extent; the
    // upper quarter (larger x) is kept free for the legend, so it never
    // hides a path's end.
    let all: Vec<[f64; 3]> = demos
        .iter()
        .flat_map(|(_, d)| d.base_p_m.iter().map(|p| [p[0], p[1], p[2]]))
        .chain(extras.model_path_m.into_iter().flatten().copied())
        .chain(extras.goal_m)
        .collect();
    let (x0, x1) = range(all.iter().map(|p| p[0]), 0.05);
    let (y0, y1) = range(all.iter().map(|p| p[1]), 0.05);
    let span = (x1 - x0).max(y1 - y0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (v_lo, v_hi) = (cx - 0.5 * span, cx + 0.5 * span + 0.35 * span);
    let (h_lo, h_hi) = (cy + 0.5 * span, cy - 0.5 * span);
    let mut top = ChartBuilder::on(&left)
        .caption(
            format!("{}: seen from above (base frame)", learned.report.task),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(h_lo..h_hi, v_lo..v_hi)
        .map_err(|e| err(&e))?;
    let (fx, fy) = (tick_label(h_hi, h_lo), tick_label(v_lo, v_hi));
    top.configure_mesh()
        .x_desc("y, m")
        .y_desc("x, m")
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .draw()
        .map_err(|e| err(&e))?;
    let free = RGBColor(170, 170, 170);
    let around = RGBColor(240, 150, 60);
    let (mut free_labelled, mut around_labelled) = (false, false);
    for (e, d) in demos {
        let plain = e.obstacles.is_empty();
        let colour = if plain { free } else { around };
        let series = top
            .draw_series(LineSeries::new(
                d.base_p_m.iter().map(|p| (p[1], p[0])),
                colour.stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
        // One legend entry per kind of demonstration.
        let first = if plain {
            !std::mem::replace(&mut free_labelled, true)
        } else {
            !std::mem::replace(&mut around_labelled, true)
        };
        if first {
            series
                .label(if plain {
                    "demonstration, no obstacle"
                } else {
                    "demonstration around obstacles"
                })
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(1))
                });
        }
    }
    top.draw_series(LineSeries::new(
        learned.nominal_m.iter().map(|p| (p.y, p.x)),
        BLUE.stroke_width(3),
    ))
    .map_err(|e| err(&e))?
    .label("nominal (GP mean)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(3)));
    let mut reproduction_labelled = false;
    let mut obstacle_labelled = false;
    for (_, obstacles, z) in &learned.reproductions {
        let series = top
            .draw_series(LineSeries::new(
                z.iter().map(|p| (p.y, p.x)),
                RED.stroke_width(2),
            ))
            .map_err(|e| err(&e))?;
        if !std::mem::replace(&mut reproduction_labelled, true) {
            series
                .label("learned utility's solution (eq. 4) for a demonstration's obstacles")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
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
            let first = !std::mem::replace(&mut obstacle_labelled, true);
            let series = top
                .draw_series(LineSeries::new(ellipse, BLACK.stroke_width(2)))
                .map_err(|e| err(&e))?;
            if first {
                series
                    .label("learned 1-sigma ellipse of the obstacle's class")
                    .legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2))
                    });
            }
            let centre = top
                .draw_series(std::iter::once(Circle::new(
                    (o.base_p_m.y, o.base_p_m.x),
                    4,
                    BLACK.filled(),
                )))
                .map_err(|e| err(&e))?;
            if first {
                centre
                    .label("obstacle")
                    .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
            }
        }
    }
    let model = RGBColor(0, 150, 60);
    if let Some(path_m) = extras.model_path_m {
        top.draw_series(LineSeries::new(
            path_m.iter().map(|p| (p[1], p[0])),
            model.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label("the model's path (DMP) to the requested start and goal")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], model.stroke_width(2)));
    }
    if let Some(g) = extras.goal_m {
        top.draw_series(std::iter::once(Cross::new(
            (g[1], g[0]),
            7,
            model.stroke_width(3),
        )))
        .map_err(|e| err(&e))?
        .label("requested goal")
        .legend(move |(x, y)| Cross::new((x + 10, y), 6, model.stroke_width(3)));
    }
    top.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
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
        let (ft, fv) = (tick_label(0.0, t_end), tick_label(v0, v1));
        ch.configure_mesh()
            .x_desc("t, s")
            .y_desc(format!("{}, m", names[a]))
            .x_label_formatter(&ft)
            .y_label_formatter(&fv)
            .draw()
            .map_err(|e| err(&e))?;
        let grey = RGBColor(150, 150, 150);
        let dots = ch
            .draw_series(samples.map(|(t, v)| Circle::new((t, v), 1, grey.filled())))
            .map_err(|e| err(&e))?;
        if a == 0 {
            dots.label("demonstration samples")
                .legend(move |(x, y)| Circle::new((x + 10, y), 2, grey.filled()));
        }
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
        let band = ch
            .draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.25).filled())))
            .map_err(|e| err(&e))?;
        if a == 0 {
            band.label("2-sigma band").legend(|(x, y)| {
                Rectangle::new([(x, y - 4), (x + 20, y + 4)], BLUE.mix(0.25).filled())
            });
        }
        let line = ch
            .draw_series(LineSeries::new(
                learned
                    .nominal_t_s
                    .iter()
                    .zip(&learned.nominal_m)
                    .map(|(t, p)| (*t, p[a])),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| err(&e))?;
        if a == 0 {
            line.label("nominal (GP mean)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            ch.configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.9))
                .draw()
                .map_err(|e| err(&e))?;
        }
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
    let fr = tick_label(0.85, 1.0);
    c.configure_mesh()
        .x_desc("trial (0: the imitated demonstration)")
        .y_desc("reward (eq. 10)")
        .x_label_formatter(&whole_label)
        .y_label_formatter(&fr)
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
    let (fox, foy) = (tick_label(x1, x0), tick_label(y0, y1));
    o.configure_mesh()
        .x_desc("offset x, m")
        .y_desc("offset y, m")
        .x_label_formatter(&fox)
        .y_label_formatter(&foy)
        .draw()
        .map_err(|e| err(&e))?;
    if let Some(rs) = report.first_seed_trials.get(1) {
        let random = colours[1];
        o.draw_series(
            rs.iter()
                .map(|t| Cross::new((t.offset_m[0], t.offset_m[1]), 4, random.stroke_width(1))),
        )
        .map_err(|e| err(&e))?
        .label(
            report
                .strategies
                .get(1)
                .map_or_else(|| "random search".to_owned(), |s| label(&s.strategy)),
        )
        .legend(move |(x, y)| Cross::new((x + 10, y), 4, random.stroke_width(1)));
    }
    if let Some(ours) = report.first_seed_trials.first() {
        o.draw_series(LineSeries::new(
            ours.iter().map(|t| (t.offset_m[0], t.offset_m[1])),
            BLUE.mix(0.3),
        ))
        .map_err(|e| err(&e))?
        .label("ours: the order of the trials")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.mix(0.3)));
        o.draw_series(
            ours.iter()
                .filter(|t| !t.perturbed)
                .map(|t| Circle::new((t.offset_m[0], t.offset_m[1]), 4, BLUE.filled())),
        )
        .map_err(|e| err(&e))?
        .label("ours: a trial")
        .legend(|(x, y)| Circle::new((x + 10, y), 4, BLUE.filled()));
        o.draw_series(
            ours.iter()
                .filter(|t| t.perturbed)
                .map(|t| Circle::new((t.offset_m[0], t.offset_m[1]), 4, RED.stroke_width(2))),
        )
        .map_err(|e| err(&e))?
        .label("ours: a trial of the perturbed second search")
        .legend(|(x, y)| Circle::new((x + 10, y), 4, RED.stroke_width(2)));
    }
    o.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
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
    let (fwy, fwx) = (
        tick_label(area_min_m[1] - 0.02, area_max_m[1] + 0.02),
        tick_label(area_min_m[0] - 0.02, area_max_m[0] + 0.02),
    );
    top.configure_mesh()
        .x_desc("object y, m")
        .y_desc("object x, m")
        .x_label_formatter(&fwy)
        .y_label_formatter(&fwx)
        .draw()
        .map_err(|e| err(&e))?;
    top.draw_series(
        t.iter()
            .map(|x| Circle::new((x.object_m[1], x.object_m[0]), 1, BLACK.mix(0.25).filled())),
    )
    .map_err(|e| err(&e))?
    .label("object place of a trial")
    .legend(|(x, y)| Circle::new((x + 10, y), 2, BLACK.mix(0.25).filled()));
    top.draw_series(
        t.iter()
            .filter(|x| x.demonstrated)
            .map(|x| Circle::new((x.object_m[1], x.object_m[0]), 5, BLUE.filled())),
    )
    .map_err(|e| err(&e))?
    .label("a demonstration was asked for")
    .legend(|(x, y)| Circle::new((x + 10, y), 5, BLUE.filled()));
    top.configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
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
    let fwr = tick_label(0.85, 1.0);
    c.configure_mesh()
        .x_desc("trial")
        .y_desc("reward (eq. 10; below 0.85: not plotted)")
        .x_label_formatter(&whole_label)
        .y_label_formatter(&fwr)
        .draw()
        .map_err(|e| err(&e))?;
    c.draw_series(
        t.iter()
            .filter(|x| x.reward >= 0.85 && !x.demonstrated)
            .map(|x| Circle::new((x.trial as f64, x.reward), 2, BLACK.mix(0.4).filled())),
    )
    .map_err(|e| err(&e))?
    .label("practised trial")
    .legend(|(x, y)| Circle::new((x + 10, y), 2, BLACK.mix(0.4).filled()));
    c.draw_series(
        t.iter()
            .filter(|x| x.reward >= 0.85 && x.demonstrated)
            .map(|x| Circle::new((x.trial as f64, x.reward), 2, BLUE.filled())),
    )
    .map_err(|e| err(&e))?
    .label("demonstrated trial")
    .legend(|(x, y)| Circle::new((x + 10, y), 2, BLUE.filled()));
    let running: Vec<(f64, f64)> = (0..t.len())
        .map(|i| {
            let lo = i.saturating_sub(99);
            let mut w: Vec<f64> = t[lo..=i].iter().map(|x| x.reward).collect();
            w.sort_by(f64::total_cmp);
            (i as f64, w[w.len() / 2].max(0.85))
        })
        .collect();
    let orange = RGBColor(230, 120, 0);
    c.draw_series(LineSeries::new(running, orange.stroke_width(2)))
        .map_err(|e| err(&e))?
        .label("median of the last 100 trials")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], orange.stroke_width(2)));
    c.configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;

    // Fig. 8, bottom: reward against the object's place across the table,
    // the trial encoded by colour (first 500 trials, failures left out).
    let shown: Vec<_> = t.iter().take(500).filter(|x| x.reward > 0.0).collect();
    let trial_colour = |u: f64| HSLColor(0.7 - 0.55 * u, 0.8, 0.25 + 0.45 * u);
    let (lower, bar) = lower.split_horizontally(1180);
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
        .x_label_formatter(&fwy)
        .y_label_formatter(&fwr)
        .draw()
        .map_err(|e| err(&e))?;
    by_place
        .draw_series(shown.iter().map(|x| {
            let u = x.trial as f64 / 500.0;
            Circle::new(
                (x.object_m[1], x.reward.max(0.85)),
                3,
                trial_colour(u).filled(),
            )
        }))
        .map_err(|e| err(&e))?;
    // The colour bar: trial 0 (bottom) to 500 (top).
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(52)
        .margin_right(8)
        .y_label_area_size(50)
        .caption("trial", ("sans-serif", 14))
        .build_cartesian_2d(0f64..1.0, 0f64..500.0)
        .map_err(|e| err(&e))?;
    cb.configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .disable_y_mesh()
        .y_label_formatter(&whole_label)
        .draw()
        .map_err(|e| err(&e))?;
    cb.draw_series((0..100).map(|i| {
        let (a, b) = (i as f64 * 5.0, (i + 1) as f64 * 5.0);
        Rectangle::new([(0.0, a), (1.0, b)], trial_colour(a / 500.0).filled())
    }))
    .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
