//! The generic UKF: equality with the Kalman filter on a linear-Gaussian model, the angle wrap,
//! projections and their count, and repair of an indefinite covariance.

use crate::common;

use approx::assert_relative_eq;
use common::systems::{Linear, Rotating, observation, transition};
use elocate::filter::{SigmaWeights, System, Ukf};
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector2, Vector3};

/// To 1e-9 relative for moderate spreads. With α = 1e-3 the sigma points sit 1e-3 σ from the mean,
/// so storing x ± γL rounds the offsets by ε|x|/|γL| ≈ 1e-13 and the weights 1/(2α²n) ≈ 1.7e5 scale
/// that back up: a double-precision floor near 1e-10 per step, for any UKF implementation. There
/// the bound is 1e-6 over the 60 steps.
#[test]
fn on_a_linear_gaussian_model_the_ukf_is_the_kalman_filter() {
    for (alpha, beta, kappa, tolerance) in [
        (1.0, 2.0, 0.0, 1e-9),
        (0.5, 0.0, 1.0, 1e-9),
        (0.1, 2.0, 0.0, 1e-9),
        (1e-3, 2.0, 0.0, 1e-6),
    ] {
        let x0 = Vector3::new(0.3, -0.1, 2.0);
        let p0 = Matrix3::from_diagonal(&Vector3::new(0.5, 0.2, 1.0));
        let rm = Matrix2::from_diagonal(&Vector2::new(0.01, 0.04));
        let q = Vector3::new(0.05, 0.1, 0.02);
        let mut ukf = Ukf::<3, 2>::new(x0, p0, SigmaWeights::new(3, alpha, beta, kappa), rm);
        let (mut x, mut p) = (x0, p0);
        let h = observation();
        for k in 0..60 {
            let t = k as f64 * 0.1;
            let z = Vector2::new(t.sin(), 0.3 * t.cos() + 1.0);
            let dt = 0.1 + 0.01 * (k % 3) as f64;
            let u = (0.2 * t).cos();
            // Kalman filter: update, then predict.
            let s = h * p * h.transpose() + rm;
            let gain = p * h.transpose() * s.try_inverse().unwrap();
            x += gain * (z - h * x);
            p -= gain * s * gain.transpose();
            let innovation = ukf.update(&Linear, &z).unwrap();
            assert_relative_eq!(ukf.x, x, max_relative = tolerance, epsilon = 1e-12);
            assert_relative_eq!(ukf.p, p, max_relative = tolerance, epsilon = 1e-12);
            assert_relative_eq!(innovation.covariance, s, max_relative = tolerance);
            let f = transition(dt);
            x = f * x + Vector3::new(0.0, u * dt, 0.0);
            p = f * p * f.transpose() + Matrix3::from_diagonal(&q.component_mul(&q)) * dt;
            ukf.predict(&Linear, &u, dt, &q).unwrap();
            assert_relative_eq!(ukf.x, x, max_relative = tolerance, epsilon = 1e-12);
            assert_relative_eq!(ukf.p, p, max_relative = tolerance, epsilon = 1e-12);
        }
        assert_eq!(ukf.projections, 0);
    }
}

#[test]
fn angles_wrap_when_the_bearing_crosses_pi() {
    let mut ukf = Ukf::<1, 2>::new(
        SVector::<f64, 1>::new(3.0),
        SMatrix::<f64, 1, 1>::new(0.01),
        SigmaWeights::new(1, 1.0, 2.0, 0.0),
        Matrix2::identity() * 1e-4,
    );
    let mut truth: f64 = 3.0;
    let mut crossed = false;
    for _ in 0..40 {
        let z = Vector2::new(truth.cos(), truth.sin());
        ukf.update(&Rotating, &z).unwrap();
        assert!(ukf.x[0] > -std::f64::consts::PI && ukf.x[0] <= std::f64::consts::PI);
        let error = elocate::model::wrap_angle(ukf.x[0] - truth);
        assert!(error.abs() < 0.02, "error {error} at θ = {truth}");
        crossed |= ukf.x[0] < 0.0;
        ukf.predict(&Rotating, &0.5, 0.1, &SVector::<f64, 1>::new(0.01))
            .unwrap();
        truth = elocate::model::wrap_angle(truth + 0.05);
        // The prior variance must stay small: a mean taken across the cut would blow it up.
        assert!(ukf.p[(0, 0)] < 0.02, "P = {}", ukf.p[(0, 0)]);
    }
    assert!(crossed, "the test must cross +π into negative angles");
}

/// x ≥ 1 is the domain; h is only defined there.
struct Bounded;

impl System<1, 1> for Bounded {
    type Control = ();
    fn propagate(&self, x: &SVector<f64, 1>, _: &(), _: f64) -> SVector<f64, 1> {
        *x
    }
    fn observe(&self, x: &SVector<f64, 1>) -> Option<SVector<f64, 1>> {
        (x[0] >= 1.0).then(|| SVector::<f64, 1>::new(x[0].ln()))
    }
    fn project(&self, x: &mut SVector<f64, 1>) -> bool {
        let moved = x[0] < 1.0;
        x[0] = x[0].max(1.0);
        moved
    }
}

#[test]
fn sigma_points_outside_the_domain_are_projected_and_counted() {
    // Mean 1.2 with sd 1: with α = 1, n = 1, the sigma points are 1.2 ± 1, one of them outside.
    let mut ukf = Ukf::<1, 1>::new(
        SVector::<f64, 1>::new(1.2),
        SMatrix::<f64, 1, 1>::new(1.0),
        SigmaWeights::new(1, 1.0, 2.0, 0.0),
        SMatrix::<f64, 1, 1>::new(1e-2),
    );
    let innovation = ukf.update(&Bounded, &SVector::<f64, 1>::new(0.1)).unwrap();
    assert!(ukf.projections >= 1);
    // ẑ = Σ W h(proj χ) with weights Wm0 = 0, Wi = 1/2: (ln 2.2 + ln 1)/2.
    assert_relative_eq!(
        innovation.predicted[0],
        0.5 * 2.2_f64.ln(),
        max_relative = 1e-12
    );
    assert!(ukf.x[0] >= 1.0);
}

#[test]
fn an_indefinite_covariance_is_repaired_or_reported() {
    // Indefinite by 1e-9: symmetrising and a small jitter make it positive definite.
    let p0 = Matrix3::new(1.0, 1.0 + 1e-9, 0.0, 1.0 + 1e-9, 1.0, 0.0, 0.0, 0.0, 1.0);
    let mut ukf = Ukf::<3, 2>::new(
        Vector3::zeros(),
        p0,
        SigmaWeights::new(3, 1.0, 2.0, 0.0),
        Matrix2::identity() * 0.01,
    );
    ukf.update(&Linear, &Vector2::new(0.1, 0.2)).unwrap();
    assert_eq!(ukf.repairs, 1);
    assert!(ukf.p.cholesky().is_some());
    let mut broken = Ukf::<1, 1>::new(
        SVector::<f64, 1>::new(2.0),
        SMatrix::<f64, 1, 1>::new(-1.0),
        SigmaWeights::new(1, 1.0, 2.0, 0.0),
        SMatrix::<f64, 1, 1>::new(1e-2),
    );
    let error = broken
        .update(&Bounded, &SVector::<f64, 1>::new(0.7))
        .unwrap_err();
    assert!(
        error.to_string().contains("not positive definite"),
        "{error}"
    );
}

#[test]
fn with_a_negative_centre_weight_the_mean_keeps_its_sigma_points_inside() {
    // α = 1e-3: Wm0 ≈ −1e6. A measurement pulling x below the domain x ≥ 1 would leave the
    // projected mean on the boundary with half of its sigma points outside.
    let weights = SigmaWeights::new(1, 1e-3, 2.0, 0.0);
    assert!(weights.wm0 < 0.0);
    let mut ukf = Ukf::<1, 1>::new(
        SVector::<f64, 1>::new(1.05),
        SMatrix::<f64, 1, 1>::new(0.01),
        weights,
        SMatrix::<f64, 1, 1>::new(1e-4),
    );
    ukf.update(&Bounded, &SVector::<f64, 1>::new(-1.0)).unwrap();
    let spread = weights.gamma * ukf.p[(0, 0)].sqrt();
    assert!(
        ukf.x[0] - spread >= 1.0 - 1e-12,
        "x = {}, spread = {spread}",
        ukf.x[0]
    );
    assert!(ukf.projections >= 1);
    // With α = 1 (non-negative weights) the posterior mean is only projected onto the boundary.
    let mut plain = Ukf::<1, 1>::new(
        SVector::<f64, 1>::new(1.05),
        SMatrix::<f64, 1, 1>::new(0.01),
        SigmaWeights::new(1, 1.0, 2.0, 0.0),
        SMatrix::<f64, 1, 1>::new(1e-4),
    );
    plain
        .update(&Bounded, &SVector::<f64, 1>::new(-1.0))
        .unwrap();
    assert_eq!(plain.x[0], 1.0);
}

#[test]
fn a_variance_negative_by_rounding_is_repaired_at_its_own_scale() {
    // var a ≈ 1e-8 m² rounded to −1e-20 beside var θ ≈ 1e-2: a rounding error, repaired; the
    // other variances keep their values to 1e-9.
    let p0 = Matrix3::from_diagonal(&Vector3::new(1e-2, -1e-20, 1e-8));
    let mut ukf = Ukf::<3, 2>::new(
        Vector3::zeros(),
        p0,
        SigmaWeights::new(3, 1.0, 2.0, 0.0),
        Matrix2::identity() * 0.01,
    );
    ukf.predict(&Linear, &0.0, 0.0, &Vector3::zeros()).unwrap();
    assert_eq!(ukf.repairs, 1);
    assert!(
        ukf.p[(1, 1)] > 0.0 && ukf.p[(1, 1)] < 1e-12,
        "{}",
        ukf.p[(1, 1)]
    );
    assert!((ukf.p[(0, 0)] / 1e-2 - 1.0).abs() < 1e-9);
    assert!((ukf.p[(2, 2)] / 1e-8 - 1.0).abs() < 1e-9);
}

/// After an update (and after a repaired one), the factor the filter keeps is that of its P,
/// to the bit: what the NEES of each row is solved with.
#[test]
fn the_cached_factor_after_an_update_is_that_of_p_to_the_bit() {
    let q = Vector3::new(0.05, 0.1, 0.02);
    let cases = [
        Matrix3::from_diagonal(&Vector3::new(0.5, 0.2, 1.0)),
        // Indefinite by 1e-9: the update's posterior is repaired.
        Matrix3::new(1.0, 1.0 + 1e-9, 0.0, 1.0 + 1e-9, 1.0, 0.0, 0.0, 0.0, 1.0),
    ];
    for p0 in cases {
        let mut ukf = Ukf::<3, 2>::new(
            Vector3::new(0.3, -0.1, 2.0),
            p0,
            SigmaWeights::new(3, 1.0, 2.0, 0.0),
            Matrix2::from_diagonal(&Vector2::new(0.01, 0.04)),
        );
        for k in 0..20 {
            let t = k as f64 * 0.1;
            ukf.update(&Linear, &Vector2::new(t.sin(), 0.3 * t.cos() + 1.0))
                .unwrap();
            let cached = ukf
                .cached_factor()
                .expect("the update factors its posterior");
            let fresh = ukf.p.cholesky().unwrap().l();
            assert!(
                cached
                    .iter()
                    .zip(fresh.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "row {k}"
            );
            ukf.predict(&Linear, &(0.2 * t).cos(), 0.1, &q).unwrap();
        }
    }
}

/// The time update without the smoother's cross-covariance D gives the prediction's x̄ and P̄
/// to the bit, with the same projection and repair counts: on the corner (a nonlinear f with
/// angles, near its walls), with α = 1 and with a negative centre weight (α = 10⁻³, where the
/// mean is moved to keep its sigma points inside).
#[test]
fn the_prediction_without_its_cross_covariance_is_the_same_to_the_bit() {
    use elocate::scenario::Scenario;
    use elocate::scene::{Control, CornerSystem};
    let scenario = Scenario::load(&common::repo("scenarios/corner.toml"), &[]).unwrap();
    let system = CornerSystem::new(scenario.measurement_model::<3>().unwrap());
    let q = scenario.filter.process_sd::<6>();
    let truth = SVector::<f64, 6>::from_column_slice(scenario.truth.as_deref().unwrap());
    let z = system.observe(&truth).unwrap();
    let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for alpha in [1.0, 1e-3] {
        let mut with_cross = scenario.filter.ukf::<6, 3>();
        with_cross.weights = SigmaWeights::new(6, alpha, 2.0, 0.0);
        let mut without = with_cross.clone();
        for k in 0..40 {
            let u = Control {
                v: 0.02,
                omega: 0.3 * (0.1 * k as f64).sin(),
            };
            with_cross.update(&system, &z).unwrap();
            without.update(&system, &z).unwrap();
            let prediction = with_cross.predict(&system, &u, 0.01, &q).unwrap();
            without.predict_state(&system, &u, 0.01, &q).unwrap();
            assert_eq!(bits(without.x.as_slice()), bits(prediction.x.as_slice()));
            assert_eq!(bits(without.p.as_slice()), bits(prediction.p.as_slice()));
            assert_eq!(without.projections, with_cross.projections, "row {k}");
            assert_eq!(without.repairs, with_cross.repairs, "row {k}");
        }
        assert!(
            with_cross.projections > 0 || alpha == 1.0,
            "the projections are exercised at α = 10⁻³"
        );
    }
}

/// The filter's own Cholesky factor is nalgebra's `cholesky().l()` to the bit (the same
/// operations in the same order), on SPD matrices of mixed scales (variances from 1e-8 to 1e-1,
/// as a corner state has them), and `None` where nalgebra's is `None`.
#[test]
fn the_filters_cholesky_factor_is_nalgebras_to_the_bit() {
    use elocate::filter::cholesky_lower;
    let scales: [f64; 6] = [1e-2, 1e-3, 1e-1, 1e-4, 1e-2, 1e-8];
    for seed in 0..200 {
        let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| {
            ((seed * 31 + i * 7 + j * 13) as f64 * 0.37).sin() * (scales[i] * scales[j]).sqrt()
        });
        let p = a * a.transpose()
            + SMatrix::<f64, 6, 6>::from_diagonal(&(SVector::<f64, 6>::from(scales) * 1e-3));
        let ours = cholesky_lower(&p).expect("positive definite");
        let theirs = p.cholesky().expect("positive definite").l();
        assert!(
            ours.iter()
                .zip(theirs.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "seed {seed}"
        );
    }
    // Indefinite, singular and non-finite matrices have no factor.
    let mut indefinite = SMatrix::<f64, 6, 6>::identity();
    indefinite[(3, 3)] = -1e-12;
    let singular = SMatrix::<f64, 6, 6>::from_element(1.0);
    let mut not_finite = SMatrix::<f64, 6, 6>::identity();
    not_finite[(2, 2)] = f64::NAN;
    for p in [indefinite, singular, not_finite] {
        assert!(p.cholesky().is_none());
        assert!(cholesky_lower(&p).is_none());
    }
}
