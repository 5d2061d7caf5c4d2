//! `elocate sweep`: the cartesian product of `--vary` axes × seeds × CSVs, run in parallel with
//! rayon, one table row per run in a fixed order that does not depend on `--jobs`. `--shard K/N`
//! keeps the runs whose index i satisfies i mod N = K − 1, so N shard tables together hold every
//! row of the full table (the `run` column gives each row's place).

use crate::error::{Error, InputError, Location};
use crate::output::Summary;
use crate::pipeline::load_experiment;
use crate::run::{RunOptions, run};
use crate::scenario::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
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

/// Parses `KEY=V1,V2,…` or `KEY=START:STOP:COUNT` (COUNT values, ends included).
pub fn parse_axis(arg: &str) -> Result<Axis, InputError> {
    let bad = |m: &str| InputError::at(Location::Argument(format!("--vary {arg}")), m.to_string());
    let (key, values) = arg
        .split_once('=')
        .ok_or_else(|| bad("expected KEY=V1,V2,… or KEY=START:STOP:COUNT"))?;
    let key = key.trim().to_string();
    if key.is_empty() {
        return Err(bad("empty key"));
    }
    let parts: Vec<&str> = values.split(':').collect();
    let values = if parts.len() == 3 {
        let number = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
        let (Some(start), Some(stop)) = (number(parts[0]), number(parts[1])) else {
            return Err(bad("START and STOP must be numbers"));
        };
        let count: usize = parts[2]
            .trim()
            .parse()
            .map_err(|_| bad("COUNT must be a whole number"))?;
        if count == 0 {
            return Err(bad("COUNT must be at least 1"));
        }
        (0..count)
            .map(|i| {
                let v = if count == 1 {
                    start
                } else {
                    start + (stop - start) * i as f64 / (count - 1) as f64
                };
                format!("{v}")
            })
            .collect()
    } else {
        values
            .split(',')
            .map(|v| v.trim().to_string())
            .collect::<Vec<_>>()
    };
    if values.iter().any(String::is_empty) {
        return Err(bad("empty value"));
    }
    Ok(Axis { key, values })
}

/// Parses `A..B` (inclusive).
pub fn parse_seeds(arg: &str) -> Result<Vec<u64>, InputError> {
    let bad = || {
        InputError::at(
            Location::Argument(format!("--seeds {arg}")),
            "expected A..B with whole numbers A ≤ B (both included)",
        )
    };
    let (a, b) = arg.split_once("..").ok_or_else(bad)?;
    let (a, b): (u64, u64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if a > b {
        return Err(bad());
    }
    Ok((a..=b).collect())
}

/// Parses `K/N` with 1 ≤ K ≤ N.
pub fn parse_shard(arg: &str) -> Result<(usize, usize), InputError> {
    let bad = || {
        InputError::at(
            Location::Argument(format!("--shard {arg}")),
            "expected K/N with 1 ≤ K ≤ N",
        )
    };
    let (k, n) = arg.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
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
}

impl SweepPlan {
    /// Plans a sweep; the scenario is validated once here so that bad input fails before any run.
    pub fn new(
        scenario: &Path,
        vary: &[String],
        seeds: Option<&str>,
        data: &[PathBuf],
        overrides: &[String],
        shard: Option<&str>,
    ) -> Result<Self, InputError> {
        let base = Scenario::load(scenario, overrides)?;
        let axes = vary
            .iter()
            .map(|a| parse_axis(a))
            .collect::<Result<Vec<_>, _>>()?;
        let seeds = seeds.map(parse_seeds).transpose()?;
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
        let shard = shard.map(parse_shard).transpose()?;
        let seed_list: Vec<Option<u64>> = seeds
            .as_ref()
            .map_or(vec![None], |s| s.iter().copied().map(Some).collect());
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
        if let Some((k, n)) = shard {
            variants.retain(|v| v.index % n == k - 1);
        }
        Ok(Self {
            scenario: scenario.to_path_buf(),
            overrides: overrides.to_vec(),
            axes,
            variants,
            seeded: seeds.is_some(),
        })
    }
}

/// The result table of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepTable {
    /// Header.
    pub columns: Vec<String>,
    /// Rows, in variant order.
    pub rows: Vec<Vec<String>>,
    failures: usize,
}

impl SweepTable {
    /// Runs that failed.
    pub fn failures(&self) -> usize {
        self.failures
    }

    /// The table as CSV text.
    pub fn to_csv(&self) -> String {
        let mut writer = csv::Writer::from_writer(Vec::new());
        let _ = writer.write_record(&self.columns);
        for row in &self.rows {
            let _ = writer.write_record(row);
        }
        String::from_utf8(writer.into_inner().unwrap_or_default()).unwrap_or_default()
    }
}

fn run_variant(plan: &SweepPlan, variant: &Variant) -> Result<(Summary, Scenario), Error> {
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
    let output = run(&scenario, &experiment, RunOptions::default())?;
    Ok((
        Summary::of(
            &output,
            &output.filter().records,
            started.elapsed().as_secs_f64(),
        ),
        scenario,
    ))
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
    let results: Vec<Result<(Summary, Scenario), Error>> = plan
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
        .any(|r| r.as_ref().is_ok_and(|(s, _)| s.truth.is_some()));
    let cube = base.as_ref().is_some_and(|s| s.side.is_some());
    let mut columns = vec!["run".to_string()];
    columns.extend(plan.axes.iter().map(|a| a.key.clone()));
    columns.extend(["seed".to_string(), "data".to_string()]);
    columns.extend(names.iter().map(|n| format!("final_{n}")));
    columns.extend(names.iter().map(|n| format!("final_sd_{n}")));
    columns.extend(["nis_mean", "projections", "runtime_s"].map(String::from));
    if cube {
        columns.push("a_over_side".into());
    }
    if with_truth {
        columns.extend(["position_error_final", "position_error_mean"].map(String::from));
        columns.extend(names.iter().map(|n| format!("rmse_{n}")));
    }
    columns.push("error".into());

    let mut failures = 0;
    let rows = plan
        .variants
        .iter()
        .zip(results)
        .map(|(variant, result)| {
            let mut row = vec![variant.index.to_string()];
            row.extend(variant.values.iter().cloned());
            row.push(variant.seed.map_or_else(String::new, |s| s.to_string()));
            let data = variant.data.clone().or_else(|| {
                if plan.seeded {
                    None
                } else {
                    base.as_ref().and_then(|b| b.data.clone())
                }
            });
            row.push(data.map_or_else(String::new, |d| d.display().to_string()));
            let figures = names.len() * 2
                + 3
                + usize::from(cube)
                + if with_truth { 2 + names.len() } else { 0 };
            match result {
                Ok((s, _)) => {
                    row.extend(
                        s.final_state
                            .iter()
                            .chain(&s.final_sd)
                            .map(|v| v.to_string()),
                    );
                    row.extend([
                        s.nis_mean.to_string(),
                        s.projections.to_string(),
                        s.runtime_s.to_string(),
                    ]);
                    if cube {
                        row.push(s.a_over_side.map_or_else(String::new, |v| v.to_string()));
                    }
                    if with_truth {
                        match &s.truth {
                            Some(t) => {
                                row.extend([
                                    t.position_error_final.to_string(),
                                    t.position_error_mean.to_string(),
                                ]);
                                row.extend(t.rmse.iter().map(|v| v.to_string()));
                            }
                            None => row.extend(std::iter::repeat_n(String::new(), 2 + names.len())),
                        }
                    }
                    row.push(String::new());
                }
                Err(e) => {
                    failures += 1;
                    row.extend(std::iter::repeat_n(String::new(), figures));
                    row.push(e.to_string());
                }
            }
            row
        })
        .collect();
    SweepTable {
        columns,
        rows,
        failures,
    }
}
