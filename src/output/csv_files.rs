//! CSV sinks: `estimates.csv` (SPEC §5: `t`, each state, `sd_<state>`, `pred_i1 … pred_im`,
//! `nis`, and with truth `err_<state>` and `position_error`) and the simulator's input CSV
//! (`t, v, omega, i1 … im, true_<state>`). Numbers are written in Rust's shortest round-trip form;
//! a missing NIS is an empty cell, never NaN.

use crate::experiment::Experiment;
use crate::run::{StepRecord, position_error, state_error};
use crate::scene::SceneKind;
use std::fmt::Write;

fn header(line: &mut String, names: impl Iterator<Item = String>) {
    let names: Vec<String> = names.collect();
    line.push_str(&names.join(","));
    line.push('\n');
}

/// The text of `estimates.csv` for the records of a run.
pub fn estimates_csv(
    scene: SceneKind,
    names: &[&str],
    receivers: usize,
    records: &[StepRecord],
) -> String {
    let n = names.len();
    let with_truth = records.first().is_some_and(|r| r.truth.is_some());
    let mut out = String::with_capacity(records.len() * (n * 3 + receivers + 4) * 22);
    let mut columns: Vec<String> = vec!["t".into()];
    columns.extend(names.iter().map(|s| s.to_string()));
    columns.extend(names.iter().map(|s| format!("sd_{s}")));
    columns.extend((1..=receivers).map(|k| format!("pred_i{k}")));
    columns.push("nis".into());
    if with_truth {
        columns.extend(names.iter().map(|s| format!("err_{s}")));
        columns.push("position_error".into());
    }
    header(&mut out, columns.into_iter());
    for r in records {
        let _ = write!(out, "{}", r.t);
        for v in r.state[..n]
            .iter()
            .chain(&r.sd[..n])
            .chain(&r.predicted[..receivers])
        {
            let _ = write!(out, ",{v}");
        }
        out.push(',');
        if let Some(nis) = r.nis {
            let _ = write!(out, "{nis}");
        }
        if let Some(truth) = &r.truth {
            for i in 0..n {
                let _ = write!(out, ",{}", state_error(scene, i, r.state[i], truth[i]));
            }
            let _ = write!(
                out,
                ",{}",
                position_error(scene, &r.state[..n], &truth[..n])
            );
        }
        out.push('\n');
    }
    out
}

/// The text of an input CSV for an experiment, with its truth columns.
pub fn experiment_csv(experiment: &Experiment, names: &[&str]) -> String {
    let m = experiment.receivers;
    let mut out = String::with_capacity(experiment.rows() * (m + names.len() + 3) * 22);
    let mut columns: Vec<String> = vec!["t".into(), "v".into(), "omega".into()];
    columns.extend((1..=m).map(|k| format!("i{k}")));
    if experiment.truth.is_some() {
        columns.extend(names.iter().map(|s| format!("true_{s}")));
    }
    header(&mut out, columns.into_iter());
    for k in 0..experiment.rows() {
        let _ = write!(
            out,
            "{},{},{}",
            experiment.t[k], experiment.v[k], experiment.omega[k]
        );
        match experiment.currents(k) {
            Some(currents) => currents.iter().for_each(|i| {
                let _ = write!(out, ",{i}");
            }),
            None => (0..m).for_each(|_| out.push(',')),
        }
        if let Some(truth) = experiment.truth(k) {
            for v in truth {
                let _ = write!(out, ",{v}");
            }
        }
        out.push('\n');
    }
    out
}
