//! `summary.json` (SPEC §5): `scene`, `steps`, `final`, `final_sd`, `nis_mean`, `projections`,
//! `runtime_s`, `steps_per_second`, and with truth `final_error`, `rmse`,
//! `position_error_final`, `position_error_mean`; a cube adds `a_over_side`.

use super::drawing::chi_square_95;
use crate::run::{Estimator, RunOutput, StepRecord, position_error, state_error};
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
        let nis_bounds: Vec<(f64, f64)> = (0..=m).map(|dof| chi_square_95(dof.max(1))).collect();
        let (nees_lo, nees_hi) = chi_square_95(n);
        // (value, lower, upper) triples → (mean, fraction outside).
        let stats = |values: Vec<(f64, f64, f64)>| {
            if values.is_empty() {
                return None;
            }
            let count = values.len() as f64;
            let outside = values.iter().filter(|(v, lo, hi)| v < lo || v > hi).count() as f64;
            Some((
                values.iter().map(|v| v.0).sum::<f64>() / count,
                outside / count,
            ))
        };
        let nis_of = |rows: &[StepRecord]| {
            stats(
                rows.iter()
                    .filter_map(|r| {
                        let (lo, hi) = nis_bounds[(r.present as usize).min(m)];
                        r.nis.map(|v| (v, lo, hi))
                    })
                    .collect(),
            )
        };
        let nees_of = |rows: &[StepRecord]| {
            stats(
                rows.iter()
                    .filter_map(|r| r.nees.map(|v| (v, nees_lo, nees_hi)))
                    .collect(),
            )
        };
        let settled = &records[records.len() / 2..];
        let (nis, nees) = (nis_of(records), nees_of(records));
        let (settled_nis, settled_nees) = (nis_of(settled), nees_of(settled));
        Self {
            nis_mean: nis.map_or(0.0, |v| v.0),
            nis_outside95: nis.map_or(0.0, |v| v.1),
            nees_mean: nees.map(|v| v.0),
            nees_outside95: nees.map(|v| v.1),
            settled_nis_mean: settled_nis.map_or(0.0, |v| v.0),
            settled_nis_outside95: settled_nis.map_or(0.0, |v| v.1),
            settled_nees_mean: settled_nees.map(|v| v.0),
        }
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
        let n = output.states();
        let last = records.last().copied();
        let final_state = last.map_or_else(Vec::new, |r| r.state[..n].to_vec());
        let nis: Vec<f64> = records.iter().filter_map(|r| r.nis).collect();
        let nis_mean = if nis.is_empty() {
            0.0
        } else {
            nis.iter().sum::<f64>() / nis.len() as f64
        };
        let truth = last.and_then(|l| l.truth).map(|final_truth| {
            let mut squares = vec![0.0; n];
            let mut position_sum = 0.0;
            for r in records {
                let Some(truth) = &r.truth else { continue };
                for (i, s) in squares.iter_mut().enumerate() {
                    *s += state_error(output.scene, i, r.state[i], truth[i]).powi(2);
                }
                position_sum += position_error(output.scene, &r.state[..n], &truth[..n]);
            }
            let count = records.len().max(1) as f64;
            let last = last.expect("records is not empty");
            TruthSummary {
                final_error: (0..n)
                    .map(|i| state_error(output.scene, i, last.state[i], final_truth[i]))
                    .collect(),
                rmse: squares.iter().map(|s| (s / count).sqrt()).collect(),
                position_error_final: position_error(
                    output.scene,
                    &last.state[..n],
                    &final_truth[..n],
                ),
                position_error_mean: position_sum / count,
            }
        });
        let a_index = output.scene.object + 2;
        Self {
            scene: output.scene.name(),
            names: output.state_names.to_vec(),
            steps: records.len(),
            final_sd: last.map_or_else(Vec::new, |r| r.sd[..n].to_vec()),
            a_over_side: output
                .side
                .zip(last)
                .map(|(side, r)| r.state[a_index] / side),
            final_state,
            nis_mean,
            projections: output.projections,
            runtime_s,
            truth,
            consistency: Consistency::of(records, output.receivers, n),
        }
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
    let n = output.states();
    let m = output.receivers;
    let filter = Summary::of(output, &output.filter().records, runtime_s);
    let mut warnings = filter.consistency.warnings(Estimator::Filter, m, n);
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
    for table in output.tables.iter().skip(1).filter(|t| t.estimator.dense()) {
        let summary = Summary::of(output, &table.records, runtime_s);
        warnings.extend(summary.consistency.warnings(table.estimator, m, n));
        let mut block = summary.to_json();
        if let (Some(block), Estimator::Refinement, Some(fit)) = (
            block.as_object_mut(),
            table.estimator,
            output.refinement.as_ref(),
        ) {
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
        object.insert(table.estimator.label(), block);
        others.push((table.estimator, summary));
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
        if correlation.abs() > 0.95 {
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
                    Value::Object(entry)
                })
                .collect();
            object.insert("hypotheses".into(), Value::Array(hypotheses));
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
