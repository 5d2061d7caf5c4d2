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

/// A CSV's header and its data rows, read one row at a time: the one reading path of input CSVs
/// and of `elocate compare`. Cells are trimmed; a header may start with a UTF-8 byte-order mark.
/// Every error names the file, line and column.
pub struct CsvRows<'a> {
    path: &'a Path,
    reader: csv::Reader<&'a [u8]>,
    columns: Vec<String>,
    record: csv::ByteRecord,
}

/// One cell of a data row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell<'r> {
    /// An empty cell.
    Empty,
    /// A number (possibly NaN or infinite: the caller rules on those).
    Number(f64),
    /// Text that is not a number.
    NotANumber(&'r str),
}

/// One data row of a [`CsvRows`], with as many cells as the header has columns.
#[derive(Debug, Clone, Copy)]
pub struct CsvRow<'r> {
    path: &'r Path,
    line: usize,
    record: &'r csv::ByteRecord,
}

impl<'a> CsvRows<'a> {
    /// Reads the header of `text`, the bytes of the CSV `path`: an empty file, an unreadable
    /// header or a column named twice is an error.
    pub fn new(path: &'a Path, text: &'a [u8]) -> Result<Self, InputError> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(text);
        let headers = reader
            .byte_headers()
            .map_err(|e| csv_error(path, e))?
            .clone();
        if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
            return Err(InputError::at(
                Location::WholeFile(path.to_path_buf()),
                "empty file: expected a header row",
            ));
        }
        let mut columns: Vec<String> = Vec::with_capacity(headers.len());
        for (column, raw) in headers.iter().enumerate() {
            // A spreadsheet export may start with a UTF-8 byte-order mark.
            let name = String::from_utf8_lossy(raw)
                .trim_start_matches('\u{feff}')
                .trim()
                .to_string();
            if columns.contains(&name) {
                return Err(InputError::at(
                    header_location(path, column + 1),
                    format!("duplicate column `{name}`"),
                ));
            }
            columns.push(name);
        }
        Ok(Self {
            path,
            reader,
            columns,
            record: csv::ByteRecord::new(),
        })
    }

    /// The column names, in file order.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// An error at column `column` (0-based) of the header line.
    pub fn header_error(&self, column: usize, message: impl Into<String>) -> InputError {
        InputError::at(header_location(self.path, column + 1), message)
    }

    /// The next data row, or `None` after the last; a row whose length differs from the
    /// header's is an error.
    pub fn next_row(&mut self) -> Result<Option<CsvRow<'_>>, InputError> {
        if !self
            .reader
            .read_byte_record(&mut self.record)
            .map_err(|e| csv_error(self.path, e))?
        {
            return Ok(None);
        }
        Ok(Some(CsvRow {
            path: self.path,
            line: self.record.position().map_or(0, |p| p.line() as usize),
            record: &self.record,
        }))
    }
}

impl<'r> CsvRow<'r> {
    /// The row's 1-based line in the file.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The text of cell `column` (0-based); invalid UTF-8 reads as U+FFFD.
    pub fn text(&self, column: usize) -> &'r str {
        let field = self.record.get(column).unwrap_or_default();
        std::str::from_utf8(field).unwrap_or("\u{fffd}")
    }

    /// Cell `column` (0-based) read as a number.
    pub fn cell(&self, column: usize) -> Cell<'r> {
        let text = self.text(column);
        if text.is_empty() {
            Cell::Empty
        } else {
            text.parse::<f64>()
                .map_or(Cell::NotANumber(text), Cell::Number)
        }
    }

    /// An error at cell `column` (0-based) of this row.
    pub fn error(&self, column: usize, message: impl Into<String>) -> InputError {
        InputError::at(
            Location::File {
                path: self.path.to_path_buf(),
                line: self.line,
                column: column + 1,
            },
            message,
        )
    }
}

/// A CSV syntax error (such as a ragged row) at its line.
fn csv_error(path: &Path, e: csv::Error) -> InputError {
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
}

/// Parses the bytes of an input CSV named `path`.
pub fn parse_experiment(
    path: &Path,
    text: &[u8],
    receivers: usize,
    states: &[&str],
) -> Result<Experiment, InputError> {
    let mut rows = CsvRows::new(path, text)?;
    let names = rows.columns().to_vec();
    let mut roles = Vec::with_capacity(names.len());
    let mut ignored = Vec::new();
    for name in &names {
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
    }
    let mut required: Vec<String> = ["t", "v", "omega"].iter().map(|s| s.to_string()).collect();
    required.extend((1..=receivers).map(|k| format!("i{k}")));
    if let Some(missing) = required.iter().find(|r| !names.contains(r)) {
        return Err(rows.header_error(
            0,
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
        return Err(rows.header_error(
            0,
            format!("incomplete truth: missing {}", missing.join(", ")),
        ));
    }
    let with_truth = truth_columns == states.len();
    let n = states.len();
    let time_column = names.iter().position(|c| c == "t").unwrap_or(0);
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
    let mut currents = vec![0.0; receivers];
    let mut truth = vec![0.0; n];
    while let Some(row) = rows.next_row()? {
        let (mut t, mut v, mut omega) = (f64::NAN, f64::NAN, f64::NAN);
        let mut complete = true;
        for (column, role) in roles.iter().enumerate() {
            if matches!(role, Role::Ignored) {
                continue;
            }
            let cell = row.cell(column);
            let name = &names[column];
            let number = |cell: Cell| -> Result<f64, InputError> {
                match cell {
                    Cell::Empty => Err(row.error(column, format!("column `{name}`: empty cell"))),
                    Cell::NotANumber(text) => {
                        Err(row.error(column, format!("column `{name}`: `{text}` is not a number")))
                    }
                    Cell::Number(x) if !x.is_finite() => Err(row.error(
                        column,
                        format!("column `{name}`: {} is not finite", row.text(column)),
                    )),
                    Cell::Number(x) => Ok(x),
                }
            };
            match role {
                Role::Time => t = number(cell)?,
                Role::Speed => v = number(cell)?,
                Role::YawRate => omega = number(cell)?,
                Role::Truth(i) => truth[*i] = number(cell)?,
                Role::Current(k) => match cell {
                    Cell::Empty => {
                        complete = false;
                        currents[*k] = f64::NAN;
                    }
                    Cell::Number(x) if x.is_nan() => {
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
            return Err(row.error(
                time_column,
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
