//! The unscented RTS smoother (issue 9, item 6): equal to the linear Rauch–Tung–Striebel smoother
//! on a linear-Gaussian model (the oracle is a textbook Kalman filter and RTS pass written here),
//! correct across θ = ±π (the oracle is rotational symmetry: the same record turned by π never
//! crosses the cut), and fed exactly the prior the filter used.

use crate::common;

use approx::assert_relative_eq;
use common::systems::{Linear, Rotating, observation, transition};
use elocate::filter::{SigmaWeights, SmootherStep, System, Ukf, rts_smooth};
use elocate::model::wrap_angle;
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector2, Vector3};

/// To 1e-9 relative: the unscented transform is exact for linear maps, so the UKF is the Kalman
/// filter and the unscented RTS smoother is the RTS smoother, up to rounding.
#[test]
fn on_a_linear_model_the_unscented_smoother_is_the_rts_smoother() {
    let x0 = Vector3::new(0.3, -0.1, 2.0);
    let p0 = Matrix3::from_diagonal(&Vector3::new(0.5, 0.2, 1.0));
    let rm = Matrix2::from_diagonal(&Vector2::new(0.01, 0.04));
    let q = Vector3::new(0.05, 0.1, 0.02);
    let h = observation();
    let rows = 80;
    let mut ukf = Ukf::<3, 2>::new(x0, p0, SigmaWeights::new(3, 1.0, 2.0, 0.0), rm);
    let mut steps: Vec<SmootherStep<3>> = Vec::new();
    // The linear filter's posteriors, priors and transitions, for the RTS pass.
    let (mut x, mut p) = (x0, p0);
    let mut filtered: Vec<(Vector3<f64>, Matrix3<f64>)> = Vec::new();
    let mut priors: Vec<(Vector3<f64>, Matrix3<f64>, Matrix3<f64>)> = Vec::new();
    for k in 0..rows {
        let t = k as f64 * 0.1;
        let z = Vector2::new(t.sin(), 0.3 * t.cos() + 1.0);
        let dt = 0.1 + 0.01 * (k % 3) as f64;
        let u = (0.2 * t).cos();
        let s = h * p * h.transpose() + rm;
        let gain = p * h.transpose() * s.try_inverse().unwrap();
        x += gain * (z - h * x);
        p -= gain * s * gain.transpose();
        filtered.push((x, p));
        ukf.update(&Linear, &z).unwrap();
        let (xu, pu) = (ukf.x, ukf.p);
        let prediction = if k + 1 < rows {
            let f = transition(dt);
            x = f * x + Vector3::new(0.0, u * dt, 0.0);
            p = f * p * f.transpose() + Matrix3::from_diagonal(&q.component_mul(&q)) * dt;
            priors.push((x, p, f));
            Some(ukf.predict(&Linear, &u, dt, &q).unwrap())
        } else {
            None
        };
        steps.push(SmootherStep {
            x: xu,
            p: pu,
            prediction,
        });
    }
    rts_smooth(&Linear, &mut steps).unwrap();
    // The RTS pass: G = P_k Fᵀ P̄⁻¹, x^s = x_k + G (x^s_{k+1} − x̄), P^s = P_k + G (P^s − P̄) Gᵀ.
    let mut smoothed = filtered.clone();
    for k in (0..rows - 1).rev() {
        let (xk, pk) = filtered[k];
        let (x_prior, p_prior, f) = priors[k];
        let g = pk * f.transpose() * p_prior.try_inverse().unwrap();
        let (xs, ps) = smoothed[k + 1];
        smoothed[k] = (
            xk + g * (xs - x_prior),
            pk + g * (ps - p_prior) * g.transpose(),
        );
    }
    for (step, (xs, ps)) in steps.iter().zip(&smoothed) {
        assert_relative_eq!(step.x, *xs, max_relative = 1e-9, epsilon = 1e-12);
        assert_relative_eq!(step.p, *ps, max_relative = 1e-9, epsilon = 1e-12);
    }
    // The smoother must have changed something: the first row's estimate moved.
    assert!((smoothed[0].0 - filtered[0].0).norm() > 1e-3);
}

/// Filters and smooths a rotating bearing started at `start`, with measurements of the truth
/// (plus a fixed pseudo-noise pattern); returns the smoothed bearings.
fn smooth_rotation(start: f64) -> Vec<f64> {
    let mut ukf = Ukf::<1, 2>::new(
        SVector::<f64, 1>::new(start + 0.05),
        SMatrix::<f64, 1, 1>::new(0.04),
        SigmaWeights::new(1, 1.0, 2.0, 0.0),
        Matrix2::identity() * 1e-3,
    );
    let q = SVector::<f64, 1>::new(0.05);
    let rows = 60;
    let mut steps = Vec::new();
    for k in 0..rows {
        let truth = start + 0.05 * k as f64;
        let wobble = 0.02 * (1.7 * k as f64).sin();
        let z = Vector2::new((truth + wobble).cos(), (truth + wobble).sin());
        ukf.update(&Rotating, &z).unwrap();
        let (x, p) = (ukf.x, ukf.p);
        let prediction = (k + 1 < rows).then(|| ukf.predict(&Rotating, &0.5, 0.1, &q).unwrap());
        steps.push(SmootherStep { x, p, prediction });
    }
    rts_smooth(&Rotating, &mut steps).unwrap();
    steps.iter().map(|s| s.x[0]).collect()
}

#[test]
fn the_smoother_is_right_across_theta_pi() {
    // From 2.0 rad the bearing crosses +π into negative angles; the same record turned by −π
    // runs from 2 − π to about 0.95 rad and never meets the cut.
    let crossing = smooth_rotation(2.0);
    let turned = smooth_rotation(2.0 - std::f64::consts::PI);
    assert!(
        crossing.iter().any(|t| *t < 0.0),
        "the record must cross the cut"
    );
    for (a, b) in crossing.iter().zip(&turned) {
        assert!(*a > -std::f64::consts::PI && *a <= std::f64::consts::PI);
        // Measured: agreement to 1e-13 rad.
        let difference = wrap_angle(a - (b + std::f64::consts::PI));
        assert!(difference.abs() < 1e-9, "{a} vs {b} + π");
    }
}

/// x ≥ 1 is the domain, and x is an angle-free scalar observed directly.
struct Bounded;

impl System<1, 1> for Bounded {
    type Control = ();
    fn propagate(&self, x: &SVector<f64, 1>, _: &(), _: f64) -> SVector<f64, 1> {
        *x
    }
    fn observe(&self, x: &SVector<f64, 1>) -> Option<SVector<f64, 1>> {
        (x[0] >= 1.0).then_some(*x)
    }
    fn project(&self, x: &mut SVector<f64, 1>) -> bool {
        let moved = x[0] < 1.0;
        x[0] = x[0].max(1.0);
        moved
    }
}

/// With a negative centre weight (α = 0.1) near the domain boundary the filter moves its prior
/// mean inside after predicting; the prediction handed to the smoother is that moved prior, and
/// the covariance after any repair: exactly what the next update starts from.
#[test]
fn the_prediction_kept_for_the_smoother_is_the_prior_the_update_uses() {
    let mut ukf = Ukf::<1, 1>::new(
        SVector::<f64, 1>::new(1.05),
        SMatrix::<f64, 1, 1>::new(0.04),
        SigmaWeights::new(1, 0.1, 2.0, 0.0),
        SMatrix::<f64, 1, 1>::new(1e-4),
    );
    let mut shifted = false;
    for k in 0..20 {
        ukf.update(&Bounded, &SVector::<f64, 1>::new(1.0 + 0.01 * k as f64))
            .unwrap();
        let before = ukf.x;
        let prediction = ukf
            .predict(&Bounded, &(), 0.1, &SVector::<f64, 1>::new(0.3))
            .unwrap();
        shifted |= prediction.x != before;
        assert_eq!(prediction.x, ukf.x);
        assert_eq!(prediction.p, ukf.p);
    }
    assert!(shifted, "the test must exercise the small-α shift");
}
