//! One reconstruction: a validated scenario and a record in, labelled estimates out. This is
//! where a scene's system meets the estimators (the bank of hypotheses, the filter, the smoother
//! and the static-world refinement). Every estimator hands each row's [`StepRecord`] to a
//! [`RecordSink`] as it is made: [`run`] keeps them all as [`EstimateTable`]s of the
//! [`RunOutput`] (what the sinks iterate, whichever estimator made them), and a streamed run
//! writes them as they come ([`crate::output::stream`]).

use crate::bank::{self, Around, Candidate, Origin, Outcome, Spread, Start, Verdict};
use crate::error::{Error, InputError, Location};
use crate::experiment::{Experiment, Row, Rows, pass_with_next};
use crate::filter::{SmootherStep, System, Ukf, rts_smooth};
use crate::model::wrap_angle;
use crate::refine::{self, Record, center_covariance};
use crate::scenario::{MAX_RECEIVERS, Scenario, Search};
use crate::scene::Scene;
use crate::world::{PathSummary, StaticWorld, dead_reckon, filter_row};
use nalgebra::{SMatrix, SVector};
use std::time::Instant;

pub use crate::experiment::MAX_STATES;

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
    /// Why the static-world screen left its filter out, if it did.
    pub screened: Option<bank::Screened>,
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
    /// Where the final filter started: the best hypothesis's start, or (with the contrast
    /// estimated) the fit of the whole record from it.
    pub filter_start: Origin,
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
    /// The counts of a record.
    pub fn of(record: &dyn Rows) -> Self {
        let counts = record.counts();
        Self {
            rows: record.rows() - counts.measured_rows,
            partial_rows: counts.partial_rows,
            cells: counts.missing_cells,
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
    /// Rows of the record.
    pub rows: usize,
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
    /// The sensor's dead-reckoned pose at each row of the filter's table, when that table is a
    /// thinned display copy of the record (a streamed run); `None` when it has every row.
    pub display_poses: Option<Vec<crate::model::Pose>>,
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

/// Where an estimator's records go as they are made: every table's records, in order, table
/// after table (the filter's, the smoother's, the refinement's, then the other hypotheses').
pub trait RecordSink {
    /// Takes the next record of `estimator`'s table.
    fn record(&mut self, estimator: Estimator, record: &StepRecord) -> Result<(), Error>;
}

/// A sink that keeps every record: the estimate tables of an in-memory run.
#[derive(Debug, Default)]
pub struct TableSink {
    /// The tables, in the order their first record came.
    pub tables: Vec<EstimateTable>,
}

impl RecordSink for TableSink {
    fn record(&mut self, estimator: Estimator, record: &StepRecord) -> Result<(), Error> {
        match self.tables.last_mut() {
            Some(table) if table.estimator == estimator => table.records.push(*record),
            _ => self.tables.push(EstimateTable {
                estimator,
                records: vec![*record],
            }),
        }
        Ok(())
    }
}

/// Runs the estimators of the scenario over an experiment in memory; every table is kept.
pub fn run(
    scenario: &Scenario,
    experiment: &Experiment,
    options: RunOptions,
) -> Result<RunOutput, Error> {
    let mut sink = TableSink::default();
    let mut output = run_into(scenario, experiment, Some(experiment), options, &mut sink)?;
    output.tables = sink.tables;
    Ok(output)
}

/// Runs the estimators of the scenario over `source`, handing every record to `sink` as it is
/// made; the returned output has no tables. Without `--smooth` or `--refine` the run holds no
/// row of the record beyond the few the bank scores; the smoother and the refinement need the
/// whole record, `memory` (the same rows as `source`, in memory).
pub fn run_into(
    scenario: &Scenario,
    source: &dyn Rows,
    memory: Option<&Experiment>,
    options: RunOptions,
    sink: &mut dyn RecordSink,
) -> Result<RunOutput, Error> {
    let m = scenario.receivers();
    if source.receivers() != m {
        return Err(InputError::at(
            Location::WholeFile(source.path().to_path_buf()),
            format!(
                "the CSV has {} receivers, the scenario {m}",
                source.receivers()
            ),
        )
        .into());
    }
    if (options.smooth || options.refine) && memory.is_none() {
        return Err(Error::Output(
            "the smoother and the refinement need the record in memory".into(),
        ));
    }
    let run = Inputs {
        scenario,
        source,
        memory,
        options,
    };
    crate::with_receivers!(m, M => run_with::<M>(&run, sink),
        _ => Err(InputError::at(Location::WholeFile(scenario.path.clone()), "unsupported number of receivers").into()))
}

/// What a run reads.
struct Inputs<'a> {
    scenario: &'a Scenario,
    source: &'a dyn Rows,
    memory: Option<&'a Experiment>,
    options: RunOptions,
}

fn run_with<const M: usize>(
    run: &Inputs<'_>,
    sink: &mut dyn RecordSink,
) -> Result<RunOutput, Error> {
    let scenario = run.scenario;
    let model = scenario.measurement_model::<M>()?;
    crate::with_system!(scenario.scene, model, N, system =>
        reconstruct::<N, M, _>(&system, run, sink))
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

/// (x − truth)ᵀ P⁻¹ (x − truth), angles wrapped; `None` without truth or for a singular P.
/// `factor` is P's lower Cholesky factor when the filter has it already: the same solves as
/// `p.cholesky()?.solve(e)` on the same factor, so the same number.
fn nees<const N: usize, const M: usize, S: System<N, M>>(
    system: &S,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    factor: Option<&SMatrix<f64, N, N>>,
    truth: Option<&[f64]>,
) -> Option<f64> {
    let truth = truth?;
    let e = SVector::<f64, N>::from_fn(|i, _| {
        let d = x[i] - truth[i];
        if system.is_angle(i) { wrap_angle(d) } else { d }
    });
    let solved = match factor {
        Some(l) => {
            let mut y = e;
            l.solve_lower_triangular_unchecked_mut(&mut y);
            l.ad_solve_lower_triangular_unchecked_mut(&mut y);
            y
        }
        None => p.cholesky()?.solve(&e),
    };
    let value = e.dot(&solved);
    value.is_finite().then_some(value)
}

/// An estimate (x, P) and, when the filter has it, P's lower Cholesky factor.
#[derive(Clone, Copy)]
struct Estimate<'a, const N: usize> {
    x: &'a SVector<f64, N>,
    p: &'a SMatrix<f64, N, N>,
    factor: Option<&'a SMatrix<f64, N, N>>,
}

impl<'a, const N: usize> Estimate<'a, N> {
    /// (x, P) without a factor.
    fn of(x: &'a SVector<f64, N>, p: &'a SMatrix<f64, N, N>) -> Self {
        Self { x, p, factor: None }
    }
}

/// A row's record from an estimate and what the row measured.
fn record_of<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    row: &Row,
    estimate: Estimate<'_, N>,
    predicted: &SVector<f64, M>,
    nis: Option<f64>,
) -> StepRecord {
    let (x, p) = (estimate.x, estimate.p);
    // The row's currents as measured, a missing cell as NaN (sinks skip it; none is written).
    let measured = row.present::<M>().map(|_| {
        let mut m = [0.0; MAX_RECEIVERS];
        m[..M].copy_from_slice(&row.cells[..M]);
        m
    });
    let truth = row.truth.as_ref().map(|t| &t[..N]);
    let mut record = StepRecord {
        t: row.t,
        v: row.v,
        omega: row.omega,
        state: padded(x),
        sd: [0.0; MAX_STATES],
        center_covariance: center_covariance(p, x, system.object_offset()),
        predicted: [0.0; MAX_RECEIVERS],
        measured,
        nis,
        nees: nees(system, x, p, estimate.factor, truth),
        truth: truth.map(|t| {
            let mut s = [0.0; MAX_STATES];
            s[..N].copy_from_slice(t);
            s
        }),
        projections: 0,
        present: row.cells[..M].iter().filter(|v| v.is_finite()).count() as u8,
    };
    fill::<N>(
        &mut record.sd,
        p.diagonal().iter().map(|v| v.max(0.0).sqrt()),
    );
    record.predicted[..M].copy_from_slice(predicted.as_slice());
    record
}

/// (z − h(x))ᵀ R⁻¹ (z − h(x)) and h(x) at a row, for an estimate that is not the filter's.
fn residual<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    row: &Row,
    inv_sd: &SVector<f64, M>,
    x: &SVector<f64, N>,
    fallback: &[f64],
) -> (SVector<f64, M>, Option<f64>) {
    let mut projected = *x;
    system.project(&mut projected);
    match system.observe(&projected) {
        Some(h) => {
            let nis = row.present::<M>().map(|(z, mask)| {
                let weights =
                    SVector::<f64, M>::from_fn(|j, _| if mask[j] { inv_sd[j] } else { 0.0 });
                (z - h).component_mul(&weights).norm_squared()
            });
            (h, nis)
        }
        None => (SVector::<f64, M>::from_column_slice(&fallback[..M]), None),
    }
}

/// The filter from the chosen start over the whole record, its records handed to the sink as
/// they are made. With `keep`, what the smoother and the refinement need is kept per row.
struct FilterPass<const N: usize, const M: usize> {
    /// The last row's posterior covariance.
    last_p: SMatrix<f64, N, N>,
    /// Posterior, covariance and prediction per row (with `keep`).
    steps: Vec<SmootherStep<N>>,
    /// The filter's ẑ per row (with `keep`): what a smoothed row outside h's domain shows.
    predicted: Vec<SVector<f64, M>>,
    /// The rows at `frames` (for the other hypotheses' tracks).
    frame_rows: Vec<Row>,
    /// The posterior at `frames`.
    track: Vec<SVector<f64, N>>,
    /// The last row's posterior.
    last_x: SVector<f64, N>,
    /// Σ log N(z_k; ẑ_k, S_k) and the mean NIS over the measured rows.
    log_likelihood: f64,
    nis: bank::NisMean,
    projections: u64,
    repairs: u64,
}

impl<const N: usize, const M: usize> FilterPass<N, M> {
    /// The pass as one of the bank's hypotheses, from `start`, run to the end (its track moves
    /// into the outcome).
    fn outcome(&mut self, start: Start<N>) -> Outcome<N> {
        Outcome {
            start,
            last: self.last_x,
            last_p: self.last_p,
            log_likelihood: self.log_likelihood,
            nis_mean: self.nis.mean(),
            pruned_at: None,
            failure: None,
            screened: None,
            track: std::mem::take(&mut self.track),
            rows: Vec::new(),
            projections: self.projections,
            repairs: self.repairs,
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn filter_pass<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    template: &Ukf<N, M>,
    start: &Start<N>,
    process_sd: &SVector<f64, N>,
    source: &dyn Rows,
    keep: bool,
    frames: &[usize],
    sink: &mut dyn RecordSink,
) -> Result<FilterPass<N, M>, Error> {
    let rows = source.rows();
    let mut ukf = template.clone();
    ukf.x = start.x;
    ukf.p = start.covariance();
    let mut pass = FilterPass {
        last_p: ukf.p,
        steps: Vec::with_capacity(if keep { rows } else { 0 }),
        predicted: Vec::with_capacity(if keep { rows } else { 0 }),
        frame_rows: Vec::with_capacity(frames.len()),
        track: Vec::with_capacity(frames.len()),
        last_x: ukf.x,
        log_likelihood: 0.0,
        nis: bank::NisMean::default(),
        projections: 0,
        repairs: 0,
    };
    pass_with_next(source, &mut |k, row, next| {
        let before = ukf.projections;
        let step = filter_row(&mut ukf, system, row, next, process_sd, keep).map_err(|e| {
            Error::Numerical {
                row: k + 1,
                time: row.t,
                message: e.to_string(),
            }
        })?;
        let (innovation, x, p, prediction) = (step.innovation, step.x, step.p, step.prediction);
        let estimate = Estimate {
            x: &x,
            p: &p,
            factor: step.factor.as_ref(),
        };
        let mut record = record_of(system, row, estimate, &innovation.predicted, innovation.nis);
        record.projections = (ukf.projections - before) as u32;
        sink.record(Estimator::Filter, &record)?;
        pass.last_p = p;
        pass.last_x = x;
        if let (Some(nis), Some(ll)) = (innovation.nis, innovation.log_likelihood) {
            pass.nis.add(nis);
            pass.log_likelihood += ll;
        }
        if keep {
            pass.steps.push(SmootherStep { x, p, prediction });
            pass.predicted.push(innovation.predicted);
        }
        if frames.get(pass.frame_rows.len()) == Some(&k) {
            pass.frame_rows.push(*row);
            pass.track.push(x);
        }
        Ok(())
    })?;
    pass.projections = ukf.projections;
    pass.repairs = ukf.repairs;
    Ok(pass)
}

/// The starts the screen lets run.
fn unscreened_starts<const N: usize>(candidates: &[Candidate<N>]) -> Vec<Start<N>> {
    candidates
        .iter()
        .filter(|c| c.screened.is_none())
        .map(|c| c.start)
        .collect()
}

/// The starts the screen left out, as hypotheses stopped at the first row.
fn screened_outcomes<const N: usize>(
    candidates: &[Candidate<N>],
    first_time: f64,
) -> impl Iterator<Item = Outcome<N>> + '_ {
    candidates.iter().filter_map(move |c| {
        c.screened
            .map(|reason| Outcome::screened_out(c.start, reason, first_time))
    })
}

/// Where the second search holds the other states (a corner's walls): the best hypothesis's
/// last estimate of them carried back to the first row, with three times its last σ (at least
/// 1 mm, or 5 mrad for an angle); the object's states keep the scenario's `base` and `base_sd`.
fn held_at<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    best: &Outcome<N>,
    last_pose: &crate::model::Pose,
    base: &SVector<f64, N>,
    base_sd: &SVector<f64, N>,
) -> (SVector<f64, N>, SVector<f64, N>) {
    let found = system.transport_back(&best.last, last_pose);
    let (mut held, mut held_sd) = (*base, *base_sd);
    for i in bank::other_states(system) {
        held[i] = found[i];
        held_sd[i] = bank::start_sd(system, i, best.last_p[(i, i)]);
    }
    (held, held_sd)
}

/// Most rows × hypotheses whose filter rows the bank keeps (a corner row is 376 bytes: 25 MB).
pub const KEPT_ROWS: usize = 1 << 16;

/// The filter's table from the rows the bank kept of the winner's filter: the same records as
/// [`filter_pass`] from its start, without running it again.
fn kept_pass<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    experiment: &Experiment,
    best: &bank::Outcome<N>,
    frames: &[usize],
    sink: &mut dyn RecordSink,
) -> Result<FilterPass<N, M>, Error> {
    let mut pass = FilterPass {
        last_p: best.rows.last().map_or_else(SMatrix::zeros, |r| r.p),
        steps: Vec::new(),
        predicted: Vec::new(),
        frame_rows: Vec::with_capacity(frames.len()),
        // The bank's outcome holds its track and its sums.
        track: Vec::new(),
        last_x: best.last,
        log_likelihood: 0.0,
        nis: bank::NisMean::default(),
        projections: best.projections,
        repairs: best.repairs,
    };
    for (k, kept) in best.rows.iter().enumerate() {
        let row = experiment.row(k);
        let predicted = SVector::<f64, M>::from_column_slice(&kept.predicted[..M]);
        let mut record = record_of(
            system,
            &row,
            Estimate::of(&kept.x, &kept.p),
            &predicted,
            kept.nis,
        );
        record.projections = kept.projections;
        sink.record(Estimator::Filter, &record)?;
        if frames.get(pass.frame_rows.len()) == Some(&k) {
            pass.frame_rows.push(row);
        }
    }
    Ok(pass)
}

/// The scene's spread for the bank: the probe's length ℓ (largest distance between two electrode
/// surfaces), and radii from ℓ/50 to ℓ/3.
pub fn spread(scenario: &Scenario) -> Spread {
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
    run: &Inputs<'_>,
    sink: &mut dyn RecordSink,
) -> Result<RunOutput, Error>
where
    S: StaticWorld<N, M> + Sync,
{
    let (scenario, source, options) = (run.scenario, run.source, run.options);
    let started = Instant::now();
    let settings = &scenario.filter;
    let template = settings.ukf::<N, M>();
    let q = settings.process_sd::<N>();
    let rows = source.rows();
    let inv_sd = SVector::<f64, M>::from_fn(|i, _| 1.0 / settings.measurement_sd[i]);
    let o = system.object_offset();
    let given = settings.object_initial.then(|| Start {
        x: template.x,
        sd: SVector::from_column_slice(&settings.initial_sd),
        origin: Origin::Initial,
    });
    // The rows at which the hypotheses' tracks are drawn (the bank's only). A source still
    // being read (`search = "off"` reads ahead) knows its length only once its pass is over.
    let frames = match settings.search {
        Search::Bank { .. } => crate::experiment::frame_rows(rows, TRACK_FRAMES),
        Search::Off => Vec::new(),
    };

    let keep = options.smooth || options.refine;
    // The filter's pass, when the bank's lone hypothesis has made it already.
    let mut streamed: Option<FilterPass<N, M>> = None;
    let (start, verdict, last_pose) = match settings.search {
        Search::Off => {
            let start = given.ok_or_else(|| {
                InputError::at(
                    Location::WholeFile(scenario.path.clone()),
                    "filter.search = \"off\" needs the object's filter.initial",
                )
            })?;
            (start, None, None)
        }
        Search::Bank { size } => {
            let path = PathSummary::of(source)?;
            let mut given_starts: Vec<Start<N>> = Vec::new();
            if let Some(given) = given {
                given_starts.push(given);
                given_starts.push(Start {
                    x: bank::mirror(&given.x, o),
                    origin: Origin::Mirror,
                    ..given
                });
                given_starts.truncate(size);
            }
            let initial_sd = SVector::from_column_slice(&settings.initial_sd);
            let search =
                |base: &SVector<f64, N>, base_sd: &SVector<f64, N>, given: &[Start<N>], around| {
                    bank::starts(
                        system,
                        source,
                        &path,
                        &inv_sd,
                        base,
                        base_sd,
                        &spread(scenario),
                        given,
                        size,
                        bank::grid_evaluations(rows, N),
                        around,
                    )
                };
            // The first search (least-squares and robust fits of the walls without an object,
            // sharing one grid's cells and rows): see `bank::first_search`.
            let grid = bank::Grid::new(
                system,
                source,
                &path,
                &inv_sd,
                &template.x,
                &spread(scenario),
                bank::grid_evaluations(rows, N),
            );
            let first = bank::first_search(
                system,
                grid.as_ref(),
                &inv_sd,
                &template.x,
                &initial_sd,
                &spread(scenario),
                &given_starts,
                size,
            )
            .starts;
            // Whether a search leaves the record unexplained in a scene with states besides the
            // object's: then the walls may be off, and the search is made again around others.
            let has_other_states = !bank::other_states(system).is_empty();
            let unexplained = |s: &bank::Starts<N>| s.gridded && !s.explained && has_other_states;
            drop(grid);
            let running = unscreened_starts(&first.candidates);
            if running.is_empty() {
                return Err(InputError::at(
                    Location::WholeFile(scenario.path.clone()),
                    "the bank found no place the object could be: give filter.initial",
                )
                .into());
            }
            // When no grid fit explains the record, the grid's other states (a corner's walls)
            // may be far off: the search runs again, holding them where the best filter found
            // them and where the scenario puts them.
            let search_again = unexplained(&first);
            // A short record in memory: the bank keeps its filters' rows, and the winner's
            // table is made from them instead of by running its filter again.
            let keep_rows = |hypotheses: usize| {
                !keep && run.memory.is_some() && rows.saturating_mul(hypotheses) <= KEPT_ROWS
            };
            // The run's table is the bank's filter's unless the contrast's refinement restarts
            // it, or a second search may find a better one: a lone hypothesis then streams its
            // rows into the sink as it goes.
            let final_is_bank = system.contrast_index().is_none() || run.memory.is_none();
            let streams = final_is_bank && !search_again;
            let first_bank = || {
                bank::run_bank(
                    system,
                    &template,
                    &q,
                    source,
                    &running,
                    &frames,
                    keep_rows(running.len()),
                )
            };
            // The search around the scenario's walls does not depend on the first bank: it
            // runs beside it, on the core that the bank leaves idle once it has pruned its
            // filters to one (the same starts as when it ran after it).
            let (mut outcomes, at_initial) = if let ([only], true) = (running.as_slice(), streams) {
                let mut done =
                    filter_pass(system, &template, only, &q, source, keep, &frames, sink)?;
                let outcome = done.outcome(*only);
                streamed = Some(done);
                (vec![outcome], None)
            } else if search_again {
                let (outcomes, held) = rayon::join(first_bank, || {
                    search(&template.x, &initial_sd, &[], Around::Held)
                });
                (outcomes?, Some(held))
            } else {
                (first_bank()?, None)
            };
            outcomes.extend(screened_outcomes(&first.candidates, path.first_time));
            if search_again {
                // Around the best filter's walls (when a filter ran to the end), and around the
                // scenario's own (which the fit without an object may have left far behind).
                let at_best = bank::leader(&outcomes)
                    .filter(|b| b.complete())
                    .map(|best| {
                        let (base, base_sd) =
                            held_at(system, best, &path.last, &template.x, &initial_sd);
                        search(&base, &base_sd, &[], Around::Held)
                    });
                let searches: Vec<bank::Starts<N>> =
                    at_best.into_iter().chain(at_initial).collect();
                let explained = searches.iter().any(|s| s.explained);
                let mut second: Vec<Candidate<N>> =
                    searches.into_iter().flat_map(|s| s.candidates).collect();
                // When a fit of either search explains the record to its noise, the two
                // searches' fits are screened together, each against the best of both: a fit
                // that far behind one that explains the record is not a world its filter
                // would make the winner. (Without such a fit, each search keeps its own
                // screen: a fit's cost then ranks filters less surely across walls.)
                if explained {
                    bank::screen_together(&mut second);
                }
                let rerun = unscreened_starts(&second);
                if !rerun.is_empty() {
                    let kept = keep_rows(running.len() + rerun.len());
                    outcomes.extend(bank::run_bank(
                        system, &template, &q, source, &rerun, &frames, kept,
                    )?);
                }
                outcomes.extend(screened_outcomes(&second, path.first_time));
            }
            let verdict = bank::judge(system, outcomes, given.as_ref(), &path.last);
            (verdict.outcomes[0].start, Some(verdict), Some(path.last))
        }
    };

    // With the contrast estimated, the filter alone drifts along the valley of equal χa³ (at L = 1
    // only χa³ is seen; the higher multipoles of a close pass separate χ from a, but a filter
    // that has settled on the wrong χ barely moves off it). The whole record does separate
    // them: the best hypothesis's world is fitted to every row (the maximum-likelihood static
    // world), and the filter starts there. (The filters' own log-likelihoods cannot choose:
    // process noise on a lets a filter trade a for χ over time and fit the rows better while
    // its χ is wrong.) A record longer than the in-memory limit keeps the bank's start.
    let start = match (&verdict, last_pose, system.contrast_index(), run.memory) {
        (Some(verdict), Some(last), Some(_), Some(experiment)) => refined_start(
            system,
            experiment,
            &inv_sd,
            &verdict.outcomes[0].last,
            &last,
        )
        .unwrap_or(start),
        _ => start,
    };
    let kept = verdict
        .as_ref()
        .map(|v| &v.outcomes[0])
        .filter(|best| !keep && best.start == start && best.complete() && best.rows.len() == rows);
    let pass = match (streamed, kept, run.memory) {
        (Some(pass), ..) => pass,
        (_, Some(best), Some(experiment)) => kept_pass(system, experiment, best, &frames, sink)?,
        _ => filter_pass(system, &template, &start, &q, source, keep, &frames, sink)?,
    };
    let mut steps = pass.steps;
    let experiment = run.memory;
    if let (true, Some(experiment)) = (options.smooth, experiment) {
        rts_smooth(system, &mut steps).map_err(|e| Error::Numerical {
            row: 1,
            time: experiment.t[0],
            message: format!("smoother: {e}"),
        })?;
        for (k, step) in steps.iter().enumerate() {
            let row = experiment.row(k);
            let (h, nis) = residual(system, &row, &inv_sd, &step.x, pass.predicted[k].as_slice());
            sink.record(
                Estimator::Smoother,
                &record_of(system, &row, Estimate::of(&step.x, &step.p), &h, nis),
            )?;
        }
    }

    let (mut refinement, mut crlb, mut refinement_failure) = (None, None, None);
    if let (true, Some(experiment)) = (options.refine, experiment) {
        let poses = dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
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
        match refine_world(system, experiment, &record, &seed, &pass.predicted, sink) {
            Ok((report, bound)) => {
                refinement = Some(report);
                crlb = Some(bound);
            }
            Err(RefineFailure::Fit(e)) => refinement_failure = Some(format!("refinement: {e}")),
            Err(RefineFailure::Sink(e)) => return Err(e),
        }
    }
    let search = match &verdict {
        Some(verdict) => {
            hypothesis_tables(system, verdict, &frames, &pass.frame_rows, sink)?;
            let mut report = search_report(system, verdict);
            report.filter_start = start.origin;
            Some(report)
        }
        None => None,
    };

    Ok(RunOutput {
        scene: scenario.scene,
        state_names: scenario.state_names(),
        receivers: M,
        rows: source.rows(),
        tables: Vec::new(),
        search,
        refinement,
        crlb,
        projections: pass.projections,
        repairs: pass.repairs,
        missing: MissingCounts::of(source),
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
        display_poses: None,
    })
}

/// The largest |corr(a, χ)| at which a record is taken to separate the contrast from the radius
/// (beyond it the run warns that it cannot).
pub const SEPARATED_CORRELATION: f64 = 0.95;

/// The final filter's start at the static-world fit of the whole record from `last`, the best
/// hypothesis's state at the last row (`last_pose`); `None` when the record cannot be fitted.
fn refined_start<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    experiment: &Experiment,
    inv_sd: &SVector<f64, M>,
    last: &SVector<f64, N>,
    last_pose: &crate::model::Pose,
) -> Option<Start<N>> {
    let poses = dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
    let record = Record {
        poses: &poses,
        experiment,
        inv_sd: *inv_sd,
        rows: None,
    };
    // A record that cannot separate χ from a (at L = 1 only χa³ is seen) has a singular or
    // nearly singular Fisher information: the fit fails, or leaves χ's σ wider than half its
    // range, and the bank's start stands.
    let fit = refine::fit(system, &record, &system.transport_back(last, last_pose)).ok()?;
    let c = system.contrast_index()?;
    let (lo, hi) = crate::scene::systems::CONTRAST_RANGE;
    let sd_chi = fit.covariance[(c, c)].max(0.0).sqrt();
    (sd_chi <= 0.5 * (hi - lo)).then(|| Start::from_fit(system, &fit, Origin::Refined))
}

/// Why the refinement stopped: the record could not be fitted (the run goes on without it), or
/// a sink failed.
enum RefineFailure {
    Fit(refine::RefineError),
    Sink(Error),
}

/// The static-world fit seeded by `seed`: its table (the world in every row's sensor frame, σ
/// from the fit's covariance) into the sink, its report, and the Cramér–Rao bound (at the truth
/// when the CSV has it, otherwise at the fit).
fn refine_world<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    experiment: &Experiment,
    record: &Record<'_, M>,
    seed: &SVector<f64, N>,
    filtered: &[SVector<f64, M>],
    sink: &mut dyn RecordSink,
) -> Result<(RefinementReport, CrlbReport), RefineFailure> {
    let fit = refine::fit(system, record, seed).map_err(RefineFailure::Fit)?;
    let (at, x0) = match experiment.truth(0) {
        Some(t) => ("truth", SVector::<f64, N>::from_column_slice(t)),
        None => ("estimate", fit.x0),
    };
    let bound = refine::cramer_rao(system, record, &x0).map_err(RefineFailure::Fit)?;
    for (k, (pose, filtered)) in record.poses.iter().zip(filtered).enumerate() {
        let x = system.transport(&fit.x0, pose);
        let p = refine::covariance_at(system, &fit.x0, &fit.covariance, pose);
        let row = experiment.row(k);
        let (h, nis) = residual(system, &row, &record.inv_sd, &x, filtered.as_slice());
        sink.record(
            Estimator::Refinement,
            &record_of(system, &row, Estimate::of(&x, &p), &h, nis),
        )
        .map_err(RefineFailure::Sink)?;
    }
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
    let crlb = CrlbReport {
        position: bound.position,
        states: bound.states,
        at,
    };
    Ok((report, crlb))
}

fn search_report<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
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
            pruned_at: h.pruned_at.map(|(_, t)| t),
            failure: h.failure.clone(),
            screened: h.screened,
        })
        .collect();
    let best = &verdict.outcomes[0];
    SearchReport {
        hypotheses,
        filter_start: best.start.origin,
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
/// kept: only the state is drawn), into the sink.
fn hypothesis_tables<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    verdict: &Verdict<N>,
    frames: &[usize],
    frame_rows: &[Row],
    sink: &mut dyn RecordSink,
) -> Result<(), Error> {
    for (i, h) in verdict.outcomes.iter().enumerate().skip(1) {
        if !h.complete() {
            continue;
        }
        for ((_, row), x) in frames.iter().zip(frame_rows).zip(&h.track) {
            let zero = SVector::<f64, M>::zeros();
            let mut r = record_of(system, row, Estimate::of(x, &SMatrix::zeros()), &zero, None);
            r.nees = None;
            sink.record(Estimator::Hypothesis(i + 1), &r)?;
        }
    }
    Ok(())
}

/// Estimate minus truth, angles wrapped to (−π, π] ([`Scene::state_error`]).
pub fn state_error(scene: &Scene, index: usize, estimate: f64, truth: f64) -> f64 {
    scene.state_error(index, estimate, truth)
}

/// Distance between the estimated and the true object centres (m) ([`Scene::position_error`]).
pub fn position_error(scene: &Scene, state: &[f64], truth: &[f64]) -> f64 {
    scene.position_error(state, truth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Electrode, MeasurementModel, ObjectConductivity, Probe};
    use crate::scene::CornerSystem;

    /// The NEES from the filter's own factor of P is the NEES from a fresh factorisation, to
    /// the bit, for P of mixed scales (var a ≈ 1e-8 m² beside var θ ≈ 1e-2 rad²).
    #[test]
    fn nees_from_the_filters_factor_is_the_fresh_one_to_the_bit() {
        let electrodes = [
            (-0.100, 0.0100),
            (-0.030, 0.0084),
            (0.040, 0.0091),
            (0.100, 0.0089),
        ]
        .map(|(x, r)| Electrode::new(x, 0.0, r));
        let probe = Probe::<3>::from_slice(&electrodes).unwrap();
        let system = CornerSystem::new(MeasurementModel::new(
            probe,
            0.04,
            5.0,
            ObjectConductivity::Perfect,
            1,
        ));
        let scales: [f64; 6] = [1e-2, 1e-2, 1e-2, 1e-4, 1e-2, 1e-8];
        for seed in 0..20 {
            let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| {
                ((seed * 31 + i * 7 + j * 13) as f64 * 0.37).sin() * (scales[i] * scales[j]).sqrt()
            });
            let p = a * a.transpose()
                + SMatrix::from_diagonal(&(SVector::<f64, 6>::from(scales) * 0.1));
            let x = SVector::<f64, 6>::from_fn(|i, _| 0.1 * (i as f64 + 1.0) + 0.01 * seed as f64);
            let truth: Vec<f64> = (0..6).map(|i| x[i] + 0.3 * scales[i].sqrt()).collect();
            let l = p.cholesky().unwrap().l();
            let fresh = nees(&system, &x, &p, None, Some(&truth)).unwrap();
            let cached = nees(&system, &x, &p, Some(&l), Some(&truth)).unwrap();
            assert_eq!(fresh.to_bits(), cached.to_bits(), "seed {seed}");
        }
    }
}
