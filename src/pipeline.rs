//! A whole `elocate run` for one scenario: load and validate the scenario, check the CSV, run
//! the estimators over it (held in memory when short, read again at each pass when long, or,
//! for the single filter, read ahead on another thread as it filters), and write
//! `estimates.csv` (row by row), `summary.json`, `recording.rrd` (and figures) to the output
//! folder, all renamed into place only once every part has succeeded; and the progress bar of a
//! long run on a terminal.

use crate::error::{Error, InputError, Location};
use crate::experiment::{Counts, CsvSource, Experiment, ReadAhead, Row, Rows, read_experiment};
use crate::output::stream::{StreamSink, summaries_of};
use crate::output::summary::{RunSummary, SummaryBuilder, run_summary_of};
use crate::output::{StagedFiles, Summary, plots, recording};
use crate::provenance::Provenance;
use crate::run::{Estimator, RunOptions, RunOutput, run_into};
use crate::scenario::{Scenario, Search};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

/// What to run and where to write it.
#[derive(Debug, Clone, Default)]
pub struct RunRequest {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Overrides the scenario's `data`.
    pub data: Option<PathBuf>,
    /// Output folder (default `out/<scenario stem>/`).
    pub out: Option<PathBuf>,
    /// `--set KEY=VALUE` overrides.
    pub overrides: Vec<String>,
    /// Run the RTS smoother and write `smoothed.csv`.
    pub smooth: bool,
    /// Fit the static world and write `refined.csv`.
    pub refine: bool,
    /// Write `recording.rrd`.
    pub recording: bool,
    /// Write SVG figures.
    pub plots: bool,
    /// Draw a progress bar on stderr (a terminal) for a run that takes over a second.
    pub progress: bool,
    /// Hold records of at most this many rows in memory (default [`IN_MEMORY_ROWS`]); `Some(0)`
    /// streams every record.
    pub in_memory_rows: Option<usize>,
}

/// What a run wrote.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The validated scenario.
    pub scenario: Scenario,
    /// The output folder.
    pub out_dir: PathBuf,
    /// The filter's summary.
    pub summary: Summary,
    /// The smoother's summary, with `--smooth`.
    pub smoothed_summary: Option<Summary>,
    /// The refinement's summary, with `--refine`.
    pub refined_summary: Option<Summary>,
    /// The Cramér–Rao bound on the final centre (m), with `--refine`.
    pub crlb_position: Option<f64>,
    /// Warnings about consistency and ambiguity, also in `summary.json`.
    pub warnings: Vec<String>,
    /// Whether the bank found the result ambiguous.
    pub ambiguous: bool,
    /// Hypotheses the bank ran (0 with `search = "off"`).
    pub hypotheses: usize,
    /// Columns of the CSV that were ignored.
    pub ignored_columns: Vec<String>,
    /// Covariance repairs made.
    pub repairs: u64,
    /// What the record lacks.
    pub missing: crate::run::MissingCounts,
    /// Where the run came from (also in `summary.json`).
    pub provenance: Provenance,
}

/// The default output folder of a scenario file: `out/<stem>/`.
pub fn default_out_dir(scenario: &Path) -> PathBuf {
    Path::new("out").join(crate::scenario::stem_of(scenario))
}

/// The CSV a scenario runs on: `--data`, else its `data` key.
pub fn data_path(scenario: &Scenario, data: Option<&Path>) -> Result<PathBuf, InputError> {
    data.map(Path::to_path_buf)
        .or_else(|| scenario.data.clone())
        .ok_or_else(|| {
            InputError::at(
                Location::WholeFile(scenario.path.clone()),
                "no input CSV: give --data or set `data` in the scenario",
            )
        })
}

/// Loads the experiment of a scenario.
pub fn load_experiment(scenario: &Scenario, data: Option<&Path>) -> Result<Experiment, InputError> {
    read_experiment(
        &data_path(scenario, data)?,
        scenario.receivers(),
        scenario.state_names(),
    )
}

/// Records of at most this many rows are held in memory once checked (8·(3 + m + n) + 1 bytes a
/// row: 25 MB for a corner at this length) rather than parsed again at every pass; longer ones
/// stream.
pub const IN_MEMORY_ROWS: usize = 250_000;

/// Runs one scenario end to end, streaming: the CSV is checked in one pass and read again by
/// each estimator's pass (the bank's, the filter's), or, for the single filter of a record of
/// up to [`READ_AHEAD_ROWS`] rows, read ahead as it filters; each output row is written as it
/// is made, and at most a thinned display copy is kept for the recording and the figures, so
/// that memory stays bounded whatever the record's length. With `--smooth` or `--refine` the
/// record is held in memory (the backward pass and the fit need every row) but the outputs
/// still stream. The inputs are hashed on another thread while the CSV is checked, and the
/// recording file is opened on another while the estimators run.
pub fn execute_run(request: &RunRequest) -> Result<RunReport, Error> {
    let started = Instant::now();
    let scenario = Scenario::load(&request.scenario, &request.overrides)?;
    let out_dir = request
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&scenario.path));
    let data = data_path(&scenario, request.data.as_deref())?;
    let progress = Progress::start(request.progress, &scenario.path);
    // The scenario's and the CSV's SHA-256, made on another core while the CSV is checked.
    let hashing = {
        let (scenario, data, overrides) =
            (scenario.clone(), data.clone(), request.overrides.clone());
        std::thread::spawn(move || Provenance::of(&scenario, Some(&data), &overrides))
    };
    // The single filter reads a file of up to READ_AHEAD_ROWS rows as it is parsed.
    let most = READ_AHEAD_ROWS.min(request.in_memory_rows.unwrap_or(IN_MEMORY_ROWS)) as u64;
    let read_ahead = scenario.filter.search == Search::Off
        && !(request.smooth || request.refine)
        && ReadAhead::estimated_rows(&data).is_some_and(|rows| rows <= most);
    let result = (|| {
        if read_ahead {
            let source = ReadAhead::start(
                &data,
                scenario.receivers(),
                scenario.state_names(),
                progress.counter(),
                progress.total.clone(),
            )?;
            let run = execute_streamed(
                request,
                &scenario,
                &out_dir,
                hashing,
                Input::ReadAhead(&source),
                started,
            );
            // A failure before or beside the pass (an output that could not be staged) gives
            // way to an error in the CSV, as if the CSV had been checked first.
            return match run {
                Err(e) if !matches!(e, Error::Input(_)) => Err(source.finish().err().unwrap_or(e)),
                run => run,
            };
        }
        let (source, kept) = CsvSource::open_keeping(
            &data,
            scenario.receivers(),
            scenario.state_names(),
            progress.counter(),
            request.in_memory_rows.unwrap_or(IN_MEMORY_ROWS),
        )?;
        let loaded = kept.is_none() && (request.smooth || request.refine);
        let memory = match (kept, loaded) {
            (Some(kept), _) => Some(kept),
            (None, true) => Some(source.load()?),
            (None, false) => None,
        };
        // The check, the bank's three passes (its path, its scored rows, its filters), the
        // filter's, and the load for the smoother or the fit.
        let passes = match scenario.filter.search {
            Search::Off => 1,
            Search::Bank { .. } => 4,
        } + u64::from(loaded);
        progress.expect(source.rows() as u64 * (passes + 1));
        execute_streamed(
            request,
            &scenario,
            &out_dir,
            hashing,
            Input::Checked {
                source: &source,
                memory: memory.as_ref(),
            },
            started,
        )
    })();
    progress.finish();
    result
}

/// Records of up to this many rows (estimated from the file's first 64 KiB; at most
/// `in_memory_rows` too) are read by a single filter as they are parsed ([`ReadAhead`]). The
/// rows parsed ahead of the filter (160 bytes each) and the records it makes before the reader
/// has reached the end (about a quarter of them, 424 bytes each) are held: some 27 MB at most.
/// Longer ones are checked in a pass of their own first.
pub const READ_AHEAD_ROWS: usize = 100_000;

/// The record of a run as the estimators read it.
#[derive(Clone, Copy)]
enum Input<'a> {
    /// Checked in a pass of its own (and held in memory when short or when the smoother or the
    /// refinement needs it).
    Checked {
        source: &'a CsvSource,
        memory: Option<&'a Experiment>,
    },
    /// Read as the single filter goes.
    ReadAhead(&'a ReadAhead),
}

fn execute_streamed(
    request: &RunRequest,
    scenario: &Scenario,
    out_dir: &Path,
    hashing: std::thread::JoinHandle<Result<Provenance, InputError>>,
    input: Input<'_>,
    started: Instant,
) -> Result<RunReport, Error> {
    let mut staged = StagedFiles::new();
    let recording_file = match request.recording {
        true => Some(staged.temporary_for(&out_dir.join("recording.rrd"))?),
        false => None,
    };
    let (output, summaries, provenance) = std::thread::scope(|scope| -> Result<_, Error> {
        let opening = recording_file
            .as_deref()
            .map(|path| scope.spawn(move || recording::open_recording(path, scenario.scene)));
        let (rows, memory, progress): (&dyn Rows, _, _) = match input {
            Input::Checked { source, memory } => (source, memory, source.progress.clone()),
            Input::ReadAhead(source) => (source, None, Default::default()),
        };
        let mut sink = StreamSink::new(
            out_dir,
            &mut staged,
            scenario.scene,
            scenario.state_names(),
            scenario.receivers(),
            rows.rows(),
        );
        if let Input::ReadAhead(source) = input {
            sink = sink.with_row_count(source.row_count());
        }
        if !(request.recording || request.plots) {
            sink = sink.without_display();
        }
        if let Some(handle) = opening {
            sink = sink.with_recording(Box::new(move || {
                handle.join().unwrap_or_else(|_| {
                    Err(Error::Output(
                        "recording: the recording thread failed".into(),
                    ))
                })
            }));
        }
        let counted = memory.map(|experiment| Counted {
            rows: experiment,
            counter: progress,
        });
        let rows: &dyn Rows = match &counted {
            Some(counted) => counted,
            None => rows,
        };
        let mut output = run_into(
            scenario,
            rows,
            memory,
            RunOptions {
                smooth: request.smooth,
                refine: request.refine,
            },
            &mut sink,
        )?;
        let (streamed, writing) = sink.finish_writing_later()?;
        output.tables = streamed.tables;
        output.display_poses = Some(streamed.poses);
        let provenance = hashing.join().unwrap_or_else(|_| {
            Err(InputError::at(
                Location::WholeFile(scenario.path.clone()),
                "the hashing thread failed",
            ))
        })?;
        let summaries = write_outputs(
            &output,
            &streamed.summaries,
            out_dir,
            request,
            streamed.recording,
            &mut staged,
            started,
            &provenance,
        )?;
        writing.wait()?;
        Ok((output, summaries, provenance))
    })?;
    staged.commit()?;
    Ok(RunReport {
        scenario: scenario.clone(),
        out_dir: out_dir.to_path_buf(),
        smoothed_summary: summaries.of(Estimator::Smoother).cloned(),
        refined_summary: summaries.of(Estimator::Refinement).cloned(),
        crlb_position: output.crlb.as_ref().map(|c| c.position),
        warnings: summaries.warnings.clone(),
        ambiguous: output.search.as_ref().is_some_and(|s| s.ambiguous),
        hypotheses: output.search.as_ref().map_or(0, |s| s.hypotheses.len()),
        summary: summaries.filter,
        ignored_columns: match input {
            Input::Checked { source, .. } => source.ignored.clone(),
            Input::ReadAhead(source) => source.ignored().to_vec(),
        },
        repairs: output.repairs,
        missing: output.missing,
        provenance,
    })
}

/// Writes the outputs of a run that are made at its end into `out_dir` as staged files
/// (committed by the caller): the rest of the recording into `stream` (if any; the sink has sent
/// the filter's time series) on this thread, the figures
/// on another, then `summary.json` (from the full-rate tables' `summaries`) with the run time
/// so far and the run's `provenance`. Returns the summaries.
#[allow(clippy::too_many_arguments)]
pub fn write_outputs(
    output: &RunOutput,
    summaries: &[(Estimator, SummaryBuilder)],
    out_dir: &Path,
    request: &RunRequest,
    stream: Option<rerun::RecordingStream>,
    staged: &mut StagedFiles,
    started: Instant,
    provenance: &Provenance,
) -> Result<RunSummary, Error> {
    let files = std::thread::scope(|scope| -> Result<_, Error> {
        let figures = request.plots.then(|| {
            scope.spawn(|| -> Result<Vec<(PathBuf, String)>, Error> {
                Ok(plots::figures(output)?
                    .into_iter()
                    .map(|(name, svg)| (out_dir.join(name), svg))
                    .collect())
            })
        });
        if let Some(stream) = stream {
            recording::log_provenance(&stream, &provenance.to_markdown())?;
            recording::log_after_series(&stream, output)?;
            recording::close_recording(stream)?;
        }
        match figures {
            Some(figures) => figures
                .join()
                .unwrap_or_else(|_| Err(Error::Output("the output thread failed".into()))),
            None => Ok(Vec::new()),
        }
    })?;
    for (path, text) in files {
        staged.write(&path, text.as_bytes())?;
    }
    let mut summary = run_summary_of(
        output,
        summaries_of(output, summaries, started.elapsed().as_secs_f64()),
    );
    if let Some(object) = summary.json.as_object_mut() {
        object.insert("provenance".into(), provenance.to_json());
    }
    let text = serde_json::to_string_pretty(&summary.json)
        .map_err(|e| Error::Output(format!("summary.json: {e}")))?;
    staged.write(&out_dir.join("summary.json"), text.as_bytes())?;
    Ok(summary)
}

/// The progress bar of a run on a terminal: drawn on stderr once the run has taken a second,
/// from the rows its passes have read; nothing on a pipe.
struct Progress {
    counter: Arc<AtomicU64>,
    total: Arc<AtomicU64>,
    done: Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// A record in memory whose passes count the rows they read (for the progress bar).
struct Counted<'a> {
    rows: &'a Experiment,
    counter: Arc<AtomicU64>,
}

impl Rows for Counted<'_> {
    fn path(&self) -> &Path {
        self.rows.path()
    }
    fn rows(&self) -> usize {
        Rows::rows(self.rows)
    }
    fn receivers(&self) -> usize {
        Rows::receivers(self.rows)
    }
    fn counts(&self) -> Counts {
        self.rows.counts()
    }
    fn pass(&self, visit: &mut dyn FnMut(usize, &Row) -> Result<(), Error>) -> Result<(), Error> {
        self.rows.pass(&mut |k, row| {
            if k % 1024 == 1023 {
                self.counter.fetch_add(1024, Ordering::Relaxed);
            }
            visit(k, row)
        })
    }
}

/// The bars of the runs in progress, drawn together.
fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

impl Progress {
    fn start(terminal: bool, scenario: &Path) -> Self {
        let counter = Arc::new(AtomicU64::new(0));
        let total = Arc::new(AtomicU64::new(0));
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let thread = terminal.then(|| {
            let (counter, total, done) = (counter.clone(), total.clone(), done.clone());
            let name = crate::scenario::stem_of(scenario);
            std::thread::spawn(move || {
                let begun = Instant::now();
                let mut bar: Option<ProgressBar> = None;
                while !done.load(Ordering::Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(100));
                    if begun.elapsed().as_secs_f64() < 1.0 {
                        continue;
                    }
                    let bar = bar.get_or_insert_with(|| {
                        let bar = bars().add(ProgressBar::new(0));
                        bar.set_style(
                            ProgressStyle::with_template(
                                "{prefix} [{bar:40}] {percent:>3}% rows read {human_pos}/{human_len}, {eta} left",
                            )
                            .unwrap_or_else(|_| ProgressStyle::default_bar()),
                        );
                        bar.set_prefix(name.clone());
                        bar
                    });
                    let total = total.load(Ordering::Relaxed);
                    let read = counter.load(Ordering::Relaxed);
                    bar.set_length(total.max(read));
                    bar.set_position(read);
                }
                if let Some(bar) = bar {
                    bar.finish_and_clear();
                }
            })
        });
        Self {
            counter,
            total,
            done,
            thread,
        }
    }

    fn counter(&self) -> Arc<AtomicU64> {
        self.counter.clone()
    }

    fn expect(&self, rows: u64) {
        self.total.store(rows, Ordering::Relaxed);
    }

    fn finish(mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
