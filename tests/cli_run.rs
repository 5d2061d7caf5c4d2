//! `elocate run` end to end: the exact columns of estimates.csv and keys of summary.json (an
//! interface scripts read), several scenarios in parallel into their own folders, `--smooth`,
//! and the default output folder.

use crate::common;

use assert_cmd::Command;
use common::repo;

fn elocate() -> Command {
    Command::cargo_bin("elocate").unwrap()
}

#[test]
fn estimates_and_summary_have_exactly_the_specified_names() {
    let dir = tempfile::tempdir().unwrap();
    elocate()
        .arg("run")
        .arg(repo("scenarios/corner.toml"))
        .arg("--out")
        .arg(dir.path())
        .arg("--no-recording")
        .assert()
        .success();
    let estimates = std::fs::read_to_string(dir.path().join("estimates.csv")).unwrap();
    let header = estimates.lines().next().unwrap();
    assert_eq!(
        header,
        "t,dx,dy,theta_c,d,theta,a,sd_dx,sd_dy,sd_theta_c,sd_d,sd_theta,sd_a,pred_i1,pred_i2,pred_i3,nis,\
         err_dx,err_dy,err_theta_c,err_d,err_theta,err_a,position_error"
    );
    assert_eq!(estimates.lines().count(), 2502);
    assert!(!estimates.to_lowercase().contains("nan") && !estimates.contains("inf"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    // `warnings` is there only when something needs saying, `runner_up` only when the bank has
    // a hypothesis at another place.
    let mut keys: Vec<&str> = summary
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .filter(|k| !["warnings", "runner_up"].contains(k))
        .collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "ambiguous",
            "consistency",
            "filter_start",
            "final",
            "final_error",
            "final_sd",
            "hypotheses",
            "missing_cells",
            "missing_rows",
            "nis_mean",
            "partial_rows",
            "position_error_final",
            "position_error_mean",
            "position_sd_final",
            "projections",
            "provenance",
            "rmse",
            "runtime_s",
            "scene",
            "search",
            "steps",
            "steps_per_second"
        ]
    );
    assert_eq!(summary["scene"], "corner");
    assert_eq!(summary["steps"], 2501);
    for table in ["final", "final_sd", "final_error", "rmse"] {
        let mut states: Vec<&str> = summary[table]
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        states.sort_unstable();
        assert_eq!(
            states,
            ["a", "d", "dx", "dy", "theta", "theta_c"],
            "{table}"
        );
    }
    assert!(summary["position_error_final"].as_f64().unwrap() < 1e-3);
    // The centre's σ is √ of the trace of J P Jᵀ, J = ∂(d cos θ, d sin θ)/∂(d, θ): the trace is
    // var d + d² var θ in closed form (cov(d, θ) cancels), from `final` and `final_sd` alone.
    let (d, sd_d, sd_theta) = (
        summary["final"]["d"].as_f64().unwrap(),
        summary["final_sd"]["d"].as_f64().unwrap(),
        summary["final_sd"]["theta"].as_f64().unwrap(),
    );
    let sd = summary["position_sd_final"].as_f64().unwrap();
    let closed_form = (sd_d * sd_d + d * d * sd_theta * sd_theta).sqrt();
    assert!(
        (sd - closed_form).abs() <= 1e-12 * closed_form,
        "{sd} {closed_form}"
    );
    // A sphere the record places (3.0 mm against a = 30 mm): no warning says otherwise.
    assert!(
        sd < 5e-3 && sd < summary["final"]["a"].as_f64().unwrap(),
        "{sd}"
    );
    assert!(summary.get("warnings").is_none(), "{summary}");
}

fn sha256_hex(path: &std::path::Path) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(std::fs::read(path).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn summary_names_the_files_by_their_sha256_the_overrides_and_the_settings() {
    let dir = tempfile::tempdir().unwrap();
    let data = repo("fixtures/cube.csv");
    let scenario = repo("scenarios/cube.toml");
    elocate()
        .arg("run")
        .arg(&scenario)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(dir.path())
        .args([
            "--no-recording",
            "--set",
            "filter.search=off",
            "--set",
            "filter.alpha=0.5",
        ])
        .assert()
        .success();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    let p = &summary["provenance"];
    assert_eq!(p["elocate_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(p["data"]["sha256"], sha256_hex(&data), "{p}");
    assert_eq!(p["data"]["path"], data.display().to_string());
    assert_eq!(p["scenario"]["sha256"], sha256_hex(&scenario));
    assert_eq!(p["scenario"]["path"], scenario.display().to_string());
    assert_eq!(
        p["overrides"],
        serde_json::json!(["filter.search=off", "filter.alpha=0.5"])
    );
    let settings = &p["settings"];
    assert_eq!(settings["scene"], "cube");
    assert_eq!(settings["filter"]["alpha"], 0.5);
    assert_eq!(settings["filter"]["search"], "off");
    assert_eq!(
        settings["filter"]["measurement_sd"],
        serde_json::json!([2e-7, 2e-7, 2e-7])
    );
    for key in ["initial", "initial_sd", "process_sd", "beta", "kappa"] {
        assert!(!settings["filter"][key].is_null(), "{key}: {settings}");
    }
    assert_eq!(settings["model"]["multipole_order"], 1);
    assert_eq!(settings["medium"]["conductivity"], 0.04);
    assert_eq!(settings["sensor"]["voltage"], 5.0);
    assert_eq!(
        settings["sensor"]["electrodes"].as_array().unwrap().len(),
        4
    );
    assert!(settings["object"]["conductivity"].is_number());
    assert!(settings["object"]["side"].is_number());
}

#[test]
fn a_cube_reports_a_over_side_and_a_csv_without_truth_has_no_error_columns() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo("fixtures/cube.csv")).unwrap();
    let stripped: String = text
        .lines()
        .map(|l| l.split(',').take(6).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    let csv = dir.path().join("no-truth.csv");
    std::fs::write(&csv, stripped).unwrap();
    elocate()
        .arg("run")
        .arg(repo("scenarios/cube.toml"))
        .arg("--data")
        .arg(&csv)
        .arg("--out")
        .arg(dir.path().join("o"))
        .arg("--no-recording")
        .assert()
        .success();
    let header = std::fs::read_to_string(dir.path().join("o/estimates.csv"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_string();
    assert_eq!(
        header,
        "t,d,theta,a,sd_d,sd_theta,sd_a,pred_i1,pred_i2,pred_i3,nis"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("o/summary.json")).unwrap())
            .unwrap();
    let ratio = summary["a_over_side"].as_f64().unwrap();
    assert!((0.62..0.66).contains(&ratio), "{ratio}");
    assert!(summary.get("rmse").is_none());
}

#[test]
fn several_scenarios_run_in_parallel_into_their_own_folders() {
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, "scene = \"sphere\"\n").unwrap();
    let output = elocate()
        .arg("run")
        .arg(repo("scenarios/sphere.toml"))
        .arg(repo("scenarios/cube.toml"))
        .arg(&broken)
        .arg("--out")
        .arg(dir.path())
        .args(["--no-recording", "--jobs", "2"])
        .output()
        .unwrap();
    assert_eq!(
        output.status.code(),
        Some(2),
        "the broken scenario decides the exit code"
    );
    assert!(String::from_utf8_lossy(&output.stderr).contains("broken.toml"));
    for stem in ["sphere", "cube"] {
        assert!(
            dir.path().join(stem).join("estimates.csv").exists(),
            "{stem}"
        );
        assert!(dir.path().join(stem).join("summary.json").exists());
    }
    assert!(!dir.path().join("broken").exists());
}

#[test]
fn smooth_writes_smoothed_estimates_and_their_summary() {
    let dir = tempfile::tempdir().unwrap();
    elocate()
        .arg("run")
        .arg(repo("scenarios/sphere.toml"))
        .arg("--out")
        .arg(dir.path())
        .args(["--smooth", "--no-recording", "--set", "filter.search=off"])
        .assert()
        .success();
    let smoothed = std::fs::read_to_string(dir.path().join("smoothed.csv")).unwrap();
    let estimates = std::fs::read_to_string(dir.path().join("estimates.csv")).unwrap();
    assert_eq!(smoothed.lines().next(), estimates.lines().next());
    assert_eq!(smoothed.lines().count(), estimates.lines().count());
    // The last row's estimate is the same (nothing after it to smooth with); the first is not.
    // Its t, states and σ (the first 7 columns) agree; pred and nis are h at the smoothed
    // estimate and the residual's NIS, not the filter's innovation.
    let head = |line: Option<&str>| -> Vec<String> {
        line.unwrap().split(',').take(7).map(String::from).collect()
    };
    assert_eq!(
        head(smoothed.lines().last()),
        head(estimates.lines().last())
    );
    assert_ne!(smoothed.lines().nth(1), estimates.lines().nth(1));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    let filtered = summary["position_error_mean"].as_f64().unwrap();
    let smoothed_mean = summary["smoothed"]["position_error_mean"].as_f64().unwrap();
    assert!(
        smoothed_mean < 0.5 * filtered,
        "{smoothed_mean} vs {filtered}"
    );
}

#[test]
fn the_default_output_folder_is_out_slash_stem() {
    let dir = tempfile::tempdir().unwrap();
    elocate()
        .current_dir(dir.path())
        .arg("run")
        .arg(repo("scenarios/sphere.toml"))
        .assert()
        .success();
    for file in ["estimates.csv", "summary.json", "recording.rrd"] {
        assert!(dir.path().join("out/sphere").join(file).exists(), "{file}");
    }
}

#[test]
fn scenarios_whose_outputs_coincide_are_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    // Two scenarios with the same stem in different folders.
    for folder in ["exp1", "exp2"] {
        std::fs::create_dir_all(dir.path().join(folder)).unwrap();
        let text = std::fs::read_to_string(repo("scenarios/sphere.toml"))
            .unwrap()
            .replace("../fixtures/", &format!("{}/", repo("fixtures").display()));
        std::fs::write(dir.path().join(folder).join("scenario.toml"), text).unwrap();
    }
    let output = elocate()
        .current_dir(dir.path())
        .args([
            "run",
            "exp1/scenario.toml",
            "exp2/scenario.toml",
            "--no-recording",
        ])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("exp1/scenario.toml and exp2/scenario.toml would both write into")
            && stderr.contains("out/scenario")
            && stderr.contains("rename one of the files"),
        "{stderr}"
    );
    assert!(!dir.path().join("out").exists());
    // One scenario named twice.
    let output = elocate()
        .current_dir(dir.path())
        .args([
            "run",
            "exp1/scenario.toml",
            "exp1/scenario.toml",
            "--no-recording",
        ])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("name each scenario once"));
    assert!(!dir.path().join("out").exists());
}
