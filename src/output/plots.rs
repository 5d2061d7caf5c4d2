//! SVG figures written with `--plots`, like the paper's Figs. 9–11: every state against time
//! (estimate, ±σ and truth) in `states.svg`, the scene in the sensor frame at six instants in
//! `scene.svg`, measured and predicted currents in `currents.svg`, and for `corner` the wall
//! states in `walls.svg`. They are for reports and CI artifacts, where no viewer is at hand.
//! Series longer than 2,000 points are thinned evenly for the figures only.

use super::drawing::{self, Point};
use crate::error::Error;
use crate::run::{Estimator, RunOutput, StepRecord};
use crate::scene::{Drawn, Shape};
use plotters::coord::Shift;
use plotters::prelude::*;

const ESTIMATE: RGBColor = RGBColor(31, 119, 180);
const BAND: RGBColor = RGBColor(158, 202, 225);
const TRUTH: RGBColor = RGBColor(214, 39, 40);
const GREY: RGBColor = RGBColor(110, 110, 110);
const SMOOTHED: RGBColor = RGBColor(44, 160, 44);
const REFINED: RGBColor = RGBColor(148, 103, 189);

fn failed(e: impl std::fmt::Display) -> Error {
    Error::Output(format!("figure: {e}"))
}

/// The figures of a run as (file name, SVG text).
pub fn figures(output: &RunOutput) -> Result<Vec<(String, String)>, Error> {
    let all: Vec<usize> = (0..output.states()).collect();
    let mut figures = vec![
        (
            "states.svg".to_string(),
            state_figure(output, &all, "States against time")?,
        ),
        ("scene.svg".to_string(), scene_figure(output)?),
        ("currents.svg".to_string(), current_figure(output)?),
    ];
    if let Some(w) = output.scene.walls {
        figures.push((
            "walls.svg".to_string(),
            state_figure(output, &[w, w + 1, w + 2], "Walls: dx, dy, θc against time")?,
        ));
    }
    Ok(figures)
}

fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let pad = ((hi - lo) * 0.05).max(1e-12);
    (lo - pad)..(hi + pad)
}

type Panel<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// One plotted line: its legend name, colour and (t, value) points.
type Line<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// Most points per plotted series: longer records are thinned evenly (first and last rows kept).
const MAX_POINTS: usize = 2000;

fn thinned(records: &[StepRecord]) -> Vec<StepRecord> {
    drawing::frame_rows(records.len(), MAX_POINTS)
        .into_iter()
        .map(|k| records[k])
        .collect()
}

fn time_panel(
    panel: &Panel,
    title: &str,
    records: &[StepRecord],
    lines: &[Line],
) -> Result<(), Error> {
    let t = range(records.iter().map(|r| r.t));
    let y = range(lines.iter().flat_map(|(_, _, l)| l.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(panel)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(64)
        .build_cartesian_2d(t, y)
        .map_err(failed)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(failed)?;
    for (name, color, points) in lines {
        let color = *color;
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                color.stroke_width(if *name == "estimate" { 2 } else { 1 }),
            ))
            .map_err(failed)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
    }
    chart
        .configure_series_labels()
        .border_style(GREY)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(failed)?;
    Ok(())
}

fn state_figure(output: &RunOutput, states: &[usize], title: &str) -> Result<String, Error> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 240 * states.len() as u32 + 40))
            .into_drawing_area();
        root.fill(&WHITE).map_err(failed)?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(failed)?;
        let panels = root.split_evenly((states.len(), 1));
        let records = &thinned(&output.filter().records);
        for (panel, &i) in panels.iter().zip(states) {
            let mut lines = vec![
                (
                    "estimate",
                    ESTIMATE,
                    records
                        .iter()
                        .map(|r| (r.t, r.state[i]))
                        .collect::<Vec<_>>(),
                ),
                (
                    "+σ",
                    BAND,
                    records
                        .iter()
                        .map(|r| (r.t, r.state[i] + r.sd[i]))
                        .collect(),
                ),
                (
                    "−σ",
                    BAND,
                    records
                        .iter()
                        .map(|r| (r.t, r.state[i] - r.sd[i]))
                        .collect(),
                ),
            ];
            // The smoother's and the refinement's estimates beside the filter's.
            for table in output.tables.iter().skip(1).filter(|t| t.estimator.dense()) {
                let (label, color) = match table.estimator {
                    Estimator::Smoother => ("smoothed", SMOOTHED),
                    _ => ("refined", REFINED),
                };
                lines.push((
                    label,
                    color,
                    thinned(&table.records)
                        .iter()
                        .map(|r| (r.t, r.state[i]))
                        .collect(),
                ));
            }
            if records.first().is_some_and(|r| r.truth.is_some()) {
                lines.push((
                    "truth",
                    TRUTH,
                    records
                        .iter()
                        .map(|r| (r.t, r.truth.map_or(0.0, |t| t[i])))
                        .collect(),
                ));
            }
            time_panel(panel, output.state_names[i], records, &lines)?;
        }
        root.present().map_err(failed)?;
    }
    Ok(svg)
}

fn current_figure(output: &RunOutput) -> Result<String, Error> {
    let mut svg = String::new();
    {
        let m = output.receivers;
        let root =
            SVGBackend::with_string(&mut svg, (900, 220 * m as u32 + 40)).into_drawing_area();
        root.fill(&WHITE).map_err(failed)?;
        let root = root
            .titled("Currents (A): measured and predicted", ("sans-serif", 20))
            .map_err(failed)?;
        let records = &thinned(&output.filter().records);
        for (k, panel) in root.split_evenly((m, 1)).iter().enumerate() {
            let lines = vec![
                (
                    "measured",
                    GREY,
                    records
                        .iter()
                        .filter_map(|r| r.measured.map(|z| (r.t, z[k])))
                        .filter(|(_, v)| v.is_finite())
                        .collect::<Vec<_>>(),
                ),
                (
                    "estimate",
                    ESTIMATE,
                    records.iter().map(|r| (r.t, r.predicted[k])).collect(),
                ),
            ];
            time_panel(panel, &format!("i{}", k + 1), records, &lines)?;
        }
        root.present().map_err(failed)?;
    }
    Ok(svg)
}

fn polyline(points: &[Point]) -> Vec<(f64, f64)> {
    points
        .iter()
        .map(|p| (f64::from(p[0]), f64::from(p[1])))
        .collect()
}

/// The lines of a scene's shape in the sensor frame: a circle, a square, or two walls 1.5 m long.
fn outlines(shape: &Shape) -> Vec<Vec<(f64, f64)>> {
    match *shape {
        Shape::Circle { center, radius } => vec![circle(center, radius)],
        Shape::Square {
            center,
            side,
            angle,
        } => vec![polyline(&drawing::square(center, side, angle))],
        Shape::Walls(corner) => drawing::walls_in_sensor_frame(&corner, 1.5)
            .iter()
            .map(|wall| polyline(wall))
            .collect(),
    }
}

fn circle(center: nalgebra::Vector2<f64>, radius: f64) -> Vec<(f64, f64)> {
    (0..=64)
        .map(|i| {
            let phi = std::f64::consts::TAU * f64::from(i) / 64.0;
            (center.x + radius * phi.cos(), center.y + radius * phi.sin())
        })
        .collect()
}

/// The scene in the sensor frame at six instants evenly spread over the record.
fn scene_figure(output: &RunOutput) -> Result<String, Error> {
    let scene = output.scene;
    let n = output.states();
    let records = &output.filter().records;
    let instants: Vec<usize> = (0..6).map(|i| i * (records.len() - 1) / 5).collect();
    let world = drawing::world_poses(output, false);
    // One square view for all six panels, big enough for the probe and every object position.
    let reach = records
        .iter()
        .flat_map(|r| [r.state, r.truth.unwrap_or(r.state)])
        .map(|s| scene.center(&s[..n]).norm() + scene.radius(&s[..n]))
        .fold(0.15_f64, f64::max)
        .min(0.6);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 840)).into_drawing_area();
        root.fill(&WHITE).map_err(failed)?;
        let root = root
            .titled(
                "Scene in the sensor frame (x forward, y left)",
                ("sans-serif", 20),
            )
            .map_err(failed)?;
        for (panel, &k) in root.split_evenly((2, 3)).iter().zip(&instants) {
            let r = &records[k];
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("t = {:.2} s", r.t), ("sans-serif", 15))
                .margin(6)
                .x_label_area_size(24)
                .y_label_area_size(40)
                .build_cartesian_2d(-reach..reach, -reach..reach)
                .map_err(failed)?;
            chart
                .configure_mesh()
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(failed)?;
            let xs: Vec<f64> = output.electrodes.iter().map(|e| e.position.x).collect();
            let (lo, hi) = xs
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(*x), b.max(*x))
                });
            chart
                .draw_series(LineSeries::new(
                    [(lo, 0.0), (hi, 0.0)],
                    BLACK.stroke_width(3),
                ))
                .map_err(failed)?;
            for (i, e) in output.electrodes.iter().enumerate() {
                let color = if i == 0 {
                    RGBColor(255, 127, 14)
                } else {
                    BLACK
                };
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        circle(e.position, e.radius),
                        color.filled(),
                    )))
                    .map_err(failed)?;
            }
            if let Some(t) = r.truth {
                let drawn = Drawn::Truth {
                    side: output.side,
                    heading: world[k].heading,
                };
                for shape in scene.shapes(&t[..n], drawn) {
                    for line in outlines(&shape) {
                        chart
                            .draw_series(LineSeries::new(line, TRUTH.stroke_width(2)))
                            .map_err(failed)?;
                    }
                }
            }
            let estimate = scene.shapes(&r.state[..n], Drawn::Estimate);
            let (objects, walls) = estimate.split_at(1);
            for line in objects.iter().flat_map(outlines) {
                chart
                    .draw_series(LineSeries::new(line, ESTIMATE.stroke_width(2)))
                    .map_err(failed)?;
            }
            let c = scene.center(&r.state[..n]);
            let ellipse = polyline(&drawing::confidence_ellipse(
                c,
                r.center_covariance,
                2.0,
                64,
            ));
            // An ellipse larger than the panel (the first rows) would only be clipped to its frame.
            if ellipse
                .iter()
                .all(|(x, y)| x.abs() <= reach && y.abs() <= reach)
            {
                chart
                    .draw_series(LineSeries::new(ellipse, BAND.stroke_width(1)))
                    .map_err(failed)?;
            }
            for line in walls.iter().flat_map(outlines) {
                chart
                    .draw_series(LineSeries::new(line, ESTIMATE.stroke_width(2)))
                    .map_err(failed)?;
            }
        }
        root.present().map_err(failed)?;
    }
    Ok(svg)
}
