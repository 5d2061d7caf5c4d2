//! One UKF over a [`System`]: `update` with a measurement (sigma points drawn from the predicted
//! x̄, P̄) and `predict` with a control (sigma points drawn from the posterior), exactly in the
//! order of SPEC §4. Everything lives on the stack: a step allocates nothing.

use super::System;
use super::sigma::{SigmaPoints, SigmaWeights};
use crate::model::wrap_angle;
use nalgebra::{SMatrix, SVector};

/// Why the filter could not go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// A covariance stayed indefinite after symmetrising and adding jitter.
    #[error("the {0} covariance is not positive definite, even after repair")]
    NotPositiveDefinite(&'static str),
    /// A number became NaN or infinite.
    #[error("the {0} is not finite")]
    NonFinite(&'static str),
    /// A covariance held NaN or infinite entries.
    #[error("the {0} covariance is not finite")]
    CovarianceNotFinite(&'static str),
    /// h could not be evaluated at a sigma point.
    #[error("the measurement model cannot be evaluated at a sigma point")]
    MeasurementUndefined,
}

/// The measurement prediction of an update: ẑ, S and the NIS (z − ẑ)ᵀ S⁻¹ (z − ẑ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<const M: usize> {
    /// ẑ = Σ Wm Z_i.
    pub predicted: SVector<f64, M>,
    /// S = Σ Wc (Z − ẑ)(Z − ẑ)ᵀ + Rm.
    pub covariance: SMatrix<f64, M, M>,
    /// Normalised innovation squared; `None` for a missing measurement.
    pub nis: Option<f64>,
    /// log N(z; ẑ, S) = −½ (NIS + log det S + M log 2π); `None` for a missing measurement.
    pub log_likelihood: Option<f64>,
}

/// The result of a prediction, kept for the smoother: x̄_{k+1}, P̄_{k+1} and the cross-covariance
/// D_{k+1} = Σ Wc (χ_i − x_k)(f(χ_i) − x̄_{k+1})ᵀ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction<const N: usize> {
    /// x̄_{k+1}.
    pub x: SVector<f64, N>,
    /// P̄_{k+1}.
    pub p: SMatrix<f64, N, N>,
    /// D_{k+1}.
    pub cross: SMatrix<f64, N, N>,
}

/// The additive-noise UKF state: the estimate x with covariance P, the sigma weights, the
/// measurement noise Rm and counters of projections and covariance repairs.
#[derive(Debug, Clone)]
pub struct Ukf<const N: usize, const M: usize> {
    /// State estimate.
    pub x: SVector<f64, N>,
    /// Its covariance P.
    pub p: SMatrix<f64, N, N>,
    /// Sigma-point weights.
    pub weights: SigmaWeights,
    /// Measurement noise covariance Rm.
    pub rm: SMatrix<f64, M, M>,
    /// How many sigma points and means were projected onto the physical domain.
    pub projections: u64,
    /// How many times a covariance was repaired.
    pub repairs: u64,
    /// The last P factored and its lower Cholesky factor: a posterior's factor (made to check
    /// it) is the one the next prediction draws its sigma points from, and a prediction's the
    /// one the next update draws from. Keyed by P itself, so that a P set from outside (a new
    /// start) is never given a stale factor.
    factored: Option<(SMatrix<f64, N, N>, SMatrix<f64, N, N>)>,
}

/// c + W Σ_i wrap?(X_i − c) over the ±i columns, the weighted mean written relative to the
/// centre point: equal to Σ W X when ΣW = 1, free of cancellation for small α, and circular for
/// angle rows.
fn mean_about_center<const D: usize, const N: usize>(
    w: &SigmaWeights,
    center: &SVector<f64, D>,
    plus: &SMatrix<f64, D, N>,
    minus: &SMatrix<f64, D, N>,
    is_angle: impl Fn(usize) -> bool,
) -> SVector<f64, D> {
    SVector::from_fn(|r, _| {
        let c = center[r];
        let mut sum = 0.0;
        for i in 0..N {
            let (dp, dm) = (plus[(r, i)] - c, minus[(r, i)] - c);
            sum += if is_angle(r) {
                wrap_angle(dp) + wrap_angle(dm)
            } else {
                dp + dm
            };
        }
        let mean = c + w.wi * sum;
        if is_angle(r) { wrap_angle(mean) } else { mean }
    })
}

/// Deviations X − mean of the centre and of the ±i columns, angle rows wrapped.
#[allow(clippy::type_complexity)]
fn deviations<const D: usize, const N: usize>(
    mean: &SVector<f64, D>,
    center: &SVector<f64, D>,
    plus: &SMatrix<f64, D, N>,
    minus: &SMatrix<f64, D, N>,
    is_angle: impl Fn(usize) -> bool,
) -> (SVector<f64, D>, SMatrix<f64, D, N>, SMatrix<f64, D, N>) {
    let wrap = |r: usize, v: f64| if is_angle(r) { wrap_angle(v) } else { v };
    let d0 = SVector::from_fn(|r, _| wrap(r, center[r] - mean[r]));
    let dp = SMatrix::from_fn(|r, i| wrap(r, plus[(r, i)] - mean[r]));
    let dm = SMatrix::from_fn(|r, i| wrap(r, minus[(r, i)] - mean[r]));
    (d0, dp, dm)
}

/// Σ Wc d dᵀ over the sigma points.
fn weighted_covariance<const D: usize, const N: usize>(
    w: &SigmaWeights,
    d0: &SVector<f64, D>,
    dp: &SMatrix<f64, D, N>,
    dm: &SMatrix<f64, D, N>,
) -> SMatrix<f64, D, D> {
    d0 * d0.transpose() * w.wc0 + (dp * dp.transpose() + dm * dm.transpose()) * w.wi
}

fn symmetrize<const N: usize>(p: &mut SMatrix<f64, N, N>) {
    *p = (*p + p.transpose()) * 0.5;
}

/// Bitwise equality (a signed zero is not the other zero), so that a cached factor is exactly
/// the one that would be computed.
fn same_bits<const N: usize>(a: &SMatrix<f64, N, N>, b: &SMatrix<f64, N, N>) -> bool {
    // Slices, not nalgebra's strided iterator: a plain loop the compiler keeps tight.
    a.as_slice()
        .iter()
        .zip(b.as_slice())
        .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// The lower Cholesky factor L of a symmetric positive definite P (its lower triangle read), or
/// `None` when a pivot is not positive. The same operations in the same order as nalgebra's
/// `P.cholesky().l()` (column j less l_jk times column k for k < j, then the square root of the
/// pivot and a division by it), so the same matrix to the bit; plain loops over a fixed N, which
/// the compiler unrolls.
pub fn cholesky_lower<const N: usize>(p: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let mut l = *p;
    for j in 0..N {
        for k in 0..j {
            let factor = l[(j, k)];
            for i in j..N {
                l[(i, j)] -= factor * l[(i, k)];
            }
        }
        let pivot = l[(j, j)];
        if pivot.is_nan() || pivot <= 0.0 {
            return None;
        }
        let root = pivot.sqrt();
        l[(j, j)] = root;
        for i in j + 1..N {
            l[(i, j)] /= root;
        }
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
    }
    Some(l)
}

fn all_finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.as_slice().iter().all(|v| v.is_finite())
}

impl<const N: usize, const M: usize> Ukf<N, M> {
    /// A filter starting at x₀ with covariance P₀.
    pub fn new(
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        weights: SigmaWeights,
        rm: SMatrix<f64, M, M>,
    ) -> Self {
        Self {
            x: x0,
            p: p0,
            weights,
            rm,
            projections: 0,
            repairs: 0,
            factored: None,
        }
    }

    /// The lower Cholesky factor of P. A P that is not positive definite is symmetrised, its
    /// variances negative by rounding set to zero, and given growing diagonal jitter, each entry scaled by its
    /// own variance (10⁻¹² to 10⁻¹ of |P_ii|, at least 10⁻⁶ of the mean variance), so that states
    /// of mixed units (var a ≈ 10⁻⁸ m² beside var θ ≈ 10⁻² rad²) are each repaired at their own
    /// scale; the repaired P replaces it.
    fn factor(&mut self, which: &'static str) -> Result<SMatrix<f64, N, N>, FilterError> {
        if let Some((p, l)) = &self.factored
            && same_bits(p, &self.p)
        {
            return Ok(*l);
        }
        let l = self.factor_afresh(which)?;
        self.factored = Some((self.p, l));
        Ok(l)
    }

    /// The lower Cholesky factor of the current P, if this filter has made it already (after an
    /// update, that of the posterior): the same matrix as `p.cholesky().l()`, for free.
    pub fn cached_factor(&self) -> Option<SMatrix<f64, N, N>> {
        self.factored
            .as_ref()
            .filter(|(p, _)| same_bits(p, &self.p))
            .map(|(_, l)| *l)
    }

    fn factor_afresh(&mut self, which: &'static str) -> Result<SMatrix<f64, N, N>, FilterError> {
        if !all_finite(&self.p) {
            return Err(FilterError::CovarianceNotFinite(which));
        }
        if let Some(l) = cholesky_lower(&self.p) {
            return Ok(l);
        }
        let mut symmetric = self.p;
        symmetrize(&mut symmetric);
        let mean_scale = (symmetric.trace() / N as f64).abs().max(f64::MIN_POSITIVE);
        // Each diagonal entry's own scale, floored at 10⁻⁶ of the mean so that a variance
        // rounded to zero or below still gets jitter. A variance negative by rounding (no more
        // than 10⁻⁶ of the mean) starts from zero; a larger negative one is no rounding error
        // and is left to fail.
        let floor = 1e-6 * mean_scale;
        let scales = SVector::<f64, N>::from_fn(|i, _| symmetric[(i, i)].abs().max(floor));
        for i in 0..N {
            if symmetric[(i, i)] < 0.0 && -symmetric[(i, i)] <= floor {
                symmetric[(i, i)] = 0.0;
            }
        }
        let mut jitter = 1e-12;
        for _ in 0..12 {
            let mut trial = symmetric;
            for i in 0..N {
                trial[(i, i)] += jitter * scales[i];
            }
            if let Some(l) = cholesky_lower(&trial) {
                self.p = trial;
                self.repairs += 1;
                return Ok(l);
            }
            jitter *= 10.0;
        }
        Err(FilterError::NotPositiveDefinite(which))
    }

    fn projected<S: System<N, M>>(&mut self, system: &S, x: &SVector<f64, N>) -> SVector<f64, N> {
        let mut copy = *x;
        if system.project(&mut copy) {
            self.projections += 1;
        }
        copy
    }

    /// Draws sigma points from (x, P) and evaluates Z_i = h(proj(χ_i)), all projected first and
    /// then handed to [`System::observe_sigma`] together.
    #[allow(clippy::type_complexity)]
    fn observe_sigma<S: System<N, M>>(
        &mut self,
        system: &S,
        which: &'static str,
    ) -> Result<
        (
            SigmaPoints<N>,
            SVector<f64, M>,
            SMatrix<f64, M, N>,
            SMatrix<f64, M, N>,
        ),
        FilterError,
    > {
        let l = self.factor(which)?;
        let sigma = SigmaPoints::new(&self.x, &l, &self.weights);
        let center = self.projected(system, &sigma.center);
        let (mut plus, mut minus) = (sigma.plus, sigma.minus);
        for i in 0..N {
            let p = self.projected(system, &plus.column(i).into_owned());
            plus.set_column(i, &p);
            let m = self.projected(system, &minus.column(i).into_owned());
            minus.set_column(i, &m);
        }
        let (z0, zp, zm) = system
            .observe_sigma(&center, &plus, &minus)
            .filter(|(z0, zp, zm)| all_finite(z0) && all_finite(zp) && all_finite(zm))
            .ok_or(FilterError::MeasurementUndefined)?;
        Ok((sigma, z0, zp, zm))
    }

    /// With a negative centre weight (small α), the unscented transform is not a convex
    /// combination: per-point projection of a sigma set that straddles the domain boundary breaks
    /// its symmetry, and the weights (about −1/α² for the centre) amplify that without bound.
    /// There the mean is moved inside, by the largest displacement the projection would give a
    /// sigma point, until none of its sigma points needs projecting (each move counted as a
    /// projection). With non-negative weights nothing changes.
    fn keep_sigma_points_inside<S: System<N, M>>(&mut self, system: &S) {
        if self.weights.wm0 >= 0.0 {
            return;
        }
        let Some(cholesky) = self.p.cholesky() else {
            return;
        };
        let offsets = cholesky.l() * self.weights.gamma;
        for _ in 0..8 {
            let mut shift = SVector::<f64, N>::zeros();
            for i in 0..N {
                for sign in [1.0, -1.0] {
                    let point = self.x + offsets.column(i) * sign;
                    let mut projected = point;
                    if system.project(&mut projected) {
                        for (s, d) in shift.iter_mut().zip((projected - point).iter()) {
                            if d.abs() > s.abs() {
                                *s = *d;
                            }
                        }
                    }
                }
            }
            if shift.iter().all(|s| *s == 0.0) {
                return;
            }
            self.x += shift;
            system.project(&mut self.x);
            self.projections += 1;
        }
    }

    /// The unscented measurement prediction at the current estimate: the sigma points, ẑ,
    /// S = Σ Wc (Z − ẑ)(Z − ẑ)ᵀ + Rm and the deviations Z_{±i} − ẑ.
    #[allow(clippy::type_complexity)]
    fn measurement_prediction<S: System<N, M>>(
        &mut self,
        system: &S,
    ) -> Result<
        (
            SigmaPoints<N>,
            SVector<f64, M>,
            SMatrix<f64, M, M>,
            SMatrix<f64, M, N>,
            SMatrix<f64, M, N>,
        ),
        FilterError,
    > {
        let (sigma, z0, zp, zm) = self.observe_sigma(system, "predicted")?;
        let w = self.weights;
        let zhat = mean_about_center(&w, &z0, &zp, &zm, |_| false);
        let (d0, dp, dm) = deviations(&zhat, &z0, &zp, &zm, |_| false);
        let s = weighted_covariance(&w, &d0, &dp, &dm) + self.rm;
        Ok((sigma, zhat, s, dp, dm))
    }

    /// ẑ and S at the current (predicted) estimate, without a measurement: a missing row.
    pub fn predict_measurement<S: System<N, M>>(
        &mut self,
        system: &S,
    ) -> Result<Innovation<M>, FilterError> {
        let (_, zhat, s, _, _) = self.measurement_prediction(system)?;
        Ok(Innovation {
            predicted: zhat,
            covariance: s,
            nis: None,
            log_likelihood: None,
        })
    }

    /// Measurement update with z (SPEC §4): K = C S⁻¹, x = x̄ + K(z − ẑ), P = P̄ − K S Kᵀ, and
    /// the posterior mean projected onto the physical domain.
    pub fn update<S: System<N, M>>(
        &mut self,
        system: &S,
        z: &SVector<f64, M>,
    ) -> Result<Innovation<M>, FilterError> {
        self.update_present(system, z, &[true; M])
    }

    /// Measurement update with the receivers that are `present` only (a channel dropped by its
    /// amplifier is not a dropped row): the missing channels' rows and columns of S become the
    /// identity, their columns of C and their innovations zero, so that K, the posterior and the
    /// NIS are exactly those of the update with the present channels alone. With none present
    /// it only returns the measurement prediction.
    pub fn update_present<S: System<N, M>>(
        &mut self,
        system: &S,
        z: &SVector<f64, M>,
        present: &[bool; M],
    ) -> Result<Innovation<M>, FilterError> {
        let count = present.iter().filter(|p| **p).count();
        if count == 0 {
            return self.predict_measurement(system);
        }
        let (sigma, zhat, s, dp, dm) = self.measurement_prediction(system)?;
        let w = self.weights;
        // C = Σ Wc (χ_i − x̄)(Z_i − ẑ)ᵀ; χ_{±i} − x̄ = ±γL_i and the centre term vanishes.
        let mut c = sigma.offsets * (dp - dm).transpose() * w.wi;
        let mut s_present = s;
        let mut innovation = z - zhat;
        for j in (0..M).filter(|&j| !present[j]) {
            c.column_mut(j).fill(0.0);
            s_present.row_mut(j).fill(0.0);
            s_present.column_mut(j).fill(0.0);
            s_present[(j, j)] = 1.0;
            innovation[j] = 0.0;
        }
        let cholesky = s_present
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite("innovation"))?;
        let gain = cholesky.solve(&c.transpose()).transpose();
        let nis = innovation.dot(&cholesky.solve(&innovation));
        let mut x = self.x + gain * innovation;
        if system.project(&mut x) {
            self.projections += 1;
        }
        // Wrap last: the projection keeps θ's branch, so it may leave (−π, π].
        for i in 0..N {
            if system.is_angle(i) {
                x[i] = wrap_angle(x[i]);
            }
        }
        let mut p = self.p - gain * s_present * gain.transpose();
        symmetrize(&mut p);
        if !all_finite(&x) || !all_finite(&p) || !nis.is_finite() {
            return Err(FilterError::NonFinite("posterior"));
        }
        self.x = x;
        self.p = p;
        self.factor("posterior")?;
        self.keep_sigma_points_inside(system);
        // log det S over the present channels = 2 Σ log L_ii (the identity block adds nothing).
        let log_det: f64 = cholesky.l().diagonal().iter().map(|v| 2.0 * v.ln()).sum();
        let log_likelihood =
            -0.5 * (nis + log_det + count as f64 * (2.0 * std::f64::consts::PI).ln());
        Ok(Innovation {
            predicted: zhat,
            covariance: s,
            nis: Some(nis),
            log_likelihood: Some(log_likelihood),
        })
    }

    /// Time update with control u over Δt (SPEC §4): the sigma points of the posterior go through
    /// f as they are, unprojected (projecting them would collapse the spread of the states that f
    /// leaves unchanged, and bias their means); x̄ = Σ Wm f(χ_i), P̄ = Σ Wc (·)(·)ᵀ + diag(q²) Δt.
    /// The returned [`Prediction`] is exactly the prior the next update starts from: x̄ after the
    /// small-α shift and P̄ after any repair, so the smoother sees what the filter used.
    pub fn predict<S: System<N, M>>(
        &mut self,
        system: &S,
        control: &S::Control,
        dt: f64,
        process_sd: &SVector<f64, N>,
    ) -> Result<Prediction<N>, FilterError> {
        // D = Σ Wc (χ_i − x)(f(χ_i) − x̄)ᵀ; unchanged by a shift of x̄, since Σ_i ±γL_i = 0.
        let w = self.weights;
        let cross = self.time_update(system, control, dt, process_sd, |offsets, dp, dm| {
            offsets * (dp - dm).transpose() * w.wi
        })?;
        Ok(Prediction {
            x: self.x,
            p: self.p,
            cross,
        })
    }

    /// The time update of [`Ukf::predict`] without the smoother's cross-covariance D: the same
    /// x̄ and P̄, for a filter whose steps no backward pass reads.
    pub fn predict_state<S: System<N, M>>(
        &mut self,
        system: &S,
        control: &S::Control,
        dt: f64,
        process_sd: &SVector<f64, N>,
    ) -> Result<(), FilterError> {
        self.time_update(system, control, dt, process_sd, |_, _, _| ())
    }

    /// x̄ and P̄ (SPEC §4), and what `also` makes of the sigma points' offsets ±γL_i and of the
    /// deviations f(χ_{±i}) − x̄.
    fn time_update<S: System<N, M>, T>(
        &mut self,
        system: &S,
        control: &S::Control,
        dt: f64,
        process_sd: &SVector<f64, N>,
        also: impl FnOnce(&SMatrix<f64, N, N>, &SMatrix<f64, N, N>, &SMatrix<f64, N, N>) -> T,
    ) -> Result<T, FilterError> {
        let l = self.factor("posterior")?;
        let sigma = SigmaPoints::new(&self.x, &l, &self.weights);
        let (x0, xp, xm) =
            system.propagate_sigma(&sigma.center, &sigma.plus, &sigma.minus, control, dt);
        let w = self.weights;
        let angle = |i| system.is_angle(i);
        let x_pred = mean_about_center(&w, &x0, &xp, &xm, angle);
        let (d0, dp, dm) = deviations(&x_pred, &x0, &xp, &xm, angle);
        let mut p_pred = weighted_covariance(&w, &d0, &dp, &dm);
        for i in 0..N {
            p_pred[(i, i)] += process_sd[i] * process_sd[i] * dt;
        }
        symmetrize(&mut p_pred);
        if !all_finite(&x_pred) || !all_finite(&p_pred) {
            return Err(FilterError::NonFinite("prediction"));
        }
        let made = also(&sigma.offsets, &dp, &dm);
        self.x = x_pred;
        self.p = p_pred;
        self.factor("predicted")?;
        self.keep_sigma_points_inside(system);
        Ok(made)
    }
}
