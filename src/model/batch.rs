//! The dipole (L = 1) measurement model at up to [`LANES`] worlds at once, each world a lane:
//! one sphere, with or without the walls. Lane by lane it makes the same operations in the same
//! order as [`MeasurementModel::currents`] (R = (A + S) + W, then the LDLᵀ solve and the gains),
//! so each lane's currents are those of the one-world path to the bit; laid out across the
//! worlds, the square roots and divisions that bound one evaluation run side by side in the
//! CPU's vector units (AVX2 where the CPU has it, chosen at run time). The filter's sigma points
//! are such a batch.

// The lane loops index several lane arrays in step, one lane at a time: the shape the
// vectoriser turns into vector instructions, kept alike in every loop.
#![allow(clippy::needless_range_loop)]

use super::geometry::Electrode;
use super::measurement::MeasurementModel;
use nalgebra::SVector;
use std::f64::consts::PI;

/// Most worlds a batch holds: the 2N + 1 sigma points of up to N = 7 states.
pub const LANES: usize = 16;

/// The walls of every lane: distances dx, dy and the heading θc as its cosine and sine (those
/// of [`crate::model::trig::sin_cos`], as [`crate::model::Corner::rotation`] makes them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallLanes {
    /// dx of each lane (m).
    pub dx: [f64; LANES],
    /// dy of each lane (m).
    pub dy: [f64; LANES],
    /// cos θc of each lane.
    pub cos: [f64; LANES],
    /// sin θc of each lane.
    pub sin: [f64; LANES],
}

/// Up to [`LANES`] worlds of one sphere each, lane by lane. The lanes from `count` on are
/// padding whose currents mean nothing (the filter's systems fill them with lane 0's world, so
/// that every lane stays finite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DipoleWorlds {
    /// How many lanes hold a world.
    pub count: usize,
    /// The sphere's centre x in the sensor frame (m).
    pub center_x: [f64; LANES],
    /// Its centre y (m).
    pub center_y: [f64; LANES],
    /// Its radius a (m).
    pub radius: [f64; LANES],
    /// Its κ₁ (from the model's conductivity or a lane's contrast χ:
    /// [`MeasurementModel::dipole_kappa`]).
    pub kappa: [f64; LANES],
    /// The walls, when the worlds have them.
    pub walls: Option<WallLanes>,
}

impl DipoleWorlds {
    /// `count` worlds, every lane zero, with zeroed walls when `with_walls`: to be filled in.
    pub fn zeroed(count: usize, with_walls: bool) -> Self {
        let zero = [0.0; LANES];
        Self {
            count,
            center_x: zero,
            center_y: zero,
            radius: zero,
            kappa: zero,
            walls: with_walls.then_some(WallLanes {
                dx: zero,
                dy: zero,
                cos: zero,
                sin: zero,
            }),
        }
    }
}

/// The currents of a batch: lane l's receivers' currents and whether R was positive definite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneCurrents<const M: usize> {
    currents: [[f64; LANES]; M],
    defined: [bool; LANES],
}

impl<const M: usize> LaneCurrents<M> {
    /// Lane l's currents, `None` where R is not positive definite (as
    /// [`MeasurementModel::currents`] returns them).
    pub fn lane(&self, l: usize) -> Option<SVector<f64, M>> {
        self.defined[l].then(|| SVector::from_fn(|a, _| self.currents[a][l]))
    }

    /// Whether the first `count` lanes are all defined.
    pub fn all_defined(&self, count: usize) -> bool {
        self.defined[..count].iter().all(|d| *d)
    }
}

impl<const M: usize> MeasurementModel<M> {
    /// κ₁ of the model's conductivity, or of the contrast χ when it is given: the coefficient
    /// the one-world path gives the dipole (through the same `kappa_of_contrast`).
    pub fn dipole_kappa(&self, chi: Option<f64>) -> f64 {
        match chi {
            Some(chi) => self.kappa_of_contrast(chi)[0],
            None => self.kappa()[0],
        }
    }

    /// The currents g ⊙ R⁻¹(U·1) of every lane of `worlds`; `None` unless the model is the
    /// dipole (L = 1). Lane l holds the numbers [`MeasurementModel::currents`] gives its world,
    /// to the bit.
    pub fn dipole_currents(&self, worlds: &DipoleWorlds) -> Option<LaneCurrents<M>> {
        if self.order != 1 {
            return None;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above), the one feature the function enables.
            return Some(unsafe { lanes_avx2(self, worlds) });
        }
        Some(lanes(self, worlds))
    }
}

/// [`lanes`] compiled for AVX2 (four lanes to an instruction). No FMA is enabled, and Rust never
/// fuses a multiply and an add on its own, so the numbers are those of [`lanes`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_avx2<const M: usize>(
    model: &MeasurementModel<M>,
    worlds: &DipoleWorlds,
) -> LaneCurrents<M> {
    lanes(model, worlds)
}

/// One number of every lane.
type Lane = [f64; LANES];

// The lane functions below write into arrays they are given, with plain loops: everything
// inlines into `lanes_avx2` (a `std::array::from_fn` does not always), so that every loop is
// compiled for the vector units and no array is copied out of a call.

/// w = u/|u|³ of one electrode, u = p − c (the dipole field's direction term), lane by lane.
#[inline(always)]
fn dipole_direction(e: &Electrode, worlds: &DipoleWorlds, w: &mut (Lane, Lane)) {
    for l in 0..LANES {
        let ux = e.position.x - worlds.center_x[l];
        let uy = e.position.y - worlds.center_y[l];
        let n2 = ux * ux + uy * uy;
        let d = n2 * n2.sqrt();
        w.0[l] = ux / d;
        w.1[l] = uy / d;
    }
}

/// One electrode in the corner frame, P = Rot(θc) p, and its offsets X − dx, Y − dy to the
/// walls, lane by lane.
#[inline(always)]
fn corner_position(e: &Electrode, walls: &WallLanes, out: &mut [Lane; 4]) {
    let (x, y) = (e.position.x, e.position.y);
    for l in 0..LANES {
        let (c, s) = (walls.cos[l], walls.sin[l]);
        let px = c * x + -s * y;
        let py = s * x + c * y;
        out[0][l] = px;
        out[1][l] = py;
        out[2][l] = px - walls.dx[l];
        out[3][l] = py - walls.dy[l];
    }
}

/// The three images' 1/p + 1/q + 1/w of a pair of electrodes (`same` for an electrode with
/// itself), as [`crate::model::wall_resistance`] sums them, lane by lane.
#[inline(always)]
fn image_pair(i: &[Lane; 4], j: &[Lane; 4], same: bool, out: &mut Lane) {
    for l in 0..LANES {
        let sx = i[2][l] + j[2][l];
        let sy = i[3][l] + j[3][l];
        let (p, q) = if same {
            (sx.abs(), sy.abs())
        } else {
            let dx = i[0][l] - j[0][l];
            let dy = i[1][l] - j[1][l];
            ((sx * sx + dy * dy).sqrt(), (dx * dx + sy * sy).sqrt())
        };
        let w = (sx * sx + sy * sy).sqrt();
        let pq = p * q;
        out[l] = (pq + (p + q) * w) / (pq * w);
    }
}

/// wᵢ·wⱼ lane by lane.
#[inline(always)]
fn dot(i: &(Lane, Lane), j: &(Lane, Lane), out: &mut Lane) {
    for l in 0..LANES {
        out[l] = i.0[l] * j.0[l] + i.1[l] * j.1[l];
    }
}

/// The batch itself: R = (A + S) + W of every lane, then its LDLᵀ solve (that of
/// [`crate::model::measurement::solve_spd`]) and the gains.
#[inline(always)]
fn lanes<const M: usize>(model: &MeasurementModel<M>, worlds: &DipoleWorlds) -> LaneCurrents<M> {
    let probe = &model.probe;
    let scale = 1.0 / (4.0 * PI * model.medium_conductivity);
    // The sphere's term S: κ₁ a³ (1/4πγ) wᵢ·wⱼ, reduced to R as K₀₀ − K_a0 − K_0b + K_ab.
    let mut k = [0.0; LANES];
    for l in 0..LANES {
        let a = worlds.radius[l];
        k[l] = worlds.kappa[l] * a * a * a * scale;
    }
    let mut w0 = ([0.0; LANES], [0.0; LANES]);
    dipole_direction(&probe.emitter, worlds, &mut w0);
    let mut ws = [([0.0; LANES], [0.0; LANES]); M];
    for (w, e) in ws.iter_mut().zip(&probe.receivers) {
        dipole_direction(e, worlds, w);
    }
    let mut s00 = [0.0; LANES];
    dot(&w0, &w0, &mut s00);
    let mut s0 = [[0.0; LANES]; M];
    for (s, w) in s0.iter_mut().zip(&ws) {
        dot(&w0, w, s);
    }
    let free = model.free_space_resistance();
    // R's lower triangle, lane by lane: r[b][a] for b ≥ a.
    let mut r = [[[0.0; LANES]; M]; M];
    let mut pair = [0.0; LANES];
    for a in 0..M {
        for b in a..M {
            dot(&ws[a], &ws[b], &mut pair);
            for l in 0..LANES {
                let s = (s00[l] - s0[a][l] - s0[b][l] + pair[l]) * k[l];
                r[b][a][l] = free[(a, b)] + s;
            }
        }
    }
    // The walls' term W: (1/4πγ) Σ 1/|Pᵢ − Pⱼ^image|, reduced the same way, added last.
    if let Some(walls) = &worlds.walls {
        let mut p0 = [[0.0; LANES]; 4];
        corner_position(&probe.emitter, walls, &mut p0);
        let mut ps = [[[0.0; LANES]; 4]; M];
        for (p, e) in ps.iter_mut().zip(&probe.receivers) {
            corner_position(e, walls, p);
        }
        let mut w00 = [0.0; LANES];
        image_pair(&p0, &p0, true, &mut w00);
        let mut w0 = [[0.0; LANES]; M];
        for (w, p) in w0.iter_mut().zip(&ps) {
            image_pair(&p0, p, false, w);
        }
        for a in 0..M {
            for b in a..M {
                image_pair(&ps[a], &ps[b], a == b, &mut pair);
                for l in 0..LANES {
                    r[b][a][l] += (w00[l] - w0[a][l] - w0[b][l] + pair[l]) * scale;
                }
            }
        }
    }
    solve_lanes(r, model.voltage, &model.gains)
}

/// Each lane's R x = U·1 by the LDLᵀ factorisation of `solve_spd` (the lower triangle of `r`
/// read), times the gains; a lane whose pivot is not positive is undefined.
#[inline(always)]
fn solve_lanes<const M: usize>(
    mut a: [[Lane; M]; M],
    voltage: f64,
    gains: &SVector<f64, M>,
) -> LaneCurrents<M> {
    let mut defined = [true; LANES];
    let mut inverse_pivot = [[0.0; LANES]; M];
    let mut scaled = [[0.0; LANES]; M];
    for j in 0..M {
        let mut pivot = a[j][j];
        for k in 0..j {
            for l in 0..LANES {
                scaled[k][l] = a[j][k][l] * a[k][k][l];
                pivot[l] -= a[j][k][l] * scaled[k][l];
            }
        }
        for l in 0..LANES {
            defined[l] &= !(pivot[l].is_nan() || pivot[l] <= 0.0);
            inverse_pivot[j][l] = 1.0 / pivot[l];
        }
        a[j][j] = pivot;
        for i in j + 1..M {
            for l in 0..LANES {
                let mut v = a[i][j][l];
                for k in 0..j {
                    v -= a[i][k][l] * scaled[k][l];
                }
                a[i][j][l] = v * inverse_pivot[j][l];
            }
        }
    }
    let mut b = [[voltage; LANES]; M];
    for i in 0..M {
        for l in 0..LANES {
            let mut v = b[i][l];
            for k in 0..i {
                v -= a[i][k][l] * b[k][l];
            }
            b[i][l] = v;
        }
    }
    for i in (0..M).rev() {
        for l in 0..LANES {
            let mut v = b[i][l] * inverse_pivot[i][l];
            for k in i + 1..M {
                v -= a[k][i][l] * b[k][l];
            }
            b[i][l] = v;
        }
    }
    for (i, row) in b.iter_mut().enumerate() {
        for v in row.iter_mut() {
            *v *= gains[i];
        }
    }
    LaneCurrents {
        currents: b,
        defined,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::geometry::{Corner, ObjectConductivity, Probe, Sphere, World};
    use crate::model::trig::sin_cos;
    use rand::{Rng, SeedableRng};

    /// A probe of M receivers along x and off it, with unequal radii.
    fn probe<const M: usize>(rng: &mut impl Rng) -> Probe<M> {
        let electrode = |k: usize, rng: &mut dyn rand::RngCore| -> Electrode {
            let x = -0.1 + 0.2 * k as f64 / M as f64;
            let y = if k % 2 == 1 {
                0.004 * rng.random::<f64>()
            } else {
                0.0
            };
            Electrode::new(x, y, 0.006 + 0.004 * rng.random::<f64>())
        };
        Probe {
            emitter: electrode(0, rng),
            receivers: std::array::from_fn(|a| electrode(a + 1, rng)),
        }
    }

    /// Every lane of batches of random worlds (object far and near, walls or none, the model's
    /// κ₁ or a contrast, receivers' gains) against the one-world model, to the bit, through
    /// the portable lanes and, where the CPU has it, the AVX2 ones.
    fn lanes_are_the_one_world_model<const M: usize>(seed: u64) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for batch in 0..40 {
            let model = MeasurementModel::new(
                probe::<M>(&mut rng),
                0.01 + 0.1 * rng.random::<f64>(),
                1.0 + 9.0 * rng.random::<f64>(),
                if batch % 3 == 0 {
                    ObjectConductivity::Perfect
                } else {
                    ObjectConductivity::Finite(0.2 * rng.random::<f64>())
                },
                1,
            )
            .with_gains(SVector::from_fn(|_, _| 0.8 + 0.4 * rng.random::<f64>()));
            let with_walls = batch % 2 == 0;
            let with_chi = batch % 4 == 1;
            let count = 1 + rng.random_range(0..LANES);
            let mut worlds = DipoleWorlds::zeroed(count, with_walls);
            let mut expected = Vec::new();
            for l in 0..LANES {
                let d = 0.02 + 0.6 * rng.random::<f64>();
                let theta = std::f64::consts::PI * (2.0 * rng.random::<f64>() - 1.0);
                let sphere = Sphere::from_polar(d, theta, 0.001 + 0.04 * rng.random::<f64>());
                let chi = with_chi.then(|| -0.5 + 1.5 * rng.random::<f64>());
                let corner = with_walls.then(|| Corner {
                    dx: 0.12 + 0.5 * rng.random::<f64>(),
                    dy: 0.12 + 0.5 * rng.random::<f64>(),
                    theta_c: 0.6 * (2.0 * rng.random::<f64>() - 1.0),
                });
                worlds.center_x[l] = sphere.center.x;
                worlds.center_y[l] = sphere.center.y;
                worlds.radius[l] = sphere.radius;
                worlds.kappa[l] = model.dipole_kappa(chi);
                if let (Some(walls), Some(corner)) = (worlds.walls.as_mut(), corner) {
                    let (sin, cos) = sin_cos(corner.theta_c);
                    walls.dx[l] = corner.dx;
                    walls.dy[l] = corner.dy;
                    walls.cos[l] = cos;
                    walls.sin[l] = sin;
                }
                let world = World::new(&[sphere], corner);
                expected.push(match chi {
                    Some(chi) => model.currents_with_contrast(&world, chi),
                    None => model.currents(&world),
                });
            }
            let mut computed = vec![lanes(&model, &worlds)];
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                computed.push(unsafe { lanes_avx2(&model, &worlds) });
            }
            computed.push(model.dipole_currents(&worlds).expect("a dipole model"));
            for got in &computed {
                for (l, want) in expected.iter().enumerate() {
                    let bits = |v: Option<SVector<f64, M>>| v.map(|v| v.map(f64::to_bits));
                    assert_eq!(bits(got.lane(l)), bits(*want), "batch {batch}, lane {l}");
                }
                assert_eq!(
                    got.all_defined(count),
                    expected[..count].iter().all(Option::is_some)
                );
            }
        }
    }

    #[test]
    fn every_lane_is_the_one_world_model_to_the_bit() {
        lanes_are_the_one_world_model::<1>(1);
        lanes_are_the_one_world_model::<3>(3);
        lanes_are_the_one_world_model::<5>(5);
        lanes_are_the_one_world_model::<8>(8);
    }

    /// A lane whose R is not positive definite (a sphere on an electrode: NaN) is undefined,
    /// as the one-world model returns `None` there; the other lanes keep their currents.
    #[test]
    fn an_undefined_lane_leaves_the_others() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let model = MeasurementModel::new(
            probe::<3>(&mut rng),
            0.04,
            5.0,
            ObjectConductivity::Perfect,
            1,
        );
        let mut worlds = DipoleWorlds::zeroed(2, false);
        worlds.center_x = [0.1; LANES];
        worlds.center_y = [0.1; LANES];
        worlds.radius = [0.02; LANES];
        worlds.kappa = [model.dipole_kappa(None); LANES];
        worlds.center_x[1] = model.probe.receivers[0].position.x;
        worlds.center_y[1] = model.probe.receivers[0].position.y;
        let got = model.dipole_currents(&worlds).expect("a dipole model");
        let one = model.currents(&World::new(
            &[Sphere::from_polar(
                0.1f64.hypot(0.1),
                0.1f64.atan2(0.1),
                0.02,
            )],
            None,
        ));
        assert!(one.is_some() && got.lane(0).is_some());
        assert_eq!(got.lane(1), None);
        assert!(!got.all_defined(2) && got.all_defined(1));
        // Not the dipole: no batch.
        let octupole =
            MeasurementModel::new(model.probe, 0.04, 5.0, ObjectConductivity::Perfect, 3);
        assert!(octupole.dipole_currents(&worlds).is_none());
    }
}
