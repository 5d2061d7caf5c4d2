//! A whole `elocate run` for one scenario: load and validate the scenario, read the CSV, run the
//! filter, and write `estimates.csv`, `summary.json`, `recording.rrd` (and figures) to the output
//! folder, all renamed into place only once every part has succeeded.

use crate::error::{Error, InputError, Location};
use crate::experiment::{Experiment, read_experiment};
use crate::output::{StagedFiles, Summary, estimates_csv, plots, recording};
use crate::run::{RunOptions, RunOutput, run};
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
    /// Columns of the CSV that were ignored.
    pub ignored_columns: Vec<String>,
    /// Covariance repairs made.
    pub repairs: u64,
    /// Rows without a measurement.
    pub missing_rows: usize,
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
        .unwrap_or_else(|| Path::new("out").join(scenario.stem()));
    let mut staged = StagedFiles::new();
    let recording_file = match request.recording {
        true => Some(staged.temporary_for(&out_dir.join("recording.rrd"))?),
        false => None,
    };
    let (experiment, output, (summary, smoothed_summary)) =
        std::thread::scope(|scope| -> Result<_, Error> {
            let opening = recording_file
                .as_deref()
                .map(|path| scope.spawn(move || recording::open_recording(path, scenario.scene)));
            let experiment = load_experiment(&scenario, request.data.as_deref())?;
            let output = run(
                &scenario,
                &experiment,
                RunOptions {
                    smooth: request.smooth,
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
            let summary = write_outputs(&output, &out_dir, request, stream, &mut staged, started)?;
            Ok((experiment, output, summary))
        })?;
    staged.commit()?;
    Ok(RunReport {
        scenario,
        out_dir,
        summary,
        smoothed_summary,
        ignored_columns: experiment.ignored.clone(),
        repairs: output.repairs,
        missing_rows: experiment.missing(),
    })
}

/// The text outputs of a run: `estimates.csv`, `smoothed.csv` and the figures, as (path, text).
fn text_outputs(
    output: &RunOutput,
    out_dir: &Path,
    request: &RunRequest,
) -> Result<Vec<(PathBuf, String)>, Error> {
    let names = output.state_names;
    let mut files = vec![(
        out_dir.join("estimates.csv"),
        estimates_csv(output.scene, names, output.receivers, &output.records),
    )];
    if let Some(smoothed) = &output.smoothed {
        files.push((
            out_dir.join("smoothed.csv"),
            estimates_csv(output.scene, names, output.receivers, smoothed),
        ));
    }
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
/// `summary.json` with the run time so far. Returns the filter's and the smoother's summaries.
pub fn write_outputs(
    output: &RunOutput,
    out_dir: &Path,
    request: &RunRequest,
    stream: Option<rerun::RecordingStream>,
    staged: &mut StagedFiles,
    started: Instant,
) -> Result<(Summary, Option<Summary>), Error> {
    let files = std::thread::scope(|scope| -> Result<_, Error> {
        let texts = scope.spawn(|| text_outputs(output, out_dir, request));
        if let Some(stream) = stream {
            recording::finish_recording(stream, output)?;
        }
        texts
            .join()
            .unwrap_or_else(|_| Err(Error::Output("the output thread failed".into())))
    })?;
    for (path, text) in files {
        staged.write(&path, text.as_bytes())?;
    }
    let summary = Summary::of(output, &output.records, started.elapsed().as_secs_f64());
    let smoothed = output
        .smoothed
        .as_ref()
        .map(|s| Summary::of(output, s, summary.runtime_s));
    let mut json = summary.to_json();
    if let (Some(smoothed), Some(object)) = (&smoothed, json.as_object_mut()) {
        object.insert("smoothed".into(), smoothed.to_json());
    }
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| Error::Output(format!("summary.json: {e}")))?;
    staged.write(&out_dir.join("summary.json"), text.as_bytes())?;
    Ok((summary, smoothed))
}
