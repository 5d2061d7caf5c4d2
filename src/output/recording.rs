//! The Rerun recording of a run (SPEC §6): timeline `time` (seconds); the scene in the sensor
//! frame under `sensor/…` (probe, electrodes, estimated object with its 2σ ellipse, truth,
//! walls), the world (or corner) frame under `world/…`, and time series sent with
//! `send_columns`, in chunks as a streamed run makes its rows ([`FilterSeries`]):
//! `state/<name>/{estimate,upper,lower,truth}`, `currents/i<k>/{measured,predicted}`,
//! `nis/value` (one value per row) with its χ² bounds `nis/{lower95,upper95}`, and the projection
//! events `filter/projections` (a point per row that made any). Styling is logged once,
//! statically, with a series' first chunk, and a default blueprint lays the views out. Rerun's 2D views draw +y downwards; every 2D
//! point is logged as (x, −y) so that the views read like the paper's figures, y to the left
//! (sensor frame) or up (world frame).

use super::drawing::{self, Point};
use crate::error::Error;
use crate::run::{Estimator, RunOutput, StepRecord};
use crate::scene::{Drawn, Scene, Shape};
use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, TimePanel,
    TimeSeriesView, Vertical,
};
use rerun::{RecordingStream, TimeColumn};
use std::path::Path;

/// Application id of every recording.
pub const APP_ID: &str = "elocate";
/// Length of the wall segments drawn from the corner (m).
const WALL_LENGTH: f64 = 0.35;
/// Most scene frames drawn per run (the time series keep every row).
pub const MAX_SCENE_FRAMES: usize = 200;

const ESTIMATE: u32 = 0x1f77b4ff;
const BAND: u32 = 0x9ecae1ff;
const TRUTH: u32 = 0xd62728ff;
const MEASURED: u32 = 0x7f7f7fff;
const PROBE: u32 = 0x333333ff;
const EMITTER: u32 = 0xff7f0eff;

/// The colour of a table other than the filter's: the smoother green, the refinement purple, the
/// bank's other hypotheses a faded blue-grey (an opaque colour: the 2D views draw lines opaque).
fn other_color(estimator: Estimator) -> u32 {
    match estimator {
        Estimator::Filter => ESTIMATE,
        Estimator::Smoother => 0x2ca02cff,
        Estimator::Refinement => 0x9467bdff,
        Estimator::Hypothesis(_) => 0x5a6e82ff,
    }
}

/// A point as Rerun's 2D views should show it: (x, −y), since they draw +y downwards.
fn screen(p: Point) -> Point {
    [p[0], -p[1]]
}

fn screen_all(points: Vec<Point>) -> Vec<Point> {
    points.into_iter().map(screen).collect()
}

fn failed(e: impl std::fmt::Display) -> Error {
    Error::Output(format!("recording: {e}"))
}

/// The default layout: the sensor-frame scene large, the world view, the states with their
/// truth, the currents, and the NIS. The side panels start collapsed so that the views get the
/// window.
pub fn blueprint(scene: &Scene) -> Blueprint {
    let states: Vec<rerun::blueprint::ContainerLike> = scene
        .names
        .iter()
        .map(|n| {
            TimeSeriesView::new(*n)
                .with_origin(format!("/state/{n}"))
                .into()
        })
        .collect();
    let world = scene.world_frame();
    let scenes = Vertical::new([
        Spatial2DView::new("Scene (sensor frame)")
            .with_origin("/sensor")
            .into(),
        Spatial2DView::new(world).with_origin("/world").into(),
    ])
    .with_row_shares([3.0, 2.0]);
    let signals = Vertical::new([
        TimeSeriesView::new("Currents (A)")
            .with_origin("/currents")
            .into(),
        TimeSeriesView::new("NIS").with_origin("/nis").into(),
        TimeSeriesView::new("Projections")
            .with_origin("/filter")
            .into(),
    ]);
    Blueprint::new(
        Horizontal::new([scenes.into(), Vertical::new(states).into(), signals.into()])
            .with_column_shares([2.2, 1.2, 1.2]),
    )
    .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
    .with_time_panel(
        TimePanel::new()
            .with_state(PanelState::Collapsed)
            .with_timeline("time"),
    )
}

/// Opens a recording file for a run of `scene`: the stream, its sink thread and the blueprint.
/// This needs no results, so a run can open it while the filter works.
pub fn open_recording(path: &Path, scene: &Scene) -> Result<RecordingStream, Error> {
    rerun::RecordingStreamBuilder::new(APP_ID)
        .recording_id(format!("elocate-{}", uuid_like()))
        .enabled(true)
        .with_blueprint(blueprint(scene))
        .save(path)
        .map_err(failed)
}

/// Logs `output` into an open recording and closes it; the file is complete on return.
pub fn finish_recording(rec: RecordingStream, output: &RunOutput) -> Result<(), Error> {
    log_run(&rec, output)?;
    close_recording(rec)
}

/// Flushes and closes a recording; the file is complete on return.
pub fn close_recording(rec: RecordingStream) -> Result<(), Error> {
    rec.flush_blocking().map_err(failed)?;
    drop(rec);
    Ok(())
}

/// Logs where the run came from (`Provenance::to_markdown`) as a static text document at
/// `provenance`, so that a recording opened a year later says what made it.
pub fn log_provenance(rec: &RecordingStream, markdown: &str) -> Result<(), Error> {
    rec.log_static(
        "provenance",
        &rerun::TextDocument::from_markdown(markdown.to_string()),
    )
    .map_err(failed)
}

/// Writes the recording of `output` to `path` (the whole file is written before returning).
pub fn write_recording(output: &RunOutput, path: &Path) -> Result<(), Error> {
    finish_recording(open_recording(path, output.scene)?, output)
}

/// A recording id unique to this run: process id and wall-clock nanoseconds.
fn uuid_like() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{:x}-{nanos:x}", std::process::id())
}

/// Sends `values` at `times` to the series at `path`, styled first (name, colour, width) when
/// `style` (the first chunk of the series).
#[allow(clippy::too_many_arguments)]
fn series(
    rec: &RecordingStream,
    path: &str,
    name: &str,
    color: u32,
    width: f32,
    style: bool,
    times: &TimeColumn,
    values: Vec<f64>,
) -> Result<(), Error> {
    if style {
        rec.log_static(
            path,
            &rerun::SeriesLines::new()
                .with_names([name])
                .with_colors([color])
                .with_widths([width]),
        )
        .map_err(failed)?;
    }
    rec.send_columns(
        path,
        [times.clone()],
        rerun::Scalars::new(values)
            .columns_of_unit_batches()
            .map_err(failed)?,
    )
    .map_err(failed)
}

/// Logs a run into `rec` (any sink: file, memory): the filter's time series in one chunk, then
/// everything else ([`log_after_series`]).
pub fn log_run(rec: &RecordingStream, output: &RunOutput) -> Result<(), Error> {
    let mut series = FilterSeries::new(output.state_names, output.receivers);
    series.send(rec, &output.filter().records)?;
    log_after_series(rec, output)
}

/// The filter's time series sent chunk by chunk, as a streamed run makes its rows:
/// `state/<name>/{estimate,upper,lower,truth}`, `currents/i<k>/{measured,predicted}`,
/// `nis/value` and the projection events. Their styling is logged with the first chunk.
pub struct FilterSeries {
    names: &'static [&'static str],
    receivers: usize,
    styled: bool,
}

impl FilterSeries {
    /// The series of a scene's states and m receivers, nothing sent yet.
    pub fn new(names: &'static [&'static str], receivers: usize) -> Self {
        Self {
            names,
            receivers,
            styled: false,
        }
    }

    /// Sends the rows of `records` (the next rows of the filter's table, in order).
    pub fn send(&mut self, rec: &RecordingStream, records: &[StepRecord]) -> Result<(), Error> {
        if records.is_empty() {
            return Ok(());
        }
        let styled = self.styled;
        self.styled = true;
        let times = TimeColumn::new_duration_secs("time", records.iter().map(|r| r.t));
        let has_truth = records[0].truth.is_some();
        let line = |path: &str, name: &str, color: u32, width: f32, values: Vec<f64>| {
            series(rec, path, name, color, width, !styled, &times, values)
        };
        for (i, name) in self.names.iter().enumerate() {
            let base = format!("state/{name}");
            let values = |f: &dyn Fn(&StepRecord) -> f64| records.iter().map(f).collect();
            line(
                &format!("{base}/estimate"),
                name,
                ESTIMATE,
                2.0,
                values(&|r| r.state[i]),
            )?;
            line(
                &format!("{base}/upper"),
                &format!("{name} + σ"),
                BAND,
                1.0,
                values(&|r| r.state[i] + r.sd[i]),
            )?;
            line(
                &format!("{base}/lower"),
                &format!("{name} − σ"),
                BAND,
                1.0,
                values(&|r| r.state[i] - r.sd[i]),
            )?;
            if has_truth {
                line(
                    &format!("{base}/truth"),
                    &format!("true {name}"),
                    TRUTH,
                    1.5,
                    values(&|r| r.truth.map_or(0.0, |t| t[i])),
                )?;
            }
        }
        for k in 0..self.receivers {
            let base = format!("currents/i{}", k + 1);
            line(
                &format!("{base}/predicted"),
                &format!("predicted i{}", k + 1),
                ESTIMATE,
                1.5,
                records.iter().map(|r| r.predicted[k]).collect(),
            )?;
            // Measured currents: rows without a measurement are left out of this series only.
            let measured: Vec<(f64, f64)> = records
                .iter()
                .filter_map(|r| r.measured.map(|m| (r.t, m[k])))
                .filter(|(_, v)| v.is_finite())
                .collect();
            let measured_times =
                TimeColumn::new_duration_secs("time", measured.iter().map(|m| m.0));
            series(
                rec,
                &format!("{base}/measured"),
                &format!("measured i{}", k + 1),
                MEASURED,
                1.0,
                !styled,
                &measured_times,
                measured.iter().map(|m| m.1).collect(),
            )?;
        }
        let nis: Vec<(f64, f64)> = records
            .iter()
            .filter_map(|r| r.nis.map(|v| (r.t, v)))
            .collect();
        let nis_times = TimeColumn::new_duration_secs("time", nis.iter().map(|v| v.0));
        series(
            rec,
            "nis/value",
            "NIS",
            ESTIMATE,
            1.5,
            !styled,
            &nis_times,
            nis.iter().map(|v| v.1).collect(),
        )?;
        // Projection events: a point at each row that made any.
        let events: Vec<(f64, f64)> = records
            .iter()
            .filter(|r| r.projections > 0)
            .map(|r| (r.t, f64::from(r.projections)))
            .collect();
        if !styled {
            rec.log_static(
                "filter/projections",
                &rerun::SeriesPoints::new()
                    .with_names(["projections at a row"])
                    .with_colors([MEASURED])
                    .with_marker_sizes([3.0]),
            )
            .map_err(failed)?;
        }
        if !events.is_empty() {
            let event_times = TimeColumn::new_duration_secs("time", events.iter().map(|e| e.0));
            let columns = rerun::Scalars::new(events.iter().map(|e| e.1))
                .columns_of_unit_batches()
                .map_err(failed)?;
            rec.send_columns("filter/projections", [event_times], columns)
                .map_err(failed)?;
        }
        for r in records.iter().filter(|r| r.projections > 0) {
            rec.set_duration_secs("time", r.t);
            rec.log(
                "filter/events",
                &rerun::TextLog::new(format!(
                    "{} projection(s) onto the physical domain",
                    r.projections
                ))
                .with_level(rerun::TextLogLevel::DEBUG),
            )
            .map_err(failed)?;
        }
        Ok(())
    }
}

/// Everything of a run but the filter's time series: the other estimators' full-rate tables
/// (smoother, refinement), the NIS's χ² bounds, and the scene.
pub fn log_after_series(rec: &RecordingStream, output: &RunOutput) -> Result<(), Error> {
    let records = &output.filter().records;
    let n = output.states();
    let has_truth = records.first().is_some_and(|r| r.truth.is_some());
    // The other estimators' full-rate tables (smoother, refinement) beside the filter's.
    for table in output.tables.iter().skip(1).filter(|t| t.estimator.dense()) {
        let label = table.estimator.label();
        let table_times = TimeColumn::new_duration_secs("time", table.records.iter().map(|r| r.t));
        for (i, name) in output.state_names.iter().enumerate() {
            series(
                rec,
                &format!("state/{name}/{label}"),
                &format!("{name} ({label})"),
                other_color(table.estimator),
                1.5,
                true,
                &table_times,
                table.records.iter().map(|r| r.state[i]).collect(),
            )?;
        }
    }
    // The χ² bounds are constant: a line from the first to the last row.
    let (lower, upper) = drawing::chi_square_95(output.receivers);
    let ends = [records[0].t, records[records.len() - 1].t];
    let end_times = TimeColumn::new_duration_secs("time", ends);
    series(
        rec,
        "nis/lower95",
        "χ² 2.5 %",
        TRUTH,
        1.0,
        true,
        &end_times,
        vec![lower; 2],
    )?;
    series(
        rec,
        "nis/upper95",
        "χ² 97.5 %",
        TRUTH,
        1.0,
        true,
        &end_times,
        vec![upper; 2],
    )?;
    log_scene(rec, output, n, has_truth)
}

/// The style of a drawn shape: colour, line radius and an optional label, logged once.
struct Style {
    color: u32,
    line: f32,
    label: Option<&'static str>,
}

/// Line strips that change over `times`: `per_frame` strips per instant, styled once.
fn strips_over_time(
    rec: &RecordingStream,
    path: &str,
    style: &Style,
    strips: Vec<Vec<Point>>,
    per_frame: usize,
    times: &TimeColumn,
) -> Result<(), Error> {
    let mut look = rerun::LineStrips2D::update_fields()
        .with_colors([style.color])
        .with_radii([style.line]);
    if let Some(label) = style.label {
        look = look.with_labels([label]);
    }
    rec.log_static(path, &look).map_err(failed)?;
    let frames = strips.len() / per_frame.max(1);
    let columns = rerun::LineStrips2D::update_fields()
        .with_strips(strips)
        .columns(vec![per_frame; frames])
        .map_err(failed)?;
    rec.send_columns(path, [times.clone()], columns)
        .map_err(failed)
}

/// One circle per instant of `times` (centre, radius), styled once.
fn circles_over_time(
    rec: &RecordingStream,
    path: &str,
    style: &Style,
    circles: Vec<(Point, f32)>,
    times: &TimeColumn,
) -> Result<(), Error> {
    let mut look = rerun::Ellipses2D::update_fields()
        .with_colors([style.color])
        .with_line_radii([style.line]);
    if let Some(label) = style.label {
        look = look.with_labels([label]);
    }
    rec.log_static(path, &look).map_err(failed)?;
    let ones = vec![1usize; circles.len()];
    let columns = rerun::Ellipses2D::update_fields()
        .with_centers(circles.iter().map(|c| c.0))
        .with_half_sizes(circles.iter().map(|c| [c.1, c.1]))
        .columns(ones)
        .map_err(failed)?;
    rec.send_columns(path, [times.clone()], columns)
        .map_err(failed)
}

fn log_scene(
    rec: &RecordingStream,
    output: &RunOutput,
    n: usize,
    has_truth: bool,
) -> Result<(), Error> {
    let scene = output.scene;
    let records = &output.filter().records;
    // The probe: its body as a line along the axis, its electrodes as labelled points.
    let (xmin, xmax) = output
        .electrodes
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), e| {
            (a.min(e.position.x), b.max(e.position.x))
        });
    // Drawn in (x, −y); the axis y = 0 is its own mirror image.
    let body = [[xmin as f32 - 0.01, 0.0], [xmax as f32 + 0.01, 0.0]];
    rec.log_static(
        "sensor/body",
        &rerun::LineStrips2D::new([body])
            .with_colors([PROBE])
            .with_radii([0.004]),
    )
    .map_err(failed)?;
    let labels: Vec<String> = (0..output.electrodes.len())
        .map(|i| {
            if i == 0 {
                "E0 (emitter)".into()
            } else {
                format!("E{i}")
            }
        })
        .collect();
    rec.log_static(
        "sensor/electrodes",
        &rerun::Points2D::new(
            output
                .electrodes
                .iter()
                .map(|e| screen([e.position.x as f32, e.position.y as f32])),
        )
        .with_radii(output.electrodes.iter().map(|e| e.radius as f32))
        .with_colors((0..output.electrodes.len()).map(|i| if i == 0 { EMITTER } else { PROBE }))
        .with_labels(labels),
    )
    .map_err(failed)?;

    let frames = drawing::frame_rows(records.len(), MAX_SCENE_FRAMES);
    let times = TimeColumn::new_duration_secs("time", frames.iter().map(|&k| records[k].t));
    let center = |state: &[f64]| scene.center(&state[..n]);
    let radius = |state: &[f64]| scene.radius(&state[..n]) as f32;
    let truth = |k: usize| records[k].truth.unwrap_or_default();
    let world = drawing::world_poses(output, false);

    let estimate = Style {
        color: ESTIMATE,
        line: 0.0015,
        label: Some("estimate"),
    };
    let circles = frames
        .iter()
        .map(|&k| {
            (
                screen(drawing::as_point(center(&records[k].state))),
                radius(&records[k].state),
            )
        })
        .collect();
    circles_over_time(rec, "sensor/object/estimate", &estimate, circles, &times)?;
    // The bank's other surviving hypotheses, faded, and the refined object.
    for table in output.tables.iter().skip(1) {
        let (path, rows): (String, Vec<&crate::run::StepRecord>) = match table.estimator {
            Estimator::Hypothesis(_) => (
                format!("sensor/hypotheses/{}", table.estimator.label()),
                table.records.iter().collect(),
            ),
            Estimator::Refinement => (
                "sensor/object/refined".into(),
                frames.iter().map(|&k| &table.records[k]).collect(),
            ),
            _ => continue,
        };
        let style = Style {
            color: other_color(table.estimator),
            line: 0.001,
            // The refined circle sits on the estimate and the truth: a label there would only
            // cover theirs.
            label: match table.estimator {
                Estimator::Hypothesis(_) => Some("other hypothesis"),
                _ => None,
            },
        };
        let circles = rows
            .iter()
            .map(|r| {
                (
                    screen(drawing::as_point(center(&r.state))),
                    radius(&r.state),
                )
            })
            .collect();
        let table_times = TimeColumn::new_duration_secs("time", rows.iter().map(|r| r.t));
        circles_over_time(rec, &path, &style, circles, &table_times)?;
    }
    let ellipses = frames
        .iter()
        .map(|&k| {
            screen_all(drawing::confidence_ellipse(
                center(&records[k].state),
                records[k].center_covariance,
                2.0,
                48,
            ))
        })
        .collect();
    let band = Style {
        color: BAND,
        line: 0.0008,
        label: None,
    };
    strips_over_time(
        rec,
        "sensor/object/ellipse_2sigma",
        &band,
        ellipses,
        1,
        &times,
    )?;

    if has_truth {
        // The true object as the scene draws it: a cube's square (its faces are aligned with the
        // world axes, so in the sensor frame it turns by −ψ(t)), or a sphere's circle.
        let shapes: Vec<Shape> = frames
            .iter()
            .map(|&k| {
                let drawn = Drawn::Truth {
                    side: output.side,
                    heading: world[k].heading,
                };
                scene.object_shape(&truth(k)[..n], drawn)
            })
            .collect();
        if matches!(shapes.first(), Some(Shape::Square { .. })) {
            let squares = shapes
                .iter()
                .filter_map(|shape| match *shape {
                    Shape::Square {
                        center,
                        side,
                        angle,
                    } => Some(screen_all(drawing::square(center, side, angle))),
                    _ => None,
                })
                .collect();
            let style = Style {
                color: TRUTH,
                line: 0.0012,
                label: Some("true cube"),
            };
            strips_over_time(rec, "sensor/object/truth", &style, squares, 1, &times)?;
        } else {
            let circles = shapes
                .iter()
                .filter_map(|shape| match *shape {
                    Shape::Circle { center, radius } => {
                        Some((screen(drawing::as_point(center)), radius as f32))
                    }
                    _ => None,
                })
                .collect();
            let style = Style {
                color: TRUTH,
                line: 0.0012,
                label: Some("truth"),
            };
            circles_over_time(rec, "sensor/object/truth", &style, circles, &times)?;
        }
    }
    if scene.walls.is_some() {
        let walls = |state: &[f64]| {
            scene
                .corner(&state[..n])
                .map(|corner| drawing::walls_in_sensor_frame(&corner, WALL_LENGTH).map(screen_all))
                .into_iter()
                .flatten()
        };
        let strips = frames
            .iter()
            .flat_map(|&k| walls(&records[k].state))
            .collect();
        let style = Style {
            color: ESTIMATE,
            line: 0.002,
            label: None,
        };
        strips_over_time(rec, "sensor/walls/estimate", &style, strips, 2, &times)?;
        if has_truth {
            let strips = frames.iter().flat_map(|&k| walls(&truth(k))).collect();
            let style = Style {
                color: TRUTH,
                line: 0.0012,
                label: None,
            };
            strips_over_time(rec, "sensor/walls/truth", &style, strips, 2, &times)?;
        }
        rec.log_static(
            "world/walls",
            &rerun::LineStrips2D::new([screen_all(vec![[0.0, -0.6], [0.0, 0.0], [-0.6, 0.0]])])
                .with_colors([PROBE])
                .with_radii([0.003])
                .with_labels(["walls (corner at 0, 0)"]),
        )
        .map_err(failed)?;
    }

    // World view: the path of the sensor and the object, estimated (and true).
    let path: Vec<Point> = world
        .iter()
        .map(|p| screen(drawing::as_point(p.position)))
        .collect();
    rec.log_static(
        "world/path/estimate",
        &rerun::LineStrips2D::new([path])
            .with_colors([MEASURED])
            .with_radii([0.001]),
    )
    .map_err(failed)?;
    let true_world = drawing::world_poses(output, true);
    if has_truth && scene.anchored_pose(&truth(0)[..n]).is_some() {
        let path: Vec<Point> = true_world
            .iter()
            .map(|p| screen(drawing::as_point(p.position)))
            .collect();
        rec.log_static(
            "world/path/truth",
            &rerun::LineStrips2D::new([path])
                .with_colors([TRUTH])
                .with_radii([0.0008]),
        )
        .map_err(failed)?;
    }
    rec.log_static(
        "world/sensor",
        &rerun::Points2D::update_fields()
            .with_colors([PROBE])
            .with_radii([0.006])
            .with_labels(["sensor"]),
    )
    .map_err(failed)?;
    let columns = rerun::Points2D::update_fields()
        .with_positions(
            frames
                .iter()
                .map(|&k| screen(drawing::as_point(world[k].position))),
        )
        .columns(vec![1usize; frames.len()])
        .map_err(failed)?;
    rec.send_columns("world/sensor", [times.clone()], columns)
        .map_err(failed)?;
    let circles = frames
        .iter()
        .map(|&k| {
            (
                screen(drawing::to_world(&world[k], center(&records[k].state))),
                radius(&records[k].state),
            )
        })
        .collect();
    let style = Style {
        color: ESTIMATE,
        line: 0.0015,
        label: None,
    };
    circles_over_time(rec, "world/object/estimate", &style, circles, &times)?;
    if has_truth {
        let last = records.len() - 1;
        let c = screen(drawing::to_world(&true_world[last], center(&truth(last))));
        // The cube as an axis-aligned square (its faces are aligned with the world axes), a
        // sphere as its circle.
        let drawn = Drawn::Truth {
            side: output.side,
            heading: true_world[last].heading,
        };
        match scene.object_shape(&truth(last)[..n], drawn) {
            Shape::Square { side, .. } => rec.log_static(
                "world/object/truth",
                &rerun::Boxes2D::from_centers_and_sizes([c], [[side as f32, side as f32]])
                    .with_colors([TRUTH])
                    .with_labels(["true cube"]),
            ),
            _ => rec.log_static(
                "world/object/truth",
                &rerun::Ellipses2D::from_centers_and_half_sizes(
                    [c],
                    [[radius(&truth(last)), radius(&truth(last))]],
                )
                .with_colors([TRUTH])
                .with_labels(["true sphere"]),
            ),
        }
        .map_err(failed)?;
    }
    Ok(())
}
