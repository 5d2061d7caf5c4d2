//! The kernel terms of SPEC §2 (free space A, multipole sphere S, wall and corner images W),
//! each reduced at once to its contribution to the m×m resistance matrix
//! R_ab = K_00 − K_a0 − K_0b + K_ab. The reduction is linear, so the terms add in R as they do in K.

use super::geometry::{Corner, Electrode, ObjectConductivity, Probe, Sphere};
use nalgebra::{SMatrix, Vector2};
use std::f64::consts::PI;

/// Largest supported `multipole_order`.
pub const MAX_MULTIPOLE_ORDER: usize = 64;

/// Reduces a symmetric kernel given pairwise, `pair(e_i, e_j, i == j)`, to
/// R_ab = K_00 − K_a0 − K_0b + K_ab over the per-electrode data `emitter` and `receivers`.
pub(crate) fn reduce_pairs<T: Copy, const M: usize>(
    emitter: T,
    receivers: &[T; M],
    pair: impl Fn(T, T, bool) -> f64,
) -> SMatrix<f64, M, M> {
    let k00 = pair(emitter, emitter, true);
    let mut k0 = [0.0; M];
    for (k, receiver) in k0.iter_mut().zip(receivers) {
        *k = pair(emitter, *receiver, false);
    }
    let mut r = SMatrix::<f64, M, M>::zeros();
    for a in 0..M {
        for b in a..M {
            let value = k00 - k0[a] - k0[b] + pair(receivers[a], receivers[b], a == b);
            r[(a, b)] = value;
            r[(b, a)] = value;
        }
    }
    r
}

/// Applies `f` to every electrode of the probe, keeping the emitter/receiver split.
pub(crate) fn per_electrode<T: Copy, const M: usize>(
    probe: &Probe<M>,
    f: impl Fn(&Electrode) -> T,
) -> (T, [T; M]) {
    (
        f(&probe.emitter),
        std::array::from_fn(|a| f(&probe.receivers[a])),
    )
}

/// Free-space term A reduced to R: K_ii = 1/(4πγ r_i), K_ij = 1/(4πγ |p_i − p_j|).
pub fn free_space_resistance<const M: usize>(
    probe: &Probe<M>,
    medium_conductivity: f64,
) -> SMatrix<f64, M, M> {
    let (e0, es) = per_electrode(probe, |e| *e);
    let scale = 1.0 / (4.0 * PI * medium_conductivity);
    reduce_pairs(e0, &es, |ei, ej, same| {
        if same {
            1.0 / ei.radius
        } else {
            1.0 / (ei.position - ej.position).norm()
        }
    }) * scale
}

/// Bonnet's recurrence coefficients for P_{l+1} = A_l x P_l − B_l P_{l−1}:
/// A_l = (2l + 1)/(l + 1), B_l = l/(l + 1), indexed by l (entry 0 unused).
pub(crate) fn legendre_coefficients<const K: usize>() -> ([f64; K], [f64; K]) {
    let mut a = [0.0; K];
    let mut b = [0.0; K];
    for l in 1..K {
        let lf = l as f64;
        a[l] = (2.0 * lf + 1.0) / (lf + 1.0);
        b[l] = lf / (lf + 1.0);
    }
    (a, b)
}
/// Sphere term S reduced to R with multipole coefficients `kappa[l − 1]` = κ_l, l = 1..L, and
/// Bonnet coefficients `bonnet` (from [`legendre_coefficients`], at least L long):
/// K^S_ij = (1/4πγ) Σ_l κ_l a^{2l+1} P_l(û_i·û_j) / (|u_i||u_j|)^{l+1}, u_i = p_i − c,
/// written as (a/(|u_i||u_j|)) Σ_l κ_l s^l P_l(x) with s = a²/(|u_i||u_j|) and x = û_i·û_j.
/// For L = 1 this is the dipole κ_1 a³ w_i·w_j with w = u/|u|³.
pub(crate) fn sphere_resistance_with_kappa<const M: usize>(
    probe: &Probe<M>,
    medium_conductivity: f64,
    sphere: &Sphere,
    kappa: &[f64],
    bonnet: (&[f64], &[f64]),
) -> SMatrix<f64, M, M> {
    let a = sphere.radius;
    let scale = 1.0 / (4.0 * PI * medium_conductivity);
    if let [kappa1] = kappa {
        let (w0, ws) = per_electrode(probe, |e| {
            let u: Vector2<f64> = e.position - sphere.center;
            let n2 = u.norm_squared();
            u / (n2 * n2.sqrt())
        });
        let k = kappa1 * a * a * a * scale;
        return reduce_pairs(w0, &ws, |wi, wj, _| wi.dot(&wj)) * k;
    }
    let (u0, us) = per_electrode(probe, |e| {
        let u: Vector2<f64> = e.position - sphere.center;
        let inverse = 1.0 / u.norm();
        (u * inverse, inverse)
    });
    let (coefficient_a, coefficient_b) = bonnet;
    let a2 = a * a;
    // Pairs run one after another; the recurrence of each is a short dependent chain.
    reduce_pairs(u0, &us, |(ui, inv_i), (uj, inv_j), _| {
        let x = ui.dot(&uj);
        let inv_rr = inv_i * inv_j;
        let s = a2 * inv_rr;
        let (mut p_prev, mut p) = (1.0, x);
        let mut s_l = s;
        let mut sum = kappa[0] * s * x;
        for l in 1..kappa.len() {
            let p_next = coefficient_a[l] * x * p - coefficient_b[l] * p_prev;
            s_l *= s;
            sum += kappa[l] * s_l * p_next;
            p_prev = p;
            p = p_next;
        }
        a * inv_rr * sum
    }) * scale
}
/// Most electrodes a probe may have (E0 and up to 8 receivers).
pub const MAX_ELECTRODES: usize = 9;
/// Sphere term S reduced to R for a sphere of conductivity `conductivity` truncated at
/// multipole order `order` (1 ≤ L ≤ [`MAX_MULTIPOLE_ORDER`]; L = 1 is the paper's dipole).
/// Allocates nothing.
pub fn sphere_resistance<const M: usize>(
    probe: &Probe<M>,
    medium_conductivity: f64,
    sphere: &Sphere,
    conductivity: ObjectConductivity,
    order: usize,
) -> SMatrix<f64, M, M> {
    let order = order.clamp(1, MAX_MULTIPOLE_ORDER);
    let mut kappa = [0.0; MAX_MULTIPOLE_ORDER];
    for (l, k) in kappa.iter_mut().enumerate().take(order) {
        *k = conductivity.kappa(l + 1, medium_conductivity);
    }
    let (a, b) = legendre_coefficients::<MAX_MULTIPOLE_ORDER>();
    sphere_resistance_with_kappa(
        probe,
        medium_conductivity,
        sphere,
        &kappa[..order],
        (&a, &b),
    )
}

/// Insulating walls by the method of images, reduced to R. With P_i = Rot(θc) p_i, the images of
/// P_j are (2dx − X_j, Y_j), (X_j, 2dy − Y_j) and (2dx − X_j, 2dy − Y_j); each adds
/// 1/(4πγ |P_i − P_j^image|) to K_ij.
pub fn wall_resistance<const M: usize>(
    probe: &Probe<M>,
    medium_conductivity: f64,
    corner: &Corner,
) -> SMatrix<f64, M, M> {
    let scale = 1.0 / (4.0 * PI * medium_conductivity);
    // Per electrode: its corner-frame position and its offsets X − dx, Y − dy to the walls.
    let rotation = corner.rotation();
    let (p0, ps) = per_electrode(probe, |e| {
        let p = rotation * e.position;
        (p.x, p.y, p.x - corner.dx, p.y - corner.dy)
    });
    reduce_pairs(
        p0,
        &ps,
        |(xi, yi, off_xi, off_yi), (xj, yj, off_xj, off_yj), same| {
            let sx = off_xi + off_xj;
            let sy = off_yi + off_yj;
            // The three images' distances p, q, w (for an electrode and its own images dx = dy = 0
            // and √(s²) = |s| exactly), their reciprocals summed over one division:
            // 1/p + 1/q + 1/w = (qw + pw + pq) / (pqw).
            let (p, q) = if same {
                (sx.abs(), sy.abs())
            } else {
                let dx = xi - xj;
                let dy = yi - yj;
                ((sx * sx + dy * dy).sqrt(), (dx * dx + sy * sy).sqrt())
            };
            let w = (sx * sx + sy * sy).sqrt();
            let pq = p * q;
            (pq + (p + q) * w) / (pq * w)
        },
    ) * scale
}
