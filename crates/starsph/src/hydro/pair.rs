//! The pure pair functions of the hydro passes: the force term of (H1)–(H4) with the signal speed
//! (H7) ([`force_pair`]), the velocity-derivative term of (H6) ([`velocity_gradient_pair`]) and the
//! Balsara (1995) switch (H5) ([`balsara_switch`]); the equations are in the docs of
//! [`hydro`](crate::hydro). Each is a function of one pair's quantities only (as SWIFT's
//! `runner_iact_force`, Schaller et al. 2016), symmetric in i and j bit for bit, and is used by
//! the production loops and the O(N²) references alike.

use super::{BALSARA_EPSILON, ETA2};
use crate::error::{check_lengths, Result};
use crate::kernel::Kernel;
use crate::math::dot;
use crate::math::Vec3;

/// One particle's side of a force pair: the per-particle quantities [`force_pair`] reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceSide {
    /// Smoothing length h.
    pub h: f64,
    /// 1/h.
    pub h_inv: f64,
    /// The factor of this particle's own kernel gradient in the momentum equation: P/ρ² (H2), or
    /// in the grad-h form P/(Ω ρ²) + G ζ/(2Ω) (G1).
    pub pressure_term: f64,
    /// The factor of this particle's own kernel gradient in its energy equation: P/ρ² (H3, H3'),
    /// or P/(Ω ρ²) in the grad-h form (G2); without gravity's ζ term, which moves energy between
    /// kinetic and potential only.
    pub work_term: f64,
    /// Sound speed c.
    pub sound_speed: f64,
    /// Density ρ.
    pub density: f64,
    /// Balsara factor f (1 without the switch).
    pub balsara: f64,
}

impl ForceSide {
    /// The side of a particle with smoothing length `h`, density `density`, pressure `pressure`,
    /// sound speed `sound_speed` and Balsara factor `balsara`.
    #[inline]
    pub fn new(h: f64, density: f64, pressure: f64, sound_speed: f64, balsara: f64) -> Self {
        let pressure_term = pressure / (density * density);
        ForceSide {
            h,
            h_inv: 1.0 / h,
            pressure_term,
            work_term: pressure_term,
            sound_speed,
            density,
            balsara,
        }
    }
}

/// The terms of one pair (i, j) in (H2), (H3) and (H7), from [`force_pair`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForcePair {
    /// F_ij = (P_i/ρ_i² + P_j/ρ_j² + Π_ij) · ½ [W'(r, h_i) + W'(r, h_j)] / r: the pair adds
    /// −m_j F_ij x_ij to a_i. Symmetric in i and j, bit for bit.
    pub factor: f64,
    /// F_ij v_ij·x_ij (without gravity's ζ terms in the grad-h form): the pair adds ½ m_j times
    /// this to du_i/dt in the symmetric energy equation (H3). Symmetric, bit for bit.
    pub work: f64,
    /// i's own share, (P_i/ρ_i² + ½ Π_ij) ∇_i W̄_ij · v_ij (H3'), or (P_i/(Ω_i ρ_i²) ∇_i W_ij(h_i) +
    /// ½ Π_ij ∇_i W̄_ij) · v_ij in the grad-h form (G2): the pair adds m_j times this to du_i/dt in
    /// the own-pressure energy equation. Not symmetric.
    pub own_work: f64,
    /// v_sig,ij of (H7).
    pub signal_speed: f64,
}

/// W'(r, h) = w'(r/h) / h⁴ at `h_inv` = 1/h.
#[inline(always)]
fn dw_dr<K: Kernel>(kernel: &K, r: f64, h_inv: f64) -> f64 {
    let h_inv2 = h_inv * h_inv;
    kernel.dw_q(r * h_inv) * h_inv2 * h_inv2
}

/// ½ [W'(r, h_i) + W'(r, h_j)] / r, the scalar of (H1) (∇_i W̄_ij = this · x_ij), and 1/r; both 0
/// at r = 0 (a particle with itself, or two on one spot), where the pair exerts no force.
#[inline(always)]
fn gradient_scalar<K: Kernel>(kernel: &K, r2: f64, h_inv_i: f64, h_inv_j: f64) -> (f64, f64) {
    let r = r2.sqrt();
    let r_inv = if r2 > 0.0 { 1.0 / r } else { 0.0 };
    (
        0.5 * (dw_dr(kernel, r, h_inv_i) + dw_dr(kernel, r, h_inv_j)) * r_inv,
        r_inv,
    )
}

/// The force pair term of (H1)–(H4) and the signal speed (H7), as SWIFT's `runner_iact_force`:
/// for particles i and j at separation `dx` = x_i − x_j (`r2` = |dx|²) with relative velocity
/// `dv` = v_i − v_j, viscosity coefficients `alpha`, `beta` (0, 0 for none).
///
/// The pair contributes −m_j F_ij x_ij to a_i and ½ m_j F_ij v_ij·x_ij to du_i/dt; swapping i and j
/// (and so negating `dx` and `dv`) returns the same bits.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn force_pair<K: Kernel>(
    kernel: &K,
    dx: Vec3,
    dv: Vec3,
    r2: f64,
    side_i: &ForceSide,
    side_j: &ForceSide,
    alpha: f64,
    beta: f64,
) -> ForcePair {
    let (grad, r_inv) = gradient_scalar(kernel, r2, side_i.h_inv, side_j.h_inv);
    let v_dot_x = dot(&dv, &dx);
    // (H4), Monaghan (1992) eq. (4.2): μ_ij, zero unless approaching.
    let approach = v_dot_x.min(0.0);
    let h_mean = 0.5 * (side_i.h + side_j.h);
    let mu = h_mean * approach / (r2 + ETA2 * h_mean * h_mean);
    // (H4), Monaghan (1992) eq. (4.1), with the Balsara (1995) factor ½ (f_i + f_j).
    let c_mean = 0.5 * (side_i.sound_speed + side_j.sound_speed);
    let rho_mean = 0.5 * (side_i.density + side_j.density);
    let balsara = 0.5 * (side_i.balsara + side_j.balsara);
    let viscosity = balsara * (beta * mu * mu - alpha * c_mean * mu) / rho_mean;
    // (H2)–(H3): F_ij.
    let factor = (side_i.pressure_term + side_j.pressure_term + viscosity) * grad;
    // (H3'), Monaghan (1992) eq. (2.23) with the viscous heating of eq. (4.1): i heated by its own
    // pressure and half the viscous work.
    let own_work = (side_i.work_term + 0.5 * viscosity) * grad * v_dot_x;
    // (H7), Monaghan (1997) as in Springel (2005): v_sig = c_i + c_j − 3 w_ij.
    let signal_speed = side_i.sound_speed + side_j.sound_speed - 3.0 * approach * r_inv;
    ForcePair {
        factor,
        work: factor * v_dot_x,
        own_work,
        signal_speed,
    }
}

/// The grad-h force pair term of (G1)–(G2) with the viscosity (H4) and the signal speed (H7): as
/// [`force_pair`], but each particle's pressure term multiplies the gradient of its own kernel,
/// W'(r, h_i)/r and W'(r, h_j)/r, and the viscosity the mean of the two (Springel & Hernquist
/// 2002, eq. 11; Price 2012, eqs. 35 and 39). With the ζ terms of self-gravity in
/// [`ForceSide::pressure_term`] (Price & Monaghan 2007, eq. 24) the factor includes them; the
/// work terms never do.
///
/// `factor` and `work` are symmetric in i and j bit for bit; `own_work` is i's.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn force_pair_grad_h<K: Kernel>(
    kernel: &K,
    dx: Vec3,
    dv: Vec3,
    r2: f64,
    side_i: &ForceSide,
    side_j: &ForceSide,
    alpha: f64,
    beta: f64,
) -> ForcePair {
    let r = r2.sqrt();
    let r_inv = if r2 > 0.0 { 1.0 / r } else { 0.0 };
    let g_i = dw_dr(kernel, r, side_i.h_inv) * r_inv;
    let g_j = dw_dr(kernel, r, side_j.h_inv) * r_inv;
    let grad = 0.5 * (g_i + g_j);
    let v_dot_x = dot(&dv, &dx);
    // (H4) as in force_pair.
    let approach = v_dot_x.min(0.0);
    let h_mean = 0.5 * (side_i.h + side_j.h);
    let mu = h_mean * approach / (r2 + ETA2 * h_mean * h_mean);
    let c_mean = 0.5 * (side_i.sound_speed + side_j.sound_speed);
    let rho_mean = 0.5 * (side_i.density + side_j.density);
    let balsara = 0.5 * (side_i.balsara + side_j.balsara);
    let viscosity = balsara * (beta * mu * mu - alpha * c_mean * mu) / rho_mean;
    // (G1): F_ij = A_i W'(h_i)/r + A_j W'(h_j)/r + Π_ij ½ [W'(h_i) + W'(h_j)]/r.
    let own_i = side_i.pressure_term * g_i;
    let own_j = side_j.pressure_term * g_j;
    let factor = (own_i + own_j) + viscosity * grad;
    // (G2): the work without the ζ terms.
    let work_i = side_i.work_term * g_i;
    let work_j = side_j.work_term * g_j;
    let work = ((work_i + work_j) + viscosity * grad) * v_dot_x;
    let own_work = (work_i + 0.5 * viscosity * grad) * v_dot_x;
    let signal_speed = side_i.sound_speed + side_j.sound_speed - 3.0 * approach * r_inv;
    ForcePair {
        factor,
        work,
        own_work,
        signal_speed,
    }
}

/// The velocity-derivative pair term of (H6): for separation `dx` = x_i − x_j (`r2` = |dx|²) and
/// relative velocity `dv` = v_i − v_j, returns (v_ij · ∇_i W̄_ij, v_ij × ∇_i W̄_ij). The pair adds
/// −m_j/ρ_i times the first to (∇·v)_i and m_j/ρ_i times the second to (∇×v)_i. Symmetric in i and
/// j, bit for bit.
#[inline(always)]
pub fn velocity_gradient_pair<K: Kernel>(
    kernel: &K,
    dx: Vec3,
    dv: Vec3,
    r2: f64,
    h_inv_i: f64,
    h_inv_j: f64,
) -> (f64, Vec3) {
    let (grad, _) = gradient_scalar(kernel, r2, h_inv_i, h_inv_j);
    let div = grad * (dot(&dv, &dx));
    let curl = [
        grad * (dv[1] * dx[2] - dv[2] * dx[1]),
        grad * (dv[2] * dx[0] - dv[0] * dx[2]),
        grad * (dv[0] * dx[1] - dv[1] * dx[0]),
    ];
    (div, curl)
}

/// The Balsara (1995) factor (H5): f = |∇·v| / (|∇·v| + |∇×v| + 10⁻⁴ c/h); ≈ 0 in shear, ≈ 1 in
/// compression. Returns 1 (the viscosity left unswitched) where the denominator is 0 (no flow and
/// c = 0).
#[inline]
pub fn balsara_switch(divergence: f64, curl: f64, sound_speed: f64, smoothing_length: f64) -> f64 {
    let d = divergence.abs();
    let denominator = d + curl.abs() + BALSARA_EPSILON * sound_speed / smoothing_length;
    if denominator > 0.0 {
        d / denominator
    } else {
        1.0
    }
}

/// [`balsara_switch`] for every particle: `balsara[i]` from `divergence[i]`, `curl[i]`,
/// `sound_speed[i]`, `smoothing_length[i]`.
///
/// # Errors
/// [`Error::LengthMismatch`](crate::error::Error::LengthMismatch) if the slices differ in length.
pub fn balsara_factors(
    divergence: &[f64],
    curl: &[f64],
    sound_speed: &[f64],
    smoothing_length: &[f64],
    balsara: &mut [f64],
) -> Result<()> {
    let n = divergence.len();
    check_lengths(
        n,
        &[
            ("curl", curl.len()),
            ("sound_speed", sound_speed.len()),
            ("smoothing_length", smoothing_length.len()),
            ("balsara", balsara.len()),
        ],
    )?;
    for i in 0..n {
        balsara[i] = balsara_switch(divergence[i], curl[i], sound_speed[i], smoothing_length[i]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;
    use crate::hydro::test_support::{random_vec, uniform};
    use crate::kernel::{Tabulated, WendlandC4, M4};
    use crate::math::{norm, norm2};
    use crate::setup::Xoshiro256PlusPlus;

    fn random_side(rng: &mut Xoshiro256PlusPlus) -> ForceSide {
        ForceSide::new(
            uniform(rng, 0.3, 1.0),
            uniform(rng, 0.5, 3.0),
            uniform(rng, 0.0, 2.0),
            uniform(rng, 0.1, 1.5),
            uniform(rng, 0.0, 1.0),
        )
    }

    fn neg(v: Vec3) -> Vec3 {
        [-v[0], -v[1], -v[2]]
    }

    #[test]
    fn pair_terms_are_symmetric_bit_for_bit() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        for _ in 0..20_000 {
            let (a, b) = (random_side(&mut rng), random_side(&mut rng));
            let dx = random_vec(&mut rng, 1.2);
            let dv = random_vec(&mut rng, 2.0);
            let r2 = norm2(&dx);
            let r2_swapped = {
                let d = neg(dx);
                norm2(&d)
            };
            assert_eq!(r2.to_bits(), r2_swapped.to_bits());
            let ij = force_pair(&M4, dx, dv, r2, &a, &b, 1.0, 2.0);
            let ji = force_pair(&M4, neg(dx), neg(dv), r2, &b, &a, 1.0, 2.0);
            assert_eq!(ij.factor.to_bits(), ji.factor.to_bits());
            assert_eq!(ij.work.to_bits(), ji.work.to_bits());
            assert_eq!(ij.signal_speed.to_bits(), ji.signal_speed.to_bits());
            let (d_ij, c_ij) = velocity_gradient_pair(&M4, dx, dv, r2, a.h_inv, b.h_inv);
            let (d_ji, c_ji) = velocity_gradient_pair(&M4, neg(dx), neg(dv), r2, b.h_inv, a.h_inv);
            assert_eq!(d_ij.to_bits(), d_ji.to_bits());
            assert_eq!(c_ij.map(f64::to_bits), c_ji.map(f64::to_bits));
        }
    }

    #[test]
    fn gradient_matches_finite_differences_of_the_symmetrised_kernel() {
        // With P_i/ρ_i² = 1, P_j = 0 and no viscosity, F_ij x_ij = ∇_i W̄_ij (H1). Central
        // differences with step 1e-6 h: truncation ~1e-12 and rounding ~1e-10 of max|W'|.
        let kernels: Vec<Box<dyn Fn(f64, f64) -> f64>> = vec![
            Box::new(|r, h| M4.w(r, h)),
            Box::new(|r, h| WendlandC4.w(r, h)),
        ];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        for (k, w) in kernels.iter().enumerate() {
            for _ in 0..2000 {
                let (h_i, h_j) = (uniform(&mut rng, 0.3, 1.0), uniform(&mut rng, 0.3, 1.0));
                let side_i = ForceSide {
                    h: h_i,
                    h_inv: 1.0 / h_i,
                    pressure_term: 1.0,
                    work_term: 1.0,
                    sound_speed: 1.0,
                    density: 1.0,
                    balsara: 1.0,
                };
                let side_j = ForceSide {
                    h: h_j,
                    h_inv: 1.0 / h_j,
                    pressure_term: 0.0,
                    ..side_i
                };
                let dx = random_vec(&mut rng, 1.2);
                let r2 = norm2(&dx);
                let factor = if k == 0 {
                    force_pair(&M4, dx, [0.0; 3], r2, &side_i, &side_j, 0.0, 0.0).factor
                } else {
                    force_pair(&WendlandC4, dx, [0.0; 3], r2, &side_i, &side_j, 0.0, 0.0).factor
                };
                let w_bar = |x: Vec3| {
                    let r = norm(&x);
                    0.5 * (w(r, h_i) + w(r, h_j))
                };
                let step = 1e-6 * h_i.min(h_j);
                let scale = 1.0 / h_i.min(h_j).powi(4);
                for q in 0..3 {
                    let (mut plus, mut minus) = (dx, dx);
                    plus[q] += step;
                    minus[q] -= step;
                    let fd = (w_bar(plus) - w_bar(minus)) / (2.0 * step);
                    assert!(
                        (factor * dx[q] - fd).abs() <= 1e-8 * scale,
                        "kernel {k}, axis {q}: {} vs {fd}",
                        factor * dx[q]
                    );
                }
            }
        }
    }

    #[test]
    fn viscosity_follows_monaghan_1992() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let kernel = Tabulated::default_for(M4);
        for _ in 0..5000 {
            let (a, b) = (random_side(&mut rng), random_side(&mut rng));
            let dx = random_vec(&mut rng, 1.0);
            let dv = random_vec(&mut rng, 2.0);
            let r2 = norm2(&dx);
            let (alpha, beta) = (0.7, 1.6);
            let with = force_pair(&kernel, dx, dv, r2, &a, &b, alpha, beta);
            let without = force_pair(&kernel, dx, dv, r2, &a, &b, 0.0, 0.0);
            let grad =
                0.5 * (kernel.dw_dr(r2.sqrt(), a.h) + kernel.dw_dr(r2.sqrt(), b.h)) / r2.sqrt();
            let v_dot_x: f64 = (0..3).map(|k| dv[k] * dx[k]).sum();
            let h = 0.5 * (a.h + b.h);
            let expected_pi = if v_dot_x < 0.0 {
                let mu = h * v_dot_x / (r2 + 0.01 * h * h);
                0.5 * (a.balsara + b.balsara)
                    * (-alpha * 0.5 * (a.sound_speed + b.sound_speed) * mu + beta * mu * mu)
                    / (0.5 * (a.density + b.density))
            } else {
                0.0
            };
            if v_dot_x >= 0.0 {
                assert_eq!(with, without, "a receding pair has no viscosity");
            }
            if grad == 0.0 {
                continue;
            }
            let pi = (with.factor - without.factor) / grad;
            let scale = (a.pressure_term + b.pressure_term + expected_pi).abs();
            assert!(
                (pi - expected_pi).abs() <= 1e-10 * scale.max(1e-300),
                "Π = {pi}, expected {expected_pi}"
            );
            assert!(expected_pi >= 0.0);
            // (H7): c_i + c_j − 3 min(0, v_ij·x_ij / r).
            let expected_sig = a.sound_speed + b.sound_speed - 3.0 * v_dot_x.min(0.0) / r2.sqrt();
            assert!((with.signal_speed - expected_sig).abs() <= 1e-14 * expected_sig);
            // The AV work is ≥ 0: Π ∇W̄·v_ij ≥ 0 for approaching pairs (W' ≤ 0).
            assert!(with.work - without.work >= -1e-15 * without.work.abs());
        }
    }

    #[test]
    fn coincident_and_self_pairs_exert_no_force() {
        let s = ForceSide::new(0.5, 1.0, 1.0, 1.0, 1.0);
        let pair = force_pair(&M4, [0.0; 3], [1.0, -2.0, 0.5], 0.0, &s, &s, 1.0, 2.0);
        assert_eq!((pair.factor, pair.work, pair.signal_speed), (0.0, 0.0, 2.0));
        assert_eq!(
            velocity_gradient_pair(&M4, [0.0; 3], [1.0, 0.0, 0.0], 0.0, 2.0, 2.0),
            (0.0, [0.0; 3])
        );
        // Beyond both supports.
        let far = force_pair(
            &M4,
            [1.1, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            1.21,
            &s,
            &s,
            1.0,
            2.0,
        );
        assert_eq!((far.factor, far.work), (0.0, 0.0));
    }

    #[test]
    fn balsara_limits() {
        assert_eq!(balsara_switch(0.0, 3.0, 1.0, 1.0), 0.0);
        assert!((balsara_switch(-3.0, 0.0, 1.0, 0.1) - 3.0 / (3.0 + 1e-3)).abs() < 1e-15);
        assert_eq!(balsara_switch(0.0, 0.0, 0.0, 1.0), 1.0);
        assert!((balsara_switch(1.0, 1.0, 0.0, 1.0) - 0.5).abs() < 1e-15);
        let mut f = [0.0; 2];
        balsara_factors(&[1.0, 0.0], &[0.0, 1.0], &[0.0, 0.0], &[1.0, 1.0], &mut f).unwrap();
        assert_eq!(f, [1.0, 0.0]);
        let err =
            balsara_factors(&[1.0, 0.0], &[0.0], &[0.0, 0.0], &[1.0, 1.0], &mut f).unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "curl",
                found: 1,
                expected: 2
            }
        ));
    }
}
