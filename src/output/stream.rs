//! The sink of a streamed run: every record goes, as the estimators make it, to its CSV
//! (`estimates.csv`, `smoothed.csv`, `refined.csv`, written row by row into staged files) and
//! to its summary; a thinned display copy (at most [`DISPLAY_ROWS`] rows per table, with the
//! sensor's exact pose at each) is all that is kept, for the recording and the figures, and
//! not even that for a run with neither. Records made before the record's length is known (a
//! CSV still being read) are held until it is. With a
//! recording, the filter's time series go to it as they are made, [`RECORDING_CHUNK`] displayed
//! rows at a time; the scene and the other tables follow at the end.

use super::StagedFiles;
use super::atomic::BackgroundSync;
use super::csv_files::{Durability, EstimatesWriter, FormattingThread, Written};
use super::recording::FilterSeries;
use super::summary::{Summary, SummaryBuilder};
use crate::error::Error;
use crate::model::{Pose, unicycle_step};
use crate::run::{EstimateTable, Estimator, RecordSink, RunOutput, StepRecord, TableSink};
use crate::scene::Scene;
use nalgebra::Vector2;
use rerun::RecordingStream;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Most rows of a table the recording and the figures show: a longer record is shown at every
/// ⌈rows / DISPLAY_ROWS⌉-th row (and its last), its CSV keeping every row.
pub const DISPLAY_ROWS: usize = 20_000;

/// Displayed rows of the filter's table sent to the recording at a time.
pub const RECORDING_CHUNK: usize = 2048;

/// A CSV's data is synced (on a thread of its own) every time this many more bytes have been
/// written, so that the fsync after its last row, which the run waits for, has only the tail
/// left.
pub const WRITEBACK_BYTES: u64 = 256 * 1024;

/// The durability of a streamed CSV: synced as it grows ([`WRITEBACK_BYTES`]), then fsynced
/// whole after its last row.
struct SyncedAsWritten {
    synced_to: u64,
    background: Option<BackgroundSync>,
}

impl Durability<BufWriter<File>> for SyncedAsWritten {
    fn advance(&mut self, out: &mut BufWriter<File>, written: Written) -> std::io::Result<()> {
        match written {
            Written::SoFar(bytes) if bytes >= self.synced_to + WRITEBACK_BYTES => {
                std::io::Write::flush(out)?;
                if let Some(background) = &self.background {
                    background.request();
                }
                self.synced_to = bytes;
                Ok(())
            }
            Written::SoFar(_) => Ok(()),
            Written::All => {
                if let Some(background) = self.background.take() {
                    background.finish()?;
                }
                out.get_ref().sync_all()
            }
        }
    }
}

/// Opens the recording when its first rows are ready (it may be opening on another thread).
pub type OpenRecording<'a> = Box<dyn FnOnce() -> Result<RecordingStream, Error> + Send + 'a>;

/// The recording of a streamed run, if it has one.
enum Recording<'a> {
    None,
    Opening(OpenRecording<'a>),
    Open(RecordingStream),
}

impl Recording<'_> {
    fn stream(&mut self) -> Result<Option<&RecordingStream>, Error> {
        if let Self::Opening(_) = self {
            let Self::Opening(open) = std::mem::replace(self, Self::None) else {
                unreachable!("just matched")
            };
            *self = Self::Open(open()?);
        }
        Ok(match self {
            Self::Open(stream) => Some(stream),
            _ => None,
        })
    }
}

/// One full-rate table as it streams.
struct Lane {
    estimator: Estimator,
    path: PathBuf,
    writer: FormattingThread<BufWriter<File>>,
    builder: SummaryBuilder,
    display: Vec<StepRecord>,
    rows: usize,
}

/// Writes a run's tables as they stream; see the module documentation.
pub struct StreamSink<'a> {
    out_dir: PathBuf,
    staged: &'a mut StagedFiles,
    scene: &'static Scene,
    names: &'static [&'static str],
    receivers: usize,
    /// The record's length, once known.
    rows: Option<usize>,
    /// Where the length of a record still being read appears.
    row_count: Option<&'a OnceLock<usize>>,
    /// Records made before the length was known, in order.
    pending: Vec<(Estimator, StepRecord)>,
    /// Whether to keep the display copy (for the recording and the figures).
    display: bool,
    stride: usize,
    lanes: Vec<Lane>,
    hypotheses: TableSink,
    pose: Pose,
    /// The previous row's t, V and ω.
    previous: Option<(f64, f64, f64)>,
    poses: Vec<Pose>,
    recording: Recording<'a>,
    series: FilterSeries,
    /// Displayed rows of the filter's table already sent to the recording.
    sent: usize,
}

/// What a streamed run kept: the display tables (dense ones thinned, the hypotheses' tracks
/// whole), the sensor's pose at each display row, and the summary of every full-rate table.
pub struct Streamed {
    /// Display tables, the filter's first.
    pub tables: Vec<EstimateTable>,
    /// Dead-reckoned poses at the filter's display rows.
    pub poses: Vec<Pose>,
    /// Each full-rate table's summary, the filter's first.
    pub summaries: Vec<(Estimator, SummaryBuilder)>,
    /// The recording, the filter's time series sent, the rest still to log.
    pub recording: Option<RecordingStream>,
}

/// The full-rate CSVs of a finished sink, still being written and fsynced on their threads;
/// their staged files count as synced, so the caller must [`Writing::wait`] before committing.
#[must_use = "wait for the CSVs before committing them"]
pub struct Writing {
    tables: Vec<(PathBuf, FormattingThread<BufWriter<File>>)>,
}

impl Writing {
    /// Waits until every CSV is written and on disk; the first failure is the error.
    pub fn wait(self) -> Result<(), Error> {
        for (path, writer) in self.tables {
            writer
                .finish()
                .map_err(|e| Error::Output(format!("{}: cannot write: {e}", path.display())))?;
        }
        Ok(())
    }
}

impl<'a> StreamSink<'a> {
    /// A sink writing into `out_dir` through `staged` for a record of `rows` rows.
    pub fn new(
        out_dir: &Path,
        staged: &'a mut StagedFiles,
        scene: &'static Scene,
        names: &'static [&'static str],
        receivers: usize,
        rows: usize,
    ) -> Self {
        Self {
            out_dir: out_dir.to_path_buf(),
            staged,
            scene,
            names,
            receivers,
            rows: Some(rows),
            row_count: None,
            pending: Vec::new(),
            display: true,
            stride: rows.div_ceil(DISPLAY_ROWS).max(1),
            lanes: Vec::new(),
            hypotheses: TableSink::default(),
            pose: Pose {
                position: Vector2::zeros(),
                heading: 0.0,
            },
            previous: None,
            poses: Vec::new(),
            recording: Recording::None,
            series: FilterSeries::new(names, receivers),
            sent: 0,
        }
    }

    /// Also sends the filter's time series to a recording, opened by `open` when the first
    /// chunk is ready.
    pub fn with_recording(mut self, open: OpenRecording<'a>) -> Self {
        self.recording = Recording::Opening(open);
        self.display = true;
        self
    }

    /// For a record whose length is not known yet (one still being read, as by a
    /// [`crate::experiment::ReadAhead`]): records are held, in order, until `row_count` is set,
    /// since the display stride and each summary's settled half depend on it.
    pub fn with_row_count(mut self, row_count: &'a OnceLock<usize>) -> Self {
        self.rows = None;
        self.row_count = Some(row_count);
        self
    }

    /// Keeps no display copy (unless a recording needs one): for a run without figures or a
    /// recording, whose summaries come from the full-rate tables as they stream.
    pub fn without_display(mut self) -> Self {
        self.display = !matches!(self.recording, Recording::None);
        self
    }

    /// The record's length, if known by now. When it has just become known, the records held
    /// until then are handed on first.
    fn known_rows(&mut self) -> Result<Option<usize>, Error> {
        if self.rows.is_some() {
            return Ok(self.rows);
        }
        let Some(rows) = self.row_count.and_then(|count| count.get().copied()) else {
            return Ok(None);
        };
        self.rows = Some(rows);
        self.stride = rows.div_ceil(DISPLAY_ROWS).max(1);
        for (estimator, record) in std::mem::take(&mut self.pending) {
            self.record_dense(estimator, &record, rows)?;
        }
        Ok(Some(rows))
    }

    /// Sends the filter's displayed rows not yet sent.
    fn send_series(&mut self) -> Result<(), Error> {
        let Some(stream) = self.recording.stream()? else {
            return Ok(());
        };
        if let Some(lane) = self.lanes.iter().find(|l| l.estimator == Estimator::Filter) {
            self.series.send(stream, &lane.display[self.sent..])?;
            self.sent = lane.display.len();
        }
        Ok(())
    }

    fn lane(&mut self, estimator: Estimator, rows: usize) -> Result<&mut Lane, Error> {
        if let Some(i) = self.lanes.iter().position(|l| l.estimator == estimator) {
            return Ok(&mut self.lanes[i]);
        }
        let file = estimator
            .file()
            .ok_or_else(|| Error::Output(format!("{} has no file", estimator.label())))?;
        let target = self.out_dir.join(file);
        let temporary = self.staged.temporary_synced_by_writer(&target)?;
        let out = File::create(&temporary)
            .map_err(|e| Error::Output(format!("{}: cannot write: {e}", target.display())))?;
        let cannot_start =
            |e| Error::Output(format!("{}: cannot start writing: {e}", target.display()));
        let durability = SyncedAsWritten {
            synced_to: 0,
            background: Some(BackgroundSync::start(&out).map_err(cannot_start)?),
        };
        let writer = FormattingThread::spawn_durable(
            EstimatesWriter::new(
                BufWriter::with_capacity(1 << 16, out),
                self.scene,
                self.names,
                self.receivers,
            ),
            durability,
        )
        .map_err(cannot_start)?;
        self.lanes.push(Lane {
            estimator,
            path: target,
            writer,
            builder: SummaryBuilder::for_table(self.scene, self.names.len(), self.receivers, rows),
            display: Vec::with_capacity(if self.display {
                rows.min(DISPLAY_ROWS) + 1
            } else {
                0
            }),
            rows: 0,
        });
        Ok(self.lanes.last_mut().expect("just pushed"))
    }

    /// Flushes the CSVs (and fsyncs them), sends the last of the filter's series, and returns
    /// what was kept.
    pub fn finish(self) -> Result<Streamed, Error> {
        let (streamed, writing) = self.finish_writing_later()?;
        writing.wait()?;
        Ok(streamed)
    }

    /// [`StreamSink::finish`] without waiting for the CSVs' threads, which go on writing the last
    /// rows and fsyncing the files while the caller makes the run's other outputs; the caller
    /// must [`Writing::wait`] before committing.
    #[must_use = "wait for the CSVs before committing them"]
    pub fn finish_writing_later(mut self) -> Result<(Streamed, Writing), Error> {
        if self.known_rows()?.is_none() && !self.pending.is_empty() {
            return Err(Error::Output(
                "the record's length was never known: its rows were not written".into(),
            ));
        }
        self.send_series()?;
        let recording = match self.recording {
            Recording::Open(stream) => Some(stream),
            _ => None,
        };
        let mut tables = Vec::new();
        let mut summaries = Vec::new();
        let mut writing = Writing { tables: Vec::new() };
        for mut lane in self.lanes {
            let path = lane.path;
            lane.writer
                .close()
                .map_err(|e| Error::Output(format!("{}: cannot write: {e}", path.display())))?;
            writing.tables.push((path, lane.writer));
            tables.push(EstimateTable {
                estimator: lane.estimator,
                records: lane.display,
            });
            summaries.push((lane.estimator, lane.builder));
        }
        tables.extend(self.hypotheses.tables);
        let streamed = Streamed {
            tables,
            poses: self.poses,
            summaries,
            recording,
        };
        Ok((streamed, writing))
    }
}

impl StreamSink<'_> {
    /// A record of a full-rate table of a record of `rows` rows.
    fn record_dense(
        &mut self,
        estimator: Estimator,
        record: &StepRecord,
        rows: usize,
    ) -> Result<(), Error> {
        let stride = self.stride;
        if estimator == Estimator::Filter && self.display {
            // The sensor's pose, dead-reckoned over every row (as `dead_reckoned_poses`).
            if let Some((t, v, omega)) = self.previous {
                self.pose = unicycle_step(&self.pose, v, omega, record.t - t);
            }
            self.previous = Some((record.t, record.v, record.omega));
        }
        let (pose, display) = (self.pose, self.display);
        let lane = self.lane(estimator, rows)?;
        let k = lane.rows;
        lane.writer
            .push(record)
            .map_err(|e| Error::Output(format!("{}: cannot write: {e}", lane.path.display())))?;
        lane.builder.push(record);
        let shown = display && (k % stride == 0 || k + 1 == rows);
        if shown {
            lane.display.push(*record);
        }
        lane.rows += 1;
        let displayed = lane.display.len();
        if shown && estimator == Estimator::Filter {
            self.poses.push(pose);
            if !matches!(self.recording, Recording::None)
                && displayed >= self.sent + RECORDING_CHUNK
            {
                self.send_series()?;
            }
        }
        Ok(())
    }
}

impl RecordSink for StreamSink<'_> {
    fn record(&mut self, estimator: Estimator, record: &StepRecord) -> Result<(), Error> {
        if !estimator.dense() {
            return self.hypotheses.record(estimator, record);
        }
        match self.known_rows()? {
            Some(rows) => self.record_dense(estimator, record, rows),
            None => {
                self.pending.push((estimator, *record));
                Ok(())
            }
        }
    }
}

/// The summaries of a streamed run, at `runtime_s`.
pub fn summaries_of(
    output: &RunOutput,
    builders: &[(Estimator, SummaryBuilder)],
    runtime_s: f64,
) -> Vec<(Estimator, Summary)> {
    builders
        .iter()
        .map(|(e, b)| (*e, b.finish(output, runtime_s)))
        .collect()
}
