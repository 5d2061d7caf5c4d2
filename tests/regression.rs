//! Regression on reference runs: the three paper scenarios, run again, against the committed
//! estimates in fixtures/reference/ (provenance in its README), through `elocate compare`.

use crate::common;

use assert_cmd::Command;
use common::repo;

fn elocate() -> Command {
    Command::cargo_bin("elocate").unwrap()
}

#[test]
fn the_paper_scenarios_reproduce_their_reference_estimates() {
    let dir = tempfile::tempdir().unwrap();
    for scenario in ["sphere", "cube", "corner"] {
        let out = dir.path().join(scenario);
        elocate()
            .arg("run")
            .arg(repo(&format!("scenarios/{scenario}.toml")))
            .arg("--out")
            .arg(&out)
            .arg("--no-recording")
            .assert()
            .success();
        let output = elocate()
            .arg("compare")
            .arg(out.join("estimates.csv"))
            .arg(repo(&format!(
                "fixtures/reference/{scenario}.estimates.csv"
            )))
            .output()
            .unwrap();
        let report = String::from_utf8_lossy(&output.stdout);
        assert_eq!(
            output.status.code(),
            Some(0),
            "{scenario} drifted from its reference:\n{report}"
        );
        let rows = if scenario == "corner" { 2501 } else { 1001 };
        assert!(
            report.contains(&format!(
                "{rows} rows matched on t, 0 reference rows unmatched"
            )),
            "{report}"
        );
    }
}

/// Shifts column `column` of an estimates CSV by `delta` in every row.
fn drifted(text: &str, column: &str, delta: f64) -> String {
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let index = header.split(',').position(|c| c == column).unwrap();
    let mut out = vec![header.to_string()];
    for line in lines {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        cells[index] = (cells[index].parse::<f64>().unwrap() + delta).to_string();
        out.push(cells.join(","));
    }
    out.join("\n") + "\n"
}

#[test]
fn compare_passes_identical_and_fails_drifted_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let reference = repo("fixtures/reference/sphere.estimates.csv");
    elocate()
        .arg("compare")
        .arg(&reference)
        .arg(&reference)
        .assert()
        .code(0);

    let moved = dir.path().join("moved.csv");
    std::fs::write(
        &moved,
        drifted(&std::fs::read_to_string(&reference).unwrap(), "d", 0.01),
    )
    .unwrap();
    let output = elocate()
        .arg("compare")
        .arg(&moved)
        .arg(&reference)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&output.stdout);
    assert_eq!(output.status.code(), Some(1), "{report}");
    assert!(report.contains("FAIL d: worst |diff| = 1.0000"), "{report}");
    assert!(!report.contains("FAIL theta"), "only d moved: {report}");
    // A 1 cm drift passes a 2 cm tolerance on d, and still fails 5 mm.
    elocate()
        .arg("compare")
        .arg(&moved)
        .arg(&reference)
        .args(["--tol", "d=0.02"])
        .assert()
        .code(0);
    elocate()
        .arg("compare")
        .arg(&moved)
        .arg(&reference)
        .args(["--tol", "d=0.005"])
        .assert()
        .code(1);
}

#[test]
fn compare_reports_missing_rows_and_columns_and_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let reference = repo("fixtures/reference/sphere.estimates.csv");
    let text = std::fs::read_to_string(&reference).unwrap();
    let short = dir.path().join("short.csv");
    std::fs::write(
        &short,
        text.lines().take(500).collect::<Vec<_>>().join("\n") + "\n",
    )
    .unwrap();
    let output = elocate()
        .arg("compare")
        .arg(&short)
        .arg(&reference)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&output.stdout)
            .contains("499 rows matched on t, 502 reference rows unmatched")
    );

    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t,d\n0,abc\n").unwrap();
    let output = elocate()
        .arg("compare")
        .arg(&bad)
        .arg(&reference)
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&output.stderr)
            .contains("bad.csv:2:2: column `d`: `abc` is not a finite number")
    );
    elocate()
        .arg("compare")
        .arg(dir.path().join("none.csv"))
        .arg(&reference)
        .assert()
        .code(2);
    elocate()
        .arg("compare")
        .arg(&reference)
        .arg(&reference)
        .args(["--tol", "d=-1"])
        .assert()
        .code(2);
}
