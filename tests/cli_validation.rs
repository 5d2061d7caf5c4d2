//! Every validation rule of a scenario and of an input CSV, through the CLI: exit code 2, one
//! message naming the file, line and column, and the rule broken. Failed runs leave earlier
//! outputs untouched.

use crate::common;

use assert_cmd::Command;
use common::repo;
use std::path::{Path, PathBuf};

const BASE: &str = r#"scene = "sphere"
[medium]
conductivity = 0.04
[sensor]
voltage = 5.0
electrodes = [
  { x = -0.100, radius = 0.0100 }, { x = -0.030, radius = 0.0084 },
  { x =  0.040, radius = 0.0091 }, { x =  0.100, radius = 0.0089 },
]
[object]
conductivity = 0.0
[model]
multipole_order = 1
[filter]
initial    = { d = 0.146, theta = 0.494, a = 0.0105 }
initial_sd = { d = 0.1,   theta = 0.3,   a = 0.02 }
process_sd = { d = 1e-3,  theta = 3.2e-3, a = 3.2e-4 }
measurement_sd = 2e-7
"#;

/// A scenario file made from BASE with replacements, in a fresh temporary folder.
fn scenario(dir: &Path, replacements: &[(&str, &str)]) -> PathBuf {
    let mut text = BASE.to_string();
    for (from, to) in replacements {
        assert!(text.contains(from), "template lacks {from:?}");
        text = text.replacen(from, to, 1);
    }
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn elocate() -> Command {
    Command::cargo_bin("elocate").unwrap()
}

/// Runs `elocate run` on the scenario with the bundled sphere CSV; returns (code, stderr).
fn run(dir: &Path, scenario: &Path, extra: &[&str]) -> (i32, String) {
    let output = run_on(dir, scenario, &repo("fixtures/sphere.csv"), extra);
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// Runs `elocate run` on the scenario with `csv`, into `dir/out`, without a recording.
fn run_on(dir: &Path, scenario: &Path, csv: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["--no-recording"];
    args.extend_from_slice(extra);
    run_recorded(scenario, csv, &dir.join("out"), &args)
}

/// Runs `elocate run` on the scenario with `csv`, into `out`, with the recording unless `extra`
/// turns it off.
fn run_recorded(scenario: &Path, csv: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    elocate()
        .arg("run")
        .arg(scenario)
        .arg("--data")
        .arg(csv)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// Asserts exit 2 and a message `scenario.toml:LINE:COL: …RULE…`.
fn assert_scenario_error(replacements: &[(&str, &str)], line: usize, rule: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), replacements);
    let (code, stderr) = run(dir.path(), &path, &[]);
    assert_eq!(code, 2, "{replacements:?}: {stderr}");
    let location = format!("scenario.toml:{line}:");
    assert!(
        stderr.contains(&location),
        "{replacements:?}: expected {location} in {stderr}"
    );
    assert!(
        stderr.contains(rule),
        "{replacements:?}: expected {rule:?} in {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        stderr.lines().filter(|l| l.starts_with("error:")).count(),
        1,
        "one message: {stderr}"
    );
}

#[test]
fn the_base_scenario_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let (code, stderr) = run(dir.path(), &path, &[]);
    assert_eq!(code, 0, "{stderr}");
}

#[test]
fn syntax_errors_name_line_and_column() {
    assert_scenario_error(
        &[("voltage = 5.0", "voltage = = 5.0")],
        5,
        "scenario.toml:5:11",
    );
}

#[test]
fn unknown_keys_are_errors() {
    assert_scenario_error(
        &[("[medium]\n", "[medium]\nsalinity = 3\n")],
        3,
        "unknown field `salinity`",
    );
    assert_scenario_error(
        &[(
            "measurement_sd = 2e-7",
            "measurement_sd = 2e-7\nalpah = 1.0",
        )],
        19,
        "unknown field `alpah`",
    );
    assert_scenario_error(
        &[(
            "{ x = -0.030, radius = 0.0084 }",
            "{ x = -0.030, radius = 0.0084, z = 1.0 }",
        )],
        7,
        "unknown field `z`",
    );
}

#[test]
fn wrong_types_are_errors() {
    assert_scenario_error(
        &[("voltage = 5.0", "voltage = \"five\"")],
        5,
        "invalid type",
    );
    assert_scenario_error(
        &[("multipole_order = 1", "multipole_order = 1.5")],
        13,
        "invalid type",
    );
}

#[test]
fn an_unknown_scene_is_an_error() {
    assert_scenario_error(
        &[("scene = \"sphere\"", "scene = \"torus\"")],
        1,
        "unknown variant `torus`",
    );
}

#[test]
fn missing_and_unknown_states_are_errors() {
    assert_scenario_error(
        &[(
            "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }",
            "initial    = { d = 0.146, theta = 0.494 }",
        )],
        15,
        "filter.initial: missing state `a`",
    );
    assert_scenario_error(
        &[(
            "initial_sd = { d = 0.1,   theta = 0.3,   a = 0.02 }",
            "initial_sd = { d = 0.1, a = 0.02 }",
        )],
        16,
        "filter.initial_sd: missing state `theta`",
    );
    assert_scenario_error(
        &[(
            "process_sd = { d = 1e-3,  theta = 3.2e-3, a = 3.2e-4 }",
            "process_sd = { theta = 3.2e-3, a = 3.2e-4 }",
        )],
        17,
        "filter.process_sd: missing state `d`",
    );
    assert_scenario_error(
        &[(
            "initial    = { d = 0.146,",
            "initial    = { dist = 0.1, d = 0.146,",
        )],
        15,
        "unknown state `dist`",
    );
}

#[test]
fn non_positive_values_are_errors() {
    assert_scenario_error(
        &[(
            "{ x =  0.040, radius = 0.0091 }",
            "{ x =  0.040, radius = 0.0 }",
        )],
        8,
        "sensor.electrodes[2].radius must be positive",
    );
    assert_scenario_error(
        &[(
            "{ x = -0.100, radius = 0.0100 }",
            "{ x = -0.100, radius = -0.01 }",
        )],
        7,
        "sensor.electrodes[0].radius must be positive",
    );
    assert_scenario_error(
        &[("conductivity = 0.04", "conductivity = 0.0")],
        3,
        "medium.conductivity must be positive",
    );
    assert_scenario_error(
        &[("voltage = 5.0", "voltage = -5.0")],
        5,
        "sensor.voltage must be positive",
    );
    assert_scenario_error(
        &[("theta = 0.3,   a = 0.02 }", "theta = 0.0,   a = 0.02 }")],
        16,
        "filter.initial_sd.theta must be positive",
    );
    assert_scenario_error(
        &[("measurement_sd = 2e-7", "measurement_sd = -2e-7")],
        18,
        "filter.measurement_sd must be positive",
    );
    assert_scenario_error(
        &[(
            "theta = 3.2e-3, a = 3.2e-4 }",
            "theta = -3.2e-3, a = 3.2e-4 }",
        )],
        17,
        "filter.process_sd.theta must not be negative",
    );
    assert_scenario_error(
        &[(
            "[object]\nconductivity = 0.0",
            "[object]\nconductivity = -0.1",
        )],
        11,
        "object.conductivity must be 0 (insulator), positive, or inf",
    );
    assert_scenario_error(
        &[(
            "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }",
            "initial    = { d = 0.146, theta = 0.494, a = 0.0 }",
        )],
        15,
        "the sphere radius a must be positive",
    );
}

#[test]
fn zero_and_infinite_object_conductivities_are_accepted() {
    for value in ["0", "inf", "2.5"] {
        let dir = tempfile::tempdir().unwrap();
        let path = scenario(
            dir.path(),
            &[(
                "[object]\nconductivity = 0.0",
                &format!("[object]\nconductivity = {value}"),
            )],
        );
        let (code, stderr) = run(dir.path(), &path, &[]);
        assert_eq!(code, 0, "{value}: {stderr}");
    }
}

#[test]
fn electrode_layout_errors() {
    assert_scenario_error(
        &[(
            "electrodes = [\n  { x = -0.100, radius = 0.0100 }, { x = -0.030, radius = 0.0084 },\n  { x =  0.040, radius = 0.0091 }, { x =  0.100, radius = 0.0089 },\n]",
            "electrodes = [ { x = -0.100, radius = 0.0100 } ]",
        )],
        6,
        "needs at least 2 electrodes",
    );
    assert_scenario_error(
        &[(
            "{ x =  0.040, radius = 0.0091 }",
            "{ x = -0.020, radius = 0.0091 }",
        )],
        8,
        "electrode E2 overlaps electrode E1",
    );
}

#[test]
fn an_initial_sphere_overlapping_an_electrode_is_an_error() {
    assert_scenario_error(
        &[(
            "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }",
            "initial    = { d = 0.1, theta = 0.05, a = 0.02 }",
        )],
        15,
        "overlaps electrode E3",
    );
}

/// The filter's domain keeps the sphere 1 mm clear of every electrode, |c − p_i| ≥ a + r_i +
/// 1 mm; validation applies the same rule to the initial estimate. E3 is at x = 0.1 m, r = 8.9 mm.
#[test]
fn an_initial_sphere_closer_than_the_domain_allows_is_an_error() {
    // a = 10 mm on the axis: d = 0.1 + 0.0189 + 0.0005 is 0.5 mm clear of E3.
    assert_scenario_error(
        &[(
            "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }",
            "initial    = { d = 0.1194, theta = 0.0, a = 0.01 }",
        )],
        15,
        "the sphere is only 0.50 mm clear of electrode E3; the filter needs at least 1 mm",
    );
    // 1.5 mm clear is inside the domain.
    let text = BASE.replace(
        "initial    = { d = 0.146, theta = 0.494, a = 0.0105 }",
        "initial    = { d = 0.1204, theta = 0.0, a = 0.01 }",
    );
    elocate::scenario::Scenario::parse(Path::new("scenario.toml"), text, &[])
        .expect("1.5 mm clear is valid");
}

const CORNER: &str = r#"scene = "corner"
[medium]
conductivity = 0.04
[sensor]
voltage = 5.0
electrodes = [ { x = -0.1, radius = 0.01 }, { x = 0.0, radius = 0.008 }, { x = 0.1, radius = 0.009 } ]
[filter]
initial    = { dx = 0.05, dy = 0.2, theta_c = 0.0, d = 0.2, theta = 0.4, a = 0.015 }
initial_sd = { dx = 0.1, dy = 0.1, theta_c = 0.2, d = 0.1, theta = 0.3, a = 0.02 }
process_sd = { dx = 1e-3, dy = 1e-3, theta_c = 3e-3, d = 1e-3, theta = 3e-3, a = 3e-4 }
measurement_sd = 2e-7
"#;

/// Asserts that `elocate simulate` rejects the scenario with exit 2 at `location` for `rule`,
/// writing no CSV.
fn assert_simulate_error(path: &Path, location: &str, rule: &str) {
    let out = path.with_file_name("x.csv");
    let output = elocate()
        .arg("simulate")
        .arg(path)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(location) && stderr.contains(rule),
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn an_initial_sensor_outside_the_walls_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scenario.toml");
    std::fs::write(&path, CORNER).unwrap();
    assert_simulate_error(&path, "scenario.toml:8:", "the sensor is outside the walls");
}

/// The bundled corner with its true sphere moved to (0.27, 0.14) in the corner frame: 20 mm from
/// wall y (dy = 0.16 m) with a radius of 30.5 mm, so it crosses the wall. `simulate` refuses it,
/// naming the line of `truth.initial`.
#[test]
fn a_true_sphere_that_crosses_a_wall_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scenario.toml");
    let text = std::fs::read_to_string(repo("scenarios/corner.toml")).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("initial = { dx = 0.45"))
        .unwrap()
        + 1;
    let (d, theta) = (0.27f64.hypot(0.14), 0.14f64.atan2(0.27));
    let moved = text.replace(
        "d = 0.28160255680657, theta = 0.28805544705062586",
        &format!("d = {d}, theta = {theta}"),
    );
    assert_ne!(moved, text);
    std::fs::write(&path, moved).unwrap();
    assert_simulate_error(
        &path,
        &format!("scenario.toml:{line}:"),
        "the sphere crosses a wall: its centre lies 180.0 mm from wall x and 20.0 mm from wall y, and its radius is 30.5 mm",
    );
}

#[test]
fn cube_rules() {
    assert_scenario_error(
        &[("scene = \"sphere\"", "scene = \"cube\"")],
        10,
        "scene \"cube\" needs object.side",
    );
    assert_scenario_error(
        &[(
            "[object]\nconductivity = 0.0",
            "[object]\nconductivity = 0.0\nside = 0.04",
        )],
        12,
        "object.side is for scene \"cube\" only",
    );
}

#[test]
fn set_overrides_go_through_the_same_validation() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let (code, stderr) = run(dir.path(), &path, &["--set", "sensor.voltage=-1"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("argument `--set sensor.voltage=-1`: sensor.voltage must be positive"),
        "{stderr}"
    );
    let (code, stderr) = run(dir.path(), &path, &["--set", "filter.alpah=0.5"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("--set filter.alpah=0.5") && stderr.contains("unknown field `alpah`"),
        "{stderr}"
    );
    let (code, stderr) = run(dir.path(), &path, &["--set", "filter.alpha=fast"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("--set filter.alpha=fast") && stderr.contains("invalid type"),
        "{stderr}"
    );
    let (code, stderr) = run(dir.path(), &path, &["--set", "noequals"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("expected KEY=VALUE"), "{stderr}");
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap()
}

#[test]
fn set_overrides_change_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    assert_eq!(run(dir.path(), &path, &[]).0, 0);
    let default = summary(dir.path());
    // A tiny initial spread in d keeps the estimate near the initial 0.3 m for the first row.
    let (code, stderr) = run(
        dir.path(),
        &path,
        &[
            "--set",
            "filter.initial.d=0.3",
            "--set",
            "filter.alpha=0.5",
            "--set",
            "model.multipole_order=8",
            "--set",
            "sensor.electrodes.1.radius=0.0085",
        ],
    );
    assert_eq!(code, 0, "{stderr}");
    let changed = summary(dir.path());
    assert_ne!(default["final"]["d"], changed["final"]["d"]);
    let first_row = std::fs::read_to_string(dir.path().join("out/estimates.csv")).unwrap();
    assert!(first_row.lines().count() == 1002);
}

// ---- CSV input ----

fn csv_error(content: &str, line: usize, rule: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let csv = dir.path().join("data.csv");
    std::fs::write(&csv, content).unwrap();
    let output = run_on(dir.path(), &path, &csv, &[]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{content}: {stderr}");
    let location = format!("data.csv:{line}:");
    assert!(
        stderr.contains(&location),
        "expected {location} in {stderr}"
    );
    assert!(stderr.contains(rule), "expected {rule:?} in {stderr}");
    assert!(!stderr.contains("panicked"));
}

const HEADER: &str = "t,v,omega,i1,i2,i3\n";
const ROW0: &str = "0,0.04,0,0.0074221,0.0061069,0.0060229\n";

#[test]
fn csv_errors_name_line_and_column() {
    csv_error(
        &format!("{HEADER}{ROW0}0.01,inf,0,0.0074,0.0061,0.0060\n"),
        3,
        "column `v`: inf is not finite",
    );
    csv_error(
        &format!("{HEADER}{ROW0}inf,0.04,0,0.0074,0.0061,0.0060\n"),
        3,
        "column `t`: inf is not finite",
    );
    csv_error(
        &format!("{HEADER}{ROW0}0.01,0.04,-inf,0.0074,0.0061,0.0060\n"),
        3,
        "column `omega`",
    );
    csv_error(
        &format!("{HEADER}{ROW0}0.01,0.04,0,0.0074,inf,0.0060\n"),
        3,
        "column `i2`: inf is not finite",
    );
    csv_error(
        &format!("{HEADER}{ROW0}0.01,0.04,0,0.0074,abc,0.0060\n"),
        3,
        "column `i2`: `abc` is not a number",
    );
    csv_error(
        &format!("{HEADER}{ROW0}0,0.04,0,0.0074,0.0061,0.0060\n"),
        3,
        "t must increase strictly",
    );
    csv_error(
        &format!("{HEADER}{ROW0}0.01,0.04,0,0.0074,0.0061\n"),
        3,
        "ragged row",
    );
    csv_error(
        &format!("{HEADER}{ROW0}0.01,,0,0.0074,0.0061,0.0060\n"),
        3,
        "column `v`: empty cell",
    );
    csv_error(
        &format!("t,v,i1,i2,i3\n{ROW0}"),
        1,
        "missing required column `omega`",
    );
    csv_error(HEADER, 2, "no data rows");
    csv_error(
        "t,v,omega,i1,i2,i3,true_d\n0,0.04,0,0.0074,0.0061,0.006,0.2\n",
        1,
        "incomplete truth",
    );
    csv_error("t,v,omega,i1,i1,i2,i3\n", 1, "duplicate column `i1`");
}

#[test]
fn an_empty_file_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let csv = dir.path().join("data.csv");
    std::fs::write(&csv, "").unwrap();
    let output = run_on(dir.path(), &path, &csv, &[]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("data.csv: empty file"));
}

#[test]
fn empty_and_nan_currents_are_missing_measurements_and_extra_columns_are_named_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let original = std::fs::read_to_string(repo("fixtures/sphere.csv")).unwrap();
    let mut lines: Vec<String> = original.lines().map(|l| format!("{l},x")).collect();
    lines[0] = lines[0].replace(",x", ",comment");
    // Rows 200–259 lose every current (empty or NaN), rows 300–309 only their second one.
    for (k, line) in lines.iter_mut().enumerate().take(310).skip(200) {
        let mut fields: Vec<String> = line.split(',').map(str::to_string).collect();
        let blank = if k % 2 == 0 { "" } else { "NaN" };
        if k < 260 {
            for field in &mut fields[3..6] {
                *field = blank.into();
            }
        } else if k >= 300 {
            fields[4] = blank.into();
        }
        *line = fields.join(",");
    }
    let csv = dir.path().join("gappy.csv");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let output = run_on(dir.path(), &path, &csv, &[]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert_eq!(stderr.matches("comment").count(), 1, "{stderr}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("rows without currents 60, partial rows 10, missing cells 190"),
        "{stdout}"
    );
    let estimates = std::fs::read_to_string(dir.path().join("out/estimates.csv")).unwrap();
    assert!(!estimates.to_lowercase().contains("nan"));
    // Rows without a measurement have an empty NIS cell; the others, partial ones included, a
    // number.
    let nis_column = estimates
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "nis")
        .unwrap();
    let empty = estimates
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(nis_column) == Some(""))
        .count();
    assert_eq!(empty, 60);
    let s = summary(dir.path());
    assert!(s["position_error_final"].as_f64().unwrap() < 0.002, "{s}");
}

#[test]
fn a_failed_run_leaves_earlier_outputs_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    assert_eq!(run(dir.path(), &path, &[]).0, 0);
    let before = std::fs::read(dir.path().join("out/estimates.csv")).unwrap();
    let summary_before = std::fs::read(dir.path().join("out/summary.json")).unwrap();
    let csv = dir.path().join("bad.csv");
    std::fs::write(
        &csv,
        format!("{HEADER}{ROW0}0.01,0.04,0,0.0074,inf,0.0060\n"),
    )
    .unwrap();
    let output = run_recorded(&path, &csv, &dir.path().join("out"), &[]);
    assert_eq!(output.status.code(), Some(2));
    assert_eq!(
        std::fs::read(dir.path().join("out/estimates.csv")).unwrap(),
        before
    );
    assert_eq!(
        std::fs::read(dir.path().join("out/summary.json")).unwrap(),
        summary_before
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path().join("out"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn usage_errors_exit_2_and_help_exits_0() {
    assert_eq!(
        elocate().arg("run").output().unwrap().status.code(),
        Some(2)
    );
    assert_eq!(
        elocate().arg("frobnicate").output().unwrap().status.code(),
        Some(2)
    );
    assert_eq!(
        elocate().arg("--help").output().unwrap().status.code(),
        Some(0)
    );
    let missing = elocate()
        .args(["run", "does-not-exist.toml", "--no-recording"])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("does-not-exist.toml: cannot read"));
}

#[test]
fn a_numerical_failure_exits_1_naming_the_row_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let (code, stderr) = run(
        dir.path(),
        &path,
        &[
            "--set",
            "filter.initial_sd.d=1e200",
            "--set",
            "filter.search=off",
        ],
    );
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.contains(
            "numerical failure at row 1 (t = 0 s): the predicted covariance is not finite"
        ),
        "{stderr}"
    );
    assert!(!dir.path().join("out/estimates.csv").exists());
}

#[test]
fn a_simulation_too_long_to_write_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(
        dir.path(),
        &[(
            "measurement_sd = 2e-7",
            "measurement_sd = 2e-7\n[truth]\ninitial = { d = 0.257, theta = 0.294, a = 0.0305 }\n[simulate]\ndt = 1e-9\nsegments = [ { duration = 10.0, v = 0.04, omega = 0.0 } ]",
        )],
    );
    assert_simulate_error(&path, "scenario.toml:22:", "would give 10000000001 rows");
}

/// A spreadsheet's CRLF line ends and blank lines do not shift the line an error names: the
/// CSV reader alone named line 2 for a bad cell on line 3 of a CRLF file (it counts the "\n"
/// of a "\r\n", and any blank lines, into the row before). Both readings of the CSV: checked
/// before the bank runs, and read ahead by the single filter.
#[test]
fn crlf_line_ends_and_blank_lines_keep_the_lines_of_errors() {
    let bad = "0.01,0.04,0,0.0074,abc,0.0060\n";
    for search in [None, Some("off")] {
        for (content, line) in [
            (format!("{HEADER}{ROW0}{bad}"), 3),
            (format!("{HEADER}{ROW0}{bad}").replace('\n', "\r\n"), 3),
            (format!("{HEADER}\n{ROW0}\n\n{bad}"), 6),
            (
                format!("{HEADER}\n{ROW0}\n\n{bad}").replace('\n', "\r\n"),
                6,
            ),
            (format!("{HEADER}{ROW0}\r\n0.01,0.04,0\r\n"), 4),
            // Lines that end in a lone '\r' (old Mac exports).
            (format!("{HEADER}{ROW0}{bad}").replace('\n', "\r"), 3),
            (format!("{HEADER}\n{ROW0}\n\n{bad}").replace('\n', "\r"), 6),
            (
                format!("{HEADER}{ROW0}0.01,0.04,0\n").replace('\n', "\r"),
                3,
            ),
        ] {
            let dir = tempfile::tempdir().unwrap();
            let filter = search.map(|search| format!("[filter]\nsearch = \"{search}\""));
            let replacements: Vec<(&str, &str)> =
                filter.iter().map(|f| ("[filter]", f.as_str())).collect();
            let path = scenario(dir.path(), &replacements);
            let csv = dir.path().join("data.csv");
            std::fs::write(&csv, &content).unwrap();
            let output = run_on(dir.path(), &path, &csv, &[]);
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert_eq!(output.status.code(), Some(2), "{content:?}: {stderr}");
            assert!(
                stderr.contains(&format!("data.csv:{line}:")),
                "{search:?}, {content:?}: expected line {line} in {stderr}"
            );
        }
    }
}

/// A record whose lines end in a lone '\r' reads as the same record: the same estimates.
#[test]
fn lone_carriage_returns_are_accepted_with_the_same_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let original = std::fs::read_to_string(repo("fixtures/sphere.csv")).unwrap();
    let estimates = |name: &str, text: &str| {
        let csv = dir.path().join(format!("{name}.csv"));
        std::fs::write(&csv, text).unwrap();
        let out = dir.path().join(name);
        let output = run_recorded(&path, &csv, &out, &["--no-recording"]);
        assert_eq!(
            output.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        std::fs::read_to_string(out.join("estimates.csv")).unwrap()
    };
    let lf = estimates("lf", &original);
    assert!(lf.lines().count() > 100);
    assert_eq!(estimates("cr", &original.replace('\n', "\r")), lf);
}

#[test]
fn a_byte_order_mark_and_crlf_line_ends_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let original = std::fs::read_to_string(repo("fixtures/sphere.csv")).unwrap();
    let csv = dir.path().join("excel.csv");
    std::fs::write(&csv, format!("\u{feff}{}", original.replace('\n', "\r\n"))).unwrap();
    let output = run_on(dir.path(), &path, &csv, &[]);
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

/// The bundled sphere CSV with row `bad` (1-based data row) replaced by one whose i2 is `inf`.
fn sphere_csv_bad_at(dir: &Path, bad: usize) -> (PathBuf, usize) {
    let text = std::fs::read_to_string(repo("fixtures/sphere.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let i2 = header.iter().position(|c| *c == "i2").unwrap();
    let mut cells: Vec<String> = lines[bad].split(',').map(str::to_string).collect();
    cells[i2] = "inf".into();
    lines[bad] = cells.join(",");
    let path = dir.join("late.csv");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    (path, i2 + 1)
}

/// With `search = "off"` the filter reads the CSV as it is parsed (read ahead): a bad cell in
/// the record's last row is still an input error (exit 2, naming its line and column) after
/// the filter has taken every row before it, and nothing is written, not even the folder.
#[test]
fn a_bad_last_row_read_ahead_is_an_input_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let rows = std::fs::read_to_string(repo("fixtures/sphere.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let (csv, column) = sphere_csv_bad_at(dir.path(), rows);
    let output = run_on(dir.path(), &path, &csv, &["--set", "filter.search=off"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("late.csv:{}:{column}:", rows + 1)),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists(), "{stderr}");
}

/// An error in the file wins over a numerical failure the filter met first: the run that
/// fails at row 1 (an initial σ of 1e200) on a file whose row 900 is malformed exits 2 naming
/// row 900, as it would have had the file been checked before filtering.
#[test]
fn an_input_error_wins_over_an_earlier_numerical_failure() {
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), &[]);
    let (csv, column) = sphere_csv_bad_at(dir.path(), 900);
    let output = run_on(
        dir.path(),
        &path,
        &csv,
        &[
            "--set",
            "filter.initial_sd.d=1e200",
            "--set",
            "filter.search=off",
        ],
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("late.csv:901:{column}:")),
        "{stderr}"
    );
    assert!(!stderr.contains("numerical failure"), "{stderr}");
    assert!(!dir.path().join("out").exists(), "{stderr}");
}

/// Runs the single filter, with the recording, on the sphere CSV whose row 900 is bad, into
/// `out` (below `dir`); asserts exit 2 naming that row's bad cell, and returns stderr.
fn bad_row_900_read_ahead_into(dir: &Path, out: &str) -> String {
    let path = scenario(dir, &[]);
    let (csv, column) = sphere_csv_bad_at(dir, 900);
    let output = run_recorded(&path, &csv, &dir.join(out), &["--set", "filter.search=off"]);
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("late.csv:901:{column}:")),
        "{stderr}"
    );
    stderr
}

/// With the recording on, the run stages `recording.rrd` (creating its folders) before any row
/// is read; a bad row read ahead later still leaves no file and no folder, however deep.
#[test]
fn a_bad_row_read_ahead_removes_the_folders_the_run_created() {
    let dir = tempfile::tempdir().unwrap();
    let stderr = bad_row_900_read_ahead_into(dir.path(), "out/deep/run");
    assert!(!dir.path().join("out").exists(), "{stderr}");
}

/// An output that cannot be staged (its folder would sit under a file) gives way to an error in
/// the CSV read ahead: exit 2 naming the bad row, as when the CSV is checked first.
#[test]
fn an_input_error_wins_over_an_output_that_cannot_be_staged() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a-file"), "").unwrap();
    bad_row_900_read_ahead_into(dir.path(), "a-file/out");
}
