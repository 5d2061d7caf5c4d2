//! The measurement model against the boundary-element recordings of ../shared/bem (noise-free
//! currents of an insulating sphere, a = 2.5 cm, and an insulating cube, side 3 cm, passing the
//! default probe; computed by a BEM solver that no analytic model here wrote). The current
//! perturbation ΔI = I − I_basal of the model is compared with the BEM's along the whole path,
//! as a fraction of the largest BEM perturbation.
//!
//! Measured (this file's assertions hold them): sphere, L = 8: 0.18 % of the largest
//! perturbation; L = 1: 11.6 %. Cube as its dipole-equivalent sphere (a = 0.6389 L): L = 8:
//! 6.6 %, L = 1: 16.1 %.

use crate::common;

use common::{default_currents, shared};
use elocate::experiment::read_experiment;
use elocate::model::ObjectConductivity;

/// max |ΔI_model − ΔI_bem| / max |ΔI_bem| over every row and receiver.
fn perturbation_error(file: &str, order: usize) -> f64 {
    let experiment = read_experiment(&shared(&format!("bem/{file}")), 3, &["d", "theta", "a"])
        .expect("BEM recording");
    let basal = default_currents(None, None, order);
    let (mut worst_difference, mut largest) = (0.0_f64, 0.0_f64);
    for k in 0..experiment.rows() {
        let truth = experiment.truth(k).expect("truth columns");
        let model = default_currents(
            Some((
                truth[0],
                truth[1],
                truth[2],
                ObjectConductivity::Finite(0.0),
            )),
            None,
            order,
        );
        for (r, measured) in experiment.currents(k).expect("currents").iter().enumerate() {
            let bem = measured - basal[r];
            largest = largest.max(bem.abs());
            worst_difference = worst_difference.max((model[r] - basal[r] - bem).abs());
        }
    }
    worst_difference / largest
}

#[test]
fn sphere_series_of_order_8_matches_the_bem_sphere_within_one_percent() {
    let l8 = perturbation_error("insulating-sphere.csv", 8);
    let l1 = perturbation_error("insulating-sphere.csv", 1);
    eprintln!(
        "BEM sphere: L = 8 error {:.3} %, L = 1 error {:.3} % of the largest perturbation",
        l8 * 100.0,
        l1 * 100.0
    );
    assert!(l8 < 0.01, "L = 8 is off by {:.3} %", l8 * 100.0);
    assert!(
        l8 < 0.003,
        "L = 8 should be near the BEM's stated 0.2 %, got {:.3} %",
        l8 * 100.0
    );
    assert!(
        (0.08..0.16).contains(&l1),
        "the dipole should be off by about 12 %, got {:.2} %",
        l1 * 100.0
    );
}

#[test]
fn cube_as_equivalent_sphere_against_the_bem_cube() {
    let l8 = perturbation_error("insulating-cube.csv", 8);
    let l1 = perturbation_error("insulating-cube.csv", 1);
    eprintln!(
        "BEM cube as sphere a = 0.6389 L: L = 8 error {:.2} %, L = 1 error {:.2} %",
        l8 * 100.0,
        l1 * 100.0
    );
    // Near the probe the cube is not a sphere: several percent remain even at L = 8.
    assert!(l8 < 0.08, "L = 8: {:.2} %", l8 * 100.0);
    assert!(
        l8 < l1,
        "the series should still beat the dipole for the cube"
    );
}
