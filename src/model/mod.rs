//! The physics of active electrolocation, as pure functions over nalgebra with no I/O: the
//! poly-spherical U–I measurement model of SPEC §2 (free space, a multipole sphere, insulating
//! walls by images, reduction to the m×m resistance matrix and to the receiver currents), the
//! evolution model of SPEC §3, and the exact unicycle motion used by the simulator.

pub mod batch;
pub mod geometry;
pub mod kernel;
pub mod measurement;
pub mod motion;
pub mod trig;

pub use geometry::{Corner, Electrode, MAX_SPHERES, ObjectConductivity, Probe, Sphere, World};
pub use kernel::{free_space_resistance, sphere_resistance, wall_resistance};
pub use measurement::{MAX_MULTIPOLE_ORDER, MeasurementModel, currents_from_resistance};
pub use motion::{Pose, unicycle_step};

/// Most receivers a probe may have (the filter is compiled for 1..=MAX_RECEIVERS).
pub const MAX_RECEIVERS: usize = kernel::MAX_ELECTRODES - 1;

/// Wraps an angle to (−π, π]: `a − 2π ⌈(a − π) / 2π⌉`.
///
/// ```
/// use elocate::model::wrap_angle;
/// use std::f64::consts::PI;
/// assert_eq!(wrap_angle(-PI), PI);
/// assert!((wrap_angle(1.5 * PI) + 0.5 * PI).abs() < 1e-15);
/// ```
#[inline]
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::PI;
    // Well inside (−π, π] the formula's ceiling is −0: the result is `angle + 0.0` exactly (a
    // −0 becomes +0), without the division and the call to ceil. Most angles the filter wraps
    // (sigma-point deviations, bearings) are there.
    if angle.abs() <= 3.0 {
        return angle + 0.0;
    }
    let wrapped = angle - 2.0 * PI * ((angle - PI) / (2.0 * PI)).ceil();
    if wrapped <= -PI {
        wrapped + 2.0 * PI
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::wrap_angle;
    use std::f64::consts::PI;

    /// The shortcut for |a| ≤ 3 is the formula's own result, to the bit (signed zeros included).
    #[test]
    fn the_shortcut_inside_the_range_is_the_formula_to_the_bit() {
        let formula = |a: f64| {
            let wrapped = a - 2.0 * PI * ((a - PI) / (2.0 * PI)).ceil();
            if wrapped <= -PI {
                wrapped + 2.0 * PI
            } else {
                wrapped
            }
        };
        let mut angles = vec![0.0, -0.0, 3.0, -3.0, 1e-300, -1e-300, f64::MIN_POSITIVE];
        angles.extend((0..20_000).map(|k| -3.0 + 6.0 * k as f64 / 19_999.0));
        angles.extend((0..2000).map(|k| (k as f64 * 0.7).sin() * 3.0));
        for a in angles {
            assert_eq!(wrap_angle(a).to_bits(), formula(a).to_bits(), "{a:e}");
        }
    }

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-15);
        assert_eq!(wrap_angle(0.25), 0.25);
    }
}
