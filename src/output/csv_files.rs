//! CSV sinks: `estimates.csv` (SPEC §5: `t`, each state, `sd_<state>`, `pred_i1 … pred_im`,
//! `nis`, and with truth `err_<state>` and `position_error`) and the simulator's input CSV
//! (`t, v, omega, i1 … im, true_<state>`). Numbers are written in their shortest round-trip form
//! in Ryū's notation (e.g. `0.0074221`, `2e-7`, `1e16`); a missing NIS or current is an empty
//! cell, never NaN.

use crate::experiment::Experiment;
use crate::run::{StepRecord, position_error, state_error};
use crate::scene::Scene;
use std::io::Write;

/// The shortest round-trip text of finite doubles in Ryū's notation: Żmij's digits, which are
/// Ryū's (both give the shortest digits that read back to the same double, the closest of
/// those when several are as short), and Żmij's notation but for the `+` it writes in a
/// positive exponent (`1e+16`, where Ryū writes `1e16`). Żmij formats this crate's tables in
/// about two thirds of Ryū's time; the test below holds the two to the same bytes.
struct NumberText(zmij::Buffer);

impl NumberText {
    fn new() -> Self {
        Self(zmij::Buffer::new())
    }

    /// Appends finite `value` to `text`.
    fn push_to(&mut self, value: f64, text: &mut String) {
        let formatted = self.0.format_finite(value);
        // Below 10¹⁵ no exponent is positive; above, drop the `+` (the only one a number has).
        if value.abs() < 1e15 {
            text.push_str(formatted);
        } else {
            text.extend(formatted.chars().filter(|&c| c != '+'));
        }
    }
}

/// A CSV text under construction, one finite number or empty cell at a time.
struct CsvText {
    text: String,
    number: NumberText,
}

impl CsvText {
    fn with_header(columns: &[String], rows: usize) -> Self {
        let mut text = String::with_capacity((rows + 1) * columns.len() * 22);
        text.push_str(&columns.join(","));
        text.push('\n');
        Self {
            text,
            number: NumberText::new(),
        }
    }

    /// Appends `value` (a leading comma unless `first`).
    fn cell(&mut self, value: f64, first: bool) {
        if !first {
            self.text.push(',');
        }
        self.number.push_to(value, &mut self.text);
    }

    fn cells<'a>(&mut self, values: impl IntoIterator<Item = &'a f64>) {
        for v in values {
            self.cell(*v, false);
        }
    }

    fn empty_cell(&mut self) {
        self.text.push(',');
    }

    fn end_row(&mut self) {
        self.text.push('\n');
    }
}

/// The header of `estimates.csv` for a scene's states and m receivers.
pub fn estimates_columns(names: &[&str], receivers: usize, with_truth: bool) -> Vec<String> {
    let mut columns: Vec<String> = vec!["t".into()];
    columns.extend(names.iter().map(|s| s.to_string()));
    columns.extend(names.iter().map(|s| format!("sd_{s}")));
    columns.extend((1..=receivers).map(|k| format!("pred_i{k}")));
    columns.push("nis".into());
    if with_truth {
        columns.extend(names.iter().map(|s| format!("err_{s}")));
        columns.push("position_error".into());
    }
    columns
}

/// Appends one row of `estimates.csv` for `r` to `csv`.
fn estimate_row(csv: &mut CsvText, scene: &Scene, n: usize, receivers: usize, r: &StepRecord) {
    csv.cell(r.t, true);
    csv.cells(
        r.state[..n]
            .iter()
            .chain(&r.sd[..n])
            .chain(&r.predicted[..receivers]),
    );
    match r.nis {
        Some(nis) => csv.cell(nis, false),
        None => csv.empty_cell(),
    }
    if let Some(truth) = &r.truth {
        for (i, (estimate, true_value)) in r.state[..n].iter().zip(&truth[..n]).enumerate() {
            csv.cell(state_error(scene, i, *estimate, *true_value), false);
        }
        csv.cell(position_error(scene, &r.state[..n], &truth[..n]), false);
    }
    csv.end_row();
}

/// The text of `estimates.csv` for the records of a run.
pub fn estimates_csv(
    scene: &Scene,
    names: &[&str],
    receivers: usize,
    records: &[StepRecord],
) -> String {
    let n = names.len();
    let with_truth = records.first().is_some_and(|r| r.truth.is_some());
    let mut csv = CsvText::with_header(
        &estimates_columns(names, receivers, with_truth),
        records.len(),
    );
    for r in records {
        estimate_row(&mut csv, scene, n, receivers, r);
    }
    csv.text
}

/// `estimates.csv` (or `smoothed.csv`, `refined.csv`) written row by row as the estimator
/// makes them: the same bytes as [`estimates_csv`], in bounded memory.
pub struct EstimatesWriter<W: Write> {
    out: W,
    scene: &'static Scene,
    names: Vec<String>,
    receivers: usize,
    started: bool,
    line: CsvText,
    written: u64,
}

impl<W: Write> EstimatesWriter<W> {
    /// A writer into `out` for a scene's state `names` and m receivers; the header is written
    /// with the first row (its truth columns follow that row's).
    pub fn new(out: W, scene: &'static Scene, names: &[&str], receivers: usize) -> Self {
        Self {
            out,
            scene,
            names: names.iter().map(|s| s.to_string()).collect(),
            receivers,
            started: false,
            line: CsvText {
                text: String::with_capacity(1024),
                number: NumberText::new(),
            },
            written: 0,
        }
    }

    /// The bytes written so far (some may still sit in `out`'s buffer).
    pub fn written(&self) -> u64 {
        self.written
    }

    /// The output, to flush it (or more) between rows.
    pub fn output_mut(&mut self) -> &mut W {
        &mut self.out
    }

    /// Writes the row of `r`.
    pub fn push(&mut self, r: &StepRecord) -> std::io::Result<()> {
        self.line.text.clear();
        if !self.started {
            let names: Vec<&str> = self.names.iter().map(String::as_str).collect();
            self.line
                .text
                .push_str(&estimates_columns(&names, self.receivers, r.truth.is_some()).join(","));
            self.line.text.push('\n');
            self.started = true;
        }
        estimate_row(
            &mut self.line,
            self.scene,
            self.names.len(),
            self.receivers,
            r,
        );
        self.written += self.line.text.len() as u64;
        self.out.write_all(self.line.text.as_bytes())
    }

    /// Flushes and returns the output.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// How much of a [`FormattingThread`]'s output is written when its [`Durability`] is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Written {
    /// This many bytes so far, after a batch (some may sit in the output's buffer).
    SoFar(u64),
    /// Every row, and the output flushed.
    All,
}

/// What a [`FormattingThread`] does to make its output durable, on its own thread: called after
/// every batch and once after the last row, with how much is [`Written`].
pub trait Durability<W>: Send + 'static {
    /// Called as the output grows and once at its end.
    fn advance(&mut self, out: &mut W, written: Written) -> std::io::Result<()>;
}

impl<W, F: FnMut(&mut W, Written) -> std::io::Result<()> + Send + 'static> Durability<W> for F {
    fn advance(&mut self, out: &mut W, written: Written) -> std::io::Result<()> {
        self(out, written)
    }
}

/// Records a [`FormattingThread`] takes at a time: with two batches queued and one filling, at
/// most three batches (about 330 kB) are in flight whatever the record's length. Small, so that
/// the last batch, formatted after the estimator has finished, is short.
pub const FORMATTED_BATCH: usize = 256;

/// An [`EstimatesWriter`] on a thread of its own: records are handed over in batches of
/// [`FORMATTED_BATCH`] through a channel of two, so that formatting the numbers (a third of a
/// single filter's run) overlaps the estimator that makes them. The bytes are those of
/// [`EstimatesWriter`]; an I/O error surfaces at the next batch or at [`FormattingThread::finish`].
/// [`FormattingThread::spawn_durable`] also has the thread make its output durable as it goes
/// ([`Durability`]): so that this overlaps the estimator and whatever the caller does after
/// [`FormattingThread::close`].
pub struct FormattingThread<W: Write + Send + 'static> {
    batch: Vec<StepRecord>,
    batches: Option<std::sync::mpsc::SyncSender<Vec<StepRecord>>>,
    emptied: std::sync::mpsc::Receiver<Vec<StepRecord>>,
    worker: Option<std::thread::JoinHandle<std::io::Result<W>>>,
}

impl<W: Write + Send + 'static> FormattingThread<W> {
    /// Starts the thread, writing `writer`'s rows into its output.
    pub fn spawn(writer: EstimatesWriter<W>) -> std::io::Result<Self> {
        Self::spawn_durable(writer, |_: &mut W, _: Written| Ok(()))
    }

    /// [`FormattingThread::spawn`], the thread calling `durability` on the output after every
    /// batch and, flushed, after the last row (to fsync a file, say).
    pub fn spawn_durable(
        writer: EstimatesWriter<W>,
        mut durability: impl Durability<W>,
    ) -> std::io::Result<Self> {
        let (batches, incoming) = std::sync::mpsc::sync_channel::<Vec<StepRecord>>(2);
        let (recycle, emptied) = std::sync::mpsc::channel();
        let worker = std::thread::Builder::new()
            .name("estimates-csv".into())
            .spawn(move || {
                let mut writer = writer;
                for mut batch in incoming {
                    for record in &batch {
                        writer.push(record)?;
                    }
                    batch.clear();
                    // The sink may be gone already; the buffer is then dropped.
                    let _ = recycle.send(batch);
                    let written = writer.written();
                    durability.advance(writer.output_mut(), Written::SoFar(written))?;
                }
                let mut out = writer.finish()?;
                durability.advance(&mut out, Written::All)?;
                Ok(out)
            })?;
        Ok(Self {
            batch: Vec::with_capacity(FORMATTED_BATCH),
            batches: Some(batches),
            emptied,
            worker: Some(worker),
        })
    }

    /// Queues the row of `r` (an error after [`FormattingThread::close`]).
    pub fn push(&mut self, r: &StepRecord) -> std::io::Result<()> {
        self.batch.push(*r);
        if self.batch.len() >= FORMATTED_BATCH {
            self.hand_over()?;
        }
        Ok(())
    }

    fn hand_over(&mut self) -> std::io::Result<()> {
        let next = self
            .emptied
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(FORMATTED_BATCH));
        let full = std::mem::replace(&mut self.batch, next);
        let Some(batches) = self.batches.as_ref() else {
            return Err(std::io::Error::other(
                "rows pushed after the table was closed",
            ));
        };
        if batches.send(full).is_ok() {
            Ok(())
        } else {
            // The thread stopped: its error is the one to report.
            self.join().map(|_| ())
        }
    }

    fn join(&mut self) -> std::io::Result<W> {
        self.batches = None;
        match self.worker.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(std::io::Error::other("the formatting thread failed")),
            None => Err(std::io::Error::other("the formatting thread has stopped")),
        }
    }

    /// Hands over the last rows and lets the thread finish (flush, then `then`) without
    /// waiting for it; an error surfaces at [`FormattingThread::finish`].
    pub fn close(&mut self) -> std::io::Result<()> {
        if !self.batch.is_empty() {
            self.hand_over()?;
        }
        self.batches = None;
        Ok(())
    }

    /// Writes the last rows, flushes, waits for the thread and returns the output.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.close()?;
        self.join()
    }
}

/// The text of an input CSV for an experiment, with its truth columns.
pub fn experiment_csv(experiment: &Experiment, names: &[&str]) -> String {
    let m = experiment.receivers;
    let mut columns: Vec<String> = vec!["t".into(), "v".into(), "omega".into()];
    columns.extend((1..=m).map(|k| format!("i{k}")));
    if experiment.truth.is_some() {
        columns.extend(names.iter().map(|s| format!("true_{s}")));
    }
    let mut csv = CsvText::with_header(&columns, experiment.rows());
    for k in 0..experiment.rows() {
        csv.cell(experiment.t[k], true);
        csv.cells([experiment.v[k], experiment.omega[k]].iter());
        match experiment.currents(k) {
            Some(currents) => csv.cells(currents),
            None => (0..m).for_each(|_| csv.empty_cell()),
        }
        if let Some(truth) = experiment.truth(k) {
            csv.cells(truth);
        }
        csv.end_row();
    }
    csv.text
}

#[cfg(test)]
mod tests {
    use super::NumberText;
    use rand::{Rng, SeedableRng};

    fn text_of(value: f64) -> String {
        let mut text = String::new();
        NumberText::new().push_to(value, &mut text);
        text
    }

    /// Ryū, the notation's oracle, and the text written agree to the byte: on every power of ten
    /// from 10⁻³²⁴ to 10³⁰⁸ and its three neighbours each side (where the notation switches
    /// from decimals to an exponent, and where shortest digits are hardest), on subnormals and
    /// the extremes, and on 300,000 doubles drawn (random bits, and random digits at every
    /// magnitude from 10⁻¹² to 10¹⁸), each with both signs.
    #[test]
    fn numbers_are_written_as_ryu_writes_them() {
        let mut ryu = ryu::Buffer::new();
        let mut values = vec![
            0.0,
            1.0,
            0.1,
            2e-7,
            5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            1e15,
            1e16,
        ];
        for exponent in -324..=308 {
            let bits = 10f64.powi(exponent).to_bits();
            values.extend((bits.saturating_sub(3)..=bits + 3).map(f64::from_bits));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..100_000 {
            values.push(f64::from_bits(rng.random::<u64>()));
            values.push(rng.random::<f64>() * 10f64.powi(rng.random_range(-12..=18)));
            values.push(rng.random_range(-1_000_000_i64..=1_000_000) as f64 * 1e-6);
        }
        let mut checked = 0;
        for value in values.into_iter().filter(|v| v.is_finite()) {
            for v in [value, -value] {
                assert_eq!(text_of(v), ryu.format_finite(v), "{v:e}");
                checked += 1;
            }
        }
        assert!(checked > 600_000, "{checked}");
    }
}
