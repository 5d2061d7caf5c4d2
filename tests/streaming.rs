//! Streamed runs (issue 11): `elocate run` reads the CSV in passes and writes each row as it is
//! made; its outputs must be those of the same rows run in memory. Each case runs the CLI (a
//! record this short is held in memory once checked), the same run streamed from the file
//! (`in_memory_rows = 0`), and, as the oracle, the library's in-memory [`run`] (every table
//! kept) through the in-memory sinks (`estimates_csv`, `run_summary`): byte for byte for the
//! CSVs, number for number for `summary.json`.

mod common;

use assert_cmd::Command;
use common::repo;
use elocate::experiment::read_experiment;
use elocate::model::Pose;
use elocate::output::StagedFiles;
use elocate::output::drawing::dead_reckoned_poses;
use elocate::output::estimates_csv;
use elocate::output::stream::{DISPLAY_ROWS, StreamSink};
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

#[test]
fn a_long_table_is_shown_thinned_with_exact_poses_and_written_whole() {
    let dir = tempfile::tempdir().unwrap();
    let rows = 3 * DISPLAY_ROWS + 17;
    let records = records(rows);
    let scene = Scenario::load(&repo("scenarios/sphere.toml"), &[])
        .unwrap()
        .scene;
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
