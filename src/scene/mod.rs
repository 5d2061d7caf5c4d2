//! Scenes: the state layout and the process and measurement models that a scene hands to the
//! generic filter. `sphere` and `cube` estimate (d, θ, a); `corner` estimates (dx, dy, θc, d, θ, a).

pub mod domain;
pub mod layout;
pub mod systems;

pub use layout::{CORNER_STATES, SPHERE_STATES, SceneKind};
pub use systems::{Control, CornerSystem, SphereSystem};
