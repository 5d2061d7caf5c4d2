//! The additive-noise unscented Kalman filter of SPEC §4 (Wan & van der Merwe), generic over the
//! state size N and the measurement size M with fixed-size nalgebra types, plus the unscented
//! Rauch–Tung–Striebel smoother (Särkkä 2008). It knows nothing about electrodes: a [`System`]
//! gives it f, h, the physical domain and which states are angles.

pub mod sigma;
pub mod smoother;
pub mod ukf;

pub use sigma::{SigmaPoints, SigmaWeights};
pub use smoother::{SmootherStep, rts_smooth};
pub use ukf::{FilterError, Innovation, Prediction, Ukf, cholesky_lower};

use nalgebra::{SMatrix, SVector};

/// A state-space model for the filter: x_{k+1} = f(x_k, u_k, Δt_k) + w, z_k = h(x_k) + v.
pub trait System<const N: usize, const M: usize> {
    /// The control u_k applied between rows.
    type Control: Copy;

    /// Process model f over Δt.
    fn propagate(&self, x: &SVector<f64, N>, u: &Self::Control, dt: f64) -> SVector<f64, N>;

    /// f at a set of sigma points: the centre and the columns of `plus` and `minus`. The same
    /// numbers as [`System::propagate`] at each point (the default); a system may share work
    /// between points that differ only in some states.
    #[allow(clippy::type_complexity)]
    fn propagate_sigma(
        &self,
        center: &SVector<f64, N>,
        plus: &SMatrix<f64, N, N>,
        minus: &SMatrix<f64, N, N>,
        u: &Self::Control,
        dt: f64,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
        propagate_each(center, plus, minus, |x| self.propagate(x, u, dt))
    }

    /// Measurement model h; `None` where it cannot be evaluated.
    fn observe(&self, x: &SVector<f64, N>) -> Option<SVector<f64, M>>;

    /// h at a set of sigma points: the centre and the columns of `plus` and `minus`; `None` if
    /// h cannot be evaluated at one of them. The same numbers as [`System::observe`] at each
    /// point (the default); a system may share work between points that differ only in some
    /// states.
    #[allow(clippy::type_complexity)]
    fn observe_sigma(
        &self,
        center: &SVector<f64, N>,
        plus: &SMatrix<f64, N, N>,
        minus: &SMatrix<f64, N, N>,
    ) -> Option<(SVector<f64, M>, SMatrix<f64, M, N>, SMatrix<f64, M, N>)> {
        observe_each(center, plus, minus, |x| self.observe(x))
    }

    /// Projects `x` onto the physical domain in place; `true` if it moved.
    fn project(&self, _x: &mut SVector<f64, N>) -> bool {
        false
    }

    /// Whether state component `i` is an angle, whose residuals and means wrap to (−π, π].
    fn is_angle(&self, _i: usize) -> bool {
        false
    }
}

/// `propagate` at the centre and at every column of `plus` and `minus`.
#[allow(clippy::type_complexity)]
pub fn propagate_each<const N: usize>(
    center: &SVector<f64, N>,
    plus: &SMatrix<f64, N, N>,
    minus: &SMatrix<f64, N, N>,
    propagate: impl Fn(&SVector<f64, N>) -> SVector<f64, N>,
) -> (SVector<f64, N>, SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
    let x0 = propagate(center);
    let mut xp = SMatrix::<f64, N, N>::zeros();
    let mut xm = SMatrix::<f64, N, N>::zeros();
    for i in 0..N {
        xp.set_column(i, &propagate(&plus.column(i).into_owned()));
        xm.set_column(i, &propagate(&minus.column(i).into_owned()));
    }
    (x0, xp, xm)
}

/// `observe` at the centre and at every column of `plus` and `minus`; `None` if it fails at one.
#[allow(clippy::type_complexity)]
pub fn observe_each<const N: usize, const M: usize>(
    center: &SVector<f64, N>,
    plus: &SMatrix<f64, N, N>,
    minus: &SMatrix<f64, N, N>,
    observe: impl Fn(&SVector<f64, N>) -> Option<SVector<f64, M>>,
) -> Option<(SVector<f64, M>, SMatrix<f64, M, N>, SMatrix<f64, M, N>)> {
    let z0 = observe(center)?;
    let mut zp = SMatrix::<f64, M, N>::zeros();
    let mut zm = SMatrix::<f64, M, N>::zeros();
    for i in 0..N {
        zp.set_column(i, &observe(&plus.column(i).into_owned())?);
        zm.set_column(i, &observe(&minus.column(i).into_owned())?);
    }
    Some((z0, zp, zm))
}
