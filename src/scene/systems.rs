//! The two scene systems handed to the filter. [`SphereSystem`] (scenes `sphere` and `cube`)
//! has the state (d, θ, a); [`CornerSystem`] has (dx, dy, θc, d, θ, a). Either may carry the
//! object's contrast χ after its own states, when the conductivity is estimated. Both use the
//! Euler process model of SPEC §3 and the measurement model of SPEC §2 (κ_l from χ, if estimated).

use super::domain::{MIN_DISTANCE, probe_reach, project_sphere, project_walls, sphere_is_clear};
use crate::filter::System;
use crate::model::motion::{corner_euler_step, sphere_euler_step};
use crate::model::{Corner, MeasurementModel, Pose, Sphere, wrap_angle};
use crate::world::{StaticWorld, polar_at};
use nalgebra::{Rotation2, SVector, Vector2};

/// The control of a row: forward speed V (m/s) and yaw rate ω (rad/s, > 0 turns left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control {
    /// V.
    pub v: f64,
    /// ω.
    pub omega: f64,
}

/// The contrast χ = (γs − γ)/(γs + 2γ) when a system estimates it: the state after the scene's
/// own (index `base`), kept in [−0.5, 1] (an insulator to a perfect conductor).
pub const CONTRAST_RANGE: (f64, f64) = (-0.5, 1.0);

/// The currents of the object part at `o` of `x`, through the model's conductivity, or, when the
/// state carries a contrast after its `base` states, through that χ.
fn object_currents<const N: usize, const M: usize>(
    model: &MeasurementModel<M>,
    x: &SVector<f64, N>,
    o: usize,
    base: usize,
    corner: Option<&Corner>,
) -> Option<SVector<f64, M>> {
    let sphere = Sphere::from_polar(x[o], x[o + 1], x[o + 2]);
    if N > base {
        model.currents_with_contrast(&sphere, corner, x[base])
    } else {
        model.currents(Some(&sphere), corner)
    }
}

/// Keeps a contrast state (index `base`, if the state has one) inside [`CONTRAST_RANGE`].
fn project_contrast<const N: usize>(x: &mut SVector<f64, N>, base: usize) -> bool {
    if N <= base {
        return false;
    }
    let (lo, hi) = CONTRAST_RANGE;
    let clamped = if x[base].is_nan() {
        0.0
    } else {
        x[base].clamp(lo, hi)
    };
    let moved = clamped != x[base];
    x[base] = clamped;
    moved
}

/// A sphere (or a cube's equivalent sphere) beside the probe in open water; x = (d, θ, a), or
/// (d, θ, a, χ) when the object's conductivity is estimated (N = 4).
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

impl<const N: usize, const M: usize> System<N, M> for SphereSystem<M> {
    type Control = Control;

    fn propagate(&self, x: &SVector<f64, N>, u: &Control, dt: f64) -> SVector<f64, N> {
        let (d, theta) = sphere_euler_step(x[0], x[1], u.v, u.omega, dt, MIN_DISTANCE);
        let mut next = *x;
        next[0] = d;
        next[1] = theta;
        next
    }

    fn observe(&self, x: &SVector<f64, N>) -> Option<SVector<f64, M>> {
        object_currents(&self.model, x, 0, 3, None)
    }

    fn project(&self, x: &mut SVector<f64, N>) -> bool {
        let (mut d, mut theta, mut a) = (x[0], x[1], x[2]);
        let moved = project_sphere(&self.model.probe, self.reach, &mut d, &mut theta, &mut a);
        x[0] = d;
        x[1] = theta;
        x[2] = a;
        project_contrast(x, 3) || moved
    }

    fn is_angle(&self, i: usize) -> bool {
        i == 1
    }
}

/// A sphere near the corner of two insulating walls; x = (dx, dy, θc, d, θ, a), or with χ
/// appended (N = 7).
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

impl<const N: usize, const M: usize> System<N, M> for CornerSystem<M> {
    type Control = Control;

    fn propagate(&self, x: &SVector<f64, N>, u: &Control, dt: f64) -> SVector<f64, N> {
        let (dx, dy, theta_c) = corner_euler_step(x[0], x[1], x[2], u.v, u.omega, dt);
        let (d, theta) = sphere_euler_step(x[3], x[4], u.v, u.omega, dt, MIN_DISTANCE);
        let mut next = *x;
        next[0] = dx;
        next[1] = dy;
        next[2] = theta_c;
        next[3] = d;
        next[4] = theta;
        next
    }

    fn observe(&self, x: &SVector<f64, N>) -> Option<SVector<f64, M>> {
        let corner = Corner {
            dx: x[0],
            dy: x[1],
            theta_c: x[2],
        };
        object_currents(&self.model, x, 3, 6, Some(&corner))
    }

    fn project(&self, x: &mut SVector<f64, N>) -> bool {
        let mut corner = Corner {
            dx: x[0],
            dy: x[1],
            theta_c: x[2],
        };
        let walls = project_walls(&self.model.probe, self.reach, &mut corner);
        let (mut d, mut theta, mut a) = (x[3], x[4], x[5]);
        let sphere = project_sphere(&self.model.probe, self.reach, &mut d, &mut theta, &mut a);
        x[0] = corner.dx;
        x[1] = corner.dy;
        x[2] = corner.theta_c;
        x[3] = d;
        x[4] = theta;
        x[5] = a;
        let contrast = project_contrast(x, 6);
        walls || sphere || contrast
    }

    fn is_angle(&self, i: usize) -> bool {
        i == 2 || i == 4
    }
}

/// Whether a contrast state (index `base`, if any) lies in [`CONTRAST_RANGE`].
fn contrast_in_range<const N: usize>(x: &SVector<f64, N>, base: usize) -> bool {
    N <= base || (CONTRAST_RANGE.0..=CONTRAST_RANGE.1).contains(&x[base])
}

/// The object part (d, θ, a) at offset `o` of a state, moved from the first row to `pose`.
fn transport_object<const N: usize>(
    x0: &SVector<f64, N>,
    x: &mut SVector<f64, N>,
    o: usize,
    pose: &Pose,
) {
    let world = Vector2::new(x0[o] * x0[o + 1].cos(), x0[o] * x0[o + 1].sin());
    let (d, theta) = polar_at(&world, pose);
    x[o] = d;
    x[o + 1] = theta;
    x[o + 2] = x0[o + 2];
}

/// The object part at offset `o`, moved from `pose` back to the first row.
fn transport_object_back<const N: usize>(
    x: &SVector<f64, N>,
    x0: &mut SVector<f64, N>,
    o: usize,
    pose: &Pose,
) {
    let sensor = Vector2::new(x[o] * x[o + 1].cos(), x[o] * x[o + 1].sin());
    let world = pose.sensor_to_world(&sensor);
    x0[o] = world.norm();
    x0[o + 1] = world.y.atan2(world.x);
    x0[o + 2] = x[o + 2];
}

impl<const N: usize, const M: usize> StaticWorld<N, M> for SphereSystem<M> {
    fn transport(&self, x0: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x = *x0;
        transport_object(x0, &mut x, 0, pose);
        x
    }

    fn transport_back(&self, x: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x0 = *x;
        transport_object_back(x, &mut x0, 0, pose);
        x0
    }

    fn object_offset(&self) -> usize {
        0
    }

    fn admissible(&self, x: &SVector<f64, N>) -> bool {
        sphere_is_clear(&self.model.probe, x[0], x[1], x[2]) && contrast_in_range(x, 3)
    }

    fn contrast_index(&self) -> Option<usize> {
        (N > 3).then_some(3)
    }
}

/// The corner frame has the first row's sensor at its origin with heading θc₀; the sensor at a
/// later pose (p, ψ) sits at Rot(θc₀) p with heading θc₀ + ψ, so the walls read
/// dx = dx₀ − (Rot(θc₀) p)_X, dy = dy₀ − (Rot(θc₀) p)_Y, θc = θc₀ + ψ.
impl<const N: usize, const M: usize> StaticWorld<N, M> for CornerSystem<M> {
    fn transport(&self, x0: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x = *x0;
        let q = Rotation2::new(x0[2]) * pose.position;
        x[0] = x0[0] - q.x;
        x[1] = x0[1] - q.y;
        x[2] = wrap_angle(x0[2] + pose.heading);
        transport_object(x0, &mut x, 3, pose);
        x
    }

    fn transport_back(&self, x: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x0 = *x;
        x0[2] = wrap_angle(x[2] - pose.heading);
        let q = Rotation2::new(x0[2]) * pose.position;
        x0[0] = x[0] + q.x;
        x0[1] = x[1] + q.y;
        transport_object_back(x, &mut x0, 3, pose);
        x0
    }

    fn object_offset(&self) -> usize {
        3
    }

    fn admissible(&self, x: &SVector<f64, N>) -> bool {
        sphere_is_clear(&self.model.probe, x[3], x[4], x[5]) && contrast_in_range(x, 6)
    }

    fn contrast_index(&self) -> Option<usize> {
        (N > 6).then_some(6)
    }
}
