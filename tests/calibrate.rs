//! `elocate calibrate` (issue 10): receiver gains and noise levels from a recording without an
//! object. The oracle is the simulator: records are written through receivers of known gains with
//! seeded noise of known σ, and the free-water record holds its sphere 100 m away.

use crate::common;

use assert_cmd::Command;
use common::repo;
use std::path::{Path, PathBuf};

fn elocate() -> Command {
    Command::cargo_bin("elocate").unwrap()
}

const GAINS: [f64; 3] = [1.02, 0.985, 1.01];

/// The sphere scenario, its receivers reading `GAINS`, written into `dir` with its data there.
fn skewed_scenario(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo("scenarios/sphere.toml"))
        .unwrap()
        .replace(
            "  { x =  0.040, radius = 0.0091 }, { x =  0.100, radius = 0.0089 },\n]",
            "  { x =  0.040, radius = 0.0091 }, { x =  0.100, radius = 0.0089 },\n]\ngains = [1.02, 0.985, 1.01]",
        )
        .replace("../fixtures/sphere.csv", "skewed.csv");
    assert!(text.contains("gains = ["));
    let path = dir.join("skewed.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn simulate(scenario: &Path, out: &Path, extra: &[&str]) {
    elocate()
        .arg("simulate")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra)
        .assert()
        .success();
}

/// A record without an object (the sphere 100 m away) through the skewed receivers.
fn free_water(dir: &Path, scenario: &Path, seconds: f64) -> PathBuf {
    let out = dir.join("free.csv");
    let segments = format!("simulate.segments.0.duration={seconds}");
    simulate(
        scenario,
        &out,
        &[
            "--set",
            "truth.initial.d=100",
            "--set",
            "truth.initial.a=0.0001",
            "--set",
            &segments,
            "--seed",
            "11",
        ],
    );
    out
}

fn calibrate(scenario: &Path, data: &Path, out: &Path) -> std::process::Output {
    elocate()
        .arg("calibrate")
        .arg(scenario)
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn known_gains_are_recovered_to_a_tenth_of_a_percent_and_the_noise_to_five() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = skewed_scenario(dir.path());
    simulate(&scenario, &dir.path().join("skewed.csv"), &[]);
    let data = free_water(dir.path(), &scenario, 20.0);
    let out = dir.path().join("calibrated.toml");
    let output = calibrate(&scenario, &data, &out);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let calibrated = elocate::scenario::Scenario::load(&out, &[]).unwrap();
    for (fitted, truth) in calibrated.gains.iter().zip(GAINS) {
        // Measured: within 1e-6 relative.
        assert!((fitted / truth - 1.0).abs() < 1e-3, "{fitted} vs {truth}");
    }
    for sd in &calibrated.filter.measurement_sd {
        // The simulation's σ is 0.2 µA; measured within 2.5 %.
        assert!((sd / 2e-7 - 1.0).abs() < 0.05, "{sd}");
    }
    // Every other key is kept, and the data still resolves from the new file's folder.
    let original = elocate::scenario::Scenario::load(&scenario, &[]).unwrap();
    assert_eq!(calibrated.filter.initial, original.filter.initial);
    assert_eq!(calibrated.electrodes, original.electrodes);
    assert_eq!(
        std::fs::canonicalize(calibrated.data.unwrap()).unwrap(),
        std::fs::canonicalize(dir.path().join("skewed.csv")).unwrap()
    );
    let report = String::from_utf8_lossy(&output.stdout);
    assert!(
        report.contains("i1: gain 1.0200") && report.contains("±"),
        "{report}"
    );
}

#[test]
fn calibrate_then_run_on_a_gain_skewed_record_ends_within_2_mm() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = skewed_scenario(dir.path());
    let record = dir.path().join("skewed.csv");
    simulate(&scenario, &record, &[]);
    let free = free_water(dir.path(), &scenario, 20.0);
    let calibrated = dir.path().join("calibrated.toml");
    assert!(calibrate(&scenario, &free, &calibrated).status.success());
    let final_error = |scenario: &Path, overrides: &[&str]| -> f64 {
        let out = dir.path().join("out");
        let _ = std::fs::remove_dir_all(&out);
        elocate()
            .arg("run")
            .arg(scenario)
            .arg("--data")
            .arg(&record)
            .arg("--out")
            .arg(&out)
            .arg("--no-recording")
            .args(overrides)
            .assert()
            .success();
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        summary["position_error_final"].as_f64().unwrap()
    };
    // Measured: 0.26 mm.
    let calibrated_error = final_error(&calibrated, &[]);
    assert!(calibrated_error < 2e-3, "{calibrated_error}");
    // The same record read as if the receivers were ideal, by the single filter: far off
    // (measured: 5.24 m; the bank ends 0.23 m off).
    let ideal = final_error(
        &scenario,
        &[
            "--set",
            "sensor.gains.0=1",
            "--set",
            "sensor.gains.1=1",
            "--set",
            "sensor.gains.2=1",
            "--set",
            "filter.search=off",
        ],
    );
    assert!(ideal > 0.05, "{ideal}");
}

fn assert_refused(scenario: &Path, data: &Path, dir: &Path, rule: &str) {
    let out = dir.join("refused.toml");
    let output = calibrate(scenario, data, &out);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(rule), "expected {rule:?} in {stderr}");
    assert!(
        stderr.contains(&data.file_name().unwrap().to_string_lossy().to_string()),
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn calibrate_refuses_what_it_cannot_fit() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = skewed_scenario(dir.path());
    // Too short: 51 rows.
    let short = free_water(dir.path(), &scenario, 0.5);
    assert_refused(&scenario, &short, dir.path(), "too short: 51 rows");
    // A missing channel: every i2 blanked.
    let free = free_water(dir.path(), &scenario, 5.0);
    let text = std::fs::read_to_string(&free).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let column = header.split(',').position(|c| c == "i2").unwrap();
    let mut blanked = vec![header.to_string()];
    for line in lines {
        let mut cells: Vec<&str> = line.split(',').collect();
        cells[column] = "";
        blanked.push(cells.join(","));
    }
    let missing = dir.path().join("missing.csv");
    std::fs::write(&missing, blanked.join("\n") + "\n").unwrap();
    assert_refused(
        &scenario,
        &missing,
        dir.path(),
        "missing channel: receiver i2",
    );
    // An object in view: the sphere record itself.
    let with_object = dir.path().join("object.csv");
    simulate(&scenario, &with_object, &[]);
    assert_refused(
        &scenario,
        &with_object,
        dir.path(),
        "the residuals are not noise",
    );
    // Not this probe: currents three times too large.
    let tripled: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, line)| {
            if k == 0 {
                return line.to_string();
            }
            line.split(',')
                .enumerate()
                .map(|(i, cell)| {
                    let name = header.split(',').nth(i).unwrap();
                    if name.starts_with('i') {
                        (cell.parse::<f64>().unwrap() * 3.0).to_string()
                    } else {
                        cell.to_string()
                    }
                })
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect();
    let wrong = dir.path().join("wrong.csv");
    std::fs::write(&wrong, tripled.join("\n") + "\n").unwrap();
    assert_refused(&scenario, &wrong, dir.path(), "is outside [0.50, 2.00]");
}
