//! `elocate compare`: two estimates files checked row by row on matching `t`, column by column
//! with absolute tolerances. The default tolerance of a column is 1e-9 · max(1, |reference|);
//! `--tol NAME=ABS` sets one column's, and `--tol '*=ABS'` the default. Differences of angle
//! columns ([`is_angle_column`]) are wrapped to (−π, π], so that 3.14159 and −3.14159 are close.

use crate::error::{InputError, Location};
use crate::experiment::{Cell, CsvRows};
use crate::model::wrap_angle;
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

/// Reads an estimates table through the input CSVs' reader ([`CsvRows`]).
fn read_table(path: &Path) -> Result<Table, InputError> {
    let text = std::fs::read(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = CsvRows::new(path, text.as_slice())?;
    let columns = reader.columns().to_vec();
    let time = columns
        .iter()
        .position(|c| c == "t")
        .ok_or_else(|| reader.header_error(0, "no `t` column"))?;
    let mut rows = Vec::new();
    while let Some(record) = reader.next_row()? {
        let mut row = Vec::with_capacity(columns.len());
        for (c, name) in columns.iter().enumerate() {
            let value = match record.cell(c) {
                Cell::Empty => None,
                Cell::Number(v) if v.is_finite() => Some(v),
                Cell::Number(_) | Cell::NotANumber(_) => {
                    return Err(record.error(
                        c,
                        format!(
                            "column `{name}`: `{}` is not a finite number",
                            record.text(c)
                        ),
                    ));
                }
            };
            row.push(value);
        }
        if row[time].is_none() {
            return Err(record.error(time, "empty `t`"));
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

/// Whether a column holds an angle (rad) or an angle's error, whose differences are wrapped to
/// (−π, π]: a state that some scene declares an angle (`theta`, `theta_c`), and the same with an
/// `err_` or `true_` prefix.
pub fn is_angle_column(name: &str) -> bool {
    let state = name
        .strip_prefix("err_")
        .or_else(|| name.strip_prefix("true_"))
        .unwrap_or(name);
    crate::scene::SCENES
        .iter()
        .flat_map(|scene| scene.states)
        .any(|s| s.angle && s.name == state)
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

/// One `--tol NAME=ABS`: the absolute tolerance of a column, or with `*` the default.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerance {
    /// The column, or `*`.
    pub column: String,
    /// The largest |estimate − reference| allowed.
    pub abs: f64,
}

impl std::str::FromStr for Tolerance {
    type Err = String;

    /// Parses `NAME=ABS` with ABS a non-negative number (the command line's value parser).
    fn from_str(arg: &str) -> Result<Self, String> {
        let bad = || "expected NAME=ABS with ABS a non-negative number".to_string();
        let (name, value) = arg.split_once('=').ok_or_else(bad)?;
        let abs: f64 = value.trim().parse().map_err(|_| bad())?;
        let column = name.trim().to_string();
        if abs.is_nan() || abs < 0.0 || column.is_empty() {
            return Err(bad());
        }
        Ok(Self { column, abs })
    }
}

/// Compares two estimates files.
pub fn compare_files(
    estimates: &Path,
    reference: &Path,
    tolerances: &[Tolerance],
) -> Result<Comparison, InputError> {
    let tolerances: BTreeMap<String, f64> = tolerances
        .iter()
        .map(|t| (t.column.clone(), t.abs))
        .collect();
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
        for ((name, ec, rc), result) in pairs.iter().zip(results.iter_mut()) {
            let (a, b) = (erow[*ec], row[*rc]);
            let (difference, within) = match (a, b) {
                (None, None) => (0.0, true),
                (Some(a), Some(b)) => {
                    let d = if is_angle_column(name) {
                        wrap_angle(a - b).abs()
                    } else {
                        (a - b).abs()
                    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn files(estimate: &str, reference: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let (e, r) = (dir.path().join("e.csv"), dir.path().join("r.csv"));
        std::fs::write(&e, estimate).unwrap();
        std::fs::write(&r, reference).unwrap();
        (dir, e, r)
    }

    #[test]
    fn angle_differences_wrap_across_pi() {
        let (_dir, e, r) = files(
            "t,d,theta,theta_c,err_theta,err_theta_c\n0,0.2,3.14159,-3.14159,3.14159,3.1415926\n",
            "t,d,theta,theta_c,err_theta,err_theta_c\n0,0.2,-3.14159,3.14159,-3.14159,-3.1415926\n",
        );
        let tolerance = |abs| Tolerance {
            column: "*".into(),
            abs,
        };
        let outcome = compare_files(&e, &r, &[tolerance(1e-4)]).unwrap();
        assert!(outcome.passed(), "{}", outcome.report());
        for c in &outcome.columns {
            assert!(c.worst < 1e-4, "{c:?}");
        }
        // Not wrapped: d, and an angle that truly differs.
        let (_dir, e, r) = files("t,d,theta\n0,3.0,3.0\n", "t,d,theta\n0,-3.0,-3.0\n");
        let outcome = compare_files(&e, &r, &[tolerance(1e-4)]).unwrap();
        let worst: Vec<f64> = outcome.columns.iter().map(|c| c.worst).collect();
        assert!((worst[0] - 6.0).abs() < 1e-12, "{worst:?}");
        assert!((worst[1] - (std::f64::consts::TAU - 6.0)).abs() < 1e-12);
        assert!(!outcome.passed());
    }

    #[test]
    fn angle_columns() {
        for name in ["theta", "theta_c", "err_theta", "err_theta_c", "true_theta"] {
            assert!(is_angle_column(name), "{name}");
        }
        for name in ["t", "d", "sd_theta", "thetas", "dx"] {
            assert!(!is_angle_column(name), "{name}");
        }
    }

    #[test]
    fn tolerances_parse() {
        let t: Tolerance = "d=1e-4".parse().unwrap();
        assert_eq!((t.column.as_str(), t.abs), ("d", 1e-4));
        for bad in ["d", "d=-1", "d=x", "=1", "d=NaN"] {
            assert!(bad.parse::<Tolerance>().is_err(), "{bad}");
        }
    }
}
