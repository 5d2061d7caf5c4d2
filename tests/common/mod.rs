//! Helpers shared by the integration tests: the conformance file, the default probe and a
//! dispatcher that evaluates the measurement model for any receiver count.

pub mod systems;

use elocate::model::{
    Corner, Electrode, MeasurementModel, ObjectConductivity, Probe, Sphere, World,
};
use std::path::PathBuf;

/// Path to a file under the repository root.
pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// Path to a file of ../shared (the BEM recordings), beside the repository.
pub fn shared(path: &str) -> PathBuf {
    repo("..").join("shared").join(path)
}

/// The default probe of SPEC §7.
pub fn default_electrodes() -> Vec<Electrode> {
    vec![
        Electrode::new(-0.100, 0.0, 0.0100),
        Electrode::new(-0.030, 0.0, 0.0084),
        Electrode::new(0.040, 0.0, 0.0091),
        Electrode::new(0.100, 0.0, 0.0089),
    ]
}

/// The geometry of one evaluation.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub sphere: Option<(f64, f64, f64, ObjectConductivity)>,
    pub corner: Option<Corner>,
    pub order: usize,
    pub medium: f64,
    pub voltage: f64,
}

/// Resistance matrix (row-major) and currents for any electrode count.
pub fn evaluate(electrodes: &[Electrode], g: &Geometry) -> (Vec<f64>, Vec<f64>) {
    fn with<const M: usize>(electrodes: &[Electrode], g: &Geometry) -> (Vec<f64>, Vec<f64>) {
        let probe = Probe::<M>::from_slice(electrodes).expect("electrode count");
        let conductivity = g.sphere.map_or(ObjectConductivity::Finite(0.0), |s| s.3);
        let model = MeasurementModel::new(probe, g.medium, g.voltage, conductivity, g.order);
        let sphere = g.sphere.map(|(d, t, a, _)| Sphere::from_polar(d, t, a));
        let world = World::new(sphere.as_slice(), g.corner);
        let r = model.resistance(&world);
        let i = model.currents(&world).expect("positive definite");
        (
            r.transpose().iter().copied().collect(),
            i.iter().copied().collect(),
        )
    }
    elocate::with_receivers!(electrodes.len() - 1, M => with::<M>(electrodes, g), _ => panic!("unsupported"))
}

/// Currents of the default probe at U = 5 V, γ = 0.04 S/m.
pub fn default_currents(
    sphere: Option<(f64, f64, f64, ObjectConductivity)>,
    corner: Option<Corner>,
    order: usize,
) -> Vec<f64> {
    evaluate(
        &default_electrodes(),
        &Geometry {
            sphere,
            corner,
            order,
            medium: 0.04,
            voltage: 5.0,
        },
    )
    .1
}
