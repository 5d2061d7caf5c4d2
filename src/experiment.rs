//! Input CSVs (SPEC §5): a header row, the columns `t, v, omega, i1 … im` in any order, optional
//! truth columns `true_<state>`, and any other column ignored (and reported to the caller, which
//! names them once on stderr). An empty or NaN current is a missing cell: the filter updates with
//! the receivers that are present, and a row with none only predicts.

use crate::error::{InputError, Location};
use std::path::{Path, PathBuf};

/// A recorded (or simulated) experiment, column by column.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// The CSV it was read from.
    pub path: PathBuf,
    /// Times t_k (s), strictly increasing.
    pub t: Vec<f64>,
    /// Forward speeds V_k (m/s).
    pub v: Vec<f64>,
    /// Yaw rates ω_k (rad/s).
    pub omega: Vec<f64>,
    /// Number of receivers m.
    pub receivers: usize,
    /// Currents, row-major (rows × m); a missing cell holds NaN and is never handed to the
    /// filter.
    pub currents: Vec<f64>,
    /// Per row: whether all of its currents are present.
    pub measured: Vec<bool>,
    /// True states, row-major (rows × n), when every `true_<state>` column is present.
    pub truth: Option<Vec<f64>>,
    /// Columns that were ignored.
    pub ignored: Vec<String>,
}

impl Experiment {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.t.len()
    }

    /// The currents of row k, or `None` for a missing measurement.
    pub fn currents(&self, k: usize) -> Option<&[f64]> {
        self.measured[k].then(|| &self.currents[k * self.receivers..(k + 1) * self.receivers])
    }

    /// The true state of row k, if known.
    pub fn truth(&self, k: usize) -> Option<&[f64]> {
        let truth = self.truth.as_ref()?;
        let n = truth.len() / self.rows();
        Some(&truth[k * n..(k + 1) * n])
    }

    /// Row k's currents with missing cells as NaN, whatever is present.
    pub fn cells(&self, k: usize) -> &[f64] {
        &self.currents[k * self.receivers..(k + 1) * self.receivers]
    }

    /// Number of rows that lack at least one current (rows not wholly measured).
    pub fn missing(&self) -> usize {
        self.measured.iter().filter(|m| !**m).count()
    }

    /// Number of rows without any current: predicted only.
    pub fn rows_without_currents(&self) -> usize {
        (0..self.rows())
            .filter(|&k| self.cells(k).iter().all(|v| v.is_nan()))
            .count()
    }

    /// Number of missing current cells over the whole record.
    pub fn missing_cells(&self) -> usize {
        self.currents.iter().filter(|v| v.is_nan()).count()
    }
}

enum Role {
    Time,
    Speed,
    YawRate,
    Current(usize),
    Truth(usize),
    Ignored,
}

fn header_location(path: &Path, column: usize) -> Location {
    Location::File {
        path: path.to_path_buf(),
        line: 1,
        column,
    }
}

/// Reads an input CSV for a probe with `receivers` receivers and a scene with `states`.
pub fn read_experiment(
    path: &Path,
    receivers: usize,
    states: &[&str],
) -> Result<Experiment, InputError> {
    let text = std::fs::read(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_experiment(path, &text, receivers, states)
}

/// Parses the bytes of an input CSV named `path`.
pub fn parse_experiment(
    path: &Path,
    text: &[u8],
    receivers: usize,
    states: &[&str],
) -> Result<Experiment, InputError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(text);
    let csv_error = |e: csv::Error| -> InputError {
        let line = e.position().map_or(1, |p| p.line() as usize);
        let message = match e.kind() {
            csv::ErrorKind::UnequalLengths {
                expected_len, len, ..
            } => {
                format!("ragged row: {len} fields where the header has {expected_len}")
            }
            _ => e.to_string(),
        };
        InputError::at(
            Location::File {
                path: path.to_path_buf(),
                line,
                column: 1,
            },
            message,
        )
    };
    let headers = reader.byte_headers().map_err(csv_error)?.clone();
    if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
        return Err(InputError::at(
            Location::WholeFile(path.to_path_buf()),
            "empty file: expected a header row `t,v,omega,i1,…`",
        ));
    }
    let mut roles = Vec::with_capacity(headers.len());
    let mut names = Vec::with_capacity(headers.len());
    let mut ignored = Vec::new();
    for (column, raw) in headers.iter().enumerate() {
        // A spreadsheet export may start with a UTF-8 byte-order mark.
        let name = String::from_utf8_lossy(raw)
            .trim_start_matches('\u{feff}')
            .trim()
            .to_string();
        if names.contains(&name) {
            return Err(InputError::at(
                header_location(path, column + 1),
                format!("duplicate column `{name}`"),
            ));
        }
        let role = match name.as_str() {
            "t" => Role::Time,
            "v" => Role::Speed,
            "omega" => Role::YawRate,
            other => {
                let current = other
                    .strip_prefix('i')
                    .and_then(|k| k.parse::<usize>().ok())
                    .filter(|k| (1..=receivers).contains(k));
                let truth = other
                    .strip_prefix("true_")
                    .and_then(|s| states.iter().position(|n| *n == s));
                match (current, truth) {
                    (Some(k), _) => Role::Current(k - 1),
                    (None, Some(i)) => Role::Truth(i),
                    _ => {
                        ignored.push(name.clone());
                        Role::Ignored
                    }
                }
            }
        };
        roles.push(role);
        names.push(name);
    }
    let mut required: Vec<String> = ["t", "v", "omega"].iter().map(|s| s.to_string()).collect();
    required.extend((1..=receivers).map(|k| format!("i{k}")));
    if let Some(missing) = required.iter().find(|r| !names.contains(r)) {
        return Err(InputError::at(
            header_location(path, 1),
            format!("missing required column `{missing}` (need t, v, omega, i1 … i{receivers})"),
        ));
    }
    let truth_columns = roles.iter().filter(|r| matches!(r, Role::Truth(_))).count();
    if truth_columns != 0 && truth_columns != states.len() {
        let missing: Vec<String> = states
            .iter()
            .map(|s| format!("true_{s}"))
            .filter(|c| !names.contains(c))
            .collect();
        return Err(InputError::at(
            header_location(path, 1),
            format!("incomplete truth: missing {}", missing.join(", ")),
        ));
    }
    let with_truth = truth_columns == states.len();
    let n = states.len();
    let mut experiment = Experiment {
        path: path.to_path_buf(),
        t: Vec::new(),
        v: Vec::new(),
        omega: Vec::new(),
        receivers,
        currents: Vec::new(),
        measured: Vec::new(),
        truth: with_truth.then(Vec::new),
        ignored,
    };
    let mut row = csv::ByteRecord::new();
    let mut currents = vec![0.0; receivers];
    let mut truth = vec![0.0; n];
    while reader.read_byte_record(&mut row).map_err(csv_error)? {
        let line = row.position().map_or(0, |p| p.line() as usize);
        let at = |column: usize| Location::File {
            path: path.to_path_buf(),
            line,
            column: column + 1,
        };
        let (mut t, mut v, mut omega) = (f64::NAN, f64::NAN, f64::NAN);
        let mut complete = true;
        for (column, (field, role)) in row.iter().zip(&roles).enumerate() {
            if matches!(role, Role::Ignored) {
                continue;
            }
            let text = std::str::from_utf8(field).unwrap_or("\u{fffd}");
            let value = if text.is_empty() {
                None
            } else {
                Some(text.parse::<f64>())
            };
            let name = &names[column];
            let number = |value: Option<Result<f64, _>>| -> Result<f64, InputError> {
                match value {
                    None => Err(InputError::at(
                        at(column),
                        format!("column `{name}`: empty cell"),
                    )),
                    Some(Err(_)) => Err(InputError::at(
                        at(column),
                        format!("column `{name}`: `{text}` is not a number"),
                    )),
                    Some(Ok(x)) if !x.is_finite() => Err(InputError::at(
                        at(column),
                        format!("column `{name}`: {text} is not finite"),
                    )),
                    Some(Ok(x)) => Ok(x),
                }
            };
            match role {
                Role::Time => t = number(value)?,
                Role::Speed => v = number(value)?,
                Role::YawRate => omega = number(value)?,
                Role::Truth(i) => truth[*i] = number(value)?,
                Role::Current(k) => match value {
                    None => {
                        complete = false;
                        currents[*k] = f64::NAN;
                    }
                    Some(Ok(x)) if x.is_nan() => {
                        complete = false;
                        currents[*k] = f64::NAN;
                    }
                    other => currents[*k] = number(other)?,
                },
                Role::Ignored => {}
            }
        }
        if let Some(&previous) = experiment.t.last()
            && t <= previous
        {
            let column = names.iter().position(|c| c == "t").unwrap_or(0);
            return Err(InputError::at(
                at(column),
                format!("t must increase strictly: {t} follows {previous}"),
            ));
        }
        experiment.t.push(t);
        experiment.v.push(v);
        experiment.omega.push(omega);
        experiment.currents.extend_from_slice(&currents);
        experiment.measured.push(complete);
        if let Some(all) = experiment.truth.as_mut() {
            all.extend_from_slice(&truth);
        }
    }
    if experiment.t.is_empty() {
        let after_header = Location::File {
            path: path.to_path_buf(),
            line: 2,
            column: 1,
        };
        return Err(InputError::at(
            after_header,
            "no data rows after the header",
        ));
    }
    Ok(experiment)
}
