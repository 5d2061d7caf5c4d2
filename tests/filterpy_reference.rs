//! The UKF against an independent implementation: filterpy's UKF of the same model at α = 1e-3
//! (fixtures/reference/filterpy-sphere-alpha1e-3.csv, provenance in that folder's README) on the
//! record it was computed from, fixtures/reference/filterpy-sphere-input.csv (the sphere fixture
//! as simulated before the noise generator became ChaCha20; kept so that the reference stays
//! valid without filterpy at hand). Every row's estimate and standard deviation must agree to 8e-4 of the
//! standard deviation; measured: 2.9e-4 of it (the bound leaves a margin of about 2.75×). The
//! corner scene is checked the same way against `tools/filterpy_corner.py`.

use crate::common;

use common::repo;
use elocate::pipeline::load_experiment;
use elocate::run::{RunOptions, run};
use elocate::scenario::Scenario;

#[test]
fn estimates_and_standard_deviations_match_filterpy_at_every_row() {
    let scenario = Scenario::load(
        &repo("scenarios/sphere.toml"),
        &[
            "filter.alpha=1e-3".to_string(),
            "filter.search=off".to_string(),
        ],
    )
    .unwrap();
    let input = repo("fixtures/reference/filterpy-sphere-input.csv");
    let experiment = load_experiment(&scenario, Some(&input)).unwrap();
    let output = run(&scenario, &experiment, RunOptions::default()).unwrap();
    assert_eq!(output.projections, 0, "the reference has no projections");
    let text =
        std::fs::read_to_string(repo("fixtures/reference/filterpy-sphere-alpha1e-3.csv")).unwrap();
    let reference: Vec<Vec<f64>> = text
        .lines()
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(reference.len(), output.filter().records.len());
    let mut worst: f64 = 0.0;
    for (r, row) in output.filter().records.iter().zip(&reference) {
        assert_eq!(r.t, row[0]);
        for i in 0..3 {
            let difference = elocate::run::state_error(output.scene, i, r.state[i], row[1 + i]);
            worst = worst
                .max(difference.abs() / r.sd[i])
                .max((r.sd[i] - row[4 + i]).abs() / r.sd[i]);
        }
    }
    eprintln!("worst disagreement with filterpy: {worst:.2e} of the standard deviation");
    assert!(worst < 8e-4, "{worst}");
}

/// The corner scene (six states, walls by images, projections for h) against filterpy's UKF of
/// the same model, `tools/filterpy_corner.py` on the bundled corner fixture from the scenario's
/// `initial` (fixtures/reference/filterpy-corner.csv, every 10th row). Every state and standard
/// deviation must agree to 1e-6 of the standard deviation; measured: 2.0e-8 of it (θ), a margin
/// of 50×. The run projects sigma points onto the domain, as the reference does.
#[test]
fn the_corner_matches_filterpy_at_every_tenth_row() {
    let scenario = Scenario::load(
        &repo("scenarios/corner.toml"),
        &["filter.search=off".to_string()],
    )
    .unwrap();
    let experiment = load_experiment(&scenario, None).unwrap();
    let output = run(&scenario, &experiment, RunOptions::default()).unwrap();
    assert!(output.projections > 0, "the comparison covers projections");
    let text = std::fs::read_to_string(repo("fixtures/reference/filterpy-corner.csv")).unwrap();
    let reference: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let records = &output.filter().records;
    assert_eq!(reference.len(), records.len().div_ceil(10));
    let mut worst: f64 = 0.0;
    for (row, r) in reference.iter().zip(records.iter().step_by(10)) {
        assert_eq!(r.t, row[0]);
        for i in 0..6 {
            let difference = elocate::run::state_error(output.scene, i, r.state[i], row[1 + i]);
            worst = worst
                .max(difference.abs() / r.sd[i])
                .max((r.sd[i] - row[7 + i]).abs() / r.sd[i]);
        }
    }
    eprintln!("worst disagreement with filterpy (corner): {worst:.2e} of the standard deviation");
    assert!(worst < 1e-6, "{worst}");
}
