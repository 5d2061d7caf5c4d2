//! The sine and cosine of an angle together, for the model's hot paths (sigma points, grid cells,
//! image walls): a Cody–Waite reduction by π/2 in three parts and the Taylor series of sin and
//! cos to degree 17 and 18 on [−π/4, π/4], evaluated by Estrin's scheme. It is within 2 ulp of
//! the correctly rounded values for |x| ≤ [`REDUCED_RANGE`] (tested against the platform's
//! `sin_cos` in `tests/model_properties.rs`), inline, and avoids the libm call (whose `sincos`
//! also saves and restores the rounding mode). Larger, infinite and NaN angles go to the
//! platform's `sin_cos`.

use nalgebra::{Matrix2, Rotation2, Vector2};
use std::f64::consts::{FRAC_2_PI, FRAC_PI_2};

/// Largest |x| reduced here: k = round(2x/π) stays below 2²⁰, so that k times each part of π/2
/// is exact.
pub const REDUCED_RANGE: f64 = 1.0e5;

/// π/2 to 33 bits: k · PIO2_HIGH is exact for |k| < 2²⁰.
const PIO2_HIGH: f64 = f64::from_bits(FRAC_PI_2.to_bits() & !((1u64 << 20) - 1));
/// The rest of the f64 π/2 (20 bits): k · PIO2_MID is exact.
const PIO2_MID: f64 = FRAC_PI_2 - PIO2_HIGH;
/// π/2 − FRAC_PI_2 (π/2 = 1.57079632679489661923132169163975144…).
const PIO2_LOW: f64 = 6.123_233_995_736_766e-17;
/// 1.5 · 2⁵²: adding and subtracting it rounds a double of magnitude below 2⁵¹ to an integer.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// 1/3!, −1/5!, … : sin r = r + r z (S₀ + S₁ z + … + S₇ z⁷), z = r².
const SIN: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5_040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
/// 1/4!, −1/6!, … : cos r = 1 − z/2 + z² (C₀ + C₁ z + … + C₇ z⁷).
const COS: [f64; 8] = [
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 6_402_373_705_728_000.0,
];

/// c₀ + c₁ z + … + c₇ z⁷ by Estrin's scheme (z², z⁴ given).
#[inline(always)]
fn estrin(c: &[f64; 8], z: f64, z2: f64, z4: f64) -> f64 {
    let low = (c[0] + z * c[1]) + z2 * (c[2] + z * c[3]);
    let high = (c[4] + z * c[5]) + z2 * (c[6] + z * c[7]);
    low + z4 * high
}

/// (sin x, cos x).
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    // Large, infinite and NaN angles: the platform's.
    if x.is_nan() || x.abs() > REDUCED_RANGE {
        return x.sin_cos();
    }
    if x == 0.0 {
        // ±0 keeps its sign in the sine.
        return (x, 1.0);
    }
    let k = (x * FRAC_2_PI + ROUNDER) - ROUNDER;
    let r = ((x - k * PIO2_HIGH) - k * PIO2_MID) - k * PIO2_LOW;
    let z = r * r;
    let z2 = z * z;
    let z4 = z2 * z2;
    let sin = r + r * z * estrin(&SIN, z, z2, z4);
    let cos = (1.0 - 0.5 * z) + z2 * estrin(&COS, z, z2, z4);
    match (k as i64) & 3 {
        0 => (sin, cos),
        1 => (cos, -sin),
        2 => (-sin, -cos),
        _ => (-cos, sin),
    }
}

/// The point at distance `d` and bearing `theta`: (d cos θ, d sin θ), through [`sin_cos`].
#[inline]
pub fn polar_point(d: f64, theta: f64) -> Vector2<f64> {
    let (sin, cos) = sin_cos(theta);
    Vector2::new(d * cos, d * sin)
}

/// The rotation by `angle` (as `Rotation2::new`, through [`sin_cos`]).
#[inline]
pub fn rotation(angle: f64) -> Rotation2<f64> {
    let (s, c) = sin_cos(angle);
    Rotation2::from_matrix_unchecked(Matrix2::new(c, -s, s, c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadrants_and_signed_zero() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert!(sin_cos(-0.0).0.is_sign_negative());
        let (s, c) = sin_cos(FRAC_PI_2);
        assert_eq!(s, 1.0);
        assert!(c.abs() < 1e-16);
        let (s, c) = sin_cos(-std::f64::consts::PI);
        assert!(s.abs() < 2e-16 && c == -1.0);
        assert!(sin_cos(f64::NAN).0.is_nan() && sin_cos(f64::INFINITY).1.is_nan());
    }
}
