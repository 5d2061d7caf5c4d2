//! `summary.json` (SPEC §5): `scene`, `steps`, `final`, `final_sd`, `nis_mean`, `projections`,
//! `runtime_s`, `steps_per_second`, `position_sd_final`, and with truth `final_error`, `rmse`,
//! `position_error_final`, `position_error_mean`; a cube adds `a_over_side`.

use super::drawing::chi_square_95;
use crate::bank::Screened;
use crate::run::{Estimator, MAX_STATES, RunOutput, StepRecord, position_error, state_error};
use crate::scene::Scene;
use serde_json::{Map, Value, json};

/// The figures of a run, as reported in `summary.json` and in sweep tables.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Scene name.
    pub scene: &'static str,
    /// State names.
    pub names: Vec<&'static str>,
    /// Rows processed.
    pub steps: usize,
    /// Final estimate.
    pub final_state: Vec<f64>,
    /// Final standard deviations.
    pub final_sd: Vec<f64>,
    /// The final object centre's σ (m): √ of the trace of its first-order covariance, the
    /// estimate's own counterpart of the Cramér–Rao bound's `position` (`None` for no rows).
    pub position_sd_final: Option<f64>,
    /// Mean NIS over the rows with a measurement (0 if none).
    pub nis_mean: f64,
    /// Projections onto the physical domain.
    pub projections: u64,
    /// Seconds of the whole run.
    pub runtime_s: f64,
    /// Final a / side, for a cube.
    pub a_over_side: Option<f64>,
    /// Truth figures, when the CSV had truth.
    pub truth: Option<TruthSummary>,
    /// NIS (and, with truth, NEES) against their χ² bounds.
    pub consistency: Consistency,
}

/// How well an estimator's stated uncertainty fits: the mean NIS and the fraction of rows outside
/// the two-sided 95 % χ²(m) bounds, and with truth the same for the NEES against χ²(n).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Consistency {
    /// Mean NIS over the measured rows (the filter's innovation NIS; the residual's for others).
    pub nis_mean: f64,
    /// Fraction of measured rows whose NIS lies outside the 95 % χ²(m) interval.
    pub nis_outside95: f64,
    /// Mean NEES over the rows, with truth.
    pub nees_mean: Option<f64>,
    /// Fraction of rows whose NEES lies outside the 95 % χ²(n) interval, with truth.
    pub nees_outside95: Option<f64>,
    /// Mean NIS over the second half of the rows, once the first estimate is forgotten.
    pub settled_nis_mean: f64,
    /// Fraction of those rows outside the NIS bounds.
    pub settled_nis_outside95: f64,
    /// Mean NEES over the second half of the rows, with truth.
    pub settled_nees_mean: Option<f64>,
}

impl Consistency {
    /// The figures of `records` for m receivers and n states. A row's NIS is judged against
    /// χ² with as many degrees of freedom as it had receivers present (m for a whole row).
    pub fn of(records: &[StepRecord], m: usize, n: usize) -> Self {
        let mut tally = ConsistencyTally::new(m, n, records.len());
        for r in records {
            tally.push(r);
        }
        tally.finish()
    }

    /// What is wrong with the uncertainty of `estimator`, and what to change, if anything is.
    /// The filter and the smoother are judged on the second half of the record, after the first
    /// estimate's transient: a mean NIS above 1.5 m with more than 10 % of rows outside the 95 %
    /// bounds, or a mean NEES above 2 n. The refinement is judged on every row.
    pub fn warnings(&self, estimator: Estimator, m: usize, n: usize) -> Vec<String> {
        let mut warnings = Vec::new();
        let (m_f, n_f) = (m as f64, n as f64);
        let nis_high = self.settled_nis_mean > 1.5 * m_f && self.settled_nis_outside95 > 0.10;
        let nees_high = match estimator {
            Estimator::Refinement => self.nees_mean.is_some_and(|v| v > 2.0 * n_f),
            _ => self.settled_nees_mean.is_some_and(|v| v > 2.0 * n_f),
        };
        match estimator {
            Estimator::Filter | Estimator::Smoother => {
                let label = estimator.label();
                if nis_high {
                    warnings.push(format!(
                        "{label}: mean NIS {:.2} over the second half for m = {m}, {:.0} % of rows outside the 95 % bounds: the filter is overconfident or the model does not fit; raise filter.measurement_sd or filter.process_sd, or try a larger model.multipole_order",
                        self.settled_nis_mean,
                        100.0 * self.settled_nis_outside95
                    ));
                }
                if nees_high {
                    warnings.push(format!(
                        "{label}: mean NEES {:.2} over the second half for n = {n}: its σ is smaller than its error; raise filter.process_sd or filter.initial_sd",
                        self.settled_nees_mean.unwrap_or_default()
                    ));
                }
            }
            Estimator::Refinement => {
                if self.nis_mean > 1.5 * m_f {
                    warnings.push(format!(
                        "refined: mean residual NIS {:.2} for m = {m}: the static world does not explain the record; the world moved, the motion was not as recorded, or filter.measurement_sd is too small",
                        self.nis_mean
                    ));
                }
                if nees_high {
                    warnings.push(format!(
                        "refined: mean NEES {:.2} for n = {n}: the fit's σ is smaller than its error",
                        self.nees_mean.unwrap_or_default()
                    ));
                }
            }
            Estimator::Hypothesis(_) => {}
        }
        warnings
    }

    /// The JSON object of the figures.
    pub fn to_json(&self) -> Value {
        let mut object = Map::new();
        object.insert("nis_mean".into(), json!(self.nis_mean));
        object.insert("nis_outside95".into(), json!(self.nis_outside95));
        if let (Some(mean), Some(outside)) = (self.nees_mean, self.nees_outside95) {
            object.insert("nees_mean".into(), json!(mean));
            object.insert("nees_outside95".into(), json!(outside));
        }
        object.insert("settled_nis_mean".into(), json!(self.settled_nis_mean));
        object.insert(
            "settled_nis_outside95".into(),
            json!(self.settled_nis_outside95),
        );
        if let Some(mean) = self.settled_nees_mean {
            object.insert("settled_nees_mean".into(), json!(mean));
        }
        Value::Object(object)
    }
}

/// Running sums of (value, inside the 95 % bounds) pairs.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    sum: f64,
    count: usize,
    outside: usize,
}

impl Tally {
    fn add(&mut self, value: f64, (lo, hi): (f64, f64)) {
        self.sum += value;
        self.count += 1;
        if value < lo || value > hi {
            self.outside += 1;
        }
    }

    /// (mean, fraction outside), if any value came.
    fn figures(&self) -> Option<(f64, f64)> {
        (self.count > 0).then(|| {
            let count = self.count as f64;
            (self.sum / count, self.outside as f64 / count)
        })
    }
}

/// [`Consistency`] gathered one record at a time, for a table of a known number of rows (its
/// second half is the settled part).
#[derive(Debug, Clone)]
pub struct ConsistencyTally {
    m: usize,
    nis_bounds: Vec<(f64, f64)>,
    nees_bounds: (f64, f64),
    settled_from: usize,
    index: usize,
    nis: Tally,
    nees: Tally,
    settled_nis: Tally,
    settled_nees: Tally,
}

impl ConsistencyTally {
    /// For m receivers, n states and a table of `rows` rows.
    pub fn new(m: usize, n: usize, rows: usize) -> Self {
        Self {
            m,
            nis_bounds: (0..=m).map(|dof| chi_square_95(dof.max(1))).collect(),
            nees_bounds: chi_square_95(n),
            settled_from: rows / 2,
            index: 0,
            nis: Tally::default(),
            nees: Tally::default(),
            settled_nis: Tally::default(),
            settled_nees: Tally::default(),
        }
    }

    /// Takes the next row's record.
    pub fn push(&mut self, r: &StepRecord) {
        let settled = self.index >= self.settled_from;
        if let Some(v) = r.nis {
            let bounds = self.nis_bounds[(r.present as usize).min(self.m)];
            self.nis.add(v, bounds);
            if settled {
                self.settled_nis.add(v, bounds);
            }
        }
        if let Some(v) = r.nees {
            self.nees.add(v, self.nees_bounds);
            if settled {
                self.settled_nees.add(v, self.nees_bounds);
            }
        }
        self.index += 1;
    }

    /// The figures.
    pub fn finish(&self) -> Consistency {
        let (nis, nees) = (self.nis.figures(), self.nees.figures());
        let (settled_nis, settled_nees) = (self.settled_nis.figures(), self.settled_nees.figures());
        Consistency {
            nis_mean: nis.map_or(0.0, |v| v.0),
            nis_outside95: nis.map_or(0.0, |v| v.1),
            nees_mean: nees.map(|v| v.0),
            nees_outside95: nees.map(|v| v.1),
            settled_nis_mean: settled_nis.map_or(0.0, |v| v.0),
            settled_nis_outside95: settled_nis.map_or(0.0, |v| v.1),
            settled_nees_mean: settled_nees.map(|v| v.0),
        }
    }
}

/// A [`Summary`] gathered one record at a time, in bounded memory: what a streamed run keeps
/// per estimate table instead of its rows.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    scene: &'static Scene,
    n: usize,
    rows: usize,
    last: Option<StepRecord>,
    nis_sum: f64,
    nis_count: usize,
    squares: [f64; MAX_STATES],
    position_sum: f64,
    consistency: ConsistencyTally,
}

impl SummaryBuilder {
    /// For a table of `rows` rows of `output`'s scene.
    pub fn new(output: &RunOutput, rows: usize) -> Self {
        Self::for_table(output.scene, output.states(), output.receivers, rows)
    }

    /// For a table of `rows` rows of a scene with n states and m receivers.
    pub fn for_table(scene: &'static Scene, n: usize, m: usize, rows: usize) -> Self {
        Self {
            scene,
            n,
            rows,
            last: None,
            nis_sum: 0.0,
            nis_count: 0,
            squares: [0.0; MAX_STATES],
            position_sum: 0.0,
            consistency: ConsistencyTally::new(m, n, rows),
        }
    }

    /// Takes the next row's record.
    pub fn push(&mut self, r: &StepRecord) {
        let n = self.n;
        if let Some(v) = r.nis {
            self.nis_sum += v;
            self.nis_count += 1;
        }
        if let Some(truth) = &r.truth {
            for (i, s) in self.squares[..n].iter_mut().enumerate() {
                *s += state_error(self.scene, i, r.state[i], truth[i]).powi(2);
            }
            self.position_sum += position_error(self.scene, &r.state[..n], &truth[..n]);
        }
        self.consistency.push(r);
        self.last = Some(*r);
    }

    /// The summary; `runtime_s` is the whole run's wall time.
    pub fn finish(&self, output: &RunOutput, runtime_s: f64) -> Summary {
        let n = self.n;
        let scene = self.scene;
        let last = self.last;
        let final_state = last.map_or_else(Vec::new, |r| r.state[..n].to_vec());
        let nis_mean = if self.nis_count == 0 {
            0.0
        } else {
            self.nis_sum / self.nis_count as f64
        };
        let count = self.rows.max(1) as f64;
        let truth = last
            .and_then(|l| l.truth.map(|t| (l, t)))
            .map(|(last, final_truth)| TruthSummary {
                final_error: (0..n)
                    .map(|i| state_error(scene, i, last.state[i], final_truth[i]))
                    .collect(),
                rmse: self.squares[..n]
                    .iter()
                    .map(|s| (s / count).sqrt())
                    .collect(),
                position_error_final: position_error(scene, &last.state[..n], &final_truth[..n]),
                position_error_mean: self.position_sum / count,
            });
        let a_index = scene.object + 2;
        Summary {
            scene: scene.name(),
            names: output.state_names.to_vec(),
            steps: self.rows,
            final_sd: last.map_or_else(Vec::new, |r| r.sd[..n].to_vec()),
            position_sd_final: last.map(|r| crate::refine::center_sd(&r.center_covariance)),
            a_over_side: output
                .side
                .zip(last)
                .map(|(side, r)| r.state[a_index] / side),
            final_state,
            nis_mean,
            projections: output.projections,
            runtime_s,
            truth,
            consistency: self.consistency.finish(),
        }
    }
}

/// Accuracy against the truth columns.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthSummary {
    /// Final estimate minus truth, per state (angles wrapped).
    pub final_error: Vec<f64>,
    /// Root mean square error per state over all rows.
    pub rmse: Vec<f64>,
    /// Final object-centre error (m).
    pub position_error_final: f64,
    /// Mean object-centre error over all rows (m).
    pub position_error_mean: f64,
}

impl Summary {
    /// Summarises `records` of `output`; `runtime_s` is the whole run's wall time.
    pub fn of(output: &RunOutput, records: &[StepRecord], runtime_s: f64) -> Self {
        let mut builder = SummaryBuilder::new(output, records.len());
        for r in records {
            builder.push(r);
        }
        builder.finish(output, runtime_s)
    }

    /// Steps per second of wall time.
    pub fn steps_per_second(&self) -> f64 {
        if self.runtime_s > 0.0 {
            self.steps as f64 / self.runtime_s
        } else {
            0.0
        }
    }

    fn table(&self, values: &[f64]) -> Value {
        Value::Object(
            self.names
                .iter()
                .zip(values)
                .map(|(n, v)| (n.to_string(), json!(v)))
                .collect::<Map<_, _>>(),
        )
    }

    /// The JSON object of `summary.json`.
    pub fn to_json(&self) -> Value {
        let mut object = Map::new();
        object.insert("scene".into(), json!(self.scene));
        object.insert("steps".into(), json!(self.steps));
        object.insert("final".into(), self.table(&self.final_state));
        object.insert("final_sd".into(), self.table(&self.final_sd));
        if let Some(sd) = self.position_sd_final {
            object.insert("position_sd_final".into(), json!(sd));
        }
        object.insert("nis_mean".into(), json!(self.nis_mean));
        object.insert("projections".into(), json!(self.projections));
        object.insert("runtime_s".into(), json!(self.runtime_s));
        object.insert("steps_per_second".into(), json!(self.steps_per_second()));
        if let Some(ratio) = self.a_over_side {
            object.insert("a_over_side".into(), json!(ratio));
        }
        object.insert("consistency".into(), self.consistency.to_json());
        if let Some(truth) = &self.truth {
            object.insert("final_error".into(), self.table(&truth.final_error));
            object.insert("rmse".into(), self.table(&truth.rmse));
            object.insert(
                "position_error_final".into(),
                json!(truth.position_error_final),
            );
            object.insert(
                "position_error_mean".into(),
                json!(truth.position_error_mean),
            );
        }
        Value::Object(object)
    }
}

/// A run's summaries: the JSON of `summary.json`, its warnings, the filter's summary and that of
/// every other full-rate estimate table, computed once for every reader.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// The object of `summary.json`.
    pub json: Value,
    /// Consistency, ambiguity and refinement warnings, as printed on stderr.
    pub warnings: Vec<String>,
    /// The filter's summary (the top level of `summary.json`).
    pub filter: Summary,
    /// The other full-rate tables' summaries, by estimator.
    pub others: Vec<(Estimator, Summary)>,
}

impl RunSummary {
    /// The summary of another estimator's table, if it ran.
    pub fn of(&self, estimator: Estimator) -> Option<&Summary> {
        self.others
            .iter()
            .find(|(e, _)| *e == estimator)
            .map(|(_, s)| s)
    }
}

/// The whole `summary.json` of a run: the filter's summary at the top level, a block per other
/// full-rate estimator (`smoothed`, `refined`), the refinement's fit, the Cramér–Rao bound, the
/// bank's hypotheses and verdict, and every warning.
pub fn run_summary(output: &RunOutput, runtime_s: f64) -> RunSummary {
    let summaries = output
        .tables
        .iter()
        .filter(|t| t.estimator.dense())
        .map(|t| (t.estimator, Summary::of(output, &t.records, runtime_s)))
        .collect();
    run_summary_of(output, summaries)
}

/// [`run_summary`] from the summaries of the full-rate tables, the filter's first (as a streamed
/// run gathers them with [`SummaryBuilder`]s, its tables being display copies).
pub fn run_summary_of(output: &RunOutput, summaries: Vec<(Estimator, Summary)>) -> RunSummary {
    let n = output.states();
    let m = output.receivers;
    let mut summaries = summaries.into_iter();
    let filter = summaries
        .next()
        .map(|(_, s)| s)
        .expect("a run has the filter's table");
    let mut warnings = filter.consistency.warnings(Estimator::Filter, m, n);
    warnings.extend(undetermined_warning(
        output.scene,
        Estimator::Filter,
        &filter,
    ));
    let mut json = filter.to_json();
    let mut others = Vec::new();
    let Some(object) = json.as_object_mut() else {
        return RunSummary {
            json,
            warnings,
            filter,
            others,
        };
    };
    let states = |values: &[f64]| filter.table(values);
    for (estimator, summary) in summaries {
        warnings.extend(summary.consistency.warnings(estimator, m, n));
        warnings.extend(undetermined_warning(output.scene, estimator, &summary));
        let mut block = summary.to_json();
        if let (Some(block), Estimator::Refinement, Some(fit)) =
            (block.as_object_mut(), estimator, output.refinement.as_ref())
        {
            for key in [
                "scene",
                "steps",
                "projections",
                "runtime_s",
                "steps_per_second",
                "nis_mean",
            ] {
                block.remove(key);
            }
            block.insert("initial".into(), states(&fit.initial));
            block.insert("initial_sd".into(), states(&fit.initial_sd));
            block.insert("iterations".into(), json!(fit.iterations));
            block.insert("converged".into(), json!(fit.converged));
            block.insert("cost".into(), json!(fit.cost));
            block.insert(
                "residual_nis_mean".into(),
                json!(summary.consistency.nis_mean),
            );
        }
        object.insert(estimator.label(), block);
        others.push((estimator, summary));
    }
    if let Some(chi_index) = output.state_names.iter().position(|n| *n == "chi") {
        let chi = filter.final_state[chi_index];
        let correlation = output.contrast_correlation.unwrap_or(0.0);
        // γs = γ (1 + 2χ)/(1 − χ), from χ = (γs − γ)/(γs + 2γ).
        let conductivity = if chi >= 1.0 - 1e-9 {
            json!("inf")
        } else {
            json!(output.medium_conductivity * (1.0 + 2.0 * chi) / (1.0 - chi))
        };
        object.insert(
            "object".into(),
            json!({
                "chi": chi,
                "conductivity": conductivity,
                "kind": if chi < 0.0 { "insulating" } else { "conducting" },
                "a_chi_correlation": correlation,
            }),
        );
        if correlation.abs() > crate::run::SEPARATED_CORRELATION {
            warnings.push(format!(
                "the record cannot separate chi from a: their final correlation is {correlation:.3}, so only chi·a³ is determined; a closer pass, or multipole_order > 1 with the object near the probe, separates them"
            ));
        }
    }
    object.insert("missing_rows".into(), json!(output.missing.rows));
    object.insert("partial_rows".into(), json!(output.missing.partial_rows));
    object.insert("missing_cells".into(), json!(output.missing.cells));
    if let Some(crlb) = &output.crlb {
        object.insert(
            "crlb".into(),
            json!({ "position": crlb.position, "states": states(&crlb.states), "at": crlb.at }),
        );
    }
    match &output.search {
        None => {
            object.insert("search".into(), json!("off"));
            object.insert("ambiguous".into(), json!(false));
        }
        Some(search) => {
            object.insert("search".into(), json!("bank"));
            let hypotheses: Vec<Value> = search
                .hypotheses
                .iter()
                .map(|h| {
                    let mut entry = Map::new();
                    entry.insert("origin".into(), json!(h.origin.name()));
                    entry.insert("initial".into(), states(&h.initial));
                    entry.insert("final".into(), states(&h.final_state));
                    entry.insert("log_likelihood".into(), json!(h.log_likelihood));
                    entry.insert("nis_mean".into(), json!(h.nis_mean));
                    if let Some(t) = h.pruned_at {
                        entry.insert("pruned_at".into(), json!(t));
                    }
                    if let Some(failure) = &h.failure {
                        entry.insert("failure".into(), json!(failure));
                    }
                    if let Some(screened) = h.screened {
                        let mut reason = Map::new();
                        reason.insert("reason".into(), json!(screened.name()));
                        match screened {
                            Screened::Behind(deficit) => {
                                reason.insert("deficit".into(), json!(deficit));
                            }
                            Screened::Explained { chi2, cells } => {
                                reason.insert("chi2".into(), json!(chi2));
                                reason.insert("cells".into(), json!(cells));
                            }
                            Screened::NoFit => {}
                        }
                        entry.insert("screened".into(), Value::Object(reason));
                    }
                    Value::Object(entry)
                })
                .collect();
            object.insert("hypotheses".into(), Value::Array(hypotheses));
            object.insert("filter_start".into(), json!(search.filter_start.name()));
            object.insert("ambiguous".into(), json!(search.ambiguous));
            if let Some((index, distance, deficit)) = search.runner_up {
                object.insert(
                    "runner_up".into(),
                    json!({ "index": index, "distance": distance, "log_likelihood_deficit": deficit }),
                );
            }
            if let Some(reason) = ambiguity_reason(output) {
                warnings.push(reason);
            }
        }
    }
    if let Some(failure) = &output.refinement_failure {
        warnings.push(format!(
            "{failure}; the filter's outputs are written without it"
        ));
    }
    if !warnings.is_empty() {
        object.insert("warnings".into(), json!(warnings));
    }
    RunSummary {
        json,
        warnings,
        filter,
        others,
    }
}

/// The warning for an estimate table whose final object centre is uncertain by more than the
/// object's own radius, σ_c = `position_sd_final` > a: the record does not place the object
/// (a sphere too small or too far from the path to be seen above the noise), whatever the
/// estimate says.
pub fn undetermined_warning(
    scene: &Scene,
    estimator: Estimator,
    summary: &Summary,
) -> Option<String> {
    let sd = summary.position_sd_final?;
    let radius = *summary.final_state.get(scene.object + 2)?;
    (sd > radius).then(|| {
        format!(
            "{}: the record does not place the object: its final centre is uncertain by σ = {:.1} mm (position_sd_final), more than its radius a = {:.1} mm, so the estimate is not established; a pass closer to the object, or a longer one, determines it",
            estimator.label(),
            sd * 1e3,
            radius * 1e3
        )
    })
}

/// Why the result is ambiguous, in words, if it is.
pub fn ambiguity_reason(output: &RunOutput) -> Option<String> {
    let search = output.search.as_ref()?;
    let (index, distance, deficit) = search.runner_up?;
    search.ambiguous.then(|| {
        let other = &search.hypotheses[index];
        // A mirror image about the probe's axis: the same distance, the opposite bearing.
        let o = output.scene.object;
        let best = &search.hypotheses[0].final_state;
        let mirrored = (best[o] - other.final_state[o]).abs() < 1e-2
            && crate::model::wrap_angle(best[o + 1] + other.final_state[o + 1]).abs() < 0.05;
        format!(
            "ambiguous: hypothesis {} (from the {} start) lies {:.1} mm from the best and within {:.2} nats of it (a likelihood ratio of {:.1}, below 20): the record cannot tell them apart{}{}",
            index + 1,
            other.origin.name(),
            distance * 1e3,
            deficit.abs(),
            deficit.abs().exp(),
            if deficit < 0.0 {
                "; the first estimate decided which comes first"
            } else {
                ""
            },
            if mirrored {
                "; a mirror image about the probe's axis, which a symmetric probe cannot resolve (lateral electrodes or walls would)"
            } else {
                ""
            }
        )
    })
}
