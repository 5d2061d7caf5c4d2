//! A whole `elocate run` for one scenario: load and validate the scenario, read the CSV, run the
//! filter, and write `estimates.csv`, `summary.json`, `recording.rrd` (and figures) to the output
//! folder, all renamed into place only once every part has succeeded.

use crate::error::{Error, InputError, Location};
use crate::experiment::{Experiment, read_experiment};
use crate::output::summary::{RunSummary, run_summary};
use crate::output::{StagedFiles, Summary, estimates_csv, plots, recording};
use crate::provenance::Provenance;
use crate::run::{Estimator, RunOptions, RunOutput, run};
use crate::scenario::Scenario;
use std::path::{Path, PathBuf};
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

/// Runs one scenario end to end. Both cores work: the recording file is opened while the CSV is
/// read and the filter runs, and the text outputs are formatted while the recording is encoded.
pub fn execute_run(request: &RunRequest) -> Result<RunReport, Error> {
    let started = Instant::now();
    let scenario = Scenario::load(&request.scenario, &request.overrides)?;
    let out_dir = request
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&scenario.path));
    let mut staged = StagedFiles::new();
    let recording_file = match request.recording {
        true => Some(staged.temporary_for(&out_dir.join("recording.rrd"))?),
        false => None,
    };
    let (experiment, output, (summaries, provenance)) =
        std::thread::scope(|scope| -> Result<_, Error> {
            let opening = recording_file
                .as_deref()
                .map(|path| scope.spawn(move || recording::open_recording(path, scenario.scene)));
            // The scenario's and the CSV's SHA-256, made while the CSV is read and filtered.
            let hashing = scope.spawn(|| {
                let data = data_path(&scenario, request.data.as_deref())?;
                Provenance::of(&scenario, Some(&data), &request.overrides)
            });
            let experiment = load_experiment(&scenario, request.data.as_deref())?;
            let output = run(
                &scenario,
                &experiment,
                RunOptions {
                    smooth: request.smooth,
                    refine: request.refine,
                },
            )?;
            let stream = opening
                .map(|handle| {
                    handle.join().unwrap_or_else(|_| {
                        Err(Error::Output(
                            "recording: the recording thread failed".into(),
                        ))
                    })
                })
                .transpose()?;
            let provenance = hashing.join().unwrap_or_else(|_| {
                Err(InputError::at(
                    Location::WholeFile(scenario.path.clone()),
                    "the hashing thread failed",
                ))
            })?;
            let summaries = write_outputs(
                &output,
                &out_dir,
                request,
                stream,
                &mut staged,
                started,
                &provenance,
            )?;
            Ok((experiment, output, (summaries, provenance)))
        })?;
    staged.commit()?;
    Ok(RunReport {
        scenario,
        out_dir,
        smoothed_summary: summaries.of(Estimator::Smoother).cloned(),
        refined_summary: summaries.of(Estimator::Refinement).cloned(),
        crlb_position: output.crlb.as_ref().map(|c| c.position),
        warnings: summaries.warnings.clone(),
        ambiguous: output.search.as_ref().is_some_and(|s| s.ambiguous),
        hypotheses: output.search.as_ref().map_or(0, |s| s.hypotheses.len()),
        summary: summaries.filter,
        ignored_columns: experiment.ignored.clone(),
        repairs: output.repairs,
        missing: output.missing,
        provenance,
    })
}

/// The text outputs of a run: a CSV per estimate table that has one (`estimates.csv`,
/// `smoothed.csv`, `refined.csv`) and the figures, as (path, text).
fn text_outputs(
    output: &RunOutput,
    out_dir: &Path,
    request: &RunRequest,
) -> Result<Vec<(PathBuf, String)>, Error> {
    let names = output.state_names;
    let mut files: Vec<(PathBuf, String)> = output
        .tables
        .iter()
        .filter_map(|table| {
            table.estimator.file().map(|file| {
                (
                    out_dir.join(file),
                    estimates_csv(output.scene, names, output.receivers, &table.records),
                )
            })
        })
        .collect();
    if request.plots {
        files.extend(
            plots::figures(output)?
                .into_iter()
                .map(|(name, svg)| (out_dir.join(name), svg)),
        );
    }
    Ok(files)
}

/// Writes every output of a run into `out_dir` as staged files (committed by the caller): the
/// recording into `stream` (if any) on this thread, the text outputs on another, then
/// `summary.json` with the run time so far and the run's `provenance`. Returns the summaries.
pub fn write_outputs(
    output: &RunOutput,
    out_dir: &Path,
    request: &RunRequest,
    stream: Option<rerun::RecordingStream>,
    staged: &mut StagedFiles,
    started: Instant,
    provenance: &Provenance,
) -> Result<RunSummary, Error> {
    let files = std::thread::scope(|scope| -> Result<_, Error> {
        let texts = scope.spawn(|| text_outputs(output, out_dir, request));
        if let Some(stream) = stream {
            recording::log_provenance(&stream, &provenance.to_markdown())?;
            recording::finish_recording(stream, output)?;
        }
        texts
            .join()
            .unwrap_or_else(|_| Err(Error::Output("the output thread failed".into())))
    })?;
    for (path, text) in files {
        staged.write(&path, text.as_bytes())?;
    }
    let mut summary = run_summary(output, started.elapsed().as_secs_f64());
    if let Some(object) = summary.json.as_object_mut() {
        object.insert("provenance".into(), provenance.to_json());
    }
    let text = serde_json::to_string_pretty(&summary.json)
        .map_err(|e| Error::Output(format!("summary.json: {e}")))?;
    staged.write(&out_dir.join("summary.json"), text.as_bytes())?;
    Ok(summary)
}
