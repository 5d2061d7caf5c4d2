//! The two scene systems handed to the filter. [`SphereSystem`] (scenes `sphere` and `cube`)
//! has the state (d, θ, a); [`CornerSystem`] has (dx, dy, θc, d, θ, a). Either may carry the
//! object's contrast χ after its own states, when the conductivity is estimated. Both read where
//! each part sits, and which states are angles, from their scene's [`Scene`] definition; both use
//! the Euler process model of SPEC §3 and the measurement model of SPEC §2 on the scene's
//! [`World`](crate::model::World) (κ_l from χ, if estimated).

use super::definition::{CORNER, CORNER_CHI, SPHERE, SPHERE_CHI, Scene};
use super::domain::{MIN_DISTANCE, probe_reach, project_sphere, project_walls, sphere_is_clear};
use crate::filter::{System, observe_each, propagate_each};
use crate::model::batch::{DipoleWorlds, LANES};
use crate::model::motion::{corner_euler_step, sphere_euler_step};
use crate::model::trig::{polar_point, rotation, sin_cos};
use crate::model::{Corner, MeasurementModel, Pose, wrap_angle};
use crate::world::{Background, Foreground, StaticWorld, polar_at};
use nalgebra::{SMatrix, SVector};

/// The control of a row: forward speed V (m/s) and yaw rate ω (rad/s, > 0 turns left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control {
    /// V.
    pub v: f64,
    /// ω.
    pub omega: f64,
}

/// The contrast χ = (γs − γ)/(γs + 2γ) when a system estimates it: the state after the scene's
/// own ([`Scene::contrast`]), kept in [−0.5, 1] (an insulator to a perfect conductor).
pub const CONTRAST_RANGE: (f64, f64) = (-0.5, 1.0);

/// The scene of an N-state system: `with_chi` when N counts its contrast, `base` otherwise.
const fn scene_of<const N: usize>(
    base: &'static Scene,
    with_chi: &'static Scene,
) -> &'static Scene {
    if N == with_chi.len() { with_chi } else { base }
}

/// The currents of the world of `x` in `scene`, through the model's conductivity, or, when the
/// state carries a contrast, through that χ.
fn scene_currents<const N: usize, const M: usize>(
    model: &MeasurementModel<M>,
    scene: &Scene,
    x: &SVector<f64, N>,
) -> Option<SVector<f64, M>> {
    let world = scene.world(x.as_slice());
    match scene.chi(x.as_slice()) {
        Some(chi) => model.currents_with_contrast(&world, chi),
        None => model.currents(&world),
    }
}

/// [`scene_currents`] with the wall term `walls` of the state's walls already made.
fn scene_currents_beside<const N: usize, const M: usize>(
    model: &MeasurementModel<M>,
    scene: &Scene,
    x: &SVector<f64, N>,
    walls: &SMatrix<f64, M, M>,
) -> Option<SVector<f64, M>> {
    let world = scene.world(x.as_slice());
    model.currents_beside(&world, walls, scene.chi(x.as_slice()))
}

/// Whether two corners are the same to the bit (so that they have the same wall term).
fn same_walls(a: &Corner, b: &Corner) -> bool {
    a.dx.to_bits() == b.dx.to_bits()
        && a.dy.to_bits() == b.dy.to_bits()
        && a.theta_c.to_bits() == b.theta_c.to_bits()
}

/// An angle's sine and cosine, reused for any angle equal to it to the bit: sigma points along
/// the columns of a lower Cholesky factor keep the centre's earlier states exactly, so they
/// share its trigonometry.
#[derive(Debug, Clone, Copy)]
struct SharedSinCos {
    angle: f64,
    sin_cos: (f64, f64),
}

impl SharedSinCos {
    fn new(angle: f64) -> Self {
        Self {
            angle,
            sin_cos: sin_cos(angle),
        }
    }

    /// (sin, cos) of `angle`: the shared ones if it is the same angle to the bit.
    fn of(&self, angle: f64) -> (f64, f64) {
        if angle.to_bits() == self.angle.to_bits() {
            self.sin_cos
        } else {
            sin_cos(angle)
        }
    }
}

/// h at the sigma points (the centre, then the columns of `plus` and of `minus`) of a dipole
/// model (L = 1) as one batch of the model's lanes ([`MeasurementModel::dipole_currents`]):
/// the numbers of [`scene_currents`] at each point, to the bit, the angles' sines and cosines
/// shared where a point keeps the centre's. `None` when the batch does not apply (a model of
/// L > 1, or more than [`LANES`] points: the caller evaluates them one by one, see the
/// systems' `observe_sigma`); `Some(None)` when h cannot be evaluated at one of the points.
#[allow(clippy::type_complexity)]
fn observe_dipole_lanes<const N: usize, const M: usize>(
    model: &MeasurementModel<M>,
    scene: &Scene,
    center: &SVector<f64, N>,
    plus: &SMatrix<f64, N, N>,
    minus: &SMatrix<f64, N, N>,
) -> Option<Option<(SVector<f64, M>, SMatrix<f64, M, N>, SMatrix<f64, M, N>)>> {
    let count = 2 * N + 1;
    if model.order != 1 || count > LANES {
        return None;
    }
    let point = |p: usize| -> SVector<f64, N> {
        match p {
            0 => *center,
            p if p <= N => plus.column(p - 1).into_owned(),
            p => minus.column(p - 1 - N).into_owned(),
        }
    };
    let o = scene.object;
    let bearing = SharedSinCos::new(center[o + 1]);
    let heading = scene.walls.map(|w| (w, SharedSinCos::new(center[w + 2])));
    let mut worlds = DipoleWorlds::zeroed(count, heading.is_some());
    for l in 0..LANES {
        // The padding lanes repeat the centre.
        let x = point(if l < count { l } else { 0 });
        // The sphere as `Sphere::from_polar` places it.
        let (sin, cos) = bearing.of(x[o + 1]);
        worlds.center_x[l] = x[o] * cos;
        worlds.center_y[l] = x[o] * sin;
        worlds.radius[l] = x[o + 2];
        worlds.kappa[l] = model.dipole_kappa(scene.chi(x.as_slice()));
        if let (Some((w, heading)), Some(walls)) = (&heading, worlds.walls.as_mut()) {
            let (sin, cos) = heading.of(x[w + 2]);
            walls.dx[l] = x[*w];
            walls.dy[l] = x[w + 1];
            walls.cos[l] = cos;
            walls.sin[l] = sin;
        }
    }
    let currents = model.dipole_currents(&worlds)?;
    if !currents.all_defined(count) {
        return Some(None);
    }
    let lane = |l: usize| currents.lane(l).expect("every lane is defined");
    let (mut zp, mut zm) = (SMatrix::<f64, M, N>::zeros(), SMatrix::<f64, M, N>::zeros());
    for i in 0..N {
        zp.set_column(i, &lane(1 + i));
        zm.set_column(i, &lane(1 + N + i));
    }
    Some(Some((lane(0), zp, zm)))
}

/// The Euler step of the sphere at offset `o` of a state, sin and cos of θ given.
fn sphere_step<const N: usize>(
    x: &SVector<f64, N>,
    o: usize,
    u: &Control,
    dt: f64,
    bearing: (f64, f64),
) -> SVector<f64, N> {
    let (d, theta) = sphere_euler_step(x[o], x[o + 1], bearing, u.v, u.omega, dt, MIN_DISTANCE);
    let mut next = *x;
    next[o] = d;
    next[o + 1] = theta;
    next
}

/// The Euler step of a corner state, sin and cos of θc and of θ given.
fn corner_step<const N: usize>(
    x: &SVector<f64, N>,
    u: &Control,
    dt: f64,
    heading: (f64, f64),
    bearing: (f64, f64),
) -> SVector<f64, N> {
    let (w, o) = (CORNER_WALLS, CORNER_OBJECT);
    let (dx, dy, theta_c) = corner_euler_step(x[w], x[w + 1], x[w + 2], heading, u.v, u.omega, dt);
    let mut next = sphere_step(x, o, u, dt, bearing);
    next[w] = dx;
    next[w + 1] = dy;
    next[w + 2] = theta_c;
    next
}

/// Keeps the contrast state (index `contrast`, if the scene has one) inside [`CONTRAST_RANGE`].
fn project_contrast<const N: usize>(x: &mut SVector<f64, N>, contrast: Option<usize>) -> bool {
    let Some(base) = contrast else {
        return false;
    };
    let (lo, hi) = CONTRAST_RANGE;
    let clamped = if x[base].is_nan() {
        0.0
    } else {
        x[base].clamp(lo, hi)
    };
    let moved = clamped != x[base];
    x[base] = clamped;
    moved
}

/// A sphere (or a cube's equivalent sphere) beside the probe in open water; x = (d, θ, a), or
/// (d, θ, a, χ) when the object's conductivity is estimated (N = 4).
#[derive(Debug, Clone)]
pub struct SphereSystem<const M: usize> {
    /// The measurement model.
    pub model: MeasurementModel<M>,
    reach: f64,
}

impl<const M: usize> SphereSystem<M> {
    /// The system of a measurement model.
    pub fn new(model: MeasurementModel<M>) -> Self {
        let reach = probe_reach(&model.probe);
        Self { model, reach }
    }
}

impl<const M: usize> SphereSystem<M> {
    /// The scene of the N-state system: (d, θ, a), or with χ.
    pub const fn scene<const N: usize>() -> &'static Scene {
        scene_of::<N>(&SPHERE, &SPHERE_CHI)
    }
}

/// Index of the sphere's d; θ and a follow it.
const SPHERE_OBJECT: usize = SPHERE.object;

impl<const N: usize, const M: usize> System<N, M> for SphereSystem<M> {
    type Control = Control;

    fn propagate(&self, x: &SVector<f64, N>, u: &Control, dt: f64) -> SVector<f64, N> {
        let o = SPHERE_OBJECT;
        sphere_step(x, o, u, dt, sin_cos(x[o + 1]))
    }

    /// The sigma points along the radius's column (and the contrast's) keep the centre's θ.
    fn propagate_sigma(
        &self,
        center: &SVector<f64, N>,
        plus: &SMatrix<f64, N, N>,
        minus: &SMatrix<f64, N, N>,
        u: &Control,
        dt: f64,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
        let o = SPHERE_OBJECT;
        let bearing = SharedSinCos::new(center[o + 1]);
        propagate_each(center, plus, minus, |x| {
            sphere_step(x, o, u, dt, bearing.of(x[o + 1]))
        })
    }

    fn observe(&self, x: &SVector<f64, N>) -> Option<SVector<f64, M>> {
        scene_currents(&self.model, Self::scene::<N>(), x)
    }

    /// A dipole model's sigma points go through the model as one batch of lanes.
    fn observe_sigma(
        &self,
        center: &SVector<f64, N>,
        plus: &SMatrix<f64, N, N>,
        minus: &SMatrix<f64, N, N>,
    ) -> Option<(SVector<f64, M>, SMatrix<f64, M, N>, SMatrix<f64, M, N>)> {
        let scene = Self::scene::<N>();
        observe_dipole_lanes(&self.model, scene, center, plus, minus).unwrap_or_else(|| {
            observe_each(center, plus, minus, |x| {
                scene_currents(&self.model, scene, x)
            })
        })
    }

    fn project(&self, x: &mut SVector<f64, N>) -> bool {
        let moved = project_object(&self.model.probe, self.reach, x, SPHERE_OBJECT);
        project_contrast(x, Self::scene::<N>().contrast) || moved
    }

    fn is_angle(&self, i: usize) -> bool {
        Self::scene::<N>().is_angle(i)
    }
}

/// A sphere near the corner of two insulating walls; x = (dx, dy, θc, d, θ, a), or with χ
/// appended (N = 7).
#[derive(Debug, Clone)]
pub struct CornerSystem<const M: usize> {
    /// The measurement model.
    pub model: MeasurementModel<M>,
    reach: f64,
}

impl<const M: usize> CornerSystem<M> {
    /// The system of a measurement model.
    pub fn new(model: MeasurementModel<M>) -> Self {
        let reach = probe_reach(&model.probe);
        Self { model, reach }
    }
}

impl<const M: usize> CornerSystem<M> {
    /// The scene of the N-state system: (dx, dy, θc, d, θ, a), or with χ.
    pub const fn scene<const N: usize>() -> &'static Scene {
        scene_of::<N>(&CORNER, &CORNER_CHI)
    }
}

/// Index of the corner's dx; dy and θc follow it.
const CORNER_WALLS: usize = CORNER.walls.expect("the corner scene has walls");
/// Index of the corner's sphere d; θ and a follow it.
const CORNER_OBJECT: usize = CORNER.object;

impl<const N: usize, const M: usize> System<N, M> for CornerSystem<M> {
    type Control = Control;

    fn propagate(&self, x: &SVector<f64, N>, u: &Control, dt: f64) -> SVector<f64, N> {
        let (w, o) = (CORNER_WALLS, CORNER_OBJECT);
        corner_step(x, u, dt, sin_cos(x[w + 2]), sin_cos(x[o + 1]))
    }

    /// The sigma points along the object's columns keep the centre's θc, and those along the
    /// radius's column (and the contrast's) its θ too.
    fn propagate_sigma(
        &self,
        center: &SVector<f64, N>,
        plus: &SMatrix<f64, N, N>,
        minus: &SMatrix<f64, N, N>,
        u: &Control,
        dt: f64,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
        let (w, o) = (CORNER_WALLS, CORNER_OBJECT);
        let heading = SharedSinCos::new(center[w + 2]);
        let bearing = SharedSinCos::new(center[o + 1]);
        propagate_each(center, plus, minus, |x| {
            corner_step(x, u, dt, heading.of(x[w + 2]), bearing.of(x[o + 1]))
        })
    }

    fn observe(&self, x: &SVector<f64, N>) -> Option<SVector<f64, M>> {
        scene_currents(&self.model, Self::scene::<N>(), x)
    }

    /// A dipole model's sigma points go through the model as one batch of lanes. Otherwise, the
    /// sigma points along the object's columns of the lower Cholesky factor (the walls come
    /// first in the state) keep the centre's walls: they share its wall term.
    fn observe_sigma(
        &self,
        center: &SVector<f64, N>,
        plus: &SMatrix<f64, N, N>,
        minus: &SMatrix<f64, N, N>,
    ) -> Option<(SVector<f64, M>, SMatrix<f64, M, N>, SMatrix<f64, M, N>)> {
        let scene = Self::scene::<N>();
        if let Some(batch) = observe_dipole_lanes(&self.model, scene, center, plus, minus) {
            return batch;
        }
        let walls_of = |x: &SVector<f64, N>| {
            scene
                .corner(x.as_slice())
                .expect("the corner scene has walls")
        };
        let shared_walls = walls_of(center);
        let shared = self.model.wall_term(&shared_walls);
        let observe = |x: &SVector<f64, N>| {
            if same_walls(&walls_of(x), &shared_walls) {
                scene_currents_beside(&self.model, scene, x, &shared)
            } else {
                scene_currents(&self.model, scene, x)
            }
        };
        observe_each(center, plus, minus, observe)
    }

    fn project(&self, x: &mut SVector<f64, N>) -> bool {
        let (w, o) = (CORNER_WALLS, CORNER_OBJECT);
        let scene = Self::scene::<N>();
        let Some(mut corner) = scene.corner(x.as_slice()) else {
            unreachable!("the corner scene has walls")
        };
        let walls = project_walls(&self.model.probe, self.reach, &mut corner);
        let sphere = project_object(&self.model.probe, self.reach, x, o);
        x[w] = corner.dx;
        x[w + 1] = corner.dy;
        x[w + 2] = corner.theta_c;
        let contrast = project_contrast(x, scene.contrast);
        walls || sphere || contrast
    }

    fn is_angle(&self, i: usize) -> bool {
        Self::scene::<N>().is_angle(i)
    }
}

/// Brings the sphere (d, θ, a) at offset `o` of a state into the physical domain; `true` if it
/// moved.
fn project_object<const N: usize, const M: usize>(
    probe: &crate::model::Probe<M>,
    reach: f64,
    x: &mut SVector<f64, N>,
    o: usize,
) -> bool {
    let (mut d, mut theta, mut a) = (x[o], x[o + 1], x[o + 2]);
    let moved = project_sphere(probe, reach, &mut d, &mut theta, &mut a);
    x[o] = d;
    x[o + 1] = theta;
    x[o + 2] = a;
    moved
}

/// Whether a state's object is physical for a batch fit (see [`StaticWorld::admissible`]): a
/// sphere clear of every electrode, and a contrast, if the scene has one, within its range.
fn object_admissible<const N: usize, const M: usize>(
    probe: &crate::model::Probe<M>,
    scene: &Scene,
    x: &SVector<f64, N>,
) -> bool {
    sphere_admissible(probe, scene, x, &scene.sphere(x.as_slice()))
}

/// Whether the state `x` of `scene` with its object replaced by `sphere` is admissible
/// ([`object_admissible`], for the sphere as given).
fn sphere_admissible<const N: usize, const M: usize>(
    probe: &crate::model::Probe<M>,
    scene: &Scene,
    x: &SVector<f64, N>,
    sphere: &crate::model::Sphere,
) -> bool {
    let in_range = scene
        .chi(x.as_slice())
        .is_none_or(|chi| (CONTRAST_RANGE.0..=CONTRAST_RANGE.1).contains(&chi));
    in_range && sphere_is_clear(probe, sphere)
}

/// h at the state `x` of `scene` with its object replaced by `sphere`, beside the wall term
/// `walls` of x's walls when it is made already (otherwise the model makes it, if the scene has
/// walls: the same numbers); `None` when h cannot be evaluated.
fn sphere_currents_beside<const N: usize, const M: usize>(
    model: &MeasurementModel<M>,
    scene: &Scene,
    x: &SVector<f64, N>,
    walls: Option<&SMatrix<f64, M, M>>,
    sphere: &crate::model::Sphere,
) -> Option<SVector<f64, M>> {
    let chi = scene.chi(x.as_slice());
    let world = crate::model::World::new(&[*sphere], scene.corner(x.as_slice()));
    match walls {
        Some(walls) => model.currents_beside(&world, walls, chi),
        None => match chi {
            Some(chi) => model.currents_with_contrast(&world, chi),
            None => model.currents(&world),
        },
    }
}

/// The object part (d, θ, a) at offset `o` of a state, moved from the first row to `pose`.
fn transport_object<const N: usize>(
    x0: &SVector<f64, N>,
    x: &mut SVector<f64, N>,
    o: usize,
    pose: &Pose,
) {
    let world = polar_point(x0[o], x0[o + 1]);
    let (d, theta) = polar_at(&world, pose);
    x[o] = d;
    x[o + 1] = theta;
    x[o + 2] = x0[o + 2];
}

/// The corner's walls (dx, dy, θc) of a state, moved from the first row to `pose` (see the
/// corner's [`StaticWorld`] impl).
fn transport_walls<const N: usize>(x0: &SVector<f64, N>, x: &mut SVector<f64, N>, pose: &Pose) {
    let w = CORNER_WALLS;
    let q = rotation(x0[w + 2]) * pose.position;
    x[w] = x0[w] - q.x;
    x[w + 1] = x0[w + 1] - q.y;
    x[w + 2] = wrap_angle(x0[w + 2] + pose.heading);
}

/// The object part at offset `o`, moved from `pose` back to the first row.
fn transport_object_back<const N: usize>(
    x: &SVector<f64, N>,
    x0: &mut SVector<f64, N>,
    o: usize,
    pose: &Pose,
) {
    let sensor = polar_point(x[o], x[o + 1]);
    let world = pose.sensor_to_world(&sensor);
    x0[o] = world.norm();
    x0[o + 1] = world.y.atan2(world.x);
    x0[o + 2] = x[o + 2];
}

impl<const N: usize, const M: usize> StaticWorld<N, M> for SphereSystem<M> {
    fn transport(&self, x0: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x = *x0;
        transport_object(x0, &mut x, SPHERE_OBJECT, pose);
        x
    }

    fn transport_back(&self, x: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x0 = *x;
        transport_object_back(x, &mut x0, SPHERE_OBJECT, pose);
        x0
    }

    fn object_offset(&self) -> usize {
        SPHERE_OBJECT
    }

    fn observe_sphere_beside(
        &self,
        _background: &Background<M>,
        x: &SVector<f64, N>,
        sphere: &crate::model::Sphere,
    ) -> Option<SVector<f64, M>> {
        sphere_currents_beside(&self.model, Self::scene::<N>(), x, None, sphere)
    }

    fn sphere_admissible(&self, x: &SVector<f64, N>, sphere: &crate::model::Sphere) -> bool {
        sphere_admissible(&self.model.probe, Self::scene::<N>(), x, sphere)
    }

    fn admissible(&self, x: &SVector<f64, N>) -> bool {
        object_admissible(&self.model.probe, Self::scene::<N>(), x)
    }

    fn contrast_index(&self) -> Option<usize> {
        Self::scene::<N>().contrast
    }
}

/// The corner frame has the first row's sensor at its origin with heading θc₀; the sensor at a
/// later pose (p, ψ) sits at Rot(θc₀) p with heading θc₀ + ψ, so the walls read
/// dx = dx₀ − (Rot(θc₀) p)_X, dy = dy₀ − (Rot(θc₀) p)_Y, θc = θc₀ + ψ.
impl<const N: usize, const M: usize> StaticWorld<N, M> for CornerSystem<M> {
    fn transport(&self, x0: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let mut x = *x0;
        transport_walls(x0, &mut x, pose);
        transport_object(x0, &mut x, CORNER_OBJECT, pose);
        x
    }

    fn transport_back(&self, x: &SVector<f64, N>, pose: &Pose) -> SVector<f64, N> {
        let w = CORNER_WALLS;
        let mut x0 = *x;
        x0[w + 2] = wrap_angle(x[w + 2] - pose.heading);
        let q = rotation(x0[w + 2]) * pose.position;
        x0[w] = x[w] + q.x;
        x0[w + 1] = x[w + 1] + q.y;
        transport_object_back(x, &mut x0, CORNER_OBJECT, pose);
        x0
    }

    fn object_offset(&self) -> usize {
        CORNER_OBJECT
    }

    fn background(&self, x: &SVector<f64, N>) -> Background<M> {
        Self::scene::<N>()
            .corner(x.as_slice())
            .map(|corner| self.model.wall_term(&corner))
    }

    fn observe_beside(
        &self,
        background: &Background<M>,
        x: &SVector<f64, N>,
    ) -> Option<SVector<f64, M>> {
        match background {
            Some(walls) => scene_currents_beside(&self.model, Self::scene::<N>(), x, walls),
            None => System::<N, M>::observe(self, x),
        }
    }

    fn observe_sphere_beside(
        &self,
        background: &Background<M>,
        x: &SVector<f64, N>,
        sphere: &crate::model::Sphere,
    ) -> Option<SVector<f64, M>> {
        let scene = Self::scene::<N>();
        sphere_currents_beside(&self.model, scene, x, background.as_ref(), sphere)
    }

    fn foreground(&self, x: &SVector<f64, N>, sphere: &crate::model::Sphere) -> Foreground<M> {
        let world = crate::model::World::new(&[*sphere], None);
        let chi = Self::scene::<N>().chi(x.as_slice());
        Some(self.model.objects_resistance(&world, chi))
    }

    fn observe_amid(
        &self,
        foreground: &Foreground<M>,
        x: &SVector<f64, N>,
        sphere: &crate::model::Sphere,
    ) -> Option<SVector<f64, M>> {
        let corner = Self::scene::<N>().corner(x.as_slice());
        match (foreground, corner) {
            (Some(objects), Some(corner)) => self
                .model
                .currents_amid(objects, &self.model.wall_term(&corner)),
            _ => self.observe_sphere_beside(&None, x, sphere),
        }
    }

    /// The object (and the contrast) of `x` stay; the walls of `moved` are moved as
    /// [`StaticWorld::transport`] moves them.
    fn transport_others(
        &self,
        moved: &SVector<f64, N>,
        x: &SVector<f64, N>,
        pose: &Pose,
    ) -> SVector<f64, N> {
        let mut moved_x = *x;
        transport_walls(moved, &mut moved_x, pose);
        moved_x
    }

    fn sphere_admissible(&self, x: &SVector<f64, N>, sphere: &crate::model::Sphere) -> bool {
        sphere_admissible(&self.model.probe, Self::scene::<N>(), x, sphere)
    }

    fn admissible(&self, x: &SVector<f64, N>) -> bool {
        object_admissible(&self.model.probe, Self::scene::<N>(), x)
    }

    fn contrast_index(&self) -> Option<usize> {
        Self::scene::<N>().contrast
    }
}
