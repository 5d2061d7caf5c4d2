//! Physical properties of the measurement model (SPEC §2): symmetry and definiteness of R
//! (reciprocity), the far field, the signs Rayleigh's monotonicity law gives, the dipole limit,
//! convergence of the multipole series, and mirror symmetry.

use crate::common;

use approx::assert_relative_eq;
use common::{Geometry, default_currents, default_electrodes, evaluate};
use elocate::model::{Corner, Electrode, ObjectConductivity};
use std::f64::consts::PI;

const INSULATOR: ObjectConductivity = ObjectConductivity::Finite(0.0);

fn geometry(
    sphere: Option<(f64, f64, f64, ObjectConductivity)>,
    corner: Option<Corner>,
    order: usize,
) -> Geometry {
    Geometry {
        sphere,
        corner,
        order,
        medium: 0.04,
        voltage: 5.0,
    }
}

#[test]
fn resistance_is_symmetric_positive_definite() {
    let cases = [
        geometry(None, None, 1),
        geometry(Some((0.08, 0.9, 0.03, INSULATOR)), None, 8),
        geometry(
            Some((0.07, -2.0, 0.025, ObjectConductivity::Perfect)),
            None,
            8,
        ),
        geometry(
            Some((0.1, 0.4, 0.02, ObjectConductivity::Finite(0.3))),
            Some(Corner {
                dx: 0.15,
                dy: 0.12,
                theta_c: 0.7,
            }),
            4,
        ),
    ];
    for g in cases {
        let (r, _) = evaluate(&default_electrodes(), &g);
        let r = nalgebra::Matrix3::from_row_slice(&r);
        // Reciprocity: the transfer resistance from a to b equals that from b to a.
        assert_relative_eq!(r, r.transpose(), max_relative = 1e-14);
        let eigen = r.symmetric_eigen();
        assert!(
            eigen.eigenvalues.iter().all(|l| *l > 0.0),
            "{:?}",
            eigen.eigenvalues
        );
    }
}

#[test]
fn a_sphere_far_away_leaves_the_basal_currents() {
    let basal = default_currents(None, None, 8);
    let far = default_currents(Some((50.0, 0.7, 0.03, INSULATOR)), None, 8);
    for (a, b) in far.iter().zip(&basal) {
        assert_relative_eq!(a, b, max_relative = 1e-12);
    }
}

#[test]
fn walls_far_away_have_no_effect() {
    let basal = default_currents(None, None, 1);
    let far = default_currents(
        None,
        Some(Corner {
            dx: 1e4,
            dy: 1e4,
            theta_c: 0.3,
        }),
        1,
    );
    for (a, b) in far.iter().zip(&basal) {
        assert_relative_eq!(a, b, max_relative = 1e-8);
    }
}

/// Rayleigh's monotonicity: lowering conductivity anywhere lowers the conductance between the
/// emitter and the (common-potential) receivers, so Σ I falls for an insulator or a wall and
/// rises for a conductor.
#[test]
fn insulators_lower_and_conductors_raise_the_total_current() {
    let total = |v: Vec<f64>| v.iter().sum::<f64>();
    let basal = total(default_currents(None, None, 8));
    for order in [1, 8] {
        for theta in [0.5, 1.2, 2.5, -1.0] {
            let insulating = total(default_currents(
                Some((0.1, theta, 0.03, INSULATOR)),
                None,
                order,
            ));
            let conducting = total(default_currents(
                Some((0.1, theta, 0.03, ObjectConductivity::Perfect)),
                None,
                order,
            ));
            let resistive = total(default_currents(
                Some((0.1, theta, 0.03, ObjectConductivity::Finite(0.01))),
                None,
                order,
            ));
            let metallic = total(default_currents(
                Some((0.1, theta, 0.03, ObjectConductivity::Finite(4.0))),
                None,
                order,
            ));
            assert!(
                insulating < basal && resistive < basal,
                "L = {order}, θ = {theta}"
            );
            assert!(
                conducting > basal && metallic > basal && metallic < conducting,
                "L = {order}, θ = {theta}"
            );
        }
    }
    let walled = total(default_currents(
        None,
        Some(Corner {
            dx: 0.15,
            dy: 0.1,
            theta_c: 0.0,
        }),
        1,
    ));
    assert!(walled < basal);
}

#[test]
fn a_sphere_matching_the_water_changes_nothing() {
    let basal = default_currents(None, None, 8);
    let matched = default_currents(
        Some((0.08, 1.0, 0.03, ObjectConductivity::Finite(0.04))),
        None,
        8,
    );
    for (a, b) in matched.iter().zip(&basal) {
        assert_relative_eq!(a, b, max_relative = 1e-15);
    }
}

/// L = 1 against the closed form K^S_ij = −χ a³ (u_i·u_j) / (4πγ |u_i|³|u_j|³), reduced by hand.
#[test]
fn order_one_equals_the_dipole_formula() {
    let electrodes = default_electrodes();
    let (d, theta, a, gs): (f64, f64, f64, f64) = (0.09, 0.8, 0.028, 0.5);
    let gamma = 0.04;
    let chi = (gs - gamma) / (gs + 2.0 * gamma);
    let c = nalgebra::Vector2::new(d * f64::cos(theta), d * f64::sin(theta));
    let kernel = |i: usize, j: usize| {
        let (ui, uj) = (electrodes[i].position - c, electrodes[j].position - c);
        let free = if i == j {
            1.0 / electrodes[i].radius
        } else {
            1.0 / (electrodes[i].position - electrodes[j].position).norm()
        };
        (free - chi * a.powi(3) * ui.dot(&uj) / (ui.norm().powi(3) * uj.norm().powi(3)))
            / (4.0 * PI * gamma)
    };
    let r = nalgebra::Matrix3::from_fn(|p, q| {
        kernel(0, 0) - kernel(p + 1, 0) - kernel(0, q + 1) + kernel(p + 1, q + 1)
    });
    let expected = r.cholesky().unwrap().solve(&nalgebra::Vector3::repeat(5.0));
    let (_, currents) = evaluate(
        &electrodes,
        &geometry(Some((d, theta, a, ObjectConductivity::Finite(gs))), None, 1),
    );
    for (got, want) in currents.iter().zip(expected.iter()) {
        assert_relative_eq!(got, want, max_relative = 1e-13);
    }
}

#[test]
fn the_multipole_series_converges_as_the_order_grows() {
    let basal = default_currents(None, None, 1);
    let sphere = Some((0.06, 1.4, 0.03, INSULATOR));
    let perturbation = |order| -> Vec<f64> {
        default_currents(sphere, None, order)
            .iter()
            .zip(&basal)
            .map(|(i, b)| i - b)
            .collect()
    };
    let reference = perturbation(60);
    let distance = |order| {
        perturbation(order)
            .iter()
            .zip(&reference)
            .map(|(p, r)| (p - r).abs())
            .fold(0.0, f64::max)
    };
    let errors: Vec<f64> = [1, 2, 4, 8, 16, 32].iter().map(|&l| distance(l)).collect();
    for pair in errors.windows(2) {
        assert!(pair[1] < pair[0], "{errors:?}");
    }
    let scale = reference.iter().map(|p| p.abs()).fold(0.0, f64::max);
    assert!(
        errors[3] / scale < 0.01,
        "L = 8 within 1 % of L = 60: {errors:?}"
    );
    assert!(errors[5] / scale < 1e-6, "{errors:?}");
}

#[test]
fn mirroring_the_scene_about_a_symmetric_probe_leaves_the_currents_unchanged() {
    for order in [1, 8] {
        for (d, theta) in [(0.1, 0.5), (0.07, 2.0), (0.2, 1.2)] {
            let left = default_currents(Some((d, theta, 0.03, INSULATOR)), None, order);
            let right = default_currents(Some((d, -theta, 0.03, INSULATOR)), None, order);
            for (a, b) in left.iter().zip(&right) {
                assert_relative_eq!(a, b, max_relative = 1e-13);
            }
        }
    }
}

#[test]
fn a_lateral_pair_breaks_the_mirror_symmetry() {
    let electrodes = vec![
        Electrode::new(-0.1, 0.0, 0.01),
        Electrode::new(0.02, 0.008, 0.004),
        Electrode::new(0.02, -0.008, 0.004),
        Electrode::new(0.1, 0.0, 0.0089),
    ];
    let currents = |theta: f64| {
        evaluate(
            &electrodes,
            &geometry(Some((0.1, theta, 0.025, INSULATOR)), None, 8),
        )
        .1
    };
    let (left, right) = (currents(1.0), currents(-1.0));
    // The pair sees the side: the receivers swap roles...
    assert_relative_eq!(left[0], right[1], max_relative = 1e-12);
    assert_relative_eq!(left[1], right[0], max_relative = 1e-12);
    // ...so the currents themselves differ between a left and a right sphere.
    let asymmetry = (left[0] - left[1]).abs() / left[0];
    assert!(asymmetry > 1e-5, "left/right contrast {asymmetry}");
    assert!((left[0] - right[0]).abs() > 1e-9);
}

/// The free functions add up to the precomputed model: R = A + S + W.
#[test]
fn the_kernel_terms_add_up_to_the_model() {
    use elocate::model::{
        MeasurementModel, Probe, Sphere, free_space_resistance, sphere_resistance, wall_resistance,
    };
    let probe = Probe::<3>::from_slice(&default_electrodes()).unwrap();
    let conductivity = ObjectConductivity::Finite(0.2);
    let model = MeasurementModel::new(probe, 0.04, 5.0, conductivity, 6);
    let sphere = Sphere::from_polar(0.09, 0.7, 0.025);
    let corner = Corner {
        dx: 0.2,
        dy: 0.15,
        theta_c: -0.4,
    };
    let sum = free_space_resistance(&probe, 0.04)
        + sphere_resistance(&probe, 0.04, &sphere, conductivity, 6)
        + wall_resistance(&probe, 0.04, &corner);
    assert_relative_eq!(
        sum,
        model.resistance(&elocate::model::World::new(&[sphere], Some(corner))),
        max_relative = 1e-14
    );
}

/// Distance from `value` to `reference` in units of the spacing of doubles at `reference`.
fn ulps(value: f64, reference: f64) -> f64 {
    let magnitude = reference.abs().max(f64::MIN_POSITIVE);
    let spacing = f64::from_bits(magnitude.to_bits() + 1) - magnitude;
    (value - reference).abs() / spacing
}

#[test]
fn the_models_sine_and_cosine_are_within_two_ulp_of_the_platforms() {
    use elocate::model::trig::{REDUCED_RANGE, sin_cos};
    // The platform's libm (glibc's are correctly rounded to within half an ulp or so) is the
    // oracle: angles across the filter's range, densely, and out to the reduced range.
    let mut worst = (0.0_f64, 0.0_f64);
    let mut check = |x: f64| {
        let (s, c) = sin_cos(x);
        let (s0, c0) = x.sin_cos();
        let error = ulps(s, s0).max(ulps(c, c0));
        if error > worst.0 {
            worst = (error, x);
        }
    };
    for k in -200_000..=200_000 {
        check(k as f64 * (4.0 * PI / 200_000.0) + 1e-7);
    }
    for k in 0..=100_000 {
        let x = REDUCED_RANGE * (k as f64 / 100_000.0).powi(3);
        check(x);
        check(-x);
    }
    for x in [0.0, PI / 6.0, PI / 4.0, PI / 2.0, PI, 1.0e-300, 1e-8, 3.0] {
        check(x);
        check(-x);
    }
    assert!(worst.0 <= 2.0, "{} ulp at x = {}", worst.0, worst.1);
    // Exact values.
    assert_eq!(sin_cos(0.0), (0.0, 1.0));
    assert_eq!(sin_cos(PI / 2.0).0, 1.0);
    assert_eq!(sin_cos(PI).1, -1.0);
    assert!((sin_cos(PI / 6.0).0 - 0.5).abs() <= f64::EPSILON / 2.0);
    // Beyond the reduced range, and for non-finite angles, the platform's values.
    for x in [2.0 * REDUCED_RANGE, -1e300, f64::INFINITY, f64::NAN] {
        let (s, c) = sin_cos(x);
        let (s0, c0) = x.sin_cos();
        assert!(s.to_bits() == s0.to_bits() && c.to_bits() == c0.to_bits());
    }
}
