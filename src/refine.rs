//! The static-world refinement (`--refine`) and the Cramér–Rao bound: a batch maximum-likelihood
//! fit of the world at the first row (the object, and a corner's walls) through the sensor's
//! dead-reckoned poses, by Levenberg–Marquardt on the whitened residuals (z_k − h_k)/σ of every
//! measured row, and the Fisher information Σ J_kᵀ R⁻¹ J_k along the record. Generic over any
//! [`StaticWorld`]; it knows nothing about electrodes.
//!
//! Written here rather than taken from a crate: the normal equations are accumulated row by row
//! into an N×N matrix on the stack, so a fit holds O(N²) memory whatever the record's length,
//! where the kept LM crates (levenberg-marquardt, argmin's) want the whole m·rows × N Jacobian
//! (1.4 GB for 10⁷ rows of a corner) and a different nalgebra version.

use crate::experiment::Experiment;
use crate::model::{Pose, Sphere, wrap_angle};
use crate::world::{Background, StaticWorld};
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use rayon::prelude::*;

/// Most LM iterations (accepted or rejected steps).
pub const MAX_ITERATIONS: usize = 200;

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefineError {
    /// The seed puts the object into an electrode, or a wall through the probe, at some row.
    #[error("the seed is outside the physical domain at row {0}")]
    SeedOutsideDomain(usize),
    /// No row has a measurement.
    #[error("no row has a measurement")]
    NoMeasurements,
    /// The information matrix is singular: the record does not determine every parameter.
    #[error("the Fisher information is singular: the record does not determine every state")]
    Singular,
    /// A step took the sphere's radius beyond the largest one searched (a bounded fit).
    #[error(
        "the fit grew the sphere to {radius} m, beyond the largest radius searched ({largest} m)"
    )]
    BeyondRadius {
        /// The radius the accepted step reached (m).
        radius: f64,
        /// The largest radius searched (m).
        largest: f64,
    },
}

/// The record a fit reads: the sensor's poses, the measurements and 1/σ per receiver. A missing
/// cell is left out of the fit; the row's other receivers stay in.
pub struct Record<'a, const M: usize> {
    /// Pose of the sensor at each row, relative to the first row.
    pub poses: &'a [Pose],
    /// The experiment (its currents; rows without a measurement are left out).
    pub experiment: &'a Experiment,
    /// 1/σ per receiver.
    pub inv_sd: SVector<f64, M>,
    /// The rows to fit, if not all of them.
    pub rows: Option<&'a [usize]>,
}

impl<const M: usize> Record<'_, M> {
    /// The rows with any current: (k, z with zeros in its missing cells, 1/σ with zeros there).
    fn measured(&self) -> impl Iterator<Item = (usize, SVector<f64, M>, SVector<f64, M>)> + '_ {
        let all = self.rows.is_none().then_some(0..self.poses.len());
        let listed = self.rows.map(|rows| rows.iter().copied());
        all.into_iter()
            .flatten()
            .chain(listed.into_iter().flatten())
            .filter_map(|k| {
                self.experiment.present::<M>(k).map(|(z, mask)| {
                    let weights =
                        SVector::<f64, M>::from_fn(
                            |j, _| if mask[j] { self.inv_sd[j] } else { 0.0 },
                        );
                    (k, z, weights)
                })
            })
    }
}

/// A converged (or stopped) fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit<const N: usize> {
    /// The world at the first row.
    pub x0: SVector<f64, N>,
    /// Its covariance, the inverse Fisher information at x0.
    pub covariance: SMatrix<f64, N, N>,
    /// LM iterations made (accepted and rejected steps).
    pub iterations: usize,
    /// Whether the step criterion was met before [`MAX_ITERATIONS`].
    pub converged: bool,
    /// Σ_k |(z_k − h_k)/σ|² at x0.
    pub cost: f64,
    /// Rows with a measurement.
    pub rows: usize,
}

/// Finite-difference step for state i: 10⁻⁵ rad for angles, 10⁻⁵ max(|x_i|, 1 cm) otherwise.
fn step<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x: &SVector<f64, N>,
    i: usize,
) -> f64 {
    if system.is_angle(i) {
        1e-5
    } else {
        1e-5 * x[i].abs().max(1e-2)
    }
}

/// h at the state transported to `pose`, if that state is physical ([`StaticWorld::admissible`]),
/// with the background of h there ([`StaticWorld::background`]) and the state itself.
fn predicted_with_background<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x0: &SVector<f64, N>,
    pose: &Pose,
) -> Option<(SVector<f64, M>, Background<M>, SVector<f64, N>)> {
    let x = system.transport(x0, pose);
    if !system.admissible(&x) {
        return None;
    }
    let background = system.background(&x);
    Some((system.observe_beside(&background, &x)?, background, x))
}

/// Σ_k |(z_k − h_k)/σ|² of the static world `x0` over the record's measured rows, and the
/// number of measured cells it sums; `None` when x0 leaves the physical domain at some row.
pub fn residual_cost<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    x0: &SVector<f64, N>,
) -> Option<(f64, usize)> {
    let measured: Vec<Row<M>> = record.measured().collect();
    let cells = measured
        .iter()
        .map(|(_, _, weights)| weights.iter().filter(|w| **w != 0.0).count())
        .sum();
    cost(system, record, &measured, x0).ok().map(|c| (c, cells))
}

/// What the central differences of h at x0 share between rows: each state's step, and the
/// object's centre in the first row's frame at x0 and at x0 ± the steps of d and θ.
struct Steps<const N: usize> {
    step: [f64; N],
    center: Vector2<f64>,
    /// ± along d, then ± along θ.
    moved: [Vector2<f64>; 4],
}

impl<const N: usize> Steps<N> {
    fn of<const M: usize, S: StaticWorld<N, M>>(system: &S, x0: &SVector<f64, N>) -> Self {
        let o = system.object_offset();
        let step = std::array::from_fn(|i| step(system, x0, i));
        let moved_by = |i: usize, sign: f64| {
            let mut x = *x0;
            x[i] += sign * step[i];
            system.center(&x)
        };
        Self {
            step,
            center: system.center(x0),
            moved: [
                moved_by(o, 1.0),
                moved_by(o, -1.0),
                moved_by(o + 1, 1.0),
                moved_by(o + 1, -1.0),
            ],
        }
    }
}

/// How a fit's Jacobian is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Differences {
    /// Central differences: two evaluations of h a state, an error of the order of the step
    /// squared. The refinement's, whose Fisher information is the fit's covariance and the
    /// Cramér–Rao bound.
    Central,
    /// Forward differences from h at the state, which the residual needs anyway: one
    /// evaluation a state, a relative error of the order of the step over the object's
    /// distance (10⁻⁶ to 10⁻⁵). For fits that the Jacobian only steers: the bank's fits of its
    /// grid cells, whose covariance only sets a start's σ (three times over; on the sphere
    /// fixture's record, 8 iterations end within 0.005 σ of the central fit's, their variances
    /// within 3.2 × 10⁻⁴, `tests/refine.rs`). Such a fit keeps each row's h, background and
    /// state at a trial step (152 bytes a row for a corner with three receivers), so that a kept
    /// step's Jacobian starts from them: meant for fits over a few hundred rows.
    Forward,
}

/// ∂h(transport(x0, pose))/∂x0 by central differences, or by forward differences from `center`
/// (h there) when it is given, rows whitened by 1/σ, given the steps of
/// x0, the state `x` = transport(x0, pose) and the background of h there. The object is moved as a sphere in x's sensor frame (its centres at the first row
/// mapped through the pose), beside that background; the other states (the walls) are moved
/// through [`StaticWorld::transport`] with the object left where it is.
#[allow(clippy::too_many_arguments)]
fn jacobian_beside<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x0: &SVector<f64, N>,
    steps: &Steps<N>,
    pose: &Pose,
    x: &SVector<f64, N>,
    inv_sd: &SVector<f64, M>,
    background: &Background<M>,
    center: Option<&SVector<f64, M>>,
) -> Option<SMatrix<f64, M, N>> {
    let o = system.object_offset();
    let to_sensor = crate::model::trig::rotation(-pose.heading);
    let sphere_at = |center: &Vector2<f64>, radius: f64| Sphere {
        center: to_sensor * (center - pose.position),
        radius,
    };
    let a = x0[o + 2];
    let sphere = sphere_at(&steps.center, a);
    // The other states' columns move the walls around the same sphere: its terms are made once.
    let foreground = system.foreground(x, &sphere);
    let mut j = SMatrix::<f64, M, N>::zeros();
    for i in 0..N {
        let h = steps.step[i];
        // h at x0 moved by `sign` steps along state i.
        let moved = |sign: f64| -> Option<SVector<f64, M>> {
            if i == o || i == o + 1 {
                let k = 2 * (i - o) + usize::from(sign < 0.0);
                system.observe_sphere_beside(background, x, &sphere_at(&steps.moved[k], a))
            } else if i == o + 2 {
                let mut moved = sphere;
                moved.radius += sign * h;
                system.observe_sphere_beside(background, x, &moved)
            } else {
                let mut shifted = *x0;
                shifted[i] += sign * h;
                // The contrast belongs to the object (the background stays); the walls do not.
                if system.contrast_index() == Some(i) {
                    let mut xs = *x;
                    xs[i] = shifted[i];
                    system.observe_sphere_beside(background, &xs, &sphere)
                } else {
                    let xs = system.transport_others(&shifted, x, pose);
                    system.observe_amid(&foreground, &xs, &sphere)
                }
            }
        };
        let column = match center {
            // An angle steps away from zero, so that the Jacobian of a mirror image (θ → −θ)
            // is the mirror of the Jacobian, as with central differences: on an axial probe the
            // fits from mirror images stay mirror images.
            Some(zc) => {
                let sign = if system.is_angle(i) && x0[i] < 0.0 {
                    -1.0
                } else {
                    1.0
                };
                (moved(sign)? - zc).component_mul(inv_sd) / (sign * h)
            }
            None => (moved(1.0)? - moved(-1.0)?).component_mul(inv_sd) / (2.0 * h),
        };
        j.set_column(i, &column);
    }
    Some(j)
}

/// Σ |r_k|² at x0; `Err(row)` if the world leaves the domain at that row.
/// A measured row of a fit: its index, z (zeros in missing cells) and 1/σ (zeros there): 56
/// bytes a row for three receivers, all a fit keeps per row beside its pose (24 bytes).
type Row<const M: usize> = (usize, SVector<f64, M>, SVector<f64, M>);

/// Rows per chunk of the parallel sums; the chunks' partial sums are added in order, so a fit
/// gives the same numbers whatever the number of threads.
const CHUNK: usize = 256;

fn cost<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    rows: &[Row<M>],
    x0: &SVector<f64, N>,
) -> Result<f64, usize> {
    cost_and_bases(system, record, rows, x0, false).map(|(total, _)| total)
}

/// What a row's forward-difference Jacobian at a world starts from: h there, its background
/// ([`StaticWorld::background`]) and the state there ([`predicted_with_background`]).
type Base<const N: usize, const M: usize> = (SVector<f64, M>, Background<M>, SVector<f64, N>);

/// [`cost`], and with `keep` each row's [`Base`] in row order: the fit that keeps the world
/// hands them to [`normal_equations`], which then evaluates h there no more (the same numbers).
fn cost_and_bases<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    rows: &[Row<M>],
    x0: &SVector<f64, N>,
    keep: bool,
) -> Result<(f64, Vec<Base<N, M>>), usize> {
    type Part<const N: usize, const M: usize> = Result<(f64, Vec<Base<N, M>>), usize>;
    let partial: Vec<Part<N, M>> = rows
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut total = 0.0;
            let mut bases = Vec::with_capacity(if keep { chunk.len() } else { 0 });
            for (k, z, weights) in chunk {
                let base = predicted_with_background(system, x0, &record.poses[*k]).ok_or(*k)?;
                total += (z - base.0).component_mul(weights).norm_squared();
                if keep {
                    bases.push(base);
                }
            }
            Ok((total, bases))
        })
        .collect();
    // The chunks' totals added in order, as a sum of the chunks' results would add them.
    let mut totals = Vec::with_capacity(partial.len());
    let mut bases = Vec::with_capacity(if keep { rows.len() } else { 0 });
    for part in partial {
        let (total, chunk_bases) = part?;
        totals.push(total);
        bases.extend(chunk_bases);
    }
    Ok((totals.into_iter().sum(), bases))
}

/// The normal equations at x0: A = Σ JᵀJ (the Fisher information), g = Σ Jᵀr and Σ |r|², the
/// Jacobian made by `differences`. `bases`, when given, are each row's [`Base`] at x0 (from
/// [`cost_and_bases`] at the same x0), so that h is not evaluated there again.
#[allow(clippy::type_complexity)]
fn normal_equations<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    rows: &[Row<M>],
    x0: &SVector<f64, N>,
    differences: Differences,
    bases: Option<&[Base<N, M>]>,
) -> Result<(SMatrix<f64, N, N>, SVector<f64, N>, f64, usize), usize> {
    type Sums<const N: usize> = (SMatrix<f64, N, N>, SVector<f64, N>, f64);
    let steps = Steps::of(system, x0);
    let partial: Vec<Result<Sums<N>, usize>> = rows
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            let mut a = SMatrix::<f64, N, N>::zeros();
            let mut g = SVector::<f64, N>::zeros();
            let mut total = 0.0;
            for (i, (k, z, weights)) in chunk.iter().enumerate() {
                let pose = &record.poses[*k];
                let (zc, background, x) = match bases {
                    Some(bases) => bases[c * CHUNK + i],
                    None => predicted_with_background(system, x0, pose).ok_or(*k)?,
                };
                let r = (z - zc).component_mul(weights);
                let center = (differences == Differences::Forward).then_some(&zc);
                let j = jacobian_beside(system, x0, &steps, pose, &x, weights, &background, center)
                    .ok_or(*k)?;
                a += j.transpose() * j;
                g += j.transpose() * r;
                total += r.norm_squared();
            }
            Ok((a, g, total))
        })
        .collect();
    let mut sums = (
        SMatrix::<f64, N, N>::zeros(),
        SVector::<f64, N>::zeros(),
        0.0,
    );
    for part in partial {
        let (a, g, total) = part?;
        sums.0 += a;
        sums.1 += g;
        sums.2 += total;
    }
    Ok((sums.0, sums.1, sums.2, rows.len()))
}

/// The Fisher information Σ J_kᵀ R⁻¹ J_k of the world x0 over the record's measured rows.
pub fn fisher_information<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    x0: &SVector<f64, N>,
) -> Result<SMatrix<f64, N, N>, RefineError> {
    let mut a = SMatrix::<f64, N, N>::zeros();
    let mut rows = 0;
    let steps = Steps::of(system, x0);
    for (k, _, weights) in record.measured() {
        let pose = &record.poses[k];
        let x = system.transport(x0, pose);
        let background = system.background(&x);
        let j = jacobian_beside(system, x0, &steps, pose, &x, &weights, &background, None)
            .ok_or(RefineError::SeedOutsideDomain(k))?;
        a += j.transpose() * j;
        rows += 1;
    }
    if rows == 0 {
        return Err(RefineError::NoMeasurements);
    }
    Ok(a)
}

/// A⁻¹ for a symmetric positive definite A, through the Jacobi-scaled D^-½ A D^-½ (D = diag A)
/// so that parameters of different units (a wall far off beside a near sphere) do not lose the
/// factorisation to rounding.
fn inverse<const N: usize>(a: &SMatrix<f64, N, N>) -> Result<SMatrix<f64, N, N>, RefineError> {
    let scale = SVector::<f64, N>::from_fn(|i, _| {
        let v = a[(i, i)];
        if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }
    });
    if scale.iter().any(|s| *s == 0.0 || !s.is_finite()) {
        return Err(RefineError::Singular);
    }
    let scaled = SMatrix::<f64, N, N>::from_fn(|i, j| a[(i, j)] * scale[i] * scale[j]);
    let scaled_inverse = scaled.cholesky().ok_or(RefineError::Singular)?.inverse();
    let inverse =
        SMatrix::<f64, N, N>::from_fn(|i, j| scaled_inverse[(i, j)] * scale[i] * scale[j]);
    if inverse.iter().all(|v| v.is_finite()) {
        Ok(inverse)
    } else {
        Err(RefineError::Singular)
    }
}

/// Levenberg–Marquardt from `seed` (the world at the first row), with Marquardt's scaling
/// diag(A) and Nielsen's damping update. A seed whose object would touch the probe at some row
/// has its radius shrunk (by 0.8, up to 12 times) until it clears every row. A trial step that takes the world outside the physical
/// domain at any row is rejected like one that raises the cost. Stops when a step moves no
/// parameter by more than 10⁻¹⁰ of its scale (max(|x_i|, 1 mm), or 1 rad).
pub fn fit<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    seed: &SVector<f64, N>,
) -> Result<Fit<N>, RefineError> {
    fit_within(system, record, seed, MAX_ITERATIONS)
}

/// [`fit`] with at most `max_iterations` LM iterations.
pub fn fit_within<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    seed: &SVector<f64, N>,
    max_iterations: usize,
) -> Result<Fit<N>, RefineError> {
    fit_bounded(
        system,
        record,
        seed,
        max_iterations,
        f64::INFINITY,
        Differences::Central,
    )
}

/// [`fit_within`], given up ([`RefineError::BeyondRadius`]) as soon as an accepted step takes
/// the sphere's radius beyond `largest_radius`, or when the fit ends there (a seed beyond it
/// that no step brought back), its Jacobian made by `differences`: the bank's fits of its grid
/// cells, which keep only fits within the radii they search. Until then, with central
/// differences, it takes the same steps as [`fit_within`].
pub fn fit_bounded<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    seed: &SVector<f64, N>,
    max_iterations: usize,
    largest_radius: f64,
    differences: Differences,
) -> Result<Fit<N>, RefineError> {
    let measured: Vec<Row<M>> = record.measured().collect();
    let mut x = *seed;
    // A seed whose object touches the probe at some row (a filter's estimate a little too
    // large, or too close, for a near pass) is shrunk until it clears every row.
    let radius = system.object_offset() + 2;
    let mut shrink = 0;
    let (mut a, mut g, mut current, rows) = loop {
        match normal_equations(system, record, &measured, &x, differences, None) {
            Ok(equations) => break equations,
            Err(row) if shrink >= 12 => return Err(RefineError::SeedOutsideDomain(row)),
            Err(_) => {
                x[radius] *= 0.8;
                shrink += 1;
            }
        }
    };
    if rows == 0 {
        return Err(RefineError::NoMeasurements);
    }
    let beyond = |x: &SVector<f64, N>| {
        (x[radius] > largest_radius).then_some(RefineError::BeyondRadius {
            radius: x[radius],
            largest: largest_radius,
        })
    };
    let mut lambda = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < max_iterations {
        iterations += 1;
        let scaling = SVector::<f64, N>::from_fn(|i, _| a[(i, i)].max(1e-300));
        let mut damped = a;
        for i in 0..N {
            damped[(i, i)] += lambda * scaling[i];
        }
        let Some(cholesky) = damped.cholesky() else {
            lambda *= nu;
            nu *= 2.0;
            continue;
        };
        let delta = cholesky.solve(&g);
        let mut trial = x + delta;
        for i in 0..N {
            if system.is_angle(i) {
                trial[i] = wrap_angle(trial[i]);
            }
        }
        // The reduction of Σ|r|² that the damped linear model predicts: δᵀ(λ D δ + g).
        let predicted_reduction = delta.dot(&(delta.component_mul(&scaling) * lambda + g));
        let small = (0..N).all(|i| {
            let scale = if system.is_angle(i) {
                1.0
            } else {
                x[i].abs().max(1e-3)
            };
            delta[i].abs() <= 1e-10 * scale
        });
        // A forward-difference Jacobian starts from h at the trial, which its cost evaluates:
        // kept for the normal equations, should the step be taken. (A central one does not;
        // the refinement keeps nothing per row beyond its record.)
        let keep = differences == Differences::Forward;
        let trial_cost = cost_and_bases(system, record, &measured, &trial, keep).ok();
        match trial_cost {
            Some((c, bases)) if c <= current && predicted_reduction > 0.0 => {
                let rho = (current - c) / predicted_reduction;
                x = trial;
                if let Some(e) = beyond(&x) {
                    return Err(e);
                }
                let bases = keep.then_some(bases.as_slice());
                (a, g, current, _) =
                    normal_equations(system, record, &measured, &x, differences, bases)
                        .map_err(RefineError::SeedOutsideDomain)?;
                lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
                if small {
                    converged = true;
                    break;
                }
            }
            _ => {
                if small || predicted_reduction <= 1e-12 * current.max(1.0) {
                    // No step the model trusts can lower the cost further: a minimum to
                    // rounding.
                    converged = true;
                    break;
                }
                lambda *= nu;
                nu *= 2.0;
            }
        }
    }
    if let Some(e) = beyond(&x) {
        return Err(e);
    }
    Ok(Fit {
        x0: x,
        covariance: inverse(&a)?,
        iterations,
        converged,
        cost: current,
        rows,
    })
}

/// ∂transport(x0, pose)/∂x0 by central differences.
pub fn transport_jacobian<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x0: &SVector<f64, N>,
    pose: &Pose,
) -> SMatrix<f64, N, N> {
    let mut t = SMatrix::<f64, N, N>::zeros();
    for i in 0..N {
        let h = step(system, x0, i);
        let (mut plus, mut minus) = (*x0, *x0);
        plus[i] += h;
        minus[i] -= h;
        let (xp, xm) = (
            system.transport(&plus, pose),
            system.transport(&minus, pose),
        );
        let column = SVector::<f64, N>::from_fn(|r, _| {
            let d = xp[r] - xm[r];
            (if system.is_angle(r) { wrap_angle(d) } else { d }) / (2.0 * h)
        });
        t.set_column(i, &column);
    }
    t
}

/// The covariance of the state at `pose` from the covariance of the world at the first row.
pub fn covariance_at<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x0: &SVector<f64, N>,
    covariance: &SMatrix<f64, N, N>,
    pose: &Pose,
) -> SMatrix<f64, N, N> {
    let t = transport_jacobian(system, x0, pose);
    let p = t * covariance * t.transpose();
    (p + p.transpose()) * 0.5
}

/// The first-order covariance (var x, var y, cov xy) of the object centre c = (d cos θ, d sin θ)
/// from the (d, θ) block at `offset` of a state covariance.
pub fn center_covariance<const N: usize>(
    p: &SMatrix<f64, N, N>,
    x: &SVector<f64, N>,
    offset: usize,
) -> [f64; 3] {
    let (d, theta) = (x[offset], x[offset + 1]);
    let (sin, cos) = crate::model::trig::sin_cos(theta);
    let j = Matrix2::new(cos, -d * sin, sin, d * cos);
    let block = p.fixed_view::<2, 2>(offset, offset).into_owned();
    let c = j * block * j.transpose();
    [c[(0, 0)], c[(1, 1)], c[(0, 1)]]
}

/// The object centre's σ (m) from its covariance (var x, var y, cov xy) of
/// [`center_covariance`]: √ of the trace, var x + var y.
pub fn center_sd(covariance: &[f64; 3]) -> f64 {
    (covariance[0] + covariance[1]).max(0.0).sqrt()
}

/// The Cramér–Rao bound on the last row's state of a record, from the Fisher information of the
/// world x0 at the first row.
#[derive(Debug, Clone, PartialEq)]
pub struct CramerRao {
    /// √trace of the last row's object-centre covariance (m).
    pub position: f64,
    /// √ of each last-row state variance, in state order.
    pub states: Vec<f64>,
}

/// The bound at the world x0 (the truth, where it is known).
pub fn cramer_rao<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    record: &Record<'_, M>,
    x0: &SVector<f64, N>,
) -> Result<CramerRao, RefineError> {
    let covariance = inverse(&fisher_information(system, record, x0)?)?;
    let last = record.poses[record.poses.len() - 1];
    let p = covariance_at(system, x0, &covariance, &last);
    let x = system.transport(x0, &last);
    let c = center_covariance(&p, &x, system.object_offset());
    Ok(CramerRao {
        position: center_sd(&c),
        states: p.diagonal().iter().map(|v| v.max(0.0).sqrt()).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::CornerSystem;
    use crate::world::dead_reckon;

    /// The normal equations from the bases a trial's cost kept are those made afresh, to the bit,
    /// over a record of more rows than a chunk (so that the bases of later chunks are found by
    /// their index), and the cost that keeps them is the cost.
    #[test]
    fn the_kept_bases_give_the_normal_equations_made_afresh() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/corner.toml");
        let scenario = crate::scenario::Scenario::load(&path, &[]).unwrap();
        let experiment = crate::pipeline::load_experiment(&scenario, None).unwrap();
        let system = CornerSystem::new(scenario.measurement_model::<3>().unwrap());
        let poses = dead_reckon(&experiment.t, &experiment.v, &experiment.omega);
        let record = Record {
            poses: &poses,
            experiment: &experiment,
            inv_sd: SVector::<f64, 3>::from_fn(|i, _| 1.0 / scenario.filter.measurement_sd[i]),
            rows: None,
        };
        let measured: Vec<Row<3>> = record.measured().collect();
        assert!(measured.len() > 4 * CHUNK, "{} rows", measured.len());
        // The true world, its walls and sphere moved a little (a trial step).
        let truth = scenario.truth.clone().unwrap();
        let mut x0 = SVector::<f64, 6>::from_column_slice(&truth);
        x0 += SVector::<f64, 6>::new(1e-3, -1e-3, 2e-3, 1e-3, -2e-3, -5e-4);
        let (total, bases) = cost_and_bases(&system, &record, &measured, &x0, true).unwrap();
        assert_eq!(bases.len(), measured.len());
        let plain = cost(&system, &record, &measured, &x0).unwrap();
        assert_eq!(total.to_bits(), plain.to_bits());
        let kept = normal_equations(
            &system,
            &record,
            &measured,
            &x0,
            Differences::Forward,
            Some(&bases),
        )
        .unwrap();
        let afresh =
            normal_equations(&system, &record, &measured, &x0, Differences::Forward, None).unwrap();
        let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(kept.0.as_slice()), bits(afresh.0.as_slice()));
        assert_eq!(bits(kept.1.as_slice()), bits(afresh.1.as_slice()));
        assert_eq!(kept.2.to_bits(), afresh.2.to_bits());
        assert_eq!((kept.3, afresh.3), (measured.len(), measured.len()));
        // And the cost the normal equations sum is the trial's.
        assert_eq!(kept.2.to_bits(), total.to_bits());
    }
}
