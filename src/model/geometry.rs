//! Geometry of a scene in the sensor frame of SPEC §1: the electrodes of the probe, a sphere
//! described by its centre and radius, the corner of two insulating walls, and the [`World`]
//! the probe sees, a list of spheres and the walls as data.

use nalgebra::{Rotation2, Vector2};

/// One spherical electrode of effective radius `radius` centred at `position` (sensor frame, z = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Electrode {
    /// Centre p_i = (x_i, y_i) in the sensor frame (m).
    pub position: Vector2<f64>,
    /// Effective radius r_i (m).
    pub radius: f64,
}

impl Electrode {
    /// An electrode centred at (x, y) with radius r.
    #[inline]
    pub fn new(x: f64, y: f64, radius: f64) -> Self {
        Self {
            position: Vector2::new(x, y),
            radius,
        }
    }
}

/// A probe with the emitter E0 and `M` receivers E1..EM (so M + 1 electrodes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe<const M: usize> {
    /// E0, held at V_g + U.
    pub emitter: Electrode,
    /// E1..EM, sharing the potential V_g.
    pub receivers: [Electrode; M],
}

impl<const M: usize> Probe<M> {
    /// Builds a probe from electrodes listed E0 first; `None` unless there are exactly M + 1.
    pub fn from_slice(electrodes: &[Electrode]) -> Option<Self> {
        let (emitter, rest) = electrodes.split_first()?;
        let receivers: [Electrode; M] = rest.try_into().ok()?;
        Some(Self {
            emitter: *emitter,
            receivers,
        })
    }

    /// Electrode i (0 is the emitter).
    #[inline]
    pub fn electrode(&self, i: usize) -> &Electrode {
        if i == 0 {
            &self.emitter
        } else {
            &self.receivers[i - 1]
        }
    }

    /// All M + 1 electrodes, E0 first.
    #[inline]
    pub fn electrodes(&self) -> impl Iterator<Item = &Electrode> + '_ {
        std::iter::once(&self.emitter).chain(self.receivers.iter())
    }
}

/// Conductivity of the object: finite γs ≥ 0 (0 is an insulator) or a perfect conductor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObjectConductivity {
    /// γs in S/m, γs ≥ 0.
    Finite(f64),
    /// γs = ∞.
    Perfect,
}

impl ObjectConductivity {
    /// From a TOML number, where `inf` is the perfect conductor.
    pub fn from_value(value: f64) -> Self {
        if value.is_infinite() {
            Self::Perfect
        } else {
            Self::Finite(value)
        }
    }

    /// Multipole coefficient κ_l = l(γ − γs) / (l γs + (l + 1) γ), and −1 for a perfect conductor.
    pub fn kappa(self, order: usize, medium_conductivity: f64) -> f64 {
        let l = order as f64;
        match self {
            Self::Perfect => -1.0,
            Self::Finite(gs) => {
                l * (medium_conductivity - gs) / (l * gs + (l + 1.0) * medium_conductivity)
            }
        }
    }

    /// The dipole contrast factor χ = (γs − γ)/(γs + 2γ) of the paper (Rasnow); 1 for a perfect conductor.
    pub fn contrast(self, medium_conductivity: f64) -> f64 {
        -self.kappa(1, medium_conductivity)
    }
}

/// The geometry of a sphere: radius `radius` centred at `center` (sensor frame). Its
/// conductivity is given beside it, since a scene fixes it once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre c (m).
    pub center: Vector2<f64>,
    /// Radius a (m).
    pub radius: f64,
}

impl Sphere {
    /// The sphere of the state (d, θ, a): c = (d cos θ, d sin θ).
    #[inline]
    pub fn from_polar(d: f64, theta: f64, radius: f64) -> Self {
        Self {
            center: super::trig::polar_point(d, theta),
            radius,
        }
    }
}

/// Two insulating walls X = dx and Y = dy of the corner frame; the sensor origin is at (0, 0)
/// of that frame with heading θc (CCW from +X to the sensor's +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Distance to wall x along +X (m).
    pub dx: f64,
    /// Distance to wall y along +Y (m).
    pub dy: f64,
    /// Heading θc (rad).
    pub theta_c: f64,
}

impl Corner {
    /// Rot(θc), sensor frame to corner frame.
    #[inline]
    pub fn rotation(&self) -> Rotation2<f64> {
        super::trig::rotation(self.theta_c)
    }

    /// P = Rot(θc) p: a sensor-frame point in the corner frame.
    #[inline]
    pub fn to_corner_frame(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.rotation() * p
    }

    /// The inverse map, corner frame to sensor frame: p = Rot(−θc) P.
    #[inline]
    pub fn to_sensor_frame(&self, p: &Vector2<f64>) -> Vector2<f64> {
        super::trig::rotation(-self.theta_c) * p
    }

    /// Smallest margin, over electrodes, of `min(dx − X_i, dy − Y_i) − r_i`; negative when an
    /// electrode pokes through a wall (SPEC §4 domain: every electrode at least its radius inside).
    pub fn clearance<const M: usize>(&self, probe: &Probe<M>) -> f64 {
        let rotation = self.rotation();
        probe
            .electrodes()
            .map(|e| {
                let p = rotation * e.position;
                (self.dx - p.x).min(self.dy - p.y) - e.radius
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// Most spheres a [`World`] holds.
pub const MAX_SPHERES: usize = 4;

/// What the probe sees, in its sensor frame: up to [`MAX_SPHERES`] spheres (of the model's
/// conductivity, or of one given contrast) and, optionally, the corner of two insulating walls.
/// Held inline, so that building one for an evaluation allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct World {
    spheres: [Sphere; MAX_SPHERES],
    count: usize,
    /// The walls, if any.
    pub corner: Option<Corner>,
}

impl World {
    /// Free space: no object, no walls.
    pub const EMPTY: Self = Self {
        spheres: [Sphere {
            center: Vector2::new(0.0, 0.0),
            radius: 0.0,
        }; MAX_SPHERES],
        count: 0,
        corner: None,
    };

    /// The spheres `spheres` and the walls `corner`.
    ///
    /// # Panics
    /// With more than [`MAX_SPHERES`] spheres.
    #[inline]
    pub fn new(spheres: &[Sphere], corner: Option<Corner>) -> Self {
        assert!(
            spheres.len() <= MAX_SPHERES,
            "a world holds at most {MAX_SPHERES} spheres"
        );
        let mut world = Self {
            corner,
            ..Self::EMPTY
        };
        world.spheres[..spheres.len()].copy_from_slice(spheres);
        world.count = spheres.len();
        world
    }

    /// The spheres, in order.
    #[inline]
    pub fn spheres(&self) -> &[Sphere] {
        &self.spheres[..self.count]
    }

    /// The spheres, to move them.
    pub fn spheres_mut(&mut self) -> &mut [Sphere] {
        &mut self.spheres[..self.count]
    }
}
