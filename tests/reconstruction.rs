//! End-to-end accuracy of the filter. On the simulated recordings of the paper's three
//! experiments (fixtures/, made by `elocate simulate` from scenarios/), on fresh seeds of the
//! same scenarios, and on the boundary-element recordings of ../shared/bem with seeded noise.
//! The figures each assertion's tolerance was derived from are written beside it.

use crate::common;

use common::{repo, shared};
use elocate::experiment::Experiment;
use elocate::output::Summary;
use elocate::pipeline::load_experiment;
use elocate::run::{Estimator, RunOptions, run};
use elocate::scenario::Scenario;
use rand_distr::{Distribution, Normal};

fn load(path: &str, overrides: &[&str]) -> Scenario {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load(&repo(path), &overrides).expect("scenario")
}

fn summarise(
    scenario: &Scenario,
    experiment: &Experiment,
    options: RunOptions,
) -> (Summary, Option<Summary>) {
    let output = run(scenario, experiment, options).expect("run");
    let smoothed = output
        .table(Estimator::Smoother)
        .map(|t| Summary::of(&output, &t.records, 0.0));
    (
        Summary::of(&output, &output.filter().records, 0.0),
        smoothed,
    )
}

fn final_errors(s: &Summary) -> (f64, f64) {
    let truth = s.truth.as_ref().expect("truth");
    (
        truth.position_error_final,
        truth.final_error[s.names.iter().position(|n| *n == "a").unwrap()].abs(),
    )
}

/// The first time after which the centre error stays below `limit`.
fn settled_after(scenario: &Scenario, experiment: &Experiment, limit: f64) -> f64 {
    let output = run(scenario, experiment, RunOptions::default()).unwrap();
    let n = output.states();
    let mut settled = output.filter().records.last().unwrap().t;
    for r in output.filter().records.iter().rev() {
        if elocate::run::position_error(output.scene, &r.state[..n], &r.truth.unwrap()[..n]) > limit
        {
            break;
        }
        settled = r.t;
    }
    settled
}

#[test]
fn paper_sphere_fixture() {
    let scenario = load("scenarios/sphere.toml", &[]);
    let experiment = load_experiment(&scenario, None).unwrap();
    let (s, _) = summarise(&scenario, &experiment, RunOptions::default());
    let (position, radius) = final_errors(&s);
    eprintln!(
        "sphere: final centre error {:.3} mm, radius error {:.3} mm",
        position * 1e3,
        radius * 1e3
    );
    // Measured: 0.27 mm and 0.24 mm.
    assert!(position < 1.0e-3 && radius < 1.0e-3);
    let settled = settled_after(&scenario, &experiment, 5e-3);
    eprintln!("sphere: centre error below 5 mm from t = {settled:.2} s");
    // Measured: from t = 2.9 s on, as the sphere (x = 0.246 m) comes within about a body length.
    assert!(settled < 6.0);
}

#[test]
fn paper_cube_fixture() {
    let scenario = load("scenarios/cube.toml", &[]);
    let experiment = load_experiment(&scenario, None).unwrap();
    let (s, _) = summarise(&scenario, &experiment, RunOptions::default());
    let (position, radius) = final_errors(&s);
    let ratio = s.a_over_side.unwrap();
    eprintln!(
        "cube: final centre error {:.3} mm, radius error {:.3} mm, a/side {ratio:.4}",
        position * 1e3,
        radius * 1e3
    );
    // Measured: 0.41 mm, 0.09 mm, a/side = 0.6366 (simulated with a = 0.6389 side).
    assert!(position < 1.5e-3 && radius < 1.0e-3);
    assert!((0.62..0.66).contains(&ratio));
}

#[test]
fn paper_corner_fixture() {
    let scenario = load("scenarios/corner.toml", &[]);
    let experiment = load_experiment(&scenario, None).unwrap();
    let (s, _) = summarise(&scenario, &experiment, RunOptions::default());
    let truth = s.truth.as_ref().unwrap();
    let (position, radius) = final_errors(&s);
    eprintln!(
        "corner: final centre error {:.3} mm, radius error {:.3} mm, wall errors dx {:.3} mm, dy {:.3} mm, θc {:.4} rad",
        position * 1e3,
        radius * 1e3,
        truth.final_error[0] * 1e3,
        truth.final_error[1] * 1e3,
        truth.final_error[2]
    );
    // Measured: 0.11 mm, 0.14 mm; walls dx −0.04 mm, dy −0.19 mm, θc 0.0003 rad.
    assert!(position < 1.0e-3 && radius < 1.0e-3);
    assert!(
        truth.final_error[0].abs() < 1e-3
            && truth.final_error[1].abs() < 3e-3
            && truth.final_error[2].abs() < 5e-3
    );
}

/// The fixtures are one noise draw each; fresh seeds of the same scenarios must do as well.
#[test]
fn fresh_seeds_of_every_scenario() {
    for (path, limit) in [
        ("scenarios/sphere.toml", 2e-3),
        ("scenarios/cube.toml", 2e-3),
        ("scenarios/corner.toml", 2e-3),
    ] {
        let scenario = load(path, &[]);
        let mut worst: f64 = 0.0;
        for seed in 11..16 {
            let experiment = elocate::simulate::simulate(&scenario, Some(seed)).unwrap();
            let (s, _) = summarise(&scenario, &experiment, RunOptions::default());
            worst = worst.max(final_errors(&s).0);
        }
        eprintln!(
            "{path}: worst final centre error over seeds 11–15: {:.3} mm",
            worst * 1e3
        );
        assert!(worst < limit, "{path}: {worst}");
    }
}

#[test]
fn the_smoother_improves_the_mean_error() {
    let scenario = load("scenarios/sphere.toml", &[]);
    let experiment = load_experiment(&scenario, None).unwrap();
    let (filtered, smoothed) = summarise(
        &scenario,
        &experiment,
        RunOptions {
            smooth: true,
            ..RunOptions::default()
        },
    );
    let (f, s) = (filtered.truth.unwrap(), smoothed.unwrap().truth.unwrap());
    eprintln!(
        "sphere: mean centre error filtered {:.2} mm, smoothed {:.2} mm",
        f.position_error_mean * 1e3,
        s.position_error_mean * 1e3
    );
    assert!(s.position_error_mean < 0.7 * f.position_error_mean);
}

/// The BEM recording with seeded Gaussian noise (σ = 2e-7 A, as in the scenarios).
fn noisy_bem(scenario: &Scenario, seed: u64) -> Experiment {
    let mut experiment = load_experiment(scenario, None).unwrap();
    let mut rng = elocate::simulate::noise_rng(seed);
    let noise = Normal::new(0.0, 2e-7).unwrap();
    for i in experiment.currents.iter_mut() {
        *i += noise.sample(&mut rng);
    }
    experiment
}

#[test]
fn bem_sphere_series_beats_the_dipole() {
    assert!(
        shared("bem/insulating-sphere.csv").exists(),
        "../shared/bem must sit beside the repository"
    );
    let mut errors = Vec::new();
    for order in ["8", "1"] {
        let scenario = load(
            "tests/data/bem-sphere.toml",
            &[&format!("model.multipole_order={order}")],
        );
        let mut worst: f64 = 0.0;
        let mut radius: f64 = 0.0;
        for seed in 1..4 {
            let (s, _) = summarise(
                &scenario,
                &noisy_bem(&scenario, seed),
                RunOptions::default(),
            );
            let (p, r) = final_errors(&s);
            worst = worst.max(p);
            radius = radius.max(r);
        }
        eprintln!(
            "BEM sphere, L = {order}: worst final centre error {:.3} mm, radius error {:.3} mm (seeds 1–3)",
            worst * 1e3,
            radius * 1e3
        );
        errors.push(worst);
    }
    // Measured: L = 8 1.02 mm (radius 0.22 mm); L = 1 7.18 mm (radius 1.17 mm).
    assert!(errors[0] < 2e-3, "L = 8: {}", errors[0]);
    assert!(
        errors[0] * 2.0 < errors[1],
        "L = 8 {} vs L = 1 {}",
        errors[0],
        errors[1]
    );
}

#[test]
fn bem_cube_equivalent_radius() {
    let scenario = load("tests/data/bem-cube.toml", &[]);
    for seed in 1..4 {
        let (s, _) = summarise(
            &scenario,
            &noisy_bem(&scenario, seed),
            RunOptions::default(),
        );
        let ratio = s.a_over_side.unwrap();
        let (p, _) = final_errors(&s);
        eprintln!(
            "BEM cube, seed {seed}: a/side = {ratio:.4}, final centre error {:.3} mm",
            p * 1e3
        );
        // Measured: a/side 0.618–0.627, centre error 1.4–2.3 mm. The dipole-equivalent value is
        // 0.6389; near the probe the cube's higher moments pull the fitted sphere a little smaller.
        assert!((0.58..0.70).contains(&ratio), "a/side = {ratio}");
        assert!(p < 5e-3);
    }
}
