//! Small systems with known answers, shared by the filter and smoother tests.

use elocate::filter::System;
use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

/// x⁺ = F x + B u (Δt enters F), z = H x: a constant-velocity target with a position sensor
/// and a second, mixed channel.
pub struct Linear;

/// F(Δt) of [`Linear`].
pub fn transition(dt: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1 * dt, 1.0)
}

/// H of [`Linear`].
pub fn observation() -> SMatrix<f64, 2, 3> {
    SMatrix::<f64, 2, 3>::new(1.0, 0.0, 0.0, 0.5, 0.0, 2.0)
}

impl System<3, 2> for Linear {
    type Control = f64;
    fn propagate(&self, x: &SVector<f64, 3>, u: &f64, dt: f64) -> SVector<f64, 3> {
        transition(dt) * x + Vector3::new(0.0, u * dt, 0.0)
    }
    fn observe(&self, x: &SVector<f64, 3>) -> Option<SVector<f64, 2>> {
        Some(observation() * x)
    }
}

/// A bearing that rotates at a constant rate, observed through (cos θ, sin θ).
pub struct Rotating;

impl System<1, 2> for Rotating {
    type Control = f64;
    fn propagate(&self, x: &SVector<f64, 1>, rate: &f64, dt: f64) -> SVector<f64, 1> {
        SVector::<f64, 1>::new(x[0] + rate * dt)
    }
    fn observe(&self, x: &SVector<f64, 1>) -> Option<SVector<f64, 2>> {
        Some(Vector2::new(x[0].cos(), x[0].sin()))
    }
    fn is_angle(&self, _: usize) -> bool {
        true
    }
}
