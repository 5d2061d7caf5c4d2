//! One reconstruction: a validated scenario and an experiment in, labelled estimate tables out.
//! This is where a scene's system meets the estimators (the bank of hypotheses, the filter, the
//! smoother and the static-world refinement); the sinks (CSV, summary, recording, plots) iterate
//! the [`EstimateTable`]s of the [`RunOutput`] it returns, whichever estimator made them.

use crate::bank::{self, Origin, Spread, Start, Verdict};
use crate::error::{Error, InputError, Location};
use crate::experiment::Experiment;
use crate::filter::{FilterError, Innovation, Prediction, SmootherStep, System, Ukf, rts_smooth};
use crate::model::wrap_angle;
use crate::refine::{self, Record, center_covariance};
use crate::scenario::{MAX_RECEIVERS, Scenario, Search};
use crate::scene::{Control, Scene};
use crate::world::{StaticWorld, dead_reckon};
use nalgebra::{SMatrix, SVector};
use std::time::Instant;

/// Most states a scene may have.
pub const MAX_STATES: usize = 8;

/// Most rows of a hypothesis's track kept for drawing (the recording's scene frames).
pub const TRACK_FRAMES: usize = 200;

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
    /// Predicted currents (first m entries): the filter's ẑ_k, or h at the estimate.
    pub predicted: [f64; MAX_RECEIVERS],
    /// Measured currents, if the row has them.
    pub measured: Option<[f64; MAX_RECEIVERS]>,
    /// The filter's NIS (z − ẑ)ᵀ S⁻¹ (z − ẑ); for the smoother and the refinement the residual's
    /// (z − h)ᵀ R⁻¹ (z − h). `None` without a measurement.
    pub nis: Option<f64>,
    /// NEES (x − x_true)ᵀ P⁻¹ (x − x_true), when the truth is known.
    pub nees: Option<f64>,
    /// True state, if known.
    pub truth: Option<[f64; MAX_STATES]>,
    /// Projections made while processing this row (its update and the following prediction).
    pub projections: u32,
    /// Receivers with a current at this row: the degrees of freedom of its NIS.
    pub present: u8,
}

/// Which estimator made a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Estimator {
    /// The UKF from the best hypothesis (or the scenario's `initial`).
    Filter,
    /// The unscented RTS smoother over the filter.
    Smoother,
    /// The static-world batch fit.
    Refinement,
    /// Another surviving hypothesis of the bank (rank 2, 3, …), at the drawing's frame rows.
    Hypothesis(usize),
}

impl Estimator {
    /// Its label: the entity path of the recording, the key of its block in `summary.json`.
    pub fn label(self) -> String {
        match self {
            Self::Filter => "filter".into(),
            Self::Smoother => "smoothed".into(),
            Self::Refinement => "refined".into(),
            Self::Hypothesis(rank) => format!("hypothesis{rank}"),
        }
    }

    /// The CSV it is written to, if any.
    pub fn file(self) -> Option<&'static str> {
        match self {
            Self::Filter => Some("estimates.csv"),
            Self::Smoother => Some("smoothed.csv"),
            Self::Refinement => Some("refined.csv"),
            Self::Hypothesis(_) => None,
        }
    }

    /// Whether its table has a row for every input row (a hypothesis keeps frame rows only).
    pub fn dense(self) -> bool {
        !matches!(self, Self::Hypothesis(_))
    }
}

/// One estimator's per-row estimates.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateTable {
    /// Who made it.
    pub estimator: Estimator,
    /// Its rows.
    pub records: Vec<StepRecord>,
}

/// Options of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunOptions {
    /// Also run the unscented RTS smoother.
    pub smooth: bool,
    /// Also fit the static world through the dead-reckoned motion, and bound it.
    pub refine: bool,
}

/// One hypothesis of the bank, as reported.
#[derive(Debug, Clone, PartialEq)]
pub struct HypothesisReport {
    /// Where it started from.
    pub origin: Origin,
    /// Its first estimate.
    pub initial: Vec<f64>,
    /// Its last estimate (where it stopped, if pruned).
    pub final_state: Vec<f64>,
    /// Σ log N(z_k; ẑ_k, S_k) over the rows it processed.
    pub log_likelihood: f64,
    /// Mean NIS over those rows.
    pub nis_mean: f64,
    /// The time at which it was dropped, if it was.
    pub pruned_at: Option<f64>,
    /// Why its filter failed, if it did.
    pub failure: Option<String>,
}

/// What the bank found.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchReport {
    /// Every hypothesis, best first.
    pub hypotheses: Vec<HypothesisReport>,
    /// Whether the best and the best hypothesis elsewhere cannot be told apart.
    pub ambiguous: bool,
    /// The runner-up at another place: its index in `hypotheses`, its distance from the best (m)
    /// and its log-likelihood deficit (nats).
    pub runner_up: Option<(usize, f64, f64)>,
}

/// The static-world refinement, as reported.
#[derive(Debug, Clone, PartialEq)]
pub struct RefinementReport {
    /// The fitted world at the first row, in state order.
    pub initial: Vec<f64>,
    /// Its standard deviations.
    pub initial_sd: Vec<f64>,
    /// Its covariance (the inverse Fisher information at the fit), row-major n × n.
    pub covariance: Vec<f64>,
    /// LM iterations.
    pub iterations: usize,
    /// Whether LM met its step criterion.
    pub converged: bool,
    /// Σ |(z − h)/σ|² at the fit.
    pub cost: f64,
}

/// The Cramér–Rao bound on the last row's state.
#[derive(Debug, Clone, PartialEq)]
pub struct CrlbReport {
    /// √trace of the last row's centre covariance (m).
    pub position: f64,
    /// Per state, in state order.
    pub states: Vec<f64>,
    /// "truth" or "estimate": where the Fisher information was taken.
    pub at: &'static str,
}

/// What the record lacks, counted apart: rows without any current (predicted only), rows with
/// some currents missing (updated with the others), and missing cells in all.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MissingCounts {
    /// Rows without any current.
    pub rows: usize,
    /// Rows with some, but not all, currents.
    pub partial_rows: usize,
    /// Missing current cells.
    pub cells: usize,
}

impl MissingCounts {
    /// The counts of an experiment.
    pub fn of(experiment: &Experiment) -> Self {
        let rows = experiment.rows_without_currents();
        Self {
            rows,
            partial_rows: experiment.missing() - rows,
            cells: experiment.missing_cells(),
        }
    }
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The scene.
    pub scene: &'static Scene,
    /// State names in order.
    pub state_names: &'static [&'static str],
    /// Receiver count m.
    pub receivers: usize,
    /// The estimate tables: the filter's first, then the smoother's, the refinement's and the
    /// other surviving hypotheses', as made.
    pub tables: Vec<EstimateTable>,
    /// The bank's report, with `search = "bank"`.
    pub search: Option<SearchReport>,
    /// The refinement's report, with `--refine`.
    pub refinement: Option<RefinementReport>,
    /// The Cramér–Rao bound, with `--refine`.
    pub crlb: Option<CrlbReport>,
    /// Why `--refine` could not fit the record, if it could not.
    pub refinement_failure: Option<String>,
    /// Total projections onto the physical domain, by the filter.
    pub projections: u64,
    /// Covariance repairs, by the filter.
    pub repairs: u64,
    /// What the record lacks.
    pub missing: MissingCounts,
    /// With the contrast estimated: the correlation of a and χ in the filter's last covariance
    /// (near ±1 when the record determines only χa³).
    pub contrast_correlation: Option<f64>,
    /// Wall-clock seconds of the estimators.
    pub filter_seconds: f64,
    /// Cube side, for a/side.
    pub side: Option<f64>,
    /// Water conductivity γ (S/m), for the conductivity a contrast implies.
    pub medium_conductivity: f64,
    /// Electrodes of the probe (for drawing).
    pub electrodes: Vec<crate::model::Electrode>,
}

impl RunOutput {
    /// Number of states n.
    pub fn states(&self) -> usize {
        self.state_names.len()
    }

    /// The filter's table (always the first).
    pub fn filter(&self) -> &EstimateTable {
        &self.tables[0]
    }

    /// The table of an estimator, if it ran.
    pub fn table(&self, estimator: Estimator) -> Option<&EstimateTable> {
        self.tables.iter().find(|t| t.estimator == estimator)
    }
}

/// Runs the estimators of the scenario over the experiment.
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
    crate::with_system!(scenario.scene, model, N, system =>
        reconstruct::<N, M, _>(&system, scenario, experiment, options))
}

fn fill<const N: usize>(target: &mut [f64; MAX_STATES], values: impl Iterator<Item = f64>) {
    for (t, v) in target.iter_mut().zip(values).take(N) {
        *t = v;
    }
}

fn padded<const N: usize>(x: &SVector<f64, N>) -> [f64; MAX_STATES] {
    let mut s = [0.0; MAX_STATES];
    fill::<N>(&mut s, x.iter().copied());
    s
}

/// Row k's currents with zeros in the missing cells and which receivers are present; `None`
/// when no receiver is.
pub(crate) fn present<const M: usize>(
    experiment: &Experiment,
    k: usize,
) -> Option<(SVector<f64, M>, [bool; M])> {
    let cells = experiment.cells(k);
    let mask: [bool; M] = std::array::from_fn(|j| cells[j].is_finite());
    mask.iter().any(|p| *p).then(|| {
        (
            SVector::<f64, M>::from_fn(|j, _| if mask[j] { cells[j] } else { 0.0 }),
            mask,
        )
    })
}

/// One row of the filter (SPEC §4): update with row k's currents (or predict the measurement of
/// a missing row), keep the posterior, then predict to row k + 1 with row k's controls.
/// Returns the innovation, the posterior x_k and P_k, and the prediction (none for the last row).
#[allow(clippy::type_complexity)]
pub(crate) fn filter_row<const N: usize, const M: usize, S>(
    ukf: &mut Ukf<N, M>,
    system: &S,
    experiment: &Experiment,
    k: usize,
    process_sd: &SVector<f64, N>,
) -> Result<
    (
        Innovation<M>,
        SVector<f64, N>,
        SMatrix<f64, N, N>,
        Option<Prediction<N>>,
    ),
    FilterError,
>
where
    S: System<N, M, Control = Control>,
{
    let innovation = match present::<M>(experiment, k) {
        Some((z, mask)) => ukf.update_present(system, &z, &mask)?,
        None => ukf.predict_measurement(system)?,
    };
    let (x, p) = (ukf.x, ukf.p);
    let prediction = if k + 1 < experiment.rows() {
        let control = Control {
            v: experiment.v[k],
            omega: experiment.omega[k],
        };
        let dt = experiment.t[k + 1] - experiment.t[k];
        Some(ukf.predict(system, &control, dt, process_sd)?)
    } else {
        None
    };
    Ok((innovation, x, p, prediction))
}

/// (x − truth)ᵀ P⁻¹ (x − truth), angles wrapped; `None` without truth or for a singular P.
fn nees<const N: usize, const M: usize, S: System<N, M>>(
    system: &S,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    truth: Option<&[f64]>,
) -> Option<f64> {
    let truth = truth?;
    let e = SVector::<f64, N>::from_fn(|i, _| {
        let d = x[i] - truth[i];
        if system.is_angle(i) { wrap_angle(d) } else { d }
    });
    let value = e.dot(&p.cholesky()?.solve(&e));
    value.is_finite().then_some(value)
}

/// A row's record from an estimate (x, P) and what the row measured.
#[allow(clippy::too_many_arguments)]
fn record_of<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    experiment: &Experiment,
    k: usize,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    predicted: &SVector<f64, M>,
    nis: Option<f64>,
) -> StepRecord {
    // The row's currents as measured, a missing cell as NaN (sinks skip it; none is written).
    let measured = present::<M>(experiment, k).map(|_| {
        let mut m = [0.0; MAX_RECEIVERS];
        m[..M].copy_from_slice(experiment.cells(k));
        m
    });
    let truth = experiment.truth(k);
    let mut record = StepRecord {
        t: experiment.t[k],
        v: experiment.v[k],
        omega: experiment.omega[k],
        state: padded(x),
        sd: [0.0; MAX_STATES],
        center_covariance: center_covariance(p, x, system.object_offset()),
        predicted: [0.0; MAX_RECEIVERS],
        measured,
        nis,
        nees: nees(system, x, p, truth),
        truth: truth.map(|t| {
            let mut s = [0.0; MAX_STATES];
            s[..N].copy_from_slice(t);
            s
        }),
        projections: 0,
        present: experiment.cells(k).iter().filter(|v| v.is_finite()).count() as u8,
    };
    fill::<N>(
        &mut record.sd,
        p.diagonal().iter().map(|v| v.max(0.0).sqrt()),
    );
    record.predicted[..M].copy_from_slice(predicted.as_slice());
    record
}

/// (z − h(x))ᵀ R⁻¹ (z − h(x)) and h(x) at row k, for an estimate that is not the filter's.
fn residual<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    experiment: &Experiment,
    inv_sd: &SVector<f64, M>,
    k: usize,
    x: &SVector<f64, N>,
    fallback: &[f64],
) -> (SVector<f64, M>, Option<f64>) {
    let mut projected = *x;
    system.project(&mut projected);
    match system.observe(&projected) {
        Some(h) => {
            let nis = present::<M>(experiment, k).map(|(z, mask)| {
                let weights =
                    SVector::<f64, M>::from_fn(|j, _| if mask[j] { inv_sd[j] } else { 0.0 });
                (z - h).component_mul(&weights).norm_squared()
            });
            (h, nis)
        }
        None => (SVector::<f64, M>::from_column_slice(&fallback[..M]), None),
    }
}

/// The filter from one start over the whole record: its table, and the smoother's steps.
struct FilterPass<const N: usize> {
    records: Vec<StepRecord>,
    /// The last row's posterior covariance.
    last_p: SMatrix<f64, N, N>,
    steps: Vec<SmootherStep<N>>,
    projections: u64,
    repairs: u64,
}

fn filter_pass<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    template: &Ukf<N, M>,
    start: &Start<N>,
    process_sd: &SVector<f64, N>,
    experiment: &Experiment,
    smooth: bool,
) -> Result<FilterPass<N>, Error> {
    let rows = experiment.rows();
    let mut ukf = template.clone();
    ukf.x = start.x;
    ukf.p = SMatrix::from_diagonal(&start.sd.component_mul(&start.sd));
    let mut records = Vec::with_capacity(rows);
    let mut steps = Vec::with_capacity(if smooth { rows } else { 0 });
    let mut last_p = ukf.p;
    for k in 0..rows {
        let before = ukf.projections;
        let (innovation, x, p, prediction) =
            filter_row(&mut ukf, system, experiment, k, process_sd).map_err(|e| {
                Error::Numerical {
                    row: k + 1,
                    time: experiment.t[k],
                    message: e.to_string(),
                }
            })?;
        let mut record = record_of(
            system,
            experiment,
            k,
            &x,
            &p,
            &innovation.predicted,
            innovation.nis,
        );
        record.projections = (ukf.projections - before) as u32;
        records.push(record);
        last_p = p;
        if smooth {
            steps.push(SmootherStep { x, p, prediction });
        }
    }
    Ok(FilterPass {
        records,
        last_p,
        steps,
        projections: ukf.projections,
        repairs: ukf.repairs,
    })
}

/// The scene's spread for the bank: the probe's length ℓ (largest distance between two electrode
/// surfaces), and radii from ℓ/50 to ℓ/3.
fn spread(scenario: &Scenario) -> Spread {
    let e = &scenario.electrodes;
    let mut length: f64 = 0.0;
    for a in e {
        for b in e {
            length = length.max((a.position - b.position).norm() + a.radius + b.radius);
        }
    }
    Spread {
        probe_length: length,
        radius_range: (length / 50.0, length / 3.0),
    }
}

fn reconstruct<const N: usize, const M: usize, S>(
    system: &S,
    scenario: &Scenario,
    experiment: &Experiment,
    options: RunOptions,
) -> Result<RunOutput, Error>
where
    S: StaticWorld<N, M> + Sync,
{
    let started = Instant::now();
    let settings = &scenario.filter;
    let template = settings.ukf::<N, M>();
    let q = settings.process_sd::<N>();
    let poses = dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
    let inv_sd = SVector::<f64, M>::from_fn(|i, _| 1.0 / settings.measurement_sd[i]);
    let o = system.object_offset();
    let given = settings.object_initial.then(|| Start {
        x: template.x,
        sd: SVector::from_column_slice(&settings.initial_sd),
        origin: Origin::Initial,
    });

    let (start, search, hypothesis_tables) = match settings.search {
        Search::Off => {
            let start = given.ok_or_else(|| {
                InputError::at(
                    Location::WholeFile(scenario.path.clone()),
                    "filter.search = \"off\" needs the object's filter.initial",
                )
            })?;
            (start, None, Vec::new())
        }
        Search::Bank { size } => {
            let mut starts: Vec<Start<N>> = Vec::new();
            if let Some(given) = given {
                starts.push(given);
                starts.push(Start {
                    x: bank::mirror(&given.x, o),
                    origin: Origin::Mirror,
                    ..given
                });
                starts.truncate(size);
            }
            let evaluations = 3 * experiment.rows() * (2 * N + 1);
            starts.extend(bank::grid_starts(
                system,
                experiment,
                &poses,
                &inv_sd,
                &template.x,
                &SVector::from_column_slice(&settings.initial_sd),
                &spread(scenario),
                size.saturating_sub(starts.len()),
                evaluations,
            ));
            if starts.is_empty() {
                return Err(InputError::at(
                    Location::WholeFile(scenario.path.clone()),
                    "the bank found no place the object could be: give filter.initial",
                )
                .into());
            }
            let frames = crate::output::drawing::frame_rows(experiment.rows(), TRACK_FRAMES);
            let last_pose = poses[poses.len() - 1];
            let verdict = bank::run_bank(
                system,
                &template,
                &q,
                experiment,
                &starts,
                &frames,
                given.as_ref(),
                &last_pose,
            );
            let best = verdict.outcomes[0].start;
            let tables = hypothesis_tables(system, experiment, &verdict, &frames);
            (
                best,
                Some(search_report(system, experiment, &verdict)),
                tables,
            )
        }
    };

    let pass = filter_pass(
        system,
        &template,
        &start,
        &q,
        experiment,
        options.smooth || options.refine,
    )?;
    let mut tables = vec![EstimateTable {
        estimator: Estimator::Filter,
        records: pass.records,
    }];
    let mut steps = pass.steps;
    if options.smooth {
        rts_smooth(system, &mut steps).map_err(|e| Error::Numerical {
            row: 1,
            time: experiment.t[0],
            message: format!("smoother: {e}"),
        })?;
        let records = steps
            .iter()
            .enumerate()
            .map(|(k, step)| {
                let fallback = tables[0].records[k].predicted;
                let (h, nis) = residual(system, experiment, &inv_sd, k, &step.x, &fallback);
                record_of(system, experiment, k, &step.x, &step.p, &h, nis)
            })
            .collect();
        tables.push(EstimateTable {
            estimator: Estimator::Smoother,
            records,
        });
    }

    let (mut refinement, mut crlb, mut refinement_failure) = (None, None, None);
    if options.refine {
        let seed = if options.smooth {
            steps[0].x
        } else {
            let last = steps.len() - 1;
            system.transport_back(&steps[last].x, &poses[last])
        };
        drop(steps);
        let record = Record {
            poses: &poses,
            experiment,
            inv_sd,
            rows: None,
        };
        // A record that cannot be fitted (a state it does not determine, a seed that cannot be
        // brought into the domain) loses the refinement only: the filter's outputs stay.
        match refine_world(
            system,
            experiment,
            &poses,
            &record,
            &seed,
            &tables[0].records,
        ) {
            Ok((table, report, bound)) => {
                tables.push(table);
                refinement = Some(report);
                crlb = Some(bound);
            }
            Err(e) => refinement_failure = Some(format!("refinement: {e}")),
        }
    }
    tables.extend(hypothesis_tables);

    Ok(RunOutput {
        scene: scenario.scene,
        state_names: scenario.state_names(),
        receivers: M,
        tables,
        search,
        refinement,
        crlb,
        projections: pass.projections,
        repairs: pass.repairs,
        missing: MissingCounts::of(experiment),
        refinement_failure,
        contrast_correlation: system.contrast_index().map(|c| {
            let a = system.object_offset() + 2;
            let p = &pass.last_p;
            p[(a, c)] / (p[(a, a)] * p[(c, c)]).sqrt().max(f64::MIN_POSITIVE)
        }),
        filter_seconds: started.elapsed().as_secs_f64(),
        side: scenario.side,
        medium_conductivity: scenario.medium_conductivity,
        electrodes: scenario.electrodes.clone(),
    })
}

/// The static-world fit seeded by `seed`, its table (the world in every row's sensor frame, σ
/// from the fit's covariance), its report, and the Cramér–Rao bound (at the truth when the CSV
/// has it, otherwise at the fit).
#[allow(clippy::type_complexity)]
fn refine_world<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    experiment: &Experiment,
    poses: &[crate::model::Pose],
    record: &Record<'_, M>,
    seed: &SVector<f64, N>,
    filtered: &[StepRecord],
) -> Result<(EstimateTable, RefinementReport, CrlbReport), refine::RefineError> {
    let fit = refine::fit(system, record, seed)?;
    let records = (0..experiment.rows())
        .map(|k| {
            let x = system.transport(&fit.x0, &poses[k]);
            let p = refine::covariance_at(system, &fit.x0, &fit.covariance, &poses[k]);
            let (h, nis) = residual(
                system,
                experiment,
                &record.inv_sd,
                k,
                &x,
                &filtered[k].predicted,
            );
            record_of(system, experiment, k, &x, &p, &h, nis)
        })
        .collect();
    let (at, x0) = match experiment.truth(0) {
        Some(t) => ("truth", SVector::<f64, N>::from_column_slice(t)),
        None => ("estimate", fit.x0),
    };
    let bound = refine::cramer_rao(system, record, &x0)?;
    let report = RefinementReport {
        initial: fit.x0.iter().copied().collect(),
        initial_sd: fit
            .covariance
            .diagonal()
            .iter()
            .map(|v| v.max(0.0).sqrt())
            .collect(),
        covariance: fit.covariance.transpose().iter().copied().collect(),
        iterations: fit.iterations,
        converged: fit.converged,
        cost: fit.cost,
    };
    let table = EstimateTable {
        estimator: Estimator::Refinement,
        records,
    };
    let crlb = CrlbReport {
        position: bound.position,
        states: bound.states,
        at,
    };
    Ok((table, report, crlb))
}

fn search_report<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    experiment: &Experiment,
    verdict: &Verdict<N>,
) -> SearchReport {
    let hypotheses = verdict
        .outcomes
        .iter()
        .map(|h| HypothesisReport {
            origin: h.start.origin,
            initial: h.start.x.iter().copied().collect(),
            final_state: h.last.iter().copied().collect(),
            log_likelihood: h.log_likelihood,
            nis_mean: h.nis_mean,
            pruned_at: h.pruned_at.map(|k| experiment.t[k]),
            failure: h.failure.clone(),
        })
        .collect();
    let best = &verdict.outcomes[0];
    SearchReport {
        hypotheses,
        ambiguous: verdict.ambiguous,
        runner_up: verdict.runner_up.map(|i| {
            let h = &verdict.outcomes[i];
            (
                i,
                (system.center(&h.last) - system.center(&best.last)).norm(),
                best.log_likelihood - h.log_likelihood,
            )
        }),
    }
}

/// The tracks of the surviving hypotheses other than the best, at the frame rows (their σ is not
/// kept: only the state is drawn).
fn hypothesis_tables<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    experiment: &Experiment,
    verdict: &Verdict<N>,
    frames: &[usize],
) -> Vec<EstimateTable> {
    verdict
        .outcomes
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, h)| h.complete())
        .map(|(i, h)| EstimateTable {
            estimator: Estimator::Hypothesis(i + 1),
            records: frames
                .iter()
                .zip(&h.track)
                .map(|(&k, x)| {
                    let zero = SVector::<f64, M>::zeros();
                    let mut r = record_of(system, experiment, k, x, &SMatrix::zeros(), &zero, None);
                    r.nees = None;
                    r
                })
                .collect(),
        })
        .collect()
}

/// Estimate minus truth, angles wrapped to (−π, π] ([`Scene::state_error`]).
pub fn state_error(scene: &Scene, index: usize, estimate: f64, truth: f64) -> f64 {
    scene.state_error(index, estimate, truth)
}

/// Distance between the estimated and the true object centres (m) ([`Scene::position_error`]).
pub fn position_error(scene: &Scene, state: &[f64], truth: &[f64]) -> f64 {
    scene.position_error(state, truth)
}
