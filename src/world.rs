//! The static world of an offline record: the object and the walls stay put while the sensor moves
//! by the CSV's controls. This module owns the dead-reckoned poses of the sensor (the exact arc
//! motion of `simulate`) and the [`StaticWorld`] trait through which a scene maps its state at the
//! first row to any later row and back. The bank of hypotheses and the batch refinement are built
//! on it; neither knows which scene it runs.

use crate::error::Error;
use crate::experiment::{Row, Rows, pass_with_next};
use crate::filter::{FilterError, Innovation, Prediction, System, Ukf};
use crate::model::{Pose, Sphere, unicycle_step};
use crate::scene::Control;
use nalgebra::{SMatrix, SVector, Vector2};

/// A scene whose world is static: its state at any row follows from its state at the first row
/// (the world, expressed in the sensor frame of the first row) and the sensor's pose there.
pub trait StaticWorld<const N: usize, const M: usize>: System<N, M, Control = Control> {
    /// The state at a sensor `pose` (relative to the first row's sensor frame), given the state
    /// `x0` at the first row.
    fn transport(&self, x0: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N>;

    /// The inverse of [`StaticWorld::transport`]: the first row's state from the state `x` at `pose`.
    fn transport_back(&self, x: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N>;

    /// Index of the object's d in the state; θ and a follow it.
    fn object_offset(&self) -> usize;

    /// Whether a state is physical for a batch fit: a positive radius and an object that does
    /// not overlap any electrode. Looser than the filter's domain (no margins, walls unchecked):
    /// a fit must be able to reach a true world that passes close to the probe or a wall.
    fn admissible(&self, x: &SVector<f64, N>) -> bool;

    /// Index of the object's contrast χ, when the state estimates it.
    fn contrast_index(&self) -> Option<usize> {
        None
    }

    /// The part of h that the states other than the object's fix (a corner's walls: the wall
    /// term of R), for [`StaticWorld::observe_beside`]; `None` when there is nothing to share.
    fn background(&self, _x: &SVector<f64, N>) -> Background<M> {
        None
    }

    /// h at `x` given the [`StaticWorld::background`] of a state whose states other than the
    /// object's (d, θ, a and the contrast) equal `x`'s to the bit: the same numbers as
    /// [`System::observe`] at `x`, for less work.
    fn observe_beside(
        &self,
        _background: &Background<M>,
        x: &SVector<f64, N>,
    ) -> Option<SVector<f64, M>> {
        self.observe(x)
    }

    /// h at the state `x` with its object replaced by `sphere` (centre in x's sensor frame),
    /// given the [`StaticWorld::background`] of `x` (`None`: made afresh); `None` where h cannot
    /// be evaluated. The same numbers as [`StaticWorld::observe_beside`] at the polar state of
    /// `sphere` (the default goes through it), up to the rounding of that polar form: for many
    /// spheres along one row, with no trigonometry per sphere.
    fn observe_sphere_beside(
        &self,
        background: &Background<M>,
        x: &SVector<f64, N>,
        sphere: &Sphere,
    ) -> Option<SVector<f64, M>> {
        self.observe_beside(background, &with_sphere(self, x, sphere))
    }

    /// The part of h that the object fixes, for [`StaticWorld::observe_amid`]: for a corner,
    /// the free-space and sphere terms of R for `sphere` (centre in x's sensor frame, x's
    /// contrast); `None` when there is nothing to share.
    fn foreground(&self, _x: &SVector<f64, N>, _sphere: &Sphere) -> Foreground<M> {
        None
    }

    /// h at the state `x` with its object replaced by `sphere`, given the
    /// [`StaticWorld::foreground`] of that sphere at a state whose contrast (if any) equals
    /// x's: the same numbers as [`StaticWorld::observe_sphere_beside`] with no background,
    /// for less work when only the other states (a corner's walls) differ between calls.
    fn observe_amid(
        &self,
        _foreground: &Foreground<M>,
        x: &SVector<f64, N>,
        sphere: &Sphere,
    ) -> Option<SVector<f64, M>> {
        self.observe_sphere_beside(&None, x, sphere)
    }

    /// [`StaticWorld::transport`] of a first-row state `moved` that differs from a first-row
    /// state x₀ only in states other than the object's and its contrast (a corner's walls),
    /// given `x` = transport(x₀, `pose`): the same numbers, without moving the object again.
    fn transport_others(
        &self,
        moved: &SVector<f64, N>,
        _x: &SVector<f64, N>,
        pose: &Pose,
    ) -> SVector<f64, N> {
        self.transport(moved, pose)
    }

    /// [`StaticWorld::admissible`] for the state `x` with its object replaced by `sphere`.
    fn sphere_admissible(&self, x: &SVector<f64, N>, sphere: &Sphere) -> bool {
        self.admissible(&with_sphere(self, x, sphere))
    }

    /// The object's centre in the sensor frame of the state `x`.
    fn center(&self, x: &SVector<f64, N>) -> Vector2<f64> {
        let o = self.object_offset();
        crate::model::trig::polar_point(x[o], x[o + 1])
    }
}

/// The state `x` with its object replaced by `sphere` (centre in x's sensor frame), in polar form.
fn with_sphere<const N: usize, const M: usize, S: StaticWorld<N, M> + ?Sized>(
    system: &S,
    x: &SVector<f64, N>,
    sphere: &Sphere,
) -> SVector<f64, N> {
    let o = system.object_offset();
    let mut polar = *x;
    let c = sphere.center;
    polar[o] = c.norm();
    polar[o + 1] = c.y.atan2(c.x);
    polar[o + 2] = sphere.radius;
    polar
}

/// What h at states that differ only in their object can share: for a corner, the wall term of
/// the resistance matrix.
pub type Background<const M: usize> = Option<SMatrix<f64, M, M>>;

/// What h at states that differ only in their other states (a corner's walls) can share: for a
/// corner, the free-space and sphere terms of the resistance matrix.
pub type Foreground<const M: usize> = Option<SMatrix<f64, M, M>>;

/// The sensor's pose at every row, relative to its pose at the first row, dead-reckoned from the
/// controls with the exact unicycle motion: row k + 1 follows row k by (V_k, ω_k) over Δt_k.
pub fn dead_reckon(t: &[f64], v: &[f64], omega: &[f64]) -> Vec<Pose> {
    let mut poses = Vec::with_capacity(t.len());
    let mut pose = Pose {
        position: Vector2::zeros(),
        heading: 0.0,
    };
    for k in 0..t.len() {
        poses.push(pose);
        if k + 1 < t.len() {
            pose = unicycle_step(&pose, v[k], omega[k], t[k + 1] - t[k]);
        }
    }
    poses
}

/// The object's (d, θ) at `pose` for a centre `world` in the first row's sensor frame.
#[inline]
pub fn polar_at(world: &Vector2<f64>, pose: &Pose) -> (f64, f64) {
    let c = pose.world_to_sensor(world);
    (c.norm(), c.y.atan2(c.x))
}

/// What the bank needs of the sensor's dead-reckoned path, gathered in one pass of a record
/// without keeping every pose: its bounding box, the poses at every `stride`-th row
/// (`stride` = ⌈rows / 256⌉) and the last pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PathSummary {
    /// Lower corner of the box of every position.
    pub lo: Vector2<f64>,
    /// Upper corner.
    pub hi: Vector2<f64>,
    /// Positions at rows 0, stride, 2 stride, ….
    pub points: Vec<Vector2<f64>>,
    /// The pose at the last row.
    pub last: Pose,
    /// The time of the first row (s).
    pub first_time: f64,
}

/// Positions kept along the path by [`PathSummary`].
pub const PATH_POINTS: usize = 256;

/// Calls `visit(k, row, pose_k)` for every row of `rows` with the sensor's dead-reckoned pose
/// (the same arithmetic as [`dead_reckon`]).
pub fn pass_with_poses(
    rows: &dyn Rows,
    visit: &mut dyn FnMut(usize, &Row, &Pose) -> Result<(), Error>,
) -> Result<(), Error> {
    let mut pose = Pose {
        position: Vector2::zeros(),
        heading: 0.0,
    };
    pass_with_next(rows, &mut |k, row, next| {
        visit(k, row, &pose)?;
        if let Some(next) = next {
            pose = unicycle_step(&pose, row.v, row.omega, next - row.t);
        }
        Ok(())
    })
}

impl PathSummary {
    /// The path of a record, in one pass.
    pub fn of(rows: &dyn Rows) -> Result<Self, Error> {
        let stride = rows.rows().div_ceil(PATH_POINTS).max(1);
        let mut summary = Self {
            lo: Vector2::repeat(f64::INFINITY),
            hi: Vector2::repeat(f64::NEG_INFINITY),
            points: Vec::with_capacity(PATH_POINTS + 1),
            last: Pose {
                position: Vector2::zeros(),
                heading: 0.0,
            },
            first_time: 0.0,
        };
        pass_with_poses(rows, &mut |k, row, pose| {
            if k == 0 {
                summary.first_time = row.t;
            }
            summary.lo = summary.lo.inf(&pose.position);
            summary.hi = summary.hi.sup(&pose.position);
            if k % stride == 0 {
                summary.points.push(pose.position);
            }
            summary.last = *pose;
            Ok(())
        })?;
        Ok(summary)
    }
}

/// What one row of the filter made.
pub(crate) struct RowStep<const N: usize, const M: usize> {
    /// The update's measurement prediction.
    pub innovation: Innovation<M>,
    /// The posterior x_k.
    pub x: SVector<f64, N>,
    /// Its covariance P_k.
    pub p: SMatrix<f64, N, N>,
    /// The lower Cholesky factor of P_k, as the filter made it to check P_k.
    pub factor: Option<SMatrix<f64, N, N>>,
    /// The prediction to the next row, for a filter a smoother will read (none for the last
    /// row, or without `for_smoother`).
    pub prediction: Option<Prediction<N>>,
}

/// One row of the filter (SPEC §4): update with the row's currents (or predict the measurement
/// of a missing row), keep the posterior, then predict to the next row, at `next_t`, with the
/// row's controls. With `for_smoother` the prediction (with its cross-covariance) is kept.
pub(crate) fn filter_row<const N: usize, const M: usize, S>(
    ukf: &mut Ukf<N, M>,
    system: &S,
    row: &Row,
    next_t: Option<f64>,
    process_sd: &SVector<f64, N>,
    for_smoother: bool,
) -> Result<RowStep<N, M>, FilterError>
where
    S: System<N, M, Control = Control>,
{
    let innovation = match row.present::<M>() {
        Some((z, mask)) => ukf.update_present(system, &z, &mask)?,
        None => ukf.predict_measurement(system)?,
    };
    let (x, p, factor) = (ukf.x, ukf.p, ukf.cached_factor());
    let prediction = match next_t {
        Some(next) => {
            let control = Control {
                v: row.v,
                omega: row.omega,
            };
            let dt = next - row.t;
            if for_smoother {
                Some(ukf.predict(system, &control, dt, process_sd)?)
            } else {
                ukf.predict_state(system, &control, dt, process_sd)?;
                None
            }
        }
        None => None,
    };
    Ok(RowStep {
        innovation,
        x,
        p,
        factor,
        prediction,
    })
}
