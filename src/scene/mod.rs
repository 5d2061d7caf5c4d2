//! Scenes: each scene's one definition (its states, angles, world and drawn geometry) and the
//! process and measurement models that a scene hands to the generic filter. `sphere` and `cube`
//! estimate (d, θ, a); `corner` estimates (dx, dy, θc, d, θ, a); any of them may add χ.

pub mod definition;
pub mod domain;
pub mod systems;

pub use definition::{
    Body, CORNER, CORNER_CHI, CORNER_CHI_STATES, CORNER_STATES, CUBE, CUBE_CHI, Drawn, SCENES,
    SPHERE, SPHERE_CHI, SPHERE_CHI_STATES, SPHERE_STATES, Scene, SceneKind, Shape, StateDef,
};
pub use systems::{Control, CornerSystem, SphereSystem};
