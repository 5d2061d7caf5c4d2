//! The full U–I measurement model of SPEC §2: R = A + S + Wx + Wy + C and I = R⁻¹(U·1), with the
//! free-space part and the multipole coefficients computed once per scene so that an evaluation
//! allocates nothing.

use super::geometry::{Corner, ObjectConductivity, Probe, World};
use super::kernel::{
    free_space_resistance, legendre_coefficients, sphere_resistance_with_kappa, wall_resistance,
};
use nalgebra::{SMatrix, SVector};

pub use super::kernel::MAX_MULTIPOLE_ORDER;

/// Receiver currents I = R⁻¹ (U·1) of a resistance matrix R (A, collected, positive);
/// `None` when R is not positive definite.
pub fn currents_from_resistance<const M: usize>(
    resistance: SMatrix<f64, M, M>,
    voltage: f64,
) -> Option<SVector<f64, M>> {
    solve_spd(resistance, SVector::<f64, M>::repeat(voltage))
}

/// Solves A x = b for a small symmetric positive definite A by an in-place LDLᵀ factorisation
/// (L unit lower triangular, D diagonal; the lower triangle of A read) and two triangular
/// solves; `None` when a pivot d_j is not positive. No square roots, and one division a column:
/// the dependent chain through the factorisation is short, which is what a 1–8 receiver solve
/// costs.
pub fn solve_spd<const M: usize>(
    mut a: SMatrix<f64, M, M>,
    mut b: SVector<f64, M>,
) -> Option<SVector<f64, M>> {
    // Column j of the factor: d_j = a_jj − Σ_k l_jk (l_jk d_k), l_ij = (a_ij − Σ_k l_ik (l_jk d_k)) / d_j.
    let mut inverse_pivot = [0.0; M];
    let mut scaled = [0.0; M];
    for j in 0..M {
        let mut pivot = a[(j, j)];
        for k in 0..j {
            scaled[k] = a[(j, k)] * a[(k, k)];
            pivot -= a[(j, k)] * scaled[k];
        }
        if pivot.is_nan() || pivot <= 0.0 {
            return None;
        }
        a[(j, j)] = pivot;
        let inverse = 1.0 / pivot;
        inverse_pivot[j] = inverse;
        for i in j + 1..M {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= a[(i, k)] * scaled[k];
            }
            a[(i, j)] = v * inverse;
        }
    }
    for i in 0..M {
        let mut v = b[i];
        for k in 0..i {
            v -= a[(i, k)] * b[k];
        }
        b[i] = v;
    }
    for i in (0..M).rev() {
        let mut v = b[i] * inverse_pivot[i];
        for k in i + 1..M {
            v -= a[(k, i)] * b[k];
        }
        b[i] = v;
    }
    Some(b)
}

/// A probe in a medium with a given object conductivity and multipole order: evaluates R and I
/// for any [`World`] (spheres and walls). Construction precomputes the free-space term and κ_l.
#[derive(Debug, Clone)]
pub struct MeasurementModel<const M: usize> {
    /// The probe, E0 first.
    pub probe: Probe<M>,
    /// Water conductivity γ (S/m).
    pub medium_conductivity: f64,
    /// Emitter voltage U (V).
    pub voltage: f64,
    /// Object conductivity γs.
    pub object_conductivity: ObjectConductivity,
    /// Multipole order L.
    pub order: usize,
    /// Per-receiver amplifier gains g_a: the measured current is g_a I_a (1 for an ideal probe).
    pub gains: SVector<f64, M>,
    kappa: [f64; MAX_MULTIPOLE_ORDER],
    bonnet: ([f64; MAX_MULTIPOLE_ORDER], [f64; MAX_MULTIPOLE_ORDER]),
    free_space: SMatrix<f64, M, M>,
}

impl<const M: usize> MeasurementModel<M> {
    /// Builds the model; `order` is clamped to 1..=[`MAX_MULTIPOLE_ORDER`].
    pub fn new(
        probe: Probe<M>,
        medium_conductivity: f64,
        voltage: f64,
        object_conductivity: ObjectConductivity,
        order: usize,
    ) -> Self {
        let order = order.clamp(1, MAX_MULTIPOLE_ORDER);
        let mut kappa = [0.0; MAX_MULTIPOLE_ORDER];
        for (l, k) in kappa.iter_mut().enumerate().take(order) {
            *k = object_conductivity.kappa(l + 1, medium_conductivity);
        }
        let free_space = free_space_resistance(&probe, medium_conductivity);
        let bonnet = legendre_coefficients();
        Self {
            probe,
            medium_conductivity,
            voltage,
            object_conductivity,
            order,
            gains: SVector::repeat(1.0),
            kappa,
            bonnet,
            free_space,
        }
    }

    /// κ_1..κ_L.
    pub fn kappa(&self) -> &[f64] {
        &self.kappa[..self.order]
    }

    /// The free-space resistance matrix (no object, no walls).
    pub fn free_space_resistance(&self) -> SMatrix<f64, M, M> {
        self.free_space
    }

    /// R = A + S + Wx + Wy + C for a world: the free space, every sphere's S and the walls.
    pub fn resistance(&self, world: &World) -> SMatrix<f64, M, M> {
        self.resistance_with_kappa(world, self.kappa())
    }

    /// R with the spheres' multipole coefficients κ_1..κ_L given.
    fn resistance_with_kappa(&self, world: &World, kappa: &[f64]) -> SMatrix<f64, M, M> {
        let walls = world.corner.as_ref().map(|corner| self.wall_term(corner));
        self.resistance_beside(world, walls.as_ref(), kappa)
    }

    /// The walls' part Wx + Wy + C of R. It does not depend on the spheres, so that worlds with
    /// the same walls can share it (see [`MeasurementModel::currents_beside`]).
    pub fn wall_term(&self, corner: &Corner) -> SMatrix<f64, M, M> {
        wall_resistance(&self.probe, self.medium_conductivity, corner)
    }

    /// R = A + S + W with the wall term W already made (that of `world.corner`), added in the
    /// order [`MeasurementModel::resistance`] adds it, so that R is the same to the bit.
    fn resistance_beside(
        &self,
        world: &World,
        walls: Option<&SMatrix<f64, M, M>>,
        kappa: &[f64],
    ) -> SMatrix<f64, M, M> {
        let mut r = self.objects_term(world, kappa);
        if let Some(walls) = walls {
            r += walls;
        }
        r
    }

    /// A + ΣS: R without the walls, the spheres' terms added to the free space one by one.
    fn objects_term(&self, world: &World, kappa: &[f64]) -> SMatrix<f64, M, M> {
        let mut r = self.free_space;
        for sphere in world.spheres() {
            r += sphere_resistance_with_kappa(
                &self.probe,
                self.medium_conductivity,
                sphere,
                kappa,
                (&self.bonnet.0, &self.bonnet.1),
            );
        }
        r
    }

    /// A + ΣS of a world's spheres (its walls left out) through the model's conductivity or,
    /// when `chi` is given, through that contrast: the part of R that worlds with the same
    /// spheres and other walls share (see [`MeasurementModel::currents_amid`]).
    pub fn objects_resistance(&self, world: &World, chi: Option<f64>) -> SMatrix<f64, M, M> {
        match chi {
            Some(chi) => {
                let kappa = self.kappa_of_contrast(chi);
                self.objects_term(world, &kappa[..self.order])
            }
            None => self.objects_term(world, self.kappa()),
        }
    }

    /// The currents of R = `objects` + `walls`, the parts made by
    /// [`MeasurementModel::objects_resistance`] and [`MeasurementModel::wall_term`]: added in
    /// the order [`MeasurementModel::resistance`] adds them, so the same numbers as
    /// [`MeasurementModel::currents`] of that world, without making the spheres' terms again.
    pub fn currents_amid(
        &self,
        objects: &SMatrix<f64, M, M>,
        walls: &SMatrix<f64, M, M>,
    ) -> Option<SVector<f64, M>> {
        currents_from_resistance(objects + walls, self.voltage)
            .map(|i| i.component_mul(&self.gains))
    }

    /// κ_l = −3lχ / (2l + 1 + (l − 1)χ) for l = 1..L.
    pub(super) fn kappa_of_contrast(&self, chi: f64) -> [f64; MAX_MULTIPOLE_ORDER] {
        let mut kappa = [0.0; MAX_MULTIPOLE_ORDER];
        for (l, k) in kappa.iter_mut().enumerate().take(self.order) {
            let l = (l + 1) as f64;
            *k = -3.0 * l * chi / (2.0 * l + 1.0 + (l - 1.0) * chi);
        }
        kappa
    }

    /// R for spheres whose contrast χ = (γs − γ)/(γs + 2γ) is given (an estimated conductivity)
    /// instead of the model's: κ_l = −3lχ / (2l + 1 + (l − 1)χ) for l = 1..L.
    pub fn resistance_with_contrast(&self, world: &World, chi: f64) -> SMatrix<f64, M, M> {
        let kappa = self.kappa_of_contrast(chi);
        self.resistance_with_kappa(world, &kappa[..self.order])
    }

    /// The currents of `world` whose walls' term `walls` ([`MeasurementModel::wall_term`] of
    /// `world.corner`) is already made, through the model's conductivity or, when `chi` is
    /// given, through that contrast: the same numbers as [`MeasurementModel::currents`] (or
    /// [`MeasurementModel::currents_with_contrast`]), without making the wall term again.
    pub fn currents_beside(
        &self,
        world: &World,
        walls: &SMatrix<f64, M, M>,
        chi: Option<f64>,
    ) -> Option<SVector<f64, M>> {
        let r = match chi {
            Some(chi) => {
                let kappa = self.kappa_of_contrast(chi);
                self.resistance_beside(world, Some(walls), &kappa[..self.order])
            }
            None => self.resistance_beside(world, Some(walls), self.kappa()),
        };
        currents_from_resistance(r, self.voltage).map(|i| i.component_mul(&self.gains))
    }

    /// The receivers' currents for spheres of contrast χ (see
    /// [`MeasurementModel::resistance_with_contrast`]).
    pub fn currents_with_contrast(&self, world: &World, chi: f64) -> Option<SVector<f64, M>> {
        currents_from_resistance(self.resistance_with_contrast(world, chi), self.voltage)
            .map(|i| i.component_mul(&self.gains))
    }

    /// The same model read through receivers of the given gains.
    pub fn with_gains(mut self, gains: SVector<f64, M>) -> Self {
        self.gains = gains;
        self
    }

    /// The currents as the receivers read them, g ⊙ R⁻¹ (U·1); `None` if R is not positive
    /// definite (a geometry far outside the model's domain).
    pub fn currents(&self, world: &World) -> Option<SVector<f64, M>> {
        currents_from_resistance(self.resistance(world), self.voltage)
            .map(|i| i.component_mul(&self.gains))
    }

    /// The basal currents: no object, no walls.
    pub fn basal_currents(&self) -> Option<SVector<f64, M>> {
        self.currents(&World::EMPTY)
    }
}
