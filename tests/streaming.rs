//! Streamed runs (issue 11): `elocate run` reads the CSV in passes and writes each row as it is
//! made; its outputs must be those of the same rows run in memory. Each case runs the CLI (a
//! record this short is held in memory once checked, or, for the single filter, read ahead as
//! it filters), the same run streamed from the file (`in_memory_rows = 0`), and, as the oracle,
//! the library's in-memory [`run`] (every table kept) through the in-memory sinks
//! (`estimates_csv`, `run_summary`): byte for byte for the CSVs, number for number for
//! `summary.json`.

use crate::common;

use assert_cmd::Command;
use common::repo;
use elocate::experiment::read_experiment;
use elocate::model::Pose;
use elocate::output::StagedFiles;
use elocate::output::drawing::dead_reckoned_poses;
use elocate::output::estimates_csv;
use elocate::output::stream::{DISPLAY_ROWS, RECORDING_CHUNK, StreamSink};
use elocate::output::summary::run_summary;
use elocate::pipeline::{RunRequest, execute_run};
use elocate::run::{Estimator, RecordSink, RunOptions, StepRecord, run};
use elocate::scenario::Scenario;
use serde_json::Value;
use std::path::Path;

/// A fixture with receiver 2 blanked on every 7th row and every current on every 50th:
/// partial and wholly missing rows both stream.
fn gapped(fixture: &str, dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo(fixture)).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let columns: Vec<&str> = header.split(',').collect();
    let i1 = columns.iter().position(|c| *c == "i1").unwrap();
    let i2 = columns.iter().position(|c| *c == "i2").unwrap();
    let i3 = columns.iter().position(|c| *c == "i3").unwrap();
    let mut out = format!("{header}\n");
    for (k, line) in lines.enumerate() {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        if k % 7 == 3 {
            cells[i2].clear();
        }
        if k % 50 == 11 {
            for c in [i1, i2, i3] {
                cells[c].clear();
            }
        }
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    let path = dir.join("gapped.csv");
    std::fs::write(&path, out).unwrap();
    path
}

/// Whether two `summary.json` values agree: the same keys and texts, and numbers within 4
/// units in the last place (serde_json's default parser may round a number's last bit).
fn agree(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys = |o: &serde_json::Map<String, Value>| o.keys().cloned().collect::<Vec<_>>();
            assert_eq!(keys(x), keys(y), "keys at {at}");
            for (key, value) in x {
                agree(value, &y[key], &format!("{at}.{key}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "length at {at}");
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                agree(u, v, &format!("{at}[{i}]"));
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (u, v) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (u - v).abs() <= 4.0 * f64::EPSILON * u.abs().max(v.abs()),
                "{at}: {u} against {v}"
            );
        }
        _ => assert_eq!(a, b, "at {at}"),
    }
}

/// Removes the keys of `summary.json` that depend on the clock or on where the files are.
fn comparable(mut json: Value) -> Value {
    fn strip(v: &mut Value) {
        if let Some(o) = v.as_object_mut() {
            for key in ["runtime_s", "steps_per_second", "provenance"] {
                o.remove(key);
            }
            for value in o.values_mut() {
                strip(value);
            }
        }
    }
    strip(&mut json);
    json
}

fn streamed_equals_in_memory(scenario: &str, fixture: &str, overrides: &[&str], smooth: bool) {
    let dir = tempfile::tempdir().unwrap();
    let data = gapped(fixture, dir.path());
    let out = dir.path().join("out");
    let mut args = vec![
        "run".to_string(),
        repo(scenario).display().to_string(),
        "--data".into(),
        data.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--no-recording".into(),
    ];
    if smooth {
        args.push("--smooth".into());
    }
    for o in overrides {
        args.extend(["--set".to_string(), o.to_string()]);
    }
    Command::cargo_bin("elocate")
        .unwrap()
        .args(&args)
        .assert()
        .success();
    // The same run streamed (a record this short is otherwise held in memory once checked).
    let streamed = dir.path().join("streamed");
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    execute_run(&RunRequest {
        scenario: repo(scenario),
        data: Some(data.clone()),
        out: Some(streamed.clone()),
        overrides: overrides.clone(),
        smooth,
        in_memory_rows: Some(0),
        ..Default::default()
    })
    .unwrap();
    for file in ["estimates.csv", "smoothed.csv"] {
        if out.join(file).exists() {
            let (a, b) = (
                std::fs::read(out.join(file)).unwrap(),
                std::fs::read(streamed.join(file)).unwrap(),
            );
            assert!(a == b, "{file}: the streamed run differs from the CLI's");
        }
    }
    let summary = |dir: &Path| -> Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
    };
    agree(
        &comparable(summary(&streamed)),
        &comparable(summary(&out)),
        "streamed summary",
    );

    let scenario = Scenario::load(&repo(scenario), &overrides).unwrap();
    let experiment = read_experiment(&data, scenario.receivers(), scenario.state_names()).unwrap();
    let output = run(
        &scenario,
        &experiment,
        RunOptions {
            smooth,
            refine: false,
        },
    )
    .unwrap();
    let names = scenario.state_names();
    let expected = estimates_csv(output.scene, names, 3, &output.filter().records);
    let written = std::fs::read_to_string(out.join("estimates.csv")).unwrap();
    assert_eq!(written.lines().count(), experiment.rows() + 1);
    assert!(
        written == expected,
        "estimates.csv differs from the in-memory run"
    );
    if smooth {
        let table = output.table(Estimator::Smoother).unwrap();
        let expected = estimates_csv(output.scene, names, 3, &table.records);
        let written = std::fs::read_to_string(out.join("smoothed.csv")).unwrap();
        assert!(
            written == expected,
            "smoothed.csv differs from the in-memory run"
        );
    }
    let written: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let expected = run_summary(&output, 0.0).json;
    agree(&comparable(written), &comparable(expected), "summary");
}

#[test]
fn a_streamed_run_with_the_bank_equals_the_run_in_memory() {
    streamed_equals_in_memory("scenarios/sphere.toml", "fixtures/sphere.csv", &[], false);
}

#[test]
fn a_streamed_run_with_the_smoother_equals_the_run_in_memory() {
    streamed_equals_in_memory(
        "scenarios/sphere.toml",
        "fixtures/sphere.csv",
        &["filter.search=off"],
        true,
    );
}

#[test]
fn a_streamed_corner_run_equals_the_run_in_memory() {
    streamed_equals_in_memory("scenarios/corner.toml", "fixtures/corner.csv", &[], false);
}

/// The single filter's CLI run reads its CSV ahead (parsed on another thread while it filters):
/// the same bytes as the run checked first and as the run in memory.
#[test]
fn a_corner_run_read_ahead_equals_the_run_in_memory() {
    streamed_equals_in_memory(
        "scenarios/corner.toml",
        "fixtures/corner.csv",
        &["filter.search=off"],
        false,
    );
}

/// A record of `rows` rows turning at a constant rate, as the filter's records.
fn records(rows: usize) -> Vec<StepRecord> {
    (0..rows)
        .map(|k| StepRecord {
            t: 0.001 * k as f64 + 1e-9 * (k * k) as f64,
            v: 0.02 + 0.001 * ((k as f64) * 0.01).sin(),
            omega: 0.1 * ((k as f64) * 0.003).cos(),
            state: [0.2, 0.5, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0],
            sd: [0.01; 8],
            center_covariance: [1e-6, 1e-6, 0.0],
            predicted: [1e-6; elocate::scenario::MAX_RECEIVERS],
            measured: None,
            nis: Some(3.0),
            nees: None,
            truth: None,
            projections: 0,
            present: 3,
        })
        .collect()
}

/// A long table (3 × DISPLAY_ROWS + 17 rows, shown at every 4th) of the sphere scene.
fn long_table() -> (usize, Vec<StepRecord>, &'static elocate::scene::Scene) {
    let rows = 3 * DISPLAY_ROWS + 17;
    let scene = Scenario::load(&repo("scenarios/sphere.toml"), &[])
        .unwrap()
        .scene;
    (rows, records(rows), scene)
}

#[test]
fn a_long_table_is_shown_thinned_with_exact_poses_and_written_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (rows, records, scene) = long_table();
    let mut staged = StagedFiles::new();
    let mut sink = StreamSink::new(dir.path(), &mut staged, scene, scene.names, 3, rows);
    for r in &records {
        sink.record(Estimator::Filter, r).unwrap();
    }
    let streamed = sink.finish().unwrap();
    staged.commit().unwrap();
    let shown = &streamed.tables[0].records;
    // Every 4th row (⌈60 017 / 20 000⌉ = 4) and the last.
    let stride = rows.div_ceil(DISPLAY_ROWS);
    assert_eq!(stride, 4);
    assert_eq!(shown.last().unwrap().t, records[rows - 1].t);
    // The poses at the shown rows are those of dead reckoning over every row, exactly.
    let all: Vec<Pose> = dead_reckoned_poses(&records);
    let rows_shown: Vec<usize> = (0..rows)
        .filter(|k| k % stride == 0 || k + 1 == rows)
        .collect();
    assert_eq!(streamed.poses.len(), rows_shown.len());
    for (pose, &k) in streamed.poses.iter().zip(&rows_shown) {
        assert_eq!(pose.position, all[k].position, "row {k}");
        assert_eq!(pose.heading, all[k].heading, "row {k}");
    }
    // The CSV keeps every row.
    let written = std::fs::read_to_string(dir.path().join("estimates.csv")).unwrap();
    assert_eq!(written.lines().count(), rows + 1);
}

/// A 200,000-row sphere record at 1 kHz circling the sphere, in `dir`.
fn long_record(dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo("scenarios/sphere.toml")).unwrap();
    let text: String = text
        .lines()
        .map(|line| match line {
            l if l.starts_with("data =") => "data = \"long.csv\"".to_string(),
            l if l.starts_with("dt =") => "dt = 0.001".to_string(),
            l if l.starts_with("segments =") => {
                "segments = [ { duration = 199.999, v = 0.02, omega = 0.1 } ]".to_string()
            }
            l => l.to_string(),
        })
        .map(|l| l + "\n")
        .collect();
    let toml = dir.join("long.toml");
    std::fs::write(&toml, text).unwrap();
    Command::cargo_bin("elocate")
        .unwrap()
        .args(["simulate", toml.to_str().unwrap(), "--out"])
        .arg(dir.join("long.csv"))
        .assert()
        .success();
    toml
}

#[test]
fn a_run_longer_than_a_second_draws_a_progress_bar_on_a_terminal_only() {
    let dir = tempfile::tempdir().unwrap();
    let toml = long_record(dir.path());
    // On a pipe: the run's report, and no bar.
    let piped = Command::cargo_bin("elocate")
        .unwrap()
        .args(["run", toml.to_str().unwrap(), "--no-recording", "--out"])
        .arg(dir.path().join("piped"))
        .output()
        .unwrap();
    assert!(piped.status.success());
    let stderr = String::from_utf8_lossy(&piped.stderr);
    assert!(!stderr.contains("rows read"), "a bar on a pipe: {stderr}");
    // On a terminal (a pseudo-terminal made by util-linux `script`), where it is installed.
    if std::process::Command::new("script")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("no `script`: the terminal half is skipped");
        return;
    }
    let command = format!(
        "{} run {} --no-recording --out {}",
        env!("CARGO_BIN_EXE_elocate"),
        toml.display(),
        dir.path().join("terminal").display()
    );
    let terminal = std::process::Command::new("script")
        .args(["-qec", &command, "/dev/null"])
        .output()
        .unwrap();
    assert!(terminal.status.success());
    let shown = String::from_utf8_lossy(&terminal.stdout);
    assert!(shown.contains("rows read"), "no bar on a terminal: {shown}");
}

/// With a recording, the filter's series are sent while the rows stream, in chunks of
/// RECORDING_CHUNK displayed rows: read back, they hold every displayed row's values in order.
#[test]
fn the_recording_gets_the_series_in_chunks_as_the_rows_stream() {
    use rerun::log::{Chunk, LogMsg};
    let dir = tempfile::tempdir().unwrap();
    let (rows, records, scene) = long_table();
    let (rec, storage) = rerun::RecordingStreamBuilder::new("elocate")
        .memory()
        .unwrap();
    let mut staged = StagedFiles::new();
    let opened = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = opened.clone();
    let mut sink = StreamSink::new(dir.path(), &mut staged, scene, scene.names, 3, rows)
        .with_recording(Box::new(move || {
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
            Ok(rec)
        }));
    // Before a chunk of displayed rows is ready nothing is opened; after it, the first chunk
    // has gone out.
    let stride = rows.div_ceil(DISPLAY_ROWS);
    for r in &records[..stride * (RECORDING_CHUNK - 1)] {
        sink.record(Estimator::Filter, r).unwrap();
    }
    assert!(!opened.load(std::sync::atomic::Ordering::SeqCst));
    for r in &records[stride * (RECORDING_CHUNK - 1)..] {
        sink.record(Estimator::Filter, r).unwrap();
    }
    assert!(opened.load(std::sync::atomic::Ordering::SeqCst));
    let streamed = sink.finish().unwrap();
    let rec = streamed.recording.expect("the recording comes back");
    rec.flush_blocking().unwrap();
    let shown = &streamed.tables[0].records;
    let component = rerun::Scalars::descriptor_scalars().component;
    let mut chunks = 0;
    let mut values = Vec::new();
    for message in storage.take() {
        if let LogMsg::ArrowMsg(_, arrow) = message {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            if chunk.entity_path().to_string() == "/state/d/estimate" && !chunk.is_static() {
                chunks += 1;
                values.extend(chunk.iter_slices::<f64>(component).flat_map(|s| s.to_vec()));
            }
        }
    }
    assert_eq!(chunks, shown.len().div_ceil(RECORDING_CHUNK));
    assert_eq!(values.len(), shown.len());
    for (value, record) in values.iter().zip(shown) {
        assert_eq!(*value, record.state[0]);
    }
}

/// The formatting thread writes the bytes of `estimates_csv`, and a write that fails on its
/// thread is reported to the sink (at a later batch or at the end), never lost.
#[test]
fn the_formatting_thread_writes_the_same_bytes_and_reports_a_failed_write() {
    use elocate::output::csv_files::{EstimatesWriter, FORMATTED_BATCH, FormattingThread};
    let (rows, records, scene) = long_table();
    let mut thread =
        FormattingThread::spawn(EstimatesWriter::new(Vec::new(), scene, scene.names, 3)).unwrap();
    for r in &records {
        thread.push(r).unwrap();
    }
    let written = thread.finish().unwrap();
    assert_eq!(
        String::from_utf8(written).unwrap(),
        estimates_csv(scene, scene.names, 3, &records)
    );
    assert!(rows > 4 * FORMATTED_BATCH, "several batches");

    /// Accepts 100 kB, then fails.
    struct Full(usize);
    impl std::io::Write for Full {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            if self.0 + bytes.len() > 100_000 {
                return Err(std::io::Error::other("disk full"));
            }
            self.0 += bytes.len();
            Ok(bytes.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut thread =
        FormattingThread::spawn(EstimatesWriter::new(Full(0), scene, scene.names, 3)).unwrap();
    let pushed = records.iter().try_for_each(|r| thread.push(r));
    let error = match pushed {
        Err(e) => e,
        Ok(()) => thread.finish().map(|_| ()).unwrap_err(),
    };
    assert_eq!(error.to_string(), "disk full");
}

/// A sink that learns the record's length only after some rows (a CSV still being read ahead)
/// holds those rows and then writes exactly what a sink that knew it from the start writes: the
/// same bytes, the same display rows and poses, and the same summaries, whose settled second
/// half depends on the length.
#[test]
fn a_sink_told_the_length_late_writes_what_one_told_early_writes() {
    let (rows, mut records, scene) = long_table();
    // Truth and NEES so that the summaries' error and consistency figures are exercised.
    for (k, r) in records.iter_mut().enumerate() {
        r.truth = Some([0.21, 0.5, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0]);
        r.nees = Some(1.0 + (k % 13) as f64);
    }
    let early_dir = tempfile::tempdir().unwrap();
    let mut staged = StagedFiles::new();
    let mut early = StreamSink::new(early_dir.path(), &mut staged, scene, scene.names, 3, rows);
    for r in &records {
        early.record(Estimator::Filter, r).unwrap();
    }
    let early = early.finish().unwrap();
    staged.commit().unwrap();

    let late_dir = tempfile::tempdir().unwrap();
    let count = std::sync::OnceLock::new();
    let mut staged = StagedFiles::new();
    let mut late = StreamSink::new(late_dir.path(), &mut staged, scene, scene.names, 3, 0)
        .with_row_count(&count);
    let told_at = rows / 3;
    for r in &records[..told_at] {
        late.record(Estimator::Filter, r).unwrap();
    }
    assert_eq!(
        std::fs::read_dir(late_dir.path()).unwrap().count(),
        0,
        "nothing is opened before the length is known"
    );
    count.set(rows).unwrap();
    for r in &records[told_at..] {
        late.record(Estimator::Filter, r).unwrap();
    }
    let late = late.finish().unwrap();
    staged.commit().unwrap();

    let read = |dir: &Path| std::fs::read(dir.join("estimates.csv")).unwrap();
    assert!(read(early_dir.path()) == read(late_dir.path()));
    assert_eq!(late.tables[0].records, early.tables[0].records);
    assert_eq!(late.poses, early.poses);
    let (a, b) = (&early.summaries[0].1, &late.summaries[0].1);
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

/// A sink that learns the length only when it finishes (every record held until then), and one
/// that keeps no display copy, write the same bytes as a sink told the length at the start;
/// the one without a display copy keeps no rows and no poses.
#[test]
fn a_sink_told_the_length_at_its_end_or_keeping_no_display_writes_the_same_bytes() {
    let (rows, records, scene) = long_table();
    let write = |late: bool, display: bool| {
        let dir = tempfile::tempdir().unwrap();
        let count = std::sync::OnceLock::new();
        let mut staged = StagedFiles::new();
        let mut sink = StreamSink::new(
            dir.path(),
            &mut staged,
            scene,
            scene.names,
            3,
            if late { 0 } else { rows },
        );
        if late {
            sink = sink.with_row_count(&count);
        }
        if !display {
            sink = sink.without_display();
        }
        for r in &records {
            sink.record(Estimator::Filter, r).unwrap();
        }
        if late {
            count.set(rows).unwrap();
        }
        let streamed = sink.finish().unwrap();
        staged.commit().unwrap();
        let bytes = std::fs::read(dir.path().join("estimates.csv")).unwrap();
        (
            bytes,
            streamed.tables[0].records.len(),
            streamed.poses.len(),
        )
    };
    let (early, shown, poses) = write(false, true);
    assert!(shown > 0 && poses == shown);
    let (late, late_shown, _) = write(true, true);
    assert!(late == early);
    assert_eq!(late_shown, shown);
    let (bare, bare_shown, bare_poses) = write(false, false);
    assert!(bare == early);
    assert_eq!((bare_shown, bare_poses), (0, 0));
}
