//! The state layouts of the scenes (SPEC §1, §3): which states a scene estimates, in which order,
//! and which of them are angles.

use serde::Deserialize;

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

/// Sphere and cube state names, in state order.
pub const SPHERE_STATES: [&str; 3] = ["d", "theta", "a"];
/// Corner state names, in state order.
pub const CORNER_STATES: [&str; 6] = ["dx", "dy", "theta_c", "d", "theta", "a"];
/// Sphere and cube state names with the contrast χ = (γs − γ)/(γs + 2γ) estimated.
pub const SPHERE_CHI_STATES: [&str; 4] = ["d", "theta", "a", "chi"];
/// Corner state names with the contrast χ estimated.
pub const CORNER_CHI_STATES: [&str; 7] = ["dx", "dy", "theta_c", "d", "theta", "a", "chi"];

impl SceneKind {
    /// Its name as written in a scenario.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Cube => "cube",
            Self::Corner => "corner",
        }
    }

    /// The state names, in state order.
    pub fn state_names(self) -> &'static [&'static str] {
        match self {
            Self::Sphere | Self::Cube => &SPHERE_STATES,
            Self::Corner => &CORNER_STATES,
        }
    }

    /// Whether state `index` is an angle (wrapped to (−π, π]). The contrast χ, appended after
    /// the scene's own states when it is estimated, is not.
    pub fn is_angle(self, index: usize) -> bool {
        matches!(
            self.state_names().get(index),
            Some(&"theta") | Some(&"theta_c")
        )
    }

    /// The state names with the object's contrast χ appended when it is estimated.
    pub fn state_names_with(self, estimate_contrast: bool) -> &'static [&'static str] {
        match (self, estimate_contrast) {
            (_, false) => self.state_names(),
            (Self::Sphere | Self::Cube, true) => &SPHERE_CHI_STATES,
            (Self::Corner, true) => &CORNER_CHI_STATES,
        }
    }

    /// Index of the sphere's d in the state; θ and a follow it.
    pub fn sphere_offset(self) -> usize {
        match self {
            Self::Sphere | Self::Cube => 0,
            Self::Corner => 3,
        }
    }

    /// Whether the state includes walls (dx, dy, θc at indices 0..3).
    pub fn has_walls(self) -> bool {
        self == Self::Corner
    }
}
