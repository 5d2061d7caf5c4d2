//! `elocate sweep`: the cartesian product of `--vary` axes × seeds × CSVs, run in parallel with
//! rayon, one table row per run in a fixed order that does not depend on `--jobs`. `--shard K/N`
//! keeps the runs whose index i satisfies i mod N = K − 1, so N shard tables together hold every
//! row of the full table (the `run` column gives each row's place).

use crate::error::{Error, InputError, Location};
use crate::output::Summary;
use crate::pipeline::load_experiment;
use crate::provenance::{ELOCATE_VERSION, file_sha256};
use crate::run::{RunOptions, run};
use crate::scenario::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One varied key and its values (as override texts).
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted key.
    pub key: String,
    /// Values.
    pub values: Vec<String>,
}

/// Parses `KEY=V1,V2,…` or `KEY=START:STOP:COUNT` (COUNT values, ends included; the command
/// line's value parser of `--vary`).
pub fn parse_axis(arg: &str) -> Result<Axis, String> {
    let (key, values) = arg
        .split_once('=')
        .ok_or("expected KEY=V1,V2,… or KEY=START:STOP:COUNT")?;
    let key = key.trim().to_string();
    if key.is_empty() {
        return Err("empty key".into());
    }
    let parts: Vec<&str> = values.split(':').collect();
    let values = if parts.len() == 3 {
        let number = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
        let (Some(start), Some(stop)) = (number(parts[0]), number(parts[1])) else {
            return Err("START and STOP must be numbers".into());
        };
        let count: usize = parts[2]
            .trim()
            .parse()
            .map_err(|_| "COUNT must be a whole number")?;
        if count == 0 {
            return Err("COUNT must be at least 1".into());
        }
        range_values(start, stop, count)
    } else {
        values
            .split(',')
            .map(|v| v.trim().to_string())
            .collect::<Vec<_>>()
    };
    if values.iter().any(String::is_empty) {
        return Err("empty value".into());
    }
    Ok(Axis { key, values })
}

/// The COUNT values of START:STOP:COUNT, start + i·step with the last exactly STOP, each written
/// as a person would: rounded to 12 significant digits and printed in the shortest form that
/// reads back as that (0.35:0.6:6 gives 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, not 0.39999999999999997).
pub fn range_values(start: f64, stop: f64, count: usize) -> Vec<String> {
    let step = if count > 1 {
        (stop - start) / (count - 1) as f64
    } else {
        0.0
    };
    (0..count)
        .map(|i| {
            let v = if i + 1 == count && count > 1 {
                stop
            } else {
                start + i as f64 * step
            };
            let rounded: f64 = format!("{v:.11e}").parse().unwrap_or(v);
            // Adding 0.0 turns −0 (e.g. −1 + 1·1) into 0.
            format!("{}", rounded + 0.0)
        })
        .collect()
}

/// Seeds `A..B`, both included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedRange {
    /// A.
    pub first: u64,
    /// B ≥ A.
    pub last: u64,
}

impl SeedRange {
    /// The seeds, in order.
    pub fn seeds(self) -> std::ops::RangeInclusive<u64> {
        self.first..=self.last
    }
}

impl std::str::FromStr for SeedRange {
    type Err = String;

    /// Parses `A..B` (the command line's value parser of `--seeds`).
    fn from_str(arg: &str) -> Result<Self, String> {
        let bad = || "expected A..B with whole numbers A ≤ B (both included)".to_string();
        let (a, b) = arg.split_once("..").ok_or_else(bad)?;
        let (first, last): (u64, u64) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if first > last {
            return Err(bad());
        }
        Ok(Self { first, last })
    }
}

/// The K-th of N interleaved slices of a sweep, 1 ≤ K ≤ N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K (1-based).
    pub k: usize,
    /// N.
    pub n: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// Parses `K/N` (the command line's value parser of `--shard`).
    fn from_str(arg: &str) -> Result<Self, String> {
        let bad = || "expected K/N with 1 ≤ K ≤ N".to_string();
        let (k, n) = arg.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || k > n {
            return Err(bad());
        }
        Ok(Self { k, n })
    }
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// Index in the full sweep.
    pub index: usize,
    /// One value per axis.
    pub values: Vec<String>,
    /// Seed, when simulating.
    pub seed: Option<u64>,
    /// CSV, when given.
    pub data: Option<PathBuf>,
}

/// A planned sweep.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Fixed overrides.
    pub overrides: Vec<String>,
    /// The axes.
    pub axes: Vec<Axis>,
    /// The runs of this shard, in order.
    pub variants: Vec<Variant>,
    /// Whether the runs simulate their records.
    pub seeded: bool,
    /// Whether each run also refines the static world (`--refine`).
    pub refine: bool,
}

impl SweepPlan {
    /// Plans a sweep; the scenario is validated once here so that bad input fails before any run.
    pub fn new(
        scenario: &Path,
        axes: &[Axis],
        seeds: Option<SeedRange>,
        data: &[PathBuf],
        overrides: &[String],
        shard: Option<Shard>,
    ) -> Result<Self, InputError> {
        let base = Scenario::load(scenario, overrides)?;
        let axes = axes.to_vec();
        if seeds.is_some() && !data.is_empty() {
            return Err(InputError::at(
                Location::Argument("--seeds".into()),
                "--seeds simulates its records; it cannot be combined with --data",
            ));
        }
        if seeds.is_some() && (base.simulate.is_none() || base.truth.is_none()) {
            return Err(InputError::at(
                Location::WholeFile(scenario.to_path_buf()),
                "--seeds needs [simulate] and [truth] in the scenario",
            ));
        }
        let seed_list: Vec<Option<u64>> =
            seeds.map_or(vec![None], |s| s.seeds().map(Some).collect());
        let data_list: Vec<Option<PathBuf>> = if data.is_empty() {
            vec![None]
        } else {
            data.iter().cloned().map(Some).collect()
        };
        let mut combinations: Vec<Vec<String>> = vec![Vec::new()];
        for axis in &axes {
            combinations = combinations
                .into_iter()
                .flat_map(|prefix| {
                    axis.values
                        .iter()
                        .map(move |v| [prefix.clone(), vec![v.clone()]].concat())
                })
                .collect();
        }
        let mut variants = Vec::new();
        for values in &combinations {
            for seed in &seed_list {
                for data in &data_list {
                    let index = variants.len();
                    variants.push(Variant {
                        index,
                        values: values.clone(),
                        seed: *seed,
                        data: data.clone(),
                    });
                }
            }
        }
        if let Some(Shard { k, n }) = shard {
            variants.retain(|v| v.index % n == k - 1);
        }
        Ok(Self {
            scenario: scenario.to_path_buf(),
            overrides: overrides.to_vec(),
            axes,
            variants,
            seeded: seeds.is_some(),
            refine: false,
        })
    }
}

/// One row of the sweep table. Serialized, its fields give the table's columns in order:
/// `run`, one per axis, `seed`, `data`, `final_<state>`…, `final_sd_<state>`…, `nis_mean`,
/// `projections`, `runtime_s`, `ambiguous`, `hypotheses`, `position_sd_final`, (cube)
/// `a_over_side`, (truth) `position_error_final`,
/// `position_error_mean`, `rmse_<state>`…, then `elocate_version`, `scenario_sha256`,
/// `data_sha256` and `error`. A failed run's figures are empty cells.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRow {
    /// Index in the full sweep.
    pub run: usize,
    /// One value per axis.
    pub values: Vec<String>,
    /// Seed, when simulating.
    pub seed: Option<u64>,
    /// The CSV, when not simulating.
    pub data: Option<String>,
    /// Final estimate per state.
    pub final_state: Vec<Option<f64>>,
    /// Final standard deviation per state.
    pub final_sd: Vec<Option<f64>>,
    /// Mean NIS.
    pub nis_mean: Option<f64>,
    /// Projections onto the domain.
    pub projections: Option<u64>,
    /// Seconds of the run.
    pub runtime_s: Option<f64>,
    /// Whether the bank found the result ambiguous (false with `search = "off"`).
    pub ambiguous: Option<bool>,
    /// Hypotheses the bank ran (0 with `search = "off"`).
    pub hypotheses: Option<usize>,
    /// The final object centre's σ (m), as in `summary.json`.
    pub position_sd_final: Option<f64>,
    /// Final a / side: the column exists (outer `Some`) for a cube only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub a_over_side: Option<Option<f64>>,
    /// The truth figures: the columns exist (`Some`) when any run had truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthCells>,
    /// The refinement's columns, with `--refine`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined: Option<RefinedCells>,
    /// Version of elocate.
    pub elocate_version: &'static str,
    /// SHA-256 of the scenario file.
    pub scenario_sha256: String,
    /// SHA-256 of the CSV; empty for a simulated record.
    pub data_sha256: Option<String>,
    /// Why the run failed; empty if it did not.
    pub error: String,
}

/// The truth columns of a [`SweepRow`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthCells {
    /// Final centre error (m).
    pub position_error_final: Option<f64>,
    /// Mean centre error (m).
    pub position_error_mean: Option<f64>,
    /// RMSE per state.
    pub rmse: Vec<Option<f64>>,
}

/// The refinement's columns of a [`SweepRow`]: the refined last-row state, the Cramér–Rao bound
/// on the last centre and, with truth, the refined final centre error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefinedCells {
    /// Refined final estimate per state.
    pub final_state: Vec<Option<f64>>,
    /// The bound on the final centre (m).
    pub crlb_position: Option<f64>,
    /// The refined final centre error (m): the column exists when any run had truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_error_final: Option<Option<f64>>,
}

/// What one run of a sweep reports.
struct Outcome {
    summary: Summary,
    ambiguous: bool,
    hypotheses: usize,
    refined: Option<(Summary, f64)>,
}

/// The result table of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepTable {
    /// Header.
    pub columns: Vec<String>,
    /// Rows, in variant order.
    pub rows: Vec<SweepRow>,
    failures: usize,
}

impl SweepTable {
    /// Runs that failed.
    pub fn failures(&self) -> usize {
        self.failures
    }

    /// The table as CSV text: the header, then each row serialized.
    pub fn to_csv(&self) -> Result<String, Error> {
        let failed = |e: csv::Error| Error::Output(format!("sweep table: {e}"));
        let mut writer = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(Vec::new());
        writer.write_record(&self.columns).map_err(failed)?;
        for row in &self.rows {
            writer.serialize(row).map_err(failed)?;
        }
        let bytes = writer
            .into_inner()
            .map_err(|e| Error::Output(format!("sweep table: {e}")))?;
        String::from_utf8(bytes).map_err(|e| Error::Output(format!("sweep table: {e}")))
    }
}

fn run_variant(plan: &SweepPlan, variant: &Variant) -> Result<Outcome, Error> {
    let started = Instant::now();
    let mut overrides = plan.overrides.clone();
    overrides.extend(
        plan.axes
            .iter()
            .zip(&variant.values)
            .map(|(a, v)| format!("{}={v}", a.key)),
    );
    let scenario = Scenario::load(&plan.scenario, &overrides)?;
    let experiment = match variant.seed {
        Some(seed) => crate::simulate::simulate(&scenario, Some(seed))?,
        None => load_experiment(&scenario, variant.data.as_deref())?,
    };
    let options = RunOptions {
        refine: plan.refine,
        ..RunOptions::default()
    };
    let output = run(&scenario, &experiment, options)?;
    let runtime = started.elapsed().as_secs_f64();
    let refined = output
        .table(crate::run::Estimator::Refinement)
        .zip(output.crlb.as_ref())
        .map(|(table, crlb)| (Summary::of(&output, &table.records, runtime), crlb.position));
    Ok(Outcome {
        summary: Summary::of(&output, &output.filter().records, runtime),
        ambiguous: output.search.as_ref().is_some_and(|s| s.ambiguous),
        hypotheses: output.search.as_ref().map_or(0, |s| s.hypotheses.len()),
        refined,
    })
}

/// The header of a sweep table (see [`SweepRow`]).
fn columns(
    axes: &[Axis],
    names: &[&str],
    cube: bool,
    with_truth: bool,
    refine: bool,
) -> Vec<String> {
    let mut columns = vec!["run".to_string()];
    columns.extend(axes.iter().map(|a| a.key.clone()));
    columns.extend(["seed".to_string(), "data".to_string()]);
    columns.extend(names.iter().map(|n| format!("final_{n}")));
    columns.extend(names.iter().map(|n| format!("final_sd_{n}")));
    columns.extend(
        [
            "nis_mean",
            "projections",
            "runtime_s",
            "ambiguous",
            "hypotheses",
            "position_sd_final",
        ]
        .map(String::from),
    );
    if cube {
        columns.push("a_over_side".into());
    }
    if with_truth {
        columns.extend(["position_error_final", "position_error_mean"].map(String::from));
        columns.extend(names.iter().map(|n| format!("rmse_{n}")));
    }
    if refine {
        columns.extend(names.iter().map(|n| format!("refined_final_{n}")));
        columns.push("crlb_position".into());
        if with_truth {
            columns.push("refined_position_error_final".into());
        }
    }
    columns
        .extend(["elocate_version", "scenario_sha256", "data_sha256", "error"].map(String::from));
    columns
}

/// Runs the plan on the current rayon pool; `progress` shows a bar on stderr.
pub fn execute(plan: &SweepPlan, progress: bool) -> SweepTable {
    let bar = if progress {
        ProgressBar::new(plan.variants.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    if let Ok(style) =
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, ETA {eta}")
    {
        bar.set_style(style);
    }
    let results: Vec<Result<Outcome, Error>> = plan
        .variants
        .par_iter()
        .map(|v| {
            let r = run_variant(plan, v);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();

    let base = Scenario::load(&plan.scenario, &plan.overrides).ok();
    let names: Vec<&str> = base
        .as_ref()
        .map_or(Vec::new(), |s| s.state_names().to_vec());
    let with_truth = results
        .iter()
        .any(|r| r.as_ref().is_ok_and(|o| o.summary.truth.is_some()));
    let cube = base.as_ref().is_some_and(|s| s.side.is_some());
    let scenario_sha256 = file_sha256(&plan.scenario).unwrap_or_default();
    // Each CSV is hashed once, however many variants run on it.
    let mut digests: HashMap<PathBuf, Option<String>> = HashMap::new();

    let mut failures = 0;
    let rows = plan
        .variants
        .iter()
        .zip(results)
        .map(|(variant, result)| {
            let data = variant.data.clone().or_else(|| {
                if plan.seeded {
                    None
                } else {
                    base.as_ref().and_then(|b| b.data.clone())
                }
            });
            let data_sha256 = data.as_ref().and_then(|d| {
                digests
                    .entry(d.clone())
                    .or_insert_with(|| file_sha256(d).ok())
                    .clone()
            });
            let mut row = SweepRow {
                run: variant.index,
                values: variant.values.clone(),
                seed: variant.seed,
                data: data.map(|d| d.display().to_string()),
                final_state: vec![None; names.len()],
                final_sd: vec![None; names.len()],
                nis_mean: None,
                projections: None,
                runtime_s: None,
                ambiguous: None,
                hypotheses: None,
                position_sd_final: None,
                a_over_side: cube.then_some(None),
                truth: with_truth.then(|| TruthCells {
                    position_error_final: None,
                    position_error_mean: None,
                    rmse: vec![None; names.len()],
                }),
                refined: plan.refine.then(|| RefinedCells {
                    final_state: vec![None; names.len()],
                    crlb_position: None,
                    position_error_final: with_truth.then_some(None),
                }),
                elocate_version: ELOCATE_VERSION,
                scenario_sha256: scenario_sha256.clone(),
                data_sha256,
                error: String::new(),
            };
            match result {
                Ok(outcome) => {
                    let s = &outcome.summary;
                    row.ambiguous = Some(outcome.ambiguous);
                    row.hypotheses = Some(outcome.hypotheses);
                    if let (Some(cells), Some((refined, bound))) =
                        (row.refined.as_mut(), &outcome.refined)
                    {
                        cells.final_state = refined.final_state.iter().copied().map(Some).collect();
                        cells.crlb_position = Some(*bound);
                        if let Some(error) = cells.position_error_final.as_mut() {
                            *error = refined.truth.as_ref().map(|t| t.position_error_final);
                        }
                    }
                    row.final_state = s.final_state.iter().copied().map(Some).collect();
                    row.final_sd = s.final_sd.iter().copied().map(Some).collect();
                    row.nis_mean = Some(s.nis_mean);
                    row.projections = Some(s.projections);
                    row.runtime_s = Some(s.runtime_s);
                    row.position_sd_final = s.position_sd_final;
                    if cube {
                        row.a_over_side = Some(s.a_over_side);
                    }
                    if let (Some(cells), Some(t)) = (row.truth.as_mut(), &s.truth) {
                        cells.position_error_final = Some(t.position_error_final);
                        cells.position_error_mean = Some(t.position_error_mean);
                        cells.rmse = t.rmse.iter().copied().map(Some).collect();
                    }
                }
                Err(e) => {
                    failures += 1;
                    row.error = e.to_string();
                }
            }
            row
        })
        .collect();
    SweepTable {
        columns: columns(&plan.axes, &names, cube, with_truth, plan.refine),
        rows,
        failures,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_read_as_a_person_wrote_them() {
        let axis = parse_axis("filter.initial.d=0.35:0.6:6").unwrap();
        assert_eq!(axis.key, "filter.initial.d");
        assert_eq!(axis.values, ["0.35", "0.4", "0.45", "0.5", "0.55", "0.6"]);
        assert_eq!(range_values(-1.0, 1.0, 3), ["-1", "0", "1"]);
        assert_eq!(range_values(0.1, 0.3, 3), ["0.1", "0.2", "0.3"]);
        assert_eq!(
            range_values(1e-7, 3e-7, 3),
            ["0.0000001", "0.0000002", "0.0000003"]
        );
        assert_eq!(range_values(2.5, 9.0, 1), ["2.5"]);
        assert_eq!(
            parse_axis("filter.alpha=0.5, 1").unwrap().values,
            ["0.5", "1"]
        );
    }

    #[test]
    fn bad_arguments_say_what_was_expected() {
        assert!(
            parse_axis("filter.alpha")
                .unwrap_err()
                .contains("KEY=V1,V2")
        );
        assert!(parse_axis("x=1:2:zero").unwrap_err().contains("COUNT"));
        assert!(parse_axis("x=1:2:0").unwrap_err().contains("at least 1"));
        assert!(parse_axis("=1,2").unwrap_err().contains("empty key"));
        assert!(parse_axis("x=1,,2").unwrap_err().contains("empty value"));
        assert!("5..1".parse::<SeedRange>().is_err());
        assert_eq!(
            "1..3"
                .parse::<SeedRange>()
                .unwrap()
                .seeds()
                .collect::<Vec<_>>(),
            [1, 2, 3]
        );
        assert!("3/2".parse::<Shard>().is_err());
        assert!("0/2".parse::<Shard>().is_err());
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { k: 2, n: 4 }));
    }

    #[test]
    fn serialized_rows_match_the_header() {
        let axes = [parse_axis("filter.alpha=1").unwrap()];
        let names = ["d", "theta", "a"];
        let row = SweepRow {
            run: 0,
            values: vec!["1".into()],
            seed: None,
            data: Some("x.csv".into()),
            final_state: vec![Some(0.25), None, Some(0.03)],
            final_sd: vec![None; 3],
            nis_mean: Some(1.5),
            projections: Some(2),
            runtime_s: None,
            ambiguous: Some(true),
            hypotheses: Some(8),
            position_sd_final: Some(0.0125),
            a_over_side: Some(None),
            truth: Some(TruthCells {
                position_error_final: None,
                position_error_mean: Some(1e-3),
                rmse: vec![None; 3],
            }),
            refined: Some(RefinedCells {
                final_state: vec![Some(0.2), None, None],
                crlb_position: Some(3e-5),
                position_error_final: Some(None),
            }),
            elocate_version: ELOCATE_VERSION,
            scenario_sha256: "ab".into(),
            data_sha256: None,
            error: "failed, badly".into(),
        };
        let table = SweepTable {
            columns: columns(&axes, &names, true, true, true),
            rows: vec![row],
            failures: 1,
        };
        let text = table.to_csv().unwrap();
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().unwrap().clone();
        let record = reader.records().next().unwrap().unwrap();
        assert_eq!(header.len(), record.len(), "{text}");
        let cell = |name: &str| &record[header.iter().position(|h| h == name).unwrap()];
        assert_eq!(cell("filter.alpha"), "1");
        assert_eq!(cell("final_d"), "0.25");
        assert_eq!(cell("final_theta"), "");
        assert_eq!(cell("projections"), "2");
        assert_eq!(cell("a_over_side"), "");
        assert_eq!(cell("ambiguous"), "true");
        assert_eq!(cell("hypotheses"), "8");
        assert_eq!(cell("position_sd_final"), "0.0125");
        assert_eq!(cell("refined_final_d"), "0.2");
        assert_eq!(cell("crlb_position"), "0.00003");
        assert_eq!(cell("refined_position_error_final"), "");
        assert_eq!(cell("position_error_mean"), "0.001");
        assert_eq!(cell("elocate_version"), ELOCATE_VERSION);
        assert_eq!(cell("data_sha256"), "");
        assert_eq!(cell("error"), "failed, badly");
        assert_eq!(header.iter().next_back(), Some("error"));
    }
}
