//! The gravity of point masses ([`crate::point_mass::PointMasses`]): gas–point-mass and
//! point-mass–point-mass pairs by direct summation (a run has few point masses), softened with the
//! kernel law of the gas pairs ([`super::softening`]) and symmetrised the same way:
//! ½[K(r, h_i) + K(r, ε_k)] for gas particle i and point mass k, ½[K(r, ε_k) + K(r, ε_l)] for two
//! point masses (and the same for the potential factor P), so that every pair force is
//! antisymmetric and the total momentum is conserved to round-off.
//!
//! The pair functions ([`pair_factors_of`], [`pair_acceleration`]) are separate from the loops
//! ([`add_point_mass_gravity`]). Every sum runs in a fixed order: each gas particle over the point
//! masses in index order; each point mass over the gas in blocks of [`GAS_BLOCK`] particles, the
//! blocks' partial sums (each in index order) added in block order, then over the other point
//! masses in index order. The result is therefore bit-identical for any number of threads.

use super::softening::{pair_factors, Softening};
use crate::math::{norm2, Vec3};
use rayon::prelude::*;

/// Gas particles per block of a point mass's sum over the gas (fixed, so that the order of the
/// additions does not depend on the number of threads).
pub const GAS_BLOCK: usize = 4096;

/// The symmetrised factors (K, P) of a pair at separation `d` = x_a − x_b with smoothing or
/// softening lengths `h_a` and `h_b`: ½[K(r, h_a) + K(r, h_b)], ½[P(r, h_a) + P(r, h_b)]
/// ([`super::softening`]). Finite at r = 0 (coincident bodies feel no force).
#[inline]
pub fn pair_factors_of<S: Softening>(kernel: &S, d: &Vec3, h_a: f64, h_b: f64) -> (f64, f64) {
    let r = norm2(d).sqrt();
    pair_factors(kernel, r, 1.0 / r, 1.0 / h_a, 1.0 / h_b)
}

/// The acceleration of body a by body b of mass `m_b` and the potential at a, per pair:
/// a = −G m_b K d, φ = −G m_b P with d = x_a − x_b and (K, P) of [`pair_factors_of`].
#[inline]
pub fn pair_acceleration<S: Softening>(
    kernel: &S,
    g: f64,
    d: &Vec3,
    h_a: f64,
    h_b: f64,
    m_b: f64,
) -> (Vec3, f64) {
    let (k, p) = pair_factors_of(kernel, d, h_a, h_b);
    let f = -g * m_b * k;
    ([f * d[0], f * d[1], f * d[2]], -g * m_b * p)
}

/// x_a − x_b.
#[inline]
fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The gas side of [`add_point_mass_gravity`]: positions, masses and smoothing lengths.
#[derive(Clone, Copy, Debug)]
pub struct GasSources<'a> {
    /// Positions.
    pub position: &'a [Vec3],
    /// Masses.
    pub mass: &'a [f64],
    /// Smoothing lengths.
    pub smoothing_length: &'a [f64],
}

/// The point-mass side of [`add_point_mass_gravity`].
#[derive(Clone, Copy, Debug)]
pub struct PointSources<'a> {
    /// Positions.
    pub position: &'a [Vec3],
    /// Masses.
    pub mass: &'a [f64],
    /// Softening lengths ε.
    pub softening: &'a [f64],
}

/// Adds the gravity of the point masses `pm` to the gas accelerations `gas_acceleration` and
/// potentials `gas_potential` (which hold the gas self-gravity, or zeros), and sets the
/// point masses' accelerations `pm_acceleration` and potentials `pm_potential` from the gas and
/// from each other. G = `g`. The slices of each side must have their side's length (the caller
/// checks); the order of the sums is fixed (module docs).
#[allow(clippy::too_many_arguments)]
pub fn add_point_mass_gravity<S: Softening + Sync>(
    kernel: &S,
    g: f64,
    gas: GasSources<'_>,
    pm: PointSources<'_>,
    gas_acceleration: &mut [Vec3],
    gas_potential: &mut [f64],
    pm_acceleration: &mut [Vec3],
    pm_potential: &mut [f64],
) {
    let npm = pm.position.len();
    if npm > 0 {
        gas_acceleration
            .par_iter_mut()
            .zip(gas_potential.par_iter_mut())
            .enumerate()
            .for_each(|(i, (a, phi))| {
                let (mut sa, mut sp) = ([0.0; 3], 0.0);
                for k in 0..npm {
                    let d = sub(&gas.position[i], &pm.position[k]);
                    let (ak, pk) = pair_acceleration(
                        kernel,
                        g,
                        &d,
                        gas.smoothing_length[i],
                        pm.softening[k],
                        pm.mass[k],
                    );
                    for c in 0..3 {
                        sa[c] += ak[c];
                    }
                    sp += pk;
                }
                for c in 0..3 {
                    a[c] += sa[c];
                }
                *phi += sp;
            });
    }
    for k in 0..npm {
        // The gas on point mass k: partial sums per block of gas, added in block order.
        let partial: Vec<(Vec3, f64)> = gas
            .position
            .par_chunks(GAS_BLOCK)
            .enumerate()
            .map(|(b, xs)| {
                let (mut sa, mut sp) = ([0.0; 3], 0.0);
                for (j, x) in xs.iter().enumerate() {
                    let i = b * GAS_BLOCK + j;
                    let d = sub(&pm.position[k], x);
                    let (ai, pi) = pair_acceleration(
                        kernel,
                        g,
                        &d,
                        pm.softening[k],
                        gas.smoothing_length[i],
                        gas.mass[i],
                    );
                    for c in 0..3 {
                        sa[c] += ai[c];
                    }
                    sp += pi;
                }
                (sa, sp)
            })
            .collect();
        let (mut sa, mut sp) = ([0.0; 3], 0.0);
        for (a, p) in partial {
            for c in 0..3 {
                sa[c] += a[c];
            }
            sp += p;
        }
        // The other point masses, in index order.
        for l in 0..npm {
            if l == k {
                continue;
            }
            let d = sub(&pm.position[k], &pm.position[l]);
            let (al, pl) =
                pair_acceleration(kernel, g, &d, pm.softening[k], pm.softening[l], pm.mass[l]);
            for c in 0..3 {
                sa[c] += al[c];
            }
            sp += pl;
        }
        pm_acceleration[k] = sa;
        pm_potential[k] = sp;
    }
}

/// The time step that point masses allow (Price et al. 2018, PASA 35, e031, §2.8.4, for sink
/// particles): min over the point masses of C_a √(ε_k / |a_k|), and over each pair of point masses
/// of C_a √(r³ / (G (m_k + m_l))), a fraction of the time scale of their mutual orbit at their
/// current separation r (close encounters). `f64::INFINITY` with no point masses; pairs at r = 0
/// are skipped (their softened force is 0 there).
pub fn point_mass_step(
    acceleration_factor: f64,
    g: f64,
    position: &[Vec3],
    mass: &[f64],
    softening: &[f64],
    acceleration: &[Vec3],
) -> f64 {
    let mut dt = f64::INFINITY;
    for (&eps, a) in softening.iter().zip(acceleration) {
        let a2 = norm2(a);
        if a2 > 0.0 {
            dt = dt.min(acceleration_factor * (eps / a2.sqrt()).sqrt());
        }
    }
    for k in 0..position.len() {
        for l in k + 1..position.len() {
            let r2 = norm2(&sub(&position[k], &position[l]));
            let gm = g * (mass[k] + mass[l]);
            if r2 > 0.0 && gm > 0.0 {
                let r3 = r2 * r2.sqrt();
                dt = dt.min(acceleration_factor * (r3 / gm).sqrt());
            }
        }
    }
    dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::M4;

    #[test]
    fn pair_forces_are_antisymmetric_and_newtonian_far_away() {
        let d = [0.3, -0.2, 0.1];
        let (a_ab, p_ab) = pair_acceleration(&M4, 1.0, &d, 0.2, 0.5, 2.0);
        let md = [-d[0], -d[1], -d[2]];
        let (a_ba, p_ba) = pair_acceleration(&M4, 1.0, &md, 0.5, 0.2, 3.0);
        // m_a a_ab = −m_b a_ba exactly: both are G m_a m_b K d with the same K (the sum of the
        // two factors is commutative in floating point) up to one rounding of each product.
        for c in 0..3 {
            let (x, y) = (3.0 * a_ab[c], -2.0 * a_ba[c]);
            assert!((x - y).abs() <= 4.0 * f64::EPSILON * x.abs(), "{x} {y}");
        }
        assert!((p_ab / 2.0 - p_ba / 3.0).abs() <= 4.0 * f64::EPSILON * p_ab.abs());
        // Beyond 2 max(h): Newtonian.
        let far = [3.0, 0.0, 0.0];
        let (a, p) = pair_acceleration(&M4, 1.0, &far, 0.2, 0.5, 2.0);
        assert!((a[0] + 2.0 / 9.0).abs() < 1e-15);
        assert!((p + 2.0 / 3.0).abs() < 1e-15);
        // Coincident: no force, finite potential.
        let (a, p) = pair_acceleration(&M4, 1.0, &[0.0; 3], 0.2, 0.2, 1.0);
        assert_eq!(a, [0.0; 3]);
        assert!(p.is_finite() && p < 0.0);
    }

    #[test]
    fn the_step_is_the_smaller_of_the_acceleration_and_the_pair_limits() {
        let x = [[0.0; 3], [1.0, 0.0, 0.0]];
        let m = [1.0, 1.0];
        let eps = [0.01, 0.01];
        let a = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]];
        let dt = point_mass_step(0.3, 1.0, &x, &m, &eps, &a);
        let acc = 0.3 * (0.01f64 / 0.5).sqrt();
        let pair = 0.3 * (1.0f64 / 2.0).sqrt();
        assert_eq!(dt, acc.min(pair));
        assert_eq!(point_mass_step(0.3, 1.0, &[], &[], &[], &[]), f64::INFINITY);
    }
}
