//! The scenes, one definition each (SPEC §1, §3). A [`Scene`] is everything the rest of the
//! program knows of a scene kind, with or without the contrast χ estimated: its states in order
//! (name, unit, whether an angle), where the object (d, θ, a), the walls (dx, dy, θc) and χ sit in
//! the state, its body (how the truth is drawn and what the scenario gives), the error metrics
//! against the truth, the [`World`] a state describes (spheres and walls as data, for the
//! measurement model and the simulator) and the [`Shape`]s the sinks draw. The validator, the
//! simulator, the run and the sinks ask the scene; none of them branches on its kind. The
//! [`with_system!`](crate::with_system) macro beside it picks the filter's system and state size.

use crate::model::{Corner, Pose, Sphere, World, wrap_angle};
use nalgebra::Vector2;
use serde::Deserialize;
use std::ops::Range;

/// The kind of scene a scenario describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// A sphere; state (d, θ, a).
    Sphere,
    /// A cube estimated as its equivalent sphere; state (d, θ, a), reported with a/side.
    Cube,
    /// A walled corner and a sphere; state (dx, dy, θc, d, θ, a).
    Corner,
}

impl SceneKind {
    /// Its name as written in a scenario.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Cube => "cube",
            Self::Corner => "corner",
        }
    }

    /// The scene's definition, with the object's contrast χ estimated or not.
    pub fn scene(self, estimate_contrast: bool) -> &'static Scene {
        match (self, estimate_contrast) {
            (Self::Sphere, false) => &SPHERE,
            (Self::Sphere, true) => &SPHERE_CHI,
            (Self::Cube, false) => &CUBE,
            (Self::Cube, true) => &CUBE_CHI,
            (Self::Corner, false) => &CORNER,
            (Self::Corner, true) => &CORNER_CHI,
        }
    }
}

/// One state of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateDef {
    /// Its name in scenarios and output columns.
    pub name: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// Whether it is an angle (wrapped to (−π, π]).
    pub angle: bool,
}

const fn state(name: &'static str, unit: &'static str, angle: bool) -> StateDef {
    StateDef { name, unit, angle }
}

/// Distance from the sensor to wall x, along +X of the corner frame.
const DX: StateDef = state("dx", "m", false);
/// Distance to wall y, along +Y.
const DY: StateDef = state("dy", "m", false);
/// Heading of the sensor in the corner frame.
const THETA_C: StateDef = state("theta_c", "rad", true);
/// Distance from the sensor origin to the object centre.
const D: StateDef = state("d", "m", false);
/// Bearing of the object centre.
const THETA: StateDef = state("theta", "rad", true);
/// Radius of the (equivalent) sphere.
const A: StateDef = state("a", "m", false);
/// The object's contrast χ = (γs − γ)/(γs + 2γ).
const CHI: StateDef = state("chi", "1", false);

const SPHERE_DEFS: [StateDef; 3] = [D, THETA, A];
const SPHERE_CHI_DEFS: [StateDef; 4] = [D, THETA, A, CHI];
const CORNER_DEFS: [StateDef; 6] = [DX, DY, THETA_C, D, THETA, A];
const CORNER_CHI_DEFS: [StateDef; 7] = [DX, DY, THETA_C, D, THETA, A, CHI];

/// The names of states, in order.
const fn names<const N: usize>(states: &[StateDef; N]) -> [&'static str; N] {
    let mut out = [""; N];
    let mut i = 0;
    while i < N {
        out[i] = states[i].name;
        i += 1;
    }
    out
}

/// Sphere and cube state names, in state order.
pub const SPHERE_STATES: [&str; 3] = names(&SPHERE_DEFS);
/// Corner state names, in state order.
pub const CORNER_STATES: [&str; 6] = names(&CORNER_DEFS);
/// Sphere and cube state names with the contrast χ = (γs − γ)/(γs + 2γ) estimated.
pub const SPHERE_CHI_STATES: [&str; 4] = names(&SPHERE_CHI_DEFS);
/// Corner state names with the contrast χ estimated.
pub const CORNER_CHI_STATES: [&str; 7] = names(&CORNER_CHI_DEFS);

/// What the object is: how its truth is drawn and what a scenario says of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    /// A sphere, drawn as its circle.
    Sphere,
    /// A cube of side `object.side`, estimated as its equivalent sphere; its truth is drawn as a
    /// square with faces aligned with the world axes.
    Cube,
}

/// A scene: its states and where each part of the world sits among them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scene {
    /// The kind, as a scenario names it.
    pub kind: SceneKind,
    /// The states, in order.
    pub states: &'static [StateDef],
    /// Their names, in order.
    pub names: &'static [&'static str],
    /// Index of the object's d; θ and a follow it.
    pub object: usize,
    /// Index of the walls' dx, when the scene has walls; dy and θc follow it.
    pub walls: Option<usize>,
    /// Index of the object's contrast χ, when it is estimated.
    pub contrast: Option<usize>,
    /// What the object is.
    pub body: Body,
}

/// `sphere`: (d, θ, a).
pub const SPHERE: Scene = Scene {
    kind: SceneKind::Sphere,
    states: &SPHERE_DEFS,
    names: &SPHERE_STATES,
    object: 0,
    walls: None,
    contrast: None,
    body: Body::Sphere,
};
/// `sphere` with χ: (d, θ, a, χ).
pub const SPHERE_CHI: Scene = Scene {
    states: &SPHERE_CHI_DEFS,
    names: &SPHERE_CHI_STATES,
    contrast: Some(3),
    ..SPHERE
};
/// `cube`: its equivalent sphere (d, θ, a).
pub const CUBE: Scene = Scene {
    kind: SceneKind::Cube,
    body: Body::Cube,
    ..SPHERE
};
/// `cube` with χ.
pub const CUBE_CHI: Scene = Scene {
    kind: SceneKind::Cube,
    body: Body::Cube,
    ..SPHERE_CHI
};
/// `corner`: (dx, dy, θc, d, θ, a).
pub const CORNER: Scene = Scene {
    kind: SceneKind::Corner,
    states: &CORNER_DEFS,
    names: &CORNER_STATES,
    object: 3,
    walls: Some(0),
    contrast: None,
    body: Body::Sphere,
};
/// `corner` with χ: (dx, dy, θc, d, θ, a, χ).
pub const CORNER_CHI: Scene = Scene {
    states: &CORNER_CHI_DEFS,
    names: &CORNER_CHI_STATES,
    contrast: Some(6),
    ..CORNER
};

/// Every scene, each kind without and with χ.
pub const SCENES: [&Scene; 6] = [&SPHERE, &SPHERE_CHI, &CUBE, &CUBE_CHI, &CORNER, &CORNER_CHI];

/// A drawn piece of a scene, in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A sphere: its centre and radius.
    Circle {
        /// Centre (m).
        center: Vector2<f64>,
        /// Radius (m).
        radius: f64,
    },
    /// A cube seen from above.
    Square {
        /// Centre (m).
        center: Vector2<f64>,
        /// Side (m).
        side: f64,
        /// Angle of its faces to the sensor's x axis (rad).
        angle: f64,
    },
    /// Two insulating walls, as the corner they meet at.
    Walls(Corner),
}

/// Which object a drawing shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drawn {
    /// An estimate: the equivalent sphere.
    Estimate,
    /// The truth: the object itself, of the scenario's `side` (a cube), with the sensor's
    /// heading `heading` in the world frame (a cube's faces are aligned with the world axes).
    Truth {
        /// The cube's side, if the scenario gives one.
        side: Option<f64>,
        /// The sensor's heading in the world frame (rad).
        heading: f64,
    },
}

impl Scene {
    /// Its name as written in a scenario.
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }

    /// Number of states n.
    pub const fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether the scene has no states (none has).
    pub const fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Whether state `index` is an angle (wrapped to (−π, π]).
    #[inline]
    pub fn is_angle(&self, index: usize) -> bool {
        self.states.get(index).is_some_and(|s| s.angle)
    }

    /// The indices of the object's (d, θ, a).
    pub fn object_states(&self) -> Range<usize> {
        self.object..self.object + 3
    }

    /// The object's sphere in a state: centre (d cos θ, d sin θ) and radius a.
    #[inline]
    pub fn sphere(&self, state: &[f64]) -> Sphere {
        let o = self.object;
        Sphere::from_polar(state[o], state[o + 1], state[o + 2])
    }

    /// The object's centre in the sensor frame.
    pub fn center(&self, state: &[f64]) -> Vector2<f64> {
        self.sphere(state).center
    }

    /// The object's radius a.
    pub fn radius(&self, state: &[f64]) -> f64 {
        state[self.object + 2]
    }

    /// The walls of a state, if the scene has walls.
    #[inline]
    pub fn corner(&self, state: &[f64]) -> Option<Corner> {
        self.walls.map(|w| Corner {
            dx: state[w],
            dy: state[w + 1],
            theta_c: state[w + 2],
        })
    }

    /// The contrast χ of a state, if the scene estimates it.
    #[inline]
    pub fn chi(&self, state: &[f64]) -> Option<f64> {
        self.contrast.map(|c| state[c])
    }

    /// The world a state describes, in its sensor frame: the object's sphere and the walls.
    #[inline]
    pub fn world(&self, state: &[f64]) -> World {
        World::new(&[self.sphere(state)], self.corner(state))
    }

    /// Writes the geometry of `world` (as [`Scene::world`] makes it) into `state`: the object
    /// as (|c|, atan2 c, a) and the walls. The contrast, if any, is left as it is.
    pub fn set_world(&self, world: &World, state: &mut [f64]) {
        let o = self.object;
        if let Some(sphere) = world.spheres().first() {
            let c = sphere.center;
            state[o] = c.norm();
            state[o + 1] = wrap_angle(c.y.atan2(c.x));
            state[o + 2] = sphere.radius;
        }
        if let (Some(w), Some(corner)) = (self.walls, &world.corner) {
            state[w] = corner.dx;
            state[w + 1] = corner.dy;
            state[w + 2] = corner.theta_c;
        }
    }

    /// The sensor's pose in the frame the world is drawn in, when the state fixes it: with walls,
    /// the corner-anchored frame (the corner at the origin, walls along X = 0 and Y = 0), where
    /// the sensor sits at (−dx, −dy) with heading θc. `None` when the world frame is the sensor
    /// frame at the first row, which the controls dead-reckon.
    pub fn anchored_pose(&self, state: &[f64]) -> Option<Pose> {
        self.corner(state).map(|c| Pose {
            position: Vector2::new(-c.dx, -c.dy),
            heading: c.theta_c,
        })
    }

    /// The title of the world view.
    pub fn world_frame(&self) -> &'static str {
        if self.walls.is_some() {
            "Corner frame (corner at 0, 0)"
        } else {
            "World frame (sensor frame at t = 0)"
        }
    }

    /// Estimate minus truth of state `index`, angles wrapped to (−π, π].
    pub fn state_error(&self, index: usize, estimate: f64, truth: f64) -> f64 {
        let e = estimate - truth;
        if self.is_angle(index) {
            wrap_angle(e)
        } else {
            e
        }
    }

    /// Distance between the estimated and the true object centres (m).
    pub fn position_error(&self, state: &[f64], truth: &[f64]) -> f64 {
        (self.center(state) - self.center(truth)).norm()
    }

    /// The object as drawn: the equivalent sphere's circle, or the true cube's square.
    pub fn object_shape(&self, state: &[f64], drawn: Drawn) -> Shape {
        let center = self.center(state);
        match (self.body, drawn) {
            (
                Body::Cube,
                Drawn::Truth {
                    side: Some(side),
                    heading,
                },
            ) => Shape::Square {
                center,
                side,
                angle: -heading,
            },
            _ => Shape::Circle {
                center,
                radius: self.radius(state),
            },
        }
    }

    /// Everything drawn of a state in the sensor frame: the object, then the walls if any.
    pub fn shapes(&self, state: &[f64], drawn: Drawn) -> Vec<Shape> {
        let mut shapes = vec![self.object_shape(state, drawn)];
        shapes.extend(self.corner(state).map(Shape::Walls));
        shapes
    }
}

/// Runs `$body` with the filter's system of `$scene` (a `&Scene`) for the measurement model
/// `$model` bound to `$system`, and its state size bound to the const `$n`: the one dispatch from
/// a scene to the monomorphised filter. A new scene adds its arm here.
#[macro_export]
macro_rules! with_system {
    ($scene:expr, $model:expr, $n:ident, $system:ident => $body:expr) => {{
        let scene: &$crate::scene::Scene = $scene;
        match (scene.kind, scene.contrast.is_some()) {
            ($crate::scene::SceneKind::Sphere | $crate::scene::SceneKind::Cube, false) => {
                const $n: usize = $crate::scene::SPHERE.len();
                let $system = $crate::scene::SphereSystem::new($model);
                $body
            }
            ($crate::scene::SceneKind::Sphere | $crate::scene::SceneKind::Cube, true) => {
                const $n: usize = $crate::scene::SPHERE_CHI.len();
                let $system = $crate::scene::SphereSystem::new($model);
                $body
            }
            ($crate::scene::SceneKind::Corner, false) => {
                const $n: usize = $crate::scene::CORNER.len();
                let $system = $crate::scene::CornerSystem::new($model);
                $body
            }
            ($crate::scene::SceneKind::Corner, true) => {
                const $n: usize = $crate::scene::CORNER_CHI.len();
                let $system = $crate::scene::CornerSystem::new($model);
                $body
            }
        }
    }};
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every definition is consistent: the object's states are (d, θ, a) at `object`, the walls
    /// (dx, dy, θc) at `walls`, χ last at `contrast`, and nothing else.
    #[test]
    fn every_scene_places_its_parts_where_it_says() {
        for scene in SCENES {
            let names: Vec<&str> = scene.states.iter().map(|s| s.name).collect();
            assert_eq!(names, scene.names, "{}", scene.name());
            assert_eq!(&scene.names[scene.object_states()], ["d", "theta", "a"]);
            let mut covered = 3;
            if let Some(w) = scene.walls {
                assert_eq!(&scene.names[w..w + 3], ["dx", "dy", "theta_c"]);
                covered += 3;
            }
            if let Some(c) = scene.contrast {
                assert_eq!(c, scene.len() - 1);
                assert_eq!(scene.names[c], "chi");
                covered += 1;
            }
            assert_eq!(covered, scene.len(), "{}", scene.name());
            assert_eq!(scene.kind.scene(scene.contrast.is_some()), scene);
        }
    }

    #[test]
    fn angles_are_the_bearings_and_headings() {
        let angles: Vec<&str> = CORNER_CHI
            .states
            .iter()
            .enumerate()
            .filter(|(i, _)| CORNER_CHI.is_angle(*i))
            .map(|(_, s)| s.name)
            .collect();
        assert_eq!(angles, ["theta_c", "theta"]);
        assert!(!SPHERE.is_angle(3));
    }

    #[test]
    fn a_state_round_trips_through_its_world() {
        let state = [0.4, 0.2, 0.1, 0.25, -0.3, 0.02, 0.5];
        let world = CORNER_CHI.world(&state);
        let mut back = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5];
        CORNER_CHI.set_world(&world, &mut back);
        for (a, b) in state.iter().zip(&back) {
            assert!((a - b).abs() < 1e-15, "{state:?} {back:?}");
        }
    }
}
