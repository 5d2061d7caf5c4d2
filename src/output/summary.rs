//! `summary.json` (SPEC §5): `scene`, `steps`, `final`, `final_sd`, `nis_mean`, `projections`,
//! `runtime_s`, `steps_per_second`, and with truth `final_error`, `rmse`,
//! `position_error_final`, `position_error_mean`; a cube adds `a_over_side`.

use crate::run::{RunOutput, StepRecord, position_error, state_error};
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
        let a_index = output.scene.sphere_offset() + 2;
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
