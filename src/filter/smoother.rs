//! The unscented Rauch–Tung–Striebel smoother (Särkkä 2008, "Unscented Rauch–Tung–Striebel
//! smoother", IEEE TAC 53(3)): backward over the filtered record with
//! G_k = D_{k+1} P̄_{k+1}⁻¹, x^s_k = x_k + G_k (x^s_{k+1} − x̄_{k+1}),
//! P^s_k = P_k + G_k (P^s_{k+1} − P̄_{k+1}) G_kᵀ.

use super::System;
use super::ukf::{FilterError, Prediction};
use crate::model::wrap_angle;
use nalgebra::{SMatrix, SVector};

/// One filtered row and the prediction made from it to the next row (none for the last row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmootherStep<const N: usize> {
    /// Posterior x_k.
    pub x: SVector<f64, N>,
    /// Posterior P_k.
    pub p: SMatrix<f64, N, N>,
    /// The prediction to row k + 1.
    pub prediction: Option<Prediction<N>>,
}

/// Smooths the filtered record in place: each step's x and P become x^s_k and P^s_k.
pub fn rts_smooth<const N: usize, const M: usize, S: System<N, M>>(
    system: &S,
    steps: &mut [SmootherStep<N>],
) -> Result<(), FilterError> {
    for k in (0..steps.len().saturating_sub(1)).rev() {
        let next = steps[k + 1];
        let step = &mut steps[k];
        let Some(prediction) = step.prediction else {
            continue;
        };
        let cholesky = prediction
            .p
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite("predicted"))?;
        // G = D P̄⁻¹, i.e. Gᵀ = P̄⁻¹ Dᵀ (P̄ symmetric).
        let gain = cholesky.solve(&prediction.cross.transpose()).transpose();
        let mut difference = next.x - prediction.x;
        for i in 0..N {
            if system.is_angle(i) {
                difference[i] = wrap_angle(difference[i]);
            }
        }
        let mut x = step.x + gain * difference;
        for i in 0..N {
            if system.is_angle(i) {
                x[i] = wrap_angle(x[i]);
            }
        }
        system.project(&mut x);
        let mut p = step.p + gain * (next.p - prediction.p) * gain.transpose();
        p = (p + p.transpose()) * 0.5;
        if !x.iter().chain(p.iter()).all(|v| v.is_finite()) {
            return Err(FilterError::NonFinite("smoothed estimate"));
        }
        step.x = x;
        step.p = p;
    }
    Ok(())
}
