//! `[object] conductivity = "estimate"` (issue 10): the contrast χ = (γs − γ)/(γs + 2γ) as a
//! state, κ_l = −3lχ / (2l + 1 + (l − 1)χ) for the multipoles. The oracles: the closed form of
//! κ_l against the conductivity form of SPEC §2, and simulated records of a perfect conductor
//! (χ = 1) and an insulator (χ = −½), reconstructed without telling the filter which.

use crate::common;

use common::repo;
use elocate::model::{MeasurementModel, ObjectConductivity, Probe, Sphere, World};
use elocate::run::{Estimator, RunOptions, position_error, run};
use elocate::scenario::Scenario;

#[test]
fn the_contrast_form_of_the_multipoles_matches_the_conductivity_form() {
    let electrodes = common::default_electrodes();
    let probe = Probe::<3>::from_slice(&electrodes).unwrap();
    let sphere = World::new(&[Sphere::from_polar(0.12, 0.5, 0.03)], None);
    for gs in [0.0, 0.004, 0.04, 0.4, 40.0] {
        let model = MeasurementModel::new(probe, 0.04, 5.0, ObjectConductivity::Finite(gs), 8);
        let chi = ObjectConductivity::Finite(gs).contrast(0.04);
        let by_conductivity = model.resistance(&sphere);
        let by_contrast = model.resistance_with_contrast(&sphere, chi);
        approx::assert_relative_eq!(by_conductivity, by_contrast, max_relative = 1e-12);
    }
    let perfect = MeasurementModel::new(probe, 0.04, 5.0, ObjectConductivity::Perfect, 8);
    approx::assert_relative_eq!(
        perfect.resistance(&sphere),
        perfect.resistance_with_contrast(&sphere, 1.0),
        max_relative = 1e-12
    );
}

/// Three passes (d, θ, a at the first row) of a perfect conductor and an insulator, L = 8,
/// seeded noise of 0.2 µA. Measured (filter: centre error, χ; refinement: centre error, χ):
///
/// | pass | conductor | insulator |
/// | --- | --- | --- |
/// | 0.15, 0.45, 0.02 | 0.97 mm, 0.80; 0.009 mm, 1.00 | 11.4 mm, −0.10; 0.11 mm, −0.48 |
/// | 0.20, 0.35, 0.02 | 1.56 mm, 0.71; 0.079 mm, 0.98 | 0.33 mm, −0.47; 0.057 mm, −0.50 |
/// | 0.18, 0.30, 0.025 | 5.04 mm, 0.47; 0.015 mm, 1.00 | 3.92 mm, −0.27; 0.011 mm, −0.50 |
///
/// The filter tells a conductor from an insulator every time, but it trades χ against a along
/// the valley where χa³ is constant; the refinement, which uses the whole record at once,
/// separates them.
#[test]
fn a_conductor_and_an_insulator_are_told_apart_without_being_told() {
    let path = repo("tests/data/contrast.toml");
    for (d, theta, a) in [(0.15, 0.45, 0.02), (0.20, 0.35, 0.02), (0.18, 0.30, 0.025)] {
        for chi in [1.0, -0.5] {
            let overrides: Vec<String> = vec![
                format!("truth.initial.d={d}"),
                format!("truth.initial.theta={theta}"),
                format!("truth.initial.a={a}"),
                format!("truth.initial.chi={chi}"),
            ];
            let scenario = Scenario::load(&path, &overrides).unwrap();
            assert_eq!(scenario.state_names(), ["d", "theta", "a", "chi"]);
            let experiment = elocate::simulate::simulate(&scenario, None).unwrap();
            let output = run(
                &scenario,
                &experiment,
                RunOptions {
                    refine: true,
                    ..RunOptions::default()
                },
            )
            .unwrap();
            let last = output.filter().records.last().unwrap();
            let case = format!("pass {d}, {theta}, {a}, χ = {chi}");
            // The filter: the right kind of material.
            assert_eq!(
                last.state[3] > 0.0,
                chi > 0.0,
                "{case}: filter χ {}",
                last.state[3]
            );
            // The refinement: χ and the centre.
            let refined = output.table(Estimator::Refinement).unwrap();
            let r = refined.records.last().unwrap();
            assert!(
                (r.state[3] - chi).abs() < 0.05,
                "{case}: refined χ {}",
                r.state[3]
            );
            let error = position_error(output.scene, &r.state[..4], &r.truth.unwrap()[..4]);
            assert!(error < 0.2e-3, "{case}: refined error {error}");
        }
    }
}

#[test]
fn at_the_dipole_order_the_record_cannot_separate_chi_from_a_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("l1.csv");
    let scenario = repo("tests/data/contrast.toml");
    let elocate = || assert_cmd::Command::cargo_bin("elocate").unwrap();
    elocate()
        .arg("simulate")
        .arg(&scenario)
        .arg("--out")
        .arg(&csv)
        .args(["--set", "model.multipole_order=1"])
        .assert()
        .success();
    let output = elocate()
        .arg("run")
        .arg(&scenario)
        .arg("--data")
        .arg(&csv)
        .arg("--out")
        .arg(dir.path().join("out"))
        .args(["--no-recording", "--set", "model.multipole_order=1"])
        .output()
        .unwrap();
    assert!(output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("cannot separate chi from a"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("out/summary.json")).unwrap(),
    )
    .unwrap();
    let object = &summary["object"];
    // Measured: correlation −0.984, χ = 0.76 for a perfect conductor, "conducting".
    assert!(object["a_chi_correlation"].as_f64().unwrap().abs() > 0.95);
    assert_eq!(object["kind"], "conducting");
    assert!(object["conductivity"].as_f64().unwrap() > 0.04);
}

#[test]
fn chi_has_its_defaults_and_its_range() {
    let scenario = Scenario::load(&repo("tests/data/contrast.toml"), &[]).unwrap();
    assert!(scenario.estimate_contrast);
    assert_eq!(scenario.filter.initial[3], 0.0);
    assert_eq!(scenario.filter.initial_sd[3], 0.5);
    assert_eq!(scenario.filter.process_sd[3], 0.0);
    let error = Scenario::load(
        &repo("tests/data/contrast.toml"),
        &["filter.initial.chi=1.5".to_string()],
    )
    .unwrap_err();
    assert!(
        error
            .to_string()
            .contains("the contrast chi must lie in [-0.5, 1]"),
        "{error}"
    );
    let error = Scenario::load(
        &repo("tests/data/contrast.toml"),
        &["object.conductivity=guess".to_string()],
    )
    .unwrap_err();
    assert!(error.to_string().contains("or \"estimate\""), "{error}");
}
