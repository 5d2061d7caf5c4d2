//! `elocate sweep`: cartesian grids, ranges, seeds and CSV batches; a deterministic row order
//! independent of `--jobs`; shards that together give the full table; failed runs as rows.

use crate::common;

use assert_cmd::Command;
use common::repo;
use std::path::Path;

/// Runs a sweep of the sphere scenario and returns its table as (header, rows).
fn sweep(dir: &Path, name: &str, args: &[&str]) -> (Vec<String>, Vec<Vec<String>>) {
    let out = dir.join(name);
    let output = Command::cargo_bin("elocate")
        .unwrap()
        .arg("sweep")
        .arg(repo("scenarios/sphere.toml"))
        .args(args)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let mut reader = csv::Reader::from_path(&out).unwrap();
    let header = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_string)
        .collect();
    let rows = reader
        .records()
        .map(|r| r.unwrap().iter().map(str::to_string).collect())
        .collect();
    (header, rows)
}

fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

/// Rows without the wall-clock column, which differs between runs.
fn without_runtime(header: &[String], rows: &[Vec<String>]) -> Vec<Vec<String>> {
    let r = column(header, "runtime_s");
    rows.iter()
        .map(|row| {
            row.iter()
                .enumerate()
                .filter(|(i, _)| *i != r)
                .map(|(_, v)| v.clone())
                .collect()
        })
        .collect()
}

const GRID: [&str; 4] = ["--vary", "filter.alpha=0.5,1", "--vary", "filter.beta=0,2"];

#[test]
fn a_two_by_two_grid_gives_four_rows_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let (header, rows) = sweep(dir.path(), "grid.csv", &GRID);
    assert_eq!(
        &header[..5],
        ["run", "filter.alpha", "filter.beta", "seed", "data"]
    );
    for name in [
        "final_d",
        "final_theta",
        "final_a",
        "final_sd_d",
        "nis_mean",
        "projections",
        "runtime_s",
        "position_error_final",
        "position_error_mean",
        "rmse_d",
        "rmse_theta",
        "rmse_a",
    ] {
        column(&header, name);
    }
    // Provenance, appended before `error`.
    assert_eq!(
        header[header.len() - 4..],
        ["elocate_version", "scenario_sha256", "data_sha256", "error"]
    );
    assert_eq!(rows.len(), 4);
    let combos: Vec<(String, String)> = rows.iter().map(|r| (r[1].clone(), r[2].clone())).collect();
    assert_eq!(
        combos,
        [("0.5", "0"), ("0.5", "2"), ("1", "0"), ("1", "2")]
            .map(|(a, b)| (a.to_string(), b.to_string()))
    );
    let error = column(&header, "position_error_final");
    let digest = |path: &str| -> String {
        use sha2::Digest;
        sha2::Sha256::digest(std::fs::read(repo(path)).unwrap())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    };
    for row in &rows {
        assert!(row[column(&header, "error")].is_empty());
        let e: f64 = row[error].parse().unwrap();
        assert!(e < 1e-3, "final centre error {e} in {row:?}");
        assert_eq!(
            row[column(&header, "elocate_version")],
            env!("CARGO_PKG_VERSION")
        );
        assert_eq!(
            row[column(&header, "scenario_sha256")],
            digest("scenarios/sphere.toml")
        );
        assert_eq!(
            row[column(&header, "data_sha256")],
            digest("fixtures/sphere.csv")
        );
    }
}

#[test]
fn a_range_axis_reads_as_written() {
    let dir = tempfile::tempdir().unwrap();
    let (header, rows) = sweep(
        dir.path(),
        "range.csv",
        &[
            "--vary",
            "filter.initial.d=0.35:0.6:6",
            "--set",
            "filter.search=off",
        ],
    );
    let d = column(&header, "filter.initial.d");
    let values: Vec<&str> = rows.iter().map(|r| r[d].as_str()).collect();
    assert_eq!(values, ["0.35", "0.4", "0.45", "0.5", "0.55", "0.6"]);
    for row in &rows {
        assert!(row[column(&header, "error")].is_empty(), "{row:?}");
    }
}

#[test]
fn shards_concatenate_to_the_full_table_and_jobs_do_not_change_rows() {
    let dir = tempfile::tempdir().unwrap();
    let (header, full) = sweep(
        dir.path(),
        "full.csv",
        &[&GRID[..], &["--jobs", "2"]].concat(),
    );
    let (_, serial) = sweep(
        dir.path(),
        "serial.csv",
        &[&GRID[..], &["--jobs", "1"]].concat(),
    );
    assert_eq!(
        without_runtime(&header, &full),
        without_runtime(&header, &serial)
    );
    let (_, first) = sweep(
        dir.path(),
        "s1.csv",
        &[&GRID[..], &["--shard", "1/2"]].concat(),
    );
    let (_, second) = sweep(
        dir.path(),
        "s2.csv",
        &[&GRID[..], &["--shard", "2/2"]].concat(),
    );
    assert_eq!((first.len(), second.len()), (2, 2));
    let mut joined = [first, second].concat();
    joined.sort_by_key(|r| r[0].parse::<usize>().unwrap());
    assert_eq!(
        without_runtime(&header, &joined),
        without_runtime(&header, &full)
    );
}

#[test]
fn ranges_seeds_and_batches() {
    let dir = tempfile::tempdir().unwrap();
    let (header, rows) = sweep(
        dir.path(),
        "range.csv",
        &["--vary", "filter.alpha=0.5:1:3", "--seeds", "1..2"],
    );
    assert_eq!(rows.len(), 6);
    let alphas: Vec<&str> = rows.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(alphas, ["0.5", "0.5", "0.75", "0.75", "1", "1"]);
    let seeds: Vec<&str> = rows
        .iter()
        .map(|r| r[column(&header, "seed")].as_str())
        .collect();
    assert_eq!(seeds, ["1", "2", "1", "2", "1", "2"]);
    // Simulated records have no data file to hash.
    assert!(
        rows.iter()
            .all(|r| r[column(&header, "data_sha256")].is_empty())
    );
    // Different seeds, different records: the results differ.
    let d = column(&header, "final_d");
    assert_ne!(rows[0][d], rows[1][d]);
    for row in &rows {
        assert!(
            row[column(&header, "position_error_final")]
                .parse::<f64>()
                .unwrap()
                < 2e-3
        );
    }
    let data = [repo("fixtures/sphere.csv"), repo("fixtures/cube.csv")];
    let (header, rows) = sweep(
        dir.path(),
        "batch.csv",
        &[
            "--data",
            data[0].to_str().unwrap(),
            data[1].to_str().unwrap(),
        ],
    );
    assert_eq!(rows.len(), 2);
    assert!(
        rows[0][column(&header, "data")].ends_with("sphere.csv")
            && rows[1][column(&header, "data")].ends_with("cube.csv")
    );
}

#[test]
fn a_failed_run_is_a_row_with_its_error() {
    let dir = tempfile::tempdir().unwrap();
    let (header, rows) = sweep(dir.path(), "failing.csv", &["--vary", "filter.alpha=-1,1"]);
    assert_eq!(rows.len(), 2);
    let error = column(&header, "error");
    assert!(
        rows[0][error].contains("filter.alpha must be positive"),
        "{:?}",
        rows[0]
    );
    assert!(rows[0][column(&header, "final_d")].is_empty());
    assert!(rows[1][error].is_empty());
}

#[test]
fn bad_sweep_arguments_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    for (args, rule) in [
        (
            &["--vary", "filter.alpha"][..],
            "expected KEY=V1,V2,… or KEY=START:STOP:COUNT",
        ),
        (
            &["--seeds", "5..1"],
            "expected A..B with whole numbers A ≤ B",
        ),
        (&["--shard", "3/2"], "expected K/N with 1 ≤ K ≤ N"),
        (&["--vary", "x=1:2:zero"], "COUNT must be a whole number"),
        (
            &["--jobs", "0"],
            "--jobs must be a whole number of at least 1",
        ),
    ] {
        let output = Command::cargo_bin("elocate")
            .unwrap()
            .arg("sweep")
            .arg(repo("scenarios/sphere.toml"))
            .args(args)
            .arg("--out")
            .arg(dir.path().join("x.csv"))
            .output()
            .unwrap();
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        assert!(!dir.path().join("x.csv").exists());
        // A usage error from the command line's parser, naming the argument and the rule.
        let stderr = String::from_utf8_lossy(&output.stderr);
        let usage = format!("invalid value '{}' for '{} <", args[1], args[0]);
        assert!(
            stderr.contains(&usage) && stderr.contains(rule),
            "{args:?}: {stderr}"
        );
    }
}
