//! The physical domain of SPEC §4, onto which sigma points and posterior means are projected:
//! a ≥ 0.1 mm; the sphere clear of every electrode by 1 mm, |c − p_i| ≥ a + r_i + 1 mm; in a corner
//! every electrode at least its radius inside both walls. One guard is ours: d ≥ 1 mm, so that
//! the bearing rate V sin θ / d of SPEC §3 stays finite.

use crate::model::trig::polar_point;
use crate::model::{Corner, Probe, Sphere, wrap_angle};
use nalgebra::Vector2;

/// Smallest sphere radius a (m).
pub const MIN_RADIUS: f64 = 1e-4;
/// Gap kept between the sphere and every electrode (m).
pub const ELECTRODE_CLEARANCE: f64 = 1e-3;
/// Smallest distance d from the sensor origin to the sphere centre (m).
pub const MIN_DISTANCE: f64 = 1e-3;

/// The smallest distance |c − p_i| the domain allows between the centre of a sphere of radius
/// `a` and an electrode of radius `electrode_radius`: a + r_i + [`ELECTRODE_CLEARANCE`]. The one
/// rule of both [`project_sphere`] and the validation of a scenario's initial state.
#[inline]
pub fn min_electrode_distance(a: f64, electrode_radius: f64) -> f64 {
    a + electrode_radius + ELECTRODE_CLEARANCE
}

/// max_i(|p_i| + r_i) + 1 mm: a sphere with d − a beyond this cannot touch any electrode
/// (|c − p_i| ≥ d − |p_i|), so [`project_sphere`] needs no trigonometry for it.
pub fn probe_reach<const M: usize>(probe: &Probe<M>) -> f64 {
    probe
        .electrodes()
        .map(|e| e.position.norm() + e.radius)
        .fold(0.0, f64::max)
        + ELECTRODE_CLEARANCE
}

/// Projects the sphere state (d, θ, a) onto the domain; `true` if it moved. An overlapping
/// centre is pushed radially away from the electrode to |c − p_i| = a + r_i + 1 mm (a few passes,
/// for electrodes close together); θ keeps its branch.
/// `reach` is [`probe_reach`] of the probe, computed once.
pub fn project_sphere<const M: usize>(
    probe: &Probe<M>,
    reach: f64,
    d: &mut f64,
    theta: &mut f64,
    a: &mut f64,
) -> bool {
    let mut moved = false;
    if *a < MIN_RADIUS || a.is_nan() {
        *a = MIN_RADIUS;
        moved = true;
    }
    if *d < MIN_DISTANCE || d.is_nan() {
        *d = MIN_DISTANCE;
        moved = true;
    }
    if *d - *a >= reach {
        return moved;
    }
    let mut center = polar_point(*d, *theta);
    let mut pushed = false;
    for _ in 0..4 {
        let mut pass_moved = false;
        for e in probe.electrodes() {
            let offset = center - e.position;
            let distance = offset.norm();
            let needed = min_electrode_distance(*a, e.radius);
            if distance < needed {
                let direction = if distance > 1e-12 {
                    offset / distance
                } else {
                    across_axis(*theta)
                };
                center = e.position + direction * needed;
                pass_moved = true;
            }
        }
        if !pass_moved {
            break;
        }
        pushed = true;
    }
    if pushed {
        *d = center.norm().max(MIN_DISTANCE);
        *theta += wrap_angle(center.y.atan2(center.x) - *theta);
        moved = true;
    }
    moved
}

/// The way out for a centre on an electrode's own centre: straight across the probe's axis, to
/// the side of θ. Out of line and cold: inline, LLVM hoists the sine out of the projection's loop
/// (a pure intrinsic may be computed ahead of its test) and pays a libm call at every projection
/// of a near sphere.
#[cold]
#[inline(never)]
fn across_axis(theta: f64) -> Vector2<f64> {
    Vector2::new(0.0, if theta.sin() >= 0.0 { 1.0 } else { -1.0 })
}

/// Whether a sphere (centre in the sensor frame) is physical: a finite centre, a > 0 and clear
/// of every electrode, |c − p_i| > a + r_i (the filter's domain adds margins to this), compared
/// squared (no square root; the same verdict except within rounding of the boundary).
pub fn sphere_is_clear<const M: usize>(probe: &Probe<M>, sphere: &Sphere) -> bool {
    let (center, a) = (&sphere.center, sphere.radius);
    a > 0.0
        && center.iter().all(|v| v.is_finite())
        && probe.electrodes().all(|e| {
            let clearance = a + e.radius;
            (center - e.position).norm_squared() > clearance * clearance
        })
}

/// Projects the walls so that every electrode is at least its radius inside both:
/// dx ≥ max_i(X_i + r_i), dy ≥ max_i(Y_i + r_i); `true` if it moved. Since |X_i| ≤ |p_i|,
/// walls beyond `reach` ([`probe_reach`]) need no rotation.
pub fn project_walls<const M: usize>(probe: &Probe<M>, reach: f64, corner: &mut Corner) -> bool {
    if corner.dx >= reach && corner.dy >= reach {
        return false;
    }
    let (mut reach_x, mut reach_y) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    let rotation = corner.rotation();
    for e in probe.electrodes() {
        let p = rotation * e.position;
        reach_x = reach_x.max(p.x + e.radius);
        reach_y = reach_y.max(p.y + e.radius);
    }
    let mut moved = false;
    if corner.dx < reach_x || corner.dx.is_nan() {
        corner.dx = reach_x;
        moved = true;
    }
    if corner.dy < reach_y || corner.dy.is_nan() {
        corner.dy = reach_y;
        moved = true;
    }
    moved
}
