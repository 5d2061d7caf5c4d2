//! Scaled sigma points and their weights (Wan & van der Merwe 2000; SPEC §4):
//! λ = α²(n + κ) − n, χ_0 = x, χ_{±i} = x ± (√((n + λ) P))_i with the lower Cholesky factor,
//! Wm_0 = λ/(n + λ), Wc_0 = Wm_0 + 1 − α² + β, W_i = 1/(2(n + λ)).

use nalgebra::{SMatrix, SVector};

/// The weights of the 2n + 1 scaled sigma points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaWeights {
    /// λ = α²(n + κ) − n.
    pub lambda: f64,
    /// Mean weight of χ_0, λ/(n + λ).
    pub wm0: f64,
    /// Covariance weight of χ_0, Wm_0 + 1 − α² + β.
    pub wc0: f64,
    /// Weight of every other point, 1/(2(n + λ)).
    pub wi: f64,
    /// Spread √(n + λ).
    pub gamma: f64,
}

impl SigmaWeights {
    /// Weights for state size `n` and parameters α, β, κ (requires α²(n + κ) > 0).
    pub fn new(n: usize, alpha: f64, beta: f64, kappa: f64) -> Self {
        let n = n as f64;
        let lambda = alpha * alpha * (n + kappa) - n;
        let wm0 = lambda / (n + lambda);
        Self {
            lambda,
            wm0,
            wc0: wm0 + 1.0 - alpha * alpha + beta,
            wi: 0.5 / (n + lambda),
            gamma: (n + lambda).sqrt(),
        }
    }
}

/// The 2N + 1 sigma points as the centre and two N×N matrices whose columns are χ_{+i} and χ_{−i}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaPoints<const N: usize> {
    /// χ_0 = x.
    pub center: SVector<f64, N>,
    /// Column i is χ_{+i} = x + γ L_i.
    pub plus: SMatrix<f64, N, N>,
    /// Column i is χ_{−i} = x − γ L_i.
    pub minus: SMatrix<f64, N, N>,
    /// γ L, the offsets.
    pub offsets: SMatrix<f64, N, N>,
}

impl<const N: usize> SigmaPoints<N> {
    /// Sigma points around `x` from the lower Cholesky factor `l` of P.
    pub fn new(x: &SVector<f64, N>, l: &SMatrix<f64, N, N>, weights: &SigmaWeights) -> Self {
        let offsets = l * weights.gamma;
        let plus = SMatrix::from_fn(|r, i| x[r] + offsets[(r, i)]);
        let minus = SMatrix::from_fn(|r, i| x[r] - offsets[(r, i)]);
        Self {
            center: *x,
            plus,
            minus,
            offsets,
        }
    }
}
