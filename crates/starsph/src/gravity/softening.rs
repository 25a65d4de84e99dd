//! Kernel softening: the gravitational potential and force of one particle whose mass is spread
//! as the SPH kernel W(r, h), so that gravity and hydrodynamics see the same mass distribution.
//!
//! By Gauss's law the field of a spherical mass distribution at radius r is that of the mass
//! inside r at the centre: with m(<q) = ∫₀^q 4π s² w(s) ds (the kernel's mass fraction inside
//! q = r/h, `w` the dimensionless shape of [`crate::kernel`]),
//!
//! g(r) = G m m(<q) / r²,   φ'(r) = g(r),   φ(r) = −G m ∫_r^∞ m(<r')/r'² dr',
//!
//! and both are Newtonian (−G m/r, G m/r²) for q ≥ 2, where m(<q) = 1. A solver needs, per pair,
//!
//! - the *force factor* K(r, h) = m(<q)/r³ = k(q)/h³, so that a = −G m K(r, h) (x_i − x_j);
//! - the *potential factor* P(r, h) = −φ(r)/(G m) = p(q)/h, so that φ = −G m P(r, h).
//!
//! Both are finite at r = 0 (k(0) = 4π w(0)/3, p(0) the central potential), so coincident
//! particles feel no force and a finite potential.
//!
//! [`M4`]: Hernquist & Katz (1989, ApJS 70, 419, appendix, with ε = h) and Price & Monaghan
//! (2007, MNRAS 374, 1347, eqs. A1–A3), for our normalisation W = w(q)/h³, support 2h:
//!
//! | range | k(q) = m(<q)/q³ | p(q) = −φ h/(G m) |
//! |---|---|---|
//! | 0 ≤ q < 1 | 4/3 − 6/5 q² + 1/2 q³ | 7/5 − 2/3 q² + 3/10 q⁴ − 1/10 q⁵ |
//! | 1 ≤ q < 2 | 8/3 − 3q + 6/5 q² − 1/6 q³ − 1/(15 q³) | 8/5 − 4/3 q² + q³ − 3/10 q⁴ + 1/30 q⁵ − 1/(15 q) |
//! | q ≥ 2 | 1/q³ | 1/q |
//!
//! [`WendlandC4`]: derived here from its density kernel by Gauss's law (the integrals are
//! polynomials; exact rational coefficients computed symbolically and checked in the tests
//! against numerical integration of W): for q < 2,
//!
//! k(q) = 165/64 − 231/64 q² + 2475/512 q⁴ − 1155/256 q⁵ + 1925/1024 q⁶ − 99/256 q⁷ + 525/16384 q⁸,
//!
//! p(q) = 55/32 − 165/128 q² + 231/256 q⁴ − 825/1024 q⁶ + 165/256 q⁷ − 1925/8192 q⁸ + 11/256 q⁹
//! − 105/32768 q¹⁰.
//!
//! A tabulated kernel ([`Tabulated`]) softens as its analytic inner kernel.
//!
//! Symbols: `q = r/h`; `k(q)`, `p(q)` the dimensionless force and potential factors; `r_inv = 1/r`.

use super::real::Real;
use crate::kernel::{Kernel, Tabulated, WendlandC4, M4};

/// A kernel whose mass distribution softens gravity: the factors K and P of the module docs.
///
/// `factors` must be branch-free in effect (selects, no early returns) so that the solvers' loops
/// vectorise, and must not use `r_inv` where q < support (it is ∞ at r = 0).
pub trait Softening: Kernel {
    /// (K, P) at distance `r` for `h_inv = 1/h`, with `r_inv = 1/r` supplied by the caller:
    /// K = m(<r)/r³ and P = −φ/(G m) of one unit mass spread as the kernel (module docs), both
    /// exactly Newtonian (r_inv³, r_inv) for r ≥ support · h.
    fn factors(&self, r: f64, r_inv: f64, h_inv: f64) -> (f64, f64);

    /// [`factors`](Self::factors) in single precision (the tree's near field, on scaled
    /// coordinates; see `gravity::interact::near_f32`). The default converts to f64 and back.
    fn factors_f32(&self, r: f32, r_inv: f32, h_inv: f32) -> (f32, f32) {
        let (k, p) = self.factors(r as f64, r_inv as f64, h_inv as f64);
        (k as f32, p as f32)
    }

    /// K(r, h) = m(<r)/r³: the acceleration is −G m K (x_i − x_j).
    fn force_factor(&self, r: f64, h: f64) -> f64 {
        self.factors(r, 1.0 / r, 1.0 / h).0
    }

    /// P(r, h): the potential is −G m P.
    fn potential_factor(&self, r: f64, h: f64) -> f64 {
        self.factors(r, 1.0 / r, 1.0 / h).1
    }

    /// The softened potential of a unit mass, φ(r, h)/G = −P(r, h).
    fn potential(&self, r: f64, h: f64) -> f64 {
        -self.potential_factor(r, h)
    }

    /// The softened radial field of a unit mass, |g|(r, h)/G = r K(r, h) = m(<r)/r².
    fn radial_force(&self, r: f64, h: f64) -> f64 {
        r * self.force_factor(r, h)
    }
}

impl Softening for M4 {
    #[inline(always)]
    fn factors(&self, r: f64, r_inv: f64, h_inv: f64) -> (f64, f64) {
        m4_factors(r, r_inv, h_inv)
    }

    #[inline(always)]
    fn factors_f32(&self, r: f32, r_inv: f32, h_inv: f32) -> (f32, f32) {
        m4_factors(r, r_inv, h_inv)
    }
}

/// The M4 factors (K, P) of [`Softening::factors`], in f64 or f32 (the same operations in the same
/// order for both).
#[inline(always)]
fn m4_factors<R: Real>(r: R, r_inv: R, h_inv: R) -> (R, R) {
    let c = R::lit;
    // Hernquist & Katz (1989) appendix; Price & Monaghan (2007) appendix A, eqs. A1–A3 (table above).
    let q = r * h_inv;
    let q2 = q * q;
    let h_inv3 = h_inv * h_inv * h_inv;
    // k(q) = 4/3 − 6/5 q² + 1/2 q³ and p(q) = 7/5 − 2/3 q² + 3/10 q⁴ − 1/10 q⁵ for q < 1.
    let k_inner = c(4.0) / c(3.0) + q2 * (c(-1.2) + c(0.5) * q);
    let p_inner = c(1.4) + q2 * (c(-2.0) / c(3.0) + q2 * (c(0.3) - c(0.1) * q));
    // The 1/(15 q³) and 1/(15 q) terms are r_inv³/15 and r_inv/15 in physical units; they are
    // only selected where q ≥ 1, i.e. r > 0.
    let r_inv3 = r_inv * r_inv * r_inv;
    // k(q) = 8/3 − 3q + 6/5 q² − 1/6 q³ − 1/(15 q³) and
    // p(q) = 8/5 − 4/3 q² + q³ − 3/10 q⁴ + 1/30 q⁵ − 1/(15 q) for 1 ≤ q < 2.
    let k_outer_poly = c(8.0) / c(3.0) + q * (c(-3.0) + q * (c(1.2) - q * (c(1.0) / c(6.0))));
    let p_outer_poly =
        c(1.6) + q2 * (c(-4.0) / c(3.0) + q * (c(1.0) + q * (c(-0.3) + q * (c(1.0) / c(30.0)))));
    // Constants as reciprocals: a division by a constant is not turned into a multiplication
    // by the compiler (it would change the rounding), and divisions are slow.
    let k_outer = k_outer_poly * h_inv3 - r_inv3 * (c(1.0) / c(15.0));
    let p_outer = p_outer_poly * h_inv - r_inv * (c(1.0) / c(15.0));
    let k = if q < c(1.0) {
        k_inner * h_inv3
    } else if q < c(2.0) {
        k_outer
    } else {
        r_inv3
    };
    let p = if q < c(1.0) {
        p_inner * h_inv
    } else if q < c(2.0) {
        p_outer
    } else {
        r_inv
    };
    (k, p)
}

impl Softening for WendlandC4 {
    #[inline(always)]
    fn factors(&self, r: f64, r_inv: f64, h_inv: f64) -> (f64, f64) {
        wendland_c4_factors(r, r_inv, h_inv)
    }

    #[inline(always)]
    fn factors_f32(&self, r: f32, r_inv: f32, h_inv: f32) -> (f32, f32) {
        wendland_c4_factors(r, r_inv, h_inv)
    }
}

/// The Wendland C4 factors (K, P) of [`Softening::factors`], in f64 or f32 (the same operations in
/// the same order for both).
#[inline(always)]
fn wendland_c4_factors<R: Real>(r: R, r_inv: R, h_inv: R) -> (R, R) {
    let c = R::lit;
    // Gauss's law on the Wendland C4 density (module docs, k(q) and p(q) there); polynomials in
    // q = min(r/h, 2).
    let q = (r * h_inv).min(c(2.0));
    let q2 = q * q;
    let h_inv3 = h_inv * h_inv * h_inv;
    let k_poly = c(165.0) / c(64.0)
        + q2 * (c(-231.0) / c(64.0)
            + q2 * (c(2475.0) / c(512.0)
                + q * (c(-1155.0) / c(256.0)
                    + q * (c(1925.0) / c(1024.0)
                        + q * (c(-99.0) / c(256.0) + q * (c(525.0) / c(16384.0)))))));
    let p_poly = c(55.0) / c(32.0)
        + q2 * (c(-165.0) / c(128.0)
            + q2 * (c(231.0) / c(256.0)
                + q2 * (c(-825.0) / c(1024.0)
                    + q * (c(165.0) / c(256.0)
                        + q * (c(-1925.0) / c(8192.0)
                            + q * (c(11.0) / c(256.0) + q * (c(-105.0) / c(32768.0))))))));
    let inside = r * h_inv < c(2.0);
    let k = if inside {
        k_poly * h_inv3
    } else {
        r_inv * r_inv * r_inv
    };
    let p = if inside { p_poly * h_inv } else { r_inv };
    (k, p)
}

impl<K: Softening> Softening for Tabulated<K> {
    #[inline(always)]
    fn factors(&self, r: f64, r_inv: f64, h_inv: f64) -> (f64, f64) {
        self.inner().factors(r, r_inv, h_inv)
    }
    #[inline(always)]
    fn factors_f32(&self, r: f32, r_inv: f32, h_inv: f32) -> (f32, f32) {
        self.inner().factors_f32(r, r_inv, h_inv)
    }
}

/// The pair factors symmetrised over the two smoothing lengths, ½[K(r, h_i) + K(r, h_j)] and
/// ½[P(r, h_i) + P(r, h_j)], as every solver uses them: the pair force is then antisymmetric, and
/// exactly Newtonian for r ≥ support · max(h_i, h_j).
#[inline(always)]
pub fn pair_factors<S: Softening>(
    kernel: &S,
    r: f64,
    r_inv: f64,
    h_inv_i: f64,
    h_inv_j: f64,
) -> (f64, f64) {
    let (k_i, p_i) = kernel.factors(r, r_inv, h_inv_i);
    let (k_j, p_j) = kernel.factors(r, r_inv, h_inv_j);
    (0.5 * (k_i + k_j), 0.5 * (p_i + p_j))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// m(<q) by Simpson's rule on ∫ 4π s² w(s) ds, split at q = 1 where M4 changes polynomial.
    fn enclosed_mass<K: Kernel>(kernel: &K, q: f64) -> f64 {
        let simpson = |a: f64, b: f64| {
            let n = 2000;
            let dx = (b - a) / n as f64;
            let f = |s: f64| 4.0 * PI * s * s * kernel.w_q(s);
            let mut sum = f(a) + f(b);
            for i in 1..n {
                sum += f(a + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
            }
            sum * dx / 3.0
        };
        if q <= 1.0 {
            simpson(0.0, q)
        } else {
            simpson(0.0, 1.0) + simpson(1.0, q.min(2.0))
        }
    }

    /// φ by integrating the Gauss's-law field inwards from r = 2h (where φ = −1/r).
    fn potential_by_quadrature<K: Kernel>(kernel: &K, q: f64) -> f64 {
        let n = 4000;
        let dx = (2.0 - q) / n as f64;
        let g = |s: f64| {
            if s == 0.0 {
                0.0
            } else {
                enclosed_mass(kernel, s) / (s * s)
            }
        };
        let mut sum = g(q) + g(2.0);
        for i in 1..n {
            sum += g(q + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        -0.5 - sum * dx / 3.0
    }

    fn gauss_law<S: Softening>(kernel: &S) {
        let h = 0.7;
        for i in 0..=50 {
            let q = 0.05 * i as f64;
            let r = q * h;
            let want_g = if q >= 2.0 {
                1.0 / (r * r)
            } else {
                enclosed_mass(kernel, q) / (q * q) / (h * h)
            };
            if q > 0.0 {
                let got = kernel.radial_force(r, h);
                assert!(
                    (got - want_g).abs() <= 1e-10 * want_g,
                    "{} q = {q}: g {got} vs {want_g}",
                    kernel.name()
                );
            }
            if q <= 2.0 {
                let want_phi = potential_by_quadrature(kernel, q) / h;
                let got = kernel.potential(r, h);
                assert!(
                    (got - want_phi).abs() <= 1e-10 * want_phi.abs(),
                    "{} q = {q}: φ {got} vs {want_phi}",
                    kernel.name()
                );
            }
        }
        // Centre: k(0) = 4π w(0)/3.
        let k0 = kernel.force_factor(0.0, h) * h * h * h;
        assert!((k0 - 4.0 * PI * kernel.w_q(0.0) / 3.0).abs() < 1e-14);
    }

    #[test]
    fn m4_softening_obeys_gauss_law() {
        gauss_law(&M4);
        // A table softens as its analytic kernel.
        let table = Tabulated::default_for(M4);
        for i in 0..30 {
            let r = 0.1 * i as f64;
            assert_eq!(table.factors(r, 1.0 / r, 1.3), M4.factors(r, 1.0 / r, 1.3));
        }
    }

    #[test]
    fn wendland_softening_obeys_gauss_law() {
        gauss_law(&WendlandC4);
    }

    #[test]
    fn force_is_minus_gradient_of_potential() {
        fn check<S: Softening>(kernel: &S) {
            let h = 1.3;
            for i in 1..60 {
                let r = 0.05 * i as f64 * h;
                let d = 1e-5 * h;
                let fd = (kernel.potential(r + d, h) - kernel.potential(r - d, h)) / (2.0 * d);
                let g = kernel.radial_force(r, h);
                assert!(
                    (fd - g).abs() <= 1e-8 * g.abs().max(1e-3),
                    "{} r = {r}: {fd} vs {g}",
                    kernel.name()
                );
            }
        }
        check(&M4);
        check(&WendlandC4);
    }

    #[test]
    fn continuous_at_the_joins_and_newtonian_beyond() {
        fn check<S: Softening>(kernel: &S) {
            let h = 0.5;
            for q in [1.0, 2.0] {
                let r = q * h;
                let (a, b) = (r * (1.0 - 1e-12), r * (1.0 + 1e-12));
                assert!(
                    (kernel.force_factor(a, h) - kernel.force_factor(b, h)).abs()
                        < 1e-9 * kernel.force_factor(r, h)
                );
                assert!(
                    (kernel.potential_factor(a, h) - kernel.potential_factor(b, h)).abs()
                        < 1e-9 * kernel.potential_factor(r, h)
                );
            }
            for r in [1.0, 1.5, 10.0, 1e6] {
                let k = 1.0 / (r * r * r);
                assert!((kernel.force_factor(r, h) - k).abs() <= 4.0 * f64::EPSILON * k);
                assert_eq!(kernel.potential_factor(r, h), 1.0 / r);
            }
        }
        check(&M4);
        check(&WendlandC4);
    }
}
