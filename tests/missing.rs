//! A dropped channel is not a dropped row (issue 10): a row with some currents missing updates
//! with the receivers that are present, and a row with none only predicts. The oracle is the
//! Kalman filter of the present channels alone on a linear model.

use crate::common;

use approx::assert_relative_eq;
use assert_cmd::Command;
use common::repo;
use elocate::filter::{SigmaWeights, System, Ukf};
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector3};

struct Linear;

fn observation() -> SMatrix<f64, 3, 3> {
    SMatrix::<f64, 3, 3>::new(1.0, 0.0, 0.0, 0.5, 0.0, 2.0, 0.0, 1.0, -1.0)
}

impl System<3, 3> for Linear {
    type Control = ();
    fn propagate(&self, x: &SVector<f64, 3>, _: &(), _: f64) -> SVector<f64, 3> {
        *x
    }
    fn observe(&self, x: &SVector<f64, 3>) -> Option<SVector<f64, 3>> {
        Some(observation() * x)
    }
}

#[test]
fn a_row_with_one_current_missing_is_the_update_with_the_other_two() {
    let x0 = Vector3::new(0.3, -0.1, 2.0);
    let p0 = Matrix3::from_diagonal(&Vector3::new(0.5, 0.2, 1.0));
    let rm = Matrix3::from_diagonal(&Vector3::new(0.01, 0.04, 0.02));
    let mut ukf = Ukf::<3, 3>::new(x0, p0, SigmaWeights::new(3, 1.0, 2.0, 0.0), rm);
    let z = Vector3::new(0.4, 4.0, 999.0);
    let innovation = ukf
        .update_present(&Linear, &z, &[true, true, false])
        .unwrap();
    // The Kalman filter of receivers 1 and 2 alone.
    let h = observation().fixed_rows::<2>(0).into_owned();
    let r2 = Matrix2::from_diagonal(&nalgebra::Vector2::new(0.01, 0.04));
    let s = h * p0 * h.transpose() + r2;
    let gain = p0 * h.transpose() * s.try_inverse().unwrap();
    let nu = z.fixed_rows::<2>(0) - h * x0;
    let x = x0 + gain * nu;
    let p = p0 - gain * s * gain.transpose();
    assert_relative_eq!(ukf.x, x, max_relative = 1e-12);
    assert_relative_eq!(ukf.p, p, max_relative = 1e-12, epsilon = 1e-15);
    let nis = (nu.transpose() * s.try_inverse().unwrap() * nu)[(0, 0)];
    assert_relative_eq!(innovation.nis.unwrap(), nis, max_relative = 1e-12);
    // log N over the two present channels.
    let expected = -0.5 * (nis + s.determinant().ln() + 2.0 * (2.0 * std::f64::consts::PI).ln());
    assert_relative_eq!(
        innovation.log_likelihood.unwrap(),
        expected,
        max_relative = 1e-12
    );
}

#[test]
fn a_row_with_every_current_missing_only_predicts() {
    let x0 = Vector3::new(0.3, -0.1, 2.0);
    let p0 = Matrix3::from_diagonal(&Vector3::new(0.5, 0.2, 1.0));
    let rm = Matrix3::identity() * 0.01;
    let mut ukf = Ukf::<3, 3>::new(x0, p0, SigmaWeights::new(3, 1.0, 2.0, 0.0), rm);
    let innovation = ukf
        .update_present(&Linear, &Vector3::zeros(), &[false; 3])
        .unwrap();
    assert_eq!(ukf.x, x0);
    assert_eq!(ukf.p, p0);
    assert!(innovation.nis.is_none() && innovation.log_likelihood.is_none());
    assert_relative_eq!(
        innovation.predicted,
        observation() * x0,
        max_relative = 1e-12
    );
}

/// The sphere fixture with one row in ten of i2 blanked: those rows keep i1 and i3. Measured:
/// 100 partial rows and one row without currents, 103 missing cells; the final centre error is
/// 0.20 mm (0.22 mm with every current).
#[test]
fn blanked_cells_are_counted_apart_and_their_rows_still_update() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo("fixtures/sphere.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let column = header.split(',').position(|c| c == "i2").unwrap();
    let mut out = vec![header.to_string()];
    let mut row_without = 0;
    for (k, line) in lines.enumerate() {
        let mut cells: Vec<String> = line.split(',').map(String::from).collect();
        if k % 10 == 5 {
            cells[column] = String::new();
        }
        if k == 7 {
            // One row loses every current.
            for name in ["i1", "i2", "i3"] {
                let c = header.split(',').position(|h| h == name).unwrap();
                cells[c] = String::new();
            }
            row_without += 1;
        }
        out.push(cells.join(","));
    }
    let csv = dir.path().join("blanked.csv");
    std::fs::write(&csv, out.join("\n") + "\n").unwrap();
    Command::cargo_bin("elocate")
        .unwrap()
        .arg("run")
        .arg(repo("scenarios/sphere.toml"))
        .arg("--data")
        .arg(&csv)
        .arg("--out")
        .arg(dir.path().join("out"))
        .arg("--no-recording")
        .assert()
        .success();
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("out/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["missing_rows"], row_without);
    assert_eq!(summary["partial_rows"], 100);
    assert_eq!(summary["missing_cells"], 100 + 3);
    let estimates = std::fs::read_to_string(dir.path().join("out/estimates.csv")).unwrap();
    let nis_column = estimates
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "nis")
        .unwrap();
    let nis = |row: usize| -> String {
        estimates
            .lines()
            .nth(row + 1)
            .unwrap()
            .split(',')
            .nth(nis_column)
            .unwrap()
            .to_string()
    };
    // A partial row has a NIS (it was updated); the row without currents has none.
    assert!(!nis(5).is_empty());
    assert!(nis(7).is_empty());
    let error = summary["position_error_final"].as_f64().unwrap();
    assert!(error < 2e-3, "{error}");
}

/// A row with two of three receivers has a NIS of χ²(2): 0.1 lies inside χ²(2)'s 95 % interval
/// (0.05–7.4) but below χ²(3)'s (0.22–9.3), so it must not count as outside.
#[test]
fn a_partial_row_is_judged_by_the_receivers_it_had() {
    use elocate::output::summary::Consistency;
    use elocate::run::StepRecord;
    let record = |present: u8, nis: f64| StepRecord {
        t: 0.0,
        v: 0.0,
        omega: 0.0,
        state: [0.0; 8],
        sd: [0.0; 8],
        center_covariance: [0.0; 3],
        predicted: [0.0; 8],
        measured: None,
        nis: Some(nis),
        nees: None,
        truth: None,
        projections: 0,
        present,
    };
    let partial: Vec<StepRecord> = (0..10).map(|_| record(2, 0.1)).collect();
    assert_eq!(Consistency::of(&partial, 3, 3).nis_outside95, 0.0);
    let whole: Vec<StepRecord> = (0..10).map(|_| record(3, 0.1)).collect();
    assert_eq!(Consistency::of(&whole, 3, 3).nis_outside95, 1.0);
}
