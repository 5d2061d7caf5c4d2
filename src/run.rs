//! One reconstruction: a validated scenario and an experiment in, per-step records out. This is
//! where a scene's system meets the generic filter; the outputs (CSV, summary, recording, plots)
//! are sinks fed by the [`RunOutput`] it returns.

use crate::error::{Error, InputError, Location};
use crate::experiment::Experiment;
use crate::filter::{SmootherStep, System, rts_smooth};
use crate::model::wrap_angle;
use crate::scenario::{MAX_RECEIVERS, Scenario};
use crate::scene::{Control, CornerSystem, SceneKind, SphereSystem};
use nalgebra::{SMatrix, SVector};
use std::time::Instant;

/// Most states a scene may have.
pub const MAX_STATES: usize = 8;

/// The estimate at one row: what every sink reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// t_k (s).
    pub t: f64,
    /// V_k (m/s).
    pub v: f64,
    /// ω_k (rad/s).
    pub omega: f64,
    /// Posterior state (first n entries).
    pub state: [f64; MAX_STATES],
    /// Posterior standard deviations √P_ii.
    pub sd: [f64; MAX_STATES],
    /// Covariance of the object centre (var x, var y, cov xy), sensor frame, first order in (d, θ).
    pub center_covariance: [f64; 3],
    /// Predicted currents ẑ_k (first m entries).
    pub predicted: [f64; MAX_RECEIVERS],
    /// Measured currents, if the row has them.
    pub measured: Option<[f64; MAX_RECEIVERS]>,
    /// NIS, if the row has a measurement.
    pub nis: Option<f64>,
    /// True state, if known.
    pub truth: Option<[f64; MAX_STATES]>,
    /// Projections made while processing this row (its update and the following prediction).
    pub projections: u32,
}

/// Options of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunOptions {
    /// Also run the unscented RTS smoother.
    pub smooth: bool,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The scene.
    pub scene: SceneKind,
    /// State names in order.
    pub state_names: &'static [&'static str],
    /// Receiver count m.
    pub receivers: usize,
    /// Filtered estimates, one per row.
    pub records: Vec<StepRecord>,
    /// Smoothed estimates (state, sd and centre covariance replaced), with `--smooth`.
    pub smoothed: Option<Vec<StepRecord>>,
    /// Total projections onto the physical domain.
    pub projections: u64,
    /// Covariance repairs.
    pub repairs: u64,
    /// Wall-clock seconds of the filter (and smoother).
    pub filter_seconds: f64,
    /// Cube side, for a/side.
    pub side: Option<f64>,
    /// Electrodes of the probe (for drawing).
    pub electrodes: Vec<crate::model::Electrode>,
}

impl RunOutput {
    /// Number of states n.
    pub fn states(&self) -> usize {
        self.state_names.len()
    }
}

/// Runs the filter of the scenario over the experiment.
pub fn run(
    scenario: &Scenario,
    experiment: &Experiment,
    options: RunOptions,
) -> Result<RunOutput, Error> {
    let m = scenario.receivers();
    if experiment.receivers != m {
        return Err(InputError::at(
            Location::WholeFile(experiment.path.clone()),
            format!(
                "the CSV has {} receivers, the scenario {m}",
                experiment.receivers
            ),
        )
        .into());
    }
    crate::with_receivers!(m, M => run_with::<M>(scenario, experiment, options),
        _ => Err(InputError::at(Location::WholeFile(scenario.path.clone()), "unsupported number of receivers").into()))
}

fn run_with<const M: usize>(
    scenario: &Scenario,
    experiment: &Experiment,
    options: RunOptions,
) -> Result<RunOutput, Error> {
    let model = scenario.measurement_model::<M>()?;
    match scenario.scene {
        SceneKind::Sphere | SceneKind::Cube => {
            filter_record::<3, M, _>(&SphereSystem::new(model), scenario, experiment, options)
        }
        SceneKind::Corner => {
            filter_record::<6, M, _>(&CornerSystem::new(model), scenario, experiment, options)
        }
    }
}

/// The first-order covariance of the centre c = (d cos θ, d sin θ) from the (d, θ) block of P.
fn center_covariance<const N: usize>(
    p: &SMatrix<f64, N, N>,
    x: &SVector<f64, N>,
    offset: usize,
) -> [f64; 3] {
    let (d, theta) = (x[offset], x[offset + 1]);
    let (sin, cos) = theta.sin_cos();
    let j = nalgebra::Matrix2::new(cos, -d * sin, sin, d * cos);
    let block = p.fixed_view::<2, 2>(offset, offset).into_owned();
    let c = j * block * j.transpose();
    [c[(0, 0)], c[(1, 1)], c[(0, 1)]]
}

fn fill<const N: usize>(target: &mut [f64; MAX_STATES], values: impl Iterator<Item = f64>) {
    for (t, v) in target.iter_mut().zip(values).take(N) {
        *t = v;
    }
}

fn filter_record<const N: usize, const M: usize, S>(
    system: &S,
    scenario: &Scenario,
    experiment: &Experiment,
    options: RunOptions,
) -> Result<RunOutput, Error>
where
    S: System<N, M, Control = Control>,
{
    let started = Instant::now();
    let mut ukf = scenario.filter.ukf::<N, M>();
    let q = scenario.filter.process_sd::<N>();
    let offset = scenario.scene.sphere_offset();
    let rows = experiment.rows();
    let mut records = Vec::with_capacity(rows);
    let mut steps: Vec<SmootherStep<N>> = if options.smooth {
        Vec::with_capacity(rows)
    } else {
        Vec::new()
    };

    for k in 0..rows {
        let t = experiment.t[k];
        let numerical = |e: crate::filter::FilterError| Error::Numerical {
            row: k + 1,
            time: t,
            message: e.to_string(),
        };
        let before = ukf.projections;
        let measurement = experiment
            .currents(k)
            .map(SVector::<f64, M>::from_column_slice);
        let innovation = match &measurement {
            Some(z) => ukf.update(system, z),
            None => ukf.predict_measurement(system),
        }
        .map_err(numerical)?;
        let mut record = StepRecord {
            t,
            v: experiment.v[k],
            omega: experiment.omega[k],
            state: [0.0; MAX_STATES],
            sd: [0.0; MAX_STATES],
            center_covariance: center_covariance(&ukf.p, &ukf.x, offset),
            predicted: [0.0; MAX_RECEIVERS],
            measured: measurement.map(|z| {
                let mut m = [0.0; MAX_RECEIVERS];
                m[..M].copy_from_slice(z.as_slice());
                m
            }),
            nis: innovation.nis,
            truth: experiment.truth(k).map(|truth| {
                let mut s = [0.0; MAX_STATES];
                s[..N].copy_from_slice(truth);
                s
            }),
            projections: 0,
        };
        fill::<N>(&mut record.state, ukf.x.iter().copied());
        fill::<N>(
            &mut record.sd,
            ukf.p.diagonal().iter().map(|v| v.max(0.0).sqrt()),
        );
        record.predicted[..M].copy_from_slice(innovation.predicted.as_slice());
        let (x_post, p_post) = (ukf.x, ukf.p);
        let prediction = if k + 1 < rows {
            let control = Control {
                v: experiment.v[k],
                omega: experiment.omega[k],
            };
            Some(
                ukf.predict(system, &control, experiment.t[k + 1] - t, &q)
                    .map_err(numerical)?,
            )
        } else {
            None
        };
        record.projections = (ukf.projections - before) as u32;
        records.push(record);
        if options.smooth {
            steps.push(SmootherStep {
                x: x_post,
                p: p_post,
                prediction,
            });
        }
    }

    let smoothed = if options.smooth {
        rts_smooth(system, &mut steps).map_err(|e| Error::Numerical {
            row: 1,
            time: experiment.t[0],
            message: format!("smoother: {e}"),
        })?;
        Some(
            records
                .iter()
                .zip(&steps)
                .map(|(record, step)| {
                    let mut r = *record;
                    fill::<N>(&mut r.state, step.x.iter().copied());
                    fill::<N>(
                        &mut r.sd,
                        step.p.diagonal().iter().map(|v| v.max(0.0).sqrt()),
                    );
                    r.center_covariance = center_covariance(&step.p, &step.x, offset);
                    r
                })
                .collect(),
        )
    } else {
        None
    };

    Ok(RunOutput {
        scene: scenario.scene,
        state_names: scenario.state_names(),
        receivers: M,
        records,
        smoothed,
        projections: ukf.projections,
        repairs: ukf.repairs,
        filter_seconds: started.elapsed().as_secs_f64(),
        side: scenario.side,
        electrodes: scenario.electrodes.clone(),
    })
}

/// Estimate minus truth, angles wrapped to (−π, π].
pub fn state_error(scene: SceneKind, index: usize, estimate: f64, truth: f64) -> f64 {
    let e = estimate - truth;
    if scene.is_angle(index) {
        wrap_angle(e)
    } else {
        e
    }
}

/// Distance between the estimated and the true object centres (m).
pub fn position_error(scene: SceneKind, state: &[f64], truth: &[f64]) -> f64 {
    let o = scene.sphere_offset();
    let c = |s: &[f64]| nalgebra::Vector2::new(s[o] * s[o + 1].cos(), s[o] * s[o + 1].sin());
    (c(state) - c(truth)).norm()
}
