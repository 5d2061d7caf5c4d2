//! `elocate simulate`: the motion along a turning path against closed-form arcs, the segment
//! controls of each row, noise-free currents equal to the model, and reproducibility by seed.

use crate::common;

use approx::assert_relative_eq;
use assert_cmd::Command;
use common::{default_currents, repo};
use elocate::model::{Corner, ObjectConductivity, wrap_angle};
use elocate::scenario::Scenario;

const TURNING: &str = r#"scene = "SCENE"
[medium]
conductivity = 0.04
[sensor]
voltage = 5.0
electrodes = [
  { x = -0.100, radius = 0.0100 }, { x = -0.030, radius = 0.0084 },
  { x =  0.040, radius = 0.0091 }, { x =  0.100, radius = 0.0089 },
]
[model]
multipole_order = 8
[filter]
initial    = INITIAL
initial_sd = SD
process_sd = SD
measurement_sd = 2e-7
[truth]
initial = INITIAL
[simulate]
dt = 0.02
noise_sd = NOISE
seed = 7
segments = [ { duration = 2.0, v = 0.05, omega = 0.0 }, { duration = 3.0, v = 0.04, omega = 0.5 }, { duration = 2.5, v = 0.03, omega = -0.3 } ]
"#;

fn turning(scene: &str, noise: &str) -> Scenario {
    let (initial, sd) = if scene == "corner" {
        (
            "{ dx = 0.8, dy = 0.6, theta_c = 0.4, d = 0.25, theta = -0.6, a = 0.03 }",
            "{ dx = 0.1, dy = 0.1, theta_c = 0.1, d = 0.1, theta = 0.1, a = 0.01 }",
        )
    } else {
        (
            "{ d = 0.25, theta = -0.6, a = 0.03 }",
            "{ d = 0.1, theta = 0.1, a = 0.01 }",
        )
    };
    let text = TURNING
        .replace("SCENE", scene)
        .replace("INITIAL", initial)
        .replace("SD", sd)
        .replace("NOISE", noise);
    Scenario::parse(std::path::Path::new("turning.toml"), text, &[]).expect("valid scenario")
}

/// The exact pose at time t of piecewise-constant controls from (0, 0, ψ0): arcs of radius V/ω.
fn closed_form_pose(t: f64, psi0: f64) -> (f64, f64, f64) {
    let segments = [(2.0, 0.05, 0.0), (3.0, 0.04, 0.5), (2.5, 0.03, -0.3)];
    let (mut x, mut y, mut psi, mut start) = (0.0, 0.0, psi0, 0.0);
    for (duration, v, omega) in segments {
        let tau = (t - start).clamp(0.0, duration);
        if omega == 0.0 {
            x += v * tau * f64::cos(psi);
            y += v * tau * f64::sin(psi);
        } else {
            x += v / omega * (f64::sin(psi + omega * tau) - f64::sin(psi));
            y -= v / omega * (f64::cos(psi + omega * tau) - f64::cos(psi));
        }
        psi += omega * tau;
        start += duration;
        if t <= start {
            break;
        }
    }
    (x, y, psi)
}

#[test]
fn rows_controls_and_sphere_truth_follow_the_closed_form_arcs() {
    let scenario = turning("sphere", "0.0");
    let experiment = elocate::simulate::simulate(&scenario, None).unwrap();
    assert_eq!(experiment.rows(), 376); // round(7.5 / 0.02) + 1
    let world = nalgebra::Vector2::new(0.25 * f64::cos(-0.6), 0.25 * f64::sin(-0.6));
    for k in 0..experiment.rows() {
        let t = experiment.t[k];
        assert_relative_eq!(t, k as f64 * 0.02, epsilon = 1e-12);
        let expected_control = if t < 2.0 - 1e-9 {
            (0.05, 0.0)
        } else if t < 5.0 - 1e-9 {
            (0.04, 0.5)
        } else {
            (0.03, -0.3)
        };
        assert_eq!(
            (experiment.v[k], experiment.omega[k]),
            expected_control,
            "row {k}"
        );
        let (x, y, psi) = closed_form_pose(t, 0.0);
        let relative = nalgebra::Rotation2::new(-psi) * (world - nalgebra::Vector2::new(x, y));
        let truth = experiment.truth(k).unwrap();
        assert_relative_eq!(truth[0], relative.norm(), epsilon = 1e-9);
        assert_relative_eq!(
            wrap_angle(truth[1] - relative.y.atan2(relative.x)),
            0.0,
            epsilon = 1e-9
        );
        assert_eq!(truth[2], 0.03);
    }
    // The last row carries the last segment's control.
    assert_eq!(experiment.omega[experiment.rows() - 1], -0.3);
}

#[test]
fn corner_truth_follows_the_closed_form_arcs() {
    let scenario = turning("corner", "0.0");
    let experiment = elocate::simulate::simulate(&scenario, None).unwrap();
    for k in 0..experiment.rows() {
        let (x, y, psi) = closed_form_pose(experiment.t[k], 0.4);
        let truth = experiment.truth(k).unwrap();
        assert_relative_eq!(truth[0], 0.8 - x, epsilon = 1e-9);
        assert_relative_eq!(truth[1], 0.6 - y, epsilon = 1e-9);
        assert_relative_eq!(wrap_angle(truth[2] - psi), 0.0, epsilon = 1e-9);
    }
}

#[test]
fn noise_free_currents_are_the_model_exactly() {
    let scenario = turning("sphere", "0.0");
    let experiment = elocate::simulate::simulate(&scenario, None).unwrap();
    for k in [0, 100, 375] {
        let truth = experiment.truth(k).unwrap();
        let model = default_currents(
            Some((
                truth[0],
                truth[1],
                truth[2],
                ObjectConductivity::Finite(0.0),
            )),
            None,
            8,
        );
        assert_eq!(experiment.currents(k).unwrap(), model.as_slice());
    }
    let corner = turning("corner", "0.0");
    let experiment = elocate::simulate::simulate(&corner, None).unwrap();
    let truth = experiment.truth(200).unwrap();
    let walls = Corner {
        dx: truth[0],
        dy: truth[1],
        theta_c: truth[2],
    };
    let model = default_currents(
        Some((
            truth[3],
            truth[4],
            truth[5],
            ObjectConductivity::Finite(0.0),
        )),
        Some(walls),
        8,
    );
    for (a, b) in experiment.currents(200).unwrap().iter().zip(&model) {
        assert_relative_eq!(a, b, max_relative = 1e-15);
    }
}

#[test]
fn noise_has_the_requested_spread() {
    let clean = elocate::simulate::simulate(&turning("sphere", "0.0"), None).unwrap();
    let noisy = elocate::simulate::simulate(&turning("sphere", "1e-6"), None).unwrap();
    let residuals: Vec<f64> = noisy
        .currents
        .iter()
        .zip(&clean.currents)
        .map(|(a, b)| a - b)
        .collect();
    let sd = (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len() as f64).sqrt();
    // 1128 draws: the sample sd is within 10 % of 1e-6 with overwhelming probability.
    assert!((sd - 1e-6).abs() < 1e-7, "sd = {sd}");
}

#[test]
fn the_same_seed_gives_the_same_file_and_the_fixtures_are_reproduced() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = repo("scenarios/sphere.toml");
    let write = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        Command::cargo_bin("elocate")
            .unwrap()
            .arg("simulate")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .args(["--seed", seed])
            .assert()
            .success();
        std::fs::read(out).unwrap()
    };
    let (a, b, c) = (
        write("a.csv", "5"),
        write("b.csv", "5"),
        write("c.csv", "6"),
    );
    assert!(a == b, "the same seed gave different files");
    assert!(a != c, "different seeds gave the same file");
    let header = String::from_utf8_lossy(&a)
        .lines()
        .next()
        .unwrap()
        .to_string();
    assert_eq!(header, "t,v,omega,i1,i2,i3,true_d,true_theta,true_a");
    // The bundled fixtures are their scenarios' own seeds, byte for byte.
    for stem in ["sphere", "cube", "corner"] {
        let fixture = std::fs::read(repo(&format!("fixtures/{stem}.csv"))).unwrap();
        let out = dir.path().join(format!("{stem}.csv"));
        Command::cargo_bin("elocate")
            .unwrap()
            .arg("simulate")
            .arg(repo(&format!("scenarios/{stem}.toml")))
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
        let again = std::fs::read(&out).unwrap();
        assert!(
            again == fixture,
            "fixtures/{stem}.csv is stale: regenerate it with `elocate simulate scenarios/{stem}.toml --out fixtures/{stem}.csv`"
        );
    }
}

#[test]
fn a_path_through_a_wall_or_the_sphere_is_rejected() {
    // Heading straight for wall x (0.5 m ahead at θc = 0.4 rad) for long enough to reach it.
    let text = TURNING
        .replace("SCENE", "corner")
        .replace(
            "INITIAL",
            "{ dx = 0.5, dy = 0.3, theta_c = 0.0, d = 0.25, theta = 0.6, a = 0.03 }",
        )
        .replace(
            "SD",
            "{ dx = 0.1, dy = 0.1, theta_c = 0.1, d = 0.1, theta = 0.1, a = 0.01 }",
        )
        .replace("NOISE", "0.0")
        .replace(
            "{ duration = 2.0, v = 0.05, omega = 0.0 }",
            "{ duration = 20.0, v = 0.05, omega = 0.0 }",
        );
    let scenario = Scenario::parse(std::path::Path::new("wall.toml"), text, &[]).unwrap();
    let error = match elocate::simulate::simulate(&scenario, None) {
        Ok(_) => panic!("the path should have been rejected"),
        Err(e) => e.to_string(),
    };
    assert!(
        error.contains("the simulated path is not physical at t = ")
            && error.contains("outside the walls"),
        "{error}"
    );
    // A sphere dead ahead on the axis is run into.
    let text = TURNING
        .replace("SCENE", "sphere")
        .replace("INITIAL", "{ d = 0.2, theta = 0.0, a = 0.03 }")
        .replace("SD", "{ d = 0.1, theta = 0.1, a = 0.01 }")
        .replace("NOISE", "0.0");
    let scenario = Scenario::parse(std::path::Path::new("ahead.toml"), text, &[]).unwrap();
    let error = match elocate::simulate::simulate(&scenario, None) {
        Ok(_) => panic!("the path should have been rejected"),
        Err(e) => e.to_string(),
    };
    assert!(
        error.contains("the sphere overlaps electrode E3"),
        "{error}"
    );
}
