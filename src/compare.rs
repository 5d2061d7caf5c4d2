//! `elocate compare`: two estimates files checked row by row on matching `t`, column by column
//! with absolute tolerances. The default tolerance of a column is 1e-9 · max(1, |reference|);
//! `--tol NAME=ABS` sets one column's, and `--tol '*=ABS'` the default.

use crate::error::{InputError, Location};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// A numeric table read from CSV; `None` is an empty cell.
#[derive(Debug, Clone)]
struct Table {
    columns: Vec<String>,
    rows: Vec<Vec<Option<f64>>>,
    time: usize,
}

fn read_table(path: &Path) -> Result<Table, InputError> {
    let text = std::fs::read(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_slice());
    let at = |line: usize, column: usize| Location::File {
        path: path.to_path_buf(),
        line,
        column,
    };
    let columns: Vec<String> = reader
        .headers()
        .map_err(|e| InputError::at(at(1, 1), e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    let time = columns
        .iter()
        .position(|c| c == "t")
        .ok_or_else(|| InputError::at(at(1, 1), "no `t` column"))?;
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            InputError::at(
                at(e.position().map_or(0, |p| p.line() as usize), 1),
                e.to_string(),
            )
        })?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let mut row = Vec::with_capacity(columns.len());
        for (c, cell) in record.iter().enumerate() {
            if cell.is_empty() {
                row.push(None);
                continue;
            }
            let value = cell
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    InputError::at(
                        at(line, c + 1),
                        format!("column `{}`: `{cell}` is not a finite number", columns[c]),
                    )
                })?;
            row.push(Some(value));
        }
        if row[time].is_none() {
            return Err(InputError::at(at(line, time + 1), "empty `t`"));
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(InputError::at(
            Location::WholeFile(path.to_path_buf()),
            "no data rows",
        ));
    }
    Ok(Table {
        columns,
        rows,
        time,
    })
}

/// The worst difference found in one column.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnResult {
    /// Column name.
    pub column: String,
    /// Its tolerance (absolute; `None` for the default rule).
    pub tolerance: Option<f64>,
    /// Largest |estimate − reference| over matched rows (∞ where one cell is empty).
    pub worst: f64,
    /// t of the worst row.
    pub worst_t: f64,
    /// Values at the worst row (estimate, reference).
    pub values: (Option<f64>, Option<f64>),
    /// Whether every row is within tolerance.
    pub passed: bool,
}

/// The result of a comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Per column of the reference (other than `t`).
    pub columns: Vec<ColumnResult>,
    /// Rows matched on t.
    pub matched: usize,
    /// Reference rows with no estimate row at the same t.
    pub unmatched: usize,
    /// Reference columns the estimates lack.
    pub missing_columns: Vec<String>,
}

impl Comparison {
    /// Whether everything is within tolerance.
    pub fn passed(&self) -> bool {
        self.unmatched == 0
            && self.matched > 0
            && self.missing_columns.is_empty()
            && self.columns.iter().all(|c| c.passed)
    }

    /// The failing columns.
    pub fn failures(&self) -> impl Iterator<Item = &ColumnResult> {
        self.columns.iter().filter(|c| !c.passed)
    }

    /// A human-readable report: one line per failing column with its worst row.
    pub fn report(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{} rows matched on t, {} reference rows unmatched",
            self.matched, self.unmatched
        );
        for missing in &self.missing_columns {
            let _ = writeln!(out, "FAIL {missing}: missing from the estimates");
        }
        let show = |v: Option<f64>| v.map_or_else(|| "(empty)".to_string(), |v| format!("{v}"));
        for c in self.failures() {
            let tol = c
                .tolerance
                .map_or_else(|| "1e-9·max(1,|ref|)".to_string(), |t| format!("{t}"));
            let _ = writeln!(
                out,
                "FAIL {}: worst |diff| = {:e} at t = {} (estimate {}, reference {}), tolerance {tol}",
                c.column,
                c.worst,
                c.worst_t,
                show(c.values.0),
                show(c.values.1)
            );
        }
        if self.passed() {
            let _ = writeln!(out, "PASS: {} columns within tolerance", self.columns.len());
        }
        out
    }
}

/// Parses `NAME=ABS` tolerances; `*` names the default.
pub fn parse_tolerances(args: &[String]) -> Result<BTreeMap<String, f64>, InputError> {
    args.iter()
        .map(|arg| {
            let bad = || {
                InputError::at(
                    Location::Argument(format!("--tol {arg}")),
                    "expected NAME=ABS with ABS a non-negative number",
                )
            };
            let (name, value) = arg.split_once('=').ok_or_else(bad)?;
            let value: f64 = value.trim().parse().map_err(|_| bad())?;
            if value.is_nan() || value < 0.0 {
                return Err(bad());
            }
            Ok((name.trim().to_string(), value))
        })
        .collect()
}

/// Compares two estimates files.
pub fn compare_files(
    estimates: &Path,
    reference: &Path,
    tolerances: &[String],
) -> Result<Comparison, InputError> {
    let tolerances = parse_tolerances(tolerances)?;
    let estimate = read_table(estimates)?;
    let reference_table = read_table(reference)?;
    Ok(compare_tables(&estimate, &reference_table, &tolerances))
}

fn compare_tables(
    estimate: &Table,
    reference: &Table,
    tolerances: &BTreeMap<String, f64>,
) -> Comparison {
    let default = tolerances.get("*").copied();
    let mut missing_columns = Vec::new();
    let mut pairs = Vec::new();
    for (rc, name) in reference.columns.iter().enumerate() {
        if rc == reference.time {
            continue;
        }
        match estimate.columns.iter().position(|c| c == name) {
            Some(ec) => pairs.push((name.clone(), ec, rc)),
            None => missing_columns.push(name.clone()),
        }
    }
    let mut results: Vec<ColumnResult> = pairs
        .iter()
        .map(|(name, _, _)| ColumnResult {
            column: name.clone(),
            tolerance: tolerances.get(name).copied().or(default),
            worst: 0.0,
            worst_t: f64::NAN,
            values: (None, None),
            passed: true,
        })
        .collect();
    let (mut matched, mut unmatched) = (0, 0);
    let mut e = 0;
    for row in &reference.rows {
        let t = row[reference.time].unwrap_or(f64::NAN);
        let close = |a: f64| (a - t).abs() <= 1e-9 * t.abs().max(1.0);
        while e < estimate.rows.len()
            && estimate.rows[e][estimate.time].is_some_and(|te| te < t && !close(te))
        {
            e += 1;
        }
        let Some(erow) = estimate
            .rows
            .get(e)
            .filter(|r| r[estimate.time].is_some_and(close))
        else {
            unmatched += 1;
            continue;
        };
        matched += 1;
        for ((_, ec, rc), result) in pairs.iter().zip(results.iter_mut()) {
            let (a, b) = (erow[*ec], row[*rc]);
            let (difference, within) = match (a, b) {
                (None, None) => (0.0, true),
                (Some(a), Some(b)) => {
                    let d = (a - b).abs();
                    (d, d <= result.tolerance.unwrap_or(1e-9 * b.abs().max(1.0)))
                }
                _ => (f64::INFINITY, false),
            };
            if difference > result.worst || (result.worst_t.is_nan() && !within) {
                result.worst = difference;
                result.worst_t = t;
                result.values = (a, b);
            }
            result.passed &= within;
        }
    }
    Comparison {
        columns: results,
        matched,
        unmatched,
        missing_columns,
    }
}
