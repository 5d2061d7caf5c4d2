//! The bank of hypotheses (`[filter] search = "bank"`): several filters from different first
//! estimates, each scored by the whole record's log-likelihood Σ_k log N(z_k; ẑ_k, S_k), so that
//! the result does not depend on the first guess and a mirror image that fits as well is noticed.
//! The starts are the scenario's `initial` (when given), its mirror image about the probe's axis,
//! and the best cells of a static-world grid: every cell of a square grid over the places an
//! object can be seen from the path is scored by the record's whitened residuals through the
//! dead-reckoned motion (one model evaluation per cell on a subsample of rows), with the object's
//! size fitted per cell. The best cells are refined by a static-world fit, and a cell whose fit
//! lies [`SCREEN_NATS`] behind the best fit is screened out before any filter runs. The
//! scenario's `initial` and its mirror image run unless the best fit explains the record to its
//! noise (a χ² test over up to [`GOODNESS_ROWS`] rows, [`explains`]). The filters then run side by side
//! over the record; a hypothesis that falls [`PRUNE_NATS`] behind the best, or that has
//! converged onto a better one, is dropped. In a scene with other states (a corner's walls), the
//! first search ([`first_search`]) is made around their fit without an object: the robust fit
//! where it lies far from the least-squares one (the object has pulled that one off), the
//! least-squares fit otherwise, and around the other fit when no fit of the first search
//! explains the record. When no grid fit explains the record, the caller
//! searches again with the other states (a corner's walls) held where a filter or the scenario
//! puts them ([`Around::Held`]); when a fit of either of those searches explains the record,
//! their fits are screened together, each against the best of both ([`screen_together`]).
//! Generic over any [`StaticWorld`]; it knows nothing about electrodes.

use crate::error::Error;
use crate::experiment::{Experiment, Row, Rows, pass_with_next};
use crate::filter::{FilterError, Ukf};
use crate::model::MAX_RECEIVERS;
use crate::model::{Pose, Sphere, wrap_angle};
use crate::refine::{self, Record};
use crate::scene::domain::MIN_RADIUS;
use crate::world::{Background, PathSummary, StaticWorld, filter_row, pass_with_poses};
use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector2};
use rayon::prelude::*;

/// A hypothesis this far behind the best in log-likelihood (nats), and still losing a tenth of
/// that over the last chunk, is dropped as hopeless: a filter that has diverged. The margin is
/// wide on purpose: early in a record a filter with a tight wrong prior can lead one still
/// converging on the truth by hundreds of nats (its smaller S pays less log det S), and the
/// truth overtakes it only later (measured: 150 nats behind at a quarter of a record, 150
/// ahead at its end).
pub const PRUNE_NATS: f64 = 1000.0;
/// The best and the runner-up cannot be told apart below this log-likelihood difference:
/// ln 20, a likelihood ratio of 20 (the usual "strong evidence" threshold for a Bayes factor).
pub const AMBIGUITY_NATS: f64 = 2.995_732_273_553_991;
/// Hypotheses whose final centres lie within this distance (m) are the same answer.
pub const SAME_PLACE: f64 = 3e-3;
/// Two hypotheses' final centres farther apart than [`SAME_PLACE`] are still the same answer
/// while their difference lies within the 99 % region of its uncertainty:
/// Δcᵀ (Σ_a + Σ_b)⁻¹ Δc ≤ χ²₂(0.99) = −2 ln 0.01, with Σ each centre's posterior covariance.
pub const DISTINCT_CHI2: f64 = 9.210_340_371_976_184;
/// Two running filters whose object centres, sizes and walls agree to this (m) are merged.
const MERGE_DISTANCE: f64 = 1e-3;
/// Whitened perturbation (units of σ) at which a sphere counts as seen; sets the reach.
const SEEN_SIGMA: f64 = 3.0;
/// The grid's budget of model evaluations for a record of `rows` rows and `states` states: as
/// many as one filter over the record makes (2N + 1 a row).
pub fn grid_evaluations(rows: usize, states: usize) -> usize {
    rows * (2 * states + 1)
}

/// Cells refined per start the bank keeps from the grid.
const REFINED_PER_START: usize = 1;
/// LM iterations given to each refined cell.
const CELL_ITERATIONS: usize = 8;
/// Most rows a cell's refinement reads (evenly spread over the scored rows).
const CELL_ROWS: usize = 120;
/// A hypothesis whose static-world fit lies this far (nats, for the whole record) behind the
/// best fit's is not run: the same margin as [`PRUNE_NATS`], which drops a running filter.
pub const SCREEN_NATS: f64 = PRUNE_NATS;
/// Grid fits whose object centres lie within this distance (m) are one hypothesis.
pub const DISTINCT_FITS: f64 = 1e-2;
/// The Cauchy scale of [`Around::FittedRobustly`]: c² is this many times the median of the
/// rows' |r_k|² (c twice the median residual's norm), so that rows near the median weigh about
/// 0.8 and a row an object perturbs ten times more than the median weighs about 0.04.
pub const ROBUST_SCALE: f64 = 4.0;
/// The first search's least-squares and robust fits of the other states without an object
/// ([`Around::Fitted`], [`Around::FittedRobustly`]) lying farther apart than this fraction of the
/// probe's length in some wall say that the object's rows have pulled the least-squares fit:
/// the robust one is then searched first.
pub const PULLED_WALLS: f64 = 0.25;

/// Most steps the fit of the other states without an object tries ([`Grid::fit_without_object`]).
/// On five simulated corners of the README's bank section a fit tried 8 to 17.
pub const WALLS_FIT_TRIALS: usize = 40;
/// The fit of the other states without an object ends when a kept step lowers its cost by less
/// than this fraction of it.
pub const WALLS_FIT_TOLERANCE: f64 = 1e-6;
/// The fit of the other states without an object ends when Marquardt's λ must grow beyond this
/// to find a step that lowers its cost.
pub const WALLS_FIT_MAX_LAMBDA: f64 = 1e6;

/// Most rows (evenly thinned) over which the best grid fit is checked against the noise.
pub const GOODNESS_ROWS: usize = 4096;
/// How far (in standard deviations √(2ν)) a χ² may lie above its ν = cells − N degrees of
/// freedom and still count as noise.
pub const GOODNESS_SIGMAS: f64 = 4.0;

/// A best grid fit whose χ² lies within this many standard deviations of its expectation (but
/// beyond [`GOODNESS_SIGMAS`]) is polished before it is judged.
const POLISH_SIGMAS: f64 = 50.0;
/// Most rows (evenly thinned from the goodness-of-fit rows) the polish fits.
const POLISH_ROWS: usize = 512;
/// LM iterations of the polish.
const POLISH_ITERATIONS: usize = 3;

/// Whether a static world's χ² over `cells` measured cells, with `states` fitted states, is
/// what noise alone leaves: χ² ≤ ν + [`GOODNESS_SIGMAS`] √(2ν), ν = cells − states.
pub fn explains(chi2: f64, cells: usize, states: usize) -> bool {
    let dof = cells.saturating_sub(states) as f64;
    dof > 0.0 && chi2 <= dof + GOODNESS_SIGMAS * (2.0 * dof).sqrt()
}

/// Where a hypothesis started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// The scenario's `filter.initial`.
    Initial,
    /// Its mirror image about the probe's axis (θ → −θ).
    Mirror,
    /// A cell of the static-world grid.
    Grid,
    /// A cell of a second grid search, made around the other states (a corner's walls) held
    /// where the first search's best filter found them or where the scenario's `initial` puts
    /// them (see [`Around::Held`]).
    Regrid,
    /// The static-world fit of the whole record from the best hypothesis (the final filter's
    /// start when the object's contrast is estimated).
    Refined,
}

impl Origin {
    /// Its name in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Initial => "initial",
            Self::Mirror => "mirror",
            Self::Grid => "grid",
            Self::Regrid => "regrid",
            Self::Refined => "refined",
        }
    }
}

impl<const N: usize> Start<N> {
    /// P₀ = diag(sd²).
    pub fn covariance(&self) -> SMatrix<f64, N, N> {
        SMatrix::from_diagonal(&self.sd.component_mul(&self.sd))
    }

    /// A filter's start at a static-world fit: its world at the first row, with three times the
    /// fit's σ (at least 1 mm, or 5 mrad for an angle).
    pub fn from_fit<const M: usize, S: StaticWorld<N, M>>(
        system: &S,
        fit: &refine::Fit<N>,
        origin: Origin,
    ) -> Self {
        let sd = SVector::<f64, N>::from_fn(|i, _| start_sd(system, i, fit.covariance[(i, i)]));
        Self {
            x: fit.x0,
            sd,
            origin,
        }
    }
}

/// The σ a filter starts with from an estimate of variance `variance` of state `i`: three
/// times its σ, at least 1 mm (or 5 mrad for an angle).
pub fn start_sd<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    i: usize,
    variance: f64,
) -> f64 {
    let floor = if system.is_angle(i) { 5e-3 } else { 1e-3 };
    (3.0 * variance.max(0.0).sqrt()).max(floor)
}

/// A first estimate and its standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start<const N: usize> {
    /// x₀.
    pub x: SVector<f64, N>,
    /// √diag P₀.
    pub sd: SVector<f64, N>,
    /// Where it came from.
    pub origin: Origin,
}

/// One filter of the bank, run over the record (or pruned on the way).
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome<const N: usize> {
    /// Its start.
    pub start: Start<N>,
    /// The last posterior (at the row where it stopped, if pruned).
    pub last: SVector<f64, N>,
    /// Its covariance (the start's, for a screened hypothesis).
    pub last_p: SMatrix<f64, N, N>,
    /// Σ log N(z_k; ẑ_k, S_k) over the measured rows it processed.
    pub log_likelihood: f64,
    /// Mean NIS over those rows.
    pub nis_mean: f64,
    /// The row at which it was dropped, if it was, and that row's time (s).
    pub pruned_at: Option<(usize, f64)>,
    /// Why it stopped early, if the filter failed.
    pub failure: Option<String>,
    /// Why its filter was not run, if the static-world screen left it out (it is then also
    /// pruned at the first row, with no row processed).
    pub screened: Option<Screened>,
    /// The posterior at each of the caller's frame rows it reached.
    pub track: Vec<SVector<f64, N>>,
    /// Its filter's every row, when the caller asked the bank to keep them (a short record): the
    /// winner's table is then made from them rather than by running its filter again.
    pub rows: Vec<KeptRow<N>>,
    /// Projections and covariance repairs its filter made.
    pub projections: u64,
    /// Covariance repairs its filter made.
    pub repairs: u64,
}

/// One row of a bank filter, as kept: the posterior, its covariance, the predicted currents
/// (first m entries), the NIS, and the projections made at the row (its update and the
/// following prediction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeptRow<const N: usize> {
    /// x_k.
    pub x: SVector<f64, N>,
    /// P_k.
    pub p: SMatrix<f64, N, N>,
    /// ẑ_k.
    pub predicted: [f64; MAX_RECEIVERS],
    /// The NIS, for a measured row.
    pub nis: Option<f64>,
    /// Projections at the row.
    pub projections: u32,
}

impl<const N: usize> Outcome<N> {
    /// Whether it ran to the end of the record.
    pub fn complete(&self) -> bool {
        self.pruned_at.is_none() && self.failure.is_none()
    }

    /// A hypothesis the screen left out: dropped at the first row (time `t0`), nothing processed.
    pub fn screened_out(start: Start<N>, reason: Screened, t0: f64) -> Self {
        Self {
            start,
            last: start.x,
            last_p: start.covariance(),
            log_likelihood: 0.0,
            nis_mean: 0.0,
            pruned_at: Some((0, t0)),
            failure: None,
            screened: Some(reason),
            track: Vec::new(),
            rows: Vec::new(),
            projections: 0,
            repairs: 0,
        }
    }
}

/// Why the static-world screen left a hypothesis's filter out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Screened {
    /// Its fit lies this many nats (estimated for the whole record) behind the best grid fit's,
    /// more than [`SCREEN_NATS`].
    Behind(f64),
    /// Its fit failed (the seed left the domain, or the record does not determine it), or grew
    /// the sphere beyond the searched radii, where another grid fit succeeded.
    NoFit,
    /// A given start (`initial` or its mirror image) left out because the best grid fit
    /// explains the record to its noise: χ² = Σ|(z − h)/σ|² of that static world over up to
    /// [`GOODNESS_ROWS`] rows of the record, and the `cells` it sums, within
    /// [`GOODNESS_SIGMAS`] standard deviations of its expectation (see [`explains`]).
    Explained {
        /// χ² of the best grid fit.
        chi2: f64,
        /// The measured cells it sums.
        cells: usize,
    },
}

impl Screened {
    /// Its name in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Behind(_) => "behind",
            Self::NoFit => "no fit",
            Self::Explained { .. } => "explained",
        }
    }
}

/// A start the bank chose, and whether the screen lets its filter run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate<const N: usize> {
    /// The filter's start.
    pub start: Start<N>,
    /// `None` when its filter runs; why not otherwise.
    pub screened: Option<Screened>,
    /// For a grid start, its static-world fit's cost as a whole-record log-likelihood deficit
    /// from a perfect fit, ½ Σ|r|² scaled from the fit's rows to the record's measured rows
    /// (nats; `None` when the fit failed); `None` for a given start.
    pub fit_nats: Option<f64>,
}

/// The bank's verdict: its outcomes best first, and whether the record tells the best apart.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict<const N: usize> {
    /// Complete hypotheses by log-likelihood, best first, then the pruned and failed ones.
    pub outcomes: Vec<Outcome<N>>,
    /// Index (in `outcomes`) of the best hypothesis at another place ([`elsewhere`]), if any.
    pub runner_up: Option<usize>,
    /// Whether the best and that runner-up lie within [`AMBIGUITY_NATS`] of each other.
    pub ambiguous: bool,
}

/// A scene's contribution to the grid: how to put an object into a state, and the probe's size.
pub struct Spread {
    /// The probe's length ℓ (m): the largest distance between two electrode surfaces.
    pub probe_length: f64,
    /// The object's smallest and largest radius searched (m).
    pub radius_range: (f64, f64),
}

/// The state `base` with its object at centre `world` (first row's sensor frame) and radius `a`.
fn with_object<const N: usize>(
    base: &SVector<f64, N>,
    offset: usize,
    world: &Vector2<f64>,
    a: f64,
) -> SVector<f64, N> {
    let mut x = *base;
    x[offset] = world.norm();
    x[offset + 1] = world.y.atan2(world.x);
    x[offset + 2] = a;
    x
}

/// The mirror image of a state about the probe's axis: θ → −θ for the object, walls kept.
pub fn mirror<const N: usize>(x: &SVector<f64, N>, offset: usize) -> SVector<f64, N> {
    let mut m = *x;
    m[offset + 1] = wrap_angle(-x[offset + 1]);
    m
}

/// Rows with any current, evenly thinned to at most `most[i]` for each i, each set as an
/// experiment of its own with the sensor's pose at each row: one pass of the record.
fn scored_rows<const K: usize>(
    source: &dyn Rows,
    most: [usize; K],
) -> Result<[(Experiment, Vec<Pose>); K], Error> {
    let measured_rows = source.counts().measured_rows;
    let strides = most.map(|most| measured_rows.div_ceil(most.max(1)).max(1));
    let m = source.receivers();
    let mut sets: [(Experiment, Vec<Pose>); K] = std::array::from_fn(|_| {
        (
            Experiment::empty(source.path(), m, false, Vec::new()),
            Vec::new(),
        )
    });
    let mut measured = 0;
    pass_with_poses(source, &mut |_, row, pose| {
        if row.currents(m).iter().any(|v| v.is_finite()) {
            for ((experiment, poses), stride) in sets.iter_mut().zip(strides) {
                if measured % stride == 0 {
                    experiment.push(row, 0);
                    poses.push(*pose);
                }
            }
            measured += 1;
        }
        Ok(())
    })?;
    Ok(sets)
}

/// The reach of the probe: the largest distance from the sensor's reference point at which a
/// sphere of the largest searched radius still perturbs some receiver by [`SEEN_SIGMA`] σ, over
/// bearings 0 to π (the model is mirror-symmetric only for an axial probe, so both sides count).
fn reach<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    base: &SVector<f64, N>,
    spread: &Spread,
    inv_sd: &SVector<f64, M>,
    baseline: &SVector<f64, M>,
) -> f64 {
    let o = system.object_offset();
    let a = spread.radius_range.1;
    let seen = |world: Vector2<f64>| {
        let x = with_object(base, o, &world, a);
        system
            .observe(&x)
            .is_some_and(|z| (z - baseline).component_mul(inv_sd).amax() >= SEEN_SIGMA)
    };
    // The directions' bisections are independent: they run side by side, and the largest
    // distance seen is the reach whatever the order.
    let directions: Vec<(usize, f64)> = (0..=8).flat_map(|i| [(i, 1.0), (i, -1.0)]).collect();
    directions
        .par_iter()
        .map(|&(i, side)| {
            let bearing = std::f64::consts::PI * i as f64 / 8.0;
            let (sin, cos) = crate::model::trig::sin_cos(bearing);
            let direction = Vector2::new(cos, side * sin);
            // Bisection between a distance that is seen and one that is not.
            let (mut near, mut far) = (spread.probe_length, 64.0 * spread.probe_length);
            if !seen(direction * near) {
                return None;
            }
            if seen(direction * far) {
                return Some(far);
            }
            for _ in 0..30 {
                let mid = (near * far).sqrt();
                if seen(direction * mid) {
                    near = mid;
                } else {
                    far = mid;
                }
            }
            Some(near)
        })
        .flatten()
        .reduce(|| 2.0 * spread.probe_length, f64::max)
}

/// Along a scored row, without the object: the whitened residual r_k, the whitened Jacobian W_k
/// with respect to the other states, the currents, 1/σ (zero for a missing cell), the
/// background of h there (the same for every cell, whose states differ only in the object),
/// the state there and the map of a first-row centre into its sensor frame.
struct RowWithout<const N: usize, const M: usize> {
    r: SVector<f64, M>,
    w: DMatrix<f64>,
    free: SVector<f64, M>,
    weights: SVector<f64, M>,
    background: Background<M>,
    x: SVector<f64, N>,
    pose: Pose,
    to_sensor: nalgebra::Rotation2<f64>,
}

/// h of the record's row with the sensor at `pose` for the state `x0` at the first row; `None`
/// where h cannot be evaluated.
fn row_h<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x0: &SVector<f64, N>,
    pose: &Pose,
) -> Option<SVector<f64, M>> {
    system.observe(&system.transport(x0, pose))
}

/// The whitened residual and the whitened Jacobian, with respect to the states `others`, of the
/// record at row k for the state `x0` at the first row. The Jacobian is made by forward
/// differences from h at x0, which the residual needs anyway: one evaluation of h per state
/// instead of central differences' two. Its relative error, of the order of the step over the
/// walls' distance (10⁻⁶ to 10⁻⁵), only steers the walls' fit, whose cost is exact, and the
/// cells' first-order correction of the walls; on 131 simulated corners it left every final
/// error within 40 mm the same to 1 nm. `h` is h at x0 at that row ([`row_h`], or the same
/// numbers by another way; `None` where it cannot be evaluated), which the caller has made
/// already.
fn residual_and_jacobian<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    x0: &SVector<f64, N>,
    pose: &Pose,
    z: &SVector<f64, M>,
    inv_sd: &SVector<f64, M>,
    others: &[usize],
    h: Option<SVector<f64, M>>,
) -> RowTerms<M> {
    let h = h?;
    let residual = (z - h).component_mul(inv_sd);
    let mut j = DMatrix::<f64>::zeros(M, others.len());
    for (c, &i) in others.iter().enumerate() {
        let step = if system.is_angle(i) {
            1e-6
        } else {
            1e-6 * x0[i].abs().max(1e-2)
        };
        let mut plus = *x0;
        plus[i] += step;
        let zp = row_h(system, &plus, pose)?;
        let column = (zp - h).component_mul(inv_sd) / step;
        for r in 0..M {
            j[(r, c)] = column[r];
        }
    }
    Some((residual, j))
}

/// A row's whitened residual and its Jacobian in the other states ([`residual_and_jacobian`]).
type RowTerms<const M: usize> = Option<(SVector<f64, M>, DMatrix<f64>)>;

/// The cost the fit of the other states without an object lowers ([`Grid::fit_without_object`])
/// at `x`, and the rows it counts: the prior's Σ ((x_i − base_i)/σ_i)² over the other states plus
/// each row's |r_k|² (least squares) or, with a Cauchy scale c², c² ln(1 + |r_k|²/c²) (robust),
/// over the rows whose residual could be computed.
fn walls_cost<const N: usize, const M: usize>(
    x: &SVector<f64, N>,
    base: &SVector<f64, N>,
    base_sd: &SVector<f64, N>,
    others: &[usize],
    residuals: &[Option<SVector<f64, M>>],
    c2: Option<f64>,
) -> (f64, usize) {
    let prior: f64 = others
        .iter()
        .map(|&i| ((x[i] - base[i]) / base_sd[i]).powi(2))
        .sum();
    residuals
        .iter()
        .flatten()
        .fold((prior, 0), |(cost, counted), r| {
            let square = r.norm_squared();
            let row = c2.map_or(square, |c2| c2 * (square / c2).ln_1p());
            (cost + row, counted + 1)
        })
}

/// The bank's starts: the `given` ones (the scenario's initial and its mirror image) and the
/// best cells of a static-world grid, `size` in all, each with the screen's verdict.
///
/// The grid is square, with spacing h = reach / 8, over the points within `reach` of the
/// dead-reckoned path (at most 4,000 cells: h grows until they fit). First, with
/// [`Around::Fitted`], the states other than the object's (a corner's walls) are fitted to the
/// scored rows without an object, from `base` with its σ as a prior, until the fit converges
/// ([`Grid::fit_without_object`]); with [`Around::Held`] they stay at `base`. Each cell is then
/// scored by Σ_k |r_k − s p_k − W_k δw|² + |δw/σ_w|² over at most `rows_scored` rows: r_k is
/// the whitened record minus the model without the object, p_k the whitened perturbation of a
/// reference sphere (radius ℓ/10) at the cell, W_k the Jacobian of the model without the object
/// with respect to the other states, and (s ≥ 0, δw) the least-squares amplitude and correction (the
/// a³ scaling of the dipole: a = a_ref s^⅓, clamped to the searched radii). A cell whose sphere
/// would touch an electrode at a scored row is skipped. Its start has σ_d = 0.6 h,
/// σ_θ = min(0.6 h / d, 0.5), σ_a = clamp(a / 2, 2 mm, 1 cm), and the other states at
/// base + δw with `base_sd`. As many of the best cells as the grid's share of `size`, at least
/// 1.5 cells apart, are then each fitted by a few LM iterations over some of the scored rows;
/// the grid's starts move to their fits, and the [`screen`] ranks the fits by their cost and
/// decides which of them run. The given starts are not screened by fits of their own (a fit from
/// a poor first estimate can stop far from where its filter goes, and on an axial probe the
/// mirror image of the winner ties with it exactly); they run unless the best grid fit explains
/// the record to its noise: its χ² over up to [`GOODNESS_ROWS`] rows (evenly thinned) within
/// [`GOODNESS_SIGMAS`] standard deviations of its degrees of freedom ([`explains`]), after a
/// polish of a few LM iterations over up to 512 of those rows when it lies within 50 of them.
/// All the starts run when no grid can be made. It is [`Grid::new`] then [`starts_on`]; searches
/// around the same `base` can share one grid.
#[allow(clippy::too_many_arguments)]
pub fn starts<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    source: &dyn Rows,
    path: &PathSummary,
    inv_sd: &SVector<f64, M>,
    base: &SVector<f64, N>,
    base_sd: &SVector<f64, N>,
    spread: &Spread,
    given: &[Start<N>],
    size: usize,
    evaluations: usize,
    around: Around,
) -> Starts<N> {
    match Grid::new(system, source, path, inv_sd, base, spread, evaluations) {
        Some(grid) => {
            let far_world = grid.fit_without_object(system, base, base_sd, around);
            starts_on(
                system, &grid, &far_world, inv_sd, base_sd, spread, given, size,
            )
        }
        None => Starts::ungridded(given),
    }
}

/// The state `base` with its object out of sight (1 km ahead, the smallest radius, an
/// insulating reference contrast when the contrast is estimated): the world without an object.
fn without_object<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    base: &SVector<f64, N>,
) -> SVector<f64, N> {
    let mut far = with_object(
        base,
        system.object_offset(),
        &Vector2::new(1e3, 0.0),
        MIN_RADIUS,
    );
    if let Some(c) = system.contrast_index() {
        far[c] = -0.5;
    }
    far
}

/// A grid search's cells and the rows it scores. They depend on the record, the probe and the
/// other states' first estimate (through the reach), not on how a search then fits those
/// states, so the first search's least-squares and robust tries share them.
pub struct Grid<const M: usize> {
    /// The cells' spacing h (m).
    h: f64,
    /// The cells' centres, in the first row's sensor frame.
    cells: Vec<Vector2<f64>>,
    /// The scored rows as an experiment of their own, and the sensor's pose at each.
    experiment: Experiment,
    poses: Vec<Pose>,
    /// The goodness-of-fit rows (up to [`GOODNESS_ROWS`]), and the sensor's pose at each.
    goodness_rows: Experiment,
    goodness_poses: Vec<Pose>,
    /// The scored rows with a measurement: index, currents and 1/σ (zero for a missing cell).
    rows: Vec<(usize, SVector<f64, M>, SVector<f64, M>)>,
    /// The record's rows with any current.
    measured_rows: usize,
}

impl<const M: usize> Grid<M> {
    /// The cells and rows of a grid around `base`'s other states (see [`starts`]); `None` when
    /// no cell can be scored.
    pub fn new<const N: usize, S: StaticWorld<N, M> + Sync>(
        system: &S,
        source: &dyn Rows,
        path: &PathSummary,
        inv_sd: &SVector<f64, M>,
        base: &SVector<f64, N>,
        spread: &Spread,
        evaluations: usize,
    ) -> Option<Self> {
        let far = without_object(system, base);
        let free = system.observe(&far)?;
        let reach = reach(system, &far, spread, inv_sd, &free);

        // The cells: a square grid around the path, kept within reach of it.
        let lo = path.lo - Vector2::repeat(reach);
        let hi = path.hi + Vector2::repeat(reach);
        let near_path = |c: &Vector2<f64>| path.points.iter().any(|p| (c - p).norm() <= reach);
        let mut h = reach / 8.0;
        while ((hi.x - lo.x) / h).ceil() * ((hi.y - lo.y) / h).ceil() > 4000.0 {
            h *= 1.25;
        }
        let (nx, ny) = (
            ((hi.x - lo.x) / h).ceil() as usize,
            ((hi.y - lo.y) / h).ceil() as usize,
        );
        let cells: Vec<Vector2<f64>> = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| (i, j)))
            .map(|(i, j)| lo + Vector2::new((i as f64 + 0.5) * h, (j as f64 + 0.5) * h))
            .filter(|c| near_path(c))
            .collect();
        if cells.is_empty() {
            return None;
        }

        // The rows scored, with their measurements and 1/σ (zero for a missing cell), gathered
        // with their poses into an experiment of their own (k indexes it).
        // The goodness-of-fit rows (see below) are gathered in the same pass.
        let [(experiment, poses), (goodness_rows, goodness_poses)] = scored_rows(
            source,
            [(evaluations / cells.len()).clamp(32, 4096), GOODNESS_ROWS],
        )
        .ok()?;
        let rows = (0..experiment.rows())
            .filter_map(|k| {
                experiment.present::<M>(k).map(|(z, mask)| {
                    let weights =
                        SVector::<f64, M>::from_fn(|j, _| if mask[j] { inv_sd[j] } else { 0.0 });
                    (k, z, weights)
                })
            })
            .collect();
        Some(Self {
            h,
            cells,
            experiment,
            poses,
            goodness_rows,
            goodness_poses,
            rows,
            measured_rows: source.counts().measured_rows,
        })
    }

    /// The state without an object around which a search around `base` scores its cells: the
    /// object far away and the other states (a corner's walls) fitted to the scored rows from
    /// `base`, its σ as a prior ([`Around::Fitted`], or robustly with [`Around::FittedRobustly`]),
    /// or held at `base` ([`Around::Held`]). The fit is Levenberg–Marquardt on the cost of
    /// [`walls_cost`]: a step is kept only where it lowers the cost without losing a row, and the
    /// fit ends when a kept step lowers it by less than [`WALLS_FIT_TOLERANCE`] of itself, when no
    /// step does (λ beyond [`WALLS_FIT_MAX_LAMBDA`]), or after [`WALLS_FIT_TRIALS`] steps tried.
    pub fn fit_without_object<const N: usize, S: StaticWorld<N, M> + Sync>(
        &self,
        system: &S,
        base: &SVector<f64, N>,
        base_sd: &SVector<f64, N>,
        around: Around,
    ) -> WithoutObject<N> {
        let others = other_states(system);
        let k_others = others.len();
        let (rows, poses) = (&self.rows, self.poses.as_slice());
        let prior =
            DVector::<f64>::from_iterator(k_others, others.iter().map(|&i| base_sd[i].powi(-2)));
        let mut far = without_object(system, base);
        // The other states fitted without an object, the prior keeping them near `base`; in a
        // second search (`Around::Held`) they stay at `base`.
        if k_others > 0 && around != Around::Held {
            // Each row's h at a state, on any core, in row order.
            let h_at = |x: &SVector<f64, N>| -> Vec<Option<SVector<f64, M>>> {
                rows.par_iter()
                    .map(|(k, _, _)| row_h(system, x, &poses[*k]))
                    .collect()
            };
            // The whitened residuals of those h, for a trial step's cost.
            let residuals_of = |hs: &[Option<SVector<f64, M>>]| -> Vec<Option<SVector<f64, M>>> {
                rows.iter()
                    .zip(hs)
                    .map(|((_, z, weights), h)| h.map(|h| (z - h).component_mul(weights)))
                    .collect()
            };
            // Each row's whitened residual and Jacobian at a state whose h are `hs`: the
            // Jacobian's forward differences start from them, so that h at a kept trial is not
            // made again.
            let terms_at = |x: &SVector<f64, N>, hs: &[Option<SVector<f64, M>>]| {
                rows.par_iter()
                    .zip(hs)
                    .map(|((k, z, weights), h)| {
                        residual_and_jacobian(system, x, &poses[*k], z, weights, &others, *h)
                    })
                    .collect::<Vec<RowTerms<M>>>()
            };
            // The normal equations at a point and its cost, made again only when a step is kept
            // (a rejected step changes the damping alone).
            let equations_at =
                |far: &SVector<f64, N>,
                 terms: &[RowTerms<M>],
                 residuals: &[Option<SVector<f64, M>>]| {
                    // Robustly: each row weighted by the Cauchy weight 1 / (1 + |r_k|²/c²), with
                    // c² = ROBUST_SCALE × the median |r_k|² at this point, so that the rows an object
                    // perturbs far beyond the rest weigh little (iteratively reweighted least
                    // squares).
                    let c2 = (around == Around::FittedRobustly).then(|| {
                        let mut squares: Vec<f64> = terms
                            .iter()
                            .flatten()
                            .map(|(r, _)| r.norm_squared())
                            .collect();
                        squares.sort_by(f64::total_cmp);
                        let median = squares.get(squares.len() / 2).copied().unwrap_or(1.0);
                        ROBUST_SCALE * median.max(f64::MIN_POSITIVE)
                    });
                    let mut a = DMatrix::<f64>::from_diagonal(&prior);
                    let mut g = DVector::<f64>::from_iterator(
                        k_others,
                        others
                            .iter()
                            .map(|&i| -(far[i] - base[i]) * base_sd[i].powi(-2)),
                    );
                    // (A least-squares row weighs exactly 1: its terms are the unweighted ones, to the bit.)
                    for (r, j) in terms.iter().flatten() {
                        let r = DVector::from_column_slice(r.as_slice());
                        let w = c2.map_or(1.0, |c2| 1.0 / (1.0 + r.norm_squared() / c2));
                        a += j.transpose() * j * w;
                        g += j.transpose() * r * w;
                    }
                    let cost = walls_cost(far, base, base_sd, &others, residuals, c2);
                    (c2, a, g, cost)
                };
            let terms = terms_at(&far, &h_at(&far));
            let residuals: Vec<Option<SVector<f64, M>>> =
                terms.iter().map(|t| t.as_ref().map(|(r, _)| *r)).collect();
            let (mut c2, mut a, mut g, mut now) = equations_at(&far, &terms, &residuals);
            // Marquardt's damping: the diagonal of the normal equations times 1 + λ.
            let mut lambda = 0.0;
            for _ in 0..WALLS_FIT_TRIALS {
                let mut damped = a.clone();
                for c in 0..k_others {
                    damped[(c, c)] *= 1.0 + lambda;
                }
                let Some(delta) = damped.cholesky().map(|c| c.solve(&g)) else {
                    break;
                };
                let mut trial = far;
                for (c, &i) in others.iter().enumerate() {
                    trial[i] += delta[c];
                }
                system.project(&mut trial);
                // The trial's cost needs its residuals only; its Jacobian, from the same h, once
                // it is kept and another step follows.
                let trial_hs = h_at(&trial);
                let trial_residuals = residuals_of(&trial_hs);
                let (then, rows_then) =
                    walls_cost(&trial, base, base_sd, &others, &trial_residuals, c2);
                let (cost_now, rows_now) = now;
                if then < cost_now && rows_then >= rows_now {
                    far = trial;
                    lambda = if lambda > 1e-3 { lambda / 10.0 } else { 0.0 };
                    if cost_now - then <= WALLS_FIT_TOLERANCE * cost_now {
                        break;
                    }
                    (c2, a, g, now) =
                        equations_at(&far, &terms_at(&far, &trial_hs), &trial_residuals);
                } else {
                    lambda = if lambda == 0.0 { 1e-2 } else { lambda * 10.0 };
                    if lambda > WALLS_FIT_MAX_LAMBDA {
                        break;
                    }
                }
            }
        }
        WithoutObject { x: far, around }
    }
}

/// The state without an object around which a search scores its cells, and how its other
/// states were found ([`Grid::fit_without_object`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WithoutObject<const N: usize> {
    /// The state: the object far away, the other states fitted or held.
    pub x: SVector<f64, N>,
    /// How the other states were found.
    pub around: Around,
}

impl<const N: usize> WithoutObject<N> {
    /// How far its other states that are not angles (a corner's walls, in metres) lie from
    /// `other`'s: the largest difference of one state (0 without such states).
    pub fn distance_to<const M: usize, S: StaticWorld<N, M>>(
        &self,
        system: &S,
        other: &Self,
    ) -> f64 {
        other_states(system)
            .into_iter()
            .filter(|&i| !system.is_angle(i))
            .map(|i| (self.x[i] - other.x[i]).abs())
            .fold(0.0, f64::max)
    }

    /// Whether its other states that are not angles lie farther than `tolerance` from `other`'s
    /// in some state ([`WithoutObject::distance_to`]).
    pub fn differs_from<const M: usize, S: StaticWorld<N, M>>(
        &self,
        system: &S,
        other: &Self,
        tolerance: f64,
    ) -> bool {
        self.distance_to(system, other) > tolerance
    }
}

/// [`starts`] on a grid already made around `base`'s other states ([`Grid::new`]), around the
/// world without an object `far_world` ([`Grid::fit_without_object`] on that grid).
#[allow(clippy::too_many_arguments)]
pub fn starts_on<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    grid: &Grid<M>,
    far_world: &WithoutObject<N>,
    inv_sd: &SVector<f64, M>,
    base_sd: &SVector<f64, N>,
    spread: &Spread,
    given: &[Start<N>],
    size: usize,
) -> Starts<N> {
    let count = size.saturating_sub(given.len());
    let o = system.object_offset();
    // With the contrast estimated, cells are scored with an insulating reference (χ = −½); a
    // negative amplitude then means a conductor. The contrast belongs to the object: it is not
    // one of the other states fitted without it.
    let contrast = system.contrast_index();
    let others = other_states(system);
    let k_others = others.len();
    let origin = match far_world.around {
        Around::Fitted | Around::FittedRobustly => Origin::Grid,
        Around::Held => Origin::Regrid,
    };
    let Grid {
        h,
        ref cells,
        experiment: ref scored,
        poses: ref scored_poses,
        ref goodness_rows,
        ref goodness_poses,
        ref rows,
        measured_rows,
    } = *grid;
    let (experiment, poses) = (scored, scored_poses.as_slice());
    let prior =
        DVector::<f64>::from_iterator(k_others, others.iter().map(|&i| base_sd[i].powi(-2)));

    let far = far_world.x;
    // Along the scored rows: the whitened residual without an object and its Jacobian W_k.
    let without: Vec<Option<RowWithout<N, M>>> = rows
        .par_iter()
        .map(|(k, z, weights)| {
            let pose = poses[*k];
            let x = system.transport(&far, &pose);
            let background = system.background(&x);
            // h without the object, the same numbers as `row_h`: the residual's and the
            // Jacobian's start.
            let free = system.observe_beside(&background, &x)?;
            let (r, w) =
                residual_and_jacobian(system, &far, &pose, z, weights, &others, Some(free))?;
            Some(RowWithout {
                r,
                w,
                free,
                weights: *weights,
                background,
                x,
                pose,
                to_sensor: crate::model::trig::rotation(-pose.heading),
            })
        })
        .collect();
    let a_ref = 0.1 * spread.probe_length;
    let (a_min, a_max) = spread.radius_range;

    // The parts of the normal equations in u = (s, δw) that do not depend on the cell: the prior
    // on δw plus Σ_k W_kᵀW_k, Σ_k W_kᵀr_k and Σ_k |r_k|², summed row by row in the order a cell
    // would sum them (a cell that is scored reads every row), so that each cell's equations are
    // the same to the bit as if it had summed them itself.
    let mut others_a = DMatrix::<f64>::from_diagonal(&prior);
    let mut others_b = DVector::<f64>::zeros(k_others);
    let mut rr = 0.0;
    for RowWithout { r, w, .. } in without.iter().flatten() {
        for c in 0..k_others {
            let wc = w.column(c);
            others_b[c] += (0..M).map(|m| r[m] * wc[m]).sum::<f64>();
            for d in 0..k_others {
                others_a[(c, d)] += (0..M).map(|m| wc[m] * w[(m, d)]).sum::<f64>();
            }
        }
        rr += r.norm_squared();
    }

    let scores: Vec<Option<(f64, f64, DVector<f64>)>> = cells
        .par_iter()
        .map(|cell| {
            // The reference sphere at the cell, in the first row's frame (as the polar state
            // of the cell puts it).
            let x0 = with_object(&far, o, cell, a_ref);
            let world = system.center(&x0);
            let dim = 1 + k_others;
            let mut a = DMatrix::<f64>::zeros(dim, dim);
            let mut b = DVector::<f64>::zeros(dim);
            a.view_mut((1, 1), (k_others, k_others))
                .copy_from(&others_a);
            b.rows_mut(1, k_others).copy_from(&others_b);
            // The entries of the normal equations that a row changes, summed in row order as
            // the matrix entries would be.
            let (mut pp, mut pr) = (0.0, 0.0);
            let mut pw_sums = [0.0; N];
            for row in &without {
                let row = row.as_ref()?;
                let (r, w) = (&row.r, &row.w);
                // Only the object's own domain rules the cell out (h is `None` then): walls at
                // their first estimate may cross the path without saying anything about the
                // cell.
                let sphere = Sphere {
                    center: row.to_sensor * (world - row.pose.position),
                    radius: a_ref,
                };
                if !system.sphere_admissible(&row.x, &sphere) {
                    return None;
                }
                let p = (system.observe_sphere_beside(&row.background, &row.x, &sphere)?
                    - row.free)
                    .component_mul(&row.weights);
                pp += p.norm_squared();
                pr += p.dot(r);
                for (c, sum) in pw_sums.iter_mut().enumerate().take(k_others) {
                    let wc = w.column(c);
                    let pw: f64 = (0..M).map(|m| p[m] * wc[m]).sum();
                    *sum += pw;
                }
            }
            a[(0, 0)] += pp;
            b[0] += pr;
            for (c, sum) in pw_sums.iter().enumerate().take(k_others) {
                a[(0, 1 + c)] += sum;
                a[(1 + c, 0)] += sum;
            }
            let mut u = a.clone().cholesky()?.solve(&b);
            // A perfect conductor (χ = 1) perturbs −2 times as much as the insulating reference
            // of the same radius (the dipole's χa³).
            let conducting = contrast.is_some() && u[0] < 0.0;
            let factor = if conducting { -2.0 } else { 1.0 };
            let radius = (a_ref * (u[0] / factor).max(0.0).cbrt()).clamp(a_min, a_max);
            let s = factor * (radius / a_ref).powi(3);
            if s != u[0] && k_others > 0 {
                // The amplitude fixed at its bound: δw from the rest of the equations.
                let sub = a.view((1, 1), (k_others, k_others)).into_owned();
                let rhs = b.rows(1, k_others) - a.view((1, 0), (k_others, 1)) * s;
                let w = sub.cholesky()?.solve(&rhs);
                u.rows_mut(1, k_others).copy_from(&w);
            }
            u[0] = s;
            let score = rr - 2.0 * u.dot(&b) + (u.transpose() * &a * &u)[(0, 0)];
            // The radius, negative for a conductor.
            Some((score, if conducting { -radius } else { radius }, u))
        })
        .collect();

    let mut ranked: Vec<(usize, f64, f64, DVector<f64>)> = scores
        .into_iter()
        .enumerate()
        .filter_map(|(i, s)| s.map(|(score, a, u)| (i, score, a, u)))
        .collect();
    ranked.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut picked: Vec<(Vector2<f64>, f64, DVector<f64>)> = Vec::new();
    for (i, _, a, u) in ranked {
        if picked.len() >= REFINED_PER_START * count {
            break;
        }
        if picked
            .iter()
            .all(|(c, _, _)| (c - cells[i]).norm() >= 1.5 * h)
        {
            picked.push((cells[i], a, u));
        }
    }
    // Each picked cell is refined to its local optimum of the static world over the scored rows
    // (a few LM iterations), so that a cell a few centimetres from a close pass is not
    // misjudged. A refined world starts its filter with the fit's σ, three times over (at least
    // 1 mm, or 5 mrad); a cell whose fit failed, or grew the sphere beyond the searched radii,
    // keeps the cell's own σ.
    let stride = rows.len().div_ceil(CELL_ROWS).max(1);
    let scored: Vec<usize> = rows.iter().step_by(stride).map(|(k, _, _)| *k).collect();
    let record = Record {
        poses,
        experiment,
        inv_sd: *inv_sd,
        rows: Some(&scored),
    };
    let fitted: Vec<Fitted<N>> = picked
        .par_iter()
        .map(|(cell, a, u)| {
            let mut x = with_object(&far, o, cell, a.abs());
            if let Some(c) = contrast {
                x[c] = if *a < 0.0 { 1.0 } else { -0.5 };
            }
            for (c, &i) in others.iter().enumerate() {
                x[i] += u[1 + c];
            }
            match refine::fit_bounded(
                system,
                &record,
                &x,
                CELL_ITERATIONS,
                spread.radius_range.1,
                refine::Differences::Forward,
            ) {
                Ok(fit) => Fitted {
                    start: Start::from_fit(system, &fit, origin),
                    fit: Some((fit.cost, fit.rows)),
                    center: system.center(&fit.x0),
                },
                _ => {
                    let mut sd = *base_sd;
                    sd[o] = 0.6 * h;
                    sd[o + 1] = (0.6 * h / cell.norm().max(h)).min(0.5);
                    sd[o + 2] = (0.5 * a.abs()).clamp(2e-3, 1e-2);
                    let start = Start { x, sd, origin };
                    Fitted {
                        start,
                        fit: None,
                        center: *cell,
                    }
                }
            }
        })
        .collect();
    // The given starts are the search's safety net where the grid's static world falls short
    // (a fit from them can stop far from where their filters go, so they are not screened by
    // fits of their own). When the best grid fit explains the record to its noise, no other
    // world can explain it much better, and the mirror image of that world is among the grid's
    // cells: the given starts are then left out.
    let best = fitted
        .iter()
        .filter_map(|f| f.fit.map(|(cost, _)| (cost, f.start.x)))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let explained = best.and_then(|(_, x0)| {
        let (experiment, poses) = (goodness_rows, goodness_poses);
        let record = Record {
            poses,
            experiment,
            inv_sd: *inv_sd,
            rows: None,
        };
        let (chi2, cells) = refine::residual_cost(system, &record, &x0)?;
        if explains(chi2, cells, N) {
            return Some(Screened::Explained { chi2, cells });
        }
        // A fit of a few rows can stop short of its optimum over many: one near the noise is
        // polished over more rows before it is judged.
        let dof = cells.saturating_sub(N) as f64;
        if chi2 > dof + POLISH_SIGMAS * (2.0 * dof).sqrt() {
            return None;
        }
        let stride = experiment.rows().div_ceil(POLISH_ROWS).max(1);
        let subset: Vec<usize> = (0..experiment.rows()).step_by(stride).collect();
        let polish = Record {
            rows: Some(&subset),
            ..record
        };
        let fit = refine::fit_bounded(
            system,
            &polish,
            &x0,
            POLISH_ITERATIONS,
            spread.radius_range.1,
            refine::Differences::Forward,
        )
        .ok()?;
        let (chi2, cells) = refine::residual_cost(system, &record, &fit.x0)?;
        explains(chi2, cells, N).then_some(Screened::Explained { chi2, cells })
    });
    let mut candidates: Vec<Candidate<N>> = given
        .iter()
        .map(|&start| Candidate {
            start,
            screened: explained,
            fit_nats: None,
        })
        .collect();
    candidates.extend(screen(fitted, count, measured_rows));
    Starts {
        candidates,
        gridded: true,
        explained: explained.is_some(),
    }
}

/// The first search and the fits of the other states it was made around, in the order searched.
#[derive(Debug, Clone, PartialEq)]
pub struct FirstSearch<const N: usize> {
    /// The starts of the search kept.
    pub starts: Starts<N>,
    /// The fits searched around, in order ([`Around::Fitted`], [`Around::FittedRobustly`]).
    pub searched: Vec<Around>,
}

/// The first search ([`starts_on`]) on `grid` (the given starts alone without one), around the
/// other states fitted without an object by least squares and robustly ([`Around::Fitted`],
/// [`Around::FittedRobustly`], the two fits made side by side). Where the two fits agree, the
/// least-squares one is searched, and the robust one only when no fit of the first explains the
/// record. Where they lie more than [`PULLED_WALLS`] of the probe's length apart in some wall,
/// the object's rows have pulled the least-squares fit off: the robust one is searched first,
/// and the least-squares one only when no fit of the robust search explains the record. The
/// first search that explains the record is kept, and the least-squares one when neither does.
/// The order spared a search when each fit was three Gauss–Newton steps: on 110 simulated corners
/// the robust search then explained every record the least-squares one explained, and 45 more.
/// With the fits run until they converge, the first search was made once on each of 71 simulated
/// corners of the README's bank section (a build that reported it). A scene with no other
/// states has one search.
#[allow(clippy::too_many_arguments)]
pub fn first_search<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    grid: Option<&Grid<M>>,
    inv_sd: &SVector<f64, M>,
    base: &SVector<f64, N>,
    base_sd: &SVector<f64, N>,
    spread: &Spread,
    given: &[Start<N>],
    size: usize,
) -> FirstSearch<N> {
    let Some(grid) = grid else {
        return FirstSearch {
            starts: Starts::ungridded(given),
            searched: Vec::new(),
        };
    };
    let fit = |around| grid.fit_without_object(system, base, base_sd, around);
    let search = |far_world: &WithoutObject<N>| {
        starts_on(
            system, grid, far_world, inv_sd, base_sd, spread, given, size,
        )
    };
    if other_states(system).is_empty() {
        return FirstSearch {
            starts: search(&fit(Around::Fitted)),
            searched: vec![Around::Fitted],
        };
    }
    let (least_squares, robust) =
        rayon::join(|| fit(Around::Fitted), || fit(Around::FittedRobustly));
    let pulled = robust.differs_from(system, &least_squares, PULLED_WALLS * spread.probe_length);
    let (first, then) = if pulled {
        (&robust, &least_squares)
    } else {
        (&least_squares, &robust)
    };
    let searched = search(first);
    if searched.explained {
        return FirstSearch {
            starts: searched,
            searched: vec![first.around],
        };
    }
    let again = search(then);
    let order = vec![first.around, then.around];
    // The robust search when it explains the record, the least-squares one otherwise.
    let starts = if pulled || again.explained {
        again
    } else {
        searched
    };
    FirstSearch {
        starts,
        searched: order,
    }
}

/// What the grid search gives: the starts, each with the screen's verdict, and whether the
/// best grid fit explains the record to its noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Starts<const N: usize> {
    /// The given starts, then the grid's.
    pub candidates: Vec<Candidate<N>>,
    /// Whether a grid was made (false when no cell could be scored: the given starts only).
    pub gridded: bool,
    /// Whether the best grid fit explains the record to its noise (see [`explains`]); false
    /// without a grid.
    pub explained: bool,
}

impl<const N: usize> Starts<N> {
    /// Without a grid (no cell can be scored): the given starts, each to run as it is.
    pub fn ungridded(given: &[Start<N>]) -> Self {
        Self {
            candidates: unscreened(given),
            gridded: false,
            explained: false,
        }
    }
}

/// Where the grid search takes the states other than the object's (a corner's walls).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Around {
    /// Fitted without an object from the scenario's first estimate (the first search). A strong
    /// object can pull such a fit off, and every cell is then scored around the wrong walls.
    /// (Three unchecked Gauss–Newton steps, the fit until this session, left wall y 1.8–7.6 cm
    /// from the probe where it lay at 12–21 cm on simulated corners. Run until it converges, the
    /// fit ends 1–63 mm from the true walls on the corner records of `tests/bank.rs`, near
    /// enough for a grid fit to explain all but two of them.)
    Fitted,
    /// Fitted as [`Around::Fitted`], but robustly: each step weighs a row by the Cauchy weight
    /// 1 / (1 + |r_k|²/c²), c² = [`ROBUST_SCALE`] times the median |r_k|² at that step's start,
    /// so that the rows an object perturbs far more than the rest pull the walls little. The
    /// first search's second try, when its least-squares fit explains nothing.
    FittedRobustly,
    /// Held at `base` (a second search: where the first search's best filter found them, or
    /// where the scenario's `initial` puts them), with no fit without the object, which would
    /// pull them off again. Each cell still corrects them to first order within `base_sd`.
    Held,
}

/// The states other than the object's (and its contrast's): a corner's walls; none for a
/// sphere in open water.
pub fn other_states<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
) -> Vec<usize> {
    let o = system.object_offset();
    let contrast = system.contrast_index();
    (0..N)
        .filter(|i| !(o..o + 3).contains(i) && Some(*i) != contrast)
        .collect()
}

/// The hypothesis [`judge`] would rank first before its tie-break by the user's first
/// estimate: complete before stopped, run before screened, then by log-likelihood.
pub fn leader<const N: usize>(outcomes: &[Outcome<N>]) -> Option<&Outcome<N>> {
    outcomes.iter().min_by(|a, b| rank(a, b))
}

fn rank<const N: usize>(a: &Outcome<N>, b: &Outcome<N>) -> std::cmp::Ordering {
    b.complete()
        .cmp(&a.complete())
        .then(a.screened.is_some().cmp(&b.screened.is_some()))
        .then(b.log_likelihood.total_cmp(&a.log_likelihood))
}

/// A grid start and the static-world fit from its cell: (Σ|r|², rows) and the fitted object
/// centre (the cell's when the fit failed).
struct Fitted<const N: usize> {
    start: Start<N>,
    fit: Option<(f64, usize)>,
    center: Vector2<f64>,
}

/// The `count` best grid starts by the cost of their fits, [`DISTINCT_FITS`] apart, with the
/// screen's verdict on each: a fit more than [`SCREEN_NATS`] behind the best one is not run,
/// nor is a failed fit when another succeeded. A fit's deficit is ½ Δ(Σ|r|²) scaled from its
/// rows to the record's `measured` rows: the whole record's log-likelihood deficit of a static
/// world. (The filter that starts at a fit follows it, and the old bank dropped the filters of
/// such fits at its first pruning: measured 10⁸ nats behind on the bundled corner record.)
fn screen<const N: usize>(
    mut fitted: Vec<Fitted<N>>,
    count: usize,
    measured: usize,
) -> Vec<Candidate<N>> {
    let cost = |f: &Fitted<N>| f.fit.map_or(f64::INFINITY, |(cost, _)| cost);
    fitted.sort_by(|a, b| cost(a).total_cmp(&cost(b)));
    let best = fitted.first().and_then(|f| f.fit).map(|(cost, _)| cost);
    let mut kept: Vec<Fitted<N>> = Vec::new();
    for f in fitted {
        if kept.len() >= count {
            break;
        }
        if kept
            .iter()
            .all(|k| (k.center - f.center).norm() >= DISTINCT_FITS)
        {
            kept.push(f);
        }
    }
    kept.into_iter()
        .map(|f| {
            let screened = match (f.fit, best) {
                (Some((c, rows)), Some(best)) => {
                    let deficit = 0.5 * (c - best) * measured.max(rows) as f64 / rows as f64;
                    (deficit > SCREEN_NATS).then_some(Screened::Behind(deficit))
                }
                (None, Some(_)) => Some(Screened::NoFit),
                (_, None) => None,
            };
            Candidate {
                start: f.start,
                screened,
                fit_nats: f
                    .fit
                    .map(|(c, rows)| 0.5 * c * measured.max(rows) as f64 / rows as f64),
            }
        })
        .collect()
}

/// The [`screen`] over the grid starts of several searches at once (a second search's two,
/// around different walls): each is judged against the best fit of them all rather than its own
/// search's best, so that a search whose fits all lie [`SCREEN_NATS`] behind another's runs no
/// filter, and a failed fit is left out when any search's fit succeeded. Given starts are left
/// as they are.
pub fn screen_together<const N: usize>(candidates: &mut [Candidate<N>]) {
    let gridded = |c: &Candidate<N>| matches!(c.start.origin, Origin::Grid | Origin::Regrid);
    let best = candidates
        .iter()
        .filter(|c| gridded(c))
        .filter_map(|c| c.fit_nats)
        .min_by(f64::total_cmp);
    for c in candidates.iter_mut().filter(|c| gridded(c)) {
        c.screened = match (c.fit_nats, best) {
            (Some(nats), Some(best)) => {
                let deficit = nats - best;
                (deficit > SCREEN_NATS).then_some(Screened::Behind(deficit))
            }
            (None, Some(_)) => Some(Screened::NoFit),
            (_, None) => None,
        };
    }
}

/// The given starts, each to be run (the grid could not be made).
fn unscreened<const N: usize>(given: &[Start<N>]) -> Vec<Candidate<N>> {
    given
        .iter()
        .map(|&start| Candidate {
            start,
            screened: None,
            fit_nats: None,
        })
        .collect()
}

/// Most rows read ahead of the bank's filters.
const BUFFERED_ROWS: usize = 4096;

/// The mean NIS of a filter over the measured rows it has processed.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct NisMean {
    sum: f64,
    rows: usize,
}

impl NisMean {
    /// Counts one measured row's NIS.
    pub(crate) fn add(&mut self, nis: f64) {
        self.sum += nis;
        self.rows += 1;
    }

    /// The mean so far (0 before any measured row).
    pub(crate) fn mean(&self) -> f64 {
        if self.rows > 0 {
            self.sum / self.rows as f64
        } else {
            0.0
        }
    }
}

/// A filter of the bank as it runs.
struct Running<'a, const N: usize, const M: usize> {
    ukf: Ukf<N, M>,
    outcome: Outcome<N>,
    nis: NisMean,
    /// Its log-likelihood when the current chunk began.
    at_chunk_start: f64,
    frames: &'a [usize],
    keep: bool,
}

impl<const N: usize, const M: usize> Running<'_, N, M> {
    /// The log-likelihood gained over the current chunk.
    fn chunk_gain(&self) -> f64 {
        self.outcome.log_likelihood - self.at_chunk_start
    }
}

/// Runs every start's filter over the record, side by side in chunks of rows. After each chunk a
/// hypothesis more than [`PRUNE_NATS`] behind the leader, and still losing to it over that chunk,
/// is dropped (the leader always runs on; nothing is dropped for its likelihood in the first
/// quarter of the record, while filters are still converging), and one that has converged onto
/// a better one (object centre, radius and walls within 1 mm) is merged into it. `template`
/// supplies the sigma weights and Rm; `frames` are the rows whose posterior each outcome keeps
/// for drawing; with `keep`, every row of each filter is kept. The outcomes come in the order
/// of `starts` ([`judge`] ranks them).
pub fn run_bank<const N: usize, const M: usize, S: StaticWorld<N, M> + Sync>(
    system: &S,
    template: &Ukf<N, M>,
    process_sd: &SVector<f64, N>,
    source: &dyn Rows,
    starts: &[Start<N>],
    frames: &[usize],
    keep: bool,
) -> Result<Vec<Outcome<N>>, Error> {
    let rows = source.rows();
    let mut running: Vec<Running<'_, N, M>> = starts
        .iter()
        .map(|start| {
            let mut ukf = template.clone();
            ukf.x = start.x;
            ukf.p = start.covariance();
            Running {
                outcome: Outcome {
                    start: *start,
                    last: start.x,
                    last_p: ukf.p,
                    log_likelihood: 0.0,
                    nis_mean: 0.0,
                    pruned_at: None,
                    failure: None,
                    screened: None,
                    track: Vec::with_capacity(frames.len()),
                    rows: Vec::with_capacity(if keep { rows } else { 0 }),
                    projections: 0,
                    repairs: 0,
                },
                ukf,
                nis: NisMean::default(),
                at_chunk_start: 0.0,
                frames,
                keep,
            }
        })
        .collect();
    let o = system.object_offset();
    let chunk = (rows / 20).max(50);
    // The rows of the current chunk, read in pieces of at most BUFFERED_ROWS: every filter
    // runs over a piece before the next is read.
    let mut buffer: Vec<(usize, Row, Option<f64>)> = Vec::with_capacity(chunk.min(BUFFERED_ROWS));
    pass_with_next(source, &mut |k, row, next| {
        buffer.push((k, *row, next));
        let end = k + 1;
        let chunk_ends = end % chunk == 0 || end == rows;
        if !chunk_ends && buffer.len() < BUFFERED_ROWS {
            return Ok(());
        }
        running
            .par_iter_mut()
            .filter(|r| r.outcome.complete())
            .for_each(|r| advance(system, process_sd, r, &buffer));
        buffer.clear();
        if !chunk_ends {
            return Ok(());
        }
        // Prune: far behind the best, or converged onto a better hypothesis.
        let mut alive: Vec<usize> = (0..running.len())
            .filter(|&i| running[i].outcome.complete())
            .collect();
        alive.sort_by(|&a, &b| {
            running[b]
                .outcome
                .log_likelihood
                .total_cmp(&running[a].outcome.log_likelihood)
        });
        if end < rows && end >= rows / 4 {
            // Hopeless: more than PRUNE_NATS behind the leader over the record so far, and
            // still losing to it, by a tenth of that, over the last chunk. A filter whose
            // object is not yet in view loses nothing on the walls' rows; one still
            // converging gains on the leader; only one that explains the rows now coming in
            // worse than the leader, on top of a deficit, is dropped.
            let leader = alive.first().map(|&i| &running[i]);
            let best = leader.map(|r| (r.outcome.log_likelihood, r.chunk_gain()));
            let mut kept: Vec<usize> = Vec::new();
            for &i in &alive {
                let r = &running[i];
                let behind = best.is_some_and(|(b, gain)| {
                    r.outcome.log_likelihood < b - PRUNE_NATS
                        && r.chunk_gain() < gain - PRUNE_NATS / 10.0
                });
                let merged = kept
                    .iter()
                    .any(|&j| same_state(system, &r.ukf.x, &running[j].ukf.x, o));
                if merged || (behind && !kept.is_empty()) {
                    running[i].outcome.pruned_at = Some((k, row.t));
                } else {
                    kept.push(i);
                }
            }
        } else if end < rows {
            let mut kept: Vec<usize> = Vec::new();
            for &i in &alive {
                let merged = kept
                    .iter()
                    .any(|&j| same_state(system, &running[i].ukf.x, &running[j].ukf.x, o));
                if merged {
                    running[i].outcome.pruned_at = Some((k, row.t));
                } else {
                    kept.push(i);
                }
            }
        }
        for r in &mut running {
            r.at_chunk_start = r.outcome.log_likelihood;
            if !r.outcome.complete() {
                r.outcome.rows = Vec::new();
            }
        }
        Ok(())
    })?;
    Ok(running
        .into_iter()
        .map(|mut r| {
            r.outcome.last = r.ukf.x;
            r.outcome.last_p = r.ukf.p;
            r.outcome.projections = r.ukf.projections;
            r.outcome.repairs = r.ukf.repairs;
            r.outcome.nis_mean = r.nis.mean();
            r.outcome
        })
        .collect())
}

/// The bank's verdict on its outcomes: the complete ones by log-likelihood, best first, then
/// the pruned, failed and screened ones. Hypotheses within [`AMBIGUITY_NATS`] of the best are
/// ordered by their distance from `prior`, the user's first estimate, when there is one
/// (`last_pose` is the sensor's pose at the last row, to take each one back to the first row).
/// The runner-up is the best complete hypothesis at another place than the best ([`elsewhere`]);
/// the verdict is ambiguous when it lies within [`AMBIGUITY_NATS`] of the best.
pub fn judge<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    mut outcomes: Vec<Outcome<N>>,
    prior: Option<&Start<N>>,
    last_pose: &Pose,
) -> Verdict<N> {
    outcomes.sort_by(rank);
    // Among the hypotheses the record cannot tell from the best, the user's first estimate
    // decides: the one whose world (at the first row) lies nearest it, in its σ, comes first.
    if let (Some(prior), Some(top)) = (prior, outcomes.first().map(|b| b.log_likelihood)) {
        let distance = |h: &Outcome<N>| {
            let x0 = system.transport_back(&h.last, last_pose);
            (0..N)
                .map(|i| {
                    let d = x0[i] - prior.x[i];
                    let d = if system.is_angle(i) { wrap_angle(d) } else { d };
                    (d / prior.sd[i]).powi(2)
                })
                .sum::<f64>()
        };
        let tied = outcomes
            .iter()
            .take_while(|h| h.complete() && h.log_likelihood >= top - AMBIGUITY_NATS)
            .count();
        if let Some(nearest) =
            (0..tied).min_by(|&a, &b| distance(&outcomes[a]).total_cmp(&distance(&outcomes[b])))
        {
            let chosen = outcomes.remove(nearest);
            outcomes.insert(0, chosen);
        }
    }
    let runner_up = outcomes.first().and_then(|best| {
        outcomes
            .iter()
            .enumerate()
            .skip(1)
            .find_map(|(i, h)| (h.complete() && elsewhere(system, best, h)).then_some(i))
    });
    let ambiguous = runner_up.is_some_and(|i| {
        outcomes[0].complete()
            && (outcomes[0].log_likelihood - outcomes[i].log_likelihood).abs() < AMBIGUITY_NATS
    });
    Verdict {
        outcomes,
        runner_up,
        ambiguous,
    }
}

/// Whether two hypotheses' final objects lie at different places: their centres more than
/// [`SAME_PLACE`] apart and their difference Δc beyond its uncertainty,
/// Δcᵀ (Σ_a + Σ_b)⁻¹ Δc > [`DISTINCT_CHI2`], with Σ each centre's first-order covariance
/// ([`refine::center_covariance`]). Two filters that settled in one basin a few millimetres
/// apart, each within the other's σ, are the same answer, not an ambiguity. Without a usable
/// covariance the distance alone decides.
pub fn elsewhere<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    a: &Outcome<N>,
    b: &Outcome<N>,
) -> bool {
    let difference = system.center(&a.last) - system.center(&b.last);
    if difference.norm() <= SAME_PLACE {
        return false;
    }
    let o = system.object_offset();
    // Each is (var x, var y, cov xy).
    let ca = refine::center_covariance(&a.last_p, &a.last, o);
    let cb = refine::center_covariance(&b.last_p, &b.last, o);
    let xy = ca[2] + cb[2];
    let covariance = nalgebra::Matrix2::new(ca[0] + cb[0], xy, xy, ca[1] + cb[1]);
    if !covariance.iter().all(|v| v.is_finite()) {
        return true;
    }
    match covariance.cholesky() {
        Some(factor) => difference.dot(&factor.solve(&difference)) > DISTINCT_CHI2,
        None => true,
    }
}

/// Whether two states put the object (centre and radius) and every other length within
/// [`MERGE_DISTANCE`], and every other angle within 1 mrad.
fn same_state<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    a: &SVector<f64, N>,
    b: &SVector<f64, N>,
    offset: usize,
) -> bool {
    if (system.center(a) - system.center(b)).norm() > MERGE_DISTANCE {
        return false;
    }
    (0..N).filter(|&i| i != offset && i != offset + 1).all(|i| {
        let d = a[i] - b[i];
        if system.is_angle(i) {
            wrap_angle(d).abs() <= 1e-3
        } else {
            d.abs() <= MERGE_DISTANCE
        }
    })
}

/// Runs one filter of the bank over `range`.
fn advance<const N: usize, const M: usize, S: StaticWorld<N, M>>(
    system: &S,
    process_sd: &SVector<f64, N>,
    r: &mut Running<'_, N, M>,
    rows: &[(usize, Row, Option<f64>)],
) {
    for &(k, ref row, next) in rows {
        let before = r.ukf.projections;
        let result: Result<_, FilterError> =
            filter_row(&mut r.ukf, system, row, next, process_sd, false);
        match result {
            Ok(crate::world::RowStep {
                innovation,
                x: posterior,
                p,
                ..
            }) => {
                if r.keep {
                    let mut predicted = [0.0; MAX_RECEIVERS];
                    predicted[..M].copy_from_slice(innovation.predicted.as_slice());
                    r.outcome.rows.push(KeptRow {
                        x: posterior,
                        p,
                        predicted,
                        nis: innovation.nis,
                        projections: (r.ukf.projections - before) as u32,
                    });
                }
                if let (Some(nis), Some(ll)) = (innovation.nis, innovation.log_likelihood) {
                    r.nis.add(nis);
                    r.outcome.log_likelihood += ll;
                }
                if r.frames.get(r.outcome.track.len()) == Some(&k) {
                    r.outcome.track.push(posterior);
                }
            }
            Err(e) => {
                r.outcome.failure = Some(format!("row {}: {e}", k + 1));
                r.outcome.pruned_at = Some((k, row.t));
                r.outcome.rows = Vec::new();
                return;
            }
        }
    }
}
