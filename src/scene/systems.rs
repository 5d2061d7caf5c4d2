//! The two scene systems handed to the filter. [`SphereSystem`] (scenes `sphere` and `cube`)
//! has the state (d, θ, a); [`CornerSystem`] has (dx, dy, θc, d, θ, a). Both use the Euler
//! process model of SPEC §3 and the measurement model of SPEC §2.

use super::domain::{probe_reach, project_sphere, project_walls};
use crate::filter::System;
use crate::model::motion::{corner_euler_step, sphere_euler_step};
use crate::model::{Corner, MeasurementModel, Sphere};
use nalgebra::SVector;

/// The control of a row: forward speed V (m/s) and yaw rate ω (rad/s, > 0 turns left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control {
    /// V.
    pub v: f64,
    /// ω.
    pub omega: f64,
}

/// A sphere (or a cube's equivalent sphere) beside the probe in open water; x = (d, θ, a).
#[derive(Debug, Clone)]
pub struct SphereSystem<const M: usize> {
    /// The measurement model.
    pub model: MeasurementModel<M>,
    reach: f64,
}

impl<const M: usize> SphereSystem<M> {
    /// The system of a measurement model.
    pub fn new(model: MeasurementModel<M>) -> Self {
        let reach = probe_reach(&model.probe);
        Self { model, reach }
    }
}

impl<const M: usize> System<3, M> for SphereSystem<M> {
    type Control = Control;

    fn propagate(&self, x: &SVector<f64, 3>, u: &Control, dt: f64) -> SVector<f64, 3> {
        let (d, theta) = sphere_euler_step(x[0], x[1], u.v, u.omega, dt);
        SVector::<f64, 3>::new(d, theta, x[2])
    }

    fn observe(&self, x: &SVector<f64, 3>) -> Option<SVector<f64, M>> {
        self.model
            .currents(Some(&Sphere::from_polar(x[0], x[1], x[2])), None)
    }

    fn project(&self, x: &mut SVector<f64, 3>) -> bool {
        let (mut d, mut theta, mut a) = (x[0], x[1], x[2]);
        let moved = project_sphere(&self.model.probe, self.reach, &mut d, &mut theta, &mut a);
        *x = SVector::<f64, 3>::new(d, theta, a);
        moved
    }

    fn is_angle(&self, i: usize) -> bool {
        i == 1
    }
}

/// A sphere near the corner of two insulating walls; x = (dx, dy, θc, d, θ, a).
#[derive(Debug, Clone)]
pub struct CornerSystem<const M: usize> {
    /// The measurement model.
    pub model: MeasurementModel<M>,
    reach: f64,
}

impl<const M: usize> CornerSystem<M> {
    /// The system of a measurement model.
    pub fn new(model: MeasurementModel<M>) -> Self {
        let reach = probe_reach(&model.probe);
        Self { model, reach }
    }
}

impl<const M: usize> System<6, M> for CornerSystem<M> {
    type Control = Control;

    fn propagate(&self, x: &SVector<f64, 6>, u: &Control, dt: f64) -> SVector<f64, 6> {
        let (dx, dy, theta_c) = corner_euler_step(x[0], x[1], x[2], u.v, u.omega, dt);
        let (d, theta) = sphere_euler_step(x[3], x[4], u.v, u.omega, dt);
        SVector::<f64, 6>::from([dx, dy, theta_c, d, theta, x[5]])
    }

    fn observe(&self, x: &SVector<f64, 6>) -> Option<SVector<f64, M>> {
        let corner = Corner {
            dx: x[0],
            dy: x[1],
            theta_c: x[2],
        };
        self.model
            .currents(Some(&Sphere::from_polar(x[3], x[4], x[5])), Some(&corner))
    }

    fn project(&self, x: &mut SVector<f64, 6>) -> bool {
        let mut corner = Corner {
            dx: x[0],
            dy: x[1],
            theta_c: x[2],
        };
        let walls = project_walls(&self.model.probe, self.reach, &mut corner);
        let (mut d, mut theta, mut a) = (x[3], x[4], x[5]);
        let sphere = project_sphere(&self.model.probe, self.reach, &mut d, &mut theta, &mut a);
        *x = SVector::<f64, 6>::from([corner.dx, corner.dy, corner.theta_c, d, theta, a]);
        walls || sphere
    }

    fn is_angle(&self, i: usize) -> bool {
        i == 2 || i == 4
    }
}
