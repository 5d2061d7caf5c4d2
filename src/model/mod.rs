//! The physics of active electrolocation, as pure functions over nalgebra with no I/O: the
//! poly-spherical U–I measurement model of SPEC §2 (free space, a multipole sphere, insulating
//! walls by images, reduction to the m×m resistance matrix and to the receiver currents), the
//! evolution model of SPEC §3, and the exact unicycle motion used by the simulator.

pub mod geometry;
pub mod kernel;
pub mod measurement;
pub mod motion;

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
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::PI;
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

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-15);
        assert_eq!(wrap_angle(0.25), 0.25);
    }
}
