//! Motion of the sensor: the Euler evolution model of SPEC §3 (the filter's process model) and the
//! exact unicycle motion, arcs rather than Euler steps, that the simulator uses.

use super::wrap_angle;
use nalgebra::Vector2;

/// Planar pose of the sensor in the world (or corner) frame: position and heading ψ (CCW).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position of the sensor's reference point (m).
    pub position: Vector2<f64>,
    /// Heading ψ (rad), CCW from +X to the sensor's +x.
    pub heading: f64,
}

impl Pose {
    /// A world point expressed in the sensor frame: Rot(−ψ)(p − position).
    #[inline]
    pub fn world_to_sensor(&self, p: &Vector2<f64>) -> Vector2<f64> {
        super::trig::rotation(-self.heading) * (p - self.position)
    }

    /// A sensor-frame point expressed in the world frame: position + Rot(ψ) p.
    #[inline]
    pub fn sensor_to_world(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.position + super::trig::rotation(self.heading) * p
    }
}

/// Exact unicycle motion over `dt` at forward speed `v` and yaw rate `omega`:
/// for ω ≠ 0, X⁺ = X + (V/ω)(sin(ψ + ωΔt) − sin ψ), Y⁺ = Y − (V/ω)(cos(ψ + ωΔt) − cos ψ),
/// ψ⁺ = ψ + ωΔt, i.e. the chord 2(V/ω) sin(ωΔt/2) along ψ + ωΔt/2; a straight line for ω = 0.
/// Heading wrapped to (−π, π].
#[inline]
pub fn unicycle_step(pose: &Pose, v: f64, omega: f64, dt: f64) -> Pose {
    let psi = pose.heading;
    let turn = omega * dt;
    // The chord of the arc: length V Δt sinc(ωΔt/2), along the mean heading ψ + ωΔt/2.
    let half = 0.5 * turn;
    let sinc = if half.abs() < 1e-4 {
        1.0 - half * half / 6.0
    } else {
        half.sin() / half
    };
    let mid = psi + half;
    let displacement = Vector2::new(mid.cos(), mid.sin()) * (v * dt * sinc);
    Pose {
        position: pose.position + displacement,
        heading: wrap_angle(psi + turn),
    }
}

/// Euler step of the sphere state (SPEC §3, CCW bearing), with (sin θ, cos θ) given so that
/// states of the same θ can share them:
/// d⁺ = d − V cos θ Δt; θ⁺ = θ + (V sin θ / max(d, d_min) − ω) Δt; a⁺ = a. The guard `min_distance`
/// (d_min) keeps the bearing rate finite for a d at or below zero.
#[inline]
pub fn sphere_euler_step(
    d: f64,
    theta: f64,
    (sin, cos): (f64, f64),
    v: f64,
    omega: f64,
    dt: f64,
    min_distance: f64,
) -> (f64, f64) {
    (
        d - v * cos * dt,
        theta + (v * sin / d.max(min_distance) - omega) * dt,
    )
}

/// Euler step of the wall state (SPEC §3), with (sin θc, cos θc) given so that states of the
/// same θc can share them: dx⁺ = dx − V cos θc Δt; dy⁺ = dy − V sin θc Δt; θc⁺ = θc + ω Δt.
#[inline]
pub fn corner_euler_step(
    dx: f64,
    dy: f64,
    theta_c: f64,
    (sin, cos): (f64, f64),
    v: f64,
    omega: f64,
    dt: f64,
) -> (f64, f64, f64) {
    (dx - v * cos * dt, dy - v * sin * dt, theta_c + omega * dt)
}
