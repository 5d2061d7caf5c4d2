//! The static-world refinement and the Cramér–Rao bound (issue 9). The oracles: the truth of
//! simulated exact-motion records; an independent Fisher information, computed here from the
//! measurement model alone with the world in Cartesian coordinates, the sensor's poses from the
//! closed-form arcs, and central differences of a different step; the χ² distribution of the
//! NEES over seeds; and the boundary-element recording.

use crate::common;

use common::{repo, shared};
use elocate::experiment::Experiment;
use elocate::model::{Corner, MeasurementModel, Sphere, World};
use elocate::run::{Estimator, RunOptions, RunOutput, position_error, run};
use elocate::scenario::Scenario;
use nalgebra::{DMatrix, Vector2};
use rayon::prelude::*;

const REFINE: RunOptions = RunOptions {
    smooth: false,
    refine: true,
};

fn load(path: &str, overrides: &[&str]) -> Scenario {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scenario::load(&repo(path), &overrides).expect("scenario")
}

/// The refined final centre error and the reported bound.
fn refined_error(output: &RunOutput) -> (f64, f64) {
    let refined = output.table(Estimator::Refinement).unwrap();
    let last = refined.records.last().unwrap();
    let n = output.states();
    let error = position_error(output.scene, &last.state[..n], &last.truth.unwrap()[..n]);
    (error, output.crlb.as_ref().unwrap().position)
}

/// The sensor's poses (X, Y, ψ) in a frame where it starts at the origin with heading `heading`,
/// integrated with the closed-form arcs X += (V/ω)(sin(ψ + ωΔt) − sin ψ),
/// Y −= (V/ω)(cos(ψ + ωΔt) − cos ψ).
fn arcs(experiment: &Experiment, heading: f64) -> Vec<(f64, f64, f64)> {
    let mut pose = (0.0, 0.0, heading);
    let mut poses = vec![pose];
    for k in 0..experiment.rows() - 1 {
        let (v, w, dt) = (
            experiment.v[k],
            experiment.omega[k],
            experiment.t[k + 1] - experiment.t[k],
        );
        let (x, y, psi) = pose;
        pose = if w.abs() < 1e-12 {
            (x + v * dt * psi.cos(), y + v * dt * psi.sin(), psi)
        } else {
            (
                x + v / w * ((psi + w * dt).sin() - psi.sin()),
                y - v / w * ((psi + w * dt).cos() - psi.cos()),
                psi + w * dt,
            )
        };
        poses.push(pose);
    }
    poses
}

/// An independent bound on the last row's centre: the world is p = (walls…, X, Y, a) in the
/// frame of the walls (or of the first row), the Fisher information Σ JᵀR⁻¹J of the currents
/// by central differences (step 10⁻⁶ m or rad), and the last row's centre in the sensor frame
/// mapped through its own finite-difference Jacobian.
fn independent_bound(scenario: &Scenario, experiment: &Experiment, truth0: &[f64]) -> f64 {
    let model: MeasurementModel<3> = scenario.measurement_model().unwrap();
    let sd = scenario.filter.measurement_sd[0];
    let corner = truth0.len() == 6;
    // World parameters from the first row's truth state.
    let o = if corner { 3 } else { 0 };
    let (d, theta, a) = (truth0[o], truth0[o + 1], truth0[o + 2]);
    let heading = if corner { truth0[2] } else { 0.0 };
    let start = Vector2::new(d * theta.cos(), d * theta.sin());
    let centre = nalgebra::Rotation2::new(heading) * start;
    let mut world = vec![centre.x, centre.y, a];
    if corner {
        world = vec![truth0[0], truth0[1], truth0[2], centre.x, centre.y, a];
    }
    let n = world.len();
    // The sensor frame of row k: the centre and the walls as the model wants them.
    let at = |p: &[f64], k: usize| -> (Sphere, Option<Corner>) {
        let heading0 = if corner { p[2] } else { 0.0 };
        let (x, y, psi) = arcs(experiment, heading0)[k];
        let (cx, cy, a) = (p[n - 3] - x, p[n - 2] - y, p[n - 1]);
        let local = nalgebra::Rotation2::new(-psi) * Vector2::new(cx, cy);
        let sphere = Sphere {
            center: local,
            radius: a,
        };
        let walls = corner.then(|| Corner {
            dx: p[0] - x,
            dy: p[1] - y,
            theta_c: psi,
        });
        (sphere, walls)
    };
    let rows = experiment.rows();
    let step = 1e-6;
    let mut fisher = DMatrix::<f64>::zeros(n, n);
    // The poses of every perturbed world, computed once per parameter.
    let perturbed: Vec<(Vec<f64>, Vec<f64>)> = (0..n)
        .map(|i| {
            let (mut plus, mut minus) = (world.clone(), world.clone());
            plus[i] += step;
            minus[i] -= step;
            (plus, minus)
        })
        .collect();
    let poses_of = |p: &[f64]| arcs(experiment, if corner { p[2] } else { 0.0 });
    type Poses = Vec<(f64, f64, f64)>;
    let pose_sets: Vec<(Poses, Poses)> = perturbed
        .iter()
        .map(|(p, m)| (poses_of(p), poses_of(m)))
        .collect();
    let currents = |p: &[f64], pose: (f64, f64, f64)| {
        let (x, y, psi) = pose;
        let local = nalgebra::Rotation2::new(-psi) * Vector2::new(p[n - 3] - x, p[n - 2] - y);
        let sphere = Sphere {
            center: local,
            radius: p[n - 1],
        };
        let walls = corner.then(|| Corner {
            dx: p[0] - x,
            dy: p[1] - y,
            theta_c: psi,
        });
        model.currents(&World::new(&[sphere], walls)).unwrap()
    };
    for k in 0..rows {
        let mut j = DMatrix::<f64>::zeros(3, n);
        for i in 0..n {
            let (plus, minus) = &perturbed[i];
            let (poses_plus, poses_minus) = &pose_sets[i];
            let dz = (currents(plus, poses_plus[k]) - currents(minus, poses_minus[k]))
                / (2.0 * step * sd);
            for r in 0..3 {
                j[(r, i)] = dz[r];
            }
        }
        fisher += j.transpose() * &j;
    }
    let covariance = fisher.try_inverse().unwrap();
    // The last row's centre in its sensor frame, and its Jacobian.
    let last = rows - 1;
    let final_centre = |p: &[f64]| at(p, last).0.center;
    let mut jc = DMatrix::<f64>::zeros(2, n);
    for i in 0..n {
        let (plus, minus) = &perturbed[i];
        let dc = (final_centre(plus) - final_centre(minus)) / (2.0 * step);
        jc[(0, i)] = dc.x;
        jc[(1, i)] = dc.y;
    }
    (&jc * covariance * jc.transpose()).trace().sqrt()
}

#[test]
fn the_reported_bound_agrees_with_an_independent_computation() {
    for (path, overrides) in [
        ("scenarios/sphere.toml", vec!["filter.search=off"]),
        ("scenarios/corner.toml", vec!["filter.search=off"]),
    ] {
        let scenario = load(path, &overrides);
        let experiment = elocate::pipeline::load_experiment(&scenario, None).unwrap();
        let output = run(&scenario, &experiment, REFINE).unwrap();
        let crlb = output.crlb.as_ref().unwrap();
        assert_eq!(crlb.at, "truth");
        let reference = independent_bound(&scenario, &experiment, experiment.truth(0).unwrap());
        let ratio = crlb.position / reference;
        eprintln!(
            "{path}: bound {} m, independent {reference} m",
            crlb.position
        );
        // Measured: agreement to 1e-8 (sphere 0.0334 mm, corner 0.0048 mm).
        assert!(
            (ratio - 1.0).abs() < 1e-2,
            "{path}: {} vs {reference}",
            crlb.position
        );
    }
}

/// On exact-motion records of a sphere, a cube (its equivalent sphere) and a corner, over 20
/// noise seeds, the refined final centre error is within 2× the bound: its root mean square over
/// the seeds is within [0.6, 1.4] of the bound (1 for an efficient estimator) and its median below
/// it. Measured ratios (RMS, median, largest of 20): sphere 0.92, 0.78, 2.13; cube 0.83, 0.63,
/// 1.46; corner 1.03, 0.68, 2.07. Each run uses the default bank, as a user would.
#[test]
fn the_refined_error_is_at_the_cramer_rao_bound_over_twenty_seeds() {
    for path in [
        "scenarios/sphere.toml",
        "scenarios/cube.toml",
        "scenarios/corner.toml",
    ] {
        let scenario = load(path, &[]);
        let mut ratios: Vec<f64> = (1..=20u64)
            .into_par_iter()
            .map(|seed| {
                let experiment = elocate::simulate::simulate(&scenario, Some(100 + seed)).unwrap();
                let output = run(&scenario, &experiment, REFINE).unwrap();
                assert!(
                    output.refinement.as_ref().unwrap().converged,
                    "{path} {seed}"
                );
                let (error, bound) = refined_error(&output);
                error / bound
            })
            .collect();
        ratios.sort_by(f64::total_cmp);
        let rms = (ratios.iter().map(|r| r * r).sum::<f64>() / ratios.len() as f64).sqrt();
        let median = 0.5 * (ratios[9] + ratios[10]);
        eprintln!(
            "{path}: error / bound RMS {rms:.2}, median {median:.2}, largest {:.2}",
            ratios[19]
        );
        assert!((0.6..=1.4).contains(&rms), "{path}: RMS ratio {rms}");
        assert!(median < 1.2, "{path}: median ratio {median}");
    }
}

#[test]
fn a_noise_free_record_is_recovered_to_1e_9() {
    for path in ["scenarios/sphere.toml", "scenarios/corner.toml"] {
        let scenario = load(path, &["filter.search=off", "simulate.noise_sd=0"]);
        let experiment = elocate::simulate::simulate(&scenario, None).unwrap();
        let output = run(&scenario, &experiment, REFINE).unwrap();
        let fit = output.refinement.as_ref().unwrap();
        let truth = experiment.truth(0).unwrap();
        for (i, (value, true_value)) in fit.initial.iter().zip(truth).enumerate() {
            let scale = true_value.abs().max(1e-2);
            eprintln!(
                "{path} state {i}: relative error {:.1e}",
                (value - true_value).abs() / scale
            );
            // Measured: below 4e-13 relative.
            assert!(
                (value - true_value).abs() <= 1e-9 * scale,
                "{path} state {i}: {value} vs {true_value}"
            );
        }
    }
}

/// Over 20 seeds the NEES of the refined world, Σ eᵀ C⁻¹ e with C the fit's covariance, is
/// χ²(20 n) when the covariance is right: it must lie in its two-sided 95 % interval.
/// Measured: 62.8 for the sphere (interval 40.5–83.3), 121.9 for the corner (91.6–152.2).
#[test]
fn the_refined_covariance_is_consistent_over_twenty_seeds() {
    for path in ["scenarios/sphere.toml", "scenarios/corner.toml"] {
        let scenario = load(path, &[]);
        let n = scenario.state_names().len();
        let total: f64 = (1..=20u64)
            .into_par_iter()
            .map(|seed| {
                let experiment = elocate::simulate::simulate(&scenario, Some(200 + seed)).unwrap();
                let output = run(&scenario, &experiment, REFINE).unwrap();
                let fit = output.refinement.as_ref().unwrap();
                let truth = experiment.truth(0).unwrap();
                let e = nalgebra::DVector::from_iterator(
                    n,
                    (0..n).map(|i| {
                        elocate::run::state_error(output.scene, i, fit.initial[i], truth[i])
                    }),
                );
                let c = DMatrix::from_row_slice(n, n, &fit.covariance);
                (e.transpose() * c.try_inverse().unwrap() * &e)[(0, 0)]
            })
            .sum();
        let dof = 20.0 * n as f64;
        // Wilson–Hilferty 2.5 % and 97.5 % points of χ²(dof).
        let q = |z: f64| {
            let s = (2.0 / (9.0 * dof)).sqrt();
            dof * (1.0 - 2.0 / (9.0 * dof) + z * s).powi(3)
        };
        let (lower, upper) = (q(-1.959964), q(1.959964));
        eprintln!("{path}: NEES {total:.1} in [{lower:.1}, {upper:.1}]");
        assert!((lower..=upper).contains(&total), "{path}: {total}");
    }
}

#[test]
fn the_boundary_element_sphere_is_refined_to_a_tenth_of_a_millimetre() {
    let scenario = Scenario::load(&repo("tests/data/bem-sphere.toml"), &[]).unwrap();
    let experiment = elocate::experiment::read_experiment(
        &shared("bem/insulating-sphere.csv"),
        3,
        scenario.state_names(),
    )
    .unwrap();
    let output = run(&scenario, &experiment, REFINE).unwrap();
    let (error, _) = refined_error(&output);
    // Noise-free: what is left is the model's 0.2 % difference from the boundary elements.
    // Measured: 0.005 mm (the filter: 0.21 mm).
    assert!(error < 0.15e-3, "{error}");
}

#[test]
fn sweep_refine_adds_the_refined_columns_and_the_bound() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("sweep.csv");
    assert_cmd::Command::cargo_bin("elocate")
        .unwrap()
        .arg("sweep")
        .arg(repo("scenarios/sphere.toml"))
        .args(["--seeds", "1..3", "--refine", "--out"])
        .arg(&table)
        .assert()
        .success();
    let text = std::fs::read_to_string(&table).unwrap();
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|c| *c == name).unwrap();
    let (filtered, refined, bound) = (
        column("position_error_final"),
        column("refined_position_error_final"),
        column("crlb_position"),
    );
    for name in ["refined_final_d", "refined_final_theta", "refined_final_a"] {
        column(name);
    }
    let mut count = 0;
    for row in rows {
        let cells: Vec<f64> = row
            .split(',')
            .map(|c| c.parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        // Measured: the refined error 5–7 × 10⁻⁵ m (the filter's 0.03–0.2 mm), the bound
        // 3.3 × 10⁻⁵ m.
        assert!(cells[refined] < 3.0 * cells[bound], "{row}");
        assert!(cells[filtered] > 0.0, "{row}");
        count += 1;
    }
    assert_eq!(count, 3);
}

/// The bank's bounded fit takes the fit's own steps while the radius stays within its bound
/// (the same bits as `fit_within`, with central differences), and gives up at the first step
/// beyond it. With forward differences (the bank's cells) it takes nearly the same steps.
#[test]
fn a_bounded_fit_is_the_fit_until_its_radius_leaves_the_bound() {
    use elocate::refine::{self, Differences, Record, RefineError};
    use elocate::scene::SphereSystem;
    use elocate::world::dead_reckon;
    use nalgebra::SVector;

    let scenario = load("scenarios/sphere.toml", &[]);
    let experiment = elocate::pipeline::load_experiment(&scenario, None).unwrap();
    let system = SphereSystem::new(scenario.measurement_model::<3>().unwrap());
    let poses = dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
    let rows: Vec<usize> = (0..experiment.t.len()).step_by(20).collect();
    let record = Record {
        poses: &poses,
        experiment: &experiment,
        inv_sd: SVector::<f64, 3>::from_fn(|i, _| 1.0 / scenario.filter.measurement_sd[i]),
        rows: Some(&rows),
    };
    // From a seed 2 cm off and a radius 1 cm too small (the truth: 0.257 m, 0.294 rad, 3.05 cm).
    let seed = SVector::<f64, 3>::new(0.24, 0.32, 0.02);
    let free = refine::fit_within(&system, &record, &seed, 8).unwrap();
    let bounded =
        refine::fit_bounded(&system, &record, &seed, 8, 0.1, Differences::Central).unwrap();
    assert_eq!(free.x0, bounded.x0);
    assert_eq!(free.cost.to_bits(), bounded.cost.to_bits());
    assert_eq!(free.iterations, bounded.iterations);
    // In 8 iterations the fit grows the radius from 2 cm towards 3.05 cm (measured: 2.62 cm);
    // a bound of 2.2 cm stops it.
    assert!(free.x0[2] > 0.024, "fitted radius {}", free.x0[2]);
    let forward =
        refine::fit_bounded(&system, &record, &seed, 8, 0.1, Differences::Forward).unwrap();
    // Measured after the 8 iterations: the forward fit lies within 0.005 σ of the central one
    // in every state (1.1e-7 m, 2.0e-6 rad, 3.1e-7 m), its cost 1.4e-4 above (neither has
    // converged), its variances within 3.2e-4 of the central ones.
    let relative = |a: f64, b: f64| (a - b).abs() / b.abs();
    for i in 0..3 {
        let sd = free.covariance[(i, i)].sqrt();
        let moved = (forward.x0[i] - free.x0[i]).abs();
        assert!(moved < 0.01 * sd, "state {i}: moved {moved}, σ {sd}");
        let variance = relative(forward.covariance[(i, i)], free.covariance[(i, i)]);
        assert!(variance < 1e-3, "state {i}: variance {variance}");
    }
    assert!(relative(forward.cost, free.cost) < 5e-4);
    match refine::fit_bounded(&system, &record, &seed, 8, 0.022, Differences::Central) {
        Err(RefineError::BeyondRadius { radius, largest }) => {
            assert!(
                radius > 0.022 && largest == 0.022,
                "{radius} beyond {largest}"
            );
        }
        other => panic!("expected BeyondRadius, got {other:?}"),
    }
}
