//! Input CSVs (SPEC §5): a header row, the columns `t, v, omega, i1 … im` in any order, optional
//! truth columns `true_<state>`, and any other column ignored (and reported to the caller, which
//! names them once on stderr). An empty or NaN current is a missing cell: the filter updates with
//! the receivers that are present, and a row with none only predicts. One row parser serves an
//! [`Experiment`] in memory, a [`CsvSource`] that reads the file again at every pass, and a
//! [`ReadAhead`] that parses it on another thread while the single filter takes its rows; all
//! three are [`Rows`], the record the estimators read.

use crate::error::{Error, InputError, Location};
use crate::model::MAX_RECEIVERS;
use nalgebra::SVector;
use std::collections::VecDeque;
use std::io::Read;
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
pub struct CsvRows<'a, R: Read = &'a [u8]> {
    path: &'a Path,
    reader: csv::Reader<Recent<R>>,
    columns: Vec<String>,
    record: csv::ByteRecord,
}

/// Bytes of the CSV text a [`Recent`] keeps: far more than the CSV reader reads ahead (8 KiB)
/// plus a row.
const RECENT_BYTES: usize = 64 << 10;

/// A reader that keeps the last bytes it has handed to the CSV reader, so that a row's line
/// can be told from where the CSV reader began to read it. That is the end of the row before,
/// which may still be followed by the '\n' of a "\r\n" and by blank lines: the CSV reader
/// counts those lines into the row before, so its own line for a row of a CRLF file, or after
/// a blank line, is too early. The CSV reader also ends a row at a lone '\r' (a line end of
/// old Mac exports) without counting a line, so the lone '\r's are counted here.
struct Recent<R> {
    inner: R,
    /// The last `RECENT_BYTES` bytes handed on, byte i of the text at i mod `RECENT_BYTES`.
    ring: Box<[u8]>,
    /// Bytes handed on so far.
    end: u64,
    /// Where the lone '\r's (not followed by '\n') among the kept bytes are, in order; a '\r'
    /// that is the last byte handed on is not among them until what follows it is read.
    lone_at: VecDeque<u64>,
    /// The lone '\r's before the kept bytes (dropped from `lone_at`).
    lone_dropped: u64,
}

impl<R: Read> Read for Recent<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let read = &buf[..n];
        // A '\r' that ended the last read is lone unless this one starts with '\n'.
        if let (Some(&first), Some(last)) = (read.first(), self.end.checked_sub(1))
            && self.ring[last as usize % RECENT_BYTES] == b'\r'
            && first != b'\n'
        {
            self.lone_at.push_back(last);
        }
        let end = self.end;
        let lone = memchr::memchr_iter(b'\r', read)
            .filter(|&i| read.get(i + 1).is_some_and(|&next| next != b'\n'));
        self.lone_at.extend(lone.map(|i| end + i as u64));
        // Only the last RECENT_BYTES of what was read can stay.
        let kept = &read[n.saturating_sub(RECENT_BYTES)..];
        let start = (self.end + (n - kept.len()) as u64) as usize % RECENT_BYTES;
        let (first, second) = kept.split_at(kept.len().min(RECENT_BYTES - start));
        self.ring[start..start + first.len()].copy_from_slice(first);
        self.ring[..second.len()].copy_from_slice(second);
        self.end += n as u64;
        let oldest = self.end.saturating_sub(RECENT_BYTES as u64);
        while self.lone_at.front().is_some_and(|&at| at < oldest) {
            self.lone_at.pop_front();
            self.lone_dropped += 1;
        }
        Ok(n)
    }
}

impl<R> Recent<R> {
    fn new(inner: R) -> Self {
        Self {
            inner,
            ring: vec![0; RECENT_BYTES].into_boxed_slice(),
            end: 0,
            lone_at: VecDeque::new(),
            lone_dropped: 0,
        }
    }

    /// The lines the CSV reader leaves out before a row it began to read at `offset`: the
    /// '\n's in the run of line-break bytes ('\r', '\n') there, and every lone '\r' before the
    /// row's first byte. When the ring no longer holds `offset` (a row longer than the ring),
    /// the run counts nothing and the lone '\r's are those read so far.
    fn lines_left_out(&self, offset: u64) -> usize {
        if offset + (RECENT_BYTES as u64) < self.end {
            return self.lone_dropped as usize + self.lone_at.len();
        }
        let byte = |i: u64| self.ring[i as usize % RECENT_BYTES];
        let run = (offset..self.end).take_while(|&i| matches!(byte(i), b'\r' | b'\n'));
        let newlines = run.clone().filter(|&i| byte(i) == b'\n').count();
        let row = offset + run.count() as u64;
        // The row's first byte is kept, so every lone '\r' that is not is before it.
        let kept_before = self.lone_at.partition_point(|&at| at < row);
        newlines + self.lone_dropped as usize + kept_before
    }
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
    /// The record's cells as one text when they are all valid UTF-8 (checked once a row rather
    /// than once a cell).
    text: Option<&'r str>,
}

impl<'a, R: Read> CsvRows<'a, R> {
    /// Reads the header of `text`, the bytes (or a reader) of the CSV `path`: an empty file, an
    /// unreadable header or a column named twice is an error.
    pub fn new(path: &'a Path, text: R) -> Result<Self, InputError> {
        // Cells are trimmed of ASCII whitespace as they are read (`CsvRow::text`) rather than
        // by the reader, which would copy every record to trim it.
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .from_reader(Recent::new(text));
        let headers = reader
            .byte_headers()
            .map_err(|e| csv_error(path, 0, e))?
            .clone();
        if headers.is_empty() || (headers.len() == 1 && headers[0].trim_ascii().is_empty()) {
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
        let read = self.reader.read_byte_record(&mut self.record);
        // The CSV reader's line is where it began to read the row (see `Recent`).
        let skipped = |position: Option<&csv::Position>| {
            position.map_or(0, |p| self.reader.get_ref().lines_left_out(p.byte()))
        };
        if !read.map_err(|e| csv_error(self.path, skipped(e.position()), e))? {
            return Ok(None);
        }
        let position = self.record.position();
        Ok(Some(CsvRow {
            path: self.path,
            line: skipped(position) + position.map_or(0, |p| p.line() as usize),
            record: &self.record,
            text: std::str::from_utf8(self.record.as_slice()).ok(),
        }))
    }
}

impl<'r> CsvRow<'r> {
    /// The row's 1-based line in the file.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The text of cell `column` (0-based) without leading and trailing ASCII whitespace;
    /// invalid UTF-8 reads as U+FFFD.
    pub fn text(&self, column: usize) -> &'r str {
        // Cells end at ASCII delimiters, so each cell of a valid record is valid on its own.
        if let Some(cell) = self
            .text
            .zip(self.record.range(column))
            .and_then(|(text, range)| text.get(range))
        {
            return cell.trim_ascii();
        }
        let field = self.record.get(column).unwrap_or_default().trim_ascii();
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

/// A CSV syntax error (such as a ragged row) at its line, `skipped` lines after the one the
/// CSV reader gives.
fn csv_error(path: &Path, skipped: usize, e: csv::Error) -> InputError {
    let line = skipped + e.position().map_or(1, |p| p.line() as usize);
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

/// Row indices of a record of `rows` rows, evenly thinned to at most `max_frames` (and its
/// last row): where the scene is drawn and the bank keeps its hypotheses' tracks.
pub fn frame_rows(rows: usize, max_frames: usize) -> Vec<usize> {
    let stride = rows.div_ceil(max_frames.max(1)).max(1);
    let mut frames: Vec<usize> = (0..rows).step_by(stride).collect();
    if rows > 0 && frames.last() != Some(&(rows - 1)) {
        frames.push(rows - 1);
    }
    frames
}

/// Most states a scene may have (a row's truth holds up to this many).
pub const MAX_STATES: usize = 8;

/// One row of an input CSV: the controls, the currents (a missing cell is NaN) and, when the
/// CSV has them, the true states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// t_k (s).
    pub t: f64,
    /// V_k (m/s).
    pub v: f64,
    /// ω_k (rad/s).
    pub omega: f64,
    /// Currents (first m entries), NaN in a missing cell.
    pub cells: [f64; MAX_RECEIVERS],
    /// True states (first n entries), when every truth column is present.
    pub truth: Option<[f64; MAX_STATES]>,
}

impl Row {
    /// The first `m` currents, a missing cell as NaN.
    pub fn currents(&self, m: usize) -> &[f64] {
        &self.cells[..m]
    }

    /// The row's m currents with zeros in the missing cells, and which receivers are present;
    /// `None` when none is.
    pub fn present<const M: usize>(&self) -> Option<(SVector<f64, M>, [bool; M])> {
        present_cells(&self.cells[..M])
    }
}

/// The m currents of `cells` (NaN where missing) with zeros in the missing cells, and which
/// receivers are present; `None` when none is.
fn present_cells<const M: usize>(cells: &[f64]) -> Option<(SVector<f64, M>, [bool; M])> {
    let mask: [bool; M] = std::array::from_fn(|j| cells[j].is_finite());
    mask.iter().any(|p| *p).then(|| {
        (
            SVector::<f64, M>::from_fn(|j, _| if mask[j] { cells[j] } else { 0.0 }),
            mask,
        )
    })
}

/// What a record lacks and carries, counted over its rows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Rows with at least one current.
    pub measured_rows: usize,
    /// Rows with some, but not all, currents.
    pub partial_rows: usize,
    /// Missing current cells.
    pub missing_cells: usize,
    /// Whether the rows carry the true states.
    pub has_truth: bool,
}

impl Counts {
    /// Counts a row of m receivers in.
    fn count(&mut self, row: &Row, receivers: usize) {
        let missing = row.cells[..receivers].iter().filter(|c| c.is_nan()).count();
        self.missing_cells += missing;
        if missing < receivers {
            self.measured_rows += 1;
        }
        if missing > 0 && missing < receivers {
            self.partial_rows += 1;
        }
    }
}

/// An error met while reading the CSV `path`, as an input error.
fn as_input_error(path: &Path, error: Error) -> InputError {
    match error {
        Error::Input(e) => e,
        other => InputError::at(Location::WholeFile(path.to_path_buf()), other.to_string()),
    }
}

/// A record read from the start, as many times as an estimator needs: an [`Experiment`] in
/// memory, or a [`CsvSource`] that parses its file again at every pass and holds no rows; or
/// once, a [`ReadAhead`] parsed on another thread during its one pass.
pub trait Rows: Sync {
    /// The CSV it comes from.
    fn path(&self) -> &Path;
    /// Number of rows (for a [`ReadAhead`], 0 until its reader has read the whole file).
    fn rows(&self) -> usize;
    /// Number of receivers m.
    fn receivers(&self) -> usize;
    /// What the rows lack and carry.
    fn counts(&self) -> Counts;
    /// Calls `visit(k, row)` for every row in order; stops at the first error.
    fn pass(&self, visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>) -> Result<(), Error>;
}

/// What [`pass_with_next`] calls for each row: its index, the row and the next row's time.
pub type StepVisit<'a> = dyn FnMut(usize, &Row, Option<f64>) -> Result<(), Error> + 'a;

/// Calls `visit(k, row, t_{k+1})` for every row in order, with the next row's time (`None` for
/// the last row): what a filter step needs to predict to the next row.
pub fn pass_with_next(rows: &dyn Rows, visit: &mut StepVisit<'_>) -> Result<(), Error> {
    let mut pending: Option<(usize, Row)> = None;
    rows.pass(&mut |k, row| {
        if let Some((j, previous)) = pending.take() {
            visit(j, &previous, Some(row.t))?;
        }
        pending = Some((k, *row));
        Ok(())
    })?;
    if let Some((j, last)) = pending {
        visit(j, &last, None)?;
    }
    Ok(())
}

impl Experiment {
    /// Row k's m currents with zeros in the missing cells, and which receivers are present;
    /// `None` when none is.
    pub fn present<const M: usize>(&self, k: usize) -> Option<(SVector<f64, M>, [bool; M])> {
        present_cells(self.cells(k))
    }

    /// Row k as a [`Row`].
    pub fn row(&self, k: usize) -> Row {
        let mut cells = [f64::NAN; MAX_RECEIVERS];
        cells[..self.receivers].copy_from_slice(self.cells(k));
        Row {
            t: self.t[k],
            v: self.v[k],
            omega: self.omega[k],
            cells,
            truth: self.truth(k).map(|t| {
                let mut s = [0.0; MAX_STATES];
                s[..t.len()].copy_from_slice(t);
                s
            }),
        }
    }

    /// The experiment of the listed rows only, in their order (for a fit on a subset).
    pub fn subset(&self, rows: &[usize]) -> Self {
        let m = self.receivers;
        Self {
            path: self.path.clone(),
            t: rows.iter().map(|&k| self.t[k]).collect(),
            v: rows.iter().map(|&k| self.v[k]).collect(),
            omega: rows.iter().map(|&k| self.omega[k]).collect(),
            receivers: m,
            currents: rows.iter().flat_map(|&k| self.cells(k).to_vec()).collect(),
            measured: rows.iter().map(|&k| self.measured[k]).collect(),
            truth: None,
            ignored: Vec::new(),
        }
    }

    /// An empty experiment to gather rows into.
    pub(crate) fn empty(
        path: &Path,
        receivers: usize,
        with_truth: bool,
        ignored: Vec<String>,
    ) -> Self {
        Self {
            path: path.to_path_buf(),
            t: Vec::new(),
            v: Vec::new(),
            omega: Vec::new(),
            receivers,
            currents: Vec::new(),
            measured: Vec::new(),
            truth: with_truth.then(Vec::new),
            ignored,
        }
    }

    /// Appends a row (n true states, if it has them).
    pub fn push(&mut self, row: &Row, n: usize) {
        let m = self.receivers;
        self.t.push(row.t);
        self.v.push(row.v);
        self.omega.push(row.omega);
        self.currents.extend_from_slice(&row.cells[..m]);
        self.measured
            .push(row.cells[..m].iter().all(|c| c.is_finite()));
        if let (Some(all), Some(truth)) = (self.truth.as_mut(), &row.truth) {
            all.extend_from_slice(&truth[..n]);
        }
    }
}

impl Rows for Experiment {
    fn path(&self) -> &Path {
        &self.path
    }
    fn rows(&self) -> usize {
        Experiment::rows(self)
    }
    fn receivers(&self) -> usize {
        self.receivers
    }
    fn counts(&self) -> Counts {
        let empty = Experiment::rows_without_currents(self);
        Counts {
            measured_rows: Experiment::rows(self) - empty,
            partial_rows: self.missing() - empty,
            missing_cells: Experiment::missing_cells(self),
            has_truth: self.truth.is_some(),
        }
    }
    fn pass(&self, visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>) -> Result<(), Error> {
        for k in 0..Experiment::rows(self) {
            visit(k, &self.row(k))?;
        }
        Ok(())
    }
}

/// The columns of an input CSV, as the header assigns them.
struct Layout {
    names: Vec<String>,
    roles: Vec<Role>,
    ignored: Vec<String>,
    with_truth: bool,
    time_column: usize,
}

impl Layout {
    /// The layout of a header for m receivers and a scene's `states`: every required column
    /// present, and either every truth column or none.
    fn of<R: Read>(
        rows: &CsvRows<'_, R>,
        receivers: usize,
        states: &[&str],
    ) -> Result<Self, InputError> {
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
                format!(
                    "missing required column `{missing}` (need t, v, omega, i1 … i{receivers})"
                ),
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
        let time_column = names.iter().position(|c| c == "t").unwrap_or(0);
        Ok(Self {
            names,
            roles,
            ignored,
            with_truth: truth_columns == states.len(),
            time_column,
        })
    }

    /// Reads every data row of `rows` in order into `visit(k, row)`: each cell checked, t
    /// strictly increasing, and at least one row.
    fn read<R: Read>(
        &self,
        path: &Path,
        rows: &mut CsvRows<'_, R>,
        visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>,
    ) -> Result<usize, Error> {
        let mut previous: Option<f64> = None;
        let mut count = 0;
        let mut parsed = Row {
            t: f64::NAN,
            v: f64::NAN,
            omega: f64::NAN,
            cells: [f64::NAN; MAX_RECEIVERS],
            truth: self.with_truth.then_some([0.0; MAX_STATES]),
        };
        while let Some(row) = rows.next_row()? {
            for (column, role) in self.roles.iter().enumerate() {
                if matches!(role, Role::Ignored) {
                    continue;
                }
                let cell = row.cell(column);
                let name = &self.names[column];
                let number = |cell: Cell| -> Result<f64, InputError> {
                    match cell {
                        Cell::Empty => {
                            Err(row.error(column, format!("column `{name}`: empty cell")))
                        }
                        Cell::NotANumber(text) => Err(
                            row.error(column, format!("column `{name}`: `{text}` is not a number"))
                        ),
                        Cell::Number(x) if !x.is_finite() => Err(row.error(
                            column,
                            format!("column `{name}`: {} is not finite", row.text(column)),
                        )),
                        Cell::Number(x) => Ok(x),
                    }
                };
                match role {
                    Role::Time => parsed.t = number(cell)?,
                    Role::Speed => parsed.v = number(cell)?,
                    Role::YawRate => parsed.omega = number(cell)?,
                    Role::Truth(i) => {
                        if let Some(truth) = parsed.truth.as_mut() {
                            truth[*i] = number(cell)?;
                        }
                    }
                    Role::Current(k) => {
                        parsed.cells[*k] = match cell {
                            Cell::Empty => f64::NAN,
                            Cell::Number(x) if x.is_nan() => f64::NAN,
                            other => number(other)?,
                        }
                    }
                    Role::Ignored => {}
                }
            }
            if let Some(previous) = previous
                && parsed.t <= previous
            {
                return Err(row
                    .error(
                        self.time_column,
                        format!("t must increase strictly: {} follows {previous}", parsed.t),
                    )
                    .into());
            }
            previous = Some(parsed.t);
            visit(count, &parsed)?;
            count += 1;
        }
        if count == 0 {
            let after_header = Location::File {
                path: path.to_path_buf(),
                line: 2,
                column: 1,
            };
            return Err(InputError::at(after_header, "no data rows after the header").into());
        }
        Ok(count)
    }
}

/// Parses the bytes of an input CSV named `path`.
pub fn parse_experiment(
    path: &Path,
    text: &[u8],
    receivers: usize,
    states: &[&str],
) -> Result<Experiment, InputError> {
    let mut rows = CsvRows::new(path, text)?;
    let layout = Layout::of(&rows, receivers, states)?;
    let mut experiment =
        Experiment::empty(path, receivers, layout.with_truth, layout.ignored.clone());
    let n = states.len();
    layout
        .read(path, &mut rows, &mut |_, row| {
            experiment.push(row, n);
            Ok(())
        })
        .map_err(|e| as_input_error(path, e))?;
    Ok(experiment)
}

/// An input CSV read as a stream: opening it reads it once through (every cell checked, the
/// rows and missing cells counted), and every [`Rows::pass`] parses the file again, holding one
/// row at a time. A file that changes between passes is an error.
#[derive(Debug, Clone)]
pub struct CsvSource {
    path: PathBuf,
    receivers: usize,
    states: Vec<&'static str>,
    rows: usize,
    counts: Counts,
    /// Columns that were ignored.
    pub ignored: Vec<String>,
    /// Rows read over every pass so far (for a progress bar).
    pub progress: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl CsvSource {
    /// Opens and checks the CSV `path` for m receivers and a scene's `states`.
    pub fn open(
        path: &Path,
        receivers: usize,
        states: &'static [&'static str],
    ) -> Result<Self, InputError> {
        Self::open_counted(path, receivers, states, Default::default())
    }

    /// [`CsvSource::open`], counting the rows every pass reads (this first one included) into
    /// `progress`.
    pub fn open_counted(
        path: &Path,
        receivers: usize,
        states: &'static [&'static str],
        progress: std::sync::Arc<std::sync::atomic::AtomicU64>,
    ) -> Result<Self, InputError> {
        Ok(Self::open_keeping(path, receivers, states, progress, 0)?.0)
    }

    /// The source of `path` before its first read: no rows counted yet.
    fn unread(
        path: &Path,
        receivers: usize,
        states: &'static [&'static str],
        progress: std::sync::Arc<std::sync::atomic::AtomicU64>,
    ) -> Self {
        Self {
            path: path.to_path_buf(),
            receivers,
            states: states.to_vec(),
            rows: 0,
            counts: Counts::default(),
            ignored: Vec::new(),
            progress,
        }
    }

    /// [`CsvSource::open_counted`] that also keeps the rows it checked, as an experiment in
    /// memory, when the record has at most `keep` rows (a short record is then parsed once
    /// instead of once per pass; a long one streams).
    pub fn open_keeping(
        path: &Path,
        receivers: usize,
        states: &'static [&'static str],
        progress: std::sync::Arc<std::sync::atomic::AtomicU64>,
        keep: usize,
    ) -> Result<(Self, Option<Experiment>), InputError> {
        let mut source = Self::unread(path, receivers, states, progress);
        let mut counts = Counts::default();
        let mut kept: Option<Experiment> =
            (keep > 0).then(|| Experiment::empty(path, receivers, false, Vec::new()));
        let n = states.len();
        let (rows, layout) = source
            .read(&mut |k, row| {
                if k == 0
                    && let Some(experiment) = kept.as_mut()
                {
                    experiment.truth = row.truth.map(|_| Vec::new());
                }
                match kept.as_mut() {
                    Some(_) if k >= keep => kept = None,
                    Some(experiment) => experiment.push(row, n),
                    None => {}
                }
                counts.count(row, receivers);
                Ok(())
            })
            .map_err(|e| as_input_error(path, e))?;
        source.rows = rows;
        counts.has_truth = layout.with_truth;
        source.counts = counts;
        source.ignored = layout.ignored;
        if let Some(experiment) = kept.as_mut() {
            experiment.ignored = source.ignored.clone();
        }
        Ok((source, kept))
    }

    fn read(
        &self,
        visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>,
    ) -> Result<(usize, Layout), Error> {
        let file = std::fs::File::open(&self.path).map_err(|source| InputError::Read {
            path: self.path.clone(),
            source,
        })?;
        let reader = std::io::BufReader::with_capacity(1 << 16, file);
        let mut rows = CsvRows::new(&self.path, reader)?;
        let layout = Layout::of(&rows, self.receivers, &self.states)?;
        let progress = &self.progress;
        let count = layout.read(&self.path, &mut rows, &mut |k, row| {
            if k % 1024 == 1023 {
                progress.fetch_add(1024, std::sync::atomic::Ordering::Relaxed);
            }
            visit(k, row)
        })?;
        Ok((count, layout))
    }

    /// Reads the whole record into memory (for the smoother and the refinement, which need
    /// every row at once).
    pub fn load(&self) -> Result<Experiment, Error> {
        let mut experiment = Experiment::empty(
            &self.path,
            self.receivers,
            self.counts.has_truth,
            self.ignored.clone(),
        );
        let n = self.states.len();
        self.pass(&mut |_, row| {
            experiment.push(row, n);
            Ok(())
        })?;
        Ok(experiment)
    }
}

impl Rows for CsvSource {
    fn path(&self) -> &Path {
        &self.path
    }
    fn rows(&self) -> usize {
        self.rows
    }
    fn receivers(&self) -> usize {
        self.receivers
    }
    fn counts(&self) -> Counts {
        self.counts
    }
    fn pass(&self, visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>) -> Result<(), Error> {
        let (count, _) = self.read(visit)?;
        if count != self.rows {
            return Err(InputError::at(
                Location::WholeFile(self.path.clone()),
                format!(
                    "the file changed while it was read: {count} rows where it had {}",
                    self.rows
                ),
            )
            .into());
        }
        Ok(())
    }
}

/// Rows a [`ReadAhead`] hands over at a time.
const READ_AHEAD_BATCH: usize = 256;

/// What the reader thread of a [`ReadAhead`] sends: rows in order, then how the read ended.
enum ReadMessage {
    Rows(Vec<Row>),
    End(Result<(), InputError>),
}

/// What a [`ReadAhead`]'s reader learns of the whole file, set as soon as it has read it.
#[derive(Debug, Default)]
struct ReadEnd {
    rows: std::sync::OnceLock<usize>,
    counts: std::sync::OnceLock<Counts>,
    ignored: std::sync::OnceLock<Vec<String>>,
}

/// An input CSV read on a thread of its own while the one estimator that needs it (the single
/// filter of `search = "off"`) reads its rows: parsing overlaps filtering instead of coming
/// before it. Every cell is checked as before, and an error in the file wins over any error its
/// reader meets first (a numerical failure at row 1 of a file whose row 2,000 is malformed is
/// reported as the malformed row); but rows are handed over before the whole file has been
/// checked, so a caller must not commit anything until the pass has returned. Its one pass
/// holds every row read ahead of the filter (the reader is the faster, so nearly all of them):
/// meant for files small enough to be held in memory. The number of rows, what they lack and
/// the ignored columns are known as soon as the reader has read the whole file (long before
/// the filter has), and in any case once the pass has returned; before, [`Rows::rows`] is 0 and
/// [`ReadAhead::row_count`] unset.
pub struct ReadAhead {
    path: PathBuf,
    receivers: usize,
    incoming: std::sync::Mutex<Option<std::sync::mpsc::Receiver<ReadMessage>>>,
    reader: std::sync::Mutex<Option<std::thread::JoinHandle<()>>>,
    end: std::sync::Arc<ReadEnd>,
    progress: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl ReadAhead {
    /// Starts reading the CSV `path` for m receivers and a scene's `states`. The reader counts
    /// the rows it reads into `progress`, as does the pass, and sets `total` to twice the
    /// number of rows once it knows it.
    pub fn start(
        path: &Path,
        receivers: usize,
        states: &'static [&'static str],
        progress: std::sync::Arc<std::sync::atomic::AtomicU64>,
        total: std::sync::Arc<std::sync::atomic::AtomicU64>,
    ) -> Result<Self, Error> {
        let (sender, incoming) = std::sync::mpsc::channel();
        let end = std::sync::Arc::new(ReadEnd::default());
        let learnt = end.clone();
        let source = CsvSource::unread(path, receivers, states, progress.clone());
        let reader = std::thread::Builder::new()
            .name("csv-reader".into())
            .spawn(move || {
                let mut counts = Counts::default();
                let mut batch = Vec::with_capacity(READ_AHEAD_BATCH);
                let read = source.read(&mut |_, row| {
                    counts.count(row, receivers);
                    batch.push(*row);
                    if batch.len() == READ_AHEAD_BATCH {
                        let full =
                            std::mem::replace(&mut batch, Vec::with_capacity(READ_AHEAD_BATCH));
                        // The pass is gone: stop reading.
                        sender
                            .send(ReadMessage::Rows(full))
                            .map_err(|_| Error::Output("the pass has stopped".into()))?;
                    }
                    Ok(())
                });
                let read = match read {
                    Ok((rows, layout)) => {
                        counts.has_truth = layout.with_truth;
                        total.store(2 * rows as u64, std::sync::atomic::Ordering::Relaxed);
                        let _ = learnt.counts.set(counts);
                        let _ = learnt.ignored.set(layout.ignored);
                        // Last: a reader of the count finds the rest set.
                        let _ = learnt.rows.set(rows);
                        Ok(())
                    }
                    Err(e) => Err(as_input_error(&source.path, e)),
                };
                if !batch.is_empty() {
                    let _ = sender.send(ReadMessage::Rows(batch));
                }
                let _ = sender.send(ReadMessage::End(read));
            })
            .map_err(|e| Error::Output(format!("cannot start reading {}: {e}", path.display())))?;
        Ok(Self {
            path: path.to_path_buf(),
            receivers,
            incoming: std::sync::Mutex::new(Some(incoming)),
            reader: std::sync::Mutex::new(Some(reader)),
            end,
            progress,
        })
    }

    /// The number of rows, set when the reader has read the whole file without an error.
    pub fn row_count(&self) -> &std::sync::OnceLock<usize> {
        &self.end.rows
    }

    /// Columns that were ignored, once the whole file has been read.
    pub fn ignored(&self) -> &[String] {
        self.end.ignored.get().map_or(&[], Vec::as_slice)
    }

    /// Reads the rest of the file, if the pass has not, and returns its error, if it has one: for
    /// a run that failed before or outside its pass (an output that could not be staged), whose
    /// CSV's error must still be the one reported.
    pub fn finish(&self) -> Result<(), Error> {
        let incoming = self.incoming.lock().ok().and_then(|mut i| i.take());
        for message in incoming.into_iter().flatten() {
            if let ReadMessage::End(end) = message {
                return end.map_err(Error::from);
            }
        }
        Ok(())
    }

    /// An estimate of the number of rows of the CSV `path`, from its length and the lines in its
    /// first 64 KiB (exact for a file that short); `None` if it is not a regular file (a pipe
    /// cannot be read twice) or cannot be read.
    pub fn estimated_rows(path: &Path) -> Option<u64> {
        use std::io::Read as _;
        let metadata = std::fs::metadata(path).ok().filter(|m| m.is_file())?;
        let length = metadata.len();
        let file = std::fs::File::open(path).ok()?;
        let mut head = Vec::with_capacity(1 << 16);
        file.take(1 << 16).read_to_end(&mut head).ok()?;
        let lines = head.iter().filter(|b| **b == b'\n').count() as u64;
        if head.len() as u64 >= length {
            return Some(lines);
        }
        Some(length * lines.max(1) / head.len().max(1) as u64)
    }
}

impl Drop for ReadAhead {
    fn drop(&mut self) {
        // A reader still going stops at its next batch, the channel being closed.
        if let Ok(mut incoming) = self.incoming.lock() {
            incoming.take();
        }
        if let Some(reader) = self.reader.lock().ok().and_then(|mut r| r.take()) {
            let _ = reader.join();
        }
    }
}

impl Rows for ReadAhead {
    fn path(&self) -> &Path {
        &self.path
    }
    fn rows(&self) -> usize {
        self.end.rows.get().copied().unwrap_or(0)
    }
    fn receivers(&self) -> usize {
        self.receivers
    }
    fn counts(&self) -> Counts {
        self.end.counts.get().copied().unwrap_or_default()
    }
    /// The one pass: every row as the reader hands it over. After an error of `visit`, the
    /// rest of the file is still read, and an error in it is returned instead.
    fn pass(&self, visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>) -> Result<(), Error> {
        let incoming = self
            .incoming
            .lock()
            .ok()
            .and_then(|mut i| i.take())
            .ok_or_else(|| {
                Error::Output(format!("{}: read ahead a second time", self.path.display()))
            })?;
        let mut k = 0;
        let mut failure: Option<Error> = None;
        for message in incoming {
            match message {
                ReadMessage::Rows(rows) if failure.is_none() => {
                    for row in &rows {
                        if let Err(e) = visit(k, row) {
                            failure = Some(e);
                            break;
                        }
                        k += 1;
                        if k % 1024 == 0 {
                            self.progress
                                .fetch_add(1024, std::sync::atomic::Ordering::Relaxed);
                        }
                    }
                }
                ReadMessage::Rows(_) => {}
                ReadMessage::End(Ok(())) => return failure.map_or(Ok(()), Err),
                ReadMessage::End(Err(e)) => return Err(e.into()),
            }
        }
        Err(Error::Output(format!(
            "{}: the reading thread failed",
            self.path.display()
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cells and column names are read without the ASCII whitespace around them; a cell of
    /// whitespace alone is empty.
    #[test]
    fn cells_are_read_without_the_whitespace_around_them() {
        let path = Path::new("spaced.csv");
        let text = " t ,\tv, omega \n 1.5 ,\t-2e-3 ,   \n";
        let mut rows = CsvRows::new(path, text.as_bytes()).unwrap();
        assert_eq!(rows.columns(), ["t", "v", "omega"]);
        let row = rows.next_row().unwrap().unwrap();
        assert_eq!(row.line(), 2);
        assert_eq!(row.cell(0), Cell::Number(1.5));
        assert_eq!(row.cell(1), Cell::Number(-2e-3));
        assert_eq!(row.cell(2), Cell::Empty);
        assert!(rows.next_row().unwrap().is_none());
        // A header of whitespace alone is an empty file.
        assert!(CsvRows::new(path, " \t \n1\n".as_bytes()).is_err());
    }

    /// A row's line is the line it is on, in a CRLF file and after blank lines too (the CSV
    /// reader alone counts the "\n" of a "\r\n" and the blank lines into the row before, and
    /// named line 1 for the first row of a CRLF file).
    #[test]
    fn a_row_is_named_by_its_own_line() {
        let path = Path::new("lines.csv");
        let lines_of = |text: &str| -> Vec<usize> {
            let mut rows = CsvRows::new(path, text.as_bytes()).unwrap();
            let mut lines = Vec::new();
            while let Some(row) = rows.next_row().unwrap() {
                lines.push(row.line());
            }
            lines
        };
        assert_eq!(lines_of("t,v\n1,2\n3,4\n"), [2, 3]);
        assert_eq!(lines_of("t,v\r\n1,2\r\n3,4\r\n"), [2, 3]);
        assert_eq!(lines_of("t,v\r\n1,2\r\n3,4"), [2, 3]);
        assert_eq!(lines_of("t,v\n\n1,2\n\n\n3,4\n"), [3, 6]);
        assert_eq!(lines_of("t,v\r\n\r\n1,2\r\n\n\r\n3,4\r\n"), [3, 6]);
        // A quoted cell's line break belongs to its row; the next row is on the line after.
        assert_eq!(lines_of("t,v\r\n1,\"a\r\nb\"\r\n3,4\r\n"), [2, 4]);
        // A lone '\r' ends a line too (old Mac exports), alone or mixed with the others.
        assert_eq!(lines_of("t,v\r1,2\r3,4\r"), [2, 3]);
        assert_eq!(lines_of("t,v\r\r1,2\r\r\r3,4"), [3, 6]);
        assert_eq!(lines_of("t,v\r\n1,2\r3,4\n5,6\r\n\r7,8\n"), [2, 3, 4, 6]);
        assert_eq!(lines_of("t,v\r1,\"a\rb\"\r3,4\r"), [2, 4]);
        // A ragged row and a bad cell are named at their own lines.
        let ragged = CsvRows::new(path, "t,v\r\n1,2\r\n\r\n3\r\n".as_bytes())
            .and_then(|mut rows| {
                rows.next_row()?;
                rows.next_row().map(|_| ())
            })
            .unwrap_err();
        assert_eq!(
            ragged.to_string(),
            "lines.csv:4:1: ragged row: 1 fields where the header has 2"
        );
        let mut rows = CsvRows::new(path, "t,v\r\n1,2\r\n3,x\r\n".as_bytes()).unwrap();
        rows.next_row().unwrap();
        let row = rows.next_row().unwrap().unwrap();
        assert_eq!(row.error(1, "bad").to_string(), "lines.csv:3:2: bad");
        // Far into a long file (the reader keeps only its last bytes), its lines ending in
        // "\r\n" or in a lone '\r', and a ragged row after a blank line at its end.
        for end in ["\r\n", "\r"] {
            let long: String = std::iter::once(format!("t,v{end}"))
                .chain((0..20_000).map(|k| format!("{k},{k}{end}")))
                .collect();
            let lines = lines_of(&long);
            assert_eq!(lines.len(), 20_000);
            assert!(lines.iter().enumerate().all(|(k, line)| *line == k + 2));
            let ragged = CsvRows::new(path, format!("{long}{end}5{end}").as_bytes())
                .and_then(|mut rows| {
                    while rows.next_row()?.is_some() {}
                    Ok(())
                })
                .unwrap_err();
            assert_eq!(
                ragged.to_string(),
                "lines.csv:20003:1: ragged row: 1 fields where the header has 2",
                "{end:?}"
            );
        }
    }

    /// `Recent` keeps the last RECENT_BYTES bytes it read, whatever the sizes of the reads
    /// (larger than its ring too), and counts the lines left out at an offset it still keeps.
    #[test]
    fn recent_keeps_the_last_bytes_it_read() {
        let text: Vec<u8> = (0..300_000u32)
            .map(|i| match i % 7 {
                0 | 2 => b'\n',
                1 | 4 => b'\r',
                _ if i % 11 == 0 => b'\r',
                _ => b'a',
            })
            .collect();
        // Every lone '\r' before `row` whose next byte is among the first `read`.
        let lone_before = |row: usize, read: usize| {
            (0..row)
                .filter(|&p| p + 1 < read && text[p] == b'\r' && text[p + 1] != b'\n')
                .count()
        };
        // The '\n's in the run of '\r' and '\n' at `offset` and the lone '\r's before the row
        // after that run, among the first `read` bytes.
        let expected = |offset: usize, read: usize| {
            let run = text[offset..read]
                .iter()
                .take_while(|b| matches!(b, b'\r' | b'\n'))
                .count();
            let newlines = text[offset..offset + run]
                .iter()
                .filter(|b| **b == b'\n')
                .count();
            newlines + lone_before(offset + run, read)
        };
        let mut recent = Recent::new(text.as_slice());
        let mut read = 0;
        for size in [1, 7, 8192, 100_000, 3, 65_536, 70_000, 1 << 20]
            .iter()
            .cycle()
        {
            let mut buf = vec![0; *size];
            let n = recent.read(&mut buf).unwrap();
            assert_eq!(&buf[..n], &text[read..read + n]);
            read += n;
            let oldest = read.saturating_sub(RECENT_BYTES);
            let offsets = (oldest..read).step_by(997).chain([oldest, read - n, read]);
            for offset in offsets.filter(|&offset| offset >= oldest) {
                let at = recent.lines_left_out(offset as u64);
                assert_eq!(at, expected(offset, read), "offset {offset} of {read}");
            }
            if n == 0 {
                break;
            }
        }
        assert_eq!(read, text.len());
        // At an offset the ring no longer holds, the run counts nothing, and every lone '\r'
        // read so far is counted.
        assert_eq!(
            recent.lines_left_out(0),
            lone_before(text.len(), text.len())
        );
    }

    /// A record is checked for UTF-8 once; a record with an invalid byte in one cell still
    /// reads its other cells, and that cell reads as U+FFFD (not a number), as cell by cell.
    #[test]
    fn a_cell_of_invalid_utf8_spoils_only_itself() {
        let path = Path::new("latin1.csv");
        let text = b"t,note,v\n0.5,caf\xe9 ,2.5\n 1 , \xce\xbb ,-3\n".to_vec();
        let mut rows = CsvRows::new(path, text.as_slice()).unwrap();
        let row = rows.next_row().unwrap().unwrap();
        assert_eq!(row.cell(0), Cell::Number(0.5));
        assert_eq!(row.text(1), "\u{fffd}");
        assert_eq!(row.cell(1), Cell::NotANumber("\u{fffd}"));
        assert_eq!(row.cell(2), Cell::Number(2.5));
        // A valid multi-byte cell reads as itself, trimmed.
        let row = rows.next_row().unwrap().unwrap();
        assert_eq!(row.line(), 3);
        assert_eq!(row.cell(0), Cell::Number(1.0));
        assert_eq!(row.text(1), "λ");
        assert_eq!(row.cell(2), Cell::Number(-3.0));
        assert!(rows.next_row().unwrap().is_none());
    }
}
